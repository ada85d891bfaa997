"""Memory safety of the Python-host path (issue 33, item 1).

A serial pytest run ended with "corrupted double-linked list" (exit 134) at interpreter
exit: builder/fmi/cosim.py unloaded each FMU's library twice (fmpy's freeInstance()
dlcloses it, and close() called freeLibrary() after it), so glibc's _dl_close read and
decremented a counter in the link_map it had freed, i.e. in whatever live heap block had
taken that memory.  The C hosts (tests/fmi/c/smartwing_host*.c) never saw it: they
dlclose once.

What is checked here: fmpy, in a fresh interpreter with libasan preloaded, instantiates,
runs, resets and frees both native FMUs in a loop through the call sequences FMI allows
(tests/fmi/python_host_loop.py), then the project's own master co-simulates the pair,
FMI 2.0 and 3.0; the FMU binaries are built from their own sources/ under ASan and UBSan.
No sanitizer report, exit code 0.  ld.so is not instrumented, so a dlclose of a handle
already unloaded is caught by tests/fmi/c/dlclose_guard.c, preloaded after libasan (it
aborts with "dlclose_guard: ..."); it is checked to catch that very misuse too.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from builder.fmi.interface import CONTROLLER_FILE, PLANT_FILE
from builder.fmi.toolchain import find_c_compiler, fmi_headers
from sanitized import asan_runtime, run, sanitized_copy

ROOT = Path(__file__).resolve().parents[2]
FMUS = ROOT / "fmus"
LOOPS = 12          # per FMU: every call sequence of python_host_loop.py twice
COSIMS = 4          # cosimulate() runs of 50 steps (Gauss-Seidel and Jacobi)


@pytest.fixture(scope="module")
def preload(tmp_path_factory):
    """(compiler, LD_PRELOAD value): libasan, then the dlclose guard."""
    cc = find_c_compiler()
    assert cc is not None, "these tests need a C compiler (cc, gcc or clang)"
    asan = asan_runtime(cc)
    if asan is None:
        pytest.skip(f"{cc[0]} has no libasan.so to preload (-print-file-name=libasan.so)")
    guard = tmp_path_factory.mktemp("guard") / "dlclose_guard.so"
    run(cc + ["-std=c99", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", "-o", str(guard),
              str(ROOT / "tests/fmi/c/dlclose_guard.c"), "-ldl"])
    return cc, f"{asan} {guard}"


def _host(preload_value: str, *args) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME")}
    env.update(LD_PRELOAD=preload_value, PYTHONPATH=str(ROOT),
               # the interpreter's own allocations outlive it: leaks are the C hosts' check
               ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:abort_on_error=0",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=600, env=env,
                          cwd=str(ROOT))


def _sanitized_pair(cc, src: Path, dest: Path) -> Path:
    dest.mkdir(parents=True)
    for name in (PLANT_FILE, CONTROLLER_FILE):
        sanitized_copy(cc, src / name, dest / name, fmi_headers())
    return dest


@pytest.mark.parametrize("fmi", [2, 3])
def test_python_host_loop_is_clean_under_asan(preload, fmi, request, tmp_path):
    cc, value = preload
    src = FMUS if fmi == 2 else request.getfixturevalue("fmi3_build")
    pair = _sanitized_pair(cc, src, tmp_path / "fmus")
    proc = _host(value, str(ROOT / "tests/fmi/python_host_loop.py"), str(pair), str(LOOPS), str(COSIMS))
    out = proc.stdout + proc.stderr
    for bad in ("AddressSanitizer", "runtime error", "dlclose_guard", "Traceback"):
        assert bad not in out, out[-4000:]
    assert proc.returncode == 0, out[-4000:]
    assert f"{PLANT_FILE}: FMI {fmi}.0, {LOOPS} loops" in proc.stdout
    assert f"{CONTROLLER_FILE}: FMI {fmi}.0, {LOOPS} loops" in proc.stdout
    assert f"cosimulate: {COSIMS} runs" in proc.stdout and proc.stdout.rstrip().endswith("done")


def test_the_guard_catches_a_library_unloaded_twice(preload, tmp_path):
    """The bug itself, as cosim.close() did it: freeInstance(), then freeLibrary()."""
    _, value = preload
    code = "\n".join([
        "import sys",
        "from fmpy import extract, read_model_description",
        "from fmpy.fmi2 import FMU2Slave",
        "md = read_model_description(sys.argv[1])",
        "f = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1], sys.argv[2]),",
        "              modelIdentifier=md.coSimulation.modelIdentifier, instanceName='x')",
        "f.instantiate()",
        "f.freeInstance()",
        "print('freed', flush=True)",
        "f.freeLibrary()",
        "print('unloaded twice')"])
    proc = _host(value, "-c", code, str(FMUS / PLANT_FILE), str(tmp_path / "unzipped"))
    assert "freed" in proc.stdout and "unloaded twice" not in proc.stdout
    assert "dlclose_guard: dlclose(" in proc.stderr and proc.returncode != 0, proc.stderr[-2000:]
