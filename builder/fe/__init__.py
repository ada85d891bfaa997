"""Stage 1, finite elements: the coupled piezoelectric FE model of the wing and its sparse
solves.

Data flow: WingConfig (builder.config) -> Mesh (``mesh``: structured hex8 grid and named
node sets) -> lamina tables (``materials``: rotation by the skew angle, poling; paper
Eqs 11-16) -> element matrices (``element``: the coupled 8-node brick, vectorised over
elements and Gauss points; Eqs 6-10) -> global matrices (``assembly``: one sparse
scatter each) -> StructuralModel (``structure``: clamp, electrodes, static condensation
of the free potentials; Eq 40).  ``solvers``: one factorisation per matrix (SuperLU or
MKL PARDISO) and the symmetric shift-invert eigen-solve, used by every later stage.

Imports: builder.errors, builder.config and this package only.
"""
