"""Direct Linear Transformation: camera calibration and multi-camera 3D reconstruction.

11-parameter DLT (Abdel-Aziz & Karara 1971; 2015 reprint Photogramm. Eng. Remote Sens.
81:103-107):

    u = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)
    v = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)

Calibration: homogeneous linear least squares on Hartley-normalized coordinates (Hartley 1997,
IEEE TPAMI 19:580-593; Hartley & Zisserman 2004, alg. 7.1), optionally refined by minimising
the reprojection error (Levenberg-Marquardt). Accuracy is checked as in the ski studies
(e.g. Klous et al. 2010, Sports Biomech.): calibrate without k control points and reconstruct
them. Reconstruction of each keypoint and frame from all cameras that see it: linear least
squares weighted by 1/denominator so that residuals are in pixels, iterated (the standard
weighted DLT reconstruction); cameras whose reprojection error exceeds a threshold are dropped
for that point and frame, points seen by fewer than 2 cameras are missing. Everything is
batched over points and frames.
"""
from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..types import Keypoints, Trajectory

COPLANAR_TOL = 2e-3    # smallest / largest RMS spread of the control points: below = coplanar
COLLINEAR_TOL = 1e-2   # second / largest RMS spread: below = (nearly) collinear
WARN_CONDITION = 300.0  # condition number (normalized DLT system) above which we warn;
                       # the synthetic 4-camera rig has ~18, a 5 cm thick slab of points ~800


class PoorlySpreadWarning(UserWarning):
    """Control points are valid but poorly spread: the DLT is ill-conditioned."""


@dataclass(frozen=True)
class DltCamera:
    """A calibrated camera. ``L`` are the 11 DLT parameters (pixels, metres). Optional radial
    lens distortion: observed = c + (ideal - c) (1 + k1 r^2 + k2 r^4), r = |ideal - c| / scale,
    c = ``distortion_center_px`` (the DLT principal point), scale = its principal distance."""

    name: str
    L: np.ndarray                   # (11,)
    ids: tuple[str, ...]            # control points used
    residual_px: np.ndarray         # (N,) reprojection error of each used point, px
    condition: float                # condition number of the normalized linear system
    k_radial: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distortion_center_px: np.ndarray = field(default_factory=lambda: np.zeros(2))
    distortion_scale_px: float = 1.0

    @property
    def P(self) -> np.ndarray:
        """3x4 projection matrix (last element 1)."""
        return np.r_[self.L, 1.0].reshape(3, 4)

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.residual_px ** 2)))

    @property
    def max_px(self) -> float:
        return float(np.max(self.residual_px))

    @property
    def center_m(self) -> np.ndarray:
        """Projection centre in the trial frame (m)."""
        P = self.P
        return -np.linalg.solve(P[:, :3], P[:, 3])

    def project(self, xyz_m) -> np.ndarray:
        """Image coordinates (..., 2) px of points (..., 3) m (with lens distortion)."""
        X = np.asarray(xyz_m, float)
        P = self.P
        h = X @ P[:, :3].T + P[:, 3]
        return _distort(h[..., :2] / h[..., 2:3], self.k_radial, self.distortion_center_px,
                        self.distortion_scale_px)

    def undistort(self, uv_px) -> np.ndarray:
        """Ideal (pinhole) image coordinates of observed ones (..., 2) px."""
        uv = np.asarray(uv_px, float)
        if not self.k_radial.size:
            return uv
        c, s = self.distortion_center_px, self.distortion_scale_px
        ideal = uv.copy()
        for _ in range(20):
            r2 = np.sum(((ideal - c) / s) ** 2, axis=-1, keepdims=True)
            f = 1 + sum(k * r2 ** (i + 1) for i, k in enumerate(self.k_radial))
            ideal = c + (uv - c) / f
        return ideal


def _distort(uv, k, c, s):
    if not len(k):
        return uv
    r2 = np.sum(((uv - c) / s) ** 2, axis=-1, keepdims=True)
    return c + (uv - c) * (1 + sum(kk * r2 ** (i + 1) for i, kk in enumerate(k)))


