"""Packaging: modelDescription.xml from the variable table, the FMU zip of each backend,
the SSP file of the pair and the interface table.

modelDescription.xml is written from the variable table: UnitDefinitions and a unit on
every Real, start values as repr(float) (round-trips doubles; pythonfmu alone writes too
few digits), ModelStructure Outputs and InitialUnknowns with their real dependencies
(builder.fmi.content), DefaultExperiment, variableNamingConvention="structured", and a
GUID derived from the case's content.  The zip is written with sorted entries and fixed
timestamps, so a rebuild is byte-identical on one machine.

* native: the C99 runtime of fmu_src/native compiled for the host (binaries/linux64, or
  win64/darwin64; builder.fmi.toolchain), its sources in sources/ (listed in
  <SourceFiles>, so an importer can compile them for its own platform) and the model data
  in resources/smartwing_data.bin.  Needs nothing but the FMU in the host.
* python (``--backend python``): pythonfmu slaves (fmu_src/*.py) with the data as
  resources/*.npz and variables.json.  Needs Python with numpy in the host.
"""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from .. import __version__
from ..config import WingConfig
from ..errors import ModelError
from . import fmi3
from .content import FmuData
from .interface import (CONTROLLER_FILE, CONTROLLER_NAME, DATA_FILE, PLANT_FILE, PLANT_NAME, SSP_FILE, Variable,
                        common_elements, connections, table_json, write_model_data)
