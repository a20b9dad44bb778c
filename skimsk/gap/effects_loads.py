"""Built-in gap effects that act through external forces: air drag and lift (at the COM), snow
friction, force-plate gain / offset, the unmeasured inner ski, the force/video time offset, the
filter mismatch between forces and kinematics (Kristianslund et al. 2012, J Biomech 45:666) and
the gravity/slope tilt. Registered on import (see :mod:`skimsk.gap.effects`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from ..dynamics.loads import AirDrag, MeasuredForce, PlateForce, body_frame_id, world_wrench
from .effect_base import (Effect, NotApplicable, Param, _axis_bases, _horizontal_basis,
                          _is_measured, _measured, _quiet_wrenches, register_effect)


# ----------------------------------------------------------------------------- aerodynamics
@register_effect
class AirDragEffect(Effect):
    """Air drag F = -1/2 rho c_dA |v - w| (v - w) at the whole-body COM; ``wind_mps`` is the
    horizontal wind (world; its vertical component is 0). rho from the case."""

    name = "air_drag"

    def __init__(self, fit_wind: bool = True, max_wind_mps: float = 10.0,
                 still_air: bool = True):
        self.fit_wind, self.max_wind_mps, self.still_air = fit_wind, max_wind_mps, still_air
        self.params = (Param("cda_m2", 1, 0.0, 2.0, "m²"),) + (
            (Param("wind_mps", 2, -max_wind_mps, max_wind_mps, "m/s"),) if fit_wind else ())

    def instances(self, case):
        """Nested variants, compared by the cross-validation like any candidate: still air
        (c_dA only) and, with ``fit_wind``, c_dA + a horizontal wind (label ``air_drag[wind]``);
        the 2 wind parameters overfit coloured noise when there is no wind to find."""
        if not (self.fit_wind and self.still_air):
            return [self]
        still = AirDragEffect(fit_wind=False, max_wind_mps=self.max_wind_mps, still_air=False)
        wind = AirDragEffect(fit_wind=True, max_wind_mps=self.max_wind_mps, still_air=False)
        wind.label_suffix = "wind"
        return [still, wind]

    def prepare(self, case):
        _, vc = case.com()
        if np.median(np.linalg.norm(vc, axis=1)) < 1.0:
            raise NotApplicable("air_drag: the body does not move through the air (median COM "
                                "speed < 1 m/s, e.g. a treadmill)")
        self._E = _horizontal_basis(case.up)
        return case, vc, self._E

    def wind(self, prep, x):
        return (x[1:3] @ prep[2]) if self.fit_wind else np.zeros(3)

    def implausible(self, case, x):
        # c_dA of skiers: 0.15 m² (tuck) to ~0.8 m² (upright, wide; Meyer et al. 2012)
        if float(x[0]) > 1.2:
            return [f"c_dA = {float(x[0]):.2f} m² is more than any skier's drag area (<= ~0.8 m²)"]
        return []

    def force(self, prep, x):
        case, vc, _ = prep
        vr = vc - self.wind(prep, x)
        return -0.5 * case.air_density_kgpm3 * x[0] * np.linalg.norm(vr, axis=1)[:, None] * vr

    def contribution(self, prep, x):
        F = self.force(prep, x)
        return -np.concatenate([F, np.zeros_like(F)], axis=1)   # at com0: no moment

    def named(self, x):
        out = {"cda_m2": float(x[0])}
        if self.fit_wind and getattr(self, "_E", None) is not None:
            out["wind_mps"] = [float(u) for u in x[1:3] @ self._E]
        return out

    def apply(self, case, x, state):
        w = self.wind((case, None, _horizontal_basis(case.up)), x)
        drag = AirDrag(float(x[0]), case.air_density_kgpm3, tuple(w), name="gap_air_drag")
        return {**state, "loads": tuple(state["loads"]) + (drag,)}


@register_effect
class LiftEffect(Effect):
    """Aerodynamic lift 1/2 rho c_LA |v|² along the upward normal to the COM velocity."""

    name = "lift"
    params = (Param("cla_m2", 1, -2.0, 2.0, "m²"),)
    # lift areas of top alpine skiers in a wind tunnel, high to tuck postures, are ~0.08-0.2 m²
    # (Watanabe & Ohtsuki 1977, J Biomech 10:183: lift 4.9-114 N at 10-30 m/s); 0.3 m² leaves a
    # margin. A ski jumper in flight, the body shaped as a wing, makes 0.6-0.9 m² (Schmoelzer &
    # Mueller 2005): no alpine posture does.
    max_plausible_m2 = 0.3

    def implausible(self, case, x):
        if abs(float(x[0])) > self.max_plausible_m2:
            return [f"|c_L A| = {abs(float(x[0])):.2f} m² exceeds {self.max_plausible_m2} m², "
                    "more than any alpine skier's posture makes (0.08-0.2 m² measured)"]
        return []

    def prepare(self, case):
        _, vc = case.com()
        sp = np.linalg.norm(vc, axis=1)
        if np.median(sp) < 1.0:
            raise NotApplicable("lift: the body does not move through the air")
        vh = vc / np.maximum(sp, 1e-9)[:, None]
        n = case.up[None, :] - (vh @ case.up)[:, None] * vh
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-9)[:, None]
        F1 = 0.5 * case.air_density_kgpm3 * sp[:, None] ** 2 * n
        return np.concatenate([F1, np.zeros_like(F1)], axis=1)

    def contribution(self, prep, x):
        return -x[0] * prep


# ----------------------------------------------------------------------------- contact / loads
@register_effect
class SnowFrictionEffect(Effect):
    """Unmeasured snow friction -mu |F_n| v_t/|v_t| at each measured contact (F_n: force along
    the plate normal, or along "up" for ground-expressed forces; v_t: the contact point's
    velocity tangential to that normal). For measurement chains that report the normal force
    only (insoles, 1-D plates) or modelled contacts; a plate under the binding already measures
    the friction of the ski below it."""

    name = "snow_friction"
    params = (Param("mu", 1, 0.0, 0.5, "1"),)

    def prepare(self, case):
        loads = _measured(case)
        if not loads:
            raise NotApplicable("snow_friction: no measured contact load")
        if all(isinstance(ld, PlateForce) for ld in loads):
            raise NotApplicable("snow_friction: the contacts are measured by 6-axis plates under "
                                "the bindings, which measure the snow's friction on the ski too")
        pm = case.pin_model
        data = pm.createData()
        T = case.time_s.size
        total = np.zeros((T, 6))
        for ld in loads:
            W = _quiet_wrenches(case, ld)
            fid = body_frame_id(pm, ld.body)
            F = W[:, :3]
            for k in range(T):
                pin.forwardKinematics(pm, data, case.q[k], case.v[k])
                M = pin.updateFramePlacement(pm, data, fid)
                nu = pin.getFrameVelocity(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
                if isinstance(ld, PlateForce):
                    R = M.rotation @ ld.placement.rotation
                    n, p = R[:, 2], M.translation + M.rotation @ ld.placement.translation
                else:       # the point of the line of action nearest the body origin
                    n, f2 = case.up, max(F[k] @ F[k], 1e-9)
                    p0 = np.cross(F[k], W[k, 3:]) / f2
                    p = p0 + ((M.translation - p0) @ F[k]) / f2 * F[k]
                vp = nu.linear + np.cross(nu.angular, p - M.translation)
                vt = vp - (vp @ n) * n
                s = np.linalg.norm(vt)
                fn = abs(F[k] @ n)
                if s > 0.1 and fn > 1.0:
                    f = -fn * vt / s
                    total[k] += world_wrench(f[None], np.zeros((1, 3)), p[None])[0]
        return -case.wrench_channels(total)

    def contribution(self, prep, x):
        return x[0] * prep


class _PerLoad(Effect):
    """An effect on the measured loads: one instance per measured load, plus one shared by
    all when there are several."""

    which: tuple = ()

    def instances(self, case):
        loads = _measured(case)
        if not loads:
            return []
        out = []
        groups = [(ld.name, (ld,)) for ld in loads]
        if len(loads) > 1:
            groups.append(("all", tuple(loads)))
        for nm, group in groups:
            e = type(self)()
            e.which, e.label_suffix = group, nm
            out.append(e)
        return out

    def descriptors(self):
        return {"loads": [ld.name for ld in self.which]}


@register_effect
class PlateGainEffect(_PerLoad):
    """Force-plate gain per force axis of the load's own frame (plate frame, or ground for a
    ground-expressed GRF): measured = gain x true (gain 1 = none); moments are left as read.
    Nested variants per plate group: one gain per axis, and ``[..., scale]`` one gain for all
    three axes (an amplifier's gain or a wrong sensitivity; the lateral axes carry little force,
    so their own gains are poorly determined; the simpler variant wins within one standard
    error). ``gain`` is reported per axis in both."""

    name = "plate_gain"
    params = (Param("gain", 3, 0.7, 1.3, "1", 1.0),)
    max_plausible = 0.2      # a calibrated plate's gain is known to a few %; 20 % off is a fault
                             # one would see in its static check, not a gain to fit
    scale_only = False

    def instances(self, case):
        out = []
        for e in super().instances(case):
            s = PlateGainEffect()
            s.which, s.label_suffix, s.scale_only = e.which, e.label_suffix + ",scale", True
            s.params = (Param("gain", 1, 0.7, 1.3, "1", 1.0),)
            out += [e, s]
        return out

    def _per_axis(self, x):
        x = np.asarray(x, float)
        return np.repeat(x, 3) if self.scale_only else x

    def named(self, x):
        out = dict(self.descriptors())
        out["gain"] = [float(g) for g in self._per_axis(x)]
        return out

    def implausible(self, case, x):
        g = self._per_axis(x)
        dev = np.abs(g - 1.0)
        if np.any(dev > self.max_plausible):
            return [f"a plate gain {float(g[np.argmax(dev)]):.2f} is more than "
                    f"{100 * self.max_plausible:.0f} % off a calibrated plate's"]
        return []

    def prepare(self, case):
        B = sum(_axis_bases(case, ld)[0] for ld in self.which)
        return np.stack([case.wrench_channels(b) for b in B])       # (3, T, 6)

    def contribution(self, prep, x):
        # true = measured / gain: the external load changes by (1/gain - 1) B, the residual by
        # minus that
        c = 1.0 - 1.0 / self._per_axis(x)
        return np.einsum("i,itc->tc", c, prep)

    def apply(self, case, x, state):
        s = 1.0 / self._per_axis(x)
        names = {ld.name for ld in self.which}
        return {**state, "loads": tuple(replace(ld, force_N=ld.force_N * s)
                                        if ld.name in names else ld for ld in state["loads"])}


@register_effect
class PlateOffsetEffect(_PerLoad):
    """Force-plate offset per force axis of the load's own frame: it reads true + offset."""

    name = "plate_offset"
    params = (Param("offset_N", 3, -200.0, 200.0, "N"),)

    def prepare(self, case):
        U = sum(_axis_bases(case, ld)[1] for ld in self.which)
        return np.stack([case.wrench_channels(u) for u in U])

    def contribution(self, prep, x):
        return np.einsum("i,itc->tc", np.asarray(x, float), prep)

    def apply(self, case, x, state):
        names = {ld.name for ld in self.which}
        return {**state, "loads": tuple(replace(ld, force_N=ld.force_N - np.asarray(x, float))
                                        if ld.name in names else ld for ld in state["loads"])}


