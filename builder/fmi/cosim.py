"""Co-simulation master for the plant and controller FMUs (fmpy FMU2Slave or FMU3Slave),
FMI 2.0 and 3.0 conformant, fixed communication step.

The orderings of real hosts (ORDERINGS; docs/fmu_usage.md, "Hosts and orderings"), one
macro step from t_k to t_k + h.  Gauss-Seidel (controller first, the default):

    y  = plant.getReal(outputs)            plant outputs at t_k (computed with V_held)
    controller.setReal(inputs, y)          the connected subset, zero-copy (shared buffer)
    controller.doStep(t_k, h)
    V  = controller.getReal(V)
    plant.setReal(V, V)
    plant.doStep(t_k, h)

or Jacobi (master="jacobi", as libcosim and fmpy's SSP runner do it): both FMUs step on
the outputs at t_k, so the voltages computed at t_k reach the plant one step later:

    y = plant.getReal(outputs); V = controller.getReal(V)
    controller.setReal(inputs, y); plant.setReal(V, V)
    controller.doStep(t_k, h); plant.doStep(t_k, h)

Gauss-Seidel plant first (master="gauss-seidel-plant-first"): the plant steps on the
voltages it holds, then the controller's doStep(t_k) reads the plant at t_k+1 and its
voltages are set before the plant's next step:

    plant.doStep(t_k, h); y = plant.getReal(outputs)
    controller.setReal(inputs, y); controller.doStep(t_k, h)
    plant.setReal(V, controller.getReal(V))

OMSimulator's (master="omsimulator"): both FMUs step, then the connections are propagated
one by one, the plant's V set from the controller before the plant's outputs are read:

    controller.doStep(t_k, h); plant.doStep(t_k, h)
    plant.setReal(V, controller.getReal(V)); controller.setReal(inputs, plant.getReal(outputs))

The first two hold a voltage computed from the samples at t_k from t_k on, the other two
from t_k+1 on: the two timing classes of builder.config.TIMING_CLASS, which the
controller tells apart by itself from the V_held the plant reports.

A diverging run is an error: the master stops at the first roll rate that is not finite
or exceeds DIVERGENCE_FACTOR times the command, or the first tip deflection beyond
DIVERGENCE_TIP_M (with the controller's voltages clipped, an unstable loop can keep the
roll rate bounded while the open-loop unstable modes grow), and raises
CoSimulationDiverged naming the time and the step.

Every instance sees set -> doStep -> get, never a get after a set without a step in
between.  Value references and value buffers are ctypes arrays made once; the loop
allocates nothing per step (results go into a preallocated array).  Every FMI call goes
through fmpy's status check; any failure terminates and frees both instances and raises
CoSimulationError naming the FMU, the call and the time.
"""

from __future__ import annotations

import ctypes
import shutil
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ORDERINGS
from ..errors import SmartwingError
from .cosim_fast import fast_loop
from .interface import CONTROLLER_FILE, PLANT_FILE


class CoSimulationError(SmartwingError, RuntimeError):
    """An FMI call failed during co-simulation (the message names FMU, call and time).
    Raised from the stepping loop, it carries .result (CoSimResult up to the failure)."""

    result = None


class CoSimulationDiverged(CoSimulationError):
    """The co-simulated roll rate left every bound (message: time and step size)."""

    def __init__(self, msg: str, time: float, step_size: float):
        super().__init__(msg)
        self.time, self.step_size = time, step_size


DIVERGENCE_FACTOR = 10.0
"""A run stops when |P| > DIVERGENCE_FACTOR |P_cmd| (or P is not finite)."""
DIVERGENCE_TIP_M = 1.0
"""... or when a tip deflection exceeds this [m]: a linear plate model has long left its
range of validity there (the default wing's semi-span is 0.3 m)."""


@dataclass(frozen=True)
class CoSimResult:
    """time (nt,) [s]; names (nv,) recorded signals; values (nt, nv) in the FMUs' units
    (plant outputs at t_k, then the voltages V[i] applied over [t_k, t_k + h));
    wall_s: wall-clock time of the stepping loop [s]; steps: macro steps;
    saturated_steps: steps whose voltage the controller clipped (-1: not reported);
    health: the controller's health output at the end (0 ok, 1 suspect, 2 failed; -1: not
    reported); controller_log: the controller's warnings and errors, one string each."""

    time: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    wall_s: float
    steps: int
    saturated_steps: int = -1
    health: int = -1
    controller_log: tuple = ()

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def write_csv(self, path) -> Path:
        path = Path(path)
        header = "time," + ",".join(self.names)
        np.savetxt(path, np.column_stack([self.time, self.values]), delimiter=",", header=header, comments="",
                   fmt="%.10g")
        return path


