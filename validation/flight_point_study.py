"""The flight point against robustness: the trade-off curve of issue "A controller that holds
on a wing that is not its twin", item 3 (docs/model.md, "Robustness against the flight point").

For each altitude of ALTITUDES at the default wing's Mach number, the whole chain is rebuilt
there (finite elements, piston theory, trim, the deformed structure, the design model and
the 30-mode truth plant) and the controller FMU's design at [fmu] step_size (the sampled
RSS-LQR of both timing classes and the Kalman filter) is closed, not redesigned, around:

* the family: the 14 perturbed wings of validation case parametric_robustness (stiffness
  and mass +-5 %, e31 and e36 +-10 %, damping 0.05 % / 0.5 %, sensors moved +-5 mm, sensor
  gains +-5 %), each a full rebuild with its own truth plant and sensors;
* the flight neighbourhood: the wing rebuilt at altitude +-1 km and Mach +-0.05.

Each loop is the exact sampled closed loop of builder.control.estimator.truth_stability.
Reported per altitude: q / q_F (q_F of the parametric model at that Mach, the build's
definition), the open-loop growth rate of the fluttering pair, and for each design of
DESIGNS the worst spectral radius over the family and over family + neighbourhood, with the
count of stable loops (both timing classes).  DESIGNS are the nominal design (the case
file's weights, process noise 1e-10) and LQG retunes found by random searches over the
weights, the process noise, the regulator's and the filter's prescribed degree of
stability and loop-transfer recovery (the knobs of sampled_design and kalman_filter),
listed with the search that found them; the best of them at each altitude is what an LQG
that trusts one model reaches.

    python -m validation.flight_point_study     # validation/report/flight_point_study.{json,png}; ~24 min on a busy 2-core VM
    python -m validation.flight_point_study --plot-only    # the figure again from the JSON
    python -m validation.flight_point_study --margins      # the actuation-margin panel (flight_point_margins.json; ~3 min)
    python -m validation.flight_point_study --regulator-margin [ALT]   # the regulator's own return difference
    python -m validation.flight_point_study --ltr [ALT]    # loop-transfer recovery on the 14 wings (default 36.5 km)
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "report"
ALTITUDES = (30000.0, 34000.0, 36500.0, 38500.0, 40200.0, 41200.0)
"""Geometric altitudes [m] at Mach 2: q / q_F from about 5.1 (the default point) to 1.05."""
MASTERS = ("gauss-seidel", "jacobi")

DESIGNS = {
    "nominal": {},
    # best of 40 random draws at 40.2 km (seed 40200): the 28 family loops and the nominal stable
    "retune_a": {"process_noise": 6.5e-8, "voltage_weight_x": 28.2, "modal_energy_weight_x": 23.6,
                 "roll_rate_weight_x": 2.08, "input_noise": 0.1},
    # best of 40 random draws at 36.5 km (seed 36500): 19 of 28 family loops stable
    "retune_b": {"process_noise": 3.5e-8, "voltage_weight_x": 16.2, "modal_energy_weight_x": 14.2,
                 "roll_rate_weight_x": 0.99, "input_noise": 0.1, "filter_decay_rate": 10.0,
                 "regulator_decay_rate": 5.0},
    # the best at 1.05-1.25 q_F: process noise 1e-7 with the case's weights
    "process_noise_1e-7": {"process_noise": 1e-7},
    # filter and regulator with a prescribed degree of stability (30 and 5 1/s)
    "decay_30_5": {"process_noise": 2.2e-9, "voltage_weight_x": 5.2, "modal_energy_weight_x": 30.9,
                   "roll_rate_weight_x": 1.39, "filter_decay_rate": 30.0, "regulator_decay_rate": 5.0},
    # heavier modal-energy weight, larger process noise
    "energy_x10_q1e-5": {"process_noise": 1e-5, "voltage_weight_x": 10.0, "modal_energy_weight_x": 10.0},
}
"""Design name -> the changes from the case file: multipliers of its weights (*_x), the
process noise, the filter's input noise q_u [V^2/Hz] and the decay rates [1/s]."""


