"""Flying a flight path in co-simulation (`smartwing cosim --trajectory FILE`; issue "The pair
across the flight envelope", item 4): the file's checks, the path the plant is given, and
what the one-point controller of today does along the shipped dive."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from builder import cli
from builder.fmi.trajectory import TrajectoryError, flight_path, load_trajectory

ROOT = Path(__file__).resolve().parents[2]
DIVE = ROOT / "builder" / "data" / "trajectories" / "dive_through_flutter.csv"


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "path.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, words", [
    ("", "empty"),
    ("t,mach,altitude_m\n0,2,30000\n1,2,30000\n", "header 't,mach,altitude_m'; required time_s,mach,altitude_m"),
    ("time_s,mach,altitude_m\n0,2,30000\n", "1 row(s); a flight path needs at least 2"),
    ("time_s,mach,altitude_m\n0,2,30000\n1,2\n", "row 3: 2 values; required 3"),
    ("time_s,mach,altitude_m\n0,2,30000\n1,fast,30000\n", "row 3: mach = 'fast' is not a number"),
    ("time_s,mach,altitude_m\n0.5,2,30000\n1,2,30000\n", "row 2: time_s = 0.5 s; the path starts at time_s = 0"),
    ("time_s,mach,altitude_m\n0,2,30000\n1,2,30000\n1,2,31000\n", "row 4: time_s = 1 s is not after"),
    ("time_s,mach,altitude_m\n0,2,30000\n1,0.9,30000\n", "row 3: mach = 0.9; allowed (1, 10]"),
    ("time_s,mach,altitude_m\n0,2,30000\n1,2,90000\n", "row 3: altitude_m = 90000 m; allowed [0, 86000] m"),
    ("time_s,mach,altitude_m\n0,2,nan\n1,2,30000\n", "row 2: altitude_m is not a finite number"),
])
def test_a_bad_file_is_refused_naming_row_and_column(tmp_path, text, words):
    with pytest.raises(TrajectoryError, match="path.csv") as exc:
        load_trajectory(_write(tmp_path, text))
    assert words in str(exc.value)


def test_an_unreadable_file_is_refused(tmp_path):
    with pytest.raises(TrajectoryError, match="cannot be read"):
        load_trajectory(tmp_path / "missing.csv")


def test_the_path_is_linear_between_knots_and_held_after_the_last():
    p = flight_path([0.0, 2.0, 4.0], [1.6, 2.0, 2.0], [40000.0, 30000.0, 34000.0])
    m, z = p.at([0.0, 1.0, 3.0, 4.0, 9.0])
    np.testing.assert_allclose(m, [1.6, 1.8, 2.0, 2.0, 2.0], rtol=1e-15)
    np.testing.assert_allclose(z, [40000.0, 35000.0, 32000.0, 34000.0, 34000.0], rtol=1e-15)


def test_a_knot_outside_the_plants_envelope_is_named():
    p = flight_path([0.0, 1.0, 2.0], [1.7, 1.8, 2.1], [40000.0, 30000.0, 31000.0], source="f.csv")
    with pytest.raises(TrajectoryError, match=r"f.csv: row 4 \(t = 2 s\): mach = 2.1 is outside the plant FMU's "
                                              r"envelope \[1.6, 2\]"):
        p.check_envelope((1.6, 2.0), (30000.0, 46000.0))
    q = flight_path([0.0, 1.0], [1.7, 1.8], [40000.0, 29000.0], source="f.csv")
    with pytest.raises(TrajectoryError, match=r"altitude_m = 29000 m is outside .* \[30000, 46000\] m"):
        q.check_envelope((1.6, 2.0), (30000.0, 46000.0))


def test_the_shipped_dive_is_inside_the_default_envelope_and_crosses_the_flutter_boundary():
    """The dive's knots are inside the default [envelope]; its dynamic pressure starts below
    the flutter q of full rebuilds at Mach 1.6-2.0 (0.47-0.65 kPa, validation case
    envelope_plant) and ends above it."""
    from builder import config
    from builder.control.parametric import flight_condition
    env = config.load_default().envelope
    p = load_trajectory(DIVE)
    p.check_envelope(env.mach, env.altitude)
    q0 = flight_condition(p.mach[0], p.altitude[0]).dynamic_pressure
    q1 = flight_condition(p.mach[-1], p.altitude[-1]).dynamic_pressure
    assert q0 < 470.0 and q1 > 653.0


def test_a_plant_without_flight_inputs_is_refused():
    from builder.fmi.cosim import CoSimulationError, _flight_samples

    class NoEnvelope:
        vars = {}
    with pytest.raises(CoSimulationError, match="has no input mach .* without \\[envelope\\]"):
        _flight_samples(Path("somewhere"), NoEnvelope(), flight_path([0, 1], [2, 2], [3e4, 3e4]), 10, 1e-3)


# ------------------------------------------------------------------------------------
# co-simulation with the pair of the default build
# ------------------------------------------------------------------------------------

@pytest.mark.parametrize("build", ["default_build", "python_build", "fmi3_build"])
def test_a_path_held_at_the_reference_is_the_run_without_a_path(build, request):
    """The plant's inputs mach and altitude at their start values (the reference) all along:
    the same numbers as a run that never sets them (the plant's cache keys on the held
    condition, so no re-discretisation happens): equal to round-off; native FMI 2.0,
    pythonfmu and FMI 3.0."""
    from builder.fmi.cosim import cosimulate
    fmus = request.getfixturevalue(build)
    p = flight_path([0.0, 1.0], [2.0, 2.0], [40200.0, 40200.0])
    a = cosimulate(fmus, 0.3, 1e-3, trajectory=p)
    b = cosimulate(fmus, 0.3, 1e-3)
    assert a.names[-2:] == ("mach", "altitude")
    np.testing.assert_array_equal(a["mach"], 2.0)
    np.testing.assert_allclose(a.values[:-1, :-2], b.values[:-1], rtol=0, atol=1e-12)


def test_the_one_point_controller_fails_off_its_design_point(default_build):
    """Measured, not wished: the controller of today is designed for Mach 2, 40.2 km and
    holds 1 km either way along a 4 s path (docs/model.md, "Flight envelope"), but not a
    descent of 4 km in 4 s: the run stops at 1.62 s, near 38.6 km (the controller's health
    check, then the divergence bound), before the path's end.  The run carries the samples
    up to the stop, with the path the plant was given."""
    from builder.fmi.cosim import CoSimulationError, cosimulate
    p = flight_path([0.0, 4.0], [2.0, 2.0], [40200.0, 36200.0])
    with pytest.raises(CoSimulationError) as exc:
        cosimulate(default_build, 4.0, 1e-3, trajectory=p)
    run = exc.value.result
    assert run is not None and 0.0 < run.time[-1] < 4.0
    np.testing.assert_allclose(run["altitude"], 40200.0 - 1000.0 * run.time, rtol=1e-12)


def test_cli_flies_the_shipped_dive_and_reports_where_it_stopped(default_build, tmp_path, capsys):
    code = cli.main(["cosim", str(default_build), "--trajectory", str(DIVE), "--plot", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1
    assert "dive_through_flutter.csv: 2 knots over 20 s" in out and "one design, at Mach 2, 40.2 km" in out
    assert "STOPPED" in out and "at Mach 1.7" in out
    assert (tmp_path / "cosim_trajectory.csv").is_file() and (tmp_path / "cosim_trajectory.png").is_file()
    head = (tmp_path / "cosim_trajectory.csv").read_text().splitlines()[0]
    assert head.endswith(",mach,altitude")


def test_cli_refuses_a_path_outside_the_envelope(default_build, tmp_path, capsys):
    f = _write(tmp_path, "time_s,mach,altitude_m\n0,2.0,30000\n5,2.5,30000\n")
    assert cli.main(["cosim", str(default_build), "--trajectory", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "row 3 (t = 5 s): mach = 2.5 is outside the plant FMU's envelope [1.6, 2]" in capsys.readouterr().err


def test_the_build_summary_states_the_envelope_and_the_plants_flutter_altitude(default_build):
    """build_summary.json "envelope": the ranges, the reference, and the open-loop flutter
    altitude of the plant's own model over Mach, which the trajectory plot draws: against
    full rebuilds (q_F 470 Pa at Mach 1.6, 653 Pa at Mach 2.0, validation case
    envelope_plant: 40.67 and 41.56 km) within 100 m (0.2 % in q)."""
    import json
    env = json.loads((default_build / "build_summary.json").read_text())["envelope"]
    assert env["mach"] == [1.6, 2.0] and env["altitude_m"] == [30000.0, 46000.0]
    assert env["reference"] == {"mach": 2.0, "altitude_m": 40200.0}
    f = env["flutter_altitude_m"]
    assert f["mach"][0] == 1.6 and f["mach"][-1] == 2.0
    assert f["altitude_m"][0] == pytest.approx(40675.0, abs=100.0)
    assert f["altitude_m"][-1] == pytest.approx(41557.0, abs=100.0)
