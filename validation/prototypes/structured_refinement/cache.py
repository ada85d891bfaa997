"""Build and pickle the default design, the shipped 1 ms loops of both classes and the
rebuilt wings (14 perturbed + altitude +-1 km + Mach +-0.05): /tmp/structured_refinement/plants.pkl.
`cache.py meshes` adds the 12x36 and 20x60 meshes (meshes.pkl)."""
import os, pickle, sys, time
from pathlib import Path
DATA = Path(os.environ.get("SR_DATA", "/tmp/structured_refinement"))
DATA.mkdir(parents=True, exist_ok=True)
t0 = time.time()
from builder import config
from builder.aero.aeroelastic import build_aeroelastic
from builder.control.design import design_controller, loop_for
cfg = config.load_default()
model = build_aeroelastic(cfg)
if len(sys.argv) > 1 and sys.argv[1] == "meshes":
    from validation.common import other_mesh_wing
    out = {}
    for nx, ny in ((12, 36), (20, 60)):
        _, plant, sm = other_mesh_wing(cfg, nx, ny)
        out[f"mesh {nx}x{ny}"] = (plant, sm)
        print(nx, ny, time.time() - t0, flush=True)
    pickle.dump(out, open(DATA / "meshes.pkl", "wb"))
    sys.exit(0)
des = design_controller(cfg, model, ladder=True)
print("design", time.time() - t0, flush=True)
from validation.flight_point_study import _family
fam = _family(cfg, model)
print("family", time.time() - t0, flush=True)
loops = {m: loop_for(cfg, des, 1e-3, m) for m in ("gauss-seidel", "jacobi")}
pickle.dump({"cfg": cfg, "des": des, "fam": fam, "loops": loops}, open(DATA / "plants.pkl", "wb"))
print("done", time.time() - t0, flush=True)
