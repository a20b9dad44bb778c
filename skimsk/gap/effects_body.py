"""Built-in gap effects on the body: a segment's mass and COM (linear in the inertial parameters
through Pinocchio's joint-torque regressor; Atkeson, An & Hollerbach 1986), unmodelled arm
posture, and a body-fixed keypoint offset (kinematic stage). Registered on import.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..dynamics.loads import LoadBase
from ..errors import InputError
from .effect_base import (Effect, NotApplicable, Param, body_inertia, register_effect,
                      root_regressor_map)


# ----------------------------------------------------------------------------- inertial
def _shifted(I: pin.Inertia, dm: float, dc) -> pin.Inertia:
    """Mass m + dm, COM c + dc, rotational inertia about the COM scaled by (m + dm)/m."""
    m = I.mass
    s = (m + dm) / m
    return pin.Inertia(m + dm, I.lever + np.asarray(dc, float), I.inertia * s)


EQUIPMENT = ("boot_", "ski_", "plate_")     # equipment links: known masses, never the body's


def _body_parts(case):
    """[(joint id, dynamic parameters (10,) in the joint frame)] of the person's bodies (no
    equipment), and their total mass (kg). Cached on the case."""
    if "body_parts" not in case._cache:
        parts, M = [], 0.0
        for f in case.base_pin_model.frames:
            if f.type != pin.FrameType.BODY or f.name.startswith(EQUIPMENT):
                continue
            try:
                j, X, I = body_inertia(case, f.name)
            except InputError:
                continue
            if I.mass > 0:
                parts.append((j, X.act(I).toDynamicParameters()))
                M += I.mass
        case._cache["body_parts"] = (parts, M)
    return case._cache["body_parts"]


def _whole_body_per_kg(case) -> np.ndarray:
    """(T, 6) dynamic channels of the person's whole body (no equipment) scaled by 1 kg /
    its mass: the contribution of taking 1 kg from every body segment in proportion to its mass
    (COMs kept, inertias scaled with the mass)."""
    if "body_per_kg" not in case._cache:
        parts, M = _body_parts(case)
        D = root_regressor_map(case)
        W = np.zeros(D.shape[:2])
        for j, pi in parts:
            W += D[:, :, 10 * (j - 1):10 * j] @ pi
        case._cache["body_per_kg"] = W / max(M, 1e-9)
    return case._cache["body_per_kg"]


MASS_REL = 0.01      # a stated body mass this close to the model's is the model's


def mass_difference_kg(case) -> float | None:
    """The trial's stated (weighed) body mass minus the model's person (no equipment), kg; None
    when the case states no mass."""
    m = getattr(case, "stated_mass_kg", None)
    return None if m is None else float(m) - _body_parts(case)[1]


def mass_differs(case) -> bool:
    """Does the trial state a body mass more than MASS_REL off the model's?"""
    d = mass_difference_kg(case)
    return d is not None and abs(d) > MASS_REL * _body_parts(case)[1]


