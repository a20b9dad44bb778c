"""Smoothing and differentiation of sampled signals.

Two tools, each with its use in skimsk:

* **Quintic smoothing splines** (``smooth_series``, ``smooth_trajectory``) for 3D keypoint
  trajectories: the natural spline of degree 5 with knots at the samples that minimises

      sum_i w_i (y_i - f(t_i))^2 + lam * integral (f'''(t))^2 dt,

  with ``lam`` chosen by generalized cross-validation (GCV) or from a known measurement error
  (Mallows' unbiased risk estimate), as in Woltring's GCVSPL (Woltring 1986, Adv. Eng. Software
  8:104-113; Craven & Wahba 1979). Position, velocity and acceleration come from the spline's
  derivatives. Short gaps (weight 0) are bridged by the spline; longer gaps split the signal
  into segments and stay missing; nothing is extrapolated before the first or after the last
  sample of a segment.
  Implementation: B-spline basis on the knots, banded normal equations (bandwidth 5) solved by
  banded Cholesky; the trace of the hat matrix for GCV comes from the central band of the
  inverse (Hutchinson & de Hoog 1985, Numer. Math. 47:99-106), batched over a grid of
  ``lam`` values. ``scipy.interpolate.make_smoothing_spline`` is cubic only, so it is not used.
* **Zero-lag Butterworth low-pass** (``butter_lowpass``) for force-plate wrenches and EMG
  (Winter 2009, Biomechanics and Motor Control of Human Movement, 4th ed., sec. 3.4.4).

A spline of equally spaced data with unit weights acts like the filter 1 / (1 + lam*h*w^6)
(h = sample interval): ``cutoff_hz`` reported below is the frequency where that gain is 1/2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.linalg import cho_solve_banded, cholesky_banded, LinAlgError

from ..errors import InputError
from ..types import Trajectory
from .bspline import design_matrix, evaluate
from .iir import butter_lowpass_sos, sosfiltfilt

K = 5          # spline degree (quintic, m = 3)
P = 5          # half bandwidth of the normal equations
_F_GRID = np.geomspace(0.004, 0.45, 36)   # cutoff grid in cycles per sample


@dataclass(frozen=True)
class SmoothResult:
    """Smoothed signal. Arrays have the input's shape (T, ...); NaN where ``missing``.

    lam (per column, in the sample-spacing time unit), cutoff_hz and dof (trace of the hat
    matrix) describe the chosen smoothing per column; ``bridged`` marks samples that had no
    data but lie in a gap short enough to be bridged."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    missing: np.ndarray
    bridged: np.ndarray
    lam: np.ndarray
    cutoff_hz: np.ndarray
    dof: np.ndarray
    method: str


# ---------------------------------------------------------------------------------------------
# spline machinery

def _band(S: sparse.spmatrix, n: int) -> np.ndarray:
    """Upper banded storage (P+1, n) of a symmetric sparse matrix (scipy cholesky_banded form)."""
    S = S.tocsr()
    ab = np.zeros((P + 1, n))
    for d in range(P + 1):
        ab[P - d, d:] = S.diagonal(d)
    return ab


def _deriv_matrix(t: np.ndarray, k: int) -> sparse.csr_matrix:
    """Map B-spline coefficients of degree k on knots t to those of the derivative (degree
    k-1 on t[1:-1])."""
    nc = len(t) - k - 1
    a = k / (t[k + 1:k + nc] - t[1:nc])
    return sparse.diags([-a, a], [0, 1], shape=(nc - 1, nc), format="csr")


