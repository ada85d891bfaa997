"""Discrete H-infinity synthesis (slycot sb10dd + gamma bisection) for smartwing-fmu prototypes."""
import os as _os
from pathlib import Path as _Path
HERE = _Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DATA = _Path(_os.environ.get("SMARTWING_PROTO_DATA", HERE / "data"))
import os
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import pickle, sys, time
import numpy as np, scipy.linalg as la
sys.path.insert(0, str(ROOT))
import slycot
from builder.control.sensors import sensor_system
from builder.control.estimator import sensor_loop_matrix
from builder.control.sampled import zoh

H = 1e-3

def load(alt=30000):
    return pickle.load(open(DATA / f"plants_{alt}.pkl", "rb"))

def sampled_plant(system, master, h=H):
    """(Ag, Bg, Cg): x_{k+1} = Ag x + Bg c_k, y_k = Cg x_k, on [x, u_{k-1}] (gauss-seidel) or
    [x, u_{k-1}, u_k] (jacobi: c_k applied from step k+1)."""
    Phi, Gam = zoh(system.A, system.B, h)
    n, m = Gam.shape
    Ag = np.block([[Phi, np.zeros((n, m))], [np.zeros((m, n + m))]])
    Bg = np.vstack([Gam, np.eye(m)])
    Cg = np.hstack([system.C, system.D])
    if master == "jacobi":
        N = n + m
        Ag = np.block([[Ag, Bg], [np.zeros((m, N + m))]])
        Bg = np.vstack([np.zeros((N, m)), np.eye(m)])
        Cg = np.hstack([Cg, np.zeros((Cg.shape[0], m))])
    return Ag, Bg, Cg

def sqrtpsd(Q):
    w, V = la.eigh(0.5 * (Q + Q.T))
    return (V * np.sqrt(np.clip(w, 0, None))) @ V.T

def generalized(Ag, Bg, Cg, sig, Vs, eps, Qh, nb, wu=1.0, wd=1.0, wn=1.0, zsel=None):
    """P: w=[d (m), n (ns)], z=[wu u_n (m), eps Qh x_base], y = Cg x / sig + wn n; u_n = u / Vs."""
    N, m = Bg.shape
    ns = Cg.shape[0]
    Bn = Bg * Vs
    Sx = np.zeros((nb, N)); Sx[:, :nb] = np.eye(nb)
    C1p = eps * Qh @ Sx
    nz2 = C1p.shape[0]
    A = Ag
    B = np.hstack([wd * Bn, np.zeros((N, ns)), Bn])
    C = np.vstack([np.zeros((m, N)), C1p, Cg / sig[:, None]])
    D = np.zeros((m + nz2 + ns, m + ns + m))
    D[:m, m + ns:] = wu * np.eye(m)
    D[m + nz2:, m:m + ns] = wn * np.eye(ns)
    return A, B, C, D, m + ns, m + nz2 + ns

def scale_states(A, B, C):
    out = slycot.tb01id(A.shape[0], B.shape[1], C.shape[0], 0.0, A.copy(), B.copy(), C.copy(), job='A')
    s = out[3] if len(out) > 4 else out[-1]
    # returns (s_norm, A, B, C, scale)
    s_norm, As, Bs, Cs, scale = out
    return As, Bs, Cs, scale

def hinf(A, B, C, D, ncon, nmeas, gmax=1e4, tol=1e-3, verbose=False):
    """bisection on gamma with sb10dd; returns (gamma, Ak, Bk, Ck, Dk)."""
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    As, Bs, Cs, scale = scale_states(A, B, C)
    def tryg(g):
        try:
            out = slycot.sb10dd(n, m, p, ncon, nmeas, g, As, Bs, Cs, D)
            Ak, Bk, Ck, Dk = out[1:5]
            B2, C2 = Bs[:, m - ncon:], Cs[p - nmeas:, :]
            Acl = np.block([[As + B2 @ Dk @ C2, B2 @ Ck], [Bk @ C2, Ak]])
            if np.abs(np.linalg.eigvals(Acl)).max() >= 1.0:
                return None
            return out
        except Exception as e:
            if verbose: print("  g", g, "fail", str(e)[:80])
            return None
    hi = gmax
    best = tryg(hi)
    k = 0
    while best is None and k < 6:
        hi *= 10; best = tryg(hi); k += 1
    if best is None:
        raise RuntimeError("no admissible gamma")
    lo = 0.0
    while hi - lo > tol * hi:
        g = 0.5 * (lo + hi) if lo > 0 else hi / 4
        out = tryg(g)
        if out is None:
            lo = g
        else:
            hi, best = g, out
    _, Ak, Bk, Ck, Dk = best[:5]
    # controller is in scaled state coordinates but the input/output are unchanged (state scaling only)
    return hi, Ak, Bk, Ck, Dk

