"""What goes into the two FMUs: the plant's state-space matrices and output rows, the
controller's gains and estimator, their variable tables with the real dependencies, the
loop condition of the acceleration feedback, and the content GUIDs.

Input: the case (builder.config), the aeroelastic model (builder.aero) and the controller
design (builder.control.design).  Output: FmuData, the arrays both backends ship
(builder.fmi.package writes them).
"""

from __future__ import annotations

import hashlib
import json
import uuid
from dataclasses import asdict, dataclass, replace

import numpy as np

from .. import __version__
from ..aero.aeroelastic import AeroelasticModel
from ..config import WingConfig
from ..control.design import ControllerDesign, tip_nodes, tip_rows
from ..config import MASTERS
from ..control.estimator import PRIOR_MODAL_VELOCITY, PRIOR_ROLL_RATE, estimator_gain
from ..control.sampled import continuous_law
from ..control.sensors import sensor_system
from ..control.parametric import flight_condition, flight_parameters, parametric_model
from ..control.reduction import ReducedModel
from .interface import (FLIGHT_INPUTS, SAMPLE_INDEX, Variable, controller_variables, plant_variables, sensor_port, value_references)

_GUID_NAMESPACE = uuid.UUID("6c1f3a52-4f7e-4b8e-9a43-2f0d3c5e8b11")


