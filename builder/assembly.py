"""Global assembly: element kernels over all elements, one sparse scatter per matrix.

Global DOF numbering (before boundary conditions): displacement DOF ``3 * node + i``
(i = 0, 1, 2 for u, v, w), potential DOF ``node``.  Elements are processed in chunks so
that the per-quadrature-point arrays stay within a fixed memory budget; the element
matrices of all chunks are scattered into each global matrix in one COO -> CSR build,
which sums the contributions of shared nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .element import element_matrices
from .mesh import Mesh

DEFAULT_CHUNK = 8192
"""Elements per kernel call: ~0.6 GB of temporaries for the incompatible brick."""


@dataclass(frozen=True)
class GlobalMatrices:
    """Assembled coupled matrices of a mesh (all scipy.sparse CSR, global numbering).

    mass     : (3n, 3n) consistent mass [kg]
    k_uu     : (3n, 3n) stiffness at constant field [N/m]
    k_uphi   : (3n, n) piezoelectric coupling [N/V]
    k_phiphi : (n, n) dielectric stiffness [F]
    volume   : total volume [m^3];  total_mass : total mass [kg]
    """

    mass: sp.csr_matrix
    k_uu: sp.csr_matrix
    k_uphi: sp.csr_matrix
    k_phiphi: sp.csr_matrix
    volume: float
    total_mass: float


def scatter(values: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> sp.csr_matrix:
    """Sum element blocks values (ne, a, b) at global rows (ne, a) x cols (ne, b)."""
    ne, a, b = values.shape
    r = np.broadcast_to(rows[:, :, None], (ne, a, b)).ravel()
    c = np.broadcast_to(cols[:, None, :], (ne, a, b)).ravel()
    mat = sp.coo_matrix((values.ravel(), (r, c)), shape=shape).tocsr()
    mat.sum_duplicates()
    return mat


def displacement_dofs(elements: np.ndarray) -> np.ndarray:
    """(ne, 24) global displacement DOF of each element, node by node (u, v, w)."""
    return (3 * elements[:, :, None] + np.arange(3)[None, None, :]).reshape(len(elements), 24)


def assemble(mesh: Mesh, c: np.ndarray, e: np.ndarray, eps: np.ndarray, rho: np.ndarray,
             formulation: str = "incompatible", chunk: int = DEFAULT_CHUNK,
             progress=None) -> GlobalMatrices:
    """Assemble M, K_uu, K_uphi, K_phiphi of ``mesh``.

    c, e, eps, rho : per-layer tables (materials.layer_tables), indexed by mesh.element_layer
    progress       : optional callable(done, total) called after each chunk
    """
    ne, nn = mesh.n_elements, mesh.n_nodes
    idx_type = np.int32 if 3 * nn < 2**31 else np.int64
    conn = mesh.elements.astype(idx_type)
    mass = np.empty((ne, 8, 8))
    k_uu = np.empty((ne, 24, 24))
    k_uphi = np.empty((ne, 24, 8))
    k_pp = np.empty((ne, 8, 8))
    volume = np.empty(ne)
    lay = mesh.element_layer
    for s in range(0, ne, chunk):
        sl = slice(s, min(s + chunk, ne))
        em = element_matrices(mesh.nodes[mesh.elements[sl]], c[lay[sl]], e[lay[sl]], eps[lay[sl]],
                              rho[lay[sl]], formulation)
        mass[sl], k_uu[sl], k_uphi[sl], k_pp[sl], volume[sl] = em.mass, em.k_uu, em.k_uphi, em.k_phiphi, em.volume
        if progress is not None:
            progress(sl.stop, ne)
    udof = displacement_dofs(conn)
    m_scalar = scatter(mass, conn, conn, (nn, nn))
    # DOF 3*node + i: the vector mass is the scalar (node) mass times the 3x3 identity.
    M = sp.kron(m_scalar, sp.identity(3, format="csr"), format="csr")
    return GlobalMatrices(
        mass=M,
        k_uu=scatter(k_uu, udof, udof, (3 * nn, 3 * nn)),
        k_uphi=scatter(k_uphi, udof, conn, (3 * nn, nn)),
        k_phiphi=scatter(k_pp, conn, conn, (nn, nn)),
        volume=float(volume.sum()),
        total_mass=float((volume * rho[lay]).sum()),
    )
