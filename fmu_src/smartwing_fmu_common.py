"""Runtime shared by the smartwing plant and controller FMUs (standard library + numpy).

Each slave script loads this file from its own resources folder under a module name of
its own (``load_common``), so two smartwing FMUs of different builds in one process never
share a cached copy.

What lives here (the FMI state machine and data handling, no physics):

* TableSlave: a pythonfmu Fmi2Slave whose variables come from ``variables.json`` (the
  builder's one variable table; value reference = position).  Real values live in one
  numpy vector; get/set are vectorised.  Inputs and parameters are validated (finite,
  settable in the current state) before anything is stored, so a rejected call leaves
  the state untouched; doStep checks the state machine and the step size.  pythonfmu
  turns any Python exception into fmi2Fatal, so nothing here raises: a refused doStep
  logs the reason (fmi2Error category) and returns False, which pythonfmu reports as
  fmi2Discard; a refused get/set logs the reason, stores nothing, and makes the next
  doStep return fmi2Discard.  (The native runtime returns fmi2Error from the call itself.)
* expm / zoh: the matrix exponential (scaling and squaring with the [13/13] Pade
  approximant, Higham 2005) and the exact zero-order-hold discretisation of
  x' = A x + B u:  [[Phi, Gamma], [0, I]] = expm([[A, B], [0, 0]] h).
* dare, sampled_lqr, kalman_design, law_gains: the controller's design for the step the
  host uses, computed at its first doStep (the same algorithms as the native
  smartwing_design.c; the builder's scipy design is the reference they are tested against).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real


# ----------------------------------------------------------------------------------
# The 1976 standard atmosphere (the plant's flight inputs; builder/config/atmosphere.py)
# ----------------------------------------------------------------------------------

_ATMOSPHERE = ((0.0, 288.15, -0.0065, 101325.0), (11000.0, 216.65, 0.0, 22632.06), (20000.0, 216.65, 0.001, 5474.889),
               (32000.0, 228.65, 0.0028, 868.0187), (47000.0, 270.65, 0.0, 110.9063),
               (51000.0, 270.65, -0.0028, 66.93887), (71000.0, 214.65, -0.002, 3.956420))


def atmosphere(z: float) -> tuple[float, float]:
    """(density [kg/m^3], speed of sound [m/s]) at geometric altitude z [m], 0 to 86 km: the
    builder's builder.config.atmosphere (the same seven layers), which this runtime may not
    import."""
    g0, R, M0, gamma, r0 = 9.80665, 8.31432, 0.0289644, 1.4, 6356766.0
    H = r0 * z / (r0 + z)
    Hb, Tb, Lb, pb = next(layer for layer in reversed(_ATMOSPHERE) if H >= layer[0])
    T = Tb + Lb * (H - Hb)
    p = pb * math.exp(-g0 * M0 * (H - Hb) / (R * Tb)) if Lb == 0.0 else pb * (Tb / T) ** (g0 * M0 / (R * Lb))
    return p * M0 / (R * T), math.sqrt(gamma * R * T / M0)


# ----------------------------------------------------------------------------------
# Matrix exponential and zero-order hold
# ----------------------------------------------------------------------------------

_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152
# the degrees below 13 (Higham 2005, Table 2.3): m -> (b of [m/m], theta_m)
_PADE_LOW = ((3, (120.0, 60.0, 12.0, 1.0), 1.495585217958292e-2),
             (5, (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0), 2.539398330063230e-1),
             (7, (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0), 9.504178996162932e-1),
             (9, (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0,
                  90.0, 1.0), 2.097847961257068e0))


def _balance(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(D^-1 A D, d): Parlett-Reinsch balancing in radix 2 (exact in floating point).  The
    plant's low-pass states couple to the modes with entries of 1e9 and more beside entries
    of order 1; without it the scaling and squaring works on that norm and loses the small
    entries (the roll angle's integral drifted by 1e-4)."""
    B = A.copy()
    n = B.shape[0]
    d = np.ones(n)
    for _ in range(60):
        done = True
        for i in range(n):
            c = np.abs(B[:, i]).sum() - abs(B[i, i])
            r = np.abs(B[i, :]).sum() - abs(B[i, i])
            if c == 0.0 or r == 0.0:
                continue
            s, f = c + r, 1.0
            while c < r / 2.0:
                f, c = f * 2.0, c * 4.0
            while c >= r * 2.0:
                f, c = f / 2.0, c / 4.0
            if (c + r) / f < 0.95 * s:
                done = False
                d[i] *= f
                B[i, :] /= f
                B[:, i] *= f
        if done:
            break
    return B, d


