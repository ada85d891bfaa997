"""Disk margins at the plant input and the nominal roll-rate regulation of a saved controller, and the LQG's."""
import os as _os
from pathlib import Path as _Path
HERE = _Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DATA = _Path(_os.environ.get("SMARTWING_PROTO_DATA", HERE / "data"))
from mm import *
from types import SimpleNamespace
from builder.control.margins import loop_response, disk_margins, frequency_grid, disk_margin_bound
from builder.control.estimator import start_state, estimator_gain, truth_margins
from builder.control.sampled import SampledLoop

def margins(ctrl, system, master, points=1500):
    loop = SimpleNamespace(K_u=ctrl["K_u"], h=H, master=master)
    lam = np.linalg.eigvals(system.A)
    f = frequency_grid(H, (lam,), points)
    resp = loop_response(system.A, system.B, system.C, system.D, ctrl["Ae"], ctrl["Ly"], ctrl["Bh"], ctrl["Kc"], loop, f)
    return disk_margins(resp, 0)

def roll_response(ctrl, system, master, dP0=0.1, steps=1500):
    M = sensor_loop_matrix(system, ctrl["Ae"], ctrl["Ly"], ctrl["Bh"], ctrl["Kc"], ctrl["K_u"], H, master)
    nb = system.n_base
    x0 = np.zeros(nb); x0[0] = dP0
    s = np.zeros(M.shape[0]); s[:system.n_states] = start_state(system, x0)
    m = 2
    dP, u = [], []
    for k in range(steps):
        s = M @ s
        dP.append(s[0]); u.append(s[-m:].copy())
    dP, u = np.array(dP), np.array(u)
    below = np.flatnonzero(np.abs(dP) > 0.1 * abs(dP0))
    t10 = (below[-1] + 1) * H if below.size else 0.0
    return {"t_10pct_s": t10, "dP_end": dP[-1], "peak_V": float(np.abs(u).max()), "peak_dP": float(np.abs(dP).max())}

def lqg_ctrl(des, master):
    est = des.estimator
    Ae, Ly, Bh = est.recursion()
    # the design's sampled loop for this master
    from builder.control.sampled import sampled_design
    A, B = des.reduced.state_matrices()
    loop = des.loop if des.loop.master == master else sampled_design(A, B, des.rss.Q, des.rss.R, H, master, des.state_weight)
    Kc = estimator_gain(loop, des.reduced.n_modes, est.n_modes, est.n_states)
    return dict(Ae=Ae, Ly=Ly, Bh=Bh, Kc=Kc, K_u=loop.K_u)

if __name__ == "__main__":
    alt = int(sys.argv[1])
    D = load(alt); des = D["des"]
    system = sensor_system(des.truth_plant, des.sensors)
    lam = np.linalg.eigvals(system.A)
    print("bound alpha one electrode", disk_margin_bound(np.sort(lam.real[lam.real > 0])[::-1][:2], H))
    z = np.load(DATA / f"best_{alt}.npz")
    for master in ("gauss-seidel", "jacobi"):
        for name, c in (("robust", {k: z[f"{master}_{k}"] for k in ("Ae", "Ly", "Bh", "Kc", "K_u")}), ("LQG", lqg_ctrl(des, master))):
            t = time.time()
            rad = np.abs(np.linalg.eigvals(sensor_loop_matrix(system, c["Ae"], c["Ly"], c["Bh"], c["Kc"], c["K_u"], H, master))).max()
            mg = margins(c, system, master)
            rr = roll_response(c, system, master)
            print(f"{alt} {master} {name}: nominal radius {rad:.4f}")
            for k in ("electrode_1", "electrode_2", "all_electrodes", "actuation_all", "gyro"):
                v = mg[k]; print(f"    {k:15s} alpha {v['alpha']:.3f}  GM {v['gain_margin_dB']:.2f} dB  PM {v['phase_margin_deg']:.1f} deg  at {v['frequency_Hz']:.1f} Hz")
            print("    roll: dP0 = 0.1 rad/s ->", {k: round(float(v), 4) for k, v in rr.items()}, "%.1fs" % (time.time() - t), flush=True)
