"""Fault injection in the co-simulation master: a test aid (validation/fault_injection.py,
tests/fmi/test_fault_injection.py), not a feature for flight runs.

An Injector wraps the raw calls of builder.fmi.cosim's stepping loop (``cosimulate(...,
injector=Injector(fault))``) and, from the fault's step on, corrupts what the master
passes between the FMUs; the FMUs themselves are not changed:

* a connection, plant to controller (a sensor value, V_held) or controller to plant (a
  voltage): ``freeze`` (the value of the fault's sample, held), ``constant`` (value),
  ``bias`` (+ value), ``gain`` (x value; -1 a sign flip), ``noise`` (+ white noise of std
  value, from a generator seeded with NOISE_FAULT_SEED: a sensor gone noisy);
* the plant's flight condition: ``plant_step`` sets the plant input target (``altitude``,
  ``mach``) to its start value + value from the fault's step on (held);
* the host's doStep of the controller at the fault's step: ``repeat_step`` (called twice
  with the same time), ``double_step`` (a step of 2 h), ``missed_step`` (not called).

A Kick (``Injector(fault, kick=Kick(...))``) disturbs the wing after the fault, as
flight does: the master adds value [V] to a voltage the controller set (target V[1])
over duration_s from at_s, so that the plant holds it and reports it in V_held.  The
filter takes V_held as the voltages held, so the kick is a known input to it (as a
commanded manoeuvre is): the roll and the modes respond, the filter predicts the
response, and a sensor that does not follow it shows.  Without one, a frozen or dead
sensor in a steady hold reads what the live sensor would (nothing to tell them apart).

It also records, after every doStep of the controller, its ``health``, ``dropped_sensors``
(where it has that output: the sensors its fault isolation dropped) and
``innovation_ratio`` (the arrays health, dropped and innovation, indexed by the doStep's step k,
t_k = k h) and the steps whose doStep the controller refused (fmi2Error).  A refused
doStep ends the run (CoSimulationError, as in a conformant host) unless carry_on: then
the injector hides the refusal from the loop and the run goes on, as a host that logs
fmi2Error and carries on (not conformant: FMI 2.0 allows no doStep after fmi2Error)
would.

Times are step indices (k_fault = round(at_s / h)), never compared as floats; the
orderings whose controller reads the plant's samples of t_k+1 in its doStep(t_k)
(gauss-seidel-plant-first, omsimulator) see a sensor fault one doStep earlier.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

CONNECTION_KINDS = ("freeze", "constant", "bias", "gain", "noise")
HOST_KINDS = ("repeat_step", "double_step", "missed_step")
FAULT_KINDS = CONNECTION_KINDS + ("plant_step",) + HOST_KINDS
NOISE_FAULT_SEED = 4
"""The seed of a ``noise`` fault's generator (a run with it is repeatable)."""
FMI_ERROR = 3
"""fmi2Error / fmi3Error: the status of a refused doStep."""


@dataclass(frozen=True)
class Fault:
    """kind: one of FAULT_KINDS (module docstring); at_s: the fault's time [s], on the step
    grid; target: the scalar it corrupts (a connected controller input such as
    sensor_acc_le_tip_r, a voltage V[1], a plant input altitude; none for the host kinds);
    value: the constant, the bias, the gain or the plant input's step from its start."""

    kind: str
    at_s: float
    target: str = ""
    value: float = 0.0

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"kind: {self.kind!r}; one of {list(FAULT_KINDS)}")
        if not (np.isfinite(self.at_s) and self.at_s > 0):
            raise ValueError(f"at_s: {self.at_s} s given, a finite time > 0 required")
        if self.kind not in HOST_KINDS and not self.target:
            raise ValueError(f"target: required for a {self.kind} fault (a controller input, a voltage or a plant "
                             "input)")
        if not np.isfinite(self.value):
            raise ValueError(f"value: {self.value} given, a finite number required")


