"""Reading and validating a wing case file (TOML) into a WingConfig (builder.config.case).

Validation collects *every* problem of a file and raises one ``ConfigError`` that names
each field, the value found and the allowed range.  The CLI prints it without a
traceback.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ConfigError, Problem
from .atmosphere import Z_MAX, standard_atmosphere
from .library import Material, load_library, parse_material
from .case import (
    AeroSpec, Boundary, ControlSpec, DEFAULT_FLIGHT, DEFAULT_NOISE_DENSITY, DampingSpec, ELEMENTS,
    ENVELOPE_LIMITS, ESTIMATORS, Electrode, EnvelopeSpec, FEEDBACKS, FMI_VERSIONS, FlightCondition, FmuSpec, Geometry, LAWS, Layer,
    MASTERS, MODELS, MeshSpec, PISTON_THEORY_MIN_MACH, POLINGS, ReductionSpec, RollSpec,
    SENSOR_FILTERS, DEFAULT_SENSOR_FILTER, SENSOR_KINDS, SENSOR_UNITS, SIDES, SKEW_RANGE_DEG, STATION_TOL, SensorSpec, TOP_LEVEL,
    WingConfig, default_sensors)
from .stations import electrode_rows, span_stations, surface_plane

# ---------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------

def _num(tbl: dict, key: str, where: str, problems: list[Problem], *, default=None,
         lo=None, hi=None, lo_open=False, unit="", required=True):
    v = tbl.get(key, default)
    fld = f"{where}.{key}" if where else key
    if v is None:
        if required:
            problems.append(Problem(fld, None, f"required: a number{(' in ' + unit) if unit else ''}"))
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        problems.append(Problem(fld, v, f"a finite number{(' in ' + unit) if unit else ''} is required"))
        return None
    v = float(v)
    bad = (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi)
    if bad:
        u = f" {unit}" if unit else ""
        if hi is None:
            rng = f"must be {'>' if lo_open else '>='} {lo:g}{u}"
        else:
            rng = f"must lie in {'(' if lo_open else '['}{lo:g}, {hi:g}]{u}"
        problems.append(Problem(fld, v, rng))
        return None
    return v


def _int(tbl: dict, key: str, where: str, problems: list[Problem], *, default=None, lo=1, hi=100000):
    v = tbl.get(key, default)
    fld = f"{where}.{key}"
    if isinstance(v, bool) or not isinstance(v, int):
        problems.append(Problem(fld, v, f"an integer in [{lo}, {hi}] is required"))
        return None
    if not lo <= v <= hi:
        problems.append(Problem(fld, v, f"an integer in [{lo}, {hi}] is required"))
        return None
    return v


def _choice(tbl: dict, key: str, where: str, choices, problems: list[Problem], default=None):
    v = tbl.get(key, default)
    if v not in choices:
        problems.append(Problem(f"{where}.{key}", v, f"one of {list(choices)}"))
        return None
    return v


def from_dict(data: dict, source: str = "<dict>") -> WingConfig:
    """Validate a parsed TOML document and return the WingConfig (ConfigError lists all problems)."""
    problems: list[Problem] = []
    for key in data:
        if key not in TOP_LEVEL:
            problems.append(Problem(key, "unknown table", f"top-level tables are {list(TOP_LEVEL)}"))

    case = _table(data, "case", problems)
    typo = _unknown_keys(case, "case", ("name", "description"), problems)
    name = str(case.get("name", Path(source).stem))
    description = str(case.get("description", ""))

    g = _table(data, "geometry", problems)
    typo |= _unknown_keys(g, "geometry", ("chord", "semi_span", "model"), problems)
    chord = _num(g, "chord", "geometry", problems, lo=0.0, lo_open=True, unit="m")
    semi_span = _num(g, "semi_span", "geometry", problems, lo=0.0, lo_open=True, unit="m")
    model = _choice(g, "model", "geometry", MODELS, problems, default="whole")

    m = _table(data, "mesh", problems)
    typo |= _unknown_keys(m, "mesh", ("chordwise", "spanwise", "element"), problems)
    chordwise = _int(m, "chordwise", "mesh", problems, default=1)
    spanwise = _int(m, "spanwise", "mesh", problems, default=4)
    element = _choice(m, "element", "mesh", ELEMENTS, problems, default="incompatible")

    # Materials: library, overridden/extended by the case's [materials.NAME] tables.
    raw_materials = dict(load_library())
    for mname, tbl in _table(data, "materials", problems).items():
        if isinstance(tbl, dict):
            raw_materials[mname] = tbl
        else:
            problems.append(Problem(f"materials.{mname}", tbl, "a table ([materials.NAME]) is required"))

    layers: list[Layer] = []
    n_problems = len(problems)
    raw_layers = _entries(data, "layers", problems)
    if not raw_layers and len(problems) == n_problems:
        problems.append(Problem("layers", data.get("layers", []), "at least one [[layers]] table is required"))
    layers_ok = len(problems) == n_problems         # the electrodes' surfaces refer to the layers
    used: dict[str, Material] = {}
    for i, tbl in enumerate(raw_layers):
        where = f"layers[{i}]"
        typo |= _unknown_keys(tbl, where, ("name", "material", "thickness", "skew_deg", "poling", "divisions"),
                              problems)
        lname = str(tbl.get("name", f"layer{i + 1}"))
        mat = tbl.get("material")
        if mat not in raw_materials:
            problems.append(Problem(f"{where}.material", mat, f"one of {sorted(raw_materials)}"))
            mat = None
        elif mat not in used:
            parsed = parse_material(mat, raw_materials[mat], f"materials.{mat}", problems)
            if parsed is not None:
                used[mat] = parsed
        t = _num(tbl, "thickness", where, problems, lo=0.0, lo_open=True, unit="m")
        skew = _num(tbl, "skew_deg", where, problems, default=0.0, lo=SKEW_RANGE_DEG[0],
                    hi=SKEW_RANGE_DEG[1], unit="deg")
        poling = _choice(tbl, "poling", where, POLINGS, problems, default="+z")
        div = _int(tbl, "divisions", where, problems, default=1, hi=1000)
        layers.append(Layer(lname, mat, t, skew, poling, div))

    geometry = Geometry(chord, semi_span, model)
    mesh = MeshSpec(chordwise, spanwise, element)
    geometry_ok = None not in (semi_span, model, spanwise)  # all the span stations need

    electrodes: list[Electrode] = []
    raw_el = _entries(data, "electrodes", problems)
    names = set()
    for i, tbl in enumerate(raw_el):
        where = f"electrodes[{i}]"
        typo |= _unknown_keys(tbl, where, ("name", "surface", "side", "span", "grounded"), problems)
        ename = tbl.get("name")
        if not isinstance(ename, str) or not ename:
            problems.append(Problem(f"{where}.name", ename, "a non-empty string is required"))
            ename = f"electrode{i}"
        elif ename in names:
            problems.append(Problem(f"{where}.name", ename, "electrode names must be unique"))
        names.add(ename)
        surface = tbl.get("surface")
        if not layers_ok:
            surface = None                          # not checkable against broken layers
        elif not isinstance(surface, str) or surface_plane(surface, len(raw_layers)) is None:
            problems.append(Problem(f"{where}.surface", surface,
                                    f"'bottom', 'top' or 'interface:i' with i in [1, {len(raw_layers) - 1}]"
                                    if len(raw_layers) > 1 else "'bottom' or 'top' (one layer: no interfaces)"))
            surface = None
        side = _choice(tbl, "side", where, SIDES, problems, default="both")
        span = tbl.get("span", [0.0, 1.0])
        if (not isinstance(span, list) or len(span) != 2
                or not all(isinstance(s, (int, float)) and not isinstance(s, bool) for s in span)
                or not 0.0 <= span[0] <= span[1] <= 1.0):
            problems.append(Problem(f"{where}.span", span,
                                    "[lo, hi] fractions of the semi-span with 0 <= lo <= hi <= 1"))
            span = None
        grounded = tbl.get("grounded", False)
        if not isinstance(grounded, bool):
            problems.append(Problem(f"{where}.grounded", grounded, "true or false"))
            grounded = None
        if side == "left" and model == "half":
            problems.append(Problem(f"{where}.side", side, "a half model has no left side: 'both' or 'right'"))
            side = None
        electrodes.append(Electrode(ename, surface, side, tuple(span) if span else None, grounded))

    b = _table(data, "boundary", problems)
    typo |= _unknown_keys(b, "boundary", ("clamp_y",), problems)
    clamp_y = b.get("clamp_y", [0.0])
    if (not isinstance(clamp_y, list) or not clamp_y
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in clamp_y)):
        problems.append(Problem("boundary.clamp_y", clamp_y,
                                "a non-empty list of span stations y [m]; a mesh needs a clamped node"))
        clamp_y = None
    boundary = Boundary(tuple(float(v) for v in clamp_y) if clamp_y else ())

    # Checks that need the node stations of the mesh (not after a typo: a mistyped key
    # falls back to its default, and what follows from that would only mislead).
    if geometry_ok and layers_ok and not typo:
        y = span_stations(geometry, mesh)
        if clamp_y:
            for v in clamp_y:
                if not np.any(np.abs(y - v) <= STATION_TOL * semi_span):
                    problems.append(Problem("boundary.clamp_y", v,
                                            f"clamps no node: node stations are y = {np.round(y, 9).tolist()} m"))
        owner: dict[tuple[int, int], str] = {}
        for i, el in enumerate(electrodes):
            if None in (el.surface, el.side, el.span):
                continue
            rows = np.flatnonzero(electrode_rows(el, geometry, y))
            if rows.size == 0:
                problems.append(Problem(f"electrodes[{i}]", el.name,
                                        f"selects no nodes (side {el.side!r}, span {list(el.span)}, "
                                        f"node stations |y|/l = {np.round(np.abs(y) / semi_span, 6).tolist()})"))
                continue
            plane = surface_plane(el.surface, len(layers))
            for r in rows:
                other = owner.get((plane, int(r)))
                if other is not None and other != el.name:
                    problems.append(Problem(f"electrodes[{i}]", el.name,
                                            f"shares nodes with electrode {other!r} on {el.surface}; "
                                            "a node can belong to one electrode only"))
                    break
                owner[(plane, int(r))] = el.name

    warn: list[str] = []
    flight = _parse_flight(_table(data, "flight", problems, DEFAULT_FLIGHT), problems, warn)
    aero = _parse_aero(_table(data, "aero", problems), problems)
    roll = _parse_roll(_table(data, "roll", problems), [e for e in electrodes if e.grounded is False], problems)
    reduction = _parse_reduction(_table(data, "reduction", problems), problems)
    control = _parse_control(_table(data, "control", problems), problems, reduction.n_modes)
    damping = _parse_damping(_table(data, "damping", problems), problems)
    fmu = _parse_fmu(_table(data, "fmu", problems), problems)
    if reduction is not None and fmu.plant_modes and fmu.plant_modes < reduction.n_modes:
        problems.append(Problem("fmu.plant_modes", fmu.plant_modes,
                                f"at least reduction.n_modes = {reduction.n_modes} (the truth plant contains the "
                                "design model), or 0 for the default"))
    sensors = _parse_sensors(data, geometry if geometry_ok and chord is not None else None, control, problems)
    envelope = _parse_envelope(data, flight, roll, problems)

    if problems:
        raise ConfigError(problems, source)
    return WingConfig(name, description, geometry, mesh, tuple(layers), tuple(electrodes), boundary,
                      used, source, flight, aero, roll, tuple(warn), reduction, control, damping, fmu, sensors,
                      envelope)


def _range(tbl: dict, key: str, default, limits, unit: str, problems: list[Problem]):
    """A [lo, hi] pair inside limits with lo < hi, or None (a problem recorded)."""
    v = tbl.get(key, list(default))
    lo, hi = limits
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
            and lo <= v[0] < v[1] <= hi):
        problems.append(Problem(f"envelope.{key}", v, f"two numbers [low, high] in {unit} with {lo:g} <= low < "
                                f"high <= {hi:g}"))
        return None
    return float(v[0]), float(v[1])


def _parse_envelope(data: dict, flight, roll, problems: list[Problem]) -> EnvelopeSpec:
    d = EnvelopeSpec()
    if "envelope" not in data:
        return d
    e = _table(data, "envelope", problems)
    _unknown_keys(e, "envelope", ("mach", "altitude", "grid", "map_margin"), problems)
    mach = _range(e, "mach", d.mach, ENVELOPE_LIMITS["mach"], "- (Mach number)", problems)
    alt = _range(e, "altitude", d.altitude, ENVELOPE_LIMITS["altitude"], "m (geometric)", problems)
    grid = e.get("grid", list(d.grid))
    if not (isinstance(grid, (list, tuple)) and len(grid) == 2 and all(
            isinstance(x, int) and not isinstance(x, bool) and 2 <= x <= 64 for x in grid)):
        problems.append(Problem("envelope.grid", grid, "two integers [n_mach, n_altitude], each in [2, 64]"))
        grid = d.grid
    margin = _num(e, "map_margin", "envelope", problems, default=d.map_margin, lo=0.0, hi=2.0,
                  unit="- (fraction of each range)")
    if flight is not None:
        if flight.altitude is None:
            problems.append(Problem("flight", "density/speed_of_sound",
                                    "an [envelope] needs the reference [flight] given by altitude (the envelope "
                                    "is in standard-atmosphere altitude)"))
        else:
            for key, v, rng in (("mach", flight.mach, mach), ("altitude", flight.altitude, alt)):
                if rng is not None and not rng[0] <= v <= rng[1]:
                    problems.append(Problem(f"flight.{key}", v, f"must lie in envelope.{key} = [{rng[0]:g}, "
                                            f"{rng[1]:g}] (the reference point of the envelope model)"))
    if roll is not None and roll.twist_stiffness != "structural":
        problems.append(Problem("roll.twist_stiffness", roll.twist_stiffness,
                                "'structural' with an [envelope] (the 'aeroelastic' trim twist is not affine in "
                                "the dynamic pressure)"))
    return EnvelopeSpec(mach or d.mach, alt or d.altitude, tuple(int(x) for x in grid),
                        margin if margin is not None else d.map_margin, True)


def _parse_sensors(data: dict, geometry, control: ControlSpec, problems: list[Problem]) -> tuple[SensorSpec, ...]:
    """[[sensors]] entries, or the default layout when there are none."""
    entries = _entries(data, "sensors", problems)
    if not entries:
        return default_sensors(geometry) if geometry is not None else ()
    out, names = [], set()
    for i, t in enumerate(entries):
        where = f"sensors[{i}]"
        _unknown_keys(t, where, ("name", "kind", "x", "y", "noise_density", "filter", "filter_order", "cutoff_hz"),
                      problems)
        name = t.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,40}", name):
            problems.append(Problem(f"{where}.name", name, "a name of letters, digits and _ (starting with a letter, "
                                                             "at most 41 characters)"))
            continue
        if name in names:
            problems.append(Problem(f"{where}.name", name, "is used by another sensor; names must be unique"))
        names.add(name)
        kind = _choice(t, "kind", where, SENSOR_KINDS, problems, default=None)
        if kind is None:
            if "kind" not in t:
                problems.append(Problem(f"{where}.kind", None, f"required: one of {list(SENSOR_KINDS)}"))
            continue
        unit = SENSOR_UNITS[kind]
        noise = _num(t, "noise_density", where, problems, default=DEFAULT_NOISE_DENSITY[kind], lo=0.0, hi=1e3,
                     unit=f"{unit}/sqrt(Hz)")
        x = y = 0.0
        if kind == "accelerometer":
            if geometry is None:
                continue
            lo_y = -geometry.semi_span if geometry.model == "whole" else 0.0
            x = _num(t, "x", where, problems, default=None, lo=0.0, hi=geometry.chord, unit="m (from the leading edge)")
            y = _num(t, "y", where, problems, default=None, lo=lo_y, hi=geometry.semi_span, unit="m (from the root)")
            for k, v in (("x", x), ("y", y)):
                if v is None and k not in t:
                    problems.append(Problem(f"{where}.{k}", None, "required for an accelerometer [m]"))
            if x is None or y is None:
                continue
        else:
            for k in ("x", "y"):
                if k in t:
                    problems.append(Problem(f"{where}.{k}", t[k], f"a {kind} measures the rigid roll and has no "
                                                                  "position; remove it"))
        order0, cutoff0 = DEFAULT_SENSOR_FILTER[kind]
        filt = _choice(t, "filter", where, SENSOR_FILTERS, problems, default="butterworth") or "butterworth"
        order = _int(t, "filter_order", where, problems, default=order0, lo=1, hi=SENSOR_FILTER_MAX_ORDER)
        cutoff = _num(t, "cutoff_hz", where, problems, default=cutoff0, lo=0.0, lo_open=True, hi=SENSOR_CUTOFF_MAX_HZ,
                      unit="Hz")
        if filt == "none":
            for k in ("filter_order", "cutoff_hz"):
                if k in t:
                    problems.append(Problem(f"{where}.{k}", t[k], "a sensor with filter = \"none\" has no low-pass; "
                                                                  "remove it"))
        out.append(SensorSpec(name, kind, float(x), float(y), float(noise if noise is not None else 0.0), filt,
                              int(order if order is not None and filt != "none" else 0),
                              float(cutoff if cutoff is not None else cutoff0)))
    if control.feedback == "sensors" and out and not any(s.kind == "gyro" for s in out) and not problems:
        problems.append(Problem("sensors", [s.name for s in out],
                                "no gyro: the roll rate P is not observable from accelerations alone (they see "
                                "dP/dt only); add a [[sensors]] entry with kind = \"gyro\""))
    return tuple(out)


SENSOR_FILTER_MAX_ORDER = 8
SENSOR_CUTOFF_MAX_HZ = 1e4
"""The limits of a sensor's low-pass ([[sensors]] filter_order, cutoff_hz [Hz])."""

