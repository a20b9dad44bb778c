"""skimsk.gap: the sim-to-real gap diagnosis on synthetic cases with a known withheld effect
(truth from the analytic kinematics and RNEA), the null case, bad inputs, the report format,
and the real Run_5 baseline against OpenSim's inverse dynamics on the same data."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from skimsk.errors import InputError
from skimsk.gap import (GapCase, Effect, Param, REGISTRY, diagnose, equal_windows, make_effects,
                        register_effect, write_report)
from skimsk.gap.effects import SegmentInertiaEffect
from skimsk.gap.report import rerun
from skimsk.gap.synthetic import synthetic_case
from skimsk.dynamics.loads import MeasuredForce
from skimsk.types import Trajectory

from conftest import ROOT, requires_shared

warnings.filterwarnings("ignore", category=UserWarning)


@pytest.fixture(scope="module")
def skier():
    from skimsk.model import load_model
    return load_model(ROOT / "models" / "skier")


def _top(rep):
    return rep.effects[0]


def _in_top_group(rep, label):
    """True effect ranked first, or in the confounded group of the first (<= 2 effects)."""
    top = _top(rep)
    return top["label"] == label or any(c["label"] == label for c in top["confounded_with"][:1])


def test_effect_contributions_match_rerun(skier):
    """The regressor/tabulated contributions equal a re-run of inverse dynamics (RNEA) with the
    effect added to the model or the loads."""
    case, _ = synthetic_case(skier, duration_s=0.6)
    base = case.dynamic().values
    tests = [(SegmentInertiaEffect(body="torso"), [3.0, 0.04, -0.02, 0.01]),
             (SegmentInertiaEffect(body="femur_r"), [-1.0, 0.02, 0.03, 0.0])]
    vals = {"air_drag": [0.5, 2.0, -1.0], "time_offset": [0.013], "gravity_tilt": [0.03, -0.02],
            "arm_swing": [0.08, 1.3, 0.4]}
    tests += [(e, vals[e.name]) for e in make_effects(list(vals))]
    gains = make_effects(["plate_gain"])[0].instances(case)
    tests += [(gains[-2], [0.05, -0.03, 0.08]), (gains[-1], [1.07]),
              (make_effects(["plate_offset"])[0].instances(case)[0], [10.0, -5.0, 20.0])]
    from skimsk.gap.effects_loads import FilterMismatchEffect
    fm = FilterMismatchEffect(side="kinematics")
    tests += [(fm, [fm.grid[20]])]           # on the grid: the tabulated row itself
    for eff, x in tests:
        x = np.asarray(x, float)
        pred = base + eff.contribution(eff.prepare(case), x)
        re, msg = rerun(case, [(eff, x)])
        assert not msg
        size = np.abs(re - base).max()
        assert size > 1.0, eff.label
        assert np.abs(pred - re).max() < 1e-6 * max(size, 1.0), eff.label


def test_drag_withheld_is_named_and_recovered(skier, tmp_path):
    case, truth = synthetic_case(skier, withheld="air_drag", value=0.45, seed=1)
    rep = diagnose(case)
    top = _top(rep)
    assert top["name"] == "air_drag"
    assert abs(top["params"]["cda_m2"] - 0.45) / 0.45 < 0.10
    assert top["heldout_shrink"] >= 0.80
    assert rep.verdict == "explained"
    assert rep.selected["after_force_rms_N"] < 0.2 * rep.selected["before_force_rms_N"]
    paths = write_report(rep, case, tmp_path)
    doc = json.loads(paths["json"].read_text())
    assert doc["verdict"] == "explained"
    e0 = doc["effects"][0]
    assert {"name", "params", "ci", "heldout_shrink", "channels"} <= set(e0)
    lo, hi = e0["ci"]["cda_m2"]
    assert lo <= e0["params"]["cda_m2"] <= hi
    row = doc["channels"][0]
    assert {"stage", "channel", "window", "before", "after", "noise_floor", "units"} <= set(row)
    assert {r["units"] for r in doc["channels"]} == {"%BW", "%BW·h"}
    for k in ("heatmap", "ranking", "traces"):
        assert paths[k].stat().st_size > 1000
    assert "Verdict: explained" in paths["md"].read_text()
    import tomllib
    aug = tomllib.loads(paths["augmented"].read_text())
    assert aug["effect"][0]["name"] == "air_drag"
    assert aug["effect"][0]["cda_m2"] == pytest.approx(top["params"]["cda_m2"])


def test_torso_mass_withheld(skier):
    case, _ = synthetic_case(skier, withheld="segment_inertia",
                             value=("torso", 4.0, np.array([0.03, 0.0, 0.0])), seed=2)
    # a COM offset too: the segment_inertia variant with com=True fits it
    rep = diagnose(case, make_effects(["segment_inertia", "plate_gain", "air_drag", "time_offset"],
                                      {"segment_inertia": {"com": True}}))
    assert _in_top_group(rep, "segment_inertia[torso]")
    torso = next(e for e in rep.effects if e["label"] == "segment_inertia[torso]")
    assert abs(torso["params"]["dmass_kg"] - 4.0) / 4.0 < 0.10
    assert abs(torso["params"]["dcom_m"][0] - 0.03) < 0.003
    assert torso["heldout_shrink"] >= 0.80
    assert rep.verdict == "explained"


def test_time_offset_withheld(skier):
    case, _ = synthetic_case(skier, withheld="time_offset", value=0.02, seed=3)
    rep = diagnose(case, ["time_offset", "filter_mismatch", "air_drag", "gravity_tilt"])
    top = _top(rep)
    assert top["name"] == "time_offset"
    assert abs(top["params"]["dt_s"] - 0.02) / 0.02 < 0.10
    assert top["heldout_shrink"] >= 0.80


def test_plate_gain_withheld_reports_confounding(skier):
    """A vertical gain on both plates: recovered, and reported with the effects whose
    signatures it shares in this trial (|r| >= 0.9) and what would separate them."""
    case, _ = synthetic_case(skier, withheld="plate_gain", value=(1.0, 1.0, 1.08), seed=11)
    rep = diagnose(case, ["plate_gain", "plate_offset", "air_drag", "segment_inertia"])
    top = _top(rep)
    assert top["name"] == "plate_gain"
    assert abs(top["params"]["gain"][2] - 1.08) < 0.1 * 0.08
    assert top["confounded_with"] and all(abs(c["r"]) >= 0.9 for c in top["confounded_with"])
    if top["selected"]:          # the verdict line names the group and what would separate it
        named = {g["label"] for g in rep.selected["confounded_with"]}
        assert named == {c["label"] for c in top["confounded_with"]}
        assert "cannot be separated with this trial): " + top["label"] in rep.reason
        assert "separate by" in rep.reason and rep.selected["separate_by"]
    assert top["separate_by"]
    assert rep.verdict == "explained"


def test_force_filter_withheld(skier):
    """Forces low-passed at 10 Hz before they are written, kinematics not."""
    case, _ = synthetic_case(skier, withheld="filter_mismatch", value=10.0, seed=12)
    rep = diagnose(case, ["filter_mismatch", "time_offset", "segment_inertia"])
    top = _top(rep)
    assert top["label"] == "filter_mismatch[kinematics]"
    assert abs(top["params"]["cutoff_hz"] - 10.0) / 10.0 < 0.10
    assert rep.verdict == "explained"


def test_arm_swing_withheld(skier):
    """The forearms swing (0.15 m, 1.2 Hz) while the model's arms are locked."""
    case, _ = synthetic_case(skier, withheld="arm_swing", value=(0.15, 1.2, 0.5), seed=15)
    rep = diagnose(case, ["arm_swing", "arm_motion", "segment_inertia", "air_drag",
                          "time_offset"])
    top = _top(rep)
    assert top["name"] == "arm_swing"
    assert abs(top["params"]["amplitude_m"] - 0.15) / 0.15 < 0.10
    assert abs(top["params"]["frequency_hz"] - 1.2) / 1.2 < 0.10
    assert rep.verdict == "explained"


