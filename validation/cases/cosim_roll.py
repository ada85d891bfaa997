"""The co-simulated FMUs reproduce the roll manoeuvre and the mode decay (paper Figs 13-17).

The plant and controller FMUs of fmus/ (the default wing; in fast mode too: they are
prebuilt) run under the FMI-conformant master builder.fmi.cosim at 1 ms.  Reference: the
continuous-time closed loop of the same design (python-control, builder.control.design), an
independent integration of the same equations without sampling.  Value: the largest
deviation of the co-simulated roll rate from it over 0..4 s, relative to P_d; tolerance
1 % (the issue's figure; the continuous law sampled is first order in the step: 1 ms x
the largest roll acceleration, ~10 rad/s^2, bounds it by ~0.7 %, measured 0.12 %; the
default sampled-data design, optimal for the same cost on the sampled loop, measured
0.0053 %; the ZOH-exact plant adds nothing).
Also required: P within 1 % of 1.5 rad/s after 2 s, and the envelope of chi_1, chi_2
after 1 s of the mode-decay run below half the initial value.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from builder.fmi.cosim import MODE_AMPLITUDE, cosimulate, plot_runs
from builder.control.design import closed_loop_response, roll_start

from ..common import CaseResult, wing_design

NAME = "cosim_roll"
SUMMARY = "co-simulated FMUs: roll to 1.5 rad/s and mode decay vs the continuous closed loop"
SOURCE = "continuous-time closed loop of the same design (python-control); paper Figs 13-17"
TOLERANCE = 0.01
STEP = 1e-3


@functools.lru_cache(maxsize=1)
def fmu_dir() -> Path:
    """The committed fmus/ of a checkout; in an installed package (no fmus/ beside it) the
    default wing's FMUs are built once into a temporary folder."""
    here = Path(__file__).resolve().parents[2] / "fmus"
    if (here / "smartwing_plant.fmu").is_file():
        return here
    import tempfile

    from builder import config
    from builder.fmi.build import build
    out = Path(tempfile.mkdtemp(prefix="smartwing_cosim_roll_"))
    build(config.load_default(), out, progress=lambda *_: None)
    return out


@functools.lru_cache(maxsize=1)
def runs():
    """The roll and mode-decay co-simulations, run once per process (run() and plots())."""
    fmus = fmu_dir()
    roll = cosimulate(fmus, 4.0, STEP)
    modes = cosimulate(fmus, 1.2, STEP, plant_parameters={"roll_rate_0": 1.5, "chi_0[1]": MODE_AMPLITUDE,
                                                          "chi_0[2]": MODE_AMPLITUDE})
    return {"roll": roll, "modes": modes}


def run(fast: bool = False) -> CaseResult:
    _, _, des = wing_design(False)                 # the FMUs are the default wing's, fast or not
    r = runs()
    roll, modes = r["roll"], r["modes"]
    x, _ = closed_loop_response(des, roll.time, roll_start(des))
    P_ct = x[0] + des.reduced.roll_rate
    Pd = des.reduced.roll_rate
    P = roll["roll_rate"]
    dev = float(np.max(np.abs(P - P_ct)) / Pd)
    hold = float(np.max(np.abs(P[roll.time >= 2.0] / Pd - 1)))
    late = modes.time >= 1.0
    env = [float(np.max(np.abs(modes[f"chi[{i}]"][late])) / MODE_AMPLITUDE) for i in (1, 2)]
    passed = dev <= TOLERANCE and hold <= 0.01 and max(env) <= 0.5
    return CaseResult(NAME, "max |P_cosim - P_continuous| / P_d over 0..4 s, 1 ms step, default wing", dev, 0.0,
                      TOLERANCE, "-", passed,
                      {"max_deviation_after_2s": hold, "mode_envelope_after_1s": env,
                       "macro_steps_per_s": roll.steps / roll.wall_s,
                       "peak_voltage_V": float(np.nanmax(np.abs(roll.values[:, -2:])))})


def plots(result: CaseResult, out_dir) -> list:
    return plot_runs(runs(), out_dir, "co-simulated FMUs:")
