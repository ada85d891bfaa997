"""Sampled-data RSS-LQR: the paper's cost, optimal for the sampled loop that an FMI
master actually runs (issue "Sampled-data RSS design").

The plant x' = A x + B u (x = [dP, chi, chi'], u = dV) is driven through a zero-order
hold of step h: u_k is held over [t_k, t_k + h).  The paper's cost (Section VI)

    J = int_0^inf (x'^T Q x' + u^T R u) dt,   x' = A x + B u,

is a quadratic form in z = [x; u] with weight C^T diag(Q, R) C, C = [[A, B], [0, I]].
Over one hold interval it integrates exactly to z_k^T W_d z_k (Van Loan 1978):

    expm([[-F^T, C^T diag(Q, R) C], [0, F]] h) = [[., E12], [0, E22]],
    F = [[A, B], [0, 0]],   [[Phi, Gamma], [0, I]] = E22,   W_d = E22^T E12,

with a cross term between x and u (W_d is not block-diagonal).

Gauss-Seidel master (the controller's output reaches the plant in the same step):
u_k = -K_x x_k minimises sum_k z_k^T W_d z_k under x_{k+1} = Phi x_k + Gamma u_k, from
the discrete Riccati equation with the cross term N = W_d[x, u].

Jacobi master (every FMU steps on the previous step's outputs): the voltage computed at
t_k is applied over [t_{k+1}, t_{k+2}).  With s_k = [x_k; u_k] (u_k already decided)
the decision is v_k = u_{k+1}:

    s_{k+1} = A_J s_k + B_J v_k,   A_J = [[Phi, Gamma], [0, 0]],   B_J = [0; I],
    J = s_0^T W_d s_0 + sum_k (A_J s_k + B_J v_k)^T W_d (A_J s_k + B_J v_k),

a discrete LQR in s with cross term; v_k = -K_x x_k - K_u u_k.

The law from the controller FMU's ports.  The controller measures the plant's state
derivative m = x'(x_k, V_held) = A x_k + B (V_held - V_trim) and knows its own previous
output V_prev; with deviations from the commanded trim V_trim(P_c) = trim_per_rate P_c
and G = A^-1 (the RSS form), x_k = G (m - B (V_held - V_trim(P_c))), so every law is

    V = T P_c - K1 m + K2 V_held + K3 V_prev,
    K1 = K_x G,  K2 = K_x G B,  K3 = -K_u,  T = (I - K_x G B + K_u) trim_per_rate,

and the continuous-time RSS law u = -K x' is the case K_x = (I + K B)^-1 K A, K_u = 0
(exact at the sampling instants, see the controller FMU).  As h -> 0 the sampled gains
tend to that one (tests/control/test_sampled.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import threading

import numpy as np
import scipy.linalg as la

from ..config import MASTERS
from ..errors import ModelError

MAP_GRID_S = tuple(float(h) for h in np.geomspace(1e-4, 5e-2, 28))
"""The stability map's log grid of communication steps, 0.1-50 ms [s]."""


