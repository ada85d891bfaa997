"""The wing family of the robustness targets, by projection: the build's check that the
controller holds wings that are not its design model (issue "A controller that holds on a
wing that is not its twin", item 4).

validation case parametric_robustness rebuilds each perturbed wing from the finite
elements (about 10 s each on the default mesh); the build cannot afford 14 of them.  Here
each member is the truth plant's own coordinates chi (q = T chi, L^T M T = I) with the
perturbation applied to the projected operators of builder.control.parametric
(Lambda = L^T K_d T + theta_K L^T K_A1 T, C = L^T C_s T + theta_C L^T C_A1 T):

* stiffness x s (the PVDF's elastic constants, e kept): K_d -> s K_d and, as the
  structural damping is C_s = beta K_d, C_s -> s C_s.  Neglected: the piezoelectric part
  of the condensed K_d, which the rebuild does not scale (k^2 of PVDF ~ 1 %), and the
  change of the trim shape (second order);
* mass x m (the PVDF's density): L^T (m M) T = m I, so Lambda, C, the modal input and the
  roll's a and b divide by m;
* structural damping ratio r: C_s -> (r / r_case) C_s;
* actuation x g (what e31 / e36 +-10 % do to the voltages' modal forces, F_chi and the roll
  moment b; the piezo stiffening neglected as above);
* sensor gains x g and accelerometers moved +-5 mm (the nominal wing, the sensors' rows
  taken at the moved points): as the validation case does them.

Each is the same Galerkin projection on the nominal truth basis that the plant FMU's
flight-condition terms use; tests/control/test_family.py measures it against full rebuilds.
The flight neighbourhood (altitude +-1 km, Mach +-0.05) is ParametricModel.at, exact in
the basis (the envelope's affine terms).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import WingConfig
from ..config.case import FlightCondition
from .parametric import ParametricModel, flight_condition, flight_parameters
from .reduction import ReducedModel
from .sensors import SensorModel, sensor_model

SENSOR_SHIFT_M = 5e-3
"""Accelerometer displacement of the sensors-moved members [m] (validation case
parametric_robustness)."""

FAMILY = (("stiffness", 1.05), ("stiffness", 0.95), ("mass", 1.05), ("mass", 0.95),
          ("actuation", 1.1), ("actuation", 0.9), ("damping", 0.0005), ("damping", 0.005),
          ("sensors moved", SENSOR_SHIFT_M), ("sensors moved", -SENSOR_SHIFT_M),
          ("sensor gains", 1.05), ("sensor gains", 0.95))
"""(kind, value) of each member of the projected family: a factor, a damping ratio, or a
shift [m]."""

NEIGHBOURHOOD = (("altitude", 1000.0), ("altitude", -1000.0), ("mach", 0.05), ("mach", -0.05))
"""(kind, change) of the flight neighbourhood of robustness target b [m, -]."""


def _label(kind: str, value: float) -> str:
    if kind == "damping":
        return f"damping {100 * value:g} %"
    if kind == "sensors moved":
        return f"sensors moved {value * 1e3:+g} mm"
    if kind == "altitude":
        return f"altitude {value / 1e3:+g} km"
    if kind == "mach":
        return f"Mach {value:+g}"
    return f"{kind} x {value:g}"


def perturbed_plant(param: ParametricModel, plant: ReducedModel, kind: str, value: float,
                    damping_ratio: float) -> ReducedModel:
    """The truth plant `plant` (the first plant.n_modes coordinates of param's basis, at
    param's reference flight) with one structural perturbation (module docstring)."""
    p = param.leading(plant.n_modes)
    theta = flight_parameters(p.reference_flight)
    K_s, C_s = p.stiffness_structural, p.damping_structural
    K_a, C_a = theta[0] * p.stiffness_aero_unit, theta[1] * p.damping_aero_unit
    if kind == "stiffness":
        return dataclasses.replace(plant, stiffness=value * K_s + K_a, damping=value * C_s + C_a)
    if kind == "mass":
        return dataclasses.replace(plant, stiffness=plant.stiffness / value, damping=plant.damping / value,
                                   input=plant.input / value, roll_a=plant.roll_a / value,
                                   roll_input=plant.roll_input / value)
    if kind == "damping":
        return dataclasses.replace(plant, damping=(value / damping_ratio) * C_s + C_a)
    if kind == "actuation":
        return dataclasses.replace(plant, input=plant.input * value, roll_input=plant.roll_input * value)
    raise ValueError(f"kind: {kind!r}; one of 'stiffness', 'mass', 'damping', 'actuation'")


def moved_specs(cfg: WingConfig, shift: float) -> tuple:
    """The case's [[sensors]] with every accelerometer moved by `shift` [m] in x and outboard
    in y, clipped to the wing (the other kinds as they are)."""
    return tuple(dataclasses.replace(s, x=min(max(s.x + shift, 0.0), cfg.geometry.chord),
                                     y=float(np.clip(s.y + np.sign(s.y) * shift, -cfg.geometry.semi_span,
                                                     cfg.geometry.semi_span)))
                 if s.kind == "accelerometer" else s for s in cfg.sensors)


def moved_sensors(cfg: WingConfig, model, shift: float) -> SensorModel:
    """The SensorModel of moved_specs, rows taken on the nominal wing `model`."""
    return sensor_model(dataclasses.replace(cfg, sensors=moved_specs(cfg, shift)), model)


def projected_family(cfg: WingConfig, model, param: ParametricModel, plant: ReducedModel,
                     sensors: SensorModel):
    """[(label, plant, SensorModel)] of FAMILY on the truth plant `plant` and its sensors."""
    out = []
    for kind, value in FAMILY:
        label = _label(kind, value)
        if kind == "sensors moved":
            out.append((label, plant, moved_sensors(cfg, model, value)))
        elif kind == "sensor gains":
            out.append((label, plant, dataclasses.replace(sensors, gain=np.full(len(sensors.specs), value))))
        else:
            out.append((label, perturbed_plant(param, plant, kind, value, cfg.damping.ratio), sensors))
    return out


def neighbourhood(cfg: WingConfig, param: ParametricModel, plant: ReducedModel):
    """[(label, plant at the neighbouring flight condition)] of NEIGHBOURHOOD (the plant's
    coordinates; ParametricModel.at)."""
    p = param.leading(plant.n_modes)
    M, z = cfg.flight.mach, cfg.flight.altitude
    if z is None:
        return []
    out = []
    for kind, dv in NEIGHBOURHOOD:
        fl: FlightCondition = flight_condition(M + dv, z) if kind == "mach" else flight_condition(M, z + dv)
        out.append((_label(kind, dv), p.at(fl)))
    return out


def family_stability(cfg: WingConfig, model, truth_plant: ReducedModel, sensors: SensorModel, design: ReducedModel,
                     loops: dict) -> dict:
    """The controller's loops {timing class: (SampledLoop, Estimator)} closed around every
    member of projected_family and of the neighbourhood (truth_stability: the exact sampled
    loop; the controller not redesigned).  {"family": [{label, class: radius}], "neighbourhood":
    [...], "family_worst": (label, class, radius), "family_stable": bool, "neighbourhood_worst",
    "neighbourhood_stable"}."""
    from .estimator import truth_stability
    from .parametric import parametric_model
    from .threads import map_checks
    param = parametric_model(model, truth_plant)
    out = {}
    for name, members in (("family", projected_family(cfg, model, param, truth_plant, sensors)),
                          ("neighbourhood", [(lab, p, sensors) for lab, p in neighbourhood(cfg, param, truth_plant)])):
        def row(member) -> dict:
            label, plant, sm = member
            return {"plant": label, **{m: float(truth_stability(plant, sm, est, loop, design)["spectral_radius"])
                                       for m, (loop, est) in loops.items()}}
        rows = map_checks(row, members)                   # the members side by side
        out[name] = rows
        if rows:
            worst = max(((r["plant"], m, r[m]) for r in rows for m in loops), key=lambda t: t[2])
            out[f"{name}_worst"] = {"plant": worst[0], "timing": worst[1], "spectral_radius": worst[2]}
            out[f"{name}_stable"] = bool(worst[2] < 1.0)
    return out
