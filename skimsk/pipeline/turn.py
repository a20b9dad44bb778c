"""The carved-turn pipeline as plain functions, one per stage (issue 8).

    trial -> reconstruct (DLT + smoothing) -> scale (keypoints) -> kinematics (smooth IK)
          -> dynamics (ID: plate(s) + air drag + the unmeasured ski from the residual)
          -> knee (intersegmental knee loads) -> muscles (static optimization) -> acl -> gap

Each function takes and returns the stage objects of the modules it calls and, when given a
``log`` list, appends a :class:`StageRecord` (name, wall time, headline numbers, notes) - a pass
log in the manner of AddBiomechanics' processing passes (Werling et al. 2023, PLoS ONE
18:e0295152). Methods: DLT (Abdel-Aziz & Karara 1971) and GCV quintic splines (Woltring 1986),
Pinocchio RNEA (Featherstone 2008), static optimization (Crowninshield & Brand 1981), the ACL
model of Kernozek & Ragan 2008 / Weinhandl et al. 2013 (:mod:`skimsk.knee.acl`), the gap diagnosis of
:mod:`skimsk.gap`. The unmeasured ski's load is an *estimate*: the whole-body Newton-Euler
residual of the ID with the measured plate(s) and drag, applied to that ski; it carries every
error of the kinematics, the mass model and the drag assumption.

Plates and ski inertia: a plate between ski and binding measures the wrench the ski applies to
the binding (shared conventions), i.e. the snow's wrench plus the ski's weight minus its
inertial wrench. So the ID runs on the model without the inertia of the *plated* skis
(:func:`skimsk.dynamics.snow_loads.id_model_for_plates`: the ``ski_<s>`` links, ski + binding, taken
out) - else the ski would count twice. A ski without a plate keeps its inertia: its estimated
load is the whole-body residual, which is then the snow's wrench on that ski (what the motion
of the skier *with* that ski still needs), applied to the ski body. Air drag acts at the COM
of the skier with equipment (:class:`skimsk.dynamics.snow_loads.EvaluatedOn` the full model). Body
weight (BW) = the trial's ``[skier] mass_kg`` (body mass without equipment) × g.

Filtering: the IK coordinates and the plate wrenches are low-passed at the same cut-off before
inverse dynamics (Kristianslund, Krosshaug & van den Bogert 2012; Bisseling & Hof 2006 showed
the artefacts of unequal cut-offs), by default the keypoint splines' own cut-off
(:func:`kinematics_cutoff_hz`). The gap diagnosis leaves the first and last ``EDGE_S`` of a
trial out of its windows (end effects of the smoothing).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..dynamics.loads import plates_from_trial as plate_loads
from ..errors import InputError

SIDES = ("r", "l")
GROUPS = {"quadriceps": ("rect_fem", "vas_med", "vas_int", "vas_lat"),
          "hamstrings": ("semimem", "semiten", "bifemlh", "bifemsh"),
          "gastrocnemii": ("med_gas", "lat_gas")}
PROXIMAL = {"pelvis", "femur_r", "femur_l"}
EQUIPMENT_PREFIXES = ("boot_", "ski_", "plate_")
CDA_M2 = 0.45          # drag area of a GS skier, m² (Meyer et al. 2012, Med Sci Sports Exerc 44:1109)
SITE_ALTITUDE_M, SITE_TEMPERATURE_C = 1564.0, 0.0   # the analyst's assumed site (-> ρ ≈ 1.07 kg/m³)
# kinematics and plate wrenches low-passed at the SAME cut-off before ID (Kristianslund,
# Krosshaug & van den Bogert 2012, J Biomech 45:666: different cut-offs create artefacts);
# kinematics_cutoff_hz() matches it to a trial's keypoint smoothing (2.6 Hz on the twin's turn)
CUTOFF_HZ = 2.6


@dataclass(frozen=True)
class StageRecord:
    """What one stage did: wall time (s), headline numbers (units in the keys), notes."""
    name: str
    wall_s: float
    headline: dict
    notes: tuple[str, ...] = ()


def _record(log, name, t0, headline, notes=()):
    rec = StageRecord(name, round(time.perf_counter() - t0, 3), dict(headline), tuple(notes))
    if log is not None:
        log.append(rec)
    return rec


def _r(x, n=3):
    return None if x is None or not np.isfinite(x) else round(float(x), n)


# ------------------------------------------------------------------------------ twin and DLT
def generate_twin(out_dir, setup=None, *, duration_s: float | None = None, log=None) -> Path:
    """Generate the twin's carved turn (``setup``: a twin TOML, default the baseline) and write
    its trial folder under ``out_dir``; ``duration_s`` shortens the trial around the apex."""
    from ..config import load_setup
    from ..twin.generate import generate, spec_from_setup, write_twin
    t0 = time.perf_counter()
    setup = Path(setup) if setup else Path(__file__).parents[1] / "twin" / "setups" / "baseline.toml"
    spec = spec_from_setup(load_setup(setup))
    notes = [f"setup {setup.name}"]
    if duration_s is not None:
        spec = replace(spec, duration_s=float(duration_s), start_s=-float(duration_s) / 2)
        notes.append(f"shortened to {duration_s} s around the apex")
    twin = generate(spec)
    path = write_twin(twin, Path(out_dir) / "trial")
    _record(log, "twin", t0, {"duration_s": spec.duration_s, "seed": spec.seed}, notes)
    return Path(path)


def reconstruct(trial, *, log=None):
    """DLT calibration + reconstruction + smoothing (:func:`skimsk.video.process.process_trial`)."""
    from ..video.process import process_trial
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = process_trial(trial)
    rep = out.report
    rec = rep["reconstruction"]
    head = {"calibration_rms_px": _r(np.mean([c["rms_px"] for c in rep["cameras"].values()])),
            "reconstruction_rms_mm": _r(1000 * rec["rms_residual_m"], 2),
            "missing_keypoint_frames": int(rec["missing"])}
    if "holdout" in rep:
        head["holdout_mean_mm"] = _r(1000 * rep["holdout"]["mean_m"], 2)
    _record(log, "reconstruct", t0, head, [str(w.message) for w in caught][:5])
    return out


# ------------------------------------------------------------------------------ scaling and IK
def model_body_mass_kg(model) -> float:
    """The model's mass without its equipment links (boots, skis, plates), kg."""
    import xml.etree.ElementTree as ET
    equip = 0.0
    for link in ET.parse(model.urdf_path).getroot().iter("link"):
        mass = link.find("inertial/mass")
        if mass is not None and link.get("name", "").startswith(EQUIPMENT_PREFIXES):
            equip += float(mass.get("value"))
    return float(model.total_mass - equip)


