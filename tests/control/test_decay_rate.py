"""The prescribed degree of stability of the sampled regulator and of the Kalman filter
(builder.control.sampled.sampled_design and builder.control.estimator.kalman_filter,
decay_rate): the design knobs the flight-point study (validation/flight_point_study.py)
tries against the family of perturbed wings.

Reference: Anderson and Moore (Optimal Control, 1990, Sec. 3.5): the Riccati equation of
(Phi / rho, Gamma / rho) gives a gain under which every eigenvalue of the loop lies inside
|z| < rho; by duality the filter's error recursion (I - L C) Phi likewise.  The check is
that bound itself, on an unstable random plant and on the default wing's filter, with a
margin of round-off only (1e-9 relative: the eigenvalues of these well-separated,
non-defective loops move by about that much for a change of 1e-12 in the gains)."""

import numpy as np
import pytest

from builder.control.estimator import _kalman_gain, kalman_filter
from builder.control.sampled import sampled_design


def _unstable_plant(seed=3, n=6, m=2):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A += (1.5 - np.linalg.eigvals(A).real.max()) * np.eye(n)      # one mode at Re s = +1.5 1/s
    return A, rng.normal(size=(n, m))


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("sigma", [5.0, 40.0])
def test_the_regulator_keeps_every_loop_eigenvalue_inside_the_prescribed_radius(master, sigma):
    A, B = _unstable_plant()
    n, m = B.shape
    h = 1e-2
    plain = sampled_design(A, B, np.eye(n), 1e-2 * np.eye(m), h, master)
    shifted = sampled_design(A, B, np.eye(n), 1e-2 * np.eye(m), h, master, decay_rate=sigma)
    rho = np.exp(-sigma * h)
    assert plain.spectral_radius > rho          # the bound is not met by chance without the shift
    assert shifted.spectral_radius < rho * (1 + 1e-9)


def test_no_decay_rate_is_the_paper_design():
    A, B = _unstable_plant()
    a = sampled_design(A, B, np.eye(6), np.eye(2), 1e-3, "jacobi")
    b = sampled_design(A, B, np.eye(6), np.eye(2), 1e-3, "jacobi", decay_rate=0.0)
    np.testing.assert_array_equal(a.K_x, b.K_x)


def test_the_filter_keeps_every_error_eigenvalue_inside_the_prescribed_radius():
    rng = np.random.default_rng(7)
    Phi = rng.normal(size=(5, 5)) * 0.5 + 0.9 * np.eye(5)
    C = rng.normal(size=(2, 5))
    rho = 0.8
    L, _ = _kalman_gain(Phi, C, 1e-6 * np.eye(5), np.eye(2), rho)
    L0, _ = _kalman_gain(Phi, C, 1e-6 * np.eye(5), np.eye(2))
    err = lambda L: np.abs(np.linalg.eigvals((np.eye(5) - L @ C) @ Phi)).max()
    assert err(L0) > rho
    assert err(L) < rho * (1 + 1e-9)


def test_the_wings_filter_moves_its_lightly_damped_error_modes():
    """The default wing's filter (30 modes, process noise 1e-10: it leaves its modes where
    the plant has them, |z| up to 0.9997 at 1 ms) with decay_rate = 20 1/s: every error
    eigenvalue inside exp(-20 h)."""
    from validation.common import wing_design
    cfg, _, des = wing_design(False)
    h = cfg.fmu.step_size
    f = kalman_filter(des.truth_plant, des.sensors, h, cfg.control.process_noise, decay_rate=20.0)
    Ae, _, _ = f.recursion()
    plain = np.abs(np.linalg.eigvals(des.estimator.recursion()[0])).max()
    assert plain > np.exp(-20.0 * h)
    assert np.abs(np.linalg.eigvals(Ae)).max() < np.exp(-20.0 * h) * (1 + 1e-9)


