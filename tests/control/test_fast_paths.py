"""The build's faster numerical paths against the exact ones they replace (issue 32, item 1):
each agrees with its reference within the tolerance stated, or gives the same bytes.

* sigma_max_2x2 (closed form) against LAPACK's SVD (np.linalg.norm(., 2)): a few eps;
* _mu_upper (closed form, vectorised over the scalings) against the loop over the
  scalings with the SVD it replaces: 1e-13 relative;
* zoh's memory of the large systems: the same bytes as a fresh hold, read-only;
* modal_zoh (the hold at any step from one eigendecomposition) against zoh (expm): 1e-12
  relative to the largest entry, over badly scaled states, a zero and real eigenvalues;
  zoh itself for a defective matrix;
* mode_shapes_at's memory: the bytes of the product, read-only, per pair of array objects;
* truth_stability's eigenvalues-only path against the full decomposition: 1e-9 (the margin
  at which it decomposes fully, EIGVALS_MARGIN), and the full path, with the modes named,
  for an unstable loop.
"""

import numpy as np
import pytest

from builder.control import estimator, sampled
from builder.control.margins import _mu_upper, sigma_max_2x2


def _stack(rng, n):
    return rng.standard_normal((n, 2, 2)) + 1j * rng.standard_normal((n, 2, 2))


def test_sigma_max_closed_form_equals_the_svd():
    rng = np.random.default_rng(0)
    M = _stack(rng, 2000)
    # the cases that cancel in the textbook formula: near-isotropic (scaled unitary) and rank one
    Q = np.linalg.qr(_stack(rng, 200))[0] * rng.uniform(1e-3, 1e3, (200, 1, 1))
    Q[:, 1] *= 1 + 1e-9
    u, v = _stack(rng, 200)[:, :, :1], _stack(rng, 200)[:, :1, :]
    for S in (M, Q, u @ v, 1e-150 * M, 1e150 * M):
        ref = np.linalg.norm(S, 2, axis=(1, 2))
        got = sigma_max_2x2(S[:, 0, 0], S[:, 0, 1], S[:, 1, 0], S[:, 1, 1])
        np.testing.assert_allclose(got, ref, rtol=8 * np.finfo(float).eps, atol=0)


def _mu_upper_svd(M, grid=np.linspace(-8.0, 8.0, 161)):
    """The previous implementation: the SVD of every scaled matrix, one scaling at a time."""
    best = np.linalg.norm(M, 2, axis=(1, 2))
    for ld in grid:
        d = np.exp(ld)
        Ms = M.copy()
        Ms[:, 0, 1] *= 1 / d
        Ms[:, 1, 0] *= d
        best = np.minimum(best, np.linalg.norm(Ms, 2, axis=(1, 2)))
    return best


def test_mu_upper_equals_the_svd_loop():
    rng = np.random.default_rng(1)
    M = _stack(rng, 500)
    M[:, 0, 1] *= 1e3                                  # badly scaled: the optimum at ln d ~ 3.5
    np.testing.assert_allclose(_mu_upper(M), _mu_upper_svd(M), rtol=1e-13, atol=0)
    M3 = rng.standard_normal((20, 3, 3))
    np.testing.assert_array_equal(_mu_upper(M3), np.linalg.norm(M3, 2, axis=(1, 2)))


