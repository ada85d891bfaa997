"""Reciprocal state-space (RSS) LQR with state-derivative feedback (paper Section VI,
ERRATA 10-11).

For x' = A x + B u with A invertible, the RSS form is x = G x' + H u with G = A^-1,
H = -A^-1 B (Eqs 104-107).  Minimising J = int (x'^T Q x' + u^T R u) dt under u = -K x'
gives the Riccati equation and gain (Eqs 119-120, sign of Eq 118 corrected, ERRATA 11)

    S G + G^T S - S H R^-1 H^T S + Q = 0,     K = R^-1 H^T S,     u = -K x'

and the closed loop x' = (I + B K)^-1 A x, whose eigenvalues are 1 / eig(G - H K); the
cost from x(0) = x0 is J = x0^T S x0.  The roll angle is a pure integrator, so A_r of
Eq 121 is singular (ERRATA 10); the plant used here regulates dP = P - P_d about the trim
voltage u* = a P_d / b with dP' = -a dP + b . dV (invertible), and feeds back the roll
acceleration dP'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from ..errors import ModelError

SYM_RTOL = 1e-9
"""Weights asymmetric by less than this (relative) are symmetrised; more is an error."""


def _weight(W, name: str, n: int, definite: bool) -> np.ndarray:
    W = np.atleast_2d(np.asarray(W, dtype=float))
    if W.shape != (n, n):
        raise ValueError(f"{name}: shape {W.shape} given, ({n}, {n}) required")
    if not np.all(np.isfinite(W)):
        raise ValueError(f"{name}: non-finite entries")
    asym = np.abs(W - W.T).max() / max(np.abs(W).max(), 1e-300)
    if asym > SYM_RTOL:
        raise ValueError(f"{name}: not symmetric (max |W - W^T| / max |W| = {asym:.2e} > {SYM_RTOL:g})")
    W = 0.5 * (W + W.T)
    ev = np.linalg.eigvalsh(W)
    tol = 1e-12 * max(abs(ev).max(), 1e-300)
    if definite and ev.min() <= tol:
        raise ValueError(f"{name}: must be positive definite (smallest eigenvalue {ev.min():.3e})")
    if not definite and ev.min() < -tol:
        raise ValueError(f"{name}: must be positive semidefinite (smallest eigenvalue {ev.min():.3e})")
    return W


@dataclass(frozen=True)
class RSSDesign:
    """An RSS-LQR design.  A (n, n), B (n, m): plant; G, H: its RSS form; Q (n, n), R (m, m):
    weights on x' and u; S (n, n): Riccati solution; K (m, n): gain, u = -K x';
    Qx (n, n): the weight on x added to the paper's cost (zeros: the paper's)."""

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    K: np.ndarray
    Qx: np.ndarray | None = None

    @property
    def closed_loop(self) -> np.ndarray:
        """x' = A_cl x, A_cl = (I + B K)^-1 A."""
        return np.linalg.solve(np.eye(self.A.shape[0]) + self.B @ self.K, self.A)

    def poles(self) -> tuple[np.ndarray, np.ndarray]:
        """(open-loop, closed-loop) eigenvalues [1/s]."""
        return np.linalg.eigvals(self.A), np.linalg.eigvals(self.closed_loop)


def rss_lqr(A, B, Q, R, Qx=None) -> RSSDesign:
    """Solve the RSS LQR problem (module docstring); errors name what is wrong.  Qx: a
    weight on the state x added to the cost ([control] roll_rate_weight and
    modal_energy_weight, not in the paper).  In the RSS form x = G x' + H u it is a weight on
    [x'; u] with a cross term: Q + G^T Qx G on x', R + H^T Qx H on u, N = G^T Qx H, and

        S G + G^T S - (S H + N)(R + H^T Qx H)^-1 (H^T S + N^T) + Q + G^T Qx G = 0,
        K = (R + H^T Qx H)^-1 (H^T S + N^T),   u = -K x',

    the h -> 0 limit of the sampled law with the same cost (builder.control.sampled)."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: shape {A.shape} given, square required")
    n = A.shape[0]
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B: shape {B.shape} given, ({n}, m) required")
    m = B.shape[1]
    Q = _weight(Q, "Q", n, definite=False)
    R = _weight(R, "R", m, definite=True)
    cond = np.linalg.cond(A)
    if not np.isfinite(cond) or cond > 1e14:
        raise ModelError(f"A is singular (condition number {cond:.3e}): the RSS form needs A^-1 "
                         "(a pure integrator such as the roll angle must be left out, ERRATA 10)")
    G = np.linalg.inv(A)
    H = -G @ B
    Qx = np.zeros((n, n)) if Qx is None else _weight(Qx, "Qx", n, definite=False)
    Qt = 0.5 * (Q + G.T @ Qx @ G + (Q + G.T @ Qx @ G).T)
    Rt = 0.5 * (R + H.T @ Qx @ H + (R + H.T @ Qx @ H).T)
    N = G.T @ Qx @ H
    try:
        S = la.solve_continuous_are(G, H, Qt, Rt, s=N)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(f"RSS Riccati equation has no stabilising solution: (G, H) is not stabilisable "
                         f"or (G, Q) has unobservable modes on the imaginary axis ({exc})") from None
    S = 0.5 * (S + S.T)
    K = np.linalg.solve(Rt, H.T @ S + N.T)
    return RSSDesign(A, B, G, H, Q, R, S, K, Qx)
