"""Tracking simulation of a carved turn by direct collocation (issue 18; the seed's optimal
control problem; torque-driven, or driven by the 94 muscles: docs/tracking.md gives the status).

The skier (the 19-coordinate skier with boots, plates and skis) follows the measured kinematics
q_d(t) by optimal control (Betts 2010, ch. 4; De Groote et al. 2016, Ann Biomed Eng 44:2922, for
the implicit formulation): states x = [q, q_dot], the accelerations q_ddot as algebraic
variables, controls u = joint-actuator excitations e (tau_j = tau_max,j e_j, |e| <= 1; ideal
torque actuators, like OpenSim's CoordinateActuator) and the snow's wrench on each ski. The
multibody dynamics are written implicitly at every mesh point through :mod:`skimsk.cas`, so no
forward-dynamics (ABA) derivative is needed:

    rnea(q, q_dot, q_ddot) - S^T tau - sum_s J_s(q)^T w_s - J_com(q)^T F_drag = 0

(S selects the actuated joints; the six pelvis coordinates are unactuated: no residual force).
Snow contact, per ski s (the model's ``ski_<s>`` frame: x to the tip, z out of the base): a
force F_s (world) at a centre of pressure (x_c, y_c, 0) on the base, bounded to the running
edge, plus a free moment about the base normal - the twin's snow model
(:mod:`skimsk.twin.world`) - with the normal part F_s . z_s >= 0 (snow does not pull) and
Coulomb friction along the ski, F_s . x_s = -mu |F_s - (F_s . x_s) x_s| (the seed's mu = 0.08).
Air drag F_drag = -1/2 rho c_dA |v_com| v_com at the whole-body COM (:func:`skimsk.world.snow.
air_force`'s law; J_com^T F_drag is its generalized force). Integration: implicit Euler (default,
the seed's) or trapezoidal (:mod:`skimsk.tracking.transcription`) on N uniform mesh points.

Objective (the seed's, with an effort exponent p):
    J = 1/T int [ w1/n_d ||err_d||^2 + w2/n_m sum |e|^p + w3/n_xu (||x_dot||^2 + ||u_dot||^2) ] dt
err_d: coordinate errors over their noise scale (1 deg, 1 cm by default); ||x_dot||^2: the
velocity states' derivatives q_ddot over 100 rad/s^2 (10 m/s^2 for translations) - the
position states' derivatives are the skier's speed, which must not be penalized; ||u_dot||^2:
the controls' mesh-to-mesh rates (excitations over 10 /s, ski forces over 10 BW/s, centres of
pressure over 1 m/s, free moments over 100 N m/s). IPOPT (Waechter & Biegler 2006) through
``casadi.nlpsol`` with exact Hessians. Initial guess: ``"data"`` (the measured kinematics with
their spline derivatives, half the needed external force on each ski, joint torques from the
implicit dynamics) or ``"schussing"`` (a straight upright run between the measured start and end
points, independent of the joint kinematics).
Muscle-driven: reserve torques on every joint and, optionally, an explicit ideal "boot" torque
actuator at each ankle (the ski boot's shaft; ``boot_Nm``), each with its own effort weight,
their shares of the joint moments reported (``stats["actuator_share"]``). Under implicit Euler
mesh point 0 has quadrature weight 0 and its accelerations enter no defect, so its tracking
error is weighted by h (``track_first_node``; default when muscle-driven) - else q_0 is free.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from .. import cas
from ..errors import InputError, SolverError
from ..types import Motion
from . import transcription as tr

SIDES = ("r", "l")
ROOT_NV = 6
TORQUE_MAX_NM = {"hip": 300.0, "knee": 300.0, "ankle": 200.0, "lumbar": 300.0}
NC = 6                                  # contact unknowns per ski: F (3), COP (2), free moment


@dataclass(frozen=True)
class TrackingOptions:
    """Settings of :func:`simulate` (SI; see the module doc for the terms)."""

    nodes: int = 75                     # mesh points
    scheme: str = "implicit_euler"      # or "trapezoidal"
    w1: float = 1.0                     # tracking weight
    w2: float = 10.0                    # effort weight
    w3: float = 1e-3                    # smoothness weight
    effort_exponent: float = 2.0        # p in sum |e|^p
    initial_guess: str = "data"         # or "schussing"; muscle-driven also "tracking"
    muscles: bool = False               # the 94 muscles (+ weak reserve torques) drive the joints
    reserve_Nm: float = 20.0            # muscle-driven: reserve actuators' tau_max
    reserve_weight: float = 10.0        # muscle-driven: reserves' effort weight over the muscles'
    reserve_max_Nm: dict | None = None  # muscle-driven: tau_max of the reserves by coordinate
                                        # prefix (e.g. {"lumbar": 50}); others reserve_Nm
    boot_Nm: float = 0.0                # muscle-driven: tau_max of an explicit ideal "boot"
                                        # actuator at each ankle (replaces its reserve); 0: none
    boot_weight: float = 1.0            # its effort weight over the muscles'
    track_first_node: bool | None = None  # implicit Euler: the tracking term also at mesh
                                        # point 0 (weight h); None: when muscle-driven
    mu: float = 0.08                    # snow friction coefficient along the ski
    cda_m2: float = 0.45                # drag area
    rho_kgpm3: float = 1.07             # air density
    angle_sd_rad: float = math.radians(1.0)     # tracking scale of rotations
    translation_sd_m: float = 0.01              # tracking scale of translations
    torque_max_Nm: dict = field(default_factory=lambda: dict(TORQUE_MAX_NM))  # by joint prefix
    cop_x_m: tuple = (-0.7, 0.7)        # COP range along the ski from the ski frame origin
    cop_y_m: float = 0.045              # |COP| across the ski
    free_moment_max_Nm: float = 100.0
    time_range_s: tuple | None = None   # (t0, t1) inside the data; None: all of it
    max_iter: int = 1000
    tol: float = 1e-6
    print_level: int = 0
    expand: bool = True                 # IPOPT's functions as SX (faster calls, slower build)
    ipopt_options: dict | None = None   # extra IPOPT options (names without "ipopt.")

    def __post_init__(self):
        tr.check_scheme(self.scheme)
        if not (isinstance(self.nodes, (int, np.integer)) and self.nodes >= 3):
            raise InputError(f"tracking: nodes = {self.nodes!r} must be an integer >= 3")
        if self.initial_guess not in ("data", "schussing", "tracking"):
            raise InputError(f"tracking: initial_guess {self.initial_guess!r} must be 'data', "
                             "'schussing' or (muscle-driven) 'tracking'")
        if self.initial_guess == "tracking" and not self.muscles:
            raise InputError("tracking: initial_guess 'tracking' (a torque-driven tracking "
                             "solution + muscle redundancy) is for the muscle-driven problem; "
                             "torque-driven use 'data'")
        if not self.effort_exponent >= 1:
            raise InputError(f"tracking: effort_exponent {self.effort_exponent} must be >= 1")
        for k in ("w1", "w2", "w3", "mu", "cda_m2", "rho_kgpm3"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"tracking: {k} = {v!r} must be finite and >= 0")


@dataclass(frozen=True)
class TrackingResult:
    """A tracking simulation on the mesh ``time_s`` (N,). World = the model's ground (trial
    frame); contact forces act on the skis; moments about the centre of pressure."""

    time_s: np.ndarray
    coordinates: tuple[str, ...]
    q: np.ndarray                       # (N, n) rad, m
    v: np.ndarray                       # (N, n)
    a: np.ndarray                       # (N, n)
    q_data: np.ndarray                  # (N, n) the tracked kinematics on the mesh
    actuators: tuple[str, ...]          # actuated coordinates
    excitation: np.ndarray              # (N, na) in [-1, 1]
    torque_Nm: np.ndarray               # (N, na)
    ski_force_N: dict                   # side -> (N, 3) world
    ski_cop_m: dict                     # side -> (N, 3) world
    ski_cop_local_m: dict               # side -> (N, 2) (x along, y across) in the ski frame
    ski_free_moment_Nm: dict            # side -> (N,) about the base normal
    drag_N: np.ndarray                  # (N, 3)
    com_m: np.ndarray                   # (N, 3)
    ski_origin_m: dict                  # side -> (N, 3) simulated ski frame origins
    ski_origin_data_m: dict             # side -> (N, 3) of the tracked kinematics
    options: TrackingOptions
    stats: dict
    muscles: tuple[str, ...] = ()       # muscle-driven: muscle names, and per muscle (N, m):
    activation: np.ndarray | None = None
    muscle_excitation: np.ndarray | None = None
    norm_tendon_force: np.ndarray | None = None
    norm_tendon_force_rate: np.ndarray | None = None     # dF_T~/dt (1/s)
    muscle_force_N: np.ndarray | None = None
    norm_fiber_length: np.ndarray | None = None
    muscle_moment_Nm: np.ndarray | None = None   # (N, nv) generalized muscle forces

    @property
    def motion(self) -> Motion:
        return Motion(self.coordinates, self.time_s, self.q, self.v, self.a,
                      {"source": "skimsk.tracking.turn"})

    def rmsd(self) -> dict:
        """Coordinate -> RMS of (simulated - tracked) over the mesh (rad or m)."""
        e = np.sqrt(np.mean((self.q - self.q_data) ** 2, axis=0))
        return dict(zip(self.coordinates, e.tolist()))

    def track_rmsd_m(self) -> dict:
        """Side -> RMS horizontal (x, y) distance of the simulated ski origin from the tracked
        one (m): the ski track error."""
        return {s: float(np.sqrt(np.mean(np.sum((self.ski_origin_m[s] - self.ski_origin_data_m[s])
                                                [:, :2] ** 2, 1)))) for s in SIDES}

    def outside_side(self) -> str:
        """"r" or "l": the ski with the larger mean normal force over the middle half."""
        N = len(self.time_s)
        mid = slice(N // 4, max(3 * N // 4, N // 4 + 1))
        f = {s: float(np.mean(np.linalg.norm(self.ski_force_N[s][mid], axis=1))) for s in SIDES}
        return max(f, key=f.get)


# ------------------------------------------------------------------------------ the problem
def _actuators(model):
    names = tuple(model.coordinates[ROOT_NV:])
    return names


def _torque_max(names, table: dict) -> np.ndarray:
    out = []
    for n in names:
        hit = [v for k, v in table.items() if n.startswith(k)]
        if not hit:
            raise InputError(f"tracking: no torque_max_Nm for coordinate {n!r} (keys are name "
                             f"prefixes: {sorted(table)})")
        out.append(float(hit[0]))
    return np.array(out)


def _scales(coords, opts: TrackingOptions):
    trans = np.array([c.endswith(("_tx", "_ty", "_tz")) for c in coords])
    sd = np.where(trans, opts.translation_sd_m, opts.angle_sd_rad)
    acc = np.where(trans, 10.0, 100.0)
    return trans, sd, acc


@dataclass(frozen=True)
class MuscleModel:
    """The muscles of a muscle-driven tracking: parameters, CasADi paths (length and dL/dq of
    q, :mod:`skimsk.muscles.surrogate`), De Groote curve constants."""

    muscles: object                     # skimsk.muscles.params.MuscleSet
    paths: object                       # skimsk.muscles.paths.PathFunctions
    curves: object                      # skimsk.muscles.degroote.DeGrooteConstants
    sparsity: object = None             # casadi.Sparsity of dL/dq (m, nv): the spanned coordinates


def muscle_model(model) -> MuscleModel:
    """The skier's 94 muscles with the committed path surrogate (fitted to OpenSim's paths)."""
    from ..muscles.collocation import model_curves
    from ..muscles.params import muscle_set
    from ..muscles.surrogate import skier_surrogate
    ms = muscle_set(model)
    pf = skier_surrogate().select(ms.names).path_functions(model.coordinates)
    sp = ca.Sparsity.dense(len(ms), len(model.coordinates))
    mask = np.zeros((len(ms), len(model.coordinates)), bool)
    for i, cols in enumerate(pf.spanned):
        mask[i, list(cols)] = True
    rows, cols_ = np.nonzero(mask)
    sp = ca.Sparsity.triplet(len(ms), len(model.coordinates), rows.tolist(), cols_.tolist())
    return MuscleModel(ms, pf, model_curves(ms), sp)


def path_reference(mus: MuscleModel, qd: np.ndarray):
    """Muscle-tendon lengths (m, N) and dL/dq (m, nv N, columns node-major) at the tracked
    kinematics qd (N, nv): the paths' linearization points."""
    L = np.column_stack([np.array(mus.paths.length(q)).ravel() for q in qd])
    D = [ca.DM(ca.project(ca.DM(mus.paths.jacobian(q)), mus.sparsity)) for q in qd]
    return L, ca.horzcat(*D)


