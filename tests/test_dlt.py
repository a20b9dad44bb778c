"""DLT calibration and reconstruction against the synthetic rig's known cameras and points."""
import json
import warnings

import numpy as np
import pytest

from skimsk.video import dlt as dlt
from skimsk.video import rig as R
from skimsk.errors import InputError
from skimsk.trial import KEYPOINTS, Camera, ControlPoints
from skimsk.types import Keypoints


@pytest.fixture(scope="module")
def rig():
    return R.make_rig(0)


def _exact_cameras(rig):
    return R.rig_cameras(rig, noise_px=0.0)


def _exact_cp(rig):
    return ControlPoints(rig.control_ids, rig.control_true_m, rig.control_kind)


def test_noise_free_calibration_recovers_the_projection_matrix(rig):
    cal = dlt.calibrate(_exact_cp(rig), _exact_cameras(rig))
    for cam in rig.cameras:
        P = cam.P / cam.P[2, 3]
        assert np.allclose(cal[cam.name].P, P, rtol=1e-6, atol=1e-9 * np.abs(P).max())
        assert cal[cam.name].max_px < 1e-6
        assert np.allclose(cal[cam.name].center_m, cam.center_m, atol=1e-6)


def test_noise_free_reconstruction_is_exact(rig):
    cal = dlt.calibrate(_exact_cp(rig), _exact_cameras(rig))
    t = np.arange(20) / 100
    truth = R.skier_motion(t)
    kp = Keypoints(tuple(c.name for c in rig.cameras), KEYPOINTS, t,
                   R.project(rig, truth, noise_px=0.0))
    rec = dlt.reconstruct(cal, kp)
    assert np.max(np.abs(rec.trajectory.xyz_m - truth)) < 1e-6
    assert np.nanmax(rec.trajectory.residual_m) < 1e-6
    assert np.nanmax(rec.residual_px) < 1e-6


def test_leave_k_out_noise_free_and_with_noise(rig):
    ex = dlt.cross_validate(_exact_cp(rig), _exact_cameras(rig), k=8)
    assert len(ex.ids) == 112 and ex.max_m < 1e-6
    noisy = dlt.leave_k_out(rig.control_points(), R.rig_cameras(rig, noise_px=1.0, rng=5),
                            rig.control_ids[:8])
    assert noisy.n_calibration == 104 and len(noisy.ids) == 8
    # 1 px at ~0.7 cm/px with 4 cameras, plus 3-5 mm survey error: about a centimetre
    assert 0.002 < noisy.mean_m < 0.02


def test_too_few_points(rig):
    X = rig.control_true_m[:5]
    uv, _ = rig.cameras[0].project(X)
    with pytest.raises(InputError, match="only 5 control points.*at least 6"):
        dlt.calibrate_camera("camA", range(5), X, uv)


def test_coplanar_points(rig):
    X = rig.control_true_m[:56]                      # pole bottoms: all on the plain slope
    uv, _ = rig.cameras[0].project(X)
    with pytest.raises(InputError, match="camA.*coplanar"):
        dlt.calibrate_camera("camA", range(56), X, uv)


def test_nearly_collinear_points(rig):
    rng = np.random.default_rng(0)
    s = rng.uniform(-8, 8, 20)
    X = np.c_[s, 0.3 * s, 0.01 * rng.standard_normal(20) + 1.0] + \
        0.01 * rng.standard_normal((20, 3))
    uv, _ = rig.cameras[0].project(X)
    with pytest.raises(InputError, match="collinear"):
        dlt.calibrate_camera("camA", range(20), X, uv)


def test_poorly_spread_points_warn_with_condition_number(rig):
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-8, 8, 40), rng.uniform(-5, 5, 40), rng.uniform(0, 0.05, 40)]
    uv, _ = rig.cameras[0].project(X)
    with pytest.warns(dlt.PoorlySpreadWarning, match="condition number [0-9.e+]+ > 300"):
        cam = dlt.calibrate_camera("camA", range(40), X, uv)
    assert cam.condition > dlt.WARN_CONDITION
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        good = dlt.calibrate_camera("camA", rig.control_ids, rig.control_true_m,
                                    rig.cameras[0].project(rig.control_true_m)[0])
    assert good.condition < dlt.WARN_CONDITION


def test_unknown_camera_and_unknown_control_point(rig):
    cal = dlt.calibrate(_exact_cp(rig), _exact_cameras(rig))
    kp = Keypoints(("cam1", "cam9"), ("a",), np.zeros(1), np.zeros((2, 1, 1, 2)))
    with pytest.raises(InputError, match="cam9.*not calibrated"):
        dlt.reconstruct(cal, kp)
    bad = Camera("camX", 100, 100, ("P01b", "nope"), np.zeros((2, 2)))
    with pytest.raises(InputError, match="camX.*unknown control points.*nope"):
        dlt.calibrate(_exact_cp(rig), [bad])


def test_outlier_camera_is_dropped_and_recorded(rig):
    cal = dlt.calibrate(_exact_cp(rig), _exact_cameras(rig))
    t = np.arange(30) / 100
    truth = R.skier_motion(t)
    uv = R.project(rig, truth, noise_px=0.5, rng=3)
    uv[2, 10:20, 5] += 40.0                          # cam3 mis-digitized elbow_l, 10 frames
    uv[:2, 25, 7] = np.nan                           # wrist_l at frame 25: only cam3, cam4 ...
    uv[3, 25, 7] += 40.0                             # ... and cam4 is wrong -> missing
    kp = Keypoints(tuple(c.name for c in rig.cameras), KEYPOINTS, t, uv)
    rec = dlt.reconstruct(cal, kp, threshold_px=5.0)
    assert rec.dropped[2, 10:20, 5].all()
    assert rec.dropped.sum() == 11
    assert np.max(np.linalg.norm(rec.trajectory.xyz_m[10:20, 5] - truth[10:20, 5], axis=-1)) < 0.02
    assert rec.missing[25, 7] and rec.missing.sum() == 1
    assert rec.summary()["dropped_per_camera"]["cam3"] == 10


