"""The records of a wing case: one frozen dataclass per table of the case file, with
units in the docstrings, and the allowed values of every choice field.

Coordinates used everywhere in smartwing-fmu (right-handed):

* x: chordwise, in the flow direction, leading edge at x = 0, trailing edge at x = chord;
* y: spanwise, root (clamped section) at y = 0, right tip at y = +semi_span
  (whole wing: left tip at y = -semi_span);
* z: thickness, mid-plane of the layer stack at z = 0, upper surface at z = +h/2.

Units: SI (m, Pa, kg, V, s, rad); angles in the file are in degrees (``skew_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .library import Material

ELEMENTS = ("incompatible", "trilinear")
"""Brick formulations: 'incompatible' = Wilson-Taylor incompatible modes (locking-free),
'trilinear' = the paper's plain 8-node brick with full 2x2x2 Gauss integration."""

MODELS = ("whole", "half")
SIDES = ("both", "right", "left")
POLINGS = ("+z", "-z")
SKEW_RANGE_DEG = (-90.0, 90.0)
STATION_TOL = 1e-9  # relative tolerance for matching a node station, times the span


@dataclass(frozen=True)
class Geometry:
    """Planform of the plate wing.

    chord     : chord length c [m] (x direction)
    semi_span : semi-span l [m] (root to one tip, y direction)
    model     : 'whole' (y in [-l, l], root clamped at y = 0) or 'half' (y in [0, l])
    """

    chord: float
    semi_span: float
    model: str = "whole"


@dataclass(frozen=True)
class MeshSpec:
    """Mesh divisions.  chordwise: elements along x; spanwise: elements along y per half;
    element: one of ELEMENTS.  Divisions through the thickness are per layer."""

    chordwise: int
    spanwise: int
    element: str = "incompatible"


@dataclass(frozen=True)
class Layer:
    """One lamina of the stack, listed bottom (z = -h/2) to top.

    material  : material library key
    thickness : layer thickness [m]
    skew_deg  : angle of the material 1-axis from x towards y [deg], in [-90, 90]
    poling    : '+z' or '-z' (direction of the material 3-axis)
    divisions : elements through the layer thickness (>= 1)
    """

    name: str
    material: str
    thickness: float
    skew_deg: float = 0.0
    poling: str = "+z"
    divisions: int = 1


@dataclass(frozen=True)
class Electrode:
    """A set of nodes held at one potential.

    surface  : 'bottom', 'top' or 'interface:i' (the face between layer i and i+1, 1-based)
    side     : 'both', 'right' (y > 0) or 'left' (y < 0); 'both' includes the root line
    span     : (lo, hi) fractions of the semi-span, |y|/l in [lo, hi] (inclusive)
    grounded : held at 0 V (True) or an actuator input (False: one voltage input)
    """

    name: str
    surface: str
    side: str = "both"
    span: tuple[float, float] = (0.0, 1.0)
    grounded: bool = False


@dataclass(frozen=True)
class Boundary:
    """Mechanical boundary conditions: all of u, v, w are fixed at the nodes whose
    y coordinate equals one of ``clamp_y`` [m] (default: the root, y = 0)."""

    clamp_y: tuple[float, ...] = (0.0,)


PISTON_THEORY_MIN_MACH = 1.6
"""Below this Mach number first-order piston theory is inaccurate (paper Section II.C)."""


@dataclass(frozen=True)
class FlightCondition:
    """Free stream.  mach [-] > 1; density [kg/m^3]; speed_of_sound [m/s]; altitude [m]
    (geometric, 1976 standard atmosphere) or None when density and speed of sound were
    given explicitly."""

    mach: float
    density: float
    speed_of_sound: float
    altitude: float | None = None

    @property
    def velocity(self) -> float:
        """U = M a [m/s]."""
        return self.mach * self.speed_of_sound

    @property
    def dynamic_pressure(self) -> float:
        """q = rho U^2 / 2 [Pa]."""
        return 0.5 * self.density * self.velocity ** 2

    @property
    def beta(self) -> float:
        """sqrt(M^2 - 1) [-]."""
        return math.sqrt(self.mach ** 2 - 1.0)


