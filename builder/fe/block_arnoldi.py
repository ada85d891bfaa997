"""Shift-invert block Arnoldi: the eigenvalues of a large sparse pencil nearest 0, with BLAS-3.

The k eigenpairs A t = lambda M t of smallest |lambda| are the k largest theta = 1/lambda of
OP = A^-1 M (OP t = theta t).  ARPACK's Arnoldi (scipy eigs) builds one Krylov vector at a
time: each is a single sparse triangular solve and two Gram-Schmidt passes of
matrix-vector products, BLAS-2.  For the few hundred modes of the truth-plant ladder a
block of b vectors at a time does the same work as matrix-matrix products: one solve with
b right-hand sides (3.7 times faster per vector with SuperLU, b = 16) and classical
Gram-Schmidt twice (CGS2) with dgemm.  The block Krylov space

    V_m = [V_1, ..., V_j],  OP V_m = V_m H_m + V_(j+1) R_(j+1) E_j^T    (H_m block upper Hessenberg)

is grown without restarts; the Ritz pairs (theta_i, V_m y_i) of H_m y_i = theta_i y_i have the
residual norm ||OP x_i - theta_i x_i|| = ||R_(j+1) y_i[last block]|| (||x_i|| = ||y_i|| = 1), and
the k largest are accepted when every one is below tol |theta_i| (ARPACK's test, with tol a
small multiple of eps: CGS2 keeps V_m orthonormal to a few eps, which bounds the attainable
residual).  The start block is fixed (a seeded generator), so the basis is reproducible.
"""

from __future__ import annotations

import numpy as np

TOLERANCE = 1e-13
"""Accepted relative residual ||OP x - theta x|| / |theta| of every wanted Ritz pair."""
BLOCK = 16
"""Vectors per block (SuperLU's solve with 16 right-hand sides: 3.8 ms a vector against 14
on the default wing's K + K_A)."""


CHECK_EVERY = 64
"""Vectors added between two Ritz checks (each a dense eigen-solve of H_m) from 2k on."""


class NotConverged(ArithmeticError):
    """The block Krylov space reached its largest dimension before k Ritz pairs converged."""


def _orthonormalise(V: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, Q, R): W - V h = Q R with Q orthonormal and orthogonal to V (classical
    Gram-Schmidt twice, then a QR of the remainder)."""
    h = V.T @ W
    W = W - V @ h
    h2 = V.T @ W
    W = W - V @ h2
    Q, R = np.linalg.qr(W)
    return h + h2, Q, R


def largest_ritz(H: np.ndarray, R_next: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta, Y, residual) of the k Ritz values of largest |theta| of H (m x m), their unit
    vectors Y (m x k) and residual norms ||R_next Y[-b:]|| (module docstring); a complex pair
    cut by k is completed (k + 1 values)."""
    theta, Y = np.linalg.eig(H)
    order = np.argsort(-np.abs(theta), kind="stable")
    take = k + 1 if k < theta.size and abs(theta[order[k - 1]].imag) > 0 and \
        np.isclose(theta[order[k]], np.conj(theta[order[k - 1]]), rtol=1e-12, atol=0) else k
    sel = order[:take]
    b = R_next.shape[0]
    res = np.linalg.norm(R_next @ Y[-b:, sel], axis=0)
    return theta[sel], Y[:, sel], res


def shift_invert_eigs(solve, M, n: int, k: int, block: int = BLOCK, tol: float = TOLERANCE,
                      max_dim: int | None = None, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(lambda (k,), X (n, k)): the k eigenpairs of A x = lambda M x nearest 0, for
    solve(B) = A^-1 B (B of shape (n, b)) and M sparse (n x n), by the shift-invert block
    Arnoldi of the module docstring (no restarts; the space grows by `block` vectors until
    every wanted Ritz pair meets tol, checked every 64 vectors from 2k on).  X's columns
    have unit 2-norm.  NotConverged past max_dim (default min(n - block, max(4k, k + 512)))."""
    max_dim = min(n - block, max(4 * k, k + 512)) if max_dim is None else max_dim
    V = np.empty((n, max_dim + block))
    # the start block in the range of OP (as ARPACK's dgetv0 does for a pencil): a random block
    # carries components of the stiffest modes that no later product of OP removes
    start = np.random.default_rng(seed).standard_normal((n, block))
    V[:, :block] = np.linalg.qr(solve(np.asarray(M @ start)))[0]
    H = np.zeros((max_dim + block, max_dim + block))
    dim, next_check = block, max(2 * k, k + 2 * block)
    while True:
        j0 = dim - block
        W = solve(np.asarray(M @ V[:, j0:dim]))
        h, Q, R = _orthonormalise(V[:, :dim], W)
        H[:dim, j0:dim] = h
        H[dim:dim + block, j0:dim] = R
        if dim >= next_check or dim + block > max_dim:
            theta, Y, res = largest_ritz(H[:dim, :dim], R, k)
            if np.all(res <= tol * np.abs(theta)):
                Vm = V[:, :dim]
                X = (Vm @ Y.real) + 1j * (Vm @ Y.imag)      # two real products, not one complex
                return 1.0 / theta, X / np.linalg.norm(X, axis=0)
            if dim + block > max_dim:
                worst = float(np.max(res / np.abs(theta)))
                raise NotConverged(f"block Arnoldi: {k} eigenpairs not converged in {dim} vectors "
                                   f"(worst relative residual {worst:.1e}, {tol:g} required)")
            next_check = dim + CHECK_EVERY
        V[:, dim:dim + block] = Q
        dim += block
