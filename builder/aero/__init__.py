"""Stage 2, aeroelasticity: the flight condition acting on the structure.

Data flow: StructuralModel (builder.fe) -> piston-theory K_A, C_A on the upper surface
(``piston``; paper Eqs 17-23) -> RollModel (``roll``: twist operator, roll inertia, roll
equation and trim voltage; Section III corrected) -> the structure re-assembled on the
twisted shape (``deformed``; Section IV) -> AeroelasticModel (``aeroelastic``), which the
reduction takes; ``flutter``: flutter and divergence boundaries of that model.

Imports: builder.errors, builder.config, builder.fe and this package only.
"""

from .._aliases import aero_getattr as __getattr__  # noqa: E402  (the former builder.aero module, one release)