@register_effect
class SegmentInertiaEffect(Effect):
    """A segment's mass (dmass_kg, bounds ±``max_rel`` of its mass), the added mass at the
    segment's COM; with ``com=True`` also a COM offset (dcom_m in the body frame,
    ± ``max_com_m``). Rotational inertia about the COM scales with the mass. One instance per
    body heavier than ``min_mass_frac`` of the total (or the ``bodies`` given). Mass only by
    default: in a turn every segment accelerates nearly alike, so what tells segments apart is
    the lever arm of the added mass about the body's COM (the moment channels); a free COM
    offset lets one segment's mass stand in for another's (a thigh +1.5 kg with its COM moved
    up 8 cm reads like a torso +1.5 kg).

    When the model carries the trial's stated (weighed) body mass (``case.stated_mass_kg``
    within MASS_REL; ``keep_total`` overrides) the total is measured: the mass added to the
    segment is taken from the whole body in proportion to its segments' masses (equipment
    excluded), so the finding moves mass within the body (a different mass distribution: its
    signature is the COM shift's moment, not a weight) and is not confounded with a plate gain.
    On a model scaled uniformly to the stated mass this is exact for a person whose one segment
    is dmass_kg off the generic distribution. When the stated mass differs from the model's by
    D, the search reaches 1.5 |D| on every segment (the weighed difference has to go somewhere;
    :class:`BodyMassEffect` spreads it over the whole body); a segment left with less than 30 %
    of its mass is no explanation."""

    name = "segment_inertia"
    kind = "body"

    def __init__(self, bodies=None, min_mass_frac: float = 0.02, max_rel: float = 0.5,
                 max_com_m: float = 0.1, body: str | None = None, com: bool = False,
                 keep_total: bool | None = None):
        self.bodies, self.min_mass_frac = bodies, min_mass_frac
        self.max_rel, self.max_com_m, self.body, self.com = max_rel, max_com_m, body, com
        self.keep_total = keep_total
        self.label_suffix = body or ""
        self.params = self._params(1.0)

    def _params(self, mass_kg, own_kg=None):
        lo = -self.max_rel * mass_kg if own_kg is None else max(-self.max_rel * mass_kg,
                                                                -0.9 * own_kg)
        p = (Param("dmass_kg", 1, lo, self.max_rel * mass_kg, "kg"),)
        return p + ((Param("dcom_m", 3, -self.max_com_m, self.max_com_m, "m"),)
                    if self.com else ())

    def _neutral(self, case) -> bool:
        if self.keep_total is not None:
            return bool(self.keep_total)
        return mass_difference_kg(case) is not None and not mass_differs(case)

    def implausible(self, case, x):
        _, _, I = body_inertia(case, self.body)
        if I.mass + float(x[0]) < 0.3 * I.mass:
            return [(f"{self.body} left with {I.mass + float(x[0]):.2f} kg of its {I.mass:.2f} "
                     "kg (less than 30 %)")]
        return []

    def instances(self, case):
        pm = case.base_pin_model
        if self.bodies is not None:
            names = list(self.bodies)
        else:
            names = [f.name for f in pm.frames if f.type == pin.FrameType.BODY]
        out = []
        d = mass_difference_kg(case) if mass_differs(case) else None
        for b in names:
            try:
                j, X, I = body_inertia(case, b)
            except InputError:
                if self.bodies is not None:
                    raise
                continue
            if I.mass <= 0 or (self.bodies is None and I.mass < self.min_mass_frac * case.mass_kg):
                continue
            e = SegmentInertiaEffect(max_rel=self.max_rel, max_com_m=self.max_com_m, body=b,
                                     com=self.com, keep_total=self.keep_total)
            e.params = e._params(I.mass) if d is None else e._params(
                max(I.mass, 1.5 * abs(d) / self.max_rel), I.mass)
            out.append(e)
        return out

    def descriptors(self):
        return {"body": self.body}

    def named(self, x):
        out = super().named(x)
        if getattr(self, "_neutral_seen", False):
            out["mass_kept"] = True      # taken from the whole body: the weighed total is kept
        return out

    def _joint_delta(self, case, x):
        j, X, I = body_inertia(case, self.body)
        if len(x) == 1:          # COM kept: every dynamic parameter scales with the mass
            return j, float(x[0]) / I.mass * X.act(I).toDynamicParameters()
        dc = np.asarray(x[1:4], float)
        new = X.act(_shifted(I, float(x[0]), dc)).toDynamicParameters()
        old = X.act(I).toDynamicParameters()
        return j, new - old

    def prepare(self, case):
        if self.body is None:
            raise NotApplicable("segment_inertia: expand with instances(case) first")
        j, _, _ = body_inertia(case, self.body)
        D = root_regressor_map(case)[:, :, 10 * (j - 1):10 * j]
        self._neutral_seen = self._neutral(case)
        return case, D, (_whole_body_per_kg(case) if self._neutral_seen else None)

    def contribution(self, prep, x):
        case, D, W = prep
        _, dpi = self._joint_delta(case, x)
        c = D @ dpi
        return c if W is None else c - float(x[0]) * W

    def jacobian(self, prep, x):
        """(P, T, C) d contribution / dx: the regressor map times the (cheap, 10 x 4) derivative
        of the dynamic parameters by central differences."""
        case, D, W = prep
        x = np.asarray(x, float)
        h = np.array([1e-4, 1e-6, 1e-6, 1e-6])[:x.size]
        J = np.empty((10, x.size))
        for i in range(x.size):
            xp, xm = x.copy(), x.copy()
            xp[i] += h[i]
            xm[i] -= h[i]
            J[:, i] = (self._joint_delta(case, xp)[1] - self._joint_delta(case, xm)[1]) / (2 * h[i])
        out = np.einsum("tcj,jp->ptc", D, J)
        if W is not None:
            out[0] -= W
        return out

    def apply(self, case, x, state):
        j, dpi = self._joint_delta(case, x)
        pm = pin.Model(getattr(state["model"], "pin_model", state["model"]))
        pm.inertias[j] = pin.Inertia.FromDynamicParameters(pm.inertias[j].toDynamicParameters() + dpi)
        if self._neutral(case):
            parts, M = _body_parts(case)
            for jj, pi in parts:           # the whole body gives up the added mass in proportion
                pm.inertias[jj] = pin.Inertia.FromDynamicParameters(
                    pm.inertias[jj].toDynamicParameters() - float(x[0]) / M * pi)
        return {**state, "model": pm}


