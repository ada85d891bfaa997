"""FMU export: the reduced plant and the RSS controller as two FMI 2.0 co-simulation
FMUs, an SSP 1.0 file connecting them, and a build summary.

Two backends, built from the same variable table (builder.fmu_interface) and the same
matrices (fmu_data):

* native (the default): the C99 runtime of fmu_src/native compiled for the host
  (binaries/linux64, or win64/darwin64), its sources in sources/ (listed in
  <SourceFiles>, so an importer can compile them for its own platform) and the model
  data in resources/smartwing_data.bin.  Needs nothing but the FMU in the host.
* python (``--backend python``): pythonfmu slaves (fmu_src/*.py) with the data as
  resources/*.npz and variables.json.  Needs Python with numpy in the host.

Pipeline: config -> aeroelastic model -> design (builder.design) -> FMU data -> compile
(native) or pythonfmu build (python) -> modelDescription.xml from the variable table ->
deterministic zip.

modelDescription.xml is written from the variable table: UnitDefinitions and a unit on
every Real, start values as repr(float) (round-trips doubles; pythonfmu alone writes too
few digits), ModelStructure Outputs and InitialUnknowns with their real dependencies
(from the sparsity of the output matrices), DefaultExperiment,
variableNamingConvention="structured", and a GUID derived from the case's content (the
canonical configuration, the package version, the FMU kind and the backend: the same
configuration gives the same GUID).  The zip is written with sorted entries and fixed
timestamps, so a rebuild is byte-identical on one machine.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
import zipfile
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from . import __version__
from .aeroelastic import AeroelasticModel, build_aeroelastic
from .config import WingConfig
from .errors import ModelError, SmartwingError
from .design import (ControllerDesign, design_controller, design_report, failed_checks, report_summary, tip_nodes,
                     tip_rows)
from .sampled import continuous_law, plot_stability_map
from . import fmi3
from .fmi3 import PLATFORMS3, host_platform_tuple
from .estimator import estimator_gain
from .fmu_interface import (DATA_FILE, Variable, common_elements, connections, controller_variables,
                            plant_variables, sensor_port, table_json, value_references, write_model_data)
from .sensors import measurement
from .fmu_interface import xml_number as _num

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
    controller : the law V = T P_cmd - K1 m + K2 V_held + K3 V_prev (controller_law):
                 T (ne,) [V s/rad], K1 (ne, 1 + 2n), K2, K3 (ne, ne), their *_naive
                 versions, trim_per_rate (ne,) [V s/rad], V_limit [V], step_range [s],
                 law, master
    plant_native, controller_native : the arrays of the native runtime's data file
                 (fmu_interface.MODEL_DATA: the above plus the value references)
    plant_vars, controller_vars : the variable tables, with the real dependencies
    """

    plant: dict
    controller: dict
    plant_vars: list
    controller_vars: list
    plant_native: dict
    controller_native: dict


