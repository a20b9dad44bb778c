"""The few B-spline functions a trial needs, without ``scipy.interpolate``.

Importing ``scipy.interpolate`` costs about 0.4 s of CPU (scipy 1.17: it imports
``scipy.optimize``, ``scipy.special`` and ``scipy.spatial``), a tenth of a whole ``skimsk gap``
trial, for four small functions. Same methods as scipy: the basis by the Cox-de Boor recursion
(de Boor 1978, *A Practical Guide to Splines*, ch. X, BSPLVB), derivatives by differencing the
coefficients (ibid., ch. X (12)), interpolation by collocation (ibid., ch. XIII) with scipy's
knot choices (``make_interp_spline``: ``_augknt`` with end-derivative conditions, ``_not_a_knot``
otherwise; ``CubicSpline``'s not-a-knot is the latter for k = 3). tests/test_bspline.py holds
them to ``scipy.interpolate`` within 1e-10.
"""
from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.linalg import solve_banded


def _last_span(t: np.ndarray, k: int) -> int:
    n = t.size - k - 1
    i = n - 1
    while i > k and t[i] == t[i + 1]:
        i -= 1
    return i


def basis(t, k: int, x):
    """(i (m,), B (m, k+1)): the k+1 B-splines of degree k on knots t that are non-zero at each
    x (m,), those of index i-k .. i (Cox-de Boor recursion)."""
    t = np.asarray(t, float)
    x = np.atleast_1d(np.asarray(x, float))
    i = np.clip(np.searchsorted(t, x, side="right") - 1, k, _last_span(t, k))
    B = np.zeros((x.size, k + 1))
    B[:, 0] = 1.0
    left = np.empty((x.size, k + 1))
    right = np.empty((x.size, k + 1))
    for j in range(1, k + 1):
        left[:, j] = x - t[i + 1 - j]
        right[:, j] = t[i + j] - x
        saved = np.zeros(x.size)
        for r in range(j):
            den = right[:, r + 1] + left[:, j - r]
            tmp = B[:, r] / den
            B[:, r] = saved + right[:, r + 1] * tmp
            saved = left[:, j - r] * tmp
        B[:, j] = saved
    return i, B


def design_matrix(x, t, k: int) -> sparse.csr_matrix:
    """(m, n) sparse matrix of the n = len(t)-k-1 B-splines of degree k at x (m,)
    (``scipy.interpolate.BSpline.design_matrix(x, t, k)``)."""
    t = np.asarray(t, float)
    i, B = basis(t, k, x)
    n = t.size - k - 1
    cols = (i[:, None] - k + np.arange(k + 1)[None]).ravel()
    rows = np.repeat(np.arange(B.shape[0]), k + 1)
    return sparse.csr_matrix((B.ravel(), (rows, cols)), shape=(B.shape[0], n))


def derivative(t, c, k: int, nu: int = 1):
    """(t', c', k - nu): the nu-th derivative of the spline (t, c, k) as a spline."""
    t = np.asarray(t, float)
    c = np.asarray(c, float)
    for _ in range(nu):
        n = t.size - k - 1
        dt = t[k + 1:k + n] - t[1:n]
        with np.errstate(divide="ignore", invalid="ignore"):
            fac = np.where(dt > 0, k / np.where(dt > 0, dt, 1.0), 0.0)
        c = (c[1:n] - c[:n - 1]) * fac.reshape((-1,) + (1,) * (c.ndim - 1))
        t, k = t[1:-1], k - 1
    return t, c, k


def evaluate(t, c, k: int, x, nu: int = 0, extrapolate: bool = True) -> np.ndarray:
    """The spline sum_j c_j B_j(x) (c (n,) or (n, ...)) or its nu-th derivative at x (m,);
    outside [t[k], t[n]] NaN when not ``extrapolate`` (``scipy.interpolate.BSpline``)."""
    t, c, k = derivative(t, c, k, nu) if nu else (np.asarray(t, float), np.asarray(c, float), k)
    x = np.asarray(x, float)
    xs = x.ravel()
    i, B = basis(t, k, xs)
    idx = i[:, None] - k + np.arange(k + 1)[None]                  # (m, k+1)
    c2 = c.reshape(c.shape[0], -1)
    out = np.einsum("mj,mjp->mp", B, c2[idx]).reshape((xs.size,) + c.shape[1:])
    if not extrapolate:
        n = t.size - k - 1
        out[(xs < t[k]) | (xs > t[n])] = np.nan
    return out.reshape(x.shape + c.shape[1:])


