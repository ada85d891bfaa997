"""Sensors of the wing: what the plant FMU outputs and the controller's estimator measures
(issue "Physical sensor ports"; docs/model.md, "Sensors").

A sensor reads the reduced model of builder.control.reduction at a point, in deviation
coordinates x = [dP, chi (n), chi' (n)] about the trimmed roll (dP = P - P_d,
dV = V - V_trim):

* gyro (roll rate, rad/s):                 y = P = dP + P_d
* angular accelerometer (rad/s^2):         y = dP' = -a dP + b . dV
* accelerometer at (x_s, y_s) (m/s^2):     y = y_s dP' + s^T T chi''
                                             = y_s (-a dP + b . dV)
                                               + s^T T (-Lambda chi - C_chi chi' + F_chi dV)

s (nf,) interpolates the vertical displacement w of the upper surface bilinearly between
the four nodes of the face that holds (x_s, y_s) (positions on the undeformed wing; the
numbering is the same on the deformed one), so s^T T are the full-order mode shapes at
the point.  The accelerometer is fixed to the rolling wing: its vertical (body z) axis
sees the rigid roll, y_s dP/dt (a point at span y_s moves up at y_s P), besides the
elastic w''.  Gravity is not in the model (the paper neglects it); a real installation
removes g cos(phi) with the roll angle.  The static correction q = T chi + R_s dV of the
reduction adds R_s dV'' to w'', which is zero while the voltage is held (ZOH): the
accelerations carry the voltage's direct feedthrough through F_chi and b (declared in
the plant FMU's Dependencies); the displacement outputs carry R_s dV.

Noise: white, one-sided density N [unit/sqrt(Hz)], sampled at step h with the variance
N^2 / (2 h) (band-limited to the Nyquist frequency 1/(2 h)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..aero.aeroelastic import AeroelasticModel
from ..config import SensorSpec, WingConfig
from ..errors import ModelError
from .reduction import ReducedModel


@dataclass(frozen=True)
class SensorModel:
    """The sensors of a case, in [[sensors]] order.

    specs          : (ns,) SensorSpec (name, kind, x, y [m], noise_density [unit/sqrt(Hz)])
    surface_rows   : (ns, nf) s^T of each accelerometer (zero rows for the other kinds):
                     the upper-surface w [m] at the sensor per unit of each free DOF
    gain           : (ns,) scale factor of each sensor's signal (None: 1; a miscalibrated
                     sensor of a robustness check, validation case parametric_robustness)
    """

    specs: tuple[SensorSpec, ...]
    surface_rows: np.ndarray
    gain: np.ndarray | None = None

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    @property
    def kinds(self) -> list[str]:
        return [s.kind for s in self.specs]

    @property
    def noise_density(self) -> np.ndarray:
        return np.array([s.noise_density for s in self.specs])

    def noise_std(self, h: float) -> np.ndarray:
        """(ns,) standard deviation of each sensor's noise sampled at step h [s]."""
        return self.noise_density / np.sqrt(2.0 * h)

    @property
    def accelerometers(self) -> np.ndarray:
        return np.array([k == "accelerometer" for k in self.kinds])


def surface_row(model: AeroelasticModel, x: float, y: float) -> np.ndarray:
    """(nf,) bilinear interpolation of the upper surface's w at (x, y) [m]."""
    st = model.structure_undeformed
    nodes = st.mesh.nodes
    top = st.mesh.node_sets["upper_surface"]
    X, Y = np.unique(nodes[top, 0]), np.unique(nodes[top, 1])
    i = int(np.clip(np.searchsorted(X, x) - 1, 0, X.size - 2))
    j = int(np.clip(np.searchsorted(Y, y) - 1, 0, Y.size - 2))
    xi, eta = (x - X[i]) / (X[i + 1] - X[i]), (y - Y[j]) / (Y[j + 1] - Y[j])
    lookup = {(round(float(a), 12), round(float(b), 12)): n for n, a, b in zip(top, nodes[top, 0], nodes[top, 1])}
    row = np.zeros(model.n_free)
    for a, b, w in ((i, j, (1 - xi) * (1 - eta)), (i + 1, j, xi * (1 - eta)), (i, j + 1, (1 - xi) * eta),
                    (i + 1, j + 1, xi * eta)):
        dof = st.dof_index[lookup[(round(float(X[a]), 12), round(float(Y[b]), 12))], 2]
        if dof >= 0:                      # a clamped node has w = 0
            row[dof] += w
    return row