def to_form(Ak, Bk, Ck, Dk, sig, Vs):
    """controller xc+ = Ak xc + Bk y_n, u_n = Ck xc + Dk y_n (y_n = y/sig, u = Vs u_n) ->
    x^_k = [xc_{k+1}; c_k]: (Ae, Ly, Bh, Kc, K_u)."""
    nc, m = Ak.shape[0], Ck.shape[0]
    Bc = Bk / sig[None, :]
    Cc = Vs * Ck
    Dc = Vs * Dk / sig[None, :]
    Ae = np.block([[Ak, np.zeros((nc, m))], [Cc, np.zeros((m, m))]])
    Ly = np.vstack([Bc, Dc])
    Bh = np.zeros((nc + m, m))
    Kc = np.hstack([np.zeros((m, nc)), -np.eye(m)])
    return dict(Ae=Ae, Ly=Ly, Bh=Bh, Kc=Kc, K_u=np.zeros((m, m)))

def evaluate(ctrl, systems, master, h=H):
    rows = []
    for lab, sysm in systems:
        M = sensor_loop_matrix(sysm, ctrl["Ae"], ctrl["Ly"], ctrl["Bh"], ctrl["Kc"], ctrl["K_u"], h, master)
        rows.append((lab, float(np.abs(np.linalg.eigvals(M)).max())))
    return rows

def family(D):
    des = D["des"]
    out = [("nominal", sensor_system(des.truth_plant, des.sensors))]
    for lab, p, sm in D["plants"]:
        out.append((lab, sensor_system(p, sm)))
    return out

def unstable_modes(ctrl, plant, sm, master, h=H):
    from builder.control.sensors import mode_label
    sysm = sensor_system(plant, sm)
    M = sensor_loop_matrix(sysm, ctrl["Ae"], ctrl["Ly"], ctrl["Bh"], ctrl["Kc"], ctrl["K_u"], h, master)
    z, V = np.linalg.eig(M)
    n_p = plant.n_modes; omega = 2 * np.pi * plant.frequencies_hz
    out = []
    for k in sorted(np.flatnonzero(np.abs(z) >= 1.0), key=lambda k: -abs(z[k])):
        if z[k].imag < 0: continue
        v = V[:, k]
        i = int(np.argmax(np.abs(v[1:1 + n_p]) * omega + np.abs(v[1 + n_p:1 + 2 * n_p])))
        out.append((round(float(abs(z[k])), 4), round(float(abs(np.angle(z[k])) / (2 * np.pi * h)), 2), mode_label(plant, i)))
    return out

import dataclasses
def augmented_system(plant, sensors, kstiff=0.05, fmax=80.0):
    """sensor_system of the plant with extra inputs w3 (modal accelerations of the modes below
    fmax, scaled sqrt(k) omega_i) and the matching outputs z3 = sqrt(k) (Lambda chi)_i / omega_i:
    w3 = Delta z3, |Delta| <= 1, covers a stiffness change chi'' -= k Delta Lambda chi."""
    n = plant.n_modes
    f = plant.frequencies_hz
    sel = np.flatnonzero(f < fmax)
    om = 2 * np.pi * f[sel]
    Bw = np.zeros((n, sel.size)); Bw[sel, np.arange(sel.size)] = np.sqrt(kstiff) * om
    ne = len(plant.electrode_names)
    aug = dataclasses.replace(plant, input=np.hstack([plant.input, Bw]),
                              roll_input=np.concatenate([plant.roll_input, np.zeros(sel.size)]),
                              electrode_names=tuple(plant.electrode_names) + tuple(f"w{i}" for i in range(sel.size)),
                              static_residual=np.hstack([plant.static_residual, np.zeros((plant.static_residual.shape[0], sel.size))]))
    s = sensor_system(aug, sensors)
    Cz = np.zeros((sel.size, s.A.shape[0]))
    Cz[:, 1:1 + n] = np.sqrt(kstiff) * plant.stiffness[sel] / om[:, None]
    return s, ne, Cz

