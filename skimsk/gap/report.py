"""The gap report: :class:`GapReport`, ``gap_report.json`` (stable names), ``gap_report.md``
and plots (heat map, ranking with confidence intervals, before/after traces).

``gap_report.json`` top level: ``verdict`` ("explained" | "partly" | "none"), ``reason``,
``effects`` (ranked list of ``{"name", "label", "params", "ci", "heldout_shrink",
"heldout_explained", "cv_explained", "channels", "stage", "significant", "at_bound", "bic", "dbic",
"confounded_with", "separate_by", "selected"}``), ``selected`` (the chosen combination with its
held-out shrink, predicted and re-run), ``channels`` (the gap map: ``stage, channel, window,
before, after, noise_floor, units`` + SI values), ``top_channels``, ``stages``, ``notes``, ``windows`` ([name, t0 s, t1 s] of the gap map's columns),
``remedies`` (remedies about the kinematics when asked for, :mod:`skimsk.gap.consistent_remedy`;
no part of the verdict).
Re-run: the selected effects are added to the model / loads at their fitted values and inverse
dynamics is run again (not only the regression); its held-out residual is reported beside the
prediction.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._atomic import atomic_savefig, atomic_write_text
from ..errors import InputError
from .attribution import attribute
from .consistent_remedy import remedies_markdown
from .effects import NotApplicable, make_effects
from .gapmap import plot_heatmap, stage_rows, top_channels


@dataclass
class GapReport:
    verdict: str
    reason: str
    stages: list
    effects: list
    selected: dict | None
    channels: list
    top_channels: list
    notes: list = field(default_factory=list)
    attributions: dict = field(default_factory=dict, repr=False)
    traces: dict = field(default_factory=dict, repr=False)

    chain: list = field(default_factory=list)
    unexplained: list = field(default_factory=list)
    origin_stage: str | None = None
    fit_quality: dict | None = None
    remedies: list = field(default_factory=list)   # remedies about the kinematics (opt-in)

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "reason": self.reason, "origin_stage": self.origin_stage,
                "selected": self.selected, "unexplained": self.unexplained,
                "chain": self.chain, "fit_quality": self.fit_quality, "stages": self.stages,
                "effects": self.effects, "channels": self.channels,
                "top_channels": self.top_channels, "notes": self.notes,
                "remedies": self.remedies}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def rerun(case, cands_x) -> tuple[np.ndarray | None, list[str]]:
    """Dynamic channels (T, 6) SI after re-running ID with the effects added, or None."""
    state = {"model": case.pin_model, "loads": tuple(case.loads), "gravity": case.gravity_mps2}
    for eff, x in cands_x:
        try:
            state = eff.apply(case, x, state)
        except NotApplicable as e:
            return None, [f"re-run skipped: {e}"]
    res = case.run_id(model=state["model"], loads=state["loads"], gravity=state["gravity"],
                      q=state.get("q"), v=state.get("v"), a=state.get("a"))
    return case.dynamic_from_loads(res), []


BODY_MISMATCH_RATIO = 2.0   # keypoint residual / its noise floor above which the body model
                            # does not fit the person (then body effects go before the loads)


def _effect_rows(att, stage_name):
    out = []
    for f in att.ranked:
        out.append(dict(
            name=f.name, label=f.label, stage=stage_name, kind=f.kind, params=f.params, ci=f.ci,
            heldout_shrink=f.heldout_shrink, heldout_explained=f.heldout_explained,
            cv_explained=f.cv_explained,
            fold_explained=f.fold_explained, channels=f.channels, significant=f.significant,
            at_bound=f.at_bound, flags=f.flags, worsened=f.worsened, bic=f.bic, dbic=f.dbic,
            confounded_with=f.confounded_with, separate_by=f.separate_by,
            separation=f.separation,
            selected=f.label in att.selected))
    return out


def diagnose(case, effects=None, *, train=None, test=None, **kw) -> GapReport:
    """Gap map + stage-ordered attribution of ``case`` (a GapCase) among ``effects`` (Effect
    objects or names; default every registered effect), :mod:`skimsk.gap.chain`: the kinematic
    stage first, its remedy applied and the downstream stages re-run; the body model ahead of
    the loads when the keypoints show that it does not fit the person; then the loads.
    ``train``/``test``: window names (default: blocked cross-validation over all windows).
    Other keywords go to :func:`attribute`."""
    from .chain import (body_remedy, fit_quality, kinematic_findings, kinematic_remedy,
                        noise_gated, placement_groups)
    if effects is None or all(isinstance(e, str) for e in effects):
        effects = make_effects(effects)
    notes = list(case.notes)
    stages = case.stages()
    if not stages:
        raise InputError("gap: the case has neither external forces (dynamic stage) nor "
                         "measured markers (kinematic stage); nothing to diagnose")
    if case.dynamic() is None:
        notes.append("kinematic stage only: the trial has no forces (no dynamic residual)")
    chain, atts, traces, effects_out = [], {}, {}, []
    cur = case
    kin_after = None
    fitq = None
    if case.kinematic() is not None:
        st = case.kinematic()
        att, gnotes = kinematic_findings(case, effects, lambda c, effs: attribute(
            c, c.kinematic(), effs, train=train, test=test, **kw))
        notes += gnotes
        atts["kinematic"] = att
        notes += [f"kinematic: {s}" for s in att.skipped]
        effects_out += _effect_rows(att, "kinematic")
        link = _link("kinematic", att)
        if att.after_normalized is not None:
            kin_after = att.after_normalized / st.scale
        if att.selected and case.dynamic() is not None:
            cur = kinematic_remedy(case, att)
            link["remedy"] = "keypoint offsets applied; IK (linearized) and ID re-run"
        chain.append(link)
        fitq = fit_quality(cur)
    if cur.dynamic() is not None:
        from .effects_body import mass_difference_kg, mass_differs
        body_first = fitq is not None and fitq["ratio"] > BODY_MISMATCH_RATIO
        if body_first:
            notes.append(f"the body model does not fit the person: keypoint residual after IK "
                         f"{100 * fitq['keypoint_rms_m']:.2f} cm RMS = {fitq['ratio']:.1f}x its "
                         "noise floor; body effects diagnosed before the loads")
        if mass_differs(cur):            # the weighed mass is another than the model's
            notes.append(f"the trial's stated body mass is {mass_difference_kg(cur):+.2f} kg off "
                         "the model's: body effects diagnosed before the loads")
            body_first = True
        elif getattr(cur, "stated_mass_kg", None) is not None and not body_first:
            notes.append("the model carries the trial's stated body mass: its distribution "
                         "(body effects) is diagnosed before the loads")
            body_first = True
        if body_first:
            st, c0 = cur.dynamic(), cur
            att, gnotes = noise_gated(c0, st, attribute(c0, st, effects, train=train, test=test,
                                                        kinds=("body",), **kw), effects,
                                      lambda effs: attribute(c0, st, effs, train=train, test=test,
                                                             kinds=("body",), **kw))
            notes += gnotes
            att = placement_groups(c0, st, att, effects)
            atts["body"] = att
            effects_out += _effect_rows(att, "body")
            link = _link("body", att)
            if att.selected:
                nxt = body_remedy(cur, att)
                if nxt is not None:
                    cur = nxt
                    link["remedy"] = "body effects added to the model/loads; ID re-run"
            chain.append(link)
        st = cur.dynamic()
        att = attribute(cur, st, effects, train=train, test=test,
                        kinds=("load",) if body_first else ("load", "body"), **kw)
        att = placement_groups(cur, st, att, effects)
        atts["dynamic"] = att
        notes += [f"dynamic: {s}" for s in att.skipped]
        effects_out += _effect_rows(att, "dynamic")
        chain.append(_link("dynamic", att))
    # the gap map: the trial's residuals before any remedy, after all of them
    rows = []
    info = None
    for st0 in stages:
        if st0.stage == "kinematic":
            rows += stage_rows(case, st0, kin_after, "predicted")
            continue
        after, kind = None, "predicted"
        att = atts["dynamic"]
        pairs = []
        if att.combined is not None:
            xs = {f.label: f.x for f in att.ranked}
            pairs = [(eff, xs[eff.label]) for eff in att.selected_effects]
        if pairs:
            re, msg = rerun(cur, pairs)
            notes += msg
            after = re if re is not None else (None if att.after_normalized is None
                                                else att.after_normalized / st0.scale)
            kind = "rerun" if re is not None else "predicted"
        elif cur is not case:
            after, kind = cur.dynamic().values, "rerun"
        if after is not None:
            info = _held(case, st0, after, after if kind == "rerun" else None,
                         test or [w[0] for w in case.windows])
            info.update(per_axis=_per_axis(case, st0, after, test or [w[0] for w in case.windows]))
            nf = att.noise_floor_channels
            info.update(_judged_per_axis(info["per_axis"], None if nf is None else nf / st0.scale))
            traces["dynamic"] = (st0.values, after)
            traces["time_s"] = case.time_s
        rows += stage_rows(case, st0, after, kind)
    for e in effects_out:
        if e["flags"] and e["significant"] is False and e["cv_explained"] > 0.05:
            notes.append(f"{e['label']}: not an explanation ({'; '.join(e['flags'])})")
        elif e["at_bound"] and e["selected"]:
            notes.append(f"{e['label']}: parameter(s) {', '.join(e['at_bound'])} at the bound "
                         "of the search; the true value may lie beyond it")
    verdict, reason, selected, unexplained, origin = _compose(case, chain, atts, stages, info)
    if "dynamic" not in atts:
        reason = "kinematic stage only (the trial has no forces): " + reason
    first = origin or ("dynamic" if "dynamic" in atts else "kinematic")
    effects_out.sort(key=lambda d: d["stage"] != first)      # stable: the attribution's rank
    return GapReport(verdict, reason, [s.stage for s in stages], effects_out, selected, rows,
                     top_channels(rows), notes, atts, traces, chain, unexplained, origin, fitq)


def _link(stage, att) -> dict:
    return {"stage": stage, "verdict": att.verdict, "reason": att.reason,
            "selected": list(att.selected), "gap_rms": att.gap_rms, "noise_rms": att.noise_floor,
            "null_level": att.null_level,
            "explained": None if att.combined is None else att.combined.heldout_explained,
            "heldout_shrink": None if att.combined is None else att.combined.heldout_shrink,
            "worsened": [] if att.combined is None else att.combined.worsened,
            "params": {} if att.combined is None else att.combined.params}


UNEXPLAINED_RATIO = 3.0    # a stage's gap RMS over its noise floor that is not noise (a null trial reads < 3x)


# remedies whose signature is fixed on all six axes by one constant (a plate's calibration, a
# rigid mass at a body's centre of mass): one that exists makes no axis worse
RIGID = ("plate_gain", "plate_offset", "segment_inertia")

MIN_EXPLAINED_ATTR = 0.4   # a stage's selection explains at least this part of its gap above
                           # the noise floor, else the stage is unexplained (issue 13 item 6)



def _by_name(labels: list[str]) -> list[str]:
    """Labels of one effect merged for the verdict line: ``segment_inertia[torso / pelvis]``."""
    out: dict[str, list[str]] = {}
    for lab in labels:
        name, _, rest = str(lab).partition("[")
        out.setdefault(name, []).append(rest.rstrip("]"))
    return [n if parts == [""] else f"{n}[{' / '.join(p for p in parts if p)}]"
            for n, parts in out.items()]


def _reject_weak(chain, info) -> None:
    """A stage's selection is no explanation when it explains less than 40 % of the stage's gap
    above its noise floor (E / (1 - floor²/gap²)), or (dynamic stage) when the re-run leaves the
    residual worse counted per axis in units of each axis's noise floor; it is then moved to
    ``rejected`` (with ``rejected_why``) and the stage is reported as unexplained, with where."""
    for l in chain:
        if not l["selected"]:
            continue
        g, n, E = l["gap_rms"], l["noise_rms"], l["explained"] or 0.0
        fn = min((n / g) ** 2, 1.0) if g > 0 else 1.0
        E_attr = E / max(1.0 - fn, 1e-9)
        why = None
        counted = (info or {}).get("heldout_shrink_counted", float("nan"))
        if E_attr < MIN_EXPLAINED_ATTR:
            why = (f"explains {100 * max(E_attr, 0):.0f}% of the gap above the noise floor (less "
                   f"than {100 * MIN_EXPLAINED_ATTR:.0f}%)")
        elif l["stage"] == "dynamic" and np.isfinite(counted) and counted <= 0:
            why = ("its re-run leaves the residual worse, counted per axis in units of the "
                   f"axis's noise floor (shrink {100 * counted:.0f}%)")
        elif l["stage"] == "dynamic" and (info or {}).get("worsened_axes") and all(
                lab.split("[")[0] in RIGID for lab in l["selected"]):
            why = ("its remedy is fixed on all six axes (a constant " + "/".join(sorted(
                {lab.split("[")[0] for lab in l["selected"]})) + "), and its re-run makes "
                + ", ".join(w["channel"] for w in info["worsened_axes"]) + " worse beyond "
                "noise: the load it fits acts elsewhere or does not follow it (an event, a "
                "body part the model lacks)")
        if why:
            l["rejected"], l["rejected_why"], l["selected"] = l["selected"], why, []


def _compose(case, chain, atts, stages, info):
    """Verdict, reason, selected, unexplained (where), origin stage of the chain."""
    _reject_weak(chain, info)
    sel_links = [l for l in chain if l["selected"]]
    origin = sel_links[0]["stage"] if sel_links else None
    # what is left above the noise after the chain: the last link of each residual
    unexplained = []
    last = {}
    for l in chain:
        last["kinematic" if l["stage"] == "kinematic" else "dynamic"] = l
    for key, l in last.items():
        att = atts["dynamic" if key == "dynamic" else "kinematic"]
        rejected = bool(l.get("rejected"))
        left = att.gap_rms if (att.combined is None or rejected) else att.gap_rms * max(
            1 - att.combined.heldout_explained, 0.0) ** 0.5
        if att.noise_floor > 0 and left > UNEXPLAINED_RATIO * att.noise_floor:
            unexplained.append(_where(case, key, att, left, after=not rejected))
    if origin is None and unexplained:
        origin = unexplained[0]["stage"]
    parts = [f"{l['stage']}: {l['reason']}" for l in chain]
    if not sel_links:
        rej = [f"{'+'.join(l['rejected'])} at the {l['stage']} stage {l['rejected_why']}"
               for l in chain if l.get("rejected")]
        if unexplained:
            u = unexplained[0]
            verdict = "unexplained"
            reason = (f"unexplained by the registered effects: the {u['stage']} gap "
                      f"({u['ratio']:.1f}x its noise floor) lies in {u['where']}")
            if rej:
                reason += "; not an explanation: " + "; ".join(rej)
        else:
            verdict = "none"
            reason = "; ".join(parts) if len(parts) > 1 else (chain[0]["reason"] if chain else "")
            if len(parts) > 1:
                reason = ("no gap beyond the registered effects' chance level or the noise ("
                          + reason + ")")
            if rej:
                reason += "; not an explanation: " + "; ".join(rej)
        return verdict, reason, None, unexplained, origin
    if any(l.get("rejected") and l["stage"] == "dynamic" for l in chain):
        # the re-run belongs to the rejected dynamic selection: only the residual before it
        info = {k: v for k, v in (info or {}).items()
                if k.startswith("before") or k == "heldout_windows"}
    labels = [lab for l in sel_links for lab in l["selected"]]
    # a stage is explained when its attribution says so or what its remedy leaves is within
    # 1.5x its noise floor (the floors come from the measurement chain)
    done = [l["verdict"] == "explained" or l["gap_rms"] * max(1 - (l["explained"] or 0), 0) ** 0.5
            <= 1.5 * l["noise_rms"] for l in sel_links]
    verdict = "explained" if all(done) and not unexplained else "partly"
    worse_axes = (info or {}).get("worsened_axes") or []
    if worse_axes:
        verdict = "partly"
    head = f"gap originates at the {origin} stage: " + "; then ".join(
        f"{l['stage']} {'+'.join(l['selected'])} ({100 * (l['explained'] or 0):.0f}% of that "
        "stage's held-out gap)" for l in sel_links)
    if unexplained:
        head += "; unexplained: " + "; ".join(f"{u['stage']} in {u['where']}" for u in unexplained)
    rejected = [l for l in chain if l.get("rejected")]
    if rejected:
        head += "; not an explanation: " + "; ".join(
            f"{'+'.join(l['rejected'])} at the {l['stage']} stage {l['rejected_why']}"
            for l in rejected)
    if worse_axes:
        head += "; the remedy makes worse (held out, beyond noise): " + ", ".join(
            f"{w['channel']} (RMS {w['rms_before']:.3g} -> {w['rms_after']:.3g}, mean "
            f"{w['mean_before']:.3g} -> {w['mean_after']:.3g} {w['unit']})" for w in worse_axes)
    # confounded groups of the selected effects (signatures |r| >= 0.9 over the fit frames,
    # comparable explained gap): named in the verdict line with what would separate them
    groups = []
    for l in sel_links:
        att = atts.get(l["stage"])
        for f in (att.ranked if att is not None else []):
            if f.label in l["selected"] and f.confounded_with:
                groups += [dict(g, confounded_with=f.label, separate_by=f.separate_by)
                           for g in f.confounded_with]
    if groups:
        by = {}
        for g in groups:
            by.setdefault((g["confounded_with"], g["separate_by"]), []).append(g["label"])
        head += "; confounded (cannot be separated with this trial): " + "; ".join(
            f"{a} or {' or '.join(_by_name(b))} (separate by {sep})" for (a, sep), b in by.items())
    main = sel_links[-1]
    selected = dict(stage=origin, origin_stage=origin, label="+".join(labels), effects=labels,
                    confounded_with=groups,
                    separate_by="; ".join(dict.fromkeys(g["separate_by"] for g in groups
                                                        if g["separate_by"])),
                    params={k: v for l in sel_links for k, v in l["params"].items()},
                    heldout_explained=main["explained"], cv_explained=main["explained"],
                    heldout_shrink=main["heldout_shrink"], null_level=main["null_level"],
                    worsened=[dict(w, stage=l["stage"]) for l in sel_links for w in l["worsened"]],
                    chain=[{k: l[k] for k in ("stage", "selected", "explained", "heldout_shrink",
                                              "verdict")} for l in chain],
                    **(info or {}))
    return verdict, head, selected, unexplained, origin


def _where(case, key, att, left, after: bool = True) -> dict:
    """Where a stage's unexplained gap lies: the channel and window with the largest RMS over
    floor, the body nearest the residual wrench's line of action (dynamic) or the keypoint's
    body (kinematic), the window's time span (turn phase when the trial states them)."""
    Y = att.after_normalized if (after and att.after_normalized is not None) else None
    st = case.kinematic() if key == "kinematic" else case.dynamic()
    R = st.normalized if Y is None else Y
    nf = att.noise_floor_channels
    win = case.frame_window()
    best = None
    for w, (wn, t0, t1) in enumerate(case.windows):
        sel = win == w
        if not sel.any():
            continue
        ms = np.sqrt(np.sum(np.where(st.valid[sel], R[sel], 0.0) ** 2, 0) /
                     np.maximum(st.valid[sel].sum(0), 1))
        ratio = ms / np.maximum(nf, 1e-12)
        c = int(np.argmax(ratio))
        if best is None or ratio[c] > best[0]:
            best = (float(ratio[c]), c, wn, t0, t1, sel)
    ratio, c, wn, t0, t1, sel = best
    ch = st.channels[c]
    body = None
    if key == "kinematic":
        name = ch[:-2]
        pm = case.base_pin_model
        fid = dict(case.marker_frames()).get(name)
        while fid is not None and pm.frames[fid].type != pin.FrameType.BODY and fid > 0:
            fid = pm.frames[fid].parentFrame
        body = None if fid is None else pm.frames[fid].name
        where = f"keypoint {name} ({ch[-1]} axis, on {body}), window {wn} ({t0:.2f}-{t1:.2f} s)"
    else:
        Rs = R[sel] / st.scale
        F, M = Rs[:, :3].mean(0), Rs[:, 3:].mean(0)
        body = _nearest_body(case, F, M, sel)
        where = (f"channel {ch}, window {wn} ({t0:.2f}-{t1:.2f} s), line of action nearest "
                 f"the {body}")
    return {"stage": key, "channel": ch, "window": wn, "t0_s": t0, "t1_s": t1, "body": body,
            "ratio": float(left / max(att.noise_floor, 1e-12)), "channel_ratio": ratio,
            "where": where}