def _principal(L):
    """Principal point (px) and principal distance (px) from DLT parameters."""
    D = L[8] ** 2 + L[9] ** 2 + L[10] ** 2
    u0 = (L[0] * L[8] + L[1] * L[9] + L[2] * L[10]) / D
    v0 = (L[4] * L[8] + L[5] * L[9] + L[6] * L[10]) / D
    du = np.sqrt(max((L[0] ** 2 + L[1] ** 2 + L[2] ** 2) / D - u0 ** 2, 1e-12))
    return np.array([u0, v0]), float(du)


def _check_geometry(name: str, xyz: np.ndarray) -> None:
    n = len(xyz)
    if n < 6:
        raise InputError(f"camera {name}: only {n} control points with image coordinates; the "
                         f"11-parameter DLT needs at least 6 non-coplanar points (survey or "
                         f"digitize more)")
    s = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False) / np.sqrt(n)
    if s[1] < COLLINEAR_TOL * s[0]:
        raise InputError(f"camera {name}: the {n} control points are (nearly) collinear "
                         f"(spread {s[0]:.3g} m along a line, {s[1]:.3g} m across); the DLT "
                         f"needs points spread in 3D")
    if s[2] < COPLANAR_TOL * s[0]:
        raise InputError(f"camera {name}: the {n} control points are coplanar (only {s[2]:.3g}"
                         f" m out of their plane, {s[0]:.3g} m within it); the DLT needs points"
                         f" off that plane (e.g. both pole tops and bottoms)")


def _normalizer(x: np.ndarray) -> np.ndarray:
    """Hartley similarity: centroid to 0, RMS distance to sqrt(dim)."""
    d = x.shape[1]
    c = x.mean(axis=0)
    s = np.sqrt(d) / np.sqrt(np.mean(np.sum((x - c) ** 2, axis=1)))
    T = np.eye(d + 1)
    T[:d, :d] *= s
    T[:d, d] = -s * c
    return T


def _linear_dlt(xyz: np.ndarray, uv: np.ndarray):
    T3, T2 = _normalizer(xyz), _normalizer(uv)
    Xn = np.c_[xyz, np.ones(len(xyz))] @ T3.T
    un = (np.c_[uv, np.ones(len(uv))] @ T2.T)[:, :2]
    n = len(xyz)
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xn
    A[0::2, 8:12] = -un[:, :1] * Xn
    A[1::2, 4:8] = Xn
    A[1::2, 8:12] = -un[:, 1:] * Xn
    _, sv, vt = np.linalg.svd(A, full_matrices=False)
    cond = float(sv[0] / sv[-2]) if sv[-2] > 0 else np.inf
    P = np.linalg.solve(T2, vt[-1].reshape(3, 4)) @ T3
    return P, cond


def _reproj_residual(L, xyz, uv):
    Xh = np.c_[xyz, np.ones(len(xyz))]
    d = Xh[:, :3] @ L[8:11] + 1.0
    return np.r_[(Xh @ L[0:4]) / d - uv[:, 0], (Xh @ L[4:8]) / d - uv[:, 1]]


def _reproj_jac(L, xyz, uv):
    n = len(xyz)
    Xh = np.c_[xyz, np.ones(n)]
    d = Xh[:, :3] @ L[8:11] + 1.0
    u, v = (Xh @ L[0:4]) / d, (Xh @ L[4:8]) / d
    J = np.zeros((2 * n, 11))
    J[:n, 0:4] = Xh / d[:, None]
    J[:n, 8:11] = -u[:, None] * xyz / d[:, None]
    J[n:, 4:8] = Xh / d[:, None]
    J[n:, 8:11] = -v[:, None] * xyz / d[:, None]
    return J


