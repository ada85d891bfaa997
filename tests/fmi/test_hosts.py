"""The pair in every host ordering and at every served step, from one build (issue "The
pair holds in every host").

The targets (issue, item 5): the roll manoeuvre from rest holds the 1.5 rad/s command
within 1 % after 2 s, and the mode-decay run (chi_1 = chi_2 = 1e-5 at the trimmed roll,
unknown to the controller) keeps chi_1, chi_2 below 10 % of that after 1 s, for the four
orderings of builder.config.ORDERINGS and h in {0.5, 1, 2, 5, 10} ms, FMI 2.0 and 3.0,
native and pythonfmu.  The references are the command and the initial amplitude (not an
earlier run).  Where the target is not met the case is an xfail(strict) naming the
measured figure: it fails the suite as soon as it starts passing, so the list stays true.

The controller designs its law at the first doStep for the step the host uses and finds
the timing class from V_held, so nothing here rebuilds between steps or orderings.
"""

from __future__ import annotations

import numpy as np
import pytest

from builder.config import ORDERINGS, TIMING_CLASS, load_default
from builder.fmi.cosim import MODE_AMPLITUDE, cosimulate

P_D = 1.5
STEPS_MS = (0.5, 1.0, 2.0, 5.0, 10.0)
"""The served steps of the default ([fmu] step_range = [0.5, 10] ms: every truth plant of the
ladder stable under either timing class; 20 ms is refused, tests/control/test_any_step.py)."""

# (ordering, step in ms): what the mode-decay run measured instead of < 10 % (native and
# pythonfmu alike).  Empty since the design of 40.2 km (2026-12-21): every ordering and
# step meets both targets; the 30 km design missed them at 5 ms (Jacobi timing, 10.1 %)
# and 10 ms (11.8-25 %).
MODES_NOT_MET: dict = {}


def _builds(request, which):
    return {"native": "default_build", "python": "python_build", "native-fmi3": "fmi3_build"}[which]


def _cases():
    out = []
    for backend in ("native", "python", "native-fmi3"):
        for ordering in ORDERINGS:
            for h in STEPS_MS:
                marks = [pytest.mark.xfail(strict=True, reason=f"target not met: modes after 1 s at "
                                           f"{MODES_NOT_MET[(ordering, h)]}")] if (ordering, h) in MODES_NOT_MET else []
                out.append(pytest.param(backend, ordering, h, id=f"{backend}-{ordering}-{h:g}ms", marks=marks))
    return out


@pytest.mark.parametrize("backend, ordering, h_ms", _cases())
def test_every_ordering_and_step_holds_the_roll_and_damps_the_modes(request, backend, ordering, h_ms):
    fmus = request.getfixturevalue(_builds(request, backend))
    h = h_ms * 1e-3
    roll = cosimulate(fmus, 3.0, h, master=ordering, record=("roll_rate",))
    late = roll.time >= 2.0
    dev = float(np.max(np.abs(roll["roll_rate"][late] / P_D - 1)))
    assert dev < 0.01, f"roll rate {dev:.2%} off the command after 2 s"
    modes = cosimulate(fmus, 1.5, h, master=ordering, record=("chi[1]", "chi[2]"),
                       plant_parameters={"roll_rate_0": P_D, "chi_0[1]": MODE_AMPLITUDE, "chi_0[2]": MODE_AMPLITUDE})
    after = modes.time >= 1.0
    env = [float(np.max(np.abs(modes[c][after]))) / MODE_AMPLITUDE for c in ("chi[1]", "chi[2]")]
    assert max(env) < 0.10, f"modes after 1 s at {env[0]:.1%} and {env[1]:.1%} of their start"
    assert roll.health == 0 and modes.health == 0, (roll.controller_log, modes.controller_log)


@pytest.mark.parametrize("backend", ["native", "python"])
@pytest.mark.parametrize("ordering", ORDERINGS)
def test_the_controller_finds_the_timing_class_and_logs_it_once(request, backend, ordering):
    """With debug logging on, one message names the class found, the class of the ordering."""
    import hosts
    fmus = request.getfixturevalue(_builds(request, backend))
    r = hosts.run(fmus / "smartwing_plant.fmu", fmus / "smartwing_controller.fmu", ordering, 5e-3, 0.3,
                  logging_on=True)
    found = [m for _, m in r["log"] if "timing class found" in m]
    assert len(found) == 1, r["log"][:5]
    expect = "held from the sample's instant t_k" if TIMING_CLASS[ordering] == "gauss-seidel" else "held from t_k+1"
    assert expect in found[0] and f"the {TIMING_CLASS[ordering]} design" in found[0]
    assert not r["error"]


def test_the_build_refuses_a_case_unstable_somewhere_in_the_served_steps(tmp_path, monkeypatch):
    """The refusal path of the served-steps map (builder.fmi.build): a map with one unstable
    point (the map itself is exercised by every build; the default's worst is 0.99865 on the
    378-mode truth plant)."""
    import builder.fmi.build as b
    real = b.served_steps_map

    def one_unstable(cfg, des, steps, points=4, cancel=None):
        m = real(cfg, des, steps, points=4, cancel=cancel)
        m["spectral_radius"]["jacobi"][-1] = 1.2
        m["worst"], m["stable"] = 1.2, False
        return m
    monkeypatch.setattr(b, "served_steps_map", one_unstable)
    # the coarse mesh's own margins are below the default wing's floors: lowered, so that the
    # served-steps check is the one that refuses
    cfg = load_default({"mesh.chordwise": 4, "mesh.spanwise": 12, "control.gain_margin_floor_db": 0.0,
                        "control.phase_margin_floor_deg": 0.0})
    with pytest.raises(b.DesignCheckError, match=r"unstable at h = 0\.01 s under the jacobi timing class \(spectral "
                                                 r"radius 1\.200000.*narrow \[fmu\] step_range"):
        b.build(cfg, tmp_path / "out", progress=lambda *_: None)
    assert not (tmp_path / "out" / "smartwing_controller.fmu").exists()
