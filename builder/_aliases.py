"""One-release aliases of the module paths of smartwing-fmu 0.1.0's flat layout.

``import builder.cosim`` (and ``from builder.export import build``, ...) keep working in
this release and warn once (DeprecationWarning) with the new path; they go in the next
release.  A path whose module was split (``builder.export``) is a module holding the
public names of every module it became.  ``builder.aero`` is now the stage package: the
former ``builder.aero`` module's names are served by its ``__getattr__`` (PEP 562), with
the same warning.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

import warnings

MOVED: dict[str, tuple[str, ...]] = {
    "builder.library": ("builder.config.library",),
    "builder.atmosphere": ("builder.config.atmosphere",),
    "builder.materials": ("builder.fe.materials",),
    "builder.mesh": ("builder.fe.mesh",),
    "builder.element": ("builder.fe.element",),
    "builder.assembly": ("builder.fe.assembly",),
    "builder.structure": ("builder.fe.structure",),
    "builder.solvers": ("builder.fe.solvers",),
    "builder.roll": ("builder.aero.roll",),
    "builder.deformed": ("builder.aero.deformed",),
    "builder.aeroelastic": ("builder.aero.aeroelastic",),
    "builder.flutter": ("builder.aero.flutter",),
    "builder.reduction": ("builder.control.reduction",),
    "builder.rss": ("builder.control.rss",),
    "builder.sampled": ("builder.control.sampled",),
    "builder.sensors": ("builder.control.sensors",),
    "builder.estimator": ("builder.control.estimator",),
    "builder.design": ("builder.control.design",),
    "builder.modes": ("builder.control.modes",),
    "builder.fmu_interface": ("builder.fmi.interface",),
    "builder.fmi3": ("builder.fmi.fmi3",),
    "builder.cosim": ("builder.fmi.cosim",),
    "builder.export": ("builder.fmi.build", "builder.fmi.content", "builder.fmi.toolchain", "builder.fmi.package",
                       "builder.fmi.publish", "builder.fmi.interface"),
}
"""old module path -> the module(s) that hold its names now"""

AERO_MODULE = "builder.aero.piston"
"""where the names of the former builder.aero module are now"""


def moved_message(old: str) -> str:
    return (f"{old} is now {' / '.join(MOVED.get(old, (AERO_MODULE,)))} (the stage layout of builder/); "
            f"the old path is an alias for this release only")


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old paths only; everything else is left to the normal finders."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return None                                     # a plain module, filled below

    def exec_module(self, module):
        old = module.__name__
        warnings.warn(moved_message(old), DeprecationWarning, stacklevel=2)
        targets = [importlib.import_module(t) for t in MOVED[old]]
        if len(targets) == 1:
            # the import statement returns what sys.modules holds after exec_module: the
            # real module, so `import builder.cosim as c; c.X = ...` patches the real one
            sys.modules[old] = targets[0]
            return
        for t in reversed(targets):                     # the first named module wins a clash
            module.__dict__.update({k: v for k, v in vars(t).items() if not k.startswith("__")})


def aero_getattr(name: str):
    """builder.aero.NAME of the former builder.aero module (builder.aero.piston)."""
    piston = importlib.import_module(AERO_MODULE)
    if name.startswith("__") or not hasattr(piston, name):
        raise AttributeError(f"module 'builder.aero' has no attribute {name!r}")
    warnings.warn(f"builder.aero.{name}: " + moved_message("builder.aero"), DeprecationWarning, stacklevel=2)
    return getattr(piston, name)


def install() -> None:
    # first: it answers for the old paths alone, before any finder that might still see a
    # stale file of the old layout (an editable install, a copied tree)
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())


