"""The validation cases (coarse 'fast' variants) and the CLI contract."""

import json
import subprocess
import sys

import pytest

from validation import all_cases, run_case

KEYS = {"case", "quantity", "value", "reference", "tolerance", "unit", "passed"}


KNOWN_MISSES: dict = {}
"""Cases that fail on a target the product does not meet yet: strict xfails, so the suite
fails as soon as one passes and the list stays true."""


def _case_params():
    return [pytest.param(n, marks=[pytest.mark.xfail(strict=True, reason=KNOWN_MISSES[n])] if n in KNOWN_MISSES
                         else []) for n in sorted(all_cases())]


@pytest.fixture(scope="module")
def fast_report(tmp_path_factory):
    """``smartwing validate --fast --report DIR``, run once for the module: every case's
    JSON line (stdout), results.json and the report.  The cases used to run twice, once
    in this process per test_case_passes and again in this command; each case's test now
    reads its line and record from this one run, so a case that fails fails its test, and
    the command is checked as before (test_validate_all_writes_the_report)."""
    out = tmp_path_factory.mktemp("validation_report")
    proc = run_cli("validate", "--fast", "--report", str(out))
    lines = {}
    for text in proc.stdout.strip().splitlines():
        line = json.loads(text)
        assert line["case"] not in lines, f"two lines for {line['case']}"
        lines[line["case"]] = line
    results = json.loads((out / "results.json").read_text()) if (out / "results.json").exists() else []
    return {"proc": proc, "dir": out, "lines": lines, "results": {r["case"]: r for r in results}}


@pytest.mark.slow(seconds=105)                 # the first waits for fast_report's run
@pytest.mark.parametrize("name", _case_params())
def test_case_passes(name, fast_report):
    """Each case's fast variant, from the one ``validate --fast`` run (fast_report): its
    JSON line has exactly the contract's keys and says it passed."""
    assert name in fast_report["lines"], fast_report["proc"].stderr[-2000:]
    line = fast_report["lines"][name]
    assert set(line) == KEYS and line["case"] == name
    details = fast_report["results"].get(name, {}).get("details", {})
    assert line["passed"], f"{name}: {json.dumps(line)} {details.get('relative_error')}"


def test_paper_element_locks_where_the_locking_free_one_does_not(fast_report):
    """The validation shows the difference between the two elements (issue requirement)."""
    conv = fast_report["results"]["bimorph"]["details"]["convergence"]
    tri = [c["error"] for c in conv if c["element"] == "trilinear"]
    inc = [c["error"] for c in conv if c["element"] == "incompatible"]
    assert max(abs(e) for e in inc) < 0.15 and min(abs(e) for e in tri) > 0.5


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "builder.cli", *args], capture_output=True, text=True)


def test_cli_list_and_unknown_case():
    out = run_cli("validate", "--list")
    assert out.returncode == 0 and set(all_cases()) <= {l.split()[0] for l in out.stdout.splitlines()}
    bad = run_cli("validate", "no_such_case")
    assert bad.returncode == 2 and "unknown" in bad.stderr


def test_cli_prints_one_json_line():
    out = run_cli("validate", "twist", "--fast")
    assert out.returncode == 0
    (line,) = out.stdout.strip().splitlines()
    assert json.loads(line)["passed"] is True


@pytest.mark.parametrize("name", ["roll_strip_theory", "reduction_eigs", "reduction_static", "rss_poles",
                                  "rss_cost", "roll_rate", "mode_decay", "reduction_frf"])
def test_default_wing_cases_in_full(name):
    """These cases take about a second on the default (refined) wing (the frequency
    response ~40 s): CI runs them in full, so the open-loop-unstable default, not only the
    paper mesh, is checked (the full spillover case: tests/test_validation_spillover.py)."""
    result = run_case(name, fast=False)
    assert result.passed, result.json_line()


def test_validate_all_writes_the_report(fast_report):
    out, tmp_path = fast_report["proc"], fast_report["dir"]
    # a run with a failing case exits 1: exactly the known misses fail
    assert out.returncode == (1 if KNOWN_MISSES else 0), out.stderr[-2000:]
    results = json.loads((tmp_path / "results.json").read_text())
    assert {r["case"] for r in results if not r["passed"]} == set(KNOWN_MISSES)
    md = (tmp_path / "report.md").read_text()
    for name in all_cases():
        assert f"| `{name}` |" in md
    pngs = {p.name for p in tmp_path.glob("*.png")}
    # the figures the issue asks for: convergence of both benchmark cases (both elements),
    # flutter root locus and V-g, full vs reduced FRF, the RSS cost check, Figs 13-17
    assert {"bimorph_convergence.png", "cantilever_plate_convergence.png", "reduction_frf.png", "rss_cost.png",
            "fig13_roll_angle.png", "fig14_roll_rate.png", "fig15_voltage.png", "fig16_mode1.png",
            "fig17_mode2.png"} <= pngs
    assert any(p.endswith("_root_locus.png") for p in pngs) and any(p.endswith("_vg.png") for p in pngs)
    assert len(json.loads((tmp_path / "results.json").read_text())) == len(all_cases())


def test_a_failing_case_fails_the_run_and_the_report(tmp_path, monkeypatch):
    import types

    from builder import cli
    from validation.common import CaseResult
    bad = types.SimpleNamespace(NAME="always_fails", SUMMARY="x", SOURCE="none",
                                run=lambda fast=False: CaseResult("always_fails", "q", 2.0, 1.0, 0.1, "-", False))
    monkeypatch.setattr("validation.all_cases", lambda: {"always_fails": bad})
    monkeypatch.setattr("validation.report.flutter_plots", lambda fast, out: ([], "flutter skipped"))
    assert cli.main(["validate", "--fast", "--report", str(tmp_path)]) == 1
    assert "| `always_fails` | q | 2 | 1 | none | 0.1 | - | **FAIL** |" in (tmp_path / "report.md").read_text()
