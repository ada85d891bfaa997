"""Fault tolerance (issue 33 item 4): a single sensor fault is isolated by the controller, the
sensor dropped from its estimator (the filter re-designed without it, in the FMU), health 1
naming the sensor by its table name, and the wing flies on: the roll within 2 % of the
command over the run's last 0.5 s and the modes excited by a kick 0.5 s after the fault
decaying (max |chi_1|, |chi_2| over the last 0.5 s below 10 % of their peak after the kick).
The committed pair, master-injected faults (validation/fault_tolerance.py; docs/faults.md,
"Fault tolerance").  Two faults at once: flagged, never silent.  Where a fault cannot be
isolated (an accelerometer's sign flipped in the steady hold), a strict xfail says what was
measured and why.
"""

from __future__ import annotations

import shutil
import struct
import zipfile

import numpy as np
import pytest

from committed import FMUS
from validation.fault_tolerance import (DECAY_LIMIT, TOLERANCE, Run, double_faults, measure, runs, sensors,
                                        single_faults)

ORDERINGS = ("gauss-seidel", "jacobi", "gauss-seidel-plant-first", "omsimulator")
SERVED = [(m, h) for h in (0.5e-3, 1e-3, 5e-3, 10e-3) for m in ORDERINGS]
SIGN_ISOLATED = {(m, h) for m in ORDERINGS for h in (1e-3, 5e-3, 10e-3)}
"""Where the accelerometer's sign flip is isolated (measured, seed 33): at 1 ms (0.499 s in every
ordering, since the window test takes the largest w-test as its candidate: the neighbouring tip
accelerometer's w-test above the limit too no longer hides it), 5 ms (0.395-0.495 s; since the
synthesised design; retune_a isolated it at 5 ms plant first only) and 10 ms (0.29-0.33 s)."""
ISOLATED = ["acc_frozen", "acc_dead", "acc_bias", "acc_noisy", "gyro_frozen", "gyro_dead", "gyro_sign", "gyro_bias",
            "gyro_noisy"]


def _run(key: str, master: str, h: float) -> Run:
    found = [r for r in runs(FMUS, (master,), (h,)) if r.key.split("/")[0] == key]
    assert found, key
    return found[0]


def _bit(name: str) -> int:
    return 1 << [s["name"] for s in sensors(FMUS)].index(name)


def _sensor(key: str) -> str:
    return {k: name for k, _, _, name in single_faults(FMUS)}[key]


def _assert_isolated_and_flying(row: dict, name: str) -> None:
    assert row["pre_fault_health"] == 0, row
    assert row["isolated_s"] is not None and row["named"] == [name], (row["isolated_s"], row["named"], row["messages"])
    assert row["dropped_mask"] == _bit(name), row["dropped_mask"]
    assert row["health_after_drop"] == [1] and row["end_health"] == 1, (row["health_after_drop"], row["messages"])
    assert row["refused_s"] is None and not row["stop"], row["stop"]
    assert row["roll_error_tail"] <= TOLERANCE, row["roll_error_tail"]
    assert max(row["modes_tail_over_peak"]) <= DECAY_LIMIT, row["modes_tail_over_peak"]


@pytest.mark.parametrize("master, h", SERVED, ids=[f"{m}-{h * 1e3:g}ms" for m, h in SERVED])
@pytest.mark.parametrize("key", ISOLATED)
def test_a_single_sensor_fault_is_isolated_and_the_wing_flies_on(key, master, h):
    """Measured (seed 33; docs/fault_tolerance.md; 2026-12-21 with the window test's largest-w-test
    candidate): the gyro's abrupt faults isolated 1-2 steps after the fault by the per-step test,
    noisy sensors 0.0015-0.195 s, the accelerometer's bias 0.0005-0.295 s (the per-step or the
    window test); a frozen or dead sensor 0.045-0.1 s after the fault, in the steady hold (the
    frozen-sensor check's second condition, since 2026-12-22; 3-5 ms after the kick before). Then
    the roll within 0.19-0.58 % of the command and the modes at 1.5-2.9 % of their post-kick peak.
    At 5 ms the accelerometer's bias trips the innovation window first (health 2 at 0.095 s, the
    window's largest w-test the accelerometer's), then the window test isolates and drops it
    (0.295 s) and health is 1 from that doStep on (the window's verdict revoked: the other
    sensors' NIS within 4 in both windows that isolated it, 3.3 in the last), the roll within
    0.43-0.59 % (was health 2 to the end: the drop did not revoke the verdict)."""
    _assert_isolated_and_flying(measure(FMUS, _run(key, master, h)), _sensor(key))


