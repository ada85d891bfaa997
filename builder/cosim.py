"""Co-simulation master for the plant and controller FMUs (fmpy FMU2Slave), FMI 2.0
conformant, fixed communication step.

One macro step from t_k to t_k + h, Gauss-Seidel (controller first, the default):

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
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import MASTERS
from .errors import SmartwingError
from .export import CONTROLLER_FILE, PLANT_FILE


class CoSimulationError(SmartwingError, RuntimeError):
    """An FMI call failed during co-simulation (the message names FMU, call and time)."""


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
    saturated_steps: steps whose voltage the controller clipped (-1: not reported)."""

    time: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    wall_s: float
    steps: int
    saturated_steps: int = -1

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def write_csv(self, path) -> Path:
        path = Path(path)
        header = "time," + ",".join(self.names)
        np.savetxt(path, np.column_stack([self.time, self.values]), delimiter=",", header=header, comments="",
                   fmt="%.10g")
        return path


def _check_run(stop_time: float, step_size: float) -> None:
    if not (np.isfinite(step_size) and step_size > 0):
        raise ValueError(f"step_size: {step_size} s given, a finite number > 0 required")
    if not (np.isfinite(stop_time) and stop_time >= step_size):
        raise ValueError(f"stop_time: {stop_time} s given, a finite number >= step_size ({step_size} s) required")


class _Instance:
    """One FMU instance with fmpy; every call goes through call() (one status check)."""

    def __init__(self, label: str, path: Path, instance_name: str):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.label, self.path = label, Path(path)
        if not self.path.is_file():
            raise CoSimulationError(f"{label} FMU not found: {self.path}")
        try:
            self.md = read_model_description(str(self.path))
            self.unzip = extract(str(self.path))
        except Exception as exc:          # zipfile.BadZipFile, a broken modelDescription.xml, ...
            raise CoSimulationError(f"{label} FMU {self.path} cannot be read ({type(exc).__name__}: {exc}); "
                                    "rebuild it with smartwing build") from None
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.instantiated = False
        self.t = 0.0

    def call(self, name: str, *args):
        try:
            return getattr(self.fmu, name)(*args)
        except Exception as exc:   # fmpy's FMICallException, or a ctypes/loader failure
            raise CoSimulationError(f"{self.label} FMU ({self.path.name}): {name} failed at t = {self.t:.9g} s: "
                                    f"{exc}") from None

    def vrs(self, names) -> ctypes.Array:
        missing = [n for n in names if n not in self.vars]
        if missing:
            raise CoSimulationError(f"{self.label} FMU ({self.path.name}) has no variable(s) {missing}")
        return (ctypes.c_uint * len(names))(*[self.vars[n].valueReference for n in names])

    def close(self):
        try:
            if self.instantiated:
                try:
                    self.fmu.terminate()
                except Exception:
                    pass
                self.fmu.freeInstance()
                self.instantiated = False
            try:
                self.fmu.freeLibrary()
            except Exception:
                pass
        finally:
            shutil.rmtree(self.unzip, ignore_errors=True)


