"""Reduction to real nonorthogonal modal coordinates (paper Section V, ERRATA 12).

The undamped aeroelastic operator M^-1 (K + K_A) (Eq 97) is not symmetric: its
eigenvectors are not orthogonal and, past the flutter coalescence, come in complex
pairs.  The n_r lowest right eigenvectors T ((K + K_A) t = lambda M t) and left ones L
((K + K_A)^T l = lambda M l) come from shift-invert Arnoldi about 0 (ARPACK; the few hundred
of the truth-plant ladder from the block Arnoldi of builder.fe.block_arnoldi); a complex pair
lambda = alpha +- i beta, t = t_r +- i t_i is replaced by the real pair (t_r, t_i), which
spans the same invariant subspace and gives a 2 x 2 block [[alpha, beta], [-beta, alpha]]
in Lambda.  The left basis is then normalised so that L^T M T = I (biorthogonal pair,
which also sorts out degenerate eigenvalues, such as the identical modes of the two
halves of a root-clamped whole wing), and with q = T chi (Eq 93) the projected model is

    chi'' + C_chi chi' + Lambda chi = F_chi V,
    Lambda = L^T (K + K_A) T  (real block-diagonal),  C_chi = L^T (C_A + C_s) T,  F_chi = L^T B_V   (Eqs 94-98)

Optional static correction: the truncated modes' static response to the voltages,
R_s = (K + K_A)^-1 B_V - T Lambda^-1 F_chi, is kept as a feedthrough of the physical
displacements, q = T chi + R_s V, so that the static twist under voltage is exact.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse.linalg as spla

from ..aero.aeroelastic import AeroelasticModel
from ..config import ReductionSpec
from ..errors import ModelError
from ..fe.solvers import factorize

MAX_MODES = 1000
"""The most modal coordinates one reduction computes (the largest truth plant of the
default wing, every mode below 5 kHz, has about 480)."""
DEFAULT_MODES = ReductionSpec().n_modes
"""Real modal coordinates kept by default: the four lowest mode shapes of each half of
the whole wing (the flutter pair bending 1 + torsion 1 of both halves, and the next
pair), up to about 40 Hz in vacuo; see docs/model.md."""


@dataclass(frozen=True)
class ReducedModel:
    """The aeroelastic wing in n_r real modal coordinates chi (q = T chi [+ R_s V]).

    eigenvalues       : (n_r,) complex eigenvalues lambda of M^-1 (K + K_A) [rad^2/s^2],
                        one per real coordinate (a complex pair gives lambda, conj(lambda))
    stiffness         : (n_r, n_r) Lambda, real block-diagonal [1/s^2]
    damping           : (n_r, n_r) C_chi [1/s]
    input             : (n_r, ne) F_chi [1/(s^2 V)] (modal acceleration per volt)
    right, left       : (nf, n_r) T [m per unit chi], L with L^T M T = I
    static_residual   : (nf, ne) R_s [m/V] (zeros when the static correction is off)
    roll_a            : roll damping a [1/s]; roll_input : (ne,) b per electrode [rad/s^2/V]
    trim_voltage      : u* [V]; roll_pattern : (ne,); roll_rate : P_d [rad/s]
    electrode_names   : input electrodes
    """

    eigenvalues: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    input: np.ndarray
    right: np.ndarray
    left: np.ndarray
    static_residual: np.ndarray
    roll_a: float
    roll_input: np.ndarray
    trim_voltage: float
    roll_pattern: np.ndarray
    roll_rate: float
    electrode_names: tuple[str, ...]

    @property
    def n_modes(self) -> int:
        return self.stiffness.shape[0]

    def pair_start(self, i: int) -> int:
        """The first coordinate of the mode that coordinate i belongs to (i - 1 for the
        second coordinate of a complex pair, whose eigenvalues are lambda, conj(lambda))."""
        return i - 1 if i > 0 and self.eigenvalues[i].imag < 0 else i

    def leading(self, n: int) -> "ReducedModel":
        """The model of the first n coordinates, as modal_reduction(model, n) gives it: the
        design model inside a truth plant of more modes (same coordinates, so the truth
        plant's chi[1..n] are the design's).  Lambda is block-diagonal, so the modes
        left out add their static response T_o Lambda_o^-1 F_o to the static residual
        (when there is one).  ValueError if n cuts a complex pair."""
        N = self.n_modes
        if not 1 <= n <= N:
            raise ValueError(f"n: {n} given, an integer in [1, {N}] allowed")
        if n < N and self.eigenvalues[n - 1].imag > 0:
            raise ValueError(f"n: {n} cuts the complex pair of coordinates {n} and {n + 1} "
                             f"({self.frequencies_hz[n - 1]:.2f} Hz); use {n + 1}")
        resid = self.static_residual
        if n < N and np.any(resid):
            resid = resid + self.right[:, n:] @ np.linalg.solve(self.stiffness[n:, n:], self.input[n:])
        return replace(self, eigenvalues=self.eigenvalues[:n], stiffness=self.stiffness[:n, :n].copy(),
                       damping=self.damping[:n, :n].copy(), input=self.input[:n].copy(),
                       right=self.right[:, :n], left=self.left[:, :n], static_residual=resid)

    @property
    def frequencies_hz(self) -> np.ndarray:
        """(n_r,) |lambda|^(1/2) / (2 pi) [Hz] of each coordinate (a pair shares its value)."""
        return np.sqrt(np.abs(self.eigenvalues)) / (2 * np.pi)

    def state_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of x = [dP, chi, chi'], dP = P - P_d, input = voltage deviation dV [V]:
        dP' = -a dP + b . dV;  chi'' = -Lambda chi - C_chi chi' + F_chi dV."""
        n = self.n_modes
        A = np.zeros((1 + 2 * n, 1 + 2 * n))
        A[0, 0] = -self.roll_a
        A[1:1 + n, 1 + n:] = np.eye(n)
        A[1 + n:, 1:1 + n] = -self.stiffness
        A[1 + n:, 1 + n:] = -self.damping
        B = np.zeros((1 + 2 * n, len(self.electrode_names)))
        B[0] = self.roll_input
        B[1 + n:] = self.input
        return A, B

    def state_names(self) -> list[str]:
        n = self.n_modes
        return ["dP"] + [f"chi[{i + 1}]" for i in range(n)] + [f"chi_dot[{i + 1}]" for i in range(n)]

    def statespace(self):
        """python-control StateSpace with named inputs (electrode voltage deviations),
        states and outputs (all states)."""
        import control
        A, B = self.state_matrices()
        names = self.state_names()
        return control.ss(A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], B.shape[1])),
                          inputs=[f"dV_{e}" for e in self.electrode_names], states=names, outputs=names,
                          name="smartwing_reduced")