BASE_CONTROL = {"voltage_weight": 1e-3, "roll_rate_weight": 1e4, "modal_energy_weight": 3e5, "process_noise": 1e-10,
                "modal_energy_scale": (), "process_noise_scale": ()}
"""The weights and process noise that DESIGNS' "nominal" and multipliers refer to: the case
file's of 2026-12-20 (the design of Mach 2, 30 km; builder/data/wing_30km.toml), fixed here
so that the study reproduces whatever the default case holds.  The default case since then
is "retune_a" at 40.2 km."""


def _designed(cfg, des, spec: dict, h: float):
    """{master: (SampledLoop, Estimator)} of one DESIGNS entry on the design model of cfg."""
    from builder.control.design import state_weight, weights
    from builder.control.estimator import kalman_filter
    from builder.control.sampled import sampled_design
    b = BASE_CONTROL
    ctl = dataclasses.replace(cfg.control, voltage_weight=b["voltage_weight"] * spec.get("voltage_weight_x", 1.0),
                              modal_energy_weight=b["modal_energy_weight"] * spec.get("modal_energy_weight_x", 1.0),
                              roll_rate_weight=b["roll_rate_weight"] * spec.get("roll_rate_weight_x", 1.0),
                              process_noise=b["process_noise"], input_noise=0.0)
    c = ctl
    tuned = dataclasses.replace(cfg, control=ctl)
    A, B = des.reduced.state_matrices()
    Q, R = weights(tuned, des.reduced)
    Qx = state_weight(tuned, des.reduced)
    est = kalman_filter(des.truth_plant, des.sensors, h, spec.get("process_noise", c.process_noise),
                        decay_rate=spec.get("filter_decay_rate", 0.0), input_noise=spec.get("input_noise", 0.0))
    return {m: (sampled_design(A, B, Q, R, h, m, Qx, decay_rate=spec.get("regulator_decay_rate", 0.0)), est)
            for m in MASTERS}


def _family(cfg, model):
    """[(label, truth plant, SensorModel, kind)] of the 14 perturbed wings and the 4 neighbours."""
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import truth_and_design
    from builder.control.parametric import flight_condition
    from builder.control.sensors import sensor_model
    from validation.cases.parametric_robustness import perturbed_plants
    out = [(label, plant, sm, "family") for label, plant, sm in perturbed_plants(cfg, model)]
    M, z = cfg.flight.mach, cfg.flight.altitude
    for label, (m2, z2) in (("altitude +1 km", (M, z + 1000.0)), ("altitude -1 km", (M, z - 1000.0)),
                            ("Mach +0.05", (M + 0.05, z)), ("Mach -0.05", (M - 0.05, z))):
        ncfg = dataclasses.replace(cfg, flight=flight_condition(m2, z2))
        nmodel = build_aeroelastic(ncfg)
        out.append((label, truth_and_design(ncfg, nmodel)[0], sensor_model(ncfg, nmodel), "neighbourhood"))
    return out


