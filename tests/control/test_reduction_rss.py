"""Modal reduction and the RSS-LQR design: shapes, names, and every error path."""

import numpy as np
import pytest

from builder import config
from builder.aero.aeroelastic import build_aeroelastic
from builder.errors import ModelError
from builder.control.reduction import modal_reduction
from builder.control.rss import rss_lqr


@pytest.fixture(scope="module")
def reduced():
    return modal_reduction(build_aeroelastic(config.load_paper_mesh()), 4)


def test_biorthogonal_real_modal_basis(reduced):
    model = build_aeroelastic(config.load_paper_mesh())
    M = model.mass
    np.testing.assert_allclose(reduced.left.T @ (M @ reduced.right), np.eye(reduced.n_modes), atol=1e-10)
    assert np.isrealobj(reduced.stiffness) and np.isrealobj(reduced.right)


def test_statespace_has_named_signals(reduced):
    sys_ = reduced.statespace()
    assert sys_.ninputs == 2 and sys_.nstates == 1 + 2 * reduced.n_modes
    assert sys_.input_labels == ["dV_twist_right", "dV_twist_left"]
    assert sys_.state_labels[0] == "dP" and sys_.state_labels[-1] == f"chi_dot[{reduced.n_modes}]"


def test_roll_input_matches_the_trim_model(reduced):
    model = build_aeroelastic(config.load_paper_mesh())
    assert reduced.roll_input @ reduced.roll_pattern == pytest.approx(model.roll.gain, rel=1e-9)


def test_mode_count_is_checked():
    model = build_aeroelastic(config.load_paper_mesh())
    with pytest.raises(ValueError, match="n_modes: 0 given"):
        modal_reduction(model, 0)


A2 = np.array([[-1.0, 0.5], [0.0, 2.0]])
B2 = np.array([[0.0], [1.0]])


def test_rss_gain_stabilises_and_matches_reciprocal_poles():
    d = rss_lqr(A2, B2, np.eye(2), np.eye(1))
    cl = np.linalg.eigvals(d.closed_loop)
    assert cl.real.max() < 0
    np.testing.assert_allclose(np.sort_complex(cl), np.sort_complex(1 / np.linalg.eigvals(d.G - d.H @ d.K)),
                               rtol=1e-10)


def test_round_off_asymmetric_weights_are_symmetrised():
    Q = np.array([[1.0, 0.2], [0.2 + 1e-14, 1.0]])
    rss_lqr(A2, B2, Q, [[1.0]])


@pytest.mark.parametrize("Q,R,match", [
    (np.array([[1.0, 0.5], [0.0, 1.0]]), [[1.0]], "Q: not symmetric"),
    (np.diag([1.0, -1.0]), [[1.0]], "Q: must be positive semidefinite"),
    (np.eye(2), [[0.0]], "R: must be positive definite"),
    (np.eye(3), [[1.0]], r"Q: shape \(3, 3\) given"),
])
def test_bad_weights(Q, R, match):
    with pytest.raises(ValueError, match=match):
        rss_lqr(A2, B2, Q, R)


def test_singular_plant_is_refused():
    with pytest.raises(ModelError, match="A is singular"):
        rss_lqr(np.array([[0.0, 1.0], [0.0, -1.0]]), B2, np.eye(2), np.eye(1))   # the roll-angle integrator


def test_unstabilisable_pair_is_refused():
    A = np.diag([-1.0, 2.0])
    B = np.array([[1.0], [0.0]])          # the unstable mode is not controllable
    with pytest.raises(ModelError, match="not stabilisable"):
        rss_lqr(A, B, np.eye(2), np.eye(1))


def test_errors_subclass_builtins():
    assert issubclass(ModelError, ArithmeticError)


def test_reduction_is_reproducible():
    model = build_aeroelastic(config.load_paper_mesh())
    a, b = modal_reduction(model, 4), modal_reduction(model, 4)
    np.testing.assert_array_equal(a.right, b.right)
    np.testing.assert_array_equal(a.stiffness, b.stiffness)


def test_disk_cache_returns_the_reduction_bit_for_bit(tmp_path, monkeypatch):
    """The content-addressed disk cache of the large reductions (builder.control.reduction):
    a hit in a fresh process (the per-process cache cleared) gives the very arrays of the
    computation; the key changes with the request and with REDUCTION_REVISION;
    SMARTWING_CACHE=off writes nothing."""
    from builder.control import reduction
    model = build_aeroelastic(config.load_paper_mesh())
    monkeypatch.setenv("SMARTWING_CACHE", str(tmp_path))
    monkeypatch.setattr(reduction, "DISK_CACHE_MIN_MODES", 1)
    monkeypatch.setattr(reduction, "_CACHE", {})
    fresh = modal_reduction(model, 6)
    files = list((tmp_path / "reduction").glob("*.npz"))
    assert len(files) == 1
    reduction._CACHE.clear()
    monkeypatch.setattr(reduction, "_modal_reduction", lambda *a: pytest.fail("recomputed despite the cache"))
    hit = modal_reduction(model, 6)
    assert hit is not fresh
    for f in reduction._FIELDS:
        a, b = np.asarray(getattr(fresh, f)), np.asarray(getattr(hit, f))
        assert a.dtype == b.dtype and np.array_equal(a, b), f
    assert hit.electrode_names == fresh.electrode_names
    key = reduction.reduction_cache_key(model, 6, True)
    assert key != reduction.reduction_cache_key(model, 8, True) != reduction.reduction_cache_key(model, 6, False)
    monkeypatch.setattr(reduction, "REDUCTION_REVISION", "test")
    assert reduction.reduction_cache_key(model, 6, True) != key
    monkeypatch.setenv("SMARTWING_CACHE", "off")
    assert reduction.reduction_cache_path(key) is None
