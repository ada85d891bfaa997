"""Adam refinement of (L, K[, K_u]) around the shipped gains (opt.py's objective and
parametrisation; L-BFGS-B stalled there: the gradient is 1e4-1e5 at f ~ 100, the
near-defective eigenvalue pairs and the grid maxima make the objective sharp, and the line
search gave up).  Adam's per-parameter step normalisation copes with the scales.
Every iterate's (worst training radius, smallest grid alpha of the nominal) is recorded;
the non-dominated iterates are kept (the trade-off curve) and written with their gains.

    python adam.py MASTER --wm 1 --we 1e6 --iters 300 --lr 3e-4 --kfull --tag NAME [--init NAME.npz]
"""
import argparse, json, sys, time
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parent))
from opt import setup, Param, grid_for, DATA, objective, objective_args


def main(argv=None):
    ap = argparse.ArgumentParser()
    objective_args(ap)
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--regrid", type=int, default=40)
    ap.add_argument("--refine", action="store_true", help="refine the grid around every curve's peaks at each regrid")
    ap.add_argument("--tag", required=True)
    ap.add_argument("--init", default=None)
    ap.add_argument("--budget", type=float, default=1e9)
    a = ap.parse_args(argv)
    t0 = time.time()
    d, lp, train, held, est = setup(a.master)
    par = Param(lp, est, d["des"].sensors, a.kfull, ku=a.master == "jacobi")
    th = np.zeros(par.n)
    if a.init:
        z = np.load(DATA / a.init)
        if z["theta"].size == par.n:
            th = z["theta"].copy()
    mom, vel = np.zeros(par.n), np.zeros(par.n)
    b1, b2 = 0.9, 0.999
    front, hist = [], []
    freqs = grid_for(lp, train[0], *par.unpack(th), refine=a.refine)
    for it in range(a.iters + 1):
        if it and it % a.regrid == 0:
            freqs = grid_for(lp, train[0], *par.unpack(th), refine=a.refine)
        f, g, radii, al = objective(lp, par, train, th, freqs, a, margin_always=True)
        rw, am = max(radii), min(al.values())
        hist.append({"it": it, "f": f, "train_worst": rw, "alpha_min": am, "minus1km": radii[[p.label for p in train].index("altitude -1 km")],
                     "alpha": {k: float(v) for k, v in al.items()}, "t": time.time() - t0})
        if not any(q["train_worst"] <= rw and q["alpha_min"] >= am for q in front):
            front = [q for q in front if not (rw <= q["train_worst"] and am >= q["alpha_min"])]
            front.append({"it": it, "train_worst": rw, "alpha_min": am, "theta": th.copy(), "alpha": hist[-1]["alpha"]})
        if it % 10 == 0 or it == a.iters:
            print(f"it {it} t {time.time() - t0:.0f}s f {f:.4g} train worst {rw:.5f} (-1 km {hist[-1]['minus1km']:.5f}) alpha_min {am:.3f} ",
                  {k: round(v, 3) for k, v in al.items()}, flush=True)
            save(a, par, th, hist, front)
        if it == a.iters or time.time() - t0 > a.budget:
            break
        mom = b1 * mom + (1 - b1) * g
        vel = b2 * vel + (1 - b2) * g * g
        mh, vh = mom / (1 - b1 ** (it + 1)), vel / (1 - b2 ** (it + 1))
        th = th - a.lr * mh / (np.sqrt(vh) + 1e-12)
    save(a, par, th, hist, front)
    print("front:", [(q["it"], round(q["train_worst"], 5), round(q["alpha_min"], 3)) for q in sorted(front, key=lambda q: q["train_worst"])])
    return 0


def save(a, par, th, hist, front):
    L, K, Ku = par.unpack(th)
    np.savez(DATA / f"{a.tag}.npz", theta=th, L=L, K=K, Ku=Ku, hist=json.dumps(hist), args=json.dumps(vars(a)))
    fr = sorted(front, key=lambda q: q["train_worst"])
    np.savez(DATA / f"{a.tag}_front.npz", thetas=np.array([q["theta"] for q in fr]),
             meta=json.dumps([{k: v for k, v in q.items() if k != "theta"} for q in fr]))


if __name__ == "__main__":
    sys.exit(main())
