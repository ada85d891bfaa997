"""The design report of one wing case (builder.control.design): a JSON-ready record of the
design (plant, weights, gains, poles, trim, the default manoeuvre's peak voltages, the
multiloop margins, the sensors and estimator, the truth-plant ladder and margins, the
full-order spillover when computed), its readable summary, the checks the build refuses
on (failed_checks) and the files written (write_report)."""

from __future__ import annotations

import json

import numpy as np

from ..aero.aeroelastic import AeroelasticModel
from ..config import WingConfig
from ..errors import ModelError
from .design import (REPORT_MANOEUVRE_S, REPORT_MODE_AMPLITUDE, ControllerDesign, Spillover, closed_loop_response, estimator_at,
                     loop_for, mode_start, multiloop_margins,
                     noise_tradeoff, return_difference, robustness, robustness_summary, roll_start)
from .estimator import truth_stability
from .family import family_stability
from .sampled import simulate

# ----------------------------------------------------------------------------------
# Design report
# ----------------------------------------------------------------------------------



def _cplx(z) -> list:
    return [[float(v.real), float(v.imag)] for v in np.asarray(z).ravel()]


def design_report(cfg: WingConfig, model: AeroelasticModel, design: ControllerDesign,
                  spill: Spillover | None = None) -> dict:
    """JSON-ready record of a design: plant, weights, gains, poles, trim, the peak
    voltages of the default manoeuvre (roll from rest) and of the mode-decay run, the
    multiloop margins and, when given, the full-order spillover result.  Units in keys."""
    red, rss = design.reduced, design.rss
    ol, cl = rss.poles()
    t = np.linspace(0.0, REPORT_MANOEUVRE_S, int(REPORT_MANOEUVRE_S * 1000) + 1)
    x_roll, v_roll = closed_loop_response(design, t, roll_start(design))
    x_mode, v_mode = closed_loop_response(design, t[t <= 1.2], mode_start(design, REPORT_MODE_AMPLITUDE))
    P = x_roll[0] + red.roll_rate
    after = t >= 2.0
    omega = np.geomspace(1e-2, 1e4, 400)
    margins = multiloop_margins(return_difference(design, omega).min())
    rep = {
        "case": cfg.name, "source": cfg.source,
        "flight": {"mach": cfg.flight.mach, "altitude_m": cfg.flight.altitude,
                   "dynamic_pressure_Pa": cfg.flight.dynamic_pressure, "velocity_m_per_s": cfg.flight.velocity},
        "model": {"free_dof": model.n_free, "retained_modes": red.n_modes,
                  "static_correction": bool(np.any(red.static_residual)),
                  "retained_frequencies_Hz": [float(v) for v in red.frequencies_hz]},
        "roll": {"desired_rate_rad_per_s": red.roll_rate, "damping_a_per_s": red.roll_a,
                 "gain_b_rad_per_s2_per_V": [float(v) for v in red.roll_input],
                 "trim_voltage_V": red.trim_voltage, "pattern": [float(v) for v in red.roll_pattern],
                 "electrodes": list(red.electrode_names)},
        "weights": {"Q_diagonal": [float(v) for v in np.diag(rss.Q)], "R_diagonal_per_V2": [float(v) for v in np.diag(rss.R)]},
        "gain": {"K_V_per_unit_xdot": rss.K.tolist(),
                 "columns": ["dP_dot"] + [f"chi_dot[{i + 1}]" for i in range(red.n_modes)]
                            + [f"chi_ddot[{i + 1}]" for i in range(red.n_modes)]},
        "poles": {"open_loop_per_s": _cplx(ol), "closed_loop_per_s": _cplx(cl),
                  "open_loop_max_real_per_s": float(ol.real.max()), "closed_loop_max_real_per_s": float(cl.real.max())},
        "manoeuvre": {"duration_s": REPORT_MANOEUVRE_S, "roll_rate_at_1s_rad_per_s": float(P[1000]),
                      "max_rate_deviation_after_2s": float(np.max(np.abs(P[after] / red.roll_rate - 1))),
                      "peak_voltage_V": float(np.abs(v_roll).max())},
        "mode_decay": {"initial_chi": REPORT_MODE_AMPLITUDE, "peak_voltage_V": float(np.abs(v_mode).max()),
                       "envelope_after_1s": [float(np.abs(x_mode[1 + i, -201:]).max() / REPORT_MODE_AMPLITUDE)
                                             for i in (0, 1)]},
        "voltage_limit_V": design.voltage_limit,
        "field_limit_V_per_m": cfg.control.field_limit,
        "margins": margins,
    }
    rep["checks"] = {"open_loop_unstable": rep["poles"]["open_loop_max_real_per_s"] > 0,
                     "closed_loop_stable": rep["poles"]["closed_loop_max_real_per_s"] < 0,
                     "peak_voltage_within_limit": max(rep["manoeuvre"]["peak_voltage_V"],
                                                      rep["mode_decay"]["peak_voltage_V"]) <= design.voltage_limit}
    if design.loop is not None:
        rep["sampled"] = sampled_report(design)
        rep["checks"]["sampled_loop_stable"] = rep["sampled"]["spectral_radius"] < 1.0
        rep["checks"]["peak_voltage_within_limit"] = max(
            rep["sampled"]["manoeuvre"]["peak_voltage_V"], rep["sampled"]["mode_decay"]["peak_voltage_V"]) \
            <= design.voltage_limit
    if design.truth is not None:
        rep["sensors"] = sensor_report(design)
        rep["checks"]["truth_plant_stable"] = bool(design.truth["stable"])
    rob = robustness(cfg, design)
    if rob:
        rep["robustness"] = {k: v for k, v in rob.items() if not k.startswith("_")}
        rep["checks"]["largest_truth_plant_stable"] = bool(rob["ladder_stable"])
        rep["checks"]["disk_margins_above_floors"] = bool(rob["margins_above_floors"])
        rep["robustness"]["wing_family"] = family_report(cfg, model, design)
        rep["checks"]["wing_family_stable"] = bool(rep["robustness"]["wing_family"]["family_stable"])
        rep["noise_tradeoff"] = noise_tradeoff(cfg, design)
    if spill is not None:
        ld = spill.least_damped
        rep["spillover"] = {"full_order_states": int(spill.closed_loop.size), "stable": spill.stable,
                            "least_damped_per_s": [ld.real, ld.imag],
                            "open_loop_max_real_per_s": (float(spill.open_loop.real.max())
                                                         if spill.open_loop.size else None)}
        rep["checks"]["full_order_closed_loop_stable"] = spill.stable
    return rep


