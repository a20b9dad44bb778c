"""Which unmodelled effect explains the gap: fit, blocked cross-validation, null test, CIs.

Method (per stage; residual channels normalized to % BW, % BW·h, cm):
1. Each candidate (:mod:`skimsk.gap.effects`) is fitted by least squares of the residual after
   the effect, ``r + contribution(x)``, on training windows (normal equations for linear
   effects, projected Gauss-Newton, else ``scipy.optimize.least_squares`` with bounds;
   1-parameter grid effects by search over their grid, then a refinement between the grid
   values, in closed form for contributions interpolated between tabulated rows). Combinations are fitted by block coordinate descent (contributions add).
2. Blocked cross-validation over time windows (gait cycles, turn phases; leave one window out;
   Arlot & Celisse 2010, Roberts et al. 2017 for blocked CV of dependent data): the held-out
   explained gap E = 1 - SS_after / SS_before over the held-out windows, pooled over folds.
   Candidates are ranked by E (the variant of the best effect with fewest parameters first when
   within one standard error of it); BIC (Schwarz 1978) is reported beside it.
3. Null test: phase-randomized surrogates of the residual (Theiler et al. 1992) keep its
   power spectrum (coloured noise stays coloured) but break any alignment with the effects'
   signatures; the best held-out E of the top candidates over 19 such replicates is
   the chance level (p < 0.05; nonlinear candidates linearized about their fit for speed). A
   candidate counts only above it (and above ``min_explained``).
   The surrogates are of what the best candidate leaves (after a second candidate that
   explains most of that remainder, when one does: a pair's slow second effect would keep its
   power in the surrogates).
4. Near-collinear rivals of the first (|r| >= 0.9): each one's cross-validated E on what the
   other leaves, against the chance level of that remainder (surrogates as in 3); a rival
   that explains what the first leaves while the first explains nothing of what it leaves
   takes the first place; rivals that neither separates are the confounded group.
   Greedy combinations of up to 3 effects (forward selection): every candidate that is not
   another variant of a selected effect is screened by its cross-validated E on the residual
   the selection leaves, and counts only above the chance level of that remainder (the best
   of the screened candidates on its surrogates); the ``n_screen`` best are fitted jointly
   with it, and the one that raises the cross-validated E most is added while it raises E by
   ``min_explained`` of what the selection leaves and lowers the BIC.
5. Parameter CIs: moving-block bootstrap of the training frames (Kuensch 1989), percentiles.
6. Confounding: effects whose fitted signatures have |cosine| >= 0.9 over the training frames
   and explain comparably (>= half the best) are reported as a group, with what would
   separate them (for the first selected effect: only the rivals step 4 cannot separate).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .effects import NotApplicable
from .fitting import (Candidate, Linearized, Problem, _block_ids, cv_score,  # noqa: F401
                      cv_scores_grid, cv_scores_linear, fit_set, fits_grid, fits_linear,
                      noise_floor)

SEPARATE_BY = {
    frozenset({"plate_gain", "segment_inertia"}): "a static trial standing on the plates "
                                                   "(gain vs mass)",
    frozenset({"plate_gain", "inner_ski_share"}): "a second plate under the inner ski",
    frozenset({"inner_ski_share", "segment_inertia"}): "a second plate under the inner ski",
    frozenset({"inner_ski_share", "plate_offset"}): "a second plate under the inner ski",
    frozenset({"air_drag", "snow_friction"}): "a glide at other speeds (drag grows with v², "
                                              "friction with the normal force)",
    frozenset({"air_drag", "gravity_tilt"}): "a run at another speed or heading",
    frozenset({"time_offset", "filter_mismatch"}): "a synchronisation event seen on video and "
                                                   "plate (an impact, a jump landing)",
    frozenset({"arm_motion", "segment_inertia"}): "a static trial with the arms in a known "
                                                  "posture, or tracked arm keypoints",
}
SECOND_DOMINATES = 0.5     # a second effect explains more than this of what the best leaves (CV)
DEFAULT_SEPARATE = "a manoeuvre with other accelerations, or a static calibration trial"


@dataclass
class EffectFit:
    """One effect (or the set) in the ranking. cv_explained: 1 - SS_after/SS_before pooled over
    the cross-validation folds of the fit windows (the ranking and selection criterion);
    heldout_explained / heldout_shrink (1 - RMS_after/RMS_before): on the test windows when
    given (parameters fitted on all fit windows), else the cross-validated values."""

    name: str
    label: str
    x: np.ndarray
    params: dict
    ci: dict = field(default_factory=dict)
    heldout_explained: float = 0.0
    cv_explained: float = 0.0
    heldout_shrink: float = 0.0
    fold_explained: list = field(default_factory=list)
    bic: float = 0.0
    dbic: float = 0.0
    at_bound: list = field(default_factory=list)
    channels: list = field(default_factory=list)
    significant: bool = False
    confounded_with: list = field(default_factory=list)
    separate_by: str = ""
    kind: str = "load"
    flags: list = field(default_factory=list)      # why it is not an explanation (bound, physics)
    separation: list = field(default_factory=list)  # near-collinear rivals: E on what each leaves
    worsened: list = field(default_factory=list)   # channels it makes worse held out, beyond noise


@dataclass
class Attribution:
    stage: str
    verdict: str
    reason: str
    ranked: list
    selected: list
    combined: EffectFit | None
    null_level: float
    noise_floor: float
    gap_rms: float
    skipped: list
    folds: list
    test_windows: list
    after_normalized: np.ndarray | None = None   # (T, C) residual after the selected set
    selected_effects: list = field(default_factory=list)   # Effect objects of ``selected``
    kinds: tuple = ()                            # effect kinds diagnosed (body, load, keypoint)
    noise_floor_channels: np.ndarray | None = None   # (C,) normalized


# ----------------------------------------------------------------------------- driver
def prepare(case, effects, stage_name, kinds=None):
    cands, skipped = [], []
    for eff in effects:
        if eff.stage != stage_name or (kinds is not None and eff.kind not in kinds):
            continue
        try:
            insts = eff.instances(case)
        except NotApplicable as e:
            skipped.append(str(e))
            continue
        if not insts:
            skipped.append(f"{eff.name}: not applicable to this case")
        for inst in insts:
            try:
                cands.append(Candidate(inst, inst.prepare(case)))
            except NotApplicable as e:
                skipped.append(str(e))
    return cands, skipped


def make_folds(windows, train=None, test=None):
    """Leave-one-window-out folds over the fit windows (``train``, default all windows)."""
    names = [w[0] for w in windows]
    fit = list(train) if train else [n for n in names if n not in (test or [])]
    unknown = [n for n in list(fit) + list(test or []) if n not in names]
    if unknown:
        raise InputError(f"gap: unknown windows {unknown}; the case has {names}")
    if len(fit) < 2:
        raise InputError(f"gap: cross-validation needs at least 2 training windows, got "
                         f"{len(fit)} ({fit}); give more gait cycles / turn phases, or split "
                         "the trial into blocks (windows = N in the setup)")
    return [([n for n in fit if n != h], [h]) for h in fit], fit


def attribute(case, stage, effects, *, train=None, test=None, max_combo: int = 3,
              n_null: int = 19, null_top: int = 8, n_boot: int = 40, block_s: float = 0.1,
              min_explained: float = 0.05, seed: int = 0, ci_top: int = 3,
              n_screen: int = 4, kinds=None) -> Attribution:
    """Rank ``effects`` (Effect objects; only those of ``kinds`` when given) on ``stage`` (a
    StageResidual of ``case``). A candidate whose fit sits at a bound of the search or is
    physically implausible (``Effect.implausible``) is flagged and is no explanation; the
    channels that the top candidates and the selected set make worse held out beyond their noise
    floor (RMS or signed mean) are reported (``worsened``)."""
    rng = np.random.default_rng(seed)
    folds, fit_names = make_folds(case.windows, train, test)
    test = list(test or [])
    P = Problem(stage, case.frame_window())
    names = [w[0] for w in case.windows]
    P.win = np.array([names[i] if i >= 0 else "" for i in P.win], dtype=object)
    fit_fw = P.frames(fit_names).astype(float)
    cands, skipped = prepare(case, effects, stage.stage, kinds)
    nf = (noise_floor(stage.values, stage.valid) if stage.noise_floor_si is None
          else stage.noise_floor_si) * stage.scale
    n_obs = float(np.sum(fit_fw[:, None] * P.w))
    ss0 = P.ss(P.Y, fit_fw)
    gap_rms = float(np.sqrt(ss0 / max(n_obs, 1)))
    noise_rms = float(np.sqrt(np.sum(fit_fw[:, None] * P.w * nf ** 2) / max(n_obs, 1)))
    dt = float(np.median(np.diff(case.time_s)))
    L = max(3, int(round(block_s / dt)), 2 * correlation_lag(P.Y, P.w))

    def bic(ss, k):
        return n_obs * np.log(max(ss, 1e-300) / n_obs) + k * np.log(n_obs)

    bic0 = bic(ss0, 0)
    # fits on all fit windows and cross-validated scores of a candidate set on the residual
    # itself, each computed once (the selection asks for the same sets again)
    memo_fit, memo_cv = {}, {}

    def fit_all(cs):
        key = tuple(id(c) for c in cs)
        if key not in memo_fit:
            memo_fit[key] = fit_set(P, cs, fit_fw)
        return list(memo_fit[key])

    def cv(cs):
        key = tuple(id(c) for c in cs)
        if key not in memo_cv:
            memo_cv[key] = cv_score(P, cs, folds)
        return memo_cv[key]

    fits, fold_x = [], []
    for c in cands:
        E, per, fx = cv([c])
        fold_x.append(fx)
        x = fit_all([c])[0]
        ssx = P.ss(P.resid([c], [x]), fit_fw)
        lo, hi = c.effect.bounds()
        span = np.maximum(hi - lo, 1e-12)
        atb = _at_bound(c.effect, x, lo, hi, span)
        fits.append(EffectFit(c.effect.name, c.label, x, c.effect.named(x), cv_explained=E,
                              fold_explained=per, bic=bic(ssx, c.effect.n),
                              dbic=bic(ssx, c.effect.n) - bic0, at_bound=atb,
                              kind=getattr(c.effect, "kind", "load"),
                              flags=_flags(case, c.effect, x, atb)))
    order = list(np.argsort([-f.cv_explained for f in fits]))
    # one-standard-error rule (Breiman et al. 1984; Hastie et al. 2009 sec. 7.10) among the
    # variants of the best effect: the one with fewest parameters whose CV score is within one
    # standard error (over the folds) of the best, e.g. still air over a fitted wind
    if order:
        b = fits[order[0]]
        se = float(np.std(b.fold_explained) / np.sqrt(max(len(b.fold_explained), 1)))
        near = [i for i in order if fits[i].name == b.name
                and fits[i].cv_explained >= b.cv_explained - max(se, 1e-3)]
        simplest = min(near, key=lambda i: (cands[i].effect.n, -fits[i].cv_explained))
        order.remove(simplest)
        order.insert(0, simplest)
    fits = [fits[i] for i in order]
    cands = [cands[i] for i in order]
    fold_x = [fold_x[i] for i in order]
    # null level: best held-out E of the top candidates on sign-flipped residuals
    ids, nb = _block_ids(P.win, fit_fw > 0, L)
    null = []
    top = [c if c.effect.grid is not None else Linearized(c, f.x)
           for c, f in zip(cands[:null_top], fits[:null_top])]
    # surrogates of what is left after the best candidate (the noise under its hypothesis):
    # a slow effect kept in phase-randomized surrogates of the raw residual would raise the
    # chance level by its own power (a constant force survives phase randomization)
    Yn = P.resid([cands[0]], [fits[0].x]) if fits and fits[0].cv_explained > 0 else P.Y
    # ... and of a second effect that dominates that remainder (a pair: a slow second effect
    # left in the surrogates would raise the chance level of the first by its own power); a
    # remainder that no candidate explains for the most part (noise) is kept as it is
    if Yn is not P.Y and len(cands) > 1:
        e2 = [(cv_score(P, [c], folds, Yn)[0], j) for j, c in enumerate(cands)
              if j and fits[j].name != fits[0].name and not fits[j].flags]
        E2, j2 = max(e2, default=(0.0, 0))
        if E2 > SECOND_DOMINATES:
            Yn = P.resid([cands[j2]], fit_set(P, [cands[j2]], fit_fw, Yn), Yn)
    surr = [surrogate(Yn, P.w, rng) for _ in range(n_null if top else 0)]
    if surr:       # every surrogate at once for the candidates fitted by normal equations
        Ys = np.stack(surr)
        null = list(np.max([cv_scores_linear(P, c, folds, Ys) if fits_linear(c)
                            else cv_scores_grid(P, c, folds, Ys) if fits_grid(c)
                            else [cv_score(P, [c], folds, Y)[0] for Y in surr] for c in top],
                           axis=0))
    null_level = float(max(null)) if null else 0.0
    thr = max(null_level, min_explained)
    for f in fits:
        f.significant = f.cv_explained > thr and not f.flags
        # per-window consistency (issue 13 item 6): an effect that exists explains the gap in
        # every held-out window; one that only fits a part of the trial (an unregistered event,
        # a gust) makes other windows worse: more than a third of the folds worse than 5 %,
        # or one whose residual power it more than doubles (an event fitted elsewhere makes the
        # window without it worse by several times; an effect that exists beside a second,
        # unmodelled one may leave one window somewhat worse), and it is no explanation
        bad = [e for e in f.fold_explained if e < -0.05]
        if f.significant and (3 * len(bad) > len(f.fold_explained) or min(bad, default=0) < -1.0):
            f.flags.append("explains the gap in only {} of {} held-out windows (per window: {})"
                           .format(len(f.fold_explained) - len(bad), len(f.fold_explained),
                                   ", ".join(f"{100 * e:.0f}%" for e in f.fold_explained)))
            f.significant = False
    # signatures and confounded groups
    sw = np.sqrt(fit_fw[:, None] * P.w)
    sig = np.array([(sw * P.scale * c.delta(f.x)).ravel() for c, f in zip(cands, fits)])
    gram = sig @ sig.T if len(sig) else np.zeros((0, 0))     # one product for all pairs
    nrm = np.sqrt(np.maximum(np.diag(gram), 0.0))
    for i, f in enumerate(fits):
        f.channels = _top_channels(P, stage, cands[i], f.x, test or fit_names)
        if not f.significant:
            continue
        for j, g in enumerate(fits):
            if j == i or g.name == f.name or nrm[i] == 0 or nrm[j] == 0:
                continue
            r = float(gram[i, j] / (nrm[i] * nrm[j]))
            if abs(r) >= 0.9 and g.cv_explained >= 0.5 * f.cv_explained:
                f.confounded_with.append({"label": g.label, "name": g.name, "r": r,
                                          "cv_explained": g.cv_explained})
                f.separate_by = SEPARATE_BY.get(frozenset({f.name, g.name}), DEFAULT_SEPARATE)
    # the first: the best-ranked significant candidate that worsens no channel held out
    # (a remedy judged on every channel it touches, issue 13 item 7: a significant candidate
    # that makes a channel worse held out beyond its noise - RMS or signed mean - gives way to
    # the next significant one that does not, when that one explains at least half as much)
    sig_i = [i for i, f in enumerate(fits) if f.significant]
    for j in set(range(min(max(ci_top, 1), len(fits)))) | set(sig_i[:4]):
        fits[j].worsened = _worsened(P, stage, [cands[j]], folds, nf, fold_x[j])
    sel = sig_i[:1]
    if sel and fits[sel[0]].worsened:
        clean = [i for i in sig_i[1:4] if not fits[i].worsened
                 and fits[i].cv_explained >= 0.5 * fits[sel[0]].cv_explained]
        if clean:
            sel = clean[:1]
    # (issue 13 items 1/4) among near-collinear rivals of the first, what separates them: each
    # one's cross-validated E on what the other leaves, against the chance level of such a
    # remainder; a rival that explains what the first leaves while the first explains nothing
    # of what the rival leaves is the better first; rivals that neither separates are the
    # confounded group (named with the measurement that would separate them)
    cond_memo = {}

    def cond(i, j):
        """CV explained of candidate i on what candidate j leaves (j fitted on all fit windows)."""
        if (i, j) not in cond_memo:
            R = P.resid([cands[j]], fit_all([cands[j]]))
            cond_memo[(i, j)] = cv_score(P, [cands[i]], folds, R)[0]
        return cond_memo[(i, j)]

    def chance(R, idx):
        """Best CV E of the candidates ``idx`` (linearized at their fits) on phase-randomized
        surrogates of the remainder R: the chance level of explaining R."""
        if not idx or n_null <= 0:
            return 0.0
        Ys = np.stack([surrogate(R, P.w, rng) for _ in range(n_null)])
        best = []
        for i in idx:
            c = cands[i] if fits_linear(cands[i]) else Linearized(cands[i], fits[i].x)
            best.append(cv_scores_linear(P, c, folds, Ys) if fits_linear(c)
                        else [cv_score(P, [c], folds, Y)[0] for Y in Ys])
        return float(np.max(best))

    def rivals_of(i0):
        out = {}
        for j in np.argsort([-f.cv_explained for f in fits]):
            g = fits[j]
            if j == i0 or g.name == fits[i0].name or g.flags or g.cv_explained <= thr or \
                    g.cv_explained < 0.5 * fits[i0].cv_explained or nrm[i0] == 0 or nrm[j] == 0:
                continue
            if abs(float(gram[i0, j]) / (nrm[i0] * nrm[j])) >= 0.9 and g.name not in out:
                out[g.name] = int(j)
        return list(out.values())[:4]

    if sel:
        i0 = sel[0]
        riv = rivals_of(i0)
        if riv:
            thr_c = max(chance(P.resid([cands[i0]], fit_all([cands[i0]])), [i0] + riv),
                        min_explained)
            beats = [(cond(j, i0) - cond(i0, j), j) for j in riv
                     if cond(j, i0) > thr_c and cond(i0, j) <= thr_c]
            if beats:
                new0 = max(beats)[1]
                riv = [j for j in rivals_of(new0)]
                i0 = new0
                sel = [i0]
                if riv:
                    thr_c = max(chance(P.resid([cands[i0]], fit_all([cands[i0]])), [i0] + riv),
                                min_explained)
            f0 = fits[i0]
            f0.separation = [{"label": fits[j].label, "name": fits[j].name,
                              "r": float(gram[i0, j] / (nrm[i0] * nrm[j])),
                              "explains_what_first_leaves": cond(j, i0),
                              "first_explains_what_it_leaves": cond(i0, j),
                              "chance_level": thr_c} for j in riv]
            # the group: rivals neither one separates from the other with this trial
            grp = {s["label"] for s in f0.separation if s["explains_what_first_leaves"] <= thr_c
                   and s["first_explains_what_it_leaves"] <= thr_c}
            # an effect separated from the first leaves the group with all its instances (its
            # best instance was tested); the others of an inseparable effect stay (another
            # segment's mass is as near-collinear as the best one)
            gone = {s["name"] for s in f0.separation if s["label"] not in grp}
            f0.confounded_with = [c for c in f0.confounded_with if c["name"] not in gone]
            have = {c["label"] for c in f0.confounded_with}
            f0.confounded_with += [{"label": fits[j].label, "name": fits[j].name,
                                    "r": float(gram[i0, j] / (nrm[i0] * nrm[j])),
                                    "cv_explained": fits[j].cv_explained}
                                   for j in riv if fits[j].label in grp - have]
            if f0.confounded_with:
                f0.separate_by = "; ".join(dict.fromkeys(
                    SEPARATE_BY.get(frozenset({f0.name, c["name"]}), DEFAULT_SEPARATE)
                    for c in f0.confounded_with if c["name"] != f0.name))
            else:
                f0.separate_by = ""
    E_sel = fits[sel[0]].cv_explained if sel else 0.0
    span = _span_groups(P, cands, fits, sel, sw, nrm)
    while sel and len(sel) < max_combo and (1.0 - E_sel) * gap_rms ** 2 > (1.5 * noise_rms) ** 2:
        # screen every candidate on what the selection leaves (a second effect may explain
        # little of the raw gap but much of the remainder), then score the best few jointly
        scs = [cands[j] for j in sel]
        R = P.resid(scs, fit_all(scs))
        # a selected effect with a free course (``absorbs``: the unmeasured ski) takes up the part
        # of another effect's signature that lies in its span, so what it leaves shows little of
        # that effect: the others are screened fitted jointly with the selection
        joint = any(getattr(c.effect, "absorbs", False) for c in scs)
        screen = []
        for i in range(len(fits)):
            # (a candidate's own flags come from its fit to the raw gap, where a partner of a
            # dominant effect often sits at a bound: it is judged by its flags in the joint fit;
            # a near-collinear partner is screened too: what it explains of the remainder is
            # what separates it from the selection; one that lies in the span of a selected
            # free course is named in its confounded group instead)
            if i in sel or fits[i].name in {fits[j].name for j in sel} \
                    or span.get(i, 0.0) >= 0.9 ** 2:
                continue
            if joint:      # jointly with the selection: what it adds, as a share of what is left
                screen.append(((cv(scs + [cands[i]])[0] - E_sel) / max(1.0 - E_sel, 1e-12), i))
            else:
                screen.append((cv_score(P, [cands[i]], folds, R)[0], i))
        top_s = [(E, i) for E, i in sorted(screen, reverse=True)[:n_screen] if E > 0]
        # a second effect counts only above the chance level of explaining this remainder
        # (phase-randomized surrogates of it, the best of the screened candidates)
        thr_add = max(chance(R, [i for _, i in top_s]), min_explained) if top_s else 1.0
        pool = [i for E, i in top_s if E > thr_add]
        best = None
        worse_now = {w["channel"] for w in _worsened(P, stage, scs, folds, nf)}
        for i in pool:
            E, _, fx = cv([cands[j] for j in sel + [i]])
            if best is None or E > best[0]:
                xs = fit_all([cands[j] for j in sel + [i]])
                lo, hi = cands[i].effect.bounds()
                fl = _flags(case, cands[i].effect, xs[-1],
                            _at_bound(cands[i].effect, xs[-1], lo, hi, np.maximum(hi - lo, 1e-12)))
                if fl:
                    continue
                # an addition that makes another channel worse held out (RMS or signed mean,
                # beyond its noise) than the selection alone does is no part of the remedy
                if {w["channel"] for w in _worsened(P, stage, [cands[j] for j in sel + [i]],
                                                    folds, nf, fx)} - worse_now:
                    continue
                best = (E, i)
        if best is None:
            break
        E, i = best
        xs = fit_all([cands[j] for j in sel + [i]])
        ssx = P.ss(P.resid([cands[j] for j in sel + [i]], xs), fit_fw)
        k = sum(cands[j].effect.n for j in sel + [i])
        prev_k = sum(cands[j].effect.n for j in sel)
        xs_prev = fit_all([cands[j] for j in sel])
        ss_prev = P.ss(P.resid([cands[j] for j in sel], xs_prev), fit_fw)
        # added while it explains min_explained of what the selection leaves and lowers the BIC
        # (relative to what is left: beside a large first effect a second one may be small in
        # % of the gap and still far above the noise)
        if E - E_sel < min_explained * (1.0 - E_sel) or bic(ssx, k) >= bic(ss_prev, prev_k):
            break
        sel.append(i)
        pool.remove(i)
        E_sel = E
    combined = None
    after = None
    if sel:
        sc = [cands[j] for j in sel]
        xs = fit_all(sc)
        after = P.resid(sc, xs)
        for j, x in zip(sel, xs):
            fits[j].x, fits[j].params = x, cands[j].effect.named(x)
            lo, hi = cands[j].effect.bounds()
            fits[j].at_bound = _at_bound(cands[j].effect, x, lo, hi, np.maximum(hi - lo, 1e-12))
            fits[j].flags = _flags(case, cands[j].effect, x, fits[j].at_bound) + [
                fl for fl in fits[j].flags if fl.startswith("explains the gap in only")]
        combined = EffectFit("+".join(fits[j].name for j in sel),
                             "+".join(fits[j].label for j in sel), np.concatenate(xs),
                             {fits[j].label: fits[j].params for j in sel}, cv_explained=E_sel,
                             heldout_explained=E_sel)
    # held-out shrink (test windows when given, else pooled CV)
    for i, f in enumerate(fits):
        f.heldout_shrink = _shrink(P, [cands[i]], [f.x], test, folds, f.cv_explained)
        f.heldout_explained = f.cv_explained
        if test:
            ft = P.frames(test).astype(float)
            f.heldout_explained = 1 - P.ss(P.resid([cands[i]], [f.x]), ft) / max(P.ss(P.Y, ft), 1e-300)
    if combined is not None:
        combined.heldout_shrink = _shrink(P, [cands[j] for j in sel], [fits[j].x for j in sel],
                                          test, folds, E_sel)
        if test:
            ft = P.frames(test).astype(float)
            combined.heldout_explained = 1 - P.ss(after, ft) / max(P.ss(P.Y, ft), 1e-300)
    # bootstrap CIs for the selected effects and the top few
    for i in sorted(set(sel) | set(range(min(ci_top, len(fits))))):
        f = fits[i]
        draws = []
        others = [cands[j] for j in sel if j != i] if i in sel else []
        ox = [fits[j].x for j in sel if j != i] if i in sel else []
        Yb = P.resid(others, ox) if others else P.Y
        for _ in range(n_boot):
            blocks = rng.integers(0, nb, nb)       # frame weight: how often its block is drawn
            cnt = np.where(ids >= 0, np.bincount(blocks, minlength=nb)[np.maximum(ids, 0)],
                           0).astype(float)
            draws.append(fit_set(P, [cands[i]], cnt, Yb, x0s=[f.x])[0])
        f.ci = _ci(cands[i].effect, np.array(draws)) if draws else {}
    if combined is not None:
        combined.worsened = _worsened(P, stage, [cands[j] for j in sel], folds, nf,
                                      cv([cands[j] for j in sel])[2])
    verdict, reason = _verdict(fits, sel, combined, gap_rms, noise_rms, thr)
    if combined is not None and combined.worsened:
        if verdict == "explained":
            verdict = "partly"
        reason += "; worse held out on " + ", ".join(
            f"{w['channel']} (RMS {w['rms_before']:.3g} -> {w['rms_after']:.3g}, mean "
            f"{w['mean_before']:.3g} -> {w['mean_after']:.3g} {w['unit']})" for w in combined.worsened)
    return Attribution(stage.stage, verdict, reason, fits, [fits[j].label for j in sel],
                       combined, null_level, noise_rms, gap_rms, skipped, folds, test, after,
                       [cands[j].effect for j in sel], tuple(kinds or ()), nf)


def _span_groups(P, cands, fits, sel, sw, nrm, r_min: float = 0.9) -> dict:
    """{candidate index: fraction of its signature that the first selected effect takes up}
    when that effect has a free course (``Effect.in_span``: the unmeasured ski). A candidate
    whose fraction is at least r_min² lies in its span: it joins the selected effect's
    confounded group (``confounded_with``, ``in_span``) with the measurement that would
    separate them (the effect's ``separate_by``), and is not added to the selection."""
    if not sel or getattr(cands[sel[0]].effect, "in_span", None) is None:
        return {}
    j = sel[0]
    eff, f = cands[j].effect, fits[j]
    others = [i for i in range(len(fits)) if i != j and fits[i].name != f.name and nrm[i] > 0]
    if not others:
        return {}
    frac = eff.in_span(cands[j].prep, f.x, np.stack([cands[i].delta(fits[i].x) for i in others]),
                       sw * P.scale)
    have = {c["label"] for c in f.confounded_with}
    added = False
    for i, v in sorted(zip(others, frac), key=lambda t: -t[1]):
        if v >= r_min ** 2 and fits[i].label not in have:
            f.confounded_with.append({"label": fits[i].label, "name": fits[i].name,
                                      "r": float(np.sqrt(v)), "cv_explained": fits[i].cv_explained,
                                      "in_span": True})
            added = True
    sep = getattr(eff, "separate_by", "")
    if added and sep and sep not in (f.separate_by or ""):
        f.separate_by = f"{f.separate_by}; {sep}" if f.separate_by else sep
    return {i: float(v) for i, v in zip(others, frac)}


def _flags(case, effect, x, at_bound) -> list[str]:
    """Why a fit is no explanation: parameters at a bound of the search, physics."""
    out = [f"{p} at a bound of the search" for p in at_bound]
    try:
        out += list(effect.implausible(case, np.asarray(x, float)))
    except Exception as e:               # an effect's own check must not stop the diagnosis
        out.append(f"plausibility not checked ({type(e).__name__}: {e})")
    return out


def _worsened(P, stage, cands, folds, nf, fold_xs=None) -> list[dict]:
    """Channels that the candidates make worse held out (pooled over the CV folds) beyond the
    noise: RMS up by more than one noise floor in quadrature (after² > before² + floor²), or
    the signed mean further from zero by more than one floor (normalized units)."""
    C = P.Y.shape[1]
    b, a, mb, ma, n = (np.zeros(C) for _ in range(5))
    for k, (tr, te) in enumerate(folds):
        xs = fold_xs[k] if fold_xs is not None else fit_set(P, cands, P.frames(tr).astype(float))
        wt = P.frames(te).astype(float)[:, None] * P.w
        R = P.resid(cands, xs)
        b += np.sum(wt * P.Y ** 2, 0)
        a += np.sum(wt * R ** 2, 0)
        mb += np.sum(wt * P.Y, 0)
        ma += np.sum(wt * R, 0)
        n += np.sum(wt, 0)
    n = np.maximum(n, 1.0)
    b, a, mb, ma = b / n, a / n, mb / n, ma / n
    nf = np.where(np.isfinite(nf), nf, 0.0)
    out = []
    for c in np.flatnonzero((a > b + nf ** 2) | (np.abs(ma) > np.abs(mb) + nf)):
        out.append({"channel": stage.channels[c], "unit": stage.norm_units[c],
                    "rms_before": float(np.sqrt(b[c])), "rms_after": float(np.sqrt(a[c])),
                    "mean_before": float(mb[c]), "mean_after": float(ma[c])})
    return out


def surrogate(Y, w, rng) -> np.ndarray:
    """Phase-randomized surrogate of the residual (Theiler et al. 1992, Physica D 58:77): the
    same random Fourier phases for every channel, so the power spectra and the cross-spectra
    are kept (coloured noise stays coloured, at every frequency) while any alignment with an
    effect's signature in time is broken. Missing samples stay missing."""
    X = np.where(w > 0, Y, 0.0)
    T = X.shape[0]
    F = np.fft.rfft(X, axis=0)
    ph = np.exp(2j * np.pi * rng.random(F.shape[0]))
    ph[0] = 1.0
    if T % 2 == 0:
        ph[-1] = 1.0
    return np.where(w > 0, np.fft.irfft(F * ph[:, None], n=T, axis=0), 0.0)


def correlation_lag(Y, w) -> int:
    """Frames until the residual's autocorrelation (averaged over channels) first drops below
    zero: blocks of twice that keep the null test's sign flips from whitening coloured noise."""
    X = np.where(w > 0, Y, 0.0)
    X = X - X.mean(axis=0)
    T = X.shape[0]
    var = float(np.sum(X * X))
    if var <= 0:
        return 1
    for k in range(1, T // 4):
        if float(np.sum(X[k:] * X[:-k])) / var <= 0:
            return k
    return T // 4


def _at_bound(effect, x, lo, hi, span):
    out, i = [], 0
    for p in effect.params:
        for k in range(p.size):
            j = i + k
            if effect.grid is not None and p.null == hi[j] and abs(x[j] - hi[j]) <= 1e-6 * span[j]:
                continue             # the grid's top means "no effect", not a bound
            if (x[j] - lo[j]) <= 1e-3 * span[j] and lo[j] != p.null or \
                    (hi[j] - x[j]) <= 1e-3 * span[j] and hi[j] != p.null:
                out.append(p.name if p.size == 1 else f"{p.name}[{k}]")
        i += p.size
    return out


def _ci(effect, draws):
    lo, hi = np.percentile(draws, 2.5, axis=0), np.percentile(draws, 97.5, axis=0)
    a, b = effect.named(lo), effect.named(hi)
    return {k: [a[k], b[k]] for k in a if k in b and isinstance(a[k], (float, list))
            and not isinstance(a[k], str)}


def _shrink(P, cands, xs, test, folds, E_cv=None):
    if not test and E_cv is not None:      # pooled over the same folds: 1 - sqrt(1 - E)
        return float(1 - np.sqrt(max(1.0 - E_cv, 0.0)))
    if test:
        ft = P.frames(test).astype(float)
        b, a = P.ss(P.Y, ft), P.ss(P.resid(cands, xs), ft)
    else:
        b = a = 0.0
        for tr, te in folds:
            fx = fit_set(P, cands, P.frames(tr).astype(float))
            ft = P.frames(te).astype(float)
            b += P.ss(P.Y, ft)
            a += P.ss(P.resid(cands, fx), ft)
    return float(1 - np.sqrt(a / b)) if b > 0 else 0.0


def _top_channels(P, stage, c, x, windows, k=3):
    ft = P.frames(windows).astype(float)[:, None] * P.w
    R = P.resid([c], [x])
    red = np.sum(ft * (P.Y ** 2 - R ** 2), axis=0)
    return [stage.channels[i] for i in np.argsort(-red)[:k] if red[i] > 0]


def _verdict(fits, sel, combined, gap_rms, noise_rms, thr):
    if gap_rms <= 1.5 * noise_rms:
        return "none", (f"the gap (RMS {gap_rms:.3g}) is within 1.5x the noise floor "
                        f"({noise_rms:.3g}): consistent with measurement noise")
    if not sel:
        best = fits[0].cv_explained if fits else 0.0
        return "none", (f"no candidate explains this gap held out (best "
                        f"{100 * max(best, 0):.1f}% vs chance level {100 * thr:.1f}%); "
                        "what is left is unexplained by the registered effects")
    E = combined.heldout_explained
    # the attributable gap: the part above the (white) noise floor
    frac_noise = min((noise_rms / gap_rms) ** 2, 1.0)
    E_attr = E / max(1 - frac_noise, 1e-9)
    if E_attr >= 0.8:
        return "explained", (f"{100 * E:.0f}% of the held-out gap explained by "
                             f"{combined.label} ({100 * min(E_attr, 1):.0f}% of the part above "
                             "the noise floor)")
    return "partly", (f"partly explained: {100 * E:.0f}% by {combined.label}, the rest "
                      "unexplained")
