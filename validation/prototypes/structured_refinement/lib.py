"""Structured refinement of the shipped observer-based controller (issue 31 prototype).

The controller keeps the FMU's form exactly: x^-_k = Phi x^_{k-1} + Gamma u_{k-1},
x^_k = x^-_k + L (y_k - C x^-_k - D u_{k-1}), c_k = -K x^_k - K_u c_{k-1}  (Phi, Gamma, C, D
the shipped filter model; only L (nx, ns), K (m, nx) and, Jacobi, K_u are tuned).

Closed loop on a truth plant (builder.control.estimator.sampled_loop_matrix), with
Xi = X0 + L Y the estimate's row block, U = -K Xi - K_u sel the command's:
  GS     s = [x_k, x^_{k-1}, u_{k-1}]:      M = [[Phip,0,0] + Gamp U; Xi; U]
  Jacobi s = [x_k, x^_{k-1}, u_{k-1}, u_k]: M = [[Phip,0,0,Gamp]; Xi; [0,0,0,I]; U]
Breaks as closed-loop transfers T(z) = De + Ce (zI - M)^-1 Be from an injection e:
  input (plant voltage, V_held sees it), actuation (the structure only), gyro (signal).
Disk-margin curve |T_ii - 1/2| (one loop) or sigma_max(D (T - I/2) D^-1) (both loops,
D at its grid optimum, held in the gradient: envelope theorem); alpha = 1 / max.
Gradients: exact (left/right eigenvectors for |lambda|; resolvents for T).
"""
from __future__ import annotations
import numpy as np
import scipy.linalg as la
from builder.control.estimator import plant_system, estimator_gain
from builder.control.sampled import zoh
from builder.control.margins import alpha_for, frequency_grid

H = 1e-3


class Plant:
    """A truth plant's ZOH and sensor matrices against the filter model of est."""
    def __init__(self, label, plant, sm, est, h=H):
        s = plant_system(plant, sm, est)
        assert np.abs(s.D).max() == 0 and np.abs(est.D).max() == 0
        self.label = label
        self.Phip, self.Gamp = zoh(s.A, s.B, h)
        self.Cp = s.C
        self.A, self.B = s.A, s.B
        self.np = s.A.shape[0]


