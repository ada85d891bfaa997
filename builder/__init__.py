"""smartwing-fmu builder: the offline pipeline from a wing case to FMUs.

The packages are the stages, in the order the data flows through them; a module imports
only from its own stage and the stages before it (tests/test_layout.py checks it from the
imports themselves)::

    config   the case file and the data it names (errors.py beside it)
      -> fe        the coupled piezoelectric finite-element model, sparse solves
      -> aero      piston theory, roll and trim, the twisted structure, flutter
      -> control   modal reduction, RSS-LQR, sampled design, sensors, estimator
      -> fmi       FMU contents, compilation, packaging, the build, co-simulation
    study    parameter and robustness studies on Dask (on top of every stage)
    cli      the ``smartwing`` command line (on top)

The module paths before this layout (``builder.export``, ``builder.fmi.cosim``, ...) are
aliases for one release (builder._aliases).
"""

__version__ = "0.1.0"

from . import _aliases

_aliases.install()