def refine_reprojection(L, xyz, uv, iters: int = 100) -> np.ndarray:
    """The 11 DLT parameters minimising the squared reprojection error (px²) from ``L``:
    Levenberg-Marquardt with the analytic Jacobian (Marquardt 1963: damping mu diag(J'J)),
    iterated until the cost stops falling (relative 1e-12) or the step vanishes - the minimum
    that ``scipy.optimize.least_squares(method="lm")`` reaches to its tolerance
    (tests/test_dlt.py; hand-written for the start-up cost of scipy.optimize, ~0.25 s a trial)."""
    xyz = np.asarray(xyz, float)
    uv = np.asarray(uv, float)
    n = len(xyz)
    Xh = np.ones((n, 4))
    Xh[:, :3] = xyz

    def resid(L):
        d = xyz @ L[8:11] + 1.0
        return np.concatenate([(Xh @ L[0:4]) / d - uv[:, 0], (Xh @ L[4:8]) / d - uv[:, 1]])

    def jac(L):
        d = xyz @ L[8:11] + 1.0
        u, v = (Xh @ L[0:4]) / d, (Xh @ L[4:8]) / d
        J = np.zeros((2 * n, 11))
        J[:n, 0:4] = Xh / d[:, None]
        J[:n, 8:11] = -u[:, None] * xyz / d[:, None]
        J[n:, 4:8] = J[:n, 0:4]
        J[n:, 8:11] = -v[:, None] * xyz / d[:, None]
        return J

    L = np.asarray(L, float).copy()
    r = resid(L)
    cost = float(r @ r)
    mu = 1e-3
    for _ in range(iters):
        J = jac(L)
        A, g = J.T @ J, J.T @ r
        D = np.diag(np.maximum(np.diag(A), 1e-300))
        while True:
            try:
                step = -np.linalg.solve(A + mu * D, g)
            except np.linalg.LinAlgError:
                step = np.full_like(L, np.nan)
            if np.all(np.abs(step) <= 1e-13 * np.abs(L).max()):
                return L                                     # converged: nothing left to move
            rn = resid(L + step)
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn <= cost:
                break
            mu *= 10.0
            if mu > 1e12:
                return L
        done = cost - cn <= 1e-12 * cost
        L, r, cost = L + step, rn, cn
        mu = max(mu / 10.0, 1e-12)
        if done:
            break
    return L


def calibrate_camera(name: str, ids, xyz_m, uv_px, *, refine: bool = True,
                     distortion_terms: int = 0,
                     warn_condition: float = WARN_CONDITION) -> DltCamera:
    """DLT parameters of one camera from control points ``xyz_m`` (N, 3) m seen at ``uv_px``
    (N, 2) px (rows with NaN are ignored). Raises InputError for < 6, collinear or coplanar
    points; warns (PoorlySpreadWarning) with the condition number when poorly spread.
    ``distortion_terms`` (0, 1 or 2) adds radial lens distortion k1 (, k2), fitted with the
    DLT parameters by minimising the reprojection error."""
    xyz = np.asarray(xyz_m, float)
    uv = np.asarray(uv_px, float)
    ids = tuple(str(i) for i in ids)
    if xyz.shape != (len(ids), 3) or uv.shape != (len(ids), 2):
        raise InputError(f"camera {name}: {len(ids)} ids, xyz {xyz.shape}, uv {uv.shape}: "
                         f"expected (N, 3) and (N, 2)")
    if distortion_terms not in (0, 1, 2):
        raise InputError(f"camera {name}: distortion_terms must be 0, 1 or 2")
    ok = np.all(np.isfinite(xyz), axis=1) & np.all(np.isfinite(uv), axis=1)
    xyz, uv, ids = xyz[ok], uv[ok], tuple(i for i, k in zip(ids, ok) if k)
    _check_geometry(name, xyz)
    P, cond = _linear_dlt(xyz, uv)
    if abs(P[2, 3]) < 1e-12 * np.abs(P).max():
        raise InputError(f"camera {name}: the trial origin lies in the camera's principal plane;"
                         f" the 11-parameter DLT cannot represent it (move the origin)")
    if cond > warn_condition:
        warnings.warn(f"camera {name}: control points poorly spread, DLT condition number "
                      f"{cond:.3g} > {warn_condition:.3g}: expect large reconstruction errors "
                      f"(spread the points in depth and over the image)",
                      PoorlySpreadWarning, stacklevel=2)
    L = (P / P[2, 3]).ravel()[:11]
    k = np.zeros(distortion_terms)
    c, s = _principal(L)
    if distortion_terms and len(ids) >= 7 + distortion_terms:
        def fun(x):
            ideal = _reproj_residual(x[:11], xyz, np.zeros_like(uv)).reshape(2, -1).T
            pred = _distort(ideal, x[11:], c, s)
            return (pred - uv).T.ravel()
        from scipy.optimize import least_squares
        sol = least_squares(fun, np.r_[L, k], method="lm", x_scale="jac")
        if np.all(np.isfinite(sol.x)):
            L, k = sol.x[:11], sol.x[11:]
    elif refine and len(ids) >= 7:
        Lr = refine_reprojection(L, xyz, uv)
        if np.all(np.isfinite(Lr)):
            L = Lr
    cam = DltCamera(name, L, ids, np.zeros(len(ids)), cond, k, c, s)
    return dataclasses.replace(cam, residual_px=np.linalg.norm(cam.project(xyz) - uv, axis=1))