def _single_plate_and_other_body(case):
    """(the case's one plate, the mirrored body it is not on); NotApplicable otherwise."""
    plates = [ld for ld in case.loads if isinstance(ld, PlateForce)]
    if len(plates) != 1:
        raise NotApplicable(f"inner_ski_share: needs exactly one plate, the case has {len(plates)}")
    ld = plates[0]
    b = ld.body
    other = b[:-2] + ("_l" if b.endswith("_r") else "_r") if b.endswith(("_r", "_l")) else None
    pm = case.pin_model
    if other is None or not pm.existFrame(other):
        raise NotApplicable(f"inner_ski_share: no mirrored body of {b!r}")
    return ld, other


def needed_force(case) -> np.ndarray:
    """(T, 3) N, world: the external force the motion needs, m (a_com - g), from the processed
    kinematics alone (Newton's law for the whole body; the plates are not used)."""
    return case.mass_kg * (case.com_acceleration() - case.gravity_mps2[None, :])


def turn_phase(case) -> np.ndarray:
    """(T,) signed horizontal curvature of the COM path, kappa = (a_com . n) / |v_h|^2 (n the
    horizontal normal to the heading, up x v_h), over its largest magnitude in the trial: +-1 at
    the sharpest point of a turn, 0 at an edge change."""
    if "turn_phase" not in case._cache:
        _, vc = case.com()
        up = case.up
        vh = vc - (vc @ up)[:, None] * up
        sp2 = np.maximum(np.sum(vh * vh, axis=1), 1e-6)
        n = np.cross(up[None, :], vh) / np.sqrt(sp2)[:, None]
        alat = np.sum(needed_force(case) * n, axis=1) / case.mass_kg   # g has no lateral part
        kap = alat / sp2
        inside = _window_span(case)
        m = float(np.max(np.abs(kap[inside]))) if inside.any() else float(np.max(np.abs(kap)))
        case._cache["turn_phase"] = kap / m if m > 0 else kap
    return case._cache["turn_phase"]


