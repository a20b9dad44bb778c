"""Tracking simulation by direct collocation (skimsk.tracking): the schemes' defects on the
analytic free fall, the implicit dynamics of one mesh point against Pinocchio (numpy) and its
derivatives against finite differences, and a tiny solve of a straight glide whose snow force
must carry the weight (Newton), whose motion the independent inverse dynamics
(skimsk.dynamics.id) reproduces with the simulated loads, written by simulate_setup."""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from skimsk.errors import InputError
from skimsk.tracking import transcription as tr

ROOT = Path(__file__).resolve().parents[1]
G = 9.80665


# ------------------------------------------------------------------------- transcription
def test_free_fall_defects_analytic():
    """x = [z, zdot], xdot = [zdot, -g] sampled from z = z0 + v0 t - g t^2/2: the trapezoidal
    rule is exact for this quadratic; implicit Euler leaves g h^2/2 in every position defect
    (z_{k+1} - z_k - h zdot_{k+1} = g h^2/2 by expanding the parabola) and none in velocity."""
    h, n, z0, v0 = 0.05, 12, 3.0, 2.0
    t = h * np.arange(n)
    x = np.vstack([z0 + v0 * t - 0.5 * G * t ** 2, v0 - G * t])
    xd = np.vstack([x[1], np.full(n, -G)])
    np.testing.assert_allclose(tr.defects("trapezoidal", h, x, xd), 0.0, atol=1e-12)
    d = tr.defects("implicit_euler", h, x, xd)
    np.testing.assert_allclose(d[0], 0.5 * G * h * h, rtol=1e-9)
    np.testing.assert_allclose(d[1], 0.0, atol=1e-12)


def test_quadrature_weights():
    h, n = 0.1, 11
    f = 2.0 + 3.0 * h * np.arange(n)                    # linear: the trapezoid is exact
    assert tr.quadrature_weights("trapezoidal", h, n) @ f == pytest.approx(2.0 + 1.5, rel=1e-12)
    # rectangles at t_1..t_n-1: integral of 2 + 3t over [0, 1] + the rule's error 3 h / 2
    assert tr.quadrature_weights("implicit_euler", h, n) @ f == pytest.approx(3.5 + 0.15)
    with pytest.raises(InputError, match="scheme"):
        tr.defects("radau", h, f[None], f[None])


# ------------------------------------------------------------------------- one mesh point
@pytest.fixture(scope="module")
def skier():
    from skimsk.model import load_model
    return load_model(ROOT / "models" / "skier", ground_up="z")


def _node_numpy(model, opts, W, q, v, a, e, c):
    """The implicit dynamics residual with Pinocchio's numpy algorithms (module doc of
    skimsk.tracking.turn): rnea - S^T tau - sum J_s^T w_s - J_com^T F_drag, over W."""
    from skimsk.tracking.turn import _actuators, _torque_max
    pm = model.pin_model
    d = pm.createData()
    tau = pin.rnea(pm, d, q, v, a).copy()
    gen = np.r_[np.zeros(6), _torque_max(_actuators(model), opts.torque_max_Nm) * e]
    pin.computeJointJacobians(pm, d, q)
    pin.framesForwardKinematics(pm, d, q)
    for i, s in enumerate("rl"):
        fid = pm.getFrameId(f"ski_{s}")
        J = pin.getFrameJacobian(pm, d, fid, pin.LOCAL_WORLD_ALIGNED)
        R = d.oMf[fid].rotation
        ci = c[6 * i:6 * i + 6]
        F = W * ci[:3]
        M = np.cross(R @ np.r_[ci[3], ci[4], 0.0], F) + 10 * ci[5] * R[:, 2]
        gen += J.T @ np.r_[F, M]
    Jc = pin.jacobianCenterOfMass(pm, d, q)
    vc = Jc @ v
    gen += Jc.T @ (-0.5 * opts.rho_kgpm3 * opts.cda_m2 * math.sqrt(vc @ vc + 1e-6) * vc)
    return (tau - gen) / W


