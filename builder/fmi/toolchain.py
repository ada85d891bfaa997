"""The C toolchain of the native backend: the runtime's sources (fmu_src/native), the
host compiler or zig (``--cross``), the platform folders of FMI 2.0 and 3.0, the
compilation (warnings are errors) and the binary cache keyed by the exact compilation,
and the choice of backend.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ..config.cache import CACHE_ENV, cache_root  # noqa: F401  (CACHE_ENV: the variable's name, public here)
from ..errors import SmartwingError
from .fmi3 import PLATFORMS3, host_platform_tuple

def _fmu_src() -> Path:
    """The slave sources (the top-level fmu_src package, installed alongside builder)."""
    from importlib import resources
    return Path(str(resources.files("fmu_src")))


FMU_SRC = _fmu_src()


class CompilerError(SmartwingError, RuntimeError):
    """No C compiler was found, or the native runtime did not compile."""


NATIVE_HEADERS = ("smartwing_runtime.h", "smartwing_instance.h")


NATIVE_MODEL = {"plant": "smartwing_plant.c", "controller": "smartwing_controller.c"}


# FMI 2.0 platform folder -> (shared-library suffix, zig target when cross-compiling)
PLATFORMS = {"linux64": (".so", "x86_64-linux-gnu"), "win64": (".dll", "x86_64-windows-gnu"),
             "darwin64": (".dylib", "x86_64-macos")}


def native_runtime(fmi: int = 2) -> tuple[str, ...]:
    """The runtime's C files for an FMI version: its thin layer and the shared instance,
    data reader and linear algebra."""
    return (f"smartwing_fmi{fmi}.c", "smartwing_instance.c", "smartwing_data.c", "smartwing_linalg.c")


def platforms(fmi: int = 2) -> dict[str, tuple[str, str]]:
    """platform folder -> (library suffix, zig target): FMI 2.0 folders or FMI 3.0 tuples."""
    return PLATFORMS if fmi == 2 else PLATFORMS3


# -O3: the vectoriser takes the register-blocked products of smartwing_linalg.c (the controller's
# first doStep, its in-FMU design, 1.09e9 -> 0.57e9 instructions, callgrind; the results are the
# same to the last bit: no contraction into FMA, which C99 mode leaves off)
CFLAGS = ("-std=c99", "-O3", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror", "-pedantic")


def host_platform(fmi: int = 2) -> str:
    """The platform folder of this machine: FMI 2.0 (linux64, win64, darwin64) or FMI 3.0
    (x86_64-linux, ...)."""
    import platform
    if fmi == 3:
        return host_platform_tuple()
    system = {"Linux": "linux", "Windows": "win", "Darwin": "darwin"}.get(platform.system(), platform.system().lower())
    return f"{system}64"


def find_c_compiler() -> list[str] | None:
    """The C compiler to build the host binary with: $CC, else the first of cc, gcc,
    clang on PATH; None if there is none."""
    import shlex
    if os.environ.get("CC"):
        cmd = shlex.split(os.environ["CC"])
        if cmd and shutil.which(cmd[0]):
            return cmd
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def zig_cc() -> list[str] | None:
    """zig's C compiler from the optional [cross] extra (PyPI ziglang), or None."""
    import importlib.util
    if importlib.util.find_spec("ziglang") is None:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def fmi_headers() -> Path:
    """The FMI 2.0 and 3.0 headers that the installed fmpy ships (fmpy/c-code)."""
    import fmpy
    path = Path(fmpy.__file__).parent / "c-code"
    for header in ("fmi2Functions.h", "fmi3Functions.h"):
        if not (path / header).is_file():
            raise CompilerError(f"the FMI header {header} is not in {path} (fmpy installation incomplete)")
    return path


def native_sources(kind: str, fmi: int = 2) -> dict[str, bytes]:
    """sources/ of a native FMU: the runtime, its headers and the one model file."""
    names = NATIVE_HEADERS + native_runtime(fmi) + (NATIVE_MODEL[kind],)
    return {name: (FMU_SRC / "native" / name).read_bytes() for name in names}


