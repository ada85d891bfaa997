"""Disk margins of the sampled loop the FMUs run (issue "A controller that holds against the
real wing", item 3; docs/model.md, "Margins").

The loop is broken where a host's connection is: at the plant's voltage inputs (each
electrode alone with the others closed, and all at once) and at the gyro's signal; and at
the actuation, after the voltage the plant reports as V_held (an error of the actuators'
effectiveness, which the controller's prediction from V_held does not see; reported, not
held to the floors: docs/model.md, "Margins").  At
z = exp(j 2 pi f h) (f up to the Nyquist frequency 1/(2h)):

    plant       y(z) = P(z) u(z),  P = C (zI - Phi)^-1 Gamma + D z^-1,  V_held = z^-1 u
    controller  x^ = (I - z^-1 A_e)^-1 (L_y y + B_h z^-1 u),  c = -(I + z^-1 K_u)^-1 K x^
                c(z) = G_y(z) y(z) + G_u(z) u(z)
    applied     u = d(z) c,  d = 1 (Gauss-Seidel: held from t_k) or z^-1 (Jacobi: from t_k+1)

(builder.control.estimator.truth_closed_loop in the frequency domain).  The loop at the
plant input is L(z) = -d (G_y P + G_u) (the controller's own V_held path stays closed: it
reads the voltage the plant holds), S = (I + L)^-1.  At the gyro (sensor g, every other
path closed): u = (I - d (G_y,o P_o + G_u))^-1 d G_y,g e, L_g = -P_g u / e.

Disk margin (Seiler, Packard and Gahinet 2020), balanced (skew 0, python-control's
disk_margins default): the largest alpha such that the loop stays stable for every
multiplicative perturbation in the disk (1 + delta/2)/(1 - delta/2), |delta| < alpha:

    alpha = 1 / max_f |S(f) - 1/2|   (one loop),    GM = (1 + alpha/2)/(1 - alpha/2),
    PM = 2 atan(alpha/2);

all loops at once (independent perturbations per electrode): alpha = 1 / max_f mu(S - I/2),
mu bounded above by min_d sigma_max(D (S - I/2) D^-1) over diagonal D > 0 (exact for 2
loops with the optimal scaling up to the grid of d), so the reported multiloop alpha is
guaranteed.  6 dB and 45 degrees need alpha >= 2/3 and alpha >= 0.828.

A bound that no controller beats (discrete Bode sensitivity integral / maximum modulus):
with a strictly proper loop (every master's loop has one step of delay, L(inf) = 0) and
unstable plant poles p_i, max |S| >= prod |p_i| = exp(h sum Re(lambda_i)), so
alpha <= 1 / (exp(h sum Re lambda_i) - 1/2) for one electrode, whose half of the wing holds
one fluttering pair: on the default wing (Re lambda = 80.6 1/s) 1.48 at 1 ms, 0.58 at 5 ms,
0.22 at 10 ms (disk_margin_bound).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from .sampled import SampledLoop


def disk_figures(alpha: float) -> dict:
    """{'alpha', 'gain_margin_dB', 'gain_range', 'phase_margin_deg'} of a balanced disk of size alpha."""
    a = float(alpha)
    lo = (1 - a / 2) / (1 + a / 2) if a < 2 else 0.0
    hi = (1 + a / 2) / (1 - a / 2) if a < 2 else np.inf
    return {"alpha": a, "gain_margin_dB": float(20 * np.log10(hi)) if np.isfinite(hi) else np.inf,
            "gain_range": [float(lo), float(hi)], "phase_margin_deg": float(np.degrees(2 * np.arctan(a / 2)))}


def alpha_for(gain_margin_db: float, phase_margin_deg: float) -> float:
    """The smallest balanced-disk alpha whose gain and phase margins meet both floors."""
    g = 10 ** (gain_margin_db / 20.0)
    return max(2 * (g - 1) / (g + 1), 2 * np.tan(np.radians(phase_margin_deg) / 2))


def disk_margin_bound(plant_eigenvalues: np.ndarray, h: float) -> float:
    """The largest balanced disk margin any controller can give one loop that must
    stabilise the unstable eigenvalues given [1/s] (module docstring)."""
    s = float(np.sum(np.clip(np.real(plant_eigenvalues), 0.0, None)))
    return float(1.0 / (np.exp(h * s) - 0.5))


@dataclass(frozen=True)
class LoopResponse:
    """The sampled loop's parts on a frequency grid (module docstring).

    freq_hz : (nf,) [Hz] up to the Nyquist frequency
    plant   : (nf, ns, m) P(z), sensor signals per held voltage [unit/V]
    ctrl_y  : (nf, m, ns) G_y(z), voltage per sensor signal [V/unit]
    ctrl_u  : (nf, m, m)  G_u(z), voltage per held voltage (the controller's V_held path)
    delay   : (nf,) d(z): 1 (Gauss-Seidel) or z^-1 (Jacobi)
    """

    freq_hz: np.ndarray
    plant: np.ndarray
    ctrl_y: np.ndarray
    ctrl_u: np.ndarray
    delay: np.ndarray

    @property
    def n_inputs(self) -> int:
        return self.plant.shape[2]

    def input_loop(self) -> np.ndarray:
        """(nf, m, m) L(z) at the plant's voltage inputs."""
        return -self.delay[:, None, None] * (self.ctrl_y @ self.plant + self.ctrl_u)

    def input_sensitivity(self) -> np.ndarray:
        m = self.n_inputs
        return np.linalg.inv(np.eye(m)[None] + self.input_loop())

    def actuation_loop(self) -> np.ndarray:
        """(nf, m, m) the loop broken at the actuation, after the voltage the plant reports
        as V_held: a = (1 + delta) u drives the structure, V_held stays u.  An error in the
        actuators' effectiveness (e31, e36, a bonding loss) is such a perturbation, which the
        controller's prediction from V_held does not see:
        u = (I - d G_u)^-1 d G_y P a, L_a = -(I - d G_u)^-1 d G_y P."""
        m = self.n_inputs
        d = self.delay[:, None, None]
        return -np.linalg.solve(np.eye(m)[None] - d * self.ctrl_u, d * (self.ctrl_y @ self.plant))

    def sensor_loop(self, g: int) -> np.ndarray:
        """(nf,) L_g(z) at sensor g, every other path closed."""
        m, ns = self.n_inputs, self.plant.shape[1]
        o = [k for k in range(ns) if k != g]
        d = self.delay[:, None, None]
        Ao = np.eye(m)[None] - d * (self.ctrl_y[:, :, o] @ self.plant[:, o, :] + self.ctrl_u)
        u = np.linalg.solve(Ao, d * self.ctrl_y[:, :, [g]])
        return -(self.plant[:, [g], :] @ u)[:, 0, 0]


def plant_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, h: float,
                   freq_hz: np.ndarray) -> np.ndarray:
    """(nf, ns, m) P(z) = C (zI - Phi)^-1 Gamma + D z^-1 of the ZOH of x' = A x + B u at step h,
    from the eigendecomposition A = V diag(lambda) V^-1 (a plant of hundreds of modes:
    Phi = V e^{lambda h} V^-1, Gamma = V diag((e^{lambda h} - 1)/lambda) V^-1 B)."""
    return plant_response_fn(A, B, C, D, h)(freq_hz)