def fmu_data(cfg: WingConfig, model: AeroelasticModel, des: ControllerDesign,
             measured_basis: np.ndarray | None = None) -> FmuData:
    """The plant is the design's truth plant (des.truth_plant: [fmu] plant_modes
    coordinates, the design model's first), with the sensor signals of des.sensors as
    outputs (and a noise input per sensor); the controller is the design's sampled law on
    the sensors (des.estimator) or on the measured state derivative.

    measured_basis: (n_p, n_p) W; the plant's chi, chi_dot and chi_ddot outputs become W chi,
    W chi', W chi'' (the coordinates of another design's modal filter, for a perturbed
    plant run with a nominal controller: builder.study); None: W = I."""
    red, plant_red = des.reduced, des.truth_plant
    n, ne = plant_red.n_modes, len(red.electrode_names)
    sensors = des.sensors.specs if des.sensors is not None else ()
    ns = len(sensors)
    W = np.eye(n) if measured_basis is None else np.asarray(measured_basis, dtype=float)
    if W.shape != (n, n):
        raise ValueError(f"measured_basis: shape {W.shape} given, ({n}, {n}) required")
    N = 2 + 2 * n
    Ar, Br = plant_red.state_matrices()                  # x_r = [dP, chi, chi']
    A = np.zeros((N, N))
    A[0, 1] = 1.0                                        # phi' = dP + P_d
    A[1:, 1:] = Ar
    # inputs [V (ne); noise (ns)]: the noise enters the sensor outputs only
    B = np.zeros((N, ne + ns))
    B[1:, :ne] = Br
    c = np.zeros(N)
    c[0] = red.roll_rate
    V_trim = red.trim_voltage * red.roll_pattern
    S = tip_rows(model)
    ST, SR = S @ plant_red.right, S @ plant_red.static_residual
    tip_trim = np.asarray(model.twist_displacement)[tip_nodes(model), 2]
    acc_x = np.zeros((n, N))                              # chi'' = acc_x x + F dV
    acc_x[:, 2:2 + n] = -plant_red.stiffness
    acc_x[:, 2 + n:] = -plant_red.damping
    rows_C, rows_D, y0 = [], [], []
    no_noise = np.zeros(ns)

    def add(C, D, y=0.0, noise=no_noise):
        rows_C.append(C), rows_D.append(np.concatenate([D, noise])), y0.append(y)
    e = np.eye(N)
    add(e[0], np.zeros(ne))                               # roll_angle
    add(e[1], np.zeros(ne), red.roll_rate)                # roll_rate
    add(-red.roll_a * e[1], red.roll_input)               # roll_acceleration
    for i in range(n):
        add(W[i] @ e[2:2 + n], np.zeros(ne))              # chi
    for i in range(n):
        add(W[i] @ e[2 + n:], np.zeros(ne))               # chi'
    for i in range(n):
        add(W[i] @ acc_x, W[i] @ plant_red.input)         # chi''
    for k in range(2):                                    # tip w: trim + T chi + R_s dV
        row = np.zeros(N)
        row[2:2 + n] = ST[k]
        add(row, SR[k], tip_trim[k])
    for k in range(2):                                    # tip a: T chi''
        add(ST[k] @ acc_x, ST[k] @ plant_red.input)
    for j in range(ne):                                   # V_held = V = V_trim + dV
        add(np.zeros(N), np.eye(ne)[j], V_trim[j])
    if ns:                                                # sensors (builder.sensors) + noise
        Cs, Ds, off = measurement(plant_red, des.sensors)
        for k in range(ns):
            add(np.concatenate([[0.0], Cs[k]]), Ds[k], off[k], np.eye(ns)[k])
    plant = {"A": A, "B": B, "c": c, "V_trim": np.concatenate([V_trim, np.zeros(ns)]), "C_out": np.array(rows_C),
             "D_out": np.array(rows_D), "y0": np.array(y0), "roll_rate_design": np.array(red.roll_rate)}
    ctrl_sensors = sensors if des.estimator is not None else None
    ideal = des.estimator is not None and des.estimator.ideal
    ctrl = controller_law(des, red.state_matrices()[1], V_trim / red.roll_rate)
    pv = plant_variables(n, red.electrode_names, V_trim, red.roll_rate, sensors)
    cv = controller_variables(red.n_modes, red.electrode_names, V_trim, red.roll_rate, ctrl_sensors, ideal)
    outputs = [v.name for v in pv if v.causality == "output"]
    assert plant["C_out"].shape == (len(outputs), N), "plant output matrix out of step with the variable table"
    V_names = [v.name for v in pv if v.causality == "input"]
    x0_names = ["roll_angle_0", "roll_rate_0"] + [f"chi_0[{i + 1}]" for i in range(n)] + \
        [f"chi_dot_0[{i + 1}]" for i in range(n)]
    x0_offset = np.zeros(N)
    x0_offset[1] = -red.roll_rate                         # dP(0) = roll_rate_0 - P_d
    plant_native = {**{k: plant[k] for k in ("A", "B", "c", "V_trim", "C_out", "D_out", "y0")},
                    "vr_V": value_references(pv, V_names), "vr_out": value_references(pv, outputs),
                    "x0_vr": value_references(pv, x0_names), "x0_offset": x0_offset}
    pv = _with_dependencies(pv, outputs, plant["C_out"], plant["D_out"], x0_names, V_names)
    if ctrl_sensors is None:
        nr = red.n_modes
        m_names = ["roll_acceleration"] + [f"chi_dot[{i + 1}]" for i in range(nr)] + \
            [f"chi_ddot[{i + 1}]" for i in range(nr)]
    elif ideal:
        nr = red.n_modes
        m_names = ["roll_rate"] + [f"chi[{i + 1}]" for i in range(nr)] + [f"chi_dot[{i + 1}]" for i in range(nr)]
    else:
        m_names = [sensor_port(sp.name) for sp in ctrl_sensors]
    ctrl_native = {**ctrl, "vr_cmd": value_references(cv, ["roll_rate_command"]),
                   "vr_m": value_references(cv, m_names),
                   "vr_held": value_references(cv, [f"V_held[{j + 1}]" for j in range(ne)]),
                   "vr_V": value_references(cv, [f"V[{j + 1}]" for j in range(ne)]),
                   "vr_compensate": value_references(cv, ["compensate_feedthrough"]),
                   "vr_saturated": value_references(cv, ["saturated"]),
                   "vr_saturated_steps": value_references(cv, ["saturated_steps"]),
                   "vr_estimate": (value_references(cv, ["roll_rate_estimate"]) if ctrl_sensors is not None
                                   else np.zeros(1))}
    # The controller's outputs are sampled: no direct feedthrough at the FMI level; before
    # the first step V is the trim of the command, clipped (saturated with it), and the
    # count of saturated steps is 0.
    cv = [replace(v, init_depends=("roll_rate_command",) if v.causality == "output" and (
        v.name == "saturated" or (v.name.startswith("V[") and ctrl["trim_per_rate"][int(v.name[2:-1]) - 1] != 0))
        else ()) for v in cv]
    return FmuData(plant, ctrl, pv, cv, plant_native, ctrl_native)


def controller_law(des: ControllerDesign, B: np.ndarray, trim_per_rate: np.ndarray) -> dict:
    """The controller FMU's data (fmu_interface.MODEL_DATA["controller"] without the value
    references): the gains of V = T P_cmd - K1 m + K2 V_held + K3 V_prev from the loop
    that runs (builder.sampled), for compensate_feedthrough = true and false, the voltage
    limit and the accepted steps: the design step to a relative 1e-9 for the sampled law,
    up to the largest stable step for the continuous one."""
    loop = des.loop
    A = des.rss.A
    g = loop.port_gains(trim_per_rate, A, B)
    ne = B.shape[1]
    if loop.law == "continuous":
        # naive: the law on the measured accelerations as they are, V = V_trim - K m
        naive = {"T": trim_per_rate, "K1": des.gain, "K2": np.zeros((ne, ne)), "K3": np.zeros((ne, ne))}
        steps = [0.0, des.largest_stable_step]
    else:
        naive = {"T": trim_per_rate, "K1": g["K1"], "K2": np.zeros((ne, ne)), "K3": g["K3"]}
        steps = [loop.h * (1 - STEP_RTOL), loop.h * (1 + STEP_RTOL)]
    out = {**g, **{f"{k}_naive": v for k, v in naive.items()}, "trim_per_rate": trim_per_rate,
           "V_limit": np.array([des.voltage_limit]), "step_range": np.array(steps), "law": loop.law,
           "master": loop.master}
    return {**out, **estimator_law(des, trim_per_rate, len(g["K1"][0]) if des.estimator is None else None)}