def body_mass_kg(model, trial) -> float:
    """Skier body mass without equipment (kg): the trial's [skier] mass_kg (docs/trial-format.md:
    body mass, no boots/skis/bindings), else the model's mass without its equipment links."""
    m = trial.meta.skier_mass_kg
    return model_body_mass_kg(model) if m is None else float(m)


def scale(model, trajectory, trial, out_dir, *, log=None):
    """Keypoint-based scaling (:func:`skimsk.scale.scale_from_keypoints`) to the trial's body
    mass; on failure the unscaled model is returned and the reason logged."""
    from ..model import load_model
    from ..scale import scale_from_keypoints
    t0 = time.perf_counter()
    try:
        res = scale_from_keypoints(model, trajectory, Path(out_dir), mass_kg=body_mass_kg(model, trial))
        scaled = load_model(res.model_dir, ground_up=model.ground_up)
    except Exception as e:                     # reported, the pipeline goes on unscaled
        _record(log, "scale", t0, {"scaled": False}, [f"scaling failed ({type(e).__name__}: {e}); "
                                                      "the model is used unscaled"])
        return model
    f = [v[0] for v in res.factors.values()]
    _record(log, "scale", t0, {"scaled": True, "factor_min": _r(min(f)), "factor_max": _r(max(f)),
                               "total_mass_kg": _r(scaled.total_mass, 2)},
            [f"{len(res.factors)} bodies scaled; equipment keeps its size and mass"])
    return scaled


