"""Parameter studies and robustness of the smart wing on Dask: ``smartwing study FILE``.

A study file (TOML) names a base case, the fields it varies (any case-file field by its
dotted name) and a design:

    [study]
    name = "mach_altitude"
    base = "default"              # "default", a shipped case ("paper_wing_16") or a path
    mode = "cases"                # "cases": every case its own design | "robustness"
    design = "grid"               # "grid" | "latin_hypercube" | "monte_carlo"
    samples = 20                  # latin_hypercube, monte_carlo
    seed = 1                      # latin_hypercube, monte_carlo
    flutter_points = 30           # points of each case's flutter sweep
    cosimulate = false            # robustness: also co-simulate the FMUs (below)

    [base]                        # fixed changes to the base case, by dotted name
    "mesh.chordwise" = 4

    [[vary]]
    field = "flight.mach"         # dotted name; list entries by index from 0:
    values = [1.5, 2.0, 2.5]      #   "layers.1.skew_deg" (or "layers[1].skew_deg")
    [[vary]]
    field = "flight.altitude"
    range = [8000.0, 14000.0]     # grid: with points = N (linspace); latin_hypercube: uniform
    points = 4
    # monte_carlo: distribution = "normal" with mean, std; or "uniform" with range

Every case's configuration is validated before any work starts: an unknown field, a
list index beyond the base case's entries, or a value outside the field's valid range is
refused with the configuration's own field message (ConfigError / StudyError).

Outputs per case (mode "cases"): the flutter dynamic pressure and frequency, the
divergence dynamic pressure, the margin q_F / q - 1 at the flight point, the flutter
altitude at the case's Mach number, the trim voltage and tip twist, the case's own
RSS-LQR design (closed-loop max Re of the continuous law, spectral radius of the
sampled loop that the FMUs run, peak voltage of the design report's runs, its failed
checks), the wall time; a failed case records its error and the study goes on.

Robustness (mode "robustness"): the nominal controller (the base case's design, built
once) against perturbed plants (the varied fields may change the plant only: flight,
materials, layer thickness and angles, damping, aero, roll).  The controller measures
the plant's motion through its modal filter chi_nom = L_nom^T M_nom q, so a perturbed
plant q = T_p chi_p is seen as chi_nom = W chi_p, W = L_nom^T M_nom T_p (W = I for the
nominal plant).  With the measured derivative m = C_W x_p', C_W = diag(1, W, W), the
continuous law u = -K m closes to

    x_p' = (A_p - B_p (I + K C_W B_p)^-1 K C_W A_p) x_p,

and the sampled law of builder.sampled (u_k = -K_x x^_k - K_u u_k-1 with the controller's
reconstruction x^_k = G (m_k - B u_held)) closes on the exact ZOH (Phi_p, Gamma_p) of
the plant (closed_loop_sampled).  Both on the perturbed plant reduced to the nominal
number of modes and on a higher-order one (3 x the modes).  With cosimulate = true the
plant FMU is rebuilt per case (outputs in the nominal modal coordinates, W) and
co-simulated with the nominal controller FMU: the roll-rate error after 2 s.

Execution: a dask.distributed LocalCluster of N single-threaded worker processes, or
the cluster at a scheduler address (the same code path: a Client).  Rows are appended to
DIR/rows.jsonl as they finish (a killed study restarts and computes only the missing
rows, matched by the hash of each case's full configuration); at the end DIR/results.parquet
and DIR/results.csv hold one row per case in case order, and the plots are written.
The undeformed finite-element model (geometry, mesh, layers, electrodes, boundary and
materials) is built once per worker and reused by the cases that share it.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .config import ConfigError, WingConfig, default_path, from_dict, shipped_case
from .errors import Problem, SmartwingError

MODES = ("cases", "robustness")
DESIGNS = ("grid", "latin_hypercube", "monte_carlo")
DISTRIBUTIONS = ("normal", "uniform")
HIGHER_ORDER_FACTOR = 3
"""The robustness mode's higher-order plant keeps this many times the nominal modes."""
PLANT_ONLY = ("flight", "materials", "layers", "damping", "aero", "roll")
"""Top-level tables a robustness study may vary (they change the plant, not the mesh
topology, the controller or the FMUs)."""
LAYER_PLANT_KEYS = ("thickness", "skew_deg", "material")
STUDY_KEYS = ("name", "base", "mode", "design", "samples", "seed", "flutter_points", "cosimulate")
MAX_CASES = 100_000