def cosimulate(fmu_dir, stop_time: float = 4.0, step_size: float = 1e-3, roll_rate_command: float | None = None,
               plant_parameters: dict | None = None, compensate_feedthrough: bool = True,
               record: tuple[str, ...] | None = None, master: str = "gauss-seidel") -> CoSimResult:
    """Co-simulate the plant and controller FMUs in fmu_dir (module docstring).

    roll_rate_command [rad/s] (None: the controller's start value, the design rate);
    plant_parameters: start values of plant parameters (e.g. {"chi_0[1]": 1e-5,
    "roll_rate_0": 1.5}); record: plant outputs to record (default all); master:
    "gauss-seidel" or "jacobi" (the ordering; the controller of a build is designed for
    one, build_summary.json "master")."""
    if master not in MASTERS:
        raise ValueError(f"master: {master!r}; one of {list(MASTERS)}")
    _check_run(stop_time, step_size)
    fmu_dir = Path(fmu_dir)
    steps = int(round(stop_time / step_size))
    plant = ctrl = None
    try:
        plant = _Instance("plant", fmu_dir / PLANT_FILE, "plant")
        ctrl = _Instance("controller", fmu_dir / CONTROLLER_FILE, "controller")
        check_pair(fmu_dir, {"plant": plant.md.guid, "controller": ctrl.md.guid})
        c_inputs = [v.name for v in ctrl.md.modelVariables if v.causality == "input"]
        linked = [n for n in c_inputs if n in plant.vars]                   # fed by the plant
        volt = [v.name for v in ctrl.md.modelVariables if v.causality == "output" and v.name in plant.vars
                and plant.vars[v.name].causality == "input"]
        outs = [v.name for v in plant.md.modelVariables if v.causality == "output"]
        rec = list(record) if record is not None else outs
        # One buffer of plant outputs: the controller's linked inputs are read straight from it.
        order = linked + [n for n in rec if n not in linked]
        watched = ["roll_rate"] + [n for n in ("tip_w_le", "tip_w_te") if n in plant.vars]
        order += [n for n in watched if n not in order]          # watched for divergence
        ip = order.index("roll_rate")
        itip = [order.index(n) for n in watched[1:]]
        y_vr, y_buf = plant.vrs(order), (ctypes.c_double * len(order))()
        cin_vr = ctrl.vrs(linked)
        v_vr_c, v_vr_p, v_buf = ctrl.vrs(volt), plant.vrs(volt), (ctypes.c_double * len(volt))()
        n_link, n_y, n_v = len(linked), len(order), len(volt)
        y_np = np.ctypeslib.as_array(y_buf)
        v_np = np.ctypeslib.as_array(v_buf)
        rec_ix = np.array([order.index(n) for n in rec], dtype=int)
        data = np.empty((steps + 1, len(rec) + n_v))
        for inst in (plant, ctrl):
            inst.call("instantiate")
            inst.instantiated = True
            inst.call("setupExperiment", None, 0.0)
            inst.call("enterInitializationMode")
        if plant_parameters:
            plant.call("setReal", list(plant.vrs(list(plant_parameters))),
                       [float(v) for v in plant_parameters.values()])
        if roll_rate_command is not None:
            ctrl.call("setReal", [ctrl.vars["roll_rate_command"].valueReference], [float(roll_rate_command)])
            command = float(roll_rate_command)
        else:
            command = float(ctrl.vars["roll_rate_command"].start)
        bound = DIVERGENCE_FACTOR * max(abs(command), 1e-3)
        ctrl.call("setBoolean", [ctrl.vars["compensate_feedthrough"].valueReference], [bool(compensate_feedthrough)])
        for inst in (plant, ctrl):
            inst.call("exitInitializationMode")
        pg, cs, cd, cg, ps, pd = (_raw(plant, "fmi2GetReal"), _raw(ctrl, "fmi2SetReal"), _raw(ctrl, "fmi2DoStep"),
                                  _raw(ctrl, "fmi2GetReal"), _raw(plant, "fmi2SetReal"), _raw(plant, "fmi2DoStep"))
        pc, cc = plant.fmu.component, ctrl.fmu.component
        t0 = _time.perf_counter()
        try:
            _loop(steps, step_size, plant, ctrl, pg, cs, cd, cg, ps, pd, pc, cc, y_vr, y_buf, cin_vr, v_vr_c,
                  v_vr_p, v_buf, n_link, n_y, n_v, y_np, v_np, rec_ix, data, len(rec), ip, bound, itip,
                  master == "jacobi")
        except CoSimulationError:
            raise
        except Exception as exc:
            raise CoSimulationError(f"co-simulation failed at t = {plant.t:.9g} s: {exc}") from None
        wall = _time.perf_counter() - t0
        nsat = -1
        if "saturated_steps" in ctrl.vars:
            nsat = int(ctrl.call("getInteger", [ctrl.vars["saturated_steps"].valueReference])[0])
        return CoSimResult(np.arange(steps + 1) * step_size, tuple(rec) + tuple(volt), data, wall, steps, nsat)
    finally:
        for inst in (ctrl, plant):
            if inst is not None:
                inst.close()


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