def family_report(cfg: WingConfig, model: AeroelasticModel, design: ControllerDesign) -> dict:
    """The loop at [fmu] step_size, both timing classes, on the projected wing family and the
    flight neighbourhood (builder.control.family; the full rebuilds are validation case
    parametric_robustness)."""
    h = cfg.fmu.step_size
    est = estimator_at(cfg, design, h)
    loops = {m: loop_for(cfg, design, h, m, est) for m in ("gauss-seidel", "jacobi")}
    out = family_stability(cfg, model, design.truth_plant, design.sensors, design.reduced, loops)
    out["step_size_s"] = h
    return out


def sampled_report(design: ControllerDesign) -> dict:
    """The loop that the FMUs run (design.loop), simulated exactly at its sampling
    instants: the roll manoeuvre from rest (4 s) and the mode decay (1.2 s) as in the
    continuous report, with peak voltages (before the FMU's clipping), the roll error
    after 2 s and the mode envelope after 1 s; the spectral radius; the stability map's
    largest stable steps."""
    loop, red = design.loop, design.reduced
    h = loop.h
    n_roll, n_mode = int(round(REPORT_MANOEUVRE_S / h)), int(round(1.2 / h))
    x, u = simulate(loop, roll_start(design), n_roll)
    xm, um = simulate(loop, mode_start(design, REPORT_MODE_AMPLITUDE), n_mode)
    V_trim = red.trim_voltage * red.roll_pattern
    P = x[:, 0] + red.roll_rate
    t = np.arange(n_roll + 1) * h
    tm = np.arange(n_mode + 1) * h
    return {
        "law": loop.law, "master": loop.master, "step_size_s": h, "spectral_radius": loop.spectral_radius,
        "largest_stable_step_s": design.largest_stable_step,
        "gain_K_x": loop.K_x.tolist(), "gain_K_u": loop.K_u.tolist(),
        "manoeuvre": {"max_rate_deviation_after_2s": float(np.max(np.abs(P[t >= 2.0] / red.roll_rate - 1))),
                      "peak_voltage_V": float(np.abs(u + V_trim).max())},
        "mode_decay": {"peak_voltage_V": float(np.abs(um + V_trim).max()),
                       "envelope_after_1s": [float(np.abs(xm[tm >= 1.0, 1 + i]).max() / REPORT_MODE_AMPLITUDE)
                                             for i in (0, 1)]},
        "stability_map": {law: {m: {"largest_stable_step_s": r["largest_stable_step_s"],
                                    "stable_on_grid": r["stable_on_grid"]} for m, r in per.items()}
                          for law, per in design.stability.items()},
    }


