"""skimsk.gap body/kinematic side (issue 13 items 2, 4, 9): keypoint findings through the IK's own
linearization, findings set aside below the chain's noise floor, the body remedy's wrenches kept
apart from the instruments, a heavier torso named on the torso - against the IK projector's
algebra, a real (nonlinear) IK of displaced keypoints and the twin's true body."""
from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from skimsk.gap import GapCase, diagnose, make_effects
from skimsk.gap.effects import KeypointOffsetEffect
from skimsk.gap.effects_body import ModelledWrench, ik_maps, ik_residual_map
from skimsk.gap.synthetic import synthetic_case
from skimsk.types import Trajectory

from conftest import ROOT

warnings.filterwarnings("ignore", category=UserWarning)


@pytest.fixture(scope="module")
def skier():
    from skimsk.model import load_model
    return load_model(ROOT / "models" / "skier")


def _marker_case(skier, base, xyz_of=None, noise_m=0.0, seed=1, floor_m=None):
    """``base`` with the model's markers as measured (+ white noise; ``xyz_of(R, p, names)``
    edits them); ``floor_m``: the kinematic noise floor per channel handed to the case."""
    c0 = GapCase(skier, base.time_s, base.q, base.v, base.a, loads=base.loads, windows=base.windows,
                 markers=Trajectory(tuple(skier.markers), base.time_s,
                                    np.zeros((base.time_s.size, len(skier.markers), 3))))
    R, p = c0.marker_poses()
    names = [n for n, _ in c0.marker_frames()]
    xyz = p + np.random.default_rng(seed).normal(0, noise_m, p.shape) if noise_m else p.copy()
    if xyz_of is not None:
        xyz = xyz_of(R, xyz, names)
    kw = {} if floor_m is None else {"kinematic_noise_floor": np.full(3 * len(names), floor_m)}
    return GapCase(skier, base.time_s, base.q, base.v, base.a, loads=base.loads,
                   windows=base.windows, markers=Trajectory(tuple(names), base.time_s, xyz), **kw)


def test_ik_residual_map_is_the_weighted_least_squares_projector(skier):
    """P = I - J A: a marker change the coordinates can make leaves no residual (P J = 0), P is
    idempotent, and a keypoint offset's signature is P applied to the offset itself."""
    base, _ = synthetic_case(skier, duration_s=0.3, seed=4)
    case = _marker_case(skier, base)
    case = replace(case, ik_weights={n: (5.0 if n.startswith("knee") else 1.0)
                                     for n, _ in case.marker_frames()}, _cache={})
    J, A = ik_maps(case)
    P = ik_residual_map(case)
    k = 7
    assert np.abs(P[k] @ J[k]).max() < 1e-8 * np.abs(J[k]).max()
    assert np.allclose(P[k] @ P[k], P[k], atol=1e-9)
    eff = KeypointOffsetEffect("knee_lat_r")
    x = np.array([0.02, -0.01, 0.015])
    prep = eff.prepare(case)
    names = [n for n, _ in case.marker_frames()]
    j = names.index("knee_lat_r")
    R, _ = case.marker_poses()
    dp = np.zeros(P.shape[1])
    dp[3 * j:3 * j + 3] = -R[k, j] @ x
    assert np.allclose(eff.contribution(prep, x)[k], P[k] @ dp, atol=1e-12)


