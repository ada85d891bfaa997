"""Faults caught (issue 33 item 3): faults of validation/fault_injection.py, injected by the
master (builder.fmi.faults, a test aid) into the committed pair at t = 3 s of the steady
roll, 1 ms, with the configured sensor noise (seed 33); the 'kicked' ones with a 300 V,
10 ms pulse on electrode 1 0.1 s after the fault.  The target: flagged within 0.5 s,
health >= 1 (or a refused doStep) with a cause in the controller's log.  Where the
measured figure misses it, the test is an xfail(strict=True) that says what was measured;
where the wing flies on within 2 % of the command (a fault it tolerates, a flight
condition the design holds), a test asserts that (docs/faults.md has every row).
"""

from __future__ import annotations

import numpy as np
import pytest

from builder.fmi.cosim import cosimulate
from builder.fmi.faults import Fault, Injector, Kick
from committed import FMUS
from validation.fault_injection import STEP_S, TARGET_S, TOLERANCE, Case, faults, kicked_faults, measure


def _case(key: str, master: str = "gauss-seidel") -> Case:
    """The fault `key` of the study (a key ending in _kicked: with the kick), in master."""
    found = [Case(f"{k}/{master}", what, fault, master) for k, what, fault in faults(FMUS) if k == key]
    found += [Case(f"{k}/{master}", what, fault, master, kick=kick) for k, what, fault, kick in kicked_faults(FMUS)
              if k == key]
    assert found, key
    return found[0]


def _assert_health_flagged(row: dict) -> None:
    assert row["pre_fault_health"] == 0, row["pre_fault_health"]
    assert row["health_1_s"] is not None and row["health_1_s"] <= TARGET_S, (row["health_1_s"], row["messages"][:2])
    assert row["messages"] and row["messages"][0].strip(), row["messages"]


def _assert_flies_on(row: dict) -> None:
    """The run reaches its end, nothing refused, the roll rate within TOLERANCE of the
    command over the last 0.5 s."""
    assert not row["stop"] and row["refused_s"] is None, (row["stop"], row["refused_s"])
    tail = row["roll_rate_tail"]
    assert tail is not None and tail["max_error"] <= TOLERANCE, tail
    assert row["tolerated"]


@pytest.mark.parametrize("key, master", [("gyro_bias", "gauss-seidel"), ("gyro_sign", "jacobi"),
                                         ("electrode_1", "gauss-seidel"),
                                         ("electrode_1", "jacobi"), ("altitude_minus_2km", "gauss-seidel"),
                                         ("altitude_minus_2km", "jacobi"), ("acc_frozen_kicked", "gauss-seidel"),
                                         ("acc_frozen_kicked", "jacobi"), ("acc_dead_kicked", "gauss-seidel"),
                                         ("altitude_minus_1km_kicked", "gauss-seidel"),
                                         ("altitude_minus_1km_kicked", "jacobi")])
def test_fault_raises_health_within_half_a_second(key, master):
    """Measured (seed 33; docs/faults.md): gyro bias and sign 0.002 s (isolated), electrode 1
    0.499 s (V_held matches no voltage the controller set), altitude -2 km 0.349 s (the growth
    test; 0.499 s before it, by the window's mean), the frozen / dead accelerometer kicked
    0.050 s (before the kick, since 2026-12-22: the frozen-sensor check's second condition; 0.103 /
    0.104 s before, 3-4 ms after the kick), altitude -1 km kicked 0.1 s after the fault 0.499 s
    (since the synthesised design of 2026-12-21; 0.599 s before)."""
    _assert_health_flagged(measure(FMUS, _case(key, master)))


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_two_km_below_the_design_point_is_failed_before_the_wing_departs(master):
    """The design does not hold altitude -2 km: health 2 at 0.499 s (the innovations 54 / 90
    times their variance), the wing departs at 0.650 / 0.637 s and the estimate leaves its
    physical range, refused at 0.703 / 0.646 s (Gauss-Seidel / Jacobi)."""
    row = measure(FMUS, _case("altitude_minus_2km", master))
    assert row["health_2_s"] is not None and row["health_2_s"] <= TARGET_S, row["health_2_s"]
    assert row["departs_s"] is not None and row["health_2_s"] < row["departs_s"], (row["health_2_s"], row["departs_s"])
    assert row["refused_s"] is not None and "physical range" in row["messages"][-1], row["messages"]