def altitude_point(altitude: float, progress=print) -> dict:
    from builder.control.estimator import truth_stability
    from builder.control.parametric import flutter_boundary, parametric_model
    cfg, model, des = _at(altitude)
    h = cfg.fmu.step_size
    q_F = flutter_boundary(parametric_model(model, des.truth_plant), cfg.flight)[0]
    growth = float(np.linalg.eigvals(des.reduced.state_matrices()[0]).real.max())
    family = _family(cfg, model)
    progress(f"  {altitude / 1e3:g} km: q/q_F = {cfg.flight.dynamic_pressure / q_F:.3g}, growth {growth:.1f} 1/s, "
             f"{len(family)} plants built")
    row = {"altitude_m": altitude, "mach": cfg.flight.mach, "q_Pa": cfg.flight.dynamic_pressure, "q_F_Pa": q_F,
           "q_over_q_F": cfg.flight.dynamic_pressure / q_F, "open_loop_growth_per_s": growth, "designs": {}}
    for name, spec in DESIGNS.items():
        try:
            loops = _designed(cfg, des, spec, h)
        except ArithmeticError as exc:
            row["designs"][name] = {"error": str(exc)}
            continue
        rho = {m: {"nominal": truth_stability(des.truth_plant, des.sensors, est, loop, des.reduced)["spectral_radius"]}
               for m, (loop, est) in loops.items()}
        for label, plant, sm, _ in family:
            for m, (loop, est) in loops.items():
                rho[m][label] = truth_stability(plant, sm, est, loop, des.reduced)["spectral_radius"]
        fam = [rho[m][lab] for m in MASTERS for lab, *_, kind in family if kind == "family"]
        allr = fam + [rho[m][lab] for m in MASTERS for lab, *_, kind in family if kind == "neighbourhood"]
        nominal = [rho[m]["nominal"] for m in MASTERS]
        row["designs"][name] = {"spectral_radius": rho, "nominal_worst": max(nominal),
                                "family_worst": max(fam), "family_stable": sum(r < 1 for r in fam),
                                "family_count": len(fam), "with_neighbourhood_worst": max(allr),
                                "with_neighbourhood_stable": sum(r < 1 for r in allr),
                                "with_neighbourhood_count": len(allr)}
        d = row["designs"][name]
        progress(f"    {name}: nominal {d['nominal_worst']:.5f}, family {d['family_worst']:.5f} "
                 f"({d['family_stable']}/{d['family_count']}), +neighbourhood {d['with_neighbourhood_worst']:.5f} "
                 f"({d['with_neighbourhood_stable']}/{d['with_neighbourhood_count']})")
    ok = {n: d for n, d in row["designs"].items() if "error" not in d}
    row["best_retune"] = min((n for n in ok if n != "nominal"), key=lambda n: ok[n]["family_worst"])
    return row


MARGINS_OUT = OUT / "flight_point_margins.json"


def margin_curve(altitudes=ALTITUDES, progress=print) -> list:
    """The disk margins of every DESIGNS entry on the nominal truth plant at each altitude
    (1 ms, both classes; builder.control.estimator.truth_margins): the smallest over every
    break and the actuation's (both electrodes at once), the worst class.  No family
    rebuilds: about 30 s an altitude."""
    from builder.control.estimator import truth_margins
    from builder.control.parametric import flutter_boundary, parametric_model
    rows = []
    for z in altitudes:
        cfg, model, des = _at(z)
        q_F = flutter_boundary(parametric_model(model, des.truth_plant), cfg.flight)[0]
        row = {"altitude_m": z, "q_over_q_F": cfg.flight.dynamic_pressure / q_F, "designs": {}}
        for name, spec in DESIGNS.items():
            try:
                loops = _designed(cfg, des, spec, cfg.fmu.step_size)
            except ArithmeticError as exc:
                row["designs"][name] = {"error": str(exc)}
                continue
            mm = {m: truth_margins(des.truth_plant, des.sensors, est, loop, des.reduced)["margins"]
                  for m, (loop, est) in loops.items()}
            worst = min(((m, k, v["alpha"]) for m, d in mm.items() for k, v in d.items()), key=lambda t: t[2])
            row["designs"][name] = {"alpha_min": worst[2], "alpha_min_break": f"{worst[1]} / {worst[0]}",
                                    "alpha_actuation_all": min(d["actuation_all"]["alpha"] for d in mm.values())}
        progress(f"  {z / 1e3:g} km: " + ", ".join(f"{n} {d.get('alpha_actuation_all', float('nan')):.3f}"
                                                 for n, d in row["designs"].items()))
        rows.append(row)
    return sorted(rows, key=lambda r: r["q_over_q_F"])


LTR_INPUT_NOISE = (1e-2, 1.0, 1e2)
"""q_u [V^2/Hz] of the loop-transfer-recovery sweep (--ltr): the filter's process noise
q_u B B^T on the voltages, with the case file's process noise and 1e-7."""


def _at(altitude: float):
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    from builder.control.parametric import flight_condition
    base = config.load_default()
    cfg = dataclasses.replace(base, flight=flight_condition(base.flight.mach, altitude),
                              control=dataclasses.replace(base.control, **BASE_CONTROL, input_noise=0.0))
    model = build_aeroelastic(cfg)
    return cfg, model, design_controller(cfg, model)


