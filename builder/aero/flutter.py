"""Flutter and divergence of the aeroelastic wing over a sweep of dynamic pressure.

At fixed Mach number and flight speed U (the density is what varies), piston theory
scales with q: K_A = lambda(q) K_A1 and C_A = g(q) C_A1 with lambda = n_f 2 q / beta and
g = lambda (M^2 - 2) / (U (M^2 - 1)).  The eigenvalues s of

    M q'' + C_A q' + (K + K_A) q = 0,    i.e.   [0 I; -(K + K_A) -C_A] z = s [I 0; 0 M] z,

give the boundaries: flutter where a complex pair crosses into Re s > 0, divergence where
a real eigenvalue does.  Each is bracketed on a geometric sweep and refined by
bisection to 0.1 % in q.

Two ways to get the eigenvalues at one q:

* modal basis (the default, as production aeroelastic codes do it, e.g. Nastran SOL 145):
  the N lowest in-vacuo modes Phi of the deformed structure (K Phi = M Phi Omega^2,
  Phi^T M Phi = I; symmetric shift-invert Lanczos, one factorisation of K) are computed
  once, the piston-theory matrices are projected once,

      s^2 chi + s (g Phi^T C_A1 Phi + Phi^T C_s Phi) chi + (Omega^2 + lam Phi^T K_A1 Phi) chi = 0,

  and every sweep point is a dense 2N x 2N eigenproblem (microseconds).  The result is
  verified at the end against the full-order pencil: at q_F the full-order eigenvalue
  nearest the critical one, and at the flight q the N_MODES lowest eigenvalues, must
  agree within VERIFY_TOL (FlutterResult.verification).  N = BASIS_MODES by the
  convergence study in docs/model.md.
* full order: the N_MODES lowest pairs of the full pencil by shift-invert Arnoldi (ARPACK
  on the pencil inverted about s = 0, through one sparse LU of K + K_A per point), which
  gives the low modes to their own relative accuracy; the check of the modal basis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .aeroelastic import AeroelasticModel
from ..config.atmosphere import GAMMA, Z_MAX, standard_atmosphere
from ..errors import ModelError
from ..fe.solvers import factorize, lowest_modes

N_MODES = 12
BASIS_MODES = 60
"""In-vacuo modes of the modal basis (30 per half of the whole wing), by the convergence
study of docs/model.md (q_F and the flight-q eigenvalues against N and the full order)."""
VERIFY_TOL = 5e-3
"""Relative agreement of the modal-basis eigenvalues with the full-order pencil's."""
DENSE_LIMIT = 150
REL_TOL = 1e-3
_IM_TOL = 1e-7


def pencil_eigenvalues(M, K, K1, C1, lam: float, g: float, n_modes: int = N_MODES, C0=None) -> np.ndarray:
    """Eigenvalues s [1/s] of the first-order pencil of M s^2 + (g C1 + C0) s + K + lam K1,
    with Im s >= 0, sorted by |s|.  C0: q-independent (structural) damping, or None."""
    n = M.shape[0]
    KA = (K + lam * K1).tocsc()
    k = min(2 * n_modes, 2 * n - 2)
    # Shift-invert about s = 0 (ARPACK on (A - 0 B)^-1 B): the low modes come out accurate
    # relative to their own size, which a dense QZ of the whole pencil (whose largest
    # eigenvalues are the thickness modes, ~1e6 1/s) cannot give.  The inverse is applied
    # through K_A's factorisation: A^-1 B [x; y] = [-(KA)^-1 (C y' ... )] written out below.
    lu = factorize(KA, label="K + K_A")
    C = (g * C1).tocsr() if C0 is None else (g * C1 + C0).tocsr()
    Ms = M.tocsr()

    def op(z):
        x, y = z[:n], z[n:]
        # A [a; b] = [x; M y] with A = [0 I; -KA -C]: b = x, -KA a - C b = M y
        b = x
        a = -lu.solve(Ms @ y + C @ b)
        return np.concatenate([a, b])

    T = spla.LinearOperator((2 * n, 2 * n), matvec=op, dtype=float)
    if n <= DENSE_LIMIT:
        # Small models: the inverted pencil itself, dense (its largest |mu| = 1/|s| are the low modes).
        mu = la.eigvals(np.column_stack([op(e) for e in np.eye(2 * n)]))
    else:
        try:
            # a fixed Arnoldi start (ARPACK's default is a random vector from a sequence
            # that runs on within a process): the same case gives the same numbers in any
            # process, as a parameter study that mixes workers and reruns needs
            mu = spla.eigs(T, k=k, which="LM", return_eigenvectors=False, tol=1e-10,
                           ncv=min(2 * n - 1, max(2 * k + 1, 60)), maxiter=5000, v0=np.ones(2 * n))
        except spla.ArpackNoConvergence as exc:
            if len(exc.eigenvalues) < k // 2:
                raise
            mu = exc.eigenvalues
    mu = mu[np.abs(mu) > 0]
    s = 1.0 / mu
    s = s[np.isfinite(s)]
    s = s[s.imag >= -_IM_TOL * np.abs(s)]
    return s[np.argsort(np.abs(s))][: 2 * n_modes]