def estimator_law(des: ControllerDesign, trim_per_rate: np.ndarray, n_measured: int | None) -> dict:
    """The estimator entries of the controller data (fmu_interface.MODEL_DATA).  With
    sensors: V = T P_cmd + v0 - K_est x^ + K3 V_prev with the deviations taken from the
    commanded trim, x^ - x_eq(P_cmd), x_eq(P) = g (P - P_d), g = -A^-1 B trim_per_rate (the
    trimmed roll at P of the design model), so
    T = (I + K_u) trim_per_rate + K_x g, v0 = -K_x g P_d, K3 = -K_u; T, K1 = K2 = 0 replace
    the state-feedback gains (and their naive versions: the naive estimator only drops
    D dV).  n_measured: the number of measured signals of a state-feedback law (the
    est_* entries are then placeholders)."""
    red, loop, est = des.reduced, des.loop, des.estimator
    ne = len(red.electrode_names)
    V_trim_d = red.trim_voltage * red.roll_pattern
    if est is None:
        z = np.zeros((1, 1))
        return {"n_est": np.array([0.0]), "est_Phi": z, "est_Gamma": np.zeros((1, ne)),
                "est_C": np.zeros((n_measured, 1)), "est_D": np.zeros((n_measured, ne)),
                "est_L": np.zeros((1, n_measured)), "est_J": np.zeros((1, n_measured)),
                "m_offset": np.zeros(n_measured), "K_est": np.zeros((ne, 1)), "v0": np.zeros(ne),
                "V_trim_d": V_trim_d, "P_design": np.array([red.roll_rate])}
    A, B = red.state_matrices()
    g = -np.linalg.solve(A, B @ trim_per_rate)
    T = (np.eye(ne) + loop.K_u) @ trim_per_rate + loop.K_x @ g
    ns = est.C.shape[0]
    zeros = {"K1": np.zeros((ne, ns)), "K2": np.zeros((ne, ne)), "K3": -loop.K_u, "T": T}
    return {**zeros, **{f"{k}_naive": v for k, v in zeros.items()},
            "n_est": np.array([float(est.n_states)]), "est_Phi": est.Phi, "est_Gamma": est.Gamma, "est_C": est.C,
            "est_D": est.D, "est_L": est.L, "est_J": est.J, "m_offset": est.offset,
            "K_est": estimator_gain(loop, red.n_modes, est.n_modes), "v0": -loop.K_x @ g * red.roll_rate,
            "V_trim_d": V_trim_d, "P_design": np.array([red.roll_rate]),
            # the estimator's model is the ZOH at the design step: it holds at that step only
            "step_range": np.array([loop.h * (1 - STEP_RTOL), loop.h * (1 + STEP_RTOL)])}


STEP_RTOL = 1e-9
"""A sampled controller accepts its design step to this relative tolerance."""


def _with_dependencies(variables: list[Variable], outputs: list[str], C_out: np.ndarray, D_out: np.ndarray,
                       x0_names: list[str], V_names: list[str]) -> list[Variable]:
    """The plant's real dependencies, from the sparsity of y = C_out x + D_out dV + y0:
    Outputs (during stepping) on the inputs V with D_out[i, j] != 0; InitialUnknowns on
    those and on the parameters that start the states with C_out[i, k] != 0.  The table's
    declared `depends` is an upper bound: a computed dependency outside it is a bug."""
    row = {name: i for i, name in enumerate(outputs)}
    position = {w.name: k for k, w in enumerate(variables)}     # FMI lists dependencies in table order
    out = []
    for v in variables:
        if v.causality != "output":
            out.append(v)
            continue
        i = row[v.name]
        dep = tuple(V_names[j] for j in np.flatnonzero(D_out[i]))
        assert set(dep) <= set(v.depends), f"{v.name} depends on {dep}, declared {v.depends}"
        init = set(dep) | {x0_names[k] for k in np.flatnonzero(C_out[i])}
        out.append(replace(v, depends=dep, init_depends=tuple(sorted(init, key=position.get))))
    return out


def loop_condition(des: ControllerDesign, h: float) -> dict:
    """Stability of the continuous-time RSS law K sampled at step h [s], every way.

    Compensated (the controller removes the plant's feedthrough with V_held): the sampled
    loop of builder.sampled.continuous_law, u_k = -(I + K B)^-1 K A x_k, under a
    Gauss-Seidel master and under a Jacobi one (the law one step late).  Naive (the
    controller uses the accelerations of the previous voltages as they are): state
    [x_k, dV_{k-1}] with dV_k = -K (A x_k + B dV_{k-1}); its spectral radius must be < 1,
    and as h -> 0 it tends to max(rho(Phi), rho(K B)), so rho(K B) < 1 is the condition
    for small steps."""
    rss = des.rss
    A, B, K = rss.A, rss.B, rss.K
    loop = continuous_law(A, B, rss.Q, rss.R, K, h, "gauss-seidel")
    Phi, Gam = loop.Phi, loop.Gamma
    KB = K @ B
    naive = np.block([[Phi - Gam @ K @ A, -Gam @ KB], [-K @ A, -KB]])
    rho = lambda M: float(np.abs(np.linalg.eigvals(M)).max())
    comp, jacobi = loop.spectral_radius_under("gauss-seidel"), loop.spectral_radius_under("jacobi")
    return {"step_size_s": h, "rho_KB": rho(KB), "naive_spectral_radius": rho(naive),
            "naive_stable": rho(naive) < 1.0, "compensated_spectral_radius": comp,
            "compensated_stable": comp < 1.0, "jacobi_spectral_radius": jacobi, "jacobi_stable": jacobi < 1.0,
            "closed_loop_fastest_pole_per_s": float(np.abs(np.linalg.eigvals(rss.closed_loop)).max())}


