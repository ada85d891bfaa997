"""The controller notices when its loop is wrong (issue "The pair holds in every host",
item 4; docs/model.md, "Health").

Faults, each flagged within 0.5 s (health >= 1 with one warning naming the likely causes,
or fmi2Error with that message when the estimate leaves the physical range): two sensor
connections swapped, a frozen sensor, the plant FMU of another wing case.  Nominal runs
(every ordering and served step, with the configured sensor noise) are never flagged.
The wiring faults are made by tests/hosts.py, an fmpy master of its own.
"""

from __future__ import annotations

import numpy as np
import pytest

import hosts
from builder.config import ORDERINGS, load
from builder.config import shipped_case
from builder.fmi.cosim import cosimulate

CAUSES = "likely causes"
FLAG_WITHIN_S = 0.5


@pytest.fixture(scope="module")
def other_wing(tmp_path_factory):
    """The plant of another case (the 8 x 24 mesh wing: 30 modes, other frequencies) with
    the same sensor names, so that it wires to the default controller unchanged."""
    from builder.fmi.build import build
    out = tmp_path_factory.mktemp("other_wing") / "fmus"
    build(load(shipped_case("wing_8x24")), out, progress=lambda *_: None)
    return out


def _flagged_at(r) -> float | None:
    """The first time the controller flagged the loop: health >= 1 or an fmi2Error naming causes."""
    h = r["health"]
    t_health = float(r["t"][np.argmax(h >= 1)]) if np.any(h >= 1) else None
    t_error = r["error_time"] if r["error"] and any(CAUSES in m for _, m in r["log"]) else None
    times = [t for t in (t_health, t_error) if t is not None]
    return min(times) if times else None


def _sensors(fmus) -> list[str]:
    from fmpy import read_model_description
    md = read_model_description(str(fmus / "smartwing_controller.fmu"))
    return [v.name for v in md.modelVariables if v.causality == "input" and v.name.startswith("sensor_")]


@pytest.mark.parametrize("ordering", ["gauss-seidel", "omsimulator"])
@pytest.mark.parametrize("h", [1e-3, 10e-3])
def test_swapped_sensor_connections_are_flagged(default_build, ordering, h):
    """The leading- and trailing-edge tip accelerometers swapped.  At 10 ms the loop diverges and
    is flagged by its innovations.  At 1 ms it holds the wing (the roll within 0.36 % / 0.39 %
    over 2-6 s, Gauss-Seidel / OMSimulator) and, since 2026-12-21, the window's pair test flags
    it: health 1 at 0.3 s in both orderings (the two sensors' innovations opposite, 8.6 / 9.1
    times their predicted variance along their difference over 0.1-0.2 s and 4.53 / 5.32 over
    0.2-0.3 s, above any one sensor's, the other sensors' NIS 0.21-0.36, limit 4); before, health
    0 to 6 s (the one-sensor tests saw the trailing edge's w-test above 4 in one window only)."""
    s = _sensors(default_build)
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, h, 1.5,
                  swap=(s[1], s[2]), noise_seed=1, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t <= FLAG_WITHIN_S, (t, r["log"][:3])
    assert any(CAUSES in m for _, m in r["log"])


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("h", [1e-3, 10e-3])
def test_a_frozen_sensor_is_flagged(default_build, ordering, h):
    """A sensor frozen at 1 s of the roll manoeuvre: flagged within 0.5 s (at 1 ms since the
    synthesised design of 2026-12-21; retune_a, which held the wing with it, took 0.553 /
    0.607 s)."""
    s = _sensors(default_build)
    t_fault = 1.0
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, h, 2.5,
                  freeze=(s[3], t_fault), noise_seed=2, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t_fault < t <= t_fault + FLAG_WITHIN_S, (t, r["log"][:3])
    assert any("frozen" in m or CAUSES in m for _, m in r["log"])


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_the_plant_of_another_wing_is_held_at_1_ms(default_build, other_wing, ordering):
    """The 8 x 24 mesh's plant (another FE model of the same wing: robustness target c) under
    the default controller at 1 ms: the loop holds it, nothing to flag (measured: the roll
    within 0.80 % / 0.94 % over 2-3 s, Gauss-Seidel / Jacobi, with the configured noise;
    the steady part is the 8 x 24 wing's trim voltage, 47.40 V against the 45.02 V the
    controller feeds forward).  That the loop is stable, not only
    held for 3 s, is tests/control/test_other_mesh.py's (the design before, retune_a, held
    this run to 0.5 % and was unstable on the plant: health 2 after 14 s, Jacobi)."""
    r = hosts.run(other_wing / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, 1e-3, 3.0,
                  noise_seed=3, noise_density=hosts.noise_densities(default_build))
    late = r["t"] >= 2.0
    assert not r["error"] and np.max(np.abs(r["roll_rate"][late] / 1.5 - 1)) < 0.01
    assert int(r["health"].max()) == 0, r["log"][:3]


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_the_plant_of_another_wing_is_flagged_at_10_ms(default_build, other_wing, ordering):
    """At 10 ms the same plant is not held as well (measured over 2-4 s: roll 5.2 % / 5.5 %
    off with health 1 from 0.3 / 0.4 s, Gauss-Seidel / Jacobi): the controller flags it
    within 0.5 s."""
    r = hosts.run(other_wing / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, 10e-3, 1.5,
                  noise_seed=3, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t <= FLAG_WITHIN_S, (t, r["log"][:3])


@pytest.mark.parametrize("ordering", ORDERINGS)
@pytest.mark.parametrize("h_ms", [0.5, 1.0, 2.0, 5.0, 10.0])
def test_nominal_noisy_runs_are_never_flagged(default_build, ordering, h_ms):
    """The configured noise on every sensor, the roll manoeuvre from rest over 3 s."""
    r = cosimulate(default_build, 3.0, h_ms * 1e-3, master=ordering, record=("roll_rate",), noise_seed=11)
    assert r.health == 0 and _only_the_timing_line(r.controller_log), r.controller_log


def test_innovation_ratio_is_small_on_the_truth_plant(default_build):
    """The windowed mean NIS with the configured noise: well below the suspect limit (4).
    It is below 1 because the filter assumes process noise ([control] process_noise) that
    the plant FMU does not have (measured 0.03-0.10)."""
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", "jacobi", 1e-3,
                  1.0, noise_seed=5, noise_density=hosts.noise_densities(default_build))
    nis = r["innovation_ratio"][r["t"] >= 0.2]
    assert np.all((nis > 0.0) & (nis < 1.0)), nis.max()