def test_modal_zoh_equals_expm_at_every_step(monkeypatch):
    monkeypatch.setattr(sampled, "_HOLD_MEMO", {})
    monkeypatch.setattr(sampled, "_ZOH_MEMO", {})
    rng = np.random.default_rng(7)
    n, m = 41, 2
    # lightly damped modes from 1 Hz to 5 kHz, a rigid state (lambda = 0), a real pole, and
    # states scaled by 1e-6 to 1e6 (the sensors' low-passes against the modes)
    w = 2 * np.pi * np.geomspace(1.0, 5e3, 19)
    A0 = np.zeros((n, n))
    for i, wi in enumerate(w):
        A0[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[0.0, wi], [-wi, -0.02 * wi]]       # chi omega, chi'
    A0[38, 38], A0[39, 39], A0[40, 40] = 0.0, -3.0, -400.0
    T = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    D = np.diag(10.0 ** rng.uniform(-6, 6, n))
    A = D @ T @ A0 @ np.linalg.inv(T) @ np.linalg.inv(D)
    B = D @ rng.standard_normal((n, m))
    for h in np.geomspace(5e-4, 1e-2, 5):
        Phi, Gam = sampled.modal_zoh(A, B, h)
        P0, G0 = sampled._zoh(A, B, h)
        for got, ref in ((Phi, P0), (Gam, G0)):
            d = D.diagonal()
            scaled = lambda X: X / d[:, None] * (d[None, :] if X.shape[1] == n else 1.0)
            np.testing.assert_allclose(scaled(got), scaled(ref), rtol=0, atol=1e-12 * np.abs(scaled(ref)).max())
        assert not Phi.flags.writeable and sampled.modal_zoh(A, B, h)[0] is Phi     # remembered
    J, b = np.array([[-1.0, 1.0], [0.0, -1.0]]), np.ones((2, 1))                   # defective
    assert sampled.modal_hold(J, b) is None
    np.testing.assert_array_equal(sampled.modal_zoh(J, b, 0.1)[0], sampled._zoh(J, b, 0.1)[0])


def test_mode_shapes_memory_gives_the_bytes_of_the_product(monkeypatch):
    from types import SimpleNamespace

    from builder.control import sensors
    monkeypatch.setattr(sensors, "_SHAPES_MEMO", [])
    rng = np.random.default_rng(3)
    rows, T = rng.standard_normal((5, 300)), rng.standard_normal((300, 12))
    sm, red = SimpleNamespace(surface_rows=rows), SimpleNamespace(right=T)
    got = sensors.mode_shapes_at(sm, red)
    np.testing.assert_array_equal(got, rows @ T)
    assert not got.flags.writeable and sensors.mode_shapes_at(sm, red) is got
    other = SimpleNamespace(right=T[:, :6])                   # another array object: computed again
    np.testing.assert_array_equal(sensors.mode_shapes_at(sm, other), rows @ T[:, :6])
    for k in range(sensors.SHAPES_MEMO_SIZE + 2):
        sensors.mode_shapes_at(SimpleNamespace(surface_rows=rows[:, :300 - k]), SimpleNamespace(right=T[:300 - k]))
    assert len(sensors._SHAPES_MEMO) == sensors.SHAPES_MEMO_SIZE


def test_zoh_memory_gives_the_bytes_of_a_fresh_hold(monkeypatch):
    monkeypatch.setattr(sampled, "_ZOH_MEMO", {})
    rng = np.random.default_rng(2)
    n = sampled.ZOH_MEMO_STATES
    A, B = rng.standard_normal((n, n)) / np.sqrt(n) - np.eye(n), rng.standard_normal((n, 2))
    fresh = sampled._zoh(A, B, 1e-3)
    first, again = sampled.zoh(A, B, 1e-3), sampled.zoh(A.copy(), B.copy(), 1e-3)
    assert again[0] is first[0]                       # remembered by content, not identity
    for a, b in zip(first, fresh):
        assert np.array_equal(a, b) and not a.flags.writeable
    other = sampled.zoh(A, B, 2e-3)
    assert not np.array_equal(other[0], first[0])
    small = sampled.zoh(A[:10, :10], B[:10], 1e-3)    # small systems: not remembered, writeable
    assert small[0].flags.writeable and len(sampled._ZOH_MEMO) == 2


class _Plant:
    """The parts of a ReducedModel that truth_stability reads (n modes, their frequencies)."""

    def __init__(self, n):
        self.n_modes, self.frequencies_hz = n, np.linspace(1.0, 10.0, n)
        self.eigenvalues = (2 * np.pi * self.frequencies_hz) ** 2 + 0j


