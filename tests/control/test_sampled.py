"""Sampled-data RSS-LQR (builder.control.sampled) and the FMUs that run it.

References: the closed form of the sampled cost of a scalar plant (Van Loan's integral
done by hand); the continuous-time RSS gain (the limit h -> 0); the cost of the loop by
brute-force summation along its trajectory; the issue's own observations of the
continuous law (stable at 1-5 ms and diverging at 10 ms in a Gauss-Seidel master,
diverging at 5 ms and fine at 1-2 ms in libcosim's Jacobi master); the paper's manoeuvre
(1.5 rad/s held, modes decaying) co-simulated in our master and in libcosim.

The co-simulated pairs are the default's: the controller reads the default sensors
through its Kalman filter and the plant is the 30-mode truth plant (issue "Physical
sensor ports": 1 ms and 10 ms, both orderings, fmpy and libcosim; libcosim is a Jacobi
master, so it runs the Jacobi builds).
"""

import json
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from committed import FMUS
from builder import config
from builder.fmi.cosim import CoSimulationDiverged, cosimulate, cosimulate_libcosim
from builder.fmi.build import DesignCheckError, build
from builder.fmi.interface import SSP_FILE
from builder.control.sampled import continuous_law, discretise, sampled_design

P_D = 1.5


@pytest.fixture(scope="module")
def plant():
    """The paper's RSS design (its weights, R = 0.01) on the default wing's design model: the
    figures of the issue "Sampled-data RSS design" are properties of that loop."""
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    cfg = config.load_default(PAPER_WEIGHTS)
    des = design_controller(cfg, build_aeroelastic(cfg), truth=False)
    r = des.rss
    return r.A, r.B, r.Q, r.R, r.K


def _cfg(**over):
    return config.load_default(over)


PAPER_WEIGHTS = {"control.voltage_weight": 0.01, "control.roll_rate_weight": 0.0, "control.modal_energy_weight": 0.0,
                 "flight.altitude": 30000.0}
"""The paper's weights (the default wing adds a roll-rate and a modal-energy weight and
uses R = 0.0282: docs/model.md, "Margins"), at 30 km, the flight point where the issue
"Sampled-data RSS design" observed the continuous law's step limits (the default point
since 2026-12-21 is 40.2 km; 30 km is the stressed case wing_30km.toml)."""
PAPER_LOOP = {"control.feedback": "state", "fmu.plant_modes": 10, **PAPER_WEIGHTS}
"""The paper's state-derivative loop on the design model itself (the continuous law's
step limits are properties of that loop; on the truth plant it is unstable at 1 ms)."""


# ----------------------------------------------------------------------------------
# The discretisation and the design
# ----------------------------------------------------------------------------------

def test_sampled_cost_weight_matches_the_scalar_closed_form():
    """x' = a x + b u, u held: x'(s) = e^(a s) (a x0 + b u), so the cost over one step is
    q (e^(2 a h) - 1) / (2 a) (a x0 + b u)^2 + r h u^2."""
    a, b, q, r, h = 3.0, -2.0, 0.7, 0.05, 0.04
    Phi, Gam, W = discretise(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]), h)
    c = q * (math.exp(2 * a * h) - 1) / (2 * a)
    ref = c * np.outer([a, b], [a, b]) + np.diag([0.0, r * h])
    assert np.allclose(W, ref, rtol=1e-12, atol=0)
    assert Phi[0, 0] == pytest.approx(math.exp(a * h), rel=1e-14)
    assert Gam[0, 0] == pytest.approx(b * (math.exp(a * h) - 1) / a, rel=1e-13)


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_sampled_gains_tend_to_the_continuous_rss_gain(plant, master):
    """As h -> 0 the sampled design's state gain tends to the continuous law's exact
    sampled form (I + K B)^-1 K A, at first order in h: the error is O(h |lambda|max)
    with the fastest closed-loop pole at 155 1/s, so 2e-3 at h = 10 us (measured 1.3e-3
    Gauss-Seidel, 5.9e-4 Jacobi), and it drops tenfold per decade of h."""
    A, B, Q, R, K = plant
    ref = continuous_law(A, B, Q, R, K, 1e-5, master).K_x
    err = {}
    for h in (1e-4, 1e-5):
        s = sampled_design(A, B, Q, R, h, master)
        err[h] = np.linalg.norm(s.K_x - ref) / np.linalg.norm(ref)
        # Jacobi: the gain on the already-decided voltage vanishes with h (one step of delay)
        assert np.linalg.norm(s.K_u) <= 5e3 * h
    assert err[1e-5] < 2e-3
    assert 8 < err[1e-4] / err[1e-5] < 12