class StudyError(SmartwingError, ValueError):
    """A study file is invalid (the message names the field and the allowed values)."""


@dataclass(frozen=True)
class Variation:
    """One varied field.  kind: "values" (explicit), "range" (lo, hi with points for a
    grid), "normal" (mean, std) or "uniform" (lo, hi)."""

    field: str
    kind: str
    values: tuple = ()
    lo: float = math.nan
    hi: float = math.nan
    points: int = 0
    mean: float = math.nan
    std: float = math.nan


@dataclass(frozen=True)
class Study:
    """A validated study: its settings, the base case (raw TOML data with [base]
    applied), the variations and the expanded cases (field -> value, in order), with
    each case's configuration already validated."""

    name: str
    source: str
    mode: str
    design: str
    samples: int
    seed: int
    flutter_points: int
    cosimulate: bool
    base_raw: dict
    base_source: str
    variations: tuple[Variation, ...]
    cases: tuple[dict, ...]

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(v.field for v in self.variations)


# ----------------------------------------------------------------------------------
# Dotted field names
# ----------------------------------------------------------------------------------

def _path(field: str) -> list:
    """'layers.1.skew_deg' or 'layers[1].skew_deg' -> ['layers', 1, 'skew_deg']."""
    parts: list = []
    for token in re.sub(r"\[(\d+)\]", r".\1", field).split("."):
        if token == "":
            raise StudyError(f"field {field!r}: not a dotted name (table.key, or list.index.key)")
        parts.append(int(token) if token.isdigit() else token)
    if len(parts) < 2 or not isinstance(parts[0], str):
        raise StudyError(f"field {field!r}: a dotted name such as 'flight.mach' or 'layers.0.skew_deg' is required")
    return parts


def set_field(raw: dict, field: str, value) -> None:
    """Set a case-file field by its dotted name in raw TOML data (in place).  A material
    of the library that the case does not redefine is copied into [materials] first."""
    parts = _path(field)
    node = raw
    if parts[0] == "materials" and len(parts) == 3:
        from .library import load_library
        lib = load_library()
        mats = raw.setdefault("materials", {})
        if parts[1] not in mats and parts[1] in lib:
            mats[parts[1]] = copy.deepcopy(lib[parts[1]])
    for i, key in enumerate(parts[:-1]):
        where = ".".join(map(str, parts[:i + 1]))
        if isinstance(key, int):
            if not isinstance(node, list):
                raise StudyError(f"field {field!r}: {'.'.join(map(str, parts[:i]))} is not a list")
            if not 0 <= key < len(node):
                raise StudyError(f"field {field!r}: index {key}; the base case has entries 0..{len(node) - 1}")
            node = node[key]
        else:
            if not isinstance(node, dict):
                raise StudyError(f"field {field!r}: {where} is not a table")
            node = node.setdefault(key, [] if isinstance(parts[i + 1], int) else {})
    last = parts[-1]
    if isinstance(last, int) or not isinstance(node, dict):
        raise StudyError(f"field {field!r}: the last part must be a key of a table")
    node[last] = value


def _configure(base_raw: dict, values: dict, source: str) -> WingConfig:
    raw = copy.deepcopy(base_raw)
    for f, v in values.items():
        set_field(raw, f, v)
    return from_dict(raw, source)


# ----------------------------------------------------------------------------------
# The study file
# ----------------------------------------------------------------------------------

def _base_case(name: str, study_path: Path) -> tuple[dict, str]:
    if name == "default":
        path = default_path()
    elif (study_path.parent / name).is_file():
        path = study_path.parent / name
    elif shipped_case(name).is_file():
        path = shipped_case(name)
    else:
        raise StudyError(f"study.base = {name!r}: 'default', a shipped case (paper_wing_16) or a case file "
                         f"relative to {study_path.parent}")
    return tomllib.loads(path.read_text(encoding="utf-8")), path.name


