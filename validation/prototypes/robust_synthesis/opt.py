"""multi-model refinement of the (reduced) H-infinity controller on the family; saves best_<alt>_<master>.npz pieces."""
import os as _os
from pathlib import Path as _Path
HERE = _Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DATA = _Path(_os.environ.get("SMARTWING_PROTO_DATA", HERE / "data"))
from mm import *
alt, master, order, maxiter = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
train = sys.argv[5] if len(sys.argv) > 5 else "all"
r0 = float(sys.argv[6]) if len(sys.argv) > 6 else 0.995
t0 = time.time()
D = load(alt); des = D["des"]
fam = family(D)
z = np.load(DATA / f"hinf_full_{master}_{alt}.npz"); Ak, Bn, Ck, Dn, Vs, sig = z["Ak"], z["Bn"], z["Ck"], z["Dn"], float(z["Vs"]), z["sig"]
if order < Ak.shape[0]:
    Ar, Br, Cr, Dr, _ = reduce_ctrl(Ak, Bn, Ck, Dn, order)
else:
    Ar, Br, Cr, Dr = Ak, Bn, Ck, Dn
import os
if os.environ.get("WARM"):
    w = np.load(os.environ["WARM"])
    Ar, Br, Cr, Dr = w["Ac"], w["Bc"] @ np.diag(sig), w["Cc"] / Vs, w["Dc"] @ np.diag(sig) / Vs
    print("warm start from", os.environ["WARM"])
pd = plant_data(fam)
GM = [("gain all x0.75", np.diag([0.75, 0.75])), ("gain all x1.33", np.diag([1.33, 1.33])),
      ("gain e1 x0.75", np.diag([0.75, 1.0])), ("gain e2 x1.33", np.diag([1.0, 1.33]))]
ngm = 0
if train.endswith("+gm"):
    lab0, Phi0, Gam0, C0 = pd[0]
    pd = pd + [(l, Phi0, Gam0 @ g, C0) for l, g in GM]
    ngm = len(GM)
    train = train[:-3]
if train == "all":
    tr = list(range(len(pd)))
elif train == "wings":
    tr = list(range(15)) + list(range(len(pd) - ngm, len(pd)))
else:   # hold out: e36, sensor gains, mach changes
    hold = {"e36 x 1.1", "e36 x 0.9", "sensor gains x 1.05", "sensor gains x 0.95", "mach +0.05", "mach -0.05"}
    tr = [i for i, (lab, *_) in enumerate(pd) if lab not in hold]
if ngm and train == "hold": pass
S = np.diag(1 / sig)
opt = MM([pd[i] for i in tr], Ar.shape[0], 2, 11, S, Vs, master, r0=r0)
th0 = opt.pack(Ar, Br, Cr, Dr)
full = MM(pd[:len(pd) - ngm] if ngm else pd, Ar.shape[0], 2, 11, S, Vs, master)
fullgm = MM(pd, Ar.shape[0], 2, 11, S, Vs, master)
r = full.radii(th0); print("start order %d worst %.4f stable %d/%d" % (Ar.shape[0], r.max(), (r < 1).sum(), r.size), flush=True)
best = [np.inf, th0]
it = [0]
def cb(th):
    it[0] += 1
    if it[0] % 10 == 0:
        r = full.radii(th)
        print(" it %d worst %.4f stable %d/%d  t %.0fs" % (it[0], r.max(), (r < 1).sum(), r.size, time.time() - t0), flush=True)
res = so.minimize(opt.fg, th0, jac=True, method="L-BFGS-B", callback=cb, options=dict(maxiter=maxiter, maxfun=maxiter * 2))
th = res.x
r = full.radii(th)
Ac, Bc, Cc, Dc = full.unpack(th)
# verify with the project's loop matrix
ctrl = to_form(Ac, Bc @ np.diag(sig), Cc / Vs, Dc @ np.diag(sig) / Vs, sig, Vs)
rv = np.array([x for _, x in evaluate(ctrl, fam, master)])
labs = [l for l, *_ in pd][:len(fam)]
print('radii incl. gain copies:', np.round(fullgm.radii(th), 4))
print("final f %.3g worst %.4f stable %d/%d (verify %.4f, %d)" % (res.fun, r.max(), (r < 1).sum(), r.size, rv.max(), (rv < 1).sum()), "time %.0fs" % (time.time() - t0))
for l, x, i in zip(labs, rv, range(len(labs))):
    print("   %-22s %.4f %s" % (l, x, "" if i in tr else "(held out)"))
np.savez(os.environ.get("OUT", DATA / f"opt_{alt}_{master}_{order}_{train}.npz"), **ctrl, Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc, radii=rv, labels=labs)
