"""(Helper of bench/gap_bench.py.) Scoring of what the user reads: a case's ``gap_report.json``
(written by ``skimsk gap TRIAL_DIR``) against the case's truth (``truth/case.toml``,
``truth/effects.toml``, read only here, after the diagnosis). Rules (issue 13, item 1):

- The verdict line's effects are the top-level ``selected`` of the report, in order (a dict with
  ``effects``, or a list of such dicts, one per stage of a stage-ordered diagnosis).
- top-1 (single cases): the first selected effect is the withheld one (for segment_inertia and
  keypoint_offset, on the withheld body / keypoint; filter_mismatch: its [kinematics] remedy,
  the plates having been low-passed). When the skier is another
  body than the model, body-model findings (:data:`BODY_FINDINGS`, or an effect the report puts
  at the kinematic/body stage) are set aside first: the withheld load-side effect must be the
  first of the rest. A confounded group counts only when the report itself names it: the first
  selected effect carries a group (``group`` / ``confounded_with`` in ``selected``) that holds
  the withheld effect, the verdict line (``reason``) names the withheld effect too, and the
  report says which measurement would separate them (``separate_by`` or the verdict line).
- pairs: both withheld effects among the selected ones (or in a group the report names, as
  above); nothing is topped up from the ranking.
- sub-noise cases are scored apart (``sub_ok``: verdict "none" - on another body than the
  model, nothing selected but body-model findings - or top-1 right).
- false alarm: a null case whose verdict is not "none"; on another body than the model, a null
  case that selects any effect but body-model findings.
- unregistered false attribution: a case with an effect the registry lacks whose report
  selects a registered effect (other than body-model findings on another body) instead of
  leaving the gap unexplained.
- parameter error: |fit - true| / |true - null| of the withheld effect's main parameter (the
  report's entry of that effect: the selected one, else its first ranked entry).
- held-out shrink: of the part of the held-out residual above the report's own noise floor,
  1 - A_after / A_before, A = sqrt(max(RMS² - F², 0)) (force RMS before / after the re-run of
  ``selected``, F from the report's dynamic-stage channel floors); the report's
  ``heldout_shrink`` of ``selected`` when it gives no force RMS; 0 when nothing is selected.
"""
from __future__ import annotations

import numpy as np

from gap_bench_family import BODY_FINDINGS

MAIN_PARAM = {"air_drag": "cda_m2", "lift": "cla_m2", "segment_inertia": "dmass_kg",
              "time_offset": "dt_s", "plate_gain": "gain", "plate_offset": "offset_N",
              "filter_mismatch": "cutoff_hz", "arm_motion": "amplitude_m",
              "keypoint_offset": "offset_m", "gravity_tilt": "tilt_rad",
              "inner_ski_share": "share"}
NULL_VALUE = {"plate_gain": 1.0}
# the twin's filter_mismatch low-passes the plate signal and not the kinematics: the remedy that
# names it is filter_mismatch[kinematics]; filter_mismatch[forces] is the opposite claim
SCORED_LABEL = {"filter_mismatch": "filter_mismatch[kinematics]"}


# effects whose label names where they act: the label must name the withheld body / keypoint
# (a heavier torso reported as a heavier thigh is wrong)
PLACED = {"segment_inertia": "body", "keypoint_offset": "keypoint"}


def key(label: str) -> str:
    """What a selected label claims, for scoring: the effect name, or the whole label for the
    effects scored by label (:data:`SCORED_LABEL`, :data:`PLACED`)."""
    name = str(label).split("[")[0]
    return str(label) if name in SCORED_LABEL or name in PLACED else name


def true_key(name: str, truth: dict | None = None) -> str:
    """The label that names the withheld effect ``name`` (its body / keypoint from the twin's
    truth/effects.toml for :data:`PLACED` effects)."""
    if name in PLACED and truth and name in truth:
        return f"{name}[{truth[name][PLACED[name]]}]"
    return SCORED_LABEL.get(name, name)