def actuator_max(model, opts: TrackingOptions) -> np.ndarray:
    """tau_max (N m) of the joint actuators: the torque actuators, or the muscle-driven
    problem's reserves (``reserve_max_Nm`` by prefix, else ``reserve_Nm``; the ankles'
    ``boot_Nm`` when > 0)."""
    names = _actuators(model)
    if opts.muscles:
        table = dict(opts.reserve_max_Nm or {})
        out = []
        for n in names:
            if opts.boot_Nm > 0 and n.startswith("ankle_angle"):
                out.append(float(opts.boot_Nm))
                continue
            hit = [v for k, v in table.items() if n.startswith(k)]
            out.append(float(hit[0]) if hit else float(opts.reserve_Nm))
        return np.array(out)
    return _torque_max(names, opts.torque_max_Nm)


def actuator_kinds(model, opts: TrackingOptions) -> tuple[str, ...]:
    """Per actuated coordinate: "torque" (torque-driven), "reserve" or "boot" (muscle-driven)."""
    names = _actuators(model)
    if not opts.muscles:
        return ("torque",) * len(names)
    return tuple("boot" if opts.boot_Nm > 0 and n.startswith("ankle_angle") else "reserve"
                 for n in names)


def actuator_weights(model, opts: TrackingOptions) -> np.ndarray:
    """Muscle-driven: each reserve's / boot's effort weight over the muscles' (module doc)."""
    return np.array([opts.boot_weight if k == "boot" else opts.reserve_weight
                     for k in actuator_kinds(model, opts)])