@dataclass(frozen=True)
class SampledLoop:
    """One controller law on the sampled loop of step h [s] under one master ordering.

    law     : "sampled" | "continuous"
    master  : "gauss-seidel" | "jacobi"
    Phi, Gamma : (nx, nx), (nx, m) exact ZOH of (A, B)
    W_d     : (nx + m, nx + m) exact sampled cost weight on [x_k; u_k]
    K_x, K_u: (m, nx), (m, m) the law u = -K_x x_k - K_u u_k (K_u = 0 under Gauss-Seidel,
              where u_k is the decision itself)
    """

    law: str
    master: str
    h: float
    Phi: np.ndarray
    Gamma: np.ndarray
    W_d: np.ndarray
    K_x: np.ndarray
    K_u: np.ndarray

    @property
    def closed_loop(self) -> np.ndarray:
        """Gauss-Seidel: x_{k+1} = (Phi - Gamma K_x) x_k; Jacobi: s_{k+1} = M s_k,
        M = [[Phi, Gamma], [-K_x, -K_u]] (s_k = [x_k; u_k])."""
        return self.closed_loop_under(self.master)

    def closed_loop_under(self, master: str) -> np.ndarray:
        """The loop of this law run by a master of the given ordering, designed for it or
        not.  The controller computes c_k = -K_x x_k - K_u c_{k-1} (x_k reconstructed
        exactly from m_k and V_held); Gauss-Seidel applies c_k over step k, Jacobi over
        step k + 1.  Gauss-Seidel with K_u != 0 has the state [x_k; u_{k-1}]:
        [[Phi - Gamma K_x, -Gamma K_u], [-K_x, -K_u]]."""
        if master == "jacobi":
            return np.block([[self.Phi, self.Gamma], [-self.K_x, -self.K_u]])
        if not self.K_u.any():
            return self.Phi - self.Gamma @ self.K_x
        return np.block([[self.Phi - self.Gamma @ self.K_x, -self.Gamma @ self.K_u], [-self.K_x, -self.K_u]])

    def spectral_radius_under(self, master: str) -> float:
        return float(np.abs(np.linalg.eigvals(self.closed_loop_under(master))).max())

    @property
    def spectral_radius(self) -> float:
        return self.spectral_radius_under(self.master)

    def cost_matrix(self) -> np.ndarray:
        """P with J = x0^T P x0 (Gauss-Seidel) or s0^T P s0 (Jacobi) of the paper's cost on
        this sampled loop, P = sum_k (M^T)^k S M^k (S the stage weight), by Smith's
        doubling P <- P + (M^k)^T P M^k, M^k <- M^2k: every term is positive
        semidefinite, which keeps it accurate where the loop has poles near 1 and entries
        of 1e12 (scipy's solve_discrete_lyapunov lost 30 % of the roll's cost here).
        inf where the loop is unstable."""
        M = self.closed_loop
        if self.spectral_radius >= 1.0:
            return np.full(M.shape, np.inf)
        if self.master == "gauss-seidel":
            Z = np.vstack([np.eye(M.shape[0]), -self.K_x])
            P = Z.T @ self.W_d @ Z
        else:
            P = self.W_d.copy()
        Mk = M
        for _ in range(80):
            P = P + Mk.T @ P @ Mk
            Mk = Mk @ Mk
            if np.abs(Mk).max() < 1e-18:
                break
        return 0.5 * (P + P.T)

    def port_gains(self, trim_per_rate: np.ndarray, A: np.ndarray, B: np.ndarray) -> dict:
        """(T, K1, K2, K3) of V = T P_c - K1 m + K2 V_held + K3 V_prev (module docstring)."""
        G = np.linalg.inv(A)
        K1 = self.K_x @ G
        K2 = K1 @ B
        m = B.shape[1]
        return {"T": (np.eye(m) - K2 + self.K_u) @ trim_per_rate, "K1": K1, "K2": K2, "K3": -self.K_u}


def expm(Z: np.ndarray) -> np.ndarray:
    """e^Z with Parlett-Reinsch balancing first (scipy.linalg.matrix_balance, exact powers
    of 2): e^Z = T e^(T^-1 Z T) T^-1.  The sensors' low-pass states couple to the modes with
    entries of 1e9 beside entries of order 1 (the plant FMU's runtimes balance the same
    way, fmu_src/smartwing_fmu_common.py)."""
    Zb, (scale, _) = la.matrix_balance(Z, permute=False, separate=True)
    return la.expm(Zb) * scale[:, None] / scale[None, :]


ZOH_MEMO_STATES = 200
"""zoh of systems of at least this many states (the truth plants, 60 to 800 modes) is
remembered (the last ZOH_MEMO_SIZE, by the bytes of A, B and h): a build asks for the same
truth plant's hold at the same step once per timing class and check."""
ZOH_MEMO_SIZE = 8
_ZOH_MEMO: dict = {}
_MEMO_LOCK = threading.Lock()


