"""Frame-by-frame marker inverse kinematics: bounded Levenberg-Marquardt on Pinocchio Jacobians.

Per frame t the coordinates q minimise the weighted sum of squared marker errors plus optional
coordinate tasks, within the joint limits (the problem of OpenSim's InverseKinematicsTool,
Lu & O'Connor 1999, "Bone position estimation from skin marker co-ordinates using global
optimisation with joint constraints", J Biomech 32:129-134):

    min_q  sum_m w_m |p_m(q) - x_m(t)|^2 + sum_c w_c (q_c - q_c*)^2    s.t. lo <= q <= hi

solved by Levenberg-Marquardt (Marquardt 1963) with Marquardt's diagonal scaling; the bounds are
handled by Bertsekas' (1982) projected-Newton rule (dofs at a bound whose gradient pushes outward
are frozen, the step is projected onto the box). Frame 1 starts from the default pose (retried
at other headings if the fit is poor); then every ``stride``-th frame is solved in sequence,
warm-started by linear extrapolation, and the frames in between are solved all at once, level by
level, from the cubic interpolation of their solved neighbours - a frame then takes 2-3
iterations. A missing marker has weight 0 in that frame.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..types import Motion, Trajectory
from .checks import IKWarning, prepare_inputs
from .kinematics import marker_kinematics
from .lm import _Problem


@dataclass(frozen=True)
class IKSettings:
    """What OpenSim's Setup_IK.xml holds, in SI units.

    marker_weights: name -> weight (dimensionless, relative); markers not listed get
    ``default_weight``; weight 0 drops a marker. coordinate_tasks: name -> (target rad or m,
    weight in m^2/rad^2 resp. dimensionless, relative to marker weights). time_range_s: (t0, t1)
    or None for the whole trial. tolerance: a frame stops when its largest step max |dq| is
    below it (rad or m); Gauss-Newton converges linearly (rate ~0.1 on Hamner's model), so the
    error left is ~tolerance/10 (0.02 deg at most against a 1e-9 solve on Run_5).
    cost_tolerance: or when the cost decreases by less than this, relatively.
    unreachable_rms_m: a frame whose marker RMS stays above this is reported as unreachable.
    stride: frames solved in sequence (warm start), the others from their neighbours, in batch.
    smooth: a ``SmoothSettings`` for the whole-trial smooth IK (video keypoints), or None.
    """

    marker_weights: dict = field(default_factory=dict)
    default_weight: float = 1.0
    coordinate_tasks: dict = field(default_factory=dict)
    time_range_s: tuple[float, float] | None = None
    tolerance: float = 1e-3
    cost_tolerance: float = 1e-9
    max_iterations: int = 30
    first_frame_iterations: int = 300
    respect_limits: bool = True
    predict: bool = True
    stride: int = 8
    unreachable_rms_m: float = 0.05
    initial_q: dict = field(default_factory=dict)
    smooth: object | None = None


@dataclass(frozen=True)
class IKResult:
    """IK solution and its marker errors.

    motion: q (T, n) rad/m in model coordinate order. markers: the markers used (columns of
    marker_error_m). marker_error_m: (T, M) distance model-to-trial marker, m (NaN = missing).
    rms_m / max_m: (T,) over the markers present in the frame. iterations: (T,).
    unreachable: (T,) bool, frames whose RMS exceeded the threshold or that did not converge.
    ignored_trial_markers: trial markers not in the model; missing_markers: model markers that
    the trial lacks (or that have weight 0). wall_s: solve time.
    """

    motion: Motion
    markers: tuple[str, ...]
    marker_error_m: np.ndarray
    rms_m: np.ndarray
    max_m: np.ndarray
    iterations: np.ndarray
    unreachable: np.ndarray
    ignored_trial_markers: tuple[str, ...] = ()
    missing_markers: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    wall_s: float = float("nan")

    @property
    def marker_rms_m(self) -> np.ndarray:
        """(M,) RMS over frames of each marker's error, m."""
        return np.sqrt(np.nanmean(self.marker_error_m ** 2, axis=0))

    @property
    def worst_marker(self) -> tuple[str, float]:
        k = int(np.nanargmax(self.marker_rms_m))
        return self.markers[k], float(self.marker_rms_m[k])

    def summary(self) -> str:
        T = len(self.rms_m)
        name, val = self.worst_marker
        s = (f"{T} frames, {len(self.markers)} markers: marker RMS mean {100 * np.nanmean(self.rms_m):.2f} cm "
             f"(worst frame {100 * np.nanmax(self.rms_m):.2f} cm), max error {100 * np.nanmax(self.max_m):.2f} cm, "
             f"worst marker {name} (RMS {100 * val:.2f} cm), {np.mean(self.iterations):.1f} iterations/frame, "
             f"{T / self.wall_s:.0f} frames/s")
        if self.unreachable.any():
            s += f"; {int(self.unreachable.sum())} frame(s) not reached"
        return s


def clamped_mask(model) -> np.ndarray | None:
    """(nq,) bool: coordinates whose range OpenSim enforces (``clamped``), from the model's
    model.toml; None (all bounded) when the model does not say."""
    info = getattr(model, "info", None) or {}
    flags = {c["name"]: bool(c.get("clamped", True)) for c in info.get("coordinates", [])}
    if not flags:
        return None
    return np.array([flags.get(c, True) for c in model.coordinates])


def _yaw_dof(model: pin.Model) -> int | None:
    """Index of the root rotation about the vertical (gravity) axis, for multi-start of frame 1."""
    if model.njoints < 2:
        return None
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    up = -np.array(model.gravity.linear)
    if np.linalg.norm(up) == 0:
        return None
    up /= np.linalg.norm(up)
    j1 = model.joints[1]
    A = np.array(data.J)[3:, j1.idx_v:j1.idx_v + j1.nv]
    al = np.abs(up @ A)
    return int(j1.idx_v + np.argmax(al)) if al.size and al.max() > 0.99 else None


def solve_ik(model, trajectory: Trajectory, settings: IKSettings | None = None,
             progress=None) -> IKResult:
    """Inverse kinematics of ``trajectory`` (markers in the model's world frame, m) on ``model``
    (an ``MskModel``: ``pin_model``, ``coordinates``, ``markers``). ``progress(i, T)`` is called
    every few frames. Returns an ``IKResult``; unreachable frames are reported, not raised."""
    settings = settings or IKSettings()
    pm = model.pin_model
    coords = tuple(model.coordinates)
    inp = prepare_inputs(model, trajectory, settings)
    mk = marker_kinematics(pm, inp.markers, [model.markers[n].frame_id for n in inp.markers])
    prob = _Problem(pm, mk, coords, settings, inp.weights, clamped_mask(model))
    X, W = inp.xyz_m, inp.frame_weights
    T, M = X.shape[:2]
    q = pin.neutral(pm)
    for name, val in settings.initial_q.items():
        q[coords.index(name)] = val
    if prob.bounded:
        q = np.clip(q, prob.lo, prob.hi)
    t0 = time.perf_counter()
    Q = np.zeros((T, pm.nq))
    q, c0, it0, ok0 = _first_frame(prob, q, X[0], W[0], settings, _yaw_dof(pm))
    Q[0] = q
    # 1) every ``stride``-th frame in sequence, warm-started and extrapolated from the last two;
    #    where that jump looks wrong (no convergence, or a much worse fit than the previous one),
    #    the frames in between are solved one by one instead
    stride = max(1, int(settings.stride))
    seq = list(np.unique(np.r_[np.arange(0, T, stride), T - 1]))
    iters = np.zeros(T, dtype=int)
    conv = np.zeros(T, dtype=bool)
    solved = np.zeros(T, dtype=bool)
    iters[0], conv[0], solved[0] = it0, ok0, True
    wsum = np.maximum(W.sum(axis=1), 1e-30)
    rms_prev = math.sqrt(c0 / wsum[0])
    for k in range(1, len(seq)):
        t, tp = seq[k], seq[k - 1]
        qs = Q[tp]
        if settings.predict and k >= 2 and prob.euclid:
            tpp = seq[k - 2]
            qs = Q[tp] + (Q[tp] - Q[tpp]) * ((t - tp) / (tp - tpp))
            if prob.bounded:
                qs = np.clip(qs, prob.lo, prob.hi)
        q1, c1, it1, ok1 = prob.solve1(qs, X[t], W[t], settings.max_iterations)
        rms1 = math.sqrt(c1 / wsum[t])
        if t - tp > 1 and (not ok1 or rms1 > 1.5 * rms_prev + 0.005):
            for u in range(tp + 1, t + 1):
                Q[u], cu, iters[u], conv[u] = prob.solve1(Q[u - 1], X[u], W[u], settings.max_iterations)
                solved[u] = True
            iters[t] += it1
            rms1 = math.sqrt(cu / wsum[t])
        else:
            Q[t], iters[t], conv[t], solved[t] = q1, it1, ok1, True
        rms_prev = rms1
        if progress is not None and k % 25 == 0:
            progress(int(t * len(seq) / T) // 2, T)
    # 2) the frames in between, level by level (h = stride/2, stride/4, ... 1), all frames of a
    #    level at once, from the cubic interpolation of their solved neighbours
    h = stride
    while not solved.all():
        h = max(h // 2, 1)
        idx = np.arange(T)
        tgt = np.flatnonzero(~solved & ((idx % (2 * h) == h) | (h == 1)))
        if tgt.size == 0:
            continue
        known = np.flatnonzero(solved)
        Q0 = _interpolate(known, Q[known], tgt)
        if prob.bounded:
            Q0 = np.clip(Q0, prob.lo, prob.hi)
        Qs, _, its, oks = prob.solve(Q0, X[tgt], W[tgt], settings.max_iterations)
        Q[tgt], iters[tgt], conv[tgt] = Qs, its, oks
        solved[tgt] = True
        if progress is not None:
            progress(int(T * (0.5 + 0.5 * solved.mean())), T)
    # 3) frames that did not converge: again from their neighbour, with more iterations
    for t in np.flatnonzero(~conv):
        if t == 0:
            continue
        q2, c2, it2, ok2 = prob.solve1(Q[t - 1], X[t], W[t], settings.first_frame_iterations)
        q1, c1, it1, ok1 = prob.solve1(Q[t], X[t], W[t], settings.first_frame_iterations)
        Q[t], conv[t] = (q2, ok2) if c2 < c1 else (q1, ok1)
        iters[t] += it1 + it2
    if progress is not None:
        progress(T, T)
    wall = time.perf_counter() - t0
    return _finish(model, pm, mk, inp, settings, Q, iters, conv, wall)


def _interpolate(known: np.ndarray, Qk: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """Cubic-spline (not-a-knot) interpolation of the solved frames at frame indices ``tgt``."""
    if known.size < 4:
        return np.stack([np.interp(tgt, known, Qk[:, j]) for j in range(Qk.shape[1])], axis=1)
    from ..video.bspline import evaluate, interp_spline
    return evaluate(*interp_spline(known, Qk, 3), tgt)      # = scipy's CubicSpline(known, Qk)


def _first_frame(prob: _Problem, q, x, w, settings: IKSettings, yaw):
    """Frame 1 from the neutral pose: LM, retried from yaw = 90/180/270 deg if it is poor."""
    def one(q0):
        return prob.solve1(q0, x, w, settings.first_frame_iterations)
    best = one(q)
    n = max(float(np.sum(w)), 1e-30)
    if yaw is not None and math.sqrt(best[1] / n) > 0.02:      # weighted marker RMS > 2 cm
        for ang in (0.5 * math.pi, math.pi, -0.5 * math.pi):
            qs = q.copy()
            qs[yaw] += ang
            cand = one(qs)
            if cand[1] < best[1]:
                best = cand
    return best


def _finish(model, pm, mk, inp, settings, Q, iters, conv, wall) -> IKResult:
    from .kinematics import all_positions
    err = np.linalg.norm(all_positions(pm, mk, Q) - inp.xyz_m, axis=2)
    err[inp.frame_weights <= 0] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rms = np.sqrt(np.nanmean(err ** 2, axis=1))
        mx = np.nanmax(np.where(np.isnan(err), -np.inf, err), axis=1)
    mx[~np.isfinite(mx)] = np.nan
    unreach = ~conv | ~(rms <= settings.unreachable_rms_m)
    notes = list(inp.notes)
    if unreach.any():
        idx = np.flatnonzero(unreach)
        times = ", ".join(f"{inp.time_s[i]:.3f}" for i in idx[:10]) + (" ..." if idx.size > 10 else "")
        msg = (f"{idx.size} frame(s) could not be reached (marker RMS > {100 * settings.unreachable_rms_m:g} cm "
               f"or no convergence) at t = {times} s; their pose is the best found, check those markers")
        warnings.warn(msg, IKWarning, stacklevel=3)
        notes.append(msg)
    motion = Motion(tuple(model.coordinates), inp.time_s, Q,
                    meta={"source": "skimsk.ik", "trial": inp.source})
    return IKResult(motion, mk.names, err, rms, mx, iters, unreach, inp.ignored, inp.missing,
                    tuple(notes), wall)
