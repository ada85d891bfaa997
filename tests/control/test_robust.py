"""The controller against the real wing (issue "A controller that holds against the real
wing"): the sensors' low-passes, the disk margins and the build's refusals.

References: scipy.signal's Butterworth design (the low-pass), the closed form of a scalar
unstable discrete plant under its minimum-energy feedback (the disk margin), python-control's
disk_margins on the time-domain state space of the loop (validation case disk_margins, run
here in full on the default wing), and the bound of the unstable poles that no controller
beats."""

import dataclasses

import numpy as np
import pytest
import scipy.signal as sg

from builder import config
from builder.control.margins import (LoopResponse, alpha_for, disk_figures, disk_margin_bound, disk_margins)
from builder.control.sensors import butterworth, measurement, sensor_system


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 8])
def test_butterworth_is_scipys(order):
    """Our cascade against scipy.signal.butter (analog) over 1 Hz-10 kHz: the same transfer
    function to round-off (tolerance 1e-12 of |H| <= 1)."""
    A, b, c = butterworth(order, 30.0)
    w = 2 * np.pi * np.geomspace(1.0, 1e4, 200)
    H = np.array([c @ np.linalg.solve(1j * x * np.eye(order) - A, b) for x in w])
    _, Href = sg.freqs(*sg.butter(order, 2 * np.pi * 30.0, analog=True), worN=w)
    assert np.abs(H - Href).max() < 1e-12
    wc = 2 * np.pi * 30.0
    assert abs(c @ np.linalg.solve(1j * wc * np.eye(order) - A, b)) == pytest.approx(2 ** -0.5, rel=1e-12)  # -3 dB


@pytest.mark.parametrize("order,cutoff", [(0, 30.0), (2.5, 30.0), (4, -1.0), (4, float("nan"))])
def test_butterworth_refuses_bad_arguments(order, cutoff):
    with pytest.raises(ValueError, match="filter_order|cutoff_hz"):
        butterworth(order, cutoff)


def test_low_passes_hold_the_signals_at_steady_state():
    """At a constant state and voltage each filtered sensor reads what the unfiltered one
    reads (unit DC gain): C steady [x; dV] = C0 x + D0 dV, with C0, D0 of measurement()."""
    from validation.common import wing_design
    cfg, model, des = wing_design(False)
    sys_ = sensor_system(des.truth_plant, des.sensors)
    C0, D0, _ = measurement(des.truth_plant, des.sensors)
    rng = np.random.default_rng(1)
    x, dv = rng.standard_normal(sys_.n_base) * 1e-5, rng.standard_normal(2) * 10.0
    z = sys_.steady @ np.concatenate([x, dv])
    y = sys_.C @ np.concatenate([x, z]) + sys_.D @ dv
    assert np.allclose(y, C0 @ x + D0 @ dv, rtol=1e-9, atol=1e-12)
    # and the filtered signals have no feedthrough of the voltage
    filt = [k for k, s in enumerate(des.sensors.specs) if s.filtered]
    assert filt and not np.any(sys_.D[filt])


def test_disk_margin_of_a_scalar_unstable_plant():
    """x_{k+1} = p x_k + u_k under u = -(p - 1/p) x (minimum energy: the pole mirrored to
    1/p): S(z) = (z - p) / (z - 1/p) = p times an all-pass, so max |S - 1/2| = p + 1/2 and
    alpha = 1 / (p + 1/2) exactly; the bound of the unstable pole, 1/(p - 1/2), is above it."""
    p = 1.3
    f = np.linspace(1e-3, 499.9, 20001)               # h = 1 ms: up to the Nyquist frequency
    z = np.exp(2j * np.pi * f * 1e-3)
    L = ((p - 1 / p) / (z - p))[:, None, None]
    resp = LoopResponse(f, L, -np.ones((f.size, 1, 1)), np.zeros((f.size, 1, 1)), np.ones(f.size, complex))
    a = disk_margins(resp)["electrode_1"]["alpha"]
    assert a == pytest.approx(1 / (p + 0.5), rel=1e-6)
    assert a < disk_margin_bound(np.array([np.log(p) / 1e-3]), 1e-3) == pytest.approx(1 / (p - 0.5))