def expm(A: np.ndarray) -> np.ndarray:
    """e^A by balancing (e^A = D e^(D^-1 A D) D^-1) and Higham's (2005) Alg. 2.3: the [m/m]
    Pade approximant of the lowest m in (3, 5, 7, 9) with |A|_1 <= theta_m, unscaled, else
    scaling and squaring with [13/13] (the native runtime's smw_expm, the same steps)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if not np.all(np.isfinite(A)):
        return np.full(A.shape, np.nan)
    A, d = _balance(A)
    norm = np.abs(A).sum(axis=0).max() if n else 0.0
    for m, c, theta in _PADE_LOW:
        if norm <= theta:
            I = np.eye(n)
            P = [I, A @ A]
            while 2 * len(P) <= m:
                P.append(P[-1] @ P[1])
            U = A @ (sum(c[2 * k + 1] * P[k] for k in range(len(P) - 1, 0, -1)) + c[1] * I)
            V = sum(c[2 * k] * P[k] for k in range(len(P) - 1, 0, -1)) + c[0] * I
            E = np.linalg.solve(V - U, V + U)
            return E * d[:, None] / d[None, :]
    s = max(0, int(math.ceil(math.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    A = A / (2.0 ** s)
    b = _PADE13
    I = np.eye(n)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * I)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * I
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E * d[:, None] / d[None, :]


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) with x(t + h) = Phi x(t) + Gamma u for u held constant over [t, t + h]."""
    n, m = B.shape
    Z = np.zeros((n + m, n + m))
    Z[:n, :n] = A * h
    Z[:n, n:] = B * h
    E = expm(Z)
    return E[:n, :n].copy(), E[:n, n:].copy()


# ----------------------------------------------------------------------------------
# The controller's design for the host's step (native: smartwing_design.c, the same
# algorithms): the exact sampled LQR and the steady Kalman filter at any h
# ----------------------------------------------------------------------------------

def dare(A, B, Q, R, S=None, max_iter=60):
    """X of the discrete Riccati equation X = A'XA - (A'XB + S)(R + B'XB)^-1(B'XA + S') + Q
    by the structure-preserving doubling algorithm (Chu, Fan, Lin 2005) on the equivalent
    equation without cross term (A - B R^-1 S', Q - S R^-1 S'):
        W = I + G_k H_k,  A_k+1 = A_k W^-1 A_k,  G_k+1 = G_k + A_k W^-1 G_k A_k',
        H_k+1 = H_k + A_k' H_k W^-1 A_k,   G_0 = B R^-1 B',  H_k -> X
    (quadratic convergence, the error shrinks as rho(closed loop)^(2^k)).  None if it does
    not converge to a finite X."""
    A, B, Q, R = (np.asarray(M, dtype=float) for M in (A, B, Q, R))
    if S is not None:
        A = A - B @ np.linalg.solve(R, S.T)
        Q = Q - S @ np.linalg.solve(R, S.T)
    H = 0.5 * (Q + Q.T)
    with np.errstate(over="ignore", invalid="ignore"):      # a diverging iterate ends in None below
        return _doubling(A, B, 0.5 * (R + R.T), H, max_iter)


def _converged(H_new, H, r_prev):
    """(converged, r): the step below round-off, or (the convergence quadratic, r_k+1 ~ c r_k^2
    with c = r_k / r_k-1^2 measured) the next step predicted a hundredth of it, which would
    leave H unchanged to the last bit; A and G are then not needed (the native runtime's
    smw_dare, the same test)."""
    scale = max(np.abs(H_new).max(), 1e-300)
    diff = np.abs(H_new - H).max()
    r = diff / scale
    return diff <= 1e-15 * scale or (r <= 1e-9 and r_prev > 0.0 and r ** 3 <= 1e-17 * r_prev ** 2), r


