"""Coordinate processing before inverse dynamics: low-pass filtering and differentiation.

Two schemes, chosen with ``method``:

``"opensim"`` reproduces OpenSim 4.x's InverseDynamicsTool exactly (checked against its source,
InverseDynamicsTool.cpp, Storage.cpp, Signal.cpp; and numerically against ``GCVSplineSet``):

1. when a cut-off is given, ``Storage::pad(N/2)``: the signal is prepended and appended with
   N//2 samples reflected *and negated* about the end points (odd extension, keeps value and
   slope);
2. ``Signal::LowpassIIR``: a 3rd-order Butterworth low-pass (bilinear transform with
   pre-warping), run forward then backward (zero lag, effective order 6); each pass copies the
   first three samples and starts the recursion at the fourth;
3. ``GCVSplineSet(5, storage)``: with zero error variance, GCVSPL (Woltring 1986) gives the
   *interpolating natural quintic spline* (3rd and 4th derivatives zero at both ends); q, dq/dt
   and d²q/dt² are its value and derivatives at the original sample times.

Without a cut-off OpenSim skips 1-2 and the spline interpolates the raw samples.

``"butterworth"`` is skimsk's own choice: a zero-lag 4th-order Butterworth (``skimsk.video.smooth.
butter_lowpass``; Winter 2009, ch. 3) on the coordinates, then the same quintic spline for the derivatives (no edge copying,
no wrap-around). ``"spline"`` skips the filter and only differentiates (unfiltered data).

``"extrapolated"`` is OpenSim's chain (pad, the same IIR both ways, quintic spline) with a padding
that keeps the motion's curvature at the ends (:func:`trend_pad`): OpenSim's odd reflection makes
the padded signal's second derivative odd about each end point, so the filter pulls the
acceleration towards zero over about one impulse-response length - on a trial that starts and
ends mid-motion (a turn's centripetal acceleration) that is a whole-body residual of m |a| at
the ends. Padding by the local quadratic trend plus the odd reflection of what deviates from it
leaves polynomials of degree <= 2 through the filter unchanged (its gain is flat to that order
at 0 Hz), as extrapolation before filtering does (Smith 1989, J Biomech 22:967; Winter 2009
sec. 3.4.4.5 on end points). The forces filtered alike (:func:`lowpass_like`) are padded by the
same rule one derivative order down (:func:`level_pad`: odd reflection about the level the
motion's quadratic trend implies), so coordinates and plates see the same ends. Each pad is a
whole record long, and each IIR pass starts in its steady state after the global quadratic is
taken out (:func:`steady_lowpass_iir`) rather than on OpenSim's copy of three raw samples, whose
transient at a 2 Hz cut-off rings for about a second (at 1200 Hz plates: kN into the trial's ends).

The external forces can be filtered with the same cut-off (:func:`lowpass_like`), since
filtering kinematics and forces differently is a known source of spurious residuals
(Kristianslund et al. 2012, J Biomech 45:666).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..video.bspline import evaluate, interp_spline
from ..video.iir import lfilter

def printed_decimals(time_s, max_decimals: int = 9) -> int | None:
    """Fewest decimals d (0..max_decimals) with every time (s) on the 10^-d grid, i.e. the
    precision the column was printed with; None when the values are not so rounded (computed)."""
    t = np.asarray(time_s, float)
    for d in range(max_decimals + 1):
        if np.all(np.abs(np.round(t, d) - t) <= 1e-9 * 10.0 ** -d + 1e-15 * np.abs(t)):
            return d
    return None


def nominal_grid(time_s, what: str = "signal", *, source: str | None = None,
                 first_line: int | None = None, rtol: float = 1e-6):
    """(times (s), rate (Hz), note) of a time column meant to be uniformly sampled.

    A column uniform to ``rtol`` of its step is returned as it is (note None). A column printed
    with d decimals (``printed_decimals``), as OpenSim writes 6-decimal times, cannot be uniform
    when the step is not a multiple of 10^-d: a 120 Hz file has steps 0.008333/0.008334 s. Each
    printed time is within half a unit (0.5·10^-d s) of the true one, so a truly uniform column
    deviates from the grid t0 + k/f by at most one unit; such a column is accepted and replaced by
    that grid (note says so). t0 is the first printed time (off by <= half a unit, a constant shift
    no derivative sees); f is the rate implied by the first and last times, rounded to a whole
    number of Hz when that is within their printing error. One unit must stay below 1 % of the
    step, else the printing has garbled the times. Anything else is irregular sampling:
    InputError naming ``source`` (the file), the row (``first_line`` = file line of sample 0) and
    the step.
    """
    t = np.asarray(time_s, float)
    if t.size < 2:
        raise InputError(f"{what}: needs at least 2 samples, got {t.size}")
    from ..types import check_increasing_time
    check_increasing_time(t, what + (f" ({source})" if source else ""), "sort or fix the time column")
    n = t.size - 1
    h = (t[-1] - t[0]) / n
    k = np.arange(t.size)
    if np.max(np.abs(t - (t[0] + k * h))) <= rtol * h + 1e-9:
        return t, 1.0 / h, None
    d = printed_decimals(t)
    unit = 10.0 ** -d if d is not None else 0.0
    if d is not None and unit <= 0.01 * h:
        f = 1.0 / h
        f_err = f * unit / (n * h)                     # endpoints each off by <= half a unit
        if abs(f - round(f)) <= f_err and round(f) > 0:
            f = float(round(f))
        grid = t[0] + k / f
        dev = np.abs(t - grid)
        if np.max(dev) <= unit * (1 + 1e-6):
            return grid, f, (f"{what}{f' ({source})' if source else ''}: time printed with {d} "
                             f"decimals (steps {np.diff(t).min():.{d}f}..{np.diff(t).max():.{d}f} s, "
                             f"largest deviation from a uniform grid {np.max(dev):.2g} s <= one unit "
                             f"of the last decimal); treated as uniform {f:.10g} Hz from "
                             f"t0 = {t[0]:.{d}f} s")
    else:
        grid = t[0] + k * h
    i = int(np.argmax(np.abs(t - grid)))
    j = i if i > 0 else 1
    where = f"{source}:{first_line + i}" if source and first_line else (
        source or what)
    if d is not None and unit > 0.01 * h:
        allow = (f"and times printed with {d} decimals ({unit:g} s) are too coarse for this "
                 "step (one unit must be below 1 % of it)")
    else:
        allow = (f"more than one unit of its last printed decimal ({unit:g} s)" if d is not None
                 else f"more than {rtol:g} of a step (times not printed to a fixed decimal)")
    raise InputError(f"{where}: {what} samples are not uniformly spaced: sample {i} "
                     f"(t = {t[i]:.9g} s) is {t[i] - grid[i]:+.3g} s off the uniform grid of the "
                     f"mean step {h:.6g} s (step {t[j] - t[j - 1]:.6g} s there; steps "
                     f"{np.diff(t).min():.6g}..{np.diff(t).max():.6g} s), {allow}; "
                     "resample it before filtering")


def uniform_rate_hz(time_s: np.ndarray, what: str = "signal", rtol: float = 1e-6) -> float:
    """Sample rate (Hz) of a uniformly sampled time column, jitter of its printed precision
    allowed (:func:`nominal_grid`); InputError otherwise."""
    return nominal_grid(time_s, what, rtol=rtol)[1]


def motion_grid(motion, what: str = "motion"):
    """(times, note) of a Motion's time column as :func:`nominal_grid` reads it, naming the
    motion's source file and line in errors (``meta['source']``, ``meta['first_data_line']``)."""
    meta = getattr(motion, "meta", {}) or {}
    t, _, note = nominal_grid(motion.time_s, what, source=meta.get("source"),
                              first_line=meta.get("first_data_line"))
    return t, note


