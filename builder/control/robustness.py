"""The nominal controller on a perturbed plant: the closed-loop algebra of the robustness
studies (builder.study, mode "robustness").  With [control] feedback = "sensors" (the
default) the study also closes the controller FMU's own sensor loop (its Kalman filter
and sampled law at [fmu] step_size, both timing classes) around each perturbed wing's truth
plant with the sensors' low-passes (sensor_loop_controller, sensor_loop_spectral_radius);
the paper's state-derivative loops below stay beside it.

The controller measures the plant's motion through its modal filter
chi_nom = L_nom^T M_nom q, so a perturbed plant q = T_p chi_p is seen as chi_nom = W chi_p,
W = L_nom^T M_nom T_p (W = I for the nominal plant).  With the measured derivative
m = C_W x_p', C_W = diag(1, W, W), the continuous law u = -K m closes to

    x_p' = (A_p - B_p (I + K C_W B_p)^-1 K C_W A_p) x_p,

and the sampled law of builder.control.sampled (u_k = -K_x x^_k - K_u u_k-1 with the
controller's reconstruction x^_k = G (m_k - B u_held)) closes on the exact ZOH
(Phi_p, Gamma_p) of the plant (closed_loop_sampled).
"""

from __future__ import annotations

import hashlib

import numpy as np

from ..config import WingConfig


def nominal_controller(cfg: WingConfig) -> dict:
    """What a worker needs of the nominal design (plain arrays): the continuous gain K,
    the sampled law (K_x, K_u, h, master), the nominal (A, B) of its reconstruction, and
    M_nom L_nom (nf, n) of its modal filter; plus its hash and closed-loop figures."""
    from ..aero.aeroelastic import build_aeroelastic
    from ..control.design import design_controller
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model, truth=False)
    red, rss, loop = des.reduced, des.rss, des.loop
    filt = np.asarray(model.mass @ red.left)
    nom = {"K": rss.K, "K_x": loop.K_x, "K_u": loop.K_u, "h": loop.h, "master": loop.master, "A": rss.A,
           "B": rss.B, "filter": filt, "n_modes": red.n_modes, "n_free": model.n_free,
           "closed_loop_max_real_per_s": float(np.linalg.eigvals(rss.closed_loop).real.max()),
           "sampled_spectral_radius": loop.spectral_radius}
    nom["sensor_loop"] = sensor_loop_controller(cfg, model) if cfg.control.feedback == "sensors" else None
    digest = hashlib.sha256()
    for k in ("K", "K_x", "K_u", "A", "B", "filter"):
        digest.update(np.ascontiguousarray(nom[k]).tobytes())
    for per in (nom["sensor_loop"] or {}).values():
        for k in ("Ae", "Ly", "Bh", "Kc", "K_u"):
            digest.update(np.ascontiguousarray(per[k]).tobytes())
    digest.update(f"{loop.h}{loop.master}".encode())
    nom["hash"] = digest.hexdigest()
    return nom


def sensor_loop_controller(cfg: WingConfig, model) -> dict:
    """The nominal controller FMU as it runs at [fmu] step_size (its Kalman filter on the
    sensors and its sampled law, designed for each timing class), as plain arrays for the
    workers: {class: {Ae, Ly, Bh, Kc, K_u, h}} of the recursion x^_k = Ae x^_{k-1} +
    Ly y_k + Bh u_{k-1}, c_k = -Kc x^_k - K_u c_{k-1} (builder.control.estimator)."""
    from ..config import MASTERS
    from ..control.design import design_controller, loop_for
    from ..control.estimator import estimator_gain
    des = design_controller(cfg, model)
    out = {}
    for m in MASTERS:
        loop, est = loop_for(cfg, des, cfg.fmu.step_size, m)
        Ae, Ly, Bh = est.recursion()
        out[m] = {"Ae": Ae, "Ly": Ly, "Bh": Bh, "Kc": estimator_gain(loop, des.reduced.n_modes, est.n_modes,
                                                                     est.n_states),
                  "K_u": loop.K_u, "h": loop.h}
    return out


def sensor_loop_spectral_radius(cfg: WingConfig, model, nom: dict) -> dict:
    """{class: spectral radius} of the nominal controller FMU (sensor_loop_controller) on the
    perturbed wing: its own truth plant ([fmu] plant_modes, default every mode below 200 Hz)
    with the sensors' low-passes, the controller not redesigned."""
    from ..control.design import truth_and_design
    from ..control.estimator import sensor_loop_matrix
    from ..control.sensors import sensor_model, sensor_system
    plant, _, _ = truth_and_design(cfg, model)
    system = sensor_system(plant, sensor_model(cfg, model))
    return {m: float(np.abs(np.linalg.eigvals(sensor_loop_matrix(system, c["Ae"], c["Ly"], c["Bh"], c["Kc"], c["K_u"],
                                                                 c["h"], m))).max())
            for m, c in nom["sensor_loop"].items()}


def measurement_map(W: np.ndarray) -> np.ndarray:
    """C_W = diag(1, W, W): the controller's x' = [dP', chi_nom', chi_nom''] of a plant
    x_p' = [dP', chi_p', chi_p'']."""
    n, n_p = W.shape
    C = np.zeros((1 + 2 * n, 1 + 2 * n_p))
    C[0, 0] = 1.0
    C[1:1 + n, 1:1 + n_p] = W
    C[1 + n:, 1 + n_p:] = W
    return C


def closed_loop_continuous(K, A_p, B_p, C_W) -> np.ndarray:
    """x_p' = A_cl x_p of u = -K C_W x_p' (module docstring)."""
    m = B_p.shape[1]
    return A_p - B_p @ np.linalg.solve(np.eye(m) + K @ C_W @ B_p, K @ C_W @ A_p)


def closed_loop_sampled(nom: dict, A_p, B_p, C_W) -> np.ndarray:
    """The nominal sampled law on the plant (A_p, B_p) seen through C_W, on the exact ZOH
    of step h.  The controller reconstructs x^_k = G (m_k - B u_held), m_k = C_W (A_p x_k
    + B_p u_held), and computes c_k = -K_x x^_k - K_u c_k-1 = -E x_k - F u_held - K_u c_k-1,
    E = K_x G C_W A_p, F = K_x G (C_W B_p - B).  Gauss-Seidel applies c_k over step k
    (u_held = c_k-1; state [x_k, c_k-1]); Jacobi over step k + 1 (u_held = c_k-2; state
    [x_k, c_k-1, c_k-2]).  For the nominal plant (C_W = I) these are the loops of
    builder.control.sampled.SampledLoop.closed_loop_under (Jacobi with one more zero eigenvalue)."""
    from ..control.sampled import zoh
    nx, m = A_p.shape[0], B_p.shape[1]
    Phi, Gam = zoh(A_p, B_p, nom["h"])
    G = np.linalg.inv(nom["A"])
    E = nom["K_x"] @ G @ C_W @ A_p
    F = nom["K_x"] @ G @ (C_W @ B_p - nom["B"])
    Ku = nom["K_u"]
    if nom["master"] == "gauss-seidel":
        return np.block([[Phi - Gam @ E, -Gam @ (F + Ku)], [-E, -(F + Ku)]])
    Z = np.zeros((m, m))
    return np.block([[Phi, Gam, np.zeros((nx, m))], [-E, -Ku, -F], [np.zeros((m, nx)), np.eye(m), Z]])