def _loop_with_radius(rho, n=40, seed=3):
    rng = np.random.default_rng(seed)
    z = rho * np.exp(1j * rng.uniform(0, np.pi, n // 2)) * rng.uniform(0.3, 1.0, n // 2)
    z[0] = rho * np.exp(0.3j)
    D = np.zeros((n, n))
    for k, zk in enumerate(z):                        # real 2 x 2 blocks of conjugate pairs
        D[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[zk.real, zk.imag], [-zk.imag, zk.real]]
    V = rng.standard_normal((n, n)) + 3 * np.eye(n)
    return V @ D @ np.linalg.inv(V)


@pytest.mark.parametrize("rho", [0.7, 0.999999, 1.0 - 1e-10, 1.02])
def test_truth_stability_eigenvalues_only_path(monkeypatch, rho):
    M = _loop_with_radius(rho)
    monkeypatch.setattr(estimator, "truth_closed_loop", lambda *a: M)
    monkeypatch.setattr(estimator, "mode_label", lambda plant, i: f"mode {i}")
    loop = type("Loop", (), {"h": 1e-3})()
    design = type("Design", (), {"n_modes": 5})()
    calls = []
    eig = np.linalg.eig
    monkeypatch.setattr(np.linalg, "eig", lambda A: calls.append(1) or eig(A))
    r = estimator.truth_stability(_Plant(19), None, None, loop, design)
    exact = float(np.abs(eig(M)[0]).max())
    assert r["spectral_radius"] == pytest.approx(exact, rel=1e-12, abs=0)
    assert r["stable"] == (rho < 1.0)
    assert bool(calls) == (rho >= 1.0 - estimator.EIGVALS_MARGIN)   # vectors only near or past 1
    if rho < 1.0 - estimator.EIGVALS_MARGIN:
        assert r["unstable"] == []
    if rho > 1.0:
        assert r["unstable"] and r["unstable"][0]["multiplier"] == pytest.approx(rho, rel=1e-12)
        assert r["unstable"][0]["mode"].startswith("mode ")


def test_served_steps_map_is_the_same_on_one_thread_or_two(monkeypatch):
    """builder.control.threads: the served-steps map's points side by side give the same
    bytes, in the same order, as one after the other (each point single-threaded and
    deterministic)."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller, served_steps_map
    from builder.control.threads import THREADS_ENV, map_checks
    cfg = config.load_paper_mesh()
    des = design_controller(cfg, build_aeroelastic(cfg))
    out = {}
    for n in ("1", "2"):
        monkeypatch.setenv(THREADS_ENV, n)
        out[n] = served_steps_map(cfg, des, (5e-4, 1e-2))
    assert out["1"] == out["2"]
    # the build runs the map beside the design report and stops it when the report refuses
    # the design: with the event set no point is evaluated
    import threading
    from builder.control.design import ServedMapCancelled
    stop = threading.Event()
    stop.set()
    with pytest.raises(ServedMapCancelled):
        served_steps_map(cfg, des, (5e-4, 1e-2), cancel=stop)
    monkeypatch.setenv(THREADS_ENV, "2")
    mats = [np.random.default_rng(i).standard_normal((60, 60)) for i in range(5)]
    got = map_checks(np.linalg.eigvals, mats)
    for a, b in zip(got, mats):
        assert np.array_equal(a, np.linalg.eigvals(b))


def _recursion(seed, n=40, ns=5, m=2, spread=0.0):
    """A stable controller recursion (spectral radius 0.9); spread > 0: its states scaled over
    10^(-spread) to 10^(spread), as the sensors' low-pass states scale the estimator's."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.9 / np.abs(np.linalg.eigvals(A)).max()
    s = 10.0 ** np.linspace(-spread, spread, n)
    return (A * s[:, None] / s[None, :], rng.standard_normal((n, ns)) * s[:, None], rng.standard_normal((n, m)) * s[:, None],
            rng.standard_normal((m, n)) / s[None, :], 0.1 * rng.standard_normal((m, m)))


@pytest.mark.parametrize("spread", [0.0, 4.5])
def test_controller_response_equals_the_direct_solves(spread):
    """controller_response (one balanced complex Schur form, forward substitution for every
    frequency) against the direct solve per frequency of the balanced recursion (the
    reference: on the default wing the unbalanced direct solve itself is off by 4e-8, the
    balanced one and the Schur path agree to 8e-11): 1e-10 of each frequency's largest entry."""
    import scipy.linalg as la
    from builder.control.margins import controller_response, controller_response_direct
    Ae, Ly, Bh, K, Ku = _recursion(5, spread=spread)
    f = np.geomspace(1e-2, 499.0, 300)
    Ab, (d, _) = la.matrix_balance(Ae, permute=False, separate=True)
    ref = controller_response_direct(Ab, Ly / d[:, None], Bh / d[:, None], K * d[None, :], Ku, 1e-3, f)
    got = controller_response(Ae, Ly, Bh, K, Ku, 1e-3, f)
    for a, b in zip(ref, got):
        scale = np.abs(a).max(axis=(1, 2), keepdims=True)
        assert np.all(np.abs(b - a) <= 1e-10 * scale)


@pytest.mark.parametrize("spread", [0.0, 4.5])
def test_plant_response_from_the_modal_hold_equals_the_resolvent(spread):
    """builder.control.margins.plant_response takes the plant's eigendecomposition from the
    modal hold (the balanced A's, shared with the served-steps map and the ladder): the
    response equals C (zI - Phi)^-1 Gamma + D/z with Phi, Gamma from expm, 1e-10 relative to
    its largest entry, also over states scaled by 10^(+-spread) as the sensors' low-passes
    scale the plant (measured on the default wing's 799-state truth plant: 1e-10 with the
    hold, 3e-8 with np.linalg.eig of the unbalanced A that it replaces)."""
    from builder.control.margins import plant_response
    rng = np.random.default_rng(7)
    n, m, ns, h = 30, 2, 3, 1e-3
    A = rng.standard_normal((n, n)) * 50.0
    A -= (np.abs(np.linalg.eigvals(A).real).max() + 5.0) * np.eye(n)
    s = 10.0 ** np.linspace(-spread, spread, n)
    A, B = A * s[:, None] / s[None, :], rng.standard_normal((n, m)) * s[:, None]
    C, D = rng.standard_normal((ns, n)) / s[None, :], rng.standard_normal((ns, m))
    f = np.array([0.1, 3.0, 40.0, 200.0, 450.0])
    got = plant_response(A, B, C, D, h, f)
    Phi, Gam = sampled.zoh(A, B, h)
    z = np.exp(2j * np.pi * f * h)
    ref = np.stack([C @ np.linalg.solve(zk * np.eye(n) - Phi, Gam) + D / zk for zk in z])
    assert np.abs(got - ref).max() <= 1e-10 * np.abs(ref).max()


def _run_loop_step_by_step(plant, sensors, est, loop, design, x0, steps, noise):
    """run_loop as it was written before its one-matrix form: the FMUs' recursion step by step."""
    system = estimator.plant_system(plant, sensors, est)
    m, ns = system.B.shape[1], system.C.shape[0]
    Phip, Gam_all = sampled.zoh(system.A, np.hstack([system.B, system.B_noise]), loop.h)
    Gamp, Gamw = Gam_all[:, :m], Gam_all[:, m:]
    Cp, Dp, Dw, off = system.C, system.D, system.D_noise, system.offset
    Kc = estimator.estimator_gain(loop, design.n_modes, est.n_modes, est.n_states)
    nb = system.n_base
    xs, u, xe, ys = np.empty((steps + 1, nb)), np.empty((steps, m)), np.empty((steps, est.n_states)), np.empty((steps, ns))
    x = estimator.start_state(system, np.asarray(x0, dtype=float))
    xs[0] = x[:nb]
    held = prev = np.zeros(m)
    w_held = np.zeros(ns)
    xi = None
    for k in range(steps):
        y = Cp @ x + Dp @ held + Dw @ w_held + off
        xp = est.J @ (y - off - est.D @ held) if xi is None else est.Phi @ xi + est.Gamma @ held
        xi = xp + est.L @ (y - off - est.C @ xp - est.D @ held)
        c = -Kc @ xi - loop.K_u @ prev
        u[k] = c if loop.master == "gauss-seidel" else prev
        xe[k], ys[k] = xi, y
        w_held = noise[k] if noise is not None else np.zeros(ns)
        x = Phip @ x + Gamp @ u[k] + Gamw @ w_held
        xs[k + 1] = x[:nb]
        held, prev = u[k], c
    return {"x": xs, "u": u, "estimate": xe, "y": ys}


def test_run_loop_equals_the_step_by_step_recursion():
    """estimator.run_loop (every step after the first one product with the loop's matrix)
    against the recursion written step by step as the FMUs compute it, both timing classes,
    with and without sensor noise: 1e-10 relative to each record's largest entry (measured on
    the paper mesh: x, u, y 4e-15; the estimate 1.3e-12, its sensors' low-pass states scaled
    some 1e9 against the modes, so that its largest entry carries the others' round-off; the
    default wing 3e-14 over 1500 steps)."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller, estimator_at, loop_for
    cfg = config.load_paper_mesh()
    des = design_controller(cfg, build_aeroelastic(cfg))
    h = cfg.fmu.step_size
    est = estimator_at(cfg, des, h)
    x0 = np.zeros(1 + 2 * des.truth_plant.n_modes)
    x0[0], x0[1:3] = -des.reduced.roll_rate, 1e-5
    noise = np.random.default_rng(3).standard_normal((400, len(des.sensors.specs))) * des.sensors.noise_std(h)
    for master in ("gauss-seidel", "jacobi"):
        loop = loop_for(cfg, des, h, master, est)[0]
        for w in (None, noise):
            got = estimator.run_loop(des.truth_plant, des.sensors, est, loop, des.reduced, x0, 400, w)
            ref = _run_loop_step_by_step(des.truth_plant, des.sensors, est, loop, des.reduced, x0, 400, w)
            for k in ref:
                assert got[k].shape == ref[k].shape
                assert np.abs(got[k] - ref[k]).max() <= 1e-10 * np.abs(ref[k]).max(), (master, w is None, k)


def test_refined_margins_lie_between_the_grid_points_and_converge(monkeypatch):
    """margins.refine_peaks: each disk margin's worst point located between the frequency
    grid's points.  The refined margin is never above the grid's (the largest |S - 1/2|
    seen, grid included), its frequency is the one more levels give to 1e-6 relative and
    the margin to 1e-12 (measured on the default wing: 5e-8 and 1e-13; where the maximum lies
    is known only to about sqrt(eps) relative, the curve being flat there), and every margin
    still comes from the loop: a loop made worse (the gain doubled) has smaller margins."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control import margins
    from builder.control.design import design_controller, estimator_at, loop_for
    cfg = config.load_paper_mesh()
    des = design_controller(cfg, build_aeroelastic(cfg))
    h = cfg.fmu.step_size
    est = estimator_at(cfg, des, h)
    loop = loop_for(cfg, des, h, "jacobi", est)[0]
    refine = margins.refine_peaks

    def run(levels):
        monkeypatch.setattr(margins, "refine_peaks", lambda r, m, f, g: refine(r, m, f, g, levels=levels))
        return estimator.truth_margins(des.truth_plant, des.sensors, est, loop, des.reduced)["margins"]
    grid, fine, finer = run(0), run(margins.PEAK_LEVELS), run(margins.PEAK_LEVELS + 6)
    for k in grid:
        assert fine[k]["alpha"] <= grid[k]["alpha"]
        assert fine[k]["alpha"] == pytest.approx(finer[k]["alpha"], rel=1e-12, abs=0)
        assert fine[k]["frequency_Hz"] == pytest.approx(finer[k]["frequency_Hz"], rel=1e-6, abs=0)
    from dataclasses import replace
    worse = estimator.truth_margins(des.truth_plant, des.sensors, est, replace(loop, K_x=2 * loop.K_x), des.reduced)
    assert worse["margins"]["all_electrodes"]["alpha"] < fine["all_electrodes"]["alpha"]
