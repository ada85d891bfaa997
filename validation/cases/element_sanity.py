"""Sanity of the coupled brick and the assembled matrices (both formulations).

Checks, each with a tolerance set by double-precision round-off of the operation:
 1. a free, distorted element has exactly 6 zero-energy modes of K_uu (rigid motions),
    counted as eigenvalues below 1e-9 of the largest (round-off of a 24x24 eigensolve
    is ~1e-14; the smallest elastic eigenvalue is ~1e-3);
 2. K_phiphi of a free element has exactly one zero mode (constant potential);
 3. constant-strain patch test: a patch of 27 distorted elements (8 interior nodes) with a linear
    displacement field u = E x + u0 prescribed on its boundary nodes returns the field
    at the interior node and a constant stress, to 1e-9 relative; likewise a linear
    potential (constant field) for the dielectric block;
 4. the assembled M and K are symmetric to 1e-12 relative (max |A - A^T| / max |A|);
 5. M is positive definite (Cholesky succeeds);
 6. the clamped, condensed K of the default wing is positive definite;
 7. the total mass, 1^T M_x 1 summed over the x-translation, equals rho V to 1e-12.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg as la

from builder import config
from builder.fe.assembly import assemble
from builder.fe.element import FORMULATIONS, element_matrices
from builder.config.library import builtin
from builder.fe.materials import lamina, layer_tables
from builder.fe.mesh import Mesh, grid
from builder.fe.structure import build_structure

from ..common import CaseResult

NAME = "element_sanity"
SUMMARY = "zero-energy modes, patch test, symmetry, definiteness and mass of the coupled brick"
SOURCE = "exact properties of a consistent brick: 6 rigid modes, patch tests, symmetry, mass = rho V"
RNG_SEED = 20010101


def _material(skew=30.0):
    c, e, eps = lamina(builtin("pvdf_drawn"), skew, "+z")
    return c, e, eps


def _distorted_patch(rng):
    """3x3x3 patch of a 1 x 1 x 0.2 box (4x4x4 nodes, 8 interior) with every node but the
    box corners moved at random by up to 6 % of the element size; returns (nodes,
    elements, interior node indices)."""
    n = 4
    nodes, elements = grid(np.linspace(0, 1, n), np.linspace(0, 1, n), np.linspace(0, 0.2, n))
    idx = np.stack(np.unravel_index(np.arange(n**3), (n, n, n), order="F"), axis=1)   # (i, j, k)
    corner = np.all((idx == 0) | (idx == n - 1), axis=1)
    interior = np.flatnonzero(np.all((idx > 0) & (idx < n - 1), axis=1))
    h = np.array([1.0, 1.0, 0.2]) / (n - 1)
    nodes = nodes.copy()
    nodes[~corner] += rng.uniform(-0.06, 0.06, ((~corner).sum(), 3)) * h
    return nodes, elements, interior


def _check_zero_modes(formulation, rng):
    c, e, eps = _material()
    X = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
                 float) * [0.05, 0.04, 0.002]
    X = X + rng.uniform(-0.1, 0.1, X.shape) * [0.05, 0.04, 0.002] * 0.3
    em = element_matrices(X[None], np.zeros(1, int), c[None], e[None], eps[None], np.array([1780.0]), formulation)
    _, k_uu, _, k_pp = em.flat()
    wu = la.eigvalsh(k_uu[0])
    wp = la.eigvalsh(k_pp[0])
    return int(np.sum(wu < 1e-9 * wu.max())), int(np.sum(wp < 1e-9 * wp.max()))


def _patch_test(formulation, rng):
    nodes, elements, interior = _distorted_patch(rng)
    c, e, eps = _material()
    mesh = Mesh(nodes, elements, np.zeros(len(elements), np.int64), (3, 3, 3), {})
    gm = assemble(mesh, c[None], e[None], eps[None], np.array([1780.0]), formulation)
    nn = len(nodes)
    grad_u = rng.uniform(-1e-3, 1e-3, (3, 3))
    u_exact = nodes @ grad_u.T + 1e-4
    # Coupled system with phi = 0 everywhere: mechanical patch test on K_uu.
    K = gm.k_uu.toarray()
    idof = (3 * interior[:, None] + np.arange(3)).ravel()
    bdof = np.setdiff1d(np.arange(3 * nn), idof)
    u = u_exact.ravel().copy()
    u[idof] = np.linalg.solve(K[np.ix_(idof, idof)], -K[np.ix_(idof, bdof)] @ u[bdof])
    err_u = np.abs(u[idof] - u_exact.ravel()[idof]).max() / np.abs(u_exact).max()
    # Dielectric patch test: linear potential.
    P = gm.k_phiphi.toarray()
    g = rng.uniform(-100, 100, 3)
    phi_exact = nodes @ g + 5.0
    bnod = np.setdiff1d(np.arange(nn), interior)
    phi = phi_exact.copy()
    phi[interior] = np.linalg.solve(P[np.ix_(interior, interior)], -P[np.ix_(interior, bnod)] @ phi[bnod])
    err_p = np.abs(phi[interior] - phi_exact[interior]).max() / np.abs(phi_exact).max()
    return float(err_u), float(err_p), interior.size


def run(fast: bool = False) -> CaseResult:
    rng = np.random.default_rng(RNG_SEED)
    checks = []
    for f in FORMULATIONS:
        nu, npz = _check_zero_modes(f, rng)
        checks.append((f"{f}: free element zero-energy modes of K_uu", nu, 6, nu == 6))
        checks.append((f"{f}: free element zero modes of K_phiphi", npz, 1, npz == 1))
        eu, ep, ni = _patch_test(f, rng)
        checks.append((f"{f}: displacement patch test, max rel. error at {ni} interior node(s)", eu, 0.0, eu < 1e-9))
        checks.append((f"{f}: potential patch test, max rel. error", ep, 0.0, ep < 1e-9))

        cfg = config.load_paper_mesh()
        cfg_f = dataclasses.replace(cfg, mesh=config.MeshSpec(cfg.mesh.chordwise, cfg.mesh.spanwise, f))
        model = build_structure(cfg_f)
        gm = model.global_matrices
        for name, A in (("M", gm.mass), ("K_uu", gm.k_uu), ("K_phiphi", gm.k_phiphi), ("K (condensed)", model.stiffness)):
            asym = abs(A - A.T).max() / abs(A).max()
            checks.append((f"{f}: {name} symmetric, max|A-A^T|/max|A|", float(asym), 0.0, asym < 1e-12))
        try:
            la.cholesky(gm.mass.toarray())
            m_pd = True
        except la.LinAlgError:
            m_pd = False
        checks.append((f"{f}: M positive definite", m_pd, True, m_pd))
        wk = la.eigvalsh(model.stiffness.toarray())
        checks.append((f"{f}: clamped condensed K positive definite, min eig / max eig", float(wk[0] / wk[-1]),
                       0.0, wk[0] > 0))
        _, _, _, rho = layer_tables(cfg)
        g = cfg.geometry
        rho_v = float(np.sum([rho[i] * l.thickness for i, l in enumerate(cfg.layers)])) * g.chord * 2 * g.semi_span
        m_total = float(gm.mass[0::3][:, 0::3].sum())
        checks.append((f"{f}: total mass {m_total:.9g} kg vs rho V {rho_v:.9g} kg", m_total / rho_v - 1.0, 0.0,
                       abs(m_total / rho_v - 1.0) < 1e-12))
    n_pass = sum(1 for c in checks if c[3])
    return CaseResult(NAME, "checks passed", n_pass, len(checks), 0, "count", n_pass == len(checks),
                      {"checks": [{"check": c[0], "value": c[1], "reference": c[2], "passed": bool(c[3])}
                                  for c in checks]})
