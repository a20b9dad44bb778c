"""Dynamically consistent kinematics as a remedy of a gap case (issue 18): how much of the
residual a small change of the kinematics removes, and how far that moves the markers.

This is a remedy about the *kinematics* (the stage between the kinematic and the dynamic
residual: their consistency), not an unmodelled physical effect. It answers a different
question from the registered effects' attribution: *could the residual be measurement error of
the kinematics?* The case's markers are tracked by the torque-driven collocation problem of
:func:`skimsk.tracking.consistent.track` (RRA's kinematic adjustment, Delp et al. 2007; the
dynamics pass of AddBiomechanics, Werling et al. 2023, without its mass changes) with the case's
measured loads held fixed and heavily penalized pelvis residual actuators. The residual after
is skimsk's ID (:meth:`GapCase.run_id`) on the consistent q, v, a with the case's own loads
(a plate that moves with its ski moves with the consistent kinematics), and, as a check
independent of the transcription's derivatives, on the consistent q alone differentiated by
OpenSim's quintic spline (no filter). Both are evaluated on the report's held-out windows
(the solve covers every frame of the case: it fits no parameter on the training windows).

The markers' error it is judged against: the case's own marker RMS (the IK's: what a
rigid-segment model already leaves of the markers), or the keypoints' noise floor when the
case knows it (a trial folder: the triangulation noise through the smoothing) and it is
larger. Within it (marker RMS after <= that error), the
residual can be removed by kinematics the markers allow: the gap is within the measurement's
error (the registered effects' verdict still says which physical effect could cause it, the
data cannot tell it from marker error). Beyond it, the kinematics alone cannot remove it.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import fields, replace

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..types import Motion

NAME = "consistent_kinematics"
LABEL = "dynamically consistent kinematics"
STAGE = "kinematic/dynamic consistency"
SPLINE_EDGE = 3          # frames left out at each end of the spline check (its free ends)
REMOVED_FRACTION = 0.9   # "removes the residual": at least this part of both RMS (force, moment)
NOISE_RATIO = 1.5        # a residual axis within this many noise floors is noise (as the verdicts)


def settings_from(value):
    """TrackingSettings from a setup's ``consistent_kinematics`` value: ``true`` (defaults) or
    a table of :class:`skimsk.tracking.consistent.TrackingSettings` keys; None when false."""
    if value is None or value is False:
        return None
    from ..tracking.consistent import TrackingSettings
    if value is True:
        return TrackingSettings()
    if not isinstance(value, dict):
        raise InputError(f"gap setup: consistent_kinematics must be true, false or a table of "
                         f"tracking weights, got {value!r}")
    known = {f.name for f in fields(TrackingSettings)}
    extra = set(value) - known
    if extra:
        raise InputError(f"gap setup: [consistent_kinematics] has unknown keys {sorted(extra)}; "
                         f"known: {sorted(known)}")
    return TrackingSettings(**value)


def frozen_wrenches(case):
    """The case's loads as world wrenches (force N, moment about the origin N·m) on the joints
    of their bodies, evaluated at the case's own kinematics; and the names of the loads that
    depend on the configuration (held at those values in the solve, e.g. a plate on a ski)."""
    from ..dynamics.loads import body_frame_id, load_body
    from ..tracking.consistent import ExternalWrenches
    pm, t = case.pin_model, case.time_s
    by_joint, moving = {}, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ld in case.loads:
            W = np.asarray(ld.wrenches(pm, t, case.q, case.v, case.a), float)
            W1 = np.asarray(ld.wrenches(pm, t, case.q + 0.05, case.v, case.a), float)
            if not np.all(np.isfinite(W)):
                raise InputError(f"gap: load {getattr(ld, 'name', ld)!r} has non-finite wrenches "
                                 "on the case's frames")
            if not np.allclose(W, W1, atol=1e-9):
                moving.append(str(getattr(ld, "name", type(ld).__name__)))
            body = load_body(ld, pm)
            jid = int(pm.frames[body_frame_id(pm, body, f"load {getattr(ld, 'name', '')!r}")]
                      .parentJoint)
            by_joint[jid] = by_joint.get(jid, 0.0) + W
    ids = tuple(sorted(by_joint))
    Wt = np.stack([by_joint[j] for j in ids], axis=1) if ids else np.zeros((t.size, 0, 6))
    return ExternalWrenches(t.copy(), ids, Wt), moving


def _marker_distances(pm, fids, q, Y) -> np.ndarray:
    """(T, K) distance (m) measured marker Y (T, K, 3) to the model's frames at q; NaN missing."""
    data = pm.createData()
    P = np.empty(Y.shape)
    for k in range(q.shape[0]):
        pin.framesForwardKinematics(pm, data, q[k])
        for j, fid in enumerate(fids):
            P[k, j] = data.oMf[fid].translation
    return np.linalg.norm(Y - P, axis=2)


