"""Score a controller (the shipped one or a refined npz) with the project's own loop and
margin code (builder.control.estimator: truth_stability, truth_margins, noise_response;
validation.robustness_targets: _lagged_loop, _manoeuvre), as validation.robustness_targets does.

    python score.py MASTER [FILE.npz|shipped] [--out FILE.json] [--meshes]

The refined gains enter through the shipped Estimator and SampledLoop (dataclasses.replace:
L, K_u) and estimator_gain (the full K on the estimate: builder.control.estimator's
estimator_gain replaced by a function returning K for the scored loop).
Training plants (in-sample): nominal 30-mode truth, 14 perturbed wings, altitude +-1 km.
Held out: Mach +-0.05, the ladder's 60/120/378-mode plants, the 12x36 / 20x60 meshes
(--meshes, from cache.py meshes), 0.5 ms actuator lag, the GS law under Jacobi timing,
the margins on the 378-mode plant and on the perturbed wings.
"""
import argparse, dataclasses, json, os, pickle, sys, time
from pathlib import Path
import numpy as np

DATA = Path(os.environ.get("SR_DATA", "/tmp/structured_refinement"))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("master")
    ap.add_argument("ctrl", nargs="?", default="shipped")
    ap.add_argument("--out", default=None)
    ap.add_argument("--meshes", action="store_true")
    a = ap.parse_args(argv)
    t0 = time.time()
    import builder.control.estimator as E
    from validation.robustness_targets import _lagged_loop, _manoeuvre, _rho
    from builder.control.margins import alpha_for
    d = pickle.load(open(DATA / "plants.pkl", "rb"))
    des, fam, loops, cfg = d["des"], d["fam"], d["loops"], d["cfg"]
    loop, est = loops[a.master]
    orig_gain = E.estimator_gain
    if a.ctrl != "shipped":
        z = np.load(a.ctrl)
        est = dataclasses.replace(est, L=z["L"])
        loop = dataclasses.replace(loop, K_u=z["Ku"] if a.master == "jacobi" else loop.K_u)
        Kfull = z["K"]
        E.estimator_gain = lambda lp, n_design, n_est, n_states=None: Kfull.copy()
    red = des.reduced
    rho = lambda p, sm, lp=loop: E.truth_stability(p, sm, est, lp, red)["spectral_radius"]
    out = {"master": a.master, "ctrl": a.ctrl}
    tr = {"nominal (30-mode truth)": rho(des.truth_plant, des.sensors)}
    ho = {}
    for lab, p, sm, kind in fam:
        (tr if (kind == "family" or lab.startswith("altitude")) else ho)[lab] = rho(p, sm)
    for p in des.ladder[1:]:
        ho[f"ladder {p.n_modes} modes"] = rho(p, des.sensors)
    if a.meshes and (DATA / "meshes.pkl").exists():
        for lab, (p, sm) in pickle.load(open(DATA / "meshes.pkl", "rb")).items():
            ho[lab] = rho(p, sm)
    fam14 = [(lab, p, sm) for lab, p, sm, kind in fam if kind == "family"]
    worst = max(fam14, key=lambda t: tr[t[0]])
    for lab, p, sm in (("nominal", des.truth_plant, des.sensors), (worst[0], worst[1], worst[2])):
        ho[f"lag 0.5 ms, {lab}"] = _rho(_lagged_loop(p, sm, est, loop, red, 5e-4))
        if a.master == "gauss-seidel":
            ho[f"GS law under Jacobi timing, {lab}"] = rho(p, sm, dataclasses.replace(loop, master="jacobi"))
    out["train"], out["heldout"] = tr, ho
    out["train_worst"], out["train_stable_0999"] = max(tr.values()), sum(v <= 0.999 for v in tr.values())
    out["train_stable"] = sum(v < 1 for v in tr.values())
    out["heldout_worst"], out["heldout_stable"] = max(ho.values()), sum(v < 1 for v in ho.values())
    out["n_train"], out["n_heldout"] = len(tr), len(ho)
    mg = {}
    for lab, p, sm in (("nominal 378-mode", des.ladder[-1], des.sensors), (f"worst perturbed ({worst[0]})", worst[1], worst[2])):
        r = E.truth_margins(p, sm, est, loop, red, points=1200)
        mg[lab] = {k: {"alpha": v["alpha"], "dB": v["gain_margin_dB"], "deg": v["phase_margin_deg"], "Hz": v["frequency_Hz"]}
                   for k, v in r["margins"].items()}
    fm = {}
    for lab, p, sm in fam14:
        r = E.truth_margins(p, sm, est, loop, red, points=700)
        k, v = min(r["margins"].items(), key=lambda kv: kv[1]["alpha"])
        fm[lab] = {"break": k, "alpha": v["alpha"], "dB": v["gain_margin_dB"], "deg": v["phase_margin_deg"]}
    out["margins"] = mg
    out["family_margin_worst"] = min(fm.items(), key=lambda kv: kv[1]["alpha"])
    out["alpha_target"] = alpha_for(6.0, 45.0)
    nr = E.noise_response(des.truth_plant, des.sensors, est, loop, red)
    out["roll_rate_noise_of_command"] = nr["roll_rate_std_rad_per_s"] / cfg.roll.rate
    out["voltage_std_V"] = nr["voltage_std_V"]
    try:
        out["manoeuvre"] = _manoeuvre(des.truth_plant, des.sensors, est, loop, red)
    except Exception as exc:  # noqa
        out["manoeuvre"] = str(exc)
    out["seconds"] = time.time() - t0
    E.estimator_gain = orig_gain
    s = json.dumps(out, indent=1, default=float)
    if a.out:
        Path(a.out).write_text(s + "\n")
    print(f"{a.master} {a.ctrl}: train worst {out['train_worst']:.5f} ({out['train_stable_0999']}/{out['n_train']} <= 0.999, "
          f"{out['train_stable']} < 1), -1 km {tr['altitude -1 km']:.5f}; held-out worst {out['heldout_worst']:.5f} "
          f"({out['heldout_stable']}/{out['n_heldout']} stable)")
    for k, v in ho.items():
        print(f"   held-out {k}: {v:.5f}")
    for lab, m in mg.items():
        print("  ", lab, "  ".join(f"{k} {v['dB']:.2f} dB/{v['deg']:.1f} deg" for k, v in m.items()))
    print("   family worst margin", out["family_margin_worst"])
    print(f"   roll noise {out['roll_rate_noise_of_command']:.4f} of command; manoeuvre {out['manoeuvre']}; {out['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
