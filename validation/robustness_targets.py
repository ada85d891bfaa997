"""Every robustness target of issue "A controller that holds on a wing that is not its twin"
(item 2, a-g) measured on the shipped default design, met or not (docs/model.md,
"Robustness against the flight point").

The controller is closed, not redesigned, around plants that are not its design model, as
the FMUs run it (builder.control.estimator: the exact sampled loop, the Kalman filter and the
sampled law the controller FMU designs at the host's step, both timing classes):

a. the nominal truth plant, the ladder's largest (every mode below 5 kHz) and the 14
   perturbed wings of validation case parametric_robustness (full rebuilds), at the served
   steps 0.5, 1, 2, 5 and 10 ms;
b. the wing rebuilt at altitude +-1 km and Mach +-0.05;
c. the wing built from meshes of 12 x 36 and 20 x 60 elements per half (its own truth plant
   and sensors): stability, and the steady roll error the other mesh's trim voltage leaves
   (the controller feeds the nominal trim forward: the steady state of the loop with the
   constant voltage error (V*_nominal - V*_mesh) at the plant input);
d. a first-order actuator lag of 0.5 ms between controller and plant (the plant's state
   augmented with the lag), and one step of delay more than the law was designed for (the
   Gauss-Seidel law under Jacobi timing);
e. disk margins at every break on the nominal (the ladder's largest) and the worst perturbed
   wing (by spectral radius) at 1 ms, both classes, against 6 dB / 45 deg; at 2 and 5 ms
   against half the physical bound; and the smallest margin at any break over all 14
   perturbed wings at 1 ms (e_family_margins_1ms: the worst by radius need not be the worst
   by margin);
f. the manoeuvre on the truth plant: roll within 2 % after 2 s, modes 1 and 2 below 10 %
   after 1 s, peak voltage within the field limit, 0.5-10 ms;
g. the roll-rate noise at 1 ms with the configured sensor noise (<= 2 % of the command) and
   the voltages' noise.

    python -m validation.robustness_targets          # validation/report/robustness_targets.json; 2-6 min on a 2-core VM
    python -m validation.robustness_targets --case FILE --out FILE.json   # another case file (a candidate design)
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "report" / "robustness_targets.json"
STEPS = (5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
MASTERS = ("gauss-seidel", "jacobi")
MESHES = ((12, 36), (20, 60))
ACTUATOR_LAG_S = 5e-4
MARGIN_TARGET = (6.0, 45.0)


def _lagged_loop(plant, sensors, est, loop, design, tau: float) -> np.ndarray:
    """truth_closed_loop with a first-order lag tau [s] on every voltage between the
    controller and the plant: the plant's SensorSystem augmented with the lag states,
    x_p' = A x_p + B v, v' = (u - v) / tau, the sensors reading C x_p + D v (v the voltage
    the wing sees), closed by sensor_loop_matrix."""
    from builder.control.estimator import estimator_gain, plant_system, sensor_loop_matrix
    s = plant_system(plant, sensors, est)
    n, m = s.A.shape[0], s.B.shape[1]
    lagged = dataclasses.replace(s, A=np.block([[s.A, s.B], [np.zeros((m, n)), -np.eye(m) / tau]]),
                                 B=np.vstack([np.zeros((n, m)), np.eye(m) / tau]), C=np.hstack([s.C, s.D]),
                                 D=np.zeros_like(s.D))
    Ae, Ly, Bh = est.recursion()
    Kc = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    return sensor_loop_matrix(lagged, Ae, Ly, Bh, Kc, loop.K_u, loop.h, loop.master)


def _rho(M) -> float:
    return float(np.abs(np.linalg.eigvals(M)).max())


def _steady_roll_error(plant, sensors, est, loop, design, dV: np.ndarray) -> float:
    """|dP| / P_d at the steady state of the loop with the constant voltage error dV [V]
    added at the plant's input (truth_closed_loop's state: the plant first)."""
    from builder.control.estimator import plant_system, truth_closed_loop
    from builder.control.sampled import zoh
    M = truth_closed_loop(plant, sensors, est, loop, design)
    s = plant_system(plant, sensors, est)
    _, Gam = zoh(s.A, s.B, loop.h)
    f = np.zeros(M.shape[0])
    f[:Gam.shape[0]] = Gam @ dV
    x = np.linalg.solve(np.eye(M.shape[0]) - M, f)
    return float(abs(x[0]) / plant.roll_rate)


def _manoeuvre(plant, sensors, est, loop, design) -> dict:
    """Target f on a truth plant: builder.control.report.truth_manoeuvre's roll and mode decay."""
    from builder.control.report import truth_manoeuvre
    roll, modes = truth_manoeuvre(plant, sensors, est, loop, design)
    return {"roll_error_after_2s": roll["max_rate_deviation_after_2s"], "modes_after_1s": modes["envelope_after_1s"],
            "peak_voltage_V": max(roll["peak_voltage_V"], modes["peak_voltage_V"])}


