"""Multi-model synthesis of the structured LQG weights: the second design method of issue "A
controller that holds on a wing that is not its twin", item 1 (docs/model.md, "Robustness
against the flight point").

The LQG retunes of validation/flight_point_study.py move four scalars (R, the roll-rate and
modal-energy weights, the process noise) against one model.  Here the controller keeps the
structure the FMU designs at its first doStep (the sampled RSS-LQR and the steady Kalman
filter, so every served step and both timing classes stay), but its weights are structured
and chosen against the family of wings, not one member:

    theta = log10 [ r, w_P, w_E,1..G, q_P, q_1..q_G, q_rest, q_u ]    (13 numbers: G = 4 clusters)

    R = r I,  Qx = diag(w_P, w_E,g(i) |lambda_i|, w_E,g(i))  (regulator; [control] voltage_weight,
                                                            roll_rate_weight, modal_energy_weight x
                                                            modal_energy_scale)
    Q_c = G diag(q_P, q_g(1)..q_g(n), q_rest ...) G^T + q_u B B^T + sensor noise

g(i) the cluster of design mode i (builder.control.weights.mode_clusters: a complex pair and
its near-twin of the other half share one factor, as [control] requires, since their real
coordinates are a convention of the reduction; on the default wing the clusters are modes
1-4, 5-6, 7-8 and 9-10).
                                                           (filter; process_noise x
                                                            process_noise_scale, input_noise)

The objective is that of a flight-control engineer clearing the design against a family
(a worst case, non-smooth):

    f(theta) = - min(alpha_min, 1.2) + 0.3 s sum_{members, steps} max(0, ln rho_member / h + 0.7 1/s)

(--objective margin, the default), or with --objective radius the worst training plant under
the build's margin floors ([control] gain_margin_floor_db, phase_margin_floor_deg as alpha_F):

    f(theta) = max_members rho_member + 10 max(0, alpha_F - alpha_min)

alpha_min the smallest balanced disk margin at every break of the build's report (each
electrode, both, the gyro, each actuation and both, builder.control.estimator.truth_margins)
on the nominal truth plant at 1 ms under both timing classes; rho_member the spectral
radius of the loop closed around each training plant, both classes, at each training step h
(the controller FMU's own design at h).  The training plants
are the build's projected family (builder.control.family: stiffness and mass +-5 %,
actuation +-10 %, damping 0.05 / 0.5 %, sensors moved +-5 mm, gains +-5 %) and, with
--neighbourhood, the flight neighbourhood (altitude +-1 km, Mach +-0.05), and with --mesh NXxNY
the wing of another mesh (its own FE model and sensor rows: 8x24 is the plant of
tests/fmi/test_health.py's other wing; 12 x 36 and 20 x 60 are target c's, left for the scoring);
with --rebuilt the family and the neighbourhood are the full FE rebuilds of validation case
parametric_robustness instead of their projections (then the scoring's targets a and b are
training plants too, and only the ladder, the other meshes, 10 ms and the lag stay unseen).
The optimiser is
a (mu/mu_w, lambda) evolution strategy with cumulative step-size adaptation (Hansen and
Ostermeier 2001, isotropic): derivative-free, as the worst-case objective is not smooth.

The scoring is elsewhere and on other plants: python -m validation.robustness_targets --case
FILE runs every target of item 2 on full FE rebuilds (the 14 perturbed wings, the
neighbourhood, other meshes), the 378-mode ladder and every served step, none of which the
synthesis sees.

    python -m validation.multimodel_synthesis [--neighbourhood] [--mesh 8x24] [--objective margin|radius]
                                              [--steps 0.5,1,2]
                                              [--iterations N] [--seed S] [--start JSON]
        # validation/report/multimodel_synthesis.json and the [control] lines; ~1 s per evaluation,
        # 8 per iteration (about 7 min for 50 iterations on one core)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "report" / "multimodel_synthesis.json"
STEP_S = 1e-3
MASTERS = ("gauss-seidel", "jacobi")
DECAY_FLOOR_PER_S = 0.7
"""The slowest decay allowed on a training plant [1/s] (|z| <= exp(-0.7 h): 0.9993 at 1 ms):
above 0 by far more than the projection's own error against rebuilds
(tests/control/test_family.py: 2.7e-5 1/s of Re s), with room for the rebuilds' differences
from the projection (0.9996 rebuilt against 0.9992 projected, stiffness x 0.95, in the first
run)."""
PENALTY = 0.3
"""Weight of the decay deficit sum max(0, ln|z| / h + DECAY_FLOOR_PER_S) [s]: 0.3 s makes a
deficit of 1 1/s cost as much as alpha 0.3."""
ALPHA_CAP = 1.2
"""Margins above this (about 12 dB / 62 deg) earn nothing more: the objective then works on
the weakest break only."""


def setup(case=None):
    """(cfg, AeroelasticModel, design, [(label, plant, SensorModel)] of nominal + family,
    neighbourhood)."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    from builder.control.family import neighbourhood, projected_family
    from builder.control.parametric import parametric_model
    cfg = config.load_default() if case is None else config.load(case)
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model)
    param = parametric_model(model, des.truth_plant)
    fam = [("nominal", des.truth_plant, des.sensors)] + projected_family(cfg, model, param, des.truth_plant,
                                                                         des.sensors)
    nb = [(lab, p, des.sensors) for lab, p in neighbourhood(cfg, param, des.truth_plant)]
    return cfg, model, des, fam, nb