@dataclass(frozen=True)
class LoopContext:
    """What an injector (cosimulate's injector) sees of the loop: the two _Instances (their
    .t is the time of the call being made), the step and the number of steps; inputs: the
    controller's connected input scalars, in the order of the buffer cin that its set call
    sends (a view of the plant's outputs just read); volts: the voltage scalars, in the
    order of v, the buffer that the controller's get fills and the plant's set sends."""

    plant: "_Instance"
    ctrl: "_Instance"
    step_size: float
    steps: int
    inputs: tuple
    cin: np.ndarray
    volts: tuple
    v: np.ndarray


def _check_run(stop_time: float, step_size: float) -> None:
    if not (np.isfinite(step_size) and step_size > 0):
        raise ValueError(f"step_size: {step_size} s given, a finite number > 0 required")
    if not (np.isfinite(stop_time) and stop_time >= step_size):
        raise ValueError(f"stop_time: {stop_time} s given, a finite number >= step_size ({step_size} s) required")


class _Instance:
    """One FMU instance with fmpy (FMU2Slave or FMU3Slave, from the modelDescription's
    fmiVersion); every call goes through call() (one status check).

    Names: the master works with the variables of the FMU (FMI 2.0: scalars such as
    chi[1]; FMI 3.0: arrays such as chi) and records their scalar elements, which are
    named alike in both versions (chi[1] is element 1 of the FMI 3.0 array chi)."""

    def __init__(self, label: str, path: Path, instance_name: str):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave
        self.label, self.path = label, Path(path)
        if not self.path.is_file():
            raise CoSimulationError(f"{label} FMU not found: {self.path}")
        try:
            self.md = read_model_description(str(self.path))
            self.unzip = extract(str(self.path))
        except Exception as exc:          # zipfile.BadZipFile, a broken modelDescription.xml, ...
            raise CoSimulationError(f"{label} FMU {self.path} cannot be read ({type(exc).__name__}: {exc}); "
                                    "rebuild it with smartwing build") from None
        self.fmi = 3 if self.md.fmiVersion.startswith("3") else 2
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.length = {v.name: int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1
                       for v in self.md.modelVariables}
        self.is_array = {v.name: bool(v.dimensions) for v in self.md.modelVariables}
        cls = FMU3Slave if self.fmi == 3 else FMU2Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=self.unzip,
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.instantiated = False
        self.loaded = True                   # the FMU's shared library (dlopen by fmpy)
        self.t = 0.0
        self.messages: list[str] = []

    def call(self, name: str, *args):
        try:
            return getattr(self.fmu, name)(*args)
        except Exception as exc:   # fmpy's FMICallException, or a ctypes/loader failure
            raise CoSimulationError(f"{self.label} FMU ({self.path.name}): {name} failed at t = {self.t:.9g} s: "
                                    f"{exc}") from None

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def elements(self, name: str) -> list[str]:
        """The scalar names of a variable (chi -> chi[1], ..., chi[n]; a scalar: itself)."""
        return [f"{name}[{i + 1}]" for i in range(self.length[name])] if self.is_array[name] else [name]

    def variable_of(self, scalar: str) -> tuple[str, int]:
        """(variable, element index) of a scalar name."""
        if scalar in self.vars:
            return scalar, 0
        base, _, rest = scalar.partition("[")
        if base in self.vars and self.is_array[base] and rest.endswith("]") and rest[:-1].isdigit() and \
                1 <= int(rest[:-1]) <= self.length[base]:
            return base, int(rest[:-1]) - 1
        raise CoSimulationError(f"{self.label} FMU ({self.path.name}) has no variable {scalar}")

    def vrs(self, names) -> ctypes.Array:
        missing = [n for n in names if n not in self.vars]
        if missing:
            raise CoSimulationError(f"{self.label} FMU ({self.path.name}) has no variable(s) {missing}")
        return (ctypes.c_uint * len(names))(*[self.vars[n].valueReference for n in names])

    def _log(self, status: int, category: bytes, message: bytes) -> None:
        # warnings and errors are kept (CoSimResult.controller_log) and printed as fmpy does,
        # on stderr: stdout carries results (smartwing validate's one JSON line per case)
        if status >= 1:
            text = message.decode("utf-8", "replace") if message else ""
            self.messages.append(text)
            print(f"[{'WARNING' if status == 1 else 'ERROR'}] {text}", file=sys.stderr)

    def start(self):
        """Instantiate (with a logger that keeps the warnings and errors) and enter
        Initialization Mode at t = 0."""
        self.messages = []
        if self.fmi == 3:
            self.call("instantiate", False, False, False, False,
                      lambda env, status, category, message: self._log(status, category, message))
        else:
            from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                                   fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda comp, name, status, category, message:
                                               self._log(status, category, message))
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            # not fmpy.logging.addLoggerProxy: it keeps one process-wide pointer to the last
            # logger, which dangles once this instance is gone (a segfault in the next FMU
            # that logs through fmpy's default callbacks); the fixed arguments are read as
            # they are (our FMUs log preformatted messages)
            self._callbacks = cb                 # kept alive with the instance
            self.call("instantiate", False, cb)
        self.instantiated = True
        if self.fmi == 3:
            self.call("enterInitializationMode", None, 0.0)
        else:
            self.call("setupExperiment", None, 0.0)
            self.call("enterInitializationMode")

    def set_scalars(self, values: dict) -> None:
        """Set Float64/Real scalars by name (an FMI 3.0 array element: the whole array,
        its other elements at their start values)."""
        whole: dict[str, list[float]] = {}
        for scalar, value in values.items():
            name, k = self.variable_of(scalar)
            if name not in whole:
                start = self.vars[name].start
                whole[name] = [float(x) for x in str(start).split()] if start is not None else \
                    [0.0] * self.length[name]
            whole[name][k] = float(value)
        names = list(whole)
        flat = [x for n in names for x in whole[n]]
        self.call("setFloat64" if self.fmi == 3 else "setReal", list(self.vrs(names)), flat)

    def get_integer(self, name: str) -> int:
        return int(self.call("getInt32" if self.fmi == 3 else "getInteger", [self.vars[name].valueReference])[0])

    def reals(self, names: list[str], buf) -> tuple:
        """(get, set): calls of the raw Float64/Real get and set of the variables `names`
        on the ctypes buffer buf (their elements in order), returning the status."""
        vr, nvr, n = self.vrs(names), len(names), len(buf)
        comp = self.fmu.component
        if self.fmi == 3:
            g, s = _raw(self, "fmi3GetFloat64"), _raw(self, "fmi3SetFloat64")
            return (lambda: g(comp, vr, nvr, buf, n)), (lambda: s(comp, vr, nvr, buf, n))
        g, s = _raw(self, "fmi2GetReal"), _raw(self, "fmi2SetReal")
        return (lambda: g(comp, vr, nvr, buf)), (lambda: s(comp, vr, nvr, buf))

    def stepper(self, h: float):
        """do_step(t): the raw doStep over [t, t + h], returning the status."""
        comp = self.fmu.component
        if self.fmi == 3:
            d = _raw(self, "fmi3DoStep")
            flags = [ctypes.pointer(ctypes.c_bool(False)) for _ in range(3)]
            last = ctypes.pointer(ctypes.c_double(0.0))
            return lambda t: d(comp, t, h, True, flags[0], flags[1], flags[2], last)
        d = _raw(self, "fmi2DoStep")
        return lambda t: d(comp, t, h, 1)

    def call_name(self, what: str) -> str:
        return {"get": f"fmi{self.fmi}Get{'Float64' if self.fmi == 3 else 'Real'}",
                "set": f"fmi{self.fmi}Set{'Float64' if self.fmi == 3 else 'Real'}",
                "step": f"fmi{self.fmi}DoStep"}[what]

    def close(self):
        """Terminate and free the instance and unload the library, each once.  fmpy's
        freeInstance() unloads the library itself (fmi2FreeInstance / fmi3FreeInstance,
        then dlclose): a freeLibrary() after it would dlclose the handle again, whose
        link_map glibc has already freed (a use-after-free inside _dl_close that corrupts
        the heap once the block is reused: "corrupted double-linked list" at exit)."""
        try:
            if self.instantiated:
                try:
                    self.fmu.terminate()
                except Exception:
                    pass
                self.instantiated = self.loaded = False
                self.fmu.freeInstance()              # frees the instance and unloads the library
            elif self.loaded:                        # never instantiated (or instantiation failed)
                self.loaded = False
                self.fmu.freeLibrary()
        finally:
            shutil.rmtree(self.unzip, ignore_errors=True)


