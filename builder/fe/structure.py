"""Electrodes, the clamped root and the electromechanical condensation (paper Eq 40, ERRATA 9).

An electrode is a set of nodes held at one potential: an actuator input is one voltage
per (non-grounded) electrode, grounded electrodes are at 0 V.  The remaining potential
DOF (index i) carry no free charge (Q_i = 0) and are condensed statically.  With the
clamped displacement DOF removed (free set f) and the electrode potentials
phi_e = P V (P the 0/1 node-to-electrode incidence)::

    phi_i = K_ii^-1 (K_ufi^T u - K_ie P V)                       (K_ii = K_phiphi,ii)
    M u'' + K u = B_V V
    K   = K_uu,ff + K_ufi K_ii^-1 K_ufi^T                        (open-circuit stiffening)
    B_V = -(K_ufe - K_ufi K_ii^-1 K_ie) P                        [N/V]

which is the paper's Eq 65, M q'' + K_q q = -K_qphi phi, with the condensation made
explicit.  A group of internal potential nodes that is coupled to no electrode (a
floating dielectric, e.g. a passive plate with no electrodes) has an arbitrary constant
potential that does no work; one node of each such group is held at 0 V, which is exact.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from .assembly import GlobalMatrices, assemble
from ..config import WingConfig
from ..errors import ModelError
from .materials import layer_tables
from .mesh import Mesh, build_mesh, check_memory

LARGE_SCHUR_DOF = 20000
"""Above this many displacement DOF coupled to condensed potentials, warn (dense block)."""


@dataclass(frozen=True)
class StructuralModel:
    """The clamped, electromechanically condensed structure in its free displacement DOF.

    mass                 : (nf, nf) CSR consistent mass [kg]
    stiffness            : (nf, nf) CSR stiffness, internal potentials condensed [N/m]
    stiffness_mechanical : (nf, nf) CSR stiffness at constant (zero) potential [N/m]
    voltage_input        : (nf, ne) dense, nodal forces per electrode volt, F = B_V V [N/V]
    free_dofs            : (nf,) global displacement DOF (3 * node + i) of each free DOF
    dof_index            : (n_nodes, 3) free index of (node, component), -1 where clamped
    electrode_names      : (ne,) names of the input electrodes, column order of voltage_input
    electrode_nodes      : name -> node indices, for every electrode (grounded ones too)
    internal_nodes       : (ni,) nodes whose potential is condensed
    potential_from_displacement : (ni, nf) CSR, phi_i = this @ u + potential_from_voltage @ V [V/m]
    potential_from_voltage      : (ni, ne) dense [V/V]
    mesh                 : the Mesh the matrices were assembled on
    global_matrices      : the unconstrained assembled matrices
    formulation          : brick formulation used ('incompatible' or 'trilinear')
    """

    mass: sp.csr_matrix
    stiffness: sp.csr_matrix
    stiffness_mechanical: sp.csr_matrix
    voltage_input: np.ndarray
    free_dofs: np.ndarray
    dof_index: np.ndarray
    electrode_names: tuple[str, ...]
    electrode_nodes: dict[str, np.ndarray]
    internal_nodes: np.ndarray
    potential_from_displacement: sp.csr_matrix
    potential_from_voltage: np.ndarray
    mesh: Mesh
    global_matrices: GlobalMatrices
    formulation: str

    def __post_init__(self):
        for a in (self.voltage_input, self.free_dofs, self.dof_index, self.internal_nodes,
                  self.potential_from_voltage):
            a.setflags(write=False)

    @property
    def n_free(self) -> int:
        return self.free_dofs.size

    def static_displacement(self, voltages) -> np.ndarray:
        """Free-DOF displacements [m] under electrode voltages V (ne,) [V]: K u = B_V V."""
        v = np.asarray(voltages, dtype=float).reshape(-1)
        if v.size != len(self.electrode_names):
            raise ValueError(f"voltages: {v.size} given, {len(self.electrode_names)} electrodes "
                             f"{list(self.electrode_names)} require one each")
        return spla.spsolve(self.stiffness.tocsc(), self.voltage_input @ v)

    def nodal(self, u_free: np.ndarray) -> np.ndarray:
        """(n_nodes, 3) nodal displacements [m] from free-DOF values (0 at clamped DOF)."""
        out = np.zeros(self.dof_index.size)
        out[self.free_dofs] = u_free
        return out.reshape(-1, 3)


def _floating_pins(k_ii: sp.csr_matrix, k_ie: sp.csr_matrix) -> np.ndarray:
    """Local indices (in the internal set) of one node per group coupled to no electrode."""
    if k_ii.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    n_comp, labels = csgraph.connected_components(k_ii, directed=False)
    anchored = np.zeros(n_comp, dtype=bool)
    coupled = np.asarray(abs(k_ie).sum(axis=1)).ravel() > 0
    anchored[np.unique(labels[coupled])] = True
    pins = [np.flatnonzero(labels == comp)[0] for comp in np.flatnonzero(~anchored)]
    return np.asarray(pins, dtype=np.int64)


def condense(cfg: WingConfig, mesh: Mesh, gm: GlobalMatrices, formulation: str,
             fixed: np.ndarray | None = None) -> StructuralModel:
    """Apply the clamp and the electrodes to assembled matrices and condense the potentials.

    fixed : optional (n_nodes, 3) bool mask of fixed displacement DOF replacing the
            configuration's root clamp (validation cases with other supports use it)
    """
    nn = mesh.n_nodes
    if fixed is None:
        clamped = np.zeros((nn, 3), dtype=bool)
        clamped[mesh.node_sets["root"]] = True
    else:
        clamped = np.asarray(fixed, dtype=bool)
        if clamped.shape != (nn, 3):
            raise ValueError(f"fixed: shape {clamped.shape} given, ({nn}, 3) required")
    if not clamped.any():
        raise ModelError("the mesh has no clamped node: the structure is free and K is singular")
    dof_index = np.full((nn, 3), -1, dtype=np.int64)
    free_dofs = np.flatnonzero(~clamped.ravel())
    dof_index.ravel()[free_dofs] = np.arange(free_dofs.size)

    names = tuple(e.name for e in cfg.input_electrodes)
    electrode_nodes = {e.name: mesh.node_sets[f"electrode:{e.name}"] for e in cfg.electrodes}
    prescribed = np.zeros(nn, dtype=bool)
    for nodes in electrode_nodes.values():
        prescribed[nodes] = True
    # Incidence of prescribed nodes on input electrodes (grounded: all-zero rows).
    pres_nodes = np.flatnonzero(prescribed)
    pos = np.full(nn, -1)
    pos[pres_nodes] = np.arange(pres_nodes.size)
    P = np.zeros((pres_nodes.size, len(names)))
    for j, name in enumerate(names):
        P[pos[electrode_nodes[name]], j] = 1.0

    internal = np.flatnonzero(~prescribed)
    k_pp = gm.k_phiphi.tocsr()
    k_ii = k_pp[internal][:, internal]
    k_ie = k_pp[internal][:, pres_nodes]
    pins = _floating_pins(k_ii, k_ie)
    if pins.size:
        keep = np.setdiff1d(np.arange(internal.size), pins)
        internal = internal[keep]
        k_ii = k_ii[keep][:, keep]
        k_ie = k_ie[keep]

    k_uu_ff = gm.k_uu[free_dofs][:, free_dofs].tocsr()
    k_up = gm.k_uphi.tocsr()[free_dofs]
    k_up.eliminate_zeros()  # passive material: exact zeros must not make the Schur block dense
    k_ufi = k_up[:, internal].tocsc()
    k_ufe = k_up[:, pres_nodes]
    nf, ni = free_dofs.size, internal.size

    if ni:
        lu = spla.splu(k_ii.tocsc())
        x_ie = lu.solve(np.asarray((k_ie @ P), dtype=float).reshape(ni, len(names)))   # K_ii^-1 K_ie P
        cols = np.flatnonzero(np.diff(k_ufi.T.tocsc().indptr) > 0)                  # DOF coupled to phi_i
        if cols.size > LARGE_SCHUR_DOF:
            warnings.warn(f"condensing {ni} potential DOF couples {cols.size} displacement DOF densely; "
                          "electrode more surfaces to keep the stiffness sparse", stacklevel=2)
        kT = k_ufi.T.tocsc()[:, cols].toarray()                                     # (ni, nc)
        y = lu.solve(kT) if cols.size else np.zeros((ni, 0))                        # K_ii^-1 K_ufi^T
        block = kT.T @ y                                                            # (nc, nc)
        rr, cc = np.meshgrid(cols, cols, indexing="ij")
        schur = sp.coo_matrix((block.ravel(), (rr.ravel(), cc.ravel())), shape=(nf, nf)).tocsr()
        stiffness = (k_uu_ff + schur).tocsr()
        b_v = -(k_ufe @ P - k_ufi @ x_ie)
        yr, yc = np.meshgrid(np.arange(ni), cols, indexing="ij")
        phi_u = sp.coo_matrix((y.ravel(), (yr.ravel(), yc.ravel())), shape=(ni, nf)).tocsr()
        phi_v = -x_ie
    else:
        stiffness = k_uu_ff
        b_v = -(k_ufe @ P)
        phi_u = sp.csr_matrix((0, nf))
        phi_v = np.zeros((0, len(names)))
    stiffness = (0.5 * (stiffness + stiffness.T)).tocsr()
    mass = gm.mass[free_dofs][:, free_dofs].tocsr()
    return StructuralModel(mass, stiffness, k_uu_ff, np.asarray(b_v, dtype=float).reshape(nf, len(names)),
                           free_dofs, dof_index, names, electrode_nodes, internal, phi_u,
                           np.asarray(phi_v, dtype=float), mesh, gm, formulation)


def build_structure(cfg: WingConfig, nodes: np.ndarray | None = None, progress=None,
                    fixed: np.ndarray | None = None) -> StructuralModel:
    """Mesh, assemble and condense a wing case.  ``nodes`` replaces the node coordinates
    (the deformed structure of a later step reuses the same topology); ``fixed`` replaces
    the root clamp (see condense).  The mesh's memory is estimated first (mesh.check_memory)."""
    check_memory(cfg)
    mesh = build_mesh(cfg)
    if nodes is not None:
        mesh = mesh.with_nodes(nodes)
    c, e, eps, rho = layer_tables(cfg)
    gm = assemble(mesh, c, e, eps, rho, cfg.mesh.element, progress=progress)
    return condense(cfg, mesh, gm, cfg.mesh.element, fixed)
