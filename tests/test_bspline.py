"""skimsk.video.bspline against scipy.interpolate (the functions it stands in for on the trial
path): design matrices, evaluation and derivatives, interpolating splines (natural quintic,
not-a-knot cubic)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline, CubicSpline, make_interp_spline

from skimsk.video import bspline


def _knots(rng, n, k):
    u = np.sort(rng.uniform(0.0, 3.0, n))
    return u, np.r_[[u[0]] * k, u, [u[-1]] * k]


@pytest.mark.parametrize("k", [2, 3, 5])
def test_design_matrix_and_evaluation_match_scipy(k):
    rng = np.random.default_rng(k)
    u, t = _knots(rng, 40, k)
    x = np.r_[u, rng.uniform(u[0], u[-1], 50), u[-1]]
    ref = BSpline.design_matrix(x, t, k).toarray()
    np.testing.assert_allclose(bspline.design_matrix(x, t, k).toarray(), ref, rtol=0, atol=1e-12)
    c = rng.normal(size=(t.size - k - 1, 3))
    spl = BSpline(t, c, k, extrapolate=False)
    for nu in range(k):
        ref = spl.derivative(nu)(x) if nu else spl(x)
        got = bspline.evaluate(t, c, k, x, nu, extrapolate=False)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    out = bspline.evaluate(t, c, k, np.array([u[0] - 0.1, u[-1] + 0.1]), extrapolate=False)
    assert np.all(np.isnan(out))


def test_natural_quintic_interpolation_matches_scipy():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.uniform(0.005, 0.012, 120))
    y = np.cumsum(rng.normal(size=(120, 4)), axis=0)
    z = np.zeros(4)
    bc = ([(3, z), (4, z)], [(3, z), (4, z)])
    ref = make_interp_spline(x, y, k=5, bc_type=bc, axis=0)
    t, c, k = bspline.interp_spline(x, y, 5, bc)
    np.testing.assert_allclose(t, ref.t, rtol=0, atol=0)
    xe = np.linspace(x[0], x[-1], 333)
    for nu in range(3):
        want = ref(xe, nu)
        np.testing.assert_allclose(bspline.evaluate(t, c, k, xe, nu), want, rtol=0,
                                   atol=1e-9 * np.abs(want).max())


@pytest.mark.parametrize("n", [4, 5, 30])
def test_not_a_knot_cubic_matches_cubic_spline(n):
    rng = np.random.default_rng(n)
    x = np.sort(rng.choice(np.arange(3 * n), n, replace=False)).astype(float)
    y = rng.normal(size=(n, 2))
    xe = np.arange(-2.0, 3 * n + 2.0)          # extrapolated beyond both ends as well
    want = CubicSpline(x, y, axis=0)(xe)
    t, c, k = bspline.interp_spline(x, y, 3)
    np.testing.assert_allclose(bspline.evaluate(t, c, k, xe), want, rtol=0,
                               atol=1e-9 * np.abs(want).max())
