"""The validation cases (coarse 'fast' variants) and the CLI contract."""

import json
import subprocess
import sys

import pytest

from validation import all_cases, run_case

KEYS = {"case", "quantity", "value", "reference", "tolerance", "unit", "passed"}


@pytest.mark.parametrize("name", sorted(all_cases()))
def test_case_passes(name):
    result = run_case(name, fast=True)
    line = json.loads(result.json_line())
    assert set(line) == KEYS and line["case"] == name
    assert result.passed, f"{name}: {result.json_line()} {result.details.get('relative_error')}"


def test_paper_element_locks_where_the_locking_free_one_does_not():
    """The validation shows the difference between the two elements (issue requirement)."""
    conv = run_case("bimorph", fast=True).details["convergence"]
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
                                  "rss_cost", "roll_rate", "mode_decay", "reduction_frf", "spillover"])
def test_default_wing_cases_in_full(name):
    """These cases take about a second on the default (refined) wing (the frequency
    response ~20 s, the dense full-order spillover solve ~1.5 min): CI runs them in full,
    so the open-loop-unstable default, not only the paper mesh, is checked."""
    result = run_case(name, fast=False)
    assert result.passed, result.json_line()