def mesh_members(cfg, meshes) -> list:
    """[(label, truth plant, SensorModel)] of the same wing on other meshes [(nx, ny)] per half:
    another FE model, its own modes and its own sensor rows (as robustness target c builds
    them), so that the training sees a plant whose modes are not the design's modes moved."""
    from validation.common import other_mesh_wing
    return [(f"mesh {nx} x {ny}", *other_mesh_wing(cfg, nx, ny)[1:]) for nx, ny in meshes]


def theta_of(control, clusters: list) -> np.ndarray:
    """theta (module docstring) of a [control] table (per-mode factors: each cluster's
    geometric mean)."""
    c = control
    n = sum(len(g) for g in clusters)
    wE = c.modal_energy_weight * (np.asarray(c.modal_energy_scale) if c.modal_energy_scale else np.ones(n))
    qs = c.process_noise * (np.asarray(c.process_noise_scale) if c.process_noise_scale else np.ones(n + 1))
    gm = lambda v: float(np.exp(np.mean(np.log(v))))      # noqa: E731
    return np.log10(np.concatenate([[c.voltage_weight, c.roll_rate_weight], [gm(wE[g]) for g in clusters],
                                    [qs[0]], [gm(qs[1 + np.asarray(g)]) for g in clusters], [c.process_noise],
                                    [max(c.input_noise, 1e-6)]]))


def control_of(theta: np.ndarray, control, clusters: list):
    """The [control] table of theta: modal_energy_weight the geometric mean of the w_E,i and
    the scales about it; process_noise = q_rest and the roll's and design modes' as scales
    (one per mode, equal inside a cluster)."""
    t = 10 ** np.asarray(theta, float)
    G = len(clusters)
    n = sum(len(g) for g in clusters)
    r, wP, wEg, qP, qg, q_rest, q_u = t[0], t[1], t[2:2 + G], t[2 + G], t[3 + G:3 + 2 * G], t[3 + 2 * G], t[4 + 2 * G]
    sig = lambda v: float(f"{v:.4g}")          # noqa: E731  (4 figures: what the case file carries)
    wE, qs = np.empty(n), np.empty(n)
    for k, g in enumerate(clusters):
        wE[g], qs[g] = wEg[k], qg[k]
    w0 = sig(np.exp(np.mean(np.log(wE))))
    return dataclasses.replace(control, voltage_weight=sig(r), roll_rate_weight=sig(wP), modal_energy_weight=w0,
                               modal_energy_scale=tuple(sig(v / w0) for v in wE), process_noise=sig(q_rest),
                               process_noise_scale=(sig(qP / sig(q_rest)),) + tuple(sig(v / sig(q_rest)) for v in qs),
                               input_noise=sig(q_u))


def loops_of(cfg, des, control, h: float = STEP_S) -> dict:
    """{master: (SampledLoop, Estimator)} the controller FMU designs at h with [control] = control."""
    from builder.control.design import case_estimator, state_weight, weights
    from builder.control.sampled import sampled_design
    c = dataclasses.replace(cfg, control=control)
    A, B = des.reduced.state_matrices()
    Q, R = weights(c, des.reduced)
    Qx = state_weight(c, des.reduced)
    est = case_estimator(c, des.truth_plant, des.reduced, des.sensors, h)
    return {m: (sampled_design(A, B, Q, R, h, m, Qx), est) for m in MASTERS}