def _real_basis(lam: np.ndarray, vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real eigen-coordinates: real eigenvalues keep their vector; each complex pair
    (only the Im > 0 member is used) gives (Re t, Im t)."""
    lam_out, cols = [], []
    for k in np.argsort(np.abs(lam)):
        l, v = lam[k], vec[:, k]
        # Fix the arbitrary phase (and sign) of the eigenvector: largest entry real positive,
        # so that the modal coordinates are reproducible from run to run.
        big = v[np.argmax(np.abs(v))]
        v = v * (abs(big) / big)
        if abs(l.imag) <= 1e-9 * abs(l):
            lam_out.append(complex(l.real))
            cols.append(v.real if np.linalg.norm(v.real) >= np.linalg.norm(v.imag) else v.imag)
        elif l.imag > 0:
            lam_out += [l, l.conjugate()]
            cols += [v.real, v.imag]
    return np.asarray(lam_out), np.column_stack(cols)


def _fingerprint(model: AeroelasticModel) -> str:
    """A digest of everything a reduction reads from the model (its operators, voltage input
    and roll model), so that equal models share a cached reduction."""
    import hashlib
    d = hashlib.blake2b(digest_size=16)
    for M in (model.stiffness, model.stiffness_aero, model.mass, model.damping):
        M = M.tocsr()
        for a in (M.data, M.indices, M.indptr):
            d.update(np.ascontiguousarray(a).tobytes())
    d.update(np.ascontiguousarray(np.asarray(model.voltage_input, dtype=float)).tobytes())
    r = model.roll
    for v in (r.gain, r.inertia, r.damping_coefficient, r.trim_voltage, r.rate):
        d.update(np.asarray(v, dtype=float).tobytes())
    for a in (r.pattern, r.moment_operator, r.twist_per_volt_dofs, r.displacement_per_volt):
        d.update(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes())
    d.update(repr(tuple(model.electrode_names)).encode())
    return d.hexdigest()


_CACHE: dict = {}
_CACHE_SIZE = 4

DISK_CACHE_MIN_MODES = 100
"""Reductions of at least this many modes (the truth-plant ladder's: about 400 modes, 26 s of
CPU on the default wing) are also kept on disk, content-addressed (reduction_cache_path),
so that a build of a wing reduced before (by any process) reads its reduction back (0.8 s)."""
DISK_CACHE_ENTRIES = 6
"""The newest reductions kept on disk (about 95 MB each on the default wing)."""
REDUCTION_REVISION = "2"
"""Part of the disk cache's key: bump it with any change to the arithmetic of _modal_reduction."""


def reduction_cache_key(model: AeroelasticModel, n_modes: int, static_correction: bool) -> str:
    """The content address of a reduction: the model's fingerprint, the request, this
    module's REDUCTION_REVISION and everything else that sets the rounding of the result
    (numpy, scipy, the sparse backend that factorises K + K_A, the BLAS threads in effect),
    so that a hit is the result a fresh computation in this process gives, bit for bit."""
    import hashlib

    import scipy
    from threadpoolctl import threadpool_info

    from ..fe.solvers import available_backend
    blas = sorted((i.get("internal_api", ""), i.get("version", ""), i.get("num_threads", 0)) for i in threadpool_info())
    parts = (_fingerprint(model), int(n_modes), bool(static_correction), REDUCTION_REVISION, np.__version__,
             scipy.__version__, available_backend(None, model.n_free), blas)
    return hashlib.blake2b(repr(parts).encode(), digest_size=16).hexdigest()


def reduction_cache_path(key: str):
    """The file of the reduction with this key ($SMARTWING_CACHE/reduction/<key>.npz), None
    when the cache is off."""
    from ..config.cache import cache_root
    root = cache_root()
    return None if root is None else root / "reduction" / f"{key}.npz"


_FIELDS = ("eigenvalues", "stiffness", "damping", "input", "right", "left", "static_residual", "roll_a",
           "roll_input", "trim_voltage", "roll_pattern", "roll_rate")


def _store(path, red: ReducedModel) -> None:
    """Write red to path atomically (a concurrent build never reads half a file) and keep the
    DISK_CACHE_ENTRIES newest files; a cache that cannot be written only costs time."""
    import os
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_name(f"{path.stem}.{os.getpid()}.part.npz")
        np.savez(part, electrode_names=np.array(red.electrode_names), **{f: getattr(red, f) for f in _FIELDS})
        os.replace(part, path)
        old = sorted(path.parent.glob("*.npz"), key=lambda p: p.stat().st_mtime, reverse=True)
        for p in old[DISK_CACHE_ENTRIES:]:
            if ".part" not in p.name:
                p.unlink(missing_ok=True)
    except OSError:
        pass


def _load(path) -> ReducedModel | None:
    """The reduction stored at path, None when there is none (or it cannot be read)."""
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path) as z:
            v = {f: z[f] for f in _FIELDS}
            names = tuple(str(e) for e in z["electrode_names"])
    except (OSError, ValueError, KeyError):
        return None
    for f in ("roll_a", "trim_voltage", "roll_rate"):
        v[f] = float(v[f])
    path.touch()                                     # the newest use: kept longest
    return ReducedModel(electrode_names=names, **v)


