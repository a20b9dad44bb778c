"""Least-squares fits of candidate effects, blocked cross-validation and the noise floor.

Fits minimise the weighted squared normalized residual after the effect(s), ``r + sum
contribution``, over chosen frames: bounded linear least squares for linear effects
(``Effect.basis``), projected Gauss-Newton for the others, trust-region reflective
``least_squares`` where that does not converge (Branch, Coleman & Li 1999), a grid search for
1-parameter grid effects (refined between grid values in closed form when the contribution is
interpolated between tabulated rows, ``Effect.grid_axis``); several effects by block
coordinate descent (their contributions add). Cross-validation leaves one time window out (blocked CV for
dependent data; Roberts et al. 2017, Ecography 40:913).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Candidate:
    effect: object
    prep: object

    @property
    def label(self):
        return self.effect.label

    def delta(self, x):
        return self.effect.contribution(self.prep, np.asarray(x, float))

    @property
    def basis(self):
        """(P, T, C) linear basis and the channels it touches, cached (None: nonlinear)."""
        if not hasattr(self, "_basis"):
            B = self.effect.basis(self.prep)
            cols = None if B is None else np.flatnonzero(np.any(B != 0, axis=(0, 1)))
            object.__setattr__(self, "_basis", None if B is None else (B[:, :, cols], cols))
        return self._basis


class Linearized:
    """A candidate replaced by its first-order expansion about ``x0`` (central differences):
    contribution(x) ~ offset + sum_i x_i B_i. Used by the null test, where hundreds of fits on
    surrogate residuals only need the chance level, not exact nonlinear fits."""

    def __init__(self, cand, x0):
        self.effect, self.prep = cand.effect, cand.prep
        x0 = np.asarray(x0, float)
        lo, hi = self.effect.bounds()
        h = 1e-4 * np.maximum(hi - lo, 1e-9)
        cols = []
        for i in range(x0.size):
            xp, xm = x0.copy(), x0.copy()
            xp[i], xm[i] = min(x0[i] + h[i], hi[i]), max(x0[i] - h[i], lo[i])
            cols.append((cand.delta(xp) - cand.delta(xm)) / max(xp[i] - xm[i], 1e-300))
        B = np.stack(cols)
        self.offset = cand.delta(x0) - np.einsum("i,itc->tc", x0, B)
        nz = np.flatnonzero(np.any(B != 0, axis=(0, 1)))
        self.basis = (B[:, :, nz], nz)
        self.label = cand.label

    def delta(self, x):
        B, nz = self.basis
        out = self.offset.copy()
        out[:, nz] += np.einsum("i,itc->tc", np.asarray(x, float), B)
        return out


class Problem:
    """Normalized residual Y (T, C), weights w (T, C) (0 = missing), scale (C,)."""

    def __init__(self, stage, frame_window):
        self.Y = stage.normalized
        self.w = stage.valid.astype(float)
        self.scale = stage.scale
        self.win = frame_window

    def frames(self, windows):
        """(T,) bool: the frames of ``windows`` (cached per window list; read-only)."""
        cache = self.__dict__.setdefault("_frames", {})
        key = (id(self.win), tuple(windows))
        m = cache.get(key)
        if m is None or m[0] is not self.win:
            f = np.isin(self.win, list(windows))
            f.flags.writeable = False
            m = cache[key] = (self.win, f)
        return m[1]

    def ss(self, R, fw):
        return float(np.sum(fw[:, None] * self.w * R ** 2))

    def resid(self, cands, xs, Y=None):
        R = self.Y.copy() if Y is None else Y.copy()
        for c, x in zip(cands, xs):
            R += self.scale * c.delta(x)
        return R


def _fit_one(P, c, Y, fw, x0=None):
    e = c.effect
    lo, hi = e.bounds()
    if e.grid is not None and e.n == 1 and not isinstance(c, Linearized):
        sw = np.sqrt(fw[:, None] * P.w)
        tab = e.grid_table(c.prep) if hasattr(e, "grid_table") else None
        if tab is not None:            # (G, T, C) contributions at the grid values
            vals = np.einsum("gtc,gtc->g", *(2 * [sw[None] * (Y[None] + P.scale * tab)]))
        else:
            vals = [float(np.sum((sw * (Y + P.scale * c.delta([g]))) ** 2)) for g in e.grid]
        j = int(np.argmin(vals))
        if not getattr(e, "refine", True):
            return np.array([e.grid[j]])
        axis = getattr(e, "grid_axis", None)
        if tab is not None and axis in ("linear", "log"):
            return np.array([_grid_refine(e.grid, axis, tab, sw, Y, P.scale, vals, j)])
        a, b = e.grid[max(j - 1, 0)], e.grid[min(j + 1, e.grid.size - 1)]
        if b > a:
            from scipy.optimize import minimize_scalar
            r = minimize_scalar(lambda g: float(np.sum((sw * (Y + P.scale * c.delta([g]))) ** 2)),
                                bounds=(a, b), method="bounded", options={"xatol": 1e-6 * (b - a)})
            best = r.x if r.fun <= vals[j] else e.grid[j]
        else:
            best = e.grid[j]
        return np.array([best])
    if c.basis is not None:                      # linear: normal equations, shared per frame
        Gt, Ht = _frame_normal(P, c, Y)
        G = np.einsum("t,tij->ij", fw, Gt)
        g = -(fw @ Ht)
        if not np.any(np.diag(G) > 0):
            return e.null()
        x = np.linalg.lstsq(G, g, rcond=None)[0]       # the convex problem's minimizer: when it
        if np.all(x >= lo) and np.all(x <= hi):        # is inside the bounds it is the answer
            return x
        return box_lsq(G, g, lo, hi)
    sw = np.sqrt(fw[:, None] * P.w)
    span = hi - lo
    # start strictly inside the bounds: trf's scaling stalls on a start at a bound
    if x0 is None and hasattr(e, "fit_start") and not isinstance(c, Linearized):
        x0 = e.fit_start(c.prep, P, Y, sw)
    x0 = np.clip(e.null() if x0 is None else x0, lo + 0.01 * span, hi - 0.01 * span)
    # the weighted residual on the observed entries only (same values as
    # (sw * (Y + scale * delta))[sw > 0], without the full-size temporaries)
    idx = np.flatnonzero(sw > 0)
    swm, Ym = sw.ravel()[idx], Y.ravel()[idx]
    scm = np.broadcast_to(P.scale, Y.shape).ravel()[idx]
    fun = lambda x: swm * (Ym + scm * c.delta(x).ravel()[idx])     # noqa: E731
    jac = None
    if hasattr(e, "jacobian") and not isinstance(c, Linearized):
        sws = (sw * P.scale).ravel()[idx]

        def jac(x):
            Jx = e.jacobian(c.prep, x)
            return (sws * Jx.reshape(Jx.shape[0], -1)[:, idx]).T
    x_gn = _gauss_newton(c, fun, x0, lo, hi, jac=jac)
    if x_gn is not None:
        return x_gn
    from scipy.optimize import least_squares
    res = least_squares(fun, x0, bounds=(lo, hi), x_scale=np.maximum(hi - lo, 1e-9) / 10,
                        method="trf", max_nfev=200)
    return res.x


def _grid_refine(grid, axis, tab, sw, Y, scale, vals, j) -> float:
    """The exact minimizer over [grid[j-1], grid[j+1]] of the weighted SS of Y + scale *
    contribution, for a contribution interpolated linearly between the rows of ``tab`` (G, T, C)
    in the grid's value (``axis`` "linear") or in its logarithm ("log"); ``vals`` (G,) the SS at
    the grid values, j their argmin. On a segment [u_a, u_b] the residual is (1 - w) Z_a + w Z_b
    (Z_g = sw (Y + scale tab_g)), its SS a quadratic in w minimized in closed form (no line
    search: the bounded scalar search it replaces found the same point to its tolerance)."""
    u = np.log(grid) if axis == "log" else np.asarray(grid, float)
    best_f, best_u = float(vals[j]), float(u[j])
    Zj = sw * (Y + scale * tab[j])
    for i in (j - 1, j + 1):
        if not 0 <= i < grid.size or u[i] == u[j]:
            continue
        Zi = sw * (Y + scale * tab[i])
        A, C, B = float(vals[j]), float(vals[i]), float(np.sum(Zj * Zi))
        den = A - 2.0 * B + C                       # |Z_i - Z_j|^2 >= 0
        if not den > 0:
            continue
        w = min(max((A - B) / den, 0.0), 1.0)       # 0 at grid[j], 1 at grid[i]
        f = A * (1 - w) ** 2 + 2 * B * w * (1 - w) + C * w * w
        if f < best_f:
            best_f, best_u = f, float(u[j] + w * (u[i] - u[j]))
    return float(np.exp(best_u)) if axis == "log" else best_u


def _frame_normal(P, c, Y):
    """Per-frame normal-equation terms of a linear candidate (computed once, shared by every
    fold, bootstrap draw and surrogate): Gt (T, P, P) = sum_c w s² B_i B_j and Ht (T, P) =
    sum_c w s B_i (Y + s offset), so that a fit on frame weights fw solves
    (fw Gt) x = -(fw Ht). Ht is cached for the last Y seen (the folds of one score share it)."""
    B, cols = c.basis
    cache = _gram(P, c)
    key = id(Y)
    if cache.get("Hkey") != key or cache.get("Hy") is not Y:
        off = getattr(c, "offset", None)
        Yc = Y[:, cols] + (0.0 if off is None else P.scale[cols] * off[:, cols])
        cache["Ht"] = np.einsum("itc,tc->ti", B, P.w[:, cols] * P.scale[cols] * Yc)
        cache["Hkey"], cache["Hy"] = key, Y
    return cache["Gt"], cache["Ht"]


def _gram(P, c):
    """The cache of a linear candidate's normal-equation terms, with Gt (T, P, P) filled."""
    B, cols = c.basis
    cache = c.__dict__.setdefault("_normal", {})
    if "Gt" not in cache:
        s2 = P.w[:, cols] * P.scale[cols] ** 2                       # (T, C')
        cache["Gt"] = np.einsum("itc,jtc,tc->tij", B, B, s2)
    return cache


