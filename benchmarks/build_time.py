"""Wall time of `smartwing build` and `smartwing flutter`: today's path against scipy's default.

Each command runs as a user runs it (a fresh process: interpreter start, imports, the
whole chain, the FMU compilation), timed from outside, ``--repeat`` times (the minimum
is reported, as the least disturbed by this shared VM).  Paths:

* ``ours``: the defaults (builder.fe.solvers "auto": SuperLU with a symmetric ordering below
  50,000 unknowns, PARDISO above when installed; modal-basis flutter);
* ``scipy-default``: SMARTWING_SPARSE_SOLVER=scipy (scipy's splu defaults, the solver path
  before issue 12) and, for flutter, the full-order sweep (``--full-order``), as before;
* ``ours, no binary cache``: SMARTWING_CACHE=off, the first build on a machine (both FMUs
  compile; the other build paths find the binaries of their first run in the cache).

Cases: the converged default (16 x 48 per half) and 24 x 72 per half for the build; the
default for flutter.  Targets (issue 12): build under 5 s on the default and under 10 s
at 24 x 72, flutter under 10 s on the default.

    python benchmarks/build_time.py            # writes results/build.json (about 6 min)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGETS = {("build", "default"): 5.0, ("build", "24x72"): 10.0, ("flutter", "default"): 10.0}


def case_file(tmp: Path, name: str) -> Path:
    from builder import config
    src = Path(config.load_default().source).read_text()
    if name == "24x72":
        src = re.sub(r"^chordwise = \d+", "chordwise = 24", src, flags=re.M)
        src = re.sub(r"^spanwise = \d+", "spanwise = 72", src, flags=re.M)
    path = tmp / f"{name}.toml"
    path.write_text(src)
    return path


def timed(cmd: list[str], env: dict) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    sec = time.perf_counter() - t
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr[-1500:]}")
    return sec, out.stdout + out.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="runs per command and path (default 2; minimum reported)")
    args = ap.parse_args()
    exe = [sys.executable, "-m", "builder.cli"]
    results = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        jobs = []
        for case in ("default", "24x72"):
            cfg = case_file(tmp, case)
            for path in ("ours", "scipy-default") + (("ours, no binary cache",) if case == "default" else ()):
                jobs.append(("build", case, path, exe + ["build", str(cfg), "--out", str(tmp / f"fmus_{case}_{path}")]))
        cfg = case_file(tmp, "default")
        jobs.append(("flutter", "default", "ours", exe + ["flutter", str(cfg), "--out", str(tmp / "fl")]))
        jobs.append(("flutter", "default", "scipy-default",
                     exe + ["flutter", str(cfg), "--full-order", "--out", str(tmp / "fl")]))
        for command, case, path, cmd in jobs:
            env = dict(os.environ)
            if path == "scipy-default":
                env["SMARTWING_SPARSE_SOLVER"] = "scipy"
            else:
                env.pop("SMARTWING_SPARSE_SOLVER", None)
            if path.endswith("no binary cache"):
                env["SMARTWING_CACHE"] = "off"             # the first build on a machine: both FMUs compile
            runs, text = [], ""
            for _ in range(args.repeat):
                sec, text = timed(cmd, env)
                runs.append(sec)
            inner = re.search(r" in ([\d.]+) s\n", text) if command == "build" else re.search(r"free DOF, ([\d.]+) s",
                                                                                             text)
            r = {"command": command, "case": case, "path": path, "runs_s": runs, "min_s": min(runs),
                 "reported_by_command_s": float(inner.group(1)) if inner else None,
                 "target_s": TARGETS.get((command, case)) if path.startswith("ours") else None}
            if command == "flutter":
                q = re.search(r"q_F = ([\d.e+]+) Pa at ([\d.]+) Hz", text)
                r["flutter_q_Pa"], r["flutter_frequency_Hz"] = (float(q.group(1)), float(q.group(2))) if q else (None, None)
            if r["target_s"] is not None:
                r["meets_target"] = r["min_s"] < r["target_s"]
            results.append(r)
            print(f"{command:8s} {case:8s} {path:14s} {r['min_s']:6.1f} s wall (runs {', '.join(f'{x:.1f}' for x in runs)})"
                  + (f"; the command's own total {r['reported_by_command_s']:.1f} s" if r["reported_by_command_s"] else "")
                  + (f"; target {r['target_s']:g} s: {'met' if r['meets_target'] else 'NOT met'}" if r["target_s"] else ""),
                  flush=True)
    from builder.fe.solvers import available_backend
    env = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
           "large_matrix_backend": available_backend("auto", 10 ** 6)}
    out = HERE / "results" / "build.json"
    out.write_text(json.dumps({"environment": env, "results": results}, indent=1) + "\n")
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
