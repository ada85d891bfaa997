"""The plant FMU along a flight path (issue 32, item 4b): a condition that changes every
step is stepped with the ZOH interpolated between exact anchors on the path's line
(docs/model.md, "Flight envelope"; smartwing_plant.c, path_step), a held condition and a
jump with the exact ZOH; both runtimes the same."""

from __future__ import annotations

import importlib.util
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from test_envelope import _arrays_at, _plant_terms, _run_plant

DIVE_S, H = 20.0, 1e-3


def dive(k: float) -> tuple[float, float]:
    """The shipped dive (builder/data/trajectories/dive_through_flutter.csv) at step k."""
    t = min(k * H, DIVE_S)
    return 1.7 + 0.3 * t / DIVE_S, 44000.0 - 13000.0 * t / DIVE_S


def python_plant_factory(python_build, unzip: Path):
    """(module, make): the pythonfmu plant's module from the build's resources (extracted
    into unzip) and a factory of in-process instances, to look at the anchors each step used."""
    with zipfile.ZipFile(Path(python_build) / "smartwing_plant.fmu") as z:
        z.extractall(unzip)
    res = unzip / "resources"
    spec = importlib.util.spec_from_file_location(f"_flight_path_plant_{abs(hash(str(unzip)))}",
                                                  res / "smartwing_plant.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod, lambda: mod.SmartwingPlant(instance_name="p", resources=str(res))


@pytest.fixture(scope="module")
def python_plant(python_build, tmp_path_factory):
    unzip = tmp_path_factory.mktemp("py_plant")
    yield python_plant_factory(python_build, unzip)
    shutil.rmtree(unzip, ignore_errors=True)


def _start(p, condition, V=(60.0, 58.0)):
    p.setup_experiment(0.0)
    p.enter_initialization_mode()
    names = [v["name"] for v in p.table]
    p.set_real([names.index("mach"), names.index("altitude")], list(condition))
    p.exit_initialization_mode()
    p.set_real([names.index("V[1]"), names.index("V[2]")], list(V))
    return [names.index("mach"), names.index("altitude")]


def _exact_E(d, mach, z, h=H):
    """E[:N] = [Phi Gamma] of the shipped terms at (mach, z) by scipy (independent of the runtimes)."""
    import scipy.linalg as la
    a = _arrays_at(d, mach, z, keys=("A", "B", "c"))
    N, m = a["A"].shape[0], a["B"].shape[1]
    Z = np.zeros((N + m + 1,) * 2)
    Z[:N, :N], Z[:N, N:N + m], Z[:N, -1] = a["A"] * h, a["B"] * h, a["c"][:, 0] * h
    return la.expm(Z)[:N]


@pytest.mark.parametrize("t0, steps", [(0.0, 2400), (17.0, 1500)])
def test_along_the_dive_the_interpolated_zoh_is_within_its_bound(default_build, python_plant, t0, steps):
    """Every interpolated step of the dive against the exact ZOH at its condition (every 16th step), row by
    row relative to the row's one-step change |(E - [I 0])_i|_1 (the state's change per
    step).  The tolerance is the runtimes' TOL = 5e-4: linear interpolation on a straight
    segment of length l errs by at most l^2/8 max|E''|; the runtime estimates E'' from three
    anchors and keeps the estimate at TOL/2, the factor 2 for E'' varying along the segment
    and the estimate's own error.  TOL itself is the size of what the held condition already
    does: along the dive the ZOH of the condition at t_k differs from that at the step's
    midpoint by about 3e-4 of the same measure (|dE/dz| ~ 1e-3 per m, 0.33 m), and the
    affine model differs from full rebuilds by 6e-4 in q_F.  Windows at both ends (44 km:
    the longest segments; 31 km: the largest curvature)."""
    mod, make = python_plant
    d = _plant_terms(default_build)
    p = make()
    k0 = int(round(t0 / H))
    ix = _start(p, dive(k0))
    worst, checked, interpolated = 0.0, 0, 0
    for k in range(k0, k0 + steps):
        p.set_real(ix, list(dive(k)))
        assert p.do_step((k - k0) * H, H)
        if p.last_s is None:
            continue
        interpolated += 1
        if k % 16:                                # every 16th step (the exponentials' time)
            continue
        path, s = p._path, p.last_s
        E = (1.0 - s) * path.b[1] + s * path.c[1]
        X = _exact_E(d, *dive(k))
        R = np.abs(X - np.eye(*X.shape)).sum(axis=1)
        worst = max(worst, float((np.abs(E - X).sum(axis=1) / R).max()))
        checked += 1
    assert interpolated >= steps - 3                # exact: only the first steps (a jump, then b)
    assert checked > 80
    print(f"worst {worst:.3e} of TOL {mod.TOL:g} over {checked} steps")
    assert worst <= mod.TOL, worst


def test_the_dive_needs_few_anchors(python_plant):
    """The cost: exact ZOHs along the whole dive (20 s, 20,000 steps), each an expm of
    N + M = 118 (about 2.9 ms native): at most 137, i.e. <= 20 us per step on average (the
    speed issue's target for a change of flight condition).  Measured 128 with the basis of
    the 40.2 km reference (18.6 us a step; the 30 km reference passed the former bound, 100)."""
    mod, make = python_plant
    p = make()
    ix = _start(p, dive(0))
    calls = [0]
    zoh_at = p.zoh_at

    def counted(*a):
        calls[0] += 1
        return zoh_at(*a)
    p.zoh_at = counted
    exact = 0
    for k in range(int(DIVE_S / H)):
        p.set_real(ix, list(dive(k)))
        assert p.do_step(k * H, H)
        exact += p.last_s is None
    assert exact <= 3, exact
    assert calls[0] + exact <= 137, (calls[0], exact)


def test_a_held_condition_and_a_jump_are_exact(python_plant):
    """Held at the start, a ramp (interpolated), a jump to a new point, held again, a ramp
    that turns back along its line: the held steps, the first change after a hold and the
    jump use the exact cached ZOH (no weight); the ramps are interpolated."""
    mod, make = python_plant
    p = make()
    ix = _start(p, (1.8, 40000.0))
    plan = ([(1.8, 40000.0)] * 5 + [(1.8, 40000.0 - 0.7 * i) for i in range(1, 60)] + [(1.9, 35000.0)] * 5 +
            [(1.9, 35000.0 + 0.5 * i) for i in range(1, 30)] + [(1.9, 35000.0 + 0.5 * (58 - i)) for i in range(30, 40)])
    kinds = []
    for k, c in enumerate(plan):
        p.set_real(ix, list(c))
        assert p.do_step(k * H, H)
        kinds.append(p.last_s is not None)
        if k and plan[k] == plan[k - 1]:
            assert not kinds[-1], k                 # held: exact
    assert not kinds[0] and not kinds[64] and not kinds[65]   # the start, the jump and the held step after it
    assert all(kinds[6:64]) and sum(kinds[66:]) >= 35
    assert not kinds[5]                          # the first change after a hold
    assert all(kinds[70:])                       # turning back along the line: still on the segment


@pytest.mark.parametrize("schedule", ["dive", "ramp_jump_hold"])
def test_both_runtimes_step_a_flight_path_the_same(default_build, python_build, schedule):
    """The native and the pythonfmu plant along the dive's first 2 s and along a ramp, a jump
    and a hold: the same anchors, so the outputs agree to the exponentials' round-off
    (1e-8 of each output's peak)."""
    sched = dive if schedule == "dive" else (
        lambda k: (1.8, 40000.0 - 0.7 * k) if k < 300 else ((1.9, 35000.0) if k >= 320 else (1.9, 35000.0 + k)))
    n = 2000 if schedule == "dive" else 400
    V = (60.0, 58.0)
    a, outs = _run_plant(Path(default_build) / "smartwing_plant.fmu", sched, H, n, V)
    b, _ = _run_plant(Path(python_build) / "smartwing_plant.fmu", sched, H, n, V)
    peak = np.maximum(np.abs(a).max(axis=0), 1e-12)
    err = (np.abs(a - b) / peak).max(axis=0)
    assert err.max() <= 1e-8, (outs[int(np.argmax(err))], err.max())
