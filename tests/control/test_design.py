"""Controller design step: config-driven weights, the full-order closed loop, the report."""

import json

import numpy as np
import pytest

from builder.control import design as dsg
from builder.control import report as rpt
from builder.errors import ModelError
from validation.common import wing_design


@pytest.fixture(scope="module")
def paper():
    return wing_design(True)


def test_weights_follow_the_configuration(paper):
    cfg, model, des = paper
    Q, R = dsg.weights(cfg, des.reduced)
    n = des.reduced.n_modes
    assert Q.shape == (1 + 2 * n, 1 + 2 * n) and np.allclose(np.diag(Q), 1.0)
    assert np.allclose(R, cfg.control.voltage_weight * np.eye(2))
    assert np.array_equal(des.rss.Q, Q)


def test_full_order_closed_loop_contains_the_reduced_design(paper):
    """With the exact left-eigenvector measurement the retained modes' closed-loop poles
    on the full model equal the reduced design's up to the (small) coupling of the
    truncated modes through C_A: compare the 5 slowest, 1e-3 relative (observed ~1e-5)."""
    cfg, model, des = paper
    s = dsg.spillover(model, des, open_loop=True)
    assert s.closed_loop.size == 1 + 2 * model.n_free == s.open_loop.size
    full = sorted(s.closed_loop, key=abs)[:5]
    red = sorted(des.rss.poles()[1], key=abs)[:5]
    assert np.allclose(full, red, rtol=1e-3)
    assert s.stable


def test_open_loop_full_order_matches_with_zero_gain(paper):
    cfg, model, des = paper
    zero = dsg.ControllerDesign(des.reduced, type(des.rss)(**{**des.rss.__dict__, "K": 0 * des.rss.K}), 1.0)
    A, Acl = dsg.full_order_matrices(model, zero)
    assert np.array_equal(A, Acl)


def test_singular_acceleration_loop_is_refused(paper):
    cfg, model, des = paper
    # choose K_a so that W = I + k_P b^T + K_a F_chi is singular
    K = des.rss.K.copy()
    n = des.reduced.n_modes
    F = des.reduced.input
    K[:, 1 + n:] = -np.linalg.pinv(F) - np.outer(K[:, 0], des.reduced.roll_input) @ np.linalg.pinv(F)
    bad = dsg.ControllerDesign(des.reduced, type(des.rss)(**{**des.rss.__dict__, "K": K}), 1.0)
    with pytest.raises(ModelError, match="acceleration feedback loop is singular"):
        dsg.full_order_matrices(model, bad)


def test_tip_rows_pick_the_tip_edges(paper):
    cfg, model, des = paper
    S = dsg.tip_rows(model)
    s = model.structure_undeformed
    nodes = s.mesh.nodes
    for r in range(2):
        (dof,) = np.flatnonzero(S[r])
        node = np.argwhere(s.dof_index[:, 2] == dof)[0, 0]
        assert nodes[node, 1] == pytest.approx(cfg.geometry.semi_span)
        assert nodes[node, 0] == pytest.approx(0.0 if r == 0 else cfg.geometry.chord)


def test_margins_closed_form():
    m = dsg.multiloop_margins(1.0)
    assert m["gain_margin_down"] == 0.5 and m["gain_margin_up"] == np.inf
    assert m["phase_margin_deg"] == pytest.approx(60.0)


def test_design_report_is_json_and_consistent(paper, tmp_path):
    cfg, model, des = paper
    rep = rpt.design_report(cfg, model, des)
    pj, pt = rpt.write_report(rep, tmp_path)
    back = json.loads(pj.read_text())
    assert back["roll"]["trim_voltage_V"] == pytest.approx(des.reduced.trim_voltage)
    assert back["voltage_limit_V"] == pytest.approx(15e3)
    assert np.allclose(back["gain"]["K_V_per_unit_xdot"], des.rss.K)
    assert back["checks"]["closed_loop_stable"] and back["checks"]["peak_voltage_within_limit"]
    text = pt.read_text()
    assert "trim u*" in text and "margins" in text and "checks        all passed" in text


def test_closed_loop_response_matches_python_control(paper):
    # python-control's initial_response (its own ZOH discretisation and lsim) as the
    # independent reference; both are exact for x' = Acl x, so they agree to round-off
    import control
    _, _, des = paper
    from builder.control.design import closed_loop_response, roll_start
    t = np.linspace(0.0, 0.5, 251)
    x0 = roll_start(des)
    x, _ = closed_loop_response(des, t, x0)
    Acl = des.rss.closed_loop
    n = Acl.shape[0]
    ref = control.initial_response(control.ss(Acl, np.zeros((n, 1)), np.eye(n), np.zeros((n, 1))), T=t, X0=x0).states
    np.testing.assert_allclose(x, ref, rtol=1e-8, atol=1e-12 * np.abs(ref).max())
    # a non-uniform grid takes the expm at each time
    tn = np.array([0.0, 0.01, 0.05, 0.3])
    xn, _ = closed_loop_response(des, tn, x0)
    np.testing.assert_allclose(xn[:, -1], x[:, 150], rtol=1e-8, atol=1e-12 * np.abs(ref).max())


def test_spillover_refuses_a_dense_solve_beyond_its_limit(paper, monkeypatch):
    _, model, des = paper
    monkeypatch.setattr(dsg, "SPILLOVER_DENSE_LIMIT", 10)
    with pytest.raises(ModelError, match=rf"{1 + 2 * model.n_free} states; the dense eigen-solve is limited to 10"):
        dsg.spillover(model, des)
