"""One case of a study, as a worker runs it: the per-worker cache of undeformed FE
models, the case's flutter and design outputs (mode "cases") or the nominal controller on
its perturbed plant (mode "robustness", builder.control.robustness), and the optional
co-simulation of the nominal controller FMU with the case's plant FMU."""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..config import WingConfig
from ..errors import SmartwingError
from ..control.robustness import closed_loop_continuous, closed_loop_sampled, measurement_map
from .spec import HIGHER_ORDER_FACTOR, StudyError, _configure


_STRUCTURES: dict[str, object] = {}
"""Per worker process: undeformed structural models by the hash of what they depend on."""


STRUCTURE_CACHE = 4


def structure_key(cfg: WingConfig) -> str:
    from ..fmi.content import canonical_config
    c = canonical_config(cfg)
    part = {k: c[k] for k in ("geometry", "mesh", "layers", "electrodes", "boundary", "materials")}
    return hashlib.sha256(json.dumps(part, sort_keys=True, default=str).encode()).hexdigest()


def cached_aeroelastic(cfg: WingConfig):
    """build_aeroelastic with the worker's cached undeformed structure; (model, reused)."""
    from ..aero.aeroelastic import build_aeroelastic
    from ..fe.structure import build_structure
    key = structure_key(cfg)
    reused = key in _STRUCTURES
    if not reused:
        while len(_STRUCTURES) >= STRUCTURE_CACHE:
            _STRUCTURES.pop(next(iter(_STRUCTURES)))
        _STRUCTURES[key] = build_structure(cfg)
    return build_aeroelastic(cfg, structure=_STRUCTURES[key]), reused


def case_hash(cfg: WingConfig, study: dict) -> str:
    """sha256 of the full case (every parsed setting), the study settings that change a
    row (mode, flutter points, the nominal controller's hash in robustness mode) and the
    package version."""
    from ..fmi.content import canonical_config
    canon = {"config": canonical_config(cfg), "mode": study["mode"], "flutter_points": study["flutter_points"],
             "nominal": study.get("nominal_hash"), "cosimulate": study.get("cosimulate", False),
             "version": __version__}
    return hashlib.sha256(json.dumps(canon, sort_keys=True, default=str).encode()).hexdigest()


WORKER_MEMORY_FRACTION = 0.8
"""A case may use at most this fraction of a Dask worker's memory limit (distributed
pauses a worker at 80 % of it and its nanny restarts the worker at 95 %)."""


def check_worker_memory(cfg: WingConfig) -> None:
    """In a Dask worker: refuse a case whose mesh's estimated peak exceeds
    WORKER_MEMORY_FRACTION of the worker's memory limit, before it is built
    (mesh.check_memory with that bound): the nanny would kill the worker, and Dask would
    retry the case on the next one."""
    from ..fe.mesh import check_memory
    try:
        from distributed import get_worker
        limit = get_worker().memory_manager.memory_limit
    except (ImportError, ValueError, AttributeError):
        return                                    # not in a worker (or no limit known)
    if limit:
        check_memory(cfg, [(int(WORKER_MEMORY_FRACTION * limit),
                            f"{WORKER_MEMORY_FRACTION:.0%} of this Dask worker's memory limit "
                            f"({limit / 2 ** 30:.3g} GiB; use fewer workers per machine or a coarser mesh)")])


def run_case(task: dict) -> dict:
    """One row: the case's outputs (or its error); never raises."""
    t0 = time.perf_counter()
    row = {"index": task["index"], "hash": task["hash"], **task["values"], "error": ""}
    try:
        cfg = _configure(task["base_raw"], task["values"], task["source"])
        check_worker_memory(cfg)
        model, reused = cached_aeroelastic(cfg)
        row["structure_reused"] = reused
        if task["mode"] == "robustness":
            row.update(_robustness_outputs(cfg, model, task["nominal"]))
            if task.get("controller_fmu"):
                try:                         # on the case's own model: no second FE build
                    row.update(_cosim_outputs(cfg, model, task["nominal"], task["controller_fmu"]))
                except Exception as exc:     # the robustness outputs above stay in the row
                    row["error"] = f"cosimulate: {type(exc).__name__}: {exc}"[:2000]
        else:
            row.update(_case_outputs(cfg, model, task["flutter_points"]))
    except Exception as exc:                 # the study goes on; the row says why
        row["error"] = f"{type(exc).__name__}: {exc}"[:2000]
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}" if hasattr(os, "uname") else str(os.getpid())
    return row