def fits_linear(c) -> bool:
    """True when ``_fit_one`` fits ``c`` by its normal equations (not by grid search)."""
    e = c.effect
    return c.basis is not None and (isinstance(c, Linearized) or e.grid is None or e.n != 1)


def cv_scores_linear(P, c, folds, Ys) -> np.ndarray:
    """``cv_score(P, [c], folds, Y)[0]`` for every residual Y of ``Ys`` (S, T, C), for a
    candidate fitted by its normal equations (:func:`fits_linear`): the per-frame terms and
    each fold's Gram matrix are shared by all S residuals, the fold systems solved for all of
    them at once (the null test's surrogates). The held-out SS after the fit is the quadratic
    of the normal equations, SS(Y + s off) + 2 x'h + x'Mx with M, h the per-frame terms summed
    over the held-out frames (the contribution is offset + sum_i x_i B_i): no (S, T, C)
    residual is formed per fold. Same fits and scores as one call per Y (to rounding)."""
    B, cols = c.basis
    e = c.effect
    lo, hi = e.bounds()
    Gt = _gram(P, c)["Gt"]                                                 # (T, P, P)
    off = getattr(c, "offset", None)
    Yc = Ys[:, :, cols] + (0.0 if off is None else P.scale[cols] * off[:, cols])
    Hs = np.einsum("itc,stc->sti", B, P.w[:, cols] * P.scale[cols] * Yc)    # (S, T, P)
    S = Ys.shape[0]
    b_t = _ss_frames(P, Ys)                                                # (S, T)
    if off is None:
        q_t = b_t
    else:                               # per frame SS of Y + s offset over every channel
        Z = Ys + P.scale * off
        q_t = np.einsum("stc,stc->st", Z, P.w * Z)
    before, after = np.zeros(S), np.zeros(S)
    for tr, te in folds:
        fw = P.frames(tr).astype(float)
        G = np.einsum("t,tij->ij", fw, Gt)
        g = -(fw @ Hs)                                                     # (S, P)
        if not np.any(np.diag(G) > 0):
            X = np.repeat(np.asarray(e.null(), float)[None], S, axis=0)
        else:
            X = np.linalg.lstsq(G, g.T, rcond=None)[0].T
            for k in np.flatnonzero(~(np.all(X >= lo, axis=1) & np.all(X <= hi, axis=1))):
                X[k] = box_lsq(G, g[k], lo, hi)
        ft = P.frames(te).astype(float)
        M = np.einsum("t,tij->ij", ft, Gt)
        h = ft @ Hs                                                        # (S, P)
        before += b_t @ ft
        after += q_t @ ft + 2.0 * np.sum(X * h, axis=1) + np.einsum("si,ij,sj->s", X, M, X)
    ok = before > 0
    return np.where(ok, 1 - np.maximum(after, 0.0) / np.where(ok, before, 1.0), 0.0)


