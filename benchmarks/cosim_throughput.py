"""Co-simulation throughput of the default wing: the native FMI 2.0 pair (fmus/) against
the pythonfmu pair and the native FMI 3.0 pair (both built from the same case into a
temporary folder), in the same run.

* macro steps per second of the coupled run through our fmpy master (builder.fmi.cosim,
  1 ms communication step, 4 s = 4000 steps), median of REPEATS runs, for the three
  pairs (FMI 3.0: FMU3Slave, array variables);
* microseconds per FMI call, per FMU and backend: fmi2DoStep, the batched fmi2GetReal of
  all outputs and the batched fmi2SetReal of all inputs, called through fmpy's raw ctypes
  functions with preallocated buffers (as the master does), median over CALLS calls;
  and the ctypes floor: the same fmi2GetReal function pointer with nvr = 0 on the native
  FMU (argument marshalling and the call, no work);
* macro steps per second of the native pair in libcosim (from the SSP, simulate_until,
  its own master, no Python per step).

    python benchmarks/cosim_throughput.py        # writes benchmarks/results/cosim.json
    python benchmarks/cosim_throughput.py --fmus /tmp/fresh --out /tmp/cosim.json   # a fresh build

Goal (issue "Native FMUs"): the native pair at >= 3x the macro steps per second of the
pythonfmu pair through our master.
"""

from __future__ import annotations

import ctypes
import json
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from builder import config  # noqa: E402
from builder.fmi.cosim import cosimulate  # noqa: E402
from builder.fmi.build import build  # noqa: E402
from builder.fmi.interface import CONTROLLER_FILE, PLANT_FILE, SSP_FILE  # noqa: E402

FMUS = HERE.parent / "fmus"
REPEATS = 9
CALLS = 20000
GOAL_RATIO = 3.0


def _median_us(fn, calls=CALLS) -> float:
    for _ in range(1000):
        fn()
    samples = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(calls // 5):
            fn()
        samples.append((time.perf_counter() - t0) / (calls // 5) * 1e6)
    return round(statistics.median(samples), 3)


def per_call(fmu_path: Path, floor: bool = False) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu_path))
    unzip = extract(str(fmu_path))
    try:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        ins = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        start = [float(v.start) for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        o_vr, o_buf = (ctypes.c_uint * len(outs))(*outs), (ctypes.c_double * len(outs))()
        i_vr, i_buf = (ctypes.c_uint * len(ins))(*ins), (ctypes.c_double * len(ins))(*start)
        f = fmu._functions
        get, set_, step, c = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"], fmu.component
        h = 1e-3
        t = [0.0]

        def do_step():
            step(c, t[0], h, 1)
            t[0] += h
        res = {"doStep_us": _median_us(do_step),
               "getReal_all_outputs_us": _median_us(lambda: get(c, o_vr, len(outs), o_buf)),
               "setReal_all_inputs_us": _median_us(lambda: set_(c, i_vr, len(ins), i_buf)),
               "n_outputs": len(outs), "n_inputs": len(ins)}
        if floor:
            res["ctypes_floor_us"] = _median_us(lambda: get(c, o_vr, 0, o_buf))
        fmu.terminate()
        fmu.freeInstance()
        return res
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def _stats(rates: list) -> dict:
    return {"median": round(statistics.median(rates)), "min": round(min(rates)), "max": round(max(rates)),
            "runs": len(rates), "steps_per_run": 4000, "step_size_s": 1e-3}


def pair_rates(dirs: dict) -> dict:
    """Macro steps per second of each pair, the runs interleaved (A B A B ...) so that
    both pairs see the same load of a shared machine; the ratio is the median of the
    per-round ratios."""
    rates: dict[str, list] = {k: [] for k in dirs}
    for _ in range(REPEATS):
        for k, d in dirs.items():
            r = cosimulate(d, 4.0, 1e-3)
            rates[k].append(r.steps / r.wall_s)
    out = {k: _stats(v) for k, v in rates.items()}
    out["ratio_per_round"] = [round(a / b, 2) for a, b in zip(rates["native"], rates["python"])]
    return out


def libcosim_rate(ssp: Path) -> dict:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.WARNING)
    rates = []
    for _ in range(REPEATS):
        ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(1e6))
        t0 = time.perf_counter()
        ex.simulate_until(int(4e9))
        rates.append(4000 / (time.perf_counter() - t0))
    return _stats(rates)


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fmus", default=str(FMUS), help="the native FMI 2.0 pair (default: the committed fmus/)")
    p.add_argument("--out", default=str(HERE / "results" / "cosim.json"))
    args = p.parse_args(argv)
    fmus = Path(args.fmus)
    with tempfile.TemporaryDirectory(prefix="smartwing_bench_") as tmp:
        py_dir, fmi3_dir = Path(tmp) / "python", Path(tmp) / "fmi3"
        build(config.load_default(), py_dir, progress=lambda *_: None, backend="python")
        build(config.load_default({"fmu.fmi_version": 3}), fmi3_dir, progress=lambda *_: None, backend="native")
        pairs = pair_rates({"native": fmus, "python": py_dir, "native_fmi3": fmi3_dir})
        calls = {"native": {"plant": per_call(fmus / PLANT_FILE, floor=True),
                            "controller": per_call(fmus / CONTROLLER_FILE)},
                 "python": {"plant": per_call(py_dir / PLANT_FILE), "controller": per_call(py_dir / CONTROLLER_FILE)}}
    ratio = statistics.median(pairs["ratio_per_round"])
    out = {"machine": platform.platform(), "python": platform.python_version(),
           "command": "python benchmarks/cosim_throughput.py",
           "macro_steps_per_s": {"native_fmpy_master": pairs["native"], "python_fmpy_master": pairs["python"],
                                 "native_fmi3_fmpy_master": pairs["native_fmi3"],
                                 "native_libcosim": libcosim_rate(fmus / SSP_FILE)},
           "native_over_python_per_round": pairs["ratio_per_round"],
           "native_over_python": round(ratio, 2), "goal_ratio": GOAL_RATIO, "goal_met": ratio >= GOAL_RATIO,
           "per_call_us": calls}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