@pytest.mark.parametrize("master,steps", [("gauss-seidel", (1e-3, 2e-3, 5e-3)), ("jacobi", (1e-3, 2e-3))])
def test_sampled_design_costs_no_more_than_the_continuous_law_on_the_sampled_loop(plant, master, steps):
    """The paper's cost J, exactly on the loop that runs (both laws where the continuous
    one is stable): the sampled design is optimal for it, so J_sampled <= J_continuous
    from the roll start and from the mode-decay start.  This can fail (it did, through an
    inaccurate Lyapunov solver, before the cost used Smith's doubling)."""
    A, B, Q, R, K = plant
    n, m = B.shape
    starts = []
    x = np.zeros(n)
    x[0] = -P_D
    starts.append(x)
    x = np.zeros(n)
    x[1] = x[2] = 1e-5
    starts.append(x)
    for h in steps:
        s, c = sampled_design(A, B, Q, R, h, master), continuous_law(A, B, Q, R, K, h, master)
        Ps, Pc = s.cost_matrix(), c.cost_matrix()
        for x0 in starts:
            z0 = x0 if master == "gauss-seidel" else np.r_[x0, np.zeros(m)]
            Js, Jc = z0 @ Ps @ z0, z0 @ Pc @ z0
            assert np.isfinite(Jc) and Js <= Jc * (1 + 1e-9), (h, Js, Jc)


def test_loop_cost_equals_brute_force_summation(plant):
    """cost_matrix (Smith's doubling) against the sum of z_k^T W_d z_k along the loop's
    trajectory (40,000 steps: the slowest pole 0.99722^40000 = 1e-48)."""
    A, B, Q, R, K = plant
    s = sampled_design(A, B, Q, R, 1e-3, "jacobi")
    M, W = s.closed_loop, s.W_d
    z = np.zeros(M.shape[0])
    z[0] = -P_D
    z0, J = z.copy(), 0.0
    for _ in range(40000):
        J += z @ W @ z
        z = M @ z
    assert z0 @ s.cost_matrix() @ z0 == pytest.approx(J, rel=1e-9)


def test_stability_map_reproduces_the_reported_limits_of_the_continuous_law(plant):
    """The issue observed the continuous law stable at 1-5 ms and diverging at 10 ms in a
    Gauss-Seidel master, and diverging at 5 ms, fine at 1-2 ms, in libcosim (Jacobi)."""
    from builder.control.sampled import largest_stable_step
    A, B, Q, R, K = plant
    gs = largest_stable_step("continuous", A, B, Q, R, K, "gauss-seidel")["largest_stable_step_s"]
    ja = largest_stable_step("continuous", A, B, Q, R, K, "jacobi")["largest_stable_step_s"]
    assert 5e-3 < gs < 10e-3
    assert 2e-3 < ja < 5e-3
    for master in ("gauss-seidel", "jacobi"):
        r = largest_stable_step("sampled", A, B, Q, R, K, master)
        assert r["stable_on_grid"] and max(r["spectral_radius"]) < 1.0


# ----------------------------------------------------------------------------------
# Builds: refused loops, failed checks, clipping, the committed summary
# ----------------------------------------------------------------------------------

def test_build_refuses_an_unstable_law_and_names_the_largest_stable_step(tmp_path):
    cfg = _cfg(**PAPER_WEIGHTS, **{"control.law": "continuous", "fmu.step_size": 0.01})
    with pytest.raises(DesignCheckError, match=r"unstable at \[fmu\] step_size = 0.01 s under a gauss-seidel "
                                               r"master .*largest stable step is 0.006\d* s"):
        build(cfg, tmp_path, progress=lambda *_: None)
    assert not list(tmp_path.glob("*.fmu"))