def fits_grid(c) -> bool:
    """True when ``c`` is a 1-parameter grid effect whose fit :func:`cv_scores_grid` reproduces
    from per-frame terms: a tabulated contribution (``grid_table``), the grid optimum kept
    (``refine`` False) or refined in closed form (``grid_axis``)."""
    e = c.effect
    return (not isinstance(c, Linearized) and e.grid is not None and e.n == 1
            and hasattr(e, "grid_table") and (not getattr(e, "refine", True)
                                               or getattr(e, "grid_axis", None) in ("linear", "log")))


def cv_scores_grid(P, c, folds, Ys) -> np.ndarray:
    """``cv_score(P, [c], folds, Y)[0]`` for every residual Y of ``Ys`` (S, T, C), for a grid
    candidate (:func:`fits_grid`): with the contribution interpolated linearly between the
    tabulated rows R_g, every SS the fit and the score need - at a grid value, between two
    adjacent ones, on the training or the held-out frames - is a sum over frames of the
    per-frame terms sum_c w Y², sum_c w s Y R_g, sum_c w s² R_g R_h (h = g, g + 1), computed
    once for all folds and residuals. Same fits (grid search, closed-form refinement) and
    scores as one call per Y (to rounding)."""
    e = c.effect
    tab = np.asarray(e.grid_table(c.prep), float)                          # (G, T, C)
    refine = getattr(e, "refine", True)
    axis = getattr(e, "grid_axis", None)
    u = np.log(e.grid) if axis == "log" else np.asarray(e.grid, float)
    sc = P.scale
    a_t = _ss_frames(P, Ys)                                                # (S, T)
    c_t = np.einsum("stc,gtc->sgt", P.w * sc * Ys, tab)                    # (S, G, T)
    ws2 = P.w * sc ** 2
    d_t = np.einsum("gtc,gtc->gt", tab, ws2 * tab)                         # (G, T)
    e_t = np.einsum("gtc,gtc->gt", tab[:-1], ws2 * tab[1:])                # (G-1, T)
    S, G = Ys.shape[0], tab.shape[0]
    sidx = np.arange(S)
    before, after = np.zeros(S), np.zeros(S)
    for tr, te in folds:
        fw = P.frames(tr).astype(float)
        a, cg, d, ee = a_t @ fw, c_t @ fw, d_t @ fw, e_t @ fw
        vals = a[:, None] + 2.0 * cg + d[None]                             # (S, G)
        j = np.argmin(vals, axis=1)
        i_best, w_best = j.copy(), np.zeros(S)
        if refine:
            f_best = vals[sidx, j]
            for step in (-1, 1):
                i = j + step
                ok = (i >= 0) & (i < G)
                ic = np.clip(i, 0, G - 1)
                A, C = vals[sidx, j], vals[sidx, ic]
                B = a + cg[sidx, j] + cg[sidx, ic] + np.where(
                    ok, ee[np.clip(np.minimum(j, ic), 0, G - 2)], 0.0)
                den = A - 2.0 * B + C
                ok &= (den > 0) & (u[ic] != u[j])
                w = np.clip((A - B) / np.where(ok, den, 1.0), 0.0, 1.0)
                f = A * (1 - w) ** 2 + 2 * B * w * (1 - w) + C * w * w
                better = ok & (f < f_best)
                f_best = np.where(better, f, f_best)
                i_best = np.where(better, ic, i_best)
                w_best = np.where(better, w, w_best)
        ft = P.frames(te).astype(float)
        a, cg, d, ee = a_t @ ft, c_t @ ft, d_t @ ft, e_t @ ft
        cj, ci = cg[sidx, j], cg[sidx, i_best]
        eji = np.where(i_best != j, ee[np.clip(np.minimum(j, i_best), 0, G - 2)], d[j])
        w = w_best
        before += a
        after += a + 2.0 * ((1 - w) * cj + w * ci) + (1 - w) ** 2 * d[j] \
            + 2.0 * w * (1 - w) * eji + w * w * d[i_best]
    ok = before > 0
    return np.where(ok, 1 - np.maximum(after, 0.0) / np.where(ok, before, 1.0), 0.0)