def cosimulate(fmu_dir, stop_time: float = 4.0, step_size: float = 1e-3, roll_rate_command: float | None = None,
               plant_parameters: dict | None = None, compensate_feedthrough: bool = True,
               record: tuple[str, ...] | None = None, master: str = "gauss-seidel",
               noise_seed: int | None = None, trajectory=None, injector=None,
               watch_divergence: bool = True) -> CoSimResult:
    """Co-simulate the plant and controller FMUs in fmu_dir (module docstring).

    roll_rate_command [rad/s] (None: the controller's start value, the design rate);
    plant_parameters: start values of plant parameters (e.g. {"chi_0[1]": 1e-5,
    "roll_rate_0": 1.5}); record: plant outputs to record (default all); master:
    "gauss-seidel" or "jacobi" (the ordering; the controller of a build is designed for
    one, build_summary.json "master"); noise_seed: drive the plant's noise inputs
    (noise_<sensor>) with white Gaussian samples of the configured densities N
    (build_summary.json "sensors"), standard deviation N / sqrt(2 h), one per step and
    sensor from numpy's default_rng(noise_seed) (the samples of t_k are on the plant's
    outputs at t_k); None: ideal sensors.  trajectory: a builder.fmi.trajectory.FlightPath
    driving the plant's inputs mach and altitude (the path at t_k set before the plant's
    step from t_k, held over it; at t = 0 in Initialization Mode); the result then has
    the columns mach and altitude (the values held over each step).  injector: a test aid
    (builder.fmi.faults.Injector): its wrap(ops, LoopContext) returns the loop's raw calls
    wrapped, to corrupt a connection or a doStep from a fault's step on; None: the calls as
    they are.  watch_divergence: False lifts the bounds of the roll rate and the tip
    deflection (a fault-injection run that measures the controller's own checks past the
    point where the master would stop; a roll rate that is not finite still stops it).
    A run that diverges
    raises CoSimulationDiverged, one whose FMI call fails CoSimulationError, each with
    .result: the run up to the last complete sample."""
    if master not in ORDERINGS:
        raise ValueError(f"master: {master!r}; one of {list(ORDERINGS)}")
    _check_run(stop_time, step_size)
    fmu_dir = Path(fmu_dir)
    steps = int(round(stop_time / step_size))
    plant = ctrl = None
    try:
        plant = _Instance("plant", fmu_dir / PLANT_FILE, "plant")
        ctrl = _Instance("controller", fmu_dir / CONTROLLER_FILE, "controller")
        if plant.fmi != ctrl.fmi:
            raise CoSimulationError(f"{PLANT_FILE} is FMI {plant.fmi}.0 and {CONTROLLER_FILE} FMI {ctrl.fmi}.0: "
                                    "rebuild the pair with smartwing build")
        check_pair(fmu_dir, {"plant": plant.md.guid, "controller": ctrl.md.guid})
        # variables (FMI 2.0 scalars, FMI 3.0 arrays), linked by name
        linked = [n for n in ctrl.names("input") if n in plant.vars]          # fed by the plant
        volt = [n for n in ctrl.names("output") if n in plant.vars and plant.vars[n].causality == "input"]
        outs = plant.names("output")
        rec = list(record) if record is not None else [e for n in outs for e in plant.elements(n)]
        # One buffer of plant outputs: the controller's linked inputs are read straight from
        # its front; then the variables of the recorded and the watched scalars.
        watched = ["roll_rate"] + [n for n in ("tip_w_le", "tip_w_te") if n in plant.vars]
        order = list(linked)
        for scalar in rec + watched:
            name = plant.variable_of(scalar)[0]
            if name not in order:
                order.append(name)
        scalars = [e for n in order for e in plant.elements(n)]
        ip = scalars.index("roll_rate")
        itip = [scalars.index(n) for n in watched[1:]]
        n_link = sum(plant.length[n] for n in linked)
        y_buf = (ctypes.c_double * len(scalars))()
        cin_buf = (ctypes.c_double * n_link).from_buffer(y_buf)               # the front of y_buf, no copy
        volt_scalars = [e for n in volt for e in ctrl.elements(n)]
        v_buf = (ctypes.c_double * len(volt_scalars))()
        y_np = np.ctypeslib.as_array(y_buf)
        v_np = np.ctypeslib.as_array(v_buf)
        rec_ix = np.array([scalars.index(n) for n in rec], dtype=int)
        data = np.empty((steps + 1, len(rec) + len(volt_scalars)))
        noise = noise_names = None
        if noise_seed is not None:
            noise_names, std = _noise_levels(fmu_dir, plant, step_size)
            noise = np.random.default_rng(noise_seed).standard_normal((steps + 1, len(std))) * std
        flight = _flight_samples(fmu_dir, plant, trajectory, steps, step_size) if trajectory is not None else None
        for inst in (plant, ctrl):
            inst.start()
        if plant_parameters:
            plant.set_scalars(plant_parameters)
        flight_ops = None
        if flight is not None:
            plant.set_scalars({"mach": flight[0, 0], "altitude": flight[0, 1]})
            f_buf = (ctypes.c_double * 2)()
            flight_ops = (plant.reals(["mach", "altitude"], f_buf)[1], np.ctypeslib.as_array(f_buf), flight)
        noise_ops = None
        if noise is not None:
            plant.set_scalars(dict(zip(noise_names, noise[0])))
            n_buf = (ctypes.c_double * len(noise_names))()
            noise_ops = (plant.reals(noise_names, n_buf)[1], np.ctypeslib.as_array(n_buf), noise)
        if roll_rate_command is not None:
            ctrl.set_scalars({"roll_rate_command": float(roll_rate_command)})
            command = float(roll_rate_command)
        else:
            command = float(ctrl.vars["roll_rate_command"].start)
        bound = DIVERGENCE_FACTOR * max(abs(command), 1e-3) if watch_divergence else np.finfo(float).max
        if not watch_divergence:
            itip = []
        ctrl.call("setBoolean", [ctrl.vars["compensate_feedthrough"].valueReference], [bool(compensate_feedthrough)])
        for inst in (plant, ctrl):
            inst.call("exitInitializationMode")
        ops = (plant.reals(order, y_buf)[0], ctrl.reals(linked, cin_buf)[1], ctrl.reals(volt, v_buf)[0],
               plant.reals(volt, v_buf)[1], ctrl.stepper(step_size), plant.stepper(step_size))
        if injector is not None:
            ops = injector.wrap(ops, LoopContext(plant, ctrl, step_size, steps, tuple(
                e for n in linked for e in plant.elements(n)), np.ctypeslib.as_array(cin_buf), tuple(volt_scalars),
                v_np))
        fast = injector is None and plant.fmi == 2
        if fast:     # every step's outputs and voltages in place: rows of Y and V, reordered once at the end
            Y, V = np.empty((steps + 1, len(scalars))), np.empty((steps + 1, len(volt_scalars)))
            vrs = (plant.vrs(order), ctrl.vrs(linked), ctrl.vrs(volt), plant.vrs(volt))
        t0 = _time.perf_counter()
        try:
            if fast:
                try:
                    fast_loop(steps, step_size, plant, ctrl, vrs, n_link, Y, V, ip, bound, itip, master, noise_ops,
                              flight_ops, check=_check, watch=_watch, tip_bound=DIVERGENCE_TIP_M)
                finally:
                    np.take(Y, rec_ix, axis=1, out=data[:, :len(rec)])
                    data[:, len(rec):] = V
            else:
                _loop(steps, step_size, plant, ctrl, ops, y_buf, y_np, v_np, rec_ix, data, len(rec), ip, bound, itip,
                      master, noise_ops, flight_ops)
        except CoSimulationError as exc:
            # the run up to the failure: data[:k] are complete (k: the step that failed)
            k = int(round((exc.time if isinstance(exc, CoSimulationDiverged) else plant.t) / step_size))
            exc.result = _result(np.arange(k) * step_size, tuple(rec) + tuple(volt_scalars), data[:k], flight,
                                 _time.perf_counter() - t0, k, -1, -1, tuple(ctrl.messages))
            raise
        except Exception as exc:
            raise CoSimulationError(f"co-simulation failed at t = {plant.t:.9g} s: {exc}") from None
        wall = _time.perf_counter() - t0
        nsat = ctrl.get_integer("saturated_steps") if "saturated_steps" in ctrl.vars else -1
        health = ctrl.get_integer("health") if "health" in ctrl.vars else -1
        return _result(np.arange(steps + 1) * step_size, tuple(rec) + tuple(volt_scalars), data, flight, wall, steps,
                       nsat, health, tuple(ctrl.messages))
    finally:
        for inst in (ctrl, plant):
            if inst is not None:
                inst.close()