@dataclass(frozen=True)
class AeroSpec:
    """Piston-theory options: wetted_faces 2 (a wing: flow on both faces, ERRATA 4) or 1
    (the paper's one-sided panel formula); damping: include the aerodynamic damping C_A."""

    wetted_faces: int = 2
    damping: bool = True


@dataclass(frozen=True)
class RollSpec:
    """Steady roll.  rate: desired roll rate P_d [rad/s]; twist_stiffness: 'structural'
    (paper Eq 66, K q = B_V V) or 'aeroelastic' (K + K_A, ERRATA 13); pattern: weight of
    each input electrode in the roll voltage, V = u_r * pattern."""

    rate: float = 1.5
    twist_stiffness: str = "structural"
    pattern: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class DampingSpec:
    """Structural damping, stiffness-proportional (Rayleigh beta): C_s = beta K with
    beta = 2 ratio / (2 pi frequency) [s], i.e. the damping ratio ``ratio`` at ``frequency``
    [Hz], growing linearly with frequency above it.  ratio = 0 (the paper: no structural
    damping) leaves only the aerodynamic damping."""

    ratio: float = 0.0
    frequency: float | None = None

    @property
    def beta(self) -> float:
        """Rayleigh stiffness coefficient beta [s]."""
        return 0.0 if self.ratio == 0.0 else self.ratio / (math.pi * self.frequency)


@dataclass(frozen=True)
class ReductionSpec:
    """Modal reduction (paper Section V).  n_modes: real modal coordinates kept (a complex
    pair cut in half is completed, so the model may keep one more); static_correction: keep
    the truncated modes' static response to the voltages (exact static twist)."""

    n_modes: int = 10
    static_correction: bool = True


FIELD_LIMIT_V_PER_M = 30e6
"""Maximum operating field of PVDF film, 30 V/um (Measurement Specialties, Piezo Film
Sensors Technical Manual, 1999, Table 1: 'maximum operating voltage' 30 V/um for
drawn, poled PVDF); the voltage limit is this times the thinnest layer's thickness."""


@dataclass(frozen=True)
class ControlSpec:
    """RSS-LQR weights (paper Eqs 116-120) on x' = [dP', chi', chi''] and u = dV.

    roll_weight                 : Q entry of the roll acceleration dP' [(rad/s^2)^-2]
    modal_velocity_weight       : Q entries of chi' [s^2 per unit chi^2]
    modal_acceleration_weight   : Q entries of chi'' [s^4 per unit chi^2]
    voltage_weight              : R entries of each electrode voltage [V^-2]
    field_limit                 : allowed electric field in a layer [V/m]; the peak voltage
                                  of a manoeuvre must stay below field_limit x thinnest layer,
                                  and the controller FMU clips its voltages to that limit
    law                         : "sampled" (default): the RSS-LQR optimal for the sampled
                                  loop that is actually run (the paper's cost discretised
                                  exactly over the hold, for [fmu] step_size and master);
                                  "continuous": the paper's continuous-time law, sampled
    feedback, estimator, process_noise : the sensor-feedback controller (builder.control.estimator)
    input_noise                 : white noise on the voltages in the Kalman filter's model,
                                  Q_c += q_u B B^T [V^2/Hz] (loop-transfer recovery at the plant
                                  input, Doyle and Stein 1979: the filter stops trusting the
                                  modelled actuation; 0: none)
    roll_rate_weight            : a weight on the roll rate deviation itself, dP^2 [(rad/s)^-2],
                                  added to the paper's cost (0: the paper's)
    modal_energy_weight         : a weight on the design modes' energy, |lambda_i| chi_i^2 + chi_i'^2
                                  [J^-1 per unit of mass-normalised coordinate], added to the
                                  paper's cost (0: the paper's); raises the loop gain where
                                  the paper's minimum-energy weights leave the disk margin at
                                  about 0.6 (docs/model.md, "Margins")
    modal_energy_scale          : () or one factor per design mode (n_modes values > 0): the
                                  modal-energy weight of mode i is modal_energy_weight x
                                  modal_energy_scale[i] (the multi-model synthesis's structured
                                  weights, validation/multimodel_synthesis.py; (): all 1)
    process_noise_scale         : () or 1 + n_modes factors > 0: the Kalman filter's process
                                  noise on the roll acceleration and on each design mode's
                                  acceleration is process_noise x the factor (the modes of the
                                  truth plant above the design's keep process_noise; (): all 1)
    gain_margin_floor_db, phase_margin_floor_deg : the build refuses a design whose disk
                                  margins (balanced, skew 0) on the largest truth plant, at the
                                  design step under either timing class, are below these
                                  (defaults: MIL-F-9490D's 6 dB and 45 degrees)
    """

    roll_weight: float = 1.0
    modal_velocity_weight: float = 1.0
    modal_acceleration_weight: float = 1.0
    voltage_weight: float = 1e-2
    field_limit: float = FIELD_LIMIT_V_PER_M
    law: str = "sampled"
    feedback: str = "sensors"
    estimator: str = "kalman"
    process_noise: float = 1e-4
    input_noise: float = 0.0
    roll_rate_weight: float = 0.0
    modal_energy_weight: float = 0.0
    gain_margin_floor_db: float = 6.0
    phase_margin_floor_deg: float = 45.0
    modal_energy_scale: tuple = ()
    process_noise_scale: tuple = ()


