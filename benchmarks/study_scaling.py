"""Scaling of `smartwing study` on Dask: cases per minute of the shipped Mach-altitude
study (builder/data/studies/mach_altitude.toml: 20 cases on a coarse mesh) on a
LocalCluster of 1 and of 2 worker processes, and in this process (no Dask), each from
an empty output folder, in the same run.

    python benchmarks/study_scaling.py        # writes benchmarks/results/study.json

The wall time includes the cluster's start and stop (a few seconds) and the table and
plots at the end; cases_per_min counts the cases over that whole time.
"""

from __future__ import annotations

import json
import platform
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from builder.study import load_study, run_study  # noqa: E402

STUDY = HERE.parent / "builder" / "data" / "studies" / "mach_altitude.toml"


def timed(study, **kw) -> dict:
    with tempfile.TemporaryDirectory(prefix="smartwing_study_bench_") as tmp:
        t0 = time.perf_counter()
        rows = run_study(study, Path(tmp) / "out", **kw)
        wall = time.perf_counter() - t0
    case_s = sorted(r["wall_s"] for r in rows)
    return {"cases": len(rows), "failed": sum(bool(r["error"]) for r in rows), "wall_s": round(wall, 2),
            "cases_per_min": round(60 * len(rows) / wall, 1), "median_case_s": round(case_s[len(case_s) // 2], 2)}


def main() -> int:
    study = load_study(STUDY)
    runs = {"in_process": timed(study, serial=True), "workers_1": timed(study, workers=1),
            "workers_2": timed(study, workers=2)}
    out = {"machine": platform.platform(), "cpus": __import__("os").cpu_count(), "python": platform.python_version(),
           "command": "python benchmarks/study_scaling.py", "study": STUDY.name, "runs": runs,
           "speedup_2_over_1_workers": round(runs["workers_2"]["cases_per_min"] / runs["workers_1"]["cases_per_min"],
                                             2)}
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "study.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
