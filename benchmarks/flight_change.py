"""What a changing flight condition costs the plant FMU: microseconds per fmi2DoStep of the
default wing's plant with mach and altitude held (the cached ZOH), with the altitude
changed by 1 mm before every step (a flight path: the ZOH interpolated between exact
anchors, docs/model.md "Flight envelope"), with a new point 100 m away every step (a jump
each step: the exact expm each step), and the mean over the whole shipped dive
(builder/data/trajectories/dive_through_flutter.csv, 20 s at 1 ms: every step changes the
condition, the anchors' expms included), native (fmus/, or --fmus DIR) and pythonfmu (built
into a temporary folder), in the same run.  Medians over the steps but the dive's mean.

    python benchmarks/flight_change.py [--fmus DIR] [--python-fmus DIR]   # writes benchmarks/results/flight_change.json

--python-fmus: a pythonfmu build of the same case to use instead of building one.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

STEPS = 400
H = 1e-3


def dive(k: int) -> tuple[float, float]:
    t = min(k * H, 20.0)
    return 1.7 + 0.3 * t / 20.0, 44000.0 - 13000.0 * t / 20.0


SCHEDULES = {
    "held": lambda k: None,
    "changed": lambda k: (2.0, 30000.0 + 1e-3 * (k + 1)),     # 30 km + k mm: a new condition every step
    "jump": lambda k: (2.0, 30000.0 + 100.0 * (k % 100 + 1)),   # a new point every step (not cached)
    "dive": dive,
}


def per_step_us(plant_fmu: Path, mode: str) -> float:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(plant_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(plant_fmu))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    times = []
    t = 0.0
    schedule = SCHEDULES[mode]
    steps = int(round(20.0 / H)) if mode == "dive" else STEPS
    for k in range(steps):
        c = schedule(k)
        if c is not None:
            fmu.setReal([vr["mach"], vr["altitude"]], list(c))
        t0 = time.perf_counter()
        fmu.doStep(t, H)
        times.append(time.perf_counter() - t0)
        t += H
    fmu.terminate()
    fmu.freeInstance()
    if mode == "dive":
        return 1e6 * statistics.fmean(times)
    return 1e6 * statistics.median(times[10:])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", default=str(HERE.parent / "fmus"))
    ap.add_argument("--python-fmus", default=None)
    args = ap.parse_args()
    from builder import config
    from builder.fmi.build import build
    from builder.fmi.interface import PLANT_FILE
    out = {"machine": platform.platform(), "python": platform.python_version(),
           "command": "python benchmarks/flight_change.py", "steps": STEPS, "step_s": H, "backends": {}}
    with tempfile.TemporaryDirectory(prefix="smartwing_flight_bench_") as tmp:
        py = Path(args.python_fmus) if args.python_fmus else Path(tmp) / "py"
        if not args.python_fmus:
            build(config.load_default(), py, progress=lambda *_: None, backend="python")
        for name, fmu in (("native", Path(args.fmus) / PLANT_FILE), ("python", py / PLANT_FILE)):
            us = {mode: per_step_us(fmu, mode) for mode in SCHEDULES}
            out["backends"][name] = {"held_us_per_step": round(us["held"], 1),
                                     "changed_us_per_step": round(us["changed"], 1),
                                     "jump_us_per_step": round(us["jump"], 1),
                                     "dive_mean_us_per_step": round(us["dive"], 1),
                                     "dive_over_held_us": round(us["dive"] - us["held"], 1)}
            print(name, out["backends"][name], flush=True)
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "flight_change.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