SIGN_XFAIL = pytest.mark.xfail(strict=True, reason="measured (seed 33): at 0.5 ms the accelerometer's sign flipped in the steady "
                   "hold is not isolated: its true signal is its noise there, so the flip shows only through the loop "
                   "it feeds, a growing instability, which raises the innovations gradually and spreads to the other "
                   "sensors as a plant that has left its model does; in the one window where one sensor explains it "
                   "(3.4-3.5 s) the two tip accelerometers' w-tests are alike (4.78 the trailing edge's, 4.73 the "
                   "faulty leading edge's: at 0.5 ms their w are nearly collinear) and in the next the others' NIS is "
                   "15 (limit 4): health 1 at 0.2495 / 0.3995 s (the growth test: the loop through the estimate "
                   "diverges; 0.5995 s before it), 2 at 0.5995 s, the estimate out of range (refused) at 1.777 / "
                   "1.661 s (Gauss-Seidel / Jacobi); isolated at 1 ms (0.499 s), 5 ms (0.395-0.495 s) and 10 ms "
                   "(0.29-0.33 s)")


@pytest.mark.parametrize("master, h", [pytest.param(m, h, id=f"{m}-{h * 1e3:g}ms",
                                                    marks=() if (m, h) in SIGN_ISOLATED else SIGN_XFAIL)
                                       for m, h in SERVED])
def test_a_sign_flipped_accelerometer_is_isolated(master, h):
    _assert_isolated_and_flying(measure(FMUS, _run("acc_sign", master, h)), _sensor("acc_sign"))


@pytest.mark.parametrize("master, h", SERVED, ids=[f"{m}-{h * 1e3:g}ms" for m, h in SERVED])
def test_the_kick_alone_drops_nothing(master, h):
    row = measure(FMUS, _run("none", master, h))
    assert row["isolated_s"] is None and row["dropped_mask"] == 0 and row["end_health"] == 0, row["messages"]
    assert row["roll_error_tail"] <= TOLERANCE and max(row["modes_tail_over_peak"]) <= DECAY_LIMIT, row


@pytest.mark.parametrize("key", [k for k, _, _ in double_faults(FMUS)])
def test_two_simultaneous_faults_are_flagged_never_silent(key):
    """Measured (seed 33, 1 ms Gauss-Seidel): two sign-flipped accelerometers health 2 at 0.399 s
    (refused at 0.727 s); accelerometer and gyro biased together health 2 at once (a jump no one
    sensor explains), then the accelerometer dropped at 0.299 s, health staying 2 (the roll 6 %
    off: the gyro's bias remains); accelerometer and gyro flipped: the gyro dropped at 0.002 s,
    health 2 at 0.402 s (a second fault), refused at 1.149 s."""
    what = {k: fs for k, _, fs in double_faults(FMUS)}[key]
    row = measure(FMUS, Run(f"{key}/gauss-seidel/1ms", key, what))
    names = {s["port"]: s["name"] for s in sensors(FMUS)}
    both = {names[f.target] for f in what}
    assert row["pre_fault_health"] == 0
    assert row["end_health"] == 2 or both <= set(row["named"]), (row["end_health"], row["named"], row["messages"])
    assert row["health_1_s"] is not None and row["health_1_s"] <= 0.5, row["health_1_s"]
    # never silent: no run ends off the command without health 2
    if row["roll_error_tail"] is not None and row["roll_error_tail"] > TOLERANCE:
        assert row["end_health"] == 2, row


