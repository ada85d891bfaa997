"""The 8-node coupled piezoelectric brick (paper Eqs 6-10, 31, 33, 35, 37).

Each node carries u, v, w [m] and the electric potential phi [V].  Element DOF order:
displacements node by node (u1 v1 w1 u2 ... w8, paper Eq 55), then potentials phi1..phi8.

Shape functions (Eq 6): N_i = (1 + xi xi_i)(1 + eta eta_i)(1 + zeta zeta_i) / 8.
Jacobian (Eq 38): J_ab = dx_b / dxi_a, so the physical gradient is dN/dx = J^-1 dN/dxi.

Element matrices, 2x2x2 Gauss quadrature (Eqs 31, 33, 35, 37), all computed at once for
a batch of elements with array operations over (element, quadrature point)::

    M        = int rho N^T N |J| dV          (8 x 8 scalar; x I3 per component)  [kg]
    K_uu     = int B^T c B |J| dV            (24 x 24)                           [N/m]
    K_uphi   = int B^T e^T G |J| dV          (24 x 8)                            [N/V = C/m]
    K_phiphi = int G^T eps G |J| dV          (8 x 8)                             [F]

with B the strain-displacement matrix (Voigt xx, yy, zz, yz, xz, xy) and G = dN/dx the
potential gradient (E = -G phi).  Sign convention (from the electric enthalpy
H = S^T c S / 2 - S^T e^T E - E^T eps E / 2): the coupled element equations are

    [ K_uu      K_uphi  ] [u  ]   [ F ]
    [ K_uphi^T -K_phiphi] [phi] = [-Q ]

so our K_phiphi is positive definite; the paper's Eq 40 writes the same block with the
opposite sign convention for Q.

Formulations:

* ``trilinear``: the paper's element, plain displacement interpolation.  It shear-locks
  in bending at plate aspect ratios (length/thickness >> 1).
* ``incompatible``: Wilson-Taylor incompatible modes (Taylor, Beresford & Wilson 1976,
  Int. J. Numer. Meth. Eng. 10:1211).  Nine internal displacement modes
  P = (1 - xi^2, 1 - eta^2, 1 - zeta^2) per component, with their gradients taken
  through the centre Jacobian J0 and scaled by |J0|/|J| so that the constant-strain
  patch test is passed on any shape; they are condensed out element by element from
  the full coupled matrix, which also corrects K_uphi and K_phiphi.  Mass unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import HEX8_CORNERS

FORMULATIONS = ("incompatible", "trilinear")


def gauss_hex(order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Tensor Gauss-Legendre rule on [-1, 1]^3: (points (nq, 3), weights (nq,))."""
    g, w = np.polynomial.legendre.leggauss(order)
    P = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    W = np.prod(np.array(np.meshgrid(w, w, w, indexing="ij")).reshape(3, -1), axis=0)
    return P, W


