"""The compiled marker terms of skimsk.ik (skimsk/ik/native.py) against independent references:
cost, gradient and Gauss-Newton matrix against Pinocchio's own frame Jacobians on a synthetic
model with every joint kind the code handles; its damped, projected Gauss-Newton steps (L'DL
solve) against LAPACK; and whole IK runs against the Pinocchio + numpy evaluation it replaces
(``SKIMSK_IK_NATIVE=0``: the algorithm of the previous implementation, unchanged) to 1e-9 rad / m
on Run_5 (shared data), on a twin trial, and with active limits, tasks and blank samples. Each
new model structure compiles once (a few seconds), then the disk cache serves it."""
from __future__ import annotations

import shutil
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from conftest import requires_shared
from skimsk.ik import IKSettings, solve_ik, solve_ik_smooth
from skimsk.ik import native
from skimsk.ik.lm import _Problem
from skimsk.model.batch import batch_model

ROOT = Path(__file__).resolve().parents[1]
requires_cc = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                                 reason="no C compiler: skimsk.ik runs its Pinocchio + numpy path")


def _model():
    """A small tree: composite root (3 translations + 3 rotations), a rotated placement, an
    unaligned revolute, an unaligned prismatic, a branch; markers on every body."""
    m = pin.Model()
    root = pin.JointModelComposite()
    for j in (pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ(), pin.JointModelRZ(),
              pin.JointModelRX(), pin.JointModelRY()):
        root.addJoint(j)
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)
    ax = np.array([0.3, 0.9, -0.2]) / np.linalg.norm([0.3, 0.9, -0.2])
    j1 = m.addJoint(0, root, pin.SE3(R, np.array([0.1, 0.9, 0.0])), "root")
    j2 = m.addJoint(j1, pin.JointModelRevoluteUnaligned(ax), pin.SE3(R.T, np.array([0.0, -0.3, 0.1])), "a")
    j3 = m.addJoint(j2, pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])),
                    pin.SE3(np.eye(3), np.array([0.0, -0.4, 0.0])), "b")
    j4 = m.addJoint(j1, pin.JointModelRX(), pin.SE3(np.eye(3), np.array([0.0, 0.3, -0.1])), "c")
    j5 = m.addJoint(j4, pin.JointModelRY(), pin.SE3(R, np.array([0.0, 0.25, 0.0])), "d")
    fids = []
    rng = np.random.default_rng(3)
    for j in (j1, j1, j1, j2, j2, j3, j3, j4, j5, j5):
        fids.append(m.addFrame(pin.Frame(f"m{len(fids)}", j, pin.SE3(np.eye(3), rng.uniform(-0.2, 0.2, 3)),
                                         pin.FrameType.OP_FRAME)))
    return m, fids


