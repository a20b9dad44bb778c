"""skimsk.dynamics.loads: the external-load types and the bad inputs they must refuse (or adapt to, and say)."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from skimsk.errors import FileFormatError, InputError
from skimsk.dynamics.id import inverse_dynamics
from skimsk.dynamics.loads import (AirDrag, MeasuredForce, PlateForce, ResampleWarning, air_density,
                          gravity_on_slope, measured_forces)
from skimsk.types import Motion

from _id_models import pendulum2, two_leg


def _standing(T=21, rate=100.0):
    model, coords = two_leg()
    t = np.arange(T) / rate
    q = np.zeros((T, model.nq))
    q[:, coords.index("pelvis_ty")] = 0.9
    z = np.zeros_like(q)
    return model, coords, Motion(coords, t, q, z, z)


def _grf(t, body="calcn_r", F=(0.0, 500.0, 0.0)):
    F = np.tile(np.asarray(F, float), (t.size, 1))
    return MeasuredForce(body, t, F, np.zeros_like(F), np.zeros_like(F), name="grf")


def test_grf_shorter_than_motion_is_refused_with_both_ranges():
    model, coords, mot = _standing()
    short = _grf(mot.time_s[:10])
    with pytest.raises(InputError, match=r"covers 0-0\.09 s but the motion spans 0-0\.2 s"):
        inverse_dynamics(model, mot, [short], method="given", coordinates=coords)
    # restricting the solved range to the common span works
    res = inverse_dynamics(model, mot, [short], method="given", coordinates=coords,
                           time_range=(0.0, 0.09))
    assert res.time_s.size == 10


def test_grf_at_another_rate_is_resampled_and_said():
    model, coords, mot = _standing()
    t_fast = np.arange(0, 0.2 + 1e-9, 0.001)
    F = np.c_[np.zeros_like(t_fast), 500 + 100 * np.sin(2 * np.pi * 2 * t_fast), np.zeros_like(t_fast)]
    grf = MeasuredForce("calcn_r", t_fast, F, np.zeros_like(F), np.zeros_like(F), name="grf")
    with pytest.warns(ResampleWarning, match="1000 Hz, kinematics at 100 Hz"):
        res = inverse_dynamics(model, mot, [grf], method="given", coordinates=coords)
    assert any("resampled" in n for n in res.notes)
    # the resampled force is the force at the kinematics' times (analytic sine)
    expect = 500 + 100 * np.sin(2 * np.pi * 2 * mot.time_s)
    np.testing.assert_allclose(res.external_force_N[:, 1], expect, rtol=1e-6)


def test_force_on_a_body_that_does_not_exist():
    model, coords, mot = _standing()
    with pytest.raises(InputError, match=r"body 'calcn_x' does not exist.*calcn_r"):
        inverse_dynamics(model, mot, [_grf(mot.time_s, body="calcn_x")], method="given",
                         coordinates=coords)


def test_plate_with_nan_samples_is_refused_unless_bridged():
    t = np.arange(0, 0.2001, 0.01)
    F = np.tile([0.0, 0.0, 600.0], (t.size, 1))
    M = np.zeros_like(F)
    F[5, 2] = np.nan
    with pytest.raises(InputError, match=r"1 NaN/inf samples, first at sample 5 \(t = 0\.05 s\)"):
        PlateForce("calcn_r", pin.SE3.Identity(), t, F, M, name="plate_r")
    p = PlateForce("calcn_r", pin.SE3.Identity(), t, F, M, name="plate_r", nan_policy="interpolate")
    assert p.force_N[5, 2] == 600.0 and "bridged" in p.notes[0]


def test_time_column_that_goes_back():
    t = np.array([0.0, 0.01, 0.02, 0.015, 0.03])
    F = np.zeros((5, 3))
    with pytest.raises(InputError, match=r"time goes back or repeats at sample 3"):
        MeasuredForce("calcn_r", t, F)
    with pytest.raises(InputError, match="does not increase"):
        Motion(("a",), t, np.zeros((5, 1)))


def test_time_going_back_in_a_grf_file(tmp_path, hamner):
    xml = (hamner / "run5" / "Run_5_grf.xml").read_text()
    src = (hamner / "run5" / "Run_5_grf.mot").read_text().splitlines()
    head = src.index("endheader") + 2
    rows = src[head:head + 50]
    rows[20], rows[21] = rows[21], rows[20]
    (tmp_path / "Run_5_grf.mot").write_text("\n".join(src[:head] + rows) + "\n")
    (tmp_path / "grf.xml").write_text(xml)
    with pytest.raises((InputError, FileFormatError), match=r"(goes back|increas|order)"):
        measured_forces(tmp_path / "grf.xml")


def test_plate_wrench_is_carried_through_the_pose():
    """A plate rotated on the foot: the world wrench must be the plate's, rotated and moved."""
    model, coords = two_leg()
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.4, 0.4, (4, model.nq))
    t = np.arange(4) * 0.01
    plate = pin.SE3(pin.utils.rpyToMatrix(0.1, -0.3, 0.7), np.array([0.1, -0.05, 0.02]))
    F, M = rng.normal(size=(4, 3)) * 300, rng.normal(size=(4, 3)) * 20
    p = PlateForce("calcn_l", plate, t, F, M)
    W = p.wrenches(model, t, q, q * 0, q * 0)
    data = model.createData()
    for k in range(4):
        pin.framesForwardKinematics(model, data, q[k])
        oMp = data.oMf[model.getFrameId("calcn_l")] * plate
        expect = oMp.act(pin.Force(F[k], M[k])).vector     # spatial force transform
        np.testing.assert_allclose(W[k], expect, atol=1e-9)


