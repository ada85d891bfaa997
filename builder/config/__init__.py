"""Stage 0, the case: one TOML file per wing case, read and validated field by field.

Data flow: a case file (and the material library it names) -> WingConfig, the frozen
record every later stage takes (builder.fe -> builder.aero -> builder.control ->
builder.fmi).  This package imports nothing of smartwing-fmu but builder.errors.

* ``case``: the records (Geometry, MeshSpec, Layer, ..., WingConfig) and the allowed
  values of each choice field;
* ``parse``: ``load``, ``from_dict``, ``load_default``, ``shipped_case``: every problem of a
  file at once, as one ConfigError naming each field, its value and the allowed range;
* ``stations``: the node stations of a case (span rows, thickness planes, electrode rows),
  which the validation and builder.fe.mesh share;
* ``library``: the material library (``builder/data/materials.toml``), with sources;
* ``atmosphere``: the 1976 standard atmosphere, which turns a case's altitude into its
  density and speed of sound.

The names below are the public interface (``builder.config.load`` and friends).
"""

from ..errors import ConfigError, Problem
from .case import (
    DEFAULT_FLIGHT, DEFAULT_NOISE_DENSITY, ELEMENTS, ESTIMATORS, FEEDBACKS, FIELD_LIMIT_V_PER_M, FMI_VERSIONS, LAWS,
    MASTERS, MODELS, ORDERINGS, TIMING_CLASS, PISTON_THEORY_MIN_MACH, PLANT_MODES_BELOW_HZ, PLANT_MODES_FACTOR, PLANT_MODES_LADDER, POLINGS,
    SENSOR_KINDS, DEFAULT_SENSOR_FILTER, SENSOR_FILTERS, TRUTH_MODES_BELOW_HZ,
    SENSOR_UNITS, SIDES, SKEW_RANGE_DEG, STATION_TOL, TOP_LEVEL, AeroSpec, Boundary, ControlSpec, DampingSpec,
    Electrode, EnvelopeSpec, ENVELOPE_LIMITS, FlightCondition, FmuSpec, Geometry, Layer, MeshSpec, ReductionSpec, RollSpec, SensorSpec, WingConfig,
    default_sensors)
from .library import Material
from .parse import DEFAULT_CASE, default_path, from_dict, load, load_default, load_paper_mesh, shipped_case
from .stations import electrode_rows, span_stations, surface_plane, thickness_stations

__all__ = [name for name in dir() if not name.startswith("_") and name not in (
    "case", "parse", "stations", "library", "atmosphere")]