def _number(tbl: dict, key: str, where: str, problems: list, lo=-math.inf, hi=math.inf, integer=False):
    v = tbl.get(key)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi
    if ok and integer and v != int(v):
        ok = False
    if not ok:
        problems.append(Problem(f"{where}.{key}", v, f"{'an integer' if integer else 'a finite number'} in "
                                                    f"[{lo:g}, {hi:g}]"))
        return None
    return int(v) if integer else float(v)


def _variation(entry: dict, i: int, design: str, problems: list) -> Variation | None:
    where = f"vary[{i}]"
    allowed = {"field", "values", "range", "points", "distribution", "mean", "std"}
    for k in entry:
        if k not in allowed:
            problems.append(Problem(f"{where}.{k}", entry[k], f"unknown key; allowed keys are {sorted(allowed)}"))
    field = entry.get("field")
    if not isinstance(field, str):
        problems.append(Problem(f"{where}.field", field, "a dotted field name such as 'flight.mach'"))
        return None
    if "distribution" in entry:
        dist = entry["distribution"]
        if design != "monte_carlo" or dist not in DISTRIBUTIONS:
            problems.append(Problem(f"{where}.distribution", dist, f"one of {list(DISTRIBUTIONS)}, with "
                                                                    "design = 'monte_carlo'"))
            return None
        if dist == "normal":
            mean = _number(entry, "mean", where, problems)
            std = _number(entry, "std", where, problems, lo=0.0)
            return None if mean is None or std is None else Variation(field, "normal", mean=mean, std=std)
    if "values" in entry:
        vals = entry["values"]
        if design != "grid" or not isinstance(vals, list) or not vals:
            problems.append(Problem(f"{where}.values", vals, "a non-empty list, with design = 'grid'"))
            return None
        return Variation(field, "values", values=tuple(vals))
    rng = entry.get("range")
    if not (isinstance(rng, list) and len(rng) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                             and math.isfinite(x) for x in rng) and rng[0] <= rng[1]):
        problems.append(Problem(f"{where}.range", rng, "[low, high] with low <= high (or values = [...], or "
                                                       "distribution = ...)"))
        return None
    lo, hi = float(rng[0]), float(rng[1])
    if design == "grid":
        pts = _number(entry, "points", where, problems, lo=1, hi=10_000, integer=True)
        return None if pts is None else Variation(field, "range", lo=lo, hi=hi, points=pts)
    return Variation(field, "uniform" if design == "monte_carlo" else "range", lo=lo, hi=hi)


def _expand(design: str, variations: tuple[Variation, ...], samples: int, seed: int) -> list[dict]:
    """The cases of a design, field -> value (floats as Python floats)."""
    if design == "grid":
        axes = [list(v.values) if v.kind == "values" else [float(x) for x in np.linspace(v.lo, v.hi, v.points)]
                for v in variations]
        grid = np.array(np.meshgrid(*[np.arange(len(a)) for a in axes], indexing="ij")).reshape(len(axes), -1).T
        return [{v.field: axes[j][int(k)] for j, (v, k) in enumerate(zip(variations, row))} for row in grid]
    rng = np.random.default_rng(seed)
    if design == "latin_hypercube":
        # one sample in each of `samples` equal strata per field, strata shuffled independently
        u = (rng.permuted(np.tile(np.arange(samples), (len(variations), 1)), axis=1).T
             + rng.random((samples, len(variations)))) / samples
        return [{v.field: float(v.lo + u[i, j] * (v.hi - v.lo)) for j, v in enumerate(variations)}
                for i in range(samples)]
    draws = []
    for v in variations:
        draws.append(rng.normal(v.mean, v.std, samples) if v.kind == "normal" else rng.uniform(v.lo, v.hi, samples))
    return [{v.field: float(draws[j][i]) for j, v in enumerate(variations)} for i in range(samples)]


def _robustness_field(field: str) -> str | None:
    """Why a field may not vary in a robustness study (None: it may)."""
    parts = _path(field)
    if parts[0] not in PLANT_ONLY:
        return (f"a robustness study varies the plant only (tables {list(PLANT_ONLY)}); {parts[0]} changes the mesh, "
                "the controller or the FMUs")
    if parts[0] == "layers" and parts[-1] not in LAYER_PLANT_KEYS:
        return f"a robustness study may vary a layer's {list(LAYER_PLANT_KEYS)} (the mesh stays the nominal one)"
    return None


