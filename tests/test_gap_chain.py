"""skimsk.gap (issue 13): trial ends padded by their trend, noise floors from the measurement
chain, exact box-constrained fits, the stage-ordered verdict, flags for implausible fits and the
unmeasured ski's free time course - each against an analytic case, Monte Carlo or scipy."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from skimsk.gap import GapCase, diagnose, equal_windows
from skimsk.gap.synthetic import synthetic_case
from skimsk.dynamics.loads import MeasuredForce
from skimsk.types import Trajectory

from conftest import ROOT

warnings.filterwarnings("ignore", category=UserWarning)


@pytest.fixture(scope="module")
def skier():
    from skimsk.model import load_model
    return load_model(ROOT / "models" / "skier")


def test_trend_pad_keeps_the_acceleration_at_the_ends():
    """A trial that starts and ends mid-motion (constant acceleration 8 m/s² + a slow wave):
    OpenSim's odd padding pulls the filtered acceleration towards 0 at the ends, the trend pad
    keeps it (analytic derivative as the reference)."""
    from skimsk.dynamics.kinfilter import process_coordinates
    t = np.arange(241) / 100.0
    q = (4.0 * t ** 2 + 0.05 * np.sin(2 * np.pi * 0.7 * t))[:, None]
    a_true = 8.0 - 0.05 * (2 * np.pi * 0.7) ** 2 * np.sin(2 * np.pi * 0.7 * t)
    ends = np.r_[0:5, 236:241]
    _, _, a_os = process_coordinates(t, q, 3.7, "opensim")
    _, _, a_tp = process_coordinates(t, q, 3.7, "extrapolated")
    assert np.abs(a_os[ends, 0] - a_true[ends]).max() > 4.0       # the bias the issue saw
    assert np.abs(a_tp[ends, 0] - a_true[ends]).max() < 0.5      # the wave's jerk is not fitted
    mid = slice(60, 180)                                          # same filter inside
    assert np.abs(a_tp[mid, 0] - a_os[mid, 0]).max() < 0.02


def test_end_margin_follows_the_cut_off():
    from skimsk.pipeline.turn import end_margin_s
    t = np.arange(300) / 100.0
    m2, m4 = end_margin_s(t, 2.0), end_margin_s(t, 4.0)
    assert 0.05 < m4 < m2 < 0.6
    assert m2 / m4 == pytest.approx(2.0, rel=0.15)               # ~ 1 / cut-off


def test_box_lsq_matches_scipy():
    from scipy.optimize import lsq_linear
    from skimsk.gap.fitting import box_lsq
    rng = np.random.default_rng(0)
    for _ in range(200):
        P = int(rng.integers(1, 9))
        A, b = rng.normal(size=(50, P)), 3 * rng.normal(size=50)
        lo, hi = -rng.random(P) * 0.3, rng.random(P) * 0.3
        x = box_lsq(A.T @ A, A.T @ b, lo, hi)
        ref = lsq_linear(A, b, bounds=(lo, hi)).x
        assert np.all(x >= lo) and np.all(x <= hi)
        assert np.sum((A @ x - b) ** 2) <= np.sum((A @ ref - b) ** 2) * (1 + 1e-9) + 1e-12


def test_keypoint_covariance_matches_monte_carlo():
    """The triangulation covariance sigma² (J^T J)^-1 and the pooled reprojection sigma against
    the scatter of 2000 noisy reconstructions of one point (1.5 px noise, 3 cameras)."""
    from types import SimpleNamespace
    from skimsk.video.dlt import DltCamera, reconstruct
    from skimsk.gap.noise import keypoint_noise
    from skimsk.types import Keypoints
    rng = np.random.default_rng(3)
    X = np.array([0.3, -0.2, 1.1])
    cams = {}
    for i, (cx, cy) in enumerate(((8.0, 0.0), (0.0, 9.0), (-7.0, -6.0))):
        c = np.array([cx, cy, 1.5])
        z = (X - c) / np.linalg.norm(X - c)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        P = np.array([[2000.0, 0, 1920], [0, 2000.0, 1080], [0, 0, 1]]) @ np.c_[R, -R @ c]
        P /= P[2, 3]
        cams[f"c{i}"] = DltCamera(f"c{i}", P.ravel()[:11], (), np.zeros(1), 1.0)
    N, sd = 2000, 1.5
    uv = np.stack([np.repeat(c.project(X)[None], N, 0) for c in cams.values()])[:, :, None]
    uv = uv + rng.normal(0, sd, uv.shape)
    kp = Keypoints(tuple(cams), ("p",), np.arange(N) / 100.0, uv)
    rec = reconstruct(cams, kp, threshold_px=50.0)
    kn = keypoint_noise(SimpleNamespace(reconstruction=rec, cameras=cams, smoothed=None))
    # 2 cameras' worth of dof per point (2C - 3 = 3): the pooled estimate is sigma
    assert kn.sigma_px == pytest.approx(sd, rel=0.05)
    emp = np.cov(rec.trajectory.xyz_m[:, 0].T)
    pred = kn.cov_m2[:, 0].mean(axis=0)
    assert np.sqrt(np.diag(pred)) == pytest.approx(np.sqrt(np.diag(emp)), rel=0.1)


def _with_markers(skier, case, offset=None, seed=7):
    """``case`` with the model's keypoints as measured (3 mm noise), one knee keypoint offset."""
    c0 = GapCase(skier, case.time_s, case.q, case.v, case.a, loads=case.loads,
                 windows=case.windows,
                 markers=Trajectory(tuple(skier.markers), case.time_s,
                                    np.zeros((case.time_s.size, len(skier.markers), 3))))
    R, p = c0.marker_poses()
    names = [n for n, _ in c0.marker_frames()]
    xyz = p + np.random.default_rng(seed).normal(0, 0.003, p.shape)
    if offset is not None:
        k = names.index("knee_lat_r")
        xyz[:, k] += R[:, k] @ offset
    return GapCase(skier, case.time_s, case.q, case.v, case.a, loads=case.loads,
                   windows=case.windows, markers=Trajectory(tuple(names), case.time_s, xyz))