def truth_summary(r: dict) -> dict:
    """The report's entry of a builder.control.estimator.truth_stability result: spectral radius,
    stability, the filter's modes, the unstable modes by name and the fastest growth."""
    return {"spectral_radius": r["spectral_radius"], "stable": r["stable"], "estimator_modes": r["estimator_modes"],
            "unstable_modes": sorted({u["mode"] for u in r["unstable"]}),
            "largest_growth_per_s": max([u["growth_per_s"] for u in r["unstable"]], default=None)}


def estimator_comparison(design: ControllerDesign) -> dict:
    """The sampled closed loop's spectral radius with the truth plant for every way of
    feeding the gain: the Kalman filter on the truth plant's modes (the default), on the
    design modes only, the modal filter (when the layout allows one) and the paper's
    state-derivative feedback; each with the modes that go unstable."""
    from .estimator import kalman_filter, modal_filter
    red, plant, sensors, loop = design.reduced, design.truth_plant, design.sensors, design.loop
    from ..config import ControlSpec
    h, q = loop.h, design.estimator.process_noise or ControlSpec().process_noise
    out = {}
    if design.estimator.kind == "kalman":        # the design's own filter and its check
        out["kalman"] = truth_summary(design.truth)
    for label, make in (("kalman", lambda: kalman_filter(plant, sensors, h, q)),
                        ("kalman_design_modes_only", lambda: kalman_filter(red, sensors, h, q)),
                        ("modal", lambda: modal_filter(red, sensors, h, q))):
        if label in out:
            continue
        try:
            out[label] = truth_summary(truth_stability(plant, sensors, make(), loop, red))
        except ModelError as exc:
            out[label] = {"unavailable": str(exc)}
    out["state"] = truth_summary(truth_stability(plant, None, None, loop, red))
    return out


def sensor_report(design: ControllerDesign) -> dict:
    """The sensors, the estimator and the truth plant of a design: the layout, the
    observability of the design modes, the estimator's steady error of the roll rate, the
    truth-plant loop (spectral radius, unstable modes), the estimator comparison and,
    with sensors, the noise-free manoeuvre and mode decay on the truth plant."""
    sensors, plant, loop, est = design.sensors, design.truth_plant, design.loop, design.estimator
    h = loop.h
    rep = {"feedback": design.feedback,
           "layout": [{"name": sp.name, "kind": sp.kind, "x_m": sp.x, "y_m": sp.y, "unit": sp.unit,
                       "noise_density_per_sqrt_Hz": sp.noise_density, "noise_std_at_step": float(sd)}
                      for sp, sd in zip(sensors.specs, sensors.noise_std(h))],
           "truth_plant": {"modes": plant.n_modes, "highest_frequency_Hz": float(plant.frequencies_hz.max()),
                           **truth_summary(design.truth)},
           "comparison": estimator_comparison(design) if est is not None else {}}
    if design.observability is not None:
        modes = [o for o in design.observability if o["mode"] != "roll rate dP"]
        worst = min(modes or design.observability, key=lambda o: o["seen"])
        roll = [o["seen"] for o in design.observability if o["mode"] == "roll rate dP"]
        rep["observability"] = {"least_seen_mode": worst["mode"], "least_seen": worst["seen"],
                                "roll_rate_seen": roll[0] if roll else None}
    if design.drop_one is not None:
        # each sensor dropped (the controller's fault isolation): the design modes the others
        # cannot see (docs/faults.md, "Fault tolerance"); those sensors are not droppable
        rep["drop_one_sensor"] = {"per_sensor": design.drop_one,
                                  "not_droppable": [d["sensor"] for d in design.drop_one if d["blind"]]}
    if est is not None:
        red = design.reduced
        from .estimator import noise_response
        rep["estimator"] = {"kind": est.kind, "modes": est.n_modes, "states": est.n_states,
                            "process_noise": est.process_noise,
                            "roll_rate_error_std_rad_per_s": float(np.sqrt(est.error_covariance[0, 0]))}
        rep["noise_response"] = noise_response(plant, sensors, est, loop, design.reduced)
        rep["truth_manoeuvre"], rep["truth_mode_decay"] = truth_manoeuvre(plant, sensors, est, loop, red)
    return rep