def test_null_case_verdict_none(skier):
    case, _ = synthetic_case(skier, withheld=None, seed=4)
    rep = diagnose(case)
    assert rep.verdict == "none"
    assert rep.selected is None
    # chance level only: white force noise, ~2400 samples per fold; no candidate significant
    assert max(e["heldout_explained"] for e in rep.effects) < 0.01
    assert not any(e["significant"] for e in rep.effects)


def test_register_user_effect(skier):
    push = np.array([30.0, -20.0, 0.0])

    class ConstantPush(Effect):
        name = "test_constant_push"
        params = (Param("force_N", 3, -100.0, 100.0, "N"),)

        def contribution(self, prep, x):
            W = np.zeros((prep.time_s.size, 6))
            W[:, :3] = x
            return -prep.wrench_channels(W)

    try:
        register_effect(ConstantPush)
        with pytest.raises(InputError, match="already registered"):
            register_effect(type("Other", (Effect,), {"name": "test_constant_push"}))
        case, _ = synthetic_case(skier, withheld=None, seed=5)
        # the measured loads lack a constant push (measured = truth - push)
        t = case.loads[0].time_s
        extra = MeasuredForce("pelvis", t, np.tile(-push, (t.size, 1)), np.zeros((t.size, 3)),
                              None, name="withheld_push")
        case = GapCase(skier, case.time_s, case.q, case.v, case.a,
                       loads=case.loads + (extra,), windows=case.windows)
        rep = diagnose(case, ["test_constant_push", "air_drag", "segment_inertia"])
        top = _top(rep)
        assert top["name"] == "test_constant_push"
        assert np.allclose(top["params"]["force_N"], push, atol=2.0)
    finally:
        REGISTRY.pop("test_constant_push", None)


