"""External loads for inverse dynamics: each is a small object that gives the spatial force it
applies to one body of the model at each time.

Convention (every load type): ``wrenches(model, time_s, q, v, a) -> (T, 6)`` array
``[F_x, F_y, F_z, M_x, M_y, M_z]``: the force (N) in **world** axes and its moment (N·m) about the
**world origin**, acting *on* ``body``; ``wrench(model, data, t, q, v, a) -> pin.Force`` is the
same at one instant. ``skimsk.dynamics.id`` moves it into the local frame of the body's parent joint
(Featherstone 2008, spatial force transform) before RNEA.

Types here:
- :class:`MeasuredForce` - a force plate / GRF file: force, point, torque expressed in ground or
  in a body, as OpenSim's ExternalForce (OpenSim 4 docs), resampled to the kinematics' time base
  with the same interpolating natural cubic spline OpenSim uses (GCVSpline degree 3).
- :class:`PlateForce` - the Kistler plate under the binding (docs: shared conventions.md): the
  wrench the ski applies to the binding, 3 forces + 3 moments about the plate origin, in the plate
  frame, carried through the ski's (or boot's) pose.
- :class:`AirDrag` - F = -1/2 rho c_dA |v_rel| v_rel at the whole-body COM (or a point of a chosen
  body), rho from the ISA barometric formula (ISO 2533:1975) and the air temperature, optional wind.
- :func:`gravity_on_slope` - the gravity vector when the ground frame is slope-aligned.

Adding a load type (snow contact, the gap diagnosis...): subclass :class:`LoadBase`, set
``body`` and implement ``wrenches``; optionally ``lowpass(cutoff_hz, method)`` (so ID can filter
it like the coordinates) and ``check(model, time_s)`` (coverage and validity).
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from ..errors import InputError

G0 = 9.80665


class ResampleWarning(UserWarning):
    """A load sampled at another rate or other times than the kinematics was resampled."""


@runtime_checkable
class ExternalLoad(Protocol):
    body: str
    name: str

    def wrenches(self, model: pin.Model, time_s, q, v, a) -> np.ndarray: ...

    def wrench(self, model: pin.Model, data: pin.Data, t: float, q, v, a) -> pin.Force: ...


def body_frame_id(model: pin.Model, body: str, who: str = "load") -> int:
    """Pinocchio frame id of an OpenSim body (a BODY frame, else any frame of that name)."""
    if model.existFrame(body, pin.FrameType.BODY):
        return model.getFrameId(body, pin.FrameType.BODY)
    if model.existFrame(body):
        return model.getFrameId(body)
    bodies = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY})
    raise InputError(f"{who}: body {body!r} does not exist in model {model.name!r}; its bodies are "
                     f"{bodies} (fix applied_to_body / body in the loads setup)")


_PLACEMENTS: dict = {}     # (id(model), fid, id(q)) -> (model, joint placements, q copy, R, p)


def frame_placements(model: pin.Model, fid: int, q: np.ndarray):
    """World rotation (T,3,3) and origin (T,3) of frame ``fid`` along q (T, nq): all frames at
    once (:mod:`skimsk.model.batch`), or Pinocchio frame by frame for other joint types.
    Remembered for the last few (model, frame, q) while the model's joint placements and the
    values of q are unchanged (a load evaluated at shifted force times, e.g. a time-offset
    grid, asks for the same placements again); every call returns its own arrays."""
    from ..model import batch
    q = np.asarray(q, float)
    key = (id(model), int(fid), id(q))
    fp = batch._fingerprint(model)
    hit = _PLACEMENTS.get(key)
    if hit is not None and hit[0] is model and np.array_equal(hit[1], fp) and \
            np.array_equal(hit[2], q) and \
            np.array_equal(hit[3], model.frames[int(fid)].placement.homogeneous):
        return hit[4].copy(), hit[5].copy()
    bm = batch.batch_model(model)
    if bm.ok and q.ndim == 2 and q.shape[1] == model.nq:
        R, p = batch.frame_placements(bm, batch.kinematics(bm, q), fid)
        if len(_PLACEMENTS) >= 8:
            _PLACEMENTS.pop(next(iter(_PLACEMENTS)))
        _PLACEMENTS[key] = (model, fp, q.copy(), model.frames[int(fid)].placement.homogeneous,
                            R.copy(), p.copy())
        return R, p
    data = model.createData()
    T = q.shape[0]
    R = np.empty((T, 3, 3))
    p = np.empty((T, 3))
    for k in range(T):
        pin.forwardKinematics(model, data, q[k])
        M = pin.updateFramePlacement(model, data, fid)
        R[k] = M.rotation
        p[k] = M.translation
    return R, p


def world_wrench(F, M_about_point, point):
    """(T,6) world wrench about the origin of a force F applied at ``point`` plus a couple."""
    F = np.asarray(F, float)
    return np.concatenate([F, np.cross(point, F) + M_about_point], axis=-1)


class LoadBase:
    """Shared behaviour: one-instant evaluation from the vectorized one, default checks."""

    body: str
    name: str

    def wrenches(self, model, time_s, q, v, a) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def wrench(self, model, data, t, q, v, a) -> pin.Force:
        w = self.wrenches(model, np.array([float(t)]), np.atleast_2d(q), np.atleast_2d(v),
                          np.atleast_2d(a))[0]
        return pin.Force(w[:3], w[3:])

    def check(self, model, time_s) -> list[str]:
        """Raise InputError when the load cannot be used; return notes (what was adapted)."""
        body_frame_id(model, self.body, f"load {self.name!r}")
        return []

    def lowpass(self, cutoff_hz: float, method: str = "opensim"):
        return self


def _check_series(name, time_s, arrays: dict, nan_policy: str, source: str = ""):
    """Validate a sampled load: increasing time, matching lengths, NaN policy."""
    t = np.asarray(time_s, float)
    where = f" in {source}" if source else ""
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"load {name!r}{where}: needs a 1-D time column of >= 2 samples")
    from ..types import check_increasing_time
    check_increasing_time(t, f"load {name!r}{where}", "the file is not in time order")
    out = {}
    notes = []
    for key, arr in arrays.items():
        if arr is None:
            out[key] = None
            continue
        arr = np.asarray(arr, float)
        if arr.shape != (t.size, 3):
            raise InputError(f"load {name!r}{where}: {key} has shape {arr.shape}, expected {(t.size, 3)}")
        bad = ~np.all(np.isfinite(arr), axis=1)
        if bad.any():
            idx = np.flatnonzero(bad)
            msg = (f"load {name!r}{where}: {key} has {idx.size} NaN/inf samples, first at sample "
                   f"{idx[0]} (t = {t[idx[0]]:.6g} s)")
            if nan_policy != "interpolate":
                raise InputError(msg + "; fix the recording, trim the trial, or use "
                                 "nan_policy='interpolate' to bridge the gaps linearly")
            if bad.all():
                raise InputError(msg + "; nothing left to interpolate from")
            good = np.flatnonzero(~bad)
            arr = arr.copy()
            for c in range(3):
                arr[bad, c] = np.interp(t[bad], t[good], arr[good, c])
            notes.append(msg + "; bridged by linear interpolation")
        out[key] = arr
    return t, out, notes


def _resampler(t, x, kind):
    from scipy.interpolate import CubicSpline, interp1d     # off the trial path (start-up cost)
    if kind == "cubic" and t.size > 3:
        return CubicSpline(t, x, axis=0, bc_type="natural")     # == OpenSim's GCVSpline(3)
    return interp1d(t, x, axis=0, assume_sorted=True)


def resample(t, arrays, te, kind="cubic"):
    """Arrays (S, k) sampled at t, at times te. Where every te is a sample time (to 1e-9 s),
    the samples themselves (what an interpolating spline gives there); else one spline."""
    arrays = [None if x is None else np.asarray(x, float) for x in arrays]
    idx = np.searchsorted(t, te)
    idx = np.clip(idx, 0, t.size - 1)
    near = np.where((idx > 0) & (np.abs(t[idx - 1] - te) < np.abs(t[idx] - te)), idx - 1, idx)
    if np.all(np.abs(t[near] - te) <= 1e-9):
        return [None if x is None else x[near] for x in arrays]
    live = [x for x in arrays if x is not None]
    f = _resampler(t, np.concatenate(live, axis=1), kind)(te)
    out, c = [], 0
    for x in arrays:
        if x is None:
            out.append(None)
        else:
            out.append(f[:, c:c + x.shape[1]])
            c += x.shape[1]
    return out


def _coverage_and_rate(name, t_load, time_s, source=""):
    """InputError when the load does not cover the kinematics; notes on resampling."""
    te = np.asarray(time_s, float)
    tol = 1e-9 + 1e-6 * max(abs(te[-1]), 1.0)
    where = f" ({source})" if source else ""
    if t_load[0] > te[0] + tol or t_load[-1] < te[-1] - tol:
        raise InputError(f"load {name!r}{where} covers {t_load[0]:.6g}-{t_load[-1]:.6g} s but the "
                         f"motion spans {te[0]:.6g}-{te[-1]:.6g} s; record/trim so the forces "
                         "cover the motion, or set time_range to the common span")
    notes = []
    rate_l = (t_load.size - 1) / (t_load[-1] - t_load[0])
    rate_k = (te.size - 1) / (te[-1] - te[0]) if te.size > 1 else rate_l
    same_times = np.isin(np.round(te, 9), np.round(t_load, 9)).all()
    if abs(rate_l - rate_k) > 1e-6 * rate_k or not same_times:
        msg = (f"load {name!r}{where}: sampled at {rate_l:.6g} Hz, kinematics at {rate_k:.6g} Hz"
               + ("" if same_times else " (different sample times)")
               + "; resampled to the kinematics' times with a natural cubic spline")
        warnings.warn(msg, ResampleWarning, stacklevel=3)
        notes.append(msg)
    return notes


@dataclass(frozen=True, eq=False)
class MeasuredForce(LoadBase):
    """A measured force, point and free torque as OpenSim's ExternalForce.

    force_N (S,3) and torque_Nm (S,3) are expressed in ``force_frame`` ("ground" or a body name);
    point_m (S,3) in ``point_frame`` (None: the body's origin). Applied to ``body``.
    """

    body: str
    time_s: np.ndarray
    force_N: np.ndarray
    point_m: np.ndarray | None = None
    torque_Nm: np.ndarray | None = None
    force_frame: str = "ground"
    point_frame: str = "ground"
    name: str = "force"
    source: str = ""
    interpolation: str = "cubic"
    nan_policy: str = "raise"
    notes: tuple = field(default=())

    def __post_init__(self):
        t, arr, notes = _check_series(self.name, self.time_s,
                                      {"force": self.force_N, "point": self.point_m,
                                       "torque": self.torque_Nm}, self.nan_policy, self.source)
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "force_N", arr["force"])
        object.__setattr__(self, "point_m", arr["point"])
        object.__setattr__(self, "torque_Nm", arr["torque"])
        object.__setattr__(self, "notes", tuple(self.notes) + tuple(notes))

    def check(self, model, time_s):
        body_frame_id(model, self.body, f"load {self.name!r}")
        for fr in {self.force_frame, self.point_frame} - {"ground"}:
            body_frame_id(model, fr, f"load {self.name!r} (expressed-in frame)")
        return list(self.notes) + _coverage_and_rate(self.name, self.time_s, time_s, self.source)

    def wrenches(self, model, time_s, q, v, a):
        te = np.asarray(time_s, float)
        F, T, P = resample(self.time_s, [self.force_N, self.torque_Nm, self.point_m], te,
                           self.interpolation)
        T = np.zeros_like(F) if T is None else T
        q = np.asarray(q, float)
        if self.force_frame != "ground":
            R, _ = frame_placements(model, body_frame_id(model, self.force_frame), q)
            F = np.einsum("tij,tj->ti", R, F)
            T = np.einsum("tij,tj->ti", R, T)
        if self.point_m is None:
            _, P = frame_placements(model, body_frame_id(model, self.body), q)
        else:
            if self.point_frame != "ground":
                R, o = frame_placements(model, body_frame_id(model, self.point_frame), q)
                P = o + np.einsum("tij,tj->ti", R, P)
        return world_wrench(F, T, P)

    def lowpass(self, cutoff_hz, method="opensim"):
        """Filter on the load's own time base. For ground-expressed loads the wrench about the
        ground origin is filtered (force and moment, linear in the data, so the centre of pressure
        jumps at contact do not get smeared); the point is then rebuilt where |F| > 1 N."""
        from .kinfilter import lowpass_like, nominal_grid
        t = self.time_s
        grid_note = nominal_grid(t, f"load {self.name!r}", source=self.source or None)[2]
        self = replace(self, notes=self.notes + ((grid_note,) if grid_note else ()))
        if self.force_frame == "ground" and self.point_frame == "ground" and self.point_m is not None:
            tq = np.zeros_like(self.force_N) if self.torque_Nm is None else self.torque_Nm
            W = lowpass_like(t, world_wrench(self.force_N, tq, self.point_m), cutoff_hz, method)
            F, M = W[:, :3], W[:, 3:]
            # express as force at the origin + couple (exactly the filtered wrench)
            return replace(self, force_N=F, point_m=np.zeros_like(F), torque_Nm=M,
                           notes=self.notes + (f"{self.name}: wrench low-passed at {cutoff_hz} Hz",))
        f = lambda x: None if x is None else lowpass_like(t, x, cutoff_hz, method)  # noqa: E731
        return replace(self, force_N=f(self.force_N), torque_Nm=f(self.torque_Nm),
                       notes=self.notes + (f"{self.name}: force/torque low-passed at {cutoff_hz} Hz",))


@dataclass(frozen=True, eq=False)
class PlateForce(LoadBase):
    """Force plate between ski and binding (moves with the ski).

    force_N, moment_Nm (S,3): the wrench the ski applies to the binding (so to the skier), about the
    plate origin, in the plate frame. ``placement`` is the plate frame in ``body``'s frame (x to
    the tip, z away from the snow); ``body`` is the ski (or the boot/foot the binding is on).
    With the project's skier model the plate is a body of its own:
    ``PlateForce("plate_r", pin.SE3.Identity(), t, F, M)``.
    """

    body: str
    placement: pin.SE3
    time_s: np.ndarray
    force_N: np.ndarray
    moment_Nm: np.ndarray
    name: str = "plate"
    source: str = ""
    nan_policy: str = "raise"
    notes: tuple = field(default=())

    def __post_init__(self):
        t, arr, notes = _check_series(self.name, self.time_s,
                                      {"force": self.force_N, "moment": self.moment_Nm},
                                      self.nan_policy, self.source)
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "force_N", arr["force"])
        object.__setattr__(self, "moment_Nm", arr["moment"])
        object.__setattr__(self, "notes", tuple(self.notes) + tuple(notes))

    def check(self, model, time_s):
        body_frame_id(model, self.body, f"plate {self.name!r}")
        return list(self.notes) + _coverage_and_rate(self.name, self.time_s, time_s, self.source)

    def wrenches(self, model, time_s, q, v, a):
        te = np.asarray(time_s, float)
        F, M = resample(self.time_s, [self.force_N, self.moment_Nm], te)
        R, o = frame_placements(model, body_frame_id(model, self.body), np.asarray(q, float))
        Rp = R @ self.placement.rotation
        op = o + R @ self.placement.translation
        Fw = np.einsum("tij,tj->ti", Rp, F)
        Mw = np.einsum("tij,tj->ti", Rp, M)
        return world_wrench(Fw, Mw, op)

    def lowpass(self, cutoff_hz, method="opensim"):
        from .kinfilter import lowpass_like
        return replace(self, force_N=lowpass_like(self.time_s, self.force_N, cutoff_hz, method),
                       moment_Nm=lowpass_like(self.time_s, self.moment_Nm, cutoff_hz, method),
                       notes=self.notes + (f"{self.name}: low-passed at {cutoff_hz} Hz",))


def air_density(altitude_m: float, temperature_c: float | None = None) -> float:
    """Air density (kg/m³): ISA pressure at ``altitude_m`` (ISO 2533, troposphere) and the ideal
    gas law at the measured air temperature (ISA temperature when None). Dry air."""
    T0, L, p0, M, R = 288.15, 0.0065, 101325.0, 0.0289644, 8.31446
    if not -500.0 <= altitude_m <= 11000.0:
        raise InputError(f"altitude {altitude_m} m outside the troposphere model (-500..11000 m)")
    p = p0 * (1.0 - L * altitude_m / T0) ** (G0 * M / (R * L))
    T = T0 - L * altitude_m if temperature_c is None else temperature_c + 273.15
    if T <= 0:
        raise InputError(f"air temperature {temperature_c} °C is below absolute zero")
    return p * M / (R * T)


@dataclass(frozen=True, eq=False)
class AirDrag(LoadBase):
    """Aerodynamic drag F = -1/2 rho c_dA |v_rel| v_rel, v_rel = v_point - wind (world).

    ``body=None``: at the whole-body centre of mass, applied to the root body (``root_body``, by
    default the body of joint 1). Otherwise at ``point_m`` (body frame) of ``body``.
    """

    cda_m2: float
    rho_kgpm3: float = 1.2
    wind_mps: tuple = (0.0, 0.0, 0.0)
    body: str | None = None
    point_m: tuple = (0.0, 0.0, 0.0)
    root_body: str | None = None
    name: str = "air_drag"

    def __post_init__(self):
        if self.cda_m2 < 0 or self.rho_kgpm3 <= 0:
            raise InputError(f"air drag: c_dA = {self.cda_m2} m² and rho = {self.rho_kgpm3} kg/m³ "
                             "must be >= 0 and > 0")

    def applied_body(self, model) -> str:
        if self.body is not None:
            return self.body
        if self.root_body is not None:
            return self.root_body
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint == 1:
                return f.name
        raise InputError("air drag: the model has no body on joint 1; give root_body")

    def check(self, model, time_s):
        body_frame_id(model, self.applied_body(model), f"load {self.name!r}")
        return []

    def wrenches(self, model, time_s, q, v, a):
        q, v = np.asarray(q, float), np.asarray(v, float)
        data = model.createData()
        T = q.shape[0]
        P, V = np.empty((T, 3)), np.empty((T, 3))
        fid = None if self.body is None else body_frame_id(model, self.body)
        for k in range(T):
            if fid is None:
                P[k] = pin.centerOfMass(model, data, q[k], v[k], False)
                V[k] = data.vcom[0]
            else:
                pin.forwardKinematics(model, data, q[k], v[k])
                M = pin.updateFramePlacement(model, data, fid)
                nu = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
                r = M.rotation @ np.asarray(self.point_m, float)
                P[k] = M.translation + r
                V[k] = nu.linear + np.cross(nu.angular, r)
        vr = V - np.asarray(self.wind_mps, float)
        F = -0.5 * self.rho_kgpm3 * self.cda_m2 * np.linalg.norm(vr, axis=1)[:, None] * vr
        return world_wrench(F, np.zeros_like(F), P)


def gravity_on_slope(slope_rad: float, g: float = G0) -> np.ndarray:
    """Gravity (m/s²) in a slope-aligned ground frame: x down the fall line along the surface,
    z normal to the surface (away from the snow), y = z × x. A slope of angle alpha gives
    g·(sin alpha, 0, -cos alpha)."""
    return g * np.array([math.sin(slope_rad), 0.0, -math.cos(slope_rad)])


def load_body(load, model) -> str:
    """The body a load acts on (AirDrag at the COM resolves to the root body)."""
    return load.applied_body(model) if isinstance(load, AirDrag) else load.body


def measured_forces(xml_path, datafile=None, *, nan_policy: str = "raise") -> list[MeasuredForce]:
    """The ExternalForces of an OpenSim ExternalLoads .xml (GRF .mot from its <datafile>, or
    ``datafile``) as MeasuredForce loads. A .c3d data file gives its plates as the columns
    ``<i>_ground_force_v/p``, ``<i>_ground_torque_`` (:func:`skimsk.io.c3d.grf_table`; the
    C3D's Z up turned into OpenSim's Y up)."""
    from ..io import grf_columns, read_external_loads, read_sto
    ext = read_external_loads(xml_path)
    src = Path(datafile) if datafile is not None else ext.datafile
    if src is not None and src.suffix.lower() == ".c3d":
        from ..io.c3d import grf_table, read_c3d
        table = grf_table(read_c3d(src))
    else:
        table = read_sto(datafile) if datafile is not None else ext.read_data()
    out = []
    for spec in ext.forces:
        if not spec.applies_force:
            continue
        F, P, Tq = grf_columns(spec, table)
        out.append(MeasuredForce(spec.applied_to_body, np.asarray(table.time, float), F, P, Tq,
                                 force_frame=spec.force_expressed_in_body or "ground",
                                 point_frame=spec.point_expressed_in_body or "ground",
                                 name=spec.name or spec.applied_to_body,
                                 source=str(table.path or datafile or xml_path),
                                 nan_policy=nan_policy))
    if not out:
        raise InputError(f"{xml_path}: no ExternalForce that applies a force")
    return out


def plates_from_trial(model, trial) -> list:
    """The trial's plates as :class:`skimsk.dynamics.loads.PlateForce` on the ski body: plate origin =
    binding toe piece + ``offset_from_binding_m`` (ski axes), axes ``rotation_ski_plate``
    (conventions.md); a known time offset is removed."""
    pm = model.pin_model
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, pin.neutral(pm))
    out = []
    for p in trial.plates:
        s = p.ski[0]
        ski, bind = f"ski_{s}", f"binding_{s}"
        for fr in (ski, bind):
            if not pm.existFrame(fr):
                raise InputError(f"plate {p.name!r} is on the {p.ski} ski but the model has no "
                                 f"frame {fr!r}")
        X = data.oMf[pm.getFrameId(ski)].actInv(data.oMf[pm.getFrameId(bind)])
        placement = pin.SE3(np.asarray(p.rotation_ski_plate, float),
                            X.translation + X.rotation @ np.asarray(p.offset_from_binding_m, float))
        out.append(PlateForce(ski, placement, np.asarray(p.time_s) - p.time_offset_s,
                              p.wrench[:, :3], p.wrench[:, 3:], name=f"plate_{s}", source=p.name))
    return out
def c3d_forces(path, bodies, *, up: str = "z", min_force_N: float = 10.0,
               nan_policy: str = "raise") -> list[MeasuredForce]:
    """The force plates of a .c3d as MeasuredForce loads: plate i (1-based) applied to
    ``bodies[i - 1]`` ("" or None: not used), force and COP in ground (the file's ``up`` turned
    into OpenSim's Y up), free moment as torque (:func:`skimsk.io.c3d.read_c3d`)."""
    from ..io.c3d import read_c3d
    tr = read_c3d(path, up=up, to="lab", min_force_N=min_force_N)
    bodies = list(bodies)
    if len(bodies) > len(tr.plates):
        raise InputError(f"{path}: {len(bodies)} plate bodies given ({bodies}) but the file has "
                         f"{len(tr.plates)} force plates")
    out = [MeasuredForce(b, p.time_s, p.force_N, p.cop_m, p.free_moment_Nm,
                         name=f"plate{p.index}", source=str(path), nan_policy=nan_policy,
                         notes=tuple(n for n in tr.notes if f"plate {p.index} " in n))
           for p, b in zip(tr.plates, bodies) if b]
    if not out:
        raise InputError(f"{path}: no plate is applied to a body; give c3d_plates = "
                         "[\"calcn_r\", \"calcn_l\"] (body of plate 1, 2, ...)")
    return out


def loads_from_setup(cfg: dict) -> list:
    """External loads a tool setup names: ``external_loads_file`` an ExternalLoads .xml (with
    optional ``grf_file``), or a .c3d with ``c3d_plates`` (body of each plate), ``c3d_up``
    (vertical axis of the file, default "z") and ``c3d_min_force_N`` (default 10 N)."""
    f = cfg.get("external_loads_file")
    if not f:
        return []
    if Path(f).suffix.lower() == ".c3d":
        if "c3d_plates" not in cfg:
            raise InputError(f"{cfg.get('_setup_path', 'setup')}: external_loads_file is a .c3d; "
                             "say which body each plate pushes: c3d_plates = "
                             "[\"calcn_r\", \"calcn_l\"]")
        return c3d_forces(f, cfg["c3d_plates"], up=cfg.get("c3d_up", "z"),
                          min_force_N=float(cfg.get("c3d_min_force_N", 10.0)))
    return measured_forces(f, cfg.get("grf_file"))