@pytest.mark.parametrize("field, value", [("decay_rate", -1.0), ("decay_rate", np.inf), ("input_noise", -1e-3)])
def test_bad_design_knobs_are_refused_by_name(field, value):
    A, B = _unstable_plant()
    from validation.common import wing_design
    if field == "decay_rate":
        with pytest.raises(ValueError, match="decay_rate"):
            sampled_design(A, B, np.eye(6), np.eye(2), 1e-3, "gauss-seidel", decay_rate=value)
    cfg, _, des = wing_design(False)
    with pytest.raises(ValueError, match=field):
        kalman_filter(des.truth_plant, des.sensors, 1e-3, 1e-10, **{field: value})


def test_structured_weights_are_the_scalar_weights_where_they_agree():
    """[control] modal_energy_scale and process_noise_scale (the multi-model synthesis's
    structured weights): all factors c is the scalar weight times c, exactly (the same
    matrices in the same order), and a factor on one cluster changes that cluster's entries
    only."""
    import dataclasses
    from builder.control.design import case_estimator, state_weight
    from builder.control.weights import mode_clusters
    from validation.common import wing_design
    cfg, _, des = wing_design(False)
    n, h = des.reduced.n_modes, cfg.fmu.step_size
    c = dataclasses.replace(cfg.control, modal_energy_scale=(), process_noise_scale=())
    plain = dataclasses.replace(cfg, control=c)
    scaled = dataclasses.replace(cfg, control=dataclasses.replace(c, modal_energy_scale=(2.0,) * n,
                                                                  process_noise_scale=(3.0,) * (n + 1)))
    scalar = dataclasses.replace(cfg, control=dataclasses.replace(c, modal_energy_weight=2.0 * c.modal_energy_weight))
    assert np.array_equal(state_weight(scaled, des.reduced), state_weight(scalar, des.reduced))
    last = mode_clusters(des.reduced)[-1]                      # the highest cluster: modes 9-10
    assert last == [n - 2, n - 1]
    f_e, f_q = np.ones(n), np.ones(n + 1)
    f_e[last], f_q[[1 + i for i in last]] = 5.0, 7.0
    one = dataclasses.replace(cfg, control=dataclasses.replace(c, modal_energy_scale=tuple(f_e),
                                                               process_noise_scale=tuple(f_q)))
    d = np.diag(state_weight(one, des.reduced)) / np.diag(state_weight(plain, des.reduced))
    want = np.ones(1 + 2 * n)
    want[[1 + i for i in last] + [1 + n + i for i in last]] = 5.0
    np.testing.assert_allclose(d, want, rtol=1e-15)
    q0 = case_estimator(plain, des.truth_plant, des.reduced, des.sensors, h).process_intensity
    q1 = case_estimator(one, des.truth_plant, des.reduced, des.sensors, h).process_intensity
    ne = des.truth_plant.n_modes
    # the process noise of design mode i sits on chi'_i: state 1 + ne + i; the sensors' terms are untouched
    assert {tuple(i) for i in np.argwhere(q1 != q0)} == {(1 + ne + i, 1 + ne + i) for i in last}
    for i in last:
        assert q1[1 + ne + i, 1 + ne + i] - q0[1 + ne + i, 1 + ne + i] == pytest.approx(6.0 * c.process_noise,
                                                                                         rel=1e-12)


def test_factors_that_split_a_cluster_of_modes_are_refused_by_name():
    """Modes 1-4 of the default wing are the two halves' flutter pairs (two complex pairs
    1.4e-4 apart): their real coordinates are a convention of the reduction, so a weight
    that differs between them would depend on it; the design refuses it and names them."""
    import dataclasses
    from builder.control.design import case_estimator, state_weight
    from builder.control.weights import mode_clusters
    from builder.errors import ModelError
    from validation.common import wing_design
    cfg, _, des = wing_design(False)
    n = des.reduced.n_modes
    assert mode_clusters(des.reduced)[0] == [0, 1, 2, 3]
    split = (1.0, 2.0) + (1.0,) * (n - 2)
    bad = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, modal_energy_scale=split))
    with pytest.raises(ModelError, match=r"control.modal_energy_scale: design modes 1, 2, 3, 4 form one cluster"):
        state_weight(bad, des.reduced)
    bad = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, process_noise_scale=(9.0,) + split))
    with pytest.raises(ModelError, match=r"control.process_noise_scale: design modes 1, 2, 3, 4"):
        case_estimator(bad, des.truth_plant, des.reduced, des.sensors, 1e-3)