def _rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.nanmean(x ** 2))) if np.isfinite(x).any() else float("nan")


def _not_applicable(why: str) -> dict:
    return {"name": NAME, "label": LABEL, "stage": STAGE, "applicable": False, "why": why,
            "summary": f"{LABEL}: not applicable ({why})"}


def solve(case, settings=None):
    """The consistent kinematics of ``case``: :func:`skimsk.tracking.consistent.track` on the
    case's frames, its markers tracked, its loads fixed at their world wrenches of the case's
    kinematics (:func:`frozen_wrenches`), its kinematics as the initial guess. Returns
    (TrackingResult, names of the loads held fixed though they move with the body)."""
    from ..tracking.consistent import TrackingSettings, track
    fr = case.marker_frames()
    tr = case.markers
    idx = [tr.names.index(n) for n, _ in fr]
    wr, moving = frozen_wrenches(case)
    res = track(case.pin_model, case.time_s, wr, case.q, marker_frames=[f for _, f in fr],
                marker_names=[n for n, _ in fr], markers_m=np.asarray(tr.xyz_m, float)[:, idx],
                settings=settings or TrackingSettings())
    motion = replace(res.motion, coordinates=tuple(case.coordinates))
    return replace(res, motion=motion), moving


def consistent_remedy(case, *, windows=None, noise_floor_si=None, settings=None) -> dict:
    """Solve dynamically consistent kinematics for ``case`` (a GapCase with markers and loads,
    :func:`solve`) and judge it as a remedy on ``windows`` (names; default every window of the
    case, :func:`judge`). settings: :class:`skimsk.tracking.consistent.TrackingSettings`
    (default: its defaults, markers σ = 1 cm). ``applicable`` False with ``why`` when the case
    has no markers or no loads."""
    if not case.loads or case.dynamic() is None:
        return _not_applicable("the case has no external loads: no dynamic residual to remove")
    if not case.marker_frames():
        return _not_applicable("the case has no measured markers to track")
    cpu0 = time.process_time()
    res, moving = solve(case, settings)
    return judge(case, res, windows=windows, noise_floor_si=noise_floor_si, frozen=moving,
                 cpu0=cpu0)


