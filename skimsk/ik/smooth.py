"""Whole-trial smooth inverse kinematics, for noisy video keypoints.

All frames are solved at once: the per-frame marker objective plus a penalty on the coordinates'
second differences (a maximum-a-posteriori trajectory with white-noise accelerations, as in
Kalman smoothing / "optimal-control" IK, e.g. Begon et al. 2018, "Kinematics estimation of
straddled movements on high bar from a limited number of skin markers using a chain model",
J Biomech 41:581):

    min_Q  sum_t sum_m w_m |p_m(q_t) - x_m(t)|^2 / s_x^2  +  sum_t |(q_{t+1} - 2 q_t + q_{t-1}) / dt^2|^2 / s_a^2

s_x = ``noise_m`` (marker noise, m), s_a = ``accel`` (typical |acceleration|, rad/s^2 or m/s^2).
Gauss-Newton with Levenberg-Marquardt damping on the sparse block-pentadiagonal normal equations,
started from the frame-by-frame solution; joint limits by projection.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError
from ..types import Trajectory
from .checks import prepare_inputs
from .kinematics import marker_kinematics
from .lm import _Problem
from .solver import IKResult, IKSettings, _finish, clamped_mask, solve_ik


@dataclass(frozen=True)
class SmoothSettings:
    """noise_m: marker/keypoint noise std (m); accel: acceleration std (rad/s^2 or m/s^2);
    iterations: maximum Gauss-Newton iterations; tolerance: relative cost decrease to stop."""

    noise_m: float = 0.01
    accel: float = 100.0
    iterations: int = 15
    tolerance: float = 1e-8


def _second_difference(T: int, dt: float) -> sp.csr_matrix:
    e = np.ones(T)
    D = sp.diags([e[:-2], -2 * e[:-2], e[:-2]], [0, 1, 2], shape=(T - 2, T)) / dt ** 2
    return D.tocsr()


def _stack(prob: _Problem, Q, X, W):
    """Marker cost, half-gradient (T*n,) and block-diagonal Gauss-Newton Hessian of all frames."""
    cost, g, H = prob.evaluate(Q, X, W)
    T, n = g.shape
    Hb = sp.bsr_matrix((H, np.arange(T), np.arange(T + 1)), shape=(T * n, T * n))
    return float(cost.sum()), g.ravel(), Hb.tocsr()


def solve_ik_smooth(model, trajectory: Trajectory, settings: IKSettings | None = None,
                    smooth: SmoothSettings | None = None, progress=None) -> IKResult:
    """Smooth whole-trial IK; ``settings`` as for ``solve_ik`` (weights, tasks, limits, time range).
    The model must have nq == nv (skimsk's OpenSim-like root). Needs >= 3 frames."""
    settings = settings or IKSettings()
    smooth = smooth or settings.smooth or SmoothSettings()
    if model.pin_model.nq != model.pin_model.nv:
        raise InputError("smooth IK needs the OpenSim-like root (nq == nv); load the model with "
                         "root=\"opensim\", not a free-flyer")
    first = solve_ik(model, trajectory, replace(settings, smooth=None), progress=progress)
    t0 = time.perf_counter()
    pm = model.pin_model
    inp = prepare_inputs(model, trajectory, settings)
    mk = marker_kinematics(pm, inp.markers, [model.markers[n].frame_id for n in inp.markers])
    prob = _Problem(pm, mk, tuple(model.coordinates), settings, inp.weights, clamped_mask(model))
    X, W = inp.xyz_m, inp.frame_weights / smooth.noise_m ** 2
    Q = first.motion.q.copy()
    T, n = Q.shape
    if T < 3:
        return first
    dt = float(np.median(np.diff(inp.time_s)))
    D = _second_difference(T, dt)
    S = sp.kron(D.T @ D, sp.identity(n), format="csr") / smooth.accel ** 2

    def total(Qm):
        c, g, H = _stack(prob, Qm, X, W)
        v = Qm.ravel()
        Sv = S @ v
        return c + v @ Sv, g + Sv, H   # half-gradient J'r + S v; half-Hessian J'J (+ S below)

    cost, g, H = total(Q)
    lam = 1e-6
    iters = 0
    for it in range(smooth.iterations):
        iters = it + 1
        A = (H + S).tocsc()
        d = A.diagonal()
        A = A + sp.diags(lam * (d + 1e-9))
        dq = spla.spsolve(A, -g).reshape(T, n)
        Qn = np.clip(Q + dq, prob.lo, prob.hi) if prob.bounded else Q + dq
        cn, gn, Hn = total(Qn)
        rel = (cost - cn) / max(cost, 1e-30)            # relative decrease
        # lower, or higher by less than the tolerance: converged, take the step and stop. Near the
        # optimum the cost's change is below its rounding (v'Sv cancels to ~1e-11 relative), and
        # a rise there must not send the damping loop wandering along the flat valley
        if rel >= -smooth.tolerance:
            Q, cost, g, H = Qn, cn, gn, Hn
            lam = max(lam * 0.1, 1e-9)
            if rel < smooth.tolerance:
                break
        else:
            lam *= 10
            if lam > 1e6:
                break
    wall = first.wall_s + time.perf_counter() - t0
    res = _finish(model, pm, mk, inp, settings, Q, first.iterations + iters, np.ones(T, bool), wall)
    return replace(res, notes=res.notes + (f"smooth IK: {iters} Gauss-Newton iterations, "
                                           f"noise {smooth.noise_m} m, accel {smooth.accel}",))