def _reference(m, fids, q, x, w):
    """cost, g, H from Pinocchio's frame Jacobians (LOCAL_WORLD_ALIGNED: the point velocity)."""
    d = m.createData()
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    cost, g, H = 0.0, np.zeros(m.nv), np.zeros((m.nv, m.nv))
    for k, f in enumerate(fids):
        J = pin.getFrameJacobian(m, d, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        e = d.oMf[f].translation - x[k]
        cost += w[k] * e @ e
        g += w[k] * J.T @ e
        H += w[k] * J.T @ J
    return cost, g, H


@requires_cc
def test_terms_match_pinocchio_frame_jacobians(tmp_path, monkeypatch):
    monkeypatch.setenv("SKIMSK_CACHE", str(tmp_path))
    m, fids = _model()
    bm = batch_model(m)
    assert bm.ok
    joints = [int(m.frames[f].parentJoint) for f in fids]
    offsets = np.array([m.frames[f].placement.translation for f in fids])
    t = native.terms(bm, joints, offsets)
    assert t is not None
    rng = np.random.default_rng(0)
    Q = rng.uniform(-1.0, 1.0, (5, m.nq))
    X = rng.uniform(-1.0, 1.0, (5, len(fids), 3))
    W = rng.uniform(0.5, 2.0, (5, len(fids)))
    W[2, [1, 6]] = 0.0                                  # markers absent in a frame
    cost, g, H = t(Q, X, W)
    for k in range(5):
        c0, g0, H0 = _reference(m, fids, Q[k], X[k], W[k])
        assert cost[k] == pytest.approx(c0, rel=1e-12)
        np.testing.assert_allclose(g[k], g0, rtol=0, atol=1e-12 * np.abs(g0).max())
        np.testing.assert_allclose(H[k], H0, rtol=0, atol=1e-12 * np.abs(H0).max())
        c1, g1, H1 = t.one(Q[k], t.frame(X[k], W[k]))
        assert (c1, g1.tolist(), H1.tolist()) == (cost[k], g[k].tolist(), H[k].tolist())
    # the damped, projected steps of lm._Problem.step against its numpy / LAPACK version
    prob = type("P", (), {"diag": np.arange(m.nv)})()
    lam = np.array([1e-6, 1e-3, 1.0, 1e-9, 10.0])
    frozen = np.zeros((5, m.nv), bool)
    frozen[1, [0, 7]] = frozen[4, 2] = True
    ref = _Problem._dq(prob, g, H, lam, frozen)
    dq, info = t.step(H, g, lam, frozen)
    assert not info.any()
    np.testing.assert_allclose(dq, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    for k in range(5):
        ref1 = _Problem._dq1(prob, g[k], H[k], lam[k], frozen[k] if frozen[k].any() else None)
        np.testing.assert_allclose(t.step1(H[k], g[k], lam[k], frozen[k] if frozen[k].any() else None),
                                   ref1, rtol=1e-9, atol=1e-12 * np.abs(ref1).max())


@requires_cc
def test_a_failing_compiler_falls_back_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.setenv("SKIMSK_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", shutil.which("false"))
    m, fids = _model()
    joints = [int(m.frames[f].parentJoint) for f in fids]
    with pytest.warns(RuntimeWarning, match="compiling the IK marker terms failed"):
        assert native.terms(batch_model(m), joints, np.zeros((len(fids), 3))) is None
    assert not list(tmp_path.rglob("*.so"))


@requires_cc
def test_a_corrupt_cache_entry_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("SKIMSK_CACHE", str(tmp_path / "a"))
    monkeypatch.setattr(native, "_LOADED", {})
    m, fids = _model()
    bm = batch_model(m)
    joints = [int(m.frames[f].parentJoint) for f in fids]
    offsets = np.array([m.frames[f].placement.translation for f in fids])
    assert native.terms(bm, joints, offsets) is not None
    (built,) = (tmp_path / "a").rglob("*.so")                 # loaded: left alone
    so = tmp_path / "b" / built.relative_to(tmp_path / "a")
    so.parent.mkdir(parents=True)
    so.write_bytes(b"not a library")
    monkeypatch.setenv("SKIMSK_CACHE", str(tmp_path / "b"))
    monkeypatch.setattr(native, "_LOADED", {})
    t = native.terms(bm, joints, offsets)
    assert t is not None and so.stat().st_size > 1000
    q = np.full(m.nq, 0.2)
    x, w = np.zeros((len(fids), 3)), np.ones(len(fids))
    assert t.one(q, t.frame(x, w))[0] == pytest.approx(_reference(m, fids, q, x, w)[0], rel=1e-12)


def _both(monkeypatch, fn):
    """fn() with the compiled terms and with the Pinocchio + numpy path (checked to be so)."""
    out, used = [], []
    terms = native.terms
    monkeypatch.setattr(native, "terms", lambda *a: used.append(terms(*a)) or used[-1])
    for flag in ("1", "0"):
        monkeypatch.setenv("SKIMSK_IK_NATIVE", flag)
        used.clear()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out.append(fn())
        assert used and all((t is not None) == (flag == "1") for t in used)
    monkeypatch.delenv("SKIMSK_IK_NATIVE")
    monkeypatch.setattr(native, "terms", terms)
    return out


def _same(a, b, tol=1e-9):
    assert np.abs(a.motion.q - b.motion.q).max() <= tol
    assert np.array_equal(a.iterations, b.iterations)
    assert np.array_equal(a.unreachable, b.unreachable)


@requires_cc
@requires_shared
@pytest.mark.parametrize("limits", [False, True])
def test_run5_same_as_the_numpy_path(hamner, tmp_path_factory, monkeypatch, limits):
    from skimsk.io import read_trc
    from skimsk.model import import_osim, load_model
    out = tmp_path_factory.mktemp("run5")
    mm = load_model(import_osim(hamner / "model" / "subject01_adjusted_scaled.osim", out).model_dir)
    traj = read_trc(hamner / "run5" / "Run_5.trc")
    a, b = _both(monkeypatch, lambda: solve_ik(mm, traj, IKSettings(respect_limits=limits)))
    assert len(a.rms_m) == 393
    _same(a, b)


@pytest.mark.slow
@requires_cc
def test_twin_trial_same_as_the_numpy_path(monkeypatch):
    """A twin turn's true keypoints plus 1 cm noise, with the pipeline's IK setup (frame by frame,
    and the whole-trial smooth IK that ``skimsk gap`` runs)."""
    from skimsk.config import load_setup
    from skimsk.ik.setup import settings_from_setup
    from skimsk.model import load_model
    from skimsk.twin.generate import generate, spec_from_setup
    spec = spec_from_setup(load_setup(ROOT / "skimsk" / "twin" / "setups" / "baseline.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kp = generate(replace(spec, duration_s=0.8)).truth["keypoints3d"]
    kp = replace(kp, xyz_m=kp.xyz_m + 0.01 * np.random.default_rng(1).standard_normal(kp.xyz_m.shape))
    model = load_model(ROOT / "models" / "skier", ground_up="z")
    st = settings_from_setup(load_setup(ROOT / "ik" / "skier_twin.toml"))
    a, b = _both(monkeypatch, lambda: solve_ik(model, kp, replace(st, smooth=None)))
    assert len(a.rms_m) == 81
    _same(a, b)
    a, b = _both(monkeypatch, lambda: solve_ik_smooth(model, kp, st))
    assert np.abs(a.motion.q - b.motion.q).max() <= 1e-9


@requires_cc
def test_limits_and_tasks_same_as_the_numpy_path(monkeypatch):
    """Active joint limits (a knee pulled 15 deg past its limit: frozen dofs in the steps), a
    coordinate task and blank marker samples, on the synthetic human of test_ik."""
    from skimsk.types import Trajectory
    from test_ik import gait, markers_at, mini_human
    mh = mini_human()
    t, Q = gait(mh, T=80)
    k = mh.coordinates.index("knee_angle_r")
    Q[:, k] = np.deg2rad(25.0)
    X = markers_at(mh, Q)
    X[10:20, 3] = np.nan
    traj = Trajectory(tuple(mh.markers), t, X, frame="lab")
    st = IKSettings(coordinate_tasks={"elbow_flex_r": (np.deg2rad(60.0), 0.05)})
    a, b = _both(monkeypatch, lambda: solve_ik(mh, traj, st))
    assert np.abs(a.motion.q[:, k] - np.deg2rad(10.0)).max() < 1e-9      # held at the limit
    _same(a, b)


@requires_cc
@requires_shared
def test_foreign_trial_pipeline_ik_same_as_the_numpy_path(shared, monkeypatch):
    """``skimsk gap``'s IK (smooth, on DLT-reconstructed keypoints) of foreign_trials/turn_a. Its
    smooth IK stops where the cost's change is below the tolerance (up or down: near the optimum
    the change is below the cost's rounding, where a compiled evaluation and numpy disagree)."""
    from skimsk.config import load_setup
    from skimsk.ik.setup import settings_from_setup
    from skimsk.model import load_model
    from skimsk.pipeline import turn as pipeline
    from skimsk.trial import read_trial
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kp = pipeline.reconstruct(read_trial(shared / "foreign_trials" / "turn_a"), log=[]).smoothed
    model = load_model(ROOT / "models" / "skier", ground_up="z")
    st = settings_from_setup(load_setup(ROOT / "ik" / "skier_twin.toml"))
    a, b = _both(monkeypatch, lambda: solve_ik_smooth(model, kp, st))
    assert np.abs(a.motion.q - b.motion.q).max() <= 1e-9
    assert a.notes[-1] == b.notes[-1]                  # the same number of Gauss-Newton iterations
