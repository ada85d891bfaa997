"""The projected wing family (builder.control.family) against full rebuilds of the
perturbed wing from the finite elements (validation case parametric_robustness's own
perturbations), on the 8 x 24 mesh (3,888 DOF; a rebuild is a few seconds).

Reference: the rebuilt wing's own truth plant, an independent reduction (its own ARPACK
eigen-solve, trim and deformed structure).  Compared: the aeroelastic eigenvalues s [1/s]
below 60 Hz (the design band, ten modes up to 43 Hz on this wing), each to its nearest.

Tolerances, from what the projection neglects (module docstring of builder.control.family):
* mass x m: nothing (the trim and the deformed shape do not depend on the density; L^T M T
  scales exactly): the rebuilt eigen-solve's own accuracy, ARPACK tol ~ 1e-10 relative on
  lambda = s^2 -> 1e-6 relative on |s| as a safe bound;
* stiffness x s: the piezoelectric part of the condensed stiffness is not scaled by the
  rebuild (e is kept) but is scaled here: its share of K_d is about k^2 ~ 1.5 % for PVDF,
  so |delta lambda / lambda| <= |s - 1| k^2 = 7.5e-4 and |delta s / s| <= 4e-4; plus the
  Galerkin error of the nominal basis, second order in the 5 % change.  Bound: 2e-3
  relative on |s|, 0.5 1/s on Re s of the lightly damped pairs (whose Re s is a difference
  of large numbers: the flutter pair's growth changes by ~10 1/s for 5 % stiffness, issue 31).
Measured (2026-12-21): mass 5.7e-8 relative on |s|, 3.5e-6 1/s on Re s; stiffness x 0.95
8.4e-7 and 2.7e-5 1/s, x 1.05 4.1e-7 and 2.1e-5 1/s: the piezoelectric share of the
modal strain energy is far below the k^2 bound.
"""

import numpy as np
import pytest

from builder.aero.aeroelastic import build_aeroelastic
from builder.config import load, shipped_case
from builder.control.design import truth_and_design
from builder.control.family import FAMILY, neighbourhood, perturbed_plant, projected_family
from builder.control.parametric import parametric_model
from builder.control.sensors import sensor_model
from validation.cases.parametric_robustness import _with


@pytest.fixture(scope="module")
def nominal():
    cfg = load(shipped_case("wing_8x24"))
    model = build_aeroelastic(cfg)
    plant = truth_and_design(cfg, model)[0]
    return cfg, model, plant, parametric_model(model, plant)


def _band(red, f_max=60.0):
    s = np.linalg.eigvals(red.state_matrices()[0])
    s = s[(s.imag > 0) & (np.abs(s) < 2 * np.pi * f_max)]
    return s[np.argsort(np.abs(s))]


def _matched(ref, got):
    return np.array([got[np.argmin(np.abs(got - x))] for x in ref])


@pytest.mark.parametrize("kind, value, rel, re_abs", [("mass", 1.05, 1e-6, 1e-3), ("stiffness", 0.95, 2e-3, 0.5),
                                                      ("stiffness", 1.05, 2e-3, 0.5)])
def test_projected_member_is_the_rebuilt_wing(nominal, kind, value, rel, re_abs):
    cfg, model, plant, param = nominal
    pcfg = _with(cfg, c=value) if kind == "stiffness" else _with(cfg, rho=value)
    rebuilt = _band(truth_and_design(pcfg, build_aeroelastic(pcfg))[0])
    projected = _matched(rebuilt, _band(perturbed_plant(param, plant, kind, value, cfg.damping.ratio)))
    assert rebuilt.size >= 8
    np.testing.assert_allclose(np.abs(projected), np.abs(rebuilt), rtol=rel)
    np.testing.assert_allclose(projected.real, rebuilt.real, atol=re_abs)
    # and the perturbation is seen at all: the nominal is further away than the tolerance
    nominal_s = _matched(rebuilt, _band(plant))
    assert np.max(np.abs(np.abs(nominal_s) / np.abs(rebuilt) - 1)) > 10 * rel


def test_the_family_has_every_member_and_the_neighbourhood_moves_the_plant(nominal):
    cfg, model, plant, param = nominal
    fam = projected_family(cfg, model, param, plant, sensor_model(cfg, model))
    assert [label for label, *_ in fam] == ["stiffness x 1.05", "stiffness x 0.95", "mass x 1.05", "mass x 0.95",
                                           "actuation x 1.1", "actuation x 0.9", "damping 0.05 %", "damping 0.5 %",
                                           "sensors moved +5 mm", "sensors moved -5 mm", "sensor gains x 1.05",
                                           "sensor gains x 0.95"]
    assert len(fam) == len(FAMILY)
    moved = dict((label, sm) for label, _, sm in fam)["sensors moved +5 mm"]
    assert not np.allclose(moved.surface_rows, sensor_model(cfg, model).surface_rows)
    near = neighbourhood(cfg, param, plant)
    assert [label for label, _ in near] == ["altitude +1 km", "altitude -1 km", "Mach +0.05", "Mach -0.05"]
    # 1 km lower is denser air: the flutter pair grows faster (the projected operator is the
    # envelope's affine model, validated against rebuilds in validation case envelope_plant)
    growth = {label: _band(p).real.max() for label, p in near}
    assert growth["altitude -1 km"] > _band(plant).real.max() > growth["altitude +1 km"]


def test_bad_kind_is_named(nominal):
    cfg, model, plant, param = nominal
    with pytest.raises(ValueError, match="kind: 'twist'"):
        perturbed_plant(param, plant, "twist", 1.0, cfg.damping.ratio)