def _none(x):
    return float(x) if x is not None else math.nan


def _case_outputs(cfg: WingConfig, model, points: int) -> dict:
    from ..control.design import design_controller
    from ..control.report import design_report, failed_checks
    from ..aero.flutter import flutter_analysis
    fr = flutter_analysis(model, n=points)
    roll = model.roll
    out = {"flutter_q_Pa": _none(fr.flutter_q), "flutter_frequency_Hz": _none(fr.flutter_frequency),
           "divergence_q_Pa": _none(fr.divergence_q), "flight_q_Pa": fr.flight_q,
           "flutter_margin": _none(fr.flutter_margin), "flutter_altitude_m": _none(fr.flutter_altitude),
           "trim_voltage_V": float(roll.trim_voltage),
           "tip_twist_deg": float(np.degrees(np.max(np.abs(roll.twist_per_volt))) * roll.trim_voltage),
           "free_dof": int(model.n_free), "closed_loop_max_real_per_s": math.nan,
           "sampled_spectral_radius": math.nan, "peak_voltage_V": math.nan, "voltage_limit_V": cfg.voltage_limit,
           "design_checks_passed": False, "failed_checks": "", "design_error": ""}
    try:                             # a design that cannot be made is a result of the case, not its failure
        des = design_controller(cfg, model, truth=False, strict=False)     # the design model's loop (no truth plant)
        rep = design_report(cfg, model, des)
    except SmartwingError as exc:
        out["design_error"] = f"{type(exc).__name__}: {exc}"[:2000]
        return out
    sampled = rep["sampled"]
    failed = failed_checks(rep)
    out.update({"closed_loop_max_real_per_s": rep["poles"]["closed_loop_max_real_per_s"],
                "sampled_spectral_radius": sampled["spectral_radius"],
                "peak_voltage_V": max(sampled["manoeuvre"]["peak_voltage_V"], sampled["mode_decay"]["peak_voltage_V"]),
                "design_checks_passed": not failed, "failed_checks": ",".join(failed)})
    return out


def _robustness_outputs(cfg: WingConfig, model, nom: dict) -> dict:
    from ..control.reduction import modal_reduction
    if model.n_free != nom["n_free"]:
        raise StudyError(f"the perturbed plant has {model.n_free} free DOF, the nominal {nom['n_free']}: a "
                         "robustness study must keep the mesh")
    n = nom["n_modes"]
    out = {"open_loop_max_real_per_s": math.nan}
    for label, modes in (("reduced", n), ("higher_order", HIGHER_ORDER_FACTOR * n)):
        red = modal_reduction(model, modes, False)
        A_p, B_p = red.state_matrices()
        W = nom["filter"].T @ red.right                       # (n, modes): chi_nom = W chi_p
        C_W = measurement_map(W)
        cont = np.linalg.eigvals(closed_loop_continuous(nom["K"], A_p, B_p, C_W))
        samp = np.abs(np.linalg.eigvals(closed_loop_sampled(nom, A_p, B_p, C_W)))
        out[f"closed_loop_max_real_{label}_per_s"] = float(cont.real.max())
        out[f"sampled_spectral_radius_{label}"] = float(samp.max())
        if label == "reduced":
            out["open_loop_max_real_per_s"] = float(np.linalg.eigvals(A_p).real.max())
            out["modal_filter_deviation"] = float(np.abs(W - np.eye(n)).max())
    out["higher_order_modes"] = HIGHER_ORDER_FACTOR * n
    out["stable"] = bool(out["closed_loop_max_real_reduced_per_s"] < 0 and
                         out["closed_loop_max_real_higher_order_per_s"] < 0 and
                         out["sampled_spectral_radius_reduced"] < 1 and out["sampled_spectral_radius_higher_order"] < 1)
    if nom.get("sensor_loop"):
        # the controller FMU's own loop: its filter and law on the perturbed wing's sensors
        from ..control.robustness import sensor_loop_spectral_radius
        rho = sensor_loop_spectral_radius(cfg, model, nom)
        for m, r in rho.items():
            out[f"sensor_loop_spectral_radius_{m.replace('-', '_')}"] = r
        out["sensor_loop_stable"] = bool(max(rho.values()) < 1.0)
        out["state_feedback_stable"] = out["stable"]
        out["stable"] = out["sensor_loop_stable"]
    return out