_DIGEST_MEMO: list = []


def _digest(*arrays) -> bytes:
    """blake2b of the arrays' shapes, dtypes and bytes.  Arrays that own their data and are
    read-only (sensors.sensor_system's remembered systems) cannot change: their digest is
    remembered by identity for the last 4 tuples (held here, so that an identity cannot be
    reused), as hashing the 799-state truth plant's A costs some 7 ms a call."""
    frozen = all(isinstance(a, np.ndarray) and not a.flags.writeable and a.base is None for a in arrays)
    if frozen:
        for held, key in list(_DIGEST_MEMO):
            if len(held) == len(arrays) and all(x is y for x, y in zip(held, arrays)):
                return key
    key = _digest_bytes(*arrays)
    if frozen:
        _DIGEST_MEMO.append((arrays, key))
        del _DIGEST_MEMO[:-4]
    return key


def _digest_bytes(*arrays) -> bytes:
    import hashlib
    d = hashlib.blake2b(digest_size=16)
    for a in arrays:
        a = np.ascontiguousarray(a)
        d.update(repr((a.shape, a.dtype.str)).encode())
        d.update(a.tobytes())
    return d.digest()


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the exact zero-order hold of x' = A x + B u over a step h [s]:
    [[Phi, Gamma], [0, I]] = expm([[A, B], [0, 0]] h) (discretise without the cost).
    Systems of ZOH_MEMO_STATES states or more: remembered, returned read-only (the same
    bytes as a fresh computation)."""
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h: {h} s given, a finite step > 0 required")
    if A.shape[0] < ZOH_MEMO_STATES:
        return _zoh(A, B, h)
    key = (_digest(A, B), float(h))
    hit = _ZOH_MEMO.get(key)
    if hit is None:
        hit = _zoh(A, B, h)
        for a in hit:
            a.flags.writeable = False
        with _MEMO_LOCK:                              # the checks' threads (builder.control.threads)
            while len(_ZOH_MEMO) >= ZOH_MEMO_SIZE:
                _ZOH_MEMO.pop(next(iter(_ZOH_MEMO)))
            _ZOH_MEMO[key] = hit
    return hit


HOLD_COND_LIMIT = 1e6
"""modal_zoh falls back to zoh when cond_1(V) of the balanced eigenvectors exceeds this: the
error of its Phi and Gamma is of the order eps cond(V) (1e-10 at the limit; the default
wing's largest truth plant has 4.5e3 and 2e-13 against expm)."""
_HOLD_MEMO: dict = {}
_HOLD_LOCK = threading.Lock()


@dataclass(frozen=True)
class ModalHold:
    """One eigendecomposition of the balanced A_b = S^-1 A S = V diag(lambda) V^-1 (S: the
    powers of 2 of expm's balancing), from which the ZOH of x' = A x + B u at any step is

        Phi(h)   = S V diag(e^{lambda h}) V^-1 S^-1,
        Gamma(h) = S V diag((e^{lambda h} - 1) / lambda) V^-1 S^-1 B.

    A is real, so the terms of a conjugate pair are conjugate: the sums run over the real
    eigenvalues and the Im > 0 member of each pair, twice its real part (weight c = 1 or 2),
    Phi = Re(X) Re(Y) - Im(X) Im(Y), X = S V_+ diag(c e^{lambda h}), Y = V^-1_+ S^-1: two real
    products of n x n/2 x n per step instead of expm's Pade solve and squarings (0.04 s
    against 0.4 s for the 799 states of the default wing's largest truth plant, which the
    served-steps map holds at 12 steps)."""

    lam: np.ndarray          # (k,) the real eigenvalues and the Im > 0 member of each pair
    weight: np.ndarray       # (k,) c
    SV: np.ndarray           # (n, k) S V_+
    Y: np.ndarray            # (k, n) V^-1_+ S^-1
    YB: np.ndarray           # (k, m) V^-1_+ S^-1 B

    def __call__(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        z = self.lam * h
        gam = np.where(z == 0, h, np.expm1(z) / np.where(z == 0, 1.0, self.lam))   # no cancellation at small |z|
        X = self.SV * (self.weight * np.exp(z))
        Phi = X.real @ self.Y.real - X.imag @ self.Y.imag
        return Phi, (self.SV @ ((self.weight * gam)[:, None] * self.YB)).real


def modal_hold(A: np.ndarray, B: np.ndarray) -> ModalHold | None:
    """ModalHold of (A, B), None when A's eigenvectors are too ill-conditioned for it
    (HOLD_COND_LIMIT) or defective."""
    Ab, (s, _) = la.matrix_balance(A, permute=False, separate=True)
    lam, V = np.linalg.eig(Ab)
    try:
        Vi = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return None
    cond = np.linalg.norm(V, 1) * np.linalg.norm(Vi, 1)
    if not (np.isfinite(cond) and cond <= HOLD_COND_LIMIT):
        return None
    lam = lam.astype(complex)
    keep = lam.imag >= 0                     # LAPACK returns a real matrix's pairs as exact conjugates
    Y = Vi[keep] / s[None, :]
    return ModalHold(lam[keep], np.where(lam[keep].imag > 0, 2.0, 1.0), V[:, keep] * s[:, None], Y, Y @ B)


def remembered_hold(A: np.ndarray, B: np.ndarray, key: bytes | None = None) -> ModalHold | None:
    """modal_hold(A, B), remembered for the last two systems (by their bytes, key: their
    _digest when the caller has it): one decomposition, whichever of the checks' threads asks
    first.  Also the eigendecomposition of the margins' plant response (builder.control.margins)."""
    key = _digest(A, B) if key is None else key
    with _HOLD_LOCK:
        if key not in _HOLD_MEMO:
            while len(_HOLD_MEMO) >= 2:
                _HOLD_MEMO.pop(next(iter(_HOLD_MEMO)))
            _HOLD_MEMO[key] = modal_hold(A, B)
        return _HOLD_MEMO[key]


def modal_zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """zoh(A, B, h) from the ModalHold of (A, B), remembered for the last two systems (by
    their bytes; the result for the last ZOH_MEMO_SIZE steps, as zoh's): one
    eigendecomposition for the same plant at many steps.  zoh itself when the eigenvectors
    are ill-conditioned.  Agrees with zoh to round-off (the served-steps map's 24 spectral
    radii on the default wing: 5e-14 relative, as dgeev's two paths)."""
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h: {h} s given, a finite step > 0 required")
    key = _digest(A, B)
    hit = _ZOH_MEMO.get((b"modal" + key, float(h)))
    if hit is not None:
        return hit
    hold = remembered_hold(A, B, key)
    if hold is None:
        return zoh(A, B, h)
    hit = hold(h)
    for a in hit:
        a.flags.writeable = False
    with _MEMO_LOCK:
        while len(_ZOH_MEMO) >= ZOH_MEMO_SIZE:
            _ZOH_MEMO.pop(next(iter(_ZOH_MEMO)))
        _ZOH_MEMO[(b"modal" + key, float(h))] = hit
    return hit


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    Z = np.zeros((n + m, n + m))
    Z[:n, :n], Z[:n, n:] = A * h, B * h
    E = expm(Z)
    return E[:n, :n].copy(), E[:n, n:].copy()


def discretise(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, h: float, Qx: np.ndarray | None = None):
    """(Phi, Gamma, W_d): exact ZOH and the exact sampled cost weight (Van Loan) of
    x'^T Q x' + u^T R u (+ x^T Qx x: [control] roll_rate_weight and modal_energy_weight)."""
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h: {h} s given, a finite step > 0 required")
    n, m = B.shape
    F = np.zeros((n + m, n + m))
    F[:n, :n], F[:n, n:] = A, B
    C = np.block([[A, B], [np.zeros((m, n)), np.eye(m)]])
    Mc = C.T @ la.block_diag(Q, R) @ C
    if Qx is not None:
        Mc[:n, :n] += Qx
    k = n + m
    Z = np.zeros((2 * k, 2 * k))
    Z[:k, :k], Z[:k, k:], Z[k:, k:] = -F.T * h, Mc * h, F * h
    E = expm(Z)
    E12, E22 = E[:k, k:], E[k:, k:]
    W = E22.T @ E12
    return E22[:n, :n].copy(), E22[:n, n:].copy(), 0.5 * (W + W.T)


def _dare_gain(a, b, q, r, s):
    try:
        X = la.solve_discrete_are(a, b, q, r, s=s)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(f"sampled RSS Riccati equation has no stabilising solution ({exc})") from None
    X = 0.5 * (X + X.T)
    return np.linalg.solve(r + b.T @ X @ b, b.T @ X @ a + s.T), X


def sampled_design(A, B, Q, R, h: float, master: str, Qx=None, decay_rate: float = 0.0) -> SampledLoop:
    """The sampled-data RSS-LQR for step h [s] and the master ordering (module docstring);
    Qx: a weight on x added to the paper's cost.  decay_rate sigma [1/s] >= 0: the prescribed
    degree of stability (Anderson and Moore, Optimal Control, 1990, Sec. 3.5): the cost
    weighted by rho^-2k, rho = exp(-sigma h), i.e. the Riccati equation of (Phi / rho,
    Gamma / rho), whose gain puts every eigenvalue of the nominal loop inside |z| < rho
    (0: the paper's cost)."""
    if master not in MASTERS:
        raise ValueError(f"master: {master!r}; one of {list(MASTERS)}")
    if not (decay_rate >= 0.0 and np.isfinite(decay_rate)):
        raise ValueError(f"decay_rate: {decay_rate} 1/s given; a finite value >= 0 required")
    Phi, Gam, W = discretise(A, B, Q, R, h, Qx)
    n, m = B.shape
    rho = float(np.exp(-decay_rate * h))
    if master == "gauss-seidel":
        K, _ = _dare_gain(Phi / rho, Gam / rho, W[:n, :n], W[n:, n:], W[:n, n:])
        return SampledLoop("sampled", master, h, Phi, Gam, W, K, np.zeros((m, m)))
    AJ = np.block([[Phi, Gam], [np.zeros((m, n + m))]])
    BJ = np.vstack([np.zeros((n, m)), np.eye(m)])
    K, _ = _dare_gain(AJ / rho, BJ / rho, AJ.T @ W @ AJ, BJ.T @ W @ BJ, AJ.T @ W @ BJ)
    return SampledLoop("sampled", master, h, Phi, Gam, W, K[:, :n], K[:, n:])


def continuous_law(A, B, Q, R, K, h: float, master: str) -> SampledLoop:
    """The continuous-time RSS gain K (u = -K x') applied at the sampling instants:
    exactly u_k = -(I + K B)^-1 K A x_k, on the sampled loop of step h."""
    if master not in MASTERS:
        raise ValueError(f"master: {master!r}; one of {list(MASTERS)}")
    Phi, Gam, W = discretise(A, B, Q, R, h)
    m = B.shape[1]
    Kx = np.linalg.solve(np.eye(m) + K @ B, K @ A)
    return SampledLoop("continuous", master, h, Phi, Gam, W, Kx, np.zeros((m, m)))


def make_loop(law: str, A, B, Q, R, K, h: float, master: str, Qx=None) -> SampledLoop:
    return (sampled_design(A, B, Q, R, h, master, Qx) if law == "sampled"
            else continuous_law(A, B, Q, R, K, h, master))


def largest_stable_step(law: str, A, B, Q, R, K, master: str, grid=MAP_GRID_S, Qx=None) -> dict:
    """Spectral radius on the grid and the largest step below which every step is
    stable, refined by bisection between the last stable and the first unstable grid
    point (relative 1e-3).  'stable_on_grid': no unstable point up to the grid's end."""
    rho = [make_loop(law, A, B, Q, R, K, h, master, Qx).spectral_radius for h in grid]
    unstable = [i for i, r in enumerate(rho) if r >= 1.0]
    if not unstable:
        return {"grid_s": list(grid), "spectral_radius": rho, "largest_stable_step_s": float(grid[-1]),
                "stable_on_grid": True}
    first = unstable[0]
    if first == 0:
        return {"grid_s": list(grid), "spectral_radius": rho, "largest_stable_step_s": 0.0, "stable_on_grid": False}
    lo, hi = grid[first - 1], grid[first]
    while hi / lo - 1 > 1e-3:
        mid = np.sqrt(lo * hi)
        if make_loop(law, A, B, Q, R, K, mid, master, Qx).spectral_radius < 1.0:
            lo = mid
        else:
            hi = mid
    return {"grid_s": list(grid), "spectral_radius": rho, "largest_stable_step_s": float(lo), "stable_on_grid": False}


def stability_map(A, B, Q, R, K, grid=MAP_GRID_S, Qx=None) -> dict:
    """{law: {master: largest_stable_step(...)}} for both laws and both orderings."""
    return {law: {master: largest_stable_step(law, A, B, Q, R, K, master, grid, Qx) for master in MASTERS}
            for law in ("sampled", "continuous")}


def simulate(loop: SampledLoop, x0: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(x (steps + 1, nx) at the sampling instants, u (steps, m) held over each step) of
    the sampled loop from x0, the plant's voltages starting at the trim (u_{-1} = 0; under
    Jacobi the first step's input is the controller's initial output, u_0 = 0)."""
    n, m = loop.Gamma.shape
    x = np.empty((steps + 1, n))
    u = np.empty((steps, m))
    x[0] = x0
    applied = np.zeros(m)                 # Jacobi: the voltage decided one step earlier
    for k in range(steps):
        if loop.master == "gauss-seidel":
            u[k] = -loop.K_x @ x[k]
        else:
            u[k] = applied
            applied = -loop.K_x @ x[k] - loop.K_u @ u[k]
        x[k + 1] = loop.Phi @ x[k] + loop.Gamma @ u[k]
    return x, u


def plot_stability_map(smap: dict, design_step: float, path, title: str = "", served: dict | None = None) -> None:
    """Spectral radius against the communication step, both laws, both orderings, PNG;
    served (builder.control.design.served_steps_map): the truth-plant loop as the
    controller FMU designs it at each served step, both timing classes, drawn over it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    styles = {("sampled", "gauss-seidel"): "C0-", ("sampled", "jacobi"): "C0--",
              ("continuous", "gauss-seidel"): "C3-", ("continuous", "jacobi"): "C3--"}
    for law, per in smap.items():
        for master, r in per.items():
            lim = r["largest_stable_step_s"]
            tag = f">= {lim * 1e3:.3g}" if r["stable_on_grid"] else f"{lim * 1e3:.3g}"
            ax.semilogx(np.asarray(r["grid_s"]) * 1e3, r["spectral_radius"], styles[(law, master)],
                        label=f"{law}, {master} (stable up to {tag} ms)")
    if served is not None:
        for master, r in served["spectral_radius"].items():
            ax.semilogx(np.asarray(served["grid_s"]) * 1e3, r, "k-" if master == "gauss-seidel" else "k--", lw=2,
                        label=f"served steps, truth plant + estimator, {master} class (max {max(r):.4f})")
        ax.axvspan(served["grid_s"][0] * 1e3, served["grid_s"][-1] * 1e3, color="0.9", zorder=0)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axvline(design_step * 1e3, color="0.5", ls=":", label=f"design step {design_step * 1e3:g} ms")
    ax.set_xlabel("communication step h [ms]")
    ax.set_ylabel("spectral radius of the sampled closed loop")
    ax.set_ylim(0.0, 2.0)
    ax.set_title(title or "sampled closed loop: stability against the step")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