def _entries(rep: dict) -> list[dict]:
    sel = rep.get("selected")
    if not sel:
        return []
    return [s for s in (sel if isinstance(sel, list) else [sel]) if isinstance(s, dict)]


def selected_labels(rep: dict) -> list[str]:
    """The verdict line's effects, in order (every stage's selection)."""
    out = []
    for s in _entries(rep):
        labs = s.get("effects")
        if labs is None:
            labs = [s["label"]] if s.get("label") else []
        out += [str(x) for x in labs if str(x) not in out]
    return out


def _stage_of(rep: dict) -> dict:
    return {e.get("label"): e.get("stage") for e in rep.get("effects", [])}


def is_body_finding(rep: dict, label: str) -> bool:
    return (key(label).split("[")[0] in BODY_FINDINGS
            or _stage_of(rep).get(label) in ("kinematic", "body"))


def named_group(rep: dict) -> set[str]:
    """Effects the report itself names as one confounded group with its first selection, with
    the measurement that would separate them (``separate_by`` of ``selected``, or "separate"
    in the verdict line): a group without it is not counted."""
    out = set()
    for s in _entries(rep)[:1]:
        if not (s.get("separate_by") or "separate" in str(rep.get("reason", ""))):
            continue
        for k in ("group", "confounded_with"):
            for g in s.get(k) or []:
                lab = g.get("label") or g.get("name") if isinstance(g, dict) else g
                if lab:
                    out.add(key(str(lab)))
    return out


def _named_in_verdict(rep: dict, name: str) -> bool:
    return name.split("[")[0] in f"{rep.get('verdict', '')} {rep.get('reason', '')}"


def param_error(name, params: dict, truth: dict) -> float:
    """|fit - true| / |true - null| of the main parameter (vector norms); NaN when the report's
    parameters do not have it."""
    t = truth.get(name, {})
    k = MAIN_PARAM[name]
    if k not in params or k not in t:
        return float("nan")
    tv = t.get("realized_at_apex", t[k]) if name == "inner_ski_share" else t[k]
    tv = np.atleast_1d(np.asarray(tv, float))
    fv = np.atleast_1d(np.asarray(params[k], float))
    if fv.size > tv.size:
        return float("nan")
    tv = tv[:fv.size]
    den = np.linalg.norm(tv - NULL_VALUE.get(name, 0.0))
    return float(np.linalg.norm(fv - tv) / den) if den > 0 else float("nan")


def _entry_of(rep: dict, name: str, truth: dict):
    ents = [e for e in rep.get("effects", []) if key(e.get("label", "")) == true_key(name, truth)]
    sel = [e for e in ents if e.get("selected")]
    return (sel or ents or [None])[0]


def _force_floor(rep: dict) -> float:
    """RMS over the force axes of the report's dynamic-stage noise floors (N; median over
    windows), 0 when the report gives none."""
    per = {}
    for c in rep.get("channels", []):
        if c.get("stage") != "dynamic" or c.get("noise_floor_si") is None:
            continue
        if str(c.get("units_si", "")) == "N":
            per.setdefault(c["channel"], []).append(float(c["noise_floor_si"]))
    return float(np.sqrt(sum(np.median(v) ** 2 for v in per.values()))) if per else 0.0


def attributable_shrink(before, after, floor) -> float:
    b = np.sqrt(max(before ** 2 - floor ** 2, 0.0))
    a = np.sqrt(max(after ** 2 - floor ** 2, 0.0))
    return float(1 - a / b) if b > 0 else float("nan")


def heldout_shrink(rep: dict) -> float:
    ents = _entries(rep)
    if not ents:
        return 0.0
    s = ents[-1] if len(ents) > 1 else ents[0]
    if s.get("before_force_rms_N") is not None and s.get("after_force_rms_N") is not None:
        v = attributable_shrink(s["before_force_rms_N"], s["after_force_rms_N"],
                                _force_floor(rep))
        if np.isfinite(v):
            return v
    v = s.get("heldout_shrink")
    return float(v) if v is not None else 0.0


