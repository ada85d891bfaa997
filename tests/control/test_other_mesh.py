"""The default controller on the same wing built from other meshes (issue "A controller that
holds on a wing that is not its twin", target c): another FE model, its own modes, its own
sensor rows, not the design's modes moved.

The 8 x 24 mesh (768 bricks per half; its flutter dynamic pressure 11 % above the converged
value, docs/model.md) is the coarsest shipped mesh and the plant of tests/fmi/test_health.py's
other wing; 12 x 36 is target c's coarser mesh.  Each is checked by the eigenvalues of the
sampled closed loop (builder.control.estimator.truth_stability: the controller FMU's design at
h around the mesh's truth plant), which a co-simulated run of a few seconds cannot replace: the
design of 40.2 km before this test held the 8 x 24 plant to 0.5 % for 10 s of co-simulation
and was unstable on it (spectral radius 1.00014 Gauss-Seidel, 1.00042 Jacobi at 1 ms: health 2
after 14 s, the roll 12 % off at 30 s, Jacobi).

The radius must be below 1 by more than its own error: the truth plants' eigenvalues are
those of a 30-mode reduction of each mesh, their round-off about 1e-12 of |z| (a dense
eigen-solve of a 100-state matrix of norm ~1); the margin asked (1 - 1e-6) is six orders above
it and still below any decay one could call held (1e-6 at 1 ms is 1e-3 1/s).
"""

from __future__ import annotations

import numpy as np
import pytest

from validation.common import other_mesh_wing, wing_design

MESHES = ((8, 24), (12, 36))
STEPS_S = (0.5e-3, 1e-3, 2e-3, 5e-3)
MASTERS = ("gauss-seidel", "jacobi")
HELD = 1.0 - 1e-6


@pytest.fixture(scope="module", params=MESHES, ids=lambda m: f"{m[0]}x{m[1]}")
def other_mesh(request):
    """(cfg, design, the mesh's truth plant, its SensorModel)."""
    cfg, _, des = wing_design(False)
    _, plant, sm = other_mesh_wing(cfg, *request.param)
    return cfg, des, plant, sm


@pytest.mark.parametrize("h", STEPS_S, ids=lambda h: f"{h * 1e3:g}ms")
def test_the_default_controller_holds_the_wing_of_another_mesh(other_mesh, h):
    from builder.control.design import loop_for
    from builder.control.estimator import truth_stability
    cfg, des, plant, sm = other_mesh
    rho = {}
    for master in MASTERS:
        loop, est = loop_for(cfg, des, h, master)
        rho[master] = truth_stability(plant, sm, est, loop, des.reduced)["spectral_radius"]
    assert max(rho.values()) < HELD, rho


def test_the_other_mesh_is_another_model(other_mesh):
    """What makes the check above a test of another FE model and not of the family's scaled
    wing: the mesh moves the first ten modes by different factors (measured: -0.75 % to
    +5.7 % on 8 x 24, -0.14 % to +0.93 % on 12 x 36), where the family's stiffness and mass
    scalings move every mode by one factor (spread 0)."""
    _, des, plant, _ = other_mesh
    ratio = plant.frequencies_hz[:10] / des.truth_plant.frequencies_hz[:10]
    assert np.ptp(ratio) > 5e-3, ratio