def test_node_dynamics_against_pinocchio_and_fd(skier):
    from skimsk.tracking.turn import TrackingOptions, node_function
    opts = TrackingOptions()
    W = 800.0
    f = node_function(skier, opts, W)
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.4, 0.4, 19)
    v, a = rng.normal(0, 1, 19), rng.normal(0, 3, 19)
    v[0] = 12.0
    e, c = rng.uniform(-0.5, 0.5, 13), rng.normal(0, 0.3, 12)
    dyn = np.array(f(q, v, a, e, c)[0]).ravel()
    np.testing.assert_allclose(dyn, _node_numpy(skier, opts, W, q, v, a, e, c), atol=1e-9)
    # derivatives: CasADi's exact Jacobian against central differences of the numpy version
    import casadi as ca
    qs = ca.SX.sym("q", 19)
    Jf = ca.Function("J", [qs], [ca.jacobian(f(qs, v, a, e, c)[0], qs)])
    J = np.array(Jf(q))
    eps = 1e-6
    fd = np.column_stack([(_node_numpy(skier, opts, W, q + eps * u, v, a, e, c)
                           - _node_numpy(skier, opts, W, q - eps * u, v, a, e, c)) / (2 * eps)
                          for u in np.eye(19)])
    np.testing.assert_allclose(J, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


# ------------------------------------------------------------------------- a tiny solve
@pytest.mark.slow            # one 6-node solve through simulate_setup: ~30 s
def test_glide_solve_carries_the_weight(skier, tmp_path):
    """Upright straight glide at 10 m/s on flat snow, no friction, no drag: the tracked motion
    is dynamically possible, so the simulation follows it, the two skis carry the weight M g
    on average (impulse-momentum; the effort term lets the posture sway by less than the
    tracking scale) and nothing horizontal, and ID of the simulated motion with the
    simulated loads (numpy Pinocchio) leaves no residual at any node. Run through simulate_setup (the sweep's entry point) from an IK-like .mot."""
    from skimsk.io import motion_from_table, read_sto, write_mot
    from skimsk.tracking.turn import simulate_setup
    from skimsk.types import Motion
    t = np.linspace(0.0, 0.4, 21)
    q = np.zeros((len(t), 19))
    q[:, 0] = 10.0 * t
    q[:, 9] = q[:, 14] = -0.3                    # knees flexed
    q[:, 10] = q[:, 15] = 0.1                    # ankles
    q[:, 6] = q[:, 11] = 0.2                     # hips
    trans = {"pelvis_tx", "pelvis_ty", "pelvis_tz"}
    write_mot(tmp_path / "glide.mot", Motion(skier.coordinates, t, q), trans)
    setup = {"trial": {"motion_file": tmp_path / "glide.mot"},
             "model": ROOT / "models" / "skier",
             "collocation": {"nodes": 6, "scheme": "trapezoidal"},
             "objective": {"w1": 1.0, "w2": 10.0, "w3": 1e-3, "effort_exponent": 3},
             "world": {"mu": 0.0, "cda_m2": 0.0}}
    summ = simulate_setup(setup, str(tmp_path / "out"))
    assert summ["status"] == "Solve_Succeeded"
    assert json.loads((tmp_path / "out" / "summary.json").read_text()) == summ
    assert summ["rmsd_deg_max"] < 0.05 and summ["track_rmsd_m"] < 1e-3
    loads = read_sto(tmp_path / "out" / "loads.sto")
    col = lambda n: loads.data[:, loads.columns.index(n)]
    M = skier.total_mass
    # impulse = change of momentum: the trapezoid integrates the node forces (the scheme's own
    # rule), and the tracked glide starts and ends at the same vertical and lateral speed
    w = tr.quadrature_weights("trapezoidal", 0.08, 6) / 0.4
    Fz = col("ski_r_force_z") + col("ski_l_force_z")
    assert w @ Fz == pytest.approx(M * G, rel=1e-2)
    for x in "xy":
        assert abs(w @ (col(f"ski_r_force_{x}") + col(f"ski_l_force_{x}"))) < 1e-2 * M * G
    sim = motion_from_table(read_sto(tmp_path / "out" / "simulated.mot"), trans,
                            list(skier.coordinates))
    np.testing.assert_allclose(sim.q, q[np.linspace(0, 20, 6).astype(int)], atol=2e-3)
    idl = read_sto(tmp_path / "out" / "inverse_dynamics.sto")       # ID with the sim's loads
    root = idl.data[:, :6]
    assert np.abs(root).max() < 1e-3 * M * G
    for k in ("solve_s", "iterations", "rmsd_deg", "track_rmsd_outside_m", "mean_activation",
              "peak_activation", "peak_acl_N"):
        assert k in summ


@pytest.mark.slow            # builds the 94 muscles' paths: ~20-40 s on a shared machine
def test_muscle_node_moments_against_surrogate(skier):
    """Muscle-driven mesh point at q = q_ref: the muscles' generalized forces in the implicit
    dynamics are R^T F0 F_T~ with the surrogate's numpy moment arms (skimsk.muscles.surrogate,
    R = -dL/dq)."""
    from skimsk.muscles.surrogate import skier_surrogate
    from skimsk.tracking.turn import (
        TrackingOptions,
        muscle_model,
        node_function,
        path_reference,
    )
    opts = TrackingOptions(muscles=True)
    mus = muscle_model(skier)
    W = 800.0
    f = node_function(skier, opts, W, mus)
    rng = np.random.default_rng(5)
    m = len(mus.muscles)
    q = np.zeros(19)
    q[6:] = rng.uniform(-0.2, 0.2, 13)
    q[9], q[14] = -0.8, -0.6                               # knees flexed
    v, a = rng.normal(0, 0.5, 19), rng.normal(0, 2, 19)
    e, c = np.zeros(13), np.zeros(12)
    act, ft, dft = np.full(m, 0.2), rng.uniform(0.0, 0.5, m), np.zeros(m)
    L0, D = path_reference(mus, q[None])
    args = (q, v, a, e, c)
    with_m = np.array(f(*args, act, ft, dft, q, L0, D)[0]).ravel()
    without = np.array(f(*args, act, 0 * ft, dft, q, L0, D)[0]).ravel()
    _, R, _ = skier_surrogate().select(mus.muscles.names).evaluate(q[None], skier.coordinates)
    np.testing.assert_allclose((without - with_m) * W, R[0].T @ (mus.muscles.f0_N * ft),
                               atol=1e-8)


def test_muscle_driven_reserves_and_boot_from_setup(skier):
    """[muscles] boot_Nm / reserve_max_Nm / weights: the ankles get the named ideal "boot"
    actuator with its own capacity and weight, the prefixes their reserve capacity, the rest
    reserve_Nm; the torque-driven actuators are untouched by these keys."""
    from skimsk.tracking.turn import (
        TORQUE_MAX_NM,
        actuator_kinds,
        actuator_max,
        actuator_weights,
        options_from_setup,
    )
    setup = {"muscles": {"enabled": True, "boot_Nm": 140.0, "boot_weight": 0.5,
                         "reserve_Nm": 15.0, "reserve_weight": 8.0,
                         "reserve_max_Nm": {"hip": 45.0, "lumbar": 60.0}}}
    opts = options_from_setup(setup)
    names = skier.coordinates[6:]
    tmax, kinds, w = actuator_max(skier, opts), actuator_kinds(skier, opts), \
        actuator_weights(skier, opts)
    for n, t, k, wi in zip(names, tmax, kinds, w):
        want = (140.0 if n.startswith("ankle") else 45.0 if n.startswith("hip")
                else 60.0 if n.startswith("lumbar") else 15.0)
        assert t == want, n
        assert k == ("boot" if n.startswith("ankle") else "reserve"), n
        assert wi == (0.5 if n.startswith("ankle") else 8.0), n
    setup["muscles"]["enabled"] = False
    opts_t = options_from_setup(setup)
    assert set(actuator_kinds(skier, opts_t)) == {"torque"}
    for n, t in zip(names, actuator_max(skier, opts_t)):
        assert t == next(v for p, v in TORQUE_MAX_NM.items() if n.startswith(p)), n
    # without a boot the ankles keep a reserve of reserve_Nm (the earlier problem)
    opts_nb = options_from_setup({"muscles": {"enabled": True}})
    assert np.all(actuator_max(skier, opts_nb) == 20.0)
    assert set(actuator_kinds(skier, opts_nb)) == {"reserve"}
    assert opts_nb.track_first_node is None
    assert options_from_setup({"objective": {"track_first_node": False}}).track_first_node \
        is False


# ------------------------------------------------------------------------- muscle-driven guess
def test_guess_state_rates_zero_the_defects():
    """The guess's state derivatives make each scheme's defects zero; on a quadratic the
    trapezoidal recurrence recovers the exact derivative (the rule is exact for a linear
    derivative, the start's one-sided difference exact for a quadratic)."""
    from skimsk.tracking.guess import state_rates
    rng = np.random.default_rng(1)
    h = 0.02
    x = rng.normal(size=(7, 3)).cumsum(0)
    for scheme in tr.SCHEMES:
        xd = state_rates(scheme, h, x)
        np.testing.assert_allclose(tr.defects(scheme, h, x.T, xd.T), 0.0, atol=1e-10)
    t = h * np.arange(7)
    xd = state_rates("trapezoidal", h, (1.0 + 2.0 * t + 3.0 * t ** 2)[:, None])
    np.testing.assert_allclose(xd[:, 0], 2.0 + 6.0 * t, atol=1e-9)


def test_guess_activation_and_excitation_inverses():
    """Activations from the contraction dynamics zero De Groote's residual at the given tendon
    force state; excitations from da/dt recover the excitation that made it."""
    from types import SimpleNamespace

    from skimsk.muscles import degroote as dg
    from skimsk.tracking.guess import (
        activation_from_tendon_force,
        excitation_from_activation,
    )
    rng = np.random.default_rng(2)
    ms = SimpleNamespace(l_opt_m=np.array([0.1, 0.08, 0.05]),
                         l_slack_m=np.array([0.2, 0.35, 0.25]),
                         alpha_opt_rad=np.array([0.0, 0.2, 0.4]),
                         v_max_lopt_per_s=np.full(3, 10.0))
    l_mt = ms.l_slack_m * 1.02 + ms.l_opt_m * rng.uniform(0.8, 1.1, (5, 3))
    v_mt = rng.normal(0.0, 0.1, (5, 3))
    ft, dft = rng.uniform(0.1, 0.6, (5, 3)), rng.normal(0.0, 1.0, (5, 3))
    a = activation_from_tendon_force(l_mt, v_mt, ft, dft, ms, dg.OPENSIM)
    r = dg.contraction_residual(a, l_mt, v_mt, ft, dft, ms.l_opt_m, ms.l_slack_m,
                                ms.alpha_opt_rad, ms.v_max_lopt_per_s, dg.OPENSIM)
    np.testing.assert_allclose(r, 0.0, atol=1e-12)
    act, e = rng.uniform(0.05, 0.9, (4, 6)), rng.uniform(0.02, 0.98, (4, 6))
    adot = dg.activation_derivative(e, act, dg.OPENSIM)
    np.testing.assert_allclose(excitation_from_activation(adot, act, dg.OPENSIM, 0.0, 1.0), e,
                               atol=1e-9)


def test_guess_reachable_activation_meets_the_defects():
    """A target activation jumping faster than the activation dynamics allow (0.01 -> 1 -> 0.01
    in 10 ms steps): the reachable activations meet each scheme's defects with excitations in
    [0.01, 1] from inverting da/dt, follow the target where it is reachable, and lag where not."""
    from skimsk.muscles import degroote as dg
    from skimsk.tracking.guess import (
        excitation_from_activation,
        reachable_activation,
        state_rates,
    )
    h = 0.01
    tgt = np.array([0.01, 0.01, 1.0, 1.0, 1.0, 0.01, 0.01, 0.3, 0.31, 0.32])[:, None]
    for scheme in tr.SCHEMES:
        a = reachable_activation(scheme, h, tgt, dg.OPENSIM, 0.01)
        adot = state_rates(scheme, h, a, first=np.zeros(1))
        e = excitation_from_activation(adot, a, dg.OPENSIM, 0.0, 2.0)
        assert e.min() > 0.01 - 1e-6 and e.max() < 1.0 + 1e-6, scheme
        ad = dg.activation_derivative(np.clip(e, 0.01, 1.0), a, dg.OPENSIM)
        np.testing.assert_allclose(tr.defects(scheme, h, a.T, ad.T), 0.0, atol=1e-8)
        assert a[2, 0] < 0.9 and a[6, 0] > 0.02      # the jumps are out of reach in 10 ms
        assert abs(a[9, 0] - 0.32) < 0.02              # the slow ramp is followed


def _glide_motion(skier, n=21, duration=0.4):
    from skimsk.types import Motion
    t = np.linspace(0.0, duration, n)
    q = np.zeros((len(t), 19))
    q[:, 0] = 10.0 * t
    q[:, 9] = q[:, 14] = -0.3                    # knees flexed
    q[:, 10] = q[:, 15] = 0.1                    # ankles
    q[:, 6] = q[:, 11] = 0.2                     # hips
    return Motion(skier.coordinates, t, q)


def _muscle_defects(skier, opts, W, tn, qd, Q, V, A, E, C, ACT, FT, DFT, EX):
    """The muscle-driven problem's defects from numpy (Pinocchio, the surrogate's numpy
    lengths and moment arms at q_ref = qd, De Groote's curves with the model's
    constants): dict of (N-1 or N, n) arrays,
    scaled as in the OCP (dynamics over W)."""
    from skimsk.muscles import degroote as dg
    from skimsk.muscles.collocation import model_curves
    from skimsk.muscles.params import muscle_set
    from skimsk.muscles.surrogate import skier_surrogate
    from skimsk.tracking.turn import actuator_max
    ms = muscle_set(skier)
    cv = model_curves(ms)                                  # the model's tendon strain, taus
    Lr, R, _ = skier_surrogate().select(ms.names).evaluate(qd, skier.coordinates)
    L = Lr - np.einsum("tmq,tq->tm", R, Q - qd)          # paths linearized about qd
    vmt = -np.einsum("tmq,tq->tm", R, V)
    h = float(tn[1] - tn[0])
    tmax = actuator_max(skier, opts)
    topt = replace(opts, muscles=False, initial_guess="data")                 # no actuator in _node_numpy: E below
    dyn = []
    for k in range(len(tn)):
        d0 = _node_numpy(skier, topt, W, Q[k], V[k], A[k], np.zeros(13), C[k])
        gen = np.r_[np.zeros(6), tmax * E[k]] + R[k].T @ (ms.f0_N * FT[k])
        dyn.append(d0 - gen / W)
    ad = dg.activation_derivative(EX, ACT, cv)
    return {"dyn": np.array(dyn),
            "q": tr.defects(opts.scheme, h, Q.T, V.T).T, "v": tr.defects(opts.scheme, h, V.T, A.T).T,
            "act": tr.defects(opts.scheme, h, ACT.T, ad.T).T,
            "ft": tr.defects(opts.scheme, h, FT.T, DFT.T).T,
            "contraction": dg.contraction_residual(ACT, L, vmt, FT, DFT, ms.l_opt_m, ms.l_slack_m,
                                                   ms.alpha_opt_rad, ms.v_max_lopt_per_s,
                                                   cv)}


@pytest.mark.slow            # the 94 muscles' paths, a 5-node torque-driven and muscle-driven solve
def test_muscle_tracking_guess_and_solution_defects(skier):
    """The muscle-driven glide (5 mesh points, implicit Euler) from the "tracking" guess. The
    guess (torque-driven solution + static optimization, muscle states from the schemes) meets,
    from numpy (Pinocchio, the surrogate's numpy paths, De Groote's curves): the tendon-force
    defects everywhere, the contraction residual where the activation is inside its bounds,
    the activation defects where the excitation is, the multibody dynamics where the
    reserves are (to the torque-driven solve's tolerance), the kinematic defects of that
    solve. The solution meets all of them to the solver's tolerance."""
    import casadi as ca

    from skimsk.tracking import turn as T
    motion = _glide_motion(skier)
    opts = T.TrackingOptions(nodes=5, muscles=True, boot_Nm=200.0, initial_guess="tracking",
                             reserve_max_Nm={"hip": 50.0, "lumbar": 50.0}, mu=0.0, cda_m2=0.0)
    pm = skier.pin_model
    W = sum(pm.inertias[i].mass for i in range(1, pm.njoints)) * float(
        np.linalg.norm(pm.gravity.linear))
    mus = T.muscle_model(skier)
    node = T.node_function(skier, opts, W, mus)
    tn = T._mesh(motion, opts)
    qd, _, _ = T._spline(np.asarray(motion.time_s), np.asarray(motion.q), tn)
    refs = [ca.DM(qd.T), *map(ca.DM, T.path_reference(mus, qd))]
    g, rep = T.tracking_guess(skier, motion, opts, node, tn, qd, W, T.actuator_max(skier, opts),
                              mus, refs)
    Q, V, A, E, C, ACT, FT, DFT10, EX = g
    d = _muscle_defects(skier, opts, W, tn, qd, Q, V, A, E, C, ACT, FT, 10.0 * DFT10, EX)
    np.testing.assert_allclose(d["ft"], 0.0, atol=1e-10)
    inside = (ACT > 0.01 + 1e-9) & (ACT < 1 - 1e-9)
    assert inside.mean() > 0.3                        # most muscles are not at a bound
    np.testing.assert_allclose(d["contraction"][inside], 0.0, atol=1e-9)
    free = (EX[1:] > 0.01 + 1e-6) & (EX[1:] < 1 - 1e-6)
    np.testing.assert_allclose(d["act"][free], 0.0, atol=1e-6)
    ok = np.all(np.abs(E) < 1 - 1e-9, axis=1)
    assert ok.all() and rep["clipped"]["actuator_excitation"] == 0
    assert np.abs(d["dyn"]).max() < 1e-5              # the torque-driven solve's tolerance
    assert max(np.abs(d["q"]).max(), np.abs(d["v"]).max()) < 1e-5
    # the solution
    res = T.simulate(skier, motion, opts)
    assert res.stats["success"]
    d = _muscle_defects(skier, opts, W, res.time_s, res.q_data, res.q, res.v, res.a,
                        res.excitation, np.column_stack([np.column_stack(
                            [res.ski_force_N[s] / W, res.ski_cop_local_m[s],
                             res.ski_free_moment_Nm[s] / 10.0]) for s in T.SIDES]),
                        res.activation, res.norm_tendon_force, res.norm_tendon_force_rate,
                        res.muscle_excitation)
    for k, tol in (("dyn", 1e-5), ("q", 1e-6), ("v", 1e-5), ("act", 1e-5), ("ft", 1e-5),
                   ("contraction", 1e-5)):
        assert np.abs(d[k]).max() < tol, (k, np.abs(d[k]).max())
    assert res.stats["guess"]["torque_iterations"] > 0