def score_report(rep: dict, case: dict, effects_truth: dict) -> dict:
    """One case's row. ``case``: truth/case.toml (kind, true, other_body, ...)."""
    kind, true = case["kind"], list(case.get("true", []))
    other = bool(case.get("other_body"))
    sel = selected_labels(rep)
    considered = [s for s in sel if not (other and is_body_finding(rep, s))]
    keys = [key(s) for s in considered]
    row = dict(kind=kind, true=true, verdict=rep.get("verdict"), selected=sel,
               other_body=other, unregistered=case.get("unregistered") or "",
               correct=False, by_group=False, param_err=[], shrink=float("nan"))
    group = named_group(rep)
    if kind == "null":
        row["correct"] = (not considered) if other else rep.get("verdict") == "none"
        return row
    if kind == "unregistered":
        row["correct"] = not considered          # no registered effect named for it
        return row
    found = []
    for n in true:
        tk = true_key(n, effects_truth)
        if tk in (keys[:1] if len(true) == 1 else keys):
            found.append("direct")
        elif keys and tk in group and _named_in_verdict(rep, tk):
            found.append("group")
        else:
            found.append("")
    row["correct"] = all(found)
    row["by_group"] = row["correct"] and "group" in found
    if kind == "sub":            # on another body its body-model findings are set aside, as on nulls
        row["correct"] = row["correct"] or (not considered if other
                                            else rep.get("verdict") == "none")
        return row
    for n in true:
        e = _entry_of(rep, n, effects_truth)
        if e is not None:
            row["param_err"].append(param_error(n, e.get("params") or {}, effects_truth))
    row["shrink"] = heldout_shrink(rep)
    return row