def kinematics_cutoff_hz(trajectory, default: float = CUTOFF_HZ) -> float:
    """The -3 dB cut-off (Hz) at which the keypoints were smoothed, so that the plates can be
    low-passed alike: the median over keypoints and axes of the GCV splines' half-gain
    frequencies (``meta["smoothing"]["cutoff_hz"]`` of :func:`skimsk.video.smooth.smooth_trajectory`)
    moved to the spline's gain 1/sqrt(2): the quintic spline's gain 1/(1 + (f/f_half)^6)
    is 1/sqrt(2) at f_half (sqrt(2) - 1)^(1/6) = 0.863 f_half, where a Butterworth's cut-off
    is. ``default`` when the trajectory does not say."""
    c = np.asarray(((getattr(trajectory, "meta", None) or {}).get("smoothing") or {})
                   .get("cutoff_hz", []), float)
    c = c[np.isfinite(c)]
    return float(np.median(c)) * (np.sqrt(2.0) - 1.0) ** (1.0 / 6.0) if c.size else float(default)


def kinematics(model, trajectory, setup=None, *, log=None):
    """Smooth IK (:func:`skimsk.ik.solve_ik_smooth`) with the settings of ``setup`` (TOML,
    default ``ik/skier_twin.toml``)."""
    from ..config import load_setup
    from ..ik import solve_ik_smooth
    from ..ik.setup import settings_from_setup
    from ..paths import project_root
    t0 = time.perf_counter()
    setup = Path(setup) if setup else project_root() / "ik" / "skier_twin.toml"
    ik = solve_ik_smooth(model, trajectory, settings_from_setup(load_setup(setup)))
    m = ik.motion
    flex = {s: -np.degrees(m.column(f"knee_angle_{s}")) for s in SIDES}
    _record(log, "kinematics", t0, {
        "marker_rms_mm": _r(1000 * np.nanmean(ik.rms_m), 2),
        "marker_max_mm": _r(1000 * np.nanmax(ik.max_m), 2),
        "unreachable_frames": int(np.sum(ik.unreachable)),
        "knee_flexion_r_deg_range": [_r(flex["r"].min(), 1), _r(flex["r"].max(), 1)],
        "knee_flexion_l_deg_range": [_r(flex["l"].min(), 1), _r(flex["l"].max(), 1)]},
        list(ik.notes)[:5])
    return ik


# ------------------------------------------------------------------------------ dynamics
@dataclass(frozen=True)
class TurnLoads:
    """ID of the turn. ``loads``: with every load (plates, drag and the estimated unmeasured
    ski); ``measured``: plates + drag only (its residual is the estimate). ``outside``: "r"/"l",
    from the kinematics (the ski farther from the turn centre). ``estimated_side``: the ski
    whose load is estimated from the residual (None when every ski has a plate). ``id_model``:
    the model the ID ran on (without the plated skis' inertia; module doc)."""
    loads: object
    measured: object
    plates: tuple
    drag: object
    estimate: object | None
    estimated_side: str | None
    outside: str
    body_mass_kg: float
    notes: tuple[str, ...] = field(default_factory=tuple)
    id_model: object = None
    cutoff_hz: float | None = None     # common low-pass of kinematics and plates (None: none)
    filter_method: str = "opensim"     # how that low-pass pads the ends (skimsk.dynamics.kinfilter)

    @property
    def body_weight_N(self) -> float:
        return self.body_mass_kg * float(np.linalg.norm(self.loads.gravity_mps2))


