"""Co-simulation throughput of the default FMUs (fmus/), and the cost of each FMI call.

* macro steps per second of the coupled plant + controller run (builder.cosim, 1 ms
  communication step, 4 s = 4000 steps), median of REPEATS runs;
* microseconds per call, per FMU: fmi2DoStep, the batched fmi2GetReal of all outputs and
  the batched fmi2SetReal of all inputs, called through fmpy's raw ctypes functions with
  preallocated buffers (as the master does), median over CALLS calls after a warm-up.

    python benchmarks/cosim_throughput.py        # writes benchmarks/results/cosim.json

Goal (issue 5): at least 20,000 macro steps per second.
"""

from __future__ import annotations

import ctypes
import json
import platform
import shutil
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from builder.cosim import cosimulate  # noqa: E402
from builder.export import CONTROLLER_FILE, PLANT_FILE  # noqa: E402

FMUS = HERE.parent / "fmus"
REPEATS = 7
CALLS = 20000
GOAL = 20000.0


def per_call(fmu_file: str) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(FMUS / fmu_file))
    unzip = extract(str(FMUS / fmu_file))
    try:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
        ins = [v.valueReference for v in md.modelVariables if v.causality == "input"
               and v.type == "Real"]
        start = [float(v.start) for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        o_vr, o_buf = (ctypes.c_uint * len(outs))(*outs), (ctypes.c_double * len(outs))()
        i_vr, i_buf = (ctypes.c_uint * len(ins))(*ins), (ctypes.c_double * len(ins))(*start)
        f = fmu._functions
        get, set_, step, c = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"], fmu.component
        h = 1e-3
        res = {}
        t = [0.0]

        def do_step():
            step(c, t[0], h, 1)
            t[0] += h
        for label, fn in (("doStep", do_step), ("getReal_all_outputs", lambda: get(c, o_vr, len(outs), o_buf)),
                          ("setReal_all_inputs", lambda: set_(c, i_vr, len(ins), i_buf))):
            for _ in range(1000):
                fn()
            samples = []
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(CALLS // 5):
                    fn()
                samples.append((time.perf_counter() - t0) / (CALLS // 5) * 1e6)
            res[label + "_us"] = round(statistics.median(samples), 2)
        res["n_outputs"], res["n_inputs"] = len(outs), len(ins)
        fmu.terminate()
        fmu.freeInstance()
        return res
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def main() -> int:
    rates = []
    for _ in range(REPEATS):
        r = cosimulate(FMUS, 4.0, 1e-3)
        rates.append(r.steps / r.wall_s)
    out = {"machine": platform.platform(), "python": platform.python_version(),
           "macro_steps_per_s": {"median": round(statistics.median(rates)), "min": round(min(rates)),
                                 "max": round(max(rates)), "runs": REPEATS, "steps_per_run": 4000,
                                 "step_size_s": 1e-3},
           "goal_macro_steps_per_s": GOAL,
           "plant": per_call(PLANT_FILE), "controller": per_call(CONTROLLER_FILE)}
    out["goal_met"] = out["macro_steps_per_s"]["median"] >= GOAL
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "cosim.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