def test_thirty_percent_occlusion_reconstructs_exactly_the_points_seen_twice(rig):
    cal = dlt.calibrate(rig.control_points(), R.rig_cameras(rig, noise_px=1.0, rng=1))
    trial, truth = R.rig_trial(rig, 100, noise_px=1.0, occlusion=0.3, seed=7)
    rec = dlt.reconstruct(cal, trial.keypoints, threshold_px=8.0)
    seen2 = trial.keypoints.seen.sum(axis=0) >= 2
    assert (~seen2).sum() > 50                       # the test exercises missing points
    assert np.array_equal(~rec.missing, seen2)
    assert np.all(np.isnan(rec.trajectory.xyz_m[~seen2]))
    err = np.linalg.norm(rec.trajectory.xyz_m[seen2] - truth[seen2], axis=-1)
    assert np.sqrt(np.mean(err ** 2)) < 0.03
    assert rec.summary()["missing"] == int((~seen2).sum())


def test_cli_writes_trc_report_and_plot(rig, tmp_path, capsys):
    from skimsk.cli import main
    from skimsk.io.trc import read_trc
    from skimsk.trial import write_trial
    trial, truth = R.rig_trial(rig, 80, noise_px=1.0, occlusion=0.1, seed=2)
    write_trial(tmp_path / "t", trial)
    setup = tmp_path / "setup.toml"
    setup.write_text('[dlt]\nthreshold_px = 6.0\nholdout_k = 8\noutput_dir = "out"\n')
    assert main(["dlt", str(tmp_path / "t"), "--setup", str(setup)]) == 0
    out = tmp_path / "out"
    traj = read_trc(out / "keypoints3d.trc")
    assert traj.names == KEYPOINTS
    ok = ~traj.missing
    err = np.linalg.norm(traj.xyz_m[ok] - truth[ok], axis=-1)
    assert np.sqrt(np.mean(err ** 2)) < 0.02
    rep = json.loads((out / "dlt_report.json").read_text())
    assert set(rep["cameras"]) == {"cam1", "cam2", "cam3", "cam4"}
    assert rep["settings"]["threshold_px"] == 6.0 and rep["holdout"]["n_points"] == 112
    assert (out / "dlt_report.png").stat().st_size > 10000
    assert "leave-8-out" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text("[dlt]\nthreshhold_px = 3\n")
    assert main(["dlt", str(tmp_path / "t"), "--setup", str(bad)]) == 1
    assert "unknown [dlt] settings ['threshhold_px']" in capsys.readouterr().err


def test_radial_distortion_terms(rig):
    # cameras with barrel distortion (up to ~35 px at the image corners), 0.3 px noise
    rng = np.random.default_rng(0)
    cams = []
    for c in rig.cameras:
        uv, _ = c.project(rig.control_true_m)
        uvd = dlt._distort(uv, [-0.08, 0.02], c.K[:2, 2], c.K[0, 0])
        cams.append(Camera(c.name, c.width_px, c.height_px, rig.control_ids,
                           uvd + 0.3 * rng.standard_normal(uv.shape)))
    cp = _exact_cp(rig)
    plain = dlt.cross_validate(cp, cams, k=8)
    with_k = dlt.cross_validate(cp, cams, k=8, distortion_terms=2)
    cal = dlt.calibrate(cp, cams, distortion_terms=2)
    assert all(c.rms_px < 0.5 for c in cal.values())           # ~ sqrt(2) * 0.3 px
    assert plain.mean_m > 5 * with_k.mean_m and with_k.mean_m < 0.004
    # undistort inverts project's distortion
    cam = cal["cam1"]
    uv = cam.project(rig.control_true_m[:5])
    ideal = cam.P @ np.c_[rig.control_true_m[:5], np.ones(5)].T
    assert np.allclose(cam.undistort(uv), (ideal[:2] / ideal[2]).T, atol=1e-6)


def test_reprojection_refinement_matches_scipy_levenberg_marquardt(rig):
    """dlt.refine_reprojection (hand-written, for scipy.optimize's start-up cost) reaches the
    minimum that scipy's MINPACK Levenberg-Marquardt reaches, from the same linear DLT start."""
    from scipy.optimize import least_squares
    cp = _exact_cp(rig)
    for cam in R.rig_cameras(rig, noise_px=1.5, rng=np.random.default_rng(4)):
        idx = [list(cp.ids).index(c) for c in cam.control_ids]
        xyz, uv = cp.xyz_m[idx], cam.control_uv_px
        P, _ = dlt._linear_dlt(xyz, uv)
        L0 = (P / P[2, 3]).ravel()[:11]
        ref = least_squares(dlt._reproj_residual, L0, jac=dlt._reproj_jac, args=(xyz, uv),
                            method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        got = dlt.refine_reprojection(L0, xyz, uv)
        def cost(L, xyz=xyz, uv=uv):
            return float(np.sum(dlt._reproj_residual(L, xyz, uv) ** 2))
        assert cost(got) <= cost(ref) * (1 + 1e-12)
        assert cost(got) < cost(L0)
        # the same projection: reprojected control points within a micro-pixel
        np.testing.assert_allclose(dlt._reproj_residual(got, xyz, uv),
                                   dlt._reproj_residual(ref, xyz, uv), rtol=0, atol=1e-6)
