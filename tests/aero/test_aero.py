"""Flight condition, piston theory, roll and the deformed structure (issue 'Aeroelastic wing')."""

import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp

from builder import config
from builder.aero.piston import aero_matrices, piston_coefficients, piston_unit_matrices
from builder.aero.aeroelastic import build_aeroelastic
from builder.config.atmosphere import standard_atmosphere
from builder.aero.deformed import deformed_structure, twist_displacement
from builder.errors import ConfigError
from builder.aero.flutter import pencil_eigenvalues
from builder.aero.roll import roll_model
from builder.fe.structure import build_structure


def problems_of(d):
    with pytest.raises(ConfigError) as exc:
        config.from_dict(d)
    return {p.field: p for p in exc.value.problems}


@pytest.mark.parametrize("z,T,p,rho", [(0.0, 288.15, 101325.0, 1.2250), (11000.0, 216.77, 22700.0, 0.36480),
                                       (20000.0, 216.65, 5529.3, 0.088910), (30000.0, 226.51, 1197.0, 0.018410)])
def test_standard_atmosphere_table(z, T, p, rho):
    """U.S. Standard Atmosphere 1976, Table I (geometric altitude): 4-5 significant digits."""
    s = standard_atmosphere(z)
    assert s.temperature == pytest.approx(T, abs=0.01)
    assert s.pressure == pytest.approx(p, rel=2e-4)
    assert s.density == pytest.approx(rho, rel=2e-4)


@pytest.mark.parametrize("mach", [1.0, 0.8])
def test_subsonic_mach_refused(default_dict, mach):
    default_dict["flight"]["mach"] = mach
    assert "must be > 1" in problems_of(default_dict)["flight.mach"].allowed


def test_low_supersonic_mach_warns(default_dict):
    default_dict["flight"]["mach"] = 1.3
    cfg = config.from_dict(default_dict)
    assert any("inaccurate below Mach 1.6" in w for w in cfg.warnings)


def test_altitude_out_of_range(default_dict):
    default_dict["flight"]["altitude"] = 90000.0
    assert "[0, 86000]" in problems_of(default_dict)["flight.altitude"].allowed


def test_negative_density_and_ambiguous_air(default_dict):
    default_dict["flight"] = {"mach": 2.0, "density": -0.1, "speed_of_sound": 300.0}
    assert "> 0" in problems_of(default_dict)["flight.density"].allowed
    default_dict["flight"] = {"mach": 2.0, "altitude": 1000.0, "density": 1.0}
    assert "flight" in problems_of(default_dict)


def test_roll_pattern_names_are_checked(default_dict):
    default_dict["roll"]["pattern"] = {"no_such_electrode": 1.0}
    assert "roll.pattern.no_such_electrode" in problems_of(default_dict)


def test_piston_coefficients_closed_form():
    fl = config.FlightCondition(2.0, 0.4, 300.0)
    lam, g = piston_coefficients(fl, 2)
    q = 0.5 * 0.4 * 600.0 ** 2
    assert lam == pytest.approx(4 * q / np.sqrt(3.0), rel=1e-14)
    assert g == pytest.approx(lam / 600.0 * (4 - 2) / (4 - 1), rel=1e-14)
    assert piston_coefficients(fl, 1)[0] == pytest.approx(lam / 2, rel=1e-14)