def calibrate(control_points, cameras, *, exclude=(), refine: bool = True,
              distortion_terms: int = 0,
              warn_condition: float = WARN_CONDITION) -> dict[str, DltCamera]:
    """Calibrate every camera of a trial.

    control_points: ``skimsk.trial.ControlPoints`` (ids, xyz_m); cameras: iterable of
    ``skimsk.trial.Camera`` (name, control_ids, control_uv_px). ``exclude``: control point ids
    left out (held out for accuracy checks)."""
    index = {cid: i for i, cid in enumerate(control_points.ids)}
    excl = set(exclude)
    out = {}
    for cam in cameras:
        unknown = [c for c in cam.control_ids if c not in index]
        if unknown:
            raise InputError(f"camera {cam.name}: image points of unknown control points "
                             f"{unknown[:5]} (not in the control point list)")
        keep = [j for j, c in enumerate(cam.control_ids) if c not in excl]
        ids = [cam.control_ids[j] for j in keep]
        xyz = control_points.xyz_m[[index[c] for c in ids]].reshape(-1, 3)
        out[cam.name] = calibrate_camera(cam.name, ids, xyz, cam.control_uv_px[keep],
                                         refine=refine, distortion_terms=distortion_terms,
                                         warn_condition=warn_condition)
    return out


# ---------------------------------------------------------------------------------------------
# reconstruction

def _solve_points(Ls: np.ndarray, uv: np.ndarray, use: np.ndarray, iters: int = 3):
    """Batched weighted linear triangulation. Ls (C, 11), uv (C, N, 2), use (C, N) bool.
    Returns xyz (N, 3) (NaN where < 2 cameras)."""
    C, N = use.shape
    u, v = np.where(use, uv[..., 0], 0.0), np.where(use, uv[..., 1], 0.0)
    L = Ls[:, None, :]
    # rows: (C, N, 2, 3), rhs (C, N, 2)
    A = np.stack([L[..., 0:3] - u[..., None] * L[..., 8:11],
                  L[..., 4:7] - v[..., None] * L[..., 8:11]], axis=2)
    b = np.stack([u - L[..., 3], v - L[..., 7]], axis=2)
    w = use.astype(float)
    good = use.sum(axis=0) >= 2
    xyz = np.full((N, 3), np.nan)
    for _ in range(iters):
        Aw = A * w[..., None, None]
        M = np.einsum("cnri,cnrj->nij", Aw, Aw)
        r = np.einsum("cnri,cnr->ni", Aw, b * w[..., None])
        M[~good] = np.eye(3)
        r[~good] = 0.0
        sol = np.linalg.solve(M, r[..., None])[..., 0]
        den = np.einsum("cj,nj->cn", Ls[:, 8:11], sol) + 1.0
        w = np.where(use, 1.0 / np.where(np.abs(den) > 1e-9, den, 1e-9), 0.0)
        xyz = sol
    xyz[~good] = np.nan
    return xyz


def _reproj_errors(Ls, xyz, uv):
    """(C, N) pixel distance between projection of xyz (N, 3) and uv (C, N, 2)."""
    Xh = np.c_[xyz, np.ones(len(xyz))]
    P = np.concatenate([Ls, np.ones((len(Ls), 1))], axis=1).reshape(-1, 3, 4)
    h = np.einsum("cij,nj->cni", P, Xh)
    return np.linalg.norm(h[..., :2] / h[..., 2:3] - uv, axis=-1)


def _ray_distance(cams_P, xyz, uv, use):
    """RMS distance (m) from each point to the rays of the cameras used: (N,)."""
    C = np.stack([-np.linalg.solve(P[:, :3], P[:, 3]) for P in cams_P])      # (C, 3)
    Minv = np.stack([np.linalg.inv(P[:, :3]) for P in cams_P])                # (C, 3, 3)
    uvh = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)
    d = np.einsum("cij,cnj->cni", Minv, uvh)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    rel = xyz[None] - C[:, None]
    perp = rel - np.sum(rel * d, axis=-1, keepdims=True) * d
    dist2 = np.where(use, np.sum(perp ** 2, axis=-1), 0.0)
    n = use.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(dist2.sum(axis=0) / n)