def interp_spline(x, y, k: int = 3, bc=None):
    """(t, c, k) of the spline of degree k interpolating y (n, ...) at x (n,) increasing
    (``scipy.interpolate.make_interp_spline(x, y, k, bc_type=bc, axis=0)``): ``bc`` None for
    not-a-knot (odd k), else ([(order, value), ...] at x[0], [...] at x[-1]) with
    k - 1 conditions in all."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if bc is None:
        if k % 2 != 1 or x.size < k + 1:
            raise ValueError("interp_spline: not-a-knot needs an odd k and at least k + 1 points")
        m = (k + 1) // 2
        t = np.r_[(x[0],) * (k + 1), x[m:x.size - m], (x[-1],) * (k + 1)]
        left, right = [], []
    else:
        left, right = bc
        if len(left) + len(right) != k - 1:
            raise ValueError(f"interp_spline: {k - 1} end conditions needed for k = {k}")
        t = np.r_[(x[0],) * k, x, (x[-1],) * k]
    # rows in scipy's order: left conditions, the values, right conditions
    nl = len(left)
    conds = [(r, x[0], nu) for r, (nu, _) in enumerate(left)]
    conds += [(nl + x.size + r, x[-1], nu) for r, (nu, _) in enumerate(right)]
    ab, lo, up = _assemble(t, k, x, conds, nl)
    n = t.size - k - 1
    rhs_shape = (n,) + y.shape[1:]
    rhs = np.zeros(rhs_shape)
    rhs[nl:nl + x.size] = y
    for r, (_, v) in enumerate(left):
        rhs[r] = v
    for r, (_, v) in enumerate(right):
        rhs[nl + x.size + r] = v
    c = solve_banded((lo, up), ab, rhs.reshape(n, -1)).reshape(rhs_shape)
    return t, c, k


def _assemble(t, k, x, conds, nl):
    """Banded matrix (solve_banded form) of the interpolation rows (after the nl left
    conditions) and the derivative rows of ``conds`` [(row, point, order)]."""
    n = t.size - k - 1
    i, B = basis(t, k, x)
    r = nl + np.arange(x.size)[:, None]                             # (m, 1)
    cols = i[:, None] - k + np.arange(k + 1)[None]                  # (m, k+1)
    der = []
    for rr, xp, nu in conds:
        vals = _deriv_row(t, k, xp, nu)
        nz = np.flatnonzero(vals)
        der.append((rr, nz, vals[nz]))
    lo = max([0, int(np.max(r - cols))] + [rr - int(nz.min()) for rr, nz, _ in der])
    up = max([0, int(np.max(cols - r))] + [int(nz.max()) - rr for rr, nz, _ in der])
    ab = np.zeros((lo + up + 1, n))
    ab[up + r - cols, cols] = B
    for rr, nz, v in der:
        ab[up + rr - nz, nz] = v
    return ab, lo, up


def _deriv_row(t, k, xp, nu) -> np.ndarray:
    """(n,) the nu-th derivative of each B-spline of (t, k) at the point xp: only the k+1 of the
    knot span i at xp are non-zero there, B-splines of the local knots t[i-k .. i+k+1]
    (differentiated as splines with one unit coefficient each). At a clamped end (k+1 equal
    knots) a spline's value is its first / last coefficient: the differenced coefficients'
    first / last row, no basis to evaluate."""
    n = t.size - k - 1
    row = np.zeros(n)
    if xp == t[0] and t[k] == t[0]:
        row[:k + 1] = derivative(t[:2 * k + 2], np.eye(k + 1), k, nu)[1][0]
        return row
    if xp == t[-1] and t[-k - 1] == t[-1]:
        row[n - k - 1:] = derivative(t[-2 * k - 2:], np.eye(k + 1), k, nu)[1][-1]
        return row
    i = int(np.clip(np.searchsorted(t, xp, side="right") - 1, k, _last_span(t, k)))
    row[i - k:i + 1] = evaluate(t[i - k:i + k + 2], np.eye(k + 1), k, [xp], nu)[0]
    return row
