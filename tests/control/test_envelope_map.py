"""The map of frozen-point designs over the flight envelope (builder.control.envelope,
`smartwing build --envelope-map`): its grid, the design of one point against the build's
own design at the reference, the serial and the Dask runs of the same tasks, and the
command line's checks."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from builder import cli, config
from builder.config import EnvelopeSpec


def test_map_axes_continue_the_grid_beyond_the_envelope_within_piston_theory():
    """Closed form: grid (5, 9) over Mach [1.6, 2.0] and [30, 46] km has spacings 0.1 and
    2 km; map_margin 0.25 adds ceil(0.25 * 4) = 1 Mach and ceil(0.25 * 8) = 2 altitude
    points on each side, less the Mach 1.5 that piston theory's limit (1.6) cuts."""
    from builder.control.envelope import map_axes
    mach, alt = map_axes(EnvelopeSpec(mach=(1.6, 2.0), altitude=(30000.0, 46000.0), grid=(5, 9), map_margin=0.25,
                                      enabled=True))
    np.testing.assert_allclose(mach, [1.6, 1.7, 1.8, 1.9, 2.0, 2.1], atol=1e-12)
    np.testing.assert_allclose(alt, np.arange(26000.0, 50001.0, 2000.0), atol=1e-9)
    mach, alt = map_axes(EnvelopeSpec(mach=(1.8, 2.2), altitude=(0.0, 2000.0), grid=(3, 2), map_margin=0.0,
                                      enabled=True))
    np.testing.assert_allclose(mach, [1.8, 2.0, 2.2], atol=1e-12)
    np.testing.assert_allclose(alt, [0.0, 2000.0], atol=1e-9)


def test_holding_altitudes_is_the_lowest_of_an_unbroken_column_from_the_top():
    from builder.control.envelope import holding_altitudes
    rows = [{"mach": m, "altitude_m": z, "holds": ok} for m, z, ok in
            [(1.6, 1.0, False), (1.6, 2.0, True), (1.6, 3.0, True),
             (2.0, 1.0, True), (2.0, 2.0, False), (2.0, 3.0, True),
             (2.4, 1.0, True), (2.4, 2.0, True), (2.4, 3.0, False)]]
    assert holding_altitudes({"mach": [1.6, 2.0, 2.4], "rows": rows}) == {1.6: 2.0, 2.0: 3.0, 2.4: None}


@pytest.fixture(scope="module")
def small_map():
    """The default wing's design (no ladder: the 30-mode truth plant) and the map of the
    envelope's four corners on the 30-mode basis, in this process and on one Dask worker."""
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    from builder.control.envelope import envelope_map, serial_map
    from builder.control.parametric import parametric_model
    from builder.study.cluster import dask_mapper
    cfg = config.load_default()
    # corners at the reference altitude (the [flight] point, 40.2 km) and at 46 km
    cfg = replace(cfg, envelope=replace(cfg.envelope, altitude=(cfg.flight.altitude, 46000.0), grid=(2, 2),
                                        map_margin=0.0))
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model)
    par = parametric_model(model, des.plant)
    seen = []
    serial = envelope_map(cfg, par, des.sensors, serial_map, lambda d, n: seen.append((d, n)))
    on_dask = envelope_map(cfg, par, des.sensors, dask_mapper(1), None)
    return cfg, des, serial, on_dask, seen


def test_the_reference_point_of_the_map_is_the_builds_own_design(small_map):
    """At the reference (Mach 2, 40.2 km) the map re-reduces the wing inside the basis
    (ParametricModel.reduced_at) and designs as the build does: the loop on the same
    30-mode truth plant must have the build's spectral radius.  The two paths differ by
    the eigenvectors' scaling and sign only, at round-off, but the loop's slowest
    eigenvalues come in clusters 4e-5 to 1e-3 apart (each mode the regulator leaves alone
    appears in the plant and again in the estimator's error), where an eigenvalue moves
    as the square root of a perturbation: round-off of 1e-12 moves rho by about 1e-6
    (measured 3.9e-6).  Tolerance 1e-4: 4 % of the loop's distance to 1 (0.0027)."""
    cfg, des, serial, _, _ = small_map
    row = next(r for r in serial["rows"] if r["mach"] == 2.0 and r["altitude_m"] == cfg.flight.altitude)
    assert row["truth_modes"] == des.plant.n_modes == 30
    assert row[f"spectral_radius_{des.loop.master}"] == pytest.approx(des.truth["spectral_radius"], abs=1e-4)
    assert row["trim_voltage_V"] == pytest.approx(des.reduced.trim_voltage, rel=1e-9)


def test_above_the_flutter_boundary_every_corner_holds_and_the_open_loop_is_stable(small_map):
    """At 46 km the dynamic pressure (0.24-0.37 kPa) is below the flutter q of full rebuilds
    (0.47-0.65 kPa over Mach 1.6-2.0, validation case envelope_plant): the open loop is
    stable there, and the frozen-point designs hold with margins above the floors; at
    the reference altitude, 40.2 km, below the flutter altitudes (40.7-41.6 km), the open
    loop grows (the paper's unstable case)."""
    _, _, serial, _, _ = small_map
    rows = {(r["mach"], r["altitude_m"]): r for r in serial["rows"]}
    for m in (1.6, 2.0):
        assert rows[(m, 46000.0)]["open_loop_growth_per_s"] < 0
        assert rows[(m, 40200.0)]["open_loop_growth_per_s"] > 0
        assert rows[(m, 46000.0)]["holds"], rows[(m, 46000.0)]
        assert min(rows[(m, 46000.0)][f"alpha_{k}"] for k in ("gauss-seidel", "jacobi")) >= \
            serial["floors"]["alpha"]


