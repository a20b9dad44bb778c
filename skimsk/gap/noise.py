"""Noise floors of the gap map from the measurement chain (issue 13 item 3).

A channel's floor is the RMS its residual would have on a trial without any gap: what the chain's
own noise leaves after the chain's own smoothing.

- Keypoints (kinematic stage): the DLT triangulation's covariance per point and frame,
  sigma_px² (J^T J)^-1 with J the 2C x 3 Jacobian of the C cameras' projections that were used
  (Hartley & Zisserman 2004 sec. 5.2), sigma_px² the pooled reprojection variance with its
  degrees of freedom (2C - 3 per point); then through the keypoint spline, whose noise gain is
  sqrt(mean |H(f)|²) over [0, fs/2] with H = 1 / (1 + (f / f_half)^6), f_half the spline's
  half-gain frequency of that keypoint and axis (:mod:`skimsk.video.smooth`).
- Dynamic channels: (1) the plates' own white noise through the common low-pass (the pipeline's
  second-difference estimate on the raw plates); (2) the keypoints' noise through inverse
  kinematics (linearized: dq = (J^T W J)^+ J^T W dp with the IK's keypoint weights W) into the
  residual: force m J_com dq'' and moment A_G,ang dq'' (centroidal momentum matrix; Orin & Goswami
  2008) + sum_i F_i x (J_p,i - J_com) dq (the measured forces' lever arms about the moving COM),
  with dq'' and dq the keypoint noise through the spline and the common low-pass (acceleration
  gain sqrt(mean |H|² (2 pi f)^4), position gain sqrt(mean |H|²)). The two add in quadrature.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class KeypointNoise:
    """Per keypoint: ``cov_m2`` (T, K, 3, 3) triangulation covariance of the raw 3D keypoint
    (NaN where missing); ``cutoff_hz`` (K, 3) half-gain frequency of its smoothing spline
    (NaN: not smoothed); ``sigma_px`` the pooled reprojection noise; ``rate_hz`` video rate."""

    names: tuple
    cov_m2: np.ndarray
    cutoff_hz: np.ndarray
    sigma_px: float
    rate_hz: float

    def smoothed_sd_m(self) -> np.ndarray:
        """(K, 3) RMS over frames of the smoothed keypoints' noise per axis (m)."""
        var = np.nanmean(np.diagonal(self.cov_m2, axis1=-2, axis2=-1), axis=0)     # (K, 3)
        g = np.vectorize(lambda f: position_gain(self.rate_hz, f))(self.cutoff_hz)
        return np.sqrt(var) * np.where(np.isfinite(g), g, 1.0)


def _freq(rate_hz, n=4001):
    return np.linspace(0.0, 0.5 * rate_hz, n)


def spline_gain2(f, f_half):
    """|H|² of a quintic smoothing spline with half-gain frequency f_half (Hz)."""
    return 1.0 / (1.0 + (np.asarray(f) / f_half) ** 6) ** 2


def iir_gain2(f, rate_hz, cutoff_hz):
    """|H|² of the common low-pass run forward and backward (OpenSim's IIR, :mod:`skimsk.dynamics.kinfilter`)."""
    from ..dynamics.kinfilter import opensim_iir_coefficients
    from ..video.iir import freqz
    b, a = opensim_iir_coefficients(rate_hz, cutoff_hz)
    h = freqz(b, a, 2 * np.pi * np.asarray(f) / rate_hz)
    return np.abs(h) ** 4


def position_gain(rate_hz, f_half, cutoff_hz=None) -> float:
    """RMS gain on white noise of the spline (and the common low-pass when given)."""
    if not np.isfinite(f_half):
        return float("nan")
    f = _freq(rate_hz)
    H2 = spline_gain2(f, f_half) * (1.0 if cutoff_hz is None else iir_gain2(f, rate_hz, cutoff_hz))
    return float(np.sqrt(np.mean(H2)))


def acceleration_gain(rate_hz, f_half, cutoff_hz=None) -> float:
    """RMS gain (1/s²) on white noise of the second derivative after the smoothing chain."""
    f = _freq(rate_hz)
    H2 = spline_gain2(f, f_half) * (1.0 if cutoff_hz is None else iir_gain2(f, rate_hz, cutoff_hz))
    return float(np.sqrt(np.mean(H2 * (2 * np.pi * f) ** 4)))


def keypoint_noise(dlt_outputs) -> KeypointNoise:
    """:class:`KeypointNoise` of a DLT reconstruction (:func:`skimsk.video.cli.process_trial`)."""
    rec = dlt_outputs.reconstruction
    cams = [dlt_outputs.cameras[c] for c in rec.cameras]
    P = np.stack([c.P for c in cams])                                # (C, 3, 4)
    X = rec.trajectory.xyz_m                                         # (T, K, 3) raw
    used = rec.used                                                  # (C, T, K)
    T, K, _ = X.shape
    Xh = np.concatenate([np.nan_to_num(X), np.ones((T, K, 1))], axis=-1)
    h = np.einsum("cij,tkj->ctki", P, Xh)                            # (C, T, K, 3)
    uv = h[..., :2] / h[..., 2:3]
    J = (P[:, None, None, :2, :3] - uv[..., None] * P[:, None, None, 2:3, :3]) / h[..., 2:3, None]
    J = np.where(used[..., None, None], J, 0.0)                      # (C, T, K, 2, 3)
    M = np.einsum("ctkri,ctkrj->tkij", J, J)
    n = used.sum(axis=0)
    ok = (n >= 2) & np.all(np.isfinite(X), axis=-1)
    M[~ok] = np.eye(3)
    err = np.where(used, np.nan_to_num(rec.camera_error_px), 0.0) if rec.camera_error_px is not None \
        else None
    dof = float(np.sum(np.where(ok, 2 * n - 3, 0)))
    if err is not None and dof > 0:
        sigma = float(np.sqrt(np.sum(np.where(ok[None], err, 0.0) ** 2) / dof))
    else:
        sigma = float(np.sqrt(np.nanmean(rec.residual_px ** 2)))
    cov = sigma ** 2 * np.linalg.inv(M)
    cov[~ok] = np.nan
    sm = getattr(dlt_outputs, "smoothed", None)
    fc = np.full((K, 3), np.nan)
    if sm is not None and "smoothing" in (sm.meta or {}):
        fc = np.asarray(sm.meta["smoothing"]["cutoff_hz"], float).reshape(K, 3)
    t = np.asarray(rec.trajectory.time_s, float)
    return KeypointNoise(tuple(rec.trajectory.names), cov, fc, sigma,
                         1.0 / float(np.median(np.diff(t))))