def test_air_density_standard_values():
    assert air_density(0.0) == pytest.approx(1.2250, abs=2e-4)          # ISA sea level
    assert air_density(2000.0) == pytest.approx(1.0066, abs=5e-4)       # ISA table, 2000 m
    # colder air at the same altitude is denser: rho ~ 1/T
    assert air_density(2000.0, -10.0) / air_density(2000.0, 10.0) == pytest.approx(283.15 / 263.15)


def test_air_drag_on_a_body_gliding_at_constant_velocity():
    model, coords = two_leg()
    T = 5
    t = np.arange(T) * 0.01
    q = np.zeros((T, model.nq))
    q[:, 1] = 1.0
    v = np.zeros_like(q)
    v[:, 0] = 20.0                                          # 20 m/s along x, no rotation
    drag = AirDrag(cda_m2=0.3, rho_kgpm3=1.0, wind_mps=(-5.0, 0.0, 0.0))
    res = inverse_dynamics(model, Motion(coords, t, q, v, np.zeros_like(q)), [drag],
                           method="given", coordinates=coords)
    Fd = -0.5 * 1.0 * 0.3 * 25.0 ** 2                       # relative speed 25 m/s
    mass = sum(I.mass for I in model.inertias)
    np.testing.assert_allclose(res.external_force_N[:, 0], Fd)
    # unaccelerated: the residual must balance drag and weight, through the COM
    np.testing.assert_allclose(res.residual_force_N, np.tile([-Fd, mass * 9.80665, 0.0], (T, 1)),
                               atol=1e-8)
    np.testing.assert_allclose(res.residual_moment_Nm, 0.0, atol=1e-8)


def test_gravity_on_a_slope_aligned_ground():
    alpha = math.radians(25.0)
    g = gravity_on_slope(alpha)
    assert np.linalg.norm(g) == pytest.approx(9.80665)
    model, coords, mot = _standing(T=5)
    res = inverse_dynamics(model, mot, [], method="given", coordinates=coords, gravity=g)
    mass = sum(I.mass for I in model.inertias)
    # at rest the residual holds the body against gravity: -m g, with a downhill component
    np.testing.assert_allclose(res.residual_force_N[0], -mass * g, atol=1e-9)
    assert res.residual_force_N[0, 0] == pytest.approx(-mass * 9.80665 * math.sin(alpha))


