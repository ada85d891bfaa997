"""Lamina rotation against closed forms (paper Eqs 11-16)."""

import math

import numpy as np
import pytest

from builder.config.library import EPS0, builtin
from builder.fe.materials import lamina, rotate, rotation_about_z


@pytest.mark.parametrize("theta", [0.0, 20.0, 45.0, -45.0, 90.0])
def test_e36_closed_form(theta):
    mat = builtin("pvdf_drawn")
    c, e, eps = lamina(mat, theta, "+z")
    t = math.radians(theta)
    e31, e32 = mat.e[2, 0], mat.e[2, 1]
    assert e[2, 5] == pytest.approx((e31 - e32) * math.sin(t) * math.cos(t), abs=1e-15)
    # e31_bar = e31 cos^2 + e32 sin^2 (tensor rotation of a diagonal e_3ij)
    assert e[2, 0] == pytest.approx(e31 * math.cos(t) ** 2 + e32 * math.sin(t) ** 2, rel=1e-12)


def test_equal_d31_d32_gives_no_twisting_constant():
    c, e, eps = lamina(builtin("pvdf_benchmark"), 45.0, "+z")
    assert abs(e[2, 5]) < 1e-15


def test_poling_reversal_flips_e_only():
    mat = builtin("pvdf_drawn")
    c1, e1, p1 = lamina(mat, 30.0, "+z")
    c2, e2, p2 = lamina(mat, 30.0, "-z")
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(e1, -e2)


def test_isotropic_stiffness_is_rotation_invariant():
    mat = builtin("aluminium")
    c, _, _ = rotate(mat, rotation_about_z(0.7))
    np.testing.assert_allclose(c, mat.c, rtol=0, atol=1e-6 * mat.c.max())


def test_engineering_conversion():
    """e = d c and eps_S = eps_T - d c d^T, checked on the d31 entry by hand."""
    mat = builtin("pvdf_drawn")
    E, nu = 2.0e9, 0.29
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    d31, d32, d33 = 23e-12, 3e-12, -33e-12
    e31 = d31 * (lam + 2 * mu) + d32 * lam + d33 * lam
    assert mat.e[2, 0] == pytest.approx(e31, rel=1e-12)
    e33 = (d31 + d32) * lam + d33 * (lam + 2 * mu)
    eps33_S = 12.0 * EPS0 - (d31 * e31 + d32 * mat.e[2, 1] + d33 * e33)
    assert mat.eps[2, 2] == pytest.approx(eps33_S, rel=1e-12)
