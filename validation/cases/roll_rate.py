"""Closed-loop roll manoeuvre of the default wing (paper Figs 13-15), continuous time.

The reduced plant x = [dP, chi, chi'] under the RSS-LQR law u = -K x' (weights of
rss_poles) is simulated with python-control from rest (P = 0, i.e. dP = -P_d) at the
trim voltage u* p plus the feedback.  Checks: the open loop is unstable (flutter pair),
the closed loop is stable, and P stays within 0.5 % of P_d = 1.5 rad/s after the
transient (from SETTLE_S on; the slowest closed-loop roll dynamics decay well before).
The peak electrode voltage is reported against the PVDF limit: 30 V/um maximum operating
field (Measurement Specialties, Piezo Film Sensors Technical Manual) times the 0.5 mm
layer thickness, 15 kV.
"""

from __future__ import annotations

import control
import numpy as np

from ..common import CaseResult
from .rss_poles import design

NAME = "roll_rate"
SUMMARY = "closed-loop roll rate reaches and holds 1.5 rad/s (RSS-LQR), open loop unstable"
TOLERANCE = 0.005
SETTLE_S = 2.0
T_END_S = 4.0
FIELD_LIMIT_V_PER_M = 30e6


def closed_loop_response(fast: bool, x0_modes=None, t_end=T_END_S):
    cfg, red, d = design(fast)
    Acl = d.closed_loop
    n = Acl.shape[0]
    x0 = np.zeros(n)
    x0[0] = -red.roll_rate
    if x0_modes is not None:
        x0[0] = 0.0
        for i, v in x0_modes.items():
            x0[1 + i] = v
    t = np.linspace(0.0, t_end, int(t_end * 1000) + 1)
    resp = control.initial_response(control.ss(Acl, np.zeros((n, 1)), np.eye(n), np.zeros((n, 1))), T=t, X0=x0)
    x = resp.states
    volts = red.trim_voltage * red.roll_pattern[:, None] - d.K @ (Acl @ x)
    return cfg, red, d, t, x, volts


def run(fast: bool = False) -> CaseResult:
    cfg, red, d, t, x, volts = closed_loop_response(fast)
    P = x[0] + red.roll_rate
    ol, cl = d.poles()
    after = t >= SETTLE_S
    dev = float(np.max(np.abs(P[after] / red.roll_rate - 1)))
    layer = min(l.thickness for l in cfg.layers)
    limit = FIELD_LIMIT_V_PER_M * layer
    peak = float(np.abs(volts).max())
    passed = dev <= TOLERANCE and cl.real.max() < 0 and (fast or ol.real.max() > 0) and peak <= limit
    return CaseResult(NAME, f"max |P/P_d - 1| for t >= {SETTLE_S} s, {cfg.name}", dev, 0.0, TOLERANCE, "-", passed,
                      {"P_at_1s": float(P[np.searchsorted(t, 1.0)]), "P_final": float(P[-1]),
                       "open_loop_max_real": float(ol.real.max()), "closed_loop_max_real": float(cl.real.max()),
                       "peak_voltage_V": peak, "voltage_limit_V": limit, "trim_voltage_V": red.trim_voltage})