def test_verdict_names_the_kinematic_origin(skier, tmp_path):
    """A misplaced keypoint on a trial with forces: the verdict comes from the kinematic stage
    (it was taken from the dynamic stage, which said "none"), the chain is in the report."""
    import json
    from skimsk.gap import write_report
    base, _ = synthetic_case(skier, withheld=None, duration_s=2.0, seed=8)
    off = np.array([0.02, -0.015, 0.01])
    case = _with_markers(skier, base, off)
    rep = diagnose(case, ["keypoint_offset", "air_drag", "time_offset"], n_boot=5, n_null=9)
    assert rep.verdict in ("explained", "partly")
    assert rep.origin_stage == "kinematic"
    assert rep.selected["effects"][0] == "keypoint_offset[knee_lat_r]"
    assert [l["stage"] for l in rep.chain] == ["kinematic", "dynamic"]
    assert rep.chain[1]["selected"] == []
    doc = json.loads(write_report(rep, case, tmp_path, plots=False)["json"].read_text())
    assert doc["origin_stage"] == "kinematic" and doc["selected"]["stage"] == "kinematic"
    assert "## Chain" in (tmp_path / "gap_report.md").read_text()
    null = diagnose(_with_markers(skier, base), ["keypoint_offset", "air_drag"], n_boot=5,
                    n_null=9)
    assert null.verdict == "none" and null.selected is None