DRAG_SMOOTH_M2PS2 = 1e-6       # added to |v|² so the drag's derivative exists at rest


def drag_N(opts, v_mps, speed_mps):
    """Air drag -1/2 rho c_dA |v| v (N) at the COM velocity ``v_mps`` with its (smoothed) speed:
    the same law in the problem (CasADi) and in the solution's reconstruction (numpy)."""
    return -0.5 * opts.rho_kgpm3 * opts.cda_m2 * speed_mps * v_mps


def node_function(model, opts: TrackingOptions, weight_N: float,
                  mus: MuscleModel | None = None) -> ca.Function:
    """One mesh point: ``Function('node', [q, v, a, e, c(, act, ft, dft)], [dyn, fric, normal,
    com, vcom(, res)])``. c (12,) = per ski [F/weight_N (3, world), COP x, y (m, ski frame),
    free moment/10 (N m)]; dyn (nv,) the implicit dynamics residual / weight_N, fric (2,) the
    Coulomb residual / weight_N, normal (2,) the normal forces / weight_N. With muscles: their
    activations, normalized tendon forces F_T~ and dF_T~/dt / 10 (1/s) in, with the paths
    linearized about q_ref (lengths l_ref + dl_dq (q - q_ref), lengthening speeds dl_dq v,
    generalized forces -dl_dq^T F0 F_T~ in dyn); De Groote's contraction residual out."""
    pm = model.pin_model
    nv = pm.nv
    names = _actuators(model)
    tmax = actuator_max(model, opts)
    q, v, a = ca.SX.sym("q", nv), ca.SX.sym("v", nv), ca.SX.sym("a", nv)
    e = ca.SX.sym("e", len(names))
    c = ca.SX.sym("c", NC * len(SIDES))
    tau = cas.rnea_function(pm)(q, v, a)
    gen = ca.vertcat(ca.DM.zeros(ROOT_NV), tmax * e)
    fric, normal = [], []
    for i, s in enumerate(SIDES):
        fid = pm.getFrameId(f"ski_{s}")
        H = cas.frame_placement_function(pm, fid)(q)
        R = H[:3, :3]
        J = cas.frame_jacobian_function(pm, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)(q)
        ci = c[NC * i:NC * (i + 1)]
        F = weight_N * ci[0:3]
        r = ca.mtimes(R, ca.vertcat(ci[3], ci[4], 0))            # COP from the ski origin
        M = ca.cross(r, F) + 10.0 * ci[5] * R[:, 2]
        gen = gen + ca.mtimes(J.T, ca.vertcat(F, M))
        fx = ca.dot(F, R[:, 0])
        perp = F - fx * R[:, 0]
        fric.append((fx + opts.mu * ca.sqrt(ca.dot(perp, perp) + 1.0)) / weight_N)
        normal.append(ca.dot(F, R[:, 2]) / weight_N)
    com = cas.center_of_mass_function(pm)(q)
    Jc = ca.jacobian(com, q)
    vc = ca.mtimes(Jc, v)
    fd = drag_N(opts, vc, ca.sqrt(ca.dot(vc, vc) + DRAG_SMOOTH_M2PS2))
    gen = gen + ca.mtimes(Jc.T, fd)
    ins, outs = [q, v, a, e, c], []
    if mus is not None:
        from ..muscles import degroote as dg
        ms = mus.muscles
        m = len(ms)
        act, ft, dft = (ca.SX.sym(n, m) for n in ("act", "ft", "dft"))
        qr, L0 = ca.SX.sym("q_ref", nv), ca.SX.sym("l_ref", m)
        D = ca.SX.sym("dl_dq", ca.Sparsity(mus.sparsity))        # dL/dq at q_ref
        L = L0 + ca.mtimes(D, q - qr)
        gen = gen - ca.mtimes(D.T, ms.f0_N * ft)
        res = dg.contraction_residual(act, L, ca.mtimes(D, v), ft, 10.0 * dft, ms.l_opt_m,
                                      ms.l_slack_m, ms.alpha_opt_rad, ms.v_max_lopt_per_s,
                                      mus.curves)
        ins += [act, ft, dft, qr, L0, D]
        outs = [res]
    dyn = (tau - gen) / weight_N
    names_in = ["q", "v", "a", "e", "c", "act", "ft", "dft", "q_ref", "l_ref", "dl_dq"][:len(ins)]
    names_out = ["dyn", "fric", "normal", "com", "vcom", "res"][:5 + len(outs)]
    return ca.Function("node", ins, [dyn, ca.vertcat(*fric), ca.vertcat(*normal), com, vc,
                                     *outs], names_in, names_out)