def _result(time, names, data, flight, wall, steps, *rest) -> CoSimResult:
    if flight is not None:                     # the condition held over each step
        names, data = names + ("mach", "altitude"), np.column_stack([data, flight[:len(time)]])
    return CoSimResult(time, names, data, wall, steps, *rest)


def _flight_samples(fmu_dir: Path, plant: "_Instance", path, steps: int, h: float) -> np.ndarray:
    """(steps + 1, 2) Mach and altitude [m] of the path at t_k, checked against the plant
    FMU: it must have the inputs mach and altitude, and the path must stay inside the
    envelope that build_summary.json records (the plant refuses a step outside it)."""
    import json
    missing = [n for n in ("mach", "altitude") if n not in plant.vars or plant.vars[n].causality != "input"]
    if missing:
        raise CoSimulationError(f"trajectory: the plant FMU in {fmu_dir} has no input {missing[0]} (built from a "
                                "case without [envelope]); rebuild it with an [envelope] section")
    summary = Path(fmu_dir) / "build_summary.json"
    env = json.loads(summary.read_text()).get("envelope") if summary.is_file() else None
    if env:
        path.check_envelope(env["mach"], env["altitude_m"])
    mach, alt = path.at(np.arange(steps + 1) * h)
    return np.column_stack([mach, alt])