# ----------------------------------------------------------------------------------
# modelDescription.xml and packaging
# ----------------------------------------------------------------------------------

def content_guid(cfg: WingConfig, kind: str, backend: str = "native") -> str:
    """uuid5 of the canonical configuration (every parsed setting), the package version,
    the FMU kind and the backend: the same configuration gives the same GUID."""
    canon = {"config": canonical_config(cfg), "version": __version__, "kind": kind}
    if backend != "python":                  # the python backend keeps the GUIDs it always had
        canon["backend"] = backend
    digest = hashlib.sha256(json.dumps(canon, sort_keys=True, default=str).encode()).hexdigest()
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, digest)) + "}"


def canonical_config(cfg: WingConfig) -> dict:
    """Every parsed setting of a case as JSON-ready data (the materials as used)."""
    d = {}
    for k in ("geometry", "mesh", "layers", "electrodes", "boundary", "flight", "aero", "roll", "damping",
              "reduction", "control", "fmu", "sensors"):
        v = getattr(cfg, k)
        d[k] = [asdict(x) for x in v] if isinstance(v, tuple) else asdict(v)
    d["materials"] = {k: asdict(m) if hasattr(m, "__dataclass_fields__") else str(m) for k, m in cfg.materials.items()}
    return d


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


# ----------------------------------------------------------------------------------
# The native backend: compile fmu_src/native, package binaries, sources and data
# ----------------------------------------------------------------------------------

class CompilerError(SmartwingError, RuntimeError):
    """No C compiler was found, or the native runtime did not compile."""


NATIVE_HEADERS = ("smartwing_runtime.h", "smartwing_instance.h")
NATIVE_MODEL = {"plant": "smartwing_plant.c", "controller": "smartwing_controller.c"}
# FMI 2.0 platform folder -> (shared-library suffix, zig target when cross-compiling)
PLATFORMS = {"linux64": (".so", "x86_64-linux-gnu"), "win64": (".dll", "x86_64-windows-gnu"),
             "darwin64": (".dylib", "x86_64-macos")}


def native_runtime(fmi: int = 2) -> tuple[str, ...]:
    """The runtime's C files for an FMI version: its thin layer and the shared instance,
    data reader and linear algebra."""
    return (f"smartwing_fmi{fmi}.c", "smartwing_instance.c", "smartwing_data.c", "smartwing_linalg.c")


def platforms(fmi: int = 2) -> dict[str, tuple[str, str]]:
    """platform folder -> (library suffix, zig target): FMI 2.0 folders or FMI 3.0 tuples."""
    return PLATFORMS if fmi == 2 else PLATFORMS3
