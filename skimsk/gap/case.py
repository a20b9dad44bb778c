"""The inputs of a gap diagnosis (:class:`GapCase`) and the stage residuals they give.

A case is what the pipeline used: the model, the *processed* kinematics (q, v, a as inverse
dynamics saw them), the external loads (:mod:`skimsk.dynamics.loads` objects, already filtered if the
pipeline filtered them), gravity, the time windows (gait cycles or turn phases), and optionally
the measured markers/keypoints for the kinematic stage; only what a trial measures is used.

Stage residuals (:class:`StageResidual`):
- ``dynamic``: the pelvis residual wrench of inverse dynamics (Featherstone 2008 RNEA via
  :func:`skimsk.dynamics.id.inverse_dynamics`) as a ground-frame force (N) and the moment (N·m) about the
  *baseline* whole-body COM ``com0`` (the COM of the unaltered model; effects that move the COM
  are compared about the same point). Normalized to % body weight and % BW × height.
- ``kinematic``: marker/keypoint residual measured − model (m, world axes) after IK, in cm.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..types import Motion, Trajectory

DYN_CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


@dataclass(frozen=True)
class StageResidual:
    """One stage's residual channels. values (T, C) SI; scale (C,) multiplies SI to the
    normalized unit (``norm_units``); valid (T, C) bool (missing samples are False, value 0)."""

    stage: str
    channels: tuple[str, ...]
    units: tuple[str, ...]
    norm_units: tuple[str, ...]
    values: np.ndarray
    scale: np.ndarray
    valid: np.ndarray
    noise_floor_si: np.ndarray | None = None   # (C,) SI when known better than from the data

    @property
    def normalized(self) -> np.ndarray:
        return self.values * self.scale


@dataclass(frozen=True, eq=False)
class GapCase:
    """Inputs of a diagnosis. ``model``: MskModel (or pin.Model with ``coordinates``);
    q, v, a (T, n) processed kinematics in the model's coordinate order; ``loads``: external
    loads as used by ID; ``gravity_mps2`` (3,) world; ``windows``: ((name, t0_s, t1_s), ...);
    ``markers``: measured marker Trajectory on ``time_s`` (world frame, m) or None;
    ``processing``: the coordinate filter used ("opensim"/"butterworth"/...), ``cutoff_hz``;
    ``dynamic_noise_floor`` (6,) SI: the white-noise floor of the dynamic channels when the
    pipeline knows it better than the filtered residual shows it (:func:`skimsk.pipeline.turn.gap_case`:
    the raw plates' noise through the common low-pass, and the keypoints' through IK and ID,
    :mod:`skimsk.gap.noise`); ``kinematic_noise_floor`` (3 K,) m per marker channel, likewise
    (the triangulation's covariance through the keypoint smoothing); default: from the residual
    itself."""

    model: object
    time_s: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    loads: tuple = ()
    gravity_mps2: np.ndarray | None = None
    windows: tuple = ()
    markers: Trajectory | None = None
    height_m: float | None = None
    air_density_kgpm3: float = 1.2
    processing: str = "opensim"
    cutoff_hz: float | None = None
    coordinates: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    dynamic_noise_floor: np.ndarray | None = None   # (6,) SI white noise of the dynamic channels
    kinematic_noise_floor: np.ndarray | None = None  # (3 K,) m: the smoothed keypoints' noise
    site_surveyed: bool = False      # the frame's vertical is surveyed (a trial folder's is)
    stated_mass_kg: float | None = None   # the person's weighed body mass (no equipment), kg
    ik_weights: dict | None = None   # keypoint -> IK weight (None: every keypoint 1)
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        pm = self.base_pin_model
        coords = tuple(getattr(self.model, "coordinates", ()) or self.coordinates)
        if len(coords) != pm.nv or pm.nq != pm.nv:
            raise InputError("gap: the model needs the OpenSim-like root (nq == nv) and one "
                             f"coordinate name per velocity; got nq={pm.nq}, nv={pm.nv}, "
                             f"{len(coords)} names")
        object.__setattr__(self, "coordinates", coords)
        t = np.asarray(self.time_s, float)
        for nm in ("q", "v", "a"):
            arr = np.asarray(getattr(self, nm), float)
            if arr.shape != (t.size, pm.nv) or not np.all(np.isfinite(arr)):
                raise InputError(f"gap: {nm} must be a finite ({t.size}, {pm.nv}) array, got "
                                 f"{arr.shape}")
            object.__setattr__(self, nm, arr)
        object.__setattr__(self, "time_s", t)
        if self.gravity_mps2 is None:
            from ..dynamics.id import model_gravity
            object.__setattr__(self, "gravity_mps2", np.asarray(model_gravity(self.model)[0]))
        object.__setattr__(self, "gravity_mps2", np.asarray(self.gravity_mps2, float))
        object.__setattr__(self, "loads", tuple(self.loads))
        object.__setattr__(self, "windows", tuple((str(n), float(a), float(b))
                                                  for n, a, b in self.windows))

    # ------------------------------------------------------------------ model facts
    @property
    def base_pin_model(self) -> pin.Model:
        return getattr(self.model, "pin_model", self.model)

    @property
    def pin_model(self) -> pin.Model:
        """The pinocchio model with the case's gravity (a copy when it differs)."""
        if "pm" not in self._cache:
            pm = self.base_pin_model
            g = np.asarray(self.gravity_mps2, float)
            if not np.allclose(pm.gravity.linear, g, atol=1e-12):
                pm = pin.Model(pm)
                pm.gravity = pin.Motion(g, np.zeros(3))
            self._cache["pm"] = pm
        return self._cache["pm"]

    @property
    def mass_kg(self) -> float:
        return float(sum(I.mass for I in self.base_pin_model.inertias))

    @property
    def up(self) -> np.ndarray:
        g = self.gravity_mps2
        return -g / np.linalg.norm(g)

    @property
    def body_weight_N(self) -> float:
        return self.mass_kg * float(np.linalg.norm(self.gravity_mps2))

    @property
    def height(self) -> float:
        """Body height (m): given, else the vertical extent of the model's frames in the
        neutral pose (markers such as head_top and toes included) - a crude but data-free
        estimate, used only to normalize moments."""
        if self.height_m:
            return float(self.height_m)
        pm = self.base_pin_model
        data = pm.createData()
        pin.framesForwardKinematics(pm, data, pin.neutral(pm))
        h = np.array([data.oMf[i].translation for i in range(pm.nframes)]) @ self.up
        return float(max(h.max() - h.min(), 1.0))

    def frame_window(self) -> np.ndarray:
        """(T,) index of each frame's window (-1: in no window)."""
        idx = np.full(self.time_s.size, -1)
        for k, (_, t0, t1) in enumerate(self.windows):
            idx[(self.time_s >= t0 - 1e-9) & (self.time_s < t1 - 1e-9) & (idx < 0)] = k
        # the last window includes its end time
        if self.windows:
            _, t0, t1 = self.windows[-1]
            idx[(np.abs(self.time_s - t1) <= 1e-9) & (idx < 0)] = len(self.windows) - 1
        return idx

    # ------------------------------------------------------------------ kinematic quantities
    def com(self) -> tuple[np.ndarray, np.ndarray]:
        """(com0 (T,3) m, vcom (T,3) m/s) of the baseline model."""
        return self._com_terms()[:2]

    def com_acceleration(self) -> np.ndarray:
        """(T,3) m/s², the baseline model's COM acceleration."""
        return self._com_terms()[2]

    def _com_terms(self):
        """COM position, velocity and acceleration over the frames: one second-order pass."""
        if "com" not in self._cache:
            pm = self.pin_model
            data = pm.createData()
            c = np.empty((self.time_s.size, 3))
            vc, ac = np.empty_like(c), np.empty_like(c)
            for k in range(self.time_s.size):
                c[k] = pin.centerOfMass(pm, data, self.q[k], self.v[k], self.a[k], False)
                vc[k], ac[k] = data.vcom[0], data.acom[0]
            self._cache["com"] = (c, vc, ac)
        return self._cache["com"]

    def load_wrenches(self, loads=None) -> np.ndarray:
        """(T, 6) sum of the world wrenches (about the origin) of ``loads`` (default: all)."""
        import warnings
        loads = self.loads if loads is None else loads
        W = np.zeros((self.time_s.size, 6))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for ld in loads:
                W += np.asarray(ld.wrenches(self.pin_model, self.time_s, self.q, self.v, self.a))
        return W

    def wrench_channels(self, W: np.ndarray) -> np.ndarray:
        """World wrench about the origin (T, 6) -> channels (force, moment about com0)."""
        com0, _ = self.com()
        W = np.asarray(W, float)
        return np.concatenate([W[:, :3], W[:, 3:] - np.cross(com0, W[:, :3])], axis=1)

    # ------------------------------------------------------------------ stage residuals
    def run_id(self, *, model=None, loads=None, gravity=None, q=None, v=None, a=None):
        """Inverse dynamics of the case (or with a changed model / loads / gravity /
        kinematics)."""
        from ..dynamics.id import inverse_dynamics
        motion = Motion(self.coordinates, self.time_s, self.q if q is None else q,
                        self.v if v is None else v, self.a if a is None else a)
        return inverse_dynamics(model if model is not None else self.model, motion,
                                self.loads if loads is None else loads, method="given",
                                gravity=self.gravity_mps2 if gravity is None else gravity,
                                coordinates=self.coordinates, joint_loads=False)

    def dynamic_from_loads(self, res) -> np.ndarray:
        """(T, 6) dynamic channels of an ID result (moment about the baseline COM)."""
        F = res.residual_force_N
        M_O = res.residual_moment_Nm + np.cross(res.com_m, F)
        return self.wrench_channels(np.concatenate([F, M_O], axis=1))

    def dynamic(self) -> StageResidual | None:
        """The dynamic stage (None when the case has no external loads: kinematics only)."""
        if not self.loads:
            return None
        if "dyn" not in self._cache:
            vals = self.dynamic_from_loads(self.run_id())
            bw, h = self.body_weight_N, self.height
            scale = np.array([100.0 / bw] * 3 + [100.0 / (bw * h)] * 3)
            self._cache["dyn"] = StageResidual(
                "dynamic", DYN_CHANNELS, ("N",) * 3 + ("N·m",) * 3, ("%BW",) * 3 + ("%BW·h",) * 3,
                vals, scale, np.ones(vals.shape, bool),
                None if self.dynamic_noise_floor is None else np.asarray(self.dynamic_noise_floor, float))
        return self._cache["dyn"]

    def marker_frames(self) -> list[tuple[str, int]]:
        """(marker name, pinocchio frame id) of the measured markers the model has."""
        if self.markers is None:
            return []
        pm = self.base_pin_model
        out = []
        mk = getattr(self.model, "markers", {}) or {}
        for n in self.markers.names:
            if n in mk:
                out.append((n, mk[n].frame_id))
            elif pm.existFrame(n):
                out.append((n, pm.getFrameId(n)))
        return out

    def marker_poses(self):
        """(R (T, K, 3, 3), p (T, K, 3)) of the model's marker frames."""
        if "mk" not in self._cache:
            pm = self.base_pin_model
            data = pm.createData()
            fr = self.marker_frames()
            T, K = self.time_s.size, len(fr)
            R, p = np.empty((T, K, 3, 3)), np.empty((T, K, 3))
            for k in range(T):
                pin.framesForwardKinematics(pm, data, self.q[k])
                for j, (_, fid) in enumerate(fr):
                    R[k, j] = data.oMf[fid].rotation
                    p[k, j] = data.oMf[fid].translation
            self._cache["mk"] = (R, p)
        return self._cache["mk"]

    def kinematic(self) -> StageResidual | None:
        """Marker residual measured − model (m) per marker and axis; None without markers."""
        fr = self.marker_frames()
        if not fr:
            return None
        if "kin" not in self._cache:
            tr = self.markers
            if tr.xyz_m.shape[0] != self.time_s.size or not np.allclose(
                    tr.time_s, self.time_s, atol=1e-6):
                raise InputError("gap: the markers must be sampled at the kinematics' times "
                                 f"({tr.xyz_m.shape[0]} vs {self.time_s.size} frames)")
            idx = [tr.names.index(n) for n, _ in fr]
            _, p = self.marker_poses()
            d = tr.xyz_m[:, idx] - p
            ok = np.all(np.isfinite(d), axis=-1)
            d = np.where(ok[..., None], d, 0.0)
            T, K = d.shape[:2]
            names = tuple(f"{n}_{a}" for n, _ in fr for a in "xyz")
            nf = None
            if self.kinematic_noise_floor is not None:
                nf = np.asarray(self.kinematic_noise_floor, float)
                if nf.shape != (3 * K,):
                    raise InputError(f"gap: kinematic_noise_floor has shape {nf.shape}, the case "
                                     f"has {3 * K} marker channels")
            self._cache["kin"] = StageResidual(
                "kinematic", names, ("m",) * 3 * K, ("cm",) * 3 * K, d.reshape(T, 3 * K),
                np.full(3 * K, 100.0), np.repeat(ok, 3, axis=1), nf)
        return self._cache["kin"]

    def stages(self) -> list[StageResidual]:
        return [s for s in (self.kinematic(), self.dynamic()) if s is not None]


def equal_windows(time_s: Sequence[float], n: int, prefix: str = "block") -> tuple:
    """``n`` equal consecutive time blocks covering ``time_s`` (for blocked cross-validation
    when a trial states no gait cycles or turn phases)."""
    t = np.asarray(time_s, float)
    if n < 1:
        raise InputError(f"number of windows must be >= 1, got {n}")
    edges = np.linspace(t[0], t[-1], n + 1)
    return tuple((f"{prefix}{i + 1}", float(edges[i]), float(edges[i + 1])) for i in range(n))
