"""Dynamically consistent kinematics as a remedy of the gap diagnosis (skimsk.gap.consistent_remedy),
on a short window of Hamner & Delp's Run_5 (skips without the shared data).

Checked against what does not share the remedy's code: OpenSim 4.6's ID on the published IK
(the residual before), skimsk's ID called directly on the consistent kinematics with the
ExternalLoads re-read from the file (the residual after), Pinocchio forward kinematics through
the IK's marker code (the marker error after)."""
from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

T0, TA, TM, T1 = 1.15, 1.22, 1.28, 1.35   # s: a stance and swing of Run_5, 3 windows


def _setup(hamner, out, extra=""):
    r5 = hamner / "run5"
    return (f'model = "{hamner / "model" / "subject01_adjusted_scaled.osim"}"\nground_up = "y"\n'
            f'coordinates_file = "{r5 / "published" / "ik" / "Run_5.mot"}"\n'
            f'external_loads_file = "{r5 / "Run_5_grf.xml"}"\n'
            f'markers_file = "{r5 / "Run_5.trc"}"\nlowpass_cutoff_hz = 15.0\n'
            f'processing = "opensim"\ntime_range = [{T0}, {T1}]\n'
            f'windows = [["a", {T0}, {TA}], ["b", {TA}, {TM}], ["c", {TM}, {T1}]]\n'
            'train = ["a", "b"]\ntest = ["c"]\n'
            f'output_dir = "{out}"\n' + extra)


@pytest.fixture(scope="module")
def solved(hamner, tmp_path_factory):
    from skimsk.config import load_setup
    from skimsk.gap import consistent_remedy as R
    from skimsk.gap.cli import case_from_setup
    d = tmp_path_factory.mktemp("remedy")
    p = d / "gap.toml"
    p.write_text(_setup(hamner, d / "out"))
    warnings.simplefilter("ignore")
    case = case_from_setup(load_setup(p), d / "out")
    res, moving = R.solve(case)
    return case, res, moving, R.judge(case, res, windows=["c"], frozen=moving), hamner


def test_remedy_removes_the_run5_residual_within_the_markers_error(solved):
    from skimsk.dynamics.id import inverse_dynamics
    from skimsk.dynamics.loads import measured_forces
    from skimsk.io import read_sto
    from skimsk.tracking.consistent import marker_errors
    import pinocchio as pin
    case, res, moving, r, hamner = solved
    assert r["applicable"] and res.stats["success"] and moving == []
    sel = (case.time_s >= TM - 1e-9) & (case.time_s <= T1 + 1e-9)
    pa = r["residual"]["per_axis"]
    # before: OpenSim 4.6's ID of the published IK (pelvis_t* forces are the ground-frame
    # residual forces): the case's residual within 10 % of OpenSim's RMS per axis
    ref = read_sto(hamner / "run5" / "opensim_id_on_published_ik.sto")
    for i, c in enumerate(("pelvis_tx_force", "pelvis_ty_force", "pelvis_tz_force")):
        x = np.interp(case.time_s[sel], ref.time, ref.column(c))
        rms = np.sqrt(np.mean(x ** 2))
        assert abs(pa[i]["rms_before"] - rms) < 0.1 * rms, c
        assert abs(pa[i]["mean_before"] - x.mean()) < 0.1 * rms, c
    # after: skimsk's ID called on the consistent q, v, a with the loads re-read from the file
    loads = measured_forces(hamner / "run5" / "Run_5_grf.xml")
    ld = inverse_dynamics(case.model, res.motion, loads, method="given")
    F = ld.residual_force_N[sel]
    M_O = ld.residual_moment_Nm[sel] + np.cross(ld.com_m[sel], F)
    pm = case.base_pin_model
    data = pm.createData()
    com0 = np.array([pin.centerOfMass(pm, data, q) for q in case.q[sel]])
    M = M_O - np.cross(com0, F)          # about the case's COM, as the gap channels
    for i in range(3):
        assert abs(pa[i]["rms_after"] - np.sqrt(np.mean(F[:, i] ** 2))) < 1e-6
        assert abs(pa[i]["mean_after"] - F[:, i].mean()) < 1e-6
        assert abs(pa[3 + i]["rms_after"] - np.sqrt(np.mean(M[:, i] ** 2))) < 1e-6
    # the physics: tens of N per axis before; the consistent kinematics leave < 1 N, and a
    # few N when the same q is differentiated by splines (its own difference formula aside)
    assert min(a["rms_before"] for a in pa[:3]) > 30.0
    assert max(a["rms_after"] for a in pa) < 1.0
    assert max(a["rms_after_spline"] for a in pa[:3]) < 20.0
    assert r["residual"]["force_removed_fraction"] > 0.9
    assert r["residual"]["moment_removed_fraction"] > 0.9
    # markers: recomputed by the IK's forward kinematics; the consistent motion fits the
    # markers no worse than the (published, differently weighted) IK it starts from
    fr = case.marker_frames()
    tr = case.markers
    Y = tr.xyz_m[:, [tr.names.index(n) for n, _ in fr]]
    e = marker_errors(case.model, res.motion.q, [n for n, _ in fr], Y, [f for _, f in fr])
    mk = r["markers"]
    assert abs(mk["rms_after_m"] - np.sqrt(np.nanmean(e[sel] ** 2))) < 1e-9
    assert mk["error_source"] == "the IK marker RMS" and mk["rms_after_m"] <= mk["error_m"]
    assert mk["within_error"] and r["removes_within_error"]
    assert "within the markers' error" in r["summary"]
    assert "the gap is within the measurement's error" in r["summary"]


