"""The registry of candidate unmodelled effects of the gap diagnosis.

Each effect is a small object with named parameters (:class:`Param`: size, bounds, SI unit, the
value meaning "no effect") whose contribution is computed *through the model*: the change of a
stage's residual channels (:class:`skimsk.gap.case.StageResidual`, SI) when the effect is added
to the modelled dynamics at parameters ``x``:

    residual_after = residual_before + contribution(prep, x)

Kinds: a spatial force on a body (air drag, lift, snow friction, the unmeasured inner ski), a
change of inertial parameters (segment mass/COM, unmodelled arm posture: linear in the inertial
parameters through Pinocchio's joint-torque regressor, ``computeJointTorqueRegressor``, Atkeson
et al. 1986, restricted to the root rows = the residual), a time shift or filtering of the
forces (Kristianslund et al. 2012, J Biomech 45:666), a plate calibration error, a gravity tilt,
a body-fixed keypoint offset (kinematic stage). The built-in effects live in
:mod:`.effects_loads` (forces, clocks, filters, gravity) and :mod:`.effects_body` (inertial
parameters, keypoints) and register on import; names and parameter names are stable (issue 9).

Adding your own effect::

    from .effects import Effect, Param, register_effect

    @register_effect
    class ConstantPush(Effect):
        name = "constant_push"
        params = (Param("force_N", 3, -50.0, 50.0, "N", 0.0),)
        def contribution(self, prep, x):      # prep = self.prepare(case)
            case = prep
            W = np.zeros((case.time_s.size, 6)); W[:, :3] = x       # at the world origin
            return -case.wrench_channels(W)   # an external force lowers the residual

``prepare(case)`` returns anything ``contribution`` needs (default: the case); raise
:class:`NotApplicable` when the effect does not apply to this case; ``instances(case)`` may
expand one effect into several (one per body, per keypoint, per plate); ``apply(case, x)``
(optional) returns ``dict(model=..., loads=..., gravity=...)`` to re-run inverse dynamics with
the effect added (the "real pipeline" check of the fitted values). An effect with a free course
that can take up other effects' signatures (the unmeasured ski) sets ``absorbs = True`` (the
others are then screened fitted jointly with it) and may give ``in_span(prep, x, D, weight)``:
the fraction of each other contribution in D (K, T, C) that it takes up at x (those near 1 are
named as its confounded group, with its ``separate_by``).
"""
from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..dynamics.loads import MeasuredForce, PlateForce, body_frame_id


class NotApplicable(Exception):
    """The effect does not apply to this case (the message says why)."""


@dataclass(frozen=True)
class Param:
    """A named parameter: ``size`` values within [lower, upper] (``unit``, SI); ``null`` is the
    value that means "no effect"."""

    name: str
    size: int
    lower: float
    upper: float
    unit: str
    null: float = 0.0