def _ss_frames(P, Ys):
    """(S, T) weighted sum of squares over the channels of each residual of Ys (S, T, C) per
    frame, cached for the last Ys seen (shared by the null test's candidates)."""
    cache = P.__dict__.setdefault("_ss_frames", {})
    if cache.get("Ys") is not Ys:
        cache.clear()
        cache["Ys"] = Ys
        cache["b"] = np.einsum("stc,stc->st", Ys, P.w * Ys)
    return cache["b"]


def box_lsq(G, g, lo, hi, iters: int = 50):
    """min x'Gx - 2 g'x over lo <= x <= hi (G positive semi-definite, few parameters): an
    active-set method on the normal equations (Stark & Parker 1995, BVLS): variables that leave
    their box are fixed at the bound crossed, fixed ones are released while the gradient pulls
    them inside; exact at its stop (the KKT conditions hold)."""
    n = g.size
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    state = np.zeros(n, int)                   # 0 free, -1 at lo, +1 at hi

    def solve(state):
        x = np.where(state < 0, lo, np.where(state > 0, hi, 0.0))
        f = state == 0
        if f.any():
            rhs = g[f] - G[np.ix_(f, ~f)] @ x[~f]
            x[f] = np.linalg.lstsq(G[np.ix_(f, f)], rhs, rcond=None)[0]
        return x

    x = solve(state)
    for _ in range(iters):
        f = state == 0
        bad = f & ((x < lo) | (x > hi))
        if bad.any():
            # move from the previous feasible point towards x until the first bound is hit
            state[bad & (x < lo)] = -1
            state[bad & (x > hi)] = 1
            x = solve(state)
            continue
        grad = G @ x - g                       # half the gradient of the cost
        rel = ((state < 0) & (grad < -1e-12 * (1 + abs(g).max()))) | \
              ((state > 0) & (grad > 1e-12 * (1 + abs(g).max())))
        if not rel.any():
            return np.clip(x, lo, hi)
        j = int(np.argmax(np.where(rel, np.abs(grad), -1.0)))
        state[j] = 0
        x = solve(state)
    return np.clip(x, lo, hi)


