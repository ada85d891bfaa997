"""Reproduce the robust-controller prototype for smartwing-fmu (see REPORT in the final message).

Pipeline per altitude and timing class (master):
 1. design plant = 30-mode truth plant + the sensors' Butterworth low-passes, ZOH at h = 1 ms,
    with the sampled-sensor structure y_k = C x_k (+ one extra input delay for jacobi);
 2. measurements: gyro + the 4 accelerometer combinations orthogonal to modes 5..10 (the
    ~24 Hz and ~43 Hz aeroelastic modes: a spatial filter blinding them);
 3. discrete H-infinity (slycot sb10dd, gamma bisection), w = [input disturbance d (2),
    sensor noise n (5, unit = noise std)], z = [W_u(z) u (2), 1e-3 Q^1/2 x_design (21)],
    u in units of 100 V, W_u = ((s/(2pi 30) + 1)/(s/(2pi 2000) + 1))^2 (Tustin);
 4. balanced truncation of the stable part of the controller to order 60;
 5. multi-model refinement: L-BFGS on sum over the nominal + 18 plants of
    hinge(|z_i| - 0.998)^2 over the closed-loop eigenvalues (analytic eigenvalue gradients),
    i.e. a design ON the evaluation family (in-sample);
 6. evaluation with builder.control.estimator.sensor_loop_matrix (the project's loop matrix).
usage:  run.py eval  [alts]      re-evaluate saved best_<alt>.npz (fast, ~10 s per altitude)
        run.py check ALT MASTER  redo one design and compare with the saved one
        run.py design [alts]     redo the whole pipeline (about 4-5 min per altitude and master)
"""
import os as _os
from pathlib import Path as _Path
HERE = _Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DATA = _Path(_os.environ.get("SMARTWING_PROTO_DATA", HERE / "data"))
import sys
sys.path.insert(0, str(HERE))
from mm import *
from hrun import design as hinf_design

MASTERS = ("gauss-seidel", "jacobi")

# the refinement schedules actually run: list of (training set, L-BFGS iterations), warm-started in turn.
# "all" = nominal + 18 plants (in-sample); "wings" = nominal + the 14 perturbed wings (flight changes held out);
# "+gm" adds 4 gain-scaled copies of the nominal plant (both electrodes x0.75 / x1.33, electrode 1 x0.75,
# electrode 2 x1.33) to hold a gain margin.
SCHEDULE = {(40200, "gauss-seidel"): [("all", 80), ("all+gm", 80)], (40200, "jacobi"): [("all", 80), ("all+gm", 80)],
            (36500, "gauss-seidel"): [("all", 80), ("wings", 80), ("wings+gm", 100)],
            (36500, "jacobi"): [("wings", 100), ("wings+gm", 100)],
            (38500, "gauss-seidel"): [("all", 100)], (38500, "jacobi"): [("wings+gm", 100)]}
GM = [np.diag([0.75, 0.75]), np.diag([1.33, 1.33]), np.diag([0.75, 1.0]), np.diag([1.0, 1.33])]

def refine(alt, master, order=60, r0=0.998, D=None):
    D = D or load(alt)
    hinf_design(alt, master, blind=True, D=D, save=True, verbose=True)
    z = np.load(DATA / f"hinf_full_{master}_{alt}.npz")
    Ak, Bn, Ck, Dn, Vs, sig = z["Ak"], z["Bn"], z["Ck"], z["Dn"], float(z["Vs"]), z["sig"]
    Ar, Br, Cr, Dr, _ = reduce_ctrl(Ak, Bn, Ck, Dn, order)      # order 60 (+2 states for the held command)
    pd = plant_data(family(D))
    th = None
    for train, maxiter in SCHEDULE.get((alt, master), [("wings", 100), ("wings+gm", 100)]):
        base, gm = train.split("+")[0], train.endswith("+gm")
        sel = pd if base == "all" else pd[:15]
        if gm:
            lab0, Phi0, Gam0, C0 = pd[0]
            sel = sel + [("gain", Phi0, Gam0 @ g, C0) for g in GM]
        opt = MM(sel, Ar.shape[0], 2, 11, np.diag(1 / sig), Vs, master, r0=r0)
        th = opt.pack(Ar, Br, Cr, Dr) if th is None else th
        res = so.minimize(opt.fg, th, jac=True, method="L-BFGS-B", options=dict(maxiter=maxiter, maxfun=2 * maxiter))
        th = res.x
    Ac, Bc, Cc, Dc = opt.unpack(th)
    return to_form(Ac, Bc @ np.diag(sig), Cc / Vs, Dc @ np.diag(sig) / Vs, sig, Vs)