def plant_response_fn(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, h: float):
    """freq_hz -> plant_response(A, B, C, D, h, freq_hz), the decomposition and the products
    that do not depend on the frequency computed once (margins.refine_peaks asks for a few
    frequencies at a time)."""
    lam, V, VB = plant_modes(A, B)
    small = np.abs(lam * h) < 1e-8
    gam = np.where(small, h, (np.exp(lam * h) - 1.0) / np.where(small, 1.0, lam))
    mu = np.exp(lam * h)
    CVT, GB = (C @ V).T, gam[:, None] * VB

    def response(freq_hz):
        z = np.exp(2j * np.pi * np.asarray(freq_hz) * h)
        W = 1.0 / (z[:, None] - mu[None, :])
        # sum_k CV[i, k] W[f, k] GB[k, j]: one product (nf, n) x (n, ns) per input, BLAS's
        # (np.einsum's three-operand loop is not, and took 0.44 s of the report per call)
        P = np.stack([(W * GB[:, j]) @ CVT for j in range(GB.shape[1])], axis=2)
        return P + D[None] / z[:, None, None]
    return response


def plant_modes(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lambda (n,), V (n, n), V^-1 B (n, m)) of A = V diag(lambda) V^-1: from the modal hold
    of (A, B) that the truth-plant loops at [fmu] step_size and at the served steps use
    (builder.control.sampled.remembered_hold: the eigendecomposition of the balanced A,
    S^-1 A S = W diag(lambda) W^-1, V = S W; each conjugate pair's second member the conjugate
    of the first), so the largest truth plant is decomposed once per build; np.linalg.eig
    (remembered, _eig_memo) when the hold falls back to expm (ill-conditioned eigenvectors)."""
    from .sampled import remembered_hold
    hold = remembered_hold(A, B)
    if hold is None:
        lam, V = _eig_memo(A)
        return lam, V, np.linalg.solve(V, B)
    pair = hold.lam.imag > 0
    return (np.concatenate([hold.lam, hold.lam[pair].conj()]),
            np.concatenate([hold.SV, hold.SV[:, pair].conj()], axis=1),
            np.concatenate([hold.YB, hold.YB[pair].conj()], axis=0))


_EIG_MEMO: dict = {}
_EIG_LOCK = threading.Lock()


def _eig_memo(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.linalg.eig(A), remembered for the last two matrices (by their bytes): the margins
    of both timing classes evaluate the same truth plant on two grids each (side by side,
    builder.control.threads: the decomposition is computed under the lock, once)."""
    from .sampled import _digest
    key = _digest(A)
    with _EIG_LOCK:
        hit = _EIG_MEMO.get(key)
        if hit is None:
            hit = np.linalg.eig(A)
            for a in hit:
                a.flags.writeable = False
            while len(_EIG_MEMO) >= 2:
                _EIG_MEMO.pop(next(iter(_EIG_MEMO)))
            _EIG_MEMO[key] = hit
    return hit