from .interface import xml_number as _num
from .toolchain import FMU_SRC, NATIVE_MODEL, native_binaries, native_runtime, native_sources

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def model_description(variables: list[Variable], guid: str, model_name: str, description: str, cfg: WingConfig,
                      cosim: ET.Element, log_categories: list[str], generation_tool: str) -> bytes:
    """modelDescription.xml from the variable table (module docstring); cosim: the
    <CoSimulation> element of the backend."""
    attrs = {"fmiVersion": "2.0", "modelName": model_name, "guid": guid, "description": description,
             "author": "smartwing-fmu", "version": __version__, "generationTool": generation_tool,
             "variableNamingConvention": "structured", "numberOfEventIndicators": "0"}
    root = ET.Element("fmiModelDescription", attrs)
    root.append(cosim)
    common_elements(root, variables, log_categories, cfg.fmu.stop_time, cfg.fmu.step_size)
    mv = ET.SubElement(root, "ModelVariables")
    index = {}
    for vr, v in enumerate(variables):
        a = {"name": v.name, "valueReference": str(vr), "description": v.description, "causality": v.causality,
             "variability": v.variability}
        if v.initial:
            a["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", a)
        t = {}
        if v.type == "Real":
            t["unit"] = v.unit
        if v.start is not None and v.initial != "calculated":
            t["start"] = ("true" if v.start else "false") if v.type == "Boolean" else _num(v.start)
        ET.SubElement(sv, v.type, t)
        index[v.name] = vr + 1
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    init = ET.SubElement(ms, "InitialUnknowns")
    for v in variables:
        if v.causality == "output":
            ET.SubElement(outs, "Unknown", {"index": str(index[v.name]),
                                            "dependencies": " ".join(str(index[d]) for d in v.depends)})
    for v in variables:
        if v.causality == "output":
            ET.SubElement(init, "Unknown", {"index": str(index[v.name]),
                                            "dependencies": " ".join(str(index[d]) for d in v.init_depends)})
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _npz_bytes(arrays: dict) -> bytes:
    """An .npz written deterministically (sorted names, fixed timestamps)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(arrays):
            a = io.BytesIO()
            value = arrays[name]
            np.lib.format.write_array(a, np.array(value) if isinstance(value, str) else
                                      np.array(value, dtype=float), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", _ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, a.getvalue())
    return buf.getvalue()


def _write_zip(path: Path, entries: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, _ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, entries[name])


def build_fmu(script: str, data_name: str, arrays: dict, variables: list[Variable], guid: str, description: str,
              cfg: WingConfig, dest: Path) -> Path:
    """Stage script + runtime + data, run pythonfmu, post-process, write dest."""
    with tempfile.TemporaryDirectory(prefix="smartwing_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        shutil.copy2(FMU_SRC / script, stage / script)
        shutil.copy2(FMU_SRC / "smartwing_fmu_common.py", stage / "smartwing_fmu_common.py")
        (stage / "variables.json").write_text(table_json(variables))
        (stage / data_name).write_bytes(_npz_bytes(arrays))
        # pythonfmu runs in a fresh interpreter: in a process that has loaded a pythonfmu
        # FMU, `pythonfmu` (and our slave modules) may be the FMU's own copies from its
        # resources folder, which ship without the binaries that a build needs.
        code = ("import sys; from pathlib import Path; from pythonfmu.builder import FmuBuilder; "
                "s = Path(sys.argv[1]); print(FmuBuilder.build_FMU(s / sys.argv[2], dest=Path(sys.argv[3]), "
                "project_files=[s / f for f in sys.argv[4:]], canGetAndSetFMUstate=True, "
                "canSerializeFMUstate=True, canHandleVariableCommunicationStepSize=True))")
        proc = subprocess.run([sys.executable, "-c", code, str(stage), script, str(Path(tmp) / "out"),
                               "smartwing_fmu_common.py", "variables.json", data_name],
                              capture_output=True, text=True, cwd=tmp)
        if proc.returncode != 0:
            raise ModelError(f"pythonfmu could not build {script}: {proc.stderr.strip()[-2000:]}")
        built = Path(proc.stdout.strip().splitlines()[-1])
        with zipfile.ZipFile(built) as z:
            entries = {n: z.read(n) for n in z.namelist() if not n.endswith("/")}
    src = ET.fromstring(entries["modelDescription.xml"])
    cats = [c.get("name") for c in src.findall("LogCategories/Category")]
    tool = f"smartwing-fmu {__version__} (pythonfmu {src.get('generationTool', '').split()[-1]})"
    entries["modelDescription.xml"] = model_description(variables, guid, src.get("modelName"), description, cfg,
                                                        src.find("CoSimulation"), cats, tool)
    dest.parent.mkdir(parents=True, exist_ok=True)
    _write_zip(dest, entries)
    return dest


LOG_CATEGORIES = ("logStatusWarning", "logStatusError", "logAll")
"""The native FMUs' log categories: warnings (the controller's timing class, the step it designed
for, every health change), errors, and logAll (info messages, with debug logging on)."""


def native_cosim_element(model_identifier: str, kind: str) -> ET.Element:
    cosim = ET.Element("CoSimulation", {
        "modelIdentifier": model_identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cosim, "SourceFiles")
    for name in native_runtime(2) + (NATIVE_MODEL[kind],):
        ET.SubElement(files, "File", {"name": name})
    return cosim


def build_native_fmu(kind: str, model_identifier: str, arrays: dict, variables: list[Variable], guid: str,
                     description: str, cfg: WingConfig, dest: Path, compiler: list[str] | None,
                     cross: bool = False) -> Path:
    """One native FMU of FMI version cfg.fmu.fmi_version: modelDescription.xml,
    binaries/, sources/ (FMI 3.0: with buildDescription.xml),
    resources/smartwing_data.bin."""
    fmi = cfg.fmu.fmi_version
    if fmi == 3:
        md = fmi3.model_description(variables, guid, model_identifier, description, cfg, list(LOG_CATEGORIES))
    else:
        md = model_description(variables, guid, model_identifier, description, cfg,
                               native_cosim_element(model_identifier, kind), list(LOG_CATEGORIES),
                               f"smartwing-fmu {__version__} (native C99 runtime)")
    entries = {"modelDescription.xml": md}
    entries.update(native_binaries(kind, model_identifier, compiler, cross, fmi))
    entries.update({f"sources/{name}": raw for name, raw in native_sources(kind, fmi).items()})
    if fmi == 3:
        entries["sources/buildDescription.xml"] = fmi3.build_description(
            model_identifier, list(native_runtime(3) + (NATIVE_MODEL[kind],)))
    entries[f"resources/{DATA_FILE}"] = write_model_data(kind, guid, variables, arrays)
    dest.parent.mkdir(parents=True, exist_ok=True)
    _write_zip(dest, entries)
    return dest


OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"


def write_ssp(path: Path, plant_fmu: Path, controller_fmu: Path, data: FmuData, cfg: WingConfig) -> Path:
    """SSP 1.0: SystemStructure.ssd with the two components and their connections, and the
    two FMUs under resources/.

    Portable across importers: every connection runs between two components (libcosim
    refuses a connection from a system connector); each component lists its outputs and
    only the inputs that are connected, so the roll-rate command keeps the controller's
    start value (an importer that drives every listed input, as fmpy's SSP runner does
    from 0, or OMSimulator with an unset system input, would otherwise override it); the
    system carries OMSimulator's annotation of its fixed-step master (stepSize =
    [fmu] step_size)."""
    ns = "http://ssp-standard.org/SSP1/SystemStructureDescription"
    nc = "http://ssp-standard.org/SSP1/SystemStructureCommon"
    ET.register_namespace("ssd", ns)
    ET.register_namespace("ssc", nc)
    ET.register_namespace("oms", OMS_NS)
    q = lambda t: f"{{{ns}}}{t}"
    root = ET.Element(q("SystemStructureDescription"), {"version": "1.0", "name": f"smartwing_{cfg.name}"})
    system = ET.SubElement(root, q("System"), {"name": "smartwing"})
    conns = connections(data.plant_vars, data.controller_vars)
    fed = {(b, b_v) for _, _, b, b_v in conns}
    elements = ET.SubElement(system, q("Elements"))
    for comp, fmu, table in (("plant", plant_fmu, data.plant_vars), ("controller", controller_fmu, data.controller_vars)):
        c = ET.SubElement(elements, q("Component"), {"name": comp, "type": "application/x-fmu-sharedlibrary",
                                                     "source": f"resources/{fmu.name}"})
        cons = ET.SubElement(c, q("Connectors"))
        for v in table:
            if v.causality == "output" or (v.causality == "input" and (comp, v.name) in fed):
                k = ET.SubElement(cons, q("Connector"), {"name": v.name, "kind": v.causality})
                ET.SubElement(k, f"{{{nc}}}{v.type}", {"unit": v.unit} if v.type == "Real" else {})
    cons = ET.SubElement(system, q("Connections"))
    for a, av, b, bv in conns:
        ET.SubElement(cons, q("Connection"), {"startElement": a, "startConnector": av, "endElement": b,
                                              "endConnector": bv})
    ann = ET.SubElement(ET.SubElement(system, q("Annotations")), f"{{{nc}}}Annotation", {"type": "org.openmodelica"})
    info = ET.SubElement(ET.SubElement(ann, f"{{{OMS_NS}}}Annotations"), f"{{{OMS_NS}}}SimulationInformation")
    ET.SubElement(info, f"{{{OMS_NS}}}FixedStepMaster", {"description": "oms-ma", "stepSize": _num(cfg.fmu.step_size),
                                                         "absoluteTolerance": "0.0001", "relativeTolerance": "0.0001"})
    ET.SubElement(root, q("DefaultExperiment"), {"startTime": "0.0", "stopTime": _num(cfg.fmu.stop_time)})
    ET.indent(root, "  ")
    ssd = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
    _write_zip(path, {"SystemStructure.ssd": ssd, f"resources/{plant_fmu.name}": plant_fmu.read_bytes(),
                      f"resources/{controller_fmu.name}": controller_fmu.read_bytes()})
    return path


def interface_markdown(data: FmuData, cfg: WingConfig) -> str:
    """The FMU interface documentation of the build, generated from the variable tables:
    the FMI version built first; the FMI 2.0 scalars and the FMI 3.0 arrays are the same
    table (value references differ: FMI 2.0 numbers every scalar, FMI 3.0 every variable
    by the row of its first element)."""
    from .interface import markdown_table
    fmi = cfg.fmu.fmi_version
    conns = connections(data.plant_vars, data.controller_vars)
    conns3 = sorted({(a, av.split("[")[0], b, bv.split("[")[0]) for a, av, b, bv in conns},
                    key=lambda c: (c[0] != "plant", c[1]))
    fmi2_part = [
        "## FMI 2.0 (`[fmu] fmi_version = 2`): scalar variables, value reference = row", "",
        "### Plant", "", markdown_table(data.plant_vars), "",
        "### Controller", "", markdown_table(data.controller_vars), "",
        f"### Connections ({len(conns)} scalars, as in `{SSP_FILE}`)", "",
        "| from | to |", "| --- | --- |", *[f"| {a}.{av} | {b}.{bv} |" for a, av, b, bv in conns], "",
        "`controller.roll_rate_command` is left unconnected in the SSP: it keeps its start value (the design "
        "rate) unless the importer sets or connects it.", ""]
    fmi3_part = [
        "## FMI 3.0 (`[fmu] fmi_version = 3`, `smartwing build --fmi 3`): array variables", "",
        "Arrays are Float64 with a `<Dimension>`; get and set move all their elements. No SSP is written "
        "(SSP 1.0 has no array connectors and no FMI 3.0 components): connect the pair as below.", "",
        "### Plant", "", fmi3.variable_table_markdown(data.plant_vars), "",
        "### Controller", "", fmi3.variable_table_markdown(data.controller_vars), "",
        f"### Connections ({len(conns3)} variables, {len(conns)} values)", "",
        "| from | to |", "| --- | --- |", *[f"| {a}.{av} | {b}.{bv} |" for a, av, b, bv in conns3], "",
        "`controller.roll_rate_command` is left unconnected: it keeps its start value (the design rate).", ""]
    return "\n".join([
        f"# FMU interface ({cfg.name}; generated by `smartwing build` from builder/fmi/interface.py)", "",
        f"`{PLANT_FILE}` (model identifier `{PLANT_NAME}`) and `{CONTROLLER_FILE}` (`{CONTROLLER_NAME}`): "
        f"co-simulation, this build FMI {fmi}.0. Sign conventions: roll rate positive right tip up; w positive "
        "up; chi are the mass-normalised real modal coordinates (kg^0.5 m).", "",
        *(fmi2_part + fmi3_part if fmi == 2 else fmi3_part + fmi2_part)])
