"""Reference implementation of the coupled brick for tests: the textbook B-matrix form
(B^T c B, B^T e^T G, G^T eps G per Gauss point), written for clarity, not speed.  The
production kernel (builder.fe.element) contracts gradient pairs with the material tensors
instead; the two must agree to round-off."""

import numpy as np

from builder.fe.element import _DN0, _DN2, _DP2, _N2, _W2, FORMULATIONS, jacobians, strain_matrix


def reference_matrices(X, c, e, eps, rho, formulation="incompatible"):
    """(mass (ne,8,8), k_uu (ne,24,24), k_uphi (ne,24,8), k_phiphi (ne,8,8)); c, e, eps per element."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation: {formulation!r} given, one of {FORMULATIONS} allowed")
    X = np.asarray(X, dtype=float)
    ne = X.shape[0]
    J = jacobians(X, _DN2)                                     # (ne, nq, 3, 3)
    detJ = np.linalg.det(J)
    if np.any(detJ <= 0.0):
        bad = np.flatnonzero(np.any(detJ <= 0.0, axis=1))
        raise ValueError(f"X: {bad.size} element(s) with a non-positive Jacobian, first {bad[:5].tolist()}")
    invJ = np.linalg.inv(J)
    grad = np.matmul(invJ[:, :, None, :, :], _DN2[None, :, :, :, None])[..., 0]   # (ne, nq, 8, 3)
    wdet = detJ * _W2[None, :]                                 # (ne, nq)
    nq = wdet.shape[1]

    B = strain_matrix(grad)                                    # (ne, nq, 6, 24)
    Bw = B * wdet[:, :, None, None]
    G = np.swapaxes(grad, -1, -2)                              # (ne, nq, 3, 8)
    Gw = G * wdet[:, :, None, None]

    def integrate(left_w, right):
        """sum_q left_w^T right over the quadrature points, as one batched matmul."""
        lw = left_w.reshape(ne, nq * left_w.shape[2], left_w.shape[3])
        r = right.reshape(ne, nq * right.shape[2], right.shape[3])
        return np.matmul(np.swapaxes(lw, 1, 2), r)

    cB = np.matmul(c[:, None], B)                              # (ne, nq, 6, 24)
    eG = np.matmul(np.swapaxes(e, 1, 2)[:, None], G)           # (ne, nq, 6, 8) = e^T G
    k_uu = integrate(Bw, cB)
    k_uphi = integrate(Bw, eG)
    k_phiphi = integrate(Gw, np.matmul(eps[:, None], G))

    if formulation == "incompatible":
        J0 = jacobians(X, _DN0)[:, 0]                          # (ne, 3, 3)
        det0 = np.linalg.det(J0)
        invJ0 = np.linalg.inv(J0)
        g_inc = np.matmul(invJ0[:, None, None], _DP2[None, :, :, :, None])[..., 0]  # (ne, nq, 3, 3)
        g_inc = g_inc * (det0[:, None] / detJ)[:, :, None, None]
        B_inc = strain_matrix(g_inc)                           # (ne, nq, 6, 9)
        k_aa = integrate(B_inc * wdet[:, :, None, None], np.matmul(c[:, None], B_inc))
        k_ua = integrate(Bw, np.matmul(c[:, None], B_inc))     # (ne, 24, 9)
        k_pa = integrate(Gw, np.matmul(e[:, None], B_inc))     # (ne, 8, 9) = int G^T e B_inc
        k_aa = 0.5 * (k_aa + np.swapaxes(k_aa, 1, 2))
        rhs = np.concatenate([np.swapaxes(k_ua, 1, 2), np.swapaxes(k_pa, 1, 2)], axis=2)  # (ne, 9, 32)
        sol = np.linalg.solve(k_aa, rhs)                       # K_aa^-1 [K_au K_aphi]
        k_uu = k_uu - np.matmul(k_ua, sol[:, :, :24])
        k_uphi = k_uphi - np.matmul(k_ua, sol[:, :, 24:])
        k_phiphi = k_phiphi + np.matmul(k_pa, sol[:, :, 24:])

    mass = np.einsum("eq,qa,qb->eab", wdet * rho[:, None], _N2, _N2, optimize=True)
    sym = lambda a: 0.5 * (a + np.swapaxes(a, 1, 2))  # noqa: E731 - remove round-off asymmetry
    return sym(mass), sym(k_uu), k_uphi, sym(k_phiphi)
