"""The aeroelastic wing model that the reduction step consumes.

    M_d q'' + (C_Ad + C_s) q' + (K_d + K_Ad) q = B_Vd V   (paper Eq 91, our sign of B_V;
                                                           C_s = beta K_d optional structural damping)
    dP/dt = -a P + b u_r                                  (roll, Section III corrected)

built at the operating point of the trim voltage u* (the deformed structure, Section IV).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .piston import AeroMatrices, aero_matrices
from ..config import FlightCondition, WingConfig
from .deformed import deformed_structure
from .roll import RollModel, roll_model
from ..fe.structure import StructuralModel, build_structure


@dataclass(frozen=True)
class AeroelasticModel:
    """Matrices of the deformed (trimmed) wing in its free displacement DOF, plus roll.

    mass, stiffness           : (nf, nf) CSR M_d [kg], K_d [N/m] (electromechanically condensed)
    stiffness_aero            : (nf, nf) CSR K_Ad [N/m], nonsymmetric
    damping_aero              : (nf, nf) CSR C_Ad [N s/m]
    damping_structural        : (nf, nf) CSR C_s = beta K_d [N s/m] (cfg.damping; zero by default)
    voltage_input             : (nf, ne) B_Vd [N/V], column order electrode_names
    electrode_names           : input electrodes
    roll                      : RollModel (a, b, u*, inertia, twist per volt, ...)
    twist_displacement        : (n_nodes, 3) q_tw at the trim voltage [m]
    flight                    : FlightCondition;  lam, g : piston-theory coefficients
    structure, structure_undeformed : the StructuralModels on X_d and on X
    aero_undeformed           : AeroMatrices on X
    """

    mass: sp.csr_matrix
    stiffness: sp.csr_matrix
    stiffness_aero: sp.csr_matrix
    damping_aero: sp.csr_matrix
    voltage_input: np.ndarray
    electrode_names: tuple[str, ...]
    roll: RollModel
    twist_displacement: np.ndarray
    flight: FlightCondition
    lam: float
    g: float
    structure: StructuralModel
    structure_undeformed: StructuralModel
    aero_undeformed: AeroMatrices
    aero: AeroMatrices
    damping_structural: sp.csr_matrix

    @property
    def damping(self) -> sp.csr_matrix:
        """C = C_Ad + C_s [N s/m], the damping of the equations of motion."""
        return (self.damping_aero + self.damping_structural).tocsr()

    @property
    def n_free(self) -> int:
        return self.mass.shape[0]

    def matrix_changes(self) -> dict:
        """Relative change ||A_d - A|| / ||A|| (Frobenius) of each matrix at trim."""
        s0, a0 = self.structure_undeformed, self.aero_undeformed
        def norm(a):
            return spla.norm(a) if sp.issparse(a) else np.linalg.norm(a)

        def rel(a, b):
            nb = norm(b)
            return float(norm(a - b) / nb) if nb else 0.0
        return {"M": rel(self.mass, s0.mass), "K": rel(self.stiffness, s0.stiffness),
                "K_A": rel(self.stiffness_aero, a0.stiffness), "C_A": rel(self.damping_aero, a0.damping),
                "B_V": rel(self.voltage_input, s0.voltage_input)}


def build_aeroelastic(cfg: WingConfig, progress=None, structure: StructuralModel | None = None) -> AeroelasticModel:
    """Structure -> aero -> roll/trim -> deformed structure, for one wing case.
    structure: the undeformed StructuralModel of cfg when already built (it depends on
    the geometry, mesh, layers, electrodes, boundary and materials only; a parameter
    study reuses it across flight conditions)."""
    s0 = structure if structure is not None else build_structure(cfg, progress=progress)
    a0 = aero_matrices(s0, cfg.flight, cfg.aero)
    roll = roll_model(cfg, s0, a0.stiffness)
    sd, ad, q_tw = deformed_structure(cfg, s0, roll)
    return AeroelasticModel(sd.mass, sd.stiffness, ad.stiffness, ad.damping, sd.voltage_input,
                            sd.electrode_names, roll, q_tw, cfg.flight, ad.lam, ad.g, sd, s0, a0, ad,
                            (cfg.damping.beta * sd.stiffness).tocsr())