def test_failed_voltage_check_stops_the_build_unless_allowed_and_the_fmu_clips(tmp_path):
    # the default design: 2e5 V/m on the 0.5 mm layers, a 100 V limit, below the
    # manoeuvre's 135 V peak (the synthesised design's; retune_a's was 761 V, against a 300 V
    # limit here) and well above the 45.02 V trim (at 51 V, 6 V of authority above the trim,
    # the open-loop unstable wing, +15.2 1/s, was lost at 0.65 s: physics, not a fault of
    # the clipping)
    cfg = _cfg(**{"control.field_limit": 2e5})
    with pytest.raises(DesignCheckError, match="peak_voltage_within_limit .*> limit 100.0 V"):
        build(cfg, tmp_path / "refused", progress=lambda *_: None)
    assert not (tmp_path / "refused").exists() or not list((tmp_path / "refused").glob("*.fmu"))
    s = build(cfg, tmp_path / "allowed", progress=lambda *_: None, allow_failed_checks=True)
    assert s["failed_checks"] == ["peak_voltage_within_limit"]
    r = cosimulate(tmp_path / "allowed", 4.0, 1e-3)
    V = np.abs(r.values[:-1, [r.names.index("V[1]"), r.names.index("V[2]")]])
    assert V.max() == pytest.approx(100.0, rel=1e-12)             # clipped at the limit
    assert r.saturated_steps > 0
    late = r.time >= 2.0
    assert np.max(np.abs(r["roll_rate"][late] / P_D - 1)) < 0.01     # and still holds the roll


def test_committed_summary_has_the_stability_map():
    s = json.loads((FMUS / "build_summary.json").read_text())
    assert s["law"] == "sampled" and s["master"] == "gauss-seidel"
    for law in ("sampled", "continuous"):
        for master in ("gauss-seidel", "jacobi"):
            r = s["stability_map"][law][master]
            assert len(r["grid_s"]) == len(r["spectral_radius"]) and r["grid_s"][0] == pytest.approx(1e-4)
            assert r["grid_s"][-1] == pytest.approx(5e-2)
    assert s["sampled_loop"]["spectral_radius"] < 1
    assert "timings_s" not in s                                       # nothing run-specific is committed


# ----------------------------------------------------------------------------------
# The paper's manoeuvre at 1, 5 and 10 ms, both orderings, our master and libcosim
# ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def builds(default_build):
    """The pair for each step and ordering: the default build for all (the controller FMU
    designs its law for the host's step and finds the timing class itself, issue "The pair
    holds in every host"; a build for another [fmu] step_size or master differs in its
    SSP's step and its design report only)."""
    return {(h, m): default_build for h in (1e-3, 5e-3, 1e-2) for m in ("gauss-seidel", "jacobi")}


# the mode decay measured instead of < 10 % (tests/fmi/test_hosts.py): none since the design
# of 40.2 km (the 30 km design missed it at 5 ms Jacobi and at 10 ms)
DECAY_NOT_MET: dict = {}


def _case(h, m):
    marks = ([pytest.mark.xfail(strict=True, reason=f"target not met: modes after 1 s at {DECAY_NOT_MET[(h, m)]}")]
             if (h, m) in DECAY_NOT_MET else [])
    return pytest.param(h, m, marks=marks, id=f"{h:g}-{m}")


CASES = [(h, m) for h in (1e-3, 5e-3, 1e-2) for m in ("gauss-seidel", "jacobi")]


def _holds_the_roll(time, P):
    late = time >= 2.0
    return float(np.max(np.abs(P[late] / P_D - 1)))


@pytest.mark.parametrize("h,master", [_case(h, m) for h, m in CASES])
def test_sampled_pair_holds_the_roll_and_damps_the_modes_in_our_master(builds, h, master):
    d = builds[(h, master)]
    r = cosimulate(d, 4.0, h, master=master, record=("roll_rate",))
    assert _holds_the_roll(r.time, r["roll_rate"]) < 0.01                 # issue: within 1 % after 2 s
    m = cosimulate(d, 1.5, h, master=master, record=("chi[1]", "chi[2]"),
                   plant_parameters={"roll_rate_0": P_D, "chi_0[1]": 1e-5, "chi_0[2]": 1e-5})
    for i in (1, 2):
        assert np.max(np.abs(m[f"chi[{i}]"][m.time >= 1.0])) < 0.1 * 1e-5  # issue: below 10 % after 1 s


