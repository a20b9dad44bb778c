"""Data-driven initial guess of the muscle-driven tracking problem: a torque-driven tracking
solution followed by muscle redundancy, made consistent with the collocation defects.

The seed's "data-driven" guess (PD tracking of the kinematics, then muscle redundancy): the
kinematics, accelerations, ski loads and joint moments of a torque-driven tracking solution on
the same mesh (:func:`skimsk.tracking.turn.simulate`), then static optimization
(:func:`skimsk.muscles.redundancy.static_optimization`, rigid tendon; Crowninshield & Brand
1981) on those moments with the muscle paths the optimal control problem uses, the reserves'
"optimal forces" tau_max / sqrt(w) so that a reserve costs what it costs in the OCP. The
muscle states then follow from the collocation formulas (:mod:`.transcription`) so that the
guess satisfies the defects wherever the bounds allow:

- normalized tendon forces F_T~ = F_SO / F0 and their rates dF_T~/dt from the scheme's
  defects (implicit Euler: backward differences; trapezoidal: the recurrence of the rule);
- activations from De Groote's implicit contraction dynamics (De Groote et al. 2016, Ann
  Biomed Eng 44:2922, eq. 5-7), which are linear in a: a = (F_T~/cos(alpha) - f_PE - beta
  v~) / (f_L f_V) at the elastic tendon's fibre state - so the contraction residual is zero;
- excitations from the activation dynamics' defects (De Groote 2016 eq. 1-2; da/dt is
  increasing in e: solved by bisection);
- reserve / boot excitations from the moments the muscles leave.
Activations, excitations and reserves are clipped to their bounds; where a clip acts the
corresponding defect is not met (``GuessReport`` counts them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import transcription as tr


@dataclass(frozen=True)
class MuscleGuess:
    """Muscle-driven guess on N mesh points: (N, m) activations, normalized tendon forces,
    dF_T~/dt (1/s), excitations; (N, na) joint-actuator excitations; and what was clipped."""

    activation: np.ndarray
    tendon_force: np.ndarray
    tendon_force_rate: np.ndarray
    excitation: np.ndarray
    actuator_excitation: np.ndarray
    clipped: dict                       # name -> number of clipped entries


def state_rates(scheme: str, h: float, x: np.ndarray, first=None) -> np.ndarray:
    """Derivatives (N, n) of the samples x (N, n) on a mesh of step h (s) that make the scheme's
    defects (:func:`skimsk.tracking.transcription.defects`) exactly zero. Implicit Euler: the
    backward differences (the rate at point 0 enters no defect: that of point 1); trapezoidal:
    xdot_{k+1} = 2 (x_{k+1} - x_k) / h - xdot_k from ``first`` (n,) (default: the
    second-order one-sided difference at point 0)."""
    tr.check_scheme(scheme)
    x = np.asarray(x, float)
    d = np.diff(x, axis=0) / h
    out = np.empty_like(x)
    if scheme == "implicit_euler":
        out[1:] = d
        out[0] = d[0]
        return out
    out[0] = (np.asarray(first, float) if first is not None else
              ((-3 * x[0] + 4 * x[1] - x[2]) / (2 * h) if len(x) > 2 else d[0]))
    for k in range(len(d)):
        out[k + 1] = 2.0 * d[k] - out[k]
    return out


def activation_from_tendon_force(l_mt, v_mt, ft, dft, muscles, curves) -> np.ndarray:
    """Activations (N, m) that zero De Groote's contraction residual
    (:func:`skimsk.muscles.degroote.contraction_residual`, linear in a) at the muscle-tendon
    lengths l_mt (m), lengthening speeds v_mt (m/s), normalized tendon forces ft and their rates
    dft (1/s). Unclipped: values outside [a_min, 1] mean the tendon force is out of reach."""
    from ..muscles import degroote as dg
    args = (l_mt, v_mt, ft, dft, muscles.l_opt_m, muscles.l_slack_m, muscles.alpha_opt_rad,
            muscles.v_max_lopt_per_s, curves)
    r0 = np.asarray(dg.contraction_residual(0.0, *args), float)
    r1 = np.asarray(dg.contraction_residual(1.0, *args), float)
    slope = r1 - r0                                  # f_L f_V cos(alpha) > 0
    return -r0 / np.where(np.abs(slope) > 1e-12, slope, 1e-12)


def tendon_force_from_activation(a, l_mt, v_mt, dft, muscles, curves, ft_max: float = 5.0,
                                 iters: int = 60):
    """Normalized tendon forces in [0, ft_max] that zero the contraction residual at the
    activations a with the rates dft held (bisection; the residual falls as F_T~ grows: a
    longer tendon, a shorter fibre); the end with the smaller |residual| when no root."""
    from ..muscles import degroote as dg
    par = (muscles.l_opt_m, muscles.l_slack_m, muscles.alpha_opt_rad, muscles.v_max_lopt_per_s,
           curves)
    r = lambda f: np.asarray(dg.contraction_residual(a, l_mt, v_mt, f, dft, *par), float)
    lo, hi = np.zeros(np.shape(a)), np.full(np.shape(a), ft_max)
    r_lo, r_hi = r(lo), r(hi)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        pos = r(mid) > 0
        lo, hi = np.where(pos, mid, lo), np.where(pos, hi, mid)
    f = 0.5 * (lo + hi)
    bracket = (r_lo > 0) & (r_hi < 0)
    return np.where(bracket, f, np.where(np.abs(r_lo) < np.abs(r_hi), 0.0, ft_max))


def reachable_activation(scheme: str, h: float, target, curves, lo: float, hi: float = 1.0,
                         iters: int = 50) -> np.ndarray:
    """Activations (N, m) nearest the ``target`` (N, m) node by node that the activation
    dynamics reach under the scheme with excitations in [lo, hi]: a_0 = target_0 (clipped);
    a_{k+1} = target_{k+1} when an excitation in bounds gives it, else the solution of the
    defect with the excitation at the bound (bisection: the defect grows with a_{k+1}).
    Trapezoidal: the rate at point 0 is da/dt(a_0, a_0) = 0."""
    from ..muscles import degroote as dg
    tr.check_scheme(scheme)
    tgt = np.clip(np.asarray(target, float), lo, hi)
    a = np.empty_like(tgt)
    a[0] = tgt[0]
    rate = np.zeros_like(tgt[0])
    trap = scheme == "trapezoidal"
    wk, w1 = (0.5, 0.5) if trap else (0.0, 1.0)
    for k in range(len(tgt) - 1):
        need = (tgt[k + 1] - a[k]) / h
        if trap:
            need = 2.0 * need - rate
        e = excitation_from_activation(need, tgt[k + 1], curves, lo, hi)
        e_c = np.clip(e, lo, hi)
        ok = np.abs(np.asarray(dg.activation_derivative(e_c, tgt[k + 1], curves)) - need) \
            <= 1e-9 * np.maximum(1.0, np.abs(need))
        # the defect a - a_k - h (w_k rate_k + w adot(e_c, a)) with e_c at its bound
        x_lo, x_hi = np.full_like(e, lo), np.full_like(e, hi)
        for _ in range(iters):
            mid = 0.5 * (x_lo + x_hi)
            pos = mid - a[k] - h * (wk * rate + w1 * np.asarray(
                dg.activation_derivative(e_c, mid, curves))) > 0
            x_lo, x_hi = np.where(pos, x_lo, mid), np.where(pos, mid, x_hi)
        a[k + 1] = np.where(ok, tgt[k + 1], 0.5 * (x_lo + x_hi))
        rate = np.asarray(dg.activation_derivative(e_c, a[k + 1], curves)) if trap else rate
    return a


def excitation_from_activation(adot, a, curves, lo: float, hi: float = 1.0, iters: int = 60):
    """Excitations e in [lo, hi] (arrays like a) with da/dt(e, a) = adot (1/s) of De Groote's
    activation dynamics (increasing in e: bisection); clipped at the bounds when out of reach."""
    from ..muscles import degroote as dg
    a = np.asarray(a, float)
    adot = np.asarray(adot, float)
    e_lo, e_hi = np.full_like(a, lo), np.full_like(a, hi)
    for _ in range(iters):
        mid = 0.5 * (e_lo + e_hi)
        low = np.asarray(dg.activation_derivative(mid, a, curves)) < adot
        e_lo = np.where(low, mid, e_lo)
        e_hi = np.where(low, e_hi, mid)
    return 0.5 * (e_lo + e_hi)


def muscle_guess(scheme: str, time_s, l_mt, v_mt, moment_arms, need_Nm, muscles, curves,
                 actuators, tau_max_Nm, weights, exponent: float = 2.0,
                 min_activation: float = 0.01, ft_max: float = 5.0, passes: int = 4
                 ) -> MuscleGuess:
    """The muscle states and controls of the guess (module doc) on the mesh ``time_s`` (N,)
    (uniform), from the muscle-tendon lengths and lengthening speeds (N, m) and moment arms
    (N, m, na) along the guessed motion, the joint moments it needs ``need_Nm`` (N, na) at the
    actuated coordinates ``actuators``, their tau_max (na,) and effort weights (na,). Where the
    static-optimization force needs an activation out of [min_activation, 1] with the elastic
    tendon, the tendon force becomes the one the bound gives (``passes`` times, the rates
    renewed) and the reserves take the moment difference."""
    from ..muscles.redundancy import static_optimization
    t = np.asarray(time_s, float)
    h = float(t[1] - t[0])
    tau_max = np.asarray(tau_max_Nm, float)
    s = tau_max / np.sqrt(np.asarray(weights, float))
    so = static_optimization(t, l_mt, v_mt, moment_arms, need_Nm, muscles, tuple(actuators),
                             exponent=exponent, reserve_Nm=s, min_activation=min_activation,
                             curves=curves)
    ft = np.clip(so.force_N / muscles.f0_N, 0.0, ft_max)
    for _ in range(passes):             # where the activation is out of reach, the tendon
        dft = state_rates(scheme, h, ft)    # force the reachable one gives (rate held), again
        a_raw = activation_from_tendon_force(l_mt, v_mt, ft, dft, muscles, curves)
        act = reachable_activation(scheme, h, a_raw, curves, min_activation)
        out = np.abs(act - a_raw) > 1e-9
        if not out.any():
            break
        ft = np.where(out, tendon_force_from_activation(act, l_mt, v_mt, dft, muscles, curves,
                                                        ft_max), ft)
    dft = state_rates(scheme, h, ft)
    a_raw = activation_from_tendon_force(l_mt, v_mt, ft, dft, muscles, curves)
    act = reachable_activation(scheme, h, a_raw, curves, min_activation)
    adot = state_rates(scheme, h, act, first=np.zeros(act.shape[1]))   # da/dt(a_0, a_0) = 0
    ex_raw = excitation_from_activation(adot, act, curves, 0.0, 2.0)
    ex = np.clip(ex_raw, min_activation, 1.0)
    mm = np.einsum("tmc,tm->tc", np.asarray(moment_arms, float), ft * muscles.f0_N)
    e_raw = (np.asarray(need_Nm, float) - mm) / tau_max
    e = np.clip(e_raw, -1.0, 1.0)
    tol = 1e-9
    clipped = {"activation": int(np.sum(np.abs(a_raw - act) > tol)),
               "excitation": int(np.sum(np.abs(ex_raw - ex) > 1e-6)),
               "actuator_excitation": int(np.sum(np.abs(e_raw - e) > tol))}
    return MuscleGuess(act, ft, dft, ex, e, clipped)
