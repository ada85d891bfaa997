"""The reduced wing over the flight envelope: an affine (LPV) model in a fixed modal basis.

Piston theory is affine in its flight parameters (paper Eqs 18-19 with n_f wetted faces,
ERRATA 4) and so is the steady roll (Section III corrected):

    K_A = n_f theta_K K_A1,   theta_K = 2 q / beta                      [Pa]
    C_A = n_f theta_C C_A1,   theta_C = 2 q (M^2 - 2) / (beta^3 U)      [Pa s/m]
    a   = a_1 theta_a,        theta_a = 2 q / (beta U)                  [Pa s/m]   roll damping
    b   = b_1 theta_K                                                   roll moment per volt

(q = rho U^2 / 2, beta = sqrt(M^2 - 1), U = M a_sound, the 1976 standard atmosphere at the
geometric altitude).  The basis is the reference point's: the right and left modal vectors
T, L (L^T M_d T = I) of the deformed (trimmed) structure at the case's [flight] condition,
from one reduction.  Projected once,

    Lambda(p) = L^T K_d T + theta_K L^T (n_f K_A1) T,
    C_chi(p)  = L^T C_s T + theta_C L^T (n_f C_A1) T,     F_chi = L^T B_Vd,

so every reduced operator at a condition p = (Mach, altitude) is a sum of parameter-free
matrices weighted by flight_parameters(p).  Off the reference point Lambda(p) is no
longer block-diagonal: the model is the Petrov-Galerkin projection of the wing at p on the
reference basis.

The trim off the reference point.  Voltage: with the structural twist stiffness
(roll.twist_stiffness = "structural", paper Eq 66) b / theta_K does not depend on p, so
u*(p) = a P_d / b = u*_ref theta_a theta_K,ref / (theta_a,ref theta_K) = u*_ref U_ref / U,
exact.  Twist: q_tw = u* K^-1 B_V p, linear in u*, exact.  Deformed structure: the
reference point's X_d = X + q_tw(u*_ref) is kept (its M_d, K_d, K_A1, C_A1, B_Vd); a full
rebuild at p re-assembles on X + q_tw(u*(p)).  On the default wing, at the envelope's
corners (u*(p) / u*_ref from 0.92 to 1.25), the rebuild's matrices differ from the
reference's by at most 1.1e-4 (K_d), 6e-7 (K_A1, C_A1) and 1.3e-7 (M_d), relative in the
Frobenius norm (docs/model.md, "Flight envelope"); validation case `envelope_plant`
measures what that does to the flutter boundary, the eigenvalues and the trim.  The static residual R_s of
the reduction (the tip-displacement output's voltage feedthrough only) is kept at the
reference's.  The "aeroelastic" twist stiffness (K + K_A, ERRATA 13) makes b a rational
function of theta_K and is refused (EnvelopeError).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..aero.aeroelastic import AeroelasticModel
from ..config import EnvelopeSpec, FlightCondition
from ..config.atmosphere import standard_atmosphere
from ..errors import SmartwingError
from .reduction import ReducedModel

N_PARAMETERS = 3
"""flight_parameters: (theta_K, theta_C, theta_a)."""


class EnvelopeError(SmartwingError, ValueError):
    """A flight condition outside the envelope, or a case the envelope model cannot hold."""


def flight_condition(mach: float, altitude: float) -> FlightCondition:
    """The free stream at Mach `mach` and geometric altitude [m] (1976 standard atmosphere)."""
    air = standard_atmosphere(float(altitude))
    return FlightCondition(float(mach), air.density, air.speed_of_sound, float(altitude))


def flight_parameters(flight: FlightCondition) -> np.ndarray:
    """(3,) theta = [2 q / beta [Pa], 2 q (M^2 - 2) / (beta^3 U) [Pa s/m], 2 q / (beta U) [Pa s/m]]."""
    q, beta, U, M = flight.dynamic_pressure, flight.beta, flight.velocity, flight.mach
    return np.array([2.0 * q / beta, 2.0 * q * (M * M - 2.0) / (beta ** 3 * U), 2.0 * q / (beta * U)])


def check_in_envelope(envelope: EnvelopeSpec, mach: float, altitude: float) -> None:
    """EnvelopeError naming the input outside [envelope] (the FMU refuses the same way)."""
    for name, v, (lo, hi), unit in (("mach", mach, envelope.mach, "-"), ("altitude", altitude, envelope.altitude, "m")):
        if not (math.isfinite(v) and lo <= v <= hi):
            raise EnvelopeError(f"{name}: {v!r} {unit} given, the envelope allows [{lo:g}, {hi:g}] {unit}")


@dataclass(frozen=True)
class ParametricModel:
    """The reduced wing as an affine function of the flight parameters (module docstring).

    reference          : ReducedModel at the reference flight condition (its basis T, L,
                         eigen-structure, electrodes, roll pattern and rate)
    reference_flight   : FlightCondition of the reference point
    stiffness_structural : (n, n) L^T K_d T [1/s^2]
    stiffness_aero_unit  : (n, n) L^T (n_f K_A1) T [1/(s^2 Pa)], per unit theta_K
    damping_structural   : (n, n) L^T C_s T [1/s]
    damping_aero_unit    : (n, n) L^T (n_f C_A1) T [m/(s Pa s)], per unit theta_C (zero
                           with [aero] damping = false)
    roll_damping_unit    : a / theta_a [1/(s Pa s/m)]
    roll_input_unit      : (ne,) b / theta_K [rad/s^2/V/Pa]
    trim_voltage_speed   : u* U [V m/s] (u* = this / U, structural twist stiffness)
    """

    reference: ReducedModel
    reference_flight: FlightCondition
    stiffness_structural: np.ndarray
    stiffness_aero_unit: np.ndarray
    damping_structural: np.ndarray
    damping_aero_unit: np.ndarray
    roll_damping_unit: float
    roll_input_unit: np.ndarray
    trim_voltage_speed: float

    @property
    def n_modes(self) -> int:
        return self.reference.n_modes

    def leading(self, n: int) -> "ParametricModel":
        """The model of the first n coordinates (the design model, a truth plant of the
        ladder), as ReducedModel.leading."""
        ref = self.reference.leading(n)
        return replace(self, reference=ref, stiffness_structural=self.stiffness_structural[:n, :n].copy(),
                       stiffness_aero_unit=self.stiffness_aero_unit[:n, :n].copy(),
                       damping_structural=self.damping_structural[:n, :n].copy(),
                       damping_aero_unit=self.damping_aero_unit[:n, :n].copy())

    def operators(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Lambda, C_chi) [1/s^2], [1/s] at flight parameters theta."""
        return (self.stiffness_structural + theta[0] * self.stiffness_aero_unit,
                self.damping_structural + theta[1] * self.damping_aero_unit)

    def at(self, flight: FlightCondition) -> ReducedModel:
        """The ReducedModel of the wing at `flight`, in the reference coordinates (at_parameters
        of its flight parameters and trim voltage u*_ref U_ref / U)."""
        return self.at_parameters(flight_parameters(flight), self.trim_voltage_speed / flight.velocity)

    def at_parameters(self, theta: np.ndarray, trim_voltage: float) -> ReducedModel:
        """The ReducedModel at flight parameters theta (3,) and trim voltage u* [V], any
        values (the FMU data's affine terms are taken at unit ones).  Its eigenvalues are
        those of Lambda's diagonal blocks (the reference's 1 x 1 and 2 x 2 blocks: |lambda|
        of each coordinate, what the state weight and the frequency labels read); the
        operators themselves are full."""
        Lam, C = self.operators(theta)
        ref = self.reference
        lam = np.array(ref.eigenvalues, dtype=complex)
        i = 0
        while i < ref.n_modes:
            if i + 1 < ref.n_modes and ref.eigenvalues[i].imag > 0:
                mag = math.sqrt(abs(np.linalg.det(Lam[i:i + 2, i:i + 2])))
                ang = np.angle(ref.eigenvalues[i])
                lam[i], lam[i + 1] = mag * np.exp(1j * ang), mag * np.exp(-1j * ang)
                i += 2
            else:
                lam[i] = complex(Lam[i, i])
                i += 1
        return replace(ref, eigenvalues=lam, stiffness=Lam, damping=C,
                       roll_a=float(self.roll_damping_unit * theta[2]),
                       roll_input=self.roll_input_unit * theta[0], trim_voltage=float(trim_voltage))

    def reduced_at(self, flight: FlightCondition) -> ReducedModel:
        """The modal reduction of the wing at `flight` inside the reference basis: the
        paper's reduction (Section V, builder.control.reduction) of the projected
        Lambda(p), i.e. its right and left eigenvectors V, W (real pairs, W^T V = I), so
        that Lambda is block-diagonal again and the leading coordinates are the lowest
        modes at p (which the reference coordinates are not off the reference point:
        a design on the first n of them ignores their coupling to the rest, and its loop
        is unstable on its own plant, 1.05 at Mach 1.8, 38 km on the default wing).
        Coordinates chi_p = W^T chi_ref; the basis vectors T V, L W."""
        from .reduction import _real_basis
        at = self.at(flight)
        Lam, C = at.stiffness, at.damping
        lam_r, vr = np.linalg.eig(Lam)
        lam_l, vl = np.linalg.eig(Lam.T)
        lr, V = _real_basis(lam_r, vr)
        ll, W = _real_basis(lam_l, vl)
        n = self.n_modes
        if lr.size != n or ll.size != n:
            raise EnvelopeError(f"reduction at Mach {flight.mach:g}: {lr.size} real coordinates from {n}")
        # the left pairs in the right pairs' order (nearest eigenvalue), then W^T V = I
        order = [int(np.argmin(np.abs(ll - x) + 1e9 * (np.sign(ll.imag) != np.sign(x.imag)))) for x in lr]
        if len(set(order)) != n:
            order = list(range(n))
        W = W[:, order]
        W = W @ np.linalg.inv(W.T @ V).T
        Lam_p = W.T @ Lam @ V
        Lam_p[np.abs(Lam_p) < 1e-12 * np.abs(Lam_p).max()] = 0.0
        return replace(at, eigenvalues=lr, stiffness=Lam_p, damping=W.T @ C @ V, input=W.T @ at.input,
                       right=at.right @ V, left=at.left @ W)

    def eigenvalues(self, flight: FlightCondition) -> np.ndarray:
        """Eigenvalues s [1/s] of chi'' + C_chi chi' + Lambda chi = 0 at `flight`, Im s >= 0,
        sorted by |s|."""
        Lam, C = self.operators(flight_parameters(flight))
        n = Lam.shape[0]
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Lam, -C]])
        s = np.linalg.eigvals(A)
        s = s[s.imag >= -1e-7 * np.abs(s)]
        return s[np.argsort(np.abs(s))]