def test_two_faced_piston_theory_gives_the_ackeret_lift_slope():
    """A rigid pitch w = -alpha (x - x0) on the whole wing: lift = lambda alpha S, so
    C_L / alpha = lambda / q = 4 / sqrt(M^2 - 1) for two wetted faces (ERRATA 3-4)."""
    cfg = config.load_paper_mesh()
    model = build_structure(cfg)
    k1, c1 = piston_unit_matrices(model.mesh)
    X = model.mesh.nodes
    w = np.zeros(3 * model.mesh.n_nodes)
    alpha = 0.01
    w[2::3] = -alpha * (X[:, 0] - 0.03)
    lam, _ = piston_coefficients(cfg.flight, 2)
    lift = -(lam * (k1 @ w)).sum()                    # F = -K_A q, upward
    area = cfg.geometry.chord * 2 * cfg.geometry.semi_span
    assert lift / (cfg.flight.dynamic_pressure * area * alpha) == pytest.approx(4 / cfg.flight.beta, rel=1e-12)
    assert c1.sum() == pytest.approx(area, rel=1e-12)
    assert abs(k1 - k1.T).max() > 0                   # K_A is not symmetric


def test_aerodynamic_damping_switch(default_dict):
    default_dict["aero"]["damping"] = False
    cfg = config.from_dict(default_dict)
    a = aero_matrices(build_structure(cfg), cfg.flight, cfg.aero)
    assert a.g == 0.0 and abs(a.damping).sum() == 0.0


def test_deformed_structure_at_zero_voltage_is_the_undeformed_one():
    cfg = config.load_paper_mesh()
    s0 = build_structure(cfg)
    a0 = aero_matrices(s0, cfg.flight, cfg.aero)
    roll = roll_model(cfg, s0)
    sd, ad, q_tw = deformed_structure(cfg, s0, roll, voltage=0.0)
    assert not q_tw.any()
    for A, B in ((sd.mass, s0.mass), (sd.stiffness, s0.stiffness), (ad.stiffness, a0.stiffness),
                 (ad.damping, a0.damping)):
        assert (A != B).nnz == 0
    np.testing.assert_array_equal(sd.voltage_input, s0.voltage_input)


def test_twist_is_linear_in_the_roll_voltage():
    cfg = config.load_paper_mesh()
    s0 = build_structure(cfg)
    roll = roll_model(cfg, s0)
    q1, q3 = twist_displacement(s0, roll, 1.0), twist_displacement(s0, roll, 3.0)
    np.testing.assert_allclose(q3, 3 * q1, rtol=1e-15, atol=0)


def test_trim_voltage_gives_the_desired_roll_rate_and_aeroelastic_option(default_dict):
    cfg = config.from_dict(default_dict)
    model = build_aeroelastic(cfg)
    assert model.roll.steady_rate(model.roll.trim_voltage) == pytest.approx(1.5, rel=1e-12)
    assert model.roll.gain > 0 and model.roll.damping_coefficient > 0
    default_dict["roll"]["twist_stiffness"] = "aeroelastic"
    model_ae = build_aeroelastic(config.from_dict(default_dict))
    assert model_ae.roll.trim_voltage != pytest.approx(model.roll.trim_voltage, rel=1e-6)


def test_pencil_solver_finds_the_plate_strip_flutter():
    """The wing's flutter eigen-solver (shift-invert on the first-order pencil) on the
    simply supported strip, no damping: stable below and unstable above the strip's
    critical lambda on this mesh (348.7 for 20 elements; Dowell's 343.3 converged)."""
    from validation.panel import A, D, PanelProblem
    p = PanelProblem(20, 1, 0.05, "simply", True)
    K, M, K1 = (sp.csr_matrix(x) for x in (p.K, p.M, p.K1))
    C1 = sp.csr_matrix(K.shape)
    growth = []
    for lam in (340.0, 357.0):
        s = pencil_eigenvalues(M, K, K1, C1, lam * D / A**3, 0.0)
        growth.append(np.max(s.real / np.abs(s)))
    assert growth[0] < 1e-6 and growth[1] > 1e-3


def test_flutter_cli_runs_on_the_paper_mesh(tmp_path):
    out = subprocess.run([sys.executable, "-m", "builder.cli", "flutter",
                          str(config.shipped_case("paper_wing_16")), "--out", str(tmp_path), "--points", "20"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "trim" in out.stdout and "flutter" in out.stdout
    assert len(list(tmp_path.glob("*.png"))) == 2