def _watch(y_buf, ip: int, itip: list, t: float, h: float, bound: float) -> None:
    """Raise CoSimulationDiverged when the roll rate or a tip deflection is out of bounds."""
    P = y_buf[ip]
    if not -bound <= P <= bound:                 # also catches NaN
        raise CoSimulationDiverged(f"the co-simulation diverged at t = {t:.9g} s with a step of {h:g} s: roll rate "
                                   f"{P:.6g} rad/s (bound {bound:g} rad/s = {DIVERGENCE_FACTOR:g} x the command)",
                                   t, h)
    for i in itip:
        w = y_buf[i]
        if not -DIVERGENCE_TIP_M <= w <= DIVERGENCE_TIP_M:
            raise CoSimulationDiverged(f"the co-simulation diverged at t = {t:.9g} s with a step of {h:g} s: tip "
                                       f"deflection {w:.6g} m (bound {DIVERGENCE_TIP_M:g} m)", t, h)


def _noise_levels(fmu_dir: Path, plant: _Instance, h: float) -> tuple[list[str], np.ndarray]:
    """(noise input names, standard deviations at step h) from build_summary.json."""
    import json
    summary = Path(fmu_dir) / "build_summary.json"
    try:
        sensors = json.loads(summary.read_text()).get("sensors") or []
    except (OSError, ValueError) as exc:
        raise CoSimulationError(f"noise_seed: {summary} cannot be read ({exc}); it lists the sensors' noise") from None
    names = [s["noise_input"] for s in sensors if s["noise_input"] in plant.vars]
    if not names:
        raise CoSimulationError(f"noise_seed: the plant FMU in {fmu_dir} has no sensor noise inputs "
                                "(built before sensors, or with none)")
    std = np.array([s["noise_density_per_sqrt_Hz"] for s in sensors if s["noise_input"] in plant.vars]) / \
        np.sqrt(2.0 * h)
    return names, std