@register_effect
class BodyMassEffect(Effect):
    """The person's whole mass off the model's, every segment in proportion (COMs kept,
    inertias scaled with the mass; equipment kept): dmass_kg. A candidate only when the trial
    states a body mass more than MASS_REL off the model's (:func:`mass_differs`): the weighed
    difference is a finding about the body model (the committed skier's mass), which the body
    stage places before the loads are judged, searched within 1.5 x the stated difference (and
    at least 10 % of the body). Linear in dmass_kg."""

    name = "body_mass"
    kind = "body"
    params = (Param("dmass_kg", 1, -1.0, 1.0, "kg"),)

    def instances(self, case):
        if not mass_differs(case):
            return []
        e = BodyMassEffect()
        span = max(1.5 * abs(mass_difference_kg(case)), 0.1 * _body_parts(case)[1])
        e.params = (Param("dmass_kg", 1, -span, span, "kg"),)
        e._d = float(mass_difference_kg(case))
        return [e]

    def prepare(self, case):
        return case, _whole_body_per_kg(case)[None]

    def basis(self, prep):
        return prep[1]

    def contribution(self, prep, x):
        return float(x[0]) * prep[1][0]

    def named(self, x):
        return {**super().named(x), "stated_difference_kg": getattr(self, "_d", None)}

    def apply(self, case, x, state):
        parts, M = _body_parts(case)
        pm = pin.Model(getattr(state["model"], "pin_model", state["model"]))
        for j, pi in parts:
            pm.inertias[j] = pin.Inertia.FromDynamicParameters(
                pm.inertias[j].toDynamicParameters() + float(x[0]) / M * pi)
        return {**state, "model": pm}


FOREARM = ("ulna", "radius", "hand")


@dataclass(frozen=True, eq=False)
class ModelledWrench(LoadBase):
    """A wrench the body model's remedy adds (the moving or re-posed arm masses): world force
    and moment about the world origin (T, 6) on ``time_s``, applied to ``body``. Not a
    measurement: the instrument effects (plate gain/offset, clocks, filters), which act on
    :class:`~skimsk.dynamics.loads.MeasuredForce` / ``PlateForce``, leave it alone."""

    body: str
    time_s: np.ndarray
    wrench_world: np.ndarray
    name: str = "modelled"

    def wrenches(self, model, time_s, q, v, a):
        t = np.asarray(time_s, float)
        if t.shape == np.shape(self.time_s) and np.allclose(t, self.time_s, atol=1e-9):
            return np.asarray(self.wrench_world, float)
        return np.stack([np.interp(t, self.time_s, self.wrench_world[:, i]) for i in range(6)], 1)


def _second_derivative(t, y):
    """d²y/dt² (T, 3) by second-order central differences (one-sided at the ends)."""
    return np.gradient(np.gradient(y, t, axis=0, edge_order=2), t, axis=0, edge_order=2)


ARM_KEYPOINTS = ("elbow", "wrist", "hand")