def _gauss_newton(c, fun, x0, lo, hi, iters: int = 60, jac=None):
    """Projected Gauss-Newton with the effect's Jacobian (``jac``, analytic where the effect has
    one) or a forward-difference one (effects nearly linear in their
    parameters: masses, drag area, tilts, scales): steps clipped to the bounds, halved while the
    cost does not fall. None when it does not converge (the caller falls back to TRF). Most fits
    converge in a few steps; ``iters`` allows the slow ones (a wind's direction and the drag
    area, ~20-60 steps along their valley) to finish without TRF, at a cost as low or lower."""
    span = np.maximum(hi - lo, 1e-12)
    at_lo, at_hi = lo + 1e-12 * span, hi - 1e-12 * span
    tiny_step, tiny_move = 1e-6 * span, 1e-7 * span
    x = np.asarray(x0, float).copy()
    r = fun(x)
    cost = float(r @ r)
    h = 1e-6 * span
    n = x.size
    for _ in range(iters):
        if jac is not None:
            J = jac(x)
        else:
            J = np.empty((r.size, n))
            for i in range(n):
                xp = x.copy()
                xp[i] = x[i] + h[i] if x[i] + h[i] <= hi[i] else x[i] - h[i]
                J[:, i] = (fun(xp) - r) / (xp[i] - x[i])
        step = np.zeros_like(x)
        free = np.ones(n, bool)
        mr = -r
        for _ in range(n + 1):               # active set: bounds the step would cross stay fixed
            step[:] = 0.0
            if free.all():
                step[:] = np.linalg.lstsq(J, mr, rcond=None)[0]
            elif free.any():
                step[free] = np.linalg.lstsq(J[:, free], mr, rcond=None)[0]
            out = free & (((x <= at_lo) & (step < 0)) | ((x >= at_hi) & (step > 0)))
            if not out.any():
                break
            free &= ~out
        t = 1.0
        while t > 1e-3:
            xn = np.minimum(np.maximum(x + t * step, lo), hi)      # np.clip, less overhead
            rn = fun(xn)
            cn = float(rn @ rn)
            if cn <= cost:
                break
            t *= 0.5
        else:
            return x if np.all(np.abs(step) < tiny_step) else None
        moved = np.abs(xn - x)
        x, r, cost = xn, rn, cn
        if np.all(moved <= tiny_move):
            return x
    return None