def outside_side(model, loads) -> str:
    """"r" or "l": the ski farther from the turn centre, over the middle half of the motion
    (centripetal direction = horizontal COM acceleration normal to the COM velocity)."""
    from ..dynamics.loads import frame_placements
    t, c = loads.time_s, loads.com_m
    up = -np.asarray(loads.gravity_mps2, float) / np.linalg.norm(loads.gravity_mps2)
    v = np.gradient(c, t, axis=0)
    a = np.gradient(v, t, axis=0)
    h = lambda x: x - np.outer(x @ up, up)  # noqa: E731
    vh, ah = h(v), h(a)
    vn = vh / np.linalg.norm(vh, axis=1, keepdims=True)
    n = ah - np.sum(ah * vn, 1, keepdims=True) * vn
    mid = slice(len(t) // 4, max(len(t) * 3 // 4, len(t) // 4 + 1))
    score = {}
    for s in SIDES:
        _, o = frame_placements(model.pin_model, model.pin_model.getFrameId(f"ski_{s}"), loads.q)
        score[s] = float(np.mean(np.sum(h(o - c)[mid] * n[mid], 1)))
    return min(score, key=score.get)


def dynamics(model, motion, trial, drag=None, *, method: str = "spline",
             cutoff_hz: float | None = CUTOFF_HZ, filter_method: str = "opensim",
             log=None) -> TurnLoads:
    """Inverse dynamics with the trial's plate(s), air drag (default c_dA 0.45 m², ρ at 1564 m, 0 °C)
    and, for a ski without a plate, its load estimated from the residual (see module doc), on
    the model without the plated skis' inertia. ``cutoff_hz``: the coordinates and the plate
    wrenches are low-passed at this same cut-off (OpenSim's padded IIR filter,
    :mod:`skimsk.dynamics.kinfilter`; None: no filter); ``method``: how
    :func:`skimsk.dynamics.id.inverse_dynamics` gets v, a when not filtering ("spline", or "given" for
    a Motion with v and a, which is never filtered); ``filter_method``: "opensim" (OpenSim's odd
    padding) or "extrapolated" (the padding keeps the motion's curvature at the ends,
    :func:`skimsk.dynamics.kinfilter.trend_pad`; for trials that start and end mid-motion)."""
    from ..dynamics.id import inverse_dynamics
    from ..dynamics.loads import AirDrag, MeasuredForce, air_density
    from ..dynamics.snow_loads import EvaluatedOn, id_model_for_plates
    t0 = time.perf_counter()
    if drag is None:
        drag = AirDrag(cda_m2=CDA_M2, rho_kgpm3=air_density(SITE_ALTITUDE_M, SITE_TEMPERATURE_C))
    plates = plate_loads(model, trial)
    if method == "given":
        cutoff_hz = None
    if cutoff_hz is not None:
        if not cutoff_hz > 0:
            raise InputError(f"dynamics: cutoff_hz must be > 0 Hz (or None), got {cutoff_hz}")
        plates = [p.lowpass(cutoff_hz, filter_method) for p in plates]
        method = filter_method
    have = {p.body[-1] for p in plates}
    missing = [s for s in SIDES if s not in have]
    id_model = id_model_for_plates(model, have)
    drag_on = EvaluatedOn(drag, model)          # at the COM of the skier with equipment
    motion = getattr(motion, "motion", motion)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")        # plate resampled to the video rate (noted below)
        measured = inverse_dynamics(id_model, motion, [*plates, drag_on], method=method,
                                    cutoff_hz=cutoff_hz)
    notes = list(dict.fromkeys(measured.notes))[:4]
    if have:
        notes.append(f"ID on the model without the inertia of the plated ski(s) "
                     f"{', '.join(f'ski_{s}' for s in sorted(have))} (the plate carries it)")
    outside = outside_side(model, measured)
    est, est_side, full = None, None, measured
    if len(missing) == 1:
        est_side = missing[0]
        est = MeasuredForce(f"ski_{est_side}", measured.time_s, measured.residual_force_N,
                            point_m=measured.com_m, torque_Nm=measured.residual_moment_Nm,
                            name=f"ski_{est_side} (estimated from the residual)")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            full = inverse_dynamics(id_model, motion, [*plates, drag_on, est], method=method,
                                    cutoff_hz=cutoff_hz)
        notes.append(f"the {'outside' if est_side == outside else 'inside'} ski ({est_side}) has "
                     "no plate: its load is ESTIMATED as the whole-body residual of plate + drag")
    elif missing:
        notes.append("no plate: the residual stays a residual (no ski load is estimated)")
    bm = body_mass_kg(model, trial)
    if cutoff_hz is not None:
        notes.append(f"coordinates and plate wrenches low-passed at {cutoff_hz:g} Hz")
    tl = TurnLoads(full, measured, tuple(plates), drag, est, est_side, outside, bm, tuple(notes),
                   id_model, cutoff_hz, method if cutoff_hz is not None else "spline")
    BW = tl.body_weight_N
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x ** 2, 1))))  # noqa: E731
    head = {"outside": outside, "estimated_ski": est_side, "body_weight_N": _r(BW, 1),
            "residual_rms_N": _r(rms(measured.residual_force_N), 1),
            "residual_rms_Nm": _r(rms(measured.residual_moment_Nm), 1),
            "residual_after_max_N": _r(np.abs(full.residual_force_N).max(), 6)}
    for p in plates:
        F = p.wrenches(model.pin_model, full.time_s, full.q, full.v, full.a)[:, :3]
        head[f"peak_{p.name}_force_BW"] = _r(np.linalg.norm(F, axis=1).max() / BW)
    if est is not None:
        head[f"peak_ski_{est_side}_estimated_force_BW"] = _r(
            np.linalg.norm(measured.residual_force_N, axis=1).max() / BW)
    _record(log, "dynamics", t0, head, notes)
    return tl


