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


def det_inv3(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Determinants and inverses of a stack of 3x3 matrices (..., 3, 3) by cofactors
    (exact to round-off, and much faster than batched LAPACK for 3x3)."""
    a, b, c = J[..., 0, 0], J[..., 0, 1], J[..., 0, 2]
    d, e, f = J[..., 1, 0], J[..., 1, 1], J[..., 1, 2]
    g, h, i = J[..., 2, 0], J[..., 2, 1], J[..., 2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    inv = np.empty(J.shape)
    inv[..., 0, 0], inv[..., 1, 0], inv[..., 2, 0] = A, B, C
    inv[..., 0, 1] = c * h - b * i
    inv[..., 1, 1] = a * i - c * g
    inv[..., 2, 1] = b * g - a * h
    inv[..., 0, 2] = b * f - c * e
    inv[..., 1, 2] = c * d - a * f
    inv[..., 2, 2] = a * e - b * d
    inv /= det[..., None, None]
    return det, inv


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
    """Element matrices of a batch of ne bricks in node-pair block layout.

    mass     : (ne, 8, 8) scalar consistent mass [kg] (the same for u, v and w)
    k_uu     : (ne, 8, 8, 3, 3) [e, a, b, i, j]: force i at node a per displacement j at
               node b [N/m] (stiffness at constant field)
    k_uphi   : (ne, 8, 8, 3) [e, a, b, i]: force i at node a per volt at node b [N/V]
    k_phiphi : (ne, 8, 8) dielectric stiffness [F], positive definite
    volume   : (ne,) element volumes [m^3]

    ``flat()`` gives the textbook element DOF order (u1 v1 w1 ... w8 | phi1 .. phi8).
    """

    mass: np.ndarray
    k_uu: np.ndarray
    k_uphi: np.ndarray
    k_phiphi: np.ndarray
    volume: np.ndarray

    def flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(mass (ne,8,8), k_uu (ne,24,24), k_uphi (ne,24,8), k_phiphi (ne,8,8))."""
        ne = self.mass.shape[0]
        return (self.mass, self.k_uu.transpose(0, 1, 3, 2, 4).reshape(ne, 24, 24),
                self.k_uphi.transpose(0, 1, 3, 2).reshape(ne, 24, 8), self.k_phiphi)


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
_NN2 = (_N2[:, :, None] * _N2[:, None, :]).reshape(len(_N2), 64)   # (nq, 64) N_a N_b


def _pair_integrals(grad: np.ndarray, wdet: np.ndarray) -> np.ndarray:
    """S[e, a, b, (k, l)] = sum_q w_q |J| dF_a/dx_k dF_b/dx_l, functions F (ne, nq, nf, 3);
    returned contiguous as (ne, nf, nf, 9)."""
    ne, nq, nf, _ = grad.shape
    left = (grad * wdet[:, :, None, None]).reshape(ne, nq, nf * 3)
    S = np.matmul(np.swapaxes(left, 1, 2), grad.reshape(ne, nq, nf * 3))    # (ne, (a,k), (b,l))
    return np.ascontiguousarray(S.reshape(ne, nf, 3, nf, 3).transpose(0, 1, 3, 2, 4)).reshape(ne, nf, nf, 9)


def material_operators(c: np.ndarray, e: np.ndarray, eps: np.ndarray):
    """The material tensors as matrices acting on flattened gradient pairs S[.., (k, l)]:

    Cm (9, 9)  : K_uu[a,b][i,j]   = sum_kl C_ikjl S[a,b][k,l]      -> S @ Cm
    Em (9, 3)  : K_uphi[a,b][i]   = sum_jk e_kij  S[a,b][j,k]      -> S @ Em
    Pm (9, 1)  : K_phiphi[a,b]    = sum_kl eps_kl S[a,b][k,l]      -> S @ Pm
    (from the energy densities eps_ij C_ijkl eps_kl / 2, eps_ij e_kij dphi/dx_k, and
    E_k eps_kl E_l / 2 with u_i = N_a U_ai, phi = N_b Phi_b).
    """
    from ..config.library import VOIGT
    C = np.zeros((3, 3, 3, 3))
    T = np.zeros((3, 3, 3))
    for I, (i, j) in enumerate(VOIGT):
        T[:, i, j] = T[:, j, i] = e[:, I]
        for J, (k, l) in enumerate(VOIGT):
            C[i, j, k, l] = C[j, i, k, l] = C[i, j, l, k] = C[j, i, l, k] = c[I, J]
    Cm = C.transpose(1, 3, 0, 2).reshape(9, 9)         # rows (k,l), cols (i,j): C_ikjl
    Em = T.transpose(2, 0, 1).reshape(9, 3)            # rows (j,k), cols i: e_kij
    return Cm, Em, eps.reshape(9, 1)


def _contract(S: np.ndarray, layer: np.ndarray, ops: list, which: int) -> np.ndarray:
    """S (ne, na, nb, 9) times the per-layer operator ops[layer][which] (9, m): (ne, na, nb, m)."""
    ne, na, nb, _ = S.shape
    m = ops[0][which].shape[1]
    layers = np.unique(layer)
    if layers.size == 1:                                  # the usual case: one large GEMM
        return (S.reshape(-1, 9) @ ops[layers[0]][which]).reshape(ne, na, nb, m)
    out = np.empty((ne, na, nb, m))
    for lay in layers:
        sel = layer == lay
        out[sel] = S[sel] @ ops[lay][which]
    return out


def element_matrices(X: np.ndarray, layer: np.ndarray, c: np.ndarray, e: np.ndarray, eps: np.ndarray,
                     rho: np.ndarray, formulation: str = "incompatible") -> ElementMatrices:
    """Coupled brick matrices for a batch of elements.

    X     : (ne, 8, 3) node coordinates [m]
    layer : (ne,) index of each element's material in the tables below
    c     : (nl, 6, 6) stiffness [Pa]; e : (nl, 3, 6) [C/m^2]; eps : (nl, 3, 3) [F/m]
            (global axes, one entry per layer); rho : (nl,) density [kg/m^3]

    The integrals are formed from the gradient pairs S_ab = int grad N_a (x) grad N_b dV
    (one batched matmul over the Gauss points) contracted with the material tensors (one
    large matmul per layer): the same sums as B^T c B, without the zeros of B, and
    directly in the node-pair block layout that the assembly scatters.
    """
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation: {formulation!r} given, one of {FORMULATIONS} allowed")
    X = np.asarray(X, dtype=float)
    layer = np.asarray(layer)
    ne = X.shape[0]
    J = jacobians(X, _DN2)                                     # (ne, nq, 3, 3)
    detJ, invJ = det_inv3(J)
    if np.any(detJ <= 0.0):
        bad = np.flatnonzero(np.any(detJ <= 0.0, axis=1))
        raise ValueError(f"X: {bad.size} element(s) with a non-positive Jacobian, first {bad[:5].tolist()}")
    grad = np.matmul(_DN2[None], np.swapaxes(invJ, 2, 3))     # (ne, nq, 8, 3): dN/dx = J^-1 dN/dxi
    wdet = detJ * _W2[None, :]                                 # (ne, nq)
    ops = [material_operators(c[i], e[i], eps[i]) for i in range(len(c))]

    if formulation == "incompatible":
        det0, invJ0 = det_inv3(jacobians(X, _DN0)[:, 0])      # centre Jacobian J0 (ne, 3, 3)
        g_inc = np.matmul(_DP2[None], np.swapaxes(invJ0, 1, 2)[:, None])   # (ne, nq, 3, 3)
        g_inc *= (det0[:, None] / detJ)[:, :, None, None]      # Taylor's correction: patch test
        S = _pair_integrals(np.concatenate([grad, g_inc], axis=2), wdet)               # (ne, 11, 11, 9)
    else:
        S = _pair_integrals(grad, wdet)                        # (ne, 8, 8, 9)
    K = _contract(S, layer, ops, 0)                            # (ne, nf, nf, 9): [a, b, (i, j)]
    KE = _contract(S, layer, ops, 1)                           # (ne, nf, nf, 3): [a, b, i]
    k_uu = K[:, :8, :8].reshape(ne, 8, 8, 3, 3)
    k_uphi = KE[:, :8, :8]
    k_phiphi = _contract(S[:, :8, :8], layer, ops, 2)[..., 0]
    if formulation == "incompatible":
        # Static condensation of the 9 internal modes (m, i) from the full coupled matrix,
        # in flat element DOF order; the corrections are mapped back to block layout.
        k_ua = K[:, :8, 8:].reshape(ne, 8, 3, 3, 3).transpose(0, 1, 3, 2, 4).reshape(ne, 24, 9)
        k_aa = K[:, 8:, 8:].reshape(ne, 3, 3, 3, 3).transpose(0, 1, 3, 2, 4).reshape(ne, 9, 9)
        k_aa = 0.5 * (k_aa + np.swapaxes(k_aa, 1, 2))
        k_ap = KE[:, 8:, :8].transpose(0, 1, 3, 2).reshape(ne, 9, 8)        # K_a,phi [(m,i), b]
        sol = np.linalg.solve(k_aa, np.concatenate([np.swapaxes(k_ua, 1, 2), k_ap], axis=2))
        d_uu = np.matmul(k_ua, sol[:, :, :24]).reshape(ne, 8, 3, 8, 3).transpose(0, 1, 3, 2, 4)
        d_up = np.matmul(k_ua, sol[:, :, 24:]).reshape(ne, 8, 3, 8).transpose(0, 1, 3, 2)
        k_uu = k_uu - d_uu
        k_uphi = k_uphi - d_up
        k_phiphi = k_phiphi + np.matmul(np.swapaxes(k_ap, 1, 2), sol[:, :, 24:])
    else:
        k_uu = np.ascontiguousarray(k_uu)
        k_uphi = np.ascontiguousarray(k_uphi)

    mass = ((wdet * rho[layer][:, None]) @ _NN2).reshape(ne, 8, 8)
    # Remove round-off asymmetry: K_ab,ij = K_ba,ji.
    k_uu = 0.5 * (k_uu + k_uu.transpose(0, 2, 1, 4, 3))
    k_phiphi = 0.5 * (k_phiphi + np.swapaxes(k_phiphi, 1, 2))
    return ElementMatrices(mass, k_uu, k_uphi, k_phiphi, wdet.sum(axis=1))