def nominal_fmus(cfg: WingConfig, out_dir: Path) -> Path:
    """The nominal pair built once (native, FMI 2.0) into out_dir/nominal_fmus; its
    controller FMU is shared by every case."""
    from ..fmi.build import build
    dest = Path(out_dir) / "nominal_fmus"
    build(state_feedback(cfg), dest, progress=lambda *_: None, backend="native")
    return dest / "smartwing_controller.fmu"


def state_feedback(cfg: WingConfig) -> WingConfig:
    """The case with the paper's state-derivative loop on the design model ([control]
    feedback = "state", [fmu] plant_modes = the design's): what the robustness mode
    studies (its modal-filter measurement map and its nominal controller FMU)."""
    from dataclasses import replace
    return replace(cfg, control=replace(cfg.control, feedback="state"),
                   fmu=replace(cfg.fmu, plant_modes=cfg.reduction.n_modes))


def _cosim_outputs(cfg: WingConfig, model, nom: dict, controller_fmu: str) -> dict:
    """The case's plant FMU (its outputs in the nominal modal coordinates, W) with the
    nominal controller FMU: the roll rate's largest relative error after 2 s of the
    manoeuvre from rest (fmpy master, the design step and ordering)."""
    import shutil
    import tempfile

    from ..fmi.cosim import CoSimulationDiverged, cosimulate
    from ..control.design import design_controller
    from ..fmi.content import content_guid, fmu_data
    from ..fmi.interface import CONTROLLER_FILE, PLANT_FILE, PLANT_NAME
    from ..fmi.package import build_native_fmu
    from ..fmi.toolchain import choose_backend
    des = design_controller(cfg, model, truth=False, strict=False)
    if des.reduced.n_modes != nom["n_modes"]:
        raise StudyError("cosimulate: the perturbed plant must keep the nominal number of modes")
    W = nom["filter"].T @ des.reduced.right
    data = fmu_data(cfg, model, des, measured_basis=W)
    _, cc = choose_backend("native")
    with tempfile.TemporaryDirectory(prefix="smartwing_study_") as tmp:
        d = Path(tmp)
        build_native_fmu("plant", PLANT_NAME, data.plant_native, data.plant_vars, content_guid(cfg, "plant"),
                         "perturbed plant of a robustness study", cfg, d / PLANT_FILE, cc)
        shutil.copy2(controller_fmu, d / CONTROLLER_FILE)
        stop = 4.0
        try:
            r = cosimulate(d, stop, nom["h"], master=nom["master"], record=("roll_rate",))
        except CoSimulationDiverged as exc:
            return {"cosim_roll_error_after_2s": math.inf, "cosim_diverged_at_s": exc.time}
        P = r["roll_rate"]
        command = float(des.reduced.roll_rate)
        return {"cosim_roll_error_after_2s": float(np.max(np.abs(P[r.time >= 2.0] / command - 1))),
                "cosim_diverged_at_s": math.nan}