def _window_span(case) -> np.ndarray:
    """(T,) bool: the frames between the first window's start and the last window's end (the
    trial's ends outside the windows are not fitted)."""
    if not case.windows:
        return np.ones(case.time_s.size, bool)
    t0 = min(w[1] for w in case.windows)
    t1 = max(w[2] for w in case.windows)
    return (case.time_s >= t0 - 1e-9) & (case.time_s <= t1 + 1e-9)


def _bspline_basis(s, n_basis):
    """(n_basis, T) cubic B-splines on s in [0, 1] with uniform interior knots (sum to 1)."""
    from scipy.interpolate import BSpline
    k = 3
    inner = np.linspace(0.0, 1.0, n_basis - k + 1)
    t = np.concatenate([[0.0] * k, inner, [1.0] * k])
    return np.asarray(BSpline.design_matrix(np.clip(s, 0.0, 1.0), t, k).toarray()).T


# a ski's running surface (snow contact) is about 88 % of its length (tip and tail rise;
# models/skier/equipment.toml: 1.62 of 1.85 m) and its half width 34 mm at the waist, 55 mm at
# the tip: the centre of pressure lies within +-HALF_WIDTH_M of the ski's centre line
RUNNING_FRACTION = 0.88
HALF_WIDTH_M = 0.04
DEFAULT_HALF_RUN_M = 0.8      # a ski body without tip/tail frames: +-0.8 m about its origin


@dataclass(frozen=True)
class SkiGeometry:
    """The unmeasured ski along the trial (world): ``origin`` (T, 3) of its body frame (the
    skier model's ski frame: mid-length on the base, x toward the tip, z normal to the base),
    ``axes`` (T, 3, 3) its rotation, ``x_range_m`` (tail, tip) of its running surface along x,
    ``body`` its name."""

    origin: np.ndarray
    axes: np.ndarray
    x_range_m: tuple
    body: str