def _spline(t, y, tn):
    from scipy.interpolate import make_interp_spline
    sp = make_interp_spline(t, y, k=5 if len(t) > 5 else 3, axis=0)
    return sp(tn), sp.derivative(1)(tn), sp.derivative(2)(tn)


def _mesh(motion: Motion, opts: TrackingOptions):
    t = np.asarray(motion.time_s, float)
    t0, t1 = (t[0], t[-1]) if opts.time_range_s is None else map(float, opts.time_range_s)
    if not (t[0] - 1e-9 <= t0 < t1 <= t[-1] + 1e-9):
        raise InputError(f"tracking: time_range_s ({t0}, {t1}) s is not inside the data "
                         f"{t[0]:.4f}..{t[-1]:.4f} s")
    return np.linspace(t0, t1, opts.nodes)


def _guess(model, node, tn, qd, vd, ad, opts, weight_N, tmax, mus=None, refs=()):
    """Initial guess [Q, V, A, E, C (, ACT, FT, DFT)] as (N, n) arrays (module doc). Muscles:
    the minimum-norm tendon forces that make the joint moments of the guess (rigid tendon),
    activations equal to them, reserves for the rest."""
    pm = model.pin_model
    N = len(tn)
    if opts.initial_guess == "schussing":
        Q = np.tile(np.asarray(model.default_q, float), (N, 1))
        root = slice(0, 3)
        s = (tn - tn[0]) / (tn[-1] - tn[0])
        Q[:, root] = qd[0, root] + np.outer(s, qd[-1, root] - qd[0, root])
        V = np.zeros_like(Q)
        V[:, root] = (qd[-1, root] - qd[0, root]) / (tn[-1] - tn[0])
        A = np.zeros_like(Q)
    else:
        Q, V, A = qd.copy(), vd.copy(), ad.copy()
    # external force needed: M (a_com - g) less drag, half on each ski along its base normal
    mass = sum(pm.inertias[i].mass for i in range(1, pm.njoints))
    d = pm.createData()
    C = np.zeros((N, NC * len(SIDES)))
    g = np.asarray(pm.gravity.linear, float)
    for k in range(N):
        pin.centerOfMass(pm, d, Q[k], V[k], A[k])
        F = mass * (d.acom[0] - g)
        for i in range(len(SIDES)):
            C[k, NC * i:NC * i + 3] = 0.5 * F / weight_N
    # joint moments from the implicit dynamics with those contact forces (no actuator)
    E = np.zeros((N, len(tmax)))
    f = node.map(N)
    extra = []
    if mus is not None:
        m = len(mus.muscles)
        extra = [np.zeros((m, N))] * 3 + list(refs)
    need = np.array(f(Q.T, V.T, A.T, E.T, C.T, *extra)[0]).T[:, ROOT_NV:] * weight_N
    if mus is None:
        return [Q, V, A, np.clip(need / tmax, -1.0, 1.0), C]
    ms = mus.muscles
    FT = np.zeros((N, m))
    for k in range(N):
        B = -np.array(mus.paths.jacobian(Q[k])).T[ROOT_NV:] * ms.f0_N       # (nj, m)
        FT[k] = np.linalg.lstsq(B, need[k], rcond=None)[0]
    FT = np.clip(FT, 0.0, 1.0)
    ACT = np.clip(FT, 0.02, 1.0)
    B_all = [-np.array(mus.paths.jacobian(Q[k])).T[ROOT_NV:] * ms.f0_N for k in range(N)]
    rest = need - np.stack([B_all[k] @ FT[k] for k in range(N)])
    DFT = np.clip(np.gradient(FT, tn, axis=0) / 10.0, -10.0, 10.0)
    return [Q, V, A, np.clip(rest / tmax, -1.0, 1.0), C, ACT, FT, DFT]


