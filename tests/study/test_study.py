"""Parameter and robustness studies on Dask (builder.study, smartwing study).

What is checked, and against what:
* a study file is refused before any work with the configuration's own field messages:
  an unknown field, a range leaving the field's valid region, a list index beyond the
  base case, a robustness study varying the mesh, a design/variation mismatch;
* the designs: a grid is the full product; a Latin hypercube puts exactly one sample in
  each of its equal strata per field; Monte Carlo draws are reproducible from the seed;
* a 2-worker LocalCluster (loopback) gives the same table as the same study run
  serially in this process, row by row (every output; floats to 1e-9 relative, see
  _same);
* a case that fails (a mesh beyond the worker's memory, MemoryLimitError) is recorded
  with its error and the other cases complete;
* a study killed (SIGKILL) while it runs restarts and computes only the missing rows;
* the undeformed FE model is built once per worker: a flight-only study reuses it;
* robustness: the nominal controller on the nominal plant reproduces the design's own
  closed loop (modal filter W = I, the same max Re and spectral radius), the
  independent check of the perturbation formulas.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from builder.config import ConfigError
from builder.study import ROWS_FILE, StudyError, load_study, read_rows, read_table, run_study, set_field
from builder.study.spec import _expand

COARSE = '''[base]
"mesh.chordwise" = 4
"mesh.spanwise" = 12
'''
VOLATILE = ("wall_s", "worker", "structure_reused")


def _study(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _flight_grid(tmp_path: Path, extra: str = "") -> Path:
    return _study(tmp_path, f'''[study]
name = "flight"
flutter_points = 10
{COARSE}
[[vary]]
field = "flight.mach"
values = [1.8, 2.2]

[[vary]]
field = "flight.altitude"
values = [30000.0, 36000.0]
{extra}''')


# ----------------------------------------------------------------------------------
# Refused before any work
# ----------------------------------------------------------------------------------

@pytest.mark.parametrize("vary,words", [
    ('field = "flight.mahc"\nvalues = [2.0]', "unknown key"),                      # the config's own message
    ('field = "flight.mach"\nrange = [0.5, 2.0]\npoints = 3', "flight.mach"),      # leaves the valid region
    ('field = "layers.5.skew_deg"\nvalues = [10.0]', "index 5; the base case has entries 0..1"),
    ('field = "mesh.chordwise"\nvalues = [0]', "mesh.chordwise"),
    ('field = "flight.mach"\nrange = [2.0, 1.0]\npoints = 3', "low <= high"),
    ('field = "flight.mach"\ndistribution = "normal"\nmean = 2.0\nstd = 0.1', "design = 'monte_carlo'"),
])
def test_invalid_studies_are_refused_with_the_field_message(tmp_path, vary, words):
    p = _study(tmp_path, f'[study]\nname = "bad"\n{COARSE}\n[[vary]]\n{vary}\n')
    with pytest.raises((ConfigError, StudyError)) as exc:
        load_study(p)
    assert words in str(exc.value)


def test_a_robustness_study_may_not_vary_the_mesh_or_the_controller(tmp_path):
    for field in ("mesh.spanwise", "control.voltage_weight", "layers.0.divisions"):
        p = _study(tmp_path, f'[study]\nmode = "robustness"\n{COARSE}\n[[vary]]\nfield = "{field}"\nvalues = [2]\n')
        with pytest.raises(ConfigError, match="robustness study"):
            load_study(p)


def test_unknown_study_keys_and_tables_are_refused(tmp_path):
    p = _study(tmp_path, '[study]\nworkers = 4\n[varry]\n[[vary]]\nfield = "flight.mach"\nvalues = [2.0]\n')
    with pytest.raises(ConfigError) as exc:
        load_study(p)
    assert "study.workers" in str(exc.value) and "varry" in str(exc.value)


def test_set_field_copies_a_library_material_before_changing_it():
    from builder import config
    from builder.study.spec import _configure
    import tomllib
    raw = tomllib.loads(config.default_path().read_text())
    cfg = _configure(raw, {"materials.pvdf_drawn.E": 3.0e9, "layers[1].skew_deg": 30.0}, "t")
    assert cfg.layers[1].skew_deg == 30.0 and cfg.layers[0].skew_deg == -45.0
    base = config.load_default()
    assert cfg.materials["pvdf_drawn"].c[0, 0] == pytest.approx(1.5 * base.materials["pvdf_drawn"].c[0, 0], rel=1e-12)
    with pytest.raises(StudyError, match="not a dotted name"):
        set_field(raw, "flight..mach", 2.0)


# ----------------------------------------------------------------------------------
# Designs
# ----------------------------------------------------------------------------------

def test_grid_latin_hypercube_and_monte_carlo_designs():
    from builder.study import Variation
    grid = _expand("grid", (Variation("a", "values", values=(1, 2, 3)), Variation("b", "range", lo=0.0, hi=1.0,
                                                                                     points=2)), 1, 0)
    assert [(c["a"], c["b"]) for c in grid] == [(1, 0.0), (1, 1.0), (2, 0.0), (2, 1.0), (3, 0.0), (3, 1.0)]
    n = 50
    lhs = _expand("latin_hypercube", (Variation("a", "range", lo=10.0, hi=20.0),
                                      Variation("b", "range", lo=-1.0, hi=1.0)), n, 7)
    for f, lo, hi in (("a", 10.0, 20.0), ("b", -1.0, 1.0)):
        strata = sorted(int((c[f] - lo) / (hi - lo) * n) for c in lhs)
        assert strata == list(range(n))                    # one sample per stratum
    mc = [_expand("monte_carlo", (Variation("a", "normal", mean=5.0, std=0.5),), 2000, 3) for _ in range(2)]
    assert mc[0] == mc[1]                                    # reproducible from the seed
    x = np.array([c["a"] for c in mc[0]])
    # 2000 draws: the sample mean within 4 standard errors (0.5 / sqrt(2000) = 0.011)
    assert abs(x.mean() - 5.0) < 4 * 0.5 / math.sqrt(2000)


# ----------------------------------------------------------------------------------
# Running on Dask
# ----------------------------------------------------------------------------------

def _stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def _same(a, b, key: str = "") -> bool:
    """Strings, integers and Booleans exactly; floats to 1e-9 relative, closed-loop poles
    (max_real) to 1e-6.  Not to the bit: the workers run BLAS on one thread, this process
    on two, and the dense LAPACK of the design then rounds differently (measured: 3.5e-11
    in a peak voltage).  The 10-mode design's closed loop has nearly coincident
    eigenvalues (the two halves' modes), which round-off of size d moves by about
    sqrt(d): measured 4.0e-8 in the largest real part.  The eigen-solves start from a
    fixed vector, so the flutter numbers agree to the bit."""
    if isinstance(a, float) and isinstance(b, float):
        tol = 1e-6 if "max_real" in key else 1e-9
        return (math.isnan(a) and math.isnan(b)) or a == b or abs(a - b) <= tol * max(abs(a), abs(b))
    return a == b


def test_two_worker_cluster_equals_the_serial_run_row_by_row(tmp_path):
    study = load_study(_flight_grid(tmp_path))
    dask_rows = run_study(study, tmp_path / "dask", workers=2)
    serial_rows = run_study(study, tmp_path / "serial", serial=True)
    assert len(dask_rows) == len(serial_rows) == 4
    for a, b in zip(_stable(dask_rows), _stable(serial_rows)):
        assert a.keys() == b.keys()
        assert all(_same(a[k], b[k], k) for k in a), {k: (a[k], b[k]) for k in a if not _same(a[k], b[k], k)}
    assert not any(r["error"] for r in dask_rows)
    # the FE model of this flight-only study is built at most once per worker
    assert sum(r["structure_reused"] for r in dask_rows) >= len(dask_rows) - 2
    # the table on disk: one row per case, in case order, the varied values and the hash
    table = read_table(tmp_path / "dask")
    assert [r["index"] for r in table] == [0, 1, 2, 3]
    assert [(r["flight.mach"], r["flight.altitude"]) for r in table] == [(1.8, 30000.0), (1.8, 36000.0),
                                                                         (2.2, 30000.0), (2.2, 36000.0)]
    assert len({r["hash"] for r in table}) == 4
    assert (tmp_path / "dask" / "results.csv").read_text().count("\n") == 5
    assert (tmp_path / "dask" / "flutter_boundary.png").is_file()
    # the physics of the rows: the flutter margin is q_F / q - 1 of the row's own numbers
    for r in table:
        assert r["flutter_margin"] == pytest.approx(r["flutter_q_Pa"] / r["flight_q_Pa"] - 1, rel=1e-12)


def test_the_fe_model_is_built_once_per_worker_for_a_flight_only_study(tmp_path):
    rows = run_study(load_study(_flight_grid(tmp_path)), tmp_path / "out", serial=True)
    assert [r["structure_reused"] for r in rows] == [False, True, True, True] or \
        all(r["structure_reused"] for r in rows)            # the cache of this process may hold it already


def test_a_failing_case_is_recorded_and_the_others_complete(tmp_path):
    p = _study(tmp_path, f'''[study]
name = "fail"
flutter_points = 10
{COARSE}
[[vary]]
field = "mesh.spanwise"
values = [12, 1600, 14]
''')
    # 4 x 1600 per half: about 3.9 GiB estimated (mesh.memory_estimate), more than 80 %
    # of the 2 GiB given to each worker: refused by the worker's check before it is
    # built (the nanny would otherwise kill the worker and Dask retry the case)
    rows = run_study(load_study(p), tmp_path / "out", workers=2, memory_limit="2GiB")
    assert rows[0]["error"] == "" and math.isfinite(rows[0]["flutter_q_Pa"])
    assert rows[2]["error"] == "" and math.isfinite(rows[2]["flutter_q_Pa"])
    assert rows[1]["error"].startswith("MemoryLimitError"), rows[1]["error"]
    assert read_table(tmp_path / "out")[1]["error"].startswith("MemoryLimitError")


def test_a_killed_study_restarts_and_computes_only_the_missing_rows(tmp_path):
    p = _study(tmp_path, f'''[study]
name = "resume"
flutter_points = 10
{COARSE}
[[vary]]
field = "flight.altitude"
range = [30000.0, 40000.0]
points = 8
''')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "builder.cli", "study", str(p), "--workers", "0", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rows_file = out / ROWS_FILE
    deadline = time.time() + 300
    while time.time() < deadline and (not rows_file.is_file() or len(rows_file.read_text().splitlines()) < 2):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = read_rows(out)
    assert 2 <= len(before) < 8, "the study was not killed part-way"
    with open(rows_file, "a") as fh:                        # a line cut off by the kill
        fh.write('{"index": 7, "hash": "tru')
    computed = []
    rows = run_study(load_study(p), out, serial=True, progress=lambda d, f, t, e: computed.append(d))
    assert len(rows) == 8 and not any(r["error"] for r in rows)
    # the progress started at the rows found, and each new row was one missing before
    assert computed[0] == len(before) and computed[-1] == 8 and len(computed) == 1 + 8 - len(before)
    lines = [json.loads(x) for x in rows_file.read_text().splitlines() if x.endswith("}")]
    assert sorted(r["index"] for r in lines) == list(range(8))        # no row computed twice


def test_robustness_on_the_nominal_plant_is_the_designs_own_loop(tmp_path):
    from builder import config
    from builder import study as S
    p = _study(tmp_path, f'''[study]
name = "nominal"
mode = "robustness"
{COARSE}
[[vary]]
field = "flight.mach"
values = [2.0]
''')
    (row,) = run_study(load_study(p), tmp_path / "out", serial=True)
    cfg = config.load_default({"mesh.chordwise": 4, "mesh.spanwise": 12})
    nom = S.nominal_controller(cfg)
    assert row["modal_filter_deviation"] < 1e-10             # W = L^T M T = I
    assert row["closed_loop_max_real_reduced_per_s"] == pytest.approx(nom["closed_loop_max_real_per_s"], rel=1e-9)
    assert row["sampled_spectral_radius_reduced"] == pytest.approx(nom["sampled_spectral_radius"], rel=1e-12)
    # the controller FMU's sensor loop on the nominal wing is the design's truth-plant loop
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    truth = design_controller(cfg, build_aeroelastic(cfg)).truth["spectral_radius"]
    assert row["sensor_loop_spectral_radius_gauss_seidel"] == pytest.approx(truth, rel=1e-9)
    assert row["sensor_loop_stable"] and row["stable"]
    assert (tmp_path / "out" / "robustness_scatter.png").is_file()


def test_cli_refuses_bad_workers_and_bad_files_in_one_line(tmp_path, capsys):
    from builder.cli import main
    assert main(["study", str(_flight_grid(tmp_path)), "--workers", "-1"]) == 2
    assert "--workers -1" in capsys.readouterr().err
    assert main(["study", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot be read" in err and "Traceback" not in err


def test_a_running_scheduler_is_used_by_its_address(tmp_path, monkeypatch):
    """--scheduler: the same code path on a cluster that the study did not start."""
    from distributed import LocalCluster
    study = load_study(_flight_grid(tmp_path))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster:
        rows = run_study(study, tmp_path / "out", scheduler=cluster.scheduler_address)
        assert len(cluster.scheduler.workers) == 1                 # still running: not closed by the study
    assert len(rows) == 4 and not any(r["error"] for r in rows)
    import builder.study.cluster
    monkeypatch.setattr(builder.study.cluster, "SCHEDULER_TIMEOUT_S", 2)
    with pytest.raises(StudyError, match="no Dask scheduler answered"):
        run_study(study, tmp_path / "other", scheduler="tcp://127.0.0.1:9")      # nothing listens there


def test_robustness_cosimulation_of_the_nominal_plant_is_the_nominal_pair(tmp_path):
    """cosimulate = true: the plant FMU rebuilt with outputs in the nominal modal
    coordinates (W = I here) and the nominal controller FMU give the nominal pair's own
    co-simulation (independent run of the pair that the study built).

    The tolerance, from the conditioning of what is compared.  e = max_{t >= 2 s}
    |P / P_d - 1| is the difference of nearly equal numbers: an error dP in the roll rate
    moves e by at most max |dP| / P_d, so e's absolute error is the roll rate's relative
    one, and its relative error that divided by e (here e = 4.1e-8: a condition number of
    2.4e7; the former rel=1e-9 asked the roll rate to agree to 4e-17, below a double's
    resolution, and abs=1e-12 to 7e-13, three times the measured difference: it failed in
    some runs).  The two runs' plants are two reductions of the wing (the nominal build's
    from its truth-plant ladder's Arnoldi run, the study's from its own), equal to rounding,
    not bit for bit; their co-simulated roll rates agree to RHO = 1e-9 relative, the bound
    two builds of one pair's trajectories are held to (tests/fmi/test_fmu.py), so
    |e_study - e_nominal| <= RHO.  Measured: 3.4e-13.  A plant in the wrong coordinates or
    another controller changes e by far more (the nominal e is 4.1e-8, RHO 2.4 % of it; a
    loop that does not hold the roll, e >= 1e-2)."""
    from builder.fmi.cosim import cosimulate
    p = _study(tmp_path, f'''[study]
name = "cosim"
mode = "robustness"
cosimulate = true
{COARSE}
[[vary]]
field = "flight.mach"
values = [2.0]
''')
    out = tmp_path / "out"
    (row,) = run_study(load_study(p), out, serial=True)
    assert row["error"] == ""
    ref = cosimulate(out / "nominal_fmus", 4.0, 1e-3, record=("roll_rate",))
    P = ref["roll_rate"]
    expected = float(np.max(np.abs(P[ref.time >= 2.0] / 1.5 - 1)))
    RHO = 1e-9
    assert abs(row["cosim_roll_error_after_2s"] - expected) <= RHO
    assert row["cosim_roll_error_after_2s"] < 0.01                # the paper's manoeuvre


def test_a_study_of_the_flight_condition_runs_outside_the_base_envelope(tmp_path):
    """The default case's [envelope] (Mach 1.6-2.0, 30-46 km) belongs to its plant FMU; a
    study that moves [flight] outside it (Mach 2.2, 8 km) is valid and its cases have no
    envelope, while a study that varies something else keeps it."""
    from builder.study import load_study
    from builder.study.spec import _configure
    s = load_study(_flight_grid(tmp_path))
    cfg = _configure(s.base_raw, {"flight.mach": 2.2, "flight.altitude": 8000.0}, "t")
    assert cfg.flight.mach == 2.2 and not cfg.envelope.enabled
    kept = _configure(s.base_raw, {"control.voltage_weight": 2e-3}, "t")
    assert kept.envelope.enabled and kept.envelope.mach == (1.6, 2.0)