class Loop:
    """Closed-loop assembly for one timing class and the fixed filter model."""
    def __init__(self, est, loop, design, master):
        self.master = master
        self.Phi, self.Gam, self.C = est.Phi, est.Gamma, est.C
        self.ne, self.ns, self.m = est.Phi.shape[0], est.C.shape[0], est.Gamma.shape[1]
        self.L0 = est.L.copy()
        self.K0 = estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
        self.Ku0 = np.asarray(loop.K_u, float).copy()
        self.gyro = 0

    def parts(self, p: Plant, L, K, Ku):
        ne, m, npl = self.ne, self.m, p.np
        jac = self.master == "jacobi"
        N = npl + ne + m + (m if jac else 0)
        X0 = np.zeros((ne, N)); X0[:, npl:npl + ne] = self.Phi; X0[:, npl + ne:npl + ne + m] = self.Gam
        Y = np.zeros((self.ns, N)); Y[:, :npl] = p.Cp; Y[:, npl:npl + ne] = -self.C @ self.Phi
        Y[:, npl + ne:npl + ne + m] = -self.C @ self.Gam
        Xi = X0 + L @ Y
        slot = slice(N - m, N)          # GS: u_{k-1} (= c_{k-1}); Jacobi: u_k (= c_{k-1})
        U = -K @ Xi
        U[:, slot] -= Ku
        M = np.zeros((N, N))
        ix, ie = slice(0, npl), slice(npl, npl + ne)
        if not jac:
            M[ix, :npl] = p.Phip; M[ix] += p.Gamp @ U
            M[ie] = Xi; M[npl + ne:] = U
        else:
            M[ix, :npl] = p.Phip; M[ix, N - m:] = p.Gamp
            M[ie] = Xi; M[npl + ne:npl + ne + m, N - m:] = np.eye(m); M[N - m:] = U
        return dict(M=M, Xi=Xi, U=U, Y=Y, slot=slot, N=N, ix=ix, ie=ie)

    # ---- gradient back-propagation from (G_M, G_U extra, G_Xi extra, G_L extra, G_K extra)
    def backprop(self, pr, p, L, K, GM, GU=None, GXi=None, GL=None, GK=None):
        npl, ne, m = p.np, self.ne, self.m
        GU = np.zeros_like(pr["U"]) if GU is None else GU.copy()
        GXi = np.zeros_like(pr["Xi"]) if GXi is None else GXi.copy()
        GL = np.zeros_like(L) if GL is None else GL.copy()
        GK = np.zeros_like(K) if GK is None else GK.copy()
        ix, ie = pr["ix"], pr["ie"]
        if self.master == "gauss-seidel":
            GU += p.Gamp.T @ GM[ix] + GM[npl + ne:]
        else:
            GU += GM[pr["N"] - m:]
        GXi += GM[ie]
        GK += -GU @ pr["Xi"].T
        GKu = -GU[:, pr["slot"]]
        GXi += -K.T @ GU
        GL += GXi @ pr["Y"].T
        return GL, GK, GKu

    # ---- eigenvalue hinge
    def eig_term(self, p, L, K, Ku, r0, grad=True):
        pr = self.parts(p, L, K, Ku)
        M = pr["M"]
        if not grad:
            return float(np.abs(np.linalg.eigvals(M)).max()), 0.0, None
        lam, W, V = la.eig(M, left=True, right=True)
        a = np.abs(lam)
        f, GM = 0.0, np.zeros_like(M)
        for k in np.flatnonzero(a > r0):
            e = a[k] - r0
            f += e * e
            v, w = V[:, k], W[:, k]
            coef = 2 * e * np.conj(lam[k]) / a[k] / (np.conj(w) @ v)
            GM += np.real(coef * np.outer(np.conj(w), v))
        return float(a.max()), f, (self.backprop(pr, p, L, K, GM) if f > 0 else None)

    # ---- break transfers
    def breaks(self, p, L, K, Ku, pr):
        """{name: (Be, Ce, De, dep)}; dep tells how Be/Ce depend on L, K (for backprop)."""
        npl, ne, m, N = p.np, self.ne, self.m, pr["N"]
        jac = self.master == "jacobi"
        out = {}
        # input: plant and V_held slot (GS slot u_{k-1} = last block; Jacobi the held u_k at the
        # next step sits in slot u_{k-1}: e_k enters s_{k+1}[u_{k-1} slot])
        Bi = np.zeros((N, m)); Bi[:npl] = p.Gamp
        Bi[npl + ne:npl + ne + m] = np.eye(m)
        if jac:
            Ci = np.zeros((m, N)); Ci[:, N - m:] = np.eye(m)
            out["input"] = (Bi, Ci, np.eye(m), "const")
        else:
            out["input"] = (Bi, pr["U"], np.eye(m), "C=U")
        Ba = np.zeros((N, m)); Ba[:npl] = p.Gamp
        if jac:
            out["actuation"] = (Ba, Ci, np.eye(m), "const")
        else:
            out["actuation"] = (Ba, pr["U"], np.eye(m), "C=U")
        # gyro: e added to sensor g's sample: x^_k += L e_g e, c_k += -K L e_g e
        g = self.gyro
        le = L[:, [g]]
        w = -K @ le
        Bg = np.zeros((N, 1))
        Bg[pr["ie"]] = le
        if jac:
            Bg[N - m:] = w
        else:
            Bg[:npl] = p.Gamp @ w; Bg[npl + ne:] = w
        Cg = np.zeros((1, N)); Cg[0, :npl] = p.Cp[g]
        out["gyro"] = (Bg, Cg, np.ones((1, 1)), "gyro")
        return out

    def margin_term(self, p, L, K, Ku, freqs, ct, grad=True, which=None):
        """Sum over breaks and frequencies of hinge(curve - ct)^2 and each break's alpha on the grid."""
        pr = self.parts(p, L, K, Ku)
        M, N = pr["M"], pr["N"]
        brk = self.breaks(p, L, K, Ku, pr)
        z = np.exp(2j * np.pi * freqs * H)
        names = list(brk)
        Ball = np.hstack([brk[k][0] for k in names])
        cols = np.cumsum([0] + [brk[k][0].shape[1] for k in names])
        f = 0.0
        alphas = {}
        GM = np.zeros((N, N)); GB = np.zeros_like(Ball); GC = {k: np.zeros_like(brk[k][1]) for k in names}
        curves = {}
        I = np.eye(N)
        for zi in z:
            lu = la.lu_factor(zi * I - M)
            RB = la.lu_solve(lu, Ball)                 # (N, nb)
            for bi, k in enumerate(names):
                Be, Ce, De, dep = brk[k]
                rb = RB[:, cols[bi]:cols[bi + 1]]
                T = De + Ce @ rb
                subs = []
                if T.shape[0] == 1:
                    subs.append((k, T[0, 0] - 0.5, None))
                else:
                    for i in range(T.shape[0]):
                        subs.append((f"{k}_{i + 1}", T[i, i] - 0.5, i))
                    A = T - 0.5 * np.eye(T.shape[0])
                    best = None
                    for dd in np.exp(np.linspace(-3, 3, 25)):
                        Dm = np.diag([1.0, dd])
                        sv = np.linalg.svd(Dm @ A @ np.linalg.inv(Dm), compute_uv=False)[0]
                        if best is None or sv < best[0]:
                            best = (sv, dd)
                    subs.append((f"{k}_all", best, "all"))
                for name, val, i in subs:
                    if i == "all":
                        sv, dd = val
                        c = sv
                    else:
                        c = abs(val)
                    curves.setdefault(name, []).append(c)
                    if not grad or c <= ct:
                        continue
                    e = c - ct
                    f += e * e
                    # dc/dT (complex) such that dc = Re(sum conj(g) * dT) ... build G_T = dc/dT* form
                    if i == "all":
                        Dm = np.diag([1.0, dd]); Di = np.diag([1.0, 1.0 / dd])
                        Us, s, Vh = np.linalg.svd(Dm @ (T - 0.5 * np.eye(2)) @ Di)
                        u, v = Us[:, 0], Vh[0].conj()
                        # dsigma = Re(u^H Dm dT Di v) = Re(sum_ij conj(a_i) dT_ij b_j), a = Dm u, b = Di v
                        gT = np.outer(Dm @ u, np.conj(Di @ v))     # dsigma = Re(sum conj(gT) * dT)
                    elif i is None:
                        gT = np.array([[val / abs(val)]])
                    else:
                        gT = np.zeros(T.shape, complex); gT[i, i] = val / abs(val)
                    gT = 2 * e * gT
                    # T = De + Ce R Be, R = (zI - M)^-1: dT = dCe R Be + Ce R dM R Be + Ce R dBe
                    CR = la.lu_solve(lu, Ce.T.astype(complex), trans=1).T      # Ce R (solve (zI-M)^T x = Ce^T)
                    # df = Re(sum conj(gT) * dT); d/dM: Re( (CR)^T conj(gT) (RB)^T ) ...
                    GM += np.real(CR.T @ np.conj(gT) @ rb.T)
                    GB[:, cols[bi]:cols[bi + 1]] += np.real(CR.T @ np.conj(gT))
                    GC[k] += np.real(np.conj(gT) @ rb.T)
        for name, cv in curves.items():
            alphas[name] = 1.0 / max(cv)
        self.last_curves = {k: np.array(v) for k, v in curves.items()}
        if not grad:
            return f, alphas, None
        # back-propagate: Be/Ce dependence
        npl, ne, m = p.np, self.ne, self.m
        GU = np.zeros_like(pr["U"]); GL = np.zeros_like(L); GK = np.zeros_like(K)
        for bi, k in enumerate(names):
            Be, Ce, De, dep = brk[k]
            gb = GB[:, cols[bi]:cols[bi + 1]]
            if dep == "C=U":
                GU += GC[k]
            if dep == "gyro":
                g = self.gyro
                le = L[:, [g]]
                if self.master == "jacobi":
                    Gw = gb[N - m:]
                else:
                    Gw = p.Gamp.T @ gb[:npl] + gb[npl + ne:]
                Gle = gb[pr["ie"]] + (-K).T @ Gw
                GL[:, [g]] += Gle
                GK += -Gw @ le.T
        return f, alphas, self.backprop(pr, p, L, K, GM, GU=GU, GL=GL, GK=GK)