def ski_geometry(case, body: str) -> SkiGeometry:
    """The pose of ski body ``body`` from the case's kinematics (IK) and its running surface:
    the middle :data:`RUNNING_FRACTION` of the segment between its ``ski_tip_<s>`` and
    ``ski_tail_<s>`` frames when the model has them (on that body), else +-0.8 m about the
    body origin."""
    from ..dynamics.loads import frame_placements
    pm = case.pin_model
    fid = body_frame_id(pm, body)
    R, o = frame_placements(pm, fid, case.q)
    side = body[body.rindex("_"):] if "_" in body else ""
    ends = []
    for nm in ("ski_tail" + side, "ski_tip" + side):
        if side and pm.existFrame(nm) and pm.frames[pm.getFrameId(nm)].parentJoint == \
                pm.frames[fid].parentJoint:
            X = pm.frames[fid].placement.actInv(pm.frames[pm.getFrameId(nm)].placement)
            ends.append(float(X.translation[0]))
    if len(ends) == 2 and ends[1] > ends[0]:
        mid, half = 0.5 * (ends[0] + ends[1]), 0.5 * RUNNING_FRACTION * (ends[1] - ends[0])
        xr = (mid - half, mid + half)
    else:
        xr = (-DEFAULT_HALF_RUN_M, DEFAULT_HALF_RUN_M)
    return SkiGeometry(o, R, xr, body)


