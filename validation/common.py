"""Shared pieces of the validation cases: the result record and small helpers."""

from __future__ import annotations

import functools
import importlib
import json
import math
import pkgutil
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CaseResult:
    """Outcome of one validation case.

    value, reference : a number or a list of numbers (same length), in ``unit``
    tolerance        : the allowed relative deviation |value/reference - 1| (each entry),
                       or, for count checks, the allowed absolute deviation
    details          : extra tables (mesh convergence, per-check results) for humans and the
                       report; not part of the one-line JSON contract
    """

    case: str
    quantity: str
    value: object
    reference: object
    tolerance: float
    unit: str
    passed: bool
    details: dict = field(default_factory=dict)

    def json_line(self) -> str:
        def clean(v):
            if isinstance(v, (list, tuple, np.ndarray)):
                return [clean(x) for x in v]
            if isinstance(v, (np.floating, float)):
                return float(v) if math.isfinite(v) else str(v)
            if isinstance(v, (np.integer,)):
                return int(v)
            if isinstance(v, np.bool_):
                return bool(v)
            return v
        return json.dumps({"case": self.case, "quantity": self.quantity, "value": clean(self.value),
                           "reference": clean(self.reference), "tolerance": self.tolerance,
                           "unit": self.unit, "passed": bool(self.passed)})


def relative_errors(value, reference) -> np.ndarray:
    v, r = np.atleast_1d(np.asarray(value, float)), np.atleast_1d(np.asarray(reference, float))
    return np.abs(v / r - 1.0)


def all_cases() -> dict:
    """name -> case module, in a stable order."""
    from . import cases as pkg
    out = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
        out[mod.NAME] = mod
    return out


def run_case(name: str, fast: bool = False) -> CaseResult:
    registry = all_cases()
    if name not in registry:
        raise KeyError(f"case: {name!r} is not a validation case; one of {sorted(registry)}")
    return registry[name].run(fast=fast)


def passive_material(E: float, nu: float, rho: float) -> dict:
    """Material table of a passive isotropic solid (no piezoelectric coupling)."""
    return {"form": "engineering", "E": E, "nu": nu, "rho": rho, "d31": 0.0, "d32": 0.0, "d33": 0.0,
            "d15": 0.0, "d24": 0.0, "eps11_T_rel": 1.0, "eps22_T_rel": 1.0, "eps33_T_rel": 1.0}


def twist_along_span(nodes: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y [m], alpha [rad]) at every span station: alpha = -dw/dx, the least-squares
    slope of w across the chord on the node plane nearest the mid-plane z = 0.
    (x is the flow direction, so alpha > 0 is nose-up; ERRATA 5.)"""
    zs = np.unique(nodes[:, 2])
    zmid = zs[np.argmin(np.abs(zs))]
    ys = np.unique(nodes[:, 1])
    alpha = np.empty(ys.size)
    for k, y in enumerate(ys):
        sel = np.isclose(nodes[:, 1], y) & np.isclose(nodes[:, 2], zmid)
        alpha[k] = -np.polyfit(nodes[sel, 0], U[sel, 2], 1)[0]
    return ys, alpha


@functools.lru_cache(maxsize=2)
def wing_model(fast: bool):
    """(cfg, AeroelasticModel) shared by the model-level cases: the paper's 16-brick wing
    when fast, the default (refined, open-loop unstable) wing otherwise.  Built once per
    process; the model is an immutable dataclass and no case modifies it."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    cfg = config.load_paper_mesh() if fast else config.load_default()
    return cfg, build_aeroelastic(cfg)


def wing_modes(fast: bool) -> int:
    """Modal coordinates kept by the model-level cases: the case file's reduction.n_modes
    (4 on the paper mesh, 8 on the default wing)."""
    return wing_model(fast)[0].reduction.n_modes


@functools.lru_cache(maxsize=2)
def wing_design(fast: bool):
    """(cfg, AeroelasticModel, ControllerDesign) of wing_model(fast), with the case file's
    reduction and control settings.  Built once per process."""
    from builder.control.design import design_controller
    cfg, model = wing_model(fast)
    return cfg, model, design_controller(cfg, model)


def other_mesh_wing(cfg, nx: int, ny: int):
    """(AeroelasticModel, truth plant, SensorModel) of cfg's wing on a mesh of nx x ny
    elements per half, every other field as cfg: another finite-element model of the same
    wing, with its own modes and its own sensor rows (robustness target c; the synthesis's
    --mesh; tests/control/test_other_mesh.py)."""
    from dataclasses import replace
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import truth_and_design
    from builder.control.sensors import sensor_model
    mcfg = replace(cfg, mesh=replace(cfg.mesh, chordwise=nx, spanwise=ny))
    model = build_aeroelastic(mcfg)
    return model, truth_and_design(mcfg, model)[0], sensor_model(mcfg, model)


SPILLOVER_CASE = "wing_8x24"
"""The shipped case the full-order spillover check runs on in full (see spillover.py)."""


@functools.lru_cache(maxsize=1)
def spillover_design():
    """(cfg, AeroelasticModel, ControllerDesign) of builder/data/wing_8x24.toml: the
    default wing on its former 8 x 24 mesh, whose 7,777 closed-loop states one dense
    eigen-solve handles (the converged default has 29,377)."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    cfg = config.load(config.shipped_case(SPILLOVER_CASE))
    model = build_aeroelastic(cfg)
    return cfg, model, design_controller(cfg, model)