class Effect:
    """Base class. Subclasses set ``name``, ``params``, ``stage`` and implement ``contribution``."""

    name: ClassVar[str] = ""
    stage: ClassVar[str] = "dynamic"
    # what the effect is about: "body" (the body model: inertial parameters, arm posture),
    # "load" (instruments, site, air, clocks), "keypoint" (the video's keypoint definitions)
    kind: ClassVar[str] = "load"
    params: tuple[Param, ...] = ()
    grid: np.ndarray | None = None      # (G,) values of a 1-parameter effect fitted by search
    # "linear" / "log": the contribution is interpolated linearly between the rows of
    # ``grid_table`` in x / in log x, so that the fit refines the grid optimum in closed form
    grid_axis: ClassVar[str | None] = None

    label_suffix: str = ""

    @property
    def label(self) -> str:
        return self.name + (f"[{self.label_suffix}]" if self.label_suffix else "")

    @property
    def n(self) -> int:
        return int(sum(p.size for p in self.params))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate([[p.lower] * p.size for p in self.params]) if self.params else np.zeros(0)
        hi = np.concatenate([[p.upper] * p.size for p in self.params]) if self.params else np.zeros(0)
        return lo.astype(float), hi.astype(float)

    def null(self) -> np.ndarray:
        return np.concatenate([[p.null] * p.size for p in self.params]).astype(float)

    def instances(self, case) -> list["Effect"]:
        return [self]

    def prepare(self, case):
        return case

    def contribution(self, prep, x) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def basis(self, prep):
        """(P, T, C) when the contribution is linear in x (contribution = sum_i x_i B_i), which
        allows a direct bounded linear least-squares fit; None otherwise."""
        return None

    def named(self, x) -> dict:
        """Parameters by name (lists for vectors), plus fixed descriptors (body, keypoint)."""
        out, i = dict(self.descriptors()), 0
        for p in self.params:
            v = np.asarray(x[i:i + p.size], float)
            out[p.name] = float(v[0]) if p.size == 1 else [float(u) for u in v]
            i += p.size
        return out

    def descriptors(self) -> dict:
        return {}

    def implausible(self, case, x) -> list[str]:
        """Why the fitted values ``x`` are not a physical explanation of this case (empty: they
        may be). The attribution also flags any parameter at a bound of the search."""
        return []

    def apply(self, case, x, state: dict) -> dict:
        """The inputs of inverse dynamics with the effect added: ``state`` has ``model``
        (pin.Model), ``loads`` (tuple), ``gravity`` (3,); return the updated dict."""
        raise NotApplicable(f"{self.name}: no re-run implemented")


REGISTRY: dict[str, type] = {}


def register_effect(cls=None, *, replace_existing: bool = False):
    """Register an :class:`Effect` subclass under its ``name`` (usable as a decorator).
    The name must be new unless ``replace_existing``."""
    def _reg(c):
        if not (isinstance(c, type) and issubclass(c, Effect)) or not c.name:
            raise InputError(f"register_effect: {c!r} is not an Effect subclass with a name")
        if c.name in REGISTRY and not replace_existing and REGISTRY[c.name] is not c:
            raise InputError(f"effect {c.name!r} is already registered; pick another name or "
                             "pass replace_existing=True")
        REGISTRY[c.name] = c
        return c
    return _reg(cls) if cls is not None else _reg


def make_effects(names=None, options: dict | None = None) -> list[Effect]:
    """Effect objects by name (default: every registered one); ``options[name]`` are keyword
    arguments of that effect's constructor."""
    options = options or {}
    names = list(REGISTRY) if names is None else list(names)
    out = []
    for n in names:
        if n not in REGISTRY:
            raise InputError(f"unknown effect {n!r}; registered: {sorted(REGISTRY)}")
        out.append(REGISTRY[n](**options.get(n, {})))
    return out


# ----------------------------------------------------------------------------- helpers
REMEDY_PREFIX = "gap_"      # loads a remedy of the diagnosis adds (``Effect.apply``) are named so


def _is_measured(ld) -> bool:
    """A measured load (plate, measured force), not one a remedy of an upstream stage added
    (named ``gap_*``: a modelled arm, an unmeasured ski; no instrument to calibrate)."""
    return isinstance(ld, (MeasuredForce, PlateForce)) and not str(
        getattr(ld, "name", "")).startswith(REMEDY_PREFIX)


def _measured(case):
    return [ld for ld in case.loads if _is_measured(ld)]