@register_effect
class InnerSkiShareEffect(Effect):
    """The unmeasured ski (one plate, on the other ski): the snow's force on that ski, F_u =
    w(t) F_need, F_need = m (a_com - g) the external force the motion needs (kinematics alone),
    w(t) the unmeasured ski's share of it (a smooth time course, below), acting at its centre of
    pressure on its running surface, p(t) = o(t) + x(t) e_x(t) + y(t) e_y(t) in the ski's own
    frame from IK (o mid-length on the base, e_x toward the tip, e_y across; :func:`ski_geometry`).
    No couple.

    Identified by its geometry, the moment about the COM it must make from where that ski is:
    the centre of pressure (x, y) is not a parameter but, at every frame, the point of the ski's
    running surface whose moment (p - com) x F_u comes nearest (least squares) to the moment the
    measured loads leave, M_res (the stage's residual moment about the COM): x, y solve
    [a_x a_y] (x, y) = M_res - (o - com) x F_u with a_x = e_x x F_u, a_y = e_y x F_u, held on the
    surface (|y| <= :data:`HALF_WIDTH_M`, x within the middle :data:`RUNNING_FRACTION` between
    the ski's tail and tip) - as a plate's centre of pressure follows from its moment. A skier
    shifts fore and aft on a ski freely, so the pitch balance sets x; a ski's force acts between
    its edges, so |y| x |F_u| bounds the roll moment it can make, and the moment along F_u
    (a free moment) it cannot make at all: what the ski cannot do is left to the other effects.
    A force effect at the COM (lift, drag, a gravity tilt) needs a moment about the COM from the
    ski's position that only its part along a_x, a_y can give; one at the measured ski (a plate
    offset or gain) or at a segment likewise. Nonlinear in w (through the bounds of the surface),
    fitted by Gauss-Newton from the closed-form least-squares share on the force channels.

    Share variants (nested, compared by the cross-validation; the simplest within one standard
    error wins): a constant share ``w = w0``; ``[turn]``: a share that follows the turn, w = w0
    + w1 lambda + w2 lambda |lambda| with lambda the COM path's signed curvature over its
    largest (:func:`turn_phase`; real inner skis carry about half the load at the edge change
    and a tenth at the apex); ``[spline]``: a free smooth time course, w(t) a cubic B-spline
    with (windows - 1) uniform intervals over the windows (no turn assumed). Reported:
    ``share`` = the inner ski's share at the sharpest point of the trial's turn (min(w, 1 - w)
    there), the share range and the centre of pressure's ranges on the ski (outputs)."""

    name = "inner_ski_share"
    separate_by = "a second plate under the inner ski"     # what tells its span's effects apart
    absorbs = True                 # its free share course takes up other force effects:
                                   # the attribution screens the others jointly with it
    lateral_m = HALF_WIDTH_M        # m: the centre of pressure within this of the centre line
    max_plausible_excess = 0.1     # a ski cannot pull: w below -0.1 or above 1.1 is not a ski
    max_off_surface = 0.25         # more loaded frames than this whose moment needs a centre of
                                   # pressure beyond the tip or tail: the moment is no ski's

    def __init__(self, variant: str = "constant"):
        self.variant = variant
        self.label_suffix = "" if variant == "constant" else variant
        if variant == "constant":
            w = Param("unmeasured_share", 1, -0.5, 1.5, "1")
        elif variant == "turn":
            w = Param("w", 3, -2.0, 2.0, "1")
        elif variant == "spline":
            w = Param("w", 6, -1.0, 2.0, "1")
        else:
            raise ValueError(f"inner_ski_share: unknown variant {variant!r}")
        self.params = (w,)
        self._prep = None

    def instances(self, case):
        if self.variant != "constant":
            return [self]
        return [self, InnerSkiShareEffect("turn"), InnerSkiShareEffect("spline")]

    def descriptors(self):
        return {"variant": self.variant}

    def _phi(self, case):
        """(P, T) the share's basis functions."""
        T = case.time_s.size
        if self.variant == "constant":
            return np.ones((1, T))
        if self.variant == "turn":
            lam = turn_phase(case)
            return np.stack([np.ones(T), lam, lam * np.abs(lam)])
        t = case.time_s
        inside = _window_span(case)
        t0, t1 = (float(t[inside][0]), float(t[inside][-1])) if inside.any() else (t[0], t[-1])
        dur = max(t1 - t0, 1e-9)
        # knots no closer than the windows: every B-spline spans more than one window, so a
        # held-out window is predicted from the splines it shares with its neighbours
        n = int(np.clip(min(len(case.windows) + 2, round(dur / 0.3) + 3), 4, 9))
        self.params = (Param("w", n, -1.0, 2.0, "1"),)
        return _bspline_basis((t - t0) / dur, n)

    def prepare(self, case):
        _, other = _single_plate_and_other_body(case)
        ski = "ski" + other[other.rindex("_"):]       # a plate or binding frame: its ski's
        geo = ski_geometry(case, ski if case.pin_model.existFrame(ski) else other)
        com0, _ = case.com()
        phi = self._phi(case)
        lam = np.where(_window_span(case), np.abs(turn_phase(case)), -1.0)
        prep = dict(phi=phi, Fn=needed_force(case), o=geo.origin, r0=geo.origin - com0,
                    ex=geo.axes[:, :, 0], ey=geo.axes[:, :, 1],
                    Mres=np.asarray(case.dynamic().values[:, 3:], float), xr=geo.x_range_m,
                    f_min=0.02 * case.body_weight_N, body=geo.body, apex=int(np.argmax(lam)),
                    inside=_window_span(case), bw=case.body_weight_N)
        self._prep = prep
        return prep

    def loads(self, prep, x):
        """The unmeasured ski at parameters x: (F (T, 3) N world, p (T, 3) m world point, (x, y)
        (T, 2) m centre of pressure in the ski frame, off (T, 2) bool: the moment needed a point
        beyond the tip or tail / beyond the edges (held at the running surface's border), M
        (T, 3) N·m its moment about com0)."""
        x = np.asarray(x, float)
        n = prep["phi"].shape[0]
        F = (x[:n] @ prep["phi"])[:, None] * prep["Fn"]
        ex, ey = prep["ex"], prep["ey"]
        M0 = np.cross(prep["r0"], F)
        ax, ay = np.cross(ex, F), np.cross(ey, F)
        d = prep["Mres"] - M0
        gxx, gyy, gxy = (np.sum(ax * ax, 1), np.sum(ay * ay, 1), np.sum(ax * ay, 1))
        bx, by = np.sum(ax * d, 1), np.sum(ay * d, 1)
        ok = np.sum(F * F, 1) > prep["f_min"] ** 2
        det = np.where(ok, gxx * gyy - gxy ** 2, 1.0)
        det = np.where(np.abs(det) > 1e-12, det, 1.0)
        xs = np.where(ok, (gyy * bx - gxy * by) / det, 0.0)
        ys = np.where(ok, (gxx * by - gxy * bx) / det, 0.0)
        lo, hi = prep["xr"]
        # the nearest point of the surface (a box): clip y, x given y, then y given x
        hw = self.lateral_m
        yc = np.clip(ys, -hw, hw)
        safe = lambda g: np.where(ok & (g > 0), g, 1.0)     # noqa: E731
        xc = np.where(yc != ys, (bx - gxy * yc) / safe(gxx), xs)
        xc2 = np.clip(np.where(ok, xc, 0.5 * (lo + hi)), lo, hi)
        yc = np.where(xc2 != xc, np.clip((by - gxy * xc2) / safe(gyy), -hw, hw), yc)
        off = np.stack([ok & (xc != xc2), ok & (ys != yc) & (hw > 0)], 1)
        M = M0 + xc2[:, None] * ax + yc[:, None] * ay
        p = prep["o"] + xc2[:, None] * ex + yc[:, None] * ey
        return F, p, np.stack([xc2, yc], 1), off, M

    def contribution(self, prep, x):
        F, _, _, _, M = self.loads(prep, x)
        return -np.concatenate([F, M], axis=1)

    def in_span(self, prep, x, D, weight) -> np.ndarray:
        """(K,) for each of K other effects' contributions D (K, T, 6) the fraction of its
        weighted signature (``weight`` (T, 6): the fit's frame weights x the channels' scale)
        that this ski takes up at x: its centre of pressure the moment components along
        a_x = e_x x F_u, a_y = e_y x F_u (frames where it lies on the surface), its share course
        the rest within the span of the share's derivatives (finite differences). An effect
        whose fraction is near 1 cannot be told from a change of the unmeasured ski's load."""
        x = np.asarray(x, float)
        F, _, _, off, _ = self.loads(prep, x)
        ok = np.sum(F * F, 1) > prep["f_min"] ** 2
        free = ok[:, None] & ~off & np.array([True, self.lateral_m > 0])
        A = np.stack([np.cross(prep["ex"], F), np.cross(prep["ey"], F)], 2)      # (T, 3, 2)
        A = np.where(free[:, None, :], A, 0.0)
        Pm = A @ np.linalg.pinv(A)          # (T, 3, 3): the moments the free COP components make

        def visible(X):                      # (..., T, 6) without the moment the COP takes
            Mv = X[..., 3:] - np.einsum("tij,...tj->...ti", Pm, X[..., 3:])
            return np.concatenate([X[..., :3], Mv], -1)
        lo, hi = self.bounds()
        h = 1e-4 * np.maximum(hi - lo, 1e-9)
        J = np.stack([(self.contribution(prep, x + h[i] * np.eye(x.size)[i])
                       - self.contribution(prep, x - h[i] * np.eye(x.size)[i])) / (2 * h[i])
                      for i in range(x.size)])
        Jw = (weight * visible(J)).reshape(x.size, -1)
        B = np.linalg.qr(Jw.T)[0]                                            # (N, n)
        Sv = (weight * visible(np.asarray(D, float))).reshape(len(D), -1)
        S = (weight * np.asarray(D, float)).reshape(len(D), -1)
        left = Sv - (Sv @ B) @ B.T
        tot = np.sum(S * S, 1)
        return np.where(tot > 0, 1.0 - np.sum(left * left, 1) / np.where(tot > 0, tot, 1.0), 0.0)

    def fit_start(self, prep, P, Y, sw):
        """The share's coefficients by closed-form least squares on the force channels (the
        force is linear in them)."""
        phi, Fn = prep["phi"], prep["Fn"]
        n = phi.shape[0]
        B = (sw[None, :, :3] * P.scale[None, None, :3]) * (phi[:, :, None] * Fn[None])
        return np.linalg.lstsq(B.reshape(n, -1).T, (sw[:, :3] * Y[:, :3]).ravel(),
                               rcond=None)[0]

    def share_course(self, x) -> np.ndarray:
        """(T,) the unmeasured ski's share w(t) at parameters x (after :meth:`prepare`)."""
        phi = self._prep["phi"]
        return np.asarray(x, float)[:phi.shape[0]] @ phi

    def _loaded(self, F):
        return self._prep["inside"] & (np.linalg.norm(F, axis=1) > 0.1 * self._prep["bw"])

    def implausible(self, case, x):
        if self._prep is None:
            return []
        out = []
        w = self.share_course(x)[self._prep["inside"]]
        e = self.max_plausible_excess
        if w.min() < -e or w.max() > 1 + e:
            out.append(f"the unmeasured ski's share would range {w.min():.2f}..{w.max():.2f} "
                       "(a ski carries 0..1 of the load; it cannot pull)")
        F, _, _, off, _ = self.loads(self._prep, x)
        loaded = self._loaded(F)
        if loaded.any():
            # beyond the tip or tail: no ski makes that pitch moment (a roll moment beyond the
            # edges' is left to the other effects: what the ski cannot do)
            frac = float(np.mean(off[loaded, 0]))
            if frac > self.max_off_surface:
                out.append(f"the moment left to the unmeasured ski needs a centre of pressure "
                           f"beyond its tip or tail on {100 * frac:.0f} % of the loaded "
                           "frames: no ski makes it")
        return out

    def named(self, x):
        out = super().named(x)
        if self._prep is not None:
            ins = self._prep["inside"]
            w = self.share_course(x)
            wa = float(w[self._prep["apex"]])
            out["share"] = min(wa, 1.0 - wa)
            out["unmeasured_share_range"] = [float(w[ins].min()), float(w[ins].max())]
            F, _, cop, off, _ = self.loads(self._prep, x)
            loaded = self._loaded(F)
            if loaded.any():
                out["cop_fore_aft_range_m"] = [float(cop[loaded, 0].min()),
                                               float(cop[loaded, 0].max())]
                out["cop_lateral_range_m"] = [float(cop[loaded, 1].min()),
                                              float(cop[loaded, 1].max())]
                out["cop_beyond_ends_fraction"] = float(np.mean(off[loaded, 0]))
                out["cop_at_edge_fraction"] = float(np.mean(off[loaded, 1]))
        return out

    def apply(self, case, x, state):
        prep = self.prepare(case)
        F, p, _, _, _ = self.loads(prep, x)
        ld = MeasuredForce(prep["body"], case.time_s, F, point_m=p, torque_Nm=None,
                           name="gap_unmeasured_ski")
        return {**state, "loads": tuple(state["loads"]) + (ld,)}