def hex8_shape(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shape functions N (nq, 8) and reference derivatives dN/dxi (nq, 8, 3) at ``points``."""
    p = np.asarray(points, dtype=float)[:, None, :]          # (nq, 1, 3)
    s = HEX8_CORNERS[None, :, :]                               # (1, 8, 3)
    f = 1.0 + p * s                                            # (nq, 8, 3)
    N = np.prod(f, axis=2) / 8.0
    dN = np.empty(f.shape)
    dN[..., 0] = s[..., 0] * f[..., 1] * f[..., 2] / 8.0
    dN[..., 1] = s[..., 1] * f[..., 0] * f[..., 2] / 8.0
    dN[..., 2] = s[..., 2] * f[..., 0] * f[..., 1] / 8.0
    return N, dN


def jacobians(X: np.ndarray, dN: np.ndarray) -> np.ndarray:
    """J (ne, nq, 3, 3), J_ab = sum_n dN_n/dxi_a x_nb, for element coordinates X (ne, 8, 3)."""
    return np.einsum("qna,enb->eqab", dN, X, optimize=True)


def strain_matrix(grad: np.ndarray) -> np.ndarray:
    """Strain-displacement matrix B (..., 6, 3n) from function gradients grad (..., n, 3).

    Column 3a + i is the i-th displacement component of function a; rows are the Voigt
    strains xx, yy, zz, yz, xz, xy (engineering shears).
    """
    *lead, n, _ = grad.shape
    B = np.zeros((*lead, 6, n, 3))
    gx, gy, gz = grad[..., 0], grad[..., 1], grad[..., 2]
    B[..., 0, :, 0] = gx
    B[..., 1, :, 1] = gy
    B[..., 2, :, 2] = gz
    B[..., 3, :, 1] = gz
    B[..., 3, :, 2] = gy
    B[..., 4, :, 0] = gz
    B[..., 4, :, 2] = gx
    B[..., 5, :, 0] = gy
    B[..., 5, :, 1] = gx
    return B.reshape(*lead, 6, 3 * n)


@dataclass(frozen=True)
class ElementMatrices:
    """Element matrices of a batch of ne bricks (DOF order in the module docstring).

    mass       : (ne, 8, 8) scalar consistent mass [kg] (the same for u, v and w)
    k_uu       : (ne, 24, 24) mechanical stiffness at constant field [N/m]
    k_uphi     : (ne, 24, 8) piezoelectric coupling [N/V]
    k_phiphi   : (ne, 8, 8) dielectric stiffness [F], positive definite
    volume     : (ne,) element volumes [m^3]
    """

    mass: np.ndarray
    k_uu: np.ndarray
    k_uphi: np.ndarray
    k_phiphi: np.ndarray
    volume: np.ndarray


_P2, _W2 = gauss_hex(2)
_N2, _DN2 = hex8_shape(_P2)
_N0, _DN0 = hex8_shape(np.zeros((1, 3)))


def _incompatible_reference_gradients(points: np.ndarray) -> np.ndarray:
    """d/dxi of the bubble modes (1 - xi^2, 1 - eta^2, 1 - zeta^2): (nq, 3 modes, 3)."""
    out = np.zeros((len(points), 3, 3))
    for a in range(3):
        out[:, a, a] = -2.0 * points[:, a]
    return out


_DP2 = _incompatible_reference_gradients(_P2)


def element_matrices(X: np.ndarray, c: np.ndarray, e: np.ndarray, eps: np.ndarray, rho: np.ndarray,
                     formulation: str = "incompatible") -> ElementMatrices:
    """Coupled brick matrices for a batch of elements.

    X   : (ne, 8, 3) node coordinates [m]
    c   : (ne, 6, 6) stiffness [Pa]; e : (ne, 3, 6) [C/m^2]; eps : (ne, 3, 3) [F/m]
          (global axes; per element, usually a view of a per-layer table)
    rho : (ne,) density [kg/m^3]
    """
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation: {formulation!r} given, one of {FORMULATIONS} allowed")
    X = np.asarray(X, dtype=float)
    ne = X.shape[0]
    J = jacobians(X, _DN2)                                     # (ne, nq, 3, 3)
    detJ = np.linalg.det(J)
    if np.any(detJ <= 0.0):
        bad = np.flatnonzero(np.any(detJ <= 0.0, axis=1))
        raise ValueError(f"X: {bad.size} element(s) with a non-positive Jacobian, first {bad[:5].tolist()}")
    invJ = np.linalg.inv(J)
    grad = np.matmul(invJ[:, :, None, :, :], _DN2[None, :, :, :, None])[..., 0]   # (ne, nq, 8, 3)
    wdet = detJ * _W2[None, :]                                 # (ne, nq)
    nq = wdet.shape[1]

    B = strain_matrix(grad)                                    # (ne, nq, 6, 24)
    Bw = B * wdet[:, :, None, None]
    G = np.swapaxes(grad, -1, -2)                              # (ne, nq, 3, 8)
    Gw = G * wdet[:, :, None, None]

    def integrate(left_w, right):
        """sum_q left_w^T right over the quadrature points, as one batched matmul."""
        lw = left_w.reshape(ne, nq * left_w.shape[2], left_w.shape[3])
        r = right.reshape(ne, nq * right.shape[2], right.shape[3])
        return np.matmul(np.swapaxes(lw, 1, 2), r)

    cB = np.matmul(c[:, None], B)                              # (ne, nq, 6, 24)
    eG = np.matmul(np.swapaxes(e, 1, 2)[:, None], G)           # (ne, nq, 6, 8) = e^T G
    k_uu = integrate(Bw, cB)
    k_uphi = integrate(Bw, eG)
    k_phiphi = integrate(Gw, np.matmul(eps[:, None], G))

    if formulation == "incompatible":
        J0 = jacobians(X, _DN0)[:, 0]                          # (ne, 3, 3)
        det0 = np.linalg.det(J0)
        invJ0 = np.linalg.inv(J0)
        g_inc = np.matmul(invJ0[:, None, None], _DP2[None, :, :, :, None])[..., 0]  # (ne, nq, 3, 3)
        g_inc = g_inc * (det0[:, None] / detJ)[:, :, None, None]
        B_inc = strain_matrix(g_inc)                           # (ne, nq, 6, 9)
        k_aa = integrate(B_inc * wdet[:, :, None, None], np.matmul(c[:, None], B_inc))
        k_ua = integrate(Bw, np.matmul(c[:, None], B_inc))     # (ne, 24, 9)
        k_pa = integrate(Gw, np.matmul(e[:, None], B_inc))     # (ne, 8, 9) = int G^T e B_inc
        k_aa = 0.5 * (k_aa + np.swapaxes(k_aa, 1, 2))
        rhs = np.concatenate([np.swapaxes(k_ua, 1, 2), np.swapaxes(k_pa, 1, 2)], axis=2)  # (ne, 9, 32)
        sol = np.linalg.solve(k_aa, rhs)                       # K_aa^-1 [K_au K_aphi]
        k_uu = k_uu - np.matmul(k_ua, sol[:, :, :24])
        k_uphi = k_uphi - np.matmul(k_ua, sol[:, :, 24:])
        k_phiphi = k_phiphi + np.matmul(k_pa, sol[:, :, 24:])

    mass = np.einsum("eq,qa,qb->eab", wdet * rho[:, None], _N2, _N2, optimize=True)
    sym = lambda a: 0.5 * (a + np.swapaxes(a, 1, 2))  # noqa: E731 - remove round-off asymmetry
    return ElementMatrices(sym(mass), sym(k_uu), k_uphi, sym(k_phiphi), wdet.sum(axis=1))
