"""Flutter of a simply supported 2-D plate strip in supersonic flow, first-order piston
theory, no aerodynamic damping: lambda_cr = 2 q a^3 / (beta D) = 343.3 (Dowell 1970,
'Panel flutter: a review of the aeroelastic stability of plates and shells', AIAA J. 8,
385-399; Dowell 1975, 'Aeroelasticity of plates and shells', Table 1.1).

Tolerance 2 %: the reference is a converged Galerkin value (to < 0.1 %); the brick
mesh's discretisation error at the pass mesh is 0.3 % (full) and 1.6 % (fast), and the
critical lambda is bracketed to 0.1 % (see validation/panel.py for the model).
"""

from ..panel import run_panel_case

NAME = "panel_flutter_ss"
SUMMARY = "simply supported 2-D plate strip: critical lambda vs 343.3 (piston theory)"
SOURCE = "Dowell (1975), Aeroelasticity of Plates and Shells: simply supported plate strip, lambda_cr = 343.3"
REFERENCE, TOLERANCE = 343.3, 0.02


def run(fast: bool = False):
    return run_panel_case(NAME, REFERENCE, TOLERANCE, [(10, 1), (20, 1), (40, 1)], (20, 1), (40, 1),
                          0.05, "simply", True, 100.0, fast)
