"""Faults caught (issue 33 item 3): faults of validation/fault_injection.py, injected by the
master (builder.fmi.faults, a test aid) into the committed pair at t = 3 s, 1 ms, with the
configured sensor noise (seed 33), each flagged within 0.5 s: health >= 1 with a cause in
the controller's log.  Where the measured figure misses that, the test is an
xfail(strict=True) that says what was measured (docs/faults.md has every row).
"""

from __future__ import annotations

import numpy as np
import pytest

from builder.fmi.cosim import cosimulate
from builder.fmi.faults import Fault, Injector
from committed import FMUS
from validation.fault_injection import STEP_S, TARGET_S, Case, faults, measure


def _case(key: str, master: str = "gauss-seidel") -> Case:
    """The fault `key` of the study, in master."""
    found = [Case(f"{k}/{master}", what, fault, master) for k, what, fault in faults(FMUS) if k == key]
    assert found, key
    return found[0]


def _assert_health_flagged(row: dict) -> None:
    assert row["pre_fault_health"] == 0, row["pre_fault_health"]
    assert row["health_1_s"] is not None and row["health_1_s"] <= TARGET_S, (row["health_1_s"], row["messages"][:2])
    assert row["messages"] and row["messages"][0].strip(), row["messages"]


@pytest.mark.parametrize("key, master", [("gyro_bias", "gauss-seidel"), ("gyro_sign", "jacobi"),
                                         ("acc_sign", "gauss-seidel"), ("acc_dead", "jacobi"),
                                         ("acc_frozen", "jacobi"), ("electrode_1", "gauss-seidel"),
                                         ("altitude_1km", "gauss-seidel"), ("altitude_1km", "jacobi"),
                                         ("mach", "gauss-seidel")])
def test_fault_raises_health_within_half_a_second(key, master):
    _assert_health_flagged(measure(FMUS, _case(key, master)))


def test_altitude_step_is_failed_and_refused():
    """The LQG trusts its model: 1 km above its design point the estimate leaves its
    physical range (measured 0.061 s after the step), health 2, and the doStep is refused."""
    row = measure(FMUS, _case("altitude_1km"))
    assert row["health_2_s"] is not None and row["health_2_s"] <= TARGET_S, row["health_2_s"]
    assert row["refused_s"] == row["health_2_s"] and "physical range" in row["messages"][-1], row["messages"]


def test_a_biased_gyro_is_failed_and_the_controller_keeps_flying():
    """+0.1 rad/s on the gyro: health 2 at the end of the innovation window (measured
    0.099 s), and no doStep refused to the end of the run (measured: the roll holds at
    1.48 +- 0.12 rad/s; the model and the accelerometers outvote the gyro)."""
    row = measure(FMUS, _case("gyro_bias"))
    assert row["health_2_s"] is not None and row["health_2_s"] <= TARGET_S, row["health_2_s"]
    assert row["refused_s"] is None and not row["stop"], (row["refused_s"], row["stop"])


@pytest.mark.parametrize("key, names", [("repeat_step", "currentCommunicationPoint"),
                                        ("double_step", "communicationStepSize"),
                                        ("missed_step", "currentCommunicationPoint")])
def test_a_faulty_host_is_refused_at_once(key, names):
    """The doStep the host gets wrong (or the first after the one it skipped) is refused,
    with a message that names the argument and the value the controller expected."""
    row = measure(FMUS, _case(key))
    assert row["refused_s"] is not None and row["refused_s"] <= STEP_S + 1e-12, row["refused_s"]
    assert names in row["messages"][0], row["messages"]


@pytest.mark.xfail(strict=True, reason="measured: the controller refuses the host's wrong doStep (fmi2Error) at once but "
                   "leaves health at 0; a host that carries on past fmi2Error sees health 0 while every later doStep "
                   "is refused and the wing departs (0.124 s after a step of 2 h)")
@pytest.mark.parametrize("key", ["repeat_step", "double_step", "missed_step"])
def test_a_faulty_host_raises_health(key):
    _assert_health_flagged(measure(FMUS, _case(key)))


@pytest.mark.xfail(strict=True, reason="measured: a frozen accelerometer, Gauss-Seidel, seed 33: the wing departs 0.041 s "
                   "after the fault (roll rate beyond 15 rad/s), the controller's frozen-sensor check says health 1 "
                   "at 0.050 s (it needs 0.05 s of repeats); caught within 0.5 s, but after the departure")
def test_a_frozen_accelerometer_is_flagged_before_the_wing_departs():
    row = measure(FMUS, _case("acc_frozen"))
    assert row["health_1_s"] is not None and row["departs_s"] is not None and row["health_1_s"] <= row["departs_s"], row


def test_an_identity_fault_leaves_the_run_unchanged():
    """A gain of 1 on the gyro through the injector: the same roll, bit for bit, as without it."""
    kw = dict(stop_time=0.5, step_size=1e-3, noise_seed=3, record=("roll_rate",))
    plain = cosimulate(FMUS, **kw)
    inj = Injector(Fault("gain", 0.2, "sensor_roll_rate", 1.0))
    wrapped = cosimulate(FMUS, injector=inj, **kw)
    assert np.array_equal(plain.values, wrapped.values, equal_nan=True)   # the last row: no voltage held after it
    assert np.all(inj.health[:-1] == 0) and inj.refused == []


def test_the_study_is_deterministic():
    case = _case("acc_sign", "jacobi")
    assert measure(FMUS, case) == measure(FMUS, case)


@pytest.mark.parametrize("kw, field", [(dict(kind="stuck", at_s=1.0, target="x"), "kind"),
                                       (dict(kind="bias", at_s=0.0, target="x"), "at_s"),
                                       (dict(kind="bias", at_s=1.0), "target"),
                                       (dict(kind="bias", at_s=1.0, target="x", value=float("nan")), "value")])
def test_a_bad_fault_names_its_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        Fault(**kw)


def test_a_target_that_is_not_connected_is_named():
    with pytest.raises(Exception, match="target: 'sensor_nowhere'"):
        cosimulate(FMUS, 0.01, 1e-3, injector=Injector(Fault("bias", 0.005, "sensor_nowhere", 1.0)))


def test_docs_faults_is_of_the_committed_pair():
    """docs/faults.md and faults.json measure the committed FMUs: after a rebuild of fmus/,
    regenerate them (the command is in docs/faults.md)."""
    import json
    from committed import ROOT
    doc = json.loads((ROOT / "docs" / "faults.json").read_text())["guid"]
    pair = json.loads((FMUS / "build_summary.json").read_text())["guid"]
    assert doc == pair, ("docs/faults.json is of another pair: PYTHONPATH=. .venv/bin/python -m "
                         "validation.fault_injection --fmus fmus --out docs")