def _system(u: np.ndarray, w: np.ndarray):
    """Knots, design matrix, banded B'WB and banded penalty for sample times u (unit spacing)."""
    n = len(u)
    t = np.r_[[u[0]] * K, u, [u[-1]] * K]
    B = design_matrix(u, t, K)
    G = B.T @ sparse.diags(w) @ B
    D = _deriv_matrix(t, 5)
    D = _deriv_matrix(t[1:-1], 4) @ D
    D = _deriv_matrix(t[2:-2], 3) @ D
    t2 = t[3:-3]
    g, gw = np.polynomial.legendre.leggauss(3)
    a, b = u[:-1, None], u[1:, None]
    nodes = (0.5 * (b - a) * g + 0.5 * (a + b)).ravel()
    wts = (0.5 * (b - a) * gw).ravel()
    E = design_matrix(nodes, t2, 2)
    Q = E.T @ sparse.diags(wts) @ E
    Om = D.T @ Q @ D
    return t, B, _band(G, n + 4), _band(Om, n + 4)


def _inverse_band_trace(chols: np.ndarray, Gb: np.ndarray) -> np.ndarray:
    """tr(M^-1 G) for a batch of banded SPD M given by their upper Cholesky factors.

    chols: (nb, P+1, N) upper banded Cholesky factors; Gb: (nb, P+1, N) banded G.
    Central band of M^-1 by the Takahashi / Hutchinson-de Hoog recursion, vectorized over
    the batch."""
    nb, _, N = chols.shape
    diag = chols[:, P, :]
    Dinv = 1.0 / diag ** 2
    # L[i+e, i] = U[i, i+e] / U[i, i] ; U[i, i+e] = chols[P-e, i+e]
    Lc = np.zeros((nb, N + P, P))
    Gs = np.zeros((nb, N, P + 1))
    for e in range(1, P + 1):
        Lc[:, :N - e, e - 1] = chols[:, P - e, e:] / diag[:, :N - e]
    for d in range(P + 1):
        Gs[:, :N - d, d] = Gb[:, P - d, d:]
    Zb = np.zeros((N + P, P + 1, nb))                # batch last: contiguous gathers
    LcT = np.ascontiguousarray(Lc.transpose(1, 2, 0))   # (N+P, e, nb)
    DinvT = np.ascontiguousarray(Dinv.T)
    ee, dd = np.meshgrid(np.arange(1, P + 1), np.arange(1, P + 1), indexing="ij")
    rows, cols = np.minimum(ee, dd), np.abs(dd - ee)
    for i in range(N - 1, -1, -1):
        Zsub = Zb[i + rows, cols]                    # (e, d, nb) = Z[i+e, i+d]
        Lcol = LcT[i]                                # (e, nb) = L[i+e, i]
        Zrow = -(Lcol[:, None, :] * Zsub).sum(axis=0)   # (d, nb) = Z[i, i+d]
        Zb[i, 1:] = Zrow
        Zb[i, 0] = DinvT[i] - (Lcol * Zrow).sum(axis=0)
    Zb = Zb[:N].transpose(2, 0, 1)
    mult = np.r_[1.0, 2.0 * np.ones(P)]
    return np.einsum("bnd,bnd,d->b", Zb, Gs, mult)


def _chol(ab: np.ndarray, where: str) -> np.ndarray:
    try:
        return cholesky_banded(ab, lower=False)
    except LinAlgError:
        raise InputError(f"{where}: smoothing system is singular (too few valid samples "
                         f"in a segment?)") from None


def _grid() -> np.ndarray:
    return 1.0 / (2 * np.pi * _F_GRID) ** 6


def _prepare(u, Y, w, where, with_grid):
    """Linear system of one segment, and its Cholesky factors over the lam grid."""
    t, B, Gb, Ob = _system(u, w)
    chols = np.stack([_chol(Gb + lam * Ob, where) for lam in _grid()]) if with_grid else None
    return {"t": t, "B": B, "Gb": Gb, "Ob": Ob, "chols": chols, "Y": Y, "w": w,
            "WY": B.T @ (w[:, None] * Y), "where": where}


