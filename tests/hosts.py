"""A small, independent fixed-step FMI 2.0 master over fmpy's high-level FMU2Slave API, for
the host tests: the four orderings of builder.config.ORDERINGS written out plainly (not the
project's builder.fmi.cosim), with optional wiring faults between the FMUs.

run(plant_fmu, ctrl_fmu, ordering, h, stop, ...) -> dict of arrays: t, roll_rate (plant),
health, innovation_ratio, V[i] (controller), the log (status, message) of both FMUs'
warnings and errors, and error / error_time: the first failed FMI call, where the run
stopped ("" / None: none; the arrays are NaN after it).

Faults: swap=(a, b) connects the plant's sensor a to the controller's input b and b to a;
freeze=(name, t_f) holds the controller's input `name` (or each of a tuple of names) at its value of t_f
from t_f on; actuator_lag=tau puts a first-order lag of time constant tau [s] between the
controller's V and the plant's V (the exact step of a co-simulation slave without feedthrough: its
output at t_k is its state, its input held over the step; placed in the ordering after the
controller, not in fmpy-ssp);
logging_on: the controller's debug logging (its info messages join the log); noise_seed drives the plant's noise inputs with the configured densities N / sqrt(2 h)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE, calloc, free


class FmiError(RuntimeError):
    pass


def _open(path, name, log, logging_on=False):
    md = read_model_description(str(path))
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda c, n, status, cat, msg: log.append((status, msg.decode()))
                                       if status or logging_on else None)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    # not fmpy.logging.addLoggerProxy: its one process-wide logger pointer would dangle
    fmu.instantiate(callbacks=cb, loggingOn=logging_on)
    fmu.setupExperiment(startTime=0.0)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return fmu, md, vr, unzip, cb


def run(plant_fmu, ctrl_fmu, ordering: str, h: float, stop: float, plant_parameters: dict | None = None,
        swap: tuple | None = None, freeze: tuple | None = None, noise_seed: int | None = None,
        noise_density: dict | None = None, logging_on: bool = False, actuator_lag: float | None = None) -> dict:
    log: list = []
    plant, pmd, pvr, pdir, pcb = _open(plant_fmu, "plant", log)
    ctrl, cmd, cvr, cdir, ccb = _open(ctrl_fmu, "controller", log, logging_on)
    try:
        links = [n for n in cvr if n in pvr and next(v for v in cmd.modelVariables if v.name == n).causality == "input"]
        volts = [n for n in cvr if n.startswith("V[")]
        src = list(links)                       # plant output feeding each controller input
        if swap:
            a, b = src.index(swap[0]), src.index(swap[1])
            src[a], src[b] = src[b], src[a]
        src_vr = [pvr[n] for n in src]
        dst_vr = [cvr[n] for n in links]
        vin_vr = [pvr[n] for n in volts]
        vout_vr = [cvr[n] for n in volts]
        noise = [n for n in pvr if n.startswith("noise_")]
        rng = np.random.default_rng(noise_seed) if noise_seed is not None else None
        std = np.array([noise_density[n[len("noise_"):]] for n in noise]) / np.sqrt(2 * h) if rng is not None else None
        ctrl.enterInitializationMode()
        plant.enterInitializationMode()
        if plant_parameters:
            plant.setReal([pvr[k] for k in plant_parameters], list(plant_parameters.values()))
        frozen = {}

        def feed(t):
            y = plant.getReal(src_vr)
            if freeze and t >= freeze[1] - 1e-12:
                for name in (freeze[0],) if isinstance(freeze[0], str) else freeze[0]:
                    i = links.index(name)
                    y[i] = frozen.setdefault(name, y[i])
            ctrl.setReal(dst_vr, y)

        act = {}
        decay = float(np.exp(-h / actuator_lag)) if actuator_lag else 0.0

        def volt():
            v = ctrl.getReal(vout_vr)
            if actuator_lag:                       # the lag's input now, its output (state) to the plant
                act.setdefault("a", list(v))
                act["u"] = v
                v = act["a"]
            plant.setReal(vin_vr, v)

        def act_step():
            if actuator_lag:
                act["a"] = [u + (a - u) * decay for a, u in zip(act["a"], act["u"])]

        def add_noise():
            if rng is not None:
                plant.setReal([pvr[n] for n in noise], list(rng.standard_normal(len(noise)) * std))
        add_noise()
        volt()
        feed(0.0)
        ctrl.exitInitializationMode()
        plant.exitInitializationMode()
        n = int(round(stop / h))
        out = {k: np.full(n + 1, np.nan) for k in ("t", "roll_rate", "health", "innovation_ratio",
                                                          "roll_rate_estimate")}
        for j in range(len(volts)):
            out[f"V[{j + 1}]"] = np.full(n + 1, np.nan)

        def record(k, t):
            out["t"][k] = t
            out["roll_rate"][k] = plant.getReal([pvr["roll_rate"]])[0]
            out["health"][k] = ctrl.getInteger([cvr["health"]])[0]
            if "innovation_ratio" in cvr:
                out["innovation_ratio"][k] = ctrl.getReal([cvr["innovation_ratio"]])[0]
                out["roll_rate_estimate"][k] = ctrl.getReal([cvr["roll_rate_estimate"]])[0]
            for j, v in enumerate(ctrl.getReal(vout_vr)):
                out[f"V[{j + 1}]"][k] = v
        ssp = {}

        def step(k, t):
            if ordering == "gauss-seidel":
                feed(t)
                ctrl.doStep(t, h)
                volt()
                add_noise()
                plant.doStep(t, h)
                act_step()
            elif ordering == "jacobi":
                v = ctrl.getReal(vout_vr)
                feed(t)
                if actuator_lag:
                    plant.setReal(vin_vr, act["a"])
                    act["u"] = v
                else:
                    plant.setReal(vin_vr, v)
                add_noise()
                ctrl.doStep(t, h)
                plant.doStep(t, h)
                act_step()
            elif ordering == "gauss-seidel-plant-first":
                add_noise()
                plant.doStep(t, h)
                feed(t + h)
                ctrl.doStep(t, h)
                if actuator_lag:                   # the lag steps after the controller, its output to the plant
                    act["u"] = ctrl.getReal(vout_vr)
                    act_step()
                    plant.setReal(vin_vr, act["a"])
                else:
                    volt()
            elif ordering == "fmpy-ssp":           # fmpy.ssp.simulate_ssp: every connector starts at 0;
                if actuator_lag:
                    raise ValueError("actuator_lag: not with fmpy-ssp")
                if k == 0:                         # each FMU sets its inputs, steps, reads its outputs,
                    ssp["y"] = [0.0] * len(src_vr)  # in the SSD's order; then the connections propagate
                    ssp["v"] = [0.0] * len(vin_vr)
                    ssp["y_in"], ssp["v_in"] = list(ssp["y"]), list(ssp["v"])
                plant.setReal(vin_vr, ssp["v_in"])
                add_noise()
                plant.doStep(t, h)
                y_out = plant.getReal(src_vr)
                ctrl.setReal(dst_vr, ssp["y_in"])
                ctrl.doStep(t, h)
                v_out = ctrl.getReal(vout_vr)
                ssp["y_in"], ssp["v_in"] = y_out, v_out
            elif ordering == "omsimulator":
                add_noise()
                ctrl.doStep(t, h)
                plant.doStep(t, h)
                act_step()
                volt()
                feed(t + h)
            else:
                raise ValueError(ordering)

        record(0, 0.0)
        error, error_time = "", None
        for k in range(n):
            t = k * h
            try:
                step(k, t)
            except Exception as exc:             # an FMI call failed: the run ends there
                error, error_time = f"{type(exc).__name__}: {exc}", t
                break
            record(k + 1, t + h)
        return {**out, "log": log, "error": error, "error_time": error_time}
    except Exception as exc:
        raise FmiError(f"{type(exc).__name__}: {exc}; log: {log[-3:]}") from None
    finally:
        for f, d in ((ctrl, cdir), (plant, pdir)):
            try:
                f.terminate()
                f.freeInstance()
            except Exception:
                pass
            shutil.rmtree(d, ignore_errors=True)


def initialised_controller(build_dir, name: str = "c") -> FMU2Slave:
    """The controller FMU of a build, instantiated (debug logging on), initialised and
    ready for its first doStep at t = 0 (the caller terminates and frees it)."""
    path = Path(build_dir) / "smartwing_controller.fmu"
    md = read_model_description(str(path))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    f.instantiate(loggingOn=True)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f


def noise_densities(build_dir) -> dict:
    """{sensor name: noise density} from a build's build_summary.json."""
    s = json.loads((Path(build_dir) / "build_summary.json").read_text())
    return {x["name"]: x["noise_density_per_sqrt_Hz"] for x in s["sensors"]}