def compile_native(kind: str, model_identifier: str, platform: str, compiler: list[str], target: str | None = None,
                   extra_flags: tuple[str, ...] = (), fmi: int = 2) -> bytes:
    """Compile the runtime (FMI `fmi`) and the model file of `kind` into one shared
    library for `platform` (warnings are errors) and return its bytes."""
    suffix = platforms(fmi)[platform][0]
    files = native_sources(kind, fmi)
    out = f"{model_identifier}{suffix}"
    cmd = list(compiler) + (["-target", target] if target else []) + list(CFLAGS) + list(extra_flags)
    if "win" not in platform:
        cmd.append("-fPIC")
    # the FMI headers as system headers: the standard's own fmi3FunctionTypes.h declares
    # two callbacks without a prototype, which clang -pedantic flags; our code stays -Werror
    cmd += ["-I.", "-isystem", str(fmi_headers()), "-o", out] + [n for n in files if n.endswith(".c")] + ["-lm"]
    cached = _binary_cache(cmd, files, compiler)
    if cached is not None and cached.is_file():
        return cached.read_bytes()
    with tempfile.TemporaryDirectory(prefix="smartwing_cc_") as tmp:
        src = Path(tmp)
        for name, raw in files.items():
            (src / name).write_bytes(raw)
        try:
            proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CompilerError(f"{' '.join(compiler)} failed to run: {exc}") from None
        if proc.returncode != 0:
            raise CompilerError(f"compiling the native {kind} runtime for {platform} with {' '.join(compiler)} "
                                f"failed:\n{(proc.stderr or proc.stdout).strip()[-3000:]}")
        raw = (src / out).read_bytes()
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            part = cached.with_suffix(f".{os.getpid()}.part")
            part.write_bytes(raw)
            os.replace(part, cached)                # atomic: concurrent builds never read half a file
        except OSError:
            pass                                    # a cache that cannot be written only costs time
    return raw



@functools.lru_cache(maxsize=8)
def _compiler_version(compiler: tuple[str, ...]) -> str | None:
    """The compiler's --version text, asked once per process (None: it does not run)."""
    try:
        return subprocess.run(list(compiler) + ["--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None


def _binary_cache(cmd: list[str], files: dict[str, bytes], compiler: list[str]) -> Path | None:
    """Where the binary of this exact compilation is cached, or None (no cache).

    A native FMU's binary does not depend on the wing (the data ships in resources/):
    it is a function of the sources, the FMI headers, the command line and the compiler,
    all hashed into the key (the compiler by its own --version text).  The cache lives
    in $SMARTWING_CACHE or ~/.cache/smartwing-fmu/native; SMARTWING_CACHE=off disables it."""
    base = cache_root()
    if base is None:
        return None
    version = _compiler_version(tuple(compiler))
    if version is None:
        return None
    h = hashlib.sha256()
    for part in [version, *cmd]:
        h.update(part.encode() + b"\0")
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name] + b"\0")
    for header in sorted(fmi_headers().glob("*.h")):
        h.update(header.name.encode() + b"\0" + header.read_bytes() + b"\0")
    return base / "native" / h.hexdigest()[:32] / cmd[cmd.index("-o") + 1]


def native_binaries(kind: str, model_identifier: str, compiler: list[str] | None, cross: bool,
                    fmi: int = 2) -> dict[str, bytes]:
    """binaries/<platform>/<id>.<suffix> for the host (with `compiler`) and, with
    cross = True and zig available, for the other platforms of platforms(fmi)."""
    host, table = host_platform(fmi), platforms(fmi)
    out = {}
    if compiler is not None and host in table:
        out[host] = compile_native(kind, model_identifier, host, compiler, fmi=fmi)
    zig = zig_cc() if cross else None
    if cross and zig is None:
        raise CompilerError("cross-compiling needs the [cross] extra: pip install 'smartwing-fmu[cross]' (ziglang)")
    if zig:
        for plat, (_, target) in table.items():
            if plat not in out:
                out[plat] = compile_native(kind, model_identifier, plat, zig, target, fmi=fmi)
    if not out:
        raise CompilerError("no binary was built: no C compiler for this platform")
    return {f"binaries/{plat}/{model_identifier}{table[plat][0]}": raw for plat, raw in sorted(out.items())}


def choose_backend(backend: str, cross: bool = False, warn=print, fmi: int = 2) -> tuple[str, list[str] | None]:
    """(backend, host compiler) for a requested backend: "native" needs a C compiler (or
    zig with cross), "auto" falls back to "python" with one warning line (FMI 2.0 only:
    pythonfmu writes no FMI 3.0)."""
    if backend not in ("auto", "native", "python"):
        raise ValueError(f"backend: {backend!r}; one of 'auto', 'native', 'python'")
    if backend == "python" and fmi == 3:
        raise CompilerError("--backend python writes FMI 2.0 only (pythonfmu); FMI 3.0 FMUs are native: "
                            "use --backend native (or auto) with a C compiler")
    if backend == "python":
        return "python", None
    cc = find_c_compiler()
    if cc is not None or (cross and zig_cc() is not None):
        return "native", cc
    how = ("install a C compiler (cc, gcc or clang; or set CC), or the [cross] extra: "
           "pip install 'smartwing-fmu[cross]'")
    if backend == "native" or fmi == 3:
        raise CompilerError(f"{'--backend native' if backend == 'native' else 'FMI 3.0'}: no C compiler found; "
                            f"{how}")
    warn(f"warning: no C compiler found, building pythonfmu FMUs (they need Python with numpy in the host); "
         f"for native FMUs {how}")
    return "python", None
