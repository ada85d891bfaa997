"""The FMU variable table: every variable of the plant and controller FMUs, declared once.

One table per FMU (a list of Variable) drives

* the native runtime (fmu_src/native): the table and the model's matrices go into
  ``resources/smartwing_data.bin`` (write_model_data below documents the format and
  MODEL_DATA the arrays each model reads), value reference = position in the table,
* the pythonfmu slave (shipped as ``variables.json`` in the FMU's resources: the slave
  registers exactly these variables, in this order),
* the modelDescription.xml (ModelVariables, units, ModelStructure with the Outputs' and
  InitialUnknowns' dependencies),
* the interface documentation (fmus/interface.md) and the SSP connections.

Names follow variableNamingConvention="structured": arrays are ``name[i]`` with i from 1.
Signals that the SSP connects one to one have the same name in both FMUs.

Sign conventions (builder.aero.roll): roll rate P > 0 when the right tip (y > 0) rises
(right-handed about +x, x downstream); w > 0 upward (+z).  Voltages are the electrode
potentials against the grounded outer faces.  chi are the real nonorthogonal modal
coordinates of builder.control.reduction (q = T chi, T mass-normalised, so chi is in kg^0.5 m).
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import asdict, dataclass

import numpy as np

UNITS = {
    # name: (base-unit exponents for UnitDefinitions, or None when not expressible in
    # the integer SI exponents of FMI 2.0)
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "1": {},
    "kg0.5.m": None,
    "kg0.5.m/s": None,
    "kg0.5.m/s2": None,
}


@dataclass(frozen=True)
class Variable:
    """One FMU variable.  causality: input | output | parameter; variability: continuous |
    fixed | tunable | discrete; type: Real | Boolean | Integer; start: float (or bool); depends: the
    names of the inputs an output depends on directly (FMI ModelStructure Outputs);
    init_depends: the inputs and parameters an output depends on in Initialization Mode
    (ModelStructure InitialUnknowns; filled by builder.fmi.content from the model's matrices)."""

    name: str
    causality: str
    variability: str
    unit: str
    description: str
    start: float | bool | None = None
    type: str = "Real"
    depends: tuple[str, ...] = ()
    init_depends: tuple[str, ...] = ()

    @property
    def initial(self) -> str | None:
        if self.causality == "output":
            return "calculated"
        if self.causality == "parameter":
            return "exact"
        return None


def _arr(base: str, n: int) -> list[str]:
    return [f"{base}[{i + 1}]" for i in range(n)]


SENSOR_TEXT = {"accelerometer": "vertical acceleration w'' of the upper surface at x = {x:.4g} m, y = {y:.4g} m "
                                  "(rigid roll y dP/dt + elastic, every plant mode; gravity excluded)",
               "gyro": "roll rate P (gyro)", "angular_accelerometer": "roll acceleration dP/dt (angular accelerometer)"}


def sensor_port(name: str) -> str:
    return f"sensor_{name}"


SAMPLE_INDEX = "sample_index"
"""The plant's step count at its latched outputs, and the controller input it feeds."""
LATCHED = "discrete"
"""Variability of the plant's outputs: latched at the end of each step (docs/model.md)."""


FLIGHT_INPUTS = ("mach", "altitude")
"""The plant's flight-condition inputs (with an [envelope]; docs/model.md, "Flight envelope")."""


def plant_variables(n_modes: int, electrodes: tuple[str, ...], trim_voltages, roll_rate: float,
                    sensors=(), envelope=None, reference=None) -> list[Variable]:
    """The plant FMU's table.  trim_voltages: (ne,) start of the inputs [V] (the trim);
    sensors: the SensorSpecs whose signals the plant outputs (sensor_<name>, with a noise
    input noise_<name> added to each); envelope (an enabled EnvelopeSpec) and reference
    (the reference FlightCondition): the inputs mach and altitude, starting at the
    reference."""
    ne = len(electrodes)
    V = _arr("V", ne)
    out: list[Variable] = []
    for name, e, v in zip(V, electrodes, trim_voltages):
        out.append(Variable(name, "input", "continuous", "V", f"voltage of electrode {e} (held over the step)",
                            float(v)))
    for sp in sensors:
        out.append(Variable(f"noise_{sp.name}", "input", "continuous", sp.unit,
                            f"noise added to {sensor_port(sp.name)} (held over the step; the configured density "
                            f"{sp.noise_density:g} {sp.unit}/sqrt(Hz) is a standard deviation of "
                            f"noise_density / sqrt(2 h) per step)", 0.0))
    if envelope is not None:
        out.append(Variable("mach", "input", "continuous", "1",
                            f"free-stream Mach number (held over the step, like the voltages; the envelope allows "
                            f"[{envelope.mach[0]:g}, {envelope.mach[1]:g}], outside it a step is refused)",
                            float(reference.mach)))
        out.append(Variable("altitude", "input", "continuous", "m",
                            f"geometric altitude, 1976 standard atmosphere (held over the step; the envelope allows "
                            f"[{envelope.altitude[0]:g}, {envelope.altitude[1]:g}] m, outside it a step is refused)",
                            float(reference.altitude)))
    # Every output is latched at the end of a step (t_k+1 minus, from the new state and the
    # inputs held over the step; docs/model.md): discrete, and no direct dependence on an
    # input while stepping, whatever the master does between the steps.
    out += [
        Variable("roll_angle", "output", LATCHED, "rad", "roll angle phi, right tip up positive"),
        Variable("roll_rate", "output", LATCHED, "rad/s", "roll rate P = dphi/dt"),
        Variable("roll_acceleration", "output", LATCHED, "rad/s2",
                 "roll acceleration dP/dt = -a (P - P_d) + b . (V_held - V_trim)"),
    ]
    for i, nm in enumerate(_arr("chi", n_modes)):
        out.append(Variable(nm, "output", LATCHED, "kg0.5.m", f"modal coordinate {i + 1}"))
    for i, nm in enumerate(_arr("chi_dot", n_modes)):
        out.append(Variable(nm, "output", LATCHED, "kg0.5.m/s", f"modal velocity {i + 1}"))
    for i, nm in enumerate(_arr("chi_ddot", n_modes)):
        out.append(Variable(nm, "output", LATCHED, "kg0.5.m/s2",
                            f"modal acceleration {i + 1} = -(Lambda chi + C chi' - F (V_held - V_trim))_{i + 1}"))
    for edge, tag in (("leading", "le"), ("trailing", "te")):
        out.append(Variable(f"tip_w_{tag}", "output", LATCHED, "m",
                            f"vertical displacement of the right tip, {edge} edge (trim twist + modes + "
                            "static correction)"))
    for edge, tag in (("leading", "le"), ("trailing", "te")):
        out.append(Variable(f"tip_a_{tag}", "output", LATCHED, "m/s2",
                            f"vertical acceleration of the right tip, {edge} edge (retained modes)"))
    for name, e in zip(_arr("V_held", ne), electrodes):
        out.append(Variable(name, "output", LATCHED, "V",
                            f"voltage of electrode {e} held over the last step, that the outputs were computed "
                            "with"))
    for sp in sensors:
        out.append(Variable(sensor_port(sp.name), "output", LATCHED, sp.unit,
                            SENSOR_TEXT[sp.kind].format(x=sp.x, y=sp.y) + f" + noise_{sp.name}"))
    out.append(Variable(SAMPLE_INDEX, "output", LATCHED, "1",
                        "number of doSteps the plant had taken when its outputs were latched (0 at initialisation): "
                        "tells the controller when its samples come one step ahead of its own clock (a master "
                        "that steps the plant first)"))
    out.append(Variable("roll_angle_0", "parameter", "fixed", "rad", "initial roll angle", 0.0))
    out.append(Variable("roll_rate_0", "parameter", "fixed", "rad/s",
                        f"initial roll rate (0: from rest; {roll_rate:g}: trimmed roll)", 0.0))
    for i, nm in enumerate(_arr("chi_0", n_modes)):
        out.append(Variable(nm, "parameter", "fixed", "kg0.5.m", f"initial modal coordinate {i + 1}", 0.0))
    for i, nm in enumerate(_arr("chi_dot_0", n_modes)):
        out.append(Variable(nm, "parameter", "fixed", "kg0.5.m/s", f"initial modal velocity {i + 1}", 0.0))
    return out


def controller_variables(n_modes: int, electrodes: tuple[str, ...], trim_voltages, roll_rate: float,
                         sensors=None, ideal: bool = False) -> list[Variable]:
    """The RSS controller FMU's table (inputs named as the plant's outputs).  sensors:
    None for state feedback (the paper's state-derivative ports), else the SensorSpecs
    the estimator reads; ideal: the identity estimator's inputs instead (the plant's
    roll_rate, chi[1..n], chi_dot[1..n])."""
    out = [Variable("roll_rate_command", "input", "continuous", "rad/s", "commanded roll rate P_d", float(roll_rate))]
    if ideal:
        out.append(Variable("roll_rate", "input", "continuous", "rad/s", "ideal sensor: the plant's roll rate",
                            float(roll_rate)))
        out += [Variable(nm, "input", "continuous", "kg0.5.m", f"ideal sensor: the plant's modal coordinate {i + 1}",
                         0.0) for i, nm in enumerate(_arr("chi", n_modes))]
        out += [Variable(nm, "input", "continuous", "kg0.5.m/s", f"ideal sensor: the plant's modal velocity {i + 1}",
                         0.0) for i, nm in enumerate(_arr("chi_dot", n_modes))]
        law = "V = T P_cmd + v0 - K x^ + K3 V_prev on the ideal sensors x^ = [P - P_d, chi, chi']"
        sensors = ()
    elif sensors is None:
        out.append(Variable("roll_acceleration", "input", "continuous", "rad/s2", "measured roll acceleration dP/dt",
                            0.0))
        out += [Variable(nm, "input", "continuous", "kg0.5.m/s", f"measured modal velocity {i + 1}", 0.0)
                for i, nm in enumerate(_arr("chi_dot", n_modes))]
        out += [Variable(nm, "input", "continuous", "kg0.5.m/s2", f"measured modal acceleration {i + 1}", 0.0)
                for i, nm in enumerate(_arr("chi_ddot", n_modes))]
        law = "V = T P_cmd - K1 x'_meas + K2 V_held + K3 V_prev"
    if sensors:
        out += [Variable(sensor_port(sp.name), "input", "continuous", sp.unit,
                         f"measured {SENSOR_TEXT[sp.kind].split(' (')[0].format(x=sp.x, y=sp.y)}",
                         float(roll_rate) if sp.kind == "gyro" else 0.0) for sp in sensors]
        law = "V = T P_cmd + v0 - K x^ + K3 V_prev on the estimate x^ of the sensors"
    held = "the measured accelerations" if sensors is None and not ideal else "the sensor signals"
    out += [Variable(nm, "input", "continuous", "V",
                     f"voltage of electrode {e} that {held} were computed with", float(v))
            for nm, e, v in zip(_arr("V_held", len(electrodes)), electrodes, trim_voltages)]
    out.append(Variable(SAMPLE_INDEX, "input", "continuous", "1",
                        "the plant's sample_index (-1: not connected; the samples are then taken as of the "
                        "controller's own step)", -1.0))
    out += [Variable(nm, "output", "discrete", "V",
                     f"voltage of electrode {e}: the RSS-LQR law {law}, "
                     "clipped to +-V_limit (sampled, held over the step)")
            for nm, e in zip(_arr("V", len(electrodes)), electrodes)]
    if sensors is not None:
        out.append(Variable("roll_rate_estimate", "output", "discrete", "rad/s",
                            "the estimator's roll rate P^ of the last step (before the first: the design rate)"))
    out.append(Variable("saturated", "output", "discrete", "1",
                        "true when the last computed voltage was clipped to the field limit", type="Boolean"))
    out.append(Variable("saturated_steps", "output", "discrete", "1",
                        "number of steps since initialisation whose voltage was clipped", type="Integer"))
    out.append(Variable("health", "output", "discrete", "1",
                        "0 ok, 1 suspect, 2 failed: the loop's self-check (innovations against their predicted "
                        "covariance, saturation, frozen sensors, the ordering found; docs/model.md, \"Health\")",
                        type="Integer"))
    out.append(Variable("dropped_sensors", "output", "discrete", "1",
                        "the sensors the controller's fault isolation dropped from its estimator, bit j - 1 for the "
                        "j-th sensor input (0: none; docs/faults.md, \"Fault tolerance\")", type="Integer"))
    if sensors is not None:
        out.append(Variable("innovation_ratio", "output", "discrete", "1",
                            "mean normalised innovation squared of the estimator over the last health window (about "
                            "1 when the plant is the truth plant and the sensors carry their configured noise; 0 "
                            "before the first window ends)"))
    out.append(Variable("compensate_feedthrough", "parameter", "fixed", "1",
                        "remove the plant's direct feedthrough of V_held from the measured accelerations "
                        "(exact state reconstruction at the sampling instants); false = naive: the law on the "
                        "measured accelerations as they are (one-step-delayed loop)" if sensors is None else
                        "the estimator models the sensors' direct feedthrough of V_held (D dV in its update); "
                        "false = naive: it does not", True, type="Boolean"))
    return out


@dataclass(frozen=True)
class ArrayVariable:
    """One variable of an FMI 3.0 FMU: rows first..first + length - 1 of the scalar table.
    name: the table's name without the index ("chi" for chi[1..8]); is_array: declared
    with a <Dimension> (even of length 1); value reference = first (the row of element 1)."""

    name: str
    first: int
    length: int
    is_array: bool


_INDEXED = re.compile(r"^(.+)\[(\d+)\]$")


def array_groups(variables: list[Variable]) -> list[ArrayVariable]:
    """The FMI 3.0 variables of a scalar table: consecutive rows name[1], name[2], ...
    name[n] (one type, causality, variability and unit) form the array `name`; every other
    row is a scalar of its own."""
    out: list[ArrayVariable] = []
    i = 0
    while i < len(variables):
        m = _INDEXED.match(variables[i].name)
        if not m or m.group(2) != "1":
            out.append(ArrayVariable(variables[i].name, i, 1, False))
            i += 1
            continue
        base, first, n = m.group(1), variables[i], 1
        while i + n < len(variables):
            v = variables[i + n]
            if v.name != f"{base}[{n + 1}]" or (v.type, v.causality, v.variability, v.unit) != (
                    first.type, first.causality, first.variability, first.unit):
                break
            n += 1
        out.append(ArrayVariable(base, i, n, True))
        i += n
    return out


def var_span(variables: list[Variable]) -> list[int]:
    """Per scalar row: the length of the FMI 3.0 variable that starts there, 0 inside an array."""
    span = [0] * len(variables)
    for g in array_groups(variables):
        span[g.first] = g.length
    return span


def xml_number(x: float) -> str:
    """A float for an XML attribute: repr round-trips the double (pythonfmu alone writes
    too few digits)."""
    return repr(float(x))


def common_elements(root, variables: list[Variable], log_categories, stop_time: float, step_size: float,
                    extra_units=()) -> None:
    """The modelDescription.xml elements that FMI 2.0 and 3.0 write alike, appended to
    root (an ElementTree element) after the interface element: UnitDefinitions (every
    Real's unit and extra_units, with BaseUnit exponents where SI expresses them),
    LogCategories and the DefaultExperiment [s]."""
    from xml.etree import ElementTree as ET
    units = ET.SubElement(root, "UnitDefinitions")
    for name in sorted({v.unit for v in variables if v.type == "Real"} | set(extra_units)):
        u = ET.SubElement(units, "Unit", {"name": name})
        if UNITS[name]:
            ET.SubElement(u, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
    cats = ET.SubElement(root, "LogCategories")
    for c in log_categories:
        ET.SubElement(cats, "Category", {"name": c})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": xml_number(stop_time),
                                              "stepSize": xml_number(step_size)})


