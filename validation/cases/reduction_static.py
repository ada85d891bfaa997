"""Static tip twist under the trim voltage: reduced model vs the full aeroelastic model.

Reference: the full static solution (K_d + K_Ad) q = B_Vd u* p (sparse LU on 14 688 DOF)
and its tip twist alpha(l) = -dw/dx.  Value: the reduced model's static solution
q = T Lambda^-1 F_chi V + R_s V with the static correction on.  Tolerance 1 % (the
issue's); with the correction the two agree to round-off, without it the truncation
error of the static twist is reported too (details).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from builder.control.reduction import modal_reduction
from builder.aero.roll import twist_operator

from ..common import CaseResult, wing_design, wing_modes

NAME = "reduction_static"
SUMMARY = "static tip twist under the trim voltage: reduced (static correction) vs full model"
SOURCE = "the full finite-element static solution (K + K_A) q = B_V V"
TOLERANCE = 0.01


def run(fast: bool = False) -> CaseResult:
    cfg, model, des = wing_design(fast)
    V = model.roll.trim_voltage * model.roll.pattern
    KA = (model.stiffness + model.stiffness_aero).tocsc()
    q_full = spla.spsolve(KA, model.voltage_input @ V)
    tip = twist_operator(model.structure)[-1]
    out = {}
    for corr in (True, False):
        # the design's reduction already is the corrected one when the case file asks for it
        red = des.reduced if corr == cfg.reduction.static_correction else \
            modal_reduction(model, wing_modes(fast), static_correction=corr)
        q_red = red.right @ np.linalg.solve(red.stiffness, red.input @ V) + red.static_residual @ V
        out[corr] = float(tip @ q_red)
    ref = float(tip @ q_full)
    err = abs(out[True] / ref - 1)
    return CaseResult(NAME, f"tip twist at u* = {model.roll.trim_voltage:.4g} V, static correction on, {cfg.name}",
                      out[True], ref, TOLERANCE, "rad", err <= TOLERANCE,
                      {"relative_error": err, "without_correction": out[False],
                       "error_without_correction": out[False] / ref - 1})