STEP_RANGE_S = (1e-5, 0.1)
"""The limits of [fmu] step_range [s]."""


def _parse_fmu(f: dict, problems: list[Problem]) -> FmuSpec:
    d = FmuSpec()
    _unknown_keys(f, "fmu", ("step_size", "stop_time", "master", "fmi_version", "plant_modes", "step_range"),
                  problems)
    plant_modes = _int(f, "plant_modes", "fmu", problems, default=d.plant_modes, lo=0, hi=400)
    h = _num(f, "step_size", "fmu", problems, default=d.step_size, lo=1e-6, hi=0.1, unit="s")
    T = _num(f, "stop_time", "fmu", problems, default=d.stop_time, lo=0.0, lo_open=True, hi=3600.0, unit="s")
    if h is not None and T is not None and h > T:
        problems.append(Problem("fmu.step_size", h, f"must not exceed fmu.stop_time = {T:g} s"))
    master = _choice(f, "master", "fmu", MASTERS, problems, default=d.master)
    fmi = f.get("fmi_version", d.fmi_version)
    if isinstance(fmi, bool) or fmi not in FMI_VERSIONS:
        problems.append(Problem("fmu.fmi_version", fmi, f"one of {list(FMI_VERSIONS)} (FMI 2.0 or 3.0)"))
        fmi = d.fmi_version
    rng = f.get("step_range", list(d.step_range))
    if not (isinstance(rng, (list, tuple)) and len(rng) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in rng)
            and STEP_RANGE_S[0] <= rng[0] < rng[1] <= STEP_RANGE_S[1]):
        problems.append(Problem("fmu.step_range", rng, f"two steps [h_min, h_max] in s with {STEP_RANGE_S[0]:g} <= "
                                f"h_min < h_max <= {STEP_RANGE_S[1]:g}"))
        rng = d.step_range
    elif h is not None and not rng[0] <= h <= rng[1]:
        problems.append(Problem("fmu.step_size", h, f"must lie in fmu.step_range = [{rng[0]:g}, {rng[1]:g}] s (the "
                                "steps the controller serves)"))
    return FmuSpec(h if h is not None else d.step_size, T if T is not None else d.stop_time, master or d.master,
                   int(fmi), plant_modes if plant_modes is not None else d.plant_modes,
                   (float(rng[0]), float(rng[1])))