@dataclass(frozen=True)
class ModalBasis:
    """The lowest in-vacuo modes of the (deformed) structure and the matrices of the
    aeroelastic pencil projected on them (modal coordinates chi, q = Phi chi).

    omega2        : (N,) Omega^2 ascending [rad^2/s^2]
    shapes        : (nf, N) Phi, M-orthonormal (Phi^T M Phi = I) [m per unit chi]
    stiffness_aero_unit, damping_aero_unit : (N, N) Phi^T K_A1 Phi, Phi^T C_A1 Phi (per unit lam, g)
    damping_structural : (N, N) Phi^T C_s Phi [1/s]
    seconds       : wall time of the factorisation and the eigen-solve [s]
    """

    omega2: np.ndarray
    shapes: np.ndarray = field(repr=False)
    stiffness_aero_unit: np.ndarray = field(repr=False)
    damping_aero_unit: np.ndarray = field(repr=False)
    damping_structural: np.ndarray = field(repr=False)
    seconds: float = 0.0

    @property
    def n_modes(self) -> int:
        return self.omega2.size

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.sqrt(np.abs(self.omega2)) / (2 * np.pi)


def modal_basis(model: AeroelasticModel, n_modes: int = BASIS_MODES, progress=None) -> ModalBasis:
    """The n_modes lowest in-vacuo modes of model's deformed structure, and the
    piston-theory matrices projected on them (see the module docstring)."""
    import time
    nf = model.n_free
    if not (2 <= n_modes <= nf - 2):
        raise ValueError(f"n_modes: {n_modes} given, an integer in [2, {nf - 2}] allowed (modal-basis flutter "
                         f"of a {nf}-DOF model)")
    t = time.perf_counter()
    lam, phi = lowest_modes(model.stiffness, model.mass, n_modes, progress=progress)     # M-orthonormal
    a = model.aero

    def project(A):
        return phi.T @ (A @ phi)
    return ModalBasis(lam, phi, project(a.stiffness_unit), project(a.damping_unit),
                      project(model.damping_structural), time.perf_counter() - t)


def modal_pencil_eigenvalues(basis: ModalBasis, lam: float, g: float, n_modes: int = N_MODES) -> np.ndarray:
    """Eigenvalues s [1/s] of s^2 I + s (g C1 + C0) + Omega^2 + lam K1 in the modal basis:
    of the 2 n_modes lowest |s|, those with Im s >= 0, sorted by |s| (as pencil_eigenvalues)."""
    n = basis.n_modes
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -(np.diag(basis.omega2) + lam * basis.stiffness_aero_unit)
    A[n:, n:] = -(g * basis.damping_aero_unit + basis.damping_structural)
    s = la.eigvals(A)
    s = s[np.argsort(np.abs(s))][: 2 * n_modes]     # the 2 n_modes lowest, as ARPACK's k = 2 n_modes
    return s[s.imag >= -_IM_TOL * np.abs(s)]


def _unstable(s: np.ndarray, kind: str) -> bool:
    real = np.abs(s.imag) <= 1e-6 * np.abs(s)
    grow = s.real > 1e-9 * np.abs(s)
    return bool(np.any(grow & (real if kind == "divergence" else ~real)))