def truth_manoeuvre(plant, sensors, est, loop, design_model) -> tuple[dict, dict]:
    """The noise-free manoeuvre on a truth plant as the FMUs run it (run_loop): the roll from
    rest over REPORT_MANOEUVRE_S (max |P/P_d - 1| after 2 s, peak voltage) and the mode decay
    from chi_1 = chi_2 = REPORT_MODE_AMPLITUDE at the trimmed roll over 1.2 s (each mode's
    envelope after 1 s against its start, peak voltage)."""
    from .estimator import run_loop
    h, red = loop.h, design_model
    n = 1 + 2 * plant.n_modes
    steps = int(round(REPORT_MANOEUVRE_S / h))
    x0 = np.zeros(n)
    x0[0] = -red.roll_rate
    roll = run_loop(plant, sensors, est, loop, red, x0, steps)
    x0m = np.zeros(n)
    x0m[1:3] = REPORT_MODE_AMPLITUDE
    modes = run_loop(plant, sensors, est, loop, red, x0m, int(round(1.2 / h)))
    t = np.arange(steps + 1) * h
    tm = np.arange(modes["x"].shape[0]) * h
    V_trim = red.trim_voltage * red.roll_pattern
    return ({"max_rate_deviation_after_2s": float(np.max(np.abs((roll["x"][t >= 2.0, 0] + red.roll_rate)
                                                                / red.roll_rate - 1))),
             "peak_voltage_V": float(np.abs(roll["u"] + V_trim).max())},
            {"envelope_after_1s": [float(np.abs(modes["x"][tm >= 1.0, 1 + i]).max() / REPORT_MODE_AMPLITUDE)
                                   for i in (0, 1)],
             "peak_voltage_V": float(np.abs(modes["u"] + V_trim).max())})


def failed_checks(rep: dict) -> list[str]:
    """The design_report checks that failed (an open loop that is stable is no failure)."""
    return [k for k, v in rep["checks"].items() if not v and k != "open_loop_unstable"]