def test_disk_figures_and_floors():
    """6 dB is alpha 2/3, 45 deg is alpha 2 tan(22.5 deg) = 0.828 (the balanced disk)."""
    assert disk_figures(2 / 3)["gain_margin_dB"] == pytest.approx(20 * np.log10(2))
    assert disk_figures(2 * np.tan(np.radians(22.5)))["phase_margin_deg"] == pytest.approx(45.0)
    assert alpha_for(6.0, 45.0) == pytest.approx(2 * np.tan(np.radians(22.5)))
    g = 10 ** (6.0 / 20)
    assert alpha_for(6.0, 10.0) == pytest.approx(2 * (g - 1) / (g + 1))      # 6.0 dB: just below 2/3


def test_margins_never_beat_the_bound_of_the_unstable_poles():
    """At 5 and 10 ms the flutter pair's unstable poles bound the disk margin at an electrode
    (1/(exp(h sum Re) - 1/2)): the design's figures on the largest truth plant respect it,
    which also checks the margin computation against physics, not against itself."""
    from builder.control.design import loop_for
    from builder.control.estimator import truth_margins
    from validation.common import wing_model
    from builder.control.design import design_controller
    cfg, model = wing_model(False)
    des = design_controller(cfg, model, ladder=True)
    for h in (5e-3, 1e-2):
        loop, est = loop_for(cfg, des, h, "gauss-seidel")
        r = truth_margins(des.ladder[-1], des.sensors, est, loop, des.reduced, points=800)
        bound = r["bound_alpha_one_electrode"]
        # the closed form with the fluttering pair's growth of the ladder's largest plant
        # (15.16 1/s at the default point; 1e-3: the pair's growth to 4 digits)
        sigma = np.linalg.eigvals(des.ladder[-1].state_matrices()[0]).real.max()
        assert bound == pytest.approx(1 / (np.exp(2 * sigma * h) - 0.5), rel=1e-3)
        assert max(r["margins"]["electrode_1"]["alpha"], r["margins"]["electrode_2"]["alpha"]) <= bound


def test_disk_margins_agree_with_python_control():
    """The validation case in full on the default wing: ours against python-control's
    disk_margins on the loop's state space, both timing classes, to 1e-6."""
    from validation import run_case
    r = run_case("disk_margins", fast=False)
    assert r.passed, r.json_line()


@pytest.fixture(scope="module")
def default_cfg():
    return config.load_default()


def test_build_refuses_margins_below_the_floors(default_cfg, tmp_path):
    """The default wing under the ControlSpec defaults (MIL-F-9490D's 6 dB and 45 deg, which
    it does not reach): refused before any FMU is written, the message naming the floors,
    the worst margin and the bound."""
    from builder.fmi.build import DesignCheckError, build
    c = dataclasses.replace(default_cfg.control, gain_margin_floor_db=6.0, phase_margin_floor_deg=45.0)
    with pytest.raises(DesignCheckError, match=r"gain_margin_floor_db = 6 dB and phase_margin_floor_deg = 45 deg") as e:
        build(dataclasses.replace(default_cfg, control=c), tmp_path / "out", progress=lambda *_: None)
    assert "no controller exceeds alpha" in str(e.value) and not (tmp_path / "out").exists()


def test_build_refuses_a_design_unstable_on_a_richer_wing(default_cfg, tmp_path):
    """Without the sensors' low-passes the estimator's 30 modes are not enough: the 60-mode
    truth plant destabilises the loop, and the build says so (the ladder's check).  With the
    30 km point and its design (wing_30km.toml: a filter that trusts its model, process noise
    1e-10); the design of 40.2 km holds the ladder unfiltered too and is refused by its
    margin floors instead (0.26 dB at both actuators)."""
    from builder.config import load, shipped_case
    from builder.fmi.build import DesignCheckError, build
    cfg = load(shipped_case("wing_30km"))
    unfiltered = tuple(dataclasses.replace(s, filter="none", filter_order=0) for s in cfg.sensors)
    with pytest.raises(DesignCheckError, match="loses stability on a richer wing") as e:
        build(dataclasses.replace(cfg, sensors=unfiltered), tmp_path / "out", progress=lambda *_: None)
    assert "cutoff_hz" in str(e.value) and not (tmp_path / "out").exists()