def _loop(steps, step_size, plant, ctrl, ops, y_buf, y_np, v_np, rec_ix, data, n_rec, ip, bound, itip, ordering,
          noise_ops=None, flight_ops=None):
    """The stepping loop of one ordering (module docstring); ops: the raw calls (get_y,
    set_cin, get_v, set_v, ctrl_step, plant_step) of _Instance.reals/stepper; noise_ops:
    (set_noise, its buffer, samples (steps + 1, ns)) or None: the samples of t_k+1 go to
    the plant before its step k, so that its outputs at t_k+1 carry them; flight_ops:
    (set_flight, its buffer, samples (steps + 1, 2)) or None: the condition of t_k goes to
    the plant before its step k (held over it).  data[k]: the
    plant's outputs at t_k, then the voltages the plant held over step k.  Locals only,
    nothing allocated per step."""
    get_y, set_cin, get_v, set_v, ctrl_step, plant_step = ops
    n_get, n_set, n_step = (plant.call_name(w) for w in ("get", "set", "step"))

    def record(k, t):
        _check(get_y(), plant, n_get)
        _watch(y_buf, ip, itip, t, step_size, bound)
        np.take(y_np, rec_ix, out=data[k, :n_rec])

    def step_plant(k, t):
        if noise_ops is not None:
            noise_ops[1][:] = noise_ops[2][k + 1]
            _check(noise_ops[0](), plant, n_set)
        if flight_ops is not None:
            flight_ops[1][:] = flight_ops[2][k]
            _check(flight_ops[0](), plant, n_set)
        data[k, n_rec:] = v_np                 # the voltages set on the plant: held over step k
        _check(plant_step(t), plant, n_step)

    if ordering in ("gauss-seidel-plant-first", "omsimulator"):
        record(0, 0.0)                         # initialisation propagates every connection once
        _check(get_v(), ctrl, n_get)
        _check(set_v(), plant, n_set)
        _check(set_cin(), ctrl, n_set)
    for k in range(steps):
        t = k * step_size
        plant.t = ctrl.t = t
        if ordering == "gauss-seidel":         # controller first: its new voltages reach the plant now
            record(k, t)
            _check(set_cin(), ctrl, n_set)
            _check(ctrl_step(t), ctrl, n_step)
            _check(get_v(), ctrl, n_get)
            _check(set_v(), plant, n_set)
            step_plant(k, t)
        elif ordering == "jacobi":             # every output first, then every input, then the steps
            record(k, t)
            _check(get_v(), ctrl, n_get)
            _check(set_cin(), ctrl, n_set)
            _check(set_v(), plant, n_set)
            _check(ctrl_step(t), ctrl, n_step)
            step_plant(k, t)
        elif ordering == "gauss-seidel-plant-first":   # the plant steps on the voltages it has
            step_plant(k, t)
            plant.t = ctrl.t = t + step_size
            record(k + 1, t + step_size)
            _check(set_cin(), ctrl, n_set)     # the controller's doStep(t_k) sees the plant at t_k+1
            _check(ctrl_step(t), ctrl, n_step)
            _check(get_v(), ctrl, n_get)
            _check(set_v(), plant, n_set)
        else:                                  # OMSimulator: step both, then connection by connection
            _check(ctrl_step(t), ctrl, n_step)
            step_plant(k, t)
            plant.t = ctrl.t = t + step_size
            _check(get_v(), ctrl, n_get)       # controller -> plant first: V set before the outputs are read
            _check(set_v(), plant, n_set)
            record(k + 1, t + step_size)
            _check(set_cin(), ctrl, n_set)
    if ordering in ("gauss-seidel", "jacobi"):
        plant.t = ctrl.t = steps * step_size
        record(steps, steps * step_size)
    data[steps, n_rec:] = np.nan