def tracking_guess(model, motion, opts, node, tn, qd, weight_N, tmax, mus, refs):
    """Muscle-driven guess ``"tracking"`` (:mod:`skimsk.tracking.guess`): the torque-driven
    tracking solution on the same mesh (same objective weights; mesh point 0 tracked as in the
    muscle-driven problem), static optimization on its joint moments with the OCP's linearized
    paths, the muscle states consistent with the defects. Returns the guess blocks [Q, V, A, E,
    C, ACT, FT, DFT, EX] (N, n) and a report (torque-driven iterations and CPU s, clips)."""
    from dataclasses import replace

    from .guess import muscle_guess
    pm = model.pin_model
    nv, N = pm.nv, len(tn)
    first = opts.muscles if opts.track_first_node is None else opts.track_first_node
    t0 = time.process_time()
    tq = simulate(model, motion, replace(opts, muscles=False, initial_guess="data",
                                         track_first_node=first, ipopt_options=None))
    t_tq = time.process_time() - t0
    Q, V, A = tq.q, tq.v, tq.a
    na = len(tmax)
    m = len(mus.muscles)
    C = np.column_stack([np.column_stack([tq.ski_force_N[s] / weight_N, tq.ski_cop_local_m[s],
                                          tq.ski_free_moment_Nm[s] / 10.0]) for s in SIDES])
    zero = np.zeros((m, N))
    need = np.array(node.map(N)(Q.T, V.T, A.T, np.zeros((na, N)), C.T, zero, zero, zero,
                                *refs)[0]).T[:, ROOT_NV:] * weight_N
    L0 = np.array(refs[1])
    D = np.array(refs[2]).reshape(m, N, nv).transpose(1, 0, 2)    # (N, m, nv) dL/dq at q_d
    L = L0.T + np.einsum("tmq,tq->tm", D, Q - qd)
    vmt = np.einsum("tmq,tq->tm", D, V)
    R = -D[:, :, ROOT_NV:]
    g = muscle_guess(opts.scheme, tn, L, vmt, R, need, mus.muscles, mus.curves,
                     _actuators(model), tmax, actuator_weights(model, opts),
                     opts.effort_exponent)
    report = {"torque_iterations": tq.stats["iterations"], "torque_cpu_s": round(t_tq, 3),
              "clipped": g.clipped}
    return ([Q, V, A, g.actuator_excitation, C, g.activation, g.tendon_force,
             g.tendon_force_rate / 10.0, g.excitation], report)