def judge(case, res, *, windows=None, noise_floor_si=None, frozen=(), cpu0=None) -> dict:
    """``res`` (a TrackingResult on the case's frames) as a remedy of ``case`` on ``windows``:
    a plain dict (``gap_report.json``'s ``remedies`` entry) with the residual per axis (RMS and
    signed mean, before / after / after with spline derivatives, removed fraction; the noise
    floor when ``noise_floor_si`` (6,) N, N·m is given), the markers' RMS before / after
    against their error, the coordinate change, IPOPT's statistics and a one-line
    ``summary``."""
    from ..dynamics.id import inverse_dynamics
    names_w = [w[0] for w in case.windows]
    windows = list(windows or names_w)
    bad = [w for w in windows if w not in names_w]
    if bad:
        raise InputError(f"gap: remedy windows {bad} are not the case's windows {names_w}")
    sel = np.isin(case.frame_window(), [names_w.index(w) for w in windows])
    if not sel.any():
        return _not_applicable(f"no frame of the case lies in the windows {windows}")
    t = case.time_s
    fr = case.marker_frames()
    tr = case.markers
    Y = np.asarray(tr.xyz_m, float)[:, [tr.names.index(n) for n, _ in fr]]
    fids = [fid for _, fid in fr]
    moving = list(frozen)
    notes = []
    if moving:
        notes.append(f"loads {', '.join(moving)} depend on the configuration: held at their "
                     "world wrench of the case's kinematics in the solve; the residual after "
                     "moves them with the consistent kinematics (the case's ID)")
    if not res.stats["success"]:
        notes.append(f"IPOPT: {res.stats['return_status']} after {res.stats['iterations']} "
                     "iterations; the figures are those of its last iterate")
    q, v, a = res.motion.q, res.motion.v, res.motion.a
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        after_id = case.run_id(q=q, v=v, a=a)
        spline = inverse_dynamics(case.model, Motion(case.coordinates, t, q), case.loads,
                                  method="spline", gravity=case.gravity_mps2,
                                  coordinates=case.coordinates, joint_loads=False)
    cpu = (time.process_time() - cpu0) if cpu0 is not None else res.stats["solve_cpu_s"]
    st = case.dynamic()
    before = st.values
    after = case.dynamic_from_loads(after_id)
    after_spl = case.dynamic_from_loads(spline)
    inner = np.zeros(t.size, bool)
    inner[SPLINE_EDGE:t.size - SPLINE_EDGE] = True
    sel_spl = sel & inner
    per_axis = []
    for c, ch in enumerate(st.channels):
        b, x, y = before[sel, c], after[sel, c], after_spl[sel_spl, c]
        rb, ra = _rms(b), _rms(x)
        row = {"channel": ch, "unit": st.units[c], "rms_before": rb, "rms_after": ra,
               "mean_before": float(b.mean()), "mean_after": float(x.mean()),
               "removed_fraction": 1.0 - ra / rb if rb > 0 else 0.0,
               "rms_after_spline": _rms(y), "mean_after_spline": float(y.mean()) if y.size
               else float("nan")}
        if noise_floor_si is not None:
            row["noise_floor"] = float(noise_floor_si[c])
        per_axis.append(row)
    if noise_floor_si is not None and all(a["rms_before"] <= NOISE_RATIO * a["noise_floor"]
                                          for a in per_axis):
        notes.append(f"the residual before is within {NOISE_RATIO:g}x its noise floor on every "
                     "axis: what the remedy removes there is the measurement's noise")

    def vec_rms(X, m, cols):
        return float(np.sqrt(np.mean(np.sum(X[m][:, cols] ** 2, axis=1))))
    F, M = slice(0, 3), slice(3, 6)
    resid = {"force_rms_before_N": vec_rms(before, sel, F),
             "force_rms_after_N": vec_rms(after, sel, F),
             "moment_rms_before_Nm": vec_rms(before, sel, M),
             "moment_rms_after_Nm": vec_rms(after, sel, M),
             "force_rms_after_spline_N": vec_rms(after_spl, sel_spl, F) if sel_spl.any()
             else float("nan"),
             "moment_rms_after_spline_Nm": vec_rms(after_spl, sel_spl, M) if sel_spl.any()
             else float("nan")}
    for k in ("force", "moment"):
        u = "N" if k == "force" else "Nm"
        b = resid[f"{k}_rms_before_{u}"]
        resid[f"{k}_removed_fraction"] = 1.0 - resid[f"{k}_rms_after_{u}"] / b if b > 0 else 0.0
        resid[f"{k}_removed_fraction_spline"] = (1.0 - resid[f"{k}_rms_after_spline_{u}"] / b
                                                 if b > 0 else 0.0)
    # the markers: the case's kinematics (IK) vs the consistent ones, against the markers' error
    e_in = _marker_distances(case.base_pin_model, fids, case.q, Y)
    e_out = _marker_distances(case.base_pin_model, fids, q, Y)
    rms_in, rms_out = _rms(e_in[sel]), _rms(e_out[sel])
    floor = None
    if case.kinematic_noise_floor is not None:
        nf = np.asarray(case.kinematic_noise_floor, float).reshape(-1, 3)
        floor = float(np.sqrt(np.mean(np.sum(nf ** 2, axis=1))))
    # the markers' error: what the case's own kinematics (IK) leave, or the keypoints' noise
    # floor when that is larger (a model that already fits within the noise)
    ref, src = (floor, "the keypoints' noise floor") if floor is not None and floor > rms_in \
        else (rms_in, "the IK marker RMS")
    beyond = max(rms_out - ref, 0.0)
    mk = {"n": len(fids), "rms_before_m": rms_in, "rms_after_m": rms_out,
          "max_before_m": float(np.nanmax(e_in[sel])), "max_after_m": float(np.nanmax(e_out[sel])),
          "rms_change_m": rms_out - rms_in, "noise_floor_m": floor, "error_m": ref,
          "error_source": src, "beyond_error_m": beyond, "within_error": bool(rms_out <= ref),
          "rms_before_all_m": _rms(e_in), "rms_after_all_m": _rms(e_out),
          "check_markers_problem_vs_pinocchio_m": float(np.nanmax(np.abs(e_out - res.marker_error_m)))}
    coords = case.coordinates
    rot = [i for i, c in enumerate(coords) if not c.endswith(("_tx", "_ty", "_tz"))]
    dq = np.degrees(q[sel][:, rot] - case.q[sel][:, rot])
    out = {"name": NAME, "label": LABEL, "stage": STAGE, "applicable": True,
           "kind": "a remedy about the kinematics, not an unmodelled physical effect: it does "
                   "not change the registered effects' verdict",
           "windows": windows, "frames_solved": int(t.size),
           "time_range_s": [float(t[0]), float(t[-1])],
           "residual": dict(resid, per_axis=per_axis), "markers": mk,
           "coordinate_change_rms_deg": _rms(dq), "coordinate_change_max_deg":
               float(np.max(np.abs(dq))) if dq.size else 0.0,
           "check_id_vs_problem_N": float(np.max(np.abs(after_id.residual_generalized[:, :3]
                                                        - res.residual_generalized[:, :3]))),
           "solver": dict(res.stats, cpu_s_total=cpu), "frozen_loads": moving,
           "settings": {f.name: getattr(res.settings, f.name) for f in fields(res.settings)},
           "notes": notes}
    resid["after_within_noise_floor"] = (None if noise_floor_si is None else bool(all(
        a["rms_after"] <= a["noise_floor"] for a in per_axis)))
    out["removes_within_error"] = bool(mk["within_error"] and (
        resid["after_within_noise_floor"] is True
        or (resid["force_removed_fraction"] >= REMOVED_FRACTION
            and resid["moment_removed_fraction"] >= REMOVED_FRACTION)))
    out["summary"] = summary_line(out)
    return out