LAWS = ("sampled", "continuous")
FEEDBACKS = ("sensors", "state")
ESTIMATORS = ("kalman", "modal", "identity")
SENSOR_KINDS = ("accelerometer", "gyro", "angular_accelerometer")
SENSOR_UNITS = {"accelerometer": "m/s2", "gyro": "rad/s", "angular_accelerometer": "rad/s2"}
SENSOR_FILTERS = ("butterworth", "none")
DEFAULT_SENSOR_FILTER = {"accelerometer": (4, 30.0), "gyro": (2, 30.0), "angular_accelerometer": (4, 30.0)}
"""(order, cutoff [Hz]) of a sensor entry's Butterworth low-pass when it gives none
(docs/model.md, "Sensor dynamics"): 4th order at 30 Hz for the accelerometers, 2nd order
at 30 Hz for the gyro.  30 Hz passes the design band with a phase the estimator models
(the flutter pair at 5.3 Hz, bending and torsion up to 43 Hz) and gain-stabilises the modes
the estimator does not model, for any richer wing: |H| = (30/f)^4 is 3.8e-4 at the first
unmodelled mode of the default wing (215 Hz).  It cannot prevent aliasing at the coarse
end of the served steps (the Nyquist frequency of 10 ms is 50 Hz): there the estimator
trusts each sample less (builder.control.estimator.SAMPLE_NOISE_STEP_S)."""
PLANT_MODES_LADDER = (30, 60, 120)
"""Truth plants of the stability ladder (item 2 of issue "A controller that holds against the
real wing"), besides every mode below TRUTH_MODES_BELOW_HZ."""
TRUTH_MODES_BELOW_HZ = 5000.0
"""The largest truth plant of the ladder: every mode of the FE model below this [Hz]."""
DEFAULT_NOISE_DENSITY = {"accelerometer": 1e-3, "gyro": 1e-4, "angular_accelerometer": 1e-2}
"""Noise densities [unit/sqrt(Hz)] of a sensor entry that gives none (docs/model.md,
"Sensors"): 1e-3 m/s^2/sqrt(Hz) (100 ug/sqrt(Hz), a MEMS accelerometer of the
ADXL354/355 class, 20-25 ug/sqrt(Hz), with margin for the signal chain); 1e-4 rad/s/sqrt(Hz)
(0.0057 deg/s/sqrt(Hz), a tactical-grade MEMS gyro); 1e-2 rad/s^2/sqrt(Hz) for an
angular accelerometer."""