@dataclass(frozen=True)
class FmuData:
    """Everything the two FMUs ship, in SI units.

    plant      : A (N, N), B (N, ne), c (N,), V_trim (ne,) [V], C_out (ny, N), D_out (ny, ne),
                 y0 (ny,), roll_rate_design [rad/s]; x = [phi, dP, chi, chi'], N = 2 + 2 n
    controller : the law V = T P_cmd - K1 m + K2 V_held + K3 V_prev (controller_law):
                 T (ne,) [V s/rad], K1 (ne, 1 + 2n), K2, K3 (ne, ne), their *_naive
                 versions, trim_per_rate (ne,) [V s/rad], V_limit [V], step_range [s] (served),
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
    # plant_ref: the arrays at the reference [flight] condition; plant: what the FMU ships (with
    # an [envelope], each array as its affine terms in the flight basis, stacked)
    plant_ref, structure, state_starts = plant_arrays(model, plant_red, des.sensors, W)
    plant = dict(plant_ref)
    if cfg.envelope.enabled:
        plant.update(envelope_terms(cfg, model, plant_red, des.sensors, W, plant_ref))
    N, nb = plant_ref["A"].shape[0], 2 + 2 * n
    V_trim = plant_ref["V_trim"][:ne]
    ctrl_sensors = sensors if des.estimator is not None else None
    ideal = des.estimator is not None and des.estimator.ideal
    ctrl = controller_law(des, red.state_matrices()[1], V_trim / red.roll_rate, cfg.fmu.step_range)
    env = cfg.envelope if cfg.envelope.enabled else None
    pv = plant_variables(n, red.electrode_names, V_trim, red.roll_rate, sensors, env, model.flight)
    cv = controller_variables(red.n_modes, red.electrode_names, V_trim, red.roll_rate, ctrl_sensors, ideal)
    outputs = [v.name for v in pv if v.causality == "output" and v.name != SAMPLE_INDEX]   # the rows of y
    assert plant_ref["C_out"].shape == (len(outputs), N), "plant output matrix out of step with the variable table"
    V_names = [v.name for v in pv if v.causality == "input" and v.name not in FLIGHT_INPUTS]   # [V; noise]
    x0_names = ["roll_angle_0", "roll_rate_0"] + [f"chi_0[{i + 1}]" for i in range(n)] + \
        [f"chi_dot_0[{i + 1}]" for i in range(n)]
    terms = int(plant.get("n_terms", [1])[0])
    flight_names = ["mach", "altitude"] if terms > 1 else [SAMPLE_INDEX, SAMPLE_INDEX]   # unused with one term
    plant_native = {**{k: plant[k] for k in PLANT_TERMS},
                    "vr_V": value_references(pv, V_names), "vr_out": value_references(pv, outputs),
                    "x0_vr": value_references(pv, x0_names),
                    "vr_sample_index": value_references(pv, [SAMPLE_INDEX]),
                    "n_terms": np.array([float(terms)]),
                    "envelope": plant.get("envelope", np.zeros(4)),
                    "flight_reference": plant.get("flight_reference", np.zeros(4)),
                    "vr_flight": value_references(pv, flight_names)}
    start_names = [{x0_names[j] for j in starts} for starts in state_starts]
    P = terms
    flight_rows = set()
    if P > 1:                 # the rows whose numbers, or whose states' starts, change with the flight condition
        ny = len(outputs)
        Ct, Dt = plant["C_out"].reshape(P, ny, N), plant["D_out"].reshape(P, ny, -1)
        y0t = plant["y0"].reshape(P, ny)
        x0t, x0o = plant["x0_map"].reshape(P, N, -1), plant["x0_offset"].reshape(P, N)
        state_varies = np.any(x0t[1:] != 0, axis=(0, 2)) | np.any(x0o[1:] != 0, axis=0)
        for i in range(ny):
            states = structure[i][0]
            if np.any(Ct[1:, i]) or np.any(Dt[1:, i]) or np.any(y0t[1:, i]) or any(state_varies[k] for k in states):
                flight_rows.add(i)
        C_terms, D_terms = list(Ct), list(Dt)
    else:
        C_terms, D_terms = [plant["C_out"]], [plant["D_out"]]
    pv = _with_dependencies(pv, outputs, C_terms, D_terms, structure, start_names, V_names, flight_rows)
    if ctrl_sensors is None:
        nr = red.n_modes
        m_names = ["roll_acceleration"] + [f"chi_dot[{i + 1}]" for i in range(nr)] + \
            [f"chi_ddot[{i + 1}]" for i in range(nr)]
    elif ideal:
        nr = red.n_modes
        m_names = ["roll_rate"] + [f"chi[{i + 1}]" for i in range(nr)] + [f"chi_dot[{i + 1}]" for i in range(nr)]
    else:
        m_names = [sensor_port(sp.name) for sp in ctrl_sensors]
    ctrl = {**ctrl, "drop_blind": drop_blind(des, len(m_names), ctrl_sensors is not None and not ideal)}
    ctrl_native = {**ctrl, "vr_cmd": value_references(cv, ["roll_rate_command"]),
                   "vr_m": value_references(cv, m_names),
                   "vr_held": value_references(cv, [f"V_held[{j + 1}]" for j in range(ne)]),
                   "vr_V": value_references(cv, [f"V[{j + 1}]" for j in range(ne)]),
                   "vr_compensate": value_references(cv, ["compensate_feedthrough"]),
                   "vr_saturated": value_references(cv, ["saturated"]),
                   "vr_saturated_steps": value_references(cv, ["saturated_steps"]),
                   "vr_health": value_references(cv, ["health"]),
                   "vr_dropped": value_references(cv, ["dropped_sensors"]),
                   "vr_sample_index": value_references(cv, [SAMPLE_INDEX]),
                   "vr_nis": (value_references(cv, ["innovation_ratio"]) if ctrl_sensors is not None
                              else np.zeros(1)),
                   "vr_estimate": (value_references(cv, ["roll_rate_estimate"]) if ctrl_sensors is not None
                                   else np.zeros(1))}
    # The controller's outputs are sampled: no direct feedthrough at the FMI level; before
    # the first step V is the trim of the command, clipped (saturated with it), and the
    # count of saturated steps is 0.
    cv = [replace(v, init_depends=("roll_rate_command",) if v.causality == "output" and (
        v.name == "saturated" or (v.name.startswith("V[") and ctrl["trim_per_rate"][int(v.name[2:-1]) - 1] != 0))
        else ()) for v in cv]
    return FmuData(plant, ctrl, pv, cv, plant_native, ctrl_native)


def plant_arrays(model: AeroelasticModel, plant_red: ReducedModel, sensor_model, W: np.ndarray) -> tuple:
    """(arrays, structure, state_starts) of the plant FMU for the truth plant plant_red
    (x = [phi, dP, chi, chi', z], z the sensors' low-pass states): A, B, c, V_trim, C_out,
    D_out, y0, x0_map, x0_offset, roll_rate_design (FmuData.plant); structure: per output
    row the (states, inputs) its equation is built from; state_starts: per state the start
    parameters (indices into [phi, dP, chi, chi']) its x0 is made of."""
    red = plant_red
    n, ne = plant_red.n_modes, len(red.electrode_names)
    specs = sensor_model.specs if sensor_model is not None else ()
    ns = len(specs)
    # x = [phi, dP, chi, chi', z]: z the sensors' low-pass states (builder.control.sensors.SensorSystem)
    system = sensor_system(plant_red, sensor_model) if ns else None
    nb = 2 + 2 * n                                        # [phi, dP, chi, chi']
    nz = system.n_filter if system is not None else 0
    N = nb + nz
    Ar, Br = plant_red.state_matrices()                  # x_r = [dP, chi, chi']
    A = np.zeros((N, N))
    A[0, 1] = 1.0                                        # phi' = dP + P_d
    A[1:nb, 1:nb] = Ar
    # inputs [V (ne); noise (ns)]: the noise enters a filtered sensor's low-pass, an unfiltered one's output
    B = np.zeros((N, ne + ns))
    B[1:nb, :ne] = Br
    if nz:
        A[nb:, 1:nb], A[nb:, nb:] = system.A[system.n_base:, :system.n_base], system.A[system.n_base:, system.n_base:]
        B[nb:, :ne], B[nb:, ne:] = system.B[system.n_base:], system.B_noise[system.n_base:]
    c = np.zeros(N)
    c[0] = red.roll_rate
    V_trim = red.trim_voltage * red.roll_pattern
    S = tip_rows(model)
    ST, SR = S @ plant_red.right, S @ plant_red.static_residual
    # the trim twist is linear in the trim voltage (the plant at another flight condition: its own trim)
    tip_trim = np.asarray(model.twist_displacement)[tip_nodes(model), 2] * (red.trim_voltage / model.roll.trim_voltage)
    acc_x = np.zeros((n, N))                              # chi'' = acc_x x + F dV
    acc_x[:, 2:2 + n] = -plant_red.stiffness
    acc_x[:, 2 + n:nb] = -plant_red.damping
    rows_C, rows_D, y0, structure = [], [], [], []
    no_noise = np.zeros(ns)
    # The structure of each output's equation (the states and inputs it is built from),
    # declared from the equations rather than from the numbers: the modal matrices
    # (stiffness, damping, input, mode shapes at a point) are full, the basis W couples
    # the coordinates its nonzero pattern says.
    phi, dP, volt = {0}, {1}, set(range(ne))
    chi, chid = set(range(2, 2 + n)), set(range(2 + n, nb))

    def add(C, D, y=0.0, noise=no_noise, states=frozenset(), inputs=frozenset()):
        rows_C.append(C), rows_D.append(np.concatenate([D, noise])), y0.append(y)
        structure.append((set(states), set(inputs)))
    e = np.eye(N)
    add(e[0], np.zeros(ne), states=phi)                   # roll_angle
    add(e[1], np.zeros(ne), red.roll_rate, states=dP)     # roll_rate
    add(-red.roll_a * e[1], red.roll_input, states=dP, inputs=volt)   # roll_acceleration
    for i in range(n):
        add(W[i] @ e[2:2 + n], np.zeros(ne), states={2 + j for j in np.flatnonzero(W[i])})          # chi
    for i in range(n):
        add(W[i] @ e[2 + n:nb], np.zeros(ne), states={2 + n + j for j in np.flatnonzero(W[i])})     # chi'
    for i in range(n):
        add(W[i] @ acc_x, W[i] @ plant_red.input, states=chi | chid, inputs=volt)                  # chi''
    for k in range(2):                                    # tip w: trim + T chi + R_s dV
        row = np.zeros(N)
        row[2:2 + n] = ST[k]
        add(row, SR[k], tip_trim[k], states=chi, inputs=volt)
    for k in range(2):                                    # tip a: T chi''
        add(ST[k] @ acc_x, ST[k] @ plant_red.input, states=chi | chid, inputs=volt)
    for j in range(ne):                                   # V_held = V = V_trim + dV
        add(np.zeros(N), np.eye(ne)[j], V_trim[j], inputs={j})
    # each state's start parameters (the x0 of a low-pass: the steady state of its raw signal)
    state_starts = [{k} for k in range(nb)] + [set() for _ in range(nz)]
    if ns:                                                # sensors (builder.control.sensors) + noise
        row_z = nb
        for k in range(ns):
            gyro = specs[k].kind == "gyro"
            raw = dP if gyro else dP | chi | chid
            C_row = np.concatenate([[0.0], system.C[k]])
            if specs[k].filtered:
                o = specs[k].filter_order
                zs = set(range(row_z, row_z + o))
                for zk in zs:
                    state_starts[zk] = set(raw)
                row_z += o
                add(C_row, system.D[k], system.offset[k], np.zeros(ns), states=zs)
            else:
                add(C_row, system.D[k], system.offset[k], np.eye(ns)[k], states=raw,
                    inputs={ne + k} if gyro else volt | {ne + k})
    plant = {"A": A, "B": B, "c": c, "V_trim": np.concatenate([V_trim, np.zeros(ns)]), "C_out": np.array(rows_C),
             "D_out": np.array(rows_D), "y0": np.array(y0), "roll_rate_design": np.array(red.roll_rate)}
    # x0 = x0_map p + x0_offset: the base states are their parameters (dP(0) = roll_rate_0 - P_d),
    # each low-pass state the steady state of its signal from them
    x0_map = np.zeros((N, nb))
    x0_map[:nb] = np.eye(nb)
    x0_offset = np.zeros(N)
    x0_offset[1] = -red.roll_rate
    if nz:
        x0_map[nb:, 1:] = system.steady[:, :system.n_base]
        x0_offset[nb:] = system.steady[:, 0] * -red.roll_rate
    plant["x0_map"], plant["x0_offset"] = x0_map, x0_offset
    return plant, structure, state_starts


PLANT_TERMS = ("A", "B", "c", "V_trim", "C_out", "D_out", "y0", "x0_map", "x0_offset")
"""The plant arrays that depend on the flight condition (stacked by term in the FMU data)."""
AFFINE_TOL = 1e-9
"""Relative agreement of the assembled terms with the plant built at a flight condition
directly (envelope_terms checks it at the envelope's centre): the terms are exact, this
is round-off."""


REFERENCE_TOL = 1e-7
"""Relative agreement at the reference of the reduction's arrays (X_0, from its eigenvalue
blocks) with the model projected on its basis (the eigen-solve's residual: 9e-11 with the
default 30-mode plant, 1.6e-9 with 10 modes, measured)."""


def flight_basis(flight, reference) -> np.ndarray:
    """(5,) phi = [1, theta_K / theta_K,ref, theta_C / theta_C,ref, theta_a / theta_a,ref,
    U_ref / U] (builder.control.parametric.flight_parameters; all 1 at the reference).
    reference: the reference FlightCondition."""
    t, t0 = flight_parameters(flight), flight_parameters(reference)
    return np.concatenate([[1.0], t / t0, [reference.velocity / flight.velocity]])


def flight_weights(flight, reference) -> np.ndarray:
    """(5,) w = [1, phi_1 - 1, ..., phi_4 - 1] (flight_basis): every plant array is
    X = sum_k w_k X_k with X_0 the arrays at the reference itself, so that the plant at the
    reference is the build's reference arrays exactly, not a sum of terms equal to them to
    round-off (the loop's nearly defective eigenvalues turn 1e-9 into 1e-5 of a run)."""
    w = flight_basis(flight, reference)
    w[1:] -= 1.0
    return w


def envelope_terms(cfg: WingConfig, model: AeroelasticModel, plant_red: ReducedModel, sensor_model, W,
                   plant: dict) -> dict:
    """The plant arrays as affine terms in flight_basis (docs/model.md, "Flight envelope"):
    each of PLANT_TERMS stacked as (5 rows, cols) by term: X_0 the reference arrays
    (`plant`, plant_arrays at the reference) and X_k (k >= 1) the change per unit
    phi_k, from plant_arrays at unit flight parameters (the wing in the reference basis,
    builder.control.parametric), so that X = sum_k flight_weights_k X_k;
    with n_terms, the envelope [M_lo, M_hi, z_lo, z_hi] and flight_reference [theta_K,
    theta_C, theta_a (of the reference), U_ref].  Checked against plant_arrays at a flight
    condition inside the envelope (AFFINE_TOL)."""
    par = parametric_model(model, plant_red)
    ref = model.flight
    theta0 = flight_parameters(ref)
    u0 = plant_red.trim_voltage

    def arrays(phi):
        red = par.at_parameters(theta0 * phi[1:4], u0 * phi[4])
        return plant_arrays(model, red, sensor_model, W)[0]
    base = arrays(np.array([1.0, 0, 0, 0, 0]))
    terms = {k: [np.atleast_1d(plant[k])] for k in PLANT_TERMS}
    for j in range(1, 5):
        e = np.zeros(5)
        e[0] = e[j] = 1.0
        a = arrays(e)
        for k in PLANT_TERMS:
            terms[k].append(np.atleast_1d(a[k]) - np.atleast_1d(base[k]))
    env = cfg.envelope
    probe = flight_condition(0.5 * (env.mach[0] + env.mach[1]) + 0.1 * (env.mach[1] - env.mach[0]),
                             0.5 * (env.altitude[0] + env.altitude[1]) - 0.1 * (env.altitude[1] - env.altitude[0]))
    # the terms against the projected model directly: its change from the reference to a
    # probe inside the envelope (affine to round-off), and at the reference the reduction's
    # own arrays against their projection (the eigen-solve's residual, REFERENCE_TOL)
    w, direct = flight_weights(probe, ref), plant_arrays(model, par.at(probe), sensor_model, W)[0]
    projected = arrays(np.ones(5))
    for k in PLANT_TERMS:
        want, at_ref = np.atleast_1d(direct[k]), np.atleast_1d(projected[k])
        got = sum(p * X for p, X in zip(w[1:], terms[k][1:]))
        scale = max(np.abs(want).max(), 1e-300)
        assert np.abs(got - (want - at_ref)).max() <= AFFINE_TOL * scale, f"plant {k}: not affine in the flight basis"
        assert np.abs(terms[k][0] - at_ref).max() <= REFERENCE_TOL * scale, \
            f"plant {k}: the reduction's arrays are not their projection at the reference"
    out = {k: np.concatenate([X.reshape(X.shape[0], -1) if X.ndim > 1 else X for X in terms[k]])
           for k in PLANT_TERMS}
    for k in ("c", "V_trim", "y0", "x0_offset"):
        out[k] = np.concatenate(terms[k])
    out["n_terms"] = np.array([5.0])
    out["envelope"] = np.array([*env.mach, *env.altitude], dtype=float)
    out["flight_reference"] = np.array([*theta0, ref.velocity])
    return out


def controller_law(des: ControllerDesign, B: np.ndarray, trim_per_rate: np.ndarray, step_range) -> dict:
    """The controller FMU's data (fmu_interface.MODEL_DATA["controller"] without the value
    references): the design step's gains of V = T P_cmd - K1 m + K2 V_held + K3 V_prev
    (builder.control.sampled), for compensate_feedthrough = true and false, the voltage
    limit, and what the FMU designs its law from at the host's step (design_inputs), with
    the steps it serves (served_steps of [fmu] step_range)."""
    loop = des.loop
    A = des.rss.A
    g = loop.port_gains(trim_per_rate, A, B)
    ne = B.shape[1]
    if loop.law == "continuous":
        # naive: the law on the measured accelerations as they are, V = V_trim - K m
        naive = {"T": trim_per_rate, "K1": des.gain, "K2": np.zeros((ne, ne)), "K3": np.zeros((ne, ne))}
    else:
        naive = {"T": trim_per_rate, "K1": g["K1"], "K2": np.zeros((ne, ne)), "K3": g["K3"]}
    out = {**g, **{f"{k}_naive": v for k, v in naive.items()}, "trim_per_rate": trim_per_rate,
           "V_limit": np.array([des.voltage_limit]), "law": loop.law, "master": loop.master}
    out = {**out, **estimator_law(des, trim_per_rate, len(g["K1"][0]) if des.estimator is None else None)}
    return {**out, **design_inputs(des, served_steps(des, step_range))}


def drop_blind(des: ControllerDesign, nm: int, sensors: bool) -> np.ndarray:
    """(nm,) 1 for each sensor without which a design mode is unobservable (des.drop_one: the
    controller's fault isolation flags its fault instead of dropping it), 0 for the others
    (all 0 without sensors: nothing is dropped)."""
    out = np.zeros(nm)
    if sensors and des.drop_one is not None:
        out[:] = [1.0 if d["blind"] else 0.0 for d in des.drop_one]
    return out


def served_steps(des: ControllerDesign, step_range) -> tuple[float, float]:
    """[h_min, h_max] [s]: the fixed communication steps the controller FMU serves, designing
    its law for the host's step at the first doStep: [fmu] step_range for the sampled law
    (its design exists at every step); the continuous law's fixed gain only up to its largest
    stable step under either timing class."""
    lo, hi = step_range
    if des.loop.law == "continuous":
        lo = min(lo, CONTINUOUS_MIN_STEP_S)
        hi = min(hi, *(des.stability["continuous"][m]["largest_stable_step_s"] for m in MASTERS))
    return lo, hi


CONTINUOUS_MIN_STEP_S = 1e-5
"""The continuous law's gain does not depend on the step: it serves steps down to this [s]
(its convergence to the continuous loop is tested at 0.25 ms)."""


def design_inputs(des: ControllerDesign, steps: tuple[float, float]) -> dict:
    """What the controller FMU designs its law from at the host's step h (the runtimes'
    sampled_lqr, kalman_design and law_gains; docs/model.md, "Any step, either ordering"):
    the design model (A, B), the paper's weights (Q, R) and, for the Kalman or modal filter,
    its continuous model, process-noise intensity, sensors and their noise densities, and
    the first prior; with the placement of the design coordinates among the estimator's
    and the bounds of the physical range."""
    red, est = des.reduced, des.estimator
    A, B = red.state_matrices()
    nd, ne = A.shape[0], B.shape[1]
    trim = red.trim_voltage * red.roll_pattern / red.roll_rate
    Qx = des.state_weight if des.state_weight is not None else np.zeros((nd, nd))
    out = {"design_A": A, "design_B": B, "design_Q": des.rss.Q, "design_R": des.rss.R, "design_Qx": Qx,
           "design_A_inv": np.linalg.inv(A), "step_range": np.array(steps, dtype=float),
           "K_x_fixed": des.loop.K_x if des.loop.law == "continuous" else np.zeros((ne, nd)),
           "g_trim": -np.linalg.solve(A, B @ trim), "timing": des.loop.master,
           "health_window": np.array([HEALTH_WINDOW_S]), "nis_limits": np.array(NIS_LIMITS)}
    none = {"est_A": np.zeros((1, 1)), "est_B": np.zeros((1, ne)), "est_Qc": np.zeros((1, 1)),
            "est_M": np.zeros((1, 1)), "noise_density": np.zeros(1), "sample_noise_density": np.zeros(1),
            "sample_noise_std": np.zeros(1), "est_P0": np.zeros((1, 1))}
    if est is None:
        return {**out, **none, "est_kind": "none", "est_place": np.arange(nd, dtype=float),
                "estimate_bound": np.full(1, 1e300)}
    model = des.truth_plant if est.kind == "kalman" else red          # the filter's model
    n_e, n = est.n_modes, red.n_modes
    place = np.concatenate([[0], 1 + np.arange(n), 1 + n_e + np.arange(n)]).astype(float)
    out = {**out, "est_kind": est.kind, "est_place": place, "estimate_bound": estimate_bound(des, model)}
    if est.kind == "identity":
        return {**out, **none}
    system = sensor_system(model, des.sensors)            # the filter's model: modes + the sensors' low-passes
    # the filter's innovations are M (y - ...): M = I for the Kalman filter; the modal filter's
    # [gyro; spatial filter] (builder.control.estimator.modal_filter) recovered from L = L_z M
    M = np.eye(est.C.shape[0]) if est.kind == "kalman" else modal_measurement(des)
    density, std = est.sample_noise
    return {**out, "est_A": system.A, "est_B": system.B, "est_Qc": est.process_intensity, "est_M": M,
            "noise_density": des.sensors.noise_density, "sample_noise_density": density, "sample_noise_std": std,
            "est_P0": est.prior_covariance}


HEALTH_WINDOW_S = 0.1
"""Window of the controller's normalised-innovation test [s] (docs/model.md, "Health")."""
NIS_LIMITS = (4.0, 25.0)
"""Mean normalised innovation squared over a window (1 for a filter whose model is the
plant, with the configured noise): above the first the loop is suspect (health = 1), above
the second failed (health = 2)."""


def estimate_bound(des: ControllerDesign, model) -> np.ndarray:
    """(nx,) the physical range of the estimate x^ = [dP, chi, chi']: |dP| <= 10 P_d (the
    co-simulation's divergence bound), |chi_i| <= the amplitude that alone deflects a tip
    point by 1 m (a linear plate model has long left its range there), |chi'_i| <= omega_i
    times that.  Outside it the controller returns fmi2Error (docs/model.md, "Health")."""
    from .cosim import DIVERGENCE_FACTOR, DIVERGENCE_TIP_M
    red = des.reduced
    shapes = np.abs(des.sensors.surface_rows @ model.right) if des.sensors is not None else None
    n_e = model.n_modes
    if shapes is None or not shapes.size:
        chi = np.full(n_e, np.inf)
    else:
        chi = DIVERGENCE_TIP_M / np.maximum(shapes.max(axis=0), 1e-300)
    omega = 2 * np.pi * np.maximum(model.frequencies_hz, 1e-6)
    n_filter = des.estimator.n_states - (1 + 2 * n_e) if des.estimator is not None else 0
    # the sensors' low-pass states hold filtered signals: the modal bounds above cover them
    return np.concatenate([[DIVERGENCE_FACTOR * abs(red.roll_rate)], chi, chi * omega, np.full(n_filter, 1e300)])


def modal_measurement(des: ControllerDesign) -> np.ndarray:
    """M of the modal filter: z = M (y - offset) = [gyro; E y_a] (builder.control.estimator)."""
    sensors, n = des.sensors, des.reduced.n_modes
    acc = np.flatnonzero(sensors.accelerometers)
    gyro = [k for k, s in enumerate(sensors.specs) if s.kind == "gyro"]
    M = np.zeros((1 + n, len(sensors.specs)))
    M[0, gyro[0]] = 1.0
    M[1:, acc] = np.linalg.pinv(sensors.surface_rows[acc] @ des.reduced.right)
    return M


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
            "K_est": estimator_gain(loop, red.n_modes, est.n_modes, est.n_states), "v0": -loop.K_x @ g * red.roll_rate,
            "V_trim_d": V_trim_d, "P_design": np.array([red.roll_rate])}


def _with_dependencies(variables: list[Variable], outputs: list[str], C_terms: list, D_terms: list,
                       structure: list, start_names: list[set], V_names: list[str],
                       flight_rows: set = frozenset()) -> list[Variable]:
    """The plant's dependencies from the structure of y = C_out x + D_out u + y0 (fmu_data:
    per output row, the states and inputs its equation is built from), so that every
    machine writes the same modelDescription: Outputs (while stepping) depend on no input,
    the outputs being latched at the end of each step; InitialUnknowns (in Initialization
    Mode the outputs follow the inputs) on the inputs of the row's structure and on the
    parameters that start its states (start_names[k]: those of state k; a sensor's low-pass
    starts at the steady state of its signal).  The numbers must fit the structure: a nonzero
    outside it is a bug (asserted, for each affine term of an [envelope] plant), a structural
    zero is never declared.  flight_rows: the rows that change with the flight condition,
    which depend on the inputs mach and altitude in Initialization Mode."""
    position = {w.name: k for k, w in enumerate(variables)}     # FMI lists dependencies in table order
    row = {name: i for i, name in enumerate(outputs)}
    out = []
    for v in variables:
        if v.causality != "output":
            out.append(v)
            continue
        if v.name not in row:                  # sample_index: a step count, on nothing
            out.append(replace(v, depends=(), init_depends=()))
            continue
        i = row[v.name]
        states, inputs = structure[i]
        for C_out, D_out in zip(C_terms, D_terms):
            assert set(np.flatnonzero(C_out[i])) <= states and set(np.flatnonzero(D_out[i])) <= inputs, \
                f"{v.name}: its numbers couple a state or input its structure does not"
        init = {V_names[j] for j in inputs} | set().union(*(start_names[k] for k in states))
        if i in flight_rows:
            init |= set(FLIGHT_INPUTS)
        out.append(replace(v, depends=(), init_depends=tuple(sorted(init, key=position.get))))
    return out


def loop_condition(des: ControllerDesign, h: float) -> dict:
    """Stability of the continuous-time RSS law K sampled at step h [s], every way.

    Compensated (the controller removes the plant's feedthrough with V_held): the sampled
    loop of builder.control.sampled.continuous_law, u_k = -(I + K B)^-1 K A x_k, under a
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