def parametric_model(model: AeroelasticModel, reduced: ReducedModel) -> ParametricModel:
    """Project the parameter-free matrices of the reference model on reduced's basis.
    reduced must be a reduction of `model` (its right/left vectors in model's free DOF)."""
    if model.roll.twist_stiffness != "structural":
        raise EnvelopeError("roll.twist_stiffness: 'aeroelastic' given; the envelope model needs 'structural' "
                            "(the trim's twist under K + K_A is not affine in the dynamic pressure)")
    T, L = reduced.right, reduced.left
    if T.shape[0] != model.n_free:
        raise ValueError(f"reduced: its basis has {T.shape[0]} DOF, the model {model.n_free}")
    theta = flight_parameters(model.flight)
    faces = model.lam / (2.0 * model.flight.dynamic_pressure / model.flight.beta)   # n_f
    damped = model.g != 0.0

    def project(A):
        return L.T @ (A @ T)
    K_s = project(model.stiffness)
    K_1 = faces * project(model.aero.stiffness_unit)
    C_s = project(model.damping_structural)
    C_1 = faces * project(model.aero.damping_unit) if damped else np.zeros_like(K_s)
    return ParametricModel(reduced, model.flight, K_s, K_1, C_s, C_1, reduced.roll_a / theta[2],
                           np.asarray(reduced.roll_input) / theta[0], reduced.trim_voltage * model.flight.velocity)