@dataclass(frozen=True)
class SensorSpec:
    """One sensor of the wing ([[sensors]]).

    name          : port name suffix (the plant output is ``sensor_<name>``)
    kind          : "accelerometer" (vertical acceleration w'' [m/s^2] of the upper surface at
                    (x, y), rigid roll y dP/dt included, gravity excluded), "gyro" (roll rate
                    [rad/s]) or "angular_accelerometer" (roll acceleration [rad/s^2])
    x, y          : position on the upper surface [m] (accelerometers only; x from the
                    leading edge, y from the root, y < 0 on the left half)
    noise_density : white-noise density [unit/sqrt(Hz)], one-sided, of the sensing element
                    (before the filter); sampled at step h the noise has the variance
                    noise_density^2 / (2 h) (band-limited to 1/(2h))
    filter        : "butterworth" (the sensor's anti-aliasing low-pass, in the plant FMU's
                    signal and in the estimator's model) or "none" (the signal as sampled)
    filter_order  : order of the low-pass (1-8)
    cutoff_hz     : its -3 dB frequency [Hz]
    """

    name: str
    kind: str
    x: float = 0.0
    y: float = 0.0
    noise_density: float = 0.0
    filter: str = "butterworth"
    filter_order: int = 4
    cutoff_hz: float = 30.0

    @property
    def filtered(self) -> bool:
        return self.filter != "none" and self.filter_order > 0

    @property
    def unit(self) -> str:
        return SENSOR_UNITS[self.kind]


def default_sensors(geometry: "Geometry") -> tuple[SensorSpec, ...]:
    """The layout used when a case has no [[sensors]] (docs/model.md, "Sensors"): a roll-rate
    gyro and ten accelerometers, five per half, mirrored about the root, at the leading
    edge and the trailing edge (10 % and 90 % of the chord: torsion is seen as their
    difference, bending as their sum) of the stations 0.55 l and 1.0 l, and at mid-chord at
    0.8 l: bending and torsion of the first modes grow towards the tip, and three spanwise
    stations separate the first from the second bending and torsion shapes."""
    c, l = geometry.chord, geometry.semi_span
    pts = [("le_tip", 0.1, 1.0), ("te_tip", 0.9, 1.0), ("mid_080", 0.5, 0.8), ("le_055", 0.1, 0.55),
           ("te_055", 0.9, 0.55)]
    acc = DEFAULT_NOISE_DENSITY["accelerometer"]
    go, gc = DEFAULT_SENSOR_FILTER["gyro"]
    ao, ac = DEFAULT_SENSOR_FILTER["accelerometer"]
    out = [SensorSpec("roll_rate", "gyro", noise_density=DEFAULT_NOISE_DENSITY["gyro"], filter_order=go, cutoff_hz=gc)]
    sides = (("r", 1.0), ("l", -1.0)) if geometry.model == "whole" else (("r", 1.0),)
    for tag, sign in sides:
        out += [SensorSpec(f"acc_{name}_{tag}", "accelerometer", xc * c, sign * yl * l, acc, filter_order=ao,
                           cutoff_hz=ac) for name, xc, yl in pts]
    return tuple(out)


MASTERS = ("gauss-seidel", "jacobi")
"""The two timing classes a controller is designed for: the voltage computed from the
samples at t_k is held from t_k ("gauss-seidel") or from t_k+1 ("jacobi")."""
TIMING_CLASS = {"gauss-seidel": "gauss-seidel", "gauss-seidel-plant-first": "gauss-seidel",
                "jacobi": "jacobi", "omsimulator": "jacobi"}
"""The fixed-step master orderings of real hosts (builder.fmi.cosim) and their timing class."""
ORDERINGS = tuple(TIMING_CLASS)
FMI_VERSIONS = (2, 3)


@dataclass(frozen=True)
class FmuSpec:
    """FMU export and co-simulation.  step_size: the communication step [s] the controller
    is designed for (DefaultExperiment and `smartwing cosim`); stop_time: the default run
    length [s]; master: the importer's ordering the controller is designed for,
    "gauss-seidel" (the controller's output reaches the plant in the same step) or
    "jacobi" (one step late: every FMU steps on the previous step's outputs, as libcosim
    does); fmi_version: 2 (FMI 2.0, scalar variables, an SSP of the pair) or 3 (FMI 3.0,
    array variables; docs/fmu_usage.md says when to pick which); step_range: [h_min, h_max]
    [s], the fixed communication steps the controller FMU serves (it designs its law for the
    host's step at the first doStep; the build checks the loop over the whole range under
    both timing classes), step_size inside it."""

    step_size: float = 1e-3
    stop_time: float = 4.0
    master: str = "gauss-seidel"
    fmi_version: int = 2
    plant_modes: int = 0
    step_range: tuple = (5e-4, 1e-2)


