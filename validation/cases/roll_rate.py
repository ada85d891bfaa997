"""Closed-loop roll manoeuvre of the default wing (paper Figs 13-15), continuous time.

The reduced plant x = [dP, chi, chi'] under the RSS-LQR law u = -K x' (weights of
rss_poles) is simulated with python-control from rest (P = 0, i.e. dP = -P_d) at the
trim voltage u* p plus the feedback.  Checks: the open loop is unstable (flutter pair),
the closed loop is stable, and P stays within 0.5 % of P_d = 1.5 rad/s after the
transient (from SETTLE_S on; the slowest closed-loop roll dynamics decay well before).
The peak electrode voltage must stay below the configured limit, control.field_limit
(default 30 V/um, the maximum operating field of PVDF film, Measurement Specialties, Piezo
Film Sensors Technical Manual) times the thinnest layer (0.5 mm): 15 kV.
"""

from __future__ import annotations

import numpy as np

from builder.control.design import closed_loop_response as simulate, mode_start, roll_start

from ..common import CaseResult, wing_design

NAME = "roll_rate"
SUMMARY = "closed-loop roll rate reaches and holds 1.5 rad/s (RSS-LQR), open loop unstable"
SOURCE = "design requirement P_d = 1.5 rad/s (paper Section VII); PVDF field limit 30 V/um (Measurement Specialties)"
TOLERANCE = 0.005
SETTLE_S = 2.0
T_END_S = 4.0


def closed_loop_response(fast: bool, mode_amplitude=None, t_end=T_END_S):
    """Roll manoeuvre from rest, or (mode_amplitude given) the mode-decay run: (cfg,
    reduced, rss, t, x, volts) on a 1 ms grid."""
    cfg, _, des = wing_design(fast)
    x0 = roll_start(des) if mode_amplitude is None else mode_start(des, mode_amplitude)
    t = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    x, volts = simulate(des, t, x0)
    return cfg, des.reduced, des.rss, t, x, volts


def run(fast: bool = False) -> CaseResult:
    cfg, red, d, t, x, volts = closed_loop_response(fast)
    P = x[0] + red.roll_rate
    ol, cl = d.poles()
    after = t >= SETTLE_S
    dev = float(np.max(np.abs(P[after] / red.roll_rate - 1)))
    limit = cfg.voltage_limit
    peak = float(np.abs(volts).max())
    passed = dev <= TOLERANCE and cl.real.max() < 0 and (fast or ol.real.max() > 0) and peak <= limit
    return CaseResult(NAME, f"max |P/P_d - 1| for t >= {SETTLE_S} s, {cfg.name}", dev, 0.0, TOLERANCE, "-", passed,
                      {"P_at_1s": float(P[np.searchsorted(t, 1.0)]), "P_final": float(P[-1]),
                       "open_loop_max_real": float(ol.real.max()), "closed_loop_max_real": float(cl.real.max()),
                       "peak_voltage_V": peak, "voltage_limit_V": limit, "trim_voltage_V": red.trim_voltage})
