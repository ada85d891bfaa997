"""The health monitor's innovation covariance when L is not the Kalman gain.

The FMU's filter model (Phi, C, Q_d, R: the shipped Kalman filter's own noise model) with
any stabilising gain L: the prior error e_k = x_k - x^-_k obeys
    e_{k+1} = Phi (I - L C) e_k - Phi L v_k + w_k,
so its steady covariance is the discrete Lyapunov solution
    P = A P A' + Phi L R L' Phi' + Q_d,   A = Phi (I - L C)
and the innovation r_k = y_k - C x^-_k has S = C P C' + R (for the Kalman L this is the
Riccati P, checked below). Its lag-j autocovariance is no longer zero:
    E[r_{k+j} r_k'] = C A^{j-1} Phi (P C' - L S),  j >= 1
(zero only for the Kalman gain, P C' = L S), so a whiteness/chi-square test that assumes
white innovations must use S and these lags (or a whitening filter) for the refined L.

    python innovation.py MASTER FILE.npz
"""
import os, pickle, sys
from pathlib import Path
import numpy as np
import scipy.linalg as la

DATA = Path(os.environ.get("SR_DATA", "/tmp/structured_refinement"))


def innovation_cov(Phi, C, L, Qd, R):
    A = Phi @ (np.eye(Phi.shape[0]) - L @ C)
    Qe = Phi @ L @ R @ L.T @ Phi.T + Qd
    X, Ak = 0.5 * (Qe + Qe.T), A                 # Smith's doubling (as noise_response)
    for _ in range(60):
        X = X + Ak @ X @ Ak.T
        Ak = Ak @ Ak
        if np.abs(Ak).max() < 1e-20:
            break
    P = 0.5 * (X + X.T)
    return P, C @ P @ C.T + R, A


def main():
    from builder.control.estimator import _noise_cov, _process_noise
    from builder.control.sensors import sensor_system
    master, f = sys.argv[1], sys.argv[2]
    d = pickle.load(open(DATA / "plants.pkl", "rb"))
    des = d["des"]
    loop, est = d["loops"][master]
    sysm = sensor_system(des.truth_plant, des.sensors)
    assert sysm.A.shape[0] == est.Phi.shape[0]
    Qd = _process_noise(sysm.A, est.process_intensity, est.h)
    R = _noise_cov(*est.sample_noise, est.h)
    P0, S0, _ = innovation_cov(est.Phi, est.C, est.L, Qd, R)
    Pk = est.Phi @ est.error_covariance @ est.Phi.T + Qd
    print("check (Kalman L): |S_lyap - S_riccati| / |S| =", np.abs(S0 - (est.C @ Pk @ est.C.T + R)).max() / np.abs(S0).max())
    L = np.load(f)["L"]
    P1, S1, A1 = innovation_cov(est.Phi, est.C, L, Qd, R)
    sd0, sd1 = np.sqrt(np.diag(S0)), np.sqrt(np.diag(S1))
    print("innovation std, shipped L :", np.array2string(sd0, precision=3))
    print("innovation std, refined L :", np.array2string(sd1, precision=3))
    print("ratio refined / shipped   :", np.array2string(sd1 / sd0, precision=3))
    lag1 = est.C @ est.Phi @ (P1 @ est.C.T - L @ S1)
    corr = lag1 / np.outer(sd1, sd1)
    print("largest lag-1 innovation correlation, refined L:", float(np.abs(corr).max()))
    lag1k = est.C @ est.Phi @ (P0 @ est.C.T - est.L @ S0)
    print("largest lag-1 innovation correlation, shipped L:", float(np.abs(lag1k / np.outer(sd0, sd0)).max()))


if __name__ == "__main__":
    main()