def controller_response(Ae: np.ndarray, Ly: np.ndarray, Bh: np.ndarray, K: np.ndarray, Ku: np.ndarray, h: float,
                        freq_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G_y (nf, m, ns), G_u (nf, m, m)) of x^_k = Ae x^_{k-1} + Ly y_k + Bh u_{k-1},
    c_k = -K x^_k - Ku c_{k-1}:

        G(z) = -(I + Ku/z)^-1 K (I - Ae/z)^-1 [Ly, Bh],   G_y = G[:, :ns],  G_u = G[:, ns:] / z,

    for every frequency at once through the complex Schur form of the balanced recursion
    D^-1 Ae D = Q T Q^H (D: Parlett-Reinsch powers of 2, for the filter states' scales of 1e-6
    to 1e3; unitary Q, upper triangular T, computed once): K (I - Ae/z)^-1 = Z Q^H D^-1 with
    Z (I - T/z) = K D Q, the m rows of Z by forward substitution over the columns j,

        Z[:, j] = (KQ[:, j] + (1/z) sum_{i<j} Z[:, i] T[i, j]) / (1 - T[j, j]/z)

    (unitary reduction and a triangular solve: backward stable, as the direct solve per
    frequency, controller_response_direct, which it replaces)."""
    return controller_response_fn(Ae, Ly, Bh, K, Ku, h)(freq_hz)


def controller_response_fn(Ae: np.ndarray, Ly: np.ndarray, Bh: np.ndarray, K: np.ndarray, Ku: np.ndarray,
                           h: float):
    """freq_hz -> controller_response(Ae, Ly, Bh, K, Ku, h, freq_hz), the balancing and the
    Schur form computed once."""
    import scipy.linalg as la
    Ab, (d, _) = la.matrix_balance(Ae, permute=False, separate=True)
    T, Q = la.schur(Ab.astype(complex), output="complex")
    n, ns, m = Ae.shape[0], Ly.shape[1], K.shape[0]
    KQ = (K * d[None, :]) @ Q
    QR = Q.conj().T @ (np.hstack([Ly, Bh]) / d[:, None])

    def response(freq_hz):
        z = np.exp(2j * np.pi * np.asarray(freq_hz) * h)
        iz = 1.0 / z
        Z = np.empty((z.size, m, n), complex)
        for j in range(n):
            Z[:, :, j] = (KQ[None, :, j] + iz[:, None] * (Z[:, :, :j] @ T[:j, j])) / (1.0 - T[j, j] * iz)[:, None]
        KX = Z @ QR
        G = -np.linalg.solve(np.eye(m)[None] + Ku[None] * iz[:, None, None], KX)
        return G[:, :, :ns], G[:, :, ns:] * iz[:, None, None]
    return response


def controller_response_direct(Ae: np.ndarray, Ly: np.ndarray, Bh: np.ndarray, K: np.ndarray, Ku: np.ndarray,
                               h: float, freq_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """controller_response by one direct solve of I - Ae/z per frequency (the reference)."""
    z = np.exp(2j * np.pi * freq_hz * h)
    n, m = Ae.shape[0], K.shape[0]
    rhs = np.hstack([Ly, Bh]).astype(complex)
    Gy = np.empty((z.size, m, Ly.shape[1]), complex)
    Gu = np.empty((z.size, m, Bh.shape[1]), complex)
    I, Im = np.eye(n), np.eye(m)
    for i, zi in enumerate(z):
        X = np.linalg.solve(I - Ae / zi, rhs)
        pre = -np.linalg.solve(Im + Ku / zi, K)
        G = pre @ X
        Gy[i], Gu[i] = G[:, :Ly.shape[1]], G[:, Ly.shape[1]:] / zi
    return Gy, Gu


def frequency_grid(h: float, pole_sets=(), points: int = 2500) -> np.ndarray:
    """Log-spaced from 0.01 Hz to just below the Nyquist frequency 1/(2h), with the
    frequency of every given pole (continuous [1/s] or none) added: the peaks of |S| of
    lightly damped modes sit there."""
    nyq = 0.5 / h
    f = [np.geomspace(1e-2, 0.999 * nyq, points)]
    for lam in pole_sets:
        w = np.abs(np.imag(lam)) / (2 * np.pi)
        f.append(w[(w > 1e-2) & (w < nyq)])
    return np.unique(np.concatenate(f))


def sigma_max_2x2(a, b, c, d) -> np.ndarray:
    """The largest singular value of [[a, b], [c, d]] (complex arrays, broadcast), closed form
    without cancellation: the largest eigenvalue of the Hermitian M^H M = [[p, r], [r*, q]],

        sigma_max^2 = (p + q)/2 + sqrt(((p - q)/2)^2 + |r|^2),
        p = |a|^2 + |c|^2,  q = |b|^2 + |d|^2,  r = conj(a) b + conj(c) d

    (a sum of non-negative terms: relative error of a few eps, as the SVD's)."""
    p = np.abs(a) ** 2 + np.abs(c) ** 2
    q = np.abs(b) ** 2 + np.abs(d) ** 2
    r = np.conj(a) * b + np.conj(c) * d
    return np.sqrt(0.5 * (p + q) + np.hypot(0.5 * (p - q), np.abs(r)))


def _mu_upper(M: np.ndarray, grid=np.linspace(-8.0, 8.0, 161)) -> np.ndarray:
    """(nf,) min over diagonal scalings of sigma_max(D M D^-1): the mu upper bound for
    independent complex perturbations per loop (2 loops: the scale d on a log grid of
    ln d, sigma_max in closed form, sigma_max_2x2; more: the unscaled sigma_max)."""
    if M.shape[1] != 2:
        return np.linalg.norm(M, 2, axis=(1, 2))
    d = np.exp(np.concatenate([[0.0], grid]))[:, None]          # d = 1: the unscaled norm
    v = sigma_max_2x2(M[None, :, 0, 0], M[None, :, 0, 1] / d, M[None, :, 1, 0] * d, M[None, :, 1, 1])
    return v.min(axis=0)


def disk_margins(resp: LoopResponse, gyro: int | None = None, refine: int = 5) -> dict:
    """Balanced disk margins of the loop (module docstring): per electrode (the others
    closed), all electrodes at once (mu bound) and at sensor `gyro`: each with alpha, the
    gain margin [dB] and range, the phase margin [deg] and the frequency [Hz] of the worst
    point.  The grid is refined around the `refine` worst points of each."""
    out = {}
    for k, v in margin_curves(resp, gyro).items():
        j = int(np.argmax(v))
        out[k] = {**disk_figures(1.0 / v[j]), "frequency_Hz": float(resp.freq_hz[j])}
    return out


def margin_curves(resp: LoopResponse, gyro: int | None = None) -> dict:
    """{name: (nf,) |S - 1/2|} of disk_margins, one curve per margin: the margin is 1 / its
    largest value."""
    S = resp.input_sensitivity()
    m = resp.n_inputs
    curves = {f"electrode_{i + 1}": np.abs(S[:, i, i] - 0.5) for i in range(m)}
    curves["all_electrodes"] = _mu_upper(S - 0.5 * np.eye(m)[None])
    if gyro is not None:
        curves["gyro"] = np.abs(1.0 / (1.0 + resp.sensor_loop(gyro)) - 0.5)
    Sa = np.linalg.inv(np.eye(m)[None] + resp.actuation_loop())
    for i in range(m):
        curves[f"actuation_{i + 1}"] = np.abs(Sa[:, i, i] - 0.5)
    curves["actuation_all"] = _mu_upper(Sa - 0.5 * np.eye(m)[None])
    return curves


PEAK_LEVELS = 8
PEAK_POINTS = 9
"""refine_peaks: each level puts PEAK_POINTS log-spaced points over the two grid spacings
around the best point so far, so the spacing shrinks by (PEAK_POINTS - 1) / 2 = 4 a level:
after PEAK_LEVELS = 8 levels 4^-8 = 1.5e-5 of the grid's spacing, 6.6e-8 of the frequency
at the 2500-point grid of 1 ms (4.3e-3).  At a smooth maximum the curve is flat to first
order, so where its maximum lies is known to about sqrt(eps |c / c''|): a few 1e-8 relative on
the default wing, which the last level's spacing matches."""


def refine_peaks(response, margins: dict, freq_hz: np.ndarray, gyro: int | None = None,
                 levels: int = PEAK_LEVELS, points: int = PEAK_POINTS) -> dict:
    """disk_margins' result `margins` (found on the grid freq_hz) with each margin's worst
    point located between the grid's points: around each margin's frequency, `levels` times,
    `points` frequencies over the two spacings about the best point so far, the response of
    all margins' points evaluated at once (response(f) -> LoopResponse).  The margin is the
    largest |S - 1/2| seen, grid included, so it can only get smaller (more exact: the grid's
    largest point is below the curve's maximum between grid points); its frequency is that of
    the point, known to the last level's spacing instead of the grid's (the grid's point moved
    between machines by 6.8e-5 relative at the jacobi class's electrode 2, issue 32)."""
    f = np.asarray(freq_hz, dtype=float)
    best = {k: (1.0 / v["alpha"], v["frequency_Hz"]) for k, v in margins.items()}
    span = {}
    for k, (_, fk) in best.items():
        j = int(np.clip(np.searchsorted(f, fk), 0, f.size - 1))
        span[k] = (f[max(j - 1, 0)], f[min(j + 1, f.size - 1)])
    keys = [k for k in best if span[k][1] > span[k][0]]
    for _ in range(levels):
        if not keys:
            break
        grids = {k: np.geomspace(*span[k], points) for k in keys}
        curves = margin_curves(response(np.concatenate([grids[k] for k in keys])), gyro)
        for i, k in enumerate(keys):
            g, v = grids[k], curves[k][i * points:(i + 1) * points]
            j = int(np.argmax(v))
            if v[j] > best[k][0]:
                best[k] = (float(v[j]), float(g[j]))
            # the next level about the best point so far (if it lies in this level's span)
            c = int(np.clip(np.searchsorted(g, best[k][1]), 0, points - 1))
            span[k] = (g[max(c - 1, 0)], g[min(c + 1, points - 1)])
    return {k: {**disk_figures(1.0 / best[k][0]), "frequency_Hz": best[k][1]} for k in margins}


def loop_response(A_p, B_p, C_p, D_p, Ae, Ly, Bh, K, loop: SampledLoop, freq_hz) -> LoopResponse:
    """LoopResponse of a plant (x' = A_p x + B_p u, y = C_p x + D_p u_held) and the
    controller recursion of builder.control.estimator (Ae, Ly, Bh, gain K on x^, loop's K_u)."""
    return loop_response_fn(A_p, B_p, C_p, D_p, Ae, Ly, Bh, K, loop)(freq_hz)


def loop_response_fn(A_p, B_p, C_p, D_p, Ae, Ly, Bh, K, loop: SampledLoop):
    """freq_hz -> loop_response(..., freq_hz): the plant's and the controller's factors
    computed once for every grid asked (builder.control.estimator.truth_margins: the grid,
    its refinement and refine_peaks' levels)."""
    plant = plant_response_fn(A_p, B_p, C_p, D_p, loop.h)
    ctrl = controller_response_fn(Ae, Ly, Bh, K, loop.K_u, loop.h)

    def response(freq_hz) -> LoopResponse:
        freq_hz = np.asarray(freq_hz, dtype=float)
        P = plant(freq_hz)
        Gy, Gu = ctrl(freq_hz)
        z = np.exp(2j * np.pi * freq_hz * loop.h)
        d = np.ones_like(z) if loop.master == "gauss-seidel" else 1.0 / z
        return LoopResponse(freq_hz, P, Gy, Gu, d)
    return response


def refine_grid(freq_hz: np.ndarray, curve: np.ndarray, worst: int = 6, points: int = 40) -> np.ndarray:
    """freq_hz with `points` more around each of the `worst` highest local maxima of curve."""
    peaks = [i for i in range(1, curve.size - 1) if curve[i] >= curve[i - 1] and curve[i] >= curve[i + 1]]
    peaks = sorted(peaks, key=lambda i: -curve[i])[:worst]
    extra = [np.geomspace(freq_hz[i - 1], freq_hz[i + 1], points) for i in peaks]
    return np.unique(np.concatenate([freq_hz, *extra])) if extra else freq_hz