def _h_step(A, H, WA, r_prev):
    """(H_k+1, converged, r) of the step both phases of _doubling take, H_k+1 = H + A' H W^-1 A
    (WA = W^-1 A), symmetrised; None where it is not finite."""
    H_new = H + A.T @ H @ WA
    H_new = 0.5 * (H_new + H_new.T)
    if not np.all(np.isfinite(H_new)):
        return None
    return (H_new, *_converged(H_new, H, r_prev))


def _doubling(A, U, Sinv, H, max_iter):
    """The doubling from G_0 = U Sinv^-1 U' (U = B, Sinv = R).  While G_k has low rank it is
    kept as G_k = U_k Sinv_k^-1 U_k' (U_k: n x r, r = m 2^k) and W^-1 applied by Woodbury:
    with N = Sinv + U'HU (r x r), W^-1 X = X - U N^-1 U'H X, W^-1 U = U N^-1 Sinv, so
        A_k+1 = A (W^-1 A),  H_k+1 = H + A' H (W^-1 A),
        G_k+1 = G_k + (A U) N^-1 (A U)':  U_k+1 = [U, A U], Sinv_k+1 = diag(Sinv, N):
    the n x n factorisation and two n x n solves of a step become r x r ones.  Once 2r > n
    the iteration goes on with G dense (smw_dare, the same steps)."""
    n = A.shape[0]
    r_prev = 0.0
    it = 0
    while it < max_iter and 2 * U.shape[1] <= n:
        HU = H @ U
        N = Sinv + U.T @ HU
        N = 0.5 * (N + N.T)
        try:
            WA = A - U @ np.linalg.solve(N, HU.T @ A)
        except np.linalg.LinAlgError:
            return None
        step = _h_step(A, H, WA, r_prev)
        if step is None:
            return None
        H, done, r = step
        it += 1
        if done:
            return H
        r_prev = r
        r0 = U.shape[1]
        U = np.hstack([U, A @ U])
        Sinv = np.block([[Sinv, np.zeros((r0, r0))], [np.zeros((r0, r0)), N]])
        A = A @ WA
    try:
        G = U @ np.linalg.solve(Sinv, U.T)
    except np.linalg.LinAlgError:
        return None
    G = 0.5 * (G + G.T)
    I = np.eye(n)
    for _ in range(it, max_iter):
        W = I + G @ H
        try:
            WA = np.linalg.solve(W, A)
        except np.linalg.LinAlgError:                       # singular: no stabilising solution
            return None
        step = _h_step(A, H, WA, r_prev)
        if step is None:
            return None
        H, done, r = step
        if done:
            return H
        r_prev = r
        WG = np.linalg.solve(W, G)
        G = G + A @ WG @ A.T
        G = 0.5 * (G + G.T)
        A = A @ WA
    return None


def sampled_cost(A, B, Q, R, h, Qx=None):
    """(Phi, Gamma, W_d) of the paper's cost on x' = A x + B u, plus x' Qx x (the roll-rate and
    modal-energy weights of [control]), integrated exactly over a hold of h (Van Loan 1978;
    builder.control.sampled.discretise)."""
    n, m = B.shape
    k = n + m
    F = np.zeros((k, k))
    F[:n, :n], F[:n, n:] = A, B
    C = np.zeros((k, k))
    C[:n, :n], C[:n, n:], C[n:, n:] = A, B, np.eye(m)
    QR = np.zeros((k, k))
    QR[:n, :n], QR[n:, n:] = Q, R
    Mc = C.T @ QR @ C
    if Qx is not None:
        Mc[:n, :n] += Qx
    Z = np.zeros((2 * k, 2 * k))
    Z[:k, :k], Z[:k, k:], Z[k:, k:] = -F.T * h, Mc * h, F * h
    E = expm(Z)
    E12, E22 = E[:k, k:], E[k:, k:]
    W = E22.T @ E12
    return E22[:n, :n], E22[:n, n:], 0.5 * (W + W.T)


