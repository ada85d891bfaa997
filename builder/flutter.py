"""Flutter and divergence of the aeroelastic wing over a sweep of dynamic pressure.

At fixed Mach number and flight speed U (the density is what varies), piston theory
scales with q: K_A = lambda(q) K_A1 and C_A = g(q) C_A1 with lambda = n_f 2 q / beta and
g = lambda (M^2 - 2) / (U (M^2 - 1)).  The eigenvalues s of

    M q'' + C_A q' + (K + K_A) q = 0,    i.e.   [0 I; -(K + K_A) -C_A] z = s [I 0; 0 M] z,

give the boundaries: flutter where a complex pair crosses into Re s > 0, divergence where
a real eigenvalue does.  Each is bracketed on a geometric sweep and refined by
bisection to 0.1 % in q.  The N_MODES lowest pairs come from a shift-invert Arnoldi
iteration (ARPACK on the pencil inverted about s = 0, through one sparse LU of K + K_A),
which works on fine meshes and gives the low modes to their own relative accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .aeroelastic import AeroelasticModel
from .atmosphere import GAMMA, Z_MAX, standard_atmosphere

N_MODES = 12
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
    lu = spla.splu(KA)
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


def flutter_analysis(model: AeroelasticModel, q_range: tuple[float, float] | None = None, n: int = 60,
                     progress=None) -> FlutterResult:
    """Sweep q geometrically over q_range [Pa] (default 1e-3 .. 1e2 times the flight q)."""
    fl = model.flight
    q0 = fl.dynamic_pressure
    lam_per_q, g_per_q = model.lam / q0, model.g / q0
    K1 = model.aero.stiffness_unit
    C1 = model.aero.damping_unit
    M, K = model.mass, model.stiffness

    def eig(q):
        return pencil_eigenvalues(M, K, K1, C1, lam_per_q * q, g_per_q * q, C0=model.damping_structural)

    lo, hi = q_range or (1e-3 * q0, 1e2 * q0)
    qs = np.geomspace(lo, hi, n)
    rows = []
    found: dict[str, float | None] = {"flutter": None, "divergence": None}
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
    if found["flutter"] is not None:
        s = eig(found["flutter"])
        cplx = s[np.abs(s.imag) > 1e-6 * np.abs(s)]
        f_freq = float(cplx[np.argmax(cplx.real / np.abs(cplx))].imag / (2 * np.pi))
    return FlutterResult(found["flutter"], f_freq, found["divergence"], q0, fl.mach, qs, ev,
                         altitude_for_q(found["flutter"], fl.mach) if found["flutter"] else None,
                         altitude_for_q(found["divergence"], fl.mach) if found["divergence"] else None)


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
    lam = spla.eigsh(model.stiffness.tocsc(), min(n_freq, model.n_free - 2), model.mass.tocsc(), sigma=0.0,
                     which="LM", return_eigenvectors=False)
    f_vac = np.sort(np.sqrt(np.abs(lam))) / (2 * np.pi)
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