def _parse_damping(d: dict, problems: list[Problem]) -> DampingSpec:
    _unknown_keys(d, "damping", ("ratio", "frequency"), problems)
    ratio = _num(d, "ratio", "damping", problems, default=0.0, lo=0.0, hi=0.2, unit="- (damping ratio)")
    if ratio is None or ratio == 0.0:
        return DampingSpec()
    freq = _num(d, "frequency", "damping", problems, default=None, lo=0.0, lo_open=True, hi=1e6, unit="Hz")
    return DampingSpec(ratio, freq) if freq is not None else DampingSpec()


def _table(data: dict, key: str, problems: list[Problem], default=None) -> dict:
    t = data.get(key, {} if default is None else default)
    if not isinstance(t, dict):
        problems.append(Problem(key, t, f"a table ([{key}] section) is required"))
        return {}
    return t


def _unknown_keys(tbl: dict, where: str, allowed, problems: list[Problem]) -> bool:
    """Every key of tbl outside allowed is a problem (with the closest allowed key as a
    "did you mean"); returns whether there was one."""
    import difflib
    found = False
    for k in tbl:
        if k not in allowed:
            close = difflib.get_close_matches(str(k), list(allowed), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            problems.append(Problem(f"{where}.{k}", tbl[k], f"unknown key; {hint}allowed keys are {list(allowed)}"))
            found = True
    return found


def _entries(data: dict, key: str, problems: list[Problem]) -> list[dict]:
    """The tables of an array of tables ([[key]]); anything else is a problem."""
    raw = data.get(key, [])
    if not isinstance(raw, list):
        problems.append(Problem(key, raw, f"an array of tables ([[{key}]] sections) is required"))
        return []
    out = []
    for i, t in enumerate(raw):
        if isinstance(t, dict):
            out.append(t)
        else:
            problems.append(Problem(f"{key}[{i}]", t, f"a table (a [[{key}]] section) is required"))
    return out


def _parse_reduction(r: dict, problems: list[Problem]) -> ReductionSpec:
    d = ReductionSpec()
    _unknown_keys(r, "reduction", ("n_modes", "static_correction"), problems)
    n = _int(r, "n_modes", "reduction", problems, default=d.n_modes, lo=1, hi=200)
    sc = r.get("static_correction", d.static_correction)
    if not isinstance(sc, bool):
        problems.append(Problem("reduction.static_correction", sc, "true or false"))
        sc = d.static_correction
    return ReductionSpec(n if n is not None else d.n_modes, sc)


def _factors(c: dict, key: str, count: int, what: str, problems: list[Problem]) -> tuple:
    """() or `count` finite factors in (0, 1e6] of [control] key (one per `what`)."""
    if key not in c:
        return ()
    v = c[key]
    ok = (isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
          and all(math.isfinite(x) and 0.0 < x <= 1e6 for x in v))
    if not ok:
        problems.append(Problem(f"control.{key}", v, f"a list of {count} factors in (0, 1e6] ({what}) is required"))
        return ()
    if len(v) != count:
        problems.append(Problem(f"control.{key}", v, f"{len(v)} values given; {count} required ({what})"))
        return ()
    return tuple(float(x) for x in v)


def _parse_control(c: dict, problems: list[Problem], n_modes: int = 10) -> ControlSpec:
    d = ControlSpec()
    keys = ("roll_weight", "modal_velocity_weight", "modal_acceleration_weight", "voltage_weight", "field_limit")
    extra = ("roll_rate_weight", "modal_energy_weight", "gain_margin_floor_db", "phase_margin_floor_deg",
             "input_noise", "modal_energy_scale", "process_noise_scale")
    _unknown_keys(c, "control", keys + ("law", "feedback", "estimator", "process_noise") + extra, problems)
    units = {"roll_weight": "(rad/s^2)^-2", "modal_velocity_weight": "s^2", "modal_acceleration_weight": "s^4",
             "voltage_weight": "V^-2", "field_limit": "V/m"}
    vals = {}
    for k in keys:
        strict = k in ("voltage_weight", "field_limit")      # R must be definite; a limit > 0
        hi = 1e9 if k == "field_limit" else 1e12
        v = _num(c, k, "control", problems, default=getattr(d, k), lo=0.0, lo_open=strict, hi=hi, unit=units[k])
        vals[k] = v if v is not None else getattr(d, k)
    if all(vals[k] == 0.0 for k in keys[:3]):
        problems.append(Problem("control", "all state weights 0",
                                "at least one of roll_weight, modal_velocity_weight, modal_acceleration_weight "
                                "must be > 0"))
    law = _choice(c, "law", "control", LAWS, problems, default=d.law)
    feedback = _choice(c, "feedback", "control", FEEDBACKS, problems, default=d.feedback)
    estimator = _choice(c, "estimator", "control", ESTIMATORS, problems, default=d.estimator)
    qw = _num(c, "process_noise", "control", problems, default=d.process_noise, lo=0.0, lo_open=True, hi=1e6,
              unit="(kg^0.5 m/s^2)^2/Hz")
    more = {}
    for k, unit, hi in (("roll_rate_weight", "(rad/s)^-2", 1e12), ("modal_energy_weight", "J^-1", 1e12),
                        ("gain_margin_floor_db", "dB", 20.0), ("phase_margin_floor_deg", "deg", 89.0),
                        ("input_noise", "V^2/Hz", 1e6)):
        v = _num(c, k, "control", problems, default=getattr(d, k), lo=0.0, hi=hi, unit=unit)
        more[k] = v if v is not None else getattr(d, k)
    if more["input_noise"] and (estimator or d.estimator) != "kalman":
        problems.append(Problem("control.input_noise", more["input_noise"],
                                "0 unless estimator = 'kalman' (the modal and identity estimators have no "
                                "voltage-noise model)"))
    more["modal_energy_scale"] = _factors(c, "modal_energy_scale", n_modes,
                                          "one per design mode, [reduction] n_modes", problems)
    more["process_noise_scale"] = _factors(c, "process_noise_scale", n_modes + 1,
                                           "the roll, then one per design mode: 1 + [reduction] n_modes", problems)
    return ControlSpec(**vals, law=law or d.law, feedback=feedback or d.feedback, estimator=estimator or d.estimator,
                       process_noise=qw if qw is not None else d.process_noise, **more)


def _parse_flight(f: dict, problems: list[Problem], warn: list[str]) -> FlightCondition | None:
    _unknown_keys(f, "flight", ("mach", "altitude", "density", "speed_of_sound"), problems)
    mach = _num(f, "mach", "flight", problems, default=None, unit="-")
    if mach is not None and mach <= 1.0:
        problems.append(Problem("flight.mach", mach, "must be > 1: piston theory is a supersonic theory"))
        mach = None
    elif mach is not None and mach < PISTON_THEORY_MIN_MACH:
        warn.append(f"flight.mach = {mach:g}: first-order piston theory is inaccurate below Mach "
                    f"{PISTON_THEORY_MIN_MACH:g}; results are indicative only")
    has_alt = "altitude" in f
    has_air = "density" in f or "speed_of_sound" in f
    if has_alt and has_air:
        problems.append(Problem("flight", "altitude and density/speed_of_sound",
                                "give either altitude [m] or both density [kg/m^3] and speed_of_sound [m/s]"))
        return None
    if has_air:
        rho = _num(f, "density", "flight", problems, lo=0.0, lo_open=True, unit="kg/m^3")
        a = _num(f, "speed_of_sound", "flight", problems, lo=0.0, lo_open=True, unit="m/s")
        if None in (mach, rho, a):
            return None
        return FlightCondition(mach, rho, a, None)
    alt = _num(f, "altitude", "flight", problems, default=None, lo=0.0, hi=Z_MAX, unit="m (1976 standard atmosphere)")
    if None in (mach, alt):
        return None
    air = standard_atmosphere(alt)
    return FlightCondition(mach, air.density, air.speed_of_sound, alt)


def _parse_aero(a: dict, problems: list[Problem]) -> AeroSpec:
    _unknown_keys(a, "aero", ("wetted_faces", "damping"), problems)
    faces = a.get("wetted_faces", 2)
    if faces not in (1, 2) or isinstance(faces, bool):
        problems.append(Problem("aero.wetted_faces", faces, "1 (the paper's one-sided formula) or 2 (a wing)"))
        faces = 2
    damping = a.get("damping", True)
    if not isinstance(damping, bool):
        problems.append(Problem("aero.damping", damping, "true or false"))
        damping = True
    return AeroSpec(faces, damping)


def _parse_roll(r: dict, inputs: list, problems: list[Problem]) -> RollSpec:
    _unknown_keys(r, "roll", ("rate", "twist_stiffness", "pattern"), problems)
    rate = _num(r, "rate", "roll", problems, default=1.5, unit="rad/s")
    if rate is not None and not (0.0 < abs(rate) <= 20.0):
        problems.append(Problem("roll.rate", rate, "|P_d| must lie in (0, 20] rad/s"))
    stiff = _choice(r, "twist_stiffness", "roll", ("structural", "aeroelastic"), problems, default="structural")
    names = [e.name for e in inputs]
    raw = r.get("pattern", {n: 1.0 for n in names})
    pattern = []
    if not isinstance(raw, dict):
        problems.append(Problem("roll.pattern", raw, f"a table of electrode weights, keys from {names}"))
    else:
        for k, v in raw.items():
            if k not in names:
                problems.append(Problem(f"roll.pattern.{k}", v, f"not an input electrode; one of {names}"))
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                problems.append(Problem(f"roll.pattern.{k}", v, "a finite number (weight of the roll voltage)"))
            else:
                pattern.append((k, float(v)))
        if names and raw and not any(abs(w) > 0 for _, w in pattern) and len(pattern) == len(raw):
            problems.append(Problem("roll.pattern", raw, "at least one weight must be non-zero"))
    return RollSpec(rate if rate is not None else 1.5, stiff or "structural", tuple(pattern))


def load(path: str | Path) -> WingConfig:
    """Read and validate a case file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([Problem("file", str(path), f"cannot be read ({exc.strerror})")], str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([Problem("file", str(path), f"is not valid TOML: {exc}")], str(path)) from None
    return from_dict(data, str(path))


DEFAULT_CASE = "default_wing.toml"


def default_path() -> Path:
    """Path of the shipped default case (the paper's example wing)."""
    return Path(str(resources.files("builder").joinpath(f"data/{DEFAULT_CASE}")))


def load_default(overrides: dict | None = None) -> WingConfig:
    """The paper's example wing, refined mesh (``builder/data/default_wing.toml``);
    overrides: {"table.key": value} set in the file's tables before it is validated
    (e.g. {"fmu.step_size": 5e-3, "fmu.master": "jacobi"})."""
    if not overrides:
        return load(default_path())
    raw = tomllib.loads(default_path().read_text(encoding="utf-8"))
    for dotted, value in overrides.items():
        table, key = dotted.split(".", 1)
        raw.setdefault(table, {})[key] = value
    edits = ", ".join(f"{k} = {v!r}" for k, v in overrides.items())
    return from_dict(raw, f"{default_path().name} with {edits}")


def shipped_case(name: str) -> Path:
    """Path of a case file shipped in builder/data (e.g. 'paper_wing_16')."""
    return Path(str(resources.files("builder").joinpath(f"data/{name}.toml")))


def load_paper_mesh() -> WingConfig:
    """The example wing on the paper's own 16-brick mesh (``builder/data/paper_wing_16.toml``)."""
    return load(shipped_case("paper_wing_16"))

