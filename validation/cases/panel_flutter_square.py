"""Flutter of a simply supported square plate (flow along one edge), first-order
piston theory, no aerodynamic damping: lambda_cr = 2 q a^3 / (beta D) = 512.6 (Dowell
1970, AIAA J. 8, 385-399; Dowell 1975, 'Aeroelasticity of plates and shells'): coalescence
of the (1,1) and (2,1) modes.

Tolerance 3 %: a 3-D plate needs a finer mesh in both directions; the discretisation error
is 1.2 % at 24 x 24 (fast) and 0.3 % at 32 x 32 (full); lambda bracketed to 0.1 %.
"""

from ..panel import run_panel_case

NAME = "panel_flutter_square"
SUMMARY = "simply supported square plate: critical lambda vs 512.6 (piston theory)"
SOURCE = "Dowell (1975), Aeroelasticity of Plates and Shells: simply supported square plate, lambda_cr = 512.6"
REFERENCE, TOLERANCE = 512.6, 0.03


def run(fast: bool = False):
    return run_panel_case(NAME, REFERENCE, TOLERANCE, [(16, 16), (24, 24), (32, 32)], (24, 24), (32, 32),
                          1.0, "simply", False, 300.0, fast)
