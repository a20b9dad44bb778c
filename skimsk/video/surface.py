"""Snow surface z = s(x, y) from surveyed points (the pole bottoms).

Smoothing thin-plate spline (Duchon 1977; Wahba 1990, Spline Models for Observational Data,
ch. 2), fitted with ``scipy.interpolate.RBFInterpolator(kernel="thin_plate_spline",
smoothing=...)``'s system, solved here (:class:`ThinPlate`; scipy.interpolate costs 0.4 s of
start-up; tests/test_surface.py holds the two to 1e-9). The smoothing is given, or chosen by leave-one-out cross-validation over a
grid (closed form: the spline minimizes squared error plus a penalty that does not depend on
the points, so the leave-one-out error at point i is c_i / B_ii with c = B z the kernel
coefficients and B the kernel block of the inverse of the fit's system; Rippa 1999, Adv.
Comput. Math. 11:193; Craven & Wahba 1979), or from a known survey error (smallest smoothing whose residual RMS reaches
it, Morozov's discrepancy principle). Height, gradient (central differences, 1 mm step; the
spline is C1) and upward unit normal are evaluated anywhere in the trial frame (Z up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

_SMOOTH_GRID = np.r_[0.0, np.geomspace(1e-6, 1e4, 21)]
_STEP = 1e-3


@dataclass(frozen=True)
class SnowSurface:
    """Fitted surface. residual_m: z - s(x, y) at the fit points; loo_rms_m: leave-one-out
    prediction RMS (m) at the chosen smoothing; bounds: (xmin, xmax, ymin, ymax) of the data."""

    interp: ThinPlate
    points_m: np.ndarray          # (N, 3)
    smoothing: float
    residual_m: np.ndarray        # (N,)
    loo_rms_m: float
    bounds: tuple[float, float, float, float]

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residual_m ** 2)))

    def height(self, x, y) -> np.ndarray:
        """s(x, y) in m, same shape as the broadcast x, y."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self.interp(np.c_[x.ravel(), y.ravel()]).reshape(x.shape)

    def gradient(self, x, y) -> np.ndarray:
        """(..., 2) = (ds/dx, ds/dy), unitless."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        gx = (self.height(x + _STEP, y) - self.height(x - _STEP, y)) / (2 * _STEP)
        gy = (self.height(x, y + _STEP) - self.height(x, y - _STEP)) / (2 * _STEP)
        return np.stack([gx, gy], axis=-1)

    def normal(self, x, y) -> np.ndarray:
        """(..., 3) upward unit normal (-sx, -sy, 1) / norm."""
        g = self.gradient(x, y)
        n = np.concatenate([-g, np.ones(g.shape[:-1] + (1,))], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def clearance(self, xyz_m) -> np.ndarray:
        """Height of points (..., 3) above the surface (vertical distance, m)."""
        p = np.asarray(xyz_m, float)
        return p[..., 2] - self.height(p[..., 0], p[..., 1])

    def inside(self, x, y) -> np.ndarray:
        """True where (x, y) lies in the bounding box of the surveyed points (no extrapolation
        beyond it should be trusted)."""
        x0, x1, y0, y1 = self.bounds
        x, y = np.asarray(x), np.asarray(y)
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


class ThinPlate:
    """The smoothing thin-plate spline s(p) = sum_i a_i K(|p - p_i|) + b0 + b' (p - c0) / sc
    through points xy (N, 2) with values z (N,): [[K + s I, P], [P', 0]] [a; b] = [z; 0]
    (K(r) = r² log r, P = [1, (xy - c0) / sc]: the centred, scaled linear polynomials, as
    ``scipy.interpolate.RBFInterpolator(xy, z, kernel="thin_plate_spline", smoothing=s,
    degree=1)`` builds and solves it). Called with points (M, 2): the values (M,)."""

    def __init__(self, xy, z, smoothing: float):
        self.xy = np.asarray(xy, float)
        z = np.asarray(z, float)
        n = len(z)
        self.c0 = self.xy.mean(axis=0)
        self.sc = max(float(np.abs(self.xy - self.c0).max()), 1e-12)
        M = np.zeros((n + 3, n + 3))
        M[:n, :n] = _kernel(self.xy, self.xy) + smoothing * np.eye(n)
        M[:n, n:] = self._poly(self.xy)
        M[n:, :n] = M[:n, n:].T
        sol = np.linalg.solve(M, np.r_[z, np.zeros(3)])
        self.a, self.b = sol[:n], sol[n:]

    def _poly(self, p):
        return np.c_[np.ones(len(p)), (p - self.c0) / self.sc]

    def __call__(self, p) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p, float))
        return _kernel(p, self.xy) @ self.a + self._poly(p) @ self.b


def _kernel(p, q) -> np.ndarray:
    """(M, N) thin-plate kernel r² log r between points p (M, 2) and q (N, 2) (0 at r = 0)."""
    r = np.linalg.norm(p[:, None, :] - q[None, :, :], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r > 0, r ** 2 * np.log(np.where(r > 0, r, 1.0)), 0.0)


def _fit(xy, z, s):
    return ThinPlate(xy, z, s)


def _loo(xy, z, s):
    """Leave-one-out prediction RMS (m) of ``_fit(xy, z, s)``: exactly what refitting without
    each point in turn gives (:func:`_loo_refit`), from one solve of the fit's system
    [[K + s I, P], [P', 0]] (K: thin-plate kernel r² log r, P: [1, x, y])."""
    n = len(z)
    c0 = xy.mean(axis=0)
    d = xy - c0
    sc = max(float(np.abs(d).max()), 1e-12)
    r = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        K = np.where(r > 0, r ** 2 * np.log(r), 0.0)
    Pm = np.c_[np.ones(n), d / sc]                  # a basis of the linear polynomials
    M = np.zeros((n + 3, n + 3))
    M[:n, :n] = K + s * np.eye(n)
    M[:n, n:] = Pm
    M[n:, :n] = Pm.T
    B = np.linalg.solve(M, np.r_[np.eye(n), np.zeros((3, n))])[:n]
    err = (B @ z) / np.diag(B)
    return float(np.sqrt(np.mean(err ** 2)))


def _loo_refit(xy, z, s):
    """:func:`_loo` by refitting without each point (the definition; tests check the two)."""
    n = len(z)
    err = np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        err[i] = z[i] - _fit(xy[keep], z[keep], s)(xy[i:i + 1])[0]
    return float(np.sqrt(np.mean(err ** 2)))


def fit_surface(points_m, *, smoothing: float | None = None,
                noise_sd_m: float | None = None) -> SnowSurface:
    """Fit z = s(x, y) to points (N, 3) m (N >= 4, not all on one line in plan).

    smoothing: the kernel system's smoothing (m² scale of the kernel system); None -> from
    ``noise_sd_m`` (discrepancy principle) when given, else leave-one-out CV."""
    p = np.asarray(points_m, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"fit_surface: points must be (N, 3) m, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("fit_surface: points contain NaN/inf")
    if len(p) < 4:
        raise InputError(f"fit_surface: {len(p)} points; need at least 4 (pole bottoms)")
    xy, z = p[:, :2], p[:, 2]
    sv = np.linalg.svd(xy - xy.mean(0), compute_uv=False)
    if sv[1] < 1e-6 * max(sv[0], 1e-12):
        raise InputError("fit_surface: the points lie on a line in plan; a surface needs "
                         "points spread in x and y")
    if len({tuple(r) for r in np.round(xy, 9)}) != len(xy):
        raise InputError("fit_surface: two points share the same (x, y)")
    if smoothing is None:
        if noise_sd_m is not None:
            if noise_sd_m <= 0:
                raise InputError("fit_surface: noise_sd_m must be > 0")
            smoothing = float(_SMOOTH_GRID[-1])
            for s in _SMOOTH_GRID:
                r = z - _fit(xy, z, s)(xy)
                if np.sqrt(np.mean(r ** 2)) >= noise_sd_m:
                    smoothing = float(s)
                    break
        else:
            scores = [_loo(xy, z, s) for s in _SMOOTH_GRID]
            smoothing = float(_SMOOTH_GRID[int(np.argmin(scores))])
    elif smoothing < 0:
        raise InputError(f"fit_surface: smoothing must be >= 0, got {smoothing}")
    interp = _fit(xy, z, smoothing)
    res = z - interp(xy)
    bounds = (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()),
              float(xy[:, 1].max()))
    return SnowSurface(interp, p, float(smoothing), res, _loo(xy, z, smoothing), bounds)


def fit_surface_from_poles(control_points, **kw) -> SnowSurface:
    """Fit the snow surface to the control points of kind "pole_bottom"."""
    bottoms = control_points.select("pole_bottom")
    if len(bottoms.ids) == 0:
        raise InputError("fit_surface_from_poles: no control points of kind 'pole_bottom' "
                         "(mark the pole bottoms in control_points.csv, column kind)")
    return fit_surface(bottoms.xyz_m, **kw)
