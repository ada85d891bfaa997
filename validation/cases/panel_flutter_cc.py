"""Flutter of a clamped-clamped 2-D plate strip in supersonic flow, first-order piston
theory, no aerodynamic damping: lambda_cr = 2 q a^3 / (beta D) = 636.6 (Dowell 1970,
AIAA J. 8, 385-399; Dowell 1975, 'Aeroelasticity of plates and shells').

Tolerance 2 %: converged reference; discretisation error 0.3 % at 80 elements (full),
1.2 % at 40 (fast); lambda bracketed to 0.1 %.
"""

from ..panel import run_panel_case

NAME = "panel_flutter_cc"
SUMMARY = "clamped-clamped 2-D plate strip: critical lambda vs 636.6 (piston theory)"
SOURCE = "Dowell (1975), Aeroelasticity of Plates and Shells: clamped-clamped plate strip, lambda_cr = 636.6"
REFERENCE, TOLERANCE = 636.6, 0.02


def run(fast: bool = False):
    return run_panel_case(NAME, REFERENCE, TOLERANCE, [(20, 1), (40, 1), (80, 1)], (40, 1), (80, 1),
                          0.05, "clamped", True, 200.0, fast)