def score(theta, ctx, detail: bool = False):
    """f(theta) (module docstring); detail: (f, the figures)."""
    from builder.control.estimator import truth_closed_loop, truth_margins
    cfg, des, members, objective, alpha_floor, steps, clusters = ctx
    control = control_of(theta, cfg.control, clusters)
    try:
        at = {h: loops_of(cfg, des, control, h) for h in sorted(set(steps) | {STEP_S})}
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:   # no stabilising Riccati solution
        return (1e3, {"error": str(exc)}) if detail else 1e3
    rho = {(lab, m, h): float(np.abs(np.linalg.eigvals(truth_closed_loop(p, sm, est, loop, des.reduced))).max())
           for h in steps for lab, p, sm in members for m, (loop, est) in at[h].items()}
    growth = {k: float(np.log(r) / k[2]) for k, r in rho.items()}
    loops = at[STEP_S]
    alpha = {}
    for m, (loop, est) in loops.items():
        for k, v in truth_margins(des.truth_plant, des.sensors, est, loop, des.reduced, points=700)["margins"].items():
            alpha[f"{k}/{m}"] = v["alpha"]
    a_min = min(alpha.values())
    if objective == "margin":
        f = -min(a_min, ALPHA_CAP) + PENALTY * sum(max(0.0, g + DECAY_FLOOR_PER_S) for g in growth.values())
    else:      # "radius": the slowest training loop [1/s], the build's margin floors as a constraint
        f = max(growth.values()) + 30.0 * max(0.0, alpha_floor - a_min)
    if not detail:
        return f
    worst = max(growth, key=growth.get)
    return f, {"alpha_min": a_min, "alpha_min_at": min(alpha, key=alpha.get), "alpha": alpha,
               "worst_radius": rho[worst], "worst_growth_per_s": growth[worst],
               "worst_member": f"{worst[0]} / {worst[1]} / {worst[2] * 1e3:g} ms",
               "radius": {f"{k[0]} / {k[1]} / {k[2] * 1e3:g} ms": v for k, v in rho.items()}}


def evolve(theta, ctx, sigma: float, iterations: int, lam: int = 8, seed: int = 0, log=print):
    """(mu/mu_w, lambda)-ES with cumulative step-size adaptation: (best theta, its f, history)."""
    rng = np.random.default_rng(seed)
    d, mu = theta.size, lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / np.sum(w ** 2)
    cs = (mueff + 2) / (d + mueff + 5)
    ds = 1 + cs + 2 * max(0.0, np.sqrt((mueff - 1) / (d + 1)) - 1)
    chi = np.sqrt(d) * (1 - 1 / (4 * d) + 1 / (21 * d * d))
    ps, m = np.zeros(d), np.array(theta, float)
    best_f, best = score(m, ctx), m.copy()
    history = [best_f]
    t0 = time.perf_counter()
    log(f"start: f = {best_f:.4f}")
    for it in range(iterations):
        Z = rng.standard_normal((lam, d))
        X = m + sigma * Z
        F = np.array([score(x, ctx) for x in X])
        idx = np.argsort(F)[:mu]
        zw = w @ Z[idx]
        m = m + sigma * zw
        ps = (1 - cs) * ps + np.sqrt(cs * (2 - cs) * mueff) * zw
        sigma *= float(np.exp((cs / ds) * (np.linalg.norm(ps) / chi - 1)))
        if F[idx[0]] < best_f:
            best_f, best = float(F[idx[0]]), X[idx[0]].copy()
        history.append(best_f)
        log(f"iteration {it + 1}/{iterations}: best f {best_f:.4f}, step {sigma:.3f} ({time.perf_counter() - t0:.0f} s)")
    return best, best_f, history