def fit_set(P, cands, fw, Y=None, sweeps=4, x0s=None):
    """Parameters of ``cands`` fitted together on frame weights fw (block coordinate descent)."""
    Y = P.Y if Y is None else Y
    xs = [c.effect.null() if x0s is None else x0s[i] for i, c in enumerate(cands)]
    if len(cands) == 1:
        return [_fit_one(P, cands[0], Y, fw, xs[0] if x0s is not None else None)]
    for _ in range(sweeps):
        for i, c in enumerate(cands):
            Yi = Y.copy()
            for j, (cj, xj) in enumerate(zip(cands, xs)):
                if j != i:
                    Yi += P.scale * cj.delta(xj)
            xs[i] = _fit_one(P, c, Yi, fw, xs[i])
    return xs


def cv_score(P, cands, folds, Y=None):
    """Pooled held-out explained gap over folds [(train windows, test windows)], per-fold E,
    and the fold parameters."""
    Y = P.Y if Y is None else Y
    before = after = 0.0
    per, fx = [], []
    for tr, te in folds:
        xs = fit_set(P, cands, P.frames(tr).astype(float), Y)
        ft = P.frames(te).astype(float)
        b = P.ss(Y, ft)
        a = P.ss(P.resid(cands, xs, Y), ft)
        before, after = before + b, after + a
        per.append(1 - a / b if b > 0 else 0.0)
        fx.append(xs)
    return (1 - after / before if before > 0 else 0.0), per, fx


def _block_ids(win, fit_mask, L):
    """Block labels of the fit frames: consecutive runs of L frames inside each window."""
    ids = np.full(win.size, -1)
    k = 0
    for w in np.unique(win[fit_mask]):
        idx = np.flatnonzero(win == w)
        for s in range(0, idx.size, L):
            ids[idx[s:s + L]] = k
            k += 1
    return ids, k


def noise_floor(values, valid=None) -> np.ndarray:
    """Per-channel white-noise floor (SI) from second differences: for white noise e,
    Var(e[k+1] - 2 e[k] + e[k-1]) = 6 sigma²; a robust scale (1.4826 MAD) of the second
    differences / sqrt(6) estimates sigma, while a signal smooth at the sampling rate
    contributes little (von Neumann 1941; Rice 1984). Coloured (filtered) noise is
    under-estimated by it: the null test of the attribution does not rely on it."""
    X = np.asarray(values, float)
    d2 = X[2:] - 2 * X[1:-1] + X[:-2]
    if valid is not None:
        ok = valid[2:] & valid[1:-1] & valid[:-2]
        d2 = np.where(ok, d2, np.nan)
    med = np.nanmedian(d2, axis=0)
    return 1.4826 * np.nanmedian(np.abs(d2 - med), axis=0) / np.sqrt(6.0)
