"""The controller against the real wing, over the served steps: the figures of
docs/model.md ("Sensor dynamics", "Truth plants of any size", "Margins", "Sensor noise").

One design of the default wing (the build's: the truth-plant ladder of 30, 60, 120 and
every mode below 5 kHz from one reduction).  For each step of STEPS and both timing
classes, the law and estimator the controller FMU designs there: the spectral radius on
every truth plant of the ladder, the disk margins on the largest (each electrode, both at
once, the gyro) with the bound no controller beats, the steady noise of the roll rate and
the voltages (covariance, the plant FMU's 30-mode truth plant) and the noise-free mode
decay (the FMUs' first prior included).  Then the same at 1 ms without the sensors'
low-passes (filter = "none"), for the comparison.

    python -m validation.robust_study     # writes validation/report/robust_study.{json,md}; about 4 min
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "report"
STEPS = (5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
MASTERS = ("gauss-seidel", "jacobi")


def point(cfg, des, h, master, margins=True):
    from builder.control.design import loop_for
    from builder.control.estimator import noise_response, run_loop, truth_margins, truth_stability
    loop, est = loop_for(cfg, des, h, master)
    row = {"step_ms": h * 1e3, "timing": master,
           "ladder": {p.n_modes: truth_stability(p, des.sensors, est, loop, des.reduced)["spectral_radius"]
                      for p in des.ladder}}
    if margins:
        m = truth_margins(des.ladder[-1], des.sensors, est, loop, des.reduced)
        row["margins"] = {k: {"alpha": v["alpha"], "gain_margin_dB": v["gain_margin_dB"],
                              "phase_margin_deg": v["phase_margin_deg"], "frequency_Hz": v["frequency_Hz"]}
                          for k, v in m["margins"].items()}
        row["bound_alpha_one_electrode"] = m["bound_alpha_one_electrode"]
    nr = noise_response(des.truth_plant, des.sensors, est, loop, des.reduced)
    row["roll_rate_std_rad_per_s"] = nr["roll_rate_std_rad_per_s"]
    row["voltage_std_V"] = max(nr["voltage_std_V"])
    n_p = des.truth_plant.n_modes
    x0 = np.zeros(1 + 2 * n_p)
    x0[1:3] = 1e-5
    steps = int(round(1.2 / h))
    x = run_loop(des.truth_plant, des.sensors, est, loop, des.reduced, x0, steps)["x"]
    t = np.arange(steps + 1) * h
    row["mode_envelope_after_1s"] = [float(v) for v in np.abs(x[t >= 1.0, 1:3]).max(axis=0) / 1e-5]
    return row


def main(argv=None) -> int:
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    t0 = time.perf_counter()
    cfg = config.load_default()
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model, ladder=True)
    rows = [point(cfg, des, h, m) for h in STEPS for m in MASTERS]
    unf = dataclasses.replace(cfg, sensors=tuple(dataclasses.replace(s, filter="none", filter_order=0)
                                                  for s in cfg.sensors))
    des_u = design_controller(unf, model, ladder=True)
    rows_u = [point(unf, des_u, 1e-3, m, margins=False) for m in MASTERS]
    out = {"ladder_modes": [p.n_modes for p in des.ladder],
           "ladder_highest_Hz": [float(p.frequencies_hz.max()) for p in des.ladder],
           "rows": rows, "without_lowpass": rows_u, "seconds": time.perf_counter() - t0}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "robust_study.json").write_text(json.dumps(out, indent=1) + "\n")
    lad = out["ladder_modes"]
    lines = ["# The controller against the real wing (python -m validation.robust_study)", "",
             f"Truth plants of {', '.join(map(str, lad))} modes (up to {out['ladder_highest_Hz'][-1]:.0f} Hz); margins "
             f"on the {lad[-1]}-mode plant (balanced disk: alpha, gain margin, phase margin).", "",
             "| step | timing | spectral radius, " + ", ".join(f"{n} modes" for n in lad) +
             " | electrode 1 | electrode 2 | both at once | gyro | bound (one electrode) | roll-rate std | voltage std "
             "| chi_1, chi_2 after 1 s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def mg(v):
        return f"{v['alpha']:.3f}: {v['gain_margin_dB']:.2f} dB / {v['phase_margin_deg']:.1f} deg"
    for r in rows:
        m = r["margins"]
        lines.append(f"| {r['step_ms']:g} ms | {r['timing']} | " + " / ".join(f"{r['ladder'][n]:.5f}" for n in lad) +
                     f" | {mg(m['electrode_1'])} | {mg(m['electrode_2'])} | {mg(m['all_electrodes'])} | {mg(m['gyro'])} | "
                     f"{r['bound_alpha_one_electrode']:.3f} | {r['roll_rate_std_rad_per_s']:.4f} rad/s | "
                     f"{r['voltage_std_V']:.1f} V | {100 * r['mode_envelope_after_1s'][0]:.2f} %, "
                     f"{100 * r['mode_envelope_after_1s'][1]:.2f} % |")
    lines += ["", "Without the low-passes (filter = \"none\" on every sensor), 1 ms:", "",
              "| timing | spectral radius, " + ", ".join(f"{n} modes" for n in [p.n_modes for p in des_u.ladder]) + " |",
              "| --- | --- |"]
    for r in rows_u:
        lines.append(f"| {r['timing']} | " + " / ".join(f"{v:.4f}" for v in r["ladder"].values()) + " |")
    lines.append(f"\n({out['seconds']:.0f} s)")
    (OUT / "robust_study.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