def report_summary(rep: dict) -> str:
    """Readable text of a design_report."""
    r, p, m = rep["roll"], rep["poles"], rep["manoeuvre"]
    mg = rep["margins"]
    lines = [
        f"RSS-LQR design: {rep['case']}  ({rep['source']})",
        f"  flight        Mach {rep['flight']['mach']:g}, q = {rep['flight']['dynamic_pressure_Pa']:.1f} Pa",
        f"  model         {rep['model']['free_dof']} free DOF -> {rep['model']['retained_modes']} modal coordinates "
        f"({', '.join(f'{f:.2f}' for f in rep['model']['retained_frequencies_Hz'])} Hz), static correction "
        f"{'on' if rep['model']['static_correction'] else 'off'}",
        f"  roll          P_d = {r['desired_rate_rad_per_s']:g} rad/s, a = {r['damping_a_per_s']:.4g} 1/s, "
        f"trim u* = {r['trim_voltage_V']:.2f} V",
        f"  weights       Q = diag({', '.join(f'{v:g}' for v in sorted(set(rep['weights']['Q_diagonal'])))}), "
        f"R = {rep['weights']['R_diagonal_per_V2'][0]:g} I  [V^-2]",
        f"  poles         open-loop max Re {p['open_loop_max_real_per_s']:+.3f} 1/s -> closed-loop max Re "
        f"{p['closed_loop_max_real_per_s']:+.3f} 1/s",
        f"  gain          |K| max {np.abs(np.asarray(rep['gain']['K_V_per_unit_xdot'])).max():.4g} V per unit x'",
        f"  manoeuvre     P(1 s) = {m['roll_rate_at_1s_rad_per_s']:.4f} rad/s, max |P/P_d - 1| after 2 s "
        f"{100 * m['max_rate_deviation_after_2s']:.3f} %, peak {m['peak_voltage_V']:.1f} V",
        f"  mode decay    chi_1,2(0) = {rep['mode_decay']['initial_chi']:g}: envelope after 1 s "
        f"{', '.join(f'{100 * e:.2f} %' for e in rep['mode_decay']['envelope_after_1s'])}, "
        f"peak {rep['mode_decay']['peak_voltage_V']:.1f} V",
        f"  voltage limit {rep['voltage_limit_V']:.0f} V ({rep['field_limit_V_per_m'] / 1e6:g} V/um x thinnest layer)",
        f"  margins       min sigma(I + L) = {mg['sigma_min_I_plus_L']:.3f}: gain x[{mg['gain_margin_down']:.3f}, "
        f"{mg['gain_margin_up']:.3g}], phase +-{mg['phase_margin_deg']:.1f} deg (simultaneous, all loops)",
    ]
    if "spillover" in rep:
        s = rep["spillover"]
        lines.append(f"  spillover     full order ({s['full_order_states']} states): "
                     f"{'stable' if s['stable'] else 'UNSTABLE'}, least-damped eigenvalue "
                     f"{s['least_damped_per_s'][0]:+.3e} {s['least_damped_per_s'][1]:+.1f}j 1/s")
    if "sampled" in rep:
        sm = rep["sampled"]
        lim = {f"{law}/{m}": (f">= {r['largest_stable_step_s'] * 1e3:.3g}" if r["stable_on_grid"] else
                              f"{r['largest_stable_step_s'] * 1e3:.3g}")
               for law, per in sm["stability_map"].items() for m, r in per.items()}
        lines.append(f"  sampled loop  {sm['law']} law, {sm['master']} master, h = {sm['step_size_s'] * 1e3:g} ms: "
                     f"spectral radius {sm['spectral_radius']:.6f}; max |P/P_d - 1| after 2 s "
                     f"{100 * sm['manoeuvre']['max_rate_deviation_after_2s']:.3f} %, peak "
                     f"{sm['manoeuvre']['peak_voltage_V']:.1f} V; modes after 1 s "
                     f"{', '.join(f'{100 * e:.2f} %' for e in sm['mode_decay']['envelope_after_1s'])}, peak "
                     f"{sm['mode_decay']['peak_voltage_V']:.1f} V")
        lines.append("  stable steps  " + ", ".join(f"{k} up to {v} ms" for k, v in lim.items()))
    if "sensors" in rep:
        lines += sensor_summary(rep["sensors"])
    if "robustness" in rep:
        lines += robustness_summary(rep["robustness"])
    if rep.get("noise_tradeoff"):
        tr = rep["noise_tradeoff"]
        best = min(tr["grid"], key=lambda p: p["roll_rate_std_rad_per_s"])
        lines.append(f"  noise trade  roll_rate_weight x process_noise over {len(tr['grid'])} points: roll-rate std "
                     f"{min(p['roll_rate_std_rad_per_s'] for p in tr['grid']):.3g}-"
                     f"{max(p['roll_rate_std_rad_per_s'] for p in tr['grid']):.3g} rad/s, voltages "
                     f"{min(p['voltage_std_V'] for p in tr['grid']):.1f}-{max(p['voltage_std_V'] for p in tr['grid']):.1f} V "
                     f"(the least roll noise, {best['roll_rate_std_rad_per_s']:.3g} rad/s, leaves the modes at "
                     f"{100 * best['mode_envelope_after_1s']:.1f} % after 1 s); targets "
                     f"{tr['targets']['roll_rate_std_rad_per_s']:.3g} rad/s and {tr['targets']['voltage_std_V']:g} V "
                     "NOT met anywhere on the grid (noise_tradeoff.png)" if not any(
                         p["roll_rate_std_rad_per_s"] <= tr["targets"]["roll_rate_std_rad_per_s"] and
                         p["voltage_std_V"] <= tr["targets"]["voltage_std_V"] for p in tr["grid"]) else
                     "  noise trade  a grid point meets the noise targets (noise_tradeoff.png)")
    failed = failed_checks(rep)
    lines.append("  checks        " + ("all passed" if not failed else "FAILED: " + ", ".join(failed)))
    return "\n".join(lines)