def regulator_return_difference(altitude: float, points: int = 3000) -> dict:
    """min over the frequency of sigma_min(I + L(e^jwh)) of the sampled regulator (Gauss-Seidel
    class, 1 ms) with the design model's own state, the loop broken at both electrodes:
    L(z) = K_x (zI - Phi)^-1 Gamma, a guaranteed gain margin [1 / (1 + s), 1 / (1 - s)]."""
    cfg, _, des = _at(altitude)
    loop = des.loop
    n = loop.Phi.shape[0]
    h = loop.h
    w = 2 * np.pi * np.geomspace(0.1, 0.499 / h, points)
    smin = np.array([np.linalg.svd(np.eye(loop.K_x.shape[0]) + loop.K_x @ np.linalg.solve(
        np.exp(1j * om * h) * np.eye(n) - loop.Phi, loop.Gamma), compute_uv=False).min() for om in w])
    i = int(smin.argmin())
    s = float(smin[i])
    return {"altitude_m": altitude, "sigma_min": s, "at_Hz": float(w[i] / (2 * np.pi)),
            "gain_margin": [1 / (1 + s), 1 / (1 - s) if s < 1 else float("inf")]}


def ltr_sweep(altitude: float, progress=print) -> list:
    """The family's worst radius with loop-transfer recovery (LTR_INPUT_NOISE) at one altitude."""
    from builder.control.estimator import truth_stability
    cfg, model, des = _at(altitude)
    family = [f for f in _family(cfg, model) if f[3] == "family"]
    rows = []
    for q in (BASE_CONTROL["process_noise"], 1e-7):
        for qu in LTR_INPUT_NOISE:
            loops = _designed(cfg, des, {"process_noise": q, "input_noise": qu}, cfg.fmu.step_size)
            rho = [truth_stability(p, sm, est, loop, des.reduced)["spectral_radius"]
                   for _, p, sm, _ in family for loop, est in loops.values()]
            rows.append({"process_noise": q, "input_noise": qu, "family_worst": max(rho),
                         "family_stable": sum(r < 1 for r in rho), "family_count": len(rho)})
            progress(f"  q = {q:g}, q_u = {qu:g}: worst {max(rho):.5f}, {rows[-1]['family_stable']}/{len(rho)}")
    return rows