def load_study(path) -> Study:
    """Read and validate a study file and every case it makes (module docstring)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise StudyError(f"study file {path}: cannot be read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"study file {path}: not valid TOML: {exc}") from None
    problems: list[Problem] = []
    for k in data:
        if k not in ("study", "base", "vary"):
            problems.append(Problem(k, "unknown table", "a study file has [study], [base] and [[vary]]"))
    st = data.get("study", {})
    for k in st:
        if k not in STUDY_KEYS:
            problems.append(Problem(f"study.{k}", st[k], f"unknown key; allowed keys are {list(STUDY_KEYS)}"))
    mode, design = st.get("mode", "cases"), st.get("design", "grid")
    if mode not in MODES:
        problems.append(Problem("study.mode", mode, f"one of {list(MODES)}"))
    if design not in DESIGNS:
        problems.append(Problem("study.design", design, f"one of {list(DESIGNS)}"))
    samples = _number({"samples": st.get("samples", 1)}, "samples", "study", problems, lo=1, hi=MAX_CASES,
                      integer=True)
    seed = _number({"seed": st.get("seed", 0)}, "seed", "study", problems, lo=0, hi=2 ** 32 - 1, integer=True)
    points = _number({"flutter_points": st.get("flutter_points", 30)}, "flutter_points", "study", problems, lo=5,
                     hi=400, integer=True)
    cosim = st.get("cosimulate", False)
    if not isinstance(cosim, bool) or (cosim and mode != "robustness"):
        problems.append(Problem("study.cosimulate", cosim, "true or false (true with mode = 'robustness' only)"))
    entries = data.get("vary", [])
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        problems.append(Problem("vary", entries, "one or more [[vary]] tables"))
        entries = []
    variations = [_variation(e, i, design, problems) for i, e in enumerate(entries)] if design in DESIGNS else []
    fields = [v.field for v in variations if v]
    if len(set(fields)) != len(fields):
        problems.append(Problem("vary", fields, "each field at most once"))
    if mode == "robustness":
        for i, v in enumerate(variations):
            why = v and _robustness_field(v.field)
            if why:
                problems.append(Problem(f"vary[{i}].field", v.field, why))
    if problems:
        raise ConfigError(problems, str(path))
    base_raw, base_source = _base_case(st.get("base", "default"), path)
    fixed = data.get("base", {})
    if not isinstance(fixed, dict):
        raise StudyError("[base]: a table of dotted field names and values")
    for f, v in fixed.items():
        set_field(base_raw, f, v)
    variations = tuple(variations)
    cases = _expand(design, variations, samples, seed)
    if len(cases) > MAX_CASES:
        raise StudyError(f"the design makes {len(cases)} cases; at most {MAX_CASES}")
    # every case is a valid configuration, before any work starts
    for i, values in enumerate([{}] + cases):
        label = "the base case" if i == 0 else f"case {i - 1} (" + ", ".join(f"{k} = {v!r}" for k, v in
                                                                          values.items()) + ")"
        try:
            _configure(base_raw, values, f"{path.name}: {label}")
        except ConfigError:
            raise
        except StudyError as exc:
            raise StudyError(f"{path.name}: {exc}") from None
    return Study(st.get("name", path.stem), str(path), mode, design, samples or 1, seed or 0, points or 30,
                 bool(cosim), base_raw, base_source, variations, tuple(cases))


# ----------------------------------------------------------------------------------
# One case (runs on a worker)
# ----------------------------------------------------------------------------------

_STRUCTURES: dict[str, object] = {}
"""Per worker process: undeformed structural models by the hash of what they depend on."""
STRUCTURE_CACHE = 4


def structure_key(cfg: WingConfig) -> str:
    from .export import canonical_config
    c = canonical_config(cfg)
    part = {k: c[k] for k in ("geometry", "mesh", "layers", "electrodes", "boundary", "materials")}
    return hashlib.sha256(json.dumps(part, sort_keys=True, default=str).encode()).hexdigest()


def cached_aeroelastic(cfg: WingConfig):
    """build_aeroelastic with the worker's cached undeformed structure; (model, reused)."""
    from .aeroelastic import build_aeroelastic
    from .structure import build_structure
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
    from .export import canonical_config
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
    from .mesh import check_memory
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
    from .design import design_controller, design_report, failed_checks
    from .flutter import flutter_analysis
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
        des = design_controller(cfg, model, truth=False)     # the design model's loop (no truth plant)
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