@dataclass(frozen=True)
class FlutterResult:
    """Boundaries of the wing at its Mach number and speed.

    flutter_q, divergence_q : dynamic pressures [Pa] (None: not found in the sweep)
    flutter_frequency       : frequency of the fluttering pair at flutter_q [Hz]
    flight_q                : the configuration's dynamic pressure [Pa]
    q                       : (n,) swept dynamic pressures [Pa]
    eigenvalues             : (n, m) eigenvalues s [1/s] (Im >= 0), NaN-padded
    flutter_altitude, divergence_altitude : standard-atmosphere altitude with that q at this Mach [m]
    basis        : "modal" (basis_modes in-vacuo modes) or "full" (the full-order pencil)
    verification : modal basis only: the largest relative differences |s - s_full| / |s|
                   from the full-order pencil at q_F ("at_flutter", the critical eigenvalue)
                   and at the flight q ("at_flight", the N_MODES lowest), the tolerance
                   and "passed"
    in_vacuo_hz  : modal basis: the basis' in-vacuo frequencies [Hz]
    flight_eigenvalues : the full-order eigenvalues at the flight q [1/s] when computed
    """

    flutter_q: float | None
    flutter_frequency: float | None
    divergence_q: float | None
    flight_q: float
    mach: float
    q: np.ndarray = field(repr=False)
    eigenvalues: np.ndarray = field(repr=False)
    flutter_altitude: float | None = None
    divergence_altitude: float | None = None
    basis: str = "full"
    basis_modes: int | None = None
    verification: dict | None = None
    in_vacuo_hz: np.ndarray | None = field(default=None, repr=False)
    flight_eigenvalues: np.ndarray | None = field(default=None, repr=False)

    @property
    def flutter_margin(self) -> float | None:
        """q_F / q - 1: negative means the wing flutters at the flight condition (open-loop unstable)."""
        return None if self.flutter_q is None else self.flutter_q / self.flight_q - 1.0

    @property
    def open_loop_unstable(self) -> bool:
        qs = [q for q in (self.flutter_q, self.divergence_q) if q is not None]
        return bool(qs) and min(qs) <= self.flight_q


def altitude_for_q(q: float, mach: float) -> float | None:
    """Standard-atmosphere altitude [m] where q = (gamma / 2) p M^2 at Mach ``mach``."""
    p_target = q / (0.5 * GAMMA * mach ** 2)
    lo, hi = 0.0, Z_MAX
    if not (standard_atmosphere(hi).pressure <= p_target <= standard_atmosphere(lo).pressure):
        return None
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if standard_atmosphere(mid).pressure > p_target else (lo, mid)
    return 0.5 * (lo + hi)


def _smallest_real_stiffness_eig(K, K1, M, lam: float) -> float:
    """The real eigenvalue nu of (K + lam K_A1) x = nu M x nearest 0 [rad^2/s^2] (full
    order, one factorisation): its sign change in lam marks static divergence."""
    A = (K + lam * K1).tocsc()
    f = factorize(A, label="K + lam K_A1")
    n = A.shape[0]
    nu = spla.eigs(A, k=min(4, n - 2), M=sp.csc_matrix(M), sigma=0.0, which="LM", OPinv=f.operator(),
                   return_eigenvectors=False, v0=np.ones(n), tol=1e-10)
    f.release()
    real = nu[np.abs(nu.imag) <= 1e-6 * np.abs(nu)].real
    return float(real[np.argmin(np.abs(real))]) if real.size else float("inf")


def divergence_lambda(basis: ModalBasis, K, K1, M, lam_range: tuple[float, float]) -> float | None:
    """Smallest lam in lam_range at which K + lam K_A1 is singular (static divergence).

    Candidates are the real positive roots of det(Omega^2 + lam Phi^T K_A1 Phi) = 0 in the
    modal basis (a dense generalised eigenproblem); each is confirmed on the full-order
    matrices by a sign change of the real eigenvalue of (K + lam K_A1) x = nu M x nearest
    0 across lam (1 -+ 2 %), and then refined by bisection on that sign to REL_TOL.
    Spurious candidates (the Galerkin projection of a nonsymmetric operator has some at
    high q) are dropped; None when no candidate is confirmed."""
    mu = la.eigvals(np.diag(basis.omega2), -basis.stiffness_aero_unit)       # Omega^2 x = -lam K1m x
    cand = np.sort(mu[(np.abs(mu.imag) <= 1e-9 * np.abs(mu)) & (mu.real > 0)].real)
    lo, hi = lam_range
    for lam in cand[(cand >= lo * (1 - 0.02)) & (cand <= hi)]:
        a, b = lam * 0.98, lam * 1.02
        nu_a, nu_b = (_smallest_real_stiffness_eig(K, K1, M, x) for x in (a, b))
        if not (nu_a > 0 > nu_b):
            continue
        while b - a > REL_TOL * a:
            mid = np.sqrt(a * b)
            a, b = (mid, b) if _smallest_real_stiffness_eig(K, K1, M, mid) > 0 else (a, mid)
        return float(b)
    return None