def _truth_text(r: dict) -> str:
    if "unavailable" in r:
        return "unavailable (" + r["unavailable"].split(";")[0] + ")"
    text = f"spectral radius {r['spectral_radius']:.6f}"
    if not r["stable"]:
        text += f", UNSTABLE: {', '.join(r['unstable_modes'])} (up to {r['largest_growth_per_s']:+.3g} 1/s)"
    return text


def sensor_summary(s: dict) -> list[str]:
    kinds = [e["kind"] for e in s["layout"]]
    counts = ", ".join(f"{kinds.count(k)} {k}{'s' if kinds.count(k) > 1 else ''}" for k in dict.fromkeys(kinds))
    tp = s["truth_plant"]
    lines = [f"  feedback      {s['feedback']}; sensors: {counts}",
             f"  truth plant   {tp['modes']} modes (up to {tp['highest_frequency_Hz']:.1f} Hz): {_truth_text(tp)}"]
    if "estimator" in s:
        e = s["estimator"]
        lines.append(f"  estimator     {e['kind']} on {e['modes']} modes ({e['states']} states); steady roll-rate "
                     f"error std {e['roll_rate_error_std_rad_per_s']:.2e} rad/s; least-seen design mode "
                     f"{s['observability']['least_seen_mode']} at {s['observability']['least_seen']:.2f} of the "
                     "best-seen (PBH, noise-weighted)")
        m, d = s["truth_manoeuvre"], s["truth_mode_decay"]
        lines.append(f"  truth loop    max |P/P_d - 1| after 2 s {100 * m['max_rate_deviation_after_2s']:.3f} %, peak "
                     f"{m['peak_voltage_V']:.1f} V; modes after 1 s "
                     f"{', '.join(f'{100 * v:.2f} %' for v in d['envelope_after_1s'])} (noise-free)")
        if "drop_one_sensor" in s:
            nd = s["drop_one_sensor"]["not_droppable"]
            least = min(s["drop_one_sensor"]["per_sensor"], key=lambda d: d["least_seen"])
            lines.append(f"  drop one      fault isolation may drop any one sensor: " if not nd else
                         f"  drop one      not droppable (a design mode unobservable without it): {', '.join(nd)}; ")
            lines[-1] += (f"least-seen with one dropped: {least['least_seen_mode']} at {least['least_seen']:.2g} of "
                          f"the best-seen, without {least['sensor']} (PBH, noise-weighted)")
        nr = s["noise_response"]
        lines.append(f"  sensor noise  steady std of the roll rate {nr['roll_rate_std_rad_per_s']:.3g} rad/s, of the "
                     f"voltages {', '.join(f'{v:.3g}' for v in nr['voltage_std_V'])} V (covariance of the truth loop)")
        for label, r in s["comparison"].items():
            lines.append(f"    with {label:<26s} {_truth_text(r)}")
    return lines


def write_report(rep: dict, out_dir) -> tuple:
    """design_report.json and design_summary.txt in out_dir; returns the two paths."""
    from pathlib import Path
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pj, pt = out / "design_report.json", out / "design_summary.txt"
    pj.write_text(json.dumps(rep, indent=1) + "\n")
    pt.write_text(report_summary(rep) + "\n")
    return pj, pt