# ----------------------------------------------------------------------------------
# Robustness: the nominal controller on a perturbed plant
# ----------------------------------------------------------------------------------

def nominal_controller(cfg: WingConfig) -> dict:
    """What a worker needs of the nominal design (plain arrays): the continuous gain K,
    the sampled law (K_x, K_u, h, master), the nominal (A, B) of its reconstruction, and
    M_nom L_nom (nf, n) of its modal filter; plus its hash and closed-loop figures."""
    from .aeroelastic import build_aeroelastic
    from .design import design_controller
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model, truth=False)
    red, rss, loop = des.reduced, des.rss, des.loop
    filt = np.asarray(model.mass @ red.left)
    nom = {"K": rss.K, "K_x": loop.K_x, "K_u": loop.K_u, "h": loop.h, "master": loop.master, "A": rss.A,
           "B": rss.B, "filter": filt, "n_modes": red.n_modes, "n_free": model.n_free,
           "closed_loop_max_real_per_s": float(np.linalg.eigvals(rss.closed_loop).real.max()),
           "sampled_spectral_radius": loop.spectral_radius}
    digest = hashlib.sha256()
    for k in ("K", "K_x", "K_u", "A", "B", "filter"):
        digest.update(np.ascontiguousarray(nom[k]).tobytes())
    digest.update(f"{loop.h}{loop.master}".encode())
    nom["hash"] = digest.hexdigest()
    return nom


def measurement_map(W: np.ndarray) -> np.ndarray:
    """C_W = diag(1, W, W): the controller's x' = [dP', chi_nom', chi_nom''] of a plant
    x_p' = [dP', chi_p', chi_p'']."""
    n, n_p = W.shape
    C = np.zeros((1 + 2 * n, 1 + 2 * n_p))
    C[0, 0] = 1.0
    C[1:1 + n, 1:1 + n_p] = W
    C[1 + n:, 1 + n_p:] = W
    return C


def closed_loop_continuous(K, A_p, B_p, C_W) -> np.ndarray:
    """x_p' = A_cl x_p of u = -K C_W x_p' (module docstring)."""
    m = B_p.shape[1]
    return A_p - B_p @ np.linalg.solve(np.eye(m) + K @ C_W @ B_p, K @ C_W @ A_p)


def closed_loop_sampled(nom: dict, A_p, B_p, C_W) -> np.ndarray:
    """The nominal sampled law on the plant (A_p, B_p) seen through C_W, on the exact ZOH
    of step h.  The controller reconstructs x^_k = G (m_k - B u_held), m_k = C_W (A_p x_k
    + B_p u_held), and computes c_k = -K_x x^_k - K_u c_k-1 = -E x_k - F u_held - K_u c_k-1,
    E = K_x G C_W A_p, F = K_x G (C_W B_p - B).  Gauss-Seidel applies c_k over step k
    (u_held = c_k-1; state [x_k, c_k-1]); Jacobi over step k + 1 (u_held = c_k-2; state
    [x_k, c_k-1, c_k-2]).  For the nominal plant (C_W = I) these are the loops of
    builder.sampled.SampledLoop.closed_loop_under (Jacobi with one more zero eigenvalue)."""
    from .sampled import zoh
    nx, m = A_p.shape[0], B_p.shape[1]
    Phi, Gam = zoh(A_p, B_p, nom["h"])
    G = np.linalg.inv(nom["A"])
    E = nom["K_x"] @ G @ C_W @ A_p
    F = nom["K_x"] @ G @ (C_W @ B_p - nom["B"])
    Ku = nom["K_u"]
    if nom["master"] == "gauss-seidel":
        return np.block([[Phi - Gam @ E, -Gam @ (F + Ku)], [-E, -(F + Ku)]])
    Z = np.zeros((m, m))
    return np.block([[Phi, Gam, np.zeros((nx, m))], [-E, -Ku, -F], [np.zeros((m, nx)), np.eye(m), Z]])


def _robustness_outputs(cfg: WingConfig, model, nom: dict) -> dict:
    from .reduction import modal_reduction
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
    return out