def _arm_keypoints(case) -> dict:
    """side -> {keypoint kind: index in case.marker_frames()} of the filmed arm keypoints."""
    names = [n for n, _ in case.marker_frames()]
    out = {}
    for s in ("r", "l"):
        have = {k: names.index(f"{k}_{s}") for k in ARM_KEYPOINTS if f"{k}_{s}" in names}
        if len(have) == len(ARM_KEYPOINTS):
            out[s] = have
    return out


def _forearm_masses(case, bodies):
    """side -> (mass kg, COM in the torso joint frame, lambda of the forearm COM on the
    elbow->wrist line (neutral pose), mass of the hand part, mass of the forearm part)."""
    pm = case.base_pin_model
    ft = pm.getFrameId("torso", pin.FrameType.BODY)
    jt = pm.frames[ft].parentJoint
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, pin.neutral(pm))
    out = {}
    for s in ("r", "l"):
        names = [f"{b}_{s}" for b in bodies if pm.existFrame(f"{b}_{s}", pin.FrameType.BODY)]
        if not names:
            continue
        items = [(n, *body_inertia(case, n)) for n in names]
        if any(j != jt for _, j, _, _ in items):
            raise NotApplicable("arm_motion: the arms have their own coordinates (tracked)")
        m = sum(I.mass for _, _, _, I in items)
        c = sum(I.mass * X.act(I.lever) for _, _, X, I in items) / m      # in the torso joint
        fa = [(X, I) for n, _, X, I in items if not n.startswith("hand")]
        m_fa = sum(I.mass for _, I in fa)
        e = data.oMf[pm.getFrameId(f"elbow_{s}")].translation
        w = data.oMf[pm.getFrameId(f"wrist_{s}")].translation
        if m_fa > 0:
            c_fa = data.oMi[jt].act(sum(I.mass * X.act(I.lever) for X, I in fa) / m_fa)
            lam = float(np.clip((c_fa - e) @ (w - e) / max((w - e) @ (w - e), 1e-12), 0, 1))
        else:
            lam = 0.5
        out[s] = (m, c, lam, m - m_fa, m_fa)
    return jt, out