def summary_line(r: dict) -> str:
    """The remedy in one sentence: what it removes and the marker error it costs."""
    if not r.get("applicable"):
        return r.get("summary", f"{LABEL}: not applicable")
    x, mk = r["residual"], r["markers"]
    rem = (f"{100 * x['force_removed_fraction']:.1f} % of the held-out residual force RMS and "
           f"{100 * x['moment_removed_fraction']:.1f} % of the moment ({x['force_rms_before_N']:.1f}"
           f" -> {x['force_rms_after_N']:.2f} N, {x['moment_rms_before_Nm']:.1f} -> "
           f"{x['moment_rms_after_Nm']:.2f} N·m; spline-differentiated "
           f"{x['force_rms_after_spline_N']:.2f} N, {x['moment_rms_after_spline_Nm']:.2f} N·m)")
    cost = (f"marker RMS {1000 * mk['rms_after_m']:.1f} mm against {mk['error_source']} "
            f"{1000 * mk['error_m']:.1f} mm")
    if mk["within_error"]:
        head = f"{LABEL} removes {rem} within the markers' error ({cost})"
        floor = (" (to within its noise floor on every axis)"
                 if x.get("after_within_noise_floor") else "")
        tail = (f"the residual can be removed{floor} by kinematics the markers allow: the gap is "
                "within the measurement's error" if r["removes_within_error"] else
                "part of the residual stays: kinematics the markers allow do not remove all of it")
    else:
        head = (f"{LABEL} removes {rem} only by moving the markers "
                f"{1000 * mk['beyond_error_m']:.1f} mm beyond their error ({cost})")
        tail = "the kinematics alone cannot remove the gap within the markers' error"
    return f"{head}: {tail}."


