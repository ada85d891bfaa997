"""Steady roll driven by the piezo-induced twist (paper Section III, corrected by ERRATA 1-3, 13).

Strip theory with the supersonic (Ackeret) lift slope C_La = 4 / sqrt(M^2 - 1) per unit
span; the section at span station y sees alpha_e = alpha(y) - P y / U (Eq 46), P the roll
rate, positive when the right tip (y > 0) rises, i.e. a right-handed rotation about +x.
The rolling moment has the arm y (ERRATA 2):

    I dP/dt = q c C_La [ int alpha(y) y dy - (P / U) int y^2 dy ]

over the modelled span (whole wing: -l..l, int y^2 dy = 2 l^3 / 3; half wing: 0..l, with
the half wing's inertia: the same equation by the mirror argument).  The twist
alpha(y) = -dw/dx (ERRATA 5) is the least-squares chordwise slope of w on the node plane
nearest the mid-plane at each span station, linear in the free DOF, and its moment
integral int alpha y dy is exact for the piecewise-linear alpha of the mesh.

The twist comes from the static solution under the roll voltage V = u_r * pattern
(Eq 66-67): K_tw u = B_V V, K_tw = K (paper) or K + K_A (aeroelastic, ERRATA 13).  Hence

    dP/dt = -a P + b u_r,   a = q c C_La (int y^2 dy) / (U I),   b = q c C_La R K_tw^-1 B_V p / I

with I = r^T M r the roll inertia of the FE mass about the root chord (x) axis, r the
rigid rotation v = -z, w = y (ERRATA 1).  The trim voltage for a roll rate P_d is
u* = a P_d / b.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import WingConfig, span_stations
from ..errors import ModelError
from ..fe.solvers import factorize
from ..fe.structure import StructuralModel


def lift_slope(mach: float) -> float:
    """Ackeret supersonic lift-curve slope C_La = 4 / sqrt(M^2 - 1) [1/rad] (ERRATA 3)."""
    return 4.0 / np.sqrt(mach ** 2 - 1.0)


def twist_operator(model: StructuralModel) -> np.ndarray:
    """(n_stations, n_free) matrix A with alpha(y_j) = A @ u [rad] at every span node row j."""
    mesh = model.mesh
    nx, ny, nz = mesh.shape
    nx1, ny1 = nx + 1, ny + 1
    z = mesh.nodes[:, 2]
    k_mid = int(np.argmin(np.abs(z[::nx1 * ny1][: nz + 1])))       # node plane nearest z = 0
    A = np.zeros((ny1, model.n_free))
    for j in range(ny1):
        nodes = np.arange(nx1) + nx1 * (j + ny1 * k_mid)
        x = mesh.nodes[nodes, 0]
        wts = -(x - x.mean()) / np.sum((x - x.mean()) ** 2)            # alpha = -slope of w(x)
        cols = model.dof_index[nodes, 2]
        ok = cols >= 0                                                  # clamped w contributes 0
        A[j, cols[ok]] = wts[ok]
    return A


def moment_weights(y: np.ndarray) -> np.ndarray:
    """Weights w_j with int alpha(y) y dy = sum_j w_j alpha_j, exact for piecewise-linear alpha."""
    w = np.zeros(y.size)
    d = np.diff(y)
    w[:-1] += d / 6.0 * (2 * y[:-1] + y[1:])
    w[1:] += d / 6.0 * (y[:-1] + 2 * y[1:])
    return w


def roll_inertia(model: StructuralModel) -> float:
    """I = r^T M r [kg m^2] with r the rigid rotation about the x axis (all nodes, clamped too)."""
    X = model.mesh.nodes
    r = np.zeros((X.shape[0], 3))
    r[:, 1] = -X[:, 2]
    r[:, 2] = X[:, 1]
    r = r.ravel()
    return float(r @ (model.global_matrices.mass @ r))


@dataclass(frozen=True)
class RollModel:
    """Roll-rate subsystem dP/dt = -a P + b u_r.

    inertia       : I [kg m^2];  damping_coefficient : a [1/s];  gain : b [rad/s^2 per V]
    trim_voltage  : u* = a P_d / b [V], amplitude of the roll pattern
    pattern       : (n_inputs,) electrode weights; electrode voltages V = u_r * pattern
    rate          : P_d [rad/s]
    stations      : (ns,) span stations y [m];  twist_per_volt : (ns,) alpha(y) per unit u_r [rad/V]
    moment_operator     : (nf,) R with int alpha y dy = R @ u [m^2]
    span_y2       : int y^2 dy over the modelled span [m^3]
    lift_slope    : C_La [1/rad];  twist_stiffness : 'structural' or 'aeroelastic'
    displacement_per_volt : (nf, ne) K_tw^-1 B_V, static displacement per volt on each
                    electrode [m/V]; twist_per_volt_dofs (property): per unit u_r
    """

    inertia: float
    damping_coefficient: float
    gain: float
    trim_voltage: float
    pattern: np.ndarray
    rate: float
    stations: np.ndarray
    twist_per_volt: np.ndarray
    moment_operator: np.ndarray
    span_y2: float
    lift_slope: float
    twist_stiffness: str
    displacement_per_volt: np.ndarray

    @property
    def twist_per_volt_dofs(self) -> np.ndarray:
        """(nf,) static displacement per unit u_r [m/V]: displacement_per_volt @ pattern."""
        return self.displacement_per_volt @ self.pattern

    @property
    def time_constant(self) -> float:
        """1 / a [s]."""
        return 1.0 / self.damping_coefficient

    def steady_rate(self, u_r: float) -> float:
        """P_ss = b u_r / a [rad/s]."""
        return self.gain * u_r / self.damping_coefficient


def roll_model(cfg: WingConfig, model: StructuralModel, stiffness_aero=None) -> RollModel:
    """The roll subsystem of a structural model at cfg's flight condition.

    stiffness_aero : K_A in the free DOF, needed when cfg.roll.twist_stiffness == 'aeroelastic'
    """
    fl = cfg.flight
    pattern = cfg.roll_pattern
    if pattern.size == 0 or not np.any(pattern):
        raise ModelError("roll: the wing has no input electrode in the roll pattern")
    K = model.stiffness
    if cfg.roll.twist_stiffness == "aeroelastic":
        if stiffness_aero is None:
            raise ValueError("stiffness_aero: required for twist_stiffness = 'aeroelastic'")
        K = K + stiffness_aero
    # one factorisation, all electrodes: the reduction's roll moment per electrode volt
    # (b_j) uses the same static twist model as the trim
    per_volt = factorize(K, symmetric=cfg.roll.twist_stiffness == "structural", label="K_tw").solve(
        np.asarray(model.voltage_input))
    u_unit = per_volt @ pattern
    y = span_stations(cfg.geometry, cfg.mesh)
    A = twist_operator(model)
    R = moment_weights(y) @ A
    y2 = float((y[-1] ** 3 - y[0] ** 3) / 3.0)
    I = roll_inertia(model)
    cla = lift_slope(fl.mach)
    qcc = fl.dynamic_pressure * cfg.geometry.chord * cla
    a = qcc * y2 / (fl.velocity * I)
    b = qcc * float(R @ u_unit) / I
    if abs(b) < 1e-300:
        raise ModelError("roll: the roll pattern produces no rolling moment (symmetric twist?)")
    return RollModel(I, a, b, a * cfg.roll.rate / b, pattern, cfg.roll.rate, y, A @ u_unit, R, y2,
                     cla, cfg.roll.twist_stiffness, per_volt)