def _quiet_wrenches(case, ld, time_s=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = case.time_s if time_s is None else time_s
        return np.asarray(ld.wrenches(case.pin_model, t, case.q, case.v, case.a), float)


def _axis_bases(case, ld):
    """Per force axis i of the load's own frame: (T, 6) world wrench of that force component
    alone at the load point, and (T, 6) the unit-force wrench along that axis."""
    F = ld.force_N
    bases, units = [], []
    for i in range(3):
        Fi = np.zeros_like(F)
        Fi[:, i] = F[:, i]
        U = np.zeros_like(F)
        U[:, i] = 1.0
        if isinstance(ld, PlateForce):
            z = np.zeros_like(F)
            bases.append(_quiet_wrenches(case, replace(ld, force_N=Fi, moment_Nm=z)))
            units.append(_quiet_wrenches(case, replace(ld, force_N=U, moment_Nm=z)))
        else:
            bases.append(_quiet_wrenches(case, replace(ld, force_N=Fi, torque_Nm=None)))
            units.append(_quiet_wrenches(case, replace(ld, force_N=U, torque_Nm=None)))
    return np.stack(bases), np.stack(units)


def _horizontal_basis(up):
    """Two world axes orthogonal to ``up`` (the world axes closest to horizontal, in order)."""
    ax = [e for e in np.eye(3) if abs(e @ up) < 0.5]
    if len(ax) < 2:
        raise InputError(f"gravity direction {up} is not close to a world axis")
    return np.array(ax[:2])


def urdf_inertials(path) -> dict[str, pin.Inertia]:
    """Body (URDF link) inertias in the link frame, from a URDF file."""
    out = {}
    for link in ET.parse(path).getroot().iter("link"):
        el = link.find("inertial")
        if el is None:
            continue
        o = el.find("origin")
        xyz = np.array([float(s) for s in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
        rpy = np.array([float(s) for s in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()])
        m = float(el.find("mass").get("value"))
        a = el.find("inertia").attrib
        I = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]],
                      [a["ixz"], a["iyz"], a["izz"]]], float)
        R = pin.rpy.rpyToMatrix(rpy)
        out[link.get("name")] = pin.Inertia(m, xyz, R @ I @ R.T)
    return out


def body_inertia(case, body: str) -> tuple[int, pin.SE3, pin.Inertia]:
    """(joint id, body placement in the joint frame, body inertia in the body frame)."""
    pm = case.base_pin_model
    fid = body_frame_id(pm, body, "segment_inertia")
    fr = pm.frames[fid]
    urdf = getattr(case.model, "urdf_path", None)
    if "urdf" not in case._cache:
        case._cache["urdf"] = urdf_inertials(urdf) if urdf and Path(urdf).is_file() else {}
    table = case._cache["urdf"]
    if body in table:
        return fr.parentJoint, fr.placement, table[body]
    n_bodies = sum(1 for f in pm.frames if f.type == pin.FrameType.BODY
                   and f.parentJoint == fr.parentJoint)
    if n_bodies == 1:
        return fr.parentJoint, fr.placement, fr.placement.actInv(pm.inertias[fr.parentJoint])
    raise InputError(f"segment_inertia: cannot tell body {body!r}'s own inertia (its joint "
                     "carries several bodies and the model has no URDF)")


def root_regressor_map(case) -> np.ndarray:
    """(T, 6 channels, 10 (njoints-1)) linear map from the joints' dynamic parameters
    (Pinocchio order m, mc, I_origin per joint) to the dynamic channels: the root rows of
    ``computeJointTorqueRegressor``, turned from OpenSim's generalized root forces into the
    world wrench (f_root = S^-T tau_root) and then into force + moment about com0."""
    if "Yroot" in case._cache:
        return case._cache["Yroot"]
    pm = case.pin_model
    data = pm.createData()
    com0, _ = case.com()
    jr = pm.joints[1]
    if jr.idx_v != 0 or jr.nv != 6:
        raise InputError("segment_inertia needs a 6-dof root joint first in the model")
    T = case.time_s.size
    out = np.empty((T, 6, 10 * (pm.njoints - 1)))
    for k in range(T):
        Y = pin.computeJointTorqueRegressor(pm, data, case.q[k], case.v[k], case.a[k])
        pin.computeJointJacobians(pm, data, case.q[k])
        S = pin.getJointJacobian(pm, data, 1, pin.LOCAL)[:, :6]
        Xd = data.oMi[1].toDualActionMatrix()
        C = np.eye(6)
        c = com0[k]
        C[3:, :3] = -np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
        A = C @ Xd @ np.linalg.inv(S.T)
        out[k] = A @ Y[:6]
    case._cache["Yroot"] = out
    return out
