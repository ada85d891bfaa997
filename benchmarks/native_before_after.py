"""The native pair against the one a git revision committed, in the same run, interleaved so
that both see the same load (issue "The main job fast again", items 3 and 4): the
controller's first doStep (its in-FMU design) and a later one, the plant's doStep, and the
macro steps per second of our fmpy master over a 20 s roll manoeuvre at 1 ms.

    python benchmarks/native_before_after.py [--rev da4fe7c] [--repeat 5]
        # writes benchmarks/results/native_before_after.json (about a minute)

Each figure is the minimum over --repeat fresh instances of the per-instance median (the
first doStep: the minimum), the least disturbed by a shared VM.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _slave(fmu: Path, name: str):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu))
    unzip = extract(str(fmu))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, unzip


def _step_times(fmu: Path, name: str, h: float, steps: int) -> list[float]:
    """Wall time [s] of each of `steps` doSteps of h on a fresh instance of fmu."""
    s, unzip = _slave(fmu, name)
    try:
        times = []
        for k in range(steps):
            t0 = time.perf_counter()
            s.doStep(k * h, h)
            times.append(time.perf_counter() - t0)
        s.terminate()
        s.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return times


def controller_steps(fmus: Path, h: float) -> tuple[float, float]:
    """(the first doStep: the in-FMU design, the median of the next 299) [s]."""
    times = _step_times(fmus / "smartwing_controller.fmu", "c", h, 300)
    return times[0], float(np.median(times[1:]))


def plant_step(fmus: Path, h: float = 1e-3) -> float:
    """The median plant doStep [s] after 100 steps of warm-up."""
    return float(np.median(_step_times(fmus / "smartwing_plant.fmu", "p", h, 2000)[100:]))


def cosim_rate(fmus: Path, stop: float = 20.0, h: float = 1e-3) -> float:
    from builder.fmi.cosim import cosimulate
    t0 = time.perf_counter()
    cosimulate(fmus, stop, h, record=("roll_rate",))
    return round(stop / h) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rev", default="da4fe7c", help="the git revision whose fmus/ is the 'before'")
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "native_before_after.json"))
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="smw_before_"))
    try:
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", args.rev, "fmus"], capture_output=True,
                             check=True).stdout
        import io
        with tarfile.open(fileobj=io.BytesIO(tar)) as t:
            t.extractall(tmp, filter="data") if hasattr(tarfile, "data_filter") else t.extractall(tmp)
        pairs = {"before": tmp / "fmus", "after": ROOT / "fmus"}
        rows = {k: {"first_doStep_1ms_s": [], "first_doStep_10ms_s": [], "controller_doStep_s": [],
                    "plant_doStep_s": [], "cosim_steps_per_s": []} for k in pairs}
        for _ in range(args.repeat):
            for k, d in pairs.items():
                f1, later = controller_steps(d, 1e-3)
                f10, _ = controller_steps(d, 1e-2)
                r = rows[k]
                r["first_doStep_1ms_s"].append(f1)
                r["first_doStep_10ms_s"].append(f10)
                r["controller_doStep_s"].append(later)
                r["plant_doStep_s"].append(plant_step(d))
                r["cosim_steps_per_s"].append(cosim_rate(d))
        out = {"machine": platform.platform(), "python": platform.python_version(), "before_rev": args.rev,
               "repeat": args.repeat,
               "command": "python benchmarks/native_before_after.py", "figures": {}}
        for k, r in rows.items():
            out["figures"][k] = {"first_doStep_1ms_ms": round(min(r["first_doStep_1ms_s"]) * 1e3, 1),
                                 "first_doStep_10ms_ms": round(min(r["first_doStep_10ms_s"]) * 1e3, 1),
                                 "controller_doStep_us": round(min(r["controller_doStep_s"]) * 1e6, 2),
                                 "plant_doStep_us": round(min(r["plant_doStep_s"]) * 1e6, 2),
                                 "cosim_steps_per_s_median": round(float(np.median(r["cosim_steps_per_s"]))),
                                 "cosim_steps_per_s_max": round(max(r["cosim_steps_per_s"]))}
            print(k, out["figures"][k], flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