def test_filtering_loads_with_the_coordinates_cutoff():
    model, coords = pendulum2()
    t = np.arange(0, 1.0001, 0.001)
    F = np.c_[np.zeros_like(t), -20 + 5 * np.sin(2 * np.pi * 60 * t), np.zeros_like(t)]
    ld = MeasuredForce("shank", t, F, np.zeros_like(F), name="tip")
    tk = np.arange(0, 1.0001, 0.01)
    mot = Motion(coords, tk, np.zeros((tk.size, 2)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResampleWarning)
        raw = inverse_dynamics(model, mot, [ld], cutoff_hz=15.0, coordinates=coords, root_nv=0)
        flt = inverse_dynamics(model, mot, [ld], cutoff_hz=15.0, filter_loads=True,
                               coordinates=coords, root_nv=0)
    mid = slice(20, -20)
    # 60 Hz ripple sampled at 100 Hz aliases into the raw ID; the filtered load removes it
    assert np.std(raw.external_force_N[mid, 1]) > 1.0
    np.testing.assert_allclose(flt.external_force_N[mid, 1], -20.0, atol=0.05)


def test_one_instant_wrench_equals_the_vectorized_one():
    model, coords = two_leg()
    rng = np.random.default_rng(7)
    t = np.arange(5) * 0.01
    q = rng.uniform(-0.3, 0.3, (5, model.nq))
    F, P = rng.normal(size=(5, 3)) * 100, rng.normal(size=(5, 3)) * 0.2
    ld = MeasuredForce("tibia_l", t, F, P, point_frame="tibia_l", force_frame="femur_l")
    W = ld.wrenches(model, t, q, q * 0, q * 0)
    f = ld.wrench(model, model.createData(), t[3], q[3], q[3] * 0, q[3] * 0)
    np.testing.assert_allclose(f.vector, W[3], atol=1e-12)
    # force in femur axes, point in tibia coordinates: check one sample by hand
    data = model.createData()
    pin.framesForwardKinematics(model, data, q[3])
    Rf = data.oMf[model.getFrameId("femur_l")].rotation
    pt = data.oMf[model.getFrameId("tibia_l")].act(P[3])
    np.testing.assert_allclose(W[3, :3], Rf @ F[3], atol=1e-12)
    np.testing.assert_allclose(W[3, 3:], np.cross(pt, Rf @ F[3]), atol=1e-9)


def test_residual_report_thresholds_and_windows():
    from skimsk.dynamics.residuals import residual_report
    model, coords, mot = _standing(T=21)
    F = np.tile([0.0, 300.0, 0.0], (mot.time_s.size, 1))
    data = model.createData()
    com = pin.centerOfMass(model, data, mot.q[0])
    P = np.tile(com * [1, 0, 1], (mot.time_s.size, 1))        # on the ground below the COM
    ld = MeasuredForce("calcn_r", mot.time_s, F, P, name="grf")
    res = inverse_dynamics(model, mot, [ld], method="given", coordinates=coords)
    rep = residual_report(res, [("a", 0.0, 0.1), ("b", 0.1, 0.2)])
    mass = sum(I.mass for I in model.inertias)
    assert rep.peak_external_force_N == pytest.approx(300.0)
    assert rep.com_height_m == pytest.approx(com[1])
    assert rep.force_threshold_N == pytest.approx(15.0)
    assert rep.moment_threshold_Nm == pytest.approx(0.01 * com[1] * 300.0)
    assert len(rep.rows) == 2 * 12
    fy = [r for r in rep.rows if r["component"] == "Fy at COM"]
    assert [r["frames"] for r in fy] == [11, 11]
    for r in fy:
        assert r["rms"] == pytest.approx(mass * 9.80665 - 300.0) and not r["max_ok"]
    mz = [r for r in rep.rows if r["component"] == "Mz about COM"]
    assert all(r["rms"] < 1e-9 and r["rms_ok"] for r in mz)   # force line through the COM
    with pytest.raises(InputError, match="has no frame"):
        residual_report(res, [("late", 5.0, 6.0)])


def test_remembered_frame_placements_follow_changes_of_q_and_of_the_model():
    """frame_placements remembers its last results: a q changed in place or a moved joint gives
    Pinocchio's new placements, and the arrays returned are the caller's own."""
    from skimsk.dynamics.loads import frame_placements
    model, _ = two_leg()
    model = pin.Model(model)
    fid = model.getFrameId("calcn_l")
    q = np.random.default_rng(5).uniform(-0.4, 0.4, (3, model.nq))

    def pinocchio(q):
        data = model.createData()
        out = []
        for k in range(q.shape[0]):
            pin.framesForwardKinematics(model, data, q[k])
            out.append(data.oMf[fid].translation.copy())
        return np.array(out)

    _, p0 = frame_placements(model, fid, q)
    p0[:] = 0.0                                   # the caller's array: the memory is unharmed
    np.testing.assert_allclose(frame_placements(model, fid, q)[1], pinocchio(q), atol=1e-12)
    q[1, 0] += 0.3                                # the same array, other values
    np.testing.assert_allclose(frame_placements(model, fid, q)[1], pinocchio(q), atol=1e-12)
    j = model.frames[fid].parentJoint
    M = model.jointPlacements[j]
    before = pinocchio(q)
    model.jointPlacements[j] = pin.SE3(M.rotation, M.translation + np.array([0.0, 0.1, 0.0]))
    assert np.abs(pinocchio(q) - before).max() > 0.05
    np.testing.assert_allclose(frame_placements(model, fid, q)[1], pinocchio(q), atol=1e-12)
