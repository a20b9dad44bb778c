"""Snow surface fit against analytic surfaces."""
import numpy as np
import pytest

from skimsk.video import rig as R
from skimsk.errors import InputError
from skimsk.video.surface import fit_surface, fit_surface_from_poles


def test_plain_slope_from_rig_pole_bottoms():
    rig = R.make_rig(3)
    s = fit_surface_from_poles(rig.control_points())
    a = rig.slope_rad
    xx, yy = np.meshgrid(np.linspace(-9, 9, 15), np.linspace(-5, 5, 11))
    assert np.max(np.abs(s.height(xx, yy) + xx * np.tan(a))) < 0.004
    n = s.normal(xx, yy)
    ang = np.arccos(np.clip(n @ np.array([np.sin(a), 0.0, np.cos(a)]), -1, 1))
    assert np.max(ang) < np.deg2rad(0.1)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0)
    assert s.rms_m < 0.005 and s.loo_rms_m < 0.006          # survey error 3-5 mm (3D)
    assert s.inside(0.0, 0.0) and not s.inside(30.0, 0.0)
    assert s.clearance(np.array([1.0, 2.0, -np.tan(a) + 0.5])) == pytest.approx(0.5, abs=0.005)


def test_curved_surface_height_and_gradient():
    rng = np.random.default_rng(0)

    def f(x, y):
        return -0.2 * x + 0.4 * np.sin(x / 6) * np.cos(y / 5)

    def grad(x, y):
        return np.stack([-0.2 + 0.4 / 6 * np.cos(x / 6) * np.cos(y / 5),
                         -0.4 / 5 * np.sin(x / 6) * np.sin(y / 5)], -1)

    x = rng.uniform(-12, 12, 120)
    y = rng.uniform(-8, 8, 120)
    pts = np.c_[x, y, f(x, y) + 0.003 * rng.standard_normal(120)]
    s = fit_surface(pts)
    xx, yy = np.meshgrid(np.linspace(-9, 9, 10), np.linspace(-6, 6, 8))
    assert np.max(np.abs(s.height(xx, yy) - f(xx, yy))) < 0.01
    assert np.max(np.abs(s.gradient(xx, yy) - grad(xx, yy))) < 0.01
    s2 = fit_surface(pts, noise_sd_m=0.003)
    assert 0.0015 < s2.rms_m < 0.0045
    exact = fit_surface(pts, smoothing=0.0)
    assert np.max(np.abs(exact.residual_m)) < 1e-9


def test_surface_bad_inputs():
    with pytest.raises(InputError, match="at least 4"):
        fit_surface(np.zeros((3, 3)))
    with pytest.raises(InputError, match="line in plan"):
        fit_surface(np.c_[np.arange(6.0), 2 * np.arange(6.0), np.zeros(6)])
    with pytest.raises(InputError, match="NaN"):
        fit_surface(np.array([[0, 0, 0], [1, 0, np.nan], [0, 1, 0], [1, 1, 0.0]]))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        fit_surface(np.zeros((5, 2)))


def test_closed_form_loo_is_the_refit_loo():
    """The leave-one-out RMS from one solve (Rippa 1999) against refits without each point."""
    from skimsk.video.surface import _SMOOTH_GRID, _loo, _loo_refit
    rng = np.random.default_rng(4)
    x, y = rng.uniform(-15, 15, 40), rng.uniform(-6, 6, 40)
    z = -0.3 * x + 0.2 * np.sin(y / 3) + 0.004 * rng.standard_normal(40)
    xy = np.c_[x, y]
    grid = _SMOOTH_GRID[::4]
    fast = np.array([_loo(xy, z, s) for s in grid])
    ref = np.array([_loo_refit(xy, z, s) for s in grid])
    np.testing.assert_allclose(fast, ref, rtol=1e-6)
    assert np.argmin(fast) == np.argmin(ref)


@pytest.mark.parametrize("smoothing", [0.0, 1e-3, 10.0])
def test_thin_plate_matches_scipy_rbf_interpolator(smoothing):
    from scipy.interpolate import RBFInterpolator
    from skimsk.video.surface import ThinPlate
    rng = np.random.default_rng(3)
    xy = rng.uniform(-20.0, 30.0, (25, 2))
    z = 0.3 * xy[:, 0] - 0.1 * xy[:, 1] + rng.normal(0.0, 0.5, 25)
    p = rng.uniform(-25.0, 35.0, (60, 2))
    ref = RBFInterpolator(xy, z, kernel="thin_plate_spline", smoothing=smoothing, degree=1)(p)
    np.testing.assert_allclose(ThinPlate(xy, z, smoothing)(p), ref, rtol=0, atol=1e-9)