@dataclass(frozen=True)
class Reconstruction:
    """3D keypoints from DLT (unsmoothed) and what happened to each observation.

    used / dropped: (C, T, K) camera c used for / dropped from keypoint k at frame t (dropped =
    reprojection error above ``threshold_px``); missing (T, K): fewer than 2 cameras left."""

    trajectory: Trajectory          # xyz_m (T, K, 3), residual_m = RMS ray distance
    cameras: tuple[str, ...]
    residual_px: np.ndarray         # (T, K) RMS reprojection error over used cameras
    used: np.ndarray
    dropped: np.ndarray
    threshold_px: float
    camera_error_px: np.ndarray = field(repr=False, default=None)  # (C, T, K), NaN if unseen

    @property
    def missing(self) -> np.ndarray:
        return self.trajectory.missing

    @property
    def n_cameras(self) -> np.ndarray:
        return self.used.sum(axis=0)

    def summary(self) -> dict:
        T, K = self.missing.shape
        names = self.trajectory.names
        return {
            "frames": T, "keypoints": K, "threshold_px": self.threshold_px,
            "missing": int(self.missing.sum()),
            "missing_per_keypoint": {n: int(m) for n, m in zip(names, self.missing.sum(0))},
            "dropped_per_camera": {c: int(d) for c, d in zip(self.cameras,
                                                              self.dropped.sum((1, 2)))},
            "rms_residual_px": float(np.sqrt(np.nanmean(self.residual_px ** 2))),
            "rms_residual_m": float(np.sqrt(np.nanmean(self.trajectory.residual_m ** 2))),
        }


def triangulate(cameras, uv_px, *, threshold_px: float = np.inf):
    """Triangulate points seen by several cameras: ``uv_px`` (C, N, 2) px, NaN = not seen.

    Returns (xyz (N, 3) m, used (C, N), dropped (C, N), errors (C, N) px)."""
    cams = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    Ls = np.stack([c.L for c in cams])
    uv = np.asarray(uv_px, float)
    if uv.ndim != 3 or uv.shape[0] != len(cams) or uv.shape[2] != 2:
        raise InputError(f"triangulate: uv has shape {uv.shape}, expected ({len(cams)}, N, 2)")
    uv = np.stack([c.undistort(u) for c, u in zip(cams, uv)])
    seen = np.all(np.isfinite(uv), axis=-1)
    use = seen.copy()
    dropped = np.zeros_like(use)
    xyz = _solve_points(Ls, uv, use)
    for _ in range(len(cams)):
        err = np.where(use, _reproj_errors(Ls, np.nan_to_num(xyz), np.nan_to_num(uv)), -1.0)
        worst = np.argmax(err, axis=0)
        werr = err[worst, np.arange(err.shape[1])]
        bad = np.flatnonzero((werr > threshold_px) & (use.sum(axis=0) >= 2))
        if bad.size == 0:
            break
        use[worst[bad], bad] = False
        dropped[worst[bad], bad] = True
        sub = _solve_points(Ls, uv[:, bad], use[:, bad])
        xyz[bad] = sub
    err = np.where(seen, _reproj_errors(Ls, np.nan_to_num(xyz), np.nan_to_num(uv)), np.nan)
    err[:, np.isnan(xyz[:, 0])] = np.nan
    return xyz, use & ~np.isnan(xyz[:, 0])[None], dropped, err