def plot(rows: list, path, margins: list | None = None) -> None:
    """The two panels of the radius and the stable count against q / q_F; with `margins`
    (margin_curve's rows) a third: the actuation margin of the designs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x = [r["q_over_q_F"] for r in rows]
    fig, ax = plt.subplots(1, 3 if margins else 2, figsize=(16 if margins else 11, 4.2))
    for key, style, lab in (("nominal", "o-", "nominal LQG (case file)"),):
        ax[0].plot(x, [r["designs"][key]["family_worst"] for r in rows], style, label=lab)
    ax[0].plot(x, [r["designs"][r["best_retune"]]["family_worst"] for r in rows], "s-",
               label="best LQG retune (DESIGNS)")
    ax[0].plot(x, [r["designs"][r["best_retune"]]["with_neighbourhood_worst"] for r in rows], "s--",
               label="best retune, with altitude +-1 km, Mach +-0.05")
    ax[0].axhline(1.0, color="k", lw=0.8)
    ax[0].set_xlabel("q / q_F  (Mach 2; the altitude labelled at each point)")
    ax[0].set_ylabel("worst spectral radius, both timing classes, h = 1 ms")
    ax[0].set_title("Robust radius over the 14 perturbed wings")
    for r, xi in zip(rows, x):
        ax[0].annotate(f"{r['altitude_m'] / 1e3:g} km", (xi, r["designs"]["nominal"]["family_worst"]),
                       textcoords="offset points", xytext=(0, 6), ha="center", fontsize=7)
    ax[0].legend(fontsize=7)
    ax[1].plot(x, [r["designs"]["nominal"]["family_stable"] for r in rows], "o-", label="nominal LQG")
    ax[1].plot(x, [r["designs"][r["best_retune"]]["family_stable"] for r in rows], "s-", label="best LQG retune")
    ax[1].axhline(rows[0]["designs"]["nominal"]["family_count"], color="k", lw=0.8, ls=":")
    ax[1].set_xlabel("q / q_F")
    ax[1].set_ylabel("stable loops of 28 (14 wings x 2 timing classes)")
    ax[1].set_title("Stable members of the family")
    ax[1].legend(fontsize=7)
    if margins:
        xm = [r["q_over_q_F"] for r in margins]
        best = {r["altitude_m"]: r["best_retune"] for r in rows}
        ax[2].plot(xm, [r["designs"]["nominal"].get("alpha_actuation_all", np.nan) for r in margins], "o-",
                   label="nominal LQG (30 km case file)")
        ax[2].plot(xm, [r["designs"].get(best.get(r["altitude_m"], "retune_a"), {}).get("alpha_actuation_all", np.nan)
                        for r in margins], "s-", label="best LQG retune (as the left panel)")
        ax[2].plot(xm, [r["designs"]["retune_a"].get("alpha_actuation_all", np.nan) for r in margins], "^:",
                   label="retune_a (the shipped design at 40.2 km until 2026-12-21)")
        synth = OUT / "multimodel_synthesis.json"
        at = [r for r in margins if r["altitude_m"] == 40200.0]
        if synth.exists() and at:
            a = json.loads(synth.read_text())["best"]["alpha"]
            ax[2].plot([at[0]["q_over_q_F"]], [min(v for k, v in a.items() if k.startswith("actuation_all/"))], "*",
                       ms=12, color="C3", label="multi-model synthesis (the shipped design; validation/multimodel_synthesis.py)")
        from builder.control.margins import alpha_for
        for db, deg, ls, lab in ((6.0, 45.0, "-", "6 dB / 45 deg (MIL-F-9490D)"), (3.0, 20.0, "--", "3 dB / 20 deg (the build's floor)")):
            ax[2].axhline(alpha_for(db, deg), color="k", lw=0.8, ls=ls, label=lab)
        ax[2].set_xlabel("q / q_F")
        ax[2].set_ylabel("disk margin alpha, both actuators at once, worst class")
        ax[2].set_title("Actuation margin (nominal truth plant, 1 ms)")
        ax[2].set_ylim(0.0, 0.9)
        ax[2].legend(fontsize=7, loc="upper right")
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator
    for a in ax:
        a.set_xscale("log")
        a.xaxis.set_major_locator(FixedLocator([1.0, 1.2, 1.5, 2.0, 3.0, 5.0]))
        a.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        a.xaxis.set_minor_locator(NullLocator())
        a.xaxis.set_minor_formatter(NullFormatter())
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["--regulator-margin"], ["--ltr"]):
        z = float(argv[1]) if len(argv) > 1 else 36500.0
        out = regulator_return_difference(z) if argv[0] == "--regulator-margin" else ltr_sweep(z)
        print(json.dumps(out, indent=1))
        return 0
    if argv[:1] == ["--margins"]:                   # the actuation-margin curve (third panel)
        t0 = time.perf_counter()
        rows = margin_curve()
        MARGINS_OUT.write_text(json.dumps({"command": "python -m validation.flight_point_study --margins",
                                           "step_s": 1e-3, "points": rows,
                                           "wall_time_s": time.perf_counter() - t0}, indent=1) + "\n")
        argv = ["--plot-only"]
    if argv[:1] == ["--plot-only"]:                 # redraw the figure from the JSON
        margins = json.loads(MARGINS_OUT.read_text())["points"] if MARGINS_OUT.exists() else None
        plot(json.loads((OUT / "flight_point_study.json").read_text())["points"], OUT / "flight_point_study.png",
             margins)
        return 0
    alts = tuple(float(a) for a in argv) or ALTITUDES
    t0 = time.perf_counter()
    rows = []
    for z in alts:
        rows.append(altitude_point(z))
        print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows.sort(key=lambda r: r["q_over_q_F"])
    OUT.mkdir(exist_ok=True)
    (OUT / "flight_point_study.json").write_text(json.dumps(
        {"command": "python -m validation.flight_point_study", "step_size_s": 1e-3, "designs": DESIGNS,
         "points": rows, "wall_time_s": time.perf_counter() - t0}, indent=1))
    plot(rows, OUT / "flight_point_study.png", json.loads(MARGINS_OUT.read_text())["points"]
         if MARGINS_OUT.exists() else None)
    print(f"wrote {OUT / 'flight_point_study.json'} and .png in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
