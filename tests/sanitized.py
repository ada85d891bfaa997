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


def asan_runtime(cc: list) -> Path | None:
    """The AddressSanitizer runtime of the compiler cc (the libasan.so to LD_PRELOAD into a
    host that is not built with ASan, such as the Python interpreter), or None."""
    try:
        out = subprocess.run(cc + ["-print-file-name=libasan.so"], capture_output=True, text=True,
                             timeout=60).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return None
    path = Path(out)
    return path.resolve() if path.is_absolute() and path.is_file() else None


def sanitized_copy(cc: list, fmu: Path, dest: Path, headers: Path) -> Path:
    """fmu with its binary rebuilt from its own sources/ under ASan and UBSan, zipped
    again as dest (same name, same platform folder)."""
    import shutil
    import zipfile
    work = dest.parent / (dest.name + ".d")
    with zipfile.ZipFile(fmu) as z:
        z.extractall(work)
    (lib,) = work.glob("binaries/*/*.so")
    compile_fmu_sources(cc, work / "sources", headers, lib)
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(work.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(work).as_posix())
    shutil.rmtree(work)
    return dest
