"""FMU export: the reduced plant and the RSS controller as two FMI 2.0 co-simulation
FMUs (pythonfmu), an SSP 1.0 file connecting them, and a build summary.

Pipeline: config -> aeroelastic model -> design (builder.design) -> FMU data (.npz and
variables.json into each FMU's resources) -> pythonfmu build -> modelDescription.xml
post-processing -> deterministic zip.

modelDescription.xml is rewritten from the variable table (builder.fmu_interface), since
pythonfmu writes start values with too few digits, no units and an incomplete
ModelStructure: UnitDefinitions and a unit on every Real, start values as repr(float)
(round-trips doubles), ModelStructure Outputs with their direct dependencies and
InitialUnknowns, DefaultExperiment, variableNamingConvention="structured", and a GUID
derived from the case's content (the canonical configuration, the package version and
the FMU kind: the same configuration gives the same GUID).  The zip is written with
sorted entries and fixed timestamps, so a rebuild is byte-identical on one machine.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import scipy.linalg as la

from . import __version__
from .aeroelastic import AeroelasticModel, build_aeroelastic
from .config import WingConfig
from .errors import ModelError
from .design import ControllerDesign, design_controller, design_report, report_summary, tip_nodes, tip_rows
from .fmu_interface import UNITS, Variable, connections, controller_variables, plant_variables, table_json

def _fmu_src() -> Path:
    """The slave sources (the top-level fmu_src package, installed alongside builder)."""
    from importlib import resources
    return Path(str(resources.files("fmu_src")))


FMU_SRC = _fmu_src()
PLANT_NAME, CONTROLLER_NAME = "SmartwingPlant", "SmartwingController"
PLANT_FILE, CONTROLLER_FILE, SSP_FILE = "smartwing_plant.fmu", "smartwing_controller.fmu", "smartwing.ssp"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_GUID_NAMESPACE = uuid.UUID("6c1f3a52-4f7e-4b8e-9a43-2f0d3c5e8b11")


# ----------------------------------------------------------------------------------
# FMU data
# ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class FmuData:
    """Everything the two FMUs ship, in SI units.

    plant      : A (N, N), B (N, ne), c (N,), V_trim (ne,) [V], C_out (ny, N), D_out (ny, ne),
                 y0 (ny,), roll_rate_design [rad/s]; x = [phi, dP, chi, chi'], N = 2 + 2 n
    controller : K (ne, 1 + 2n) [V per unit x'], B (1 + 2n, ne), W = (I + K B)^-1,
                 trim_per_rate (ne,) [V s/rad]
    plant_vars, controller_vars : the variable tables
    """

    plant: dict
    controller: dict
    plant_vars: list
    controller_vars: list


def fmu_data(cfg: WingConfig, model: AeroelasticModel, des: ControllerDesign) -> FmuData:
    red = des.reduced
    n, ne = red.n_modes, len(red.electrode_names)
    N = 2 + 2 * n
    Ar, Br = red.state_matrices()                        # x_r = [dP, chi, chi']
    A = np.zeros((N, N))
    A[0, 1] = 1.0                                        # phi' = dP + P_d
    A[1:, 1:] = Ar
    B = np.zeros((N, ne))
    B[1:] = Br
    c = np.zeros(N)
    c[0] = red.roll_rate
    V_trim = red.trim_voltage * red.roll_pattern
    S = tip_rows(model)
    ST, SR = S @ red.right, S @ red.static_residual
    tip_trim = np.asarray(model.twist_displacement)[tip_nodes(model), 2]
    acc_x = np.zeros((n, N))                              # chi'' = acc_x x + F dV
    acc_x[:, 2:2 + n] = -red.stiffness
    acc_x[:, 2 + n:] = -red.damping
    rows_C, rows_D, y0 = [], [], []

    def add(C, D, y=0.0):
        rows_C.append(C), rows_D.append(D), y0.append(y)
    e = np.eye(N)
    add(e[0], np.zeros(ne))                               # roll_angle
    add(e[1], np.zeros(ne), red.roll_rate)                # roll_rate
    add(-red.roll_a * e[1], red.roll_input)               # roll_acceleration
    for i in range(n):
        add(e[2 + i], np.zeros(ne))                       # chi
    for i in range(n):
        add(e[2 + n + i], np.zeros(ne))                   # chi'
    for i in range(n):
        add(acc_x[i], red.input[i])                       # chi''
    for k in range(2):                                    # tip w: trim + T chi + R_s dV
        row = np.zeros(N)
        row[2:2 + n] = ST[k]
        add(row, SR[k], tip_trim[k])
    for k in range(2):                                    # tip a: T chi''
        add(ST[k] @ acc_x, ST[k] @ red.input)
    for j in range(ne):                                   # V_held = V = V_trim + dV
        add(np.zeros(N), np.eye(ne)[j], V_trim[j])
    plant = {"A": A, "B": B, "c": c, "V_trim": V_trim, "C_out": np.array(rows_C), "D_out": np.array(rows_D),
             "y0": np.array(y0), "roll_rate_design": np.array(red.roll_rate)}
    K = des.gain
    ctrl = {"K": K, "B": Br, "W": np.linalg.inv(np.eye(ne) + K @ Br), "trim_per_rate": V_trim / red.roll_rate}
    pv = plant_variables(n, red.electrode_names, V_trim, red.roll_rate)
    cv = controller_variables(n, red.electrode_names, V_trim, red.roll_rate)
    n_out = sum(v.causality == "output" for v in pv)
    assert plant["C_out"].shape == (n_out, N), "plant output matrix out of step with the variable table"
    return FmuData(plant, ctrl, pv, cv)


def loop_condition(data: FmuData, h: float) -> dict:
    """Stability of the sampled acceleration loop at step h [s], both ways.

    Naive master (the controller uses the accelerations of the previous voltages): state
    [x_k, dV_{k-1}] with dV_k = -K (A_r x_k + B_r dV_{k-1}); its spectral radius must be
    < 1, and as h -> 0 it tends to max(rho(Phi), rho(K B)), so rho(K B) < 1 is the
    condition for small steps.  Compensated (the shipped default): dV_k = -(I + K B)^-1 K A_r x_k."""
    p, c = data.plant, data.controller
    A, B = p["A"][1:, 1:], p["B"][1:]                     # roll angle is a pure integrator: left out
    K = c["K"]
    n, m = A.shape[0], B.shape[1]
    Z = np.zeros((n + m, n + m))
    Z[:n, :n], Z[:n, n:] = A * h, B * h
    E = la.expm(Z)
    Phi, Gam = E[:n, :n], E[:n, n:]
    KB = K @ B
    naive = np.block([[Phi - Gam @ K @ A, -Gam @ KB], [-K @ A, -KB]])
    G = np.linalg.solve(np.eye(m) + KB, K @ A)
    comp = Phi - Gam @ G
    # Jacobi master (all FMUs step in parallel on the previous step's outputs, as fmpy's
    # SSP runner does): the compensated law acts one step late, dV_k = -G x_{k-1}.
    jacobi = np.block([[Phi, -Gam @ G], [np.eye(n), np.zeros((n, n))]])
    rho = lambda M: float(np.abs(np.linalg.eigvals(M)).max())
    return {"step_size_s": h, "rho_KB": rho(KB), "naive_spectral_radius": rho(naive),
            "naive_stable": rho(naive) < 1.0, "compensated_spectral_radius": rho(comp),
            "compensated_stable": rho(comp) < 1.0, "jacobi_spectral_radius": rho(jacobi),
            "jacobi_stable": rho(jacobi) < 1.0,
            "closed_loop_fastest_pole_per_s": float(np.abs(np.linalg.eigvals(
                np.linalg.solve(np.eye(n) + B @ K, A))).max())}


# ----------------------------------------------------------------------------------
# modelDescription.xml and packaging
# ----------------------------------------------------------------------------------

def _num(x: float) -> str:
    return repr(float(x))


def content_guid(cfg: WingConfig, kind: str) -> str:
    """uuid5 of the canonical configuration (every parsed setting), the package version and
    the FMU kind: the same configuration gives the same GUID."""
    canon = {"config": _canonical(cfg), "version": __version__, "kind": kind}
    digest = hashlib.sha256(json.dumps(canon, sort_keys=True, default=str).encode()).hexdigest()
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, digest)) + "}"


def _canonical(cfg: WingConfig) -> dict:
    d = {}
    for k in ("geometry", "mesh", "layers", "electrodes", "boundary", "flight", "aero", "roll", "damping",
              "reduction", "control", "fmu"):
        v = getattr(cfg, k)
        d[k] = [asdict(x) for x in v] if isinstance(v, tuple) else asdict(v)
    d["materials"] = {k: asdict(m) if hasattr(m, "__dataclass_fields__") else str(m) for k, m in cfg.materials.items()}
    return d


def model_description(pythonfmu_xml: bytes, variables: list[Variable], guid: str, description: str,
                      cfg: WingConfig) -> bytes:
    """Rewrite pythonfmu's modelDescription.xml from the variable table (module docstring)."""
    src = ET.fromstring(pythonfmu_xml)
    cosim = src.find("CoSimulation")
    logcats = src.find("LogCategories")
    attrs = {"fmiVersion": "2.0", "modelName": src.get("modelName"), "guid": guid, "description": description,
             "author": "smartwing-fmu", "version": __version__,
             "generationTool": f"smartwing-fmu {__version__} (pythonfmu {src.get('generationTool', '').split()[-1]})",
             "variableNamingConvention": "structured", "numberOfEventIndicators": "0"}
    root = ET.Element("fmiModelDescription", attrs)
    root.append(cosim)
    units = ET.SubElement(root, "UnitDefinitions")
    for name in sorted({v.unit for v in variables if v.type == "Real"}):
        u = ET.SubElement(units, "Unit", {"name": name})
        base = UNITS[name]
        if base:
            ET.SubElement(u, "BaseUnit", {k: str(e) for k, e in base.items()})
    if logcats is not None:
        root.append(logcats)
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": _num(cfg.fmu.stop_time),
                                              "stepSize": _num(cfg.fmu.step_size)})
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
    for v in variables:
        if v.causality == "output":
            ET.SubElement(outs, "Unknown", {"index": str(index[v.name]),
                                            "dependencies": " ".join(str(index[d]) for d in v.depends)})
    init = ET.SubElement(ms, "InitialUnknowns")
    for v in variables:
        if v.causality == "output":
            ET.SubElement(init, "Unknown", {"index": str(index[v.name])})
    ET.indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _npz_bytes(arrays: dict) -> bytes:
    """An .npz written deterministically (sorted names, fixed timestamps)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(arrays):
            a = io.BytesIO()
            np.lib.format.write_array(a, np.array(arrays[name], dtype=float),
                                      allow_pickle=False)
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
    entries["modelDescription.xml"] = model_description(entries["modelDescription.xml"], variables, guid,
                                                        description, cfg)
    dest.parent.mkdir(parents=True, exist_ok=True)
    _write_zip(dest, entries)
    return dest


def write_ssp(path: Path, plant_fmu: Path, controller_fmu: Path, data: FmuData, cfg: WingConfig) -> Path:
    """SSP 1.0: SystemStructure.ssd with the two components and their connections, and the
    two FMUs under resources/."""
    ns = "http://ssp-standard.org/SSP1/SystemStructureDescription"
    nc = "http://ssp-standard.org/SSP1/SystemStructureCommon"
    ET.register_namespace("ssd", ns)
    ET.register_namespace("ssc", nc)
    q = lambda t: f"{{{ns}}}{t}"
    root = ET.Element(q("SystemStructureDescription"), {"version": "1.0", "name": f"smartwing_{cfg.name}"})
    system = ET.SubElement(root, q("System"), {"name": "smartwing"})
    # Controller inputs the plant does not feed (the roll-rate command) become inputs of the
    # system, connected explicitly: every component input of the SSP is connected (fmpy's
    # SSP runner mis-wires an unconnected input to the previous connection's source).
    fed = {b_v for _, _, b, b_v in connections(data.plant_vars, data.controller_vars) if b == "controller"}
    free = [v for v in data.controller_vars if v.causality == "input" and v.name not in fed]
    if free:
        sc = ET.SubElement(system, q("Connectors"))
        for v in free:
            k = ET.SubElement(sc, q("Connector"), {"name": v.name, "kind": "input"})
            ET.SubElement(k, f"{{{nc}}}Real", {"unit": v.unit})
    elements = ET.SubElement(system, q("Elements"))
    for comp, fmu, table in (("plant", plant_fmu, data.plant_vars), ("controller", controller_fmu, data.controller_vars)):
        c = ET.SubElement(elements, q("Component"), {"name": comp, "type": "application/x-fmu-sharedlibrary",
                                                     "source": f"resources/{fmu.name}"})
        conns = ET.SubElement(c, q("Connectors"))
        for v in table:
            if v.causality in ("input", "output"):
                k = ET.SubElement(conns, q("Connector"), {"name": v.name, "kind": v.causality})
                ET.SubElement(k, f"{{{nc}}}{v.type}", {"unit": v.unit} if v.type == "Real" else {})
    cons = ET.SubElement(system, q("Connections"))
    for a, av, b, bv in connections(data.plant_vars, data.controller_vars):
        ET.SubElement(cons, q("Connection"), {"startElement": a, "startConnector": av, "endElement": b,
                                              "endConnector": bv})
    for v in free:
        ET.SubElement(cons, q("Connection"), {"startConnector": v.name, "endElement": "controller",
                                              "endConnector": v.name})
    ET.SubElement(root, q("DefaultExperiment"), {"startTime": "0.0", "stopTime": _num(cfg.fmu.stop_time)})
    ET.indent(root, "  ")
    ssd = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
    _write_zip(path, {"SystemStructure.ssd": ssd, f"resources/{plant_fmu.name}": plant_fmu.read_bytes(),
                      f"resources/{controller_fmu.name}": controller_fmu.read_bytes()})
    return path


# ----------------------------------------------------------------------------------
# The whole build
# ----------------------------------------------------------------------------------

def build(cfg: WingConfig, out_dir, progress=print) -> dict:
    """Run the offline chain for one case and write the FMUs, the SSP and the build summary
    (build_summary.json, design_report.json, design_summary.txt) into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    timings = {}

    def step(label, fn):
        progress(f"[{time.perf_counter() - t0:6.1f} s] {label} ...")
        t = time.perf_counter()
        r = fn()
        timings[label] = round(time.perf_counter() - t, 3)
        return r
    model = step("finite elements, aerodynamics, trim, deformed structure", lambda: build_aeroelastic(cfg))
    des = step("modal reduction and RSS-LQR design", lambda: design_controller(cfg, model))
    data = fmu_data(cfg, model, des)
    loop = loop_condition(data, cfg.fmu.step_size)
    guid = {kind: content_guid(cfg, kind) for kind in ("plant", "controller")}
    plant = step("plant FMU", lambda: build_fmu("smartwing_plant.py", "plant.npz", data.plant, data.plant_vars,
                                               guid["plant"], _plant_description(cfg, des), cfg,
                                               out / PLANT_FILE))
    ctrl = step("controller FMU", lambda: build_fmu("smartwing_controller.py", "controller.npz", data.controller,
                                                   data.controller_vars, guid["controller"],
                                                   f"RSS-LQR controller of the smart wing '{cfg.name}'", cfg,
                                                   out / CONTROLLER_FILE))
    ssp = step("SSP", lambda: write_ssp(out / SSP_FILE, plant, ctrl, data, cfg))
    rep = step("design report", lambda: design_report(cfg, model, des))
    rep["source"] = Path(cfg.source).name          # no machine-specific paths in fmus/
    (out / "design_report.json").write_text(json.dumps(rep, indent=1) + "\n")
    (out / "design_summary.txt").write_text(report_summary(rep) + "\n")
    summary = {"case": cfg.name, "source": Path(cfg.source).name, "version": __version__,
               "fmus": {"plant": plant.name, "controller": ctrl.name, "ssp": ssp.name},
               "guid": guid,
               "free_dof": model.n_free, "retained_modes": des.reduced.n_modes,
               "inputs": list(des.reduced.electrode_names), "trim_voltage_V": des.reduced.trim_voltage,
               "roll_rate_design_rad_per_s": des.reduced.roll_rate,
               "step_size_s": cfg.fmu.step_size, "stop_time_s": cfg.fmu.stop_time,
               "acceleration_loop": loop, "timings_s": timings,
               "total_s": round(time.perf_counter() - t0, 3),
               "closed_loop_max_real_per_s": rep["poles"]["closed_loop_max_real_per_s"],
               "peak_voltage_V": rep["manoeuvre"]["peak_voltage_V"], "voltage_limit_V": rep["voltage_limit_V"]}
    (out / "build_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "interface.md").write_text(interface_markdown(data, cfg))
    return summary


def interface_markdown(data: FmuData, cfg: WingConfig) -> str:
    """The FMU interface documentation, generated from the variable tables."""
    from .fmu_interface import markdown_table
    conns = connections(data.plant_vars, data.controller_vars)
    return "\n".join([
        f"# FMU interface ({cfg.name}; generated by `smartwing build` from builder/fmu_interface.py)", "",
        f"`{PLANT_FILE}` (model identifier `{PLANT_NAME}`) and `{CONTROLLER_FILE}` (`{CONTROLLER_NAME}`): FMI 2.0 "
        "co-simulation; value reference = row order. Sign conventions: roll rate positive right tip up; w "
        "positive up; chi are the mass-normalised real modal coordinates (kg^0.5 m).", "",
        "## Plant", "", markdown_table(data.plant_vars), "",
        "## Controller", "", markdown_table(data.controller_vars), "",
        f"## Connections ({len(conns)}, as in `{SSP_FILE}`)", "",
        "| from | to |", "| --- | --- |",
        *[f"| {a}.{av} | {b}.{bv} |" for a, av, b, bv in conns],
        f"| (system input) roll_rate_command | controller.roll_rate_command |", ""])


def _plant_description(cfg: WingConfig, des: ControllerDesign) -> str:
    return (f"Reduced aeroelastic smart wing '{cfg.name}': roll + {des.reduced.n_modes} nonorthogonal modal "
            f"coordinates, Mach {cfg.flight.mach:g}, q = {cfg.flight.dynamic_pressure:.1f} Pa")


def summary_text(s: dict) -> str:
    lp = s["acceleration_loop"]
    lines = [f"built {s['fmus']['plant']}, {s['fmus']['controller']}, {s['fmus']['ssp']} for '{s['case']}' "
             f"in {s['total_s']:.1f} s",
             f"  plant        {s['free_dof']} free DOF -> {s['retained_modes']} modes; inputs "
             f"{', '.join(s['inputs'])}; trim {s['trim_voltage_V']:.2f} V",
             f"  closed loop  max Re {s['closed_loop_max_real_per_s']:+.3f} 1/s; manoeuvre peak "
             f"{s['peak_voltage_V']:.1f} V (limit {s['voltage_limit_V']:.0f} V)",
             f"  accel. loop  at h = {lp['step_size_s'] * 1e3:g} ms: compensated spectral radius "
             f"{lp['compensated_spectral_radius']:.6f} ({'stable' if lp['compensated_stable'] else 'UNSTABLE'}); "
             f"naive one-step-delay master: rho(K B) = {lp['rho_KB']:.4g}, spectral radius "
             f"{lp['naive_spectral_radius']:.4g} ({'stable' if lp['naive_stable'] else 'UNSTABLE'}); Jacobi "
             f"master (law one step late): {lp['jacobi_spectral_radius']:.4g} "
             f"({'stable' if lp['jacobi_stable'] else 'UNSTABLE'})"]
    if not lp["naive_stable"]:
        lines.append("  WARNING      this design needs the controller's feedthrough compensation "
                     "(compensate_feedthrough = true, the default): with a naive master that feeds back the "
                     "previous step's accelerations the sampled loop is unstable at this step "
                     f"(spectral radius {lp['naive_spectral_radius']:.4g} >= 1)")
    return "\n".join(lines)