def _batched_traces(items) -> None:
    """Add item["tr"] (grid traces) to every item, all segments in one padded batch."""
    items = [it for it in items if it["chols"] is not None]
    if not items:
        return
    N = max(it["Gb"].shape[1] for it in items)
    ng = len(_grid())
    ch = np.zeros((len(items) * ng, P + 1, N))
    ch[:, P, :] = 1.0                                   # padding: identity, decoupled
    gb = np.zeros_like(ch)
    for j, it in enumerate(items):
        n = it["Gb"].shape[1]
        ch[j * ng:(j + 1) * ng, :, :n] = it["chols"]
        gb[j * ng:(j + 1) * ng, :, :n] = it["Gb"]
    tr = _inverse_band_trace(ch, gb)
    for j, it in enumerate(items):
        it["tr"] = tr[j * ng:(j + 1) * ng]


def _choose_lam(it, noise):
    """GCV (noise None) or Mallows (noise (m,)) choice of lam per column of item ["Y"]."""
    Y, w, B, WY = it["Y"], it["w"], it["B"], it["WY"]
    nw, grid, tr = w.sum(), _grid(), it["tr"]
    crit = np.empty((len(grid), Y.shape[1]))
    for j, cb in enumerate(it["chols"]):
        c = cho_solve_banded((cb, False), WY)
        rss = (w[:, None] * (Y - B @ c) ** 2).sum(axis=0)
        if noise is None:
            crit[j] = (rss / nw) / max(1.0 - tr[j] / nw, 1e-12) ** 2
        else:
            crit[j] = rss / nw - noise ** 2 + 2 * noise ** 2 * tr[j] / nw
    lg = np.log(grid)
    jbest = np.argmin(crit, axis=0)
    loglam = lg[jbest].copy()
    for col, j in enumerate(jbest):       # parabolic refinement in log(lam)
        if 0 < j < len(grid) - 1:
            y0, y1, y2 = crit[j - 1:j + 2, col]
            den = y0 - 2 * y1 + y2
            if den > 0:
                loglam[col] += np.clip(0.5 * (y0 - y2) / den, -1, 1) * (lg[j + 1] - lg[j])
    # dof at the chosen lam: tr(A) is smooth and monotone in log(lam)
    dof = np.interp(-loglam, -lg, tr)
    return np.exp(loglam), dof


def _final_fit(it, lam):
    coef = np.empty((it["Gb"].shape[1], it["Y"].shape[1]))
    for lv in np.unique(lam):
        cols = np.flatnonzero(lam == lv)
        cb = _chol(it["Gb"] + lv * it["Ob"], it["where"])
        coef[:, cols] = cho_solve_banded((cb, False), it["WY"][:, cols])
    return coef


def _segments(valid: np.ndarray, max_gap: int, min_samples: int):
    """Split a boolean validity vector into (start, stop) segments whose inner gaps are at most
    max_gap samples long; segments with fewer than min_samples valid samples are dropped."""
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    stops = np.r_[idx[breaks], idx[-1]] + 1
    return [(a, b) for a, b in zip(starts, stops) if valid[a:b].sum() >= min_samples]


# ---------------------------------------------------------------------------------------------
# public API