def opensim_pad(x: np.ndarray, npad: int) -> np.ndarray:
    """``Signal::Pad``: reflect-and-negate ``npad`` samples about each end (axis 0)."""
    x = np.asarray(x, float)
    n = x.shape[0]
    if npad == 0:
        return x.copy()
    if npad > n - 1:
        raise InputError(f"padding of {npad} samples needs more than {n} samples")
    head = 2.0 * x[0] - x[np.arange(npad, 0, -1)]
    tail = 2.0 * x[-1] - x[np.arange(n - 2, n - 2 - npad, -1)]
    return np.concatenate([head, x, tail], axis=0)


def _pad_args(x, npad: int, fit_n: int):
    """(x as float array, its length, fit_n clamped to [5, n]); too long a pad is an error."""
    x = np.asarray(x, float)
    n = x.shape[0]
    if npad > n - 1:
        raise InputError(f"padding of {npad} samples needs more than {n} samples")
    return x, n, int(min(max(fit_n, 5), n))


def trend_pad(x: np.ndarray, npad: int, fit_n: int) -> np.ndarray:
    """Pad ``npad`` samples at each end (axis 0): the quadratic fitted (least squares) to the
    ``fit_n`` end samples, extrapolated, plus the reflected-and-negated deviation from it
    (OpenSim's odd pad of the detrended signal). Keeps value, slope and curvature at the ends."""
    if npad == 0:
        return np.asarray(x, float)
    x, n, fit_n = _pad_args(x, npad, fit_n)
    flat = x.reshape(n, -1)
    out = [None, flat, None]
    for end in (0, 1):
        idx = np.arange(fit_n) if end == 0 else np.arange(n - fit_n, n)
        k0 = 0 if end == 0 else n - 1
        s = (idx - k0).astype(float)                     # sample offsets from the end point
        V = np.stack([np.ones_like(s), s, s * s], axis=1)
        coef, *_ = np.linalg.lstsq(V, flat[idx], rcond=None)
        r = flat - np.stack([np.ones(n), np.arange(n) - k0, (np.arange(n) - k0) ** 2.0], 1) @ coef
        j = np.arange(1, npad + 1)
        sp = -j if end == 0 else j                       # offsets of the padded samples
        trend = np.stack([np.ones(npad), sp, sp * sp], axis=1).astype(float) @ coef
        refl = (2.0 * r[k0] - r[k0 + j]) if end == 0 else (2.0 * r[k0] - r[k0 - j])
        pad = trend + refl
        out[2 * end] = pad[::-1] if end == 0 else pad
    return np.concatenate(out).reshape((n + 2 * npad,) + x.shape[1:])