def knee(model, turn_loads, *, log=None) -> dict:
    """Intersegmental knee loads per side (:func:`skimsk.dynamics.id.knee_loads`)."""
    from ..dynamics.id import knee_loads
    t0 = time.perf_counter()
    out = {s: knee_loads(model, turn_loads.loads, s) for s in SIDES}
    head = {}
    for s, k in out.items():
        head[f"knee_flexion_{s}_deg_range"] = [_r(k.flexion_deg.min(), 1), _r(k.flexion_deg.max(), 1)]
        head[f"peak_compression_{s}_N"] = _r(k.compression_N.max(), 1)
        head[f"peak_adduction_moment_{s}_Nm"] = _r(k.adduction_moment_Nm.max(), 1)
    _record(log, "knee", t0, head)
    return out


# ------------------------------------------------------------------------------ muscles and ACL
def muscles(model, turn_loads, exponent: float = 2.0, *, log=None):
    """Static optimization (:func:`skimsk.muscles.redundancy.solve_motion`, Σ aᵖ + reserves) on every
    frame; returns None (and logs why) when it fails, so the caller can go on without it."""
    t0 = time.perf_counter()
    try:
        from ..muscles.redundancy import solve_motion
        from ..types import Motion
        L = turn_loads.loads
        so = solve_motion(model, Motion(L.coordinates, L.time_s, L.q, L.v),
                          {c: L.column(c) for c in L.coordinates}, exponent=exponent)
    except Exception as e:
        _record(log, "muscles", t0, {"solved": False},
                [f"static optimization failed ({type(e).__name__}: {e}); ACL without muscles"])
        return None
    head = {"solved": True, "status": so.stats.get("return_status"), "exponent": exponent,
            "moment_rel_err": float(f"{so.moment_rel_err:.2e}")}
    for s in SIDES:
        head[f"knee_reserve_{s}_max_Nm"] = _r(np.abs(so.reserves_Nm[:, so.coordinates.index(
            f"knee_angle_{s}")]).max(), 2)
        for g in GROUPS:
            head[f"peak_{g}_{s}_N"] = _r(group_force(so, g, s).max(), 1)
    _record(log, "muscles", t0, head)
    return so


