"""Lowest 10 modes of the clamped wing (K phi = omega^2 M phi): our solvers against scipy's default.

The wing is the default case (two 0.5 mm PVDF layers, whole wing clamped at the root)
refined to about 150k and 600k free displacement DOF.  Paths, each in a fresh process
(its peak resident memory, ru_maxrss, is its own and includes the loaded K and M):

* ``scipy-default``: ``eigsh(K, 10, M, sigma=0)``, scipy's own shift-invert (SuperLU with
  COLAMD and partial pivoting), as the reduction was before issue 12;
* ``superlu``: builder.fe.solvers with the SuperLU backend (minimum degree on A^T + A,
  diagonal pivots), the fallback when pypardiso is not installed;
* ``pardiso``: builder.fe.solvers with MKL PARDISO (the ``fast`` extra), when installed.

The time is the factorisation plus the eigen-solve (the matrices are assembled once per
size, in a separate process, and loaded from .npz).  A path is stopped after
``--timeout`` seconds or at ``--memory-cap`` GiB of address space and reported as such.

    python benchmarks/eigen_solve.py            # 150k and 600k DOF, writes results/eigen.json
    python benchmarks/eigen_solve.py --quick    # 150k only
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIZES = {"150k": (52, 156), "600k": (105, 315)}     # chordwise x spanwise per half (2 layers)
TARGETS = {"150k": 10.0, "600k": 60.0}               # s, issue 12
MEMORY_TARGET_GIB = 8.0


def assemble(nx: int, ny: int, path: Path) -> int:
    """Assemble the wing at nx x ny per half and save K, M (free DOF) to path (.npz)."""
    from dataclasses import replace

    import scipy.sparse as sp

    from builder import config
    from builder.fe.structure import build_structure
    cfg = config.load_default()
    cfg = replace(cfg, mesh=replace(cfg.mesh, chordwise=nx, spanwise=ny))
    s = build_structure(cfg)
    sp.save_npz(path.with_suffix(".K.npz"), s.stiffness.tocsr())
    sp.save_npz(path.with_suffix(".M.npz"), s.mass.tocsr())
    return s.n_free


def one(path: str, method: str, cap_gib: float) -> dict:
    """Run one path in this (child) process and return its figures."""
    import numpy as np
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    resource.setrlimit(resource.RLIMIT_AS, (int(cap_gib * 2 ** 30), int(cap_gib * 2 ** 30)))
    p = Path(path)
    K = sp.load_npz(p.with_suffix(".K.npz")).tocsc()
    M = sp.load_npz(p.with_suffix(".M.npz")).tocsc()
    rss_loaded = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    t0 = time.perf_counter()
    if method == "scipy-default":
        lam = spla.eigsh(K, 10, M, sigma=0.0, which="LM", return_eigenvectors=False)
        factor_s = None
    else:
        from builder.fe.solvers import factorize, lowest_modes
        f = factorize(K, symmetric=True, backend=method)
        factor_s = f.seconds
        lam = lowest_modes(K, M, 10, factor=f, vectors=False)
    seconds = time.perf_counter() - t0
    f_hz = np.sort(np.sqrt(np.abs(lam))) / (2 * np.pi)
    return {"seconds": seconds, "factor_s": factor_s, "frequencies_hz": f_hz.tolist(),
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20,
            "rss_after_loading_gib": rss_loaded}


def run(path: Path, method: str, timeout: float, cap: float) -> dict:
    cmd = [sys.executable, __file__, "--child", str(path), method, str(cap)]
    t0 = time.perf_counter()
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": f"stopped after the {timeout:g} s timeout", "seconds": None}
    if out.returncode != 0:
        tail = (out.stderr.strip().splitlines() or ["?"])[-1]
        why = "out of memory" if "MemoryError" in out.stderr or "memory" in tail.lower() else tail
        return {"status": f"failed: {why} (address space capped at {cap:g} GiB)", "seconds": None,
                "wall_s": time.perf_counter() - t0}
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["status"] = "ok"
    return r


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="150k DOF only")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per path (default 300)")
    ap.add_argument("--memory-cap", type=float, default=16.0, help="GiB of address space per path (default 16)")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(one(args.child[0], args.child[1], float(args.child[2]))))
        return 0
    from builder.fe.solvers import available_backend
    methods = ["scipy-default", "superlu"] + (["pardiso"] if available_backend("auto") == "pardiso" else [])
    import numpy
    import scipy
    env = {"python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__,
           "machine": platform.machine(), "cpus": len(__import__("os").sched_getaffinity(0))}
    try:
        import pypardiso  # noqa: F401
        from importlib.metadata import version
        env["pypardiso"], env["mkl"] = version("pypardiso"), version("mkl")
    except Exception:
        env["pypardiso"] = None
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for size, (nx, ny) in SIZES.items():
            if args.quick and size != "150k":
                continue
            path = Path(tmp) / size
            t = time.perf_counter()
            n = assemble(nx, ny, path)
            print(f"{size}: {n} free DOF ({nx} x {ny} per half), assembled in {time.perf_counter() - t:.1f} s",
                  flush=True)
            for method in methods:
                r = run(path, method, args.timeout, args.memory_cap)
                r.update(size=size, dof=n, method=method, target_s=TARGETS[size],
                         meets_time=bool(r.get("seconds") is not None and r["seconds"] < TARGETS[size]),
                         meets_memory=bool(r.get("peak_rss_gib") is not None
                                           and r["peak_rss_gib"] < MEMORY_TARGET_GIB))
                results.append(r)
                if r["status"] == "ok":
                    print(f"  {method:14s} {r['seconds']:7.1f} s (factorisation "
                          f"{r['factor_s'] if r['factor_s'] is not None else float('nan'):.1f} s), peak "
                          f"{r['peak_rss_gib']:.2f} GiB, f1 = {r['frequencies_hz'][0]:.5f} Hz, "
                          f"f10 = {r['frequencies_hz'][-1]:.4f} Hz", flush=True)
                else:
                    print(f"  {method:14s} {r['status']}", flush=True)
    out = HERE / "results" / "eigen.json"
    if not args.quick:
        out.write_text(json.dumps({"environment": env, "memory_target_gib": MEMORY_TARGET_GIB, "results": results},
                                  indent=1) + "\n")
        print(f"written {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
