"""Sensor noise: the covariance of the sampled truth loop against a seeded co-simulation of
the FMUs.

With the default sensors and their configured noise densities (before each sensor's
low-pass), builder.control.estimator.noise_response solves the discrete Lyapunov equation
of the truth-plant loop as the FMUs run it (the noise held over each step, through the
low-passes).  The independent check: the committed plant and controller FMUs co-simulated
for SIM_S with the plant's noise inputs driven by seeded white samples (builder.fmi.cosim,
noise_seed), the standard deviations of the voltages and of the true roll rate taken after
the first SETTLE_S.

Check: the voltages' standard deviation agrees with the covariance within 5 % (their
correlation time is that of the flutter-band control, about 10 ms, so a 20 s record holds
some thousand independent samples: 1-2 % sampling error); the roll rate within the larger
of 5 % and three times the standard error of a 20 s estimate, computed from the loop's own
autocovariance (Bartlett; the closed-loop roll pole near -3.6 1/s leaves only ~50
independent samples in 18 s).  Details: the targets of the issue (roll rate std <= 1 % of the
command, voltages <= 10 V, at 1 ms and at 10 ms Jacobi) and the measured figures: not met.
"""

from __future__ import annotations

import numpy as np

from builder.control.design import loop_for
from builder.control.estimator import noise_response

from ..common import CaseResult, wing_design
from .cosim_roll import fmu_dir

NAME = "sensor_noise"
SUMMARY = "roll-rate and voltage noise: covariance of the truth loop vs a seeded 20 s co-simulation of the FMUs"
SOURCE = "seeded co-simulation of the committed FMUs (builder.fmi.cosim) with the configured sensor noise"
SIM_S, SETTLE_S, SEED = 20.0, 2.0, 2026
TOLERANCE = 0.05
TARGET_ROLL, TARGET_V = 0.01, 10.0          # of the command; V


def _std_error_of_std(M: np.ndarray, X0: np.ndarray, row: int, n: int, lags: int = 20000) -> float:
    """Relative standard error of the sample std of state `row` over n samples of the
    stationary loop s_{k+1} = M s_k + w (covariance X0): Bartlett,
    var(s^2) ~ (2 / n) sum_k r_k^2 over all lags, r_k the autocovariance."""
    e = np.zeros(M.shape[0])
    e[row] = 1.0
    v = X0[:, row].copy()
    r0 = v[row]
    total = r0 ** 2
    for _ in range(min(lags, n)):
        v = M @ v
        rk = v[row]
        total += 2 * rk ** 2
        if abs(rk) < 1e-6 * abs(r0):
            break
    var_s2 = 2.0 * total / n
    return float(0.5 * np.sqrt(var_s2) / r0)


def run(fast: bool = False) -> CaseResult:
    from builder.fmi.cosim import cosimulate
    cfg, model, des = wing_design(False)
    h = cfg.fmu.step_size
    pred = noise_response(des.truth_plant, des.sensors, des.estimator, des.loop, des.reduced, covariance=True)
    sim_s = SIM_S                              # fast too: a shorter record cannot hold 5 % (about 4 s of run)
    res = cosimulate(fmu_dir(), sim_s, h, noise_seed=SEED)
    t = res.time
    keep = t >= SETTLE_S
    roll = float(np.std(res["roll_rate"][keep]))
    volts = []
    for i in range(len(pred["voltage_std_V"])):
        v = res[f"V[{i + 1}]"][keep]
        volts.append(float(np.std(v[np.isfinite(v)])))          # the last instant has no voltage held after it
    # the sampling error of the roll-rate std, from the loop's own autocovariance
    M, X = pred.pop("loop_matrix"), pred.pop("covariance")
    n = int(keep.sum())
    se_roll = _std_error_of_std(M, X, 0, n)
    tol_roll = max(TOLERANCE, 3 * se_roll)
    err_v = max(abs(s / p - 1) for s, p in zip(volts, pred["voltage_std_V"]))
    err_r = abs(roll / pred["roll_rate_std_rad_per_s"] - 1)
    # the targets at 1 ms and at 10 ms under Jacobi (covariance figures)
    targets = {}
    for hh, master in ((1e-3, "gauss-seidel"), (1e-2, "jacobi")):
        loop, est = loop_for(cfg, des, hh, master)
        nr = noise_response(des.truth_plant, des.sensors, est, loop, des.reduced)
        targets[f"{hh * 1e3:g} ms {master}"] = {
            "roll_rate_std_rad_per_s": nr["roll_rate_std_rad_per_s"],
            "roll_rate_std_of_command": nr["roll_rate_std_rad_per_s"] / des.reduced.roll_rate,
            "voltage_std_V": nr["voltage_std_V"],
            "met": bool(nr["roll_rate_std_rad_per_s"] <= TARGET_ROLL * des.reduced.roll_rate
                        and max(nr["voltage_std_V"]) <= TARGET_V)}
    passed = err_v <= TOLERANCE and err_r <= tol_roll
    return CaseResult(NAME, f"relative difference of the voltages' std, co-simulation ({sim_s:g} s, seed {SEED}) "
                      f"vs covariance, h = {h * 1e3:g} ms", float(err_v), 0.0, TOLERANCE, "-", bool(passed),
                      {"covariance": pred, "simulation": {"roll_rate_std_rad_per_s": roll, "voltage_std_V": volts,
                                                          "seconds": sim_s, "seed": SEED},
                       "roll_rate_relative_difference": err_r, "roll_rate_tolerance": tol_roll,
                       "roll_rate_std_error_20s": se_roll, "targets": targets})