def reconstruct(cameras, keypoints: Keypoints, *, threshold_px: float = 5.0) -> Reconstruction:
    """3D keypoints from the 2D keypoints of calibrated cameras (dict name -> DltCamera, which
    must contain every camera of ``keypoints``)."""
    cams = cameras if isinstance(cameras, dict) else {c.name: c for c in cameras}
    unknown = [c for c in keypoints.cameras if c not in cams]
    if unknown:
        raise InputError(f"reconstruct: keypoints of camera(s) {unknown} that are not "
                         f"calibrated (calibrated: {sorted(cams)})")
    if not threshold_px > 0:
        raise InputError(f"reconstruct: threshold_px must be > 0, got {threshold_px}")
    order = [cams[c] for c in keypoints.cameras]
    C, T, K, _ = keypoints.uv_px.shape
    uv = keypoints.uv_px.reshape(C, T * K, 2)
    xyz, used, dropped, err = triangulate(order, uv, threshold_px=threshold_px)
    with np.errstate(invalid="ignore"):
        res_px = np.sqrt(np.nansum(np.where(used, err, 0.0) ** 2, axis=0) / used.sum(axis=0))
    uv_ideal = np.stack([c.undistort(u) for c, u in zip(order, uv)])
    res_m = _ray_distance([c.P for c in order], np.nan_to_num(xyz), np.nan_to_num(uv_ideal),
                          used)
    res_px[np.isnan(xyz[:, 0])] = np.nan
    res_m[np.isnan(xyz[:, 0])] = np.nan
    traj = Trajectory(keypoints.names, np.asarray(keypoints.time_s), xyz.reshape(T, K, 3),
                      "trial", residual_m=res_m.reshape(T, K),
                      meta={"source": "DLT reconstruction", "cameras": list(keypoints.cameras)})
    return Reconstruction(traj, tuple(keypoints.cameras), res_px.reshape(T, K),
                          used.reshape(C, T, K), dropped.reshape(C, T, K), float(threshold_px),
                          err.reshape(C, T, K))


# ---------------------------------------------------------------------------------------------
# accuracy on withheld control points

@dataclass(frozen=True)
class HoldoutResult:
    """3D error of control points withheld from calibration. error_m (n, 3) = reconstructed -
    surveyed; ids of the points that >= 2 cameras saw; unseen: withheld but not reconstructable."""

    ids: tuple[str, ...]
    error_m: np.ndarray
    unseen: tuple[str, ...]
    n_calibration: int

    @property
    def distance_m(self) -> np.ndarray:
        return np.linalg.norm(self.error_m, axis=1)

    @property
    def mean_m(self) -> float:
        return float(self.distance_m.mean())

    @property
    def max_m(self) -> float:
        return float(self.distance_m.max())


def _image_points(control_points, cameras, ids):
    uv = np.full((len(cameras), len(ids), 2), np.nan)
    pos = {c: i for i, c in enumerate(ids)}
    for ci, cam in enumerate(cameras):
        for j, cid in enumerate(cam.control_ids):
            if cid in pos:
                uv[ci, pos[cid]] = cam.control_uv_px[j]
    return uv


def leave_k_out(control_points, cameras, holdout_ids, **calib_kw) -> HoldoutResult:
    """Calibrate without ``holdout_ids`` and reconstruct them (errors vs the survey)."""
    cameras = list(cameras)
    holdout_ids = [str(i) for i in holdout_ids]
    index = {cid: i for i, cid in enumerate(control_points.ids)}
    unknown = [i for i in holdout_ids if i not in index]
    if unknown:
        raise InputError(f"leave_k_out: unknown control points {unknown}")
    cal = calibrate(control_points, cameras, exclude=holdout_ids, **calib_kw)
    uv = _image_points(control_points, cameras, holdout_ids)
    xyz, *_ = triangulate([cal[c.name] for c in cameras], uv)
    ok = np.isfinite(xyz[:, 0])
    surveyed = control_points.xyz_m[[index[i] for i in holdout_ids]]
    n_cal = len(control_points.ids) - len(holdout_ids)
    return HoldoutResult(tuple(i for i, k in zip(holdout_ids, ok) if k), (xyz - surveyed)[ok],
                         tuple(i for i, k in zip(holdout_ids, ok) if not k), n_cal)


def cross_validate(control_points, cameras, k: int = 8, seed: int = 0,
                   **calib_kw) -> HoldoutResult:
    """Leave-k-out over a random partition of all control points into folds of k: every point
    is withheld once. Returns the pooled errors."""
    ids = list(control_points.ids)
    if not 1 <= k < len(ids):
        raise InputError(f"cross_validate: k = {k} must be in 1..{len(ids) - 1}")
    perm = np.random.default_rng(seed).permutation(len(ids))
    folds = [perm[i:i + k] for i in range(0, len(ids), k)]
    got, err, unseen = [], [], []
    for f in folds:
        r = leave_k_out(control_points, cameras, [ids[i] for i in f], **calib_kw)
        got += r.ids
        err.append(r.error_m)
        unseen += r.unseen
    return HoldoutResult(tuple(got), np.concatenate(err), tuple(unseen), len(ids) - k)
