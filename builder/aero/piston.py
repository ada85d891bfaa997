"""Supersonic piston-theory aerodynamics (paper Eqs 17-23, 32, 34; ERRATA 4-6, 8).

The pressure difference across the wing (upward positive) for a transverse displacement
field w(x, y, t) of the upper surface, x in the flow direction:

    Delta p = -(lambda dw/dx + g dw/dt)                                   (Eq 17)
    lambda  = n_f 2 q / sqrt(M^2 - 1),   g = (lambda / U) (M^2 - 2) / (M^2 - 1)   (Eqs 18-19)

with n_f the number of wetted faces: 1 is the paper's one-sided (panel) formula, 2 a wing
with flow on both faces (ERRATA 4), which also makes piston theory agree with the
Ackeret lift slope 4 / sqrt(M^2 - 1).  Its virtual work on the upper faces (zeta = +1) of
the top layer's bricks (ERRATA 8), delta W = int delta w Delta p dA, gives

    K_A = lambda int N_w^T dN_w/dx dA      (nonsymmetric)                  (Eq 34)
    C_A = g      int N_w^T N_w dA                                          (Eq 32)

on the w DOF of the face nodes, with the physical derivative dN/dx through the face
Jacobian J_a of Eq 39 (ERRATA 5) and |J_a| the projected area element; the equations of
motion read M q'' + C_A q' + (K + K_A) q = B_V V.  Integration: 2x2 Gauss points per face,
all faces at once.  The deformed structure reuses this on the deformed coordinates
(Eqs 83, 85 with ERRATA 6: K_Ad is built with [B_a], like Eq 34).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..config import AeroSpec, FlightCondition
from ..fe.mesh import Mesh
from ..fe.structure import StructuralModel

_G = np.array([-1.0, 1.0]) / np.sqrt(3.0)
_QP = np.array([[a, b] for b in _G for a in _G])                  # (4, 2) face Gauss points
_SIGNS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)     # quad corner order of hex nodes 4..7


def piston_coefficients(flight: FlightCondition, wetted_faces: int) -> tuple[float, float]:
    """(lambda [Pa], g [Pa s/m]) of Eqs 18-19 for n_f = wetted_faces."""
    M = flight.mach
    lam = wetted_faces * 2.0 * flight.dynamic_pressure / flight.beta
    g = lam / flight.velocity * (M ** 2 - 2.0) / (M ** 2 - 1.0)
    return lam, g


def upper_faces(mesh: Mesh) -> np.ndarray:
    """(n_faces, 4) nodes of the zeta = +1 faces of the elements on the upper surface."""
    top = np.zeros(mesh.n_nodes, dtype=bool)
    top[mesh.node_sets["upper_surface"]] = True
    faces = mesh.elements[:, 4:8]
    return faces[np.all(top[faces], axis=1)]


def piston_unit_matrices(mesh: Mesh) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Global (3n, 3n) matrices int N_w^T dN_w/dx dA [m] and int N_w^T N_w dA [m^2] on the
    w DOF (3 node + 2) of the upper surface: K_A = lambda * first, C_A = g * second."""
    faces = upper_faces(mesh)
    xy = mesh.nodes[faces][:, :, :2]                                # (nf, 4, 2)
    f = 1.0 + _QP[:, None, :] * _SIGNS[None, :, :]                  # (4 qp, 4 nodes, 2)
    N = f[..., 0] * f[..., 1] / 4.0                                 # (qp, a)
    dN = np.stack([_SIGNS[None, :, 0] * f[..., 1], _SIGNS[None, :, 1] * f[..., 0]], axis=-1) / 4.0  # (qp,a,2)
    Ja = np.einsum("qak,fal->fqkl", dN, xy)                         # (nf, qp, 2, 2): dx_l/dxi_k
    det = Ja[..., 0, 0] * Ja[..., 1, 1] - Ja[..., 0, 1] * Ja[..., 1, 0]
    if np.any(det <= 0):
        raise ValueError("mesh: an upper face has a non-positive area Jacobian")
    # d/dx = first row of J_a^-1 applied to d/dxi: dN/dx = ( J11 dN/dxi - J01 dN/deta ) / det
    dNdx = (Ja[..., 1, 1][..., None] * dN[None, :, :, 0] - Ja[..., 0, 1][..., None] * dN[None, :, :, 1]) / det[..., None]
    stiff = np.einsum("qa,fqb,fq->fab", N, dNdx, det)               # (nf, 4, 4), unit Gauss weights
    damp = np.einsum("qa,qb,fq->fab", N, N, det)
    wdof = 3 * faces + 2
    rows = np.broadcast_to(wdof[:, :, None], stiff.shape).ravel()
    cols = np.broadcast_to(wdof[:, None, :], stiff.shape).ravel()
    n = 3 * mesh.n_nodes
    return (sp.coo_matrix((stiff.ravel(), (rows, cols)), shape=(n, n)).tocsr(),
            sp.coo_matrix((damp.ravel(), (rows, cols)), shape=(n, n)).tocsr())


@dataclass(frozen=True)
class AeroMatrices:
    """Piston-theory matrices in the free displacement DOF of a StructuralModel.

    stiffness      : (nf, nf) CSR K_A = lambda * stiffness_unit [N/m], nonsymmetric
    damping        : (nf, nf) CSR C_A = g * damping_unit [N s/m] (zero if aero.damping is off)
    stiffness_unit : int N^T dN/dx dA [m];  damping_unit : int N^T N dA [m^2]
    lam, g         : the piston-theory coefficients [Pa], [Pa s/m]
    """

    stiffness: sp.csr_matrix
    damping: sp.csr_matrix
    stiffness_unit: sp.csr_matrix
    damping_unit: sp.csr_matrix
    lam: float
    g: float


def aero_matrices(model: StructuralModel, flight: FlightCondition, spec: AeroSpec) -> AeroMatrices:
    """K_A and C_A of a structural model at a flight condition."""
    k1, c1 = piston_unit_matrices(model.mesh)
    f = model.free_dofs
    k1, c1 = k1[f][:, f].tocsr(), c1[f][:, f].tocsr()
    lam, g = piston_coefficients(flight, spec.wetted_faces)
    g_used = g if spec.damping else 0.0
    return AeroMatrices((lam * k1).tocsr(), (g_used * c1).tocsr(), k1, c1, lam, g_used)
