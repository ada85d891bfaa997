"""Wall time of the envelope map (`smartwing build --envelope-map`): the frozen-point
design and truth-plant check of every point of the default wing's [envelope] grid
(builder.control.envelope.envelope_map; 6 x 13 = 78 points, each one task) in this
process, and on a Dask LocalCluster of 1 and of 2 single-threaded workers, in the same
run, from the same parametric model (the build's ladder: every mode below 5 kHz).

    python benchmarks/envelope_map.py        # writes benchmarks/results/envelope.json

The map's time includes the cluster's start and stop and the scatter of the shared model
(the slimmed basis: its rows at the sensors); the model itself (FE, reduction) is built
once before and not timed here (`benchmarks/build_time.py` times the build).  The three
maps must agree point for point (the same computation): checked, and the largest
difference of any spectral radius or margin is reported.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def main() -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    from builder.control.envelope import envelope_map, holding_altitudes, plot_envelope_map, serial_map
    from builder.control.parametric import parametric_model
    from builder.study.cluster import dask_mapper

    cfg = config.load_default()
    t0 = time.perf_counter()
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model, ladder=True)
    par = parametric_model(model, des.ladder[-1])
    setup = time.perf_counter() - t0
    runs, maps = {}, {}
    for name, mapper in (("in_process", serial_map), ("workers_1", dask_mapper(1)), ("workers_2", dask_mapper(2))):
        t = time.perf_counter()
        maps[name] = envelope_map(cfg, par, des.sensors, mapper)
        wall = time.perf_counter() - t
        per = sorted(r["seconds"] for r in maps[name]["rows"])
        runs[name] = {"points": len(per), "wall_s": round(wall, 2), "points_per_min": round(60 * len(per) / wall, 1),
                      "median_point_s": round(per[len(per) // 2], 2)}
        print(name, runs[name], flush=True)
    keys = [k for k in maps["in_process"]["rows"][0] if k.startswith(("spectral_radius", "alpha"))]
    diff = max(abs(a[k] - b[k]) for other in ("workers_1", "workers_2")
               for a, b in zip(maps["in_process"]["rows"], maps[other]["rows"]) for k in keys)
    ref = maps["workers_2"]
    plot_envelope_map(ref, HERE / "results" / "envelope_map.png",
                      f"{cfg.name}: frozen-point designs over the envelope ({par.n_modes}-mode basis)")
    out = {"machine": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
           "command": "python benchmarks/envelope_map.py", "case": cfg.name,
           "grid": {"mach": ref["mach"], "altitude_m": ref["altitude_m"]}, "basis_modes": par.n_modes,
           "truth_modes": ref["truth_modes"], "model_setup_s": round(setup, 1), "runs": runs,
           "speedup_2_over_1_workers": round(runs["workers_1"]["wall_s"] / runs["workers_2"]["wall_s"], 2),
           "largest_difference_between_runs": diff,
           "holding_points": sum(r["holds"] for r in ref["rows"]),
           "lowest_holding_altitude_m": {f"{m:.4g}": z for m, z in holding_altitudes(ref).items()},
           "flutter_altitude_m": dict(zip((f"{m:.4g}" for m in ref["mach"]), ref["flutter_altitude_m"])),
           "unstable_points": [(r["mach"], r["altitude_m"]) for r in ref["rows"]
                               if max(r["spectral_radius_gauss-seidel"], r["spectral_radius_jacobi"]) >= 1.0]}
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "envelope.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0 if diff < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