def sampled_lqr(A, B, Q, R, h, timing, Qx=None):
    """(K_x, K_u) of the sampled RSS-LQR for step h and the timing class ("gauss-seidel":
    held from t_k; "jacobi": from t_k+1, the augmented state [x_k; u_k]), as
    builder.control.sampled.sampled_design; None if the Riccati equation fails."""
    Phi, Gam, W = sampled_cost(A, B, Q, R, h, Qx)
    n, m = B.shape
    if timing == "gauss-seidel":
        a, b, q, r, s = Phi, Gam, W[:n, :n], W[n:, n:], W[:n, n:]
    else:
        a = np.zeros((n + m, n + m))
        a[:n, :n], a[:n, n:] = Phi, Gam
        b = np.zeros((n + m, m))
        b[n:] = np.eye(m)
        q, r, s = a.T @ W @ a, b.T @ W @ b, a.T @ W @ b
    X = dare(a, b, q, r, s)
    if X is None:
        return None
    K = np.linalg.solve(r + b.T @ X @ b, b.T @ X @ a + s.T)
    return (K, np.zeros((m, m))) if timing == "gauss-seidel" else (K[:, :n], K[:, n:])


def zoh_process_noise(A, B, Qc, h):
    """(Phi, Gamma, Q_d) of x' = A x + B u + w (w white, intensity Qc) over a hold of h, from
    one Van Loan exponential (the native runtime's kalman_design, the same matrix):
        expm([[-A h, Qc h, 0], [0, A' h, 0], [0, B' h, 0]]) = [[., E12, 0], [0, Phi', 0], [0, Gamma', I]]
    (its lower right block is expm([[A, B], [0, 0]] h)' = [[Phi, Gamma], [0, I]]'), and
    Q_d = int_0^h e^{A s} Qc e^{A' s} ds = Phi E12."""
    n, m = B.shape
    Z = np.zeros((2 * n + m, 2 * n + m))
    Z[:n, :n], Z[:n, n:2 * n], Z[n:2 * n, n:2 * n], Z[2 * n:, n:2 * n] = -A * h, Qc * h, A.T * h, B.T * h
    E = expm(Z)
    Phi = E[n:2 * n, n:2 * n].T.copy()
    Qd = Phi @ E[:n, n:2 * n]
    return Phi, E[2 * n:, n:2 * n].T.copy(), 0.5 * (Qd + Qd.T)


def kalman_design(d, h, drop=0):
    """The estimator at step h from the controller data d (builder.control.estimator):
    Phi, Gamma (exact ZOH), L (steady Kalman gain, on the sensors through M), J (first
    prior: the wing at rest at the sample, covariance P0), J_ahead (the wing at rest one
    step before the sample, Phi P0 Phi': a master that steps the plant first) and S (the
    innovations' predicted covariance C P C' + R); None if the Riccati equation fails.
    drop: the sensors dropped by the fault isolation (bit j: input j + 1): the filter on the
    others (M their selection; the dropped columns of L zero), and S_inv (S^-1 of the active
    sensors, zero rows and columns for the dropped) with S_diag = 1 / (S^-1)_jj (0 dropped)."""
    A, B, C, M = d["est_A"], d["est_B"], d["est_C"], d["est_M"]
    nm = C.shape[0]
    act = np.array([j for j in range(nm) if not (j < 32 and (drop >> j) & 1)], dtype=int)
    if drop:
        M = np.eye(nm)[act]
    Phi, Gam, Qd = zoh_process_noise(A, B, d["est_Qc"], h)
    var = d["sample_noise_density"] ** 2 / (2.0 * h) + d["sample_noise_std"] ** 2
    R = np.diag(np.maximum(var, 1e-12 * max(float(var.max()), 1e-30)))
    Cz, Rz = M @ C, M @ R @ M.T
    P = dare(Phi.T, Cz.T, Qd, 0.5 * (Rz + Rz.T))
    if P is None:
        return None
    Lz = np.linalg.solve(Cz @ P @ Cz.T + Rz, Cz @ P).T
    P0 = d["est_P0"]                # the first prior's covariance (nx, nx)
    J = np.linalg.solve(C @ P0 @ C.T + R, C @ P0).T
    P1 = Phi @ P0 @ Phi.T          # the same wing one step after rest: a sample one step ahead
    J1 = np.linalg.solve(C @ P1 @ C.T + R, C @ P1).T
    S = C @ P @ C.T + R
    S_inv, S_diag = np.zeros((nm, nm)), np.zeros(nm)
    Sa = np.linalg.solve(S[np.ix_(act, act)], np.eye(act.size))
    S_inv[np.ix_(act, act)] = Sa
    S_diag[act] = 1.0 / np.diag(Sa)
    return {"est_Phi": Phi, "est_Gamma": Gam, "est_L": Lz @ M, "est_J": J, "est_J_ahead": J1,
            "innovation_cov": 0.5 * (S + S.T), "S_inv": S_inv, "S_diag": S_diag}