def _curvature_weights(fit_n: int) -> np.ndarray:
    """(fit_n,) weights g (sum 1) with 2 c2 = sum_k g_k (second difference of x)_k for the
    curvature c2 of the least-squares quadratic :func:`trend_pad` fits to ``fit_n`` samples
    (offsets 0..fit_n-1 from the end point): the mean second derivative that padding keeps.
    The row of the fit's pseudo-inverse is orthogonal to constants and lines, so it is the second
    difference of a sequence G vanishing outside the span (summation by parts)."""
    s = np.arange(fit_n, dtype=float)
    w = np.linalg.pinv(np.stack([np.ones_like(s), s, s * s], axis=1))[2]
    G = np.cumsum(np.cumsum(w[::-1]))[::-1]           # w_j = G_(j-1) - 2 G_j + G_(j+1)
    g = np.zeros(fit_n)
    g[1:-1] = G[2:]                                   # G at the interior samples
    return g / g.sum()


def level_pad(x: np.ndarray, npad: int, fit_n: int) -> np.ndarray:
    """Pad a signal that is a second derivative of the motion (a force, m a) as
    :func:`trend_pad` pads the motion (axis 0): ``npad`` samples at each end, the odd reflection
    about the level the motion's quadratic trend implies (the curvature-weighted mean of the
    ``fit_n`` end samples, :func:`_curvature_weights`), not about the end sample. The second
    difference of :func:`trend_pad`'s padding is that reflection of the second difference (but
    at the junction sample), so plates and coordinates see the same ends; fitting a parabola to
    a force instead extrapolates its end curvature (a turn's force changing within the span)
    over the whole pad, and reflecting about the end sample carries that sample's noise into it."""
    if npad == 0:
        return np.asarray(x, float)
    x, n, fit_n = _pad_args(x, npad, fit_n)
    flat = x.reshape(n, -1)
    g = _curvature_weights(fit_n)
    j = np.arange(1, npad + 1)
    head = 2.0 * (g @ flat[:fit_n]) - flat[j][::-1]
    tail = 2.0 * (g @ flat[::-1][:fit_n]) - flat[n - 1 - j]
    return np.concatenate([head, flat, tail]).reshape((n + 2 * npad,) + x.shape[1:])


