"""Steady roll rate and roll time constant of the default wing under a prescribed linear
twist, against the strip-theory closed forms (ERRATA 1-3).

A twist alpha(y) = theta_tip y / l (antisymmetric, nose-up on the right half) is imposed
as the displacement w = -alpha(y) (x - c/2).  Strip theory, C_La = 4 / sqrt(M^2 - 1):

    I dP/dt + q c C_La (2 l^3 / 3) P / U = q c C_La int_{-l}^{l} alpha y dy
    steady:  P l / U = theta_tip            (i.e. p b / 2V = theta_tip, b = 2 l)
    time constant:  tau = I U / (q c C_La 2 l^3 / 3),  I = m (l^2 / 3 + h^2 / 12)

for the uniform rectangular plate of mass m rotating about its root chord (x) axis.  The
code computes the twist from the FE displacements (chordwise least squares at each node
row), the moment integral with the piecewise-linear rule and I = r^T M r from the
consistent mass matrix; all three are exact for these fields, so the tolerance, 0.5 %
(the issue's), is far above the expected round-off.
"""

from __future__ import annotations

import numpy as np

from builder import config
from builder.aero.roll import lift_slope, moment_weights, roll_inertia, twist_operator
from builder.fe.structure import build_structure

from ..common import CaseResult, relative_errors

NAME = "roll_strip_theory"
SUMMARY = "steady roll rate and roll time constant under a linear twist vs strip theory"
SOURCE = "strip-theory closed forms with the Ackeret lift slope 4 / sqrt(M^2 - 1)"
THETA_TIP = 0.01   # rad
TOLERANCE = 0.005


def run(fast: bool = False) -> CaseResult:
    cfg = config.load_paper_mesh() if fast else config.load_default()
    model = build_structure(cfg)
    g, fl = cfg.geometry, cfg.flight
    X = model.mesh.nodes
    alpha = THETA_TIP * X[:, 1] / g.semi_span
    U = np.zeros_like(X)
    U[:, 2] = -alpha * (X[:, 0] - g.chord / 2)
    u = U.ravel()[model.free_dofs]
    y = config.span_stations(g, cfg.mesh)
    moment = float(moment_weights(y) @ twist_operator(model) @ u)        # int alpha y dy [m^2]
    y2 = (y[-1] ** 3 - y[0] ** 3) / 3.0
    I_fe = roll_inertia(model)
    qcc = fl.dynamic_pressure * g.chord * lift_slope(fl.mach)
    p_ss = fl.velocity * moment / y2
    tau = fl.velocity * I_fe / (qcc * y2)
    l, h = g.semi_span, cfg.thickness
    m = model.global_matrices.total_mass
    I_closed = m * (l**2 / 3 + h**2 / 12)
    ref = [THETA_TIP * fl.velocity / l, fl.velocity * I_closed / (qcc * 2 * l**3 / 3)]
    err = relative_errors([p_ss, tau], ref)
    return CaseResult(NAME, f"[steady roll rate P (rad/s), roll time constant (s)] for theta_tip = "
                      f"{THETA_TIP} rad, {cfg.name}", [p_ss, tau], ref, TOLERANCE, "rad/s, s",
                      bool(np.all(err <= TOLERANCE)),
                      {"relative_error": err.tolist(), "inertia_fe": I_fe, "inertia_closed": I_closed})