def smooth_series(time_s, y, *, noise_sd=None, lam=None, max_gap_s: float = 0.1,
                  min_samples: int = 8) -> SmoothResult:
    """Quintic smoothing spline of each column of ``y`` (T, ...) sampled at ``time_s`` (T,).

    NaN samples are missing. ``lam`` (scalar or per column, in units of the mean sample spacing)
    fixes the smoothing; else ``noise_sd`` (scalar or per column, units of y) selects it by
    Mallows' risk estimate; else GCV. Gaps up to ``max_gap_s`` are bridged; segments with fewer
    than ``min_samples`` valid samples stay missing. Velocity in y-units/s, acceleration /s².
    """
    time_s = np.asarray(time_s, float)
    y = np.asarray(y, float)
    if time_s.ndim != 1 or y.shape[:1] != time_s.shape:
        raise InputError(f"smooth_series: y has shape {y.shape}, expected ({time_s.size}, ...)"
                         f" to match time")
    if time_s.size > 1 and np.any(np.diff(time_s) <= 0):
        raise InputError("smooth_series: time must increase strictly")
    if max_gap_s < 0:
        raise InputError(f"smooth_series: max_gap_s must be >= 0, got {max_gap_s}")
    T = time_s.size
    shape = y.shape
    Y = y.reshape(T, -1)
    m = Y.shape[1]
    h = float(np.median(np.diff(time_s))) if T > 1 else 1.0
    u = (time_s - time_s[0]) / h
    max_gap = int(np.floor(max_gap_s / h + 1e-9))
    if lam is not None:
        lam_all = np.broadcast_to(np.asarray(lam, float), (m,)).copy()
        if np.any(lam_all < 0):
            raise InputError("smooth_series: lam must be >= 0")
        method = "given lam"
    else:
        lam_all = None
        method = "GCV" if noise_sd is None else "known noise (Mallows)"
    noise = None if noise_sd is None else np.broadcast_to(np.asarray(noise_sd, float), (m,))
    if noise is not None and np.any(noise <= 0):
        raise InputError("smooth_series: noise_sd must be > 0")

    valid = np.isfinite(Y)
    # group columns by identical validity pattern: they share the linear system
    groups: dict[bytes, list[int]] = {}
    for col in range(m):
        groups.setdefault(np.packbits(valid[:, col]).tobytes(), []).append(col)
    pos = np.full((T, m), np.nan)
    vel, acc = pos.copy(), pos.copy()
    lam_out = np.full(m, np.nan)
    dof_out = np.full(m, np.nan)
    items = []
    for cols in groups.values():
        vcol = valid[:, cols[0]]
        for a, b in _segments(vcol, max_gap, min_samples):
            Ys = np.where(vcol[a:b, None], Y[a:b][:, cols], 0.0)
            it = _prepare(u[a:b], Ys, vcol[a:b].astype(float),
                          f"smooth_series (samples {a}..{b - 1})", lam_all is None)
            it.update(cols=np.asarray(cols), a=a, b=b)
            items.append(it)
    _batched_traces(items)
    for it in items:
        cols, a, b = it["cols"], it["a"], it["b"]
        if lam_all is None:
            lam_c, dof_c = _choose_lam(it, None if noise is None else noise[cols])
        else:
            lam_c = lam_all[cols]
            dof_c = np.full(len(cols), np.nan)
        coef = _final_fit(it, lam_c)
        uu = u[a:b]
        pos[a:b, cols] = evaluate(it["t"], coef, K, uu, extrapolate=False)
        vel[a:b, cols] = evaluate(it["t"], coef, K, uu, 1, extrapolate=False) / h
        acc[a:b, cols] = evaluate(it["t"], coef, K, uu, 2, extrapolate=False) / h ** 2
        # a column may hold several segments: report the lam / dof of its longest one
        first = np.isnan(lam_out[cols]) | (b - a > T // 2)
        lam_out[cols[first]] = lam_c[first]
        dof_out[cols[first]] = dof_c[first]
    missing = ~np.isfinite(pos)
    bridged = ~valid & ~missing
    with np.errstate(divide="ignore"):
        cutoff = 1.0 / (2 * np.pi * h * lam_out ** (1 / 6))
    r = (lambda a: a.reshape(shape))
    rs = (lambda a: a.reshape(shape[1:]) if len(shape) > 1 else a.reshape(()))
    return SmoothResult(r(pos), r(vel), r(acc), r(missing), r(bridged), rs(lam_out),
                        rs(cutoff), rs(dof_out), method)


def smooth_trajectory(traj: Trajectory, *, noise_sd_m=None, lam=None,
                      max_gap_s: float = 0.1) -> Trajectory:
    """Smooth every coordinate of a Trajectory (quintic spline, see ``smooth_series``).

    Returns a Trajectory with xyz_m, vel_mps, acc_mps2; samples that stay missing are NaN.
    ``meta["smoothing"]`` holds method, lam, cutoff_hz (K, 3) and the bridged mask (T, K)."""
    res = smooth_series(traj.time_s, traj.xyz_m, noise_sd=noise_sd_m, lam=lam,
                        max_gap_s=max_gap_s)
    meta = dict(traj.meta)
    meta["smoothing"] = {"method": "quintic spline, " + res.method, "lam": res.lam,
                         "cutoff_hz": res.cutoff_hz, "dof": res.dof,
                         "bridged": np.any(res.bridged, axis=-1), "max_gap_s": max_gap_s}
    return Trajectory(traj.names, traj.time_s, res.pos, traj.frame, res.vel, res.acc,
                      traj.residual_m, meta)


def butter_lowpass(x, rate_hz: float, cutoff_hz: float, order: int = 4, axis: int = 0):
    """Zero-lag Butterworth low-pass of ``x`` along ``axis``.

    ``order`` is the order of the resulting zero-lag filter (even): a Butterworth of order
    order/2 runs forward and backward (:func:`skimsk.video.iir.sosfiltfilt`, as scipy.signal's),
    its cutoff corrected (Winter 2009) so that the combined gain at ``cutoff_hz`` is 1/sqrt(2) (-3 dB).
    NaN in ``x`` is an error (fill or split the signal first)."""
    x = np.asarray(x, float)
    if order < 2 or order % 2:
        raise InputError(f"butter_lowpass: order must be even and >= 2 (zero-lag filter order),"
                         f" got {order}")
    if not (0 < cutoff_hz < 0.5 * rate_hz):
        raise InputError(f"butter_lowpass: cutoff {cutoff_hz} Hz must be in (0, "
                         f"{0.5 * rate_hz}) Hz (Nyquist of {rate_hz} Hz)")
    if not np.all(np.isfinite(x)):
        i = int(np.argmax(~np.all(np.isfinite(np.moveaxis(x, axis, 0).reshape(x.shape[axis], -1)),
                                  axis=1)))
        raise InputError(f"butter_lowpass: signal has NaN/inf (first at sample {i}); "
                         f"fill gaps or filter each continuous part separately")
    n = order // 2
    c = (2 ** 0.5 - 1) ** (1 / (2 * n))        # gain of one pass at fc is 2^(-1/4)
    wc = np.tan(np.pi * cutoff_hz / rate_hz) / c
    f_design = np.arctan(wc) * rate_hz / np.pi
    if f_design >= 0.5 * rate_hz:
        raise InputError(f"butter_lowpass: cutoff {cutoff_hz} Hz too close to Nyquist")
    sos = butter_lowpass_sos(n, f_design, rate_hz)
    padlen = 3 * (2 * len(sos) + 1)
    if x.shape[axis] <= padlen:
        raise InputError(f"butter_lowpass: signal of {x.shape[axis]} samples is too short "
                         f"(needs > {padlen})")
    return np.moveaxis(sosfiltfilt(sos, np.moveaxis(x, axis, 0)), 0, axis)


def resample_linear(tr: Trajectory, t) -> Trajectory:
    """Marker trajectory linearly interpolated to times ``t`` (s); NaN outside each marker's
    finite span (no extrapolation)."""
    t = np.asarray(t, float)
    X = np.full((t.size,) + tr.xyz_m.shape[1:], np.nan)
    for k in range(tr.xyz_m.shape[1]):
        for c in range(3):
            y = tr.xyz_m[:, k, c]
            ok = np.isfinite(y)
            if ok.sum() >= 2:
                X[:, k, c] = np.interp(t, tr.time_s[ok], y[ok], left=np.nan, right=np.nan)
    return Trajectory(tr.names, t, X, tr.frame)
