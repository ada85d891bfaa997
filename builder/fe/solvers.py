"""Sparse factorisations and the symmetric shift-invert eigen-solve, shared by every step.

Every solve with K, K + K_A or its transpose goes through one ``Factorization``, made
once per matrix and reused for all right-hand sides (the reduction's right and left
Arnoldi runs, the static correction and the roll's twist per volt share one LU of
K + K_A).  Backends:

* ``"pardiso"``: Intel MKL PARDISO through pypardiso (optional, ``pip install
  ".[fast]"``; wheels for x86_64 Linux and Windows).  Supernodal, METIS nested
  dissection, both cores.  Symmetric matrices are passed as their upper triangle
  (matrix type 2, real SPD; PARDISO's symmetric types read the upper triangle only and a
  full matrix crashed pypardiso), nonsymmetric ones as CSR (type 11); A^T x = b is a
  transposed solve of the same factors (iparm(12) = 2).
* ``"superlu"``: scipy's SuperLU, always available.  scipy's default (COLAMD column
  ordering with partial pivoting) ignores the symmetric structure of FE matrices; here a
  matrix with symmetric structure is factorised with the minimum-degree ordering of
  A^T + A and diagonal pivots (SymmetricMode; threshold 0 for SPD matrices, 0.01 for
  K + K_A, which is diagonally dominant enough that no off-diagonal pivot is needed in
  practice).  Measured in benchmarks/eigen_solve.py against scipy's default.
* ``"scipy"``: scipy's defaults (``splu(A)``: COLAMD, partial pivoting), the path before
  this module; kept for the benchmarks' comparison (benchmarks/build_time.py).

``"auto"`` (the default) is pardiso for matrices of at least PARDISO_MIN_UNKNOWNS
unknowns when pypardiso imports and loads MKL, else superlu (below that size SuperLU is
as fast here: 32,400 unknowns, 50 ms a solve either way); the environment variable
SMARTWING_SPARSE_SOLVER = auto | pardiso | superlu | scipy overrides it (a bad value, or
pardiso without MKL, is a SolverUnavailable error that the command line reports in one
line).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SmartwingError

BACKENDS = ("auto", "pardiso", "superlu", "scipy")
ENV = "SMARTWING_SPARSE_SOLVER"
PARDISO_MIN_UNKNOWNS = 50000


class SolverUnavailable(SmartwingError, ValueError):
    """The requested sparse backend is unknown or cannot be used on this machine."""


def _pardiso_module():
    try:
        import glob
        import sys

        import pypardiso
        # Without $PYPARDISO_MKL_RT, pypardiso searches all of sys.prefix recursively for
        # mkl_rt on every solver instance (about 1 s here); the mkl wheel puts it in
        # lib/ (Linux) or Library/bin/ (Windows)
        if "PYPARDISO_MKL_RT" not in os.environ:
            found = sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*"))
                           + glob.glob(os.path.join(sys.prefix, "Library", "bin", "mkl_rt*.dll")))
            if found:
                os.environ["PYPARDISO_MKL_RT"] = found[0]
        pypardiso.PyPardisoSolver()              # loads mkl_rt: raises when MKL is missing
        return pypardiso
    except Exception:                        # ImportError, OSError (no mkl_rt), ...
        return None


_PARDISO = None
_PARDISO_CHECKED = False


def available_backend(backend: str | None = None, n: int | None = None) -> str:
    """The backend that ``backend`` (None: $SMARTWING_SPARSE_SOLVER or "auto") resolves to
    for a matrix of n unknowns (None: any size)."""
    global _PARDISO, _PARDISO_CHECKED
    name = backend if backend is not None else os.environ.get(ENV, "auto")
    if name not in BACKENDS:
        raise SolverUnavailable(f"sparse solver backend: {name!r} given, one of {list(BACKENDS)} allowed"
                                + (f" (from ${ENV})" if backend is None else ""))
    if name in ("superlu", "scipy"):
        return name
    if name == "auto" and n is not None and n < PARDISO_MIN_UNKNOWNS:
        return "superlu"
    if not _PARDISO_CHECKED:
        _PARDISO, _PARDISO_CHECKED = _pardiso_module(), True
    if _PARDISO is None:
        if name == "pardiso":
            raise SolverUnavailable('sparse solver backend "pardiso": pypardiso with MKL is not installed '
                                    '(pip install ".[fast]", x86_64 Linux or Windows); "superlu" always works')
        return "superlu"
    return "pardiso"


@dataclass
class Factorization:
    """A factorised square sparse matrix A (n x n): ``solve(b)`` = A^-1 b and
    ``solve(b, transpose=True)`` = A^-T b for b of shape (n,) or (n, k).

    backend : "pardiso", "superlu" or "scipy";  seconds : wall time of the factorisation [s]
    dtype   : float or complex (the matrix's)
    fill    : nonzeros of the factors (L + U; PARDISO: its own count)
    """

    n: int
    backend: str
    symmetric: bool
    seconds: float
    fill: int
    _solve: object
    _release: object = None
    dtype: type = float

    def solve(self, b, transpose: bool = False) -> np.ndarray:
        b = np.asarray(b)
        b = b.astype(np.result_type(b.dtype, self.dtype), copy=False)
        if b.shape[0] != self.n:
            raise ValueError(f"b: {b.shape[0]} rows given, {self.n} required")
        return self._solve(b, transpose and not self.symmetric)

    def operator(self, transpose: bool = False) -> spla.LinearOperator:
        """A^-1 (or A^-T) as a LinearOperator (ARPACK's OPinv)."""
        return spla.LinearOperator((self.n, self.n), matvec=lambda x: self.solve(x, transpose), dtype=self.dtype)

    def release(self) -> None:
        """Free the factors now (PARDISO holds them outside Python's memory)."""
        if self._release is not None:
            self._release()
            self._release = None

    def __del__(self):
        try:
            self.release()
        except Exception:
            pass


def _pardiso_factor(A: sp.spmatrix, symmetric: bool) -> Factorization:
    import ctypes
    pyp = _PARDISO
    solver = pyp.PyPardisoSolver(mtype=2 if symmetric else 11)
    M = (sp.triu(A, format="csr") if symmetric else A.tocsr()).astype(float)
    M.sort_indices()
    M.sum_duplicates()
    # iparm (1-based as in the MKL manual): 1 = 1 custom values; 2 = 2 METIS nested
    # dissection; 8 = 0 no iterative refinement (the factors are used as an exact
    # inverse inside Arnoldi); 10 = 13 pivot perturbation 1e-13 (type 11); 11, 13 = 1
    # scaling and weighted matching (type 11); 18 = -1 report the factors' nonzeros;
    # 35 = 1 zero-based indices (no copy of the index arrays per call).
    for i, v in {1: 1, 2: 2, 8: 0, 10: 13 if not symmetric else 8, 11: 0 if symmetric else 1,
                 13: 0 if symmetric else 1, 18: -1, 35: 1}.items():
        solver.set_iparm(i, v)
    ia, ja = M.indptr.astype(np.int32), M.indices.astype(np.int32)
    c_int = ctypes.c_int32
    ip, dp = ctypes.POINTER(c_int), ctypes.POINTER(ctypes.c_double)

    def call(phase: int, b: np.ndarray) -> np.ndarray:
        b = np.asfortranarray(b)
        x = np.zeros_like(b)
        err = c_int(0)
        solver._mkl_pardiso(solver.pt.ctypes.data_as(ctypes.POINTER(solver._pt_type[0])), ctypes.byref(c_int(1)),
                            ctypes.byref(c_int(1)), ctypes.byref(c_int(solver.mtype)), ctypes.byref(c_int(phase)),
                            ctypes.byref(c_int(M.shape[0])), M.data.ctypes.data_as(dp), ia.ctypes.data_as(ip),
                            ja.ctypes.data_as(ip), solver.perm.ctypes.data_as(ip),
                            ctypes.byref(c_int(1 if b.ndim == 1 else b.shape[1])),
                            solver.iparm.ctypes.data_as(ip), ctypes.byref(c_int(0)), b.ctypes.data_as(dp),
                            x.ctypes.data_as(dp), ctypes.byref(err))
        if err.value != 0:
            raise np.linalg.LinAlgError(f"PARDISO phase {phase} failed with error {err.value}"
                                        + (" (matrix singular or not positive definite)" if err.value == -4 else ""))
        return x

    t = time.perf_counter()
    call(12, np.zeros((M.shape[0], 1)))
    seconds = time.perf_counter() - t

    def solve(b, transpose):
        # CSR input: iparm(12) = 0 solves A x = b, 2 solves A^T x = b
        solver.set_iparm(12, 2 if transpose else 0)
        return call(33, b)

    def release():
        call(-1, np.zeros((M.shape[0], 1)))
    return Factorization(M.shape[0], "pardiso", symmetric, seconds, int(solver.iparm[17]), solve, release)


def _superlu_factor(A: sp.spmatrix, symmetric: bool, defaults: bool = False) -> Factorization:
    t = time.perf_counter()
    A = sp.csc_matrix(A, dtype=complex if np.iscomplexobj(A.data) else float)
    lu = spla.splu(A) if defaults else spla.splu(A, permc_spec="MMD_AT_PLUS_A",
                                                 diag_pivot_thresh=0.0 if symmetric else 0.01,
                                                 options={"SymmetricMode": True})
    seconds = time.perf_counter() - t

    def solve(b, transpose):
        return lu.solve(b, trans="T" if transpose else "N")
    return Factorization(A.shape[0], "scipy" if defaults else "superlu", symmetric, seconds,
                         int(lu.L.nnz + lu.U.nnz), solve, dtype=A.dtype.type)


def factorize(A, symmetric: bool = False, backend: str | None = None, label: str | None = None,
              progress=None) -> Factorization:
    """Factorise the square sparse matrix A (real, or complex: SuperLU) once for many solves.

    symmetric : A is symmetric positive definite (K, M): only its upper triangle is used
    backend   : "auto" | "pardiso" | "superlu" | "scipy" (None: $SMARTWING_SPARSE_SOLVER or "auto")
    progress  : callable(message) told before and after a factorisation of more than
                20,000 unknowns (label names the matrix)
    """
    if not sp.issparse(A) or A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: a square sparse matrix required, {type(A).__name__} of shape "
                         f"{getattr(A, 'shape', None)} given")
    name = available_backend(backend, A.shape[0])
    if name == "pardiso" and np.iscomplexobj(A.data):
        name = "superlu"                    # complex matrices (frequency responses): SuperLU
    loud = progress is not None and A.shape[0] > 20000
    if loud:
        progress(f"factorising {label or 'matrix'} ({A.shape[0]} unknowns, {A.nnz} nonzeros, {name}) ...")
    f = (_pardiso_factor(A, symmetric) if name == "pardiso" else
         _superlu_factor(A, symmetric, defaults=name == "scipy"))
    if loud:
        progress(f"factorised {label or 'matrix'} in {f.seconds:.2f} s ({f.fill / 1e6:.1f} M nonzeros in the factors)")
    return f


DENSE_MODES_LIMIT = 600
"""Up to this many unknowns lowest_modes uses dense LAPACK (eigh)."""


def _dense(A) -> np.ndarray:
    return A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)


