"""Global assembly: element kernels over all elements, one sparse scatter per matrix.

Global DOF numbering (before boundary conditions): displacement DOF ``3 * node + i``
(i = 0, 1, 2 for u, v, w), potential DOF ``node``.  Elements are processed in chunks so
that the per-quadrature-point arrays stay within a fixed memory budget; the element
matrices are summed into the global matrices chunk by chunk: the node-pair sparsity
pattern is found once (one sort of all element node pairs) and every matrix adds its
element blocks into that pattern's data (the 3x3 displacement blocks as BSR), which is
converted to CSR once at the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .element import element_matrices
from .mesh import Mesh

DEFAULT_CHUNK = 1024
"""Elements per kernel call: temporaries of ~10 MB stay in cache and in the allocator's
heap (measured 2-3x faster than 8192 on this 2-core machine)."""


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


@dataclass(frozen=True)
class NodePairPattern:
    """Sparsity of the node graph and where each element node pair lands in it.

    indptr, indices : CSR structure over nodes (sorted column indices), nnz entries
    slot            : (ne, 8, 8) position of element node pair (a, b) in the CSR data
    """

    indptr: np.ndarray
    indices: np.ndarray
    slot: np.ndarray
    n_nodes: int

    @property
    def nnz(self) -> int:
        return self.indices.size


def node_pair_pattern(elements: np.ndarray, n_nodes: int) -> NodePairPattern:
    """One sort of all element node pairs; every matrix of the mesh reuses it."""
    conn = elements.astype(np.int64)
    keys = (conn[:, :, None] * n_nodes + conn[:, None, :]).ravel()
    uniq, slot = np.unique(keys, return_inverse=True)
    rows = uniq // n_nodes
    indptr = np.zeros(n_nodes + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n_nodes), out=indptr[1:])
    idx = np.int32 if 3 * n_nodes < 2**31 and 9 * uniq.size < 2**31 else np.int64
    return NodePairPattern(indptr.astype(idx), (uniq % n_nodes).astype(idx),
                           slot.reshape(conn.shape[0], 8, 8).astype(idx), n_nodes)


class BlockSum:
    """Accumulates element blocks (n, 8, 8, r, s) of successive element chunks into the
    BSR data of a node pattern (one ``np.add.at`` per chunk, which sums repeated node
    pairs), so that no array of all element matrices is ever held."""

    def __init__(self, pattern: NodePairPattern, r: int, s: int):
        self.pattern, self.r, self.s = pattern, r, s
        self.data = np.zeros(pattern.nnz * r * s)
        self._offsets = np.arange(r * s)

    def add(self, first: int, blocks: np.ndarray) -> None:
        n = blocks.shape[0]
        slots = self.pattern.slot[first:first + n].reshape(-1, 1).astype(np.int64)
        ids = (slots * (self.r * self.s) + self._offsets).ravel() if self.r * self.s > 1 else slots.ravel()
        np.add.at(self.data, ids, blocks.reshape(-1))

    def to_csr(self) -> sp.csr_matrix:
        """The summed matrix (r n, s n) in DOF order r*node + i, s*node + j, as CSR."""
        p, r, s = self.pattern, self.r, self.s
        n = p.n_nodes
        if r * s == 1:
            return sp.csr_matrix((self.data, p.indices, p.indptr), shape=(n, n))
        return sp.bsr_matrix((self.data.reshape(-1, r, s), p.indices, p.indptr), shape=(r * n, s * n)).tocsr()


def scatter_blocks(pattern: NodePairPattern, blocks: np.ndarray) -> sp.csr_matrix:
    """Sum element blocks (ne, 8, 8, r, s) of all elements at once (see BlockSum)."""
    acc = BlockSum(pattern, *blocks.shape[3:])
    acc.add(0, blocks)
    return acc.to_csr()


def expand_identity(scalar: sp.csr_matrix, dim: int = 3) -> sp.csr_matrix:
    """scalar (x) I_dim in DOF order dim*node + i, built directly as CSR (= sp.kron(scalar, I)).

    Entry p of node row a (deg(a) entries from indptr[a]) goes to DOF row dim*a + i at
    position p + (dim - 1) indptr[a] + i deg(a), column dim*indices[p] + i.
    """
    n = scalar.shape[0]
    indptr = scalar.indptr.astype(np.int64)
    deg = np.diff(indptr)
    row_of = np.repeat(np.arange(n), deg)
    base = np.arange(indptr[-1]) + (dim - 1) * indptr[row_of]
    data = np.empty(dim * indptr[-1])
    indices = np.empty(dim * indptr[-1], dtype=scalar.indices.dtype)
    for i in range(dim):
        pos = base + i * deg[row_of]
        data[pos] = scalar.data
        indices[pos] = dim * scalar.indices + i
    new_indptr = np.concatenate([[0], np.cumsum(np.repeat(deg, dim))]).astype(scalar.indptr.dtype)
    return sp.csr_matrix((data, indices, new_indptr), shape=(dim * n, dim * n))


def assemble(mesh: Mesh, c: np.ndarray, e: np.ndarray, eps: np.ndarray, rho: np.ndarray,
             formulation: str = "incompatible", chunk: int = DEFAULT_CHUNK,
             progress=None) -> GlobalMatrices:
    """Assemble M, K_uu, K_uphi, K_phiphi of ``mesh``.

    c, e, eps, rho : per-layer tables (materials.layer_tables), indexed by mesh.element_layer
    progress       : optional callable(done, total) called after each chunk
    """
    ne, nn = mesh.n_elements, mesh.n_nodes
    pattern = node_pair_pattern(mesh.elements, nn)
    acc_mass, acc_uu, acc_up, acc_pp = (BlockSum(pattern, r, s) for r, s in ((1, 1), (3, 3), (3, 1), (1, 1)))
    volume = np.empty(ne)
    lay = mesh.element_layer
    for first in range(0, ne, chunk):
        sl = slice(first, min(first + chunk, ne))
        em = element_matrices(mesh.nodes[mesh.elements[sl]], lay[sl], c, e, eps, rho, formulation)
        acc_mass.add(first, em.mass)
        acc_uu.add(first, em.k_uu)
        acc_up.add(first, em.k_uphi)
        acc_pp.add(first, em.k_phiphi)
        volume[sl] = em.volume
        if progress is not None:
            progress(sl.stop, ne)
    # DOF 3*node + i: the vector mass is the scalar (node) mass times the 3x3 identity.
    return GlobalMatrices(
        mass=expand_identity(acc_mass.to_csr(), 3),
        k_uu=acc_uu.to_csr(),
        k_uphi=acc_up.to_csr(),
        k_phiphi=acc_pp.to_csr(),
        volume=float(volume.sum()),
        total_mass=float((volume * rho[lay]).sum()),
    )