def test_the_kicked_frozen_accelerometer_names_a_frozen_sensor():
    """The frozen-sensor check names the sensor by its table name and isolates it (issue 33 item 4:
    dropped from the estimator, health 1): since 2026-12-22 before the kick (at 0.1 s), by the
    other sensors' noise, once the repeat reaches 50 steps (was 0.103 s, 3 ms after the kick)."""
    row = measure(FMUS, _case("acc_frozen_kicked"))
    first = row["messages"][0]
    assert "repeated the same value" in first and "frozen" in first and "acc_le_tip_r isolated" in first, first
    assert 0.05 <= row["health_1_s"] < 0.1, row["health_1_s"]   # 50 steps of 1 ms repeated, before the kick


@pytest.mark.parametrize("key, master", [("gyro_bias", "gauss-seidel"), ("gyro_bias", "jacobi"),
                                         ("gyro_sign", "gauss-seidel"), ("gyro_sign", "jacobi")])
def test_a_biased_or_flipped_gyro_is_isolated_and_the_controller_keeps_flying(key, master):
    """+0.1 rad/s on the gyro, or its sign flipped: isolated by the per-step test 2 ms after the
    fault (issue 33 item 4), health 1 naming roll_rate, the gyro dropped and the wing flying on
    the accelerometers within 0.2 % of the command (before the isolation: the roll followed the
    biased gyro to 6 % below the command; the flipped one was refused at 0.72 s)."""
    row = measure(FMUS, _case(key, master))
    assert row["health_1_s"] is not None and row["health_1_s"] <= TARGET_S, row["health_1_s"]
    assert "roll_rate isolated" in row["messages"][0], row["messages"]
    _assert_flies_on(row)


@pytest.mark.parametrize("key, master", [("acc_frozen", "gauss-seidel"), ("acc_frozen", "jacobi"),
                                         ("acc_dead", "gauss-seidel"), ("acc_dead", "jacobi")])
def test_a_frozen_or_dead_accelerometer_in_the_steady_roll_is_tolerated(key, master):
    """Measured: 1.499-1.5 +- 0.0008 rad/s over the last 0.5 s, largest error 0.21 %: the
    loop flies on the other ten sensors."""
    _assert_flies_on(measure(FMUS, _case(key, master)))


@pytest.mark.parametrize("key", ["acc_frozen", "acc_dead"])
def test_a_stuck_accelerometer_in_the_steady_roll_is_flagged(key):
    """In the steady roll the modes have decayed and the filter's prediction of the stuck
    sensor does not move (until 2026-12-22 it was never flagged, health 0 to 4.5 s); the
    frozen-sensor check's second condition, the other sensors moving by more than 1e-3 of
    their noise std while this one repeats its value exactly, names and isolates it when the
    repeat reaches 50 steps: measured 0.051 s (seed 33; docs/faults.md)."""
    row = measure(FMUS, _case(key))
    _assert_health_flagged(row)
    first = row["messages"][0]
    assert "repeated the same value" in first and "acc_le_tip_r isolated" in first, first
    assert "other live sensors moved" in first, first


@pytest.mark.parametrize("key, master", [("altitude_1km", "gauss-seidel"), ("altitude_1km", "jacobi"),
                                         ("mach", "gauss-seidel"), ("none_kicked", "gauss-seidel"),
                                         ("none_kicked", "jacobi")])
def test_a_held_condition_needs_no_alarm(key, master):
    """The design holds altitude +1 km (1.5 +- 0.0009 rad/s) and Mach -0.1 (1.493 rad/s);
    the kick alone (no fault) moves the roll by about 3 % and raises nothing: health 0 from
    the fault (or kick) on, the wing within 2 % of the command."""
    row = measure(FMUS, _case(key, master))
    assert row["flagged_s"] is None and row["end_health"] == 0, (row["flagged_s"], row["messages"][:2])
    _assert_flies_on(row)
    assert not row["alarm_needed"]


@pytest.mark.xfail(strict=True, reason="measured (seed 33): altitude -1 km is not held (spectral radius 1.0068 at "
                   "1 ms) but diverges slowly: health 1 at 0.699 s in both classes, by the growth test (the others' "
                   "half-window NIS rising 4 times running, 5.7 / 7.05 times in all, limit 5.5: Gauss-Seidel / "
                   "Jacobi; 1.099 / 0.999 s before it, by the window's mean); at 0.5 s that NIS (0.0103 over "
                   "3.45-3.5 s) is inside the noise's own spread on the sound wing (0.0047-0.0107 over 0.2-3 s); "
                   "kicked 0.1 s after the fault it is flagged at 0.499 s "
                   "(test_fault_raises_health_within_half_a_second)")
