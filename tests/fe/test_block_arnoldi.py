"""The shift-invert block Arnoldi (builder.fe.block_arnoldi) against the ARPACK path it
replaces for the truth-plant ladder's reductions, on a small aeroelastic wing (4 x 12
elements per half, 1080 free DOF), with tolerances derived from ARPACK's own round-off:

* eigenvalues: ARPACK against itself from another start vector (v0 = 1 + 1e-3 r) differs by
  2.8e-9 relative on this wing at 30 km, 4.8e-9 at 40.2 km (2.5e-10 on the default wing):
  K + K_A's condition (about 1e9) sets how well any solver on its factors fixes an
  eigenvalue.  The block Arnoldi agrees with ARPACK to 2.0e-9 at 30 km, 1.3e-8 at 40.2 km
  (2.7 x the spread, in the near-degenerate pairs of the two halves); required: 3 x the
  spread the test measures (as the ladder test), at most 3e-8.  (A dense solve is no
  sharper reference: the QZ of (K + K_A, M) is off by 2.4e-6, the dense A^-1 M by 5.5e-7.)
* backward error ||A x - lambda M x|| / ((||A||_1 + |lambda| ||M||_1) ||x||), an a-posteriori
  check that needs no reference: 5.3e-12 (ARPACK 8.7e-13); required: 1e-10.
"""

import tomllib

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from builder import config
from builder.aero.aeroelastic import build_aeroelastic
from builder.fe.block_arnoldi import NotConverged, shift_invert_eigs
from builder.fe.solvers import factorize


@pytest.fixture(scope="module")
def small_wing():
    d = tomllib.loads(open(config.load_default().source).read())
    d["mesh"]["chordwise"], d["mesh"]["spanwise"] = 4, 12
    return build_aeroelastic(config.from_dict(d))


def _backward_error(A, M, lam, X):
    nA, nM = spla.norm(A, 1), spla.norm(M, 1)
    return np.linalg.norm(A @ X - (M @ X) * lam, axis=0) / ((nA + np.abs(lam) * nM) * np.linalg.norm(X, axis=0))


K_MODES = 100


@pytest.fixture(scope="module")
def arpack_reference(small_wing):
    """ARPACK's K_MODES eigenvalues of (K + K_A, M) nearest 0 and its own round-off spread
    (the relative distance of each to the nearest from two other start vectors, v0 = 1 +
    1e-3 r, the larger: one sample of a round-off spread is a rough estimate), computed once
    for both tests below: the eigenvalues of (A', M) are those of (A, M) (M symmetric), each
    with the same condition number |x| |y| / |y' M x| (x and y swap), so one reference and
    one spread serve the transposed solve too (the three ARPACK runs were 2 x 3 before)."""
    m, k = small_wing, K_MODES
    KA = (m.stiffness + m.stiffness_aero).tocsc()
    lu = factorize(KA, label="K + K_A")

    def arpack(v0):
        r = spla.eigs(KA, k=k + 4, M=m.mass, sigma=0.0, which="LM", v0=v0, OPinv=lu.operator())[0]
        return r[np.argsort(np.abs(r))]
    ref = arpack(np.ones(m.n_free))
    spread = max(np.min(np.abs(arpack(1.0 + 1e-3 * np.random.default_rng(seed).standard_normal(m.n_free)) - l))
                 / abs(l) for seed in (1, 2) for l in ref[:k])
    return ref[:k], spread, lu