@register_effect
class ArmMotionEffect(Effect):
    """Unmodelled arm motion seen on video: the model's arms are locked to the torso, the
    filmed elbow, wrist and hand keypoints move away from the locked posture. The forearm and
    hand masses (one lumped mass per side, masses from the model) are moved by ``scale`` times
    the mass-weighted keypoint deviation d(t) (forearm COM on the elbow-wrist line as in the
    model, hand at the hand keypoint); the world then needs the extra wrench of the moving
    masses, m [y'', x0 x y'' + y x (x0'' - g) + y x y''] (x0: locked COM, y = scale d). d is
    low-passed like the kinematics (``case.cutoff_hz``). ``scale`` 1 = the keypoints' deviation
    is all arm motion (0: none); reported with ``amplitude_m`` = scale x peak |d| (m), the peak
    displacement of the arm masses. Newton-Euler for point masses (e.g. Winter 2009 ch. 5).
    Applies only when the video shows the arms moving: the arm keypoints' residual after IK at
    least ``seen_factor`` times the other keypoints' (else d is keypoint noise, which shares the
    torso's pose error with the residual and would "explain" part of it)."""

    name = "arm_motion"
    kind = "body"
    params = (Param("scale", 1, 0.0, 3.0, "-"),)

    def __init__(self, bodies=FOREARM, seen_factor: float = 3.0):
        self.bodies, self.seen_factor = tuple(bodies), seen_factor

    def instances(self, case):
        return [self] if _arm_keypoints(case) else []

    def filmed_keypoints(self, case) -> list[str]:
        """The filmed arm keypoints this effect reads."""
        return [f"{k}_{s}" for s in sorted(_arm_keypoints(case)) for k in ARM_KEYPOINTS]

    def seen(self, case) -> tuple[float, float]:
        """(RMS residual of the arm keypoints, median RMS residual of the other keypoints), m:
        the video's evidence of arm motion (kinematic stage)."""
        st = case.kinematic()
        K = len(st.channels) // 3
        rms = []
        for k in range(K):
            sl = slice(3 * k, 3 * k + 3)
            ok = st.valid[:, 3 * k]
            rms.append(float(np.sqrt(np.sum(st.values[ok, sl] ** 2) / max(ok.sum(), 1))))
        names = [c[:-2] for c in st.channels[::3]]
        arm = [r for n, r in zip(names, rms) if n.rsplit("_", 1)[0] in ARM_KEYPOINTS]
        other = [r for n, r in zip(names, rms) if n.rsplit("_", 1)[0] not in ARM_KEYPOINTS]
        return float(max(arm)), (float(np.median(other)) if other else 0.0)

    def prepare(self, case):
        pm = case.base_pin_model
        if not pm.existFrame("torso", pin.FrameType.BODY):
            raise NotApplicable("arm_motion: the model has no torso body")
        kp = _arm_keypoints(case)
        if not kp:
            raise NotApplicable("arm_motion: needs the filmed elbow, wrist and hand keypoints")
        arm, other = self.seen(case)
        if arm < self.seen_factor * other:
            raise NotApplicable(f"arm_motion: the arm keypoints' residual ({100 * arm:.2f} cm "
                                f"RMS) is within {self.seen_factor:g}x the other keypoints' "
                                f"({100 * other:.2f} cm): the video shows no arm motion")
        jt, masses = _forearm_masses(case, self.bodies)
        tr = case.markers
        _, P = case.marker_poses()
        fr = case.marker_frames()
        idx = {n: tr.names.index(n) for n, _ in fr}
        t = case.time_s
        data = pm.createData()
        sides = []
        for s, have in kp.items():
            if s not in masses:
                continue
            m, c, lam, m_hand, m_fa = masses[s]
            dev = {k: tr.xyz_m[:, idx[f"{k}_{s}"]] - P[:, have[k]] for k in ARM_KEYPOINTS}
            d = (m_fa * ((1 - lam) * dev["elbow"] + lam * dev["wrist"]) + m_hand * dev["hand"]) / m
            ok = np.all(np.isfinite(d), axis=1)
            if ok.sum() < max(10, t.size // 2):
                continue
            d = np.stack([np.interp(t, t[ok], d[ok, i]) for i in range(3)], axis=1)
            if case.cutoff_hz:
                from ..dynamics.kinfilter import lowpass_like
                d = lowpass_like(t, d, case.cutoff_hz, case.processing if case.processing in
                                 ("opensim", "extrapolated") else "opensim")
            x0 = np.empty((t.size, 3))
            for k in range(t.size):
                pin.forwardKinematics(pm, data, case.q[k])
                x0[k] = data.oMi[jt].act(c)
            sides.append((m, x0, _second_derivative(t, x0), d, _second_derivative(t, d)))
        if not sides:
            raise NotApplicable("arm_motion: the arm keypoints are missing in most frames")
        self._peak = max(float(np.max(np.linalg.norm(d, axis=1))) for *_, d, _ in sides)
        return case, sides, self._peak

    def wrench(self, prep, x):
        """(T, 6) extra world wrench (about the origin) the moving arms need."""
        case, sides, _ = prep
        k = float(x[0])
        g = case.gravity_mps2
        W = np.zeros((case.time_s.size, 6))
        for m, p, pdd, d, dd in sides:
            y, ydd = k * d, k * dd
            W[:, :3] += m * ydd
            W[:, 3:] += m * (np.cross(p, ydd) + np.cross(y, pdd - g) + np.cross(y, ydd))
        return W

    def contribution(self, prep, x):
        return prep[0].wrench_channels(self.wrench(prep, x))

    def named(self, x):
        out = super().named(x)
        if getattr(self, "_peak", None) is not None:       # set by prepare (this case)
            out["amplitude_m"] = float(x[0]) * self._peak
        return out

    def apply(self, case, x, state):
        ld = ModelledWrench("torso", case.time_s, -self.wrench(self.prepare(case), x),
                            name="gap_arm_motion")
        return {**state, "loads": tuple(state["loads"]) + (ld,)}


@register_effect
class ArmSwingEffect(Effect):
    """Unmodelled arm swing when the arms are not filmed: the model's arms are locked to the
    torso, the real forearms and hands (``bodies``, one rigid mass per side) swing by
    amplitude_m sin(2 pi frequency_hz t + phase_rad) along ``axis`` of the torso frame (default
    forward, x; a pole-plant rhythm). Applies only when the case has no elbow/wrist/hand
    keypoints (with them, :class:`ArmMotionEffect` takes the arms' motion from the video). The
    world then needs the extra wrench of those moving masses, m [y'', x0 x y'' + y x (x0'' - g)
    + y x y''] (x0: the locked position, y = R_torso axis delta(t)), which the residual lacks.
    Fitted from a start found on a frequency grid (amplitude and phase by linear least squares
    at each frequency). Not applicable when the arms have their own coordinates (tracked)."""

    name = "arm_swing"
    kind = "body"
    params = (Param("amplitude_m", 1, 0.0, 0.3, "m"), Param("frequency_hz", 1, 0.2, 5.0, "Hz"),
              Param("phase_rad", 1, -2 * np.pi, 2 * np.pi, "rad"))

    def __init__(self, bodies=FOREARM, axis=(1.0, 0.0, 0.0), n_grid: int = 60):
        self.bodies, self.axis, self.n_grid = tuple(bodies), np.asarray(axis, float), n_grid

    def instances(self, case):
        return [] if _arm_keypoints(case) else [self]

    def prepare(self, case):
        pm = case.base_pin_model
        if not pm.existFrame("torso", pin.FrameType.BODY):
            raise NotApplicable("arm_swing: the model has no torso body")
        ft = pm.getFrameId("torso", pin.FrameType.BODY)
        jt = pm.frames[ft].parentJoint
        sides = []
        for s in ("r", "l"):
            names = [f"{b}_{s}" for b in self.bodies if pm.existFrame(f"{b}_{s}", pin.FrameType.BODY)]
            if not names:
                continue
            items = [body_inertia(case, n) for n in names]
            if any(j != jt for j, _, _ in items):
                raise NotApplicable("arm_swing: the arms have their own coordinates (tracked)")
            m = sum(I.mass for _, _, I in items)
            c = sum(I.mass * X.act(I.lever) for _, X, I in items) / m      # in the torso joint
            sides.append((m, c))
        if not sides:
            raise NotApplicable(f"arm_swing: the model has no bodies {self.bodies}")
        data = pm.createData()
        T = case.time_s.size
        x0 = np.zeros((len(sides), T, 3))
        e = np.zeros((T, 3))
        u = self.axis / np.linalg.norm(self.axis)
        for k in range(T):
            pin.framesForwardKinematics(pm, data, case.q[k])
            for i, (_, c) in enumerate(sides):
                x0[i, k] = data.oMi[jt].act(c)
            e[k] = data.oMf[ft].rotation @ u
        xdd = np.stack([_second_derivative(case.time_s, x) for x in x0])
        return case, np.array([m for m, _ in sides]), x0, xdd, e

    def wrench(self, prep, x):
        """(T, 6) extra world wrench (about the origin) the moving arms need."""
        case, ms, x0, xdd, e = prep
        A, f, ph = (float(v) for v in x)
        t = case.time_s
        y = e * (A * np.sin(2 * np.pi * f * t + ph))[:, None]
        ydd = _second_derivative(t, y)
        g = case.gravity_mps2
        W = np.zeros((t.size, 6))
        for m, p, pdd in zip(ms, x0, xdd):
            W[:, :3] += m * ydd
            W[:, 3:] += m * (np.cross(p, ydd) + np.cross(y, pdd - g) + np.cross(y, ydd))
        return W

    def contribution(self, prep, x):
        return prep[0].wrench_channels(self.wrench(prep, x))

    def fit_start(self, prep, P, Y, sw):
        """(A, f, phase) start: at each frequency of a log grid, a sin + b cos by linear least
        squares on the (first-order) signatures; the best frequency wins."""
        best = None
        for f in np.geomspace(self.params[1].lower, self.params[1].upper, self.n_grid):
            Bs = P.scale * self.contribution(prep, [1.0, f, 0.0])
            Bc = P.scale * self.contribution(prep, [1.0, f, np.pi / 2])
            A = np.stack([(sw * Bs).ravel(), (sw * Bc).ravel()], axis=1)
            b = -(sw * Y).ravel()
            coef, *_ = np.linalg.lstsq(A, b, rcond=None)
            ss = float(np.sum((A @ coef - b) ** 2))
            if best is None or ss < best[0]:
                best = (ss, f, coef)
        _, f, (a, c) = best
        amp = min(float(np.hypot(a, c)), self.params[0].upper * 0.99)
        return np.array([amp, f, float(np.arctan2(c, a))])

    def apply(self, case, x, state):
        # applied as its opposite (an external load on the torso)
        ld = ModelledWrench("torso", case.time_s, -self.wrench(self.prepare(case), x),
                            name="gap_arm_swing")
        return {**state, "loads": tuple(state["loads"]) + (ld,)}


# ----------------------------------------------------------------------------- kinematic
def ik_maps(case):
    """(J (T, 3 K, nv), A (T, nv, 3 K)) per frame of the case's markers: J the model markers'
    world Jacobians, A the inverse kinematics linearized about the case's motion (weighted least
    squares with ``case.ik_weights``: dq = (J^T W J)^+ J^T W dp over the markers seen in that
    frame; zero where fewer than 3 are seen). Cached on the case."""
    if "ikJA" in case._cache:
        return case._cache["ikJA"]
    pm = case.base_pin_model
    data = pm.createData()
    fr = case.marker_frames()
    w = np.array([(case.ik_weights or {}).get(n, 1.0) for n, _ in fr], float)
    st = case.kinematic()
    T, K = case.time_s.size, len(fr)
    J = np.zeros((T, 3 * K, pm.nv))
    for k in range(T):
        pin.computeJointJacobians(pm, data, case.q[k])
        pin.updateFramePlacements(pm, data)
        J[k] = np.concatenate([pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
                               for _, fid in fr])
    # batched over the frames: an unseen marker has weight 0 (no row in J^T W J, a zero column)
    ok = st.valid[:, ::3] & (w > 0)[None]                              # (T, K)
    Wd = np.repeat(np.where(ok, w[None], 0.0), 3, axis=1)              # (T, 3 K)
    JtW = np.swapaxes(J, 1, 2) * Wd[:, None, :]                        # (T, nv, 3 K)
    A = np.linalg.pinv(JtW @ J, rcond=1e-9) @ JtW
    A[ok.sum(axis=1) < 3] = 0.0
    case._cache["ikJA"] = (J, A)
    return J, A


def ik_residual_map(case) -> np.ndarray:
    """(T, 3 K, 3 K) per frame: how a change dp of the measured keypoints shows in the residual
    after inverse kinematics, dr = (I - J A) dp (:func:`ik_maps`): IK moves the whole body
    toward a displaced keypoint, so a keypoint's offset leaves less than itself on that keypoint
    and some on every other keypoint of the bodies IK moved."""
    if "ikP" not in case._cache:
        J, A = ik_maps(case)
        case._cache["ikP"] = np.eye(J.shape[1])[None] - J @ A      # batched matmul (BLAS)
    return case._cache["ikP"]


def _offset_basis(P, R):
    """(3, T, C) residual of a unit body-frame offset per axis: -P_t R_t (P (T, C, 3) the
    keypoint's columns of :func:`ik_residual_map`, R (T, 3, 3) its body's rotation); a batched
    matmul, = einsum("tcj,tji->itc", -P, R)."""
    return np.ascontiguousarray((-(P @ R)).transpose(2, 0, 1))


@register_effect
class KeypointOffsetEffect(Effect):
    """A body-fixed keypoint/marker offset (offset_m in the marker's body frame): the model
    marker sits at p + R offset, so the measured keypoints differ by −R offset there, and the
    residual after inverse kinematics by (I − J A)(−R offset) (:func:`ik_residual_map`: IK
    spreads a displaced keypoint over the bodies it moves)."""

    name = "keypoint_offset"
    stage = "kinematic"
    kind = "keypoint"

    def __init__(self, keypoint: str | None = None, max_m: float = 0.1):
        self.keypoint, self.max_m = keypoint, max_m
        self.label_suffix = keypoint or ""
        self.params = (Param("offset_m", 3, -max_m, max_m, "m"),)

    def instances(self, case):
        return [KeypointOffsetEffect(n, self.max_m) for n, _ in case.marker_frames()
                if self.keypoint in (None, n)]

    def descriptors(self):
        return {"keypoint": self.keypoint}

    def prepare(self, case):
        names = [n for n, _ in case.marker_frames()]
        if self.keypoint not in names:
            raise NotApplicable(f"keypoint_offset: no measured keypoint {self.keypoint!r}")
        k = names.index(self.keypoint)
        R, _ = case.marker_poses()
        P = ik_residual_map(case)[:, :, 3 * k:3 * k + 3]          # (T, C, 3)
        return k, R[:, k], 3 * len(names), _offset_basis(P, R[:, k])

    def contribution(self, prep, x):
        return np.einsum("i,itc->tc", np.asarray(x, float), prep[3])

    def basis(self, prep):
        return prep[3]


@register_effect
class ArmPostureEffect(Effect):
    """The model's arms are locked in one posture; the person holds them in another (e.g. forward,
    poles planted): the filmed elbow, wrist and hand keypoints sit at a constant offset
    (offset_m: 3 x 3 per filmed side, each in its keypoint's body frame, i.e. the torso's) from
    the model's. One effect for both arms (a posture is the body's, and one side's offsets left
    in the residual would raise the null test's chance level of the other). A finding about the
    body model at the kinematic stage; its remedy moves the arm masses to the filmed posture
    (the wrench of :class:`ArmMotionEffect` at scale 1) before the loads are judged. Linear in
    the offsets."""

    name = "arm_posture"
    stage = "kinematic"
    kind = "body"

    def __init__(self, sides: tuple | None = None, max_m: float = 0.6):
        self.sides, self.max_m = sides, max_m
        n = 2 if sides is None else len(sides)
        self.params = (Param("offset_m", 9 * n, -max_m, max_m, "m"),)

    def instances(self, case):
        sides = tuple(sorted(_arm_keypoints(case)))
        return [ArmPostureEffect(sides, self.max_m)] if sides else []

    @property
    def keypoints(self):
        return tuple(f"{k}_{s}" for s in self.sides for k in ARM_KEYPOINTS)

    def descriptors(self):
        return {"sides": list(self.sides), "keypoints": list(self.keypoints)}

    def prepare(self, case):
        names = [n for n, _ in case.marker_frames()]
        if any(k not in names for k in self.keypoints):
            raise NotApplicable(f"arm_posture: needs the filmed {', '.join(self.keypoints)}")
        R, _ = case.marker_poses()
        ks = [names.index(k) for k in self.keypoints]
        P = ik_residual_map(case)
        B = np.concatenate([_offset_basis(P[:, :, 3 * k:3 * k + 3], R[:, k]) for k in ks])
        return ks, R[:, ks], 3 * len(names), B

    def basis(self, prep):
        return prep[3]

    def contribution(self, prep, x):
        return np.einsum("i,itc->tc", np.asarray(x, float), self.basis(prep))

    def shifts(self, case, x) -> dict:
        """keypoint -> (T, 3) world offset of the filmed keypoint from the model's (m)."""
        ks, R, _, _ = self.prepare(case)
        x = np.asarray(x, float).reshape(len(ks), 3)
        return {k: np.einsum("tij,j->ti", R[:, j], x[j]) for j, k in enumerate(self.keypoints)}

    def arm_load(self, case, x):
        """The load that moves the arm masses to the filmed posture."""
        from dataclasses import replace as _replace
        from ..types import Trajectory
        _, P = case.marker_poses()
        names = [n for n, _ in case.marker_frames()]
        xyz = np.array(case.markers.xyz_m, float, copy=True)
        for k, d in self.shifts(case, x).items():
            xyz[:, case.markers.names.index(k)] = P[:, names.index(k)] + d
        c2 = _replace(case, markers=Trajectory(case.markers.names, case.markers.time_s, xyz,
                                               case.markers.frame), _cache={})
        eff = ArmMotionEffect(seen_factor=0.0)
        return ModelledWrench("torso", case.time_s, -eff.wrench(eff.prepare(c2), [1.0]),
                              name="gap_arm_posture")
