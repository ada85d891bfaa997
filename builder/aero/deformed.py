"""The structure re-assembled in its twisted shape (paper Section IV, ERRATA 6, 14).

The static twist at the trim voltage, q_tw = u* K_tw^-1 B_V p (Eq 79 with the roll
pattern p), moves the nodes to X_d = X + q_tw (Eq 75).  All matrices are assembled again
on X_d: M_d, K_d and K_qphi_d (Eqs 82, 84, 86-88, the same bricks on the deformed
Jacobian J_d of Eq 89) and the piston-theory K_Ad, C_Ad on the deformed upper faces
(Eqs 83, 85 with [B_a], ERRATA 6; face Jacobian J_ad of Eq 90).  The operating point is
therefore fixed when the model is built (ERRATA 14); q_tw is linear in u*, and u* = 0
gives back the undeformed matrices exactly.
"""

from __future__ import annotations

import numpy as np

from .piston import AeroMatrices, aero_matrices
from ..config import WingConfig
from .roll import RollModel
from ..fe.structure import StructuralModel, build_structure


def twist_displacement(model: StructuralModel, roll: RollModel, voltage: float) -> np.ndarray:
    """(n_nodes, 3) static twist q_tw [m] at roll voltage amplitude u_r = voltage [V]."""
    return model.nodal(voltage * roll.twist_per_volt_dofs)


def deformed_structure(cfg: WingConfig, model: StructuralModel, roll: RollModel,
                       voltage: float | None = None) -> tuple[StructuralModel, AeroMatrices, np.ndarray]:
    """(structure on X_d, its aero matrices, q_tw) at u_r = voltage (default: the trim voltage)."""
    u = roll.trim_voltage if voltage is None else float(voltage)
    q_tw = twist_displacement(model, roll, u)
    deformed = build_structure(cfg, nodes=model.mesh.nodes + q_tw)
    return deformed, aero_matrices(deformed, cfg.flight, cfg.aero), q_tw
