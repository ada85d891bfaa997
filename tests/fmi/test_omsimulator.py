"""OMSimulator (OpenModelica's SSP host) runs the committed fmus/smartwing.ssp with no edit
and no rebuild (issue "The pair holds in every host", item 5).

Its fixed-step master steps both FMUs, then propagates the connections one by one (the
plant's V set before its outputs are read): the "omsimulator" ordering, in the timing class
where a voltage is held from t_k+1.  The CLI takes the step from the SSP's
DefaultExperiment (1 ms); another step goes through its Lua scripting API
(oms_setFixedStepSize).  OMSimulator exits 0 even when a loop diverges, so the checks read
the result file and the log: the roll rate within 1 % of the 1.5 rad/s command after 2 s,
no error in the log.

The binary: $SMARTWING_OMSIMULATOR, default ../shared/tools/omsimulator/bin/OMSimulator
next to the checkout; the tests skip with a one-line reason where it is absent.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
from committed import FMUS

OMS = Path(os.environ.get("SMARTWING_OMSIMULATOR", ROOT.parent / "shared/tools/omsimulator/bin/OMSimulator"))
pytestmark = pytest.mark.skipif(not OMS.is_file(), reason=f"OMSimulator not found at {OMS} (set SMARTWING_OMSIMULATOR)")
P_D = 1.5


def _result(path: Path) -> tuple[np.ndarray, np.ndarray]:
    rows = list(csv.DictReader(path.open()))
    key = next(k for k in rows[0] if k.endswith(".plant.roll_rate"))
    return (np.array([float(r["time"]) for r in rows]), np.array([float(r[key]) for r in rows]))


def _check(out: subprocess.CompletedProcess, result: Path, h: float) -> None:
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-2000:]
    assert "error:" not in log, log[-2000:]
    t, P = _result(result)
    assert t[-1] >= 3.999, f"the run stopped at t = {t[-1]} s: {log[-1500:]}"
    late = t >= 2.0
    dev = float(np.max(np.abs(P[late] / P_D - 1)))
    assert dev < 0.01, f"h = {h} s: roll rate {dev:.2%} off the command after 2 s"


def test_omsimulator_cli_runs_the_committed_ssp_at_its_step(tmp_path):
    shutil.copy(FMUS / "smartwing.ssp", tmp_path)
    out = subprocess.run([str(OMS), "--stopTime=4", "--resultFile=out.csv", "smartwing.ssp"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    _check(out, tmp_path / "out.csv", 1e-3)


@pytest.mark.parametrize("h", [5e-3, 10e-3])
def test_omsimulator_scripted_step(tmp_path, h):
    shutil.copy(FMUS / "smartwing.ssp", tmp_path)
    (tmp_path / "run.lua").write_text(
        'local m = oms_importFile("smartwing.ssp")\n'
        f'oms_setFixedStepSize(m .. ".smartwing", {h!r})\n'
        'oms_setStopTime(m, 4.0)\n'
        'oms_setResultFile(m, "out.csv", 1)\n'
        'oms_instantiate(m)\noms_initialize(m)\noms_simulate(m)\noms_terminate(m)\noms_delete(m)\n')
    out = subprocess.run([str(OMS), "run.lua"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    _check(out, tmp_path / "out.csv", h)
