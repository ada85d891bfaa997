"""The FMU variable table: every variable of the plant and controller FMUs, declared once.

One table per FMU (a list of Variable) drives

* the slave (shipped as ``variables.json`` in the FMU's resources: the slave registers
  exactly these variables, in this order, so value reference = position in the table),
* the modelDescription.xml post-processing (ModelVariables, units, ModelStructure),
* the interface documentation (docs/fmu_interface.md) and the SSP connections.

Names follow variableNamingConvention="structured": arrays are ``name[i]`` with i from 1.
Signals that the SSP connects one to one have the same name in both FMUs.

Sign conventions (builder.roll): roll rate P > 0 when the right tip (y > 0) rises
(right-handed about +x, x downstream); w > 0 upward (+z).  Voltages are the electrode
potentials against the grounded outer faces.  chi are the real nonorthogonal modal
coordinates of builder.reduction (q = T chi, T mass-normalised, so chi is in kg^0.5 m).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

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
    fixed | tunable | discrete; type: Real | Boolean; start: float (or bool); depends: the
    names of the inputs an output depends on directly (FMI ModelStructure)."""

    name: str
    causality: str
    variability: str
    unit: str
    description: str
    start: float | bool | None = None
    type: str = "Real"
    depends: tuple[str, ...] = ()

    @property
    def initial(self) -> str | None:
        if self.causality == "output":
            return "calculated"
        if self.causality == "parameter":
            return "exact"
        return None


def _arr(base: str, n: int) -> list[str]:
    return [f"{base}[{i + 1}]" for i in range(n)]


def plant_variables(n_modes: int, electrodes: tuple[str, ...], trim_voltages, roll_rate: float) -> list[Variable]:
    """The plant FMU's table.  trim_voltages: (ne,) start of the inputs [V] (the trim)."""
    ne = len(electrodes)
    V = _arr("V", ne)
    out: list[Variable] = []
    for name, e, v in zip(V, electrodes, trim_voltages):
        out.append(Variable(name, "input", "continuous", "V", f"voltage of electrode {e} (held over the step)",
                            float(v)))
    out += [
        Variable("roll_angle", "output", "continuous", "rad", "roll angle phi, right tip up positive"),
        Variable("roll_rate", "output", "continuous", "rad/s", "roll rate P = dphi/dt"),
        Variable("roll_acceleration", "output", "continuous", "rad/s2",
                 "roll acceleration dP/dt = -a (P - P_d) + b . (V - V_trim)", depends=tuple(V)),
    ]
    for i, nm in enumerate(_arr("chi", n_modes)):
        out.append(Variable(nm, "output", "continuous", "kg0.5.m", f"modal coordinate {i + 1}"))
    for i, nm in enumerate(_arr("chi_dot", n_modes)):
        out.append(Variable(nm, "output", "continuous", "kg0.5.m/s", f"modal velocity {i + 1}"))
    for i, nm in enumerate(_arr("chi_ddot", n_modes)):
        out.append(Variable(nm, "output", "continuous", "kg0.5.m/s2",
                            f"modal acceleration {i + 1} = -(Lambda chi + C chi' - F (V - V_trim))_{i + 1}",
                            depends=tuple(V)))
    for edge, tag in (("leading", "le"), ("trailing", "te")):
        out.append(Variable(f"tip_w_{tag}", "output", "continuous", "m",
                            f"vertical displacement of the right tip, {edge} edge (trim twist + modes + "
                            "static correction)", depends=tuple(V)))
    for edge, tag in (("leading", "le"), ("trailing", "te")):
        out.append(Variable(f"tip_a_{tag}", "output", "continuous", "m/s2",
                            f"vertical acceleration of the right tip, {edge} edge (retained modes)",
                            depends=tuple(V)))
    for name, e in zip(_arr("V_held", ne), electrodes):
        out.append(Variable(name, "output", "continuous", "V",
                            f"voltage of electrode {e} that the outputs were computed with (the input held over "
                            "the last step)", depends=(name.replace("V_held", "V"),)))
    out.append(Variable("roll_angle_0", "parameter", "fixed", "rad", "initial roll angle", 0.0))
    out.append(Variable("roll_rate_0", "parameter", "fixed", "rad/s",
                        f"initial roll rate (0: from rest; {roll_rate:g}: trimmed roll)", 0.0))
    for i, nm in enumerate(_arr("chi_0", n_modes)):
        out.append(Variable(nm, "parameter", "fixed", "kg0.5.m", f"initial modal coordinate {i + 1}", 0.0))
    for i, nm in enumerate(_arr("chi_dot_0", n_modes)):
        out.append(Variable(nm, "parameter", "fixed", "kg0.5.m/s", f"initial modal velocity {i + 1}", 0.0))
    return out


def controller_variables(n_modes: int, electrodes: tuple[str, ...], trim_voltages, roll_rate: float) -> list[Variable]:
    """The RSS controller FMU's table (inputs named as the plant's outputs)."""
    out = [Variable("roll_rate_command", "input", "continuous", "rad/s", "commanded roll rate P_d", float(roll_rate)),
           Variable("roll_acceleration", "input", "continuous", "rad/s2", "measured roll acceleration dP/dt", 0.0)]
    out += [Variable(nm, "input", "continuous", "kg0.5.m/s", f"measured modal velocity {i + 1}", 0.0)
            for i, nm in enumerate(_arr("chi_dot", n_modes))]
    out += [Variable(nm, "input", "continuous", "kg0.5.m/s2", f"measured modal acceleration {i + 1}", 0.0)
            for i, nm in enumerate(_arr("chi_ddot", n_modes))]
    out += [Variable(nm, "input", "continuous", "V",
                     f"voltage of electrode {e} that the measured accelerations were computed with", float(v))
            for nm, e, v in zip(_arr("V_held", len(electrodes)), electrodes, trim_voltages)]
    out += [Variable(nm, "output", "discrete", "V",
                     f"voltage of electrode {e}: V = V_trim(P_cmd) - K x' (sampled, held over the step)")
            for nm, e in zip(_arr("V", len(electrodes)), electrodes)]
    out.append(Variable("compensate_feedthrough", "parameter", "fixed", "1",
                        "remove the plant's direct feedthrough of V_held from the measured accelerations "
                        "(exact u = -K x' at the sampling instants); false = naive (one-step-delayed loop)",
                        True, type="Boolean"))
    return out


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
