"""Fixtures shared by the whole suite.

The suite is laid out like builder/ (tests/fe, tests/aero, tests/control, tests/fmi,
tests/study; the case file, the command line and the validation cases at the top).  The
expensive objects are built once per test process and shared: the default wing's design
(validation.common caches it), the fresh build of the default case (``default_build``)
and the native binaries (``binary_cache``).  Under pytest-xdist the designs are built
per worker process; the session's builds (default_build, python_build, fmi3_build) and
the binary cache are built once per run, by the first worker that needs them, in the
run's shared temporary folder (``_run_wide``): the other workers wait for that build
instead of building the same set again.
"""

import copy
import os
import tomllib
from pathlib import Path

import pytest

from builder import config
from committed import FMUS  # noqa: F401  (HEAD's fmus/, extracted before any worker starts)

ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    """One BLAS thread for the whole suite, in this process (threadpoolctl) and in every
    process it starts (the pytest-xdist workers, the CLI subprocesses, Dask workers, which
    inherit the variables; a value the caller set is kept).  Two reasons: on this
    project's 2-core machines two xdist workers with two OpenBLAS threads each ran the
    suite in 9.5 min against 3.9 min with one (the dense eigen-solves spin on the busy
    cores); and a build's rounding depends on the thread count, which the comparisons with
    the committed fmus/ (built with one thread, fmus/README.md) must not.  A build pins one
    thread itself (builder.fmi.build.BLAS_THREADS), so a user's ``smartwing build`` rounds
    as the suite's builds do; the rest of the suite (designs, reductions outside a build)
    relies on this setting.  The committed fmus/ are read from git (tests/committed.py)."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits
    config._smartwing_blas_limit = threadpool_limits(int(os.environ["OPENBLAS_NUM_THREADS"]))


def _slow_seconds(item) -> float | None:
    mark = item.get_closest_marker("slow")
    return None if mark is None else float(mark.kwargs.get("seconds", 60.0))


def pytest_collection_modifyitems(items):
    """The modules with tests marked slow first, the longest first (``slow(seconds=...)``,
    the test's measured time with what it waits for; 60 when not given), each module's
    slow tests first within it, the rest in collection order (a stable sort; a module's
    tests stay together, so its fixtures are built once without xdist too): the
    scheduler then starts the longest modules while the other workers take the rest,
    instead of finishing on one alone.  pytest-xdist's loadscope hands out the modules in
    this order only without its default reordering by test count (pyproject.toml:
    --no-loadscope-reorder), which had put the one-test spillover module last."""
    module: dict = {}
    for item in items:
        t = _slow_seconds(item)
        if t is not None:
            module[item.module] = max(t, module.get(item.module, 0.0))
    items.sort(key=lambda item: (item.module not in module, -module.get(item.module, 0.0),
                                 _slow_seconds(item) is None))


@pytest.fixture
def default_dict():
    """The shipped paper-mesh case (node rows at |y|/l = 0, 0.25, ...) as a fresh, mutable dict."""
    with open(config.shipped_case("paper_wing_16"), "rb") as fh:
        return copy.deepcopy(tomllib.load(fh))


def _run_wide(tmp_path_factory, name: str, make=None) -> Path:
    """A folder ``name`` made once per test run: under pytest-xdist in the run's temporary
    folder that every worker shares (the parent of the worker's own basetemp), made by
    ``make(path)`` under an exclusive lock by the first worker that asks, waited for by
    the others, and then read by all; without xdist (or without fcntl) this process's
    own.  A make that raises leaves no mark, so the next worker to ask makes it again
    (and fails the same way, in its own tests).  make=None: an empty folder."""
    try:
        import fcntl
    except ImportError:                    # no flock (Windows): one per worker, as before
        fcntl = None
    if os.environ.get("PYTEST_XDIST_WORKER") is None or fcntl is None:
        path = tmp_path_factory.mktemp(name)
        if make is not None:
            make(path / "fmus")
            return path / "fmus"
        return path
    root = tmp_path_factory.getbasetemp().parent / f"run_wide_{name}"
    root.mkdir(exist_ok=True)
    path = root / "fmus" if make is not None else root / "data"
    with open(root / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not (root / "done").exists():
                if make is not None:
                    make(path)
                else:
                    path.mkdir(exist_ok=True)
                (root / "done").write_text(os.environ["PYTEST_XDIST_WORKER"])
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return path


@pytest.fixture(scope="session", autouse=True)
def binary_cache(tmp_path_factory):
    """The native FMUs' binary cache of this test run (builder.fmi.toolchain._binary_cache):
    a fresh folder, so that the first build of a run compiles and no user's cache is used
    or written (subprocesses inherit the variable).  One per run (_run_wide), shared by the
    xdist workers: the cache writes each binary atomically (os.replace), so concurrent
    builds never read half a file."""
    import os
    path = _run_wide(tmp_path_factory, "binary_cache")
    old = os.environ.get("SMARTWING_CACHE")
    os.environ["SMARTWING_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("SMARTWING_CACHE", None)
    else:
        os.environ["SMARTWING_CACHE"] = old


@pytest.fixture(scope="session")
def default_build(tmp_path_factory):
    """A fresh build of the default case on this machine (``smartwing build``'s defaults:
    native FMI 2.0 where a C compiler is found), shared read-only by every test that needs
    the default pair built by the code under test rather than the committed one; a test
    that changes it works on a copy of it.  One per run, shared by the xdist workers
    (_run_wide)."""
    from builder.fmi.build import build
    return _run_wide(tmp_path_factory, "default_build",
                     lambda out: build(config.load_default(), out, progress=lambda *_: None))


@pytest.fixture(scope="session")
def python_build(tmp_path_factory):
    """The default case built with the pythonfmu backend (shared read-only, as default_build)."""
    from builder.fmi.build import build
    return _run_wide(tmp_path_factory, "python_build",
                     lambda out: build(config.load_default(), out, progress=lambda *_: None, backend="python"))


@pytest.fixture(scope="session")
def fmi3_build(tmp_path_factory):
    """The default case built as FMI 3.0 (native backend; shared read-only, as default_build)."""
    from builder.fmi.build import build
    return _run_wide(tmp_path_factory, "fmi3_build",
                     lambda out: build(config.load_default({"fmu.fmi_version": 3}), out, progress=lambda *_: None,
                                       backend="native"))
