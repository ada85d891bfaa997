"""FMI 3.0 packaging of the native FMUs: modelDescription.xml with array variables and
sources/buildDescription.xml, from the same variable table (builder.fmi.interface) as
the FMI 2.0 FMUs.

Variables: the table's scalar rows name[1..n] become one array variable `name` with
<Dimension start="n"/> (fmu_interface.array_groups); its value reference is the row of
its first element, and fmi3Get/SetFloat64 on it move n values.  Types: Real -> Float64,
Boolean -> Boolean, Integer -> Int32.  Start values of arrays are space-separated
repr(float)s (they round-trip doubles).  ModelStructure: <Output> and <InitialUnknown>
with the dependencies of their elements joined per variable (FMI 3.0 dependencies are
value references of variables; providesPerElementDependencies = false).  The
independent variable `time` (required by FMI 3.0) has the value reference one past the
scalar table.

The binaries go to FMI 3.0 platform tuples (binaries/x86_64-linux, x86_64-windows,
x86_64-darwin, aarch64-darwin).  SSP 1.0 has no array connectors and names FMI 1.0/2.0
components only, so an FMI 3.0 build writes no SSP: the pair's connections are listed in
interface.md and docs/fmu_usage.md.
"""

from __future__ import annotations

import os
import re
from xml.etree import ElementTree as ET

from .. import __version__
from ..config import WingConfig
from .interface import ArrayVariable, Variable, array_groups, common_elements
from .interface import xml_number as _num

FMI3_TYPE = {"Real": "Float64", "Boolean": "Boolean", "Integer": "Int32"}

# FMI 3.0 platform tuple -> (shared-library suffix, zig target when cross-compiling)
PLATFORMS3 = {"x86_64-linux": (".so", "x86_64-linux-gnu"), "x86_64-windows": (".dll", "x86_64-windows-gnu"),
              "x86_64-darwin": (".dylib", "x86_64-macos"), "aarch64-darwin": (".dylib", "aarch64-macos")}


def host_platform_tuple() -> str:
    """The FMI 3.0 platform tuple of this machine (x86_64-linux, aarch64-darwin, ...)."""
    import platform
    machine = platform.machine().lower()
    arch = "aarch64" if machine in ("aarch64", "arm64") else "x86_64" if machine in ("amd64", "x86_64") else machine
    system = {"Linux": "linux", "Windows": "windows", "Darwin": "darwin"}.get(platform.system(),
                                                                            platform.system().lower())
    return f"{arch}-{system}"