# -- no false alarms (issue 33 item 2) ------------------------------------------------------

TIMING_LINE = "timing class found"


def _only_the_timing_line(log) -> bool:
    """The controller's log of a loop that holds: the one warning of its timing class."""
    return len(log) == 1 and TIMING_LINE in log[0]


@pytest.mark.slow(seconds=110)
@pytest.mark.parametrize("h_ms, ordering, noise", [(1.0, "gauss-seidel", None), (0.5, "jacobi", 12)])
def test_long_runs_hold_health_0(default_build, h_ms, ordering, noise):
    """60 s, the longest sweep of issue 33 item 2 at its most telling points: 1 ms,
    Gauss-Seidel, noise-free is the reported false alarm (health 1 at 8.29 s: a converged
    loop repeats its sensor values exactly; fails again if the frozen-sensor check goes
    back to counting repeats alone); 0.5 ms, Jacobi, with the configured noise is the
    most steps (120,000) with the noisy innovations judged in 1,200 windows."""
    r = cosimulate(default_build, 60.0, h_ms * 1e-3, master=ordering, record=("roll_rate",), noise_seed=noise)
    assert r.health == 0 and _only_the_timing_line(r.controller_log), r.controller_log
    P = r["roll_rate"][r.time >= 50.0]                     # the roll holds: the last 10 s at the command
    assert abs(P.mean() - 1.5) < (0.01 if noise else 1e-9), P.mean()


@pytest.mark.parametrize("ordering", ORDERINGS)
@pytest.mark.parametrize("h_ms", [0.5, 1.0, 5.0, 10.0])
def test_noise_free_runs_past_convergence_hold_health_0(default_build, ordering, h_ms):
    """Noise-free, 12 s: past the reported 8.29 s, where the committed pair's sensors had
    converged to exactly repeated values (health 1 with the old check; the old check
    fails this at 1 ms Gauss-Seidel), at every step and ordering of item 2."""
    r = cosimulate(default_build, 12.0, h_ms * 1e-3, master=ordering, record=("roll_rate",))
    assert r.health == 0 and _only_the_timing_line(r.controller_log), r.controller_log


@pytest.mark.parametrize("ordering, h", [(o, 0.5e-3) for o in ORDERINGS] +
                         [("gauss-seidel", 1e-3), ("gauss-seidel-plant-first", 1e-3)])
