"""Mesh, assembly and the electromechanical condensation."""

import numpy as np
import pytest

from builder import config
from builder.fe.element import element_matrices, hex8_shape, gauss_hex
from builder.config.library import builtin
from builder.fe.materials import lamina
from builder.fe.mesh import build_mesh
from builder.fe.structure import build_structure
from validation.common import passive_material, twist_along_span


def test_default_mesh_counts():
    m = build_mesh(config.load_paper_mesh())
    assert (m.n_nodes, m.n_elements) == (54, 16)            # whole wing: 2 x 9 x 3 nodes
    half = m.nodes[:, 1] >= -1e-12
    assert half.sum() == 30                                   # the paper's 30 nodes per half (root shared)
    assert m.node_sets["root"].size == 6
    assert np.all(m.elements.max(axis=1) < m.n_nodes)
    assert m.nodes.flags.writeable is False


def test_shape_functions_partition_of_unity():
    pts, _ = gauss_hex(3)
    N, dN = hex8_shape(pts)
    np.testing.assert_allclose(N.sum(axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(dN.sum(axis=1), 0.0, atol=1e-15)


def test_inverted_element_is_refused():
    X = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    c, e, eps = lamina(builtin("pvdf_drawn"), 0.0, "+z")
    with pytest.raises(ValueError, match="non-positive Jacobian"):
        element_matrices(X[None, [4, 5, 6, 7, 0, 1, 2, 3]], np.zeros(1, int), c[None], e[None], eps[None], np.array([1780.0]))


def test_condensation_matches_the_full_coupled_solve():
    """Independent path: solve the whole coupled indefinite system with the electrode
    potentials prescribed (dense), and compare with K u = B_V V of the condensed model."""
    cfg = config.load_paper_mesh()
    model = build_structure(cfg)
    gm = model.global_matrices
    nn = model.mesh.n_nodes
    V = np.array([120.0, -35.0])
    A = np.block([[gm.k_uu.toarray(), gm.k_uphi.toarray()], [gm.k_uphi.T.toarray(), -gm.k_phiphi.toarray()]])
    x = np.zeros(4 * nn)
    known = np.zeros(4 * nn, bool)
    known[:3 * nn][~(model.dof_index.ravel() >= 0)] = True          # clamped displacements = 0
    for name, nodes in model.electrode_nodes.items():
        known[3 * nn + nodes] = True
        if name in model.electrode_names:
            x[3 * nn + nodes] = V[model.electrode_names.index(name)]
    unk = ~known
    x[unk] = np.linalg.solve(A[np.ix_(unk, unk)], -A[np.ix_(unk, known)] @ x[known])
    u_full = x[:3 * nn][model.free_dofs]
    u_cond = model.static_displacement(V)
    # Forward error: the clamped thin plate has cond(K) ~ 2.5e11 (in-plane vs bending
    # stiffness), so two exact-in-exact-arithmetic paths may differ by cond * eps ~ 6e-5.
    np.testing.assert_allclose(u_cond, u_full, rtol=1e-4, atol=1e-4 * np.abs(u_full).max())
    # Backward error: the condensed solution with the recovered potentials satisfies the
    # full coupled equations to round-off (relative residual per block < 1e-12).
    phi_i = model.potential_from_displacement @ u_cond + model.potential_from_voltage @ V
    xc = x.copy()
    xc[:3 * nn][model.free_dofs] = u_cond
    xc[3 * nn + model.internal_nodes] = phi_i
    r = A @ xc
    scale = np.abs(A) @ np.abs(xc)
    assert np.max(np.abs(r[:3 * nn][model.free_dofs]) / scale[:3 * nn][model.free_dofs].max()) < 1e-12
    ri = 3 * nn + model.internal_nodes
    assert np.max(np.abs(r[ri]) / scale[ri].max()) < 1e-12


def test_equal_voltages_roll_the_wing():
    """Same layer orientation on both halves: equal voltages give alpha(-y) = -alpha(y)."""
    model = build_structure(config.load_paper_mesh())
    U = model.nodal(model.static_displacement([100.0, 100.0]))
    y, alpha = twist_along_span(model.mesh.nodes, U)
    np.testing.assert_allclose(alpha, -alpha[::-1], atol=1e-12 * np.abs(alpha).max())
    assert alpha[-1] > 0


def test_static_response_is_linear_in_voltage():
    model = build_structure(config.load_paper_mesh())
    u1 = model.static_displacement([1.0, 0.0])
    u2 = model.static_displacement([0.0, 1.0])
    np.testing.assert_allclose(model.static_displacement([3.0, -2.0]), 3 * u1 - 2 * u2,
                               rtol=1e-10, atol=1e-14)


def test_voltage_count_is_checked():
    model = build_structure(config.load_paper_mesh())
    with pytest.raises(ValueError, match="voltages: 1 given"):
        model.static_displacement([1.0])


def test_passive_plate_without_electrodes_builds():
    d = {"geometry": {"chord": 0.2, "semi_span": 0.4, "model": "half"},
         "mesh": {"chordwise": 2, "spanwise": 3},
         "layers": [{"material": "iso", "thickness": 2e-3}],
         "materials": {"iso": passive_material(70e9, 0.3, 2700.0)}}
    model = build_structure(config.from_dict(d))
    assert model.voltage_input.shape == (model.n_free, 0)
    assert model.n_free == 3 * (3 * 4 * 2 - 3 * 2)   # 3 x 4 x 2 nodes minus the 3 x 2 root nodes


@pytest.mark.parametrize("formulation", ["trilinear", "incompatible"])
def test_kernel_matches_the_textbook_b_matrix_form(formulation):
    """The production kernel (gradient pairs x material tensors, per layer) reproduces the
    plain B^T c B / B^T e^T G / G^T eps G sums on distorted elements of two layers."""
    from reference_element import reference_matrices
    rng = np.random.default_rng(7)
    X0 = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
                  float) * [0.05, 0.03, 0.001]
    X = X0[None] + rng.uniform(-0.15, 0.15, (6, 8, 3)) * [0.05, 0.03, 0.001]
    tables = [lamina(builtin("pvdf_drawn"), s, p) for s, p in ((45.0, "+z"), (-30.0, "-z"))]
    c, e, eps = (np.array([t[i] for t in tables]) for i in range(3))
    rho = np.array([1780.0, 1700.0])
    layer = np.array([0, 1, 0, 1, 1, 0])
    em = element_matrices(X, layer, c, e, eps, rho, formulation)
    ref = reference_matrices(X, c[layer], e[layer], eps[layer], rho[layer], formulation)
    for got, want in zip(em.flat(), ref):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-11 * np.abs(want).max())


def test_sparse_helpers_match_scipy():
    """The direct CSR builders equal SciPy's own constructions."""
    import scipy.sparse as sp
    from builder.fe.assembly import expand_identity, node_pair_pattern, scatter_blocks
    rng = np.random.default_rng(3)
    m = build_mesh(config.load_paper_mesh())
    a = sp.random(m.n_nodes, m.n_nodes, density=0.1, random_state=4, format="csr")
    np.testing.assert_array_equal(expand_identity(a, 3).toarray(), sp.kron(a, np.eye(3)).toarray())
    pat = node_pair_pattern(m.elements, m.n_nodes)
    blocks = rng.standard_normal((m.n_elements, 8, 8, 3, 1))
    got = scatter_blocks(pat, blocks).toarray()
    want = np.zeros((3 * m.n_nodes, m.n_nodes))
    for e_, nodes in enumerate(m.elements):
        for a_ in range(8):
            for b_ in range(8):
                want[3 * nodes[a_]:3 * nodes[a_] + 3, nodes[b_]] += blocks[e_, a_, b_, :, 0]
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
