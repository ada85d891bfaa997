"""multi-model refinement of a discrete controller: minimise sum_plants sum_eigs hinge(|z| - r0)^2 with analytic gradients."""
from hlib import *
import scipy.optimize as so

def plant_data(systems, h=H):
    out = []
    for lab, s in systems:
        Phi, Gam = zoh(s.A, s.B, h)
        assert np.abs(s.D).max() == 0
        out.append((lab, Phi, Gam, s.C))
    return out

def closed(Phi, Gam, C, Ac, Bc, Cc, Dc, master):
    N, nc, m = Phi.shape[0], Ac.shape[0], Gam.shape[1]
    if master == "gauss-seidel":
        return np.block([[Phi + Gam @ Dc @ C, Gam @ Cc], [Bc @ C, Ac]])
    return np.block([[Phi, np.zeros((N, nc)), Gam], [Bc @ C, Ac, np.zeros((nc, m))], [Dc @ C, Cc, np.zeros((m, m))]])

class MM:
    def __init__(self, pdata, nc, m, ny, S, Vs, master, r0=0.995, weights=None):
        self.p, self.nc, self.m, self.ny, self.S, self.Vs, self.master, self.r0 = pdata, nc, m, ny, S, Vs, master, r0
        self.w = weights if weights is not None else np.ones(len(pdata))
        self.shapes = [(nc, nc), (nc, S.shape[0]), (m, nc), (m, S.shape[0])]
    def unpack(self, th):
        out, i = [], 0
        for sh in self.shapes:
            k = sh[0] * sh[1]; out.append(th[i:i + k].reshape(sh)); i += k
        An, Bn, Cn, Dn = out
        return An, Bn @ self.S, self.Vs * Cn, self.Vs * Dn @ self.S
    def pack(self, An, Bn, Cn, Dn):
        return np.concatenate([An.ravel(), Bn.ravel(), Cn.ravel(), Dn.ravel()])
    def fg(self, th):
        Ac, Bc, Cc, Dc = self.unpack(th)
        nc, m = self.nc, self.m
        f = 0.0
        gA, gB, gC, gD = np.zeros_like(Ac), np.zeros_like(Bc), np.zeros_like(Cc), np.zeros_like(Dc)
        for wgt, (lab, Phi, Gam, C) in zip(self.w, self.p):
            M = closed(Phi, Gam, C, Ac, Bc, Cc, Dc, self.master)
            lam, W, V = la.eig(M, left=True, right=True)
            a = np.abs(lam)
            for k in np.flatnonzero(a > self.r0):
                e = a[k] - self.r0
                f += 1e4 * wgt * e * e
                v, w = V[:, k], W[:, k]
                coef = 2e4 * wgt * e * np.conj(lam[k]) / a[k] / (np.conj(w) @ v)
                G = np.real(coef * np.outer(np.conj(w), v))
                N = Phi.shape[0]
                if self.master == "gauss-seidel":
                    G11, G12, G21, G22 = G[:N, :N], G[:N, N:], G[N:, :N], G[N:, N:]
                    gA += G22; gB += G21 @ C.T; gC += Gam.T @ G12; gD += Gam.T @ G11 @ C.T
                else:
                    xs, cs, us = slice(0, N), slice(N, N + nc), slice(N + nc, N + nc + m)
                    gA += G[cs, cs]; gB += G[cs, xs] @ C.T; gC += G[us, cs]; gD += G[us, xs] @ C.T
        g = self.pack(gA, gB @ self.S.T, self.Vs * gC, self.Vs * gD @ self.S.T)
        return f, g
    def radii(self, th):
        Ac, Bc, Cc, Dc = self.unpack(th)
        return np.array([np.abs(np.linalg.eigvals(closed(Phi, Gam, C, Ac, Bc, Cc, Dc, self.master))).max() for _, Phi, Gam, C in self.p])

def reduce_ctrl(Ak, Bk, Ck, Dk, order, h=H):
    """discrete balanced truncation (python-control balred keeps unstable part)."""
    import control
    K = control.ss(Ak, Bk, Ck, Dk, h)
    Kr = control.balred(K, order, method="truncate")
    return [np.asarray(x) for x in (Kr.A, Kr.B, Kr.C, Kr.D)]

def reduce_ctrl(Ak, Bk, Ck, Dk, order, h=H):
    """discrete balanced truncation of the stable part (square root), unstable part kept; returns order total."""
    T, Z, sdim = la.schur(Ak, output="real", sort=lambda re, im: np.hypot(re, im) < 1.0)
    n = Ak.shape[0]
    T11, T12, T22 = T[:sdim, :sdim], T[:sdim, sdim:], T[sdim:, sdim:]
    X = la.solve_sylvester(T11, -T22, -T12)
    Tr = np.block([[np.eye(sdim), X], [np.zeros((n - sdim, sdim)), np.eye(n - sdim)]])
    Ti = np.block([[np.eye(sdim), -X], [np.zeros((n - sdim, sdim)), np.eye(n - sdim)]])
    Ad = Ti @ T @ Tr; Bd = Ti @ Z.T @ Bk; Cd = Ck @ Z @ Tr
    As, Bs, Cs = Ad[:sdim, :sdim], Bd[:sdim], Cd[:, :sdim]
    Au, Bu, Cu = Ad[sdim:, sdim:], Bd[sdim:], Cd[:, sdim:]
    P = la.solve_discrete_lyapunov(As, Bs @ Bs.T); Q = la.solve_discrete_lyapunov(As.T, Cs.T @ Cs)
    def sq(M):
        w, V = la.eigh(0.5 * (M + M.T)); return V * np.sqrt(np.clip(w, 0, None))
    Lp, Lq = sq(P), sq(Q)
    U, s, Vt = la.svd(Lq.T @ Lp)
    r = max(order - (n - sdim), 1)
    Sr = np.diag(s[:r] ** -0.5)
    Tl = Sr @ U[:, :r].T @ Lq.T; Trr = Lp @ Vt[:r].T @ Sr
    Ar = np.block([[Tl @ As @ Trr, np.zeros((r, n - sdim))], [np.zeros((n - sdim, r)), Au]])
    Br = np.vstack([Tl @ Bs, Bu]); Cr = np.hstack([Cs @ Trr, Cu])
    return Ar, Br, Cr, Dk.copy(), s