def lowest_modes(K, M, k: int, backend: str | None = None, factor: Factorization | None = None,
                 progress=None, vectors: bool = True):
    """The k lowest eigenpairs of K phi = omega^2 M phi (K, M symmetric positive definite):
    shift-invert Lanczos about 0 (ARPACK) on one factorisation of K; dense LAPACK for
    models of up to DENSE_MODES_LIMIT unknowns or k above a third of them.

    Returns (omega^2 (k,) ascending [rad^2/s^2], Phi (n, k) M-orthonormal) or only
    omega^2 with vectors=False.  A fixed start vector makes the result reproducible.
    """
    n = K.shape[0]
    if not (1 <= k <= n - 2):
        raise ValueError(f"k: {k} given, an integer in [1, {n - 2}] allowed (modes of a {n}-DOF model)")
    if n <= DENSE_MODES_LIMIT or k > n // 3:
        # small models, or most of the spectrum: dense LAPACK (ARPACK needs k well below n)
        import scipy.linalg as sla
        lam, phi = sla.eigh(_dense(K), _dense(M), subset_by_index=[0, k - 1])
        return (lam, phi) if vectors else lam
    f = factor if factor is not None else factorize(K, symmetric=True, backend=backend, label="K", progress=progress)
    t = time.perf_counter()
    out = spla.eigsh(K, k, sp.csr_matrix(M), sigma=0.0, which="LM", OPinv=f.operator(),
                     v0=np.ones(n), return_eigenvectors=vectors, ncv=min(n - 1, max(2 * k + 1, 20)))
    if progress is not None and n > 20000:
        progress(f"{k} lowest modes in {time.perf_counter() - t:.2f} s")
    if not vectors:
        return np.sort(out)
    lam, phi = out
    order = np.argsort(lam)
    return lam[order], phi[:, order]
