"""Spillover, full order: the paper's reduced-order RSS-LQR (state-derivative feedback)
closed around the full-order finite-element model, where a dense eigen-solve fits (the
sensor loop the FMUs run is checked against truth plants of every mode below 5 kHz by the
case spillover).

The gain K of rss_poles (designed on n_r modes) is applied to the full aeroelastic model
(every mode of the mesh, 1 + 2 nf states), with the modal
coordinates measured by the left-eigenvector projection chi = L^T M q and the algebraic
acceleration loop solved exactly (builder.control.design module docstring).  All eigenvalues come
from one dense eigen-solve, which bounds the mesh: the full case runs on
builder/data/wing_8x24.toml, the default wing on its former 8 x 24 mesh (7,777 states,
about 1.5 minutes on two cores); the converged 16 x 48 default has 29,377 states (a
dense solve of hours and ~13 GiB, refused by builder.control.design.spillover).  The fast case
runs on the paper's mesh.  The open loop (the default's flutter pair at Re = +80.6 1/s) is checked by
rss_poles and roll_rate.

Check: every closed-loop eigenvalue has Re < 0.  Value: the least-damped closed-loop
eigenvalue's real part [1/s]; reference 0 (the stability boundary).  The case file's
structural damping matters here: with none (the paper's model) the thickness and in-plane
modes above 100 kHz sit on the imaginary axis, and the acceleration feedback splits a
nearly repeated pair of them at 206 kHz into +-170 1/s (found by this dense solve and
confirmed by shift-invert Arnoldi about 206 kHz); the default wing's 0.1 % stiffness-
proportional damping removes that (docs/model.md).
"""

from __future__ import annotations

import numpy as np

from builder.control.design import spillover

from ..common import CaseResult, spillover_design, wing_design

NAME = "spillover_full_order"
SUMMARY = "reduced-order RSS-LQR on the full-order model: all closed-loop eigenvalues stable"
SOURCE = "stability boundary Re s = 0 of the full-order closed loop"


def run(fast: bool = False) -> CaseResult:
    cfg, model, des = wing_design(True) if fast else spillover_design()
    s = spillover(model, des)
    ld = s.least_damped
    red_cl = des.rss.poles()[1]
    # The retained band: closed-loop eigenvalues of the full model with |Im| up to the
    # reduced model's highest frequency; their least damping tells whether the controlled
    # modes kept what the reduced design promised.
    band = s.closed_loop[np.abs(s.closed_loop.imag) <= 1.05 * np.abs(red_cl.imag).max()]
    return CaseResult(NAME, f"max Re of the full-order closed-loop eigenvalues, {cfg.name}", float(ld.real), 0.0,
                      0.0, "1/s", s.stable,
                      {"n_states": int(s.closed_loop.size),
                       "least_damped_closed_loop": [ld.real, ld.imag],
                       "least_damped_frequency_Hz": abs(ld.imag) / (2 * np.pi),
                       "retained_band_max_real_full": float(band.real.max()),
                       "retained_band_max_real_reduced": float(red_cl.real.max())})
