"""The controller's estimator: what the sampled RSS gain needs, reconstructed from the
sensors (issue "Physical sensor ports"; docs/model.md, "Estimator").

The sampled RSS-LQR of builder.control.sampled acts on x_k = [dP, chi, chi'] of the design model
at the sampling instants.  With feedback = "sensors" the controller FMU sees only
y_k = C x_k + D dV_held + offset + noise (builder.control.sensors) and the voltages V_held
that were applied over the last step, and runs a discrete-time filter (current form):

    predict   x^-_k = Phi x^_{k-1} + Gamma dV_held,k          (exact ZOH of the model at h)
    update    x^_k  = x^-_k + L (y_k - offset - C x^-_k - D dV_held,k)
    first step: x^-_0 = J (y_0 - offset - D dV_held,0)  (the wing at rest: the fit of the first
                sample without the voltage's feedthrough, _first_prior)

and the gain acts on the design coordinates of x^_k.  dV_held is the voltage the plant
held over [t_{k-1}, t_k) under either master ordering, so the filter does not depend on
the ordering; the gain does (builder.control.sampled).

Kalman filter (estimator = "kalman"): the model carries every mode of the truth plant
(the plant FMU), n_e = plant modes >= the design's n, so the accelerometers' view of the
modes above the design band is modelled rather than mistaken for design-mode motion:
with the design modes only the loop is unstable on the default wing (spectral radius
about 3; the design report's `estimator_design_modes_only`).  Process noise: white
modal accelerations, chi'' += w, and roll acceleration, dP' += w_P, each of two-sided
PSD q = [control] process_noise, discretised exactly (Van Loan):
Q_d = int_0^h e^{A s} G Q_c G^T e^{A^T s} ds.  Measurement noise: R = diag(N_i^2 / (2 h)).
L = P C^T (C P C^T + R)^-1 with P the steady prior covariance of the discrete Riccati
equation P = Phi (P - P C^T (C P C^T + R)^-1 C P) Phi^T + Q_d.

Identity (estimator = "identity", ideal sensors): the controller reads the plant FMU's own
roll_rate, chi[1..n] and chi_dot[1..n], which are the design coordinates (the truth
plant's first n), noise-free: x^_k = y_k - offset (Phi = Gamma = C = D = J = 0, L = I).
The sensor-feedback law on it equals the state-derivative law of the paper at the
sampling instants, a check of the controller's algebra (tests/control/test_sensors.py); with a
truth plant it is the loop with ideal observation of the design modes (control spillover
only).

Modal filter (estimator = "modal", at least as many accelerometers as design modes): the
spatial filter E = (S_a T_n)^+ (pseudo-inverse of the accelerometers' view of the n
design modes) turns the accelerations into modal accelerations,
E y_a = chi'' + E y_s dP', and a Kalman filter of the design model (n modes only) runs
on z = M y = [gyro; E y_a] with R_z = M R M^T: the classical independent-modal
measurement (Meirovitch and Baruh 1982), whose blind spot is every mode outside the n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from ..errors import ModelError
from .reduction import ReducedModel
from .sampled import SampledLoop, expm, modal_zoh, zoh
from .sensors import SensorModel, SensorSystem, mode_label, sensor_system


@dataclass(frozen=True)
class Estimator:
    """A discrete filter of the sensors (module docstring), on x = [dP, chi (n_e), chi' (n_e)].

    kind        : "kalman" | "modal" | "identity" (module docstring)
    n_modes     : n_e, modes of the filter's model
    Phi, Gamma  : (nx, nx), (nx, ne) ZOH of the model at step h
    C, D, offset: (ns, nx), (ns, ne), (ns,) the sensors' view of the model
    L           : (nx, ns) update gain;  J : (nx, ns) first prior from the first measurement
    error_covariance : (nx, nx) steady posterior covariance (I - L C) P of the Kalman model
    prior_covariance : (nx, nx) P_0 of the first prior (J = P_0 C^T (C P_0 C^T + R)^-1)
    x = [dP, chi (n_e), chi' (n_e), z]: z the sensors' low-pass states (SensorSystem)
    """

    kind: str
    n_modes: int
    h: float
    Phi: np.ndarray
    Gamma: np.ndarray
    C: np.ndarray
    D: np.ndarray
    offset: np.ndarray
    L: np.ndarray
    J: np.ndarray
    error_covariance: np.ndarray
    process_noise: float = 0.0
    measures: str = "sensors"
    prior_covariance: np.ndarray | None = None
    process_intensity: np.ndarray | None = None
    sample_noise: tuple | None = None

    @property
    def ideal(self) -> bool:
        """True for the identity estimator: it reads the plant's [P, chi, chi'] ports."""
        return self.measures == "state"

    @property
    def n_states(self) -> int:
        return self.Phi.shape[0]

    def recursion(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_e, L_y, B_h) of x^_k = A_e x^_{k-1} + L_y (y_k - offset) + B_h dV_held,k."""
        I = np.eye(self.n_states)
        ILC = I - self.L @ self.C
        return ILC @ self.Phi, self.L, ILC @ self.Gamma - self.L @ self.D


def process_intensity(system: SensorSystem, n: int, q: float, sensors: SensorModel, scale=()) -> np.ndarray:
    """Q_c (N, N) of the filter's model: white roll and modal accelerations of PSD q
    (module docstring), the roll's and the first len(scale) - 1 modes' times the factors of
    `scale` ([control] process_noise_scale: the roll, then the design modes), and each
    filtered sensor's white noise through its low-pass, B_noise diag(N_i^2 / 2) B_noise^T (a
    density N_i one-sided: the intensity N_i^2 / 2 whose average over a hold h has the
    variance N_i^2 / (2 h) of the sampled noise)."""
    nx = system.n_states
    G = np.zeros((nx, 1 + n))
    G[0, 0] = 1.0
    G[1 + n:1 + 2 * n, 1:] = np.eye(n)
    f = np.ones(1 + n)
    if len(scale):
        if len(scale) > 1 + n:
            raise ValueError(f"process_noise_scale: {len(scale)} factors for a filter model of {n} modes")
        f[:len(scale)] = scale
    Qc = q * ((G * f) @ G.T) + system.B_noise @ np.diag(sensors.noise_density ** 2 / 2.0) @ system.B_noise.T
    return 0.5 * (Qc + Qc.T)


def _process_noise(A: np.ndarray, Qc: np.ndarray, h: float) -> np.ndarray:
    """Q_d = int_0^h e^{A s} Q_c e^{A^T s} ds (Van Loan)."""
    nx = A.shape[0]
    Z = np.zeros((2 * nx, 2 * nx))
    Z[:nx, :nx], Z[:nx, nx:], Z[nx:, nx:] = -A * h, Qc * h, A.T * h
    E = expm(Z)
    Qd = E[nx:, nx:].T @ E[:nx, nx:]
    return 0.5 * (Qd + Qd.T)


def _kalman_gain(Phi, C, Qd, R, rho: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(L, posterior covariance) of the steady filter.  rho < 1: the prescribed degree of
    stability (Anderson and Moore, Optimal Control, 1990, Sec. 3.5, dual form): the Riccati
    equation of the model Phi / rho, whose stabilising L puts every eigenvalue of the error
    recursion (I - L C) Phi inside |z| < rho; rho = 1 is the plain Kalman filter."""
    try:
        P = la.solve_discrete_are(Phi.T / rho, C.T, Qd, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(f"the Kalman filter's Riccati equation has no stabilising solution ({exc}); the "
                         "sensors may not see an unstable mode") from None
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(C @ P @ C.T + R, C @ P).T
    return L, (np.eye(P.shape[0]) - L @ C) @ P


PRIOR_ROLL_RATE = 1.5
"""Standard deviation of dP in the first prior [rad/s] (a start anywhere between rest and
the design rate)."""
PRIOR_MODAL_VELOCITY = 1e-3
"""sigma_i omega_i of the first prior's chi_i [kg^0.5 m/s]: equal modal velocity amplitude
in every mode (J does not depend on the value, only on this shape, while the sensors are
far more accurate than the prior)."""


def _first_prior(model: ReducedModel, system: SensorSystem, C: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J of the first step's prior x^-_0 = J (y_0 - offset): the wing at rest (chi' = 0, as
    the plant FMU starts unless chi_dot_0 is set), its roll rate and deflection the
    minimum-variance fit of the first sample, J = P_0 C^T (C P_0 C^T + R)^-1,
    P_0 = diag(PRIOR_ROLL_RATE^2, (PRIOR_MODAL_VELOCITY / omega_i)^2, 0).  Measured on the
    default wing: with this prior the first two modes of the mode-decay run (chi_1 = chi_2 =
    1e-5 at rest, unknown to the filter) are below 10 % after 1 s at 10 ms (2.9 % and 7.2 %
    for Gauss-Seidel and Jacobi); with a zero-deflection prior 31 % and 84 %, the flutter
    pair growing for the steps the filter needs to find it.  The sensors' low-passes hold
    the steady state of the signals of that wing (z = steady [x; 0], as the plant FMU
    starts them), so P_0 = T P_b T^T, T = [I; steady_x].  Returns (J, P_0)."""
    n = model.n_modes
    omega = 2 * np.pi * np.maximum(model.frequencies_hz, 1e-6)
    Pb = np.diag(np.concatenate([[PRIOR_ROLL_RATE ** 2], (PRIOR_MODAL_VELOCITY / omega) ** 2, np.zeros(n)]))
    T = np.vstack([np.eye(system.n_base), system.steady[:, :system.n_base]])
    P0 = T @ Pb @ T.T
    S = C @ P0 @ C.T + R
    return np.linalg.solve(S, C @ P0).T, P0


SAMPLE_NOISE_STEP_S = 1e-3
"""The estimator assumes white noise at the sample of a filtered sensor, of the fixed
variance N^2 / (2 h_ref), h_ref = SAMPLE_NOISE_STEP_S: the sensor's own noise sampled at
1 ms (the plant FMU adds none: its noise is the sensing element's, before the low-pass).
Without it the filter inverts the low-pass, which gives back the loop gain at the
unmodelled modes that the low-pass takes away; fixed in variance rather than in density
(a converter's noise per sample does not depend on the step) so that at coarse steps,
where the unmodelled modes alias into the band, the filter trusts each sample less
(docs/model.md, "Sensor dynamics").  Measured on the default wing, the 378-mode truth
plant at 10 ms under Jacobi: spectral radius 0.993 with it, 1.024 with the density of the
1 ms choice; at 1 ms the disk margin at an electrode is 0.69 with it, 0.51 with a tenth
of that variance."""


def sample_noise(sensors: SensorModel) -> tuple[np.ndarray, np.ndarray]:
    """((ns,) density N_i [unit/sqrt(Hz)], (ns,) std s_i [unit]) of the white noise the
    estimator assumes at each sample, R = diag(N_i^2 / (2 h) + s_i^2): an unfiltered
    sensor's own density; after a low-pass the fixed std of SAMPLE_NOISE_STEP_S."""
    f = np.array([s.filtered for s in sensors.specs], dtype=bool)
    nd = sensors.noise_density
    return np.where(f, 0.0, nd), np.where(f, nd / np.sqrt(2.0 * SAMPLE_NOISE_STEP_S), 0.0)


def _noise_cov(density: np.ndarray, std: np.ndarray, h: float) -> np.ndarray:
    var = density ** 2 / (2.0 * h) + std ** 2
    floor = 1e-12 * max(float(var.max()), 1e-30)   # ideal sensors: a definite R all the same
    return np.diag(np.maximum(var, floor))


def kalman_filter(model: ReducedModel, sensors: SensorModel, h: float, process_noise: float,
                  decay_rate: float = 0.0, input_noise: float = 0.0, noise_scale=()) -> Estimator:
    """The steady-state Kalman filter on every mode of `model` and the sensors' low-passes
    (module docstring).  decay_rate sigma [1/s] >= 0: every error eigenvalue inside
    |z| < exp(-sigma h) (_kalman_gain's prescribed degree of stability; 0: the plain filter);
    input_noise q_u [V^2/Hz] >= 0: white noise of intensity q_u on the voltages added to the
    model's process noise, Q_c += q_u B B^T (loop-transfer recovery at the plant input, Doyle
    and Stein 1979; 0: none); noise_scale: process_intensity's factors on the roll and the
    design modes ([control] process_noise_scale)."""
    if not (decay_rate >= 0.0 and np.isfinite(decay_rate)):
        raise ValueError(f"decay_rate: {decay_rate} 1/s given; a finite value >= 0 required")
    if not (input_noise >= 0.0 and np.isfinite(input_noise)):
        raise ValueError(f"input_noise: {input_noise} V^2/Hz given; a finite value >= 0 required")
    system = sensor_system(model, sensors)
    Phi, Gam = zoh(system.A, system.B, h)
    Qc = process_intensity(system, model.n_modes, process_noise, sensors, noise_scale)
    if input_noise:
        Qc = Qc + input_noise * (system.B @ system.B.T)
    density, std = sample_noise(sensors)
    R = _noise_cov(density, std, h)
    L, Pf = _kalman_gain(Phi, system.C, _process_noise(system.A, Qc, h), R, float(np.exp(-decay_rate * h)))
    J, P0 = _first_prior(model, system, system.C, R)
    return Estimator("kalman", model.n_modes, h, Phi, Gam, system.C, system.D, system.offset, L, J, Pf,
                     process_noise, prior_covariance=P0, process_intensity=Qc, sample_noise=(density, std))


def modal_filter(design: ReducedModel, sensors: SensorModel, h: float, process_noise: float,
                 noise_scale=()) -> Estimator:
    """Spatial modal filter + Kalman filter of the design modes (module docstring)."""
    n = design.n_modes
    acc = np.flatnonzero(sensors.accelerometers)
    gyro = [k for k, s in enumerate(sensors.specs) if s.kind == "gyro"]
    if acc.size < n or not gyro:
        raise ModelError(f"estimator = \"modal\" needs a gyro and at least as many accelerometers as design modes "
                         f"({n}); the sensors have {acc.size} accelerometers and {len(gyro)} gyros")
    system = sensor_system(design, sensors)
    Phi, Gam = zoh(system.A, system.B, h)
    C, D, off = system.C, system.D, system.offset
    shapes = sensors.surface_rows[acc] @ design.right                  # (n_acc, n)
    E = np.linalg.pinv(shapes)
    # z = M (y - offset) = [P - P_d; E y_a]: the measured roll rate and the modal
    # accelerations (E y_a = chi'' + E y_s dP' on the design modes: the rigid part stays in
    # the model, M C); the filter's innovation z - M C x - M D dV = M (y - offset - C x - D dV),
    # so on the raw sensors its gain is L_z M
    M = np.zeros((1 + n, len(sensors.specs)))
    M[0, gyro[0]] = 1.0
    M[1:, acc] = E
    density, std = sample_noise(sensors)
    R = _noise_cov(density, std, h)
    Rz = M @ R @ M.T
    Qc = process_intensity(system, n, process_noise, sensors, noise_scale)
    Lz, Pf = _kalman_gain(Phi, M @ C, _process_noise(system.A, Qc, h), 0.5 * (Rz + Rz.T))
    J, P0 = _first_prior(design, system, C, R)
    return Estimator("modal", n, h, Phi, Gam, C, D, off, Lz @ M, J, Pf, process_noise, prior_covariance=P0,
                     process_intensity=Qc, sample_noise=(density, std))


def state_measurement(model: ReducedModel, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C, D, offset) of the plant ports roll_rate, chi[1..n], chi_dot[1..n] on
    x = [dP, chi, chi'] of `model` (n <= its modes)."""
    n_p = model.n_modes
    C = np.zeros((1 + 2 * n, 1 + 2 * n_p))
    C[0, 0] = 1.0
    C[1:1 + n, 1:1 + n] = np.eye(n)
    C[1 + n:, 1 + n_p:1 + n_p + n] = np.eye(n)
    off = np.zeros(1 + 2 * n)
    off[0] = model.roll_rate
    return C, np.zeros((1 + 2 * n, len(model.electrode_names))), off


def identity_estimator(design: ReducedModel, h: float) -> Estimator:
    """Ideal sensors of the design coordinates (module docstring)."""
    nx, ne = 1 + 2 * design.n_modes, len(design.electrode_names)
    _, _, off = state_measurement(design, design.n_modes)
    Z = np.zeros((nx, nx))
    return Estimator("identity", design.n_modes, h, Z, np.zeros((nx, ne)), Z.copy(), np.zeros((nx, ne)), off,
                     np.eye(nx), Z.copy(), Z.copy(), 0.0, "state")


def plant_system(plant: ReducedModel, sensors: SensorModel | None, est: Estimator) -> SensorSystem:
    """What the estimator reads on the plant: the SensorSystem of the sensors (their
    low-passes in the plant's state), or for the identity estimator the plant's ports
    roll_rate, chi, chi_dot (no filter, no noise)."""
    if not est.ideal:
        return sensor_system(plant, sensors)
    A, B = plant.state_matrices()
    C, D, off = state_measurement(plant, est.n_modes)
    nx, ns = A.shape[0], C.shape[0]
    return SensorSystem(A, B, np.zeros((nx, ns)), C, D, np.zeros((ns, ns)), off, nx,
                        np.zeros((0, nx + B.shape[1])))


def make_estimator(kind: str, plant: ReducedModel, design: ReducedModel, sensors: SensorModel, h: float,
                   process_noise: float, input_noise: float = 0.0, noise_scale=()) -> Estimator:
    if kind == "identity":
        return identity_estimator(design, h)
    if kind == "kalman":
        return kalman_filter(plant, sensors, h, process_noise, input_noise=input_noise, noise_scale=noise_scale)
    if kind == "modal":
        return modal_filter(design, sensors, h, process_noise, noise_scale)
    raise ValueError(f"estimator: {kind!r}; one of 'kalman', 'modal', 'identity'")


def estimator_gain(loop: SampledLoop, n_design: int, n_est: int, n_states: int | None = None) -> np.ndarray:
    """(ne, n_states): the sampled gain K_x of the design coordinates, placed in the
    estimator's [dP, chi (n_e), chi' (n_e), z] (zeros on the modes beyond the design and on
    the low-pass states; n_states default 1 + 2 n_e)."""
    ne = loop.K_x.shape[0]
    K = np.zeros((ne, n_states if n_states is not None else 1 + 2 * n_est))
    K[:, 0] = loop.K_x[:, 0]
    K[:, 1:1 + n_design] = loop.K_x[:, 1:1 + n_design]
    K[:, 1 + n_est:1 + n_est + n_design] = loop.K_x[:, 1 + n_design:]
    return K


def _state_law(plant: ReducedModel, loop: SampledLoop, design: ReducedModel):
    """(A_p, B_p, Ae, Xi_x, Xi_u, Kc) of the paper's state-derivative feedback (no estimator):
    x^_k = G (m_k - B u_{k-1}), m_k = S (A_p x_k + B_p u_{k-1})."""
    Ap, Bp = plant.state_matrices()
    S = state_measurement(plant, design.n_modes)[0]
    A, B = design.state_matrices()
    G = np.linalg.inv(A)
    return Ap, Bp, np.zeros((A.shape[0], A.shape[0])), G @ S @ Ap, G @ (S @ Bp - B), loop.K_x


def _loop_parts(plant: ReducedModel, sensors: SensorModel | None, est: Estimator | None, loop: SampledLoop,
                design: ReducedModel):
    """(A_p, B_p, system or None, Ae, Xi_x, Xi_u, Kc): the plant (with the sensors' low-passes)
    and the controller's recursion x^_k = Ae x^_{k-1} + Xi_x x_k + Xi_u u_{k-1}, c_k = -Kc x^_k - K_u c_{k-1}."""
    if est is None:
        Ap, Bp, Ae, Xi_x, Xi_u, Kc = _state_law(plant, loop, design)
        return Ap, Bp, None, Ae, Xi_x, Xi_u, Kc
    system = plant_system(plant, sensors, est)
    Ae, Ly, Bh = est.recursion()
    Kc = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    return system.A, system.B, system, Ae, Ly @ system.C, Ly @ system.D + Bh, Kc


def truth_closed_loop(plant: ReducedModel, sensors: SensorModel | None, est: Estimator | None,
                      loop: SampledLoop, design: ReducedModel, any_step: bool = False) -> np.ndarray:
    """The sampled closed loop of the truth plant (x_p = [dP, chi (n_p), chi' (n_p), z], z the
    sensors' low-pass states) and the controller as the FMUs run it, one step of h.

    The controller is x^_k = A_e x^_{k-1} + L_y y_k + B_h u_{k-1}, c_k = -K x^_k - K_u c_{k-1}
    (u_{k-1}: the voltage held over the last step).  Sensors: the filter's recursion
    (Estimator.recursion), y_k = C_p x_k + D_p u_{k-1}.  State feedback (est None): the
    reconstruction x^_k = G (m_k - B u_{k-1}) of the state derivative of the design
    coordinates, m_k = S (A_p x_k + B_p u_{k-1}), S the plant's first n coordinates.
    Gauss-Seidel: u_k = c_k, state [x_k, x^_{k-1}, u_{k-1}]; Jacobi: u_{k+1} = c_k, state
    [x_k, x^_{k-1}, u_{k-1}, u_k].  any_step: the plant's hold from its remembered
    eigendecomposition (builder.control.sampled.modal_zoh: one plant at many steps)."""
    Ap, Bp, _, Ae, Xi_x, Xi_u, Kc = _loop_parts(plant, sensors, est, loop, design)
    return sampled_loop_matrix(Ap, Bp, Ae, Xi_x, Xi_u, Kc, loop.K_u, loop.h, loop.master, any_step)


def sensor_loop_matrix(system: SensorSystem, Ae, Ly, Bh, Kc, K_u, h: float, master: str) -> np.ndarray:
    """truth_closed_loop of a plant's SensorSystem and a controller given as arrays (the
    recursion x^_k = Ae x^_{k-1} + Ly y_k + Bh u_{k-1}, c_k = -Kc x^_k - K_u c_{k-1}): the
    nominal controller FMU on a perturbed plant (builder.study, mode "robustness")."""
    return sampled_loop_matrix(system.A, system.B, Ae, Ly @ system.C, Ly @ system.D + Bh, Kc, K_u, h, master)


def sampled_loop_matrix(Ap, Bp, Ae, Xi_x, Xi_u, Kc, K_u, h: float, master: str,
                        any_step: bool = False) -> np.ndarray:
    """The one-step matrix of truth_closed_loop from its parts."""
    Phip, Gamp = (modal_zoh if any_step else zoh)(Ap, Bp, h)
    m = Bp.shape[1]
    nx, ne_x = Ap.shape[0], Ae.shape[0]
    Z = np.zeros
    if master == "gauss-seidel":
        Xi = np.hstack([Xi_x, Ae, Xi_u])                              # x^_k on [x_k, x^_{k-1}, u_{k-1}]
        U = -Kc @ Xi - np.hstack([Z((m, nx + ne_x)), K_u])
        top = np.hstack([Phip, Z((nx, ne_x + m))]) + Gamp @ U
        return np.vstack([top, Xi, U])
    Xi = np.hstack([Xi_x, Ae, Xi_u, Z((ne_x, m))])                    # on [x_k, x^_{k-1}, u_{k-1}, u_k]
    U = -Kc @ Xi - np.hstack([Z((m, nx + ne_x + m)), K_u])
    return np.vstack([np.hstack([Phip, Z((nx, ne_x + m)), Gamp]), Xi,
                      np.hstack([Z((m, nx + ne_x + m)), np.eye(m)]), U])


EIGVALS_MARGIN = 1e-9
"""truth_stability decomposes fully (eigenvectors) when the eigenvalues alone give a spectral
radius of at least 1 - EIGVALS_MARGIN: 20 times the largest difference between the two LAPACK
paths (dgeev with and without vectors) measured on the default wing's truth loops, 5e-11
(the ladder's four plants, 12 steps of the served range, both classes; the dominant
eigenvalues sit in clusters, so their round-off is larger than eps)."""


def truth_stability(plant: ReducedModel, sensors: SensorModel | None, est: Estimator | None, loop: SampledLoop,
                    design: ReducedModel, any_step: bool = False) -> dict:
    """Spectral radius of truth_closed_loop and its unstable eigenvalues [multiplier |z|,
    growth ln|z| / h 1/s, frequency arg(z) / (2 pi h) Hz], each named by the truth plant's
    mode that dominates its eigenvector (largest |chi_i| omega_i + |chi_i'|).  The
    eigenvectors are computed only when the loop is unstable or within EIGVALS_MARGIN of it
    (the eigenvalues alone cost about 40 % of the full decomposition; within the margin the
    verdict and the radius are those of the full decomposition, as before).  any_step:
    truth_closed_loop's."""
    M = truth_closed_loop(plant, sensors, est, loop, design, any_step)
    z = np.linalg.eigvals(M)
    rho = float(np.abs(z).max())
    h, n_p = loop.h, plant.n_modes
    omega = 2 * np.pi * plant.frequencies_hz
    unstable = []
    if rho >= 1.0 - EIGVALS_MARGIN:
        z, V = np.linalg.eig(M)
        rho = float(np.abs(z).max())
    for k in sorted(np.flatnonzero(np.abs(z) >= 1.0), key=lambda k: -abs(z[k])):
        if z[k].imag < 0:
            continue
        v = V[:, k]
        i = int(np.argmax(np.abs(v[1:1 + n_p]) * omega + np.abs(v[1 + n_p:1 + 2 * n_p])))
        unstable.append({"multiplier": float(abs(z[k])), "growth_per_s": float(np.log(abs(z[k])) / h),
                         "frequency_Hz": float(abs(np.angle(z[k])) / (2 * np.pi * h)), "mode": mode_label(plant, i)})
    return {"spectral_radius": rho, "stable": rho < 1.0, "unstable": unstable,
            "plant_modes": plant.n_modes, "estimator": est.kind if est is not None else "state",
            "estimator_modes": est.n_modes if est is not None else design.n_modes}


def start_state(system: SensorSystem, x0: np.ndarray) -> np.ndarray:
    """The plant's full state from x0 = [dP, chi, chi'] (n_p): every low-pass at the steady
    state of its signal, as the plant FMU starts (voltages at the trim)."""
    return np.concatenate([x0, system.steady[:, :system.n_base] @ x0])


def run_loop(plant: ReducedModel, sensors: SensorModel, est: Estimator, loop: SampledLoop, design: ReducedModel,
             x0: np.ndarray, steps: int, noise: np.ndarray | None = None) -> dict:
    """The sampled loop of the truth plant and the sensor-feedback controller, step by
    step as the FMUs compute it (the first step's prior J y_0 included), at the design
    command: x (steps + 1, 1 + 2 n_p) [dP, chi, chi'] at the instants, u (steps, ne) the
    voltage deviations held over each step, estimate (steps, n_est) x^_k, y (steps, ns)
    the sensor signals read.  x0: [dP, chi, chi'] (the low-passes start at their steady
    state).  noise: (steps, ns) the sensors' white noise, held over each step as the plant
    FMU's noise inputs (entering a filtered sensor before its low-pass, an unfiltered one
    at the next sample), None: ideal."""
    system = plant_system(plant, sensors, est)
    m, ns = system.B.shape[1], system.C.shape[0]
    Phip, Gam_all = zoh(system.A, np.hstack([system.B, system.B_noise]), loop.h)
    Gamp, Gamw = Gam_all[:, :m], Gam_all[:, m:]
    Cp, Dp, Dw, off = system.C, system.D, system.D_noise, system.offset
    Kc = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    nb, nx, ne = system.n_base, system.n_states, est.n_states
    gs = loop.master == "gauss-seidel"
    # the first step, as the FMUs run it: the prior J y_0 (nothing held yet, no noise before)
    x = start_state(system, np.asarray(x0, dtype=float))
    y0 = Cp @ x + off
    xp = est.J @ (y0 - off)
    xi = xp + est.L @ (y0 - off - est.C @ xp)
    c = -Kc @ xi
    u0 = c if gs else np.zeros(m)
    w0 = noise[0] if noise is not None and steps else np.zeros(ns)
    # every later step is one product with the loop's matrix: the state
    # s_k = [x_k, x^_{k-1}, u_{k-1}, c_{k-1}, w_{k-1}] (w: the noise held over the last step),
    # x^_k = A_e x^_{k-1} + L (C_p x_k + D_p u_{k-1} + D_w w_{k-1}) + B_h u_{k-1} (the filter's
    # recursion, Estimator.recursion), c_k = -K x^_k - K_u c_{k-1}, u_k = c_k (Gauss-Seidel) or
    # c_{k-1} (Jacobi), x_{k+1} = Phi x_k + Gamma u_k + Gamma_w w_k
    Ae, L, Bh = est.recursion()
    Xx, Xu, Xw = L @ Cp, L @ Dp + Bh, L @ Dw
    ix, ie, iu, ic, iw = (np.arange(a, b) for a, b in (
        (0, nx), (nx, nx + ne), (nx + ne, nx + ne + m), (nx + ne + m, nx + ne + 2 * m),
        (nx + ne + 2 * m, nx + ne + 2 * m + ns)))
    N = nx + ne + 2 * m + ns
    Xi = np.zeros((ne, N))                                    # x^_k on s_k
    Xi[:, ix], Xi[:, ie], Xi[:, iu], Xi[:, iw] = Xx, Ae, Xu, Xw
    C = -Kc @ Xi                                              # c_k on s_k
    C[:, ic] -= loop.K_u
    U = C if gs else np.eye(N)[ic]                            # u_k on s_k
    M = np.zeros((N, N))
    M[ix] = Gamp @ U
    M[np.ix_(ix, ix)] += Phip
    M[ie], M[iu], M[ic] = Xi, U, C
    Ew = np.zeros((N, ns))                                    # w_k enters x_{k+1} and the state's w
    Ew[ix], Ew[iw] = Gamw, np.eye(ns)
    S = np.empty((steps + 1, N))
    S[0, ix] = x
    S[0, ie], S[0, iu], S[0, ic], S[0, iw] = xi, np.zeros(m), np.zeros(m), np.zeros(ns)   # s_0's x^, u, c: unused
    if steps:
        S[1, ix] = Phip @ x + Gamp @ u0 + Gamw @ w0
        S[1, ie], S[1, iu], S[1, ic], S[1, iw] = xi, u0, c, w0
    MT, EwT = M.T, Ew.T
    for k in range(1, steps):
        S[k + 1] = S[k] @ MT + (noise[k] @ EwT if noise is not None else 0.0)
    xs = S[:, :nb].copy()
    u = S[1:, iu]
    xe = S[1:, ie]
    ys = S[:-1, ix] @ Cp.T + S[:-1, iu] @ Dp.T + S[:-1, iw] @ Dw.T + off
    return {"x": xs, "u": u, "estimate": xe, "y": ys}


def noise_response(plant: ReducedModel, sensors: SensorModel, est: Estimator, loop: SampledLoop,
                   design: ReducedModel, covariance: bool = False) -> dict:
    """Steady-state standard deviations of the roll rate [rad/s] and of the voltages [V]
    that the sensor noise alone drives in the truth-plant loop (truth_closed_loop with the
    sensors' white noise w_k ~ N(0, diag(N_i^2 / (2h))) held over each step as the plant
    FMU's noise inputs: through a sensor's low-pass (Gamma_w w_k) or at the next sample
    (D_noise)): the covariance X of the loop state solves X = M X M^T + E R E^T (discrete
    Lyapunov), E the noise's entry into [x_k, x^_{k-1}, u_{k-1}(, u_k)] (Smith's doubling).
    inf when the loop is unstable.  covariance: also the loop's one-step matrix M and the
    steady covariance X of its state (for the statistics of a finite record)."""
    M = truth_closed_loop(plant, sensors, est, loop, design)
    ne = loop.K_x.shape[0]
    if est.ideal:
        return {"roll_rate_std_rad_per_s": 0.0, "voltage_std_V": [0.0] * ne}   # noise-free by definition
    if np.abs(np.linalg.eigvals(M)).max() >= 1.0:
        return {"roll_rate_std_rad_per_s": np.inf, "voltage_std_V": [np.inf] * ne}
    system = plant_system(plant, sensors, est)
    m, ns = system.B.shape[1], system.C.shape[0]
    _, Gam_all = zoh(system.A, np.hstack([system.B, system.B_noise]), loop.h)
    Gamp, Gamw = Gam_all[:, :m], Gam_all[:, m:]
    Kc = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    nx, nxe = system.n_states, est.n_states
    # the sample noise of an unfiltered sensor: x^_k += L D_w v_k, c_k += -K L D_w v_k (v_k the noise
    # held over the last step); the noise held over step k into the low-passes: x_{k+1} += Gamma_w w_k.
    # Both are the same white sequence at one step's offset; the steady covariance adds them.
    Lv = est.L @ system.D_noise
    cv = -Kc @ Lv
    if loop.master == "gauss-seidel":
        Ev = np.vstack([Gamp @ cv, Lv, cv])
        Ew = np.vstack([Gamw, np.zeros((nxe + m, ns))])
        iu = slice(nx + nxe, nx + nxe + ne)                     # u_{k-1} in the state
    else:
        Ev = np.vstack([np.zeros((nx, ns)), Lv, np.zeros((ne, ns)), cv])
        Ew = np.vstack([Gamw, np.zeros((nxe + 2 * m, ns))])
        iu = slice(nx + nxe + ne, nx + nxe + 2 * ne)            # u_k
    R = np.diag(sensors.noise_std(loop.h) ** 2)
    # Smith's doubling X <- X + A X A^T, A <- A^2 (every term positive semidefinite;
    # scipy's solve_discrete_lyapunov loses the small entries of this badly scaled loop)
    X, Ak = Ev @ R @ Ev.T + Ew @ R @ Ew.T, M
    for _ in range(60):
        X = X + Ak @ X @ Ak.T
        Ak = Ak @ Ak
        if np.abs(Ak).max() < 1e-20:
            break
    out = {"roll_rate_std_rad_per_s": float(np.sqrt(max(X[0, 0], 0.0))),
           "voltage_std_V": [float(np.sqrt(max(v, 0.0))) for v in np.diag(X)[iu]]}
    return {**out, "loop_matrix": M, "covariance": X} if covariance else out


def truth_margins(plant: ReducedModel, sensors: SensorModel, est: Estimator, loop: SampledLoop,
                  design: ReducedModel, points: int = 2500) -> dict:
    """Disk margins (builder.control.margins) of the truth-plant loop as the FMUs run it: at
    each electrode, all at once, and at the gyro; with the frequency grid's refinement
    around the worst points, the loop response for the plots, and the bound of the plant's
    unstable poles."""
    from .margins import (disk_margin_bound, disk_margins, frequency_grid, loop_response_fn, plant_modes, refine_grid,
                          refine_peaks)
    system = plant_system(plant, sensors, est)
    Ap, Bp = system.A, system.B
    Ae, Ly, Bh = est.recursion()
    Kc = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    gyro = next((k for k, s in enumerate(sensors.specs) if s.kind == "gyro"), None) if not est.ideal else None
    lam = plant_modes(Ap, Bp)[0]      # the eigendecomposition plant_response uses (no second solve)
    f = frequency_grid(loop.h, (lam, np.log(np.linalg.eigvals(Ae).astype(complex) + 1e-300) / loop.h), points)
    response = loop_response_fn(Ap, Bp, system.C, system.D, Ae, Ly, Bh, Kc, loop)
    resp = response(f)
    first = disk_margins(resp, gyro)
    # refine around the worst points of every curve and evaluate again
    S = resp.input_sensitivity()
    curve = np.max(np.abs(S - 0.5 * np.eye(S.shape[1])[None]), axis=(1, 2))
    f2 = refine_grid(f, curve)
    if gyro is not None:
        f2 = refine_grid(f2, np.interp(f2, f, np.abs(1.0 / (1.0 + resp.sensor_loop(gyro)) - 0.5)))
    resp = response(f2)
    out = disk_margins(resp, gyro)
    for k in out:                                    # the refined grid can only find a worse point
        if first[k]["alpha"] < out[k]["alpha"]:
            out[k] = first[k]
    # each margin's worst point located between the grid's points (margins.refine_peaks)
    out = refine_peaks(response, out, f2, gyro)
    # one electrode's half holds one flutter pair: the bound of the unstable poles of one half
    unstable = np.sort(lam.real[lam.real > 0])[::-1]
    half = unstable[:2] if unstable.size >= 2 else unstable
    return {"margins": out, "response": resp, "timing": loop.master, "step_s": loop.h,
            "bound_alpha_one_electrode": disk_margin_bound(half, loop.h)}
