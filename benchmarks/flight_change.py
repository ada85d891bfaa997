"""What a changing flight condition costs the plant FMU: microseconds per fmi2DoStep of the
default wing's plant with mach and altitude held (the cached ZOH) and with the altitude
changed before every step (assembly of the affine terms and a new expm each step: a host
that feeds a continuously varying condition pays this every step), native (fmus/, or
--fmus DIR) and pythonfmu (built into a temporary folder), in the same run.

    python benchmarks/flight_change.py [--fmus DIR]   # writes benchmarks/results/flight_change.json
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


def per_step_us(plant_fmu: Path, change: bool) -> float:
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
    for k in range(STEPS):
        if change:      # 30 km + k mm: a new condition every step
            fmu.setReal([vr["altitude"]], [30000.0 + 1e-3 * (k + 1)])
        t0 = time.perf_counter()
        fmu.doStep(t, H)
        times.append(time.perf_counter() - t0)
        t += H
    fmu.terminate()
    fmu.freeInstance()
    return 1e6 * statistics.median(times[10:])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", default=str(HERE.parent / "fmus"))
    args = ap.parse_args()
    from builder import config
    from builder.fmi.build import build
    from builder.fmi.interface import PLANT_FILE
    out = {"machine": platform.platform(), "python": platform.python_version(),
           "command": "python benchmarks/flight_change.py", "steps": STEPS, "step_s": H, "backends": {}}
    with tempfile.TemporaryDirectory(prefix="smartwing_flight_bench_") as tmp:
        build(config.load_default(), Path(tmp) / "py", progress=lambda *_: None, backend="python")
        for name, fmu in (("native", Path(args.fmus) / PLANT_FILE), ("python", Path(tmp) / "py" / PLANT_FILE)):
            held, changed = per_step_us(fmu, False), per_step_us(fmu, True)
            out["backends"][name] = {"held_us_per_step": round(held, 1), "changed_us_per_step": round(changed, 1),
                                     "ratio": round(changed / held, 1)}
            print(name, out["backends"][name], flush=True)
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "flight_change.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