def end_fit_samples(rate_hz: float, cutoff_hz: float) -> int:
    """Samples at each end that :func:`trend_pad` fits its quadratic to: half a period of the
    cut-off (the filter cannot tell a curve apart from a parabola over that span)."""
    return int(round(0.5 * rate_hz / cutoff_hz)) + 1


def opensim_iir_coefficients(rate_hz: float, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) of OpenSim's 3rd-order Butterworth (``Signal::LowpassIIR``)."""
    fs = rate_hz
    fc = cutoff_hz if cutoff_hz < 0.5 * fs else 0.49 * fs  # OpenSim's own clamp
    wa = math.tan(2 * math.pi * fc / fs / 2.0)
    wa2, wa3 = wa * wa, wa ** 3
    den = (wa + 1) * (wa2 + wa + 1.0)
    num = np.array([wa3, 3 * wa3, 3 * wa3, wa3]) / den
    a = np.array([1.0, (3 * wa3 + 2 * wa2 - 2 * wa - 3) / den,
                  (3 * wa3 - 2 * wa2 - 2 * wa + 3) / den, (wa - 1) * (wa2 - wa + 1) / den])
    return num, a


def _opensim_pass(b, a, x):
    """One causal pass with the first three outputs equal to the inputs (as OpenSim does)."""
    y = np.empty_like(x)
    y[:3] = x[:3]
    # lfilter state (transposed direct form II) from the three past inputs/outputs, as
    # scipy.signal.lfiltic computes it, for all columns at once; newest first
    xp, yp = x[2::-1], y[2::-1]
    zi = np.stack([sum(b[m + 1 + k] * xp[k] - a[m + 1 + k] * yp[k] for k in range(3 - m))
                   for m in range(3)])
    y[3:] = lfilter(b, a, x[3:], zi=zi)
    return y


def _columns(x) -> tuple[np.ndarray, bool]:
    """x (T,) or (T, n) as a (T, n) float array, and whether it was one column; a filter needs
    at least 4 samples."""
    x = np.asarray(x, float)
    one = x.ndim == 1
    X = x[:, None] if one else x
    if X.shape[0] < 4:
        raise InputError(f"low-pass filter needs at least 4 samples, got {X.shape[0]}")
    return X, one