def test_keypoint_offset_recovered_after_a_real_ik(skier):
    """A knee keypoint displaced by 2.5 cm in the video (2 mm noise): the real (nonlinear, per
    frame) IK of the displaced keypoints spreads it over the leg; the effect, fitted on that IK's residual,
    recovers the offset within 10 % and is the kinematic stage's finding."""
    import pinocchio as pin
    from skimsk.ik import solve_ik
    base, _ = synthetic_case(skier, duration_s=1.2, seed=5)
    off = np.array([0.015, -0.02, 0.005])

    def displaced(R, xyz, names):
        j = names.index("knee_lat_r")
        xyz[:, j] += R[:, j] @ off
        return xyz
    case0 = _marker_case(skier, base, displaced, noise_m=0.002)
    res = solve_ik(skier, case0.markers)
    q = np.asarray(res.motion.q if hasattr(res.motion, "q") else res.q, float)
    from skimsk.dynamics.kinfilter import process_coordinates
    q, v, a = process_coordinates(base.time_s, q, None, "spline")
    case = GapCase(skier, base.time_s, q, v, a, loads=base.loads, windows=base.windows,
                   markers=case0.markers,
                   kinematic_noise_floor=np.full(3 * len(case0.markers.names), 0.002))
    rep = diagnose(case, ["keypoint_offset"], n_boot=5, n_null=9)
    assert rep.selected is not None
    assert rep.selected["effects"][0] == "keypoint_offset[knee_lat_r]"
    fit = next(e for e in rep.effects if e["label"] == "keypoint_offset[knee_lat_r]")
    assert np.linalg.norm(np.asarray(fit["params"]["offset_m"]) - off) < 0.1 * np.linalg.norm(off)
    del pin


def test_findings_below_the_noise_floor_are_set_aside(skier):
    """Keypoints with 4 mm white noise, the case told its floor: nothing is selected at the
    kinematic stage; a 1 mm keypoint offset (a quarter of the floor) is set aside too, a 3 cm one
    is the finding."""
    base, _ = synthetic_case(skier, duration_s=2.0, seed=8)
    effs = ["keypoint_offset", "air_drag"]
    null = diagnose(_marker_case(skier, base, noise_m=0.004, floor_m=0.004), effs, n_boot=5,
                    n_null=9)
    assert null.attributions["kinematic"].selected == []

    def moved(d):
        def f(R, xyz, names):
            j = names.index("hip_r")
            xyz[:, j] += R[:, j] @ d
            return xyz
        return f
    small = diagnose(_marker_case(skier, base, moved(np.array([0.001, 0.0, 0.0])), noise_m=0.004,
                                  floor_m=0.004), effs, n_boot=5, n_null=9)
    assert small.attributions["kinematic"].selected == []
    big = diagnose(_marker_case(skier, base, moved(np.array([0.0, 0.03, 0.0])), noise_m=0.004,
                                floor_m=0.004), effs, n_boot=5, n_null=9)
    assert big.attributions["kinematic"].selected[:1] == ["keypoint_offset[hip_r]"]


def test_modelled_wrench_is_no_instrument(skier):
    """The body remedy's wrench (arm masses) enters ID like any load (the residual moves by
    minus its wrench) but the plate effects do not take it for a measured plate."""
    case, _ = synthetic_case(skier, duration_s=0.5, seed=2)
    T = case.time_s.size
    W = np.zeros((T, 6))
    W[:, 0], W[:, 5] = 30.0, 4.0
    ld = ModelledWrench("torso", case.time_s, W, name="gap_arm_posture")
    c2 = replace(case, loads=tuple(case.loads) + (ld,), _cache={})
    d = c2.dynamic().values - case.dynamic().values
    assert np.allclose(d, -case.wrench_channels(W), atol=1e-6)
    for name in ("plate_offset", "plate_gain", "time_offset"):
        for inst in make_effects([name])[0].instances(c2):
            assert "gap_arm_posture" not in inst.label
            assert all(getattr(x, "name", "") != "gap_arm_posture"
                       for x in getattr(inst, "loads", []) or [])