def group_force(so, group: str, side: str) -> np.ndarray:
    """(T,) summed tendon force (N) of a muscle group on one side."""
    return sum(so.force_N[:, so.muscles.index(f"{m}_{side}")] for m in GROUPS[group])


def knee_pull_directions(model, muscle: str, Q) -> np.ndarray:
    """(T, 3) unit vectors, tibia frame, of ``muscle``'s pull on the shank where its path crosses
    the knee (last active path point on pelvis/femur -> the next one), for configurations Q
    (:func:`skimsk.knee.ligaments.knee_crossing_line`)."""
    from ..knee.ligaments import knee_crossing_line
    return knee_crossing_line(model, muscle, Q, proximal=tuple(sorted(PROXIMAL)))[0]


def acl(model, knee_loads: dict, so=None, turn_loads=None, *, planes=("sagittal",), log=None) -> dict:
    """ACL force per side (:func:`skimsk.knee.acl.acl_force`), sagittal plane only by default: the
    frontal and transverse tables of the knee model await cadaver data (docs/knee-model.md).
    ``so``: the muscle solution (None: intersegmental loads only, which is logged)."""
    from ..knee.acl import acl_force, knee_input_from_id, line_of_action_angle
    t0 = time.perf_counter()
    notes = []
    out = {}
    for s, kl in knee_loads.items():
        mus = {}
        if so is not None:
            Q = turn_loads.loads.q if turn_loads is not None else None
            if Q is None:
                raise InputError("acl: give turn_loads with the muscle solution (lines of action)")
            f = lambda m: so.force_N[:, so.muscles.index(m)]  # noqa: E731
            mus["quadriceps_force_N"] = group_force(so, "quadriceps", s)
            for grp, key in (("hamstrings", "hamstrings"), ("gastrocnemii", "gastrocnemius")):
                R = sum(f(f"{m}_{s}")[:, None] * knee_pull_directions(model, f"{m}_{s}", Q)
                        for m in GROUPS[grp])
                mus[f"{key}_force_N"] = np.hypot(R[:, 0], R[:, 1])
                mus[f"{key}_angle_rad"] = line_of_action_angle(R)
        out[s] = acl_force(knee_input_from_id(kl, **mus), planes=planes)
    notes += list(out["r"].notes)
    if so is None:
        notes.append("no muscle forces: ACL from the intersegmental loads only")
    if set(planes) != {"sagittal", "frontal", "transverse"}:
        notes.append("frontal/transverse ACL contributions not computed: their cadaver tables "
                     "await data (docs/knee-model.md, 'Data still needed')")
    head = {}
    for s, a in out.items():
        pk = a.peak()
        head[f"peak_acl_{s}_N"] = _r(pk["total_N"], 1)
        head[f"peak_acl_{s}_time_s"] = _r(pk["time_s"], 3)
    _record(log, "acl", t0, head, notes)
    return out


def plane_shares(a) -> dict:
    """Shares (0-1) of the sagittal/frontal/transverse contributions at the peak of ``a``."""
    pk = a.peak()
    tot = pk["total_N"]
    return {p: (round(pk[f"{p}_N"] / tot, 4) if tot > 0 else 0.0)
            for p in ("sagittal", "frontal", "transverse")}


# ------------------------------------------------------------------------------ gap
EDGE_S = 0.1   # s: the old fixed end margin (kept for callers that pass it explicitly)