@dataclass(frozen=True)
class Kick:
    """A disturbance after the fault (module docstring): value [V] added to the voltage
    target over the steps of [at_s, at_s + duration_s)."""

    at_s: float
    target: str = "V[1]"
    value: float = 0.0
    duration_s: float = 0.01

    def __post_init__(self):
        if not (np.isfinite(self.at_s) and self.at_s > 0):
            raise ValueError(f"at_s: {self.at_s} s given, a finite time > 0 required")
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s: {self.duration_s} s given, a finite time > 0 required")
        if not np.isfinite(self.value):
            raise ValueError(f"value: {self.value} given, a finite number required")


class Injector:
    """One fault in one run (module docstring), with an optional kick after it.  After the run: health (steps + 1,) int
    (-1 where no doStep reported), innovation (steps + 1,), refused: the steps k whose
    doStep(t_k) the controller refused, log_start: the number of controller messages
    logged before the fault's doStep, k_fault."""

    def __init__(self, fault: Fault, carry_on: bool = False, kick: Kick | None = None):
        self.fault, self.carry_on, self.kick = fault, carry_on, kick
        self.health = self.innovation = self.dropped = None
        self.refused: list[int] = []
        self.log_start = None
        self.k_fault = None
        self._h = None

    def wrap(self, ops, ctx):
        """The loop's raw calls (get_y, set_cin, get_v, set_v, ctrl_step, plant_step) with the
        fault and the health recording in them; ctx: builder.fmi.cosim.LoopContext."""
        get_y, set_cin, get_v, set_v, ctrl_step, plant_step = ops
        self._h = ctx.step_size
        self.k_fault = int(round(self.fault.at_s / ctx.step_size))
        if self.k_fault >= ctx.steps:
            raise ValueError(f"at_s: {self.fault.at_s} s given, a time before the run's end "
                             f"({ctx.steps * ctx.step_size:g} s) required")
        self.health = np.full(ctx.steps + 1, -1, dtype=int)
        self.dropped = np.full(ctx.steps + 1, -1, dtype=int)
        self.innovation = np.full(ctx.steps + 1, np.nan)
        kind = self.fault.kind
        if kind in CONNECTION_KINDS:
            set_cin, set_v = self._connection(set_cin, set_v, ctx)
        elif kind == "plant_step":
            plant_step = self._stepped_plant(plant_step, ctx)
        else:
            ctrl_step = self._host(ctrl_step, ctx)
        if self.kick is not None:
            set_v = self._kicked(set_v, ctx)
        return get_y, set_cin, get_v, set_v, self._watched(ctrl_step, ctx), plant_step

    def _k(self, t: float) -> int:
        return int(round(t / self._h))

    def _connection(self, set_cin, set_v, ctx):
        """(set_cin, set_v), the one that carries the target corrupted."""
        target = self.fault.target
        if target in ctx.inputs:
            return self._corrupted(set_cin, ctx.cin, ctx.inputs.index(target), ctx.ctrl), set_v
        if target in ctx.volts:
            return set_cin, self._corrupted(set_v, ctx.v, ctx.volts.index(target), ctx.plant)
        raise ValueError(f"target: {target!r} is neither a connected controller input {list(ctx.inputs)} nor a "
                         f"voltage {list(ctx.volts)}")

    def _corrupted(self, setter, buf: np.ndarray, i: int, receiver):
        """setter with buf[i] corrupted from the fault's step on (receiver.t: the time of the
        sample or of the step the value is set for)."""
        kind, value, held = self.fault.kind, self.fault.value, []
        rng = np.random.default_rng(NOISE_FAULT_SEED)

        def corrupted_set():
            if self._k(receiver.t) >= self.k_fault:
                if not held:
                    held.append(float(buf[i]))
                if kind == "noise":
                    buf[i] = buf[i] + value * rng.standard_normal()
                else:
                    buf[i] = {"freeze": held[0], "constant": value, "bias": buf[i] + value,
                              "gain": buf[i] * value}[kind]
            return setter()
        return corrupted_set

    def _kicked(self, set_v, ctx):
        """set_v with the kick added to its target over the kick's steps (before a voltage
        fault acts: a disconnected electrode stays at 0 V)."""
        kick = self.kick
        if kick.target not in ctx.volts:
            raise ValueError(f"kick target: {kick.target!r} is not a voltage {list(ctx.volts)}")
        i, k0 = ctx.volts.index(kick.target), self._k(kick.at_s)
        k1 = k0 + max(1, self._k(kick.duration_s))
        if k1 > ctx.steps:
            raise ValueError(f"kick at_s: {kick.at_s} s given, a kick that ends before the run's end "
                             f"({ctx.steps * ctx.step_size:g} s) required")
        buf, plant = ctx.v, ctx.plant

        def kicked_set():
            if k0 <= self._k(plant.t) < k1:
                buf[i] += kick.value
            return set_v()
        return kicked_set

    def _stepped_plant(self, plant_step, ctx):
        """plant_step with the plant input target set to start + value before the fault's step."""
        var = ctx.plant.vars.get(self.fault.target)
        if var is None or var.causality != "input" or var.start is None:
            inputs = [n for n, v in ctx.plant.vars.items() if v.causality == "input"]
            raise ValueError(f"target: {self.fault.target!r} is not a plant input with a start value ({inputs})")
        value = float(var.start) + self.fault.value

        def stepped(t):
            if self._k(t) == self.k_fault:
                ctx.plant.set_scalars({self.fault.target: value})
            return plant_step(t)
        return stepped

    def _host(self, ctrl_step, ctx):
        """ctrl_step as a faulty host makes it at the fault's step: the worst status of its calls."""
        twice = ctx.ctrl.stepper(2.0 * ctx.step_size) if self.fault.kind == "double_step" else None

        def host_step(t):
            if self._k(t) != self.k_fault:
                return ctrl_step(t)
            if self.fault.kind == "repeat_step":
                first = ctrl_step(t)
                return max(first, ctrl_step(t))
            if self.fault.kind == "double_step":
                return twice(t)
            return 0                                       # missed_step: no call
        return host_step

    def _watched(self, ctrl_step, ctx):
        """ctrl_step that records health, the innovation ratio and a refusal after each doStep."""
        ctrl = ctx.ctrl
        get_health = _integer_getter(ctrl, "health")
        get_dropped = _integer_getter(ctrl, "dropped_sensors")
        ratio = (ctypes.c_double * 1)()
        get_ratio = ctrl.reals(["innovation_ratio"], ratio)[0] if "innovation_ratio" in ctrl.vars else None

        def watched_step(t):
            k = self._k(t)
            if k == self.k_fault:
                self.log_start = len(ctrl.messages)
            status = ctrl_step(t)
            if get_health is not None:
                self.health[k] = get_health()
            if get_dropped is not None:
                self.dropped[k] = get_dropped()
            if get_ratio is not None and get_ratio() <= 1:
                self.innovation[k] = ratio[0]
            if status >= FMI_ERROR:
                self.refused.append(k)
                if self.carry_on:
                    return 0
            return status
        return watched_step


def _integer_getter(inst, name: str):
    """A call returning the Integer / Int32 output name of inst (None: it has none)."""
    if name not in inst.vars:
        return None
    vr = (ctypes.c_uint * 1)(inst.vars[name].valueReference)
    buf = (ctypes.c_int32 * 1)()
    comp = inst.fmu.component
    if inst.fmi == 3:
        fn = inst.fmu._functions.get("fmi3GetInt32") if hasattr(inst.fmu, "_functions") else None
        if fn is None:
            return lambda: int(inst.fmu.getInt32([vr[0]])[0])
        return lambda: (fn(comp, vr, 1, buf, 1), int(buf[0]))[1]
    fn = inst.fmu._functions.get("fmi2GetInteger") if hasattr(inst.fmu, "_functions") else None
    if fn is None:
        return lambda: int(inst.fmu.getInteger([vr[0]])[0])
    return lambda: (fn(comp, vr, 1, buf), int(buf[0]))[1]


def first_step(values: np.ndarray, k_from: int, predicate) -> int | None:
    """The first step k >= k_from where predicate(values[k]) holds (None: none)."""
    hits = np.flatnonzero(predicate(values[k_from:]))
    return int(k_from + hits[0]) if hits.size else None