@pytest.mark.parametrize("seed", [2, 3])
def test_heavier_torso_is_not_named_on_a_thigh(skier, seed):
    """The twin's true body with the torso 1.5 kg heavier (COM unchanged): the first selected
    effect is segment_inertia[torso] (not a femur or the pelvis), its mass within 10 %."""
    case, _ = synthetic_case(skier, withheld="segment_inertia", value=("torso", 1.5, np.zeros(3)),
                             seed=seed, duration_s=2.0)
    rep = diagnose(case, ["segment_inertia", "plate_gain", "air_drag", "time_offset"], n_boot=5,
                   n_null=9)
    assert rep.selected["effects"][0] == "segment_inertia[torso]"
    torso = next(e for e in rep.effects if e["label"] == "segment_inertia[torso]")
    assert abs(torso["params"]["dmass_kg"] - 1.5) / 1.5 < 0.10
    # the pelvis is in the torso's confounded group exactly when their residual signatures -
    # from inverse dynamics of the twin's true bodies (skimsk.twin.world), torso or pelvis
    # 1.5 kg heavier, in the normalized channels - have |cosine| >= 0.9 (and it explains at
    # least half as much)
    from skimsk.dynamics.id import model_gravity
    from skimsk.twin.effects import parse_effects
    from skimsk.twin.world import world_model
    g, _ = model_gravity(skier)
    base = case.dynamic().values

    def signature(body):
        pm = world_model(skier, parse_effects({"segment_inertia": {
            "body": body, "dmass_kg": 1.5, "dcom_m": [0.0, 0.0, 0.0]}}), g)
        return ((case.dynamic_from_loads(case.run_id(model=pm)) - base)
                * case.dynamic().scale).ravel()                # % BW, % BW·h as the fit sees it
    a, b = signature("torso"), signature("pelvis")
    r = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    pelvis = next(e for e in rep.effects if e["label"] == "segment_inertia[pelvis]")
    named = "segment_inertia[pelvis]" in [c["label"] for c in torso["confounded_with"]]
    assert named == (r >= 0.9 and pelvis["cv_explained"] >= 0.5 * torso["cv_explained"])
    if named:
        assert "posture" in torso["separate_by"]


def test_arm_motion_seen_on_video_is_the_kinematic_finding(skier):
    """The twin's forearms swing (skimsk.twin.arms: their wrench in the measured forces, the
    filmed wrist/hand keypoints moved with them, the elbow by half) while the model's arms are
    locked: the kinematic stage names arm_motion first (not arm_posture nor a keypoint offset),
    and its remedy - the arm masses moved as the video shows, nothing fitted to the forces -
    removes most of the dynamic gap."""
    import pinocchio as pin
    from skimsk.gap.chain import kinematic_remedy
    from skimsk.twin.arms import MOVED
    amp, freq, ph = 0.12, 1.2, 0.4
    base, _ = synthetic_case(skier, withheld="arm_swing", value=(amp, freq, ph), duration_s=2.0,
                             seed=3)
    pm = skier.pin_model
    data = pm.createData()
    torso = pm.getFrameId("torso", pin.FrameType.BODY)
    dl = amp * np.sin(2 * np.pi * freq * base.time_s + ph)
    fwd = np.empty((base.time_s.size, 3))
    for k, q in enumerate(base.q):
        pin.framesForwardKinematics(pm, data, q)
        fwd[k] = data.oMf[torso].rotation[:, 0]

    def swing(R, xyz, names):
        for j, n in enumerate(names):
            frac = MOVED.get(n.rsplit("_", 1)[0])
            if frac:
                xyz[:, j] += frac * dl[:, None] * fwd
        return xyz
    # the filmed deviation is low-passed like smoothed kinematics (6 Hz) before its 2nd derivative
    case = replace(_marker_case(skier, base, swing, noise_m=0.002, floor_m=0.002), cutoff_hz=6.0,
                   processing="butterworth", _cache={})
    rep = diagnose(case, ["keypoint_offset", "arm_posture", "arm_motion", "air_drag"], n_boot=5,
                   n_null=9)
    assert rep.selected["effects"][0] == "arm_motion"
    assert "arm_posture" not in rep.selected["effects"]
    cured = kinematic_remedy(case, rep.attributions["kinematic"])

    # the arms' part of the residual: against the same twin without the swing (same noise)
    null, _ = synthetic_case(skier, withheld=None, duration_s=2.0, seed=3)
    r0 = null.dynamic().normalized

    def rms(c):
        return float(np.sqrt(np.mean((c.dynamic().normalized - r0) ** 2)))
    assert rms(cured) < 0.5 * rms(case)