def simulate(model, motion: Motion, options: TrackingOptions = TrackingOptions()) -> TrackingResult:
    """Track ``motion`` (the measured kinematics in the model's coordinate order, rad/m) with
    the skier ``model`` (MskModel with skis ``ski_r``/``ski_l``; its muscles when
    ``options.muscles``) by direct collocation (module doc). Raises SolverError (with the last
    iterate) when IPOPT fails."""
    opts = options
    pm = model.pin_model
    coords = tuple(model.coordinates)
    if tuple(motion.coordinates) != coords:
        idx = [motion.coordinates.index(c) if c in motion.coordinates else None for c in coords]
        if None in idx:
            miss = [c for c, i in zip(coords, idx) if i is None]
            raise InputError(f"tracking: the motion lacks the model's coordinates {miss}")
        motion = Motion(coords, motion.time_s, np.asarray(motion.q)[:, idx])
    for s in SIDES:
        if not pm.existFrame(f"ski_{s}"):
            raise InputError(f"tracking: the model {model.path} has no frame ski_{s} (use the "
                             "skier model with its skis, models/skier)")
    nv, N = pm.nv, opts.nodes
    names = _actuators(model)
    na = len(names)
    tmax = actuator_max(model, opts)
    mus = muscle_model(model) if opts.muscles else None
    m = 0 if mus is None else len(mus.muscles)
    mass = sum(pm.inertias[i].mass for i in range(1, pm.njoints))
    weight_N = mass * float(np.linalg.norm(pm.gravity.linear))
    tn = _mesh(motion, opts)
    h = float(tn[1] - tn[0])
    T = float(tn[-1] - tn[0])
    qd, vd, ad = _spline(np.asarray(motion.time_s, float), np.asarray(motion.q, float), tn)
    _, sd, acc_sc = _scales(coords, opts)

    t_build = time.process_time()
    node = node_function(model, opts, weight_N, mus)
    Q, V, A = (ca.MX.sym(n, nv, N) for n in ("Q", "V", "A"))
    E = ca.MX.sym("E", na, N)
    C = ca.MX.sym("C", NC * len(SIDES), N)
    mats = [Q, V, A, E, C]
    if mus is not None:
        ACT, EX, FT, DFT = (ca.MX.sym(n, m, N) for n in ("ACT", "EX", "FT", "DFT"))
        refs = [ca.DM(qd.T), *map(ca.DM, path_reference(mus, qd))]
        out = node.map(N)(Q, V, A, E, C, ACT, FT, DFT, *refs)
        mats += [ACT, FT, DFT, EX]
    else:
        out = node.map(N)(Q, V, A, E, C)
    dyn, fric, normal = out[0], out[1], out[2]
    w = ca.DM(tr.quadrature_weights(opts.scheme, h, N)).T
    p = float(opts.effort_exponent)
    pw = (lambda x: x ** 2) if p == 2 else (lambda x: (x ** 2 + 1e-8) ** (p / 2))
    err = (Q - ca.DM(qd.T)) / ca.DM(sd)
    rate_c = np.tile([10.0, 10.0, 10.0, 1.0, 1.0, 10.0], len(SIDES))
    cons = [ca.vec(dyn), ca.vec(fric), ca.vec(tr.defects(opts.scheme, h, Q, V)),
            ca.vec(tr.defects(opts.scheme, h, V, A))]
    xdot = [A / ca.DM(acc_sc)]
    if mus is None:
        effort = ca.sum1(pw(E))
        n_m = na
        U, rate = ca.vertcat(E, C), np.r_[[10.0] * na, rate_c]
    else:
        from ..muscles import degroote as dg
        ex_s, a_s = ca.SX.sym("e", m), ca.SX.sym("a", m)
        adot = ca.Function("adot", [ex_s, a_s], [dg.activation_derivative(ex_s, a_s, mus.curves)])
        AD = adot.map(N)(EX, ACT)
        cons += [ca.vec(out[5]), ca.vec(tr.defects(opts.scheme, h, ACT, AD)),
                 ca.vec(tr.defects(opts.scheme, h, FT, 10.0 * DFT))]
        effort = ca.sum1(pw(ACT)) + ca.sum1(ca.DM(actuator_weights(model, opts)) * E ** 2)
        n_m = m
        xdot += [AD / 10.0, DFT]                     # da/dt over 10 /s, dF_T~/dt over 10 /s
        U, rate = ca.vertcat(E, C, EX, DFT), np.r_[[10.0] * na, rate_c, [10.0] * m, [10.0] * m]
    udot = tr.finite_rate(h, U) / ca.DM(rate)
    n_xu = int(sum(x.shape[0] for x in xdot)) + int(U.shape[0])
    wt = np.array(tr.quadrature_weights(opts.scheme, h, N))
    first = opts.muscles if opts.track_first_node is None else opts.track_first_node
    if first and opts.scheme == "implicit_euler":
        wt[0] = h                # else q_0 is free (weight 0; a_0 enters no defect)
    J = (opts.w1 / nv * ca.sum2(ca.DM(wt).T * ca.sum1(err ** 2))
         + opts.w2 / n_m * ca.sum2(w * effort)
         + opts.w3 / n_xu * (ca.sum2(w * sum(ca.sum1(x ** 2) for x in xdot))
                             + h * ca.sum1(ca.sum2(udot ** 2)))) / T
    X = ca.vertcat(*(ca.vec(x) for x in mats))
    G = ca.vertcat(*cons, ca.vec(normal))
    n_eq = int(sum(c_.numel() for c_ in cons))
    lbg = np.r_[np.zeros(n_eq), np.zeros(len(SIDES) * N)]
    ubg = np.r_[np.zeros(n_eq), np.full(len(SIDES) * N, np.inf)]
    lo = np.array([model.ranges[c][0] for c in coords])
    hi = np.array([model.ranges[c][1] for c in coords])
    c_lo = np.tile([-10, -10, -10, opts.cop_x_m[0], -opts.cop_y_m,
                    -opts.free_moment_max_Nm / 10], len(SIDES))
    c_hi = np.tile([10, 10, 10, opts.cop_x_m[1], opts.cop_y_m,
                    opts.free_moment_max_Nm / 10], len(SIDES))
    rep = lambda x: np.repeat(np.asarray(x, float)[None], N, 0).T.ravel(order="F")
    lbx = [rep(lo), np.full(2 * nv * N, -np.inf), np.full(na * N, -1.0), rep(c_lo)]
    ubx = [rep(hi), np.full(2 * nv * N, np.inf), np.full(na * N, 1.0), rep(c_hi)]
    if mus is not None:
        amin = 0.01
        lbx += [np.full(m * N, amin), np.zeros(m * N), np.full(m * N, -10.0), np.full(m * N, amin)]
        ubx += [np.ones(m * N), np.full(m * N, 5.0), np.full(m * N, 10.0), np.ones(m * N)]
    lbx, ubx = np.concatenate(lbx), np.concatenate(ubx)
    t_guess = time.process_time()
    guess_report = {}
    if opts.initial_guess == "tracking":
        g0, guess_report = tracking_guess(model, motion, opts, node, tn, qd, weight_N, tmax,
                                          mus, refs)
    else:
        g0 = _guess(model, node, tn, qd, vd, ad, opts, weight_N, tmax, mus,
                    refs if mus is not None else ())
        if mus is not None:
            g0.append(g0[5])                         # excitations = activations
    guess_cpu = time.process_time() - t_guess
    x0 = np.clip(np.concatenate([np.asarray(x, float).ravel() for x in g0]), lbx, ubx)
    ipopt = {"ipopt.print_level": opts.print_level, "print_time": False, "ipopt.sb": "yes",
             "ipopt.tol": opts.tol, "ipopt.max_iter": opts.max_iter,
             "ipopt.mu_strategy": "adaptive", "ipopt.linear_solver": "mumps",
             "expand": bool(opts.expand)}
    if mus is not None:       # De Groote's muscle states are stiff: accept a looser optimum
        ipopt.update({"ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 5,
                      "ipopt.acceptable_constr_viol_tol": 1e-5})
    if opts.initial_guess == "tracking":    # the guess is near the optimum: start there,
        ipopt.update({"ipopt.warm_start_init_point": "yes",  # not pushed 1e-2 off its bounds
                      "ipopt.mu_init": 1e-3, "ipopt.warm_start_bound_push": 1e-6,
                      "ipopt.warm_start_mult_bound_push": 1e-6})
    ipopt.update({f"ipopt.{k}": v for k, v in (opts.ipopt_options or {}).items()})
    solver = ca.nlpsol("tracking", "ipopt", {"x": X, "f": J, "g": G}, ipopt)
    t_solve = time.process_time()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    t_end = time.process_time()
    st = solver.stats()
    xs = np.array(sol["x"]).ravel()
    if not st.get("success", False):
        raise SolverError(f"tracking: IPOPT did not converge ({N} nodes, scheme {opts.scheme})",
                          st.get("return_status", "?"), st.get("iter_count"), xs)
    return _result(model, node, opts, xs, tn, qd, names, tmax, weight_N, st, mus,
                   refs if mus is not None else (),
                   {"build_cpu_s": t_solve - t_build - guess_cpu, "guess_cpu_s": guess_cpu,
                    "solve_cpu_s": t_end - t_solve, "guess": guess_report,
                    "objective": float(sol["f"]), "n_variables": int(X.numel()),
                    "n_constraints": int(G.numel())})