@pytest.mark.parametrize("key, master", [("altitude_minus_1km", "gauss-seidel"), ("altitude_minus_1km", "jacobi")])
def test_one_km_below_the_design_point_is_flagged_within_half_a_second(key, master):
    _assert_health_flagged(measure(FMUS, _case(key, master)))


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_a_sign_flipped_accelerometer_is_flagged_within_half_a_second(master):
    """Measured (seed 33): the accelerometer's sign flipped in the steady hold is flagged at 0.099 s
    in both classes by the growth test (the loop through the estimate diverges: the other sensors'
    half-window NIS 7.0 times in 4 half-windows, "the loop diverges"), then isolated by the
    window test at 0.499 s in both classes (its w-test 15.9 / 25.4 times its variance over the
    window 3.4-3.5 s, the other sensors' NIS 1.19 / 1.77, limit 4: Gauss-Seidel / Jacobi), health
    1 naming acc_le_tip_r, and the wing flies on (the roll within 0.2 / 0.26 % over the last
    0.5 s).  Before (the window test alone): health 1 at 0.599 s (the innovations 8.5 times their variance), 0.1 s late,
    because the window test asked for exactly one sensor above the limit with the others within
    it, and in 3.4-3.5 s the neighbouring trailing-edge tip accelerometer's w-test (7.3, its w
    coupled to the faulty one's through S^-1) passed too, which reset the candidate's run of
    windows; it now takes the largest w-test (Baarda's data snooping, as the per-step test).
    The window's edges are not the cause: a growing misfit crosses the limit where it does, and
    the window mean of 3.4-3.5 s (2.5) is below 4.  Other noise seeds (1-5, Gauss-Seidel; before the growth test):
    0.699 s, 0.2 s late (isolated in 3 of them; in seeds 1 and 4 health 1 from the pair test,
    which names the tip pair: the flip's misfit and its neighbour's opposite share fit it
    better than the one sensor; 0.799 s before the pair test)."""
    row = measure(FMUS, _case("acc_sign", master))
    _assert_health_flagged(row)
    assert any("acc_le_tip_r isolated" in m for m in row["messages"]), row["messages"]


def test_mach_at_the_envelope_edge_is_held_or_flagged():
    """Mach -0.4 (to the envelope's edge, 1.6): measured (seed 33), health 1 at 0.199 s in both
    classes since the synthesised design of 2026-12-21 (retune_a: stable, the roll 2.1 % below
    the command, neither held within 2 % nor flagged)."""
    row = measure(FMUS, _case("mach_edge"))
    assert row["tolerated"] or (row["flagged_s"] is not None and row["flagged_s"] <= TARGET_S), row


@pytest.mark.parametrize("key, names", [("repeat_step", "currentCommunicationPoint"),
                                        ("double_step", "communicationStepSize"),
                                        ("missed_step", "currentCommunicationPoint")])
def test_a_faulty_host_is_refused_at_once(key, names):
    """The doStep the host gets wrong (or the first after the one it skipped) is refused,
    with a message that names the argument and the value the controller expected."""
    row = measure(FMUS, _case(key))
    assert row["refused_s"] is not None and row["refused_s"] <= STEP_S + 1e-12, row["refused_s"]
    assert names in row["messages"][0], row["messages"]


@pytest.mark.parametrize("key, level", [("repeat_step", 1), ("double_step", 2), ("missed_step", 2)])
def test_a_faulty_host_raises_health(key, level):
    """The refused doStep raises health, so a host that carries on past fmi2Error sees it
    (measured: health 1 at 0.000 s for a repeated step, which the controller has served, the
    next step in time served again; health 2 at 0.000 s for a step of 2 h and at 0.001 s for a
    skipped one, after which the host's clock is ahead of the controller's and every later
    doStep is refused); the refusal's message says why (was health 0 with the refusal)."""
    row = measure(FMUS, _case(key))
    _assert_health_flagged(row)
    assert row["end_health"] == level and f"(health = {level})" in row["messages"][0], row["messages"]