def test_a_weighed_body_keeps_its_mass(skier, tmp_path):
    """With the body mass stated (weighed), a segment-mass finding moves mass within the body:
    the prediction equals a re-run of ID (RNEA) with the effect applied, the total mass stays,
    and on the model scaled uniformly to the weighed mass (skimsk.scale.scale_model, its own
    URDF) a finding of dm on the torso gives exactly the inertias of the person it stands for:
    the committed skier with dm added to the torso."""
    from skimsk.gap.effects import SegmentInertiaEffect
    from skimsk.gap.report import rerun
    from skimsk.model import load_model
    from skimsk.scale import scale_model
    base, _ = synthetic_case(skier, duration_s=0.5)
    dm = 2.5
    kept = SegmentInertiaEffect(body="torso", keep_total=True)
    x = np.array([dm])
    pred = base.dynamic().values + kept.contribution(kept.prepare(base), x)
    re, msg = rerun(base, [(kept, x)])
    assert not msg
    assert np.abs(pred - re).max() < 1e-6 * max(np.abs(re - base.dynamic().values).max(), 1.0)
    pm = kept.apply(base, x, {"model": base.pin_model, "loads": (), "gravity": None})["model"]
    assert abs(sum(I.mass for I in pm.inertias) - base.mass_kg) < 1e-9
    # the person: the committed skier with dm more on the torso (total M + dm)
    person = SegmentInertiaEffect(body="torso", keep_total=False).apply(
        base, x, {"model": base.pin_model, "loads": (), "gravity": None})["model"]
    equip = [b for b in skier.bodies if b.startswith(("boot_", "ski_", "plate_"))]
    from skimsk.gap.effects_body import _body_parts
    M = _body_parts(base)[1]
    scaled = load_model(scale_model(skier, {}, tmp_path / "s", M + dm, fixed_mass_bodies=equip))
    sc = GapCase(scaled, base.time_s, base.q, base.v, base.a, loads=base.loads,
                 windows=base.windows, stated_mass_kg=M + dm)
    found = SegmentInertiaEffect(body="torso").apply(
        sc, x, {"model": sc.pin_model, "loads": (), "gravity": None})["model"]
    for j in range(1, pm.njoints):
        assert np.allclose(found.inertias[j].toDynamicParameters(),
                           person.inertias[j].toDynamicParameters(), atol=1e-9), \
            person.names[j]


def test_a_weighed_mass_off_the_model_is_a_body_candidate(skier):
    """A trial weighing the person 3 kg more than the model: ``body_mass`` is a candidate (and
    only then), its prediction equals a re-run of ID (RNEA) with every segment scaled, and the
    segment masses are searched beyond the difference."""
    from dataclasses import replace as _r

    from skimsk.gap.effects import BodyMassEffect, SegmentInertiaEffect
    from skimsk.gap.effects_body import _body_parts
    from skimsk.gap.report import rerun
    base, _ = synthetic_case(skier, duration_s=0.5)
    M = _body_parts(base)[1]
    assert not BodyMassEffect().instances(_r(base, stated_mass_kg=M, _cache={}))
    case = _r(base, stated_mass_kg=M + 3.0, _cache={})
    (eff,) = BodyMassEffect().instances(case)
    assert eff.bounds()[1][0] >= 4.5
    x = np.array([3.0])
    re, msg = rerun(case, [(eff, x)])
    assert not msg
    pred = case.dynamic().values + eff.contribution(eff.prepare(case), x)
    assert np.abs(pred - re).max() < 1e-6 * np.abs(re - case.dynamic().values).max()
    pelvis = next(e for e in SegmentInertiaEffect().instances(case) if e.body == "pelvis")
    assert pelvis.bounds()[1][0] >= 4.5 and not pelvis._neutral(case)