def modal_reduction(model: AeroelasticModel, n_modes: int = DEFAULT_MODES,
                    static_correction: bool = True, progress=None) -> ReducedModel:
    """Reduce an AeroelasticModel to n_modes real modal coordinates (see module docstring).
    progress: callable(message) for the factorisation of a large model (solvers.factorize).
    The result is cached per process (the last few, by the model's fingerprint): a
    reduction of a few hundred modes for the truth-plant ladder costs about 26 s of CPU on
    the default wing, and a build and its checks ask for the same one.  Those of at least
    DISK_CACHE_MIN_MODES modes are also cached on disk (reduction_cache_key: the same
    bytes as a fresh computation; SMARTWING_CACHE=off disables it)."""
    key = (_fingerprint(model), int(n_modes), bool(static_correction))
    if key in _CACHE:
        return _CACHE[key]
    path = reduction_cache_path(reduction_cache_key(model, n_modes, static_correction)) \
        if n_modes >= DISK_CACHE_MIN_MODES else None
    red = _load(path)
    if red is None:
        red = _modal_reduction(model, n_modes, static_correction, progress)
        if path is not None:
            _store(path, red)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = red
    return red


BLOCK_ARNOLDI_MODES = 100
"""Reductions of at least this many modes (the truth-plant ladder's) on models of at least
BLOCK_ARNOLDI_DOF unknowns take their eigenpairs from the shift-invert block Arnoldi
(builder.fe.block_arnoldi), the smaller ones from ARPACK as before."""
BLOCK_ARNOLDI_DOF = 4000