def table_json(variables: list[Variable]) -> str:
    """The table as shipped in the FMU resources (variables.json)."""
    return json.dumps([asdict(v) for v in variables], indent=1)


def connections(plant: list[Variable], controller: list[Variable]) -> list[tuple[str, str, str, str]]:
    """(from component, from variable, to component, to variable): every controller input
    fed by the plant output of the same name, and every plant input by the controller."""
    p_out = {v.name for v in plant if v.causality == "output"}
    c_out = {v.name for v in controller if v.causality == "output"}
    conns = [("plant", v.name, "controller", v.name) for v in controller if v.causality == "input" and v.name in p_out]
    conns += [("controller", v.name, "plant", v.name) for v in plant if v.causality == "input" and v.name in c_out]
    return conns


def markdown_table(variables: list[Variable]) -> str:
    """Interface documentation: name | causality | unit | start | description."""
    lines = ["| name | causality | variability | unit | start | description |", "| --- | --- | --- | --- | --- | --- |"]
    for v in variables:
        start = "" if v.start is None else (str(v.start).lower() if isinstance(v.start, bool) else f"{v.start:.6g}")
        lines.append(f"| `{v.name}` | {v.causality} | {v.variability} | {v.unit} | {start} | {v.description} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------
# The native runtime's data file
# ----------------------------------------------------------------------------------

DATA_FILE = "smartwing_data.bin"

MODEL_DATA = {
    # kind: {array: (shape in the model's sizes, meaning)}; fmu_src/native/smartwing_<kind>.c
    # reads exactly these (checked in write_model_data, and again by the C reader).
    "plant": {
        # Each of A .. x0_offset is stacked by affine term (P = n_terms row blocks): the array at
        # a flight condition is X_0 + sum_k>=1 (phi_k - 1) X_k, X_0 the reference's arrays, phi =
        # [1, theta_K / theta_K,ref, theta_C / theta_C,ref, theta_a / theta_a,ref, U_ref / U]
        # (builder.fmi.content.flight_weights); P = 1 without an [envelope] (the arrays as they are).
        "A": ("P N, N", "x' = A x + B dV + c, x = [phi, dP, chi, chi', z] (z: the sensors' low-pass states)"),
        "B": ("P N, ne", "input matrix of dV = V - V_trim [1/V units of x']"),
        "c": ("P N", "constant term (phi' = dP + P_d)"),
        "V_trim": ("P ne", "trim voltages of the design roll rate [V]"),
        "C_out": ("P ny, N", "outputs y = C_out x + D_out dV + y0"),
        "D_out": ("P ny, ne", "direct feedthrough of dV"),
        "y0": ("P ny", "output offsets"),
        "vr_V": ("ne", "value references of the inputs V[i]"),
        "vr_out": ("ny", "value reference of each row of y"),
        "x0_vr": ("np", "value references of the start parameters (roll_angle_0, roll_rate_0, chi_0, chi_dot_0)"),
        "x0_map": ("P N, np", "x0 = x0_map values[x0_vr] + x0_offset: each filter at the steady state of its signal"),
        "x0_offset": ("P N", "x0's constant part (dP0 = roll_rate_0 - P_d)"),
        "vr_sample_index": ("1", "value reference of sample_index (the step count, not a row of y)"),
        "n_terms": ("1", "P: 5 with an [envelope], 1 without"),
        "envelope": ("4", "[M_min, M_max, z_min, z_max]: the inputs mach [-] and altitude [m] allowed (P = 5)"),
        "flight_reference": ("4", "[theta_K, theta_C, theta_a] [Pa, Pa s/m, Pa s/m] and U [m/s] at the reference "
                                  "(P = 5)"),
        "vr_flight": ("2", "value references of the inputs mach and altitude (P = 5; unused with P = 1)"),
    },
    "controller": {
        # V = T P_cmd - K1 m + K2 V_held + K3 V_prev (builder.control.sampled), clipped to +-V_limit;
        # the *_naive set is used with compensate_feedthrough = false
        "T": ("ne", "voltage per rad/s of command [V s/rad]"),
        "K1": ("ne, nm", "gain on the measured x' = [dP', chi', chi''] (nm = 1 + 2n)"),
        "K2": ("ne, ne", "gain on V_held (the plant's feedthrough removed)"),
        "K3": ("ne, ne", "gain on the controller's previous output (Jacobi design)"),
        "T_naive": ("ne", "T of the naive law"),
        "K1_naive": ("ne, nm", "K1 of the naive law"),
        "K2_naive": ("ne, ne", "K2 of the naive law (0)"),
        "K3_naive": ("ne, ne", "K3 of the naive law"),
        "trim_per_rate": ("ne", "V_trim per rad/s of command [V s/rad]: the voltage before the first step"),
        "V_limit": ("1", "clipping limit of every voltage [V] (field limit x thinnest layer)"),
        "step_range": ("2", "accepted communication steps [h_min, h_max] [s]"),
        "law": ("text", "sampled | continuous (for messages)"),
        "master": ("text", "gauss-seidel | jacobi: the ordering the law is designed for"),
        "vr_cmd": ("1", "value reference of roll_rate_command"),
        "vr_m": ("nm", "value references of the measured x', in K1's column order"),
        "vr_held": ("ne", "value references of V_held[i]"),
        "vr_V": ("ne", "value references of the outputs V[i]"),
        "vr_compensate": ("1", "value reference of compensate_feedthrough"),
        "vr_saturated": ("1", "value reference of saturated"),
        "vr_saturated_steps": ("1", "value reference of saturated_steps"),
        # feedback = "sensors" (builder.control.estimator): n_est > 0 estimator states x^ and the law
        # V = T P_cmd + v0 - K_est x^ + K3 V_prev (K1 = K2 = 0); n_est = 0: the law above on
        # the measured x' and the est_* entries are 1 x 1 placeholders, not read
        "n_est": ("1", "estimator states nx (0: state-derivative feedback)"),
        "est_Phi": ("nx, nx", "predict x^- = Phi x^ + Gamma (V_held - V_trim_d)"),
        "est_Gamma": ("nx, ne", "ZOH input matrix of the estimator's model"),
        "est_C": ("nm, nx", "sensors' view y = C x + D dV + m_offset of the model"),
        "est_D": ("nm, ne", "direct feedthrough of dV to the sensors"),
        "est_L": ("nx, nm", "update x^ = x^- + L (y - m_offset - C x^- - D dV)"),
        "est_J": ("nx, nm", "first prior x^-_0 = J (y_0 - m_offset)"),
        "m_offset": ("nm", "sensor signals of the trimmed roll (the gyro's P_d)"),
        "K_est": ("ne, nx", "sampled RSS gain on x^ (zeros beyond the design modes)"),
        "v0": ("ne", "constant voltage term [V]"),
        "V_trim_d": ("ne", "trim voltages of the design rate [V]: dV = V_held - V_trim_d"),
        "P_design": ("1", "design roll rate P_d [rad/s]: roll_rate_estimate = x^[0] + P_d"),
        "vr_estimate": ("1", "value reference of roll_rate_estimate"),
        # the design for the host's step h, computed at the first doStep (docs/model.md, "Any
        # step, either ordering"; the runtimes' sampled_lqr, kalman_design, law_gains)
        "design_A": ("nd, nd", "design model x' = A x + B u, x = [dP, chi, chi'] (nd = 1 + 2n)"),
        "design_B": ("nd, ne", "design model input matrix"),
        "design_Q": ("nd, nd", "the paper's weight on x'"),
        "design_R": ("ne, ne", "the paper's weight on u [V^-2]"),
        "design_Qx": ("nd, nd", "weight on x added to the paper's cost ([control] roll_rate_weight, modal_energy_weight)"),
        "design_A_inv": ("nd, nd", "A^-1 (the RSS form: x = A^-1 (x' - B u))"),
        "K_x_fixed": ("ne, nd", "the continuous law's K_x = (I + K B)^-1 K A (zeros for the sampled law)"),
        "g_trim": ("nd", "x_eq per rad/s of command: -A^-1 B trim_per_rate"),
        "timing": ("text", "gauss-seidel | jacobi: the timing class assumed until the controller finds it"),
        "est_kind": ("text", "kalman | modal | identity | none"),
        "est_A": ("nx, nx", "the filter's continuous model (kalman, modal; else 1 x 1)"),
        "est_B": ("nx, ne", "its input matrix"),
        "est_Qc": ("nx, nx", "process-noise intensity q G G^T + the sensors' noise through their low-passes"),
        "est_M": ("nz, nm", "the filter's measurement combination (I; the modal filter's [gyro; E])"),
        "noise_density": ("nm", "each sensor's configured noise density (the frozen-sensor check)"),
        "sample_noise_density": ("nm", "density N_i of the white noise the filter assumes at a sample (0 after a low-pass)"),
        "sample_noise_std": ("nm", "std s_i of its fixed-variance part: R = diag(N_i^2 / (2 h) + s_i^2)"),
        "est_P0": ("nx, nx", "the first prior's covariance (the filter states correlated with the signals they hold)"),
        "est_place": ("nd", "index in x^ of each design coordinate"),
        "estimate_bound": ("nx", "physical range |x^_i| <= bound_i (beyond it: fmi2Error)"),
        "health_window": ("1", "window of the innovation test [s]"),
        "nis_limits": ("2", "mean NIS over a window above which health = 1, 2"),
        "vr_health": ("1", "value reference of health"),
        "vr_dropped": ("1", "value reference of dropped_sensors"),
        "drop_blind": ("nm", "1: without this sensor a design mode is unobservable (its fault is flagged, the sensor not "
                             "dropped; builder.control.sensors.drop_one_observability)"),
        "vr_nis": ("1", "value reference of innovation_ratio (0: none, state feedback)"),
        "vr_sample_index": ("1", "value reference of the input sample_index"),
    },
}

_TYPE = {"Real": 0, "Boolean": 1, "Integer": 2}
_CAUSALITY = {"parameter": 0, "input": 1, "output": 2}
_VARIABILITY = {"fixed": 1, "tunable": 2, "discrete": 3, "continuous": 4}


def value_references(variables: list[Variable], names) -> np.ndarray:
    """The value references (positions in the table) of the named variables."""
    index = {v.name: i for i, v in enumerate(variables)}
    missing = [n for n in names if n not in index]
    if missing:
        raise KeyError(f"not in the variable table: {missing}")
    return np.array([index[n] for n in names], dtype=float)


def write_model_data(kind: str, guid: str, variables: list[Variable], arrays: dict) -> bytes:
    """The native runtime's resources/smartwing_data.bin (format in fmu_src/native/smartwing_data.c).

    "SMWDATA1", then uint32 n_entries and 0, then per entry a 32-byte NUL-padded name,
    uint32 kind (1 float64 matrix row-major, 2 UTF-8 text), rows, cols, 0 and the payload
    (float64 little-endian, or the text NUL-padded to 8 bytes).  Entries: kind, guid, the
    variable table (var_names, var_type, var_causality, var_variability, var_start, and
    var_span: the FMI 3.0 array variables, array_groups) and the model's arrays (MODEL_DATA[kind], each checked to be present, finite and 2-D or 1-D)."""
    layout = MODEL_DATA[kind]
    if set(arrays) != set(layout):
        raise ValueError(f"{kind} data: arrays {sorted(arrays)}, expected {sorted(layout)}")
    starts = [float(v.start) if v.start is not None else 0.0 for v in variables]
    entries: list[tuple[str, object]] = [
        ("kind", kind), ("guid", guid), ("var_names", "\n".join(v.name for v in variables)),
        ("var_type", [_TYPE[v.type] for v in variables]),
        ("var_causality", [_CAUSALITY[v.causality] for v in variables]),
        ("var_variability", [_VARIABILITY[v.variability] for v in variables]),
        ("var_start", starts), ("var_span", var_span(variables))]
    entries += [(name, arrays[name]) for name in layout]
    try:
        return pack_model_data(entries)
    except ValueError as exc:
        raise ValueError(f"{kind} data: {exc}") from None


def pack_model_data(entries: list[tuple[str, object]]) -> bytes:
    """(name, text or array) entries in the format of write_model_data, in their order (also
    for tests that need a file of the format with other entries: the reader's fuzz)."""
    out = [b"SMWDATA1", struct.pack("<II", len(entries), 0)]
    for name, value in entries:
        if len(name) > 31:
            raise ValueError(f"data entry name {name!r} is longer than 31 characters")
        head = name.encode().ljust(32, b"\0")
        if isinstance(value, str):
            raw = value.encode()
            out += [head, struct.pack("<IIII", 2, len(raw), 1, 0), raw.ljust((len(raw) + 7) // 8 * 8, b"\0")]
            continue
        a = np.asarray(value, dtype=float)
        if a.ndim > 2 or not np.isfinite(a).all():
            raise ValueError(f"{name} must be a finite 1-D or 2-D array")
        a = a.reshape(a.shape[0] if a.ndim else 1, -1) if a.ndim < 2 else a
        rows, cols = (a.shape[0], 1) if a.ndim == 1 else a.shape
        out += [head, struct.pack("<IIII", 1, rows, cols, 0), np.ascontiguousarray(a, dtype="<f8").tobytes()]
    return b"".join(out)


def read_model_data(raw: bytes) -> dict:
    """The entries of a smartwing_data.bin (for tests and tools): text as str, matrices as
    2-D float arrays."""
    if raw[:8] != b"SMWDATA1":
        raise ValueError("not a smartwing model data file")
    n, _ = struct.unpack_from("<II", raw, 8)
    pos, out = 16, {}
    for _ in range(n):
        name = raw[pos:pos + 32].rstrip(b"\0").decode()
        kind, rows, cols, _ = struct.unpack_from("<IIII", raw, pos + 32)
        pos += 48
        if kind == 2:
            out[name] = raw[pos:pos + rows].decode()
            pos += (rows + 7) // 8 * 8
        else:
            out[name] = np.frombuffer(raw, dtype="<f8", count=rows * cols, offset=pos).reshape(rows, cols).copy()
            pos += 8 * rows * cols
    return out


# The pair's model identifiers and file names
PLANT_NAME, CONTROLLER_NAME = "SmartwingPlant", "SmartwingController"


PLANT_FILE, CONTROLLER_FILE, SSP_FILE = "smartwing_plant.fmu", "smartwing_controller.fmu", "smartwing.ssp"
