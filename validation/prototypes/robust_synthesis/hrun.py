"""H-infinity design (blinded accelerometer combos + rising effort weight) at an altitude, evaluated on the family."""
import os as _os
from pathlib import Path as _Path
HERE = _Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DATA = _Path(_os.environ.get("SMARTWING_PROTO_DATA", HERE / "data"))
from mm import *
def design(alt, master, blind=True, Vs=100., k0=1., f1=30., f2=2000., order=2, wn=1., wd=1., eps=1e-3, D=None, save=True, verbose=True, wr=0.0, tag=''):
    D = D or load(alt); des = D["des"]
    tp = des.truth_plant
    syst = sensor_system(tp, des.sensors)
    sig = des.sensors.noise_std(H)
    Qh = sqrtpsd(des.rss.Q); nt = tp.n_modes
    idx = np.r_[0, 1:11, 1 + nt:1 + nt + 10]
    Wfull = np.zeros((21, 1 + 2 * nt)); Wfull[:, idx] = Qh
    if wr > 0:
        e0 = np.zeros((1, 1 + 2 * nt)); e0[0, 0] = wr / eps
        Wfull = np.vstack([Wfull, e0])
    shapes = des.sensors.surface_rows @ tp.right
    acc = np.flatnonzero(des.sensors.accelerometers)
    if blind:
        Nm = la.null_space(shapes[acc][:, 4:10].T).T
        Mfull = np.zeros((1 + Nm.shape[0], 11)); Mfull[0, 0] = 1.0; Mfull[1:, acc] = Nm
        sigm = np.r_[sig[0], np.full(Nm.shape[0], sig[acc[0]])]
    else:
        Mfull, sigm = np.eye(11), sig
    sysm = dataclasses.replace(syst, C=Mfull @ syst.C, D=Mfull @ syst.D)
    Ag, Bg, Cg = sampled_plant(sysm, master)
    wu = tustin_weight(k0, f1, f2, 2, order=order)
    A, B, C, Dm = generalized_w(Ag, Bg, Cg, sigm, Vs, eps, Wfull, 1 + 2 * nt, wu, wn=wn, wd=wd)
    t = time.time()
    g, Ak, Bk, Ck, Dk = hinf(A, B, C, Dm, 2, Cg.shape[0])
    Tn = np.diag(1 / sigm) @ Mfull @ np.diag(sig)
    Bn, Dn = Bk @ Tn, Dk @ Tn
    if save:
        np.savez(DATA / f"hinf_full_{master}_{alt}{tag}.npz", Ak=Ak, Bn=Bn, Ck=Ck, Dn=Dn, Vs=Vs, sig=sig, gamma=g)
    ctrl = to_form(Ak, Bn, Ck, Dn, sig, Vs)
    fam = family(D)
    rows = evaluate(ctrl, fam, master)
    r = np.array([x for _, x in rows])
    if verbose:
        print(alt, master, "blind" if blind else "all", "gamma %.3g order %d" % (g, Ak.shape[0] + 2), "nominal %.4f worst %.4f stable %d/%d perturbed-wings-stable %d/14" % (r[0], r.max(), (r < 1).sum(), r.size, (r[1:15] < 1).sum()), "%.1fs" % (time.time() - t), flush=True)
        print("   ", " ".join("%.3f" % x for x in r))
    return ctrl, rows, g
if __name__ == "__main__":
    alt = int(sys.argv[1])
    D = load(alt)
    print("unstable open loop", [np.round(l, 1) for l in np.linalg.eigvals(sensor_system(D["des"].truth_plant, D["des"].sensors).A) if l.real > 0 and l.imag >= 0])
    for master in sys.argv[2].split(","):
        for kw in eval(sys.argv[3]):
            try:
                design(alt, master, D=D, **kw)
            except Exception as e:
                print(alt, master, kw, "fail", e, flush=True)