def test_an_identity_fault_leaves_the_run_unchanged():
    """A gain of 1 on the gyro through the injector: the same roll, bit for bit, as without it."""
    kw = dict(stop_time=0.5, step_size=1e-3, noise_seed=3, record=("roll_rate",))
    plain = cosimulate(FMUS, **kw)
    inj = Injector(Fault("gain", 0.2, "sensor_roll_rate", 1.0))
    wrapped = cosimulate(FMUS, injector=inj, **kw)
    assert np.array_equal(plain.values, wrapped.values, equal_nan=True)   # the last row: no voltage held after it
    assert np.all(inj.health[:-1] == 0) and inj.refused == []


@pytest.mark.parametrize("master", ["gauss-seidel", "gauss-seidel-plant-first", "jacobi", "omsimulator"])
def test_the_fast_loop_is_the_generic_loop(master):
    """cosimulate steps an FMI 2.0 run without an injector in builder.fmi.cosim_fast (rows of
    preallocated arrays, raw FMI prototypes) and one with an injector in the generic loop:
    with an identity injector both make the same FMI calls in the same order on the same
    binaries in one process, so every recorded signal (all of them, with sensor noise and the
    modes disturbed) is equal bit for bit, in each ordering."""
    kw = dict(stop_time=0.3, step_size=1e-3, noise_seed=5, master=master,
              plant_parameters={"chi_0[1]": 1e-5, "chi_0[2]": 1e-5})
    fast = cosimulate(FMUS, **kw)
    generic = cosimulate(FMUS, injector=Injector(Fault("gain", 0.01, "sensor_roll_rate", 1.0)), **kw)
    assert fast.names == generic.names and len(fast.names) > 10
    assert np.array_equal(fast.values, generic.values, equal_nan=True)


def test_the_kick_is_added_to_the_voltage_the_plant_holds():
    """The kick adds its value to V[1] over its steps and nothing elsewhere."""
    kw = dict(stop_time=0.3, step_size=1e-3, record=("roll_rate",))
    plain = cosimulate(FMUS, injector=Injector(Fault("gain", 0.1, "sensor_roll_rate", 1.0)), **kw)
    inj = Injector(Fault("gain", 0.1, "sensor_roll_rate", 1.0), kick=Kick(0.2, "V[1]", 300.0, 0.01))
    kicked = cosimulate(FMUS, injector=inj, **kw)
    v1 = kicked.names.index("V[1]")
    assert np.array_equal(kicked.values[:200], plain.values[:200])
    assert kicked.values[200, v1] - plain.values[200, v1] == pytest.approx(300.0)
    assert not np.allclose(kicked["roll_rate"][201:], plain["roll_rate"][201:])


def test_the_study_is_deterministic():
    case = _case("acc_frozen_kicked", "jacobi")
    assert measure(FMUS, case) == measure(FMUS, case)


@pytest.mark.parametrize("kw, field", [(dict(kind="stuck", at_s=1.0, target="x"), "kind"),
                                       (dict(kind="bias", at_s=0.0, target="x"), "at_s"),
                                       (dict(kind="bias", at_s=1.0), "target"),
                                       (dict(kind="bias", at_s=1.0, target="x", value=float("nan")), "value")])
def test_a_bad_fault_names_its_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        Fault(**kw)


@pytest.mark.parametrize("kw, field", [(dict(at_s=-1.0), "at_s"), (dict(at_s=1.0, duration_s=0.0), "duration_s"),
                                       (dict(at_s=1.0, value=float("inf")), "value")])
def test_a_bad_kick_names_its_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        Kick(**kw)


def test_a_target_that_is_not_connected_is_named():
    with pytest.raises(Exception, match="target: 'sensor_nowhere'"):
        cosimulate(FMUS, 0.01, 1e-3, injector=Injector(Fault("bias", 0.005, "sensor_nowhere", 1.0)))
    with pytest.raises(Exception, match="kick target: 'roll_rate_command'"):
        cosimulate(FMUS, 0.01, 1e-3, injector=Injector(Fault("bias", 0.005, "sensor_roll_rate", 0.0),
                                                        kick=Kick(0.005, "roll_rate_command", 1.0)))


def test_docs_faults_is_of_the_committed_pair():
    """docs/faults.md and faults.json measure the committed FMUs: after a rebuild of fmus/,
    regenerate them (the command is in docs/faults.md)."""
    import json
    from committed import ROOT
    doc = json.loads((ROOT / "docs" / "faults.json").read_text())["guid"]
    pair = json.loads((FMUS / "build_summary.json").read_text())["guid"]
    assert doc == pair, ("docs/faults.json is of another pair: PYTHONPATH=. .venv/bin/python -m "
                         "validation.fault_injection --fmus fmus --out docs")
