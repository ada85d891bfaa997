"""Assembly throughput: our coupled (u, v, w, phi) brick vs scikit-fem's hex8 elasticity.

Both assemble on the same tensor plate meshes (x: 0.1 m, y: 0.3 m, z: 1 mm, two elements
through the thickness) with 2x2x2 Gauss points; scikit-fem assembles the elasticity
stiffness only (K_uu, 3 DOF/node), we assemble M, K_uu, K_uphi and K_phiphi (4 DOF/node)
into CSR.  Every measurement runs in a fresh process so that its peak resident memory
(ru_maxrss) is its own; the time is the assembly alone (mesh generation excluded).

    python benchmarks/assembly_throughput.py            # all sizes, writes results/assembly.json
    python benchmarks/assembly_throughput.py --quick    # 1,000 and 40,000 elements only

Needs the 'bench' extra (scikit-fem): pip install ".[bench]".
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

SIZES = {1000: (25, 20, 2), 40000: (100, 200, 2), 160000: (200, 400, 2)}
HERE = Path(__file__).resolve().parent


def one(kind: str, nx: int, ny: int, nz: int) -> dict:
    import numpy as np
    x, y, z = np.linspace(0, 0.1, nx + 1), np.linspace(0, 0.3, ny + 1), np.linspace(0, 1e-3, nz + 1)
    if kind == "skfem":
        from skfem import Basis, ElementHex1, ElementVector, MeshHex, asm
        from skfem.models.elasticity import lame_parameters, linear_elasticity
        mesh = MeshHex.init_tensor(x, y, z)
        t0 = time.perf_counter()
        basis = Basis(mesh, ElementVector(ElementHex1()), intorder=3)      # 2x2x2 Gauss points
        K = asm(linear_elasticity(*lame_parameters(2e9, 0.29)), basis).tocsr()
        seconds = time.perf_counter() - t0
        n_qp = basis.X.shape[1]
        nnz = K.nnz
    else:
        from builder.fe.assembly import assemble
        from builder.config.library import builtin
        from builder.fe.materials import lamina
        from builder.fe.mesh import Mesh, grid
        formulation = kind.split(":")[1]
        nodes, el = grid(x, y, z)
        mesh = Mesh(nodes, el.astype(np.int64), (np.arange(len(el)) >= len(el) // 2).astype(np.int64),
                    (nx, ny, nz), {})
        tables = [lamina(builtin("pvdf_drawn"), s, p) for s, p in ((-45.0, "-z"), (45.0, "+z"))]
        c, e, eps = (np.array([t[i] for t in tables]) for i in range(3))
        t0 = time.perf_counter()
        gm = assemble(mesh, c, e, eps, np.array([1780.0, 1780.0]), formulation)
        seconds = time.perf_counter() - t0
        n_qp = 8
        nnz = gm.mass.nnz + gm.k_uu.nnz + gm.k_uphi.nnz + gm.k_phiphi.nnz
    return {"kind": kind, "elements": nx * ny * nz, "seconds": seconds, "qp_per_element": n_qp, "nnz": nnz,
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def measure(kind: str, n: int, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, __file__, "--one", kind, *map(str, SIZES[n])],
                             capture_output=True, text=True, check=True, cwd=HERE.parent)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(f"  {kind:20s} {n:7d} elements: {runs[-1]['seconds']:7.2f} s, "
              f"peak {runs[-1]['peak_rss_gib']:.2f} GiB", flush=True)
    secs = [r["seconds"] for r in runs]
    return {"kind": kind, "elements": n, "runs_s": secs, "min_s": min(secs), "median_s": statistics.median(secs),
            "elements_per_s": n / statistics.median(secs), "peak_rss_gib": max(r["peak_rss_gib"] for r in runs),
            "nnz": runs[0]["nnz"], "qp_per_element": runs[0]["qp_per_element"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--one", nargs=4, metavar=("KIND", "NX", "NY", "NZ"), help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="skip the 160,000-element mesh")
    ap.add_argument("--repeats", type=int, default=3, help="runs of ours per size (median reported)")
    ap.add_argument("--skfem-repeats", type=int, default=1, help="runs of scikit-fem per size")
    ap.add_argument("--out", default=str(HERE / "results" / "assembly.json"))
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], *map(int, args.one[1:]))))
        return 0
    sizes = [n for n in SIZES if not (args.quick and n > 40000)]
    results = []
    for n in sizes:
        results.append(measure("skfem", n, args.skfem_repeats))
        for f in ("trilinear", "incompatible"):
            results.append(measure(f"ours:{f}", n, args.repeats))
    print("\nelements  kind                  median s   elem/s     speed-up vs skfem  peak GiB")
    for n in sizes:
        sk = next(r for r in results if r["kind"] == "skfem" and r["elements"] == n)
        for r in (x for x in results if x["elements"] == n):
            print(f"{n:8d}  {r['kind']:20s} {r['median_s']:8.2f}  {r['elements_per_s']:9.0f}  "
                  f"{sk['median_s'] / r['median_s']:8.1f}x          {r['peak_rss_gib']:.2f}")
    import numpy, scipy
    env = {"python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__,
           "cpus": os.cpu_count(), "machine": platform.machine(),
           "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE")}
    try:
        import skfem
        env["scikit-fem"] = skfem.__version__
    except ImportError:
        pass
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"environment": env, "results": results}, indent=1))
    print(f"\nwritten {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