def remedies_markdown(remedies) -> list[str]:
    """The remedies section of ``gap_report.md`` (empty when none was run)."""
    if not remedies:
        return []
    out = ["## Remedy about the kinematics: dynamically consistent kinematics", "",
           "Not an unmodelled physical effect and no part of the verdict: the markers tracked "
           "by kinematics that obey Newton's laws with the measured loads "
           "(skimsk.tracking.consistent). Within the markers' error it means the residual can "
           "be removed by kinematics the markers allow, i.e. the gap is within the "
           "measurement's error.", ""]
    for r in remedies:
        out.append(f"**{r['summary']}**")
        if not r.get("applicable"):
            out.append("")
            continue
        x, mk = r["residual"], r["markers"]
        out += ["", f"Held-out windows {', '.join(r['windows'])} (solved on all "
                f"{r['frames_solved']} frames, {r['time_range_s'][0]:.3f}-"
                f"{r['time_range_s'][1]:.3f} s; IPOPT {r['solver']['return_status']}, "
                f"{r['solver']['iterations']} iterations, {r['solver']['cpu_s_total']:.1f} s CPU).",
                "", "| axis | RMS before | RMS after | removed | mean before | mean after | "
                "RMS after (spline) | mean after (spline) | noise floor |",
                "|---|---|---|---|---|---|---|---|---|"]
        for a in x["per_axis"]:
            nf = f"{a['noise_floor']:.3g}" if a.get("noise_floor") is not None else "-"
            out.append(f"| {a['channel']} ({a['unit']}) | {a['rms_before']:.3g} | "
                       f"{a['rms_after']:.3g} | {100 * a['removed_fraction']:.1f}% | "
                       f"{a['mean_before']:.3g} | {a['mean_after']:.3g} | "
                       f"{a['rms_after_spline']:.3g} | {a['mean_after_spline']:.3g} | {nf} |")
        out += ["", f"Markers ({mk['n']}): RMS {1000 * mk['rms_before_m']:.1f} mm (the case's "
                f"kinematics) -> {1000 * mk['rms_after_m']:.1f} mm (max {1000 * mk['max_before_m']:.0f}"
                f" -> {1000 * mk['max_after_m']:.0f} mm); the markers' error: {mk['error_source']} "
                f"{1000 * mk['error_m']:.1f} mm. Coordinates changed by "
                f"{r['coordinate_change_rms_deg']:.2f} deg RMS (max "
                f"{r['coordinate_change_max_deg']:.1f} deg)."]
        out += [f"- note: {n}" for n in r.get("notes", [])]
        out.append("")
    return out


def offer(rep, case, settings, windows=None) -> dict:
    """Run the remedy on ``case`` and append it to ``rep.remedies`` (a GapReport), after the
    registered effects and without touching their verdict; the dynamic channels' noise floors
    are the report's. ``windows``: default the report's held-out windows."""
    sel = rep.selected or {}
    windows = windows or sel.get("heldout_windows") or None
    nf = None
    att = (rep.attributions or {}).get("dynamic")
    st = case.dynamic()
    if att is not None and st is not None and att.noise_floor_channels is not None:
        nf = np.asarray(att.noise_floor_channels, float) / st.scale
    r = consistent_remedy(case, windows=windows, noise_floor_si=nf, settings=settings)
    rep.remedies.append(r)
    return r