def law_gains(d, K_x, K_u):
    """The port gains of V = T P_cmd - K1 m + K2 V_held + K3 V_prev (+ v0 - K_est x^ with
    an estimator) from the sampled gain (builder.fmi.content.controller_law, estimator_law)."""
    trim = d["trim_per_rate"]
    ne = trim.size
    I = np.eye(ne)
    if int(d["n_est"][0]) > 0:
        g = d["g_trim"]
        K = np.zeros((ne, int(d["n_est"][0])))
        K[:, d["est_place"].astype(int)] = K_x
        T = (I + K_u) @ trim + K_x @ g
        ns = d["K1"].shape[1]
        law = {"T": T, "K1": np.zeros((ne, ns)), "K2": np.zeros((ne, ne)), "K3": -K_u}
        return {**law, **{f"{k}_naive": v for k, v in law.items()}, "K_est": K,
                "v0": -K_x @ g * float(d["P_design"][0])}
    K1 = K_x @ d["design_A_inv"]
    K2 = K1 @ d["design_B"]
    return {"T": (I - K2 + K_u) @ trim, "K1": K1, "K2": K2, "K3": -K_u, "T_naive": trim, "K1_naive": K1,
            "K2_naive": np.zeros((ne, ne)), "K3_naive": -K_u}


# ----------------------------------------------------------------------------------
# Table-driven slave
# ----------------------------------------------------------------------------------

_CAUS = {"input": Fmi2Causality.input, "output": Fmi2Causality.output, "parameter": Fmi2Causality.parameter}
_VARI = {"continuous": Fmi2Variability.continuous, "fixed": Fmi2Variability.fixed,
         "tunable": Fmi2Variability.tunable, "discrete": Fmi2Variability.discrete}
_INIT = {"exact": Fmi2Initial.exact, "calculated": Fmi2Initial.calculated}


def read_table(resources) -> list[dict]:
    return json.loads((Path(resources) / "variables.json").read_text())


