"""Controller design of one wing case: reduction -> RSS-LQR -> checks -> report.

Steps (paper Sections V-VI, ERRATA 10-12):

1. reduce the trimmed aeroelastic model to ``cfg.reduction.n_modes`` real modal
   coordinates, x = [dP, chi, chi'] (builder.control.reduction);
2. weights Q = diag(q_P, q_v I, q_a I) on x' = [dP', chi', chi''] and R = r I on the
   voltage deviations dV (cfg.control), and the RSS-LQR gain u = dV = -K x' (builder.control.rss);
3. checks on the *full-order* model: spillover (the same K closed around every mode of
   the finite-element model, eigenvalues by a dense solve) and frequency responses of
   full and reduced models (electrode voltage -> tip vertical acceleration);
4. a design report (JSON-ready dict plus a readable summary).

Full-order closed loop.  The controller measures the modal coordinates of the full model
by the left-eigenvector projection chi = L^T M q (exact for the retained modes; with the
static correction also exact, because L^T M R_s = 0: l^T M = l^T (K + K_A) / lambda for
a left eigenvector, so L^T M (K + K_A)^-1 B_V = Lambda^-1 F_chi).  With
K = [k_P, K_v, K_a] split over x' = [dP', chi', chi''] and the plant

    dP' = -a dP + b . dV,      M q'' + C_A q' + (K + K_A) q = B_V dV,

the law dV = -k_P dP' - K_v L^T M q' - K_a L^T M q'' is algebraic in dV (it depends on the
accelerations that dV drives):

    W dV = k_P a dP + K_a L^T ((K + K_A) q + C_A q') - K_v L^T M q',
    W = I + k_P b^T + K_a L^T B_V = I + k_P b^T + K_a F_chi,

solvable when W is invertible (checked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..aero.aeroelastic import AeroelasticModel
from ..config import MASTERS, PLANT_MODES_BELOW_HZ, PLANT_MODES_FACTOR, PLANT_MODES_LADDER, TRUTH_MODES_BELOW_HZ, WingConfig
from ..errors import ModelError
from .estimator import Estimator, make_estimator, truth_stability
from .reduction import MAX_MODES, ReducedModel, modal_reduction
from .rss import RSSDesign, rss_lqr
from .sampled import SampledLoop, make_loop, stability_map
from .sensors import SensorModel, check_observable, drop_one_observability, sensor_model
from .threads import map_checks
from .weights import design_mode_factors, state_weight, weights
from ..fe.solvers import factorize


@dataclass(frozen=True)
class ControllerDesign:
    """A designed controller for one wing case.

    reduced        : ReducedModel (x = [dP, chi, chi'], u = dV)
    rss            : RSSDesign (A, B, G, H, Q, R, S, K); the continuous law is V = u* p - K x'  [V]
    voltage_limit  : allowed peak electrode voltage [V] (field limit x thinnest layer)
    loop           : SampledLoop that the FMUs run: cfg.control.law ("sampled": the RSS-LQR
                     optimal for the sampled loop; "continuous": K sampled) at
                     cfg.fmu.step_size [s] under cfg.fmu.master (builder.control.sampled)
    stability      : builder.control.sampled.stability_map: spectral radius against the step for
                     both laws and orderings, and the largest stable step of each
    plant          : ReducedModel of the truth plant (the plant FMU): [fmu] plant_modes
                     coordinates whose first n_r are `reduced`'s (None: the design model)
    sensors        : SensorModel of the case's [[sensors]]
    estimator      : Estimator of [control] feedback = "sensors" (None: state feedback)
    truth          : builder.control.estimator.truth_stability of the loop the FMUs run, with the
                     truth plant: spectral radius and the unstable modes by name
    observability  : builder.control.sensors.observability of the design model (sensors mode)
    drop_one       : builder.control.sensors.drop_one_observability: for each sensor, the design
                     modes the others cannot see (the controller's fault isolation drops no such
                     sensor; sensors mode)
    state_weight   : (1 + 2 n_r, 1 + 2 n_r) Qx, the weight on x = [dP, chi, chi'] added to the
                     paper's cost of the sampled law ([control] roll_rate_weight, modal_energy_weight)
    ladder         : the truth plants of the stability ladder (ReducedModel, growing mode
                     counts, the largest every mode below TRUTH_MODES_BELOW_HZ; their first
                     coordinates are the design model's), None when not checked
    """

    reduced: ReducedModel
    rss: RSSDesign
    voltage_limit: float
    loop: SampledLoop | None = None
    stability: dict | None = None
    plant: ReducedModel | None = None
    sensors: SensorModel | None = None
    estimator: Estimator | None = None
    truth: dict | None = None
    observability: list | None = None
    state_weight: np.ndarray | None = None
    ladder: tuple | None = None
    drop_one: list | None = None

    @property
    def feedback(self) -> str:
        return "sensors" if self.estimator is not None else "state"

    @property
    def truth_plant(self) -> ReducedModel:
        return self.plant if self.plant is not None else self.reduced

    @property
    def largest_stable_step(self) -> float:
        """The largest stable communication step [s] of the configured law and ordering."""
        return self.stability[self.loop.law][self.loop.master]["largest_stable_step_s"]

    @property
    def gain(self) -> np.ndarray:
        """(ne, 1 + 2 n_r) K [V per unit of x']."""
        return self.rss.K


PLANT_PROBE_MODES = 34
"""Modes of the first reduction that looks for every mode below PLANT_MODES_BELOW_HZ
(doubled until one is above it, up to 200)."""
LADDER_PROBE_MODES = 400
"""Modes of the first reduction that looks for every mode below TRUTH_MODES_BELOW_HZ
(doubled until one is above it, up to reduction.MAX_MODES): 378 on the default wing."""


def _reduce_covering(model: AeroelasticModel, first: int, n_min: int, below_hz: float, cap: int, sc: bool,
                     progress=None) -> ReducedModel:
    """A reduction of at least n_min modes that holds every mode below below_hz (first
    `first` modes, doubled until the highest is above it, up to cap)."""
    probe = min(cap, max(first, n_min))
    while True:
        red = modal_reduction(model, probe, sc, progress=progress)
        if red.frequencies_hz.max() >= below_hz or probe >= cap:
            return red
        probe = min(cap, 2 * probe)


def _whole(red: ReducedModel, n: int) -> int:
    """n, or n + 1 where n would cut a complex pair."""
    n = min(n, red.n_modes)
    return n + 1 if n < red.n_modes and red.eigenvalues[n - 1].imag > 0 else n


def truth_and_design(cfg: WingConfig, model: AeroelasticModel, progress=None,
                     ladder: bool = False) -> tuple[ReducedModel, ReducedModel, tuple]:
    """(truth plant, design model, ladder) from one reduction: the design model is the truth
    plant's first cfg.reduction.n_modes coordinates (ReducedModel.leading), so their
    coordinates agree.  The truth plant keeps [fmu] plant_modes coordinates, or with 0 every
    mode below PLANT_MODES_BELOW_HZ and at least PLANT_MODES_FACTOR times the design's; a
    complex pair is never cut (one more coordinate).  ladder: also the truth plants of
    PLANT_MODES_LADDER and every mode below TRUTH_MODES_BELOW_HZ, from the same reduction
    (a few hundred modes: about 26 s of CPU on the default wing, cached per process and on disk), else ()."""
    n, sc = cfg.reduction.n_modes, cfg.reduction.static_correction
    want = cfg.fmu.plant_modes
    if ladder:
        # at most half the model's DOF: Arnoldi for nearly all eigenvalues of a tiny mesh (the
        # paper's 16 bricks) does not converge to a biorthogonal basis
        red = _reduce_covering(model, LADDER_PROBE_MODES, max(want, PLANT_MODES_FACTOR * n + 4), TRUTH_MODES_BELOW_HZ,
                               min(MAX_MODES, max(PLANT_MODES_FACTOR * n + 4, model.n_free // 2)), sc, progress)
    else:
        cap = min(200, model.n_free - 2)
        red = _reduce_covering(model, want if want else max(PLANT_MODES_FACTOR * n + 4, PLANT_PROBE_MODES), n,
                               np.inf if want else PLANT_MODES_BELOW_HZ, min(cap, want) if want else cap, sc, progress)
    f = red.frequencies_hz
    n_p = _whole(red, want if want else max(PLANT_MODES_FACTOR * n, int(np.sum(f < PLANT_MODES_BELOW_HZ))))
    plant = red.leading(n_p)
    steps = ()
    if ladder:
        n_all = _whole(red, int(np.sum(f < TRUTH_MODES_BELOW_HZ)))
        counts = sorted({_whole(red, k) for k in PLANT_MODES_LADDER if _whole(red, k) < n_all} | {n_all})
        steps = tuple(red.leading(k) for k in counts)
    return plant, plant.leading(_whole(plant, n)), steps


def design_controller(cfg: WingConfig, model: AeroelasticModel, progress=None, truth: bool = True,
                      ladder: bool = False, strict: bool = True) -> ControllerDesign:
    """Reduce the model and design the RSS-LQR from cfg.reduction and cfg.control, the
    estimator of [control] feedback = "sensors" from cfg.sensors, and the check of the loop
    with the truth plant ([fmu] plant_modes).  truth = False: the design model alone (the
    studies' designs; no estimator, no truth plant).  progress: callable(message) for the
    reduction's factorisation of a large model.  UnobservableError (a ModelError) when the
    sensors cannot see a design mode.  strict = False (the studies' cases, designed away
    from the case's flight point or wing): a mode cluster whose [control] factors differ
    takes their mean (design_mode_factors) instead of being refused."""
    if truth:
        plant, red, steps = truth_and_design(cfg, model, progress, ladder)
    else:
        red = modal_reduction(model, cfg.reduction.n_modes, cfg.reduction.static_correction, progress=progress)
        plant, steps = None, ()
    A, B = red.state_matrices()
    Q, R = weights(cfg, red)
    Qx = state_weight(cfg, red, strict)
    rss = rss_lqr(A, B, Q, R, Qx)
    h = cfg.fmu.step_size
    loop = make_loop(cfg.control.law, A, B, rss.Q, rss.R, rss.K, h, cfg.fmu.master, Qx)
    smap = stability_map(A, B, rss.Q, rss.R, rss.K, Qx=Qx)
    if not truth:
        return ControllerDesign(red, rss, cfg.voltage_limit, loop, smap, state_weight=Qx)
    sensors = sensor_model(cfg, model)
    est = obs = drop = None
    if cfg.control.feedback == "sensors":
        obs = check_observable(red, sensors, h)
        drop = drop_one_observability(red, sensors, h)
        est = case_estimator(cfg, plant, red, sensors, h, strict=strict)
    return ControllerDesign(red, rss, cfg.voltage_limit, loop, smap, plant, sensors, est,
                            truth_stability(plant, sensors, est, loop, red), obs, Qx, steps or None, drop)


SERVED_MAP_POINTS = 12
"""Log-spaced steps of served_steps_map over [fmu] step_range (both ends included)."""


class ServedMapCancelled(Exception):
    """served_steps_map stopped before its next point because its `cancel` event was set (the
    build refused the design meanwhile)."""


def served_steps_map(cfg: WingConfig, des: ControllerDesign, steps: tuple[float, float],
                     points: int = SERVED_MAP_POINTS, cancel=None) -> dict:
    """The truth-plant loop as the controller FMU designs it for each step h of the served
    range (the sampled LQR and the estimator at h) under both timing classes: its spectral
    radius on a log grid (docs/model.md, "Any step, either ordering"), on the largest truth
    plant of the ladder when there is one (else the plant FMU's).  'stable': every point
    < 1, which the build requires.  cancel: a threading.Event; once set, the points not yet
    started raise ServedMapCancelled (the build runs the map beside the design report and
    stops it when the report refuses the design)."""
    A, B = des.reduced.state_matrices()
    grid = [float(h) for h in np.geomspace(steps[0], steps[1], points)]
    rho = {m: [] for m in ("gauss-seidel", "jacobi")}
    # the largest truth plant checked; the paper's state-derivative law (no estimator) is
    # checked on the plant FMU's truth plant, on which the ladder's richer wings spill over
    sensor_loop = des.estimator is not None and not des.estimator.ideal
    plant = des.ladder[-1] if des.ladder and sensor_loop else des.truth_plant

    def point(h: float) -> dict:
        if cancel is not None and cancel.is_set():
            raise ServedMapCancelled(h)
        est = estimator_at(cfg, des, h)
        # the one plant at every step: its hold from one eigendecomposition (modal_zoh)
        return {m: truth_stability(plant, des.sensors, est, loop_for(cfg, des, h, m, est)[0],
                                   des.reduced, any_step=True)["spectral_radius"] for m in rho}
    for row in map_checks(point, grid):                  # the steps side by side (builder.control.threads)
        for m in rho:
            rho[m].append(row[m])
    worst = max(max(r) for r in rho.values())
    return {"grid_s": grid, "spectral_radius": rho, "worst": worst, "stable": worst < 1.0,
            "plant_modes": plant.n_modes}


# ----------------------------------------------------------------------------------
# Robustness: the truth-plant ladder and the disk margins (issue "A controller that holds
# against the real wing", items 2 and 3; docs/model.md, "Truth plants of any size", "Margins")
# ----------------------------------------------------------------------------------

_ROBUSTNESS_CACHE: dict = {}

REPORT_MANOEUVRE_S = 4.0
"""Length [s] of the design report's roll manoeuvre from rest (builder.control.report)."""
REPORT_MODE_AMPLITUDE = 1e-5
"""chi_1 = chi_2 at rest of the mode-decay runs of the report and the noise trade-off."""


def _design_digest(cfg: WingConfig, des: ControllerDesign) -> str:
    import hashlib
    d = hashlib.blake2b(digest_size=16)
    arrays = [des.loop.K_x, des.loop.K_u, des.reduced.stiffness, des.reduced.damping, des.reduced.input]
    if des.estimator is not None:
        arrays += [des.estimator.L, des.estimator.Phi]
    for p in des.ladder or ():
        arrays += [p.stiffness, p.damping, p.input, p.right[:50]]
    for a in arrays:
        d.update(np.ascontiguousarray(a).tobytes())
    c = cfg.control
    d.update(repr((cfg.fmu.step_size, c.law, c.estimator, c.process_noise, c.input_noise, c.modal_energy_scale,
                   c.process_noise_scale, cfg.sensors)).encode())
    return d.hexdigest()


def estimator_at(cfg: WingConfig, des: ControllerDesign, h: float) -> Estimator | None:
    """The estimator the controller FMU designs for step h (the same for both timing classes);
    None for state feedback."""
    if des.estimator is None:
        return None
    return case_estimator(cfg, des.truth_plant, des.reduced, des.sensors, h)


def case_estimator(cfg: WingConfig, plant: ReducedModel, design: ReducedModel, sensors: SensorModel, h: float,
                   process_noise: float | None = None, strict: bool = True) -> Estimator:
    """The estimator of [control] (estimator, process_noise, input_noise, process_noise_scale) on
    the truth plant `plant` for the design model `design` at step h: the one path of the
    build, the envelope map and the noise trade-off (process_noise: another q than the case's)."""
    c = cfg.control
    scale = design_mode_factors(c.process_noise_scale, design, "process_noise_scale", lead=1, strict=strict)
    return make_estimator(c.estimator, plant, design, sensors, h, c.process_noise if process_noise is None
                          else process_noise, input_noise=c.input_noise, noise_scale=scale)


def loop_for(cfg: WingConfig, des: ControllerDesign, h: float, timing: str, est: Estimator | None = None):
    """(sampled law, estimator) the controller FMU designs for step h under the timing class
    (est: the estimator at h when the caller has it, estimator_at)."""
    A, B = des.reduced.state_matrices()
    loop = make_loop(cfg.control.law, A, B, des.rss.Q, des.rss.R, des.rss.K, h, timing, des.state_weight)
    return loop, est if est is not None else estimator_at(cfg, des, h)


def robustness(cfg: WingConfig, des: ControllerDesign) -> dict:
    """The loop at [fmu] step_size under both timing classes, as the controller FMU designs
    it there, against every truth plant of the ladder (spectral radius, the table of the
    design report), and its disk margins against the largest (builder.control.margins: each
    electrode, all at once, the gyro) with the bound no controller beats and the floors of
    [control].  {} without a ladder or an estimator.  Cached per process by the design."""
    if not des.ladder or des.estimator is None or des.estimator.ideal:
        return {}                     # the ladder and the margins are those of the sensor loop
    key = _design_digest(cfg, des)
    if key not in _ROBUSTNESS_CACHE:
        _ROBUSTNESS_CACHE.clear()
        _ROBUSTNESS_CACHE[key] = _robustness(cfg, des)
    from .margins import alpha_for
    out = dict(_ROBUSTNESS_CACHE[key])
    floor = alpha_for(cfg.control.gain_margin_floor_db, cfg.control.phase_margin_floor_deg)
    out["floors"] = {"gain_margin_dB": cfg.control.gain_margin_floor_db,
                     "phase_margin_deg": cfg.control.phase_margin_floor_deg, "alpha": float(floor)}
    out["margins_above_floors"] = bool(out["worst_alpha"] >= floor)
    return out


def _robustness(cfg: WingConfig, des: ControllerDesign) -> dict:
    from .estimator import truth_margins
    h = cfg.fmu.step_size
    margins, responses = {}, {}
    est = estimator_at(cfg, des, h)                                 # one filter serves both classes
    loops = {m: loop_for(cfg, des, h, m, est) for m in MASTERS}

    def rung(plant: ReducedModel) -> dict:
        row = {"modes": plant.n_modes, "highest_frequency_Hz": float(plant.frequencies_hz.max())}
        # the largest plant is held again at the 12 served steps (served_steps_map): one
        # eigendecomposition for its hold at all 13 (modal_zoh)
        wide = plant is des.ladder[-1]
        for m, (loop, est) in loops.items():
            r = truth_stability(plant, des.sensors, est, loop, des.reduced, any_step=wide)
            row[m] = float(r["spectral_radius"])
        return row
    ladder = map_checks(rung, des.ladder[::-1])[::-1]    # the largest first: the threads finish together
    both = map_checks(lambda m: truth_margins(des.ladder[-1], des.sensors, loops[m][1], loops[m][0], des.reduced),
                      list(loops))                       # the two classes side by side
    for m, r in zip(loops, both):
        margins[m], responses[m] = r["margins"], r["response"]
        bound = r["bound_alpha_one_electrode"]
    # the floors hold at every break: the host's connections (the voltage inputs, the gyro) and
    # the actuation (after the voltage the plant reports as V_held: the wing's own piezo
    # effectiveness, issue 31 item 2e)
    worst = min(v["alpha"] for per in margins.values() for v in per.values())
    return {"step_size_s": h, "ladder": ladder,
            "ladder_stable": bool(all(r[m] < 1.0 for r in ladder for m in MASTERS)),
            "largest_plant_modes": des.ladder[-1].n_modes, "margins": margins,
            "bound_alpha_one_electrode": bound, "worst_alpha": float(worst), "_responses": responses}


def robustness_summary(r: dict) -> list[str]:
    """The design summary's lines of robustness()."""
    if not r:
        return []
    lines = ["  truth ladder  spectral radius at h = %g ms (Gauss-Seidel / Jacobi class): " % (r["step_size_s"] * 1e3)
             + "; ".join(f"{row['modes']} modes (to {row['highest_frequency_Hz']:.0f} Hz) "
                         f"{row['gauss-seidel']:.6f} / {row['jacobi']:.6f}" for row in r["ladder"])]
    fl = r["floors"]
    for m, per in r["margins"].items():
        lines.append(f"  disk margins  {m} class, {r['largest_plant_modes']}-mode truth plant: " + "; ".join(
            f"{k.replace('_', ' ')} {v['gain_margin_dB']:.2f} dB / {v['phase_margin_deg']:.1f} deg "
            f"(alpha {v['alpha']:.3f} at {v['frequency_Hz']:.1f} Hz)" for k, v in per.items()))
    lines.append(f"  margin floors {fl['gain_margin_dB']:g} dB / {fl['phase_margin_deg']:g} deg (alpha {fl['alpha']:.3f}): "
                 f"{'met' if r['margins_above_floors'] else 'NOT MET'} (worst alpha {r['worst_alpha']:.3f}); "
                 f"no controller exceeds alpha {r['bound_alpha_one_electrode']:.3f} at an electrode at this step "
                 "(the flutter pair's unstable poles)")
    fam = r.get("wing_family")
    if fam:
        for name, what in (("family", "wing family (projected: stiffness, mass +-5 %, actuation +-10 %, damping "
                                      "0.05/0.5 %, sensors moved +-5 mm, gains +-5 %)"),
                           ("neighbourhood", "flight neighbourhood (altitude +-1 km, Mach +-0.05)")):
            if fam.get(name):
                w = fam[f"{name}_worst"]
                n_ok = sum(row[m] < 1.0 for row in fam[name] for m in MASTERS)
                lines.append(f"  {name:<13} {what}: {n_ok}/{2 * len(fam[name])} loops stable, worst "
                             f"{w['spectral_radius']:.6f} ({w['plant']}, {w['timing']})")
    return lines


def plot_margins(r: dict, path, title: str = "") -> None:
    """Bode magnitude and Nichols chart of the loop at each electrode (the others closed) and at
    the gyro, on the largest truth plant, both timing classes, with the disks of the floors
    and of the worst margin, PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    styles = {"gauss-seidel": "-", "jacobi": "--"}
    for m, resp in r["_responses"].items():
        S = resp.input_sensitivity()
        for i in range(S.shape[1]):
            L = 1.0 / S[:, i, i] - 1.0                     # the loop seen by electrode i, the others closed
            ax1.loglog(resp.freq_hz, np.abs(L), f"C{i}{styles[m]}", lw=1, label=f"electrode {i + 1}, {m}")
            ph = np.degrees(np.unwrap(np.angle(-L))) - 180.0
            ax2.plot(ph, 20 * np.log10(np.abs(L)), f"C{i}{styles[m]}", lw=1, label=f"electrode {i + 1}, {m}")
    fl = r["floors"]
    ax1.axhline(1.0, color="k", lw=0.7)
    ax1.set_xlabel("frequency [Hz]")
    ax1.set_ylabel("|L| at the electrode (others closed)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=7)
    for a, lab, c in ((fl["alpha"], f"floor {fl['gain_margin_dB']:g} dB / {fl['phase_margin_deg']:g} deg", "g"),
                      (r["worst_alpha"], f"worst margin, alpha {r['worst_alpha']:.3f}", "r")):
        th = np.linspace(0, 2 * np.pi, 400)
        d = a * np.exp(1j * th)
        gain = (1 + d / 2) / (1 - d / 2)
        crit = -1.0 / gain                                # L must not reach -1/(disk)
        ax2.plot(np.degrees(np.angle(-crit)) - 180.0 + 0 * th, 20 * np.log10(np.abs(crit)), c + ":", lw=1.5, label=lab)
    ax2.set_xlim(-540, 180)
    ax2.set_ylim(-40, 40)
    ax2.axvline(-180, color="k", lw=0.5)
    ax2.set_xlabel("phase of L [deg]")
    ax2.set_ylabel("|L| [dB]")
    ax2.set_title("Nichols chart: the loop must stay outside the dotted disks")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(title or f"disk margins on the {r['largest_plant_modes']}-mode truth plant, h = "
                 f"{r['step_size_s'] * 1e3:g} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


TRADEOFF_ROLL_RATE_WEIGHTS = (1e3, 1e4, 1e5, 1e6)
TRADEOFF_PROCESS_NOISE = (1e-11, 1e-10, 1e-9)
"""The grid of noise_tradeoff: [control] roll_rate_weight x process_noise."""


def noise_tradeoff(cfg: WingConfig, des: ControllerDesign) -> dict:
    """The trade-off of item 4 (issue "A controller that holds against the real wing") at
    [fmu] step_size: for each roll_rate_weight x process_noise of the grid (the other
    weights as configured), the truth loop's steady roll-rate and voltage noise
    (noise_response) and the noise-free mode decay (the envelope of chi_1 after 1 s, the
    FMUs' first prior included), with the configured design's point.  {} without sensors."""
    from dataclasses import replace
    from .estimator import noise_response, run_loop
    if des.estimator is None or des.estimator.ideal:
        return {}
    h, red, plant = cfg.fmu.step_size, des.reduced, des.truth_plant
    A, B = red.state_matrices()
    x0 = np.zeros(1 + 2 * plant.n_modes)
    x0[1:3] = REPORT_MODE_AMPLITUDE
    steps = int(round(1.2 / h))
    t = np.arange(steps + 1) * h

    pairs = [(wP, q) for wP in TRADEOFF_ROLL_RATE_WEIGHTS for q in TRADEOFF_PROCESS_NOISE]
    pairs.append((cfg.control.roll_rate_weight, cfg.control.process_noise))          # the configured design

    def law(wP):
        Qx = state_weight(replace(cfg, control=replace(cfg.control, roll_rate_weight=wP)), red)
        return make_loop(cfg.control.law, A, B, des.rss.Q, des.rss.R, des.rss.K, h, cfg.fmu.master, Qx)
    # the law depends on wP only, the filter on q only: each designed once, the points side by side
    wPs, qs = sorted({p[0] for p in pairs}), sorted({p[1] for p in pairs})
    loops = dict(zip(wPs, map_checks(law, wPs)))
    ests = dict(zip(qs, map_checks(lambda q: case_estimator(cfg, plant, red, des.sensors, h, process_noise=q), qs)))

    def point(wP, q):
        loop, est = loops[wP], ests[q]
        nr = noise_response(plant, des.sensors, est, loop, red)
        x = run_loop(plant, des.sensors, est, loop, red, x0, steps)["x"]
        return {"roll_rate_weight": wP, "process_noise": q, "roll_rate_std_rad_per_s": nr["roll_rate_std_rad_per_s"],
                "voltage_std_V": max(nr["voltage_std_V"]),
                "mode_envelope_after_1s": float(np.abs(x[t >= 1.0, 1:3]).max() / REPORT_MODE_AMPLITUDE)}
    *grid, default = map_checks(lambda p: point(*p), pairs)
    return {"step_size_s": h, "master": cfg.fmu.master, "grid": grid, "default": default,
            "targets": {"roll_rate_std_rad_per_s": 0.01 * abs(red.roll_rate), "voltage_std_V": 10.0,
                        "mode_envelope_after_1s": 0.1}}


def plot_noise_tradeoff(tr: dict, path, title: str = "") -> None:
    """Roll-rate noise against the mode decay (and the voltage noise as the colour) over the
    grid of noise_tradeoff, the default marked and the targets drawn, PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.6))
    g = tr["grid"]
    sc = ax.scatter([p["roll_rate_std_rad_per_s"] for p in g], [100 * p["mode_envelope_after_1s"] for p in g],
                    c=[p["voltage_std_V"] for p in g], cmap="viridis", s=45)
    for p in g:
        ax.annotate(f"wP {p['roll_rate_weight']:.0e}, q {p['process_noise']:.0e}",
                    (p["roll_rate_std_rad_per_s"], 100 * p["mode_envelope_after_1s"]), fontsize=5.5,
                    xytext=(3, 3), textcoords="offset points")
    d = tr["default"]
    ax.plot(d["roll_rate_std_rad_per_s"], 100 * d["mode_envelope_after_1s"], "r*", ms=14,
            label=f"default: {d['roll_rate_std_rad_per_s']:.3g} rad/s, {d['voltage_std_V']:.1f} V")
    tg = tr["targets"]
    ax.axvline(tg["roll_rate_std_rad_per_s"], color="r", ls=":", label="target roll-rate std (1 % of the command)")
    ax.axhline(100 * tg["mode_envelope_after_1s"], color="k", ls=":", label="target mode envelope after 1 s")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("roll-rate standard deviation from sensor noise [rad/s]")
    ax.set_ylabel("mode envelope after 1 s [% of the start] (noise-free)")
    fig.colorbar(sc, label="voltage standard deviation [V]")
    ax.set_title(title or f"noise against mode decay, h = {tr['step_size_s'] * 1e3:g} ms ({tr['master']})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------
# Outputs on the finite-element model
# ----------------------------------------------------------------------------------

def tip_nodes(model: AeroelasticModel) -> np.ndarray:
    """(2,) node indices of the right tip (y = +l) at the leading edge (x = 0) and the
    trailing edge (x = c), on the node plane nearest z = 0 (picked on the undeformed mesh;
    the numbering is the same on the deformed one)."""
    nodes = model.structure_undeformed.mesh.nodes
    y, x, z = nodes[:, 1], nodes[:, 0], nodes[:, 2]
    zmid = np.unique(z)[np.argmin(np.abs(np.unique(z)))]
    return np.array([np.flatnonzero(np.isclose(y, y.max()) & np.isclose(x, xe) & np.isclose(z, zmid))[0]
                     for xe in (x.min(), x.max())])


def tip_rows(model: AeroelasticModel) -> np.ndarray:
    """(2, nf) selection of the vertical displacement w [m] at the tip_nodes."""
    dofs = model.structure_undeformed.dof_index[tip_nodes(model), 2]
    if np.any(dofs < 0):
        raise ModelError("tip point is clamped: no free w DOF at the tip")
    rows = np.zeros((2, model.n_free))
    rows[[0, 1], dofs] = 1.0
    return rows


def frf_grid(design: ControllerDesign, n: int, reduced: ReducedModel | None = None) -> tuple[np.ndarray, float]:
    """(frequencies [Hz], highest retained frequency f_top [Hz] of `reduced`, default the
    design model): n points, geometric from 1 Hz to 3 f_top, wide enough to show where the
    reduced model stops holding."""
    f_top = float((reduced or design.reduced).frequencies_hz.max())
    return np.geomspace(1.0, 3.0 * f_top, n), f_top


def frequency_responses(model: AeroelasticModel, design: ControllerDesign, freq_hz: np.ndarray,
                        electrode: int = 0, reduced: ReducedModel | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop transfer functions dV_electrode -> tip vertical acceleration
    [m/s^2 per V], (2, n_f) complex, of the full model

        H(w) = -w^2 S (K + K_A + i w C_A - w^2 M)^-1 B_V e_j

    and of the reduced one, H_r(w) = -w^2 S [T (Lambda + i w C_chi - w^2)^-1 F_chi + R_s] e_j.
    (The default wing is open-loop unstable: these are the transfer functions, not
    measurable steady states.)  reduced: the reduced model to compare (default the design
    model; design.truth_plant is the plant FMU's)."""
    S = tip_rows(model)
    KA = (model.stiffness + model.stiffness_aero).tocsc()
    C, M = model.damping.tocsc(), model.mass.tocsc()
    b = np.asarray(model.voltage_input)[:, electrode]
    full = np.empty((2, freq_hz.size), complex)
    for k, f in enumerate(freq_hz):
        w = 2 * math.pi * f
        lu = factorize((KA + 1j * w * C - w ** 2 * M).tocsc(), label="K + K_A + i w C - w^2 M")
        full[:, k] = -w ** 2 * (S @ lu.solve(b))
    return full, reduced_response(model, reduced or design.reduced, freq_hz, electrode)


def reduced_response(model: AeroelasticModel, red: ReducedModel, freq_hz: np.ndarray, electrode: int = 0) -> np.ndarray:
    """(2, n_f) H_r(w) = -w^2 S [T (Lambda + i w C_chi - w^2)^-1 F_chi + R_s] e_j of a reduced
    model at the tip points (frequency_responses)."""
    S = tip_rows(model)
    ST, SR = S @ red.right, S @ red.static_residual[:, electrode]
    n = red.n_modes
    out = np.empty((2, freq_hz.size), complex)
    for k, f in enumerate(freq_hz):
        w = 2 * math.pi * f
        chi = np.linalg.solve(red.stiffness + 1j * w * red.damping - w ** 2 * np.eye(n), red.input[:, electrode])
        out[:, k] = -w ** 2 * (ST @ chi + SR)
    return out


FRF_BAND_FRACTION = 2.0 / 3.0
"""The plant FMU's reduced model is checked against the full one below this fraction of
the design model's highest retained natural frequency, the band the controller is
designed for (validation case reduction_frf)."""


def plot_frequency_responses(freq, f_top, H, Hr, path, title, design=None, f_band=None):
    """Overlay |H| (full) and |H_r| (reduced) of frequency_responses on log axes, PNG;
    design: a second reduced response (the design model's) drawn dotted; f_band: the
    check band's limit (default FRF_BAND_FRACTION f_top)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, (name, c) in enumerate((("leading edge", "C0"), ("trailing edge", "C1"))):
        ax.loglog(freq, np.abs(H[k]), c, lw=2, label=f"full FE, {name}")
        ax.loglog(freq, np.abs(Hr[k]), c + "--", lw=1.2, label=f"reduced{' (plant FMU)' if design is not None else ''}, "
                                                                 f"{name}")
        if design is not None:
            ax.loglog(freq, np.abs(design[k]), c + ":", lw=1.0, label=f"design model, {name}")
    ax.axvline(f_band if f_band is not None else FRF_BAND_FRACTION * f_top, color="0.5", ls=":",
               label="check band limit")
    ax.axvline(f_top, color="0.3", ls="-.", lw=0.8, label="highest retained mode")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|tip acceleration / voltage| [m/s^2/V]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------------
# Spillover: the reduced-order controller on the full-order model
# ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Spillover:
    """Eigenvalues [1/s] of the full-order model, open loop (V = trim) and closed with the
    reduced-order RSS-LQR.  n_states = 1 + 2 nf."""

    open_loop: np.ndarray
    closed_loop: np.ndarray

    @property
    def least_damped(self) -> complex:
        return complex(self.closed_loop[np.argmax(self.closed_loop.real)])

    @property
    def stable(self) -> bool:
        return bool(self.closed_loop.real.max() < 0)


def full_order_matrices(model: AeroelasticModel, design: ControllerDesign) -> tuple[np.ndarray, np.ndarray]:
    """Dense (A_open, A_closed) of z = [dP, q, q'] (n = 1 + 2 nf), module docstring."""
    red, K = design.reduced, design.gain
    n, nf = red.n_modes, model.n_free
    kP, Kv, Ka = K[:, :1], K[:, 1:1 + n], K[:, 1 + n:]
    M = model.mass.toarray()
    KA = (model.stiffness + model.stiffness_aero).toarray()
    C = model.damping.toarray()
    BV = np.asarray(model.voltage_input)
    Minv = np.linalg.solve(M, np.hstack([KA, C, BV]))          # one factorisation of M
    Minv_K, Minv_C, Minv_B = Minv[:, :nf], Minv[:, nf:2 * nf], Minv[:, 2 * nf:]
    nz = 1 + 2 * nf
    A = np.zeros((nz, nz))
    A[0, 0] = -red.roll_a
    A[1:1 + nf, 1 + nf:] = np.eye(nf)
    A[1 + nf:, 1:1 + nf] = -Minv_K
    A[1 + nf:, 1 + nf:] = -Minv_C
    Bz = np.vstack([red.roll_input[None, :], np.zeros((nf, BV.shape[1])), Minv_B])
    L = red.left
    W = np.eye(K.shape[0]) + kP @ red.roll_input[None, :] + Ka @ red.input
    scale = 1.0 + np.linalg.norm(kP @ red.roll_input[None, :], 2) + np.linalg.norm(Ka @ red.input, 2)
    smin = np.linalg.svd(W, compute_uv=False).min()
    if smin < 1e-10 * scale:
        raise ModelError(f"full-order closed loop: the acceleration feedback loop is singular "
                         f"(sigma_min(W) = {smin:.2e} against a scale of {scale:.2e}): dV is not determined")
    LT = L.T
    Cz = np.hstack([kP * red.roll_a, Ka @ (LT @ KA), Ka @ (LT @ C) - Kv @ (LT @ M)])   # W dV = Cz z
    return A, A + Bz @ np.linalg.solve(W, Cz)


SPILLOVER_DENSE_LIMIT = 12000
"""Closed-loop states up to which spillover() makes its dense eigen-solve."""


def spillover(model: AeroelasticModel, design: ControllerDesign, open_loop: bool = False) -> Spillover:
    """All eigenvalues of the full-order closed loop (dense; 7,777 states, wing_8x24.toml,
    take about 1.5 minutes on two cores), and of the open loop when asked (as long again;
    otherwise an empty array).  ModelError above SPILLOVER_DENSE_LIMIT states."""
    n_states = 1 + 2 * model.n_free
    if n_states > SPILLOVER_DENSE_LIMIT:
        raise ModelError(f"full-order spillover: {n_states} states; the dense eigen-solve is limited to "
                         f"{SPILLOVER_DENSE_LIMIT} (about {16 * n_states ** 2 / 2 ** 30:.0f} GiB and hours here); "
                         "run it on a coarser mesh, e.g. builder/data/wing_8x24.toml (7,777 states, 1.5 min)")
    A, Acl = full_order_matrices(model, design)
    return Spillover(np.linalg.eigvals(A) if open_loop else np.empty(0, complex), np.linalg.eigvals(Acl))


# ----------------------------------------------------------------------------------
# Continuous-time closed loop of the reduced model, and robustness of the loop
# ----------------------------------------------------------------------------------

def closed_loop_response(design: ControllerDesign, t: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States x (n, nt) of x' = (I + B K)^-1 A x from x0 at the times t [s] (ascending,
    t[0] = 0), and the electrode voltages V = u* p - K x' [V] (ne, nt).

    Exact for the autonomous linear system: x(t_k) = e^{Acl t_k} x0, stepped with
    e^{Acl dt} on a uniform grid (what python-control's initial_response computes, without
    importing python-control and scipy.signal into every build: 2 s here)."""
    import scipy.linalg as sla
    Acl = design.rss.closed_loop
    t = np.asarray(t, dtype=float)
    x = np.empty((Acl.shape[0], t.size))
    x[:, 0] = x0
    dt = np.diff(t)
    if dt.size and np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
        step = sla.expm(Acl * dt[0])
        for k in range(1, t.size):
            x[:, k] = step @ x[:, k - 1]
    else:
        for k in range(1, t.size):
            x[:, k] = sla.expm(Acl * (t[k] - t[0])) @ x0
    red = design.reduced
    volts = red.trim_voltage * red.roll_pattern[:, None] - design.gain @ (Acl @ x)
    return x, volts


def roll_start(design: ControllerDesign) -> np.ndarray:
    """x0 of the roll manoeuvre from rest: P = 0, i.e. dP = -P_d, no modal motion."""
    x0 = np.zeros(design.rss.A.shape[0])
    x0[0] = -design.reduced.roll_rate
    return x0


def mode_start(design: ControllerDesign, amplitude: float, modes=(0, 1)) -> np.ndarray:
    """x0 of the mode-decay run: chi_i = amplitude for i in modes, at the trimmed roll."""
    x0 = np.zeros(design.rss.A.shape[0])
    x0[1 + np.asarray(modes)] = amplitude
    return x0


def return_difference(design: ControllerDesign, omega: np.ndarray) -> np.ndarray:
    """Smallest singular value of I + L(j w) over omega [rad/s], with the loop broken at the
    plant input: L(s) = K s (sI - A)^-1 B (u = -K x', x' = s x).  sigma_min gives the
    guaranteed simultaneous multiloop margins: gain in [1/(1 + s), 1/(1 - s)], phase
    +-2 asin(s/2)."""
    A, B, K = design.rss.A, design.rss.B, design.gain
    n, m = A.shape[0], B.shape[1]
    out = np.empty(omega.size)
    for k, w in enumerate(omega):
        s = 1j * w
        Lw = s * K @ np.linalg.solve(s * np.eye(n) - A, B)
        out[k] = np.linalg.svd(np.eye(m) + Lw, compute_uv=False).min()
    return out


def multiloop_margins(sigma_min: float) -> dict:
    """Guaranteed margins from the smallest return difference (see return_difference)."""
    s = float(sigma_min)
    gain_up = math.inf if s >= 1 else 1.0 / (1.0 - s)
    phase = 180.0 if s >= 2 else math.degrees(2 * math.asin(s / 2))
    return {"sigma_min_I_plus_L": s, "gain_margin_down": 1.0 / (1.0 + s), "gain_margin_up": gain_up,
            "phase_margin_deg": phase}
