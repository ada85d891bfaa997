"""Eigenvalues of the reduced modal model vs the full aeroelastic model of the default wing.

Reference: the lowest eigenvalues s of the full first-order pencil
M q'' + (C_A + C_s) q' + (K + K_A) q = 0 (14 688 DOF, shift-invert Arnoldi, builder.aero.flutter), an
independent computation on the unreduced matrices.  Value: the eigenvalues of the
reduced model's modal block [0 I; -Lambda -C_chi].  Tolerance 0.5 % (relative distance
to the nearest full eigenvalue, worst mode): truncation couples the retained modes to
the dropped ones only through C_chi, whose effect on the low modes is far smaller.
"""

from __future__ import annotations

import numpy as np

from builder.aero.flutter import pencil_eigenvalues

from ..common import CaseResult, wing_design

NAME = "reduction_eigs"
SUMMARY = "reduced-model eigenvalues vs the lowest eigenvalues of the full aeroelastic model"
SOURCE = "the full finite-element pencil, shift-invert Arnoldi (no truncation)"
TOLERANCE = 0.005


def run(fast: bool = False) -> CaseResult:
    cfg, model, des = wing_design(fast)
    red = des.reduced                       # the case file's reduction, shared with the control cases
    A, _ = red.state_matrices()
    s_red = np.linalg.eigvals(A[1:, 1:])
    s_red = np.array(sorted(s_red[s_red.imag >= 0], key=abs))
    s_full = pencil_eigenvalues(model.mass, model.stiffness, model.aero.stiffness_unit, model.aero.damping_unit,
                                model.lam, model.g, n_modes=2 * red.n_modes, C0=model.damping_structural)
    nearest = np.array([s_full[np.argmin(np.abs(s_full - s))] for s in s_red])
    err = np.abs(s_red - nearest) / np.abs(nearest)
    return CaseResult(NAME, f"max relative eigenvalue error, {red.n_modes} modes, {cfg.name}", float(err.max()), 0.0,
                      TOLERANCE, "-", bool(err.max() <= TOLERANCE),
                      {"reduced": [str(np.round(s, 4)) for s in s_red], "full": [str(np.round(s, 4)) for s in nearest],
                       "relative_error": err.tolist()})