def check_pair(fmu_dir: Path, guids: dict) -> None:
    """The two FMUs must be the pair that fmu_dir's build_summary.json records (a build
    writes the three together): otherwise name the file that does not belong."""
    summary = Path(fmu_dir) / "build_summary.json"
    if not summary.is_file():
        return
    import json
    try:
        recorded = json.loads(summary.read_text()).get("guid", {})
    except (OSError, ValueError) as exc:
        raise CoSimulationError(f"{summary} cannot be read ({exc}); rebuild with smartwing build") from None
    bad = [k for k in ("plant", "controller") if k in recorded and recorded[k] != guids[k]]
    if not bad:
        return
    files = {"plant": PLANT_FILE, "controller": CONTROLLER_FILE}
    if len(bad) == 2:
        raise CoSimulationError(f"{summary.name} is stale: neither {PLANT_FILE} nor {CONTROLLER_FILE} is the pair it "
                                f"records; rebuild with smartwing build")
    good = "controller" if bad[0] == "plant" else "plant"
    raise CoSimulationError(f"{files[bad[0]]} is stale: its GUID {guids[bad[0]]} is not the {recorded[bad[0]]} that "
                            f"{summary.name} records with {files[good]}; rebuild with smartwing build")


def _raw(inst: _Instance, name: str):
    """The C function itself (fmpy keeps the typed ctypes pointers in FMU2Slave._functions
    and FMU3Slave._functions),
    so that the loop pays no wrapper overhead; its status is checked by _check."""
    fn = getattr(inst.fmu, "_functions", {}).get(name)
    if fn is None:       # another fmpy layout: its wrappers raise on error, caught in cosimulate
        fn = getattr(inst.fmu, name)
    return fn


def _check(status: int, inst: _Instance, call: str) -> None:
    # fmpy's wrappers already raise on Error/Fatal (FMICallException); a direct call of the
    # raw function pointer returns the status, checked here in one place (fmi2Status and
    # fmi3Status share the codes).
    if status > 1:
        label = {2: "Discard", 3: "Error", 4: "Fatal"}.get(status)
        label = f"fmi{inst.fmi}{label}" if label else f"status {status}"
        raise CoSimulationError(f"{inst.label} FMU ({inst.path.name}): {call} returned {label} at "
                                f"t = {inst.t:.9g} s")


# ----------------------------------------------------------------------------------
# The default runs and their plots (paper Figs 13-17)
# ----------------------------------------------------------------------------------

MODE_AMPLITUDE = 1e-5
"""Initial chi_1 = chi_2 of the mode-decay run [kg^0.5 m] (about 80 um of tip deflection)."""


