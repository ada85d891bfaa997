"""Piezo-induced twist of a +-45 deg drawn-PVDF bilayer cantilever (classical laminate theory).

Wiring (the default wing's): layers of thickness t poled in opposite directions (lower
-z, upper +z), the interface electrode at V, the outer faces grounded.  Then both layers
see the field V/t along their own poling axis and, in material axes, the free strains
eps1 = d31 V/t, eps2 = d32 V/t.  Rotated by the skew angle theta (1-axis at theta from
x towards y) the free shear strain is gamma_xy = (eps1 - eps2) sin(2 theta):

    upper (+theta): +Lambda,   lower (-theta): -Lambda,   Lambda = (d31 - d32) (V/t) sin(2 theta)

The normal free strains are equal in both layers (pure extension).  An antisymmetric
free strain +-Lambda in two equal isotropic layers gives, from M = int Q66 Lambda(z) z dz
= Q66 Lambda t^2 and D66 = Q66 (2t)^3 / 12,

    kappa_xy = M / D66 = 3 Lambda / (2 t) = 3 (d31 - d32) E3 sin(2 theta) / (2 t),  E3 = V/t,

with gamma_xy(z) = gamma0 + z kappa_xy and kappa_xy = -2 w,xy.  The section twist
alpha = -w,x (nose-up positive, x in the flow direction) therefore grows along the span at

    d(alpha)/dy = -w,xy = kappa_xy / 2  > 0 for V > 0,

which is the sign this wiring predicts.  The clamped root forbids the twist's w,y = x
kappa/2 there, a boundary layer about one chord long, so the rate is measured by a
least-squares fit of alpha(y) over 0.4 l <= y <= 0.9 l (away from root and free tip).
Tolerance 3 %: CLT neglects the free-edge boundary layers of the twisting moment (width
about one thickness per edge, 1 % of the chord each) and the induced through-thickness
potential (k31^2 ~ 1 %).
"""

from __future__ import annotations

import math

import numpy as np

from builder import config
from builder.fe.structure import build_structure

from ..common import CaseResult, relative_errors, twist_along_span

NAME = "twist"
SUMMARY = "twist rate of a +-45 deg drawn-PVDF bilayer cantilever vs classical laminate theory"
SOURCE = "classical laminate theory of the +-45 deg PVDF bilayer: d(alpha)/dy = kappa_xy / 2"
CHORD, SEMI_SPAN, LAYER, THETA_DEG, VOLT = 0.10, 0.30, 0.5e-3, 45.0, 100.0
D31, D32 = 23e-12, 3e-12          # pvdf_drawn of the material library
KAPPA_XY = 3 * (D31 - D32) * (VOLT / LAYER) * math.sin(math.radians(2 * THETA_DEG)) / (2 * LAYER)
REFERENCE = KAPPA_XY / 2          # d(alpha)/dy [rad/m]
TOLERANCE = 0.03
FIT_RANGE = (0.4, 0.9)
PASS_MESH = (8, 24, 1)
FAST_MESH = (6, 18, 1)


def case_dict(nx: int, ny: int, nz: int, element: str) -> dict:
    return {"case": {"name": "twist"},
            "geometry": {"chord": CHORD, "semi_span": SEMI_SPAN, "model": "half"},
            "mesh": {"chordwise": nx, "spanwise": ny, "element": element},
            "layers": [{"name": "lower", "material": "pvdf_drawn", "thickness": LAYER,
                        "skew_deg": -THETA_DEG, "poling": "-z", "divisions": nz},
                       {"name": "upper", "material": "pvdf_drawn", "thickness": LAYER,
                        "skew_deg": THETA_DEG, "poling": "+z", "divisions": nz}],
            "electrodes": [{"name": "ground_lower", "surface": "bottom", "grounded": True},
                           {"name": "ground_upper", "surface": "top", "grounded": True},
                           {"name": "twist", "surface": "interface:1", "side": "right"}]}


def twist_rate(nx: int, ny: int, nz: int, element: str) -> tuple[float, float]:
    """(d(alpha)/dy [rad/m] fitted over FIT_RANGE, tip twist [rad]) under VOLT."""
    model = build_structure(config.from_dict(case_dict(nx, ny, nz, element)))
    U = model.nodal(model.static_displacement([VOLT]))
    y, alpha = twist_along_span(model.mesh.nodes, U)
    sel = (y >= FIT_RANGE[0] * SEMI_SPAN - 1e-12) & (y <= FIT_RANGE[1] * SEMI_SPAN + 1e-12)
    return float(np.polyfit(y[sel], alpha[sel], 1)[0]), float(alpha[-1])


def run(fast: bool = False) -> CaseResult:
    mesh = FAST_MESH if fast else PASS_MESH
    value, tip = twist_rate(*mesh, "incompatible")
    meshes = [(2, 6, 1), (4, 12, 1)] + ([] if fast else [(8, 24, 1), (12, 36, 1)])
    convergence = []
    for element in ("trilinear", "incompatible"):
        for m in [(1, 4, 1)] + meshes:   # (1, 4, 1): the paper's per-half mesh
            rate, tip_m = twist_rate(*m, element)
            convergence.append({"element": element, "mesh": list(m), "rate_rad_per_m": rate,
                                "tip_twist_rad": tip_m, "error": rate / REFERENCE - 1.0})
    err = float(relative_errors(value, REFERENCE)[0])
    # value > 0 is the sign the wiring predicts; a wrong sign fails even if |value| matches.
    passed = value > 0 and err <= TOLERANCE
    return CaseResult(NAME, f"d(alpha)/dy at {VOLT:g} V over y/l in {list(FIT_RANGE)}, "
                      f"incompatible brick, mesh {mesh}", value, REFERENCE, TOLERANCE, "rad/m", passed,
                      {"relative_error": err, "tip_twist_rad": tip, "convergence": convergence})
