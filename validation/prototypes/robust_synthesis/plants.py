"""Cache the nominal design and the 14 perturbed truth plants + sensor models (pickle)."""
import os as _os
from pathlib import Path as _Path
HERE = _Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DATA = _Path(_os.environ.get("SMARTWING_PROTO_DATA", HERE / "data"))
import dataclasses, pickle, sys, time
sys.path.insert(0, str(ROOT))
from validation.common import wing_design
from validation.cases.parametric_robustness import perturbed_plants
from builder.aero.aeroelastic import build_aeroelastic
from builder.control.design import truth_and_design
from builder.control.sensors import sensor_model

t0 = time.time()
ALT = float(sys.argv[1]) if len(sys.argv) > 1 else None
if ALT is None:
    cfg, model, des = wing_design(False)
else:
    from builder import config as _c
    from builder.control.parametric import flight_condition
    from builder.control.design import design_controller
    cfg = _c.load_default()
    cfg = dataclasses.replace(cfg, flight=flight_condition(cfg.flight.mach, ALT))
    model = build_aeroelastic(cfg)
    des = design_controller(cfg, model)
print("design", time.time() - t0, flush=True)
out = {"cfg": cfg, "des": des, "plants": []}
for label, plant, sm in perturbed_plants(cfg, model):
    out["plants"].append((label, plant, sm))
    print(label, time.time() - t0, flush=True)
# altitude +-1 km, mach +-0.05
for lab, fl in [("alt +1 km", dict(altitude=cfg.flight.altitude + 1000)), ("alt -1 km", dict(altitude=cfg.flight.altitude - 1000)),
                ("mach +0.05", dict(mach=cfg.flight.mach + 0.05)), ("mach -0.05", dict(mach=cfg.flight.mach - 0.05))]:
    try:
        from builder.control.parametric import flight_condition as flight_at
        M = fl.get("mach", cfg.flight.mach); z = fl.get("altitude", cfg.flight.altitude)
        pcfg = dataclasses.replace(cfg, flight=flight_at(M, z))
        pmodel = build_aeroelastic(pcfg)
        plant, _, _ = truth_and_design(pcfg, pmodel)
        out["plants"].append((lab, plant, sensor_model(pcfg, pmodel)))
        print(lab, time.time() - t0, flush=True)
    except Exception as e:
        print("fail", lab, e)
out["ladder"] = des.ladder
DATA.mkdir(parents=True, exist_ok=True)
pickle.dump(out, open(DATA / f"plants_{int(ALT) if ALT else 30000}.pkl", "wb"))
print("done", time.time() - t0)