def _start(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Integer":
        return str(int(v.start))
    return _num(v.start)


def array_description(rows: list[Variable]) -> str:
    """One description for the elements of an array: the element's with its index written
    as i when every element's differs by its index alone, else each element's, in order."""
    descs = [v.description for v in rows]
    if len(set(descs)) == 1:
        return descs[0]
    pattern = re.sub(r"\b1\b", "i", descs[0])
    if pattern != descs[0] and all(re.sub(rf"\b{k + 1}\b", "i", d) == pattern for k, d in enumerate(descs)):
        return f"{pattern} (i = 1..{len(descs)})"
    head = os.path.commonprefix(descs)
    tail = os.path.commonprefix([d[len(head):][::-1] for d in descs])[::-1]
    middles = [d[len(head):len(d) - len(tail)] for d in descs]
    if all(m and len(m) <= 24 for m in middles):
        return f"{head}[i]{tail}; [i] = " + ", ".join(f"{k + 1}: {m}" for k, m in enumerate(middles))
    return "; ".join(f"[{k + 1}] {d}" for k, d in enumerate(descs))


def fmi3_variables(variables: list[Variable]) -> list[tuple[ArrayVariable, list[Variable]]]:
    """The FMI 3.0 variables with their scalar rows."""
    return [(g, variables[g.first:g.first + g.length]) for g in array_groups(variables)]


def fmi3_dependencies(variables: list[Variable], attr: str) -> dict[str, list[int]]:
    """Per FMI 3.0 output: the value references of the variables its elements depend on
    (attr: "depends" while stepping, "init_depends" in Initialization Mode), in
    value-reference order."""
    groups = fmi3_variables(variables)
    vr_of = {v.name: g.first for g, rows in groups for v in rows}
    out = {}
    for g, rows in groups:
        if rows[0].causality == "output":
            out[g.name] = sorted({vr_of[d] for v in rows for d in getattr(v, attr)})
    return out


def cosim_element(model_identifier: str) -> ET.Element:
    return ET.Element("CoSimulation", {
        "modelIdentifier": model_identifier, "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
        "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
        "providesEvaluateDiscreteStates": "false"})


def model_description(variables: list[Variable], token: str, model_identifier: str, description: str,
                      cfg: WingConfig, log_categories: list[str]) -> bytes:
    """modelDescription.xml (FMI 3.0) of a native FMU from the scalar variable table."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model_identifier, "instantiationToken": token, "description": description,
        "author": "smartwing-fmu", "version": __version__,
        "generationTool": f"smartwing-fmu {__version__} (native C99 runtime, FMI 3.0)",
        "variableNamingConvention": "structured"})
    root.append(cosim_element(model_identifier))
    common_elements(root, variables, log_categories, cfg.fmu.stop_time, cfg.fmu.step_size, extra_units=("s",))
    mv = ET.SubElement(root, "ModelVariables")
    # the independent variable: value reference one past the table (the runtime returns
    # the instance's time for it and refuses to set it)
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(len(variables)),
                                  "description": "simulation time", "causality": "independent",
                                  "variability": "continuous", "unit": "s"})
    for g, rows in fmi3_variables(variables):
        v = rows[0]
        a = {"name": g.name, "valueReference": str(g.first),
             "description": array_description(rows) if g.is_array else v.description,
             "causality": v.causality, "variability": v.variability}
        if v.initial:
            a["initial"] = v.initial
        if v.type == "Real":
            a["unit"] = v.unit
        if v.start is not None and v.initial != "calculated":
            a["start"] = " ".join(_start(r) for r in rows)
        el = ET.SubElement(mv, FMI3_TYPE[v.type], a)
        if g.is_array:
            ET.SubElement(el, "Dimension", {"start": str(g.length)})
    ms = ET.SubElement(root, "ModelStructure")
    vr = {g.name: g.first for g, _ in fmi3_variables(variables)}
    for tag, attr in (("Output", "depends"), ("InitialUnknown", "init_depends")):
        for name, deps in fmi3_dependencies(variables, attr).items():
            ET.SubElement(ms, tag, {"valueReference": str(vr[name]), "dependencies": " ".join(map(str, deps))})
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def build_description(model_identifier: str, sources: list[str]) -> bytes:
    """sources/buildDescription.xml: one C99 source file set, the FMI headers from the
    importer, libm."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    fs = ET.SubElement(bc, "SourceFileSet", {"language": "C99"})
    for name in sources:
        ET.SubElement(fs, "SourceFile", {"name": name})
    ET.SubElement(bc, "Library", {"name": "m", "external": "true", "description": "the C maths library"})
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def variable_table_markdown(variables: list[Variable]) -> str:
    """The FMI 3.0 variables: name | value reference | type | dimension | causality |
    variability | unit | start | description."""
    lines = ["| name | vr | type | dimension | causality | variability | unit | start | description |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for g, rows in fmi3_variables(variables):
        v = rows[0]
        start = "" if v.start is None or v.initial == "calculated" else " ".join(
            _start(r) if r.type != "Real" else f"{float(r.start):.6g}" for r in rows)
        lines.append(f"| `{g.name}` | {g.first} | {FMI3_TYPE[v.type]} | {g.length if g.is_array else ''} | "
                     f"{v.causality} | {v.variability} | {v.unit} | {start} | "
                     f"{array_description(rows) if g.is_array else v.description} |")
    return "\n".join(lines)