class TableSlave(Fmi2Slave):
    """Fmi2Slave with the variables of variables.json (see module docstring).

    Subclasses implement ``reset_state()`` (the hidden state from the parameters),
    ``advance(t, h)`` (one communication step) and ``update_outputs()`` (write the outputs
    into ``self.values``), and list their hidden state in ``hidden_state`` for
    get/setFMUstate."""

    hidden_state: tuple[str, ...] = ()
    MAX_STEP = 10.0     # s; a larger communication step is refused (the model is linear and
                        # exact for any h, but this catches unit mistakes such as ms for s)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        table = read_table(self.resources)
        self.table = table
        self.index = {v["name"]: i for i, v in enumerate(table)}
        self.values = np.array([float(v["start"]) if v["start"] is not None else 0.0 for v in table])
        self.flags = {v["name"]: bool(v["start"]) for v in table
                      if v["type"] == "Boolean" and v["causality"] == "parameter"}
        self.is_real = np.array([v["type"] == "Real" for v in table])
        caus = [v["causality"] for v in table]
        self.settable_running = np.array([c == "input" for c in caus])
        self.settable_init = np.array([c in ("input", "parameter") for c in caus])
        self.output_ix = np.array([i for i, c in enumerate(caus) if c == "output"], dtype=int)
        self.phase = "instantiated"            # -> initialization -> running -> terminated
        self.rejected = ""                     # reason of the last rejected call (cleared by reset)
        self._plans = {}                       # value-reference list -> (index array, error)
        self.time = 0.0
        self.outputs_stale = True
        for i, v in enumerate(table):
            kw = dict(causality=_CAUS[v["causality"]], description=v["description"],
                      variability=_VARI[v["variability"]])
            if v["causality"] in ("parameter", "output"):
                kw["initial"] = _INIT[v["initial"]] if v.get("initial") else None
            if v["type"] == "Real":
                var = Real(v["name"], start=v["start"], getter=(lambda i=i: self._get_one(i)),
                           setter=(lambda x, i=i: self.set_real([i], [x])), **kw)
            elif v["type"] == "Integer":           # outputs only (saturated_steps)
                var = Integer(v["name"], start=v["start"], getter=(lambda i=i: int(self._get_one(i))), **kw)
            else:
                if v["causality"] == "parameter":
                    var = Boolean(v["name"], start=v["start"], getter=(lambda n=v["name"]: self.flags[n]),
                                  setter=(lambda x, n=v["name"]: self._set_flag(n, x)), **kw)
                else:                              # a Boolean output, kept among the values
                    var = Boolean(v["name"], start=v["start"], getter=(lambda i=i: bool(self._get_one(i))), **kw)
            self.register_variable(var, nested=False)

    # -- subclass hooks ---------------------------------------------------------------
    def reset_state(self) -> None:
        raise NotImplementedError

    def advance(self, t: float, h: float) -> str:
        """One step; returns '' or the reason to refuse it (the state must be unchanged)."""
        raise NotImplementedError

    def update_outputs(self) -> None:
        raise NotImplementedError

    # -- errors -----------------------------------------------------------------------
    def fail(self, msg: str) -> None:
        """Reject a get/set call: log it (fmi2Error category) and remember it, so that the
        next fmi2DoStep returns fmi2Error.  pythonfmu maps any Python exception to
        fmi2Fatal, and get/set have no other way to report, so the call itself returns
        with nothing stored."""
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.error)
        self.rejected = msg

    # -- state machine ----------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if not math.isfinite(start_time):
            self.fail(f"fmi2SetupExperiment: startTime = {start_time} is not finite")
            return
        self.time = float(start_time)

    def enter_initialization_mode(self):
        self.phase = "initialization"

    def exit_initialization_mode(self):
        self.reset_state()
        self.outputs_stale = True
        self.phase = "running"

    def do_step(self, current_time: float, step_size: float) -> bool:
        # pythonfmu turns a Python exception into fmi2Fatal; a refused step returns False
        # (fmi2Error) with the reason logged, and leaves the state as it was.
        if self.rejected:
            self.log(f"{self.instance_name}: fmi2DoStep at t = {current_time}: refused because an earlier "
                     f"call was rejected ({self.rejected}); the state is unchanged", Fmi2Status.error)
            self.rejected = ""                 # reported once; the next valid step proceeds
            return False
        if self.phase == "terminated":
            return self._refuse(f"fmi2DoStep at t = {current_time}: the instance is terminated (fmi2Reset and "
                                "initialise it again to go on)")
        if self.phase != "running":
            return self._refuse(f"fmi2DoStep at t = {current_time}: not initialised (call "
                                "fmi2EnterInitializationMode and fmi2ExitInitializationMode first)")
        if not (math.isfinite(step_size) and 0.0 < step_size <= self.MAX_STEP):
            return self._refuse(f"fmi2DoStep at t = {current_time}: communicationStepSize = {step_size} s; a finite "
                                f"step in (0, {self.MAX_STEP:g}] s is required")
        if not math.isfinite(current_time) or abs(current_time - self.time) > 1e-9 * max(1.0, abs(self.time)):
            behind = math.isfinite(current_time) and current_time < self.time
            return self._refuse(f"fmi2DoStep: currentCommunicationPoint = {current_time} s, but this instance is "
                                f"at t = {self.time} s" + self.host_fault(-1 if behind else 1))
        why = self.advance(current_time, step_size)
        if why:
            return self._refuse(f"fmi2DoStep at t = {current_time}: {why}; the state is unchanged")
        self.time = current_time + step_size
        self.outputs_stale = True
        return True

    def host_fault(self, ahead: int) -> str:
        """A doStep refused for the host's timing (ahead: -1 a currentCommunicationPoint behind this
        instance's time, 1 ahead of it): a model with health raises it here (smw_model_host_fault in
        the native runtime) and returns its words for the message; none here."""
        return ""

    def _refuse(self, msg: str) -> bool:
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.error)
        return False

    def terminate(self):
        self.phase = "terminated"

    # -- values -----------------------------------------------------------------------
    def _refresh(self):
        if self.outputs_stale:
            if self.phase == "running":
                self.update_outputs()
            self.outputs_stale = False

    def _get_one(self, i: int) -> float:
        self._refresh()
        return float(self.values[i])

    def _plan(self, vrs, settable):
        """(index array, error message or '') for a list of value references, cached per
        list and per state: the validation of a repeated batched call costs one dict lookup."""
        key = (tuple(vrs), settable is not None and self.phase)
        plan = self._plans.get(key)
        if plan is None:
            idx = np.asarray(key[0], dtype=int)
            err = ""
            if idx.size and (idx.min() < 0 or idx.max() >= self.values.size or not self.is_real[idx].all()):
                err = f"value references {list(vrs)} include one that is not a Real of this FMU"
            elif settable is not None and (self.phase == "terminated" or not settable[idx].all()):
                bad = [self.table[i]["name"] for i in idx if not settable[i]] or ["(terminated)"]
                err = (f"{', '.join(bad)} cannot be set in state {self.phase} (inputs always, parameters "
                       "before initialisation ends)")
            if len(self._plans) > 64:
                self._plans.clear()
            plan = self._plans[key] = (idx, err)
        return plan

    def get_real(self, vrs):
        idx, err = self._plan(vrs, None)
        if err:
            self.fail(f"fmi2GetReal at t = {self.time}: {err}")
            return [float("nan")] * idx.size
        if self.outputs_stale:
            self._refresh()
        return self.values[idx].tolist()

    def set_real(self, vrs, values):
        ok = self.settable_init if self.phase in ("instantiated", "initialization") else self.settable_running
        idx, err = self._plan(vrs, ok)
        if err:
            self.fail(f"fmi2SetReal at t = {self.time}: {err}")
            return
        if not idx.size:
            return
        vals = np.array(values, dtype=float)
        if not np.isfinite(vals).all():
            bad = [self.table[i]["name"] for i, v in zip(idx, vals) if not math.isfinite(v)]
            self.fail(f"fmi2SetReal at t = {self.time}: non-finite value for {', '.join(bad)}; nothing was set")
            return
        self.values[idx] = vals
        self.outputs_stale = True

    def _set_flag(self, name: str, x) -> None:
        if self.phase not in ("instantiated", "initialization"):
            self.fail(f"fmi2SetBoolean: {name} is a fixed parameter; set it before initialisation ends")
            return
        self.flags[name] = bool(x)

    def get_boolean(self, vrs):
        self._refresh()
        return [self.flags[self.table[i]["name"]] if self.table[i]["name"] in self.flags else bool(self.values[i])
                for i in vrs]

    def set_boolean(self, vrs, values):
        for i, x in zip(vrs, values):
            if self.table[i]["type"] != "Boolean" or self.table[i]["causality"] != "parameter":
                self.fail(f"fmi2SetBoolean: value reference {i} is not a settable Boolean")
                return
            self._set_flag(self.table[i]["name"], x)

    def value(self, name: str) -> float:
        return float(self.values[self.index[name]])

    # -- FMU state (pythonfmu saves only registered variables unless told otherwise) ---
    def _get_fmu_state(self):
        state = {"values": self.values.tolist(), "flags": dict(self.flags), "phase": self.phase, "time": self.time}
        for name in self.hidden_state:
            state[name] = np.asarray(getattr(self, name)).tolist()
        return state

    def _set_fmu_state(self, state):
        self.values = np.asarray(state["values"], dtype=float)
        self.flags = dict(state["flags"])
        self.phase = state["phase"]
        self.time = float(state["time"])
        for name in self.hidden_state:
            setattr(self, name, np.asarray(state[name], dtype=float))
        self.outputs_stale = True


def load_data(resources, name: str) -> dict:
    """Arrays of an .npz file in the resources (loaded eagerly, file closed)."""
    with np.load(Path(resources) / name, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}