def _loop(steps, step_size, plant, ctrl, pg, cs, cd, cg, ps, pd, pc, cc, y_vr, y_buf, cin_vr, v_vr_c, v_vr_p,
          v_buf, n_link, n_y, n_v, y_np, v_np, rec_ix, data, n_rec, ip, bound, itip, jacobi):
    """The stepping loop (module docstring), Gauss-Seidel or Jacobi; locals only, nothing
    allocated per step."""
    true = 1
    for k in range(steps + 1):
        t = k * step_size
        plant.t = ctrl.t = t
        _check(pg(pc, y_vr, n_y, y_buf), plant, "fmi2GetReal")
        _watch(y_buf, ip, itip, t, step_size, bound)
        if k == steps:                       # last point: record only
            np.take(y_np, rec_ix, out=data[k, :n_rec])
            data[k, n_rec:] = np.nan
            break
        if jacobi:                           # every output first, then every input, then the steps
            _check(cg(cc, v_vr_c, n_v, v_buf), ctrl, "fmi2GetReal")
            _check(cs(cc, cin_vr, n_link, y_buf), ctrl, "fmi2SetReal")
            _check(ps(pc, v_vr_p, n_v, v_buf), plant, "fmi2SetReal")
            _check(cd(cc, t, step_size, true), ctrl, "fmi2DoStep")
        else:                                # the controller's new voltages reach the plant now
            _check(cs(cc, cin_vr, n_link, y_buf), ctrl, "fmi2SetReal")
            _check(cd(cc, t, step_size, true), ctrl, "fmi2DoStep")
            _check(cg(cc, v_vr_c, n_v, v_buf), ctrl, "fmi2GetReal")
            _check(ps(pc, v_vr_p, n_v, v_buf), plant, "fmi2SetReal")
        _check(pd(pc, t, step_size, true), plant, "fmi2DoStep")
        np.take(y_np, rec_ix, out=data[k, :n_rec])
        data[k, n_rec:] = v_np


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
    """The C function itself (fmpy keeps the typed ctypes pointers in FMU2Slave._functions),
    so that the loop pays no wrapper overhead; its status is checked by _check."""
    fn = getattr(inst.fmu, "_functions", {}).get(name)
    if fn is None:       # another fmpy layout: its wrappers raise on error, caught in cosimulate
        fn = getattr(inst.fmu, name)
    return fn


def _check(status: int, inst: _Instance, call: str) -> None:
    # fmpy's wrappers already raise on fmi2Error/fmi2Fatal (FMICallException); a direct
    # call of the raw function pointer returns the status, checked here in one place.
    if status > 1:
        label = {2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}.get(status, f"status {status}")
        raise CoSimulationError(f"{inst.label} FMU ({inst.path.name}): {call} returned {label} at "
                                f"t = {inst.t:.9g} s")


# ----------------------------------------------------------------------------------
# The default runs and their plots (paper Figs 13-17)
# ----------------------------------------------------------------------------------

MODE_AMPLITUDE = 1e-5
"""Initial chi_1 = chi_2 of the mode-decay run [kg^0.5 m] (about 80 um of tip deflection)."""


def default_runs(fmu_dir, stop_time: float, step_size: float,
                 roll_rate: float | None = None, master: str = "gauss-seidel") -> dict[str, CoSimResult]:
    """'roll': the manoeuvre from rest (P(0) = 0, command P_d); 'modes': from the trimmed
    roll (roll_rate [rad/s], the design rate; None: the roll run's final rate), an initial
    disturbance of the first and second modal coordinates."""
    roll = cosimulate(fmu_dir, stop_time, step_size, master=master)
    rate0 = roll_rate if roll_rate is not None else float(roll["roll_rate"][-1])
    modes = cosimulate(fmu_dir, min(stop_time, 1.5), step_size, master=master,
                       plant_parameters={"roll_rate_0": rate0, "chi_0[1]": MODE_AMPLITUDE,
                                         "chi_0[2]": MODE_AMPLITUDE})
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