@pytest.mark.parametrize("h", [pytest.param(h, marks=_case(h, "jacobi").marks, id=f"{h:g}") for h in (1e-3, 5e-3, 1e-2)])
def test_jacobi_designed_pair_holds_the_roll_and_damps_the_modes_in_libcosim(builds, h):
    """libcosim's master is Jacobi: the controller finds the class."""
    d = builds[(h, "jacobi")]
    r = cosimulate_libcosim(d / SSP_FILE, 4.0, h, record=("roll_rate",))
    assert _holds_the_roll(r.time, r["roll_rate"]) < 0.01
    m = cosimulate_libcosim(d / SSP_FILE, 1.5, h, record=("chi[1]", "chi[2]"),
                            plant_parameters={"roll_rate_0": P_D, "chi_0[1]": 1e-5, "chi_0[2]": 1e-5})
    for i in (1, 2):
        assert np.max(np.abs(m[f"chi[{i}]"][m.time >= 1.0])) < 0.1 * 1e-5


def test_libcosim_and_our_jacobi_master_give_the_same_run(builds):
    """Two Jacobi masters, one in C++: the same trajectory to round-off (our rows start
    at t = 0, libcosim's at t = h).  Both controllers design their law at the first step
    for the step they are given (libcosim's in integer nanoseconds, converted back), so
    the round-off now includes that design's: measured 7.2e-10 rad/s (1.5e-10 before the
    in-FMU design); asserted 1e-8 of the command, where a wrong ordering or gain differs
    by 1e-3 and more."""
    d = builds[(5e-3, "jacobi")]
    ours = cosimulate(d, 2.0, 5e-3, master="jacobi", record=("roll_rate",))
    lc = cosimulate_libcosim(d / SSP_FILE, 2.0, 5e-3, record=("roll_rate",))
    assert np.max(np.abs(ours["roll_rate"][1:] - lc["roll_rate"])) < 1e-8 * P_D


def test_ordering_mismatch_is_reported(plant):
    """The build summary's figure of a Gauss-Seidel gain run by a Jacobi master (what a
    controller that did not find its class would do): unstable at 10 ms."""
    from builder.fmi.build import _other_ordering
    A, B, Q, R, K = plant
    s = _other_ordering(sampled_design(A, B, Q, R, 1e-2, "gauss-seidel"))
    assert s["master"] == "jacobi" and not s["stable"]


# ----------------------------------------------------------------------------------
# The controller FMU refuses a step it is not designed for; a diverging run is an error
# ----------------------------------------------------------------------------------

def _controller(d):
    from hosts import initialised_controller
    return initialised_controller(d)


def test_sampled_controller_serves_another_step(builds, capfd):
    """A build for 5 ms runs at 5.1 ms: the FMU designs its law for the host's step (the
    refusals are in tests/control/test_any_step.py)."""
    f = _controller(builds[(5e-3, "gauss-seidel")])
    try:
        f.doStep(0.0, 5.1e-3)
        f.doStep(5.1e-3, 5.1e-3)
    finally:
        f.terminate()
        f.freeInstance()


@pytest.fixture(scope="module")
def continuous_build(tmp_path_factory):
    """The paper's loop with the continuous law, built once for the two tests that run it
    (read-only: each used to build this same case for itself)."""
    d = tmp_path_factory.mktemp("continuous") / "cont"
    build(_cfg(**PAPER_LOOP, **{"control.law": "continuous"}), d, progress=lambda *_: None)
    return d


def test_continuous_controller_refuses_steps_beyond_its_stable_limit(continuous_build, capfd):
    """The continuous law serves steps up to its largest stable one under either timing
    class (the smaller: the Jacobi class's)."""
    d = continuous_build
    s = json.loads((d / "build_summary.json").read_text())
    lo, hi = s["sampled_loop"]["accepted_step_range_s"]
    assert hi == pytest.approx(min(s["stability_map"]["continuous"][m]["largest_stable_step_s"]
                                   for m in ("gauss-seidel", "jacobi")))
    f = _controller(d)
    try:
        with pytest.raises(FMICallException):
            f.doStep(0.0, 1.01 * hi)
        out = capfd.readouterr().out
        assert "outside the steps this controller serves" in out and "(continuous law)" in out, out[-600:]
        f.doStep(0.0, 0.9 * hi)                            # any stable step is fine
    finally:
        f.terminate()
        f.freeInstance()


