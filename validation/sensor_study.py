"""Sensors, estimators and the truth plant of the default wing: the figures of
docs/model.md ("Sensors", "Estimator", "Truth plant and spillover").

For the communication steps 1, 5 and 10 ms and both master orderings, each a design of
its own ([fmu] step_size, master): the sampled closed loop's spectral radius with the
truth plant (30 modes) for the Kalman filter on the truth plant's modes (the default),
the Kalman filter of the design modes only, the modal filter, ideal sensors of the design
coordinates (identity) and the paper's state-derivative feedback, with the modes that go
unstable; the noise-free mode decay and roll manoeuvre on the truth plant; the steady
noise response.  Then, at 1 ms Gauss-Seidel: the default filter (30 modes) against truth
plants of more modes than it carries, and the noise response split by sensor kind.

    python -m validation.sensor_study     # writes validation/report/sensor_study.{json,md}; about 1 min
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path


OUT = Path(__file__).resolve().parent / "report"
STEPS = (1e-3, 5e-3, 1e-2)
MASTERS = ("gauss-seidel", "jacobi")
EXTRA_TRUTH = (40, 60)


def _entry(r: dict) -> dict:
    return {"spectral_radius": r["spectral_radius"], "stable": r["stable"],
            "unstable_modes": sorted({u["mode"] for u in r["unstable"]}),
            "largest_growth_per_s": max([u["growth_per_s"] for u in r["unstable"]], default=None)}


def main(argv=None) -> int:
    from builder import config
    from builder.aeroelastic import build_aeroelastic
    from builder.design import design_controller, sensor_report
    from builder.estimator import identity_estimator, kalman_filter, noise_response, truth_stability
    from builder.sensors import SensorModel
    t0 = time.perf_counter()
    base = config.load_default()
    model = build_aeroelastic(base)
    rows = []
    for h in STEPS:
        for master in MASTERS:
            cfg = config.load_default({"fmu.step_size": h, "fmu.master": master})
            des = design_controller(cfg, model)
            rep = sensor_report(des)
            comp = dict(rep["comparison"])
            comp["identity"] = _entry(truth_stability(des.truth_plant, des.sensors,
                                                      identity_estimator(des.reduced, h), des.loop, des.reduced))
            rows.append({"step_s": h, "master": master, "truth_modes": des.truth_plant.n_modes,
                         "comparison": comp, "mode_decay_after_1s": rep["truth_mode_decay"]["envelope_after_1s"],
                         "roll_deviation_after_2s": rep["truth_manoeuvre"]["max_rate_deviation_after_2s"],
                         "peak_voltage_V": max(rep["truth_manoeuvre"]["peak_voltage_V"],
                                               rep["truth_mode_decay"]["peak_voltage_V"]),
                         "noise": rep["noise_response"]})
            print(f"# {h * 1e3:g} ms {master}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    # the default design against truth plants with more modes than its filter carries,
    # all from one reduction (EXTRA_TRUTH[-1] modes) so that every coordinate is shared
    des = design_controller(base, model)
    big = design_controller(config.load_default({"fmu.plant_modes": EXTRA_TRUTH[-1]}), model)
    n_filter = des.estimator.n_modes
    filt = kalman_filter(big.truth_plant.leading(n_filter), big.sensors, big.loop.h, big.estimator.process_noise)
    beyond = []
    for n_truth in (n_filter,) + EXTRA_TRUTH:
        plant = big.truth_plant.leading(n_truth)
        beyond.append({"truth_modes": plant.n_modes, "filter_modes": n_filter,
                       **_entry(truth_stability(plant, big.sensors, filt, big.loop, big.reduced))})
    # the noise response by sensor kind (the other kinds' noise scaled by 1e-4)
    split = {}
    h, q = des.loop.h, des.estimator.process_noise
    for kind in ("gyro", "accelerometer"):
        specs = tuple(dataclasses.replace(s, noise_density=s.noise_density * (1.0 if s.kind == kind else 1e-4))
                      for s in des.sensors.specs)
        sm = SensorModel(specs, des.sensors.surface_rows)
        est = kalman_filter(des.truth_plant, sm, h, q)
        split[kind] = noise_response(des.truth_plant, sm, est, des.loop, des.reduced)
    out = {"rows": rows, "beyond_the_filter": beyond, "noise_by_kind_1ms": split,
           "seconds": round(time.perf_counter() - t0, 1)}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "sensor_study.json").write_text(json.dumps(out, indent=1) + "\n")
    (OUT / "sensor_study.md").write_text(markdown(out))
    print(markdown(out))
    return 0


def _cell(r: dict) -> str:
    if "unavailable" in r:
        return "n/a"
    s = f"{r['spectral_radius']:.5f}"
    if not r["stable"]:
        s += f" ({', '.join(r['unstable_modes'][:2])}{', ...' if len(r['unstable_modes']) > 2 else ''})"
    return s


def markdown(out: dict) -> str:
    lines = ["# Sensors, estimators and the truth plant (default wing)", "",
             "Generated by `python -m validation.sensor_study`. Spectral radius of the sampled closed loop with the "
             f"truth plant ({out['rows'][0]['truth_modes']} modes), each step and ordering its own design; in "
             "brackets the modes that go unstable.", "",
             "| step | master | Kalman, truth modes (default) | Kalman, design modes | modal filter | ideal sensors "
             "| state derivative (paper) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in out["rows"]:
        c = r["comparison"]
        lines.append(f"| {r['step_s'] * 1e3:g} ms | {r['master']} | {_cell(c['kalman'])} | "
                     f"{_cell(c['kalman_design_modes_only'])} | {_cell(c['modal'])} | {_cell(c['identity'])} | "
                     f"{_cell(c['state'])} |")
    lines += ["", "The default pair on the truth plant, noise-free (mode decay: chi_1 = chi_2 = 1e-5 at rest, "
              "unknown to the filter) and with the configured sensor noise (steady standard deviations of the "
              "closed loop's covariance):", "",
              "| step | master | chi_1, chi_2 after 1 s | max abs(P/P_d - 1) after 2 s | peak V (noise-free) | "
              "roll-rate std, noise | voltage std, noise |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in out["rows"]:
        m, nz = r["mode_decay_after_1s"], r["noise"]
        lines.append(f"| {r['step_s'] * 1e3:g} ms | {r['master']} | {100 * m[0]:.2f} %, {100 * m[1]:.2f} % | "
                     f"{100 * r['roll_deviation_after_2s']:.3f} % | {r['peak_voltage_V']:.0f} V | "
                     f"{nz['roll_rate_std_rad_per_s']:.3f} rad/s | {nz['voltage_std_V'][0]:.1f} V |")
    lines += ["", "The default filter against truth plants with more modes than it carries (1 ms, Gauss-Seidel):", "",
              "| truth plant | filter | spectral radius |", "| --- | --- | --- |"]
    for b in out["beyond_the_filter"]:
        lines.append(f"| {b['truth_modes']} modes | {b['filter_modes']} modes | {_cell(b)} |")
    nk = out["noise_by_kind_1ms"]
    lines += ["", "Noise response at 1 ms by sensor kind (the other kinds' noise scaled by 1e-4): roll-rate std "
              f"{nk['gyro']['roll_rate_std_rad_per_s']:.3f} rad/s from the gyro, "
              f"{nk['accelerometer']['roll_rate_std_rad_per_s']:.3f} rad/s from the accelerometers.", "",
              f"({out['seconds']:.0f} s)", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