def _result(model, node, opts, xs, tn, qd, names, tmax, weight_N, st, mus, refs, extra
            ) -> TrackingResult:
    pm = model.pin_model
    nv, N, na = pm.nv, len(tn), len(names)
    m = 0 if mus is None else len(mus.muscles)
    sizes = [nv, nv, nv, na, NC * len(SIDES)] + ([m] * 4 if mus is not None else [])
    out, k = [], 0
    for n in sizes:                                  # each block is vec((n, N)): node-major
        out.append(xs[k:k + n * N].reshape(N, n))
        k += n * N
    Q, V, A, E, C = out[:5]
    res = node.map(N)(*(x.T for x in out[:5]), *(x.T for x in out[5:8]), *refs)
    com, vcom = np.array(res[3]).T, np.array(res[4]).T
    fd = drag_N(opts, vcom, np.sqrt(np.sum(vcom ** 2, 1) + DRAG_SMOOTH_M2PS2)[:, None])
    d = pm.createData()
    F, P, Pl, Tz, O, Od = {}, {}, {}, {}, {}, {}
    for i, s in enumerate(SIDES):
        fid = pm.getFrameId(f"ski_{s}")
        ci = C[:, NC * i:NC * (i + 1)]
        F[s] = weight_N * ci[:, :3]
        Pl[s] = ci[:, 3:5].copy()
        Tz[s] = 10.0 * ci[:, 5]
        P[s], O[s], Od[s] = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
        for j in range(N):
            pin.framesForwardKinematics(pm, d, qd[j])
            Od[s][j] = d.oMf[fid].translation
            pin.framesForwardKinematics(pm, d, Q[j])
            X = d.oMf[fid]
            O[s][j] = X.translation
            P[s][j] = X.act(np.array([Pl[s][j, 0], Pl[s][j, 1], 0.0]))
    dyn = np.array(res[0]).T * weight_N
    stats = {"return_status": st.get("return_status"), "success": bool(st.get("success")),
             "iterations": int(st.get("iter_count", -1)), "scheme": opts.scheme, "nodes": N,
             "max_dynamics_residual": float(np.max(np.abs(dyn))),
             "actuators": "muscles" if mus is not None else "torque", **extra}
    mkw = {}
    if mus is not None:
        from ..muscles import degroote as dg
        ACT, FT, DFT, EX = out[5:9]
        ms = mus.muscles
        L = np.stack([np.array(mus.paths.length(q)).ravel() for q in Q])   # exact paths at
        dL = np.stack([np.array(mus.paths.jacobian(q)) for q in Q])          # the simulated q
        vmt = np.einsum("tmq,tq->tm", dL, V)
        fib = dg.fiber_from_tendon_force(L, vmt, FT, 10.0 * DFT, ms.l_opt_m, ms.l_slack_m,
                                         ms.alpha_opt_rad, ms.v_max_lopt_per_s, mus.curves)
        exact = dg.contraction_residual(ACT, L, vmt, FT, 10.0 * DFT, ms.l_opt_m, ms.l_slack_m,
                                        ms.alpha_opt_rad, ms.v_max_lopt_per_s, mus.curves)
        stats["max_contraction_residual"] = float(np.max(np.abs(np.array(res[5]))))
        # the linearized paths' error: the residual with the exact paths at the simulated q
        stats["max_contraction_residual_exact_paths"] = float(np.max(np.abs(exact)))
        mm = -np.einsum("tmq,tm->tq", dL, FT * ms.f0_N)[:, ROOT_NV:]
        tq = E * tmax
        rms = lambda x: np.sqrt(np.mean(x ** 2, axis=0))
        share = rms(tq) / np.maximum(rms(tq + mm), 1e-9)
        kinds = actuator_kinds(model, opts)
        stats["actuator_share"] = {f"{k}:{n}": round(float(v), 4)
                                   for k, n, v in zip(kinds, names, share)}
        stats["actuator_peak_Nm"] = {f"{k}:{n}": round(float(v), 2) for k, n, v in
                                     zip(kinds, names, np.abs(tq).max(0))}
        mkw = {"muscles": tuple(ms.names), "activation": ACT, "muscle_excitation": EX,
                   "norm_tendon_force": FT, "norm_tendon_force_rate": 10.0 * DFT,
                   "muscle_force_N": FT * ms.f0_N,
                   "norm_fiber_length": np.asarray(fib.norm_length),
                   "muscle_moment_Nm": -np.einsum("tmq,tm->tq", dL, FT * ms.f0_N)}
    return TrackingResult(tn, tuple(model.coordinates), Q, V, A, qd, names, E, E * tmax, F, P, Pl,
                          Tz, fd, com, O, Od, opts, stats, **mkw)