def test_parameter_at_bound_is_reported(skier):
    case, _ = synthetic_case(skier, withheld="air_drag", value=2.6, seed=6)
    rep = diagnose(case, ["air_drag", "gravity_tilt"])
    top = _top(rep)
    assert top["name"] == "air_drag" and "cda_m2" in top["at_bound"]
    assert top["params"]["cda_m2"] == pytest.approx(2.0, abs=1e-3)
    assert any("air_drag" in n and "bound" in n for n in rep.notes)


def test_too_few_windows_is_a_clear_error(skier):
    case, _ = synthetic_case(skier, withheld="air_drag", value=0.45, n_windows=1, duration_s=1.0)
    with pytest.raises(InputError, match="at least 2 training windows"):
        diagnose(case, ["air_drag"])


def test_kinematic_stage_only_without_forces(skier):
    """No forces: the kinematic stage only, said so; a body-fixed keypoint offset is found."""
    base, _ = synthetic_case(skier, withheld=None, duration_s=2.0)
    case0 = GapCase(skier, base.time_s, base.q, base.v, base.a, windows=equal_windows(base.time_s, 4),
                    markers=Trajectory(tuple(skier.markers), base.time_s,
                                       np.zeros((base.time_s.size, len(skier.markers), 3))))
    R, p = case0.marker_poses()
    names = [n for n, _ in case0.marker_frames()]
    k = names.index("knee_lat_r")
    off = np.array([0.02, -0.015, 0.01])
    rng = np.random.default_rng(7)
    xyz = p + rng.normal(0, 0.003, p.shape)
    xyz[:, k] += R[:, k] @ off
    tr = Trajectory(tuple(names), base.time_s, xyz)
    case = GapCase(skier, base.time_s, base.q, base.v, base.a, windows=case0.windows, markers=tr)
    rep = diagnose(case)
    assert rep.stages == ["kinematic"]
    assert "kinematic stage only" in rep.reason
    assert any("no forces" in n for n in rep.notes)
    top = _top(rep)
    assert top["label"] == "keypoint_offset[knee_lat_r]"
    assert np.allclose(top["params"]["offset_m"], off, atol=0.002)
    rows = [r for r in rep.channels if r["channel"] == "knee_lat_r"]
    assert all(r["units"] == "cm" and r["systematic"] > 2.0 for r in rows)