def generalized2(system, ne, Cz, master, sig, Vs, eps, Wx, wu=1.0, wd=1.0, wn=1.0, kz=1.0, h=H):
    """discrete P: w=[d (ne), w3 (nu), n (ns)], z=[wu u_n, kz z3, eps Wx x_base], y = C x / sig + wn n."""
    Phi, Gam = zoh(system.A, system.B, h)
    N = Phi.shape[0]
    Gu, Gw = Gam[:, :ne], Gam[:, ne:]
    nu = Gw.shape[1]
    ns = system.C.shape[0]
    assert np.abs(system.D).max() == 0
    # plant state [x, (u_k for jacobi)]
    if master == "jacobi":
        A = np.block([[Phi, Gu], [np.zeros((ne, N + ne))]])
        Bu = np.vstack([np.zeros((N, ne)), np.eye(ne)])
        Bd = np.vstack([Gu, np.zeros((ne, ne))])
        Bw = np.vstack([Gw, np.zeros((ne, nu))])
        ext = ne
    else:
        A, Bu, Bd, Bw, ext = Phi, Gu, Gu, Gw, 0
    pad = lambda M: np.hstack([M, np.zeros((M.shape[0], ext))])
    Ny = A.shape[0]
    Cy = pad(system.C) / sig[:, None]
    C3 = kz * pad(Cz)
    Cx = eps * pad(np.hstack([Wx, np.zeros((Wx.shape[0], N - Wx.shape[1]))]))
    B = np.hstack([wd * Bd * Vs, Bw, np.zeros((Ny, ns)), Bu * Vs])
    C = np.vstack([np.zeros((ne, Ny)), C3, Cx, Cy])
    nz = ne + C3.shape[0] + Cx.shape[0]
    Dm = np.zeros((nz + ns, ne + nu + ns + ne))
    Dm[:ne, ne + nu + ns:] = wu * np.eye(ne)
    Dm[nz:, ne + nu:ne + nu + ns] = wn * np.eye(ns)
    return A, B, C, Dm

def tustin_weight(k0, f1, f2, m, h=H, order=1):
    """discrete (Tustin) W(s) = k0 [(s/w1 + 1)/(s/w2 + 1)]^order, times I_m: (Aw, Bw, Cw, Dw)."""
    import control
    s = control.tf("s")
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    W = k0 * ((s / w1 + 1) / (s / w2 + 1)) ** order
    Wd = control.ss(control.c2d(W, h, "tustin"))
    Aw, Bw, Cw, Dw = [np.atleast_2d(np.asarray(x, float)) for x in (Wd.A, Wd.B, Wd.C, Wd.D)]
    I = np.eye(m)
    return np.kron(I, Aw), np.kron(I, Bw), np.kron(I, Cw), np.kron(I, Dw)

def generalized_w(Ag, Bg, Cg, sig, Vs, eps, Wx, nb, wu, wn=1.0, wd=1.0):
    """as generalized() but z1 = Wu(z) u_n, wu = (Aw, Bw, Cw, Dw) acting on u_n."""
    A0, B0, C0, D0, mw, pz = generalized(Ag, Bg, Cg, sig, Vs, eps, Wx, nb, wu=1.0, wn=wn, wd=wd)
    Aw, Bw, Cw, Dw = wu
    N, nw = A0.shape[0], Aw.shape[0]
    m = Bg.shape[1]
    mt = B0.shape[1]
    # u is the last m inputs; z1 = first m outputs (was u)
    A = np.block([[A0, np.zeros((N, nw))], [np.zeros((nw, N)), Aw]])
    Bu_w = np.zeros((nw, mt)); Bu_w[:, mt - m:] = Bw
    B = np.vstack([B0, Bu_w])
    C = np.hstack([C0, np.zeros((C0.shape[0], nw))])
    C[:m, N:] = Cw
    Dm = D0.copy(); Dm[:m, mt - m:] = Dw
    return A, B, C, Dm