CFLAGS = ("-std=c99", "-O2", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror", "-pedantic")
LOG_CATEGORIES = ("logStatusError", "logAll")


def host_platform(fmi: int = 2) -> str:
    """The platform folder of this machine: FMI 2.0 (linux64, win64, darwin64) or FMI 3.0
    (x86_64-linux, ...)."""
    import platform
    if fmi == 3:
        return host_platform_tuple()
    system = {"Linux": "linux", "Windows": "win", "Darwin": "darwin"}.get(platform.system(), platform.system().lower())
    return f"{system}64"


def find_c_compiler() -> list[str] | None:
    """The C compiler to build the host binary with: $CC, else the first of cc, gcc,
    clang on PATH; None if there is none."""
    import shlex
    if os.environ.get("CC"):
        cmd = shlex.split(os.environ["CC"])
        if cmd and shutil.which(cmd[0]):
            return cmd
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def zig_cc() -> list[str] | None:
    """zig's C compiler from the optional [cross] extra (PyPI ziglang), or None."""
    import importlib.util
    if importlib.util.find_spec("ziglang") is None:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def fmi_headers() -> Path:
    """The FMI 2.0 and 3.0 headers that the installed fmpy ships (fmpy/c-code)."""
    import fmpy
    path = Path(fmpy.__file__).parent / "c-code"
    for header in ("fmi2Functions.h", "fmi3Functions.h"):
        if not (path / header).is_file():
            raise CompilerError(f"the FMI header {header} is not in {path} (fmpy installation incomplete)")
    return path


def native_sources(kind: str, fmi: int = 2) -> dict[str, bytes]:
    """sources/ of a native FMU: the runtime, its headers and the one model file."""
    names = NATIVE_HEADERS + native_runtime(fmi) + (NATIVE_MODEL[kind],)
    return {name: (FMU_SRC / "native" / name).read_bytes() for name in names}


def compile_native(kind: str, model_identifier: str, platform: str, compiler: list[str], target: str | None = None,
                   extra_flags: tuple[str, ...] = (), fmi: int = 2) -> bytes:
    """Compile the runtime (FMI `fmi`) and the model file of `kind` into one shared
    library for `platform` (warnings are errors) and return its bytes."""
    suffix = platforms(fmi)[platform][0]
    files = native_sources(kind, fmi)
    out = f"{model_identifier}{suffix}"
    cmd = list(compiler) + (["-target", target] if target else []) + list(CFLAGS) + list(extra_flags)
    if "win" not in platform:
        cmd.append("-fPIC")
    # the FMI headers as system headers: the standard's own fmi3FunctionTypes.h declares
    # two callbacks without a prototype, which clang -pedantic flags; our code stays -Werror
    cmd += ["-I.", "-isystem", str(fmi_headers()), "-o", out] + [n for n in files if n.endswith(".c")] + ["-lm"]
    cached = _binary_cache(cmd, files, compiler)
    if cached is not None and cached.is_file():
        return cached.read_bytes()
    with tempfile.TemporaryDirectory(prefix="smartwing_cc_") as tmp:
        src = Path(tmp)
        for name, raw in files.items():
            (src / name).write_bytes(raw)
        try:
            proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CompilerError(f"{' '.join(compiler)} failed to run: {exc}") from None
        if proc.returncode != 0:
            raise CompilerError(f"compiling the native {kind} runtime for {platform} with {' '.join(compiler)} "
                                f"failed:\n{(proc.stderr or proc.stdout).strip()[-3000:]}")
        raw = (src / out).read_bytes()
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            part = cached.with_suffix(f".{os.getpid()}.part")
            part.write_bytes(raw)
            os.replace(part, cached)                # atomic: concurrent builds never read half a file
        except OSError:
            pass                                    # a cache that cannot be written only costs time
    return raw


CACHE_ENV = "SMARTWING_CACHE"


@functools.lru_cache(maxsize=8)
def _compiler_version(compiler: tuple[str, ...]) -> str | None:
    """The compiler's --version text, asked once per process (None: it does not run)."""
    try:
        return subprocess.run(list(compiler) + ["--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None


def _binary_cache(cmd: list[str], files: dict[str, bytes], compiler: list[str]) -> Path | None:
    """Where the binary of this exact compilation is cached, or None (no cache).

    A native FMU's binary does not depend on the wing (the data ships in resources/):
    it is a function of the sources, the FMI headers, the command line and the compiler,
    all hashed into the key (the compiler by its own --version text).  The cache lives
    in $SMARTWING_CACHE or ~/.cache/smartwing-fmu/native; SMARTWING_CACHE=off disables it."""
    root = os.environ.get(CACHE_ENV)
    if root == "off":
        return None
    base = Path(root) if root else Path.home() / ".cache" / "smartwing-fmu"
    version = _compiler_version(tuple(compiler))
    if version is None:
        return None
    h = hashlib.sha256()
    for part in [version, *cmd]:
        h.update(part.encode() + b"\0")
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name] + b"\0")
    for header in sorted(fmi_headers().glob("*.h")):
        h.update(header.name.encode() + b"\0" + header.read_bytes() + b"\0")
    return base / "native" / h.hexdigest()[:32] / cmd[cmd.index("-o") + 1]


def native_binaries(kind: str, model_identifier: str, compiler: list[str] | None, cross: bool,
                    fmi: int = 2) -> dict[str, bytes]:
    """binaries/<platform>/<id>.<suffix> for the host (with `compiler`) and, with
    cross = True and zig available, for the other platforms of platforms(fmi)."""
    host, table = host_platform(fmi), platforms(fmi)
    out = {}
    if compiler is not None and host in table:
        out[host] = compile_native(kind, model_identifier, host, compiler, fmi=fmi)
    zig = zig_cc() if cross else None
    if cross and zig is None:
        raise CompilerError("cross-compiling needs the [cross] extra: pip install 'smartwing-fmu[cross]' (ziglang)")
    if zig:
        for plat, (_, target) in table.items():
            if plat not in out:
                out[plat] = compile_native(kind, model_identifier, plat, zig, target, fmi=fmi)
    if not out:
        raise CompilerError("no binary was built: no C compiler for this platform")
    return {f"binaries/{plat}/{model_identifier}{table[plat][0]}": raw for plat, raw in sorted(out.items())}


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


def choose_backend(backend: str, cross: bool = False, warn=print, fmi: int = 2) -> tuple[str, list[str] | None]:
    """(backend, host compiler) for a requested backend: "native" needs a C compiler (or
    zig with cross), "auto" falls back to "python" with one warning line (FMI 2.0 only:
    pythonfmu writes no FMI 3.0)."""
    if backend not in ("auto", "native", "python"):
        raise ValueError(f"backend: {backend!r}; one of 'auto', 'native', 'python'")
    if backend == "python" and fmi == 3:
        raise CompilerError("--backend python writes FMI 2.0 only (pythonfmu); FMI 3.0 FMUs are native: "
                            "use --backend native (or auto) with a C compiler")
    if backend == "python":
        return "python", None
    cc = find_c_compiler()
    if cc is not None or (cross and zig_cc() is not None):
        return "native", cc
    how = ("install a C compiler (cc, gcc or clang; or set CC), or the [cross] extra: "
           "pip install 'smartwing-fmu[cross]'")
    if backend == "native" or fmi == 3:
        raise CompilerError(f"{'--backend native' if backend == 'native' else 'FMI 3.0'}: no C compiler found; "
                            f"{how}")
    warn(f"warning: no C compiler found, building pythonfmu FMUs (they need Python with numpy in the host); "
         f"for native FMUs {how}")
    return "python", None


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


# ----------------------------------------------------------------------------------
# The whole build
# ----------------------------------------------------------------------------------

class DesignCheckError(SmartwingError, ValueError):
    """The controller design fails a check of the loop that the FMUs would run."""


def build(cfg: WingConfig, out_dir, progress=print, backend: str = "auto", cross: bool = False,
          allow_failed_checks: bool = False) -> dict:
    """Run the offline chain for one case and write the FMUs, the SSP, the stability map
    and the build summary (build_summary.json, design_report.json, design_summary.txt,
    stability_map.png) into out_dir.

    backend: "native" (C runtime; a C compiler is required), "python" (pythonfmu), or
    "auto" (native when a compiler is found, else python with one warning line through
    progress); cross: also build win64 and darwin64 binaries with zig ([cross] extra).
    Refused before any FMU is written (DesignCheckError): a sampled closed loop that is
    unstable at [fmu] step_size under [fmu] master with [control] law (the message names
    the largest stable step), and, unless allow_failed_checks, any failed design check
    (peak voltages within the limit, closed loops stable)."""
    backend, compiler = choose_backend(backend, cross, warn=progress, fmi=cfg.fmu.fmi_version)
    final = Path(out_dir)
    out = _stage_dir(final)                # everything is written here, then moved into place
    try:
        summary = _build_into(cfg, out, progress, backend, compiler, cross, allow_failed_checks)
        _publish(out, final)
    except OSError as exc:
        if isinstance(exc, SmartwingError):
            raise
        raise OutputError(f"--out {final}: the build failed while writing ({exc.strerror or exc}); the previous "
                          f"set in {final} is unchanged") from None
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return summary


class OutputError(SmartwingError, OSError):
    """The output folder cannot be written."""


def _stage_dir(final: Path) -> Path:
    """A new sibling folder of final for the build (same file system, so the finished set
    moves into place by rename); refuses a final that is a file or an unwritable place."""
    if final.exists() and not final.is_dir():
        raise OutputError(f"--out {final}: is a file, not a folder; name a folder (it is created if missing)")
    _recover(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{final.name}.building-{os.getpid()}-", dir=final.parent))
    except OSError as exc:
        raise OutputError(f"--out {final}: cannot write there ({exc.strerror or exc})") from None


def _previous(final: Path) -> list[Path]:
    return sorted(final.parent.glob(f".{final.name}.previous-*")) if final.parent.is_dir() else []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True                      # exists, not ours to signal
    return True


def _recover(final: Path) -> None:
    """A build killed between its two renames leaves the previous set as
    .NAME.previous-*: put it back (it is the last complete set); the staging folders of
    killed builds (.NAME.building-PID-*, PID no longer running) are removed."""
    if final.parent.is_dir():
        prefix = f".{final.name}.building-"
        for d in final.parent.glob(prefix + "*"):
            pid = d.name[len(prefix):].split("-")[0]
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(d, ignore_errors=True)
    prev = _previous(final)
    if not final.exists() and prev:
        os.rename(prev[-1], final)
        prev = prev[:-1]
    for p in prev:
        shutil.rmtree(p, ignore_errors=True)


BUILD_SET = (PLANT_FILE, CONTROLLER_FILE, SSP_FILE)


def _publish(stage: Path, final: Path) -> None:
    """Move the complete set from stage to final: files of final that the build does not
    write are carried over, then final is renamed aside and stage into its place (two
    renames; a build that fails before leaves the previous set untouched)."""
    try:
        if final.is_dir():
            for item in final.iterdir():
                # an FMU set's own files are never carried over: an FMI 3.0 build leaves
                # no SSP of an earlier FMI 2.0 build beside its FMUs
                if item.name not in BUILD_SET and not (stage / item.name).exists():
                    (shutil.copytree if item.is_dir() else shutil.copy2)(item, stage / item.name)
            old = final.parent / f".{final.name}.previous-{os.getpid()}"
            os.rename(final, old)
            os.rename(stage, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(stage, final)
    except OSError as exc:
        raise OutputError(f"--out {final}: cannot move the finished build into place ({exc.strerror or exc})") \
            from None


def _build_into(cfg: WingConfig, out: Path, progress, backend: str, compiler, cross: bool,
                allow_failed_checks: bool) -> dict:
    t0 = time.perf_counter()
    timings = {}

    def step(label, fn):
        progress(f"[{time.perf_counter() - t0:6.1f} s] {label} ...")
        t = time.perf_counter()
        r = fn()
        timings[label] = round(time.perf_counter() - t, 3)
        return r
    model = step("finite elements, aerodynamics, trim, deformed structure", lambda: build_aeroelastic(cfg))
    des = step("modal reduction and RSS-LQR design",
               lambda: design_controller(cfg, model, progress=lambda msg: progress(f"           {msg}")))
    rep = step("design report", lambda: design_report(cfg, model, des))
    _refuse_failed_design(cfg, des, rep, allow_failed_checks)
    data = fmu_data(cfg, model, des)
    loop = loop_condition(des, cfg.fmu.step_size)
    guid = {kind: content_guid(cfg, kind, backend) for kind in ("plant", "controller")}
    descriptions = {"plant": _plant_description(cfg, des),
                    "controller": f"RSS-LQR controller of the smart wing '{cfg.name}'"}
    def stability_plot():
        return plot_stability_map(des.stability, cfg.fmu.step_size, out / "stability_map.png",
                                  f"{cfg.name}: sampled closed loop against the step")
    if backend == "native":
        make = lambda kind, ident, arrays, table, file: build_native_fmu(
            kind, ident, arrays, table, guid[kind], descriptions[kind], cfg, out / file, compiler, cross)
        # the two FMUs compile in separate temporary folders, one thread each (the
        # compiler runs as a subprocess), and the stability map is drawn meanwhile (the
        # only pyplot user at that time): the build's last second overlaps
        from concurrent.futures import ThreadPoolExecutor

        def both():
            with ThreadPoolExecutor(3) as pool:
                p = pool.submit(make, "plant", PLANT_NAME, data.plant_native, data.plant_vars, PLANT_FILE)
                c = pool.submit(make, "controller", CONTROLLER_NAME, data.controller_native, data.controller_vars,
                                CONTROLLER_FILE)
                m = pool.submit(stability_plot)
                m.result()
                return p.result(), c.result()
        plant, ctrl = step("plant and controller FMUs (native, compiled in parallel) and the stability map", both)
    else:
        plant = step("plant FMU (pythonfmu)", lambda: build_fmu(
            "smartwing_plant.py", "plant.npz", data.plant, data.plant_vars, guid["plant"], descriptions["plant"], cfg,
            out / PLANT_FILE))
        ctrl = step("controller FMU (pythonfmu)", lambda: build_fmu(
            "smartwing_controller.py", "controller.npz", data.controller, data.controller_vars, guid["controller"],
            descriptions["controller"], cfg, out / CONTROLLER_FILE))
    fmi = cfg.fmu.fmi_version
    # SSP 1.0 has neither array connectors nor FMI 3.0 components (fmi3 module docstring)
    ssp = step("SSP", lambda: write_ssp(out / SSP_FILE, plant, ctrl, data, cfg)) if fmi == 2 else None
    if backend != "native":
        step("stability map", stability_plot)
    rep["source"] = Path(cfg.source).name          # no machine-specific paths in fmus/
    (out / "design_report.json").write_text(json.dumps(rep, indent=1) + "\n")
    (out / "design_summary.txt").write_text(report_summary(rep) + "\n")
    summary = {"case": cfg.name, "source": Path(cfg.source).name, "version": __version__, "backend": backend,
               "fmi_version": fmi,
               "fmus": {"plant": plant.name, "controller": ctrl.name, "ssp": ssp.name if ssp else None},
               "guid": guid,
               "free_dof": model.n_free, "retained_modes": des.reduced.n_modes,
               "inputs": list(des.reduced.electrode_names), "trim_voltage_V": des.reduced.trim_voltage,
               "roll_rate_design_rad_per_s": des.reduced.roll_rate,
               "step_size_s": cfg.fmu.step_size, "stop_time_s": cfg.fmu.stop_time,
               "master": des.loop.master, "law": des.loop.law,
               "sampled_loop": {"spectral_radius": des.loop.spectral_radius,
                                "largest_stable_step_s": des.largest_stable_step,
                                "accepted_step_range_s": [float(v) for v in data.controller["step_range"]],
                                "peak_voltage_V": max(rep["sampled"]["manoeuvre"]["peak_voltage_V"],
                                                      rep["sampled"]["mode_decay"]["peak_voltage_V"]),
                                "max_rate_deviation_after_2s": rep["sampled"]["manoeuvre"][
                                    "max_rate_deviation_after_2s"]},
               "other_ordering": _other_ordering(des.loop),
               "feedback": des.feedback,
               "plant_modes": des.truth_plant.n_modes,
               "truth_plant": ({"spectral_radius": des.truth["spectral_radius"], "stable": des.truth["stable"],
                                "estimator": des.truth["estimator"], "estimator_modes": des.truth["estimator_modes"]}
                               if des.truth is not None else None),
               "sensors": ([{"name": sp.name, "kind": sp.kind, "unit": sp.unit, "port": sensor_port(sp.name),
                             "noise_input": f"noise_{sp.name}", "noise_density_per_sqrt_Hz": sp.noise_density,
                             "noise_std_at_step": float(sd)}
                            for sp, sd in zip(des.sensors.specs, des.sensors.noise_std(cfg.fmu.step_size))]
                           if des.sensors is not None else []),
               "stability_map": des.stability,
               "acceleration_loop": loop,
               "closed_loop_max_real_per_s": rep["poles"]["closed_loop_max_real_per_s"],
               "peak_voltage_V": rep["manoeuvre"]["peak_voltage_V"], "voltage_limit_V": rep["voltage_limit_V"],
               "failed_checks": failed_checks(rep)}
    # Run-specific figures (timings) stay out of build_summary.json, which is committed
    # with fmus/: a rebuild of the same case leaves it unchanged.
    (out / "build_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "interface.md").write_text(interface_markdown(data, cfg))
    return {**summary, "timings_s": timings, "total_s": round(time.perf_counter() - t0, 3)}


def _other_ordering(loop) -> dict:
    """This controller run by a master of the other ordering than it is designed for."""
    other = "jacobi" if loop.master == "gauss-seidel" else "gauss-seidel"
    rho = loop.spectral_radius_under(other)
    return {"master": other, "spectral_radius": rho, "stable": rho < 1.0}


def _refuse_failed_design(cfg: WingConfig, des: ControllerDesign, rep: dict, allow_failed_checks: bool) -> None:
    loop = des.loop
    if loop.spectral_radius >= 1.0:
        lim = des.largest_stable_step
        raise DesignCheckError(
            f"the {loop.law} law is unstable at [fmu] step_size = {loop.h:g} s under a {loop.master} master "
            f"(spectral radius {loop.spectral_radius:.4f}); the largest stable step is {lim:.4g} s: set "
            f"[fmu] step_size <= {lim:.4g}" + ("" if loop.law == "sampled" else ' or [control] law = "sampled"'))
    tr = des.truth
    if tr is not None and not tr["stable"]:
        modes = sorted({u["mode"] for u in tr["unstable"]})
        worst = tr["unstable"][0]
        hint = ('[control] feedback = "sensors"' if des.estimator is None else
                '[control] estimator = "kalman"' if des.estimator.kind != "kalman" else
                "more sensors, a larger [control] process_noise or a smaller [fmu] step_size")
        raise DesignCheckError(
            f"the truth plant ({tr['plant_modes']} modes, [fmu] plant_modes) makes the {loop.law} law with "
            f"{des.feedback} feedback ({tr['estimator']} on {tr['estimator_modes']} modes) unstable at "
            f"[fmu] step_size = {loop.h:g} s under a {loop.master} master: spectral radius "
            f"{tr['spectral_radius']:.6f}; unstable: {', '.join(modes)} (fastest {worst['growth_per_s']:+.4g} 1/s "
            f"at {worst['frequency_Hz']:.4g} Hz). No FMU written; try {hint}, or [fmu] plant_modes = "
            f"{des.reduced.n_modes} to build the design model itself as the plant (no spillover shown)")
    failed = [k for k in failed_checks(rep) if k != "truth_plant_stable"]
    if failed and not allow_failed_checks:
        peak = max(rep["sampled"]["manoeuvre"]["peak_voltage_V"], rep["sampled"]["mode_decay"]["peak_voltage_V"])
        detail = {"peak_voltage_within_limit": f"peak {peak:.1f} V > limit {des.voltage_limit:.1f} V"}
        raise DesignCheckError("design check(s) failed: " + ", ".join(
            f"{k}" + (f" ({detail[k]})" if k in detail else "") for k in failed) +
            "; no FMU written (smartwing build --allow-failed-checks writes them anyway)")


def interface_markdown(data: FmuData, cfg: WingConfig) -> str:
    """The FMU interface documentation of the build, generated from the variable tables:
    the FMI version built first; the FMI 2.0 scalars and the FMI 3.0 arrays are the same
    table (value references differ: FMI 2.0 numbers every scalar, FMI 3.0 every variable
    by the row of its first element)."""
    from .fmu_interface import markdown_table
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
        f"# FMU interface ({cfg.name}; generated by `smartwing build` from builder/fmu_interface.py)", "",
        f"`{PLANT_FILE}` (model identifier `{PLANT_NAME}`) and `{CONTROLLER_FILE}` (`{CONTROLLER_NAME}`): "
        f"co-simulation, this build FMI {fmi}.0. Sign conventions: roll rate positive right tip up; w positive "
        "up; chi are the mass-normalised real modal coordinates (kg^0.5 m).", "",
        *(fmi2_part + fmi3_part if fmi == 2 else fmi3_part + fmi2_part)])


def _plant_description(cfg: WingConfig, des: ControllerDesign) -> str:
    return (f"Reduced aeroelastic smart wing '{cfg.name}': roll + {des.reduced.n_modes} nonorthogonal modal "
            f"coordinates, Mach {cfg.flight.mach:g}, q = {cfg.flight.dynamic_pressure:.1f} Pa")


def summary_text(s: dict) -> str:
    lp, sl = s["acceleration_loop"], s["sampled_loop"]
    smap = s["stability_map"]

    def lim(law, m):
        r = smap[law][m]
        return (">= " if r["stable_on_grid"] else "") + f"{r['largest_stable_step_s'] * 1e3:.3g} ms"
    files = ", ".join(f for f in s["fmus"].values() if f)
    lines = [f"built {files} for '{s['case']}' (FMI {s['fmi_version']}.0, {s['backend']} backend) in "
             f"{s['total_s']:.1f} s",
             f"  plant        {s['free_dof']} free DOF -> {s['plant_modes']} modes (truth plant; the design model "
             f"{s['retained_modes']}); inputs {', '.join(s['inputs'])}; trim {s['trim_voltage_V']:.2f} V",
             f"  controller   {s['law']} RSS-LQR for h = {s['step_size_s'] * 1e3:g} ms, {s['master']} master: "
             f"spectral radius {sl['spectral_radius']:.6f}; roll within {100 * sl['max_rate_deviation_after_2s']:.3f} % "
             f"after 2 s; peak {sl['peak_voltage_V']:.1f} V (clipped at {s['voltage_limit_V']:.0f} V)",
             f"  stable steps sampled law: gauss-seidel {lim('sampled', 'gauss-seidel')}, jacobi "
             f"{lim('sampled', 'jacobi')}; continuous law: gauss-seidel {lim('continuous', 'gauss-seidel')}, "
             f"jacobi {lim('continuous', 'jacobi')} (stability_map.png)",
             f"  continuous   max Re {s['closed_loop_max_real_per_s']:+.3f} 1/s; at h = {lp['step_size_s'] * 1e3:g} ms "
             f"naive one-step-delay master: rho(K B) = {lp['rho_KB']:.4g}, spectral radius "
             f"{lp['naive_spectral_radius']:.4g} ({'stable' if lp['naive_stable'] else 'UNSTABLE'})"]
    tp = s.get("truth_plant")
    if tp is not None:
        lines.append(f"  feedback     {s['feedback']} ({len(s['sensors'])} sensors, {tp['estimator']} on "
                     f"{tp['estimator_modes']} modes): with the truth plant spectral radius {tp['spectral_radius']:.6f}")
    oo = s["other_ordering"]
    if not oo["stable"]:
        lines.append(f"  WARNING      this controller is unstable under a {oo['master']} master at this step (spectral "
                     f"radius {oo['spectral_radius']:.4g}): import it only in a {s['master']} master, or rebuild with "
                     f"[fmu] master = \"{oo['master']}\"")
    if s["failed_checks"]:
        lines.append(f"  WARNING      failed design checks (written with --allow-failed-checks): "
                     f"{', '.join(s['failed_checks'])}")
    return "\n".join(lines)
