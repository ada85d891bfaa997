"""The committed FMUs: fmus/ as git's HEAD has it, not as the work tree has it.

``smartwing build`` writes ./fmus by default, so the README's main job, run in the
checkout, rewrites the tracked fmus/ with this machine's build of the moment; a test of
the committed set that read the work tree would test that build instead, and its outcome
would depend on whether (and how) the main job ran before it.  So in a git checkout the
tests read HEAD's fmus/: ``git archive HEAD fmus`` extracted once per test run into a
temporary folder (``FMUS``), whose path the pytest-xdist workers and the CLI subprocesses
inherit through $SMARTWING_COMMITTED_FMUS; the process that extracted it removes it at
exit.  Outside a git checkout (an sdist, an unpacked archive) there is no committed set to
tell from a rebuilt one: ``FMUS`` is the work tree's fmus/ and ``FROM_GIT`` is False (the
test that compares the committed set with a fresh build skips, saying so).

A commit that changes fmus/ is tested once it is committed (``git stash`` or commit the
rebuilt set first); the tests never read an uncommitted fmus/.
"""

from __future__ import annotations

import atexit
import io
import os
import shutil
import subprocess
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = "SMARTWING_COMMITTED_FMUS"
_ENV_SOURCE = "SMARTWING_COMMITTED_FMUS_SOURCE"


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, timeout=120)


def _head_fmus() -> tuple[Path, str]:
    """(folder, where it came from): HEAD's fmus/ extracted, or the work tree's and why."""
    try:
        top = _git("rev-parse", "--show-toplevel")
    except (OSError, subprocess.SubprocessError) as exc:
        return ROOT / "fmus", f"git is not available ({exc})"
    if top.returncode != 0 or Path(top.stdout.decode().strip()).resolve() != ROOT.resolve():
        return ROOT / "fmus", f"{ROOT} is not the top of a git checkout"
    tracked = _git("ls-tree", "--name-only", "HEAD", "fmus/")
    if tracked.returncode != 0 or not tracked.stdout.strip():
        return ROOT / "fmus", "HEAD has no fmus/"
    archive = _git("archive", "--format=tar", "HEAD", "fmus")
    if archive.returncode != 0:
        return ROOT / "fmus", f"git archive failed: {archive.stderr.decode().strip()}"
    dest = Path(tempfile.mkdtemp(prefix="smartwing_committed_"))
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        if hasattr(tarfile, "data_filter"):          # Python >= 3.11.4
            tar.extractall(dest, filter="data")
        else:
            tar.extractall(dest)
    atexit.register(shutil.rmtree, dest, ignore_errors=True)
    return dest / "fmus", "git"


if os.environ.get(ENV) and Path(os.environ[ENV]).is_dir():
    FMUS, SOURCE = Path(os.environ[ENV]), os.environ.get(_ENV_SOURCE, "git")
else:
    FMUS, SOURCE = _head_fmus()
    os.environ[ENV], os.environ[_ENV_SOURCE] = str(FMUS), SOURCE

FROM_GIT = SOURCE == "git"
"""True when FMUS is HEAD's fmus/; else SOURCE says why the work tree's is used."""