# ------------------------------------------------------------------------------ setups
def options_from_setup(setup: dict) -> TrackingOptions:
    """TrackingOptions from a parsed setup (``[collocation] nodes scheme``, ``[objective] w1 w2
    w3 effort_exponent``, ``[initial_guess] kind``, ``[muscles] enabled``, ``[world] mu cda_m2
    rho_kgpm3``, ``[solver] max_iter tol print_level``, ``[trial] time_range_s``)."""
    col, obj = setup.get("collocation", {}), setup.get("objective", {})
    ig, mus = setup.get("initial_guess", {}), setup.get("muscles", {})
    world, sol, trial = setup.get("world", {}), setup.get("solver", {}), setup.get("trial", {})
    d = TrackingOptions()
    tr_ = trial.get("time_range_s")
    return TrackingOptions(
        nodes=int(col.get("nodes", d.nodes)), scheme=str(col.get("scheme", d.scheme)),
        w1=float(obj.get("w1", d.w1)), w2=float(obj.get("w2", d.w2)),
        w3=float(obj.get("w3", d.w3)),
        effort_exponent=float(obj.get("effort_exponent", d.effort_exponent)),
        initial_guess=str(ig.get("kind", d.initial_guess)),
        muscles=bool(mus.get("enabled", d.muscles)),
        reserve_Nm=float(mus.get("reserve_Nm", d.reserve_Nm)),
        reserve_weight=float(mus.get("reserve_weight", d.reserve_weight)),
        reserve_max_Nm=(None if mus.get("reserve_max_Nm") is None
                        else {str(k): float(v) for k, v in mus["reserve_max_Nm"].items()}),
        boot_Nm=float(mus.get("boot_Nm", d.boot_Nm)),
        boot_weight=float(mus.get("boot_weight", d.boot_weight)),
        track_first_node=(None if obj.get("track_first_node") is None
                          else bool(obj["track_first_node"])),
        mu=float(world.get("mu", d.mu)),
        cda_m2=float(world.get("cda_m2", d.cda_m2)),
        rho_kgpm3=float(world.get("rho_kgpm3", d.rho_kgpm3)),
        time_range_s=None if tr_ is None else tuple(map(float, tr_)),
        max_iter=int(sol.get("max_iter", d.max_iter)), tol=float(sol.get("tol", d.tol)),
        print_level=int(sol.get("print_level", d.print_level)))


def measured_motion(trial_dir, model, setup: dict) -> Motion:
    """The kinematics to track: ``[trial] motion_file`` (an IK .mot of the trial), else the
    trial's keypoints reconstructed (DLT + smoothing, :mod:`skimsk.video.process`) and smooth IK
    (:func:`skimsk.ik.solve_ik_smooth`, settings ``[trial] ik_setup`` or ik/skier_twin.toml)."""
    trial = setup.get("trial", {})
    mot = trial.get("motion_file")
    if mot is not None:
        from ..io import motion_from_table, read_sto
        trans = {c for c in model.coordinates if c.endswith(("_tx", "_ty", "_tz"))}
        return motion_from_table(read_sto(mot), trans, list(model.coordinates))
    from ..config import load_setup
    from ..ik import solve_ik_smooth
    from ..ik.setup import settings_from_setup
    from ..paths import project_root
    from ..trial import read_trial
    from ..video.process import process_trial
    tr_ = read_trial(trial_dir)
    traj = process_trial(tr_).smoothed
    ik_setup = trial.get("ik_setup") or project_root() / "ik" / "skier_twin.toml"
    return solve_ik_smooth(model, traj, settings_from_setup(load_setup(ik_setup))).motion


def _trial_dir(setup: dict):
    d = setup.get("trial", {}).get("dir")
    if d is None:
        return None
    d = Path(d).expanduser()
    base = setup.get("_setup_path")
    if not d.is_absolute() and base is not None:
        d = Path(base).parent / d
    return d


def simulate_setup(setup: dict, output_dir: str) -> dict:
    """One tracking simulation from a parsed setup (TOML as a dict, e.g. from
    ``skimsk.config.load_setup``; keys in ``tracking/twin_turn.toml``), its files written
    atomically into ``output_dir`` (summary.json last); returns the JSON-able summary
    (:func:`skimsk.tracking.outputs.summary`)."""
    import json

    from .._atomic import atomic_write_text
    from ..model import load_model
    from ..paths import project_root
    from .outputs import acl_from_result, summary, write_outputs
    trial_dir = _trial_dir(setup)
    mot = setup.get("trial", {}).get("motion_file")
    if trial_dir is None and mot is None:
        raise InputError("tracking setup: give [trial] dir (a trial folder) or [trial] "
                         "motion_file (an IK .mot)")
    if trial_dir is not None and not trial_dir.is_dir():
        raise InputError(f"tracking setup: [trial] dir {trial_dir} is not a folder (generate "
                         "the twin first: skimsk twin skimsk/twin/setups/baseline.toml -o DIR)")
    opts = options_from_setup(setup)
    model_dir = setup.get("model") or project_root() / "models" / "skier"
    model = load_model(model_dir, ground_up="z")
    motion = measured_motion(trial_dir, model, setup)
    t0 = time.perf_counter()
    res = simulate(model, motion, opts)
    wall = time.perf_counter() - t0
    acl, idl = acl_from_result(model, res)
    st = res.stats
    summ = summary(res, acl, solve_s=st["guess_cpu_s"] + st["build_cpu_s"] + st["solve_cpu_s"])
    summ["wall_s"] = round(wall, 3)
    write_outputs(model, res, output_dir, acl, idl, {"wall_s": wall})
    atomic_write_text(Path(output_dir) / "summary.json", json.dumps(summ, indent=1))
    return summ