@requires_shared
def test_run5_baseline_matches_opensim(hamner, tmp_path):
    """The dynamic stage of the running case = OpenSim's ID residuals on the same IK (cycle 3),
    and the CLI setup runs end to end."""
    from skimsk.gap.cli import run_setup
    from skimsk.io import read_sto
    run5 = hamner / "run5"
    setup = tmp_path / "gap.toml"
    setup.write_text(f"""
model = "{hamner / 'model' / 'subject01_adjusted_scaled.osim'}"
coordinates_file = "{run5 / 'published' / 'ik' / 'Run_5.mot'}"
external_loads_file = "{run5 / 'Run_5_grf.xml'}"
lowpass_cutoff_hz = 15.0
time_range = [0.549, 2.402]
windows = [["cycle1", 0.549, 1.143], ["cycle2", 1.143, 1.777], ["cycle3", 1.777, 2.402]]
train = ["cycle1", "cycle2"]
test = ["cycle3"]
effects = ["time_offset"]
[attribution]
n_boot = 5
n_null = 5
""")
    rep, paths = run_setup(setup, output_dir=tmp_path / "out", plots=False)
    ref = read_sto(run5 / "opensim_id_on_published_ik.sto")
    t = np.asarray(ref.time)
    sel = (t >= 1.777 - 1e-9) & (t < 2.402 - 1e-9)
    for ax in "xyz":
        col = np.asarray(ref.data)[:, list(ref.columns).index(f"pelvis_t{ax}_force")]
        ours = next(r for r in rep.channels if r["channel"] == f"F{ax}" and r["window"] == "cycle3")
        assert ours["before_si"] == pytest.approx(np.sqrt(np.mean(col[sel] ** 2)), rel=0.02)
    assert json.loads(paths["json"].read_text())["verdict"] in ("none", "partly", "explained", "unexplained")


def test_trial_folder_with_plate_drag_withheld(skier, tmp_path):
    """``skimsk gap TRIAL_DIR --setup``: windows from the trial's turn phases, the plate under
    the right binding mapped onto the ski; the measured wrench lacks the air drag."""
    import pinocchio as pin
    from skimsk.cli import main
    from skimsk.io import Table, write_sto
    from skimsk.trial import ForcePlate, Trial, TrialMeta, write_trial
    case, _ = synthetic_case(skier, withheld="air_drag", value=0.45, noise_N=0.0, seed=13,
                             force_rate_hz=100.0)
    t = case.time_s
    # the plate follows the conventions: the wrench the ski applies to the binding = the snow
    # wrench (the world wrench the feet measured, drag missing) + the ski's weight - its
    # inertial wrench (skimsk.dynamics.snow_loads.predicted_plate_wrench), back in world axes
    from skimsk.dynamics.loads import MeasuredForce
    from skimsk.dynamics.snow_loads import predicted_plate_wrench
    from skimsk.types import Motion
    Ws = case.load_wrenches()
    snow = MeasuredForce("ski_r", t, Ws[:, :3], point_m=np.zeros((t.size, 3)),
                         torque_Nm=Ws[:, 3:])
    pw = predicted_plate_wrench(skier, Motion(case.coordinates, t, case.q, case.v, case.a),
                                [snow], "r", method="given", gravity=case.gravity_mps2)
    W = pw.as_load().wrenches(case.pin_model, t, case.q, case.v, case.a)
    off, pm = np.array([0.12, 0.0, 0.015]), case.pin_model
    data = pm.createData()
    wr = np.empty((t.size, 6))
    for k in range(t.size):
        pin.framesForwardKinematics(pm, data, case.q[k])
        Xs, Xb = data.oMf[pm.getFrameId("ski_r")], data.oMf[pm.getFrameId("binding_r")]
        R, o = Xs.rotation, Xb.translation + Xs.rotation @ off     # offset in ski axes
        wr[k, :3] = R.T @ W[k, :3]
        wr[k, 3:] = R.T @ (W[k, 3:] - np.cross(o, W[k, :3]))
    wr += np.random.default_rng(13).normal(0.0, 3.0, wr.shape)
    phases = {"initiation_s": [[0.0, 1.0], [3.0, 4.0]], "steering_s": [[1.0, 2.0]],
              "completion_s": [[2.0, 3.0]]}
    from skimsk.twin.generate import equipment_mass_kg
    body_kg = case.mass_kg - equipment_mass_kg(skier)          # [skier] mass_kg: no equipment
    trial = Trial(TrialMeta("gap_test", 100.0, skier_mass_kg=body_kg, phases=phases),
                  plates=(ForcePlate("right", "right", t, wr, 100.0, offset_from_binding_m=off),))
    tdir = write_trial(tmp_path / "trial", trial)
    write_sto(tmp_path / "motion.mot", Table(case.coordinates, t, case.q,
                                            {"lines": ("motion", "inDegrees=no")}, False))
    setup = tmp_path / "gap.toml"
    setup.write_text('model = "%s"\nground_up = "z"\ncoordinates_file = "motion.mot"\n'
                     'effects = ["air_drag", "gravity_tilt", "time_offset"]\n'
                     'output_dir = "out"\n' % (ROOT / "models" / "skier"))
    assert main(["gap", str(tdir), "--setup", str(setup), "--no-plot"]) == 0
    doc = json.loads((tmp_path / "out" / "gap_report.json").read_text())
    assert {r["window"] for r in doc["channels"]} == {"initiation1", "initiation2", "steering1",
                                                      "completion1"}
    top = doc["effects"][0]
    assert top["name"] == "air_drag"
    assert abs(top["params"]["cda_m2"] - 0.45) / 0.45 < 0.10
    # the plated ski's inertia is out of the case's model (the plate carries it), the other in
    import tomllib
    from skimsk.config import load_setup
    from skimsk.gap.cli import case_from_setup
    from skimsk.trial import read_trial
    eq = tomllib.loads((ROOT / "models" / "skier" / "equipment.toml").read_text())
    c2 = case_from_setup(load_setup(setup), tmp_path / "out", trial=read_trial(tdir))
    assert c2.mass_kg == pytest.approx(case.mass_kg - eq["derived"]["ski_body_mass_kg"])