def test_an_actuator_lag_gives_health_0_and_one_warning(default_build, ordering, h):
    """A first-order lag of 0.5 ms between the controller's V and the plant (tests/hosts.py):
    V_held matches none of the outputs, the loop holds, health stays 0 with one warning
    naming the timing assumption (a timing class found in the first steps may precede it;
    the old check gave health 1 after 0.2 s; this fails on it and on a run whose roll does
    not hold: the roll within 1e-3 rad/s of the command after 2 s, 0.07 % of it, 100 times
    below the wander this must catch, and converging, the error over the last 0.1 s below a
    tenth of that at 2 s; measured with the synthesised design 1.24e-4 rad/s at 2 s, 1.2e-6
    at 3 s; retune_a, whose roll loop was faster, below 1e-4 at 2 s).  Measured and left out: at 1 ms Jacobi and OMSimulator the roll wanders by
    0.10 rad/s, and at 10 ms every ordering's estimate leaves its physical range (fmi2Error,
    flagged): the lag is not in the design, and those loops do not hold."""
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, h, 3.0,
                  actuator_lag=0.5e-3)            # noise-free: the roll's hold is measurable to 1e-4
    warnings = [m for s, m in r["log"] if s == 1]
    assert not r["error"] and np.all(r["health"] == 0), (r["error"], r["log"][:3])
    assert sum("actuator lag" in m for m in warnings) == 1 and not any(CAUSES in m for m in warnings), warnings
    P = r["roll_rate"][r["t"] >= 2.0]                    # at the command, 1.5 rad/s
    err = np.abs(P - 1.5)
    assert err.max() < 1e-3, err.max()
    first, last = err[r["t"][r["t"] >= 2.0] <= 2.1].max(), err[r["t"][r["t"] >= 2.0] >= 2.9].max()
    assert last < 0.1 * first, (first, last)


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_v_held_not_connected_is_flagged(default_build, ordering):
    """V_held held at its start value (not connected) while the voltages move: flagged within
    0.5 s (measured: the estimate leaves its physical range first, fmi2Error naming the
    voltage connections), although V_held matching none of the outputs alone no longer is."""
    from fmpy import read_model_description
    md = read_model_description(str(default_build / "smartwing_controller.fmu"))
    held = tuple(v.name for v in md.modelVariables if v.name.startswith("V_held["))
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, 1e-3,
                  1.0, freeze=(held, 0.0), noise_seed=6, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t <= FLAG_WITHIN_S, (t, r["log"][:3])
    assert any(CAUSES in m for _, m in r["log"]), r["log"]


# -- logging a host shows (issue 33 item 5) --------------------------------------------------

def test_warning_category_is_declared_and_accepted(default_build):
    """modelDescription.xml declares logStatusWarning (the category of every warning), and
    fmi2SetDebugLogging accepts it."""
    from fmpy import read_model_description
    md = read_model_description(str(default_build / "smartwing_controller.fmu"))
    assert "logStatusWarning" in [c.name for c in md.logCategories]
    f = hosts.initialised_controller(default_build)
    try:
        f.setDebugLogging(True, ["logStatusWarning", "logStatusError"])
    finally:
        f.terminate()
        f.freeInstance()


def test_timing_class_and_step_are_a_warning_that_cosim_prints(default_build, capsys):
    """The timing class and the step designed for, at fmi2Warning (shown without debug
    logging), printed by smartwing's cosimulate on stderr (its stdout is for results:
    smartwing validate prints one JSON line per case there)."""
    r = cosimulate(default_build, 0.05, 2e-3, master="jacobi", record=("roll_rate",))
    assert _only_the_timing_line(r.controller_log), r.controller_log
    assert "jacobi design for h = 0.002 s" in r.controller_log[0]
    printed = capsys.readouterr()
    assert "[WARNING]" in printed.err and "[WARNING]" not in printed.out


def test_every_health_change_is_a_warning(default_build):
    """Two sensor connections swapped at 1 ms: every level health reaches is named in a
    warning (or the fmi2Error of the physical range) of its own."""
    s = _sensors(default_build)
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", "gauss-seidel",
                  1e-3, 1.5, swap=(s[1], s[2]), noise_seed=1, noise_density=hosts.noise_densities(default_build))
    levels = sorted({int(x) for x in r["health"][np.isfinite(r["health"])]} - {0})
    for level in levels:
        assert any(f"health = {level}" in m for st, m in r["log"] if st >= 1), (level, r["log"])