def measure(progress=print, case=None) -> dict:
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller, loop_for
    from builder.control.estimator import noise_response, truth_margins, truth_stability
    from builder.control.margins import alpha_for
    from validation.common import other_mesh_wing
    from validation.flight_point_study import _family
    t0 = time.time()
    cfg = config.load_default() if case is None else config.load(case)
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model, ladder=True)
    progress(f"design and ladder {time.time() - t0:.0f} s")
    fam = _family(cfg, model)
    progress(f"{len(fam)} rebuilt wings {time.time() - t0:.0f} s")
    out = {"command": "python -m validation.robustness_targets", "case": cfg.name,
           "flight": {"mach": cfg.flight.mach, "altitude_m": cfg.flight.altitude}, "steps_s": list(STEPS)}

    @functools.lru_cache(maxsize=None)
    def loops_at(h: float) -> dict:
        """{master: (law, estimator)} the controller FMU designs at h, designed once for every target."""
        return {m: loop_for(cfg, des, h, m) for m in MASTERS}
    a, b, f = {}, {}, {}
    for h in STEPS:
        loops = loops_at(h)
        key = f"{h * 1e3:g} ms"
        a[key], b[key] = {}, {}
        for m, (loop, est) in loops.items():
            a[key][m] = {"nominal": truth_stability(des.truth_plant, des.sensors, est, loop, des.reduced)["spectral_radius"],
                         f"ladder {des.ladder[-1].n_modes} modes":
                             truth_stability(des.ladder[-1], des.sensors, est, loop, des.reduced)["spectral_radius"]}
            b[key][m] = {}
            for label, plant, sm, kind in fam:
                rho = truth_stability(plant, sm, est, loop, des.reduced)["spectral_radius"]
                (a if kind == "family" else b)[key][m][label] = rho
            f.setdefault(key, {})[m] = _manoeuvre(des.truth_plant, des.sensors, est, loop, des.reduced)
        progress(f"  {key}: family worst {max(v for per in a[key].values() for v in per.values()):.6f}, "
                 f"neighbourhood worst {max(v for per in b[key].values() for v in per.values()):.6f}")
    out["a_family"], out["b_neighbourhood"], out["f_manoeuvre"] = a, b, f
    # c. other meshes
    c = {}
    h = cfg.fmu.step_size
    loops = loops_at(h)
    for nx, ny in MESHES:
        mmodel, plant, sm = other_mesh_wing(cfg, nx, ny)
        dV = (des.reduced.trim_voltage - plant.trim_voltage) * des.reduced.roll_pattern
        row = {"free_dof": mmodel.n_free, "trim_voltage_V": plant.trim_voltage}
        for m, (loop, est) in loops.items():
            rho = truth_stability(plant, sm, est, loop, des.reduced)["spectral_radius"]
            row[m] = {"spectral_radius": rho,
                      "steady_roll_error": _steady_roll_error(plant, sm, est, loop, des.reduced, dV) if rho < 1 else None}
        c[f"{nx} x {ny}"] = row
        progress(f"  mesh {nx} x {ny}: {row}")
    out["c_other_meshes"] = c
    # d. actuator lag, one step more delay
    worst_label, worst_plant, worst_sm = max(
        ((lab, p, sm) for lab, p, sm, kind in fam if kind == "family"),
        key=lambda t: max(a[f"{h * 1e3:g} ms"][m][t[0]] for m in MASTERS))
    d = {}
    for lab, plant, sm in (("nominal", des.truth_plant, des.sensors), (worst_label, worst_plant, worst_sm)):
        d[lab] = {m: {"lag_0.5ms": _rho(_lagged_loop(plant, sm, est, loop, des.reduced, ACTUATOR_LAG_S))}
                  for m, (loop, est) in loops.items()}
        gs, est = loops["gauss-seidel"]
        d[lab]["gauss-seidel law under jacobi timing"] = truth_stability(
            plant, sm, est, dataclasses.replace(gs, master="jacobi"), des.reduced)["spectral_radius"]
    out["d_lag_and_delay"] = d
    # e. margins
    target = alpha_for(*MARGIN_TARGET)
    e = {}
    for lab, plant, sm in (("nominal (ladder's largest)", des.ladder[-1], des.sensors), (worst_label, worst_plant, worst_sm)):
        for hh in (1e-3, 2e-3, 5e-3):
            for m in MASTERS:
                loop, est = loops_at(hh)[m]
                r = truth_margins(plant, sm, est, loop, des.reduced, points=1200)
                worst = min(r["margins"].items(), key=lambda kv: kv[1]["alpha"])
                need = target if hh <= 1e-3 else 0.5 * r["bound_alpha_one_electrode"]
                e.setdefault(lab, {}).setdefault(f"{hh * 1e3:g} ms", {})[m] = {
                    "worst_break": worst[0], "alpha": worst[1]["alpha"], "gain_margin_dB": worst[1]["gain_margin_dB"],
                    "phase_margin_deg": worst[1]["phase_margin_deg"], "required_alpha": float(need),
                    "met": bool(worst[1]["alpha"] >= need),
                    "every_break": {k: {"alpha": v["alpha"], "gain_margin_dB": v["gain_margin_dB"],
                                        "phase_margin_deg": v["phase_margin_deg"]} for k, v in r["margins"].items()}}
    out["e_margins"] = e
    # e, over the whole family at 1 ms: the plant above is the worst by spectral radius, which
    # need not be the worst by margin (on retune_a: stiffness x 1.05 2.13 dB by radius,
    # stiffness x 0.95 1.51 dB by margin)
    fm = {}
    for lab, plant, sm, kind in fam:
        if kind != "family":
            continue
        for m, (loop, est) in loops_at(1e-3).items():
            for k, v in truth_margins(plant, sm, est, loop, des.reduced, points=700)["margins"].items():
                if lab not in fm or v["alpha"] < fm[lab]["alpha"]:
                    fm[lab] = {"break": f"{k} / {m}", "alpha": v["alpha"], "gain_margin_dB": v["gain_margin_dB"],
                               "phase_margin_deg": v["phase_margin_deg"]}
    worst_fm = min(fm, key=lambda k: fm[k]["alpha"])
    out["e_family_margins_1ms"] = {"per_plant": fm, "worst_plant": worst_fm, **fm[worst_fm]}
    progress(f"  e over the family at 1 ms: worst {worst_fm} {fm[worst_fm]['gain_margin_dB']:.2f} dB / "
             f"{fm[worst_fm]['phase_margin_deg']:.1f} deg ({fm[worst_fm]['break']})")
    # g. noise
    g = {}
    for hh in STEPS:
        for m in MASTERS:
            loop, est = loops_at(hh)[m]
            nr = noise_response(des.truth_plant, des.sensors, est, loop, des.reduced)
            g.setdefault(f"{hh * 1e3:g} ms", {})[m] = {
                "roll_rate_std_rad_per_s": nr["roll_rate_std_rad_per_s"],
                "roll_rate_std_of_command": nr["roll_rate_std_rad_per_s"] / cfg.roll.rate,
                "voltage_std_V": nr["voltage_std_V"]}
    out["g_noise"] = g
    out["voltage_limit_V"] = des.voltage_limit
    out["wall_time_s"] = time.time() - t0
    return out


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m validation.robustness_targets")
    ap.add_argument("--case", default=None, help="a wing case file (default: the default wing)")
    ap.add_argument("--out", default=str(OUT), help=f"the JSON written (default {OUT})")
    a = ap.parse_args(argv)
    out = measure(case=a.case)
    if a.case is not None:
        out["command"] += f" --case {a.case}"
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {a.out} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