def test_a_force_no_kinematics_allows_is_removed_only_beyond_the_markers_error(solved):
    """A phantom 1500 N horizontal force on the pelvis (a load error, not a kinematic one): the
    consistent kinematics must accelerate the COM by F/m more (Newton), which over the 0.2 s
    window moves the COM by at least F/(2m) T²/(6 sqrt 5) = 3 cm RMS from any motion
    consistent without it (the residual of t²'s best straight line): beyond the markers' error."""
    import pinocchio as pin
    from skimsk.dynamics.loads import MeasuredForce
    from skimsk.gap import consistent_remedy as R
    case, res0, _, r0, _ = solved
    t = case.time_s
    F = np.array([1500.0, 0.0, 0.0])
    bias = MeasuredForce("pelvis", t, np.tile(F, (t.size, 1)), np.zeros((t.size, 3)),
                         name="phantom")
    biased = replace(case, loads=case.loads + (bias,), _cache={})
    res, moving = R.solve(biased)
    r = R.judge(biased, res, windows=["c"], frozen=moving)
    assert res.stats["success"] and moving == []
    pm = case.base_pin_model
    data = pm.createData()

    def acom(m):
        return np.array([(pin.centerOfMass(pm, data, q, v, a), data.acom[0].copy())[1]
                         for q, v, a in zip(m.q, m.v, m.a)])
    da = acom(res.motion) - acom(res0.motion)
    inner = slice(2, -2)
    assert np.allclose(da[inner].mean(0), F / case.mass_kg, atol=0.05 * 1500 / case.mass_kg)
    mk = r["markers"]
    assert r["residual"]["per_axis"][0]["rms_after"] < 5.0
    assert not mk["within_error"] and not r["removes_within_error"]
    assert mk["error_source"] == "the IK marker RMS"
    assert mk["error_m"] == r0["markers"]["error_m"]
    assert abs(mk["beyond_error_m"] - (mk["rms_after_m"] - mk["error_m"])) < 1e-12
    assert mk["rms_after_m"] > np.hypot(r0["markers"]["rms_after_m"], 0.02)
    assert (f"only by moving the markers {1000 * mk['beyond_error_m']:.1f} mm beyond"
            in r["summary"])


def test_gap_report_offers_the_remedy_after_the_effects_without_changing_the_verdict(
        hamner, tmp_path, capsys):
    from skimsk.cli import main
    from skimsk.gap.cli import run_setup
    p = tmp_path / "gap.toml"
    extra = ('effects = ["time_offset"]\n[attribution]\nn_boot = 20\nn_null = 10\n'
             '[consistent_kinematics]\nmax_iter = 3\n')
    p.write_text(_setup(hamner, tmp_path / "out", extra))
    warnings.simplefilter("ignore")
    # the command: the setup's table asks for it; --no-consistent-kinematics overrides it
    assert main(["gap", str(p), "--no-plot", "--no-consistent-kinematics"]) == 0
    assert "remedy" not in capsys.readouterr().out
    doc0 = json.loads((tmp_path / "out" / "gap_report.json").read_text())
    assert doc0["remedies"] == []
    assert main(["gap", str(p), "--no-plot"]) == 0
    printed = capsys.readouterr().out
    assert "remedy (kinematics, not part of the verdict): dynamically consistent" in printed
    doc = json.loads((tmp_path / "out" / "gap_report.json").read_text())
    assert (doc["verdict"], doc["reason"]) == (doc0["verdict"], doc0["reason"])
    (r,) = doc["remedies"]
    assert r["name"] == "consistent_kinematics" and r["windows"] == ["c"]
    assert r["settings"]["max_iter"] == 3 and r["solver"]["iterations"] <= 3
    md = (tmp_path / "out" / "gap_report.md").read_text()
    assert md.index("## Ranking") < md.index("## Remedy about the kinematics") < md.index(
        "## Top channels")
    p.write_text(_setup(hamner, tmp_path / "out", "[consistent_kinematics]\nsigma = 1\n"))
    from skimsk.errors import InputError
    with pytest.raises(InputError, match="unknown keys"):
        run_setup(p, plots=False)