def end_margin_s(time_s, cutoff_hz: float | None, energy: float = 0.99) -> float:
    """Trial ends (s) the gap windows leave out, from the smoothing actually applied: the
    half-width of the common low-pass's impulse response (OpenSim's IIR both ways at
    ``cutoff_hz`` on the trial's sampling interval) that holds ``energy`` of its energy - a
    sample nearer the end than that is filtered with a kernel the record cuts off (Winter 2009
    sec. 3.4.4.5). Without a cut-off: :data:`EDGE_S`."""
    if cutoff_hz is None or not cutoff_hz > 0:
        return EDGE_S
    from ..dynamics.kinfilter import lowpass_like
    t = np.asarray(time_s, float)
    dt = float(np.median(np.diff(t)))
    n = 2 * int(np.ceil(4.0 / (cutoff_hz * dt))) + 1
    x = np.zeros((n, 1))
    x[n // 2] = 1.0
    h = lowpass_like(np.arange(n) * dt, x, cutoff_hz, "opensim")[n // 2:, 0]
    e = np.cumsum(h ** 2)
    return float(np.searchsorted(e / e[-1], energy) * dt)


def gap_case(model, trial, turn_loads, trajectory=None, edge_s: float | None = None,
             keypoint_noise=None):
    """The gap diagnosis' case (:class:`skimsk.gap.GapCase`) of a turn: the pipeline's kinematics,
    the ID model (without the plated skis' inertia) and the measured plate(s) only — no drag and
    no estimate of an unmeasured ski, so those stay candidates; windows = the trial's turn phases
    (4 equal windows when it states fewer than 3), without the first and last ``edge_s``
    seconds of the trial (default :func:`end_margin_s` of the common low-pass): a smoothing
    spline's (and any filter's) derivatives are biased at the ends of a record (Woltring 1985;
    Winter 2009 sec. 2.2.4.5 pads or discards them). ``trajectory`` (the reconstructed
    keypoints) adds the kinematic stage (keypoint residuals after IK); ``keypoint_noise`` (a
    :class:`skimsk.gap.noise.KeypointNoise` of the reconstruction) gives both stages their
    noise floors from the measurement chain (:mod:`skimsk.gap.noise`)."""
    from ..gap import GapCase, equal_windows
    from ..video.smooth import resample_linear
    m = turn_loads.measured
    windows = []
    for ph in ("initiation_s", "steering_s", "completion_s"):
        spans = (trial.meta.phases or {}).get(ph) or []
        spans = [spans] if spans and not isinstance(spans[0], (list, tuple)) else spans
        windows += [(f"{ph[:-2]}{i + 1}", float(a), float(b)) for i, (a, b) in enumerate(spans)]
    windows.sort(key=lambda w: w[1])
    if edge_s is None:
        edge_s = end_margin_s(m.time_s, turn_loads.cutoff_hz)
    t0, t1 = float(m.time_s[0]) + edge_s, float(m.time_s[-1]) - edge_s
    if t1 <= t0:
        raise InputError(f"gap: the trial ({m.time_s[0]:.3f}-{m.time_s[-1]:.3f} s) is shorter "
                         f"than twice the end margin edge_s = {edge_s} s")
    windows = [(n, max(a, t0), min(b, t1)) for n, a, b in windows if min(b, t1) > max(a, t0)]
    if len(windows) < 3:
        windows = list(equal_windows(m.time_s[(m.time_s >= t0) & (m.time_s <= t1)], 4))
    id_model = model if turn_loads.id_model is None else turn_loads.id_model
    markers = None if trajectory is None else resample_linear(trajectory, m.time_s)
    ik_w, ik_default = ik_weights()
    kw = dict(windows=tuple(windows), markers=markers, height_m=trial.meta.skier_height_m,
              site_surveyed=True,           # a trial folder is in the surveyed course frame
              stated_mass_kg=trial.meta.skier_mass_kg,   # weighed: the body stage places it
              ik_weights=None if markers is None else {n: ik_w.get(n, ik_default)
                                                       for n in markers.names},
              air_density_kgpm3=turn_loads.drag.rho_kgpm3,
              processing="spline" if turn_loads.cutoff_hz is None else turn_loads.filter_method,
              cutoff_hz=turn_loads.cutoff_hz, notes=(f"trial ends: {edge_s:.3f} s left out of the "
                                                     "windows at each end",))
    if turn_loads.cutoff_hz is not None and turn_loads.plates:
        # the filtered residual hides white noise from the second-difference estimate: take
        # the raw plates' white noise (on the video's time base) through the common low-pass
        from ..gap.fitting import noise_floor
        raw = GapCase(id_model, m.time_s, m.q, m.v, m.a, loads=tuple(plate_loads(model, trial)),
                      **kw)
        nf_raw = noise_floor(raw.wrench_channels(raw.load_wrenches()))
        kw["dynamic_noise_floor"] = nf_raw * noise_gain(m.time_s, turn_loads.cutoff_hz)
    case = GapCase(id_model, m.time_s, m.q, m.v, m.a, loads=tuple(turn_loads.plates), **kw)
    if keypoint_noise is None or markers is None:
        return case
    from ..gap.noise import dynamic_floor, kinematic_floor
    kw["kinematic_noise_floor"] = kinematic_floor(case, keypoint_noise)
    if turn_loads.plates:
        kin = dynamic_floor(case, keypoint_noise, ik_w, ik_default)
        plate = kw.get("dynamic_noise_floor")
        kw["dynamic_noise_floor"] = kin if plate is None else np.hypot(plate, kin)
    return GapCase(id_model, m.time_s, m.q, m.v, m.a, loads=tuple(turn_loads.plates), **kw)


def ik_weights(setup=None) -> tuple[dict, float]:
    """(keypoint -> weight, default weight) of the IK setup :func:`kinematics` uses."""
    from ..config import load_setup
    from ..ik.setup import settings_from_setup
    from ..paths import project_root
    st = settings_from_setup(load_setup(Path(setup) if setup else
                                        project_root() / "ik" / "skier_twin.toml"))
    return dict(st.marker_weights), float(st.default_weight)


def noise_gain(time_s, cutoff_hz: float) -> float:
    """RMS gain of the common low-pass (OpenSim's padded IIR, :mod:`skimsk.dynamics.kinfilter`) on white
    noise: sqrt(sum h²) of its impulse response at the sampling rate of ``time_s``."""
    from ..dynamics.kinfilter import lowpass_like
    t = np.asarray(time_s, float)
    dt = float(np.median(np.diff(t)))
    n = 1001
    x = np.zeros((n, 1))
    x[n // 2] = 1.0
    h = lowpass_like(np.arange(n) * dt, x, cutoff_hz, "opensim")
    return float(np.sqrt(np.sum(h ** 2)))


def gap(model, trial, turn_loads, out_dir=None, *, trajectory=None, keypoint_noise=None,
        log=None):
    """Gap diagnosis (:func:`skimsk.gap.diagnose`) of :func:`gap_case` (``keypoint_noise``: the
    reconstruction's, for the noise floors). Returns the GapReport (and writes ``gap_report.*``
    to ``out_dir``) or None when it fails (logged)."""
    t0 = time.perf_counter()
    try:
        from ..gap import diagnose, write_report
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            case = gap_case(model, trial, turn_loads, trajectory, keypoint_noise=keypoint_noise)
            rep = diagnose(case)
            paths = write_report(rep, case, out_dir) if out_dir is not None else {}
    except Exception as e:
        _record(log, "gap", t0, {"diagnosed": False},
                [f"gap diagnosis failed ({type(e).__name__}: {e})"])
        return None
    sel = rep.selected or {}
    _record(log, "gap", t0, {"diagnosed": True, "verdict": rep.verdict,
                             "selected": sel.get("label") or sel.get("name")},
            [rep.reason] + [f"wrote {Path(p).name}" for p in paths.values() if p])
    return rep


__all__ = ["StageRecord", "TurnLoads", "generate_twin", "reconstruct", "body_mass_kg", "scale",
           "kinematics", "kinematics_cutoff_hz", "plate_loads", "outside_side", "dynamics", "knee", "muscles",
           "group_force", "knee_pull_directions", "acl", "plane_shares", "gap_case", "gap", "GROUPS", "SIDES"]