def sensor_model(cfg: WingConfig, model: AeroelasticModel) -> SensorModel:
    rows = np.zeros((len(cfg.sensors), model.n_free))
    for k, s in enumerate(cfg.sensors):
        if s.kind == "accelerometer":
            rows[k] = surface_row(model, s.x, s.y)
    return SensorModel(tuple(cfg.sensors), rows)


SHAPES_MEMO_SIZE = 4
_SHAPES_MEMO: list = []


def mode_shapes_at(sensors: SensorModel, red: ReducedModel) -> np.ndarray:
    """(ns, n) s^T T, the mode shapes at the sensors, remembered (read-only) for the last
    SHAPES_MEMO_SIZE pairs of array objects (rows, T), held here so that an identity cannot
    be reused: the checks ask for the largest truth plant's (11 x 14688 x 378) at every step
    of the served range, in both timing classes."""
    rows, T = sensors.surface_rows, red.right
    for r, t, shapes in list(_SHAPES_MEMO):
        if r is rows and t is T:
            return shapes
    shapes = rows @ T
    shapes.flags.writeable = False
    _SHAPES_MEMO.append((rows, T, shapes))
    del _SHAPES_MEMO[:-SHAPES_MEMO_SIZE]
    return shapes


def measurement(red: ReducedModel, sensors: SensorModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C (ns, 1 + 2n), D (ns, ne), offset (ns,)) of y = C x + D dV + offset on
    x = [dP, chi, chi'] of red (module docstring)."""
    n, ne = red.n_modes, len(red.electrode_names)
    ns = len(sensors.specs)
    C, D, off = np.zeros((ns, 1 + 2 * n)), np.zeros((ns, ne)), np.zeros(ns)
    shapes = mode_shapes_at(sensors, red)                         # (ns, n) s^T T
    for k, s in enumerate(sensors.specs):
        if s.kind == "gyro":
            C[k, 0], off[k] = 1.0, red.roll_rate
        elif s.kind == "angular_accelerometer":
            C[k, 0], D[k] = -red.roll_a, red.roll_input
        else:
            C[k, 0], D[k] = -red.roll_a * s.y, s.y * red.roll_input + shapes[k] @ red.input
            C[k, 1:1 + n] = -shapes[k] @ red.stiffness
            C[k, 1 + n:] = -shapes[k] @ red.damping
    if sensors.gain is not None:
        g = np.asarray(sensors.gain, dtype=float)
        C, D, off = C * g[:, None], D * g[:, None], off * g
    return C, D, off


class UnobservableError(ModelError):
    """The sensors cannot see a mode of the design model."""


OBSERVABILITY_TOL = 1e-8
"""A mode is unobservable when the noise-weighted size of C v (v its unit eigenvector) is
below this fraction of the best-seen mode's (PBH test, scaled by the sensor noise)."""


def mode_label(red: ReducedModel, index: int) -> str:
    """'chi[i]' or 'chi[i..i+1]' (a complex pair) with its frequency [Hz]."""
    first = red.pair_start(index)
    if red.eigenvalues[first].imag > 0:
        return f"chi[{first + 1}..{first + 2}] ({red.frequencies_hz[first]:.2f} Hz)"
    return f"chi[{index + 1}] ({red.frequencies_hz[index]:.2f} Hz)"


def observability(red: ReducedModel, sensors: SensorModel, h: float) -> list[dict]:
    """The PBH test of x' = A x, y = C x for every eigenvalue of the design model:
    {eigenvalue [1/s], mode (label), seen (noise-weighted |C v|, relative to the best)}."""
    A, _ = red.state_matrices()
    C, _, _ = measurement(red, sensors)
    sigma = sensors.noise_std(h)
    W = 1.0 / np.where(sigma > 0, sigma, sigma[sigma > 0].min() if np.any(sigma > 0) else 1.0)
    lam, V = np.linalg.eig(A)
    seen = np.linalg.norm((W[:, None] * C) @ V, axis=0) / np.linalg.norm(V, axis=0)
    best = seen.max() if seen.size else 1.0
    n = red.n_modes
    out = []
    for k in np.argsort(np.abs(lam)):
        v = V[:, k]
        if np.abs(v[0]) >= np.abs(v[1:]).max():
            label = "roll rate dP"
        else:
            label = mode_label(red, int(np.argmax(np.abs(v[1:1 + n]))))
        out.append({"eigenvalue_per_s": complex(lam[k]), "mode": label, "seen": float(seen[k] / best)})
    return out


def check_observable(red: ReducedModel, sensors: SensorModel, h: float) -> list[dict]:
    """observability(), or UnobservableError naming the modes the layout cannot see."""
    obs = observability(red, sensors, h)
    blind = sorted({o["mode"] for o in obs if o["seen"] < OBSERVABILITY_TOL})
    if blind:
        raise UnobservableError(
            f"the sensors {sensors.names} cannot see {', '.join(blind)} of the design model (PBH test: noise-weighted "
            f"|C v| below {OBSERVABILITY_TOL:g} of the best-seen mode): move or add accelerometers, e.g. off the "
            "nodal lines of that mode and on both halves of the wing")
    return obs


def without(sensors: SensorModel, index: int) -> SensorModel:
    """The sensors less the one at index (a sensor dropped by the controller's fault isolation)."""
    keep = [k for k in range(len(sensors.specs)) if k != index]
    return SensorModel(tuple(sensors.specs[k] for k in keep), sensors.surface_rows[keep],
                       None if sensors.gain is None else np.asarray(sensors.gain)[keep])


def drop_one_observability(red: ReducedModel, sensors: SensorModel, h: float) -> list[dict]:
    """For each sensor, the PBH test of the design model on the other sensors (the layout
    after the controller's fault isolation drops that one; docs/faults.md, "Fault
    tolerance"): {sensor, blind (the design modes the others cannot see, OBSERVABILITY_TOL),
    least_seen_mode, least_seen (relative to the best-seen mode of the same test, as
    observability)}.  A sensor with blind modes is not droppable:
    the controller flags its fault (health 2) instead of dropping it."""
    full = observability(red, sensors, h)
    out = []
    for k, sp in enumerate(sensors.specs):
        rest = without(sensors, k)
        if not rest.specs:
            out.append({"sensor": sp.name, "blind": [o["mode"] for o in full], "least_seen_mode": None,
                        "least_seen": 0.0})
            continue
        obs = observability(red, rest, h)
        blind = sorted({o["mode"] for o in obs if o["seen"] < OBSERVABILITY_TOL})
        worst = min(obs, key=lambda o: o["seen"])
        out.append({"sensor": sp.name, "blind": blind, "least_seen_mode": worst["mode"],
                    "least_seen": float(worst["seen"])})
    return out


# ----------------------------------------------------------------------------------
# Sensor dynamics: each sensor's anti-aliasing low-pass (issue "A controller that holds
# against the real wing", item 1; docs/model.md, "Sensor dynamics")
# ----------------------------------------------------------------------------------

def butterworth(order: int, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_f (o, o), b_f (o,), c_f (o,)) of the analog Butterworth low-pass of `order` with its
    -3 dB point at cutoff_hz, unit DC gain, as a cascade of sections (input b_f, output c_f z):

        H(s) = prod_k w^2 / (s^2 + 2 zeta_k w s + w^2)  [x w / (s + w) for an odd order],
        zeta_k = sin((2k - 1) pi / (2 order)),  w = 2 pi cutoff_hz,

    each second-order section in the states (y_k, y_k'), fed by the previous section's
    output y_{k-1} (the first by the signal):  y_k'' = w^2 (y_{k-1} - y_k) - 2 zeta_k w y_k'."""
    if not (isinstance(order, (int, np.integer)) and order >= 1):
        raise ValueError(f"filter_order: {order!r} given, an integer >= 1 required")
    if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ValueError(f"cutoff_hz: {cutoff_hz!r} given, a frequency > 0 [Hz] required")
    w = 2 * np.pi * cutoff_hz
    A = np.zeros((order, order))
    b = np.zeros(order)
    prev = None                                   # index of the previous section's output state
    i = 0
    for k in range(1, order // 2 + 1):
        zeta = np.sin((2 * k - 1) * np.pi / (2 * order))
        A[i, i + 1] = 1.0
        A[i + 1, i], A[i + 1, i + 1] = -w * w, -2 * zeta * w
        if prev is None:
            b[i + 1] = w * w
        else:
            A[i + 1, prev] = w * w
        prev, i = i, i + 2
    if order % 2:
        A[i, i] = -w
        if prev is None:
            b[i] = w
        else:
            A[i, prev] = w
        prev = i
    c = np.zeros(order)
    c[prev] = 1.0
    return A, b, c


@dataclass(frozen=True)
class SensorSystem:
    """The sensor signals of a reduced model with their low-passes (module docstring), on the
    state x = [dP, chi (n), chi' (n), z] (z: every filtered sensor's low-pass states, in
    [[sensors]] order; n_base = 1 + 2 n):

        x' = A x + B dV + B_noise w,    y = C x + D dV + D_noise w + offset

    w (ns,) the sensors' white noise, entering a filtered sensor before its low-pass (the
    sensing element's noise, band-limited by it) and an unfiltered one at the sample.

    A (N, N) [1/s], B (N, ne) [per V], B_noise (N, ns), C (ns, N), D (ns, ne), D_noise (ns, ns),
    offset (ns,) [the sensors' units]; filter_rows (ns,) the first z row of each filtered sensor
    (-1: none); steady (N - n_base, n_base + ne) the low-passes' states at the steady state of
    constant signals, z = steady [x_base; dV]."""

    A: np.ndarray
    B: np.ndarray
    B_noise: np.ndarray
    C: np.ndarray
    D: np.ndarray
    D_noise: np.ndarray
    offset: np.ndarray
    n_base: int
    steady: np.ndarray

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_filter(self) -> int:
        return self.n_states - self.n_base


SYSTEM_MEMO_SIZE = 4
_SYSTEM_MEMO: list = []


def sensor_system(red: ReducedModel, sensors: SensorModel) -> SensorSystem:
    """The SensorSystem of `red` and the sensors' [[sensors]] filters.  Remembered for the
    last SYSTEM_MEMO_SIZE pairs of objects (held here, so that an identity cannot be reused),
    its arrays read-only: the served-steps map and the ladder ask for the largest truth
    plant's system (799 states) at every step and class, and the same objects let
    builder.control.sampled's memories of its hold skip hashing it again."""
    for r, s, system in list(_SYSTEM_MEMO):
        if r is red and s is sensors:
            return system
    system = _sensor_system(red, sensors)
    for a in (system.A, system.B, system.B_noise, system.C, system.D, system.D_noise, system.offset, system.steady):
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    _SYSTEM_MEMO.append((red, sensors, system))
    del _SYSTEM_MEMO[:-SYSTEM_MEMO_SIZE]
    return system


def _sensor_system(red: ReducedModel, sensors: SensorModel) -> SensorSystem:
    A0, B0 = red.state_matrices()
    C0, D0, off = measurement(red, sensors)
    nb, ne, ns = A0.shape[0], B0.shape[1], len(sensors.specs)
    blocks = [butterworth(s.filter_order, s.cutoff_hz) if s.filtered else None for s in sensors.specs]
    nz = sum(b[0].shape[0] for b in blocks if b is not None)
    N = nb + nz
    A, B, Bw = np.zeros((N, N)), np.zeros((N, ne)), np.zeros((N, ns))
    C, D, Dw = np.zeros((ns, N)), np.zeros((ns, ne)), np.zeros((ns, ns))
    steady = np.zeros((nz, nb + ne))
    A[:nb, :nb], B[:nb] = A0, B0
    i = nb
    for k, blk in enumerate(blocks):
        if blk is None:
            C[k, :nb], D[k], Dw[k, k] = C0[k], D0[k], 1.0
            continue
        Af, bf, cf = blk
        o = Af.shape[0]
        rows = slice(i, i + o)
        A[rows, rows] = Af
        A[rows, :nb] = np.outer(bf, C0[k])
        B[rows] = np.outer(bf, D0[k])
        Bw[rows, k] = bf
        C[k, rows] = cf
        g = -np.linalg.solve(Af, bf)                 # the states of a unit constant input (c_f g = 1)
        steady[i - nb:i - nb + o] = np.outer(g, np.concatenate([C0[k], D0[k]]))
        i += o
    return SensorSystem(A, B, Bw, C, D, Dw, off, nb, steady)