class FlutterVerificationError(ModelError):
    """The modal-basis eigenvalues disagree with the full-order pencil beyond VERIFY_TOL."""


def _nearest_rel(s: np.ndarray, others: np.ndarray) -> np.ndarray:
    """For each of s, |s - the nearest of others| / |s|."""
    d = np.abs(s[:, None] - others[None, :]).min(axis=1)
    return d / np.abs(s)


def flutter_analysis(model: AeroelasticModel, q_range: tuple[float, float] | None = None, n: int = 60,
                     progress=None, basis: str = "modal", n_modes: int = BASIS_MODES,
                     verify: bool = True, log=None) -> FlutterResult:
    """Sweep q geometrically over q_range [Pa] (default 1e-3 .. 1e2 times the flight q).

    basis   : "modal" (n_modes in-vacuo modes, module docstring) or "full" (full-order pencil)
    verify  : modal basis: check the result against the full-order pencil at q_F and at the
              flight q, FlutterVerificationError beyond VERIFY_TOL
    progress: callable(done, total) per sweep point; log: callable(message) for the
              long steps (factorisation, eigen-solve, verification)
    """
    if basis not in ("modal", "full"):
        raise ValueError(f"basis: {basis!r} given, 'modal' or 'full' allowed")
    fl = model.flight
    q0 = fl.dynamic_pressure
    lam_per_q, g_per_q = model.lam / q0, model.g / q0
    K1 = model.aero.stiffness_unit
    C1 = model.aero.damping_unit
    M, K = model.mass, model.stiffness

    def eig_full(q):
        return pencil_eigenvalues(M, K, K1, C1, lam_per_q * q, g_per_q * q, C0=model.damping_structural)

    if basis == "modal":
        modes = modal_basis(model, n_modes, progress=log)
        if log is not None:
            log(f"modal basis: {modes.n_modes} in-vacuo modes, {modes.frequencies_hz[0]:.3f} to "
                f"{modes.frequencies_hz[-1]:.1f} Hz, in {modes.seconds:.2f} s")

        def eig(q):
            return modal_pencil_eigenvalues(modes, lam_per_q * q, g_per_q * q)
    else:
        eig = eig_full

    lo, hi = q_range or (1e-3 * q0, 1e2 * q0)
    qs = np.geomspace(lo, hi, n)
    rows = []
    # In the modal basis the divergence boundary is confirmed on the full-order static
    # problem (divergence_lambda): a Galerkin projection of the nonsymmetric K + lam K_A1
    # on in-vacuo modes has spurious real roots at high q (seen on the default wing: a
    # "divergence" between 11 and 310 kPa that moved with N, none in the full order).
    found: dict[str, float | None] = {"flutter": None} if basis == "modal" else {"flutter": None, "divergence": None}
    prev_q = None
    for i, q in enumerate(qs):
        s = eig(q)
        rows.append(s)
        for kind in found:
            if found[kind] is None and _unstable(s, kind):
                if prev_q is None:
                    found[kind] = q    # unstable from the first point: boundary below the sweep
                    continue
                a, b = prev_q, q
                while b - a > REL_TOL * a:
                    mid = np.sqrt(a * b)
                    a, b = (a, mid) if _unstable(eig(mid), kind) else (mid, b)
                found[kind] = b
        prev_q = q
        if progress is not None:
            progress(i + 1, n)
    m = max(len(r) for r in rows)
    ev = np.full((n, m), np.nan + 1j * np.nan)
    for i, r in enumerate(rows):
        ev[i, : len(r)] = r
    f_freq = None
    critical = None
    if found["flutter"] is not None:
        s = eig(found["flutter"])
        cplx = s[np.abs(s.imag) > 1e-6 * np.abs(s)]
        critical = cplx[np.argmax(cplx.real / np.abs(cplx))]
        f_freq = float(critical.imag / (2 * np.pi))
    if basis == "modal":
        lam_d = divergence_lambda(modes, K, K1, M, (lam_per_q * lo, lam_per_q * hi))
        # below the sweep it is reported at the sweep's first point, as the full-order sweep does
        found["divergence"] = None if lam_d is None else max(lam_d / lam_per_q, lo)
    verification = None
    s_flight = None
    if basis == "modal" and verify:
        if log is not None:
            log("verifying the modal basis against the full-order pencil at the flight q"
                + (" and at q_F" if critical is not None else "") + " ...")
        # every full-order eigenvalue of the lowest N_MODES pairs against the nearest of the basis
        s_flight, s_basis = eig_full(q0), eig(q0)
        k = min(s_flight.size, s_basis.size)         # both sorted by |s| (the dense branch returns more)
        at_flight = float(_nearest_rel(s_flight[:k], s_basis).max())
        at_flutter = (float(_nearest_rel(np.array([critical]), eig_full(found["flutter"]))[0])
                      if critical is not None else None)
        worst = max(at_flight, at_flutter or 0.0)
        verification = {"at_flight": at_flight, "at_flutter": at_flutter, "tolerance": VERIFY_TOL,
                        "passed": worst <= VERIFY_TOL}
        if not verification["passed"]:
            raise FlutterVerificationError(
                f"modal-basis flutter: the eigenvalues of the {n_modes}-mode basis differ from the full-order pencil's "
                f"by {worst:.2e} (at the flight q {at_flight:.2e}, at q_F {at_flutter}), more than {VERIFY_TOL:g}; "
                "use more modes (--modes) or the full-order sweep (--full-order)")
    return FlutterResult(found["flutter"], f_freq, found["divergence"], q0, fl.mach, qs, ev,
                         altitude_for_q(found["flutter"], fl.mach) if found["flutter"] else None,
                         altitude_for_q(found["divergence"], fl.mach) if found["divergence"] else None,
                         basis, modes.n_modes if basis == "modal" else None, verification,
                         modes.frequencies_hz if basis == "modal" else None, s_flight)