@register_effect
class TimeOffsetEffect(Effect):
    """Force/video time offset (positive = forces lag video): the force sample at t + dt belongs
    to video time t. Fitted by a search over a grid of dt (step ``step_s``)."""

    name = "time_offset"
    refine = False      # whole force samples only: interpolating between samples would smooth

    def __init__(self, max_s: float = 0.08, step_s: float | None = None):
        self.max_s, self.step_s = max_s, step_s
        self.params = (Param("dt_s", 1, -max_s, max_s, "s"),)
        self.grid = None

    def prepare(self, case):
        loads = _measured(case)
        if not loads:
            raise NotApplicable("time_offset: no measured force")
        step = self.step_s or min(float(np.median(np.diff(ld.time_s))) for ld in loads)
        n = int(np.floor(self.max_s / step + 1e-9))
        self.grid = np.round(np.arange(-n, n + 1) * step, 12)
        base = case.load_wrenches(loads)
        rows = []
        for dt in self.grid:
            W = np.zeros_like(base)
            for ld in loads:
                te = np.clip(case.time_s + dt, ld.time_s[0], ld.time_s[-1])
                W += _quiet_wrenches(case, ld, te)
            rows.append(-case.wrench_channels(W - base))
        return np.stack(rows)                    # (G, T, 6)

    def contribution(self, prep, x):
        return _interp_rows(self.grid, prep, float(x[0]))

    def grid_table(self, prep):
        """(G, T, C) contributions at the grid values (the prep is that table)."""
        return prep

    def apply(self, case, x, state):
        dt = float(x[0])
        t0, t1 = float(case.time_s[0]), float(case.time_s[-1])
        return {**state, "loads": tuple(_shifted_load(ld, dt, t0, t1)
                                        if _is_measured(ld) else ld
                                        for ld in state["loads"])}


