"""Decay of the first and second flexible modes under the RSS-LQR (paper Figs 16-17).

From an initial disturbance chi_1 = chi_2 = 1e-5 (80 um of tip deflection) (the real pair of the lowest, fluttering
mode shape, all else at rest) the closed loop of rss_poles is simulated with
python-control.  Value: the larger envelope max |chi_i(t)| over 1 s <= t <= 1.2 s relative
to the initial amplitude; it must be at most 0.5 (a clear decay; the open loop grows
e^(74.6 t) there).  The closed-loop damping ratios of the poles are reported.
"""

from __future__ import annotations

import numpy as np

from ..common import CaseResult
from .roll_rate import closed_loop_response

NAME = "mode_decay"
SUMMARY = "first and second flexible modes decay under the RSS-LQR"
SOURCE = "paper Figs 16-17: the first and second modes decay under the RSS-LQR"
LIMIT = 0.5
AMPLITUDE = 1e-5


def run(fast: bool = False) -> CaseResult:
    cfg, red, d, t, x, volts = closed_loop_response(fast, AMPLITUDE, t_end=1.2)
    win = t >= 1.0
    env = [float(np.abs(x[1 + i, win]).max() / AMPLITUDE) for i in (0, 1)]
    cl = np.linalg.eigvals(d.closed_loop)
    zeta = sorted({round(float(-z.real / abs(z)), 6) for z in cl if abs(z.imag) > 0})
    value = max(env)
    return CaseResult(NAME, f"envelope of chi_1, chi_2 after 1 s / initial, {cfg.name}", value, 0.0, LIMIT, "-",
                      value <= LIMIT and cl.real.max() < 0,
                      {"envelope_after_1s": env, "closed_loop_damping_ratios": zeta,
                       "peak_voltage_V": float(np.abs(volts).max())})