def _nearest_body(case, F, M, sel) -> str:
    """The body whose origin (mid-window pose) is nearest the line of action of the mean
    residual wrench (force F, moment M about the COM): p = com + F x M / |F|²."""
    pm = case.base_pin_model
    data = pm.createData()
    k = int(np.flatnonzero(sel)[np.count_nonzero(sel) // 2])
    pin.framesForwardKinematics(pm, data, case.q[k])
    com0, _ = case.com()
    f2 = float(F @ F)
    if f2 < 1e-6:
        return "whole body (a pure moment)"
    p0 = com0[k] + np.cross(F, M) / f2
    u = F / np.sqrt(f2)
    best = None
    for f in pm.frames:
        if f.type != pin.FrameType.BODY:
            continue
        x = data.oMf[pm.getFrameId(f.name)].translation - p0
        d = float(np.linalg.norm(x - (x @ u) * u))
        if best is None or d < best[0]:
            best = (d, f.name)
    return best[1]


def _per_axis(case, st, after, windows) -> list[dict]:
    """Held-out RMS and signed mean per axis (SI), before and after the remedy."""
    names = [w[0] for w in case.windows]
    win = case.frame_window()
    sel = np.isin(win, [names.index(n) for n in windows])
    out = []
    for c, ch in enumerate(st.channels):
        b, a = st.values[sel, c], after[sel, c]
        out.append({"channel": ch, "unit": st.units[c], "rms_before": float(np.sqrt(np.mean(b ** 2))),
                    "rms_after": float(np.sqrt(np.mean(a ** 2))), "mean_before": float(b.mean()),
                    "mean_after": float(a.mean())})
    return out


def _judged_per_axis(per_axis, floor_si) -> dict:
    """The remedy judged on every channel it touches (issue 13 item 7): ``worsened_axes`` - the
    axes whose held-out RMS grew by more than one noise floor in quadrature, or whose signed
    mean moved further from zero by more than one floor; ``heldout_shrink_counted`` - 1 -
    sqrt(sum_c A_after,c / sum_c A_before,c) with A = max(RMS² - floor², 0) / floor² per axis
    (each axis in units of its own noise, so a worse moment axis is not hidden by a better
    force axis), NaN without floors."""
    if floor_si is None:
        return {"worsened_axes": [], "heldout_shrink_counted": float("nan")}
    f = np.maximum(np.where(np.isfinite(floor_si), floor_si, 0.0), 1e-12)
    worse, A_b, A_a = [], 0.0, 0.0
    for c, a in enumerate(per_axis):
        rb, ra, mb, ma = a["rms_before"], a["rms_after"], a["mean_before"], a["mean_after"]
        if ra ** 2 > rb ** 2 + f[c] ** 2 or abs(ma) > abs(mb) + f[c]:
            worse.append(dict(a, noise_floor=float(f[c])))
        A_b += max(rb ** 2 - f[c] ** 2, 0.0) / f[c] ** 2
        A_a += max(ra ** 2 - f[c] ** 2, 0.0) / f[c] ** 2
    shrink = float(1 - np.sqrt(A_a / A_b)) if A_b > 0 else float("nan")
    return {"worsened_axes": worse, "heldout_shrink_counted": shrink}


def _held(case, st, pred, re, windows) -> dict:
    """Held-out RMS (SI) of the force/moment vectors before, predicted after, re-run after."""
    names = [w[0] for w in case.windows]
    win = case.frame_window()
    sel = np.isin(win, [names.index(n) for n in windows])

    def rms(X):
        return (float(np.sqrt(np.mean(np.sum(X[sel, :3] ** 2, axis=1)))),
                float(np.sqrt(np.mean(np.sum(X[sel, 3:] ** 2, axis=1)))))

    b = rms(st.values)
    out = dict(heldout_windows=list(windows), before_force_rms_N=b[0], before_moment_rms_Nm=b[1])
    if pred is not None:
        p = rms(pred)
        out.update(predicted_force_rms_N=p[0], predicted_moment_rms_Nm=p[1])
    if re is not None:
        r = rms(re)
        out.update(after_force_rms_N=r[0], after_moment_rms_Nm=r[1])
    elif pred is not None:
        out.update(after_force_rms_N=p[0], after_moment_rms_Nm=p[1])
    return out


# ----------------------------------------------------------------------------- output
def to_markdown(rep: GapReport) -> str:
    out = ["# Gap report", "", f"**Verdict: {rep.verdict}** — {rep.reason}", ""]
    if rep.origin_stage:
        out += [f"Origin stage: **{rep.origin_stage}**.", ""]
    if rep.chain:
        out += ["## Chain (most upstream stage first; each remedy applied before the next stage)",
                "", "| stage | verdict | selected | gap RMS | noise floor | held-out explained | "
                "remedy |", "|---|---|---|---|---|---|---|"]
        for l in rep.chain:
            ex = "" if l["explained"] is None else f"{100 * l['explained']:.1f}%"
            chosen = ", ".join(l["selected"]) or (
                f"- (rejected {', '.join(l['rejected'])}: {l['rejected_why']})"
                if l.get("rejected") else "-")
            out.append(f"| {l['stage']} | {l['verdict']} | {chosen} | "
                       f"{l['gap_rms']:.3g} | {l['noise_rms']:.3g} | {ex} | "
                       f"{l.get('remedy', '-')} |")
        out.append("")
    if rep.fit_quality:
        fq = rep.fit_quality
        out += [f"Body model fit (keypoints after IK): {100 * fq['keypoint_rms_m']:.2f} cm RMS, "
                f"{fq['ratio']:.1f}x the keypoints' noise floor ({100 * fq['noise_floor_m']:.2f} "
                "cm); worst: " + ", ".join(f"{w['keypoint']} {100 * w['rms_m']:.1f} cm"
                                          for w in fq["worst"][:3]) + ".", ""]
    if rep.unexplained:
        out += ["## Unexplained", ""] + [f"- {u['stage']}: {u['ratio']:.1f}x the noise floor, "
                                         f"in {u['where']}" for u in rep.unexplained] + [""]
    if rep.selected:
        s = rep.selected
        out += [f"Selected: `{s['label']}` (origin: {s['stage']} stage), last stage's held-out "
                f"explained {100 * (s['heldout_explained'] or 0):.1f}%, residual RMS shrink "
                f"{100 * (s['heldout_shrink'] or 0):.1f}% (chance level {100 * s['null_level']:.2f}%)."]
        if "before_force_rms_N" in s:
            out += [f"Held-out ({', '.join(s['heldout_windows'])}): residual force RMS "
                    f"{s['before_force_rms_N']:.2f} N -> {s.get('after_force_rms_N', float('nan')):.2f} N, "
                    f"moment RMS {s['before_moment_rms_Nm']:.2f} -> "
                    f"{s.get('after_moment_rms_Nm', float('nan')):.2f} N·m."]
        if s.get("per_axis"):
            out += ["", "| axis | RMS before | RMS after | mean before | mean after |",
                    "|---|---|---|---|---|"]
            out += [f"| {a['channel']} ({a['unit']}) | {a['rms_before']:.3g} | {a['rms_after']:.3g} | "
                    f"{a['mean_before']:.3g} | {a['mean_after']:.3g} |" for a in s["per_axis"]]
        if s.get("heldout_shrink_counted") is not None and np.isfinite(s["heldout_shrink_counted"]):
            out += ["", f"Shrink counted per axis in units of its noise floor (worse axes count "
                    f"against it): {100 * s['heldout_shrink_counted']:.1f}%."]
        if s.get("worsened_axes"):
            out += ["", "Axes the re-run makes worse (beyond one noise floor): " + ", ".join(
                f"{w['channel']} RMS {w['rms_before']:.3g} -> {w['rms_after']:.3g}, mean "
                f"{w['mean_before']:.3g} -> {w['mean_after']:.3g} {w['unit']}"
                for w in s["worsened_axes"])]
        if s.get("worsened"):
            out += ["", "Worse after the remedy (held out, beyond noise): " + ", ".join(
                f"{w['stage']}:{w['channel']} RMS {w['rms_before']:.3g} -> {w['rms_after']:.3g}, "
                f"mean {w['mean_before']:.3g} -> {w['mean_after']:.3g} {w['unit']}"
                for w in s["worsened"])]
        out.append("")
    out += ["## Ranking (cross-validated over the fit windows; held-out = test windows when given)",
            "", "| # | effect | stage | CV explained | held-out explained | held-out RMS shrink | "
            "params | 95% CI | notes |", "|---|---|---|---|---|---|---|---|---|"]
    for i, e in enumerate(rep.effects[:15]):
        note = []
        if e["selected"]:
            note.append("selected")
        if e.get("flags"):
            note.append("not an explanation: " + "; ".join(e["flags"]))
        if e.get("worsened"):
            note.append("worsens " + ", ".join(w["channel"] for w in e["worsened"]))
        if e["confounded_with"]:
            note.append("confounded with " + ", ".join(
                f"{c['label']} (r={c['r']:.2f})" for c in e["confounded_with"][:3])
                + f"; separate by {e['separate_by']}")
        out.append(f"| {i + 1} | {e['label']} | {e['stage']} | {100 * e['cv_explained']:.2f}% | "
                   f"{100 * e['heldout_explained']:.2f}% | "
                   f"{100 * e['heldout_shrink']:.1f}% | {_fmt(e['params'])} | {_fmt(e['ci'])} | "
                   f"{'; '.join(note)} |")
    out += [""] + remedies_markdown(rep.remedies)
    out += ["## Top channels per stage (RMS / noise floor, worst window)", ""]
    for c in rep.top_channels:
        out.append(f"- {c['stage']}:{c['channel']} in {c['window']}: {c['before']:.3g} {c['units']} "
                   f"({c['ratio']:.1f}x the noise floor {c['noise_floor']:.3g})")
    if rep.notes:
        out += ["", "## Notes", ""] + [f"- {n}" for n in rep.notes]
    return "\n".join(out) + "\n"


def _fmt(d):
    def f(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return "[" + ", ".join(f(u) for u in v) + "]"
        return str(v)
    return ", ".join(f"{k}={f(v)}" for k, v in d.items() if k not in ("loads",))


def plot_ranking(rep: GapReport, path, k: int = 12) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    eff = rep.effects[:k]
    fig, ax = plt.subplots(figsize=(7, 0.9 + 0.35 * len(eff)))
    y = np.arange(len(eff))[::-1]
    E = [100 * e["cv_explained"] for e in eff]
    lo = [100 * min(e["fold_explained"] or [e["cv_explained"]]) for e in eff]
    hi = [100 * max(e["fold_explained"] or [e["cv_explained"]]) for e in eff]
    ax.barh(y, E, color=["C3" if e["selected"] else ("C0" if e["significant"] else "0.7")
                         for e in eff])
    ax.errorbar(E, y, xerr=[np.subtract(E, lo).clip(0), np.subtract(hi, E).clip(0)], fmt="none",
                ecolor="k", lw=0.8, capsize=2)
    ax.set_yticks(y, [e["label"] + ("" if e["stage"] == "dynamic" else f" ({e['stage']})")
                      for e in eff], fontsize=7)
    ax.plot([100 * e["heldout_explained"] for e in eff], y, "kD", ms=4, label="held out (test)")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_xlabel("cross-validated explained gap (%) [whiskers: range over folds]")
    ax.set_title(f"verdict: {rep.verdict}")
    fig.tight_layout()
    out = atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return out


def plot_traces(case, rep: GapReport, path) -> Path | None:
    if "dynamic" not in rep.traces:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    before, after = rep.traces["dynamic"]
    fig, ax = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    t = case.time_s
    for r, (sl, unit) in enumerate(((slice(0, 3), "N"), (slice(3, 6), "N·m"))):
        for i, c in enumerate("xyz"):
            ax[r].plot(t, before[:, sl][:, i], color=f"C{i}", lw=0.8, alpha=0.5,
                       label=f"{c} before")
            if after is not None:
                ax[r].plot(t, after[:, sl][:, i], color=f"C{i}", lw=1.2, label=f"{c} after")
        for k, (n, t0, t1) in enumerate(case.windows):
            ax[r].axvspan(t0, t1, color="0.9" if k % 2 else "0.96", zorder=0)
        ax[r].set_ylabel(("residual force (%s)" if r == 0 else "residual moment about COM (%s)") % unit)
        ax[r].legend(fontsize=6, ncol=6)
    ax[1].set_xlabel("time (s)")
    fig.suptitle(f"pelvis residual before/after {rep.selected['label'] if rep.selected else ''}")
    fig.tight_layout()
    out = atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return out


def _toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(u) for u in v) + "]"
    return repr(float(v))


def augmented_toml(rep: GapReport) -> str:
    """The selected effects at their fitted values, one ``[[effect]]`` table each (SI units),
    to continue from (a gap/twin setup reads the same names)."""
    out = ["# skimsk gap: effects added to the model at their fitted values (SI units)",
           f"# verdict: {rep.verdict} - {rep.reason}", f"verdict = {json.dumps(rep.verdict)}", ""]
    for e in rep.effects:
        if not e["selected"]:
            continue
        out.append("[[effect]]")
        out.append(f"name = {json.dumps(e['name'])}")
        out.append(f"stage = {json.dumps(e['stage'])}")
        for k, v in _jsonable(e["params"]).items():
            if v is not None:
                out.append(f"{k} = {_toml_value(v)}")
        out.append(f"heldout_shrink = {e['heldout_shrink']!r}")
        out.append("")
    return "\n".join(out) + "\n"


def write_report(rep: GapReport, case, out_dir, *, plots: bool = True) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = rep.to_dict()
    doc["windows"] = [[str(n), float(a), float(b)] for n, a, b in case.windows]   # name, t0 s, t1 s
    paths = {"json": atomic_write_text(out_dir / "gap_report.json", json.dumps(_jsonable(doc), indent=1)),
             "md": atomic_write_text(out_dir / "gap_report.md", to_markdown(rep)),
             "augmented": atomic_write_text(out_dir / "gap_augmented.toml", augmented_toml(rep))}
    if plots:
        paths["heatmap"] = plot_heatmap(rep.channels, out_dir / "gap_heatmap.png")
        paths["ranking"] = plot_ranking(rep, out_dir / "gap_ranking.png")
        tr = plot_traces(case, rep, out_dir / "gap_traces.png")
        if tr is not None:
            paths["traces"] = tr
    return paths
