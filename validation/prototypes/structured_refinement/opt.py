"""L-BFGS-B refinement of (L, K[, K_u]) around the shipped gains.

    python opt.py MASTER --wm 1 --r0 0.998 --alpha 0.85 --chunks 8 --iters 30 --tag NAME [--kfull] [--init FILE]

objective = We * sum_{training plants} sum_{|z|>r0} (|z| - r0)^2
          + Wm * sum_{breaks, grid f} hinge(curve_b(f) - 1/alpha_t)^2    (nominal 30-mode truth plant)
Training plants: nominal, the 14 perturbed wings, altitude +-1 km (17).  Mach +-0.05 are
not in it (held out).  The frequency grid (400 log points + plant and controller poles) is
rebuilt between chunks.  Writes /tmp/structured_refinement/NAME.npz (L, K, Ku, history).
"""
import argparse, json, os, pickle, sys, time
from pathlib import Path
import numpy as np
import scipy.linalg as la
import scipy.optimize as so
sys.path.insert(0, str(Path(__file__).resolve().parent))
from lib import Loop, Plant, H, frequency_grid

DATA = Path(os.environ.get("SR_DATA", "/tmp/structured_refinement"))
TRAIN_KINDS = ("family",)
TRAIN_EXTRA = ("altitude +1 km", "altitude -1 km")


def setup(master):
    d = pickle.load(open(DATA / "plants.pkl", "rb"))
    des, fam, loops = d["des"], d["fam"], d["loops"]
    loop, est = loops[master]
    lp = Loop(est, loop, des.reduced, master)
    train = [Plant("nominal", des.truth_plant, des.sensors, est)]
    held = []
    for lab, p, sm, kind in fam:
        (train if (kind in TRAIN_KINDS or lab in TRAIN_EXTRA) else held).append(Plant(lab, p, sm, est))
    return d, lp, train, held, est


class Param:
    def __init__(self, lp, est, sensors, kfull=False, ku=False):
        self.lp = lp
        _, (dd, _) = la.matrix_balance(est.Phi, permute=False, separate=True)
        sig = sensors.noise_std(H)
        self.sL = dd[:, None] / sig[None, :]
        self.sL *= np.abs(lp.L0 / self.sL).max()
        self.maskK = np.ones_like(lp.K0, bool) if kfull else (lp.K0 != 0)
        self.sK = np.ones_like(lp.K0) / dd[None, :]
        self.sK *= np.abs(lp.K0 / self.sK).max()
        self.ku = ku
        self.nL, self.nK = lp.L0.size, int(self.maskK.sum())
        self.n = self.nL + self.nK + (lp.m * lp.m if ku else 0)

    def unpack(self, th):
        lp = self.lp
        L = lp.L0 + self.sL * th[:self.nL].reshape(lp.L0.shape)
        K = lp.K0.copy()
        K[self.maskK] += (self.sK[self.maskK] * th[self.nL:self.nL + self.nK])
        Ku = lp.Ku0 + (th[self.nL + self.nK:].reshape(lp.m, lp.m) * 0.1 if self.ku else 0.0)
        return L, K, Ku

    def pack_grad(self, GL, GK, GKu):
        g = [(GL * self.sL).ravel(), (GK * self.sK)[self.maskK]]
        if self.ku:
            g.append(GKu.ravel() * 0.1)
        return np.concatenate(g)


def grid_for(lp, nominal, L, K=None, Ku=None, refine=False):
    """400 log points + the plant's and the controller's pole frequencies; refine: 40 more
    points around the 6 highest peaks of every break's curve (margins.refine_grid, as
    truth_margins does) - without it the optimiser pushed a sharp ~155 Hz peak between
    grid points (surrogate 0.70-0.75, scored 0.55-0.61 at the both-electrode input break)."""
    Ae = (np.eye(lp.ne) - L @ lp.C) @ lp.Phi
    lamc = np.log(np.linalg.eigvals(Ae).astype(complex) + 1e-300) / H
    f = frequency_grid(H, (np.linalg.eigvals(nominal.A), lamc), 400)
    if refine:
        from builder.control.margins import refine_grid
        lp.margin_term(nominal, L, K, Ku, f, 1.0, grad=False)
        f2 = f
        for cv in lp.last_curves.values():
            f2 = np.union1d(f2, refine_grid(f, cv, worst=6, points=25))
        f = f2
    return f


