"""PVDF bimorph cantilever under 1 V (Tzou & Tseng 1990; Hwang & Park 1993).

Beam 100 mm x 5 mm, two 0.5 mm PVDF layers poled in opposite directions, E = 2 GPa,
nu = 0.29, d31 = d32 = 22 pC/N, 1 V across the outer faces (series wiring: the interface
carries no electrode, its potential is condensed).  Each layer sees |E3| = V/h along its
poling with opposite sign, so the free strains +-d31 V/h bend the pair:

    kappa = 3 d31 V / h^2,   w(x) = 3 d31 V x^2 / (2 h^2),   w_tip = 0.330 um

(h = 1 mm total thickness, x from the clamp).  For d31 = d32 the free strain is
isotropic and an isotropic plate bends spherically with the same kappa (independent of
nu), so the beam formula is also the plate-theory answer away from the root.

Tolerance 2 %: the closed form neglects the clamped root's restraint of the width-wise
strain and curvature (a boundary layer about one width, 5 mm, long, i.e. 5 % of the
span), and the through-thickness potential that the direct effect induces (PVDF:
k31^2 ~ 1 %); both are O(1 %) effects that a 3-D model does include.
"""

from __future__ import annotations

import numpy as np

from builder import config
from builder.fe.structure import build_structure

from ..common import CaseResult, relative_errors

NAME = "bimorph"
SUMMARY = "PVDF bimorph cantilever tip deflection under 1 V vs 3 d31 V L^2 / (2 h^2)"
SOURCE = "Tzou & Tseng (1990), PVDF bimorph beam: w_tip = 3 d31 V L^2 / (2 h^2)"
LENGTH, WIDTH, LAYER, D31, VOLT = 0.100, 0.005, 0.5e-3, 22e-12, 1.0
REFERENCE = 3 * D31 * VOLT * LENGTH**2 / (2 * (2 * LAYER) ** 2)   # 0.330 um
TOLERANCE = 0.02
PASS_MESH = (1, 40, 1)       # chordwise, spanwise, through each layer: a modest mesh


def case_dict(nx: int, ny: int, nz: int, element: str) -> dict:
    return {"case": {"name": "bimorph"},
            "geometry": {"chord": WIDTH, "semi_span": LENGTH, "model": "half"},
            "mesh": {"chordwise": nx, "spanwise": ny, "element": element},
            "layers": [{"name": "lower", "material": "pvdf_benchmark", "thickness": LAYER,
                        "poling": "-z", "divisions": nz},
                       {"name": "upper", "material": "pvdf_benchmark", "thickness": LAYER,
                        "poling": "+z", "divisions": nz}],
            "electrodes": [{"name": "ground", "surface": "bottom", "grounded": True},
                           {"name": "drive", "surface": "top"}]}


def tip_deflection(nx: int, ny: int, nz: int, element: str) -> float:
    """Mean w [m] over the tip section under 1 V."""
    model = build_structure(config.from_dict(case_dict(nx, ny, nz, element)))
    U = model.nodal(model.static_displacement([VOLT]))
    tip = np.isclose(model.mesh.nodes[:, 1], LENGTH)
    return float(U[tip, 2].mean())


def run(fast: bool = False) -> CaseResult:
    value = tip_deflection(*PASS_MESH, "incompatible")
    meshes = [(1, 5, 1), (1, 10, 1), (1, 20, 1)] + ([] if fast else [(1, 40, 1), (1, 80, 1), (1, 40, 2)])
    convergence = []
    for element in ("trilinear", "incompatible"):
        for mesh in meshes:
            w = tip_deflection(*mesh, element)
            convergence.append({"element": element, "mesh": list(mesh), "tip_m": w,
                                "error": w / REFERENCE - 1.0})
    err = float(relative_errors(value, REFERENCE)[0])
    return CaseResult(NAME, f"tip deflection, incompatible brick, mesh {PASS_MESH}", value, REFERENCE,
                      TOLERANCE, "m", err <= TOLERANCE,
                      {"relative_error": err, "convergence": convergence})


def plots(result: CaseResult, out_dir) -> list:
    from ..plots import convergence
    return [convergence(result.details, f"{out_dir}/bimorph_convergence.png",
                        "PVDF bimorph: tip deflection vs Tzou & Tseng", "|w_tip / reference - 1|")]
