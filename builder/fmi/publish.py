"""The atomic publish of a build: everything is written into a sibling staging folder and
the complete set moves into place by two renames, so a failed or killed build leaves the
previous set intact (a kill between the renames is recovered by the next build).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..errors import SmartwingError
from .interface import CONTROLLER_FILE, PLANT_FILE, SSP_FILE

class OutputError(SmartwingError, OSError):
    """The output folder cannot be written."""


def _stage_dir(final: Path) -> Path:
    """A new sibling folder of final for the build (same file system, so the finished set
    moves into place by rename); refuses a final that is a file or an unwritable place."""
    if final.exists() and not final.is_dir():
        raise OutputError(f"--out {final}: is a file, not a folder; name a folder (it is created if missing)")
    _recover(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{final.name}.building-{os.getpid()}-", dir=final.parent))
    except OSError as exc:
        raise OutputError(f"--out {final}: cannot write there ({exc.strerror or exc})") from None


def _previous(final: Path) -> list[Path]:
    return sorted(final.parent.glob(f".{final.name}.previous-*")) if final.parent.is_dir() else []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True                      # exists, not ours to signal
    return True


def _recover(final: Path) -> None:
    """A build killed between its two renames leaves the previous set as
    .NAME.previous-*: put it back (it is the last complete set); the staging folders of
    killed builds (.NAME.building-PID-*, PID no longer running) are removed."""
    if final.parent.is_dir():
        prefix = f".{final.name}.building-"
        for d in final.parent.glob(prefix + "*"):
            pid = d.name[len(prefix):].split("-")[0]
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(d, ignore_errors=True)
    prev = _previous(final)
    if not final.exists() and prev:
        os.rename(prev[-1], final)
        prev = prev[:-1]
    for p in prev:
        shutil.rmtree(p, ignore_errors=True)


ENVELOPE_MAP_FILES = ("envelope_map.json", "envelope_map.png")
BUILD_SET = (PLANT_FILE, CONTROLLER_FILE, SSP_FILE) + ENVELOPE_MAP_FILES
"""Files of a build that a later build never carries over: its FMUs, and the envelope map
of `--envelope-map`, which describes those FMUs' design and would be stale beside others."""


def _publish(stage: Path, final: Path) -> None:
    """Move the complete set from stage to final: files of final that the build does not
    write are carried over, then final is renamed aside and stage into its place (two
    renames; a build that fails before leaves the previous set untouched)."""
    try:
        if final.is_dir():
            for item in final.iterdir():
                # an FMU set's own files are never carried over: an FMI 3.0 build leaves
                # no SSP of an earlier FMI 2.0 build beside its FMUs
                if item.name not in BUILD_SET and not (stage / item.name).exists():
                    (shutil.copytree if item.is_dir() else shutil.copy2)(item, stage / item.name)
            old = final.parent / f".{final.name}.previous-{os.getpid()}"
            os.rename(final, old)
            os.rename(stage, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(stage, final)
    except OSError as exc:
        raise OutputError(f"--out {final}: cannot move the finished build into place ({exc.strerror or exc})") \
            from None
