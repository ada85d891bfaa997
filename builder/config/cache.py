"""Where smartwing-fmu keeps its caches on disk: ``$SMARTWING_CACHE`` or
``~/.cache/smartwing-fmu``; ``SMARTWING_CACHE=off`` disables every one of them.

Two caches live there, both content-addressed (the key hashes everything the cached
result is a function of, so that a hit returns the bytes a fresh computation gives):
the native FMUs' binaries (builder.fmi.toolchain, ``native/``) and the large modal
reductions of the truth-plant ladder (builder.control.reduction, ``reduction/``).
"""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "SMARTWING_CACHE"


def cache_root() -> Path | None:
    """The cache folder ($SMARTWING_CACHE or ~/.cache/smartwing-fmu), None when it is off."""
    root = os.environ.get(CACHE_ENV)
    if root == "off":
        return None
    return Path(root) if root else Path.home() / ".cache" / "smartwing-fmu"