def _shifted_load(ld, dt, t0, t1):
    """``ld`` on the video clock (time - dt), its end samples held out to [t0, t1] where the
    shift uncovers the motion (as :meth:`TimeOffsetEffect.prepare` clips its sample times)."""
    t = np.asarray(ld.time_s, float) - dt
    arrays = {f: getattr(ld, f) for f in ("force_N", "moment_Nm", "point_m", "torque_Nm")
              if getattr(ld, f, None) is not None and np.ndim(getattr(ld, f)) == 2
              and np.shape(getattr(ld, f))[0] == t.size}
    step = float(np.median(np.diff(t)))
    pre = np.arange(t[0] - step, t0 - step - 1e-12, -step)[::-1] if t[0] > t0 + 1e-12 else []
    post = np.arange(t[-1] + step, t1 + step + 1e-12, step) if t[-1] < t1 - 1e-12 else []
    n0, n1 = len(pre), len(post)
    new = {f: np.concatenate([np.repeat(a[:1], n0, 0), a, np.repeat(a[-1:], n1, 0)])
           for f, a in arrays.items()}
    return replace(ld, time_s=np.concatenate([pre, t, post]), **new)


def _interp_rows(grid, rows, x):
    """Linear interpolation of grid-tabulated contributions."""
    j = int(np.clip(np.searchsorted(grid, x) - 1, 0, grid.size - 2))
    w = (x - grid[j]) / (grid[j + 1] - grid[j])
    w = min(max(w, 0.0), 1.0)
    return (1 - w) * rows[j] + w * rows[j + 1]


def _lowpass_padded(X, rate_hz, cutoff_hz):
    """Zero-lag 4th-order Butterworth (Winter 2009) of X (T, C) after OpenSim's odd-reflection
    padding of half the length at each end (no end transients on ramps)."""
    from ..dynamics.kinfilter import butterworth_zero_lag, opensim_pad
    n = X.shape[0] // 2
    return butterworth_zero_lag(opensim_pad(X, n), rate_hz, cutoff_hz)[n:n + X.shape[0]]


@register_effect
class FilterMismatchEffect(Effect):
    """Filter mismatch between forces and kinematics (Kristianslund et al. 2012): one side was
    low-passed at ``cutoff_hz`` and the other not. Instances: ``[forces]`` - the forces should
    be low-passed too (applies when the kinematics were filtered); ``[kinematics]`` - the forces
    were low-passed (e.g. by the amplifier) and the kinematics should be too: the external
    wrench the motion needs (residual + applied, the whole body's Newton-Euler equations) is
    low-passed at each cut-off of the grid (zero-lag 4th-order Butterworth, Winter 2009, after
    OpenSim's padding), as the plates' signal was; linear in the wrench, so no inverse dynamics
    is re-run and the coordinates' nonlinearity (centripetal terms) does not enter. Fitted on a log grid; the top of the grid (``max_hz``) means no extra
    filtering."""

    name = "filter_mismatch"

    min_plausible_hz = 0.5     # a plate low-passed below this removes the turn itself (a turn
                               # cycle is 0.3-0.5 Hz): no amplifier setting, not an artefact

    def __init__(self, min_hz: float = 0.4, max_hz: float = 100.0, n: int = 60,
                 side: str | None = None):
        self.min_hz, self.max_hz, self.n_grid, self.side = min_hz, max_hz, n, side
        self.label_suffix = side or ""
        self.params = (Param("cutoff_hz", 1, min_hz, max_hz, "Hz", max_hz),)
        self.grid = np.geomspace(min_hz, max_hz, n)

    def instances(self, case):
        if not _measured(case):
            return []
        sides = [self.side] if self.side else ["forces", "kinematics"]
        out = []
        for sd in sides:
            if sd == "forces" and (case.cutoff_hz is None or case.cutoff_hz < 0):
                continue          # no filter on the kinematics to mismatch
            if sd == "forces" and case.processing == "extrapolated":
                continue          # a trial folder's chain low-passes the plates with the
                                  # coordinates (same cut-off, same padding): nothing to add
            out.append(FilterMismatchEffect(self.min_hz, self.max_hz, self.n_grid, sd))
        return out

    def descriptors(self):
        return {"side": self.side}

    def implausible(self, case, x):
        fc = float(x[0])
        if fc >= self.grid[-1] * (1 - 1e-9):
            return []
        if self.side == "kinematics":
            # the claim: the plates were low-passed at fc (an amplifier setting) and the
            # kinematics should be too; any setting down to the turn's own frequency is possible
            if fc < self.min_plausible_hz:
                return [f"a {fc:.2g} Hz low-pass of the plates is below "
                        f"{self.min_plausible_hz} Hz: it would remove the turn itself"]
            return []
        floor = max(1.0, 0.5 * case.cutoff_hz) if case.cutoff_hz else 1.0
        if fc < floor:
            return [f"a {fc:.2g} Hz low-pass of the {self.side} is below {floor:.2g} Hz (half the "
                    "kinematics' cut-off): it would remove the motion itself, not an artefact"]
        if fc < 1.15 * floor:     # the lowest cut-off searched (rows below are not computed)
            return [f"cutoff_hz = {fc:.3g} Hz at the lowest cut-off searched for the {self.side} "
                    f"({floor:.2g} Hz, half the kinematics' cut-off): a bound of the search"]
        return []

    def _method(self, case):
        return case.processing if case.processing in ("opensim", "extrapolated") else "butterworth"

    def prepare(self, case):
        loads = _measured(case)
        if not loads or self.side not in ("forces", "kinematics"):
            raise NotApplicable("filter_mismatch: no measured force (or no side chosen)")
        rows = []
        # with a common cut-off fc0 already applied to both sides, an extra low-pass above
        # 4 fc0 changes the residual by less than the noise, and one of the forces below fc0 / 2
        # is implausible (:meth:`implausible`): those grid rows are left at "no change", not
        # computed. The plates' own low-pass (side "kinematics") may lie anywhere below 4 fc0.
        fc0 = case.cutoff_hz if case.cutoff_hz and case.cutoff_hz > 0 else None
        lo_ok = 0.5 * fc0 if (fc0 is not None and self.side == "forces") else 0.0
        skip = (lambda fc: fc0 is not None and not (lo_ok <= fc <= 4.0 * fc0))  # noqa: E731
        if self.side == "forces":
            base = case.load_wrenches(loads)
            rate = min((ld.time_s.size - 1) / (ld.time_s[-1] - ld.time_s[0]) for ld in loads)
            for fc in self.grid:
                if fc >= 0.49 * rate or skip(fc):
                    rows.append(np.zeros((case.time_s.size, 6)))
                    continue
                W = case.load_wrenches([ld.lowpass(fc, self._method(case)) for ld in loads])
                rows.append(-case.wrench_channels(W - base))
        else:   # the wrench the motion needs, low-passed as the plates were
            N = self.needed_wrench(case)
            rate = 1.0 / float(np.median(np.diff(case.time_s)))
            for fc in self.grid:
                if fc >= 0.45 * rate or skip(fc):
                    rows.append(np.zeros_like(N))
                    continue
                rows.append(_lowpass_padded(N, rate, fc) - N)
        rows[-1] = np.zeros_like(rows[-1])       # top of the grid = unchanged
        return np.stack(rows)

    @staticmethod
    def needed_wrench(case) -> np.ndarray:
        """(T, 6) channels of the external wrench the motion needs (force, moment about com0):
        residual + the applied loads (Newton-Euler of the whole body from the kinematics)."""
        return case.dynamic().values + case.wrench_channels(case.load_wrenches())

    grid_axis = "log"     # the contribution is interpolated linearly in log(cutoff_hz)

    def contribution(self, prep, x):
        return _interp_rows(np.log(self.grid), prep, math.log(float(x[0])))

    def grid_table(self, prep):
        """(G, T, C) contributions at the grid values (the prep is that table)."""
        return prep

    def apply(self, case, x, state):
        fc = float(x[0])
        if fc >= self.grid[-1] * (1 - 1e-9):
            return state
        if self.side == "kinematics":
            # the needed wrench low-passed: an external wrench N - LP(N) at com0 takes the
            # part of the needed wrench the plates' filter removed off the residual
            N = self.needed_wrench(case)
            rate = 1.0 / float(np.median(np.diff(case.time_s)))
            D = N - _lowpass_padded(N, rate, fc)
            com0, _ = case.com()
            pm = case.pin_model
            root = next(f.name for f in pm.frames if f.type == pin.FrameType.BODY
                        and f.parentJoint == 1)
            ld = MeasuredForce(root, case.time_s, D[:, :3], point_m=com0, torque_Nm=D[:, 3:],
                               name="gap_filter_mismatch")
            return {**state, "loads": tuple(state["loads"]) + (ld,)}
        return {**state, "loads": tuple(ld.lowpass(fc, self._method(case))
                                        if _is_measured(ld) else ld
                                        for ld in state["loads"])}


