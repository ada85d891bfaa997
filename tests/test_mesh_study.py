"""The mesh study's Richardson extrapolation and its choice of the default mesh
(validation/mesh_study.py), on synthetic data with a known limit, and the committed
study's agreement with the shipped default."""

import json
from pathlib import Path

import numpy as np
import pytest

from validation import mesh_study as ms


def test_richardson_recovers_a_known_limit_and_order_with_unequal_ratios():
    h = np.array([1 / 32, 1 / 24, 1 / 16])          # the study's ratios: 4/3 and 3/2
    f = 645.0 + 3.0e4 * h ** 2.15
    f_star, p = ms.richardson(h, f)
    # exact data: only the bisection on p (200 halvings) and round-off remain
    assert f_star == pytest.approx(645.0, rel=1e-10)
    assert p == pytest.approx(2.15, rel=1e-9)


def test_richardson_refuses_data_outside_the_asymptotic_range():
    with pytest.raises(ArithmeticError, match="not in the asymptotic range"):
        ms.richardson(np.array([1 / 32, 1 / 24, 1 / 16]), np.array([6.215, 6.250, 6.229]))


def _rows(q_star=100.0, v_star=10.0):
    rows = []
    for nx in ms.IN_PLANE:
        h = 1.0 / nx
        rows.append({"chordwise": nx, "spanwise": 3 * nx, "divisions": 1, "free_dof": 9 * nx * nx,
                     "flutter_q_Pa": q_star * (1 + 8 * h ** 2), "trim_voltage_V": v_star * (1 + 3 * h ** 2),
                     "flutter_frequency_Hz": 6.0, "seconds": 0.0})
    for nx in ms.THICKNESS:
        for div, factor in ((1, 1.0), (2, 0.999)):
            h = 1.0 / nx
            rows.append({"chordwise": nx, "spanwise": 3 * nx, "divisions": div, "free_dof": 9 * nx * nx * div,
                         "flutter_q_Pa": factor * q_star * (1 + 8 * h ** 2), "trim_voltage_V": v_star * (1 + 3 * h ** 2),
                         "flutter_frequency_Hz": 6.0, "seconds": 0.0})
    return rows


def test_the_default_is_the_coarsest_mesh_within_both_tolerances():
    rows = _rows()
    res = ms.analyse(rows)                  # adds each row's errors against the extrapolation
    q = res["flutter_q_Pa"]
    assert q["thickness_correction"] == pytest.approx(-1e-3, rel=1e-9)
    assert q["extrapolated"] == pytest.approx(100.0 * 0.999, rel=1e-9)
    # q errors (1 + 8 h^2) / 0.999 - 1: 8 x 24 +12.6 %, 12 x 36 +5.7 %, 16 x 48 +3.2 %, 24 x 72 +1.5 %
    assert res["chosen"] == {"chordwise": 24, "spanwise": 72}
    assert res["flutter_frequency_Hz"]["in_plane_extrapolated"] is None      # constant: not extrapolated
    md = ms.markdown(rows, res)
    assert "| **24 x 72** | 1 |" in md and "| 16 x 48 | 1 |" in md


def test_the_committed_study_chose_the_shipped_default():
    from builder import config
    path = Path(ms.OUT) / "mesh_convergence.json"
    data = json.loads(path.read_text())
    chosen = data["analysis"]["chosen"]
    mesh = config.load_default().mesh
    assert (chosen["chordwise"], chosen["spanwise"]) == (mesh.chordwise, mesh.spanwise)
    row = next(r for r in data["rows"] if r["divisions"] == 1 and r["chordwise"] == mesh.chordwise)
    assert abs(row["flutter_q_error"]) <= ms.QF_TOL and abs(row["trim_voltage_error"]) <= ms.V_TOL