def toml_lines(control) -> str:
    c = control
    f = lambda v: json.dumps(list(v))          # noqa: E731
    return "\n".join([f"voltage_weight = {c.voltage_weight:g}", f"roll_rate_weight = {c.roll_rate_weight:g}",
                      f"modal_energy_weight = {c.modal_energy_weight:g}", f"modal_energy_scale = {f(c.modal_energy_scale)}",
                      f"process_noise = {c.process_noise:g}", f"process_noise_scale = {f(c.process_noise_scale)}",
                      f"input_noise = {c.input_noise:g}"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m validation.multimodel_synthesis")
    ap.add_argument("--case", default=None, help="the wing case to start from (default: the default wing)")
    ap.add_argument("--neighbourhood", action="store_true", help="train on altitude +-1 km, Mach +-0.05 too")
    ap.add_argument("--objective", choices=("margin", "radius"), default="margin",
                    help="margin: the smallest disk margin, the family held; radius: the worst plant, the floors held")
    ap.add_argument("--mesh", action="append", default=[], metavar="NXxNY",
                    help="train on the wing of this mesh per half too (its own FE model), e.g. 8x24; repeatable")
    ap.add_argument("--rebuilt", action="store_true",
                    help="train on the full FE rebuilds of the family and the neighbourhood (validation case "
                         "parametric_robustness; about a minute more) instead of their projections")
    ap.add_argument("--exclude", action="append", default=[], metavar="LABEL",
                    help="leave this training plant out (its label, e.g. 'altitude -1 km'); repeatable")
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--steps", default="1", help="training steps [ms], comma-separated (default 1)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sigma", type=float, default=0.3, help="first step of the search [decades]")
    ap.add_argument("--start", default=None, help="a JSON this script wrote: start from its theta")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    if a.iterations < 0:
        ap.error(f"--iterations: {a.iterations}; an integer >= 0 required")
    try:
        meshes = [tuple(int(v) for v in m.lower().split("x")) for m in a.mesh]
    except ValueError:
        ap.error(f"--mesh: {a.mesh}; elements chordwise x spanwise per half, e.g. 8x24")
    if any(len(m) != 2 or min(m) < 1 for m in meshes):
        ap.error(f"--mesh: {a.mesh}; two positive integers, e.g. 8x24")
    t0 = time.perf_counter()
    cfg, model, des, fam, nb = setup(a.case)
    if a.rebuilt:
        from validation.flight_point_study import _family
        rebuilt = _family(cfg, model)
        fam = fam[:1] + [(f"{lab} (rebuilt)", p, sm) for lab, p, sm, kind in rebuilt if kind == "family"]
        nb = [(f"{lab} (rebuilt)", p, sm) for lab, p, sm, kind in rebuilt if kind == "neighbourhood"]
    members = fam + (nb if a.neighbourhood else []) + mesh_members(cfg, meshes)
    unknown = sorted(set(a.exclude) - {lab for lab, *_ in members})
    if unknown:
        ap.error(f"--exclude: {unknown} not among the training plants {[lab for lab, *_ in members]}")
    members = [m for m in members if m[0] not in a.exclude]
    from builder.control.margins import alpha_for
    try:
        steps = tuple(float(v) * 1e-3 for v in a.steps.split(","))
    except ValueError:
        ap.error(f"--steps: {a.steps!r}; steps in ms, comma-separated, e.g. 0.5,1,2")
    if not all(cfg.fmu.step_range[0] <= h <= cfg.fmu.step_range[1] for h in steps):
        ap.error(f"--steps: {a.steps} ms; every step within [fmu] step_range = "
                 f"[{cfg.fmu.step_range[0] * 1e3:g}, {cfg.fmu.step_range[1] * 1e3:g}] ms")
    from builder.control.weights import mode_clusters
    clusters = mode_clusters(des.reduced)
    ctx = (cfg, des, members, a.objective,
           alpha_for(cfg.control.gain_margin_floor_db, cfg.control.phase_margin_floor_deg), steps, clusters)
    theta = np.asarray(json.loads(Path(a.start).read_text())["theta"]) if a.start else theta_of(cfg.control, clusters)
    start_f, start_detail = score(theta, ctx, detail=True)
    best, best_f, history = evolve(theta, ctx, a.sigma, a.iterations, seed=a.seed,
                                   log=lambda s: print(s, flush=True))
    f, detail = score(best, ctx, detail=True)
    control = control_of(best, cfg.control, clusters)
    out = {"command": "python -m validation.multimodel_synthesis " + shlex.join(argv if argv is not None else sys.argv[1:]),
           "step_s": STEP_S, "objective": a.objective, "training_plants": [lab for lab, *_ in members], "training_steps_s": list(steps),
           "mode_clusters": [[i + 1 for i in g] for g in clusters],
           "decay_floor_per_s": DECAY_FLOOR_PER_S,
           "start": {"f": start_f, **start_detail}, "best": {"f": f, **detail}, "theta": best.tolist(),
           "control": toml_lines(control), "history": history, "wall_time_s": time.perf_counter() - t0}
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"start: alpha_min {start_detail.get('alpha_min', float('nan')):.4f}, worst radius "
          f"{start_detail.get('worst_radius', float('nan')):.6f}")
    print(f"best:  alpha_min {detail.get('alpha_min', float('nan')):.4f} at {detail.get('alpha_min_at')}, worst radius "
          f"{detail.get('worst_radius', float('nan')):.6f} ({detail.get('worst_member')})")
    print("[control]\n" + out["control"])
    print(f"wrote {a.out} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
