"""skimsk.gap.noise.dynamic_floor (batched over the frames) against the keypoint noise carried
through IK frame by frame, plainly: dq = A dp, A = (J^T W J)^+ J^T W over the keypoints seen."""
from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pinocchio as pin

from skimsk.gap.noise import KeypointNoise, acceleration_gain, dynamic_floor, position_gain
from skimsk.gap.synthetic import synthetic_case
from skimsk.types import Trajectory

from conftest import ROOT

warnings.filterwarnings("ignore", category=UserWarning)


def _per_frame(case, kn, weights):
    pm = case.pin_model
    data = pm.createData()
    fr = case.marker_frames()
    m, T = case.mass_kg, case.time_s.size
    fh = float(np.nanmedian(kn.cutoff_hz))
    ga = acceleration_gain(kn.rate_hz, fh, case.cutoff_hz)
    var = np.zeros((T, 6))
    for k in range(T):
        pin.computeJointJacobians(pm, data, case.q[k])
        pin.framesForwardKinematics(pm, data, case.q[k])
        rows = [(weights[n], pin.getFrameJacobian(pm, data, f, pin.LOCAL_WORLD_ALIGNED)[:3],
                 kn.cov_m2[k, kn.names.index(n)]) for n, f in fr
                if np.all(np.isfinite(kn.cov_m2[k, kn.names.index(n)]))]
        if len(rows) < 3:
            continue
        J = np.concatenate([r for _, r, _ in rows])
        Wd = np.repeat([wi for wi, _, _ in rows], 3)
        A = np.linalg.pinv(J.T @ (Wd[:, None] * J), rcond=1e-9) @ (J.T * Wd)
        Sp = np.zeros((J.shape[0],) * 2)
        for j, (_, _, C) in enumerate(rows):
            Sp[3 * j:3 * j + 3, 3 * j:3 * j + 3] = C
        Sq = A @ Sp @ A.T
        Ga = np.vstack([m * pin.jacobianCenterOfMass(pm, data, case.q[k], False),
                        pin.computeCentroidalMap(pm, data, case.q[k])[3:]])
        var[k] = ga ** 2 * np.diag(Ga @ Sq @ Ga.T)
    return np.sqrt(np.mean(var, axis=0))


def test_dynamic_floor_equals_the_per_frame_propagation():
    from skimsk.model import load_model
    case, _ = synthetic_case(load_model(ROOT / "models" / "skier"), duration_s=0.5)
    names = tuple(case.model.markers)
    T, K = case.time_s.size, len(names)
    blank = Trajectory(names, case.time_s, np.zeros((T, K, 3)), "world")
    _, p = replace(case, markers=blank, _cache={}).marker_poses()
    case = replace(case, markers=Trajectory(names, case.time_s, p, "world"), _cache={})
    rng = np.random.default_rng(1)
    L = rng.normal(0.0, 3e-3, (T, K, 3, 3))
    cov = L @ np.swapaxes(L, -1, -2) + 1e-6 * np.eye(3)
    cov[rng.random((T, K)) < 0.3] = np.nan             # keypoints missing in some frames
    cov[5, 2:] = np.nan                                # a frame with 2 keypoints: no IK
    kn = KeypointNoise(names, cov, np.full((K, 3), 6.0), 1.0, 1.0 / float(np.diff(case.time_s)[0]))
    weights = {n: float(w) for n, w in zip(names, rng.uniform(0.5, 2.0, K))}
    got = dynamic_floor(case, kn, weights)
    np.testing.assert_allclose(got, _per_frame(case, kn, weights), rtol=1e-10, atol=0)
    assert np.all(got > 0)
    assert position_gain(kn.rate_hz, 6.0) > 0