def test_gravity_tilt_on_a_surveyed_site_is_no_explanation(skier):
    """The same withheld 5.7° tilt: named where the frame's vertical is not surveyed, flagged
    (and not selected) in a surveyed frame (its vertical known to far better than 1°); a 0.6°
    tilt there is a survey error and named."""
    import dataclasses
    from skimsk.gap.effects_loads import GravityTiltEffect
    base, _ = synthetic_case(skier, withheld=None, seed=9)
    eff = GravityTiltEffect()
    com0, _ = base.com()
    t = base.time_s

    def tilted(x):
        W = eff.contribution(eff.prepare(base), np.asarray(x))      # the tilt's signature
        extra = MeasuredForce("pelvis", t, W[:, :3], com0, None, name="withheld_tilt")
        return GapCase(skier, t, base.q, base.v, base.a, loads=base.loads + (extra,),
                       windows=base.windows)

    case = tilted([0.07, 0.07])
    rep = diagnose(case, ["gravity_tilt", "air_drag"], n_boot=5, n_null=9)
    assert rep.selected and rep.selected["effects"] == ["gravity_tilt"]
    surveyed = dataclasses.replace(case, site_surveyed=True, _cache={})
    rep2 = diagnose(surveyed, ["gravity_tilt", "air_drag"], n_boot=5, n_null=9)
    g = next(e for e in rep2.effects if e["name"] == "gravity_tilt")
    assert g["flags"] and not g["selected"] and not g["significant"]
    assert rep2.selected is None or "gravity_tilt" not in rep2.selected["effects"]
    small = dataclasses.replace(tilted([0.0105, 0.0]), site_surveyed=True, _cache={})
    rep3 = diagnose(small, ["gravity_tilt", "air_drag"], n_boot=5, n_null=9)
    assert rep3.selected and rep3.selected["effects"] == ["gravity_tilt"]


def test_unmeasured_ski_with_a_time_varying_share(skier):
    """One plate; the left ski carries a share that follows the turn, 1/2 where the COM path is
    straight and 0.5 -+ 0.35 at its sharpest (curvature by finite differences of the COM path),
    at a centre of pressure that moves along the ski's base (20 cm fore and aft, 1.5 cm beside
    its centre line): a time-varying share is selected over the constant share, its share
    course within 0.05 of the truth over the windows, the centre of pressure the moment balance
    asks of the ski within 2 cm of the truth's, and no moment axis made worse held out."""
    import pinocchio as pin
    from skimsk.gap.cli import _plate_load
    from skimsk.trial import ForcePlate
    base, _ = synthetic_case(skier, noise_N=0.0, seed=14, force_rate_hz=100.0)
    t, pm = base.time_s, base.pin_model
    W = base.load_wrenches()
    plate0 = _plate_load(skier, ForcePlate("right", "right", t, np.zeros((t.size, 6)), 100.0))
    data = pm.createData()
    com = np.array([pin.centerOfMass(pm, data, qk) for qk in base.q])
    vc, ac = np.gradient(com, t, axis=0), np.gradient(np.gradient(com, t, axis=0), t, axis=0)
    kap = (vc[:, 0] * ac[:, 1] - vc[:, 1] * ac[:, 0]) / np.maximum(
        np.hypot(vc[:, 0], vc[:, 1]) ** 3, 1e-6)
    kap = np.convolve(np.pad(kap, 5, mode="edge"), np.ones(11) / 11, mode="valid")
    share = 0.5 - 0.35 * kap / np.max(np.abs(kap))
    cop = np.c_[-0.1 + 0.2 * np.sin(2 * np.pi * (t - t[0]) / (t[-1] - t[0])),
                np.full(t.size, 0.015), np.zeros(t.size)]            # ski frame, on the base
    wr = np.empty((t.size, 6))
    for k in range(t.size):
        pin.framesForwardKinematics(pm, data, base.q[k])
        Xr = data.oMf[pm.getFrameId("ski_r")] * plate0.placement
        pl = data.oMf[pm.getFrameId("ski_l")].act(cop[k])
        F_out, F_in = (1 - share[k]) * W[k, :3], share[k] * W[k, :3]
        M_r = W[k, 3:] - np.cross(Xr.translation, F_out) - np.cross(pl, F_in)
        wr[k, :3], wr[k, 3:] = Xr.rotation.T @ F_out, Xr.rotation.T @ M_r
    wr += np.random.default_rng(14).normal(0.0, 3.0, wr.shape)
    case = GapCase(skier, t, base.q, base.v, base.a,
                   loads=(_plate_load(skier, ForcePlate("right", "right", t, wr, 100.0)),),
                   windows=base.windows)
    rep = diagnose(case, ["inner_ski_share", "plate_gain", "air_drag"], n_boot=5, n_null=9)
    from skimsk.gap.effects_loads import InnerSkiShareEffect, _window_span
    lab = rep.selected["effects"][0]
    assert lab in ("inner_ski_share[spline]", "inner_ski_share[turn]")
    free = next(e for e in rep.effects if e["label"] == lab)
    const = next(e for e in rep.effects if e["label"] == "inner_ski_share")
    assert free["cv_explained"] > const["cv_explained"] + 0.05
    eff = InnerSkiShareEffect(free["params"]["variant"])
    prep = eff.prepare(case)
    w = eff.share_course(free["params"]["w"])
    inside = _window_span(case)
    assert np.sqrt(np.mean((w - share)[inside] ** 2)) < 0.05
    F, _, cop_fit, _, _ = eff.loads(prep, free["params"]["w"])
    loaded = inside & (np.linalg.norm(F, axis=1) > 0.1 * case.body_weight_N)
    assert np.median(np.abs(cop_fit[loaded, 0] - cop[loaded, 0])) < 0.02
    moments = [a for a in rep.selected["per_axis"] if a["channel"].startswith("M")]
    assert len(moments) == 3
    assert all(a["rms_after"] < a["rms_before"] for a in moments)
    assert not rep.selected.get("worsened")


