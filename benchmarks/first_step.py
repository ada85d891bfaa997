"""What the controller's in-FMU design costs: the wall time of its first doStep (the
sampled LQR of both timing classes and the Kalman filter for the host's step,
docs/model.md "Any step, either ordering") against a later one, native and pythonfmu,
at h = 0.5, 1, 5 and 10 ms, on the committed fmus/ (native) and a fresh pythonfmu build.

Each case: a fresh instance, initialised with the plant's start outputs, then
`--repeat` fresh instances (the minimum is reported, as the least disturbed by this
shared VM); the "later step" figure is the median of 200 steps after the first.

    python benchmarks/first_step.py            # writes results/first_step.json (about 1 min)
    python benchmarks/first_step.py --fmus /tmp/fresh --out /tmp/first_step.json   # a fresh build
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _time_controller(fmu: Path, h: float, repeat: int) -> tuple[float, float]:
    md = read_model_description(str(fmu))
    unzip = extract(str(fmu))
    firsts, laters = [], []
    try:
        for _ in range(repeat):
            f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName="c")
            f.instantiate()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.exitInitializationMode()
            t0 = time.perf_counter()
            f.doStep(0.0, h)
            firsts.append(time.perf_counter() - t0)
            steps = []
            for k in range(1, 201):
                t0 = time.perf_counter()
                f.doStep(k * h, h)
                steps.append(time.perf_counter() - t0)
            laters.append(float(np.median(steps)))
            f.terminate()
            f.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return min(firsts), min(laters)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--fmus", default=str(ROOT / "fmus"), help="the native pair to time (default: the committed fmus/)")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "first_step.json"))
    args = p.parse_args(argv)
    from builder.config import load_default
    from builder.fmi.build import build
    tmp = Path(tempfile.mkdtemp(prefix="smw_first_step_"))
    try:
        build(load_default(), tmp / "python", progress=lambda *_: None, backend="python")
        rows = []
        for backend, d in (("native", Path(args.fmus)), ("python", tmp / "python")):
            for h in (0.5e-3, 1e-3, 5e-3, 10e-3):
                first, later = _time_controller(d / "smartwing_controller.fmu", h, args.repeat)
                rows.append({"backend": backend, "h_s": h, "first_step_s": first, "later_step_s": later,
                             "design_s": first - later})
                print(f"{backend:7s} h = {h * 1e3:4g} ms: first doStep {first * 1e3:8.2f} ms, later "
                      f"{later * 1e6:7.1f} us, the design {(first - later) * 1e3:8.2f} ms", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "python": platform.python_version(),
                               "repeat": args.repeat, "rows": rows}, indent=1) + "\n")
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