@register_effect
class GravityTiltEffect(Effect):
    """Slope/gravity tilt: gravity rotated by tilt_rad about the two horizontal world axes
    (x then y in the Z-up trial frame)."""

    name = "gravity_tilt"
    params = (Param("tilt_rad", 2, -0.1, 0.1, "rad"),)
    # a trial folder's frame is the surveyed geodetic frame of the course, Z vertical
    # (conventions.md, trial frame): its vertical is known to seconds of arc (a levelled total
    # station; the deflection of the vertical is below 0.02° even in mountains). 1° is generous:
    # a larger fitted tilt is no survey error but another effect in disguise (issue 13 item 7:
    # "a 2.6° gravity tilt on a surveyed site"). Elsewhere (a lab or a setup without a survey)
    # only the search bound, 0.1 rad per axis.
    surveyed_max_rad = math.radians(1.0)

    def implausible(self, case, x):
        tilt = float(np.hypot(*np.asarray(x, float)))
        if getattr(case, "site_surveyed", False) and tilt > self.surveyed_max_rad:
            return [f"gravity tilted by {math.degrees(tilt):.2f}° in a surveyed trial frame "
                    f"(its vertical is known to better than "
                    f"{math.degrees(self.surveyed_max_rad):.0f}°)"]
        return []

    def prepare(self, case):
        return case, _horizontal_basis(case.up)

    def gravity(self, prep, x):
        case, E = prep
        g = case.gravity_mps2
        R = pin.exp3(E[1] * x[1]) @ pin.exp3(E[0] * x[0])
        return R @ g

    def contribution(self, prep, x):
        case, _ = prep
        dg = self.gravity(prep, x) - case.gravity_mps2
        out = np.zeros((case.time_s.size, 6))
        out[:, :3] = -case.mass_kg * dg
        return out

    def apply(self, case, x, state):
        return {**state, "gravity": self.gravity((case, _horizontal_basis(case.up)), x)}
