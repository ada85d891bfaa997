"""The controller's design for the host's step, computed in the FMU (issue "The pair holds
in every host", item 3; docs/model.md, "Any step, either ordering").

References: scipy's Riccati solver (solve_discrete_are, a generalised-Schur method of its
own) through the builder's design (builder.control.sampled.sampled_design and
builder.control.estimator.kalman_filter), against the runtime's doubling algorithm
(fmu_src/smartwing_fmu_common.py, which the native runtime implements line for line);
the builder's sampled-loop simulation (run_loop) of the default pair, against the FMUs
designing themselves at a step they were not built for.  Tolerances: the two Riccati
solvers agree to their conditioning (measured 4e-8 on the gains, 1.2e-9 on the Kalman
gain; asserted 1e-6); the co-simulation repeats the same arithmetic in another order
(asserted 1e-6 of the run's peak over 1 s).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from builder.control.design import case_estimator
from builder.control.estimator import kalman_filter, run_loop
from builder.control.sampled import sampled_design
from builder.fmi.cosim import MODE_AMPLITUDE, cosimulate
from builder.fmi.interface import CONTROLLER_FILE

ROOT = Path(__file__).resolve().parents[2]
STEPS = (0.5e-3, 1e-3, 2e-3, 5e-3, 10e-3)


@pytest.fixture(scope="module")
def runtime():
    """The pythonfmu runtime's numerical core, imported from fmu_src as the FMU ships it."""
    path = ROOT / "fmu_src" / "smartwing_fmu_common.py"
    spec = importlib.util.spec_from_file_location("_smw_common_test", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def design():
    from validation.common import wing_design
    return wing_design(False)


@pytest.mark.parametrize("h", STEPS)
@pytest.mark.parametrize("timing", ["gauss-seidel", "jacobi"])
def test_runtime_lqr_equals_scipy(runtime, design, h, timing):
    _, _, des = design
    A, B = des.reduced.state_matrices()
    ref = sampled_design(A, B, des.rss.Q, des.rss.R, h, timing, des.state_weight)
    K_x, K_u = runtime.sampled_lqr(A, B, des.rss.Q, des.rss.R, h, timing, des.state_weight)
    assert np.linalg.norm(K_x - ref.K_x) <= 1e-6 * np.linalg.norm(ref.K_x)
    assert np.linalg.norm(K_u - ref.K_u) <= 1e-6 * max(np.linalg.norm(ref.K_u), 1.0)


@pytest.mark.parametrize("h", STEPS)
def test_runtime_kalman_filter_equals_scipy(runtime, design, h):
    """The runtime's filter (SDA doubling) from the controller data's design inputs (the
    model with the sensors' low-passes, its process intensity, the sample noise and the
    first prior's covariance) against the builder's (scipy's solve_discrete_are)."""
    from builder.control.sensors import sensor_system
    cfg, _, des = design
    plant = des.truth_plant
    system = sensor_system(plant, des.sensors)
    ref = kalman_filter(plant, des.sensors, h, cfg.control.process_noise)
    density, std = ref.sample_noise
    d = {"est_A": system.A, "est_B": system.B, "est_C": system.C, "est_M": np.eye(system.C.shape[0]),
         "sample_noise_density": density, "sample_noise_std": std, "est_Qc": ref.process_intensity,
         "est_P0": ref.prior_covariance}
    got = runtime.kalman_design(d, h)
    for key, want in (("est_L", ref.L), ("est_J", ref.J), ("est_Phi", ref.Phi), ("est_Gamma", ref.Gamma)):
        assert np.linalg.norm(got[key] - want) <= 1e-6 * np.linalg.norm(want), key


def test_runtime_dare_refuses_an_unstabilisable_pair(runtime):
    """An unstable mode the input cannot reach has no stabilising solution: None, not a number."""
    A = np.diag([1.5, 0.5])
    B = np.array([[0.0], [1.0]])
    assert runtime.dare(A, B, np.eye(2), np.eye(1)) is None


@pytest.mark.parametrize("backend", ["native", "python"])
@pytest.mark.parametrize("h", [5e-3, 10e-3])
def test_the_fmu_designs_itself_for_a_step_it_was_not_built_for(request, design, backend, h):
    """The default pair (built for 1 ms) at h, controller first, against the builder's
    sampled loop designed at h (run_loop: the same law, computed by scipy): the mode-decay
    run from the trimmed roll."""
    cfg, _, des = design
    fmus = request.getfixturevalue("default_build" if backend == "native" else "python_build")
    A, B = des.reduced.state_matrices()
    loop = sampled_design(A, B, des.rss.Q, des.rss.R, h, "gauss-seidel", des.state_weight)
    est = case_estimator(cfg, des.truth_plant, des.reduced, des.sensors, h)
    n = des.truth_plant.n_modes
    x0 = np.zeros(1 + 2 * n)
    x0[1] = x0[2] = MODE_AMPLITUDE
    steps = int(round(1.0 / h))
    ref = run_loop(des.truth_plant, des.sensors, est, loop, des.reduced, x0, steps)["x"]
    r = cosimulate(fmus, steps * h, h, master="gauss-seidel", record=("chi[1]", "chi[2]"),
                   plant_parameters={"roll_rate_0": 1.5, "chi_0[1]": MODE_AMPLITUDE, "chi_0[2]": MODE_AMPLITUDE})
    for i in (1, 2):
        err = np.max(np.abs(r[f"chi[{i}]"] - ref[:, i]))
        # relative to the run's peak (at coarse steps the flutter pair grows to several times
        # the start before the loop catches it, and the round-off with it)
        assert err <= 1e-6 * np.max(np.abs(ref[:, i])), (i, err)


def _controller(d):
    from hosts import initialised_controller
    return initialised_controller(d)


@pytest.mark.parametrize("backend", ["native", "python"])
def test_a_step_outside_the_range_is_refused_naming_it(request, backend, capfd):
    fmus = request.getfixturevalue("default_build" if backend == "native" else "python_build")
    f = _controller(fmus)
    try:
        with pytest.raises(FMICallException):
            f.doStep(0.0, 20e-3)                 # served before the truth-plant ladder, now refused
        out = capfd.readouterr().out
        assert "0.02" in out and "[0.0005, 0.01] s" in out, out[-800:]
    finally:
        f.terminate()
        f.freeInstance()


@pytest.mark.parametrize("backend", ["native", "python"])
def test_a_step_that_changes_is_refused_and_a_roundoff_remainder_is_held(request, backend, capfd):
    fmus = request.getfixturevalue("default_build" if backend == "native" else "python_build")
    f = _controller(fmus)
    md = read_model_description(str(fmus / CONTROLLER_FILE))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    try:
        f.doStep(0.0, 2e-3)
        f.doStep(2e-3, 2e-3)
        V = f.getReal([vr["V[1]"], vr["V[2]"]])
        f.doStep(4e-3, 3.3e-13)                     # OMSimulator's last step to its stop time
        assert f.getReal([vr["V[1]"], vr["V[2]"]]) == V
        with pytest.raises(FMICallException):
            f.doStep(4e-3 + 3.3e-13, 1e-3)
        out = capfd.readouterr().out
        assert "not a step that changes" in out and "[0.0005, 0.01] s" in out, out[-800:]
    finally:
        f.terminate()
        f.freeInstance()
