"""Building and running C code under AddressSanitizer and UBSan in tests."""

import os
import subprocess
from pathlib import Path

SANITIZE = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=undefined", "-g"]
ENV = {"ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:abort_on_error=0",
       "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1"}


def run(cmd, **kw) -> subprocess.CompletedProcess:
    """Run a command that must succeed (its output in the assertion message)."""
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    assert proc.returncode == 0, f"{cmd[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def compile_fmu_sources(cc: list, sources_dir: Path, headers: Path, library: Path) -> None:
    """A sanitizer build of an FMU's sources/ into its binaries/ library."""
    run(cc + ["-std=c99", "-shared", "-fPIC", *SANITIZE, f"-I{sources_dir}", f"-I{headers}", "-o", str(library),
              *sorted(str(p) for p in sources_dir.glob("*.c")), "-lm"])


def run_host(cc: list, source: Path, headers: Path, wiring: Path, exe: Path) -> str:
    """Compile a sanitized C host and run it on a wiring file: no sanitizer report, exit
    code 0 and no failed expectation are asserted; returns its stdout."""
    run(cc + ["-std=c99", *SANITIZE, f"-I{headers}", "-o", str(exe), str(source), "-ldl", "-lm"])
    proc = subprocess.run([str(exe), str(wiring)], capture_output=True, text=True, timeout=600,
                          env={**os.environ, **ENV})
    out = proc.stdout + proc.stderr
    assert "AddressSanitizer" not in out and "LeakSanitizer" not in out and "runtime error" not in out, out[-4000:]
    assert proc.returncode == 0, out[-4000:]
    assert "0 expectation(s) failed" in proc.stdout
    return proc.stdout