def default_runs(fmu_dir, stop_time: float, step_size: float,
                 roll_rate: float | None = None, master: str = "gauss-seidel",
                 noise_seed: int | None = None) -> dict[str, CoSimResult]:
    """'roll': the manoeuvre from rest (P(0) = 0, command P_d); 'modes': from the trimmed
    roll (roll_rate [rad/s], the design rate; None: the roll run's final rate), an initial
    disturbance of the first and second modal coordinates.  noise_seed: both runs with the
    configured sensor noise (cosimulate; the mode run with seed + 1)."""
    roll = cosimulate(fmu_dir, stop_time, step_size, master=master, noise_seed=noise_seed)
    rate0 = roll_rate if roll_rate is not None else float(roll["roll_rate"][-1])
    modes = cosimulate(fmu_dir, min(stop_time, 1.5), step_size, master=master,
                       plant_parameters={"roll_rate_0": rate0, "chi_0[1]": MODE_AMPLITUDE,
                                         "chi_0[2]": MODE_AMPLITUDE},
                       noise_seed=None if noise_seed is None else noise_seed + 1)
    return {"roll": roll, "modes": modes}


def plot_runs(runs: dict[str, CoSimResult], out_dir, title: str = "") -> list[Path]:
    """PNGs of the paper's Figs 13-17: roll angle, roll rate, electrode voltages (roll run)
    and modal coordinates 1 and 2 (mode-decay run)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r, m = runs["roll"], runs["modes"]
    volts = [n for n in r.names if n.startswith("V[")]
    figs = [("fig13_roll_angle", r, ["roll_angle"], "roll angle [rad]"),
            ("fig14_roll_rate", r, ["roll_rate"], "roll rate [rad/s]"),
            ("fig15_voltage", r, volts, "electrode voltage [V]"),
            ("fig16_mode1", m, ["chi[1]"], "modal coordinate chi_1 [kg^0.5 m]"),
            ("fig17_mode2", m, ["chi[2]"], "modal coordinate chi_2 [kg^0.5 m]")]
    paths = []
    for name, res, sigs, ylabel in figs:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        for s in sigs:
            ax.plot(res.time, res[s], label=s)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{title} {name.split('_', 1)[1].replace('_', ' ')}".strip())
        if len(sigs) > 1:
            ax.legend()
        fig.tight_layout()
        paths.append(out / f"{name}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


# ----------------------------------------------------------------------------------
# The same pair in libcosim (DNV's C++ co-simulation engine), from the SSP
# ----------------------------------------------------------------------------------

def cosimulate_libcosim(ssp_path, stop_time: float, step_size: float, record: tuple[str, ...] = ("roll_rate",),
                        plant_parameters: dict | None = None) -> CoSimResult:
    """Load the SSP in libcosim (``pip install libcosimpy``; part of the [test] extra) and
    run it with a fixed step: libcosim's own master (it exchanges the values of all FMUs
    at the communication points, Jacobi-style), nothing of ours in between.

    record: plant outputs to record after each step (rows at t = h, 2h, ..., stop_time;
    libcosim initialises inside its first step, so t = 0 is not observable);
    plant_parameters: initial values of plant parameters, as in cosimulate."""
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError as exc:
        raise CoSimulationError(f"libcosim runs need libcosimpy (pip install libcosimpy): {exc}") from None
    _check_run(stop_time, step_size)
    log_output_level(CosimLogLevel.WARNING)
    ssp_path = Path(ssp_path)
    if not ssp_path.is_file():
        raise CoSimulationError(f"SSP file not found: {ssp_path}")
    ex = CosimExecution.from_ssp_file(str(ssp_path), step_size=int(round(step_size * 1e9)))
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    if "plant" not in index:
        raise CoSimulationError(f"{ssp_path.name}: no component named 'plant' (components: {sorted(index)})")
    plant = index["plant"]
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    missing = [n for n in list(record) + list(plant_parameters or {}) if n not in refs]
    if missing:
        raise CoSimulationError(f"{ssp_path.name}: the plant has no variable(s) {missing}")
    for name, value in (plant_parameters or {}).items():
        if not ex.real_initial_value(plant, refs[name], float(value)):
            raise CoSimulationError(f"libcosim refused the initial value {name} = {value}")
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    vr = [refs[n] for n in record]
    steps = int(round(stop_time / step_size))
    data = np.empty((steps, len(record)))
    t0 = _time.perf_counter()
    for k in range(steps):
        if not ex.step(1):
            raise CoSimulationError(f"libcosim step {k + 1} (t = {k * step_size:.9g} s) failed")
        data[k] = observer.last_real_values(plant, vr)
    wall = _time.perf_counter() - t0
    return CoSimResult(np.arange(1, steps + 1) * step_size, tuple(record), data, wall, steps)