def opensim_lowpass_iir(x: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """``Signal::LowpassIIR`` on each column of ``x`` (T,) or (T, n): forward then backward."""
    X, one = _columns(x)
    b, a = opensim_iir_coefficients(rate_hz, cutoff_hz)
    y = _opensim_pass(b, a, X)
    y = _opensim_pass(b, a, y[::-1].copy())[::-1]
    return y[:, 0] if one else y


def steady_lowpass_iir(x: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """OpenSim's 3rd-order Butterworth (:func:`opensim_iir_coefficients`) forward then backward,
    each pass started in its steady state at the first sample (``lfilter_zi``, as
    ``scipy.signal.filtfilt`` starts) instead of OpenSim's copy of the first three samples. That
    copy makes the recursion continue the slope and curvature of three raw samples: with poles
    near 1 (a 2 Hz cut-off at 1200 Hz) a few newtons of plate noise between them start a
    transient of tens of kN that rings through a half-record pad into the trial's ends. The
    least-squares quadratic of the whole (padded) signal is taken out before and put back after
    (the zero-lag Butterworth passes it unchanged: its gain is 1 - O(f^6) at 0 Hz), so a
    ramp or parabola (a coordinate) starts no transient either."""
    from ..video.iir import lfilter_zi
    X, one = _columns(x)
    b, a = opensim_iir_coefficients(rate_hz, cutoff_hz)
    zi = lfilter_zi(b, a)[:, None]
    s = np.linspace(-1.0, 1.0, X.shape[0])
    V = np.stack([np.ones_like(s), s, s * s], axis=1)
    trend = V @ np.linalg.lstsq(V, X, rcond=None)[0]  # passes the zero-lag filter unchanged
    D = X - trend
    y = lfilter(b, a, D, zi=zi * D[0])
    y = lfilter(b, a, y[::-1], zi=zi * y[-1])[::-1]
    y = y + trend
    return y[:, 0] if one else y


def butterworth_zero_lag(x: np.ndarray, rate_hz: float, cutoff_hz: float, order: int = 4):
    """skimsk's zero-lag Butterworth (``skimsk.video.smooth.butter_lowpass``: order/2 forward and
    backward, cut-off corrected so the combined gain at ``cutoff_hz`` is -3 dB; Winter 2009)."""
    from ..video.smooth import butter_lowpass
    return np.asarray(butter_lowpass(np.asarray(x, float), rate_hz, cutoff_hz, order=order))


def quintic_derivatives(time_s, x, t_eval=None):
    """Interpolating natural quintic spline through (time_s, x) (== OpenSim's GCVSplineSet(5));
    returns (value, d/dt, d²/dt²) at ``t_eval`` (default: time_s)."""
    t = np.asarray(time_s, float)
    te = t if t_eval is None else np.asarray(t_eval, float)
    x = np.asarray(x, float)
    z = np.zeros(x.shape[1:])
    bc = ([(3, z), (4, z)], [(3, z), (4, z)])      # natural: 3rd and 4th derivatives zero
    s = interp_spline(t, x, 5, bc)         # scipy's make_interp_spline(..., axis=0)
    return evaluate(*s, te), evaluate(*s, te, 1), evaluate(*s, te, 2)


def process_coordinates(time_s, q, cutoff_hz: float | None = None, method: str = "opensim"):
    """Filter (when ``cutoff_hz`` is not None/negative) and differentiate coordinates.

    time_s (T,) uniform when filtering (jitter of the printed precision is taken as the nominal
    grid, :func:`nominal_grid`); q (T, n) in rad or m. Returns (q, v, a) at the T samples, units
    per s, per s².
    method: "opensim" (pad + 3rd-order IIR forward/backward + natural quintic spline),
    "butterworth" (zero-lag 4th-order Butterworth + quintic spline), "spline" (no filter).
    """
    t = np.asarray(time_s, float)
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[0] != t.size:
        raise InputError(f"coordinates have shape {q.shape}, expected ({t.size}, n)")
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        raise InputError(f"coordinate column {bad[1]} is not finite at sample {bad[0]} "
                         f"(t = {t[bad[0]]:.6g} s); fill or trim the motion before ID")
    filt = cutoff_hz is not None and cutoff_hz >= 0
    if method not in ("opensim", "butterworth", "spline", "extrapolated"):
        raise InputError(f"unknown coordinate processing {method!r}; "
                         "use 'opensim', 'extrapolated', 'butterworth' or 'spline'")
    if filt and method == "spline":
        raise InputError(f"processing 'spline' does not filter but a cut-off of {cutoff_hz} Hz "
                         "was given; drop the cut-off or use 'opensim' / 'butterworth'")
    if not filt:                       # the spline needs increasing, not uniform, times
        if t.size < 6:
            raise InputError(f"motion has {t.size} frames; the quintic spline needs at least 6")
        return quintic_derivatives(t, q)
    t, rate, _ = nominal_grid(t, "motion")
    if method == "opensim":
        npad = t.size // 2
        tp = opensim_pad(t, npad)
        qp = opensim_lowpass_iir(opensim_pad(q, npad), rate, cutoff_hz)
        return quintic_derivatives(tp, qp, t)
    if method == "extrapolated":
        npad = t.size - 1            # a record long: the pass transients die before the data
        tp = opensim_pad(t, npad)
        qp = steady_lowpass_iir(trend_pad(q, npad, end_fit_samples(rate, cutoff_hz)), rate,
                                cutoff_hz)
        return quintic_derivatives(tp, qp, t)
    qf = butterworth_zero_lag(q, rate, cutoff_hz)
    return quintic_derivatives(t, qf)


def lowpass_like(time_s, x, cutoff_hz: float, method: str = "opensim"):
    """Low-pass a signal (external forces, (T,) or (T, n)) as the coordinates are filtered."""
    rate = uniform_rate_hz(time_s, "external load")
    x = np.asarray(x, float)
    if method == "opensim":
        npad = x.shape[0] // 2
        return opensim_lowpass_iir(opensim_pad(x, npad), rate, cutoff_hz)[npad:npad + x.shape[0]]
    if method == "extrapolated":
        npad = x.shape[0] - 1        # as the coordinates: a record long
        xp = level_pad(x, npad, end_fit_samples(rate, cutoff_hz))
        return steady_lowpass_iir(xp, rate, cutoff_hz)[npad:npad + x.shape[0]]
    return butterworth_zero_lag(x, rate, cutoff_hz)