# ----------------------------------------------------------------------------------
# Robustness with the FMUs (study.cosimulate)
# ----------------------------------------------------------------------------------

def nominal_fmus(cfg: WingConfig, out_dir: Path) -> Path:
    """The nominal pair built once (native, FMI 2.0) into out_dir/nominal_fmus; its
    controller FMU is shared by every case."""
    from .export import build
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

    from .cosim import CoSimulationDiverged, cosimulate
    from .design import design_controller
    from .export import (CONTROLLER_FILE, PLANT_FILE, PLANT_NAME, build_native_fmu, choose_backend, content_guid,
                         fmu_data)
    des = design_controller(cfg, model, truth=False)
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


# ----------------------------------------------------------------------------------
# Running a study
# ----------------------------------------------------------------------------------

ROWS_FILE, PARQUET_FILE, CSV_FILE = "rows.jsonl", "results.parquet", "results.csv"
SCHEDULER_TIMEOUT_S = 30
"""How long a --scheduler address may take to answer [s]."""


def _tasks(study: Study, nominal: dict | None, controller_fmu: str | None) -> list[dict]:
    settings = {"mode": study.mode, "flutter_points": study.flutter_points, "cosimulate": study.cosimulate,
                "nominal_hash": nominal["hash"] if nominal else None}
    tasks = []
    for i, values in enumerate(study.cases):
        source = f"{Path(study.source).name}: case {i}"
        cfg = _configure(study.base_raw, values, source)
        tasks.append({"index": i, "values": values, "base_raw": study.base_raw, "source": source,
                      "hash": case_hash(cfg, settings), "mode": study.mode, "flutter_points": study.flutter_points,
                      "nominal": nominal, "controller_fmu": controller_fmu})
    return tasks


def read_rows(out_dir: Path) -> dict[str, dict]:
    """The rows already computed (by case hash); a line cut off by a kill is skipped."""
    path = Path(out_dir) / ROWS_FILE
    rows = {}
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            rows[row["hash"]] = row
    return rows


def _client(workers: int, scheduler: str | None, memory_limit="auto"):
    """(client, cluster): the cluster at `scheduler`, or a LocalCluster of `workers`
    single-threaded processes (BLAS held to one thread each, so N workers use N cores)
    with memory_limit each (distributed's "auto": the machine's memory / workers)."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except Exception as exc:
            raise StudyError(f"--scheduler {scheduler}: no Dask scheduler answered ({type(exc).__name__}: {exc})") \
                from None
    one = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    try:
        # env goes to each worker's Nanny: the worker process starts with it
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40, env=one, memory_limit=memory_limit)
    except Exception as exc:
        raise StudyError(f"the Dask LocalCluster of {workers} workers did not start ({type(exc).__name__}: {exc})") \
            from None
    return Client(cluster), cluster


def run_study(study: Study, out_dir, workers: int = 2, scheduler: str | None = None, progress=None,
              serial: bool = False, memory_limit="auto") -> list[dict]:
    """Run the cases that out_dir does not hold yet, on Dask (or in this process with
    serial = True), and write the table and the plots.  progress(done, failed, total,
    eta_s) after each row; memory_limit: of each LocalCluster worker ("auto", bytes or
    "4GiB").  Returns the rows in case order."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = controller_fmu = None
    if study.mode == "robustness":
        base = _configure(study.base_raw, {}, f"{Path(study.source).name}: the base case")
        nominal = nominal_controller(base)
        if study.cosimulate:
            controller_fmu = str(nominal_fmus(base, out))
    tasks = _tasks(study, nominal, controller_fmu)
    done = read_rows(out)
    todo = [t for t in tasks if t["hash"] not in done]
    total, t0 = len(tasks), time.perf_counter()
    counts = {"done": total - len(todo), "failed": sum(1 for t in tasks if t["hash"] in done and
                                                       done[t["hash"]]["error"])}
    start_done = counts["done"]

    def record(row, fh):
        fh.write(json.dumps(row, default=_json_default) + "\n")
        fh.flush()
        done[row["hash"]] = row
        counts["done"] += 1
        counts["failed"] += bool(row["error"])
        if progress is not None:
            rate = (counts["done"] - start_done) / max(time.perf_counter() - t0, 1e-9)
            progress(counts["done"], counts["failed"], total, (total - counts["done"]) / rate if rate else math.nan)

    if progress is not None:
        progress(counts["done"], counts["failed"], total, math.nan)
    rows_path = out / ROWS_FILE
    cut = rows_path.is_file() and rows_path.stat().st_size > 0 and not rows_path.read_bytes().endswith(b"\n")
    with open(rows_path, "a", encoding="utf-8") as fh:
        if cut:                                  # a line cut off by a kill: end it, it is skipped when read
            fh.write("\n")
        if serial or not todo:
            for t in todo:
                record(run_case(t), fh)
        else:
            from distributed import as_completed
            client, cluster = _client(workers, scheduler, memory_limit)
            try:
                futures = {client.submit(run_case, t, key=f"smartwing-case-{t['hash']}", pure=False): t
                           for t in todo}
                for fut in as_completed(futures):
                    t = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as exc:       # a worker that died with the case
                        row = {"index": t["index"], "hash": t["hash"], **t["values"],
                               "error": f"worker lost: {type(exc).__name__}: {exc}"[:2000], "wall_s": math.nan}
                    record(row, fh)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    rows = [done[t["hash"]] for t in tasks]
    write_table(rows, study, out)
    plot_study(rows, study, out, nominal)
    return rows


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    return str(x)


