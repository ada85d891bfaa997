"""Disk margins of the sensor loop, checked against python-control.

builder.control.margins computes the balanced disk margin of the sampled loop from the
frequency responses of the plant (eigendecomposition) and of the controller (direct
solves), composed in the frequency domain.  The reference is independent: the same loop
built as one discrete state-space system in the time domain (plant with its low-passes,
the controller's recursion and its own V_held path, the timing class's delay), broken at
electrode 1 with electrode 2 closed, and python-control's disk_margins on that SISO
system at the same frequencies.  Run on the plant FMU's 30-mode truth plant (python-control
evaluates the dense state-space at each frequency); the build's figures are on the
largest truth plant (design report, "disk margins").

Check: |alpha / alpha_python-control - 1| <= 1e-6 under both timing classes (the two are
the same numbers computed two ways: round-off of the frequency responses).  Details: the
margins per electrode, at both at once and at the gyro on the largest truth plant, the
MIL-F-9490D targets (6 dB, 45 deg) and whether they are met, and the bound no controller
beats at the design step.
"""

from __future__ import annotations

import numpy as np

from builder.control.design import design_controller, loop_for, robustness
from builder.control.estimator import estimator_gain, plant_system, truth_margins
from builder.control.sampled import zoh

from ..common import CaseResult, wing_model

NAME = "disk_margins"
SUMMARY = "disk margins of the sampled sensor loop, frequency-domain composition vs python-control's disk_margins"
SOURCE = "python-control disk_margins (Seiler, Packard, Gahinet 2020) on the time-domain state space of the loop"
TOLERANCE = 1e-6
TARGET_DB, TARGET_DEG = 6.0, 45.0


def siso_loop(plant, sensors, est, loop, design):
    """(F, G, H) of the discrete loop seen at electrode 1 (electrode 2 closed): input u1
    applied to the plant, output -c1 (the negative-feedback convention L = -c/u)."""
    system = plant_system(plant, sensors, est)
    Phi, Gam = zoh(system.A, system.B, loop.h)
    Ae, Ly, Bh = est.recursion()
    K = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    Ku = loop.K_u
    nx, ne, m = Phi.shape[0], Ae.shape[0], Gam.shape[1]
    C, D = system.C, system.D
    # state s_k = [x_k, x^_{k-1}, c_{k-1}, u_{k-1}] (+ [c delayed] under Jacobi)
    jac = loop.master == "jacobi"
    n = nx + ne + 2 * m + (m if jac else 0)
    ix, ie, ic, iu = slice(0, nx), slice(nx, nx + ne), slice(nx + ne, nx + ne + m), slice(nx + ne + m, nx + ne + 2 * m)
    idl = slice(nx + ne + 2 * m, n)
    # x^_k and c_k as rows on s_k: xh = E s, c = Cc s
    E = np.zeros((ne, n))
    E[:, ix], E[:, ie], E[:, iu] = Ly @ C, Ae, Ly @ D + Bh
    Cc = -K @ E
    Cc[:, ic] -= Ku
    # the plant's applied input: a_k = [u1_k; closed channel 2]
    #   Gauss-Seidel: channel 2 applies c2_k;  Jacobi: channel 2 applies c2_{k-1} (the delayed state)
    F = np.zeros((n, n))
    G = np.zeros((n, 1))
    A_rows = np.zeros((m, n))                          # applied a_k = A_rows s_k + e1 u1
    if jac:
        A_rows[1] = np.eye(n)[idl][1]
    else:
        A_rows[1] = Cc[1]
    e1 = np.zeros((m, 1))
    e1[0, 0] = 1.0
    F[ix] = np.hstack([Phi, np.zeros((nx, n - nx))]) + Gam @ A_rows
    G[ix] = Gam @ e1
    F[ie] = E
    F[ic] = Cc
    F[iu] = A_rows
    G[iu] = e1
    if jac:
        F[idl] = Cc                                    # c_k, applied at the next step
        H = -np.eye(n)[idl][:1]                        # the broken channel's input is c1_{k-1}: L = -z^-1 c1/u1
    else:
        H = -Cc[:1]
    return F, G, H


def run(fast: bool = False) -> CaseResult:
    import control
    cfg, model = wing_model(True) if fast else wing_model(False)
    des = design_controller(cfg, model, ladder=not fast)
    h = cfg.fmu.step_size
    errors, checks = [], {}
    for master in ("gauss-seidel", "jacobi"):
        loop, est = loop_for(cfg, des, h, master)
        ours = truth_margins(des.truth_plant, des.sensors, est, loop, des.reduced)
        f = ours["response"].freq_hz
        S = ours["response"].input_sensitivity()
        a_ours = 1.0 / np.abs(S[:, 0, 0] - 0.5).max()
        F, G, H = siso_loop(des.truth_plant, des.sensors, est, loop, des.reduced)
        L = control.ss(F, G, H, np.zeros((1, 1)), dt=h)
        DM, DGM, DPM = control.disk_margins(L, 2 * np.pi * f, skew=0.0)
        errors.append(abs(a_ours / DM - 1.0))
        checks[master] = {"alpha_ours": float(a_ours), "alpha_python_control": float(DM),
                          "gain_margin_dB_python_control": float(DGM), "phase_margin_deg_python_control": float(DPM)}
    details = {"check_30_mode_plant": checks}
    rob = robustness(cfg, des)
    if rob:
        from builder.control.margins import alpha_for
        target = alpha_for(TARGET_DB, TARGET_DEG)
        details.update({"largest_plant_modes": rob["largest_plant_modes"], "margins": rob["margins"],
                        "bound_alpha_one_electrode": rob["bound_alpha_one_electrode"],
                        "target": {"gain_margin_dB": TARGET_DB, "phase_margin_deg": TARGET_DEG, "alpha": target,
                                   "met": bool(rob["worst_alpha"] >= target)}})
    err = float(max(errors))
    return CaseResult(NAME, f"relative difference of the disk margin alpha at electrode 1, {cfg.name}, both timing "
                      "classes", err, 0.0, TOLERANCE, "-", err <= TOLERANCE, details)