@dataclass(frozen=True)
class EnvelopeSpec:
    """The flight envelope the FMUs serve ([envelope]; docs/model.md, "Flight envelope").
    mach: [M_min, M_max] [-]; altitude: [z_min, z_max] [m, geometric, 1976 standard
    atmosphere]; the reference [flight] condition inside both.  grid: (n_mach, n_altitude)
    frozen points of the envelope map (builder.control.envelope, `smartwing envelope`), each range split
    evenly; map_margin: how far beyond the envelope the map looks, as a fraction of each
    range on either side.  enabled = False (no [envelope] section): the FMUs hold the
    [flight] condition only, as before."""

    mach: tuple = (1.6, 2.0)
    altitude: tuple = (30000.0, 46000.0)
    grid: tuple = (5, 9)
    map_margin: float = 0.25
    enabled: bool = False


ENVELOPE_LIMITS = {"mach": (1.6, 6.0), "altitude": (0.0, 86000.0)}
"""The widest [envelope] ranges: piston theory from Mach 1.6 (PISTON_THEORY_MIN_MACH; its
aerodynamic damping changes sign at sqrt(2)) to 6 (beyond it real-gas effects); the 1976
standard atmosphere's 0 to 86 km."""


PLANT_MODES_BELOW_HZ = 200.0
"""[fmu] plant_modes = 0 (the default): the plant FMU (the truth plant) keeps every modal
coordinate below this in-vacuo-like frequency |lambda|^(1/2) / 2 pi, and at least
PLANT_MODES_FACTOR times the design model's (docs/model.md, "Truth plant and spillover")."""
PLANT_MODES_FACTOR = 3


@dataclass(frozen=True)
class WingConfig:
    """A validated wing case.  ``materials`` maps every material key used by a layer to
    its Material."""

    name: str
    description: str
    geometry: Geometry
    mesh: MeshSpec
    layers: tuple[Layer, ...]
    electrodes: tuple[Electrode, ...]
    boundary: Boundary
    materials: dict[str, Material] = field(repr=False)
    source: str = "<dict>"
    flight: FlightCondition | None = None
    aero: AeroSpec = AeroSpec()
    roll: RollSpec = RollSpec()
    warnings: tuple[str, ...] = ()
    reduction: ReductionSpec = ReductionSpec()
    control: ControlSpec = ControlSpec()
    damping: DampingSpec = DampingSpec()
    fmu: FmuSpec = FmuSpec()
    sensors: tuple[SensorSpec, ...] = ()
    envelope: EnvelopeSpec = EnvelopeSpec()

    @property
    def voltage_limit(self) -> float:
        """Peak electrode voltage allowed [V]: control.field_limit x the thinnest layer."""
        return self.control.field_limit * min(l.thickness for l in self.layers)

    @property
    def roll_pattern(self) -> np.ndarray:
        """(n_inputs,) weights of the input electrodes in the roll voltage, file order."""
        weights = dict(self.roll.pattern)
        return np.array([weights.get(e.name, 0.0) for e in self.input_electrodes])

    @property
    def thickness(self) -> float:
        """Total stack thickness h [m]."""
        return float(sum(l.thickness for l in self.layers))

    @property
    def input_electrodes(self) -> tuple[Electrode, ...]:
        """The electrodes that carry an input voltage, in file order."""
        return tuple(e for e in self.electrodes if not e.grounded)



TOP_LEVEL = ("case", "geometry", "mesh", "layers", "electrodes", "boundary", "materials", "flight", "aero",
             "roll", "damping", "reduction", "control", "fmu", "sensors", "envelope")
DEFAULT_FLIGHT = {"mach": 2.0, "altitude": 11000.0}