def table(alt, ctrls, D=None):
    D = D or load(alt)
    fam = family(D)
    for master in MASTERS:
        t = time.time()
        rows = evaluate(ctrls[master], fam, master)
        r = np.array([x for _, x in rows])
        print(f"{alt} {master:12s} order {ctrls[master]['Ae'].shape[0]}: nominal {r[0]:.4f}  worst {r.max():.4f}  "
              f"stable {(r < 1).sum()}/{r.size}  (14 perturbed wings: {(r[1:15] < 1).sum()}/14, worst {r[1:15].max():.4f}; "
              f"4 flight changes: {(r[15:] < 1).sum()}/4)  eval {time.time() - t:.1f}s", flush=True)
        for lab, x in rows:
            print(f"      {lab:22s} {x:.4f}")
        from analysis import margins, roll_response
        system = sensor_system(D["des"].truth_plant, D["des"].sensors)
        mg = margins(ctrls[master], system, master)
        print("    nominal disk margins (alpha, GM dB, PM deg, at Hz):",
              {k: (round(mg[k]["alpha"], 3), round(mg[k]["gain_margin_dB"], 2), round(mg[k]["phase_margin_deg"], 1),
                   round(mg[k]["frequency_Hz"], 1)) for k in ("electrode_1", "electrode_2", "all_electrodes", "actuation_all", "gyro")})
        print("    nominal roll: dP(0) = 0.1 rad/s ->", {k: round(float(v), 4) for k, v in roll_response(ctrls[master], system, master).items()}, flush=True)

def load_best(alt):
    z = np.load(DATA / f"best_{alt}.npz")
    return {m: {k: z[f"{m}_{k}"] for k in ("Ae", "Ly", "Bh", "Kc", "K_u")} for m in MASTERS}

if __name__ == "__main__":
    mode = sys.argv[1] if len(sys.argv) > 1 else "eval"
    if mode == "check":          # redo one (alt, master) and compare with the saved best, without overwriting
        alt, master = int(sys.argv[2]), sys.argv[3]
        t = time.time(); D = load(alt)
        c = refine(alt, master, D=D)
        r = np.array([x for _, x in evaluate(c, family(D), master)])
        b = np.array([x for _, x in evaluate(load_best(alt)[master], family(D), master)])
        print(f"check {alt} {master}: redo worst {r.max():.4f} stable {(r < 1).sum()}/{r.size}; saved worst {b.max():.4f} "
              f"stable {(b < 1).sum()}/{b.size}; max |diff| {np.abs(r - b).max():.2e}; {time.time() - t:.0f}s")
        sys.exit(0)
    alts = [int(a) for a in sys.argv[2:]] or [40200, 36500]
    for alt in alts:
        if mode == "design":
            t = time.time()
            D = load(alt)
            ctrls = {m: refine(alt, m, D=D) for m in MASTERS}
            np.savez(DATA / f"best_{alt}.npz", **{f"{m}_{k}": v for m in MASTERS for k, v in ctrls[m].items()})
            print("design time", time.time() - t)
        else:
            ctrls = load_best(alt)
        table(alt, ctrls)