def lowest_eigenpairs(A, M, k: int, lu, v0: np.ndarray, transpose: bool = False):
    """(lambda, vectors) of the k eigenpairs A x = lambda M x nearest 0 (A = K + K_A, or its
    transpose with transpose=True; lu: the factors of K + K_A).  Large requests
    (BLOCK_ARNOLDI_MODES, BLOCK_ARNOLDI_DOF): the block Arnoldi, whose Ritz pairs meet
    ||OP x - theta x|| <= 1e-13 |theta| (OP = A^-1 M, theta = 1/lambda), ARPACK (start v0) when it
    does not converge; else ARPACK's shift-invert Arnoldi about 0."""
    from ..fe.block_arnoldi import NotConverged, shift_invert_eigs
    n = A.shape[0]
    if k >= BLOCK_ARNOLDI_MODES and n >= BLOCK_ARNOLDI_DOF:
        try:
            return shift_invert_eigs(lambda B: lu.solve(B, transpose=transpose), M, n, k)
        except NotConverged:
            pass
    return spla.eigs(A, k=k, M=M, sigma=0.0, which="LM", v0=v0, OPinv=lu.operator(transpose=transpose))


def _modal_reduction(model: AeroelasticModel, n_modes: int, static_correction: bool, progress) -> ReducedModel:
    nf = model.n_free
    if not (1 <= n_modes <= min(MAX_MODES, nf - 2)):
        raise ValueError(f"n_modes: {n_modes} given, an integer in [1, {min(MAX_MODES, nf - 2)}] allowed")
    KA = (model.stiffness + model.stiffness_aero).tocsc()
    M = model.mass.tocsc()
    k = min(nf - 2, n_modes + 4)                     # a margin so that pairs are not cut
    v0 = np.ones(nf)                                  # fixed Arnoldi start: reproducible bases
    # One LU of K + K_A serves the right run (OPinv = (K + K_A)^-1), the left run
    # (transposed solves with the same factors) and the static correction.
    lu = factorize(KA, label="K + K_A", progress=progress)
    lam_r, vr = lowest_eigenpairs(KA, M, k, lu, v0)
    lam_l, vl = lowest_eigenpairs(KA.T.tocsc(), M, k, lu, v0, transpose=True)
    lr, T = _real_basis(lam_r, vr)
    ll, L = _real_basis(lam_l, vl)
    if lr.size < n_modes or ll.size < n_modes:
        raise ModelError(f"modal reduction: only {min(lr.size, ll.size)} modes converged, {n_modes} requested")
    m = n_modes if not (n_modes < lr.size and abs(lr[n_modes - 1].imag) > 0
                        and np.isclose(lr[n_modes], np.conj(lr[n_modes - 1]))) else n_modes + 1
    T, L, lam = T[:, :m], L[:, :m], lr[:m]
    # Scale right vectors to unit modal mass-like size, then make the pair biorthonormal.
    T = T / np.sqrt(np.einsum("ij,ij->j", T, M @ T))
    N = L.T @ (M @ T)
    L = L @ np.linalg.inv(N).T
    Lam = L.T @ (KA @ T)
    Cchi = L.T @ (model.damping @ T)
    F = L.T @ model.voltage_input
    Lam[np.abs(Lam) < 1e-12 * np.abs(Lam).max()] = 0.0
    if static_correction:
        full = lu.solve(np.asarray(model.voltage_input))
        resid = full - T @ np.linalg.solve(Lam, F)
    else:
        resid = np.zeros_like(model.voltage_input)
    lu.release()
    r = model.roll
    # Roll moment per electrode volt: b_j = qcC_La R K_tw^-1 B_V e_j / I, the same static
    # twist model as the trim (K or K + K_A, cfg.roll.twist_stiffness), solved once in roll_model.
    qcc = r.gain * r.inertia / float(r.moment_operator @ r.twist_per_volt_dofs)     # q c C_La
    b_vec = qcc * (r.moment_operator @ r.displacement_per_volt) / r.inertia
    return ReducedModel(lam, Lam, Cchi, F, T, L, resid, r.damping_coefficient, b_vec, r.trim_voltage,
                        r.pattern, r.rate, model.electrode_names)