def test_plates_and_coordinates_see_the_same_ends():
    """A short trial that starts and ends mid-motion (issue 13 item 4): the coordinates at
    120 Hz and a plate force m a + white noise at 1200 Hz, both low-passed at 2 Hz with
    "extrapolated" ends. The whole-body residual m a_filtered - F_filtered stays within 3x the
    plate noise through the low-pass (its impulse response from scipy) at every frame, the
    ends included (analytic motion as the reference; OpenSim's start of each pass on three raw
    samples rang with hundreds of N there)."""
    from scipy.signal import lfilter
    from skimsk.dynamics.kinfilter import (lowpass_like, opensim_iir_coefficients,
                                           process_coordinates)
    m, sd, fc = 70.0, 20.0, 2.0                                   # kg, N, Hz
    w = 2 * np.pi * 0.7                                           # rad/s: a slow wave on a parabola
    pos = lambda t: 4.0 * t ** 2 + 0.3 * np.sin(w * t + 1.0)      # noqa: E731  (m)
    acc = lambda t: 8.0 - 0.3 * w ** 2 * np.sin(w * t + 1.0)      # noqa: E731  (m/s²)
    tk, tp = np.arange(163) / 120.0, np.arange(1621) / 1200.0
    F = m * acc(tp) + np.random.default_rng(3).normal(0.0, sd, tp.size)
    _, _, a = process_coordinates(tk, pos(tk)[:, None], fc, "extrapolated")
    Ff = lowpass_like(tp, F[:, None], fc, "extrapolated")[:, 0]
    r = m * a[:, 0] - np.interp(tk, tp, Ff)
    b, a_ = opensim_iir_coefficients(1200.0, fc)                  # white noise through it both ways
    h = np.zeros(4001)
    h[2000] = 1.0
    h = lfilter(b, a_, lfilter(b, a_, h)[::-1])[::-1]
    floor = sd * np.sqrt(np.sum(h ** 2))                          # plate noise after the filter (N)
    assert np.abs(r).max() < 3.0 * floor