def _patched(raw: bytes, name: str, index: int, value: float) -> bytes:
    """The data file raw with entry name's element index set to value."""
    n, _ = struct.unpack_from("<II", raw, 8)
    pos, out = 16, bytearray(raw)
    for _ in range(n):
        entry = raw[pos:pos + 32].rstrip(b"\0").decode()
        kind, rows, cols, _ = struct.unpack_from("<IIII", raw, pos + 32)
        pos += 48
        if kind == 2:
            pos += (rows + 7) // 8 * 8
            continue
        if entry == name:
            struct.pack_into("<d", out, pos + 8 * index, value)
            return bytes(out)
        pos += 8 * rows * cols
    raise KeyError(name)


def test_a_sensor_whose_loss_is_unobservable_is_flagged_not_dropped(tmp_path):
    """The committed layout can drop any one sensor (docs/faults.md); with the build's drop test
    saying the first accelerometer may not be dropped (drop_blind set in the controller's data),
    its fault is health 2 with the reason and the sensor stays in the estimator."""
    fmus = tmp_path / "fmus"
    shutil.copytree(FMUS, fmus)
    path = fmus / "smartwing_controller.fmu"
    with zipfile.ZipFile(FMUS / "smartwing_controller.fmu") as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "resources/smartwing_data.bin":
                data = _patched(data, "drop_blind", 1, 1.0)
            zout.writestr(item, data)
    row = measure(fmus, _run("acc_noisy", "gauss-seidel", 1e-3))
    assert row["isolated_s"] is None and row["dropped_mask"] == 0, row
    assert row["health_2_s"] is not None and row["health_2_s"] <= 0.5, row["health_2_s"]
    assert any("acc_le_tip_r is isolated as faulty" in m and "unobservable" in m for m in row["messages"]), \
        row["messages"]


def test_the_build_reports_which_sensors_may_be_dropped():
    """build_summary.json lists, per sensor, whether the fault isolation may drop it (no design
    mode unobservable without it); the committed layout: every one."""
    import json
    summary = json.loads((FMUS / "build_summary.json").read_text())
    assert all(s["droppable"] is True and s["blind_without"] == [] for s in summary["sensors"]), summary["sensors"]
    report = json.loads((FMUS / "design_report.json").read_text())
    drop = report["sensors"]["drop_one_sensor"]
    assert drop["not_droppable"] == [] and len(drop["per_sensor"]) == len(summary["sensors"])


def test_dropping_the_only_sensor_of_a_mode_is_found_unobservable():
    """drop_one_observability on a layout of the gyro and one accelerometer: without the
    accelerometer no elastic mode is seen (the gyro sees the roll only), so it is not droppable;
    the gyro is (the accelerometer sees the roll through y_s dP')."""
    from builder.control.sensors import SensorModel, drop_one_observability
    from validation.common import wing_design
    cfg, _, des = wing_design(True)
    keep = [0, 1]
    two = SensorModel(tuple(des.sensors.specs[k] for k in keep), des.sensors.surface_rows[keep])
    out = drop_one_observability(des.reduced, two, cfg.fmu.step_size)
    assert out[1]["sensor"] == two.specs[1].name and len(out[1]["blind"]) >= 1, out[1]
    assert out[0]["blind"] == [], out[0]


@pytest.mark.parametrize("key", ["gyro_sign", "acc_bias", "acc_frozen"])
def test_the_two_runtimes_isolate_alike(python_build, key):
    """The pythonfmu runtime isolates as the native one does (the per-step test with its replay,
    the window test, the frozen-sensor check): the same step, health and figures (its log does
    not reach this host, so the names are compared on the dropped_sensors output)."""
    run = _run(key, "gauss-seidel", 1e-3)
    native, python = measure(FMUS, run), measure(python_build, run)
    for field in ("isolated_s", "dropped_mask", "health_1_s", "health_2_s", "health_after_drop", "end_health",
                  "roll_error_tail", "modes_tail_over_peak"):
        assert python[field] == native[field], (field, python[field], native[field])