def flutter_boundary(param: ParametricModel, flight: FlightCondition, q_range=(10.0, 1e6),
                     rel_tol: float = 1e-4) -> tuple[float | None, float | None]:
    """(q_F [Pa], f_F [Hz]) of the parametric model at flight's Mach number and speed U, the
    density varying (as builder.aero.flutter.flutter_analysis defines it): the lowest q at
    which a complex pair has Re s > 0, by a geometric sweep and bisection to rel_tol."""
    M, U = flight.mach, flight.velocity

    def at_q(q):
        rho = 2.0 * q / U ** 2
        return FlightCondition(M, rho, flight.speed_of_sound, None)

    def unstable(q):
        s = param.eigenvalues(at_q(q))
        cplx = s[np.abs(s.imag) > 1e-6 * np.abs(s)]
        return cplx[np.argmax(cplx.real / np.abs(cplx))] if cplx.size and np.any(cplx.real > 1e-9 * np.abs(cplx)) \
            else None
    qs = np.geomspace(q_range[0], q_range[1], 80)
    prev = None
    for q in qs:
        if unstable(q) is not None:
            if prev is None:
                return float(q), None
            a, b = prev, q
            while b - a > rel_tol * a:
                mid = math.sqrt(a * b)
                a, b = (a, mid) if unstable(mid) is not None else (mid, b)
            s = unstable(b)
            return float(b), float(s.imag / (2 * math.pi))
        prev = q
    return None, None
