"""RSS-LQR cost: simulated closed-loop cost vs the Riccati prediction x0^T S x0.

The closed loop x' = (I + B K)^-1 A x of the reduced default wing is integrated from x0
with an explicit 8th-order Runge-Kutta method (DOP853, rtol 1e-12) together with
J' = x'^T (Q + K^T R K) x' + x^T Qx x (Qx: the case's roll-rate and modal-energy weights,
zero in the paper) over 40 times the slowest closed-loop time constant (the
remaining cost is below e^-80 of the start).  Independent of the Riccati algebra, the
integral must equal x0^T S x0 (paper Eqs 115-119); tolerance 1e-4 relative (the issue's),
far above the integrator's error.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..common import CaseResult
from .rss_poles import design

NAME = "rss_cost"
SUMMARY = "integrated closed-loop cost x'^T (Q + K^T R K) x' vs x0^T S x0"
SOURCE = "LQR optimal cost identity J = x0^T S x0 (paper Eqs 116-120)"
TOLERANCE = 1e-4
_LAST = {}          # fast -> (t, cumulative cost, x0^T S x0) of the last run, for the plot


def run(fast: bool = False) -> CaseResult:
    cfg, red, d = design(fast)
    Acl = d.closed_loop
    W = d.Q + d.K.T @ d.R @ d.K
    n = Acl.shape[0]
    Qx = d.Qx if d.Qx is not None else np.zeros((n, n))
    x0 = np.zeros(n)
    x0[0] = -red.roll_rate                       # start at rest: dP = -P_d
    x0[1:1 + red.n_modes] = 1e-3                 # and a disturbance of every mode
    t_end = 40.0 / np.min(-np.linalg.eigvals(Acl).real)

    def rhs(t, z):
        x = z[:n]
        xd = Acl @ x
        return np.concatenate([xd, [xd @ W @ xd + x @ Qx @ x]])

    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate([x0, [0.0]]), method="DOP853", rtol=1e-12, atol=1e-14)
    _LAST[fast] = (sol.t, sol.y[-1], float(x0 @ d.S @ x0))
    J_sim = float(sol.y[-1, -1])
    J_ric = float(x0 @ d.S @ x0)
    err = abs(J_sim / J_ric - 1)
    return CaseResult(NAME, f"closed-loop cost from x0, simulated vs x0^T S x0, {cfg.name}", J_sim, J_ric,
                      TOLERANCE, "(units of x')^2 s", err <= TOLERANCE,
                      {"relative_error": err, "t_end_s": t_end, "rhs_evaluations": int(sol.nfev)})


def plots(result: CaseResult, out_dir) -> list:
    from ..plots import _plt
    fast = "paper_wing_16" in result.quantity
    if fast not in _LAST:
        run(fast)
    t, J, J_ric = _LAST[fast]
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.plot(t, J, label="integral of x'^T (Q + K^T R K) x' + x^T Qx x dt")
    ax.axhline(J_ric, color="k", ls="--", label="x0^T S x0 (Riccati)")
    ax.set_xscale("symlog", linthresh=1e-2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("cost [(units of x')^2 s]")
    ax.set_title(f"RSS-LQR cost check: relative error {abs(J[-1] / J_ric - 1):.1e}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = f"{out_dir}/rss_cost.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
