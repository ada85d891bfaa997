"""Panel flutter with piston theory on brick-modelled plates (helpers of the cases
panel_flutter_ss, panel_flutter_square, panel_flutter_cc).

Non-dimensional dynamic pressure lambda = 2 q a^3 / (beta D), one wetted face (the
paper's Eq 18, lambda_dim = 2 q / beta = lambda D / a^3 multiplies int N^T dN/dx dA),
aerodynamic damping off: the panel flutters when two eigenvalues omega^2 of
(K + lambda_dim K_A1) x = omega^2 M x coalesce and turn complex.

Supports are applied on the mid-plane (the stack has two elements through the thickness
so that a mid-plane node row exists): simply supported = w = 0 and the in-plane normal
displacement = 0 on the mid-plane edge nodes; clamped = u = v = w = 0 on every node of
the edge.  A 2-D plate strip (cylindrical bending) is a strip of one element across,
with v = 0 everywhere (plane strain, so D = E h^3 / (12 (1 - nu^2))) and the nodes of its
two long sides tied to each other (w independent of y).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from builder import config
from builder.aero.piston import piston_unit_matrices
from builder.fe.assembly import assemble
from builder.fe.materials import layer_tables
from builder.fe.mesh import build_mesh

from .common import passive_material

E, NU, RHO, A, H = 70e9, 0.3, 2700.0, 1.0, 0.01
D = E * H**3 / (12 * (1 - NU**2))


def plate_matrices(nx: int, ny: int, width: float):
    """(mesh, K, M, K_A1) of an a x width plate, two elements through the thickness."""
    d = {"geometry": {"chord": A, "semi_span": width, "model": "half"},
         "mesh": {"chordwise": nx, "spanwise": ny, "element": "incompatible"},
         "layers": [{"name": "plate", "material": "iso", "thickness": H, "divisions": 2}],
         "materials": {"iso": passive_material(E, NU, RHO)}}
    cfg = config.from_dict(d)
    mesh = build_mesh(cfg)
    gm = assemble(mesh, *layer_tables(cfg), cfg.mesh.element)
    k1, _ = piston_unit_matrices(mesh)
    return mesh, gm.k_uu, gm.mass, k1


def reduction(mesh, support: str, strip: bool, width: float) -> sp.csr_matrix:
    """T (3n x n_r): global DOF = T @ reduced DOF, with the supports and the strip ties."""
    X = mesh.nodes
    n = mesh.n_nodes
    tol = 1e-9
    fixed = np.zeros((n, 3), bool)
    mid = np.abs(X[:, 2]) < tol * H
    xe = (np.abs(X[:, 0]) < tol) | (np.abs(X[:, 0] - A) < tol)
    ye = (np.abs(X[:, 1]) < tol) | (np.abs(X[:, 1] - width) < tol)
    if support == "clamped":
        fixed[xe] = True
    else:
        fixed[xe & mid, 0] = True
        fixed[xe & mid, 2] = True
        if not strip:
            fixed[ye & mid, 1] = True
            fixed[ye & mid, 2] = True
    master = np.arange(3 * n).reshape(n, 3)
    if strip:
        fixed[:, 1] = True                                   # plane strain: v = 0
        far = np.flatnonzero(np.abs(X[:, 1] - width) < tol)
        near = np.array([np.flatnonzero((np.abs(X[:, 0] - X[i, 0]) < tol) & (np.abs(X[:, 2] - X[i, 2]) < tol)
                                        & (np.abs(X[:, 1]) < tol))[0] for i in far])
        master[far] = master[near]
    keep = ~fixed.ravel()
    m = master.ravel()
    indep = np.unique(m[keep & (m == np.arange(3 * n))])
    col = np.full(3 * n, -1)
    col[indep] = np.arange(indep.size)
    rows = np.flatnonzero(keep)
    return sp.csr_matrix((np.ones(rows.size), (rows, col[m[rows]])), shape=(3 * n, indep.size))


class PanelProblem:
    """omega^2 of the supported panel as a function of the non-dimensional lambda."""

    def __init__(self, nx: int, ny: int, width: float, support: str, strip: bool):
        mesh, K, M, K1 = plate_matrices(nx, ny, width)
        T = reduction(mesh, support, strip, width)
        self.K = (T.T @ K @ T).tocsc()
        self.M = (T.T @ M @ T).tocsc()
        self.K1 = (T.T @ K1 @ T).tocsc()
        self.dense = self.K.shape[0] <= 300
        if self.dense:
            self.K, self.M, self.K1 = self.K.toarray(), self.M.toarray(), self.K1.toarray()

    def omega2(self, lam: float, k: int = 8) -> np.ndarray:
        """The k eigenvalues omega^2 [rad^2/s^2] of smallest modulus at lambda, sorted by |.|."""
        Kt = self.K + lam * D / A**3 * self.K1
        if self.dense:
            w = la.eigvals(Kt, self.M)
        else:
            w = spla.eigs(Kt, k=k, M=self.M, sigma=0.0, which="LM", return_eigenvectors=False)
        return w[np.argsort(np.abs(w))][:k]

    def fluttered(self, lam: float, k: int = 6) -> bool:
        w = self.omega2(lam, k)
        return bool(np.any(np.abs(w.imag) > 1e-7 * np.abs(w)))


def critical_lambda(problem: PanelProblem, start: float, step: float, rtol: float = 1e-3) -> float:
    """Smallest lambda at which the panel flutters: march from ``start`` by ``step`` to a
    bracket, then bisect to a relative width ``rtol``."""
    lo = start
    if problem.fluttered(lo):
        raise ArithmeticError(f"lambda = {lo:g} already flutters: start lower")
    hi = lo + step
    while not problem.fluttered(hi):
        lo, hi = hi, hi + step
        if hi > 1e5:
            raise ArithmeticError("no flutter found below lambda = 1e5")
    while hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if problem.fluttered(mid) else (mid, hi)
    return 0.5 * (lo + hi)


def run_panel_case(name: str, reference: float, tolerance: float, meshes: list, fast_mesh, full_mesh,
                   width: float, support: str, strip: bool, start: float, fast: bool):
    """Common body of the panel flutter cases: the pass mesh plus a convergence table."""
    from .common import CaseResult
    mesh = fast_mesh if fast else full_mesh
    value = critical_lambda(PanelProblem(*mesh, width, support, strip), start, 50.0)
    convergence = []
    for m in (meshes if not fast else [m for m in meshes if m[0] <= fast_mesh[0]]):
        lam = value if tuple(m) == tuple(mesh) else critical_lambda(PanelProblem(*m, width, support, strip),
                                                                      start, 50.0)
        convergence.append({"mesh": list(m), "lambda_cr": lam, "error": lam / reference - 1.0})
    err = abs(value / reference - 1.0)
    return CaseResult(name, f"critical lambda = 2 q a^3 / (beta D), incompatible brick, mesh {mesh} x 2 layers",
                      value, reference, tolerance, "-", err <= tolerance,
                      {"relative_error": err, "convergence": convergence})
