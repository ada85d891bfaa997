"""Free vibration of an isotropic square cantilever plate (Leissa 1969, NASA SP-160,
Table 4.30; also Leissa 1973, J. Sound Vib. 31:257).

Non-dimensional frequencies Omega = omega a^2 sqrt(rho h / D), D = E h^3 / (12 (1 - nu^2)),
nu = 0.3, one edge clamped: 3.471, 8.507, 21.29, 27.20, 30.96.

The plate is modelled with the bricks (one through the thickness), a/h = 100 so that
transverse shear and rotary inertia change Omega by < 0.1 %, far below the 2 %
tolerance, which covers the reference values' own accuracy (Ritz solutions, about 0.5 %)
and the discretisation of a 'converged' mesh.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from builder import config
from builder.fe.structure import build_structure

from ..common import CaseResult, passive_material, relative_errors

NAME = "cantilever_plate"
SUMMARY = "first five frequencies of a square cantilever plate vs Leissa"
SOURCE = "Leissa (1969), Vibration of Plates (NASA SP-160): square cantilever plate, nu = 0.3"
REFERENCE = [3.471, 8.507, 21.29, 27.20, 30.96]
TOLERANCE = 0.02
A, H, E, NU, RHO = 1.0, 0.01, 70e9, 0.3, 2700.0
PASS_MESH = (24, 24, 1)
FAST_MESH = (20, 20, 1)
PAPER_MESH = (1, 4, 2)   # the paper's wing mesh: 1 chordwise x 4 spanwise x 2 layers


def omegas(nx: int, ny: int, nz: int, element: str, n: int = 5) -> np.ndarray:
    d = {"case": {"name": "cantilever_plate"},
         "geometry": {"chord": A, "semi_span": A, "model": "half"},
         "mesh": {"chordwise": nx, "spanwise": ny, "element": element},
         "layers": [{"name": "plate", "material": "plate_iso", "thickness": H, "divisions": nz}],
         "materials": {"plate_iso": passive_material(E, NU, RHO)}}
    model = build_structure(config.from_dict(d))
    k = min(n, model.n_free - 2)
    lam = spla.eigsh(model.stiffness.tocsc(), k, model.mass.tocsc(), sigma=0.0, which="LM",
                     return_eigenvectors=False)
    D = E * H**3 / (12 * (1 - NU**2))
    om = np.sort(np.sqrt(np.abs(lam))) * A**2 * np.sqrt(RHO * H / D)
    return np.pad(om, (0, n - om.size), constant_values=np.nan)


def run(fast: bool = False) -> CaseResult:
    mesh = FAST_MESH if fast else PASS_MESH
    value = omegas(*mesh, "incompatible")
    conv_meshes = [(4, 4, 1), (8, 8, 1), (16, 16, 1)] + ([] if fast else [(24, 24, 1)])
    convergence = []
    for element in ("trilinear", "incompatible"):
        for m in [PAPER_MESH] + conv_meshes:
            om = omegas(*m, element)
            convergence.append({"element": element, "mesh": list(m), "omega": om.tolist(),
                                "error": (om / np.asarray(REFERENCE) - 1.0).tolist()})
    err = relative_errors(value, REFERENCE)
    return CaseResult(NAME, f"Omega_1..5, incompatible brick, mesh {mesh}", value.tolist(), REFERENCE,
                      TOLERANCE, "-", bool(np.all(err <= TOLERANCE)),
                      {"relative_error": err.tolist(), "convergence": convergence})


def plots(result: CaseResult, out_dir) -> list:
    from ..plots import convergence
    return [convergence(result.details, f"{out_dir}/cantilever_plate_convergence.png",
                        "Cantilever square plate: Omega_1..5 vs Leissa", "max |Omega / Leissa - 1|")]