def objective_args(ap):
    """The arguments of the objective both drivers (this L-BFGS-B one and adam.py) take."""
    ap.add_argument("master")
    ap.add_argument("--wm", type=float, default=1.0)
    ap.add_argument("--we", type=float, default=1e6)
    ap.add_argument("--r0", type=float, default=0.998)
    ap.add_argument("--alpha", type=float, default=0.85)
    ap.add_argument("--kfull", action="store_true")


def objective(lp, par, train, th, freqs, a, margin_always=False):
    """(f, packed gradient, radii, alphas) of the module docstring's objective at th: the
    eigenvalue hinge over the training plants (weight a.we) and the margin surrogate of the
    nominal on freqs (weight a.wm; computed at a.wm = 0 only with margin_always, else alphas
    None)."""
    L, K, Ku = par.unpack(th)
    f, GL, GK, GKu = 0.0, np.zeros_like(L), np.zeros_like(K), np.zeros_like(lp.Ku0)
    radii, al = [], None
    for p in train:
        rho, fe, gr = lp.eig_term(p, L, K, Ku, a.r0)
        radii.append(rho)
        f += a.we * fe
        if gr is not None:
            GL += a.we * gr[0]; GK += a.we * gr[1]; GKu += a.we * gr[2]
    if a.wm > 0 or margin_always:
        fm, al, gr = lp.margin_term(train[0], L, K, Ku, freqs, 1.0 / a.alpha)
        f += a.wm * fm
        if gr is not None:
            GL += a.wm * gr[0]; GK += a.wm * gr[1]; GKu += a.wm * gr[2]
    return f, par.pack_grad(GL, GK, GKu), radii, al


def main(argv=None):
    ap = argparse.ArgumentParser()
    objective_args(ap)
    ap.add_argument("--chunks", type=int, default=8)
    ap.add_argument("--iters", type=int, default=30)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--init", default=None)
    ap.add_argument("--budget", type=float, default=1e9, help="wall seconds")
    a = ap.parse_args(argv)
    t0 = time.time()
    d, lp, train, held, est = setup(a.master)
    par = Param(lp, est, d["des"].sensors, a.kfull, ku=a.master == "jacobi")
    th = np.zeros(par.n)
    if a.init:
        z = np.load(a.init)
        th = z["theta"] if z["theta"].size == par.n else th
    ct = 1.0 / a.alpha
    tag = a.tag or f"{a.master}_wm{a.wm:g}"
    hist = []

    def fg(th):
        return objective(lp, par, train, th, fg.freqs, a)[:2]

    def report(th, chunk):
        L, K, Ku = par.unpack(th)
        rt = [lp.eig_term(p, L, K, Ku, a.r0, grad=False)[0] for p in train]
        rh = {p.label: lp.eig_term(p, L, K, Ku, a.r0, grad=False)[0] for p in held}
        _, al, _ = lp.margin_term(train[0], L, K, Ku, grid_for(lp, train[0], L), ct, grad=False)
        row = {"chunk": chunk, "t": time.time() - t0, "train_worst": max(rt), "train_stable_0999": int(sum(r <= 0.999 for r in rt)),
               "minus1km": rt[[p.label for p in train].index("altitude -1 km")], "held": rh,
               "alpha": {k: float(v) for k, v in al.items()}, "alpha_min": float(min(al.values())),
               "dL_rel": float(np.abs(L - lp.L0).max() / np.abs(lp.L0).max()), "dK_rel": float(np.abs(K - lp.K0).max() / np.abs(lp.K0).max())}
        hist.append(row)
        print(json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in row.items() if k not in ("held", "alpha")}),
              {k: round(v, 3) for k, v in row["alpha"].items()}, {k: round(v, 5) for k, v in rh.items()}, flush=True)
        L, K, Ku = par.unpack(th)
        np.savez(DATA / f"{tag}.npz", theta=th, L=L, K=K, Ku=Ku, hist=json.dumps(hist), args=json.dumps(vars(a)))

    report(th, 0)
    for c in range(a.chunks):
        fg.freqs = grid_for(lp, train[0], par.unpack(th)[0])
        r = so.minimize(fg, th, jac=True, method="L-BFGS-B", options={"maxiter": a.iters, "maxcor": 30})
        th = r.x
        print(f"chunk {c + 1}: f = {r.fun:.4g}, nit {r.nit}, nfev {r.nfev}, {r.message}", flush=True)
        report(th, c + 1)
        if time.time() - t0 > a.budget:
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