# ------------------------------------------------------------------------------ tables
def _med(v):
    v = [x for x in v if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def summarize(rows: list[dict], family: str) -> tuple[dict, str]:
    """(summary dict for the JSON line, per-effect table text)."""
    ok = [r for r in rows if not r.get("error")]
    sc = [r for r in rows if r["kind"] in ("single", "pair")]
    nulls = [r for r in rows if r["kind"] == "null"]
    unreg = [r for r in rows if r["kind"] == "unregistered"]
    subs = [r for r in rows if r["kind"] == "sub"]
    pe = [e for r in sc for e in r["param_err"]]
    mean = lambda v: round(float(np.mean(v)), 4) if v else None  # noqa: E731
    rnd = lambda v: None if v is None else round(v, 4)  # noqa: E731
    summary = {"bench": "gap_bench", "family": family, "cases": len(rows),
               "top1": mean([r["correct"] for r in sc]),
               "false_alarm": mean([not r["correct"] for r in nulls]),
               "unregistered_false_attribution": mean([not r["correct"] for r in unreg]),
               "median_param_rel_err": rnd(_med(pe)),
               "median_heldout_shrink": rnd(_med([r["shrink"] for r in sc])),
               "sub_noise_ok": mean([r["correct"] for r in subs]),
               "top1_by_named_group": int(sum(r["by_group"] for r in sc)),
               "false_alarm_other_body": mean([not r["correct"] for r in nulls
                                               if r["other_body"]]),
               "errors": len(rows) - len(ok),
               "n": {k: sum(r["kind"] == k for r in rows)
                     for k in ("single", "pair", "sub", "null", "unregistered")}}
    # identifiability (bench/gap_bench_oracle.py): top-1 over the cases whose withheld effect
    # the data carry, when the rows have the oracle's figures
    idf = [r for r in sc if r.get("identifiable")]
    has = any(r.get("identifiable") is not None for r in sc)
    summary["top1_identifiable"] = mean([r["correct"] for r in idf]) if has else None
    summary["n_identifiable"] = len(idf) if has else None
    groups: dict = {}
    for r in rows:
        if r["kind"] in ("single", "pair", "sub"):
            for n in r["true"]:
                groups.setdefault(n, []).append(r)
        elif r["kind"] == "null":
            groups.setdefault("null" + (" (other body)" if r["other_body"] else ""),
                              []).append(r)
        else:
            groups.setdefault(f"unreg:{r['unregistered']}", []).append(r)
    head = (f"{'effect':<26}{'cases':>6}{'top1':>8}{'sub ok':>8}{'param err':>11}"
            f"{'shrink':>8}{'false':>8}{'ident':>7}{'top1|id':>8}  most often selected instead")
    lines = [f"family {family}: {len(rows)} cases", head]
    for k in sorted(groups):
        g = groups[k]
        lg = [r for r in g if r["kind"] in ("single", "pair")]
        sub = [r for r in g if r["kind"] == "sub"]
        pe = [e for r in lg for e in r["param_err"]]
        sh = [r["shrink"] for r in lg]
        wrong = [r for r in g if not r["correct"]]
        other = {}
        for r in wrong:
            lab = ",".join(r["selected"][:2]) or f"({r['verdict']})"
            other[lab] = other.get(lab, 0) + 1
        inst = ", ".join(f"{n}x {lab}" for lab, n in sorted(other.items(), key=lambda x: -x[1])[:2])
        t1 = f"{np.mean([r['correct'] for r in lg]):.2f}" if lg else ""
        so = f"{sum(r['correct'] for r in sub)}/{len(sub)}" if sub else ""
        fa = f"{np.mean([not r['correct'] for r in g]):.2f}" if k.startswith(("null", "unreg")) else ""
        mp, ms = _med(pe), _med(sh)
        # identifiable (single / pair) out of those with the oracle; nulls: clean ones
        if k.startswith("null"):
            on = [r for r in g if r.get("null_clean") is not None]
            idn = f"{sum(r['null_clean'] for r in on)}/{len(on)}" if on else ""
            cl = [r for r in on if r["null_clean"]]
            t1i = f"{np.mean([not r['correct'] for r in cl]):.2f}" if cl else ""
        else:
            on = [r for r in lg if r.get("identifiable") is not None]
            idf = [r for r in on if r["identifiable"]]
            idn = f"{len(idf)}/{len(on)}" if on else ""
            t1i = f"{np.mean([r['correct'] for r in idf]):.2f}" if idf else ""
        lines.append(f"{k:<26}{len(g):>6}{t1:>8}{so:>8}"
                     f"{(f'{100 * mp:.1f}%' if mp is not None else ''):>11}"
                     f"{(f'{100 * ms:.0f}%' if ms is not None else ''):>8}{fa:>8}{idn:>7}"
                     f"{t1i:>8}  {inst}")
    if any(r.get("identifiable") is not None or r.get("null_clean") is not None for r in rows):
        from gap_bench_oracle import oracle_table       # (imports this module: not at the top)
        lines += ["(ident: identifiable / with the oracle - nulls: clean / with the oracle; "
                  "top1|id: top-1 over the identifiable ones - nulls: false alarm on the clean "
                  "ones)", oracle_table(rows, family)]
    return summary, "\n".join(lines)


def case_lines(rows: list[dict]) -> str:
    out = [f"{'case':<52}{'verdict':<13}{'selected':<46}{'ok':<4}{'perr':>8}{'shrink':>8}"
           f"{'twin s':>8}{'gap s':>7}"]
    for r in rows:
        pe = ",".join(f"{100 * e:.0f}%" if np.isfinite(e) else "-" for e in r["param_err"]) or "-"
        sh = f"{100 * r['shrink']:.0f}%" if np.isfinite(r.get("shrink", np.nan)) else "-"
        ok = ("G" if r["by_group"] else "y") if r["correct"] else "N"
        out.append(f"{r['name'][:51]:<52}{str(r['verdict'])[:12]:<13}"
                   f"{','.join(r['selected'])[:45]:<46}{ok:<4}{pe:>8}{sh:>8}"
                   f"{r.get('twin_s', 0):>8.1f}{r.get('gap_s', 0):>7.1f}")
        if r.get("error"):
            out.append(f"    error: {r['error']}")
    return "\n".join(out)
