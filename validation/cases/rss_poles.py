"""RSS-LQR on the reduced default wing: closed-loop poles two ways, and stability.

Check: eig((I + B K)^-1 A) (the closed loop x' = A x - B K x') equals 1 / eig(G - H K)
(the closed loop in the RSS form x = (G - H K) x', paper Eq 108) to 1e-8 relative, and all
lie in the open left half plane while the open loop is unstable (the flutter pair).
Two independent eigen-solves of different matrices; 1e-8 covers their round-off at the
closed loop's condition number.  Weights: the case file's [control] table (defaults
Q = I, R = 1e-2 I V^-2).
"""

from __future__ import annotations

import numpy as np

from ..common import CaseResult, wing_design

NAME = "rss_poles"
SUMMARY = "RSS closed-loop poles: eig((I+BK)^-1 A) = 1/eig(G-HK), all stable; open loop unstable"
SOURCE = "identity of the RSS closed loop: eig((I+BK)^-1 A) = 1/eig(G-HK) (paper Eq 108)"
TOLERANCE = 1e-8


def design(fast: bool):
    """(cfg, ReducedModel, RSSDesign) of the case's wing."""
    cfg, _, d = wing_design(fast)
    return cfg, d.reduced, d.rss


def run(fast: bool = False) -> CaseResult:
    cfg, red, d = design(fast)
    ol, cl = d.poles()
    recip = 1.0 / np.linalg.eigvals(d.G - d.H @ d.K)
    cl_s, rc_s = np.sort_complex(cl), np.sort_complex(recip)
    err = float(np.max(np.abs(cl_s - rc_s) / np.abs(cl_s)))
    passed = err <= TOLERANCE and cl.real.max() < 0
    return CaseResult(NAME, f"max relative difference eig((I+BK)^-1 A) vs 1/eig(G-HK), {cfg.name}", err, 0.0,
                      TOLERANCE, "-", passed,
                      {"open_loop_max_real": float(ol.real.max()), "closed_loop_max_real": float(cl.real.max()),
                       "open_loop_unstable": bool(ol.real.max() > 0)})