def plot_flutter(result: FlutterResult, outdir, name: str = "flutter") -> list:
    """Root locus and frequency/damping (V-g) plots as PNG; returns the paths."""
    from pathlib import Path

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    ev, qr = result.eigenvalues, result.q / result.flight_q
    fig, ax = plt.subplots(figsize=(7, 5))
    sc = None
    for j in range(ev.shape[1]):
        sc = ax.scatter(ev[:, j].real, ev[:, j].imag / (2 * np.pi), c=np.log10(qr), s=6, cmap="viridis")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s / 2 pi [Hz]")
    ax.set_title(f"Root locus, M = {result.mach:g}, q from {qr[0]:.0e} to {qr[-1]:.0e} x flight q")
    fig.colorbar(sc, ax=ax, label="log10(q / q_flight)")
    p1 = out / f"{name}_root_locus.png"
    fig.savefig(p1, dpi=120, bbox_inches="tight")
    plt.close(fig)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 7))
    for j in range(ev.shape[1]):
        s = ev[:, j]
        a1.semilogx(result.q, s.imag / (2 * np.pi), ".", ms=3)
        a2.semilogx(result.q, -s.real / np.abs(s), ".", ms=3)
    for a in (a1, a2):
        a.axvline(result.flight_q, color="k", ls="--", lw=0.8, label="flight q")
        if result.flutter_q:
            a.axvline(result.flutter_q, color="r", lw=0.8, label="flutter")
        if result.divergence_q:
            a.axvline(result.divergence_q, color="m", lw=0.8, label="divergence")
    a2.axhline(0, color="k", lw=0.6)
    a1.set_ylabel("frequency [Hz]")
    a2.set_ylabel("damping ratio -Re s / |s| [-]")
    a2.set_xlabel("dynamic pressure q [Pa]")
    a1.legend(loc="best", fontsize=8)
    a1.set_title("Frequency and damping vs dynamic pressure (V-g)")
    p2 = out / f"{name}_vg.png"
    fig.savefig(p2, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return [p1, p2]


def summary(model: AeroelasticModel, result: FlutterResult, n_freq: int = 6) -> str:
    """Human-readable summary of the aeroelastic wing at its flight condition."""
    fl, roll = model.flight, model.roll
    if result.in_vacuo_hz is not None and result.in_vacuo_hz.size >= n_freq:
        f_vac = result.in_vacuo_hz[:n_freq]
    else:
        f_vac = np.sqrt(np.abs(lowest_modes(model.stiffness, model.mass, min(n_freq, model.n_free - 2),
                                            vectors=False))) / (2 * np.pi)
    s = result.flight_eigenvalues
    if s is None:
        s = pencil_eigenvalues(model.mass, model.stiffness, model.aero.stiffness_unit, model.aero.damping_unit,
                               model.lam, model.g, C0=model.damping_structural)
    s = s[np.argsort(s.imag)][:n_freq]
    alt = f"{fl.altitude:g} m (1976 standard atmosphere)" if fl.altitude is not None else "explicit air data"
    tip = roll.twist_per_volt[-1] * roll.trim_voltage
    lines = [
        f"flight        : M = {fl.mach:g} at {alt}: U = {fl.velocity:.1f} m/s, rho = {fl.density:.4g} kg/m^3, "
        f"q = {fl.dynamic_pressure:.4g} Pa",
        f"piston theory : lambda = {model.lam:.4g} Pa, g = {model.g:.4g} Pa s/m",
        "in vacuo      : " + ", ".join(f"{v:.3f}" for v in f_vac) + " Hz (deformed structure)",
        "aeroelastic   : " + ", ".join(f"{z.real:+.2f}{z.imag:+.1f}j" for z in s) + " 1/s (lowest, at flight q)",
    ]
    if result.flutter_q is not None:
        where = f", i.e. {result.flutter_altitude / 1e3:.1f} km at M {fl.mach:g}" if result.flutter_altitude else ""
        lines.append(f"flutter       : q_F = {result.flutter_q:.4g} Pa at {result.flutter_frequency:.3f} Hz{where}; "
                     f"margin q_F/q - 1 = {result.flutter_margin:+.3f}")
    else:
        lines.append(f"flutter       : none for q in [{result.q[0]:.3g}, {result.q[-1]:.3g}] Pa")
    if result.basis == "modal":
        v = result.verification
        check = ("not verified" if v is None else
                 f"full-order check: at the flight q {v['at_flight']:.1e}"
                 + (f", at q_F {v['at_flutter']:.1e}" if v["at_flutter"] is not None else "")
                 + f" (tolerance {v['tolerance']:g})")
        lines.append(f"sweep         : modal basis of {result.basis_modes} in-vacuo modes; {check}; "
                     "divergence from the full-order static problem")
    else:
        lines.append("sweep         : full-order pencil at every point")
    lines.append(f"divergence    : " + (f"q_D = {result.divergence_q:.4g} Pa" if result.divergence_q is not None
                                       else f"none for q in [{result.q[0]:.3g}, {result.q[-1]:.3g}] Pa"))
    lines.append(f"open loop     : {'UNSTABLE' if result.open_loop_unstable else 'stable'} at the flight condition")
    lines.append(f"roll          : I = {roll.inertia:.5g} kg m^2, dP/dt = -{roll.damping_coefficient:.5g} P "
                 f"+ {roll.gain:.5g} u_r (time constant {roll.time_constant * 1e3:.3f} ms)")
    lines.append(f"trim          : P_d = {roll.rate:g} rad/s needs u* = {roll.trim_voltage:.4g} V "
                 f"(pattern {dict(zip(model.electrode_names, roll.pattern.tolist()))}, "
                 f"{roll.twist_stiffness} twist stiffness); tip twist {tip:.4e} rad")
    ch = model.matrix_changes()
    lines.append("deformed      : relative change at trim " + ", ".join(f"{k} {v:.2e}" for k, v in ch.items()))
    return "\n".join(lines)