def columns(rows: list[dict], study: Study) -> list[str]:
    """index, hash, the varied fields, then every output (first seen order), error,
    wall_s, worker."""
    head = ["index", "hash", *study.fields]
    tail = ["error", "wall_s", "worker"]
    out = list(head)
    for r in rows:
        for k in r:
            if k not in out and k not in tail:
                out.append(k)
    return out + tail


def write_table(rows: list[dict], study: Study, out: Path) -> tuple[Path, Path]:
    """results.parquet (pyarrow) and results.csv: one row per case, in case order."""
    import csv

    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = columns(rows, study)
    table = {c: [r.get(c) for r in rows] for c in cols}
    for c, vals in table.items():               # one type per column: floats (NaN for missing) or str/bool
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            table[c] = [math.nan if v is None else float(v) if c not in ("index", "free_dof",
                                                                          "higher_order_modes") else v
                        for v in vals]
    pq.write_table(pa.table(table), out / PARQUET_FILE)
    with open(out / CSV_FILE, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    return out / PARQUET_FILE, out / CSV_FILE


def read_table(out_dir) -> list[dict]:
    """The rows of results.parquet (for scripts and tests)."""
    import pyarrow.parquet as pq
    return pq.read_table(Path(out_dir) / PARQUET_FILE).to_pylist()


# ----------------------------------------------------------------------------------
# Plots
# ----------------------------------------------------------------------------------

FIELD_UNITS = {"altitude": "m", "thickness": "m", "chord": "m", "semi_span": "m", "skew_deg": "deg", "E": "Pa",
               "rho": "kg/m^3", "density": "kg/m^3", "speed_of_sound": "m/s", "step_size": "s", "ratio": "-",
               "frequency": "Hz", "mach": "-"}


def field_label(field: str) -> str:
    """An axis label: the dotted name with its unit where the key's unit is known."""
    unit = FIELD_UNITS.get(str(_path(field)[-1]))
    return f"{field} [{unit}]" if unit else field


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_study(rows: list[dict], study: Study, out: Path, nominal: dict | None = None) -> list[Path]:
    """The study's plots (PNG): the flutter boundary in the Mach-altitude plane with the
    flight point (a grid over flight.mach and flight.altitude); contours of trim voltage
    and flutter margin over two varied fields (any other two-field grid); the robustness
    scatter (closed-loop max Re against each perturbation); one-field studies: the
    outputs against the field."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    good = [r for r in rows if not r.get("error")]
    if not good:
        return []
    fields = study.fields
    paths = []
    base = from_dict(copy.deepcopy(study.base_raw), "base")
    if study.mode == "robustness":
        fig, axes = plt.subplots(1, len(fields), figsize=(4.5 * len(fields), 3.8), squeeze=False)
        for ax, f in zip(axes[0], fields):
            x = [r[f] for r in good]
            ax.scatter(x, [r["closed_loop_max_real_reduced_per_s"] for r in good], s=14,
                       label=f"reduced ({nominal['n_modes'] if nominal else ''} modes)")
            ax.scatter(x, [r["closed_loop_max_real_higher_order_per_s"] for r in good], s=14, marker="x",
                       label=f"higher order ({HIGHER_ORDER_FACTOR}x modes)")
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set_xlabel(field_label(f))
            ax.set_ylabel("closed-loop max Re [1/s]")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.suptitle(f"{study.name}: nominal RSS-LQR (continuous law) on perturbed plants")
        paths.append(_save(plt, fig, out / "robustness_scatter.png"))
        return paths
    if study.design == "grid" and len(fields) == 2:
        fx, fy = fields
        xs, ys = sorted({r[fx] for r in rows}), sorted({r[fy] for r in rows})
        grid = {(r[fx], r[fy]): r for r in good}

        def z(key):
            return np.array([[grid.get((x, y), {}).get(key, math.nan) for x in xs] for y in ys], dtype=float)
        if set(fields) == {"flight.mach", "flight.altitude"}:
            mx = fx == "flight.mach"
            X, Y = (xs, ys) if mx else (ys, xs)
            margin = z("flutter_margin") if mx else z("flutter_margin").T
            fig, ax = plt.subplots(figsize=(6.4, 4.8))
            from matplotlib.colors import TwoSlopeNorm
            lo, hi = np.nanmin(margin), np.nanmax(margin)
            norm = TwoSlopeNorm(0.0, min(lo, -1e-9), max(hi, 1e-9))       # white at the boundary
            cs = ax.contourf(X, np.array(Y) / 1e3, margin, levels=20, cmap="RdBu", norm=norm)
            fig.colorbar(cs, ax=ax, label="flutter margin q_F / q - 1")
            if lo < 0 < hi:
                ax.contour(X, np.array(Y) / 1e3, margin, levels=[0.0], colors="k", linewidths=2)
            ax.plot([base.flight.mach], [base.flight.altitude / 1e3], "k*", ms=14, label="flight point")
            ax.set_xlabel("Mach number")
            ax.set_ylabel("altitude [km]")
            ax.set_title(f"{study.name}: flutter boundary (black: q = q_F)")
            ax.legend(loc="upper left")
            paths.append(_save(plt, fig, out / "flutter_boundary.png"))
            return paths
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
        for ax, key, label in ((axes[0], "trim_voltage_V", "trim voltage [V]"),
                               (axes[1], "flutter_margin", "flutter margin q_F / q - 1")):
            cs = ax.contourf(xs, ys, z(key), levels=16, cmap="viridis")
            fig.colorbar(cs, ax=ax, label=label)
            ax.set_xlabel(field_label(fx))
            ax.set_ylabel(field_label(fy))
        fig.suptitle(f"{study.name}: trim voltage and flutter margin")
        paths.append(_save(plt, fig, out / "design_contours.png"))
        return paths
    keys = [("flutter_q_Pa", "q_F [Pa]"), ("trim_voltage_V", "trim voltage [V]"),
            ("flutter_margin", "flutter margin"), ("closed_loop_max_real_per_s", "closed-loop max Re [1/s]")]
    fig, axes = plt.subplots(len(fields), len(keys), figsize=(3.6 * len(keys), 3.0 * len(fields)), squeeze=False)
    for i, f in enumerate(fields):
        for ax, (key, label) in zip(axes[i], keys):
            ax.scatter([r[f] for r in good], [r[key] for r in good], s=12)
            ax.set_xlabel(field_label(f))
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    fig.suptitle(study.name)
    paths.append(_save(plt, fig, out / "study_outputs.png"))
    return paths


def progress_bar(stream=sys.stderr):
    """progress(done, failed, total, eta_s) printing a one-line bar (redrawn on a
    terminal, one line per 10 % otherwise)."""
    state = {"last": -1}

    def show(done, failed, total, eta):
        frac = done / total if total else 1.0
        tty = stream.isatty()
        if not tty and int(frac * 10) == state["last"] and done != total:
            return
        state["last"] = int(frac * 10)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        left = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        line = f"[{bar}] {done}/{total} cases, {failed} failed, about {left} left"
        stream.write(("\r" + line) if tty else line + "\n")
        if tty and done == total:
            stream.write("\n")
        stream.flush()
    return show