@pytest.mark.parametrize("transpose", [False, True])
def test_block_arnoldi_agrees_with_arpack(small_wing, arpack_reference, transpose):
    m, k = small_wing, K_MODES
    ref, spread, lu = arpack_reference
    KA = (m.stiffness + m.stiffness_aero).tocsc()
    A = KA.T.tocsc() if transpose else KA
    lam, X = shift_invert_eigs(lambda B: lu.solve(B, transpose=transpose), m.mass, m.n_free, k)
    # ARPACK's own spread from other start vectors sets the tolerance (3 x, as the ladder test)
    tol = max(3.0 * spread, 1e-9)
    assert tol <= 3e-8                                           # a sane floor: K + K_A's condition
    for l in lam[np.argsort(np.abs(lam), kind="stable")][:k]:     # each is one of ARPACK's
        assert np.min(np.abs(ref - l)) <= tol * abs(l)
    np.testing.assert_allclose(np.sort(np.abs(lam))[:k], np.sort(np.abs(ref)), rtol=tol)
    assert _backward_error(A, m.mass, lam, X).max() < 1e-10
    np.testing.assert_allclose(np.linalg.norm(X, axis=0), 1.0, rtol=1e-12)


def test_block_arnoldi_is_reproducible_and_reports_no_convergence(small_wing):
    m = small_wing
    lu = factorize((m.stiffness + m.stiffness_aero).tocsc(), label="K + K_A")
    a = shift_invert_eigs(lu.solve, m.mass, m.n_free, 40)
    b = shift_invert_eigs(lu.solve, m.mass, m.n_free, 40)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    with pytest.raises(NotConverged, match="not converged in"):
        shift_invert_eigs(lu.solve, m.mass, m.n_free, 40, max_dim=48)


def _response(red, f_hz: float) -> np.ndarray:
    """The truth plant's physical displacement per volt q(s) = T (s^2 + C s + Lambda)^-1 F + R_s
    at s = 2 pi f (0.1 + i): invariant to the basis a solver picks in a near-degenerate
    pair's plane."""
    s = 2 * np.pi * f_hz * (0.1 + 1j)
    n = red.n_modes
    return red.right @ np.linalg.solve(s * s * np.eye(n) + s * red.damping + red.stiffness, red.input) \
        + red.static_residual


def test_ladder_reduction_agrees_with_the_arpack_path(small_wing, monkeypatch):
    """modal_reduction of 100 modes by the block Arnoldi (BLOCK_ARNOLDI_DOF lowered to this
    wing) against ARPACK's, no further than ARPACK is from itself with another start vector
    (v0 = 1 + 1e-3 r; measured ratio 0.7 to 0.9, required at most 3): the eigenvalues and
    the truth plant's frequency response at 0.3 to 300 Hz (ARPACK's own spread there: 7e-9
    to 5e-4 of the response; the modal coordinates themselves are not compared: the two
    halves' modes come in near-degenerate pairs, 1.7e-4 apart here, 6e-9 on the default
    wing, whose coordinates are a basis of the pair's plane that each solver picks by
    round-off); and a biorthonormal pair L^T M T = I."""
    from builder.control import reduction
    monkeypatch.setenv("SMARTWING_CACHE", "off")
    arpack = reduction._modal_reduction(small_wing, 100, True, None)
    eigs = reduction.spla.eigs
    start = 1e-3 * np.random.default_rng(1).standard_normal(small_wing.n_free)
    monkeypatch.setattr(reduction.spla, "eigs", lambda *a, **k: eigs(*a, **{**k, "v0": k["v0"] + start}))
    other_start = reduction._modal_reduction(small_wing, 100, True, None)
    monkeypatch.setattr(reduction.spla, "eigs", lambda *a, **k: pytest.fail("ARPACK called"))
    monkeypatch.setattr(reduction, "BLOCK_ARNOLDI_DOF", 1000)
    block = reduction._modal_reduction(small_wing, 100, True, None)
    rel = lambda r: np.abs(r.eigenvalues - arpack.eigenvalues) / np.abs(arpack.eigenvalues)
    assert rel(block).max() <= 3 * rel(other_start).max()
    for f in (0.3, 3.0, 30.0, 300.0):
        q0 = _response(arpack, f)
        spread = np.abs(_response(other_start, f) - q0).max()
        assert np.abs(_response(block, f) - q0).max() <= 3 * spread + 1e-12 * np.abs(q0).max()
    M = small_wing.mass
    np.testing.assert_allclose(block.left.T @ (M @ block.right), np.eye(block.n_modes), atol=1e-9)