def test_the_maps_flutter_altitude_is_that_of_full_rebuilds(small_map):
    """The open-loop flutter altitude the map draws, against full rebuilds (validation case
    envelope_plant: q_F 470 Pa at Mach 1.6, 653 Pa at Mach 2.0, the standard-atmosphere
    altitudes 40.67 and 41.56 km): within 100 m (the speed of sound is taken at 41 km,
    not at the boundary itself: 0.1 % in q, about 10 m)."""
    _, _, serial, _, _ = small_map
    got = dict(zip(serial["mach"], serial["flutter_altitude_m"]))
    assert got[1.6] == pytest.approx(40675.0, abs=100.0)
    assert got[2.0] == pytest.approx(41557.0, abs=100.0)


def test_the_dask_run_gives_the_serial_runs_map_in_order(small_map):
    _, _, serial, on_dask, seen = small_map
    assert seen == [(k, 4) for k in range(1, 5)]
    assert [(r["mach"], r["altitude_m"]) for r in on_dask["rows"]] == [(r["mach"], r["altitude_m"])
                                                                         for r in serial["rows"]]
    for a, b in zip(serial["rows"], on_dask["rows"]):
        for k in a:
            if k.startswith(("spectral_radius", "alpha")):
                assert a[k] == pytest.approx(b[k], abs=1e-12)


def test_the_map_plot_is_written(small_map, tmp_path):
    from builder.control.envelope import plot_envelope_map
    _, _, serial, _, _ = small_map
    plot_envelope_map(serial, tmp_path / "m.png", "test")
    assert (tmp_path / "m.png").stat().st_size > 10_000
    json.dumps(serial)                      # what the build writes as envelope_map.json


# ------------------------------------------------------------------------------------
# the command line
# ------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, words", [
    (["--workers", "2"], "add --envelope-map"),
    (["--scheduler", "tcp://127.0.0.1:1"], "add --envelope-map"),
    (["--envelope-map", "--workers", "-1"], "--workers -1; allowed 0"),
    (["--envelope-map", "--workers", "513"], "--workers 513; allowed 0"),
])
def test_build_refuses_bad_map_options(argv, words, tmp_path, capsys):
    assert cli.main(["build", "--out", str(tmp_path / "o"), *argv]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_build_refuses_a_map_of_a_case_without_envelope_before_any_work(tmp_path, capsys):
    """paper_wing_16 has no [envelope]: refused at once (no FE assembly), exit 2, naming
    the section."""
    import time
    t0 = time.perf_counter()
    code = cli.main(["build", str(config.shipped_case("paper_wing_16")), "--out", str(tmp_path / "o"),
                     "--envelope-map", "--workers", "0"])
    assert code == 2 and time.perf_counter() - t0 < 5.0
    assert "needs an [envelope] section" in capsys.readouterr().err


def test_build_passes_the_mapper_the_options_ask_for(monkeypatch, tmp_path, capsys):
    """--workers 0: this process (serial_map); --workers N: a Dask mapper; the summary
    line reports the map's points and where it ran."""
    import builder.fmi.build as fb
    from builder.control.envelope import serial_map
    got = []

    def fake_build(cfg, out, progress=None, backend=None, cross=False, allow_failed_checks=False,
                   envelope_mapper=None):
        got.append(envelope_mapper)
        return {"fmus": {"plant": "p.fmu", "controller": "c.fmu", "ssp": "s.ssp"},
                "envelope_map": {"points": 4, "holding_points": 3, "lowest_holding_altitude_m": {"1.6": 30000.0,
                                                                                                  "2": None}},
                "timings_s": {"frozen-point designs over the envelope map": 12.5}}
    monkeypatch.setattr(fb, "build", fake_build)
    monkeypatch.setattr(fb, "summary_text", lambda s: "summary")
    assert cli.main(["build", "--out", str(tmp_path), "--envelope-map", "--workers", "0"]) == 0
    out = capsys.readouterr().out
    assert got[-1] is serial_map
    assert "3 of 4 frozen points hold (12.5 s on this process)" in out and "M1.6: 30 km, M2: none" in out
    assert cli.main(["build", "--out", str(tmp_path), "--envelope-map", "--workers", "2"]) == 0
    assert callable(got[-1]) and got[-1] is not serial_map
    assert "on 2 Dask worker(s)" in capsys.readouterr().out
    assert cli.main(["build", "--out", str(tmp_path)]) == 0
    assert got[-1] is None


def test_dask_workers_keep_glibcs_dynamic_malloc_thresholds(monkeypatch):
    """distributed sets MALLOC_TRIM_THRESHOLD_ = 65536 in its workers, which makes a map
    point 65 % slower (builder.study.cluster._client); ours must not have it (unless the
    user's own environment sets it)."""
    import os
    from builder.study.cluster import _client
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    client, cluster = _client(1, None)
    try:
        env = client.run(lambda: (os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OPENBLAS_NUM_THREADS")))
    finally:
        client.close()
        cluster.close()
    assert list(env.values()) == [(None, "1")]
