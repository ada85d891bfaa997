"""Study files: the TOML a study is written in (builder.study's docstring shows it),
validated like a case file, and the list of case configurations it expands to (grid,
Latin hypercube, Monte Carlo over any case-file field by its dotted name)."""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import WingConfig, default_path, from_dict, shipped_case
from ..errors import ConfigError, Problem, SmartwingError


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
        from ..config.library import load_library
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
    """The case of one row: base_raw with `values` set.  A row that varies the flight
    condition (a flight.* field) and not the envelope drops the base's [envelope]: the
    plant FMU's envelope is built around one reference [flight] point, and a study that
    moves the point studies the wing there (flutter, design), not the base's FMU (whose
    envelope would refuse a point outside it)."""
    raw = copy.deepcopy(base_raw)
    if "envelope" in raw and any(f.startswith("flight.") for f in values) and \
            not any(f.startswith("envelope.") for f in values):
        del raw["envelope"]
    for f, v in values.items():
        set_field(raw, f, v)
    return from_dict(raw, source)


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
