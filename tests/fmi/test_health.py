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
    """The plant of another case (the 8 x 24 mesh wing: 28 modes, other frequencies) with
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
    s = _sensors(default_build)
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, h, 1.5,
                  swap=(s[1], s[2]), noise_seed=1, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t <= FLAG_WITHIN_S, (t, r["log"][:3])
    assert any(CAUSES in m for _, m in r["log"])


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("h", [1e-3, 10e-3])
def test_a_frozen_sensor_is_flagged(default_build, ordering, h):
    s = _sensors(default_build)
    t_fault = 1.0
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, h, 2.5,
                  freeze=(s[3], t_fault), noise_seed=2, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t_fault < t <= t_fault + FLAG_WITHIN_S, (t, r["log"][:3])
    assert any("frozen" in m or CAUSES in m for _, m in r["log"])


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("h", [1e-3, 10e-3])
def test_the_plant_of_another_wing_is_flagged(default_build, other_wing, ordering, h):
    r = hosts.run(other_wing / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", ordering, h, 1.5,
                  noise_seed=3, noise_density=hosts.noise_densities(default_build))
    t = _flagged_at(r)
    assert t is not None and t <= FLAG_WITHIN_S, (t, r["log"][:3])


@pytest.mark.parametrize("ordering", ORDERINGS)
@pytest.mark.parametrize("h_ms", [0.5, 1.0, 2.0, 5.0, 10.0])
def test_nominal_noisy_runs_are_never_flagged(default_build, ordering, h_ms):
    """The configured noise on every sensor, the roll manoeuvre from rest over 3 s."""
    r = cosimulate(default_build, 3.0, h_ms * 1e-3, master=ordering, record=("roll_rate",), noise_seed=11)
    assert r.health == 0 and not r.controller_log, r.controller_log


def test_innovation_ratio_is_small_on_the_truth_plant(default_build):
    """The windowed mean NIS with the configured noise: well below the suspect limit (4).
    It is below 1 because the filter assumes process noise ([control] process_noise) that
    the plant FMU does not have (measured 0.03-0.10)."""
    r = hosts.run(default_build / "smartwing_plant.fmu", default_build / "smartwing_controller.fmu", "jacobi", 1e-3,
                  1.0, noise_seed=5, noise_density=hosts.noise_densities(default_build))
    nis = r["innovation_ratio"][r["t"] >= 0.2]
    assert np.all((nis > 0.0) & (nis < 1.0)), nis.max()