def kinematic_floor(case, kn: KeypointNoise) -> np.ndarray:
    """(3 K_case,) noise floor (m) of the case's kinematic channels (marker_x/y/z)."""
    sd = kn.smoothed_sd_m()
    out = []
    for n, _ in case.marker_frames():
        out += list(sd[kn.names.index(n)]) if n in kn.names else [np.nan] * 3
    return np.asarray(out, float)


def dynamic_floor(case, kn: KeypointNoise, weights: dict | None = None,
                  default_weight: float = 1.0) -> np.ndarray:
    """(6,) RMS over the frames of the dynamic channels' noise (N, N·m) from the keypoints'
    noise through IK and inverse dynamics (module doc); ``weights``: the IK's keypoint weights."""
    weights = weights or {}
    pm = case.pin_model
    data = pm.createData()
    fr = case.marker_frames()
    idx = [kn.names.index(n) if n in kn.names else -1 for n, _ in fr]
    w = np.array([weights.get(n, default_weight) if i >= 0 else 0.0
                  for (n, _), i in zip(fr, idx)])
    T, nv = case.time_s.size, pm.nv
    fh = float(np.nanmedian(kn.cutoff_hz)) if np.isfinite(kn.cutoff_hz).any() else 0.45 * kn.rate_hz
    gp = position_gain(kn.rate_hz, fh, case.cutoff_hz)
    ga = acceleration_gain(kn.rate_hz, fh, case.cutoff_hz)
    # measured forces: world force and the application point's frame + offset
    from ..dynamics.loads import PlateForce, body_frame_id
    plates = [ld for ld in case.loads if isinstance(ld, PlateForce)]
    Fw = [np.asarray(ld.wrenches(pm, case.time_s, case.q, case.v, case.a))[:, :3] for ld in plates]
    pf = [(body_frame_id(pm, ld.body), ld.placement.translation) for ld in plates]
    m = case.mass_kg
    # keypoint covariance on the case's frames (nearest video frame)
    kt = np.asarray(np.round((case.time_s - case.time_s[0]) * kn.rate_hz), int)
    use = [j for j, (i, wi) in enumerate(zip(idx, w)) if i >= 0 and wi > 0]
    fids = [fr[j][1] for j in use]
    C = kn.cov_m2[np.minimum(kt, kn.cov_m2.shape[0] - 1)][:, [idx[j] for j in use]]  # (T, n, 3, 3)
    ok = np.all(np.isfinite(C), axis=(2, 3))                                   # (T, n)
    wk = np.where(ok, w[use][None], 0.0)
    C = np.where(ok[..., None, None], C, 0.0)
    # the Jacobians per frame (Pinocchio), the algebra batched over the frames
    Jm = np.empty((T, len(use), 3, nv))
    Jc, Ag = np.empty((T, 3, nv)), np.empty((T, 3, nv))
    Gp = np.zeros((T, 6, nv))
    for k in range(T):
        q = case.q[k]
        pin.computeJointJacobians(pm, data, q)
        pin.framesForwardKinematics(pm, data, q)
        for j, fid in enumerate(fids):
            Jm[k, j] = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        Jc[k] = pin.jacobianCenterOfMass(pm, data, q, False)
        Ag[k] = pin.computeCentroidalMap(pm, data, q)[3:]
        for F, (fid, r) in zip(Fw, pf):
            Jf = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            R = data.oMf[fid].rotation
            Jp = Jf[:3] - pin.skew(R @ r) @ Jf[3:]
            Gp[k, 3:] += pin.skew(F[k]) @ (Jp - Jc[k])
    # dq = A dp, A = (J^T W J)^+ J^T W: Sq = A Sp A^T = H^+ (sum_j w_j² J_j^T C_j J_j) H^+^T
    n3 = 3 * len(use)
    WJ = (wk[:, :, None, None] * Jm).reshape(T, n3, nv)
    H = np.swapaxes(WJ, 1, 2) @ Jm.reshape(T, n3, nv)
    Hp = np.linalg.pinv(H, rcond=1e-9)
    N = np.swapaxes(WJ, 1, 2) @ (wk[:, :, None, None] * (C @ Jm)).reshape(T, n3, nv)
    Sq = Hp @ N @ np.swapaxes(Hp, 1, 2)
    Ga = np.concatenate([m * Jc, Ag], axis=1)                                  # (T, 6, nv)
    var = ga ** 2 * np.sum((Ga @ Sq) * Ga, axis=2) + gp ** 2 * np.sum((Gp @ Sq) * Gp, axis=2)
    var[ok.sum(axis=1) < 3] = 0.0                 # fewer than 3 keypoints: IK undetermined
    return np.sqrt(np.mean(var, axis=0))