def test_a_diverging_run_stops_with_the_time_and_step(builds):
    # a modal start 1e4 times the mode-decay run's (about 0.8 m of tip deflection, inside the
    # master's 1 m bound) at 10 ms, one step late: the clipped voltages cannot hold it and the
    # master stops the run at its bound (measured at t = 0.02 s).  The design of 40.2 km holds
    # starts of 1e-4 (the 30 km design diverged there) and refuses 1e-2 (its estimate leaves
    # the physical range: an fmi2Error, tests/fmi/test_health.py)
    with pytest.raises(CoSimulationDiverged, match=r"diverged at t = [0-9.]+ s with a step of 0.01 s") as exc:
        cosimulate(builds[(1e-3, "gauss-seidel")], 2.0, 1e-2, master="jacobi",
                   plant_parameters={"roll_rate_0": 1.5, "chi_0[1]": 1e-1, "chi_0[2]": 1e-1})
    assert 0 < exc.value.time < 2.0


def test_a_saturated_limit_cycle_is_bounded_and_reported(continuous_build):
    """The naive continuous law (no feedthrough compensation; spectral radius 1.26 at
    1 ms) no longer runs away: the clipped voltages chatter at the limit and the roll
    misses its command, which the run's saturation count shows."""
    r = cosimulate(continuous_build, 2.0, 1e-3, compensate_feedthrough=False)
    assert r.saturated_steps > 0.5 * r.steps
    assert np.max(np.abs(r.values[:-1, r.names.index("V[1]")])) == pytest.approx(15000.0, rel=1e-12)
    assert _holds_the_roll(r.time, r["roll_rate"]) > 0.01


def test_cli_cosim_refuses_a_step_outside_the_served_range(builds, capsys):
    from builder.cli import main
    assert main(["cosim", str(builds[(1e-3, "gauss-seidel")]), "--step", "0.02"]) == 2
    assert "--step 0.02 s: outside [0.0005, 0.01] s, the steps this build's controller serves" in \
        capsys.readouterr().err


def test_cli_cosim_reports_whether_the_command_was_met(builds, capsys, tmp_path):
    from builder.cli import main
    assert main(["cosim", str(builds[(1e-3, "gauss-seidel")]), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "command met (1 % after 2 s)" in out and "envelope after 1 s" in out
    assert "health       roll run 0 (ok), mode run 0 (ok)" in out
    assert main(["cosim", str(builds[(1e-3, "gauss-seidel")]), "--stop-time", "0.8", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "command not assessed" in out and "no envelope after 1 s" in out


@pytest.mark.parametrize("over,words", [({"control.law": "discrete"}, "control.law"),
                                        ({"fmu.master": "parallel"}, "fmu.master")])
def test_config_refuses_an_unknown_law_or_master(over, words):
    from builder.errors import ConfigError
    with pytest.raises(ConfigError, match=words):
        _cfg(**over)


def test_zoh_is_the_hold_of_the_cost_discretisation(plant):
    """builder.control.sampled.zoh (the hold alone) against discretise's Phi and Gamma (the same
    hold out of Van Loan's doubled exponential): one matrix exponential each, so equal to
    round-off."""
    from builder.control.sampled import zoh
    A, B, Q, R, _ = plant
    for h in (1e-3, 1e-2):
        Phi, Gam = zoh(A, B, h)
        Phi2, Gam2, _ = discretise(A, B, Q, R, h)
        np.testing.assert_allclose(Phi, Phi2, rtol=0, atol=1e-12 * np.abs(Phi2).max())
        np.testing.assert_allclose(Gam, Gam2, rtol=0, atol=1e-12 * np.abs(Gam2).max())
    with pytest.raises(ValueError, match="h: 0.0 s given"):
        zoh(A, B, 0.0)