def test_inner_ski_share_with_one_plate(skier):
    """One plate (right ski) measures (1 - share) of the snow force; the inner ski's share acts
    unmeasured at the left plate: inner_ski_share recovers it."""
    import pinocchio as pin
    from skimsk.gap.cli import _plate_load
    from skimsk.trial import ForcePlate
    share = 0.3
    base, _ = synthetic_case(skier, noise_N=0.0, seed=14, force_rate_hz=100.0)
    t, pm = base.time_s, base.pin_model
    W = base.load_wrenches()                                # the total the snow must supply
    plate0 = _plate_load(skier, ForcePlate("right", "right", t, np.zeros((t.size, 6)), 100.0))
    data = pm.createData()
    wr = np.empty((t.size, 6))
    for k in range(t.size):
        pin.framesForwardKinematics(pm, data, base.q[k])
        Xr = data.oMf[pm.getFrameId("ski_r")] * plate0.placement
        Xl = data.oMf[pm.getFrameId("ski_l")] * plate0.placement
        F_out, F_in = (1 - share) * W[k, :3], share * W[k, :3]
        M_r = W[k, 3:] - np.cross(Xr.translation, F_out) - np.cross(Xl.translation, F_in)
        wr[k, :3], wr[k, 3:] = Xr.rotation.T @ F_out, Xr.rotation.T @ M_r
    wr += np.random.default_rng(14).normal(0.0, 3.0, wr.shape)
    plate = _plate_load(skier, ForcePlate("right", "right", t, wr, 100.0))
    case = GapCase(skier, t, base.q, base.v, base.a, loads=(plate,), windows=base.windows)
    rep = diagnose(case, ["inner_ski_share", "plate_gain", "air_drag", "segment_inertia"])
    e = next(e for e in rep.effects if e["name"] == "inner_ski_share")
    assert abs(e["params"]["share"] - share) / share < 0.10
    assert _in_top_group(rep, "inner_ski_share")
