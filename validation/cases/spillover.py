"""Spillover on any richer wing: the sampled loop the FMUs run (the controller FMU's
estimator and law at the design step, under both timing classes) closed around truth
plants of growing size, one reduction with shared coordinates: 30, 60, 120 modes and every
mode of the finite-element model below 5 kHz (378 on the default wing; docs/model.md,
"Truth plants of any size").  This replaces the dense full-order check where it does not
fit (the converged default's 29,377 states; spillover_full_order runs the paper's
state-derivative law densely on the 8 x 24 mesh).

Check: every loop of the ladder is stable (spectral radius < 1, the stability boundary of a
sampled loop) and the spectral radius converges as modes are added: the change from the
second-largest to the largest plant is below CONVERGENCE_TOL.  Value: the largest plant's
spectral radius under the worse timing class; reference 1; the tolerance field states the
convergence bound.
"""

from __future__ import annotations

from builder.control.design import design_controller, robustness

from ..common import CaseResult, wing_model

NAME = "spillover"
SUMMARY = "sensor loop of the FMUs on truth plants of 30, 60, 120 and every mode below 5 kHz: stable, converged"
SOURCE = "stability boundary |z| = 1 of the sampled closed loop; convergence of the spectral radius in the mode count"
CONVERGENCE_TOL = 1e-4
"""Largest change of the spectral radius between the two largest truth plants: a loop
whose spectral radius still moved by more would not be shown converged (measured on the
default wing: 1.1e-6 and 4e-7 for the two timing classes)."""


def run(fast: bool = False) -> CaseResult:
    cfg, model = wing_model(True) if fast else wing_model(False)
    des = design_controller(cfg, model, ladder=True)
    r = robustness(cfg, des)
    rows = r["ladder"]
    worst = max(max(row["gauss-seidel"], row["jacobi"]) for row in rows)
    change = (max(abs(rows[-1][m] - rows[-2][m]) for m in ("gauss-seidel", "jacobi")) if len(rows) > 1
              else 0.0)
    passed = r["ladder_stable"] and change < CONVERGENCE_TOL
    return CaseResult(NAME, f"spectral radius of the sensor loop on the {rows[-1]['modes']}-mode truth plant, "
                      f"{cfg.name}, h = {cfg.fmu.step_size * 1e3:g} ms, worse timing class", float(worst), 1.0,
                      CONVERGENCE_TOL, "-", bool(passed and worst < 1.0),
                      {"ladder": rows, "last_change": change, "convergence_tol": CONVERGENCE_TOL})
