"""Sparse factorisations, the symmetric eigen-solve, modal-basis flutter and static divergence.

References: dense LAPACK solves of the same matrices, the closed-form spectrum of a
fixed-fixed spring-mass chain, the full-order pencil (an independent computation path
from the modal basis), and hand-built static-divergence problems with known roots.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from builder.fe import solvers
from builder.aero.flutter import (FlutterVerificationError, ModalBasis, divergence_lambda, flutter_analysis)
from builder.fe.solvers import SolverUnavailable, available_backend, factorize, lowest_modes

BACKENDS = ["superlu", "scipy"] + (["pardiso"] if available_backend("auto") == "pardiso" else [])


def chain(n: int, k: float = 3.0, m: float = 2.0):
    """Fixed-fixed chain of n masses m and n + 1 springs k: K tridiagonal, M = m I;
    omega_j^2 = (4 k / m) sin^2(j pi / (2 (n + 1))), j = 1..n."""
    K = sp.diags([-k * np.ones(n - 1), 2 * k * np.ones(n), -k * np.ones(n - 1)], [-1, 0, 1], format="csr")
    M = sp.identity(n, format="csr") * m
    j = np.arange(1, n + 1)
    return K, M, 4 * k / m * np.sin(j * np.pi / (2 * (n + 1))) ** 2


def fe_like_nonsymmetric(n: int = 400, seed: int = 3):
    """A structurally symmetric, nonsymmetric matrix like K + K_A: SPD chain plus a
    small skew coupling (1 % of the diagonal)."""
    K, _, _ = chain(n)
    rng = np.random.default_rng(seed)
    skew = sp.diags([0.06 * rng.standard_normal(n - 1)], [1], shape=(n, n))
    return (K + skew - skew.T * 0.5).tocsr()


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_and_transposed_solve_match_dense(backend):
    A = fe_like_nonsymmetric()
    Ad = A.toarray()
    b = np.random.default_rng(1).standard_normal((A.shape[0], 3))
    f = factorize(A, backend=backend)
    assert f.backend == backend
    # round-off bound: cond(A) ~ 7e4 for this chain, so 1e-9 relative is a wide margin over eps * cond
    np.testing.assert_allclose(f.solve(b), np.linalg.solve(Ad, b), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f.solve(b[:, 0], transpose=True), np.linalg.solve(Ad.T, b[:, 0]), rtol=1e-9,
                               atol=1e-12)
    f.release()


@pytest.mark.parametrize("backend", BACKENDS)
def test_symmetric_factorisation_uses_the_upper_triangle_and_solves(backend):
    K, _, _ = chain(300)
    b = np.linspace(0, 1, 300)
    f = factorize(K, symmetric=True, backend=backend)
    np.testing.assert_allclose(K @ f.solve(b), b, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_lowest_modes_of_a_spring_mass_chain_match_the_closed_form(backend):
    K, M, exact = chain(500)
    lam, phi = lowest_modes(K, M, 10, backend=backend)
    # ARPACK converges to machine precision here; 1e-9 relative covers the factor's round-off
    np.testing.assert_allclose(lam, exact[:10], rtol=1e-9)
    np.testing.assert_allclose(phi.T @ (M @ phi), np.eye(10), atol=1e-9)


def test_bad_input_is_refused_by_name(monkeypatch):
    with pytest.raises(ValueError, match="A: a square sparse matrix"):
        factorize(np.eye(3))
    with pytest.raises(ValueError, match="A: a square sparse matrix"):
        factorize(sp.csr_matrix(np.ones((3, 4))))
    with pytest.raises(ValueError, match="backend: 'mumps' given, one of"):
        factorize(sp.identity(3, format="csr"), backend="mumps")
    monkeypatch.setenv(solvers.ENV, "umfpack")
    with pytest.raises(ValueError, match=r"'umfpack' given.*SMARTWING_SPARSE_SOLVER"):
        available_backend()
    monkeypatch.delenv(solvers.ENV)
    K, M, _ = chain(20)
    with pytest.raises(ValueError, match=r"k: 19 given, an integer in \[1, 18\]"):
        lowest_modes(K, M, 19)
    with pytest.raises(ValueError, match="b: 5 rows given, 20 required"):
        factorize(K, symmetric=True).solve(np.ones(5))


def test_pardiso_requested_without_mkl_names_the_fallback(monkeypatch):
    monkeypatch.setattr(solvers, "_PARDISO", None)
    monkeypatch.setattr(solvers, "_PARDISO_CHECKED", True)
    with pytest.raises(SolverUnavailable, match='"superlu" always works'):
        available_backend("pardiso", 10 ** 6)
    assert available_backend("auto", 10 ** 6) == "superlu"


def test_auto_uses_superlu_below_the_size_where_pardiso_pays():
    assert available_backend("auto", solvers.PARDISO_MIN_UNKNOWNS - 1) == "superlu"


def _diag_basis(omega2, K1):
    n = len(omega2)
    z = np.zeros((n, n))
    return ModalBasis(np.asarray(omega2, float), np.eye(n), np.asarray(K1, float), z, z)


def test_static_divergence_root_is_found_and_refined_on_the_full_order():
    # K + lam K1 with K = diag(1..8), K1 = -e1 e1^T - 0.5 e3 e3^T: singular at lam = 1 and 6
    n = 8
    K = sp.diags(np.arange(1.0, n + 1), format="csr")
    K1d = np.zeros((n, n))
    K1d[0, 0], K1d[2, 2] = -1.0, -0.5
    K1 = sp.csr_matrix(K1d)
    M = sp.identity(n, format="csr")
    lam = divergence_lambda(_diag_basis(np.arange(1.0, n + 1), K1d), K, K1, M, (1e-3, 100.0))
    assert lam == pytest.approx(1.0, rel=2e-3)          # the bisection's REL_TOL = 1e-3, plus margin
    # only the second root inside the range
    lam = divergence_lambda(_diag_basis(np.arange(1.0, n + 1), K1d), K, K1, M, (2.0, 100.0))
    assert lam == pytest.approx(6.0, rel=2e-3)
    assert divergence_lambda(_diag_basis(np.arange(1.0, n + 1), K1d), K, K1, M, (7.0, 100.0)) is None


def test_a_spurious_modal_divergence_candidate_is_dropped():
    # the basis claims a root at lam = 0.5 (a wrong projection); the full order has it at 1 only
    n = 8
    K = sp.diags(np.arange(1.0, n + 1), format="csr")
    K1d = np.zeros((n, n))
    K1d[0, 0] = -1.0
    wrong = K1d.copy()
    wrong[1, 1] = -4.0                                    # omega2 = 2: root at 2 / 4 = 0.5
    lam = divergence_lambda(_diag_basis(np.arange(1.0, n + 1), wrong), K, sp.csr_matrix(K1d),
                            sp.identity(n, format="csr"), (1e-3, 100.0))
    assert lam == pytest.approx(1.0, rel=2e-3)


@pytest.fixture(scope="module")
def coarse_wing():
    from dataclasses import replace

    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    cfg = config.load_default()
    cfg = replace(cfg, mesh=replace(cfg.mesh, chordwise=4, spanwise=12))
    return build_aeroelastic(cfg)


def test_modal_basis_flutter_agrees_with_the_full_order_sweep(coarse_wing):
    full = flutter_analysis(coarse_wing, n=20, basis="full")
    modal = flutter_analysis(coarse_wing, n=20)
    assert modal.basis == "modal" and modal.verification["passed"]
    # both bisect to REL_TOL = 0.1 % in q; the basis error itself is < 1e-4 (verification)
    assert modal.flutter_q == pytest.approx(full.flutter_q, rel=2e-3)
    assert modal.flutter_frequency == pytest.approx(full.flutter_frequency, rel=5e-3)
    assert (modal.divergence_q is None) == (full.divergence_q is None)


def test_a_too_small_basis_fails_its_full_order_check(coarse_wing):
    with pytest.raises(FlutterVerificationError, match="more than 0.005; use more modes"):
        flutter_analysis(coarse_wing, n=10, n_modes=6)
    with pytest.raises(ValueError, match=r"n_modes: 1 given"):
        flutter_analysis(coarse_wing, n=10, n_modes=1)
    with pytest.raises(ValueError, match="basis: 'dense' given"):
        flutter_analysis(coarse_wing, n=10, basis="dense")


def test_flutter_cli_refuses_bad_basis_options(capsys):
    from builder.cli import main
    assert main(["flutter", "--modes", "1"]) == 2
    assert "--modes = 1; an integer in [2," in capsys.readouterr().err
    assert main(["flutter", "--modes", "20", "--full-order"]) == 2
    assert "exclude each other" in capsys.readouterr().err


def test_complex_matrices_factorise_with_superlu():
    # K + i w C - w^2 M of the chain: frequency responses factorise complex matrices
    K, M, _ = chain(200)
    A = (K + 1j * 0.3 * K - 0.5 * M).tocsr()
    b = np.random.default_rng(2).standard_normal(200)
    f = factorize(A)
    assert f.backend == "superlu"
    np.testing.assert_allclose(f.solve(b), np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-12)


def test_a_bad_solver_variable_is_one_line_on_the_command_line(monkeypatch, capsys):
    from builder import config
    from builder.cli import main
    monkeypatch.setenv(solvers.ENV, "umfpack")
    assert main(["flutter", str(config.shipped_case("paper_wing_16"))]) == 2
    err = capsys.readouterr().err
    assert "sparse solver backend: 'umfpack' given" in err and "Traceback" not in err
