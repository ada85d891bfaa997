"""Parametric robustness of the sensor loop: the nominal controller FMU's law and
estimator (the default wing's, designed at 1 ms for both timing classes) closed around
perturbed plants, one parameter at a time (issue "A controller that holds against the real
wing", item 5).

Each perturbed plant is a full rebuild of the aeroelastic model (finite elements, trim,
deformed structure) and its own 30-mode truth plant with the sensors' low-passes; the
controller is not redesigned.  The perturbations:

* stiffness +-5 %: the PVDF's E (the piezoelectric stress constants e = d C kept: d scaled
  by the inverse);
* mass +-5 %: the PVDF's density;
* e31 +-10 %: d31 and d32 together (e31 and e32 scale; the twisting e36 with them);
* e36 +-10 %: d31 - d32 (the twisting coupling e36 = (e31 - e32) sin(theta) cos(theta))
  with d31 + d32 kept;
* structural damping 0.05 % and 0.5 % (the default 0.1 %);
* sensor positions +-5 mm: every accelerometer of the plant moved in x and y (the
  controller keeps the nominal positions);
* sensor gains +-5 %: every sensor's signal scaled.

Check: every perturbed loop is stable under both timing classes (spectral radius < 1).
Details: the spectral radius and the disk margins (each electrode, both at once, the gyro)
of each, against the issue's 3 dB / 30 deg (alpha >= 0.536), which the nominal loop itself
does not reach under the Jacobi class (docs/model.md, "Margins").
"""

from __future__ import annotations

import dataclasses

import numpy as np

from builder.aero.aeroelastic import build_aeroelastic
from builder.control.design import design_controller, loop_for, truth_and_design
from builder.control.estimator import truth_margins, truth_stability
from builder.control.family import moved_specs
from builder.control.margins import alpha_for
from builder.control.sensors import sensor_model

from ..common import CaseResult, wing_design

NAME = "parametric_robustness"
SUMMARY = "nominal sensor-feedback controller on perturbed plants (stiffness, mass, e31, e36, damping, sensors): stable"
SOURCE = "stability boundary |z| = 1; margin target 3 dB / 30 deg of the issue"
TARGET_DB, TARGET_DEG = 3.0, 30.0
MATERIAL = "pvdf_drawn"


def _with(cfg, c=1.0, rho=1.0, e31e32=None):
    """cfg with the PVDF's elastic stiffness and density scaled and its (e31, e32) replaced."""
    mats = dict(cfg.materials)
    m = mats[MATERIAL]
    e = m.e.copy()
    if e31e32 is not None:
        e[2, 0], e[2, 1] = e31e32
    mats[MATERIAL] = dataclasses.replace(m, c=m.c * c, rho=m.rho * rho, e=e)
    return dataclasses.replace(cfg, materials=mats)


def perturbations(cfg, fast: bool):
    """(label, perturbed cfg, sensor change or None) of the module docstring, in the
    material's own axes: e31 = e[3, 1], e32 = e[3, 2] (stress constants, C/m^2)."""
    m = cfg.materials[MATERIAL]
    e31, e32 = m.e[2, 0], m.e[2, 1]
    mean, half = 0.5 * (e31 + e32), 0.5 * (e31 - e32)
    out = []
    for s in (1.05, 0.95):
        out.append((f"stiffness x {s:g}", _with(cfg, c=s), None))
    for s in (1.05, 0.95):
        out.append((f"mass x {s:g}", _with(cfg, rho=s), None))
    for s in (1.1, 0.9):
        out.append((f"e31 x {s:g}", _with(cfg, e31e32=(s * e31, s * e32)), None))
    for s in (1.1, 0.9):
        out.append((f"e36 x {s:g}", _with(cfg, e31e32=(mean + s * half, mean - s * half)), None))
    for r in (0.0005, 0.005):
        out.append((f"damping {100 * r:g} %", dataclasses.replace(cfg, damping=dataclasses.replace(
            cfg.damping, ratio=r)), None))
    for dx in (5e-3, -5e-3):
        out.append((f"sensors moved {dx * 1e3:+g} mm", cfg, {"specs": moved_specs(cfg, dx)}))
    for g in (1.05, 0.95):
        out.append((f"sensor gains x {g:g}", cfg, {"gain": g}))
    if fast:
        out = [out[0], out[8], out[10], out[12]]
    return out


def perturbed_plants(cfg, model, fast: bool = False):
    """(label, truth plant, SensorModel) of each perturbation of cfg (model: cfg's own
    aeroelastic model, reused where a perturbation leaves the wing as it is): each perturbed
    wing a full rebuild with its own truth plant; the sensor changes on the nominal wing."""
    cache = {}
    for label, pcfg, sens in perturbations(cfg, fast):
        key = id(pcfg)
        if key not in cache:
            pmodel = model if pcfg is cfg else build_aeroelastic(pcfg)
            plant, _, _ = truth_and_design(pcfg, pmodel)
            cache[key] = (pmodel, plant)
        pmodel, plant = cache[key]
        sm = sensor_model(pcfg if sens is None or "specs" not in sens else
                          dataclasses.replace(pcfg, sensors=sens["specs"]), pmodel)
        if sens is not None and "gain" in sens:
            sm = dataclasses.replace(sm, gain=np.full(len(sm.specs), sens["gain"]))
        yield label, plant, sm


def run(fast: bool = False) -> CaseResult:
    cfg, model, des = wing_design(False)
    h = cfg.fmu.step_size
    loops = {m: loop_for(cfg, des, h, m) for m in ("gauss-seidel", "jacobi")}
    target = alpha_for(TARGET_DB, TARGET_DEG)
    rows, worst_rho = [], 0.0
    for label, plant, sm in perturbed_plants(cfg, model, fast):
        row = {"perturbation": label}
        for m, (loop, est) in loops.items():
            rho = truth_stability(plant, sm, est, loop, des.reduced)["spectral_radius"]
            mg = truth_margins(plant, sm, est, loop, des.reduced, points=1200)["margins"]
            worst = min(mg.values(), key=lambda v: v["alpha"])
            row[m] = {"spectral_radius": rho, "worst_margin": {k: worst[k] for k in
                                                               ("alpha", "gain_margin_dB", "phase_margin_deg")},
                      "worst_break": min(mg, key=lambda k: mg[k]["alpha"]),
                      "target_met": bool(worst["alpha"] >= target)}
            worst_rho = max(worst_rho, rho)
        rows.append(row)
    passed = worst_rho < 1.0
    return CaseResult(NAME, f"largest spectral radius of the nominal sensor loop over {len(rows)} perturbed plants, "
                      f"both timing classes, h = {h * 1e3:g} ms", float(worst_rho), 1.0, 0.0, "-", bool(passed),
                      {"cases": rows, "target_alpha": target,
                       "target_met_everywhere": all(r[m]["target_met"] for r in rows for m in loops)})
