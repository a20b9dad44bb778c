"""(Helper of bench/gap_bench.py.) Identifiability of a case's withheld effect: how much of the
held-out gap the withheld effect explains when it is *named* (the oracle), against the chance
level of the diagnosis's own null test and against the noise floor - independent of which effect
the diagnosis selects. Bench code: it reads the truth (``truth/effects.toml``); the analysis
code never does.

Per case, on the case the chain builds (:func:`skimsk.gap.cli.trial_case`, what ``skimsk gap
TRIAL_DIR`` diagnoses, before any upstream remedy) and on the diagnosis's windows and folds
(leave-one-window-out over ``case.windows``), with the attribution's own pieces
(:mod:`skimsk.gap.fitting`, :func:`skimsk.gap.attribution.surrogate` and its defaults:
``n_null``, ``null_top``, ``min_explained``, ``seed``):

- named set: per withheld effect, the registered instances whose label the scoring counts as
  naming it (:func:`gap_bench_score.true_key`: any plate_gain / inner_ski_share variant, the
  withheld body / keypoint, ``filter_mismatch[kinematics]``); the best of them by its own
  cross-validated explained gap E; the effects of one stage fitted jointly.
- ``oracle_explained``: the named set's E = 1 - SS_after / SS_before pooled over the held-out
  folds, parameters fitted on the training windows (as :func:`skimsk.gap.fitting.cv_score`).
  ``oracle_explained_true``: 1 - SS_after / SS_before over the fit windows with the effects at
  their true parameters (no fit; NaN where the effect model cannot take the twin's parameters:
  the inner ski's share course).
- ``chance_level``: the diagnosis's null test under the truth hypothesis: 19 phase-randomized
  surrogates of the residual the fitted named set leaves (Theiler et al. 1992), scored by the
  stage's 8 best-ranked candidates and by the named set itself (linearized about their fits, as
  the attribution does); the largest E (``null_level``), and at least ``min_explained``
  (the attribution's threshold ``max(null_level, min_explained)``). ``chance_own``: the named
  set's own largest E on the same surrogates (and at least ``min_explained``): the chance level
  of a test told which effect to look for; ``identifiable_own`` (E > chance_own in every stage
  of a withheld effect) is the weaker claim: the data carry the effect for someone who knows
  what to look for.
- ``snr``: the effect's signature at its true parameters (its change of the stage's residual;
  at the fitted ones where the true ones cannot be taken) over the stage's noise floors: the
  norm over the channels of (RMS over the fit frames / the channel's floor), as the chain's
  noise gate measures a finding (:func:`skimsk.gap.chain.effect_z`); for a pair the smaller of
  the two. Null cases: the stage's gap RMS / its noise RMS.
- ``identifiable`` (the diagnosis's own criterion): every withheld effect is significant as
  the attribution judges a candidate, E > chance_level; for a second effect of the same stage,
  the greedy step's criterion too: it adds at least ``min_explained`` of what the other leaves
  (E_set - E_other >= min_explained (1 - E_other)) and lowers the BIC. ``arm_motion`` is taken
  by the diagnosis from the video at scale 1 (nothing fitted to the forces): its criterion is
  the chain's :func:`skimsk.gap.chain.arm_motion_seen` (its ``snr``: the arm keypoints' varying
  residual over their floor).

Null cases: the same null test under the best candidate's hypothesis (what the diagnosis
does); a null case is "clean" when no candidate whose selection would be a false alarm (on
another body than the model: no body-model finding, as the scoring counts it) explains more
than that chance level in any stage: then the data carry no registered effect, and a false
alarm is the diagnosis's. ``oracle_explained`` / ``chance_level`` / ``snr`` of a null row: that
best candidate's E, the chance level, the stage's gap RMS / noise RMS.
"""
from __future__ import annotations

import inspect

import numpy as np

from gap_bench_score import key, true_key

KINEMATIC_FOUND = ("keypoint_offset", "arm_motion")   # what the chain finds at its kinematic stage
SNR_BINS = ((0.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, np.inf))


def _stage_name(effect_name: str) -> str:
    from skimsk.gap.effects import REGISTRY
    return REGISTRY[effect_name].stage


def _attr_defaults() -> dict:
    from skimsk.gap.attribution import attribute
    sig = inspect.signature(attribute)
    return {k: sig.parameters[k].default for k in ("n_null", "null_top", "min_explained", "seed")}


def true_x(inst, name, truth, case):
    """The instance's parameter vector at the twin's true values (truth/effects.toml), or None
    where the effect model cannot take them (another parametrization, another plate group)."""
    from skimsk.gap.effect_base import _measured
    t = truth.get(name, {})
    if name == "air_drag":
        # the twin's drag force at the case's air density
        cda = float(t["cda_m2"]) * float(t.get("rho_kgpm3", case.air_density_kgpm3)) \
            / case.air_density_kgpm3
        return np.array([cda, 0.0, 0.0] if inst.fit_wind else [cda])
    if name == "lift":
        return np.array([float(t["cla_m2"])])
    if name == "segment_inertia":
        return np.array([float(t["dmass_kg"])] + ([0.0, 0.0, 0.0] if inst.com else []))
    if name == "gravity_tilt":
        return np.asarray(t["tilt_rad"], float)
    if name == "time_offset":
        return np.array([float(t["dt_s"])])
    if name in ("plate_gain", "plate_offset"):
        if len(inst.which) != len(_measured(case)):       # the twin's error is on every plate
            return None
        if name == "plate_offset":
            return np.asarray(t["offset_N"], float)
        g = np.asarray(t["gain"], float)[:3]
        if inst.scale_only:
            return g[:1] if np.allclose(g, g[0]) else None
        return g
    if name == "filter_mismatch":
        return np.array([float(t["cutoff_hz"])]) if inst.side == "kinematics" else None
    if name == "keypoint_offset":
        return np.asarray(t["offset_m"], float)
    if name == "arm_motion":
        return np.array([1.0])          # the filmed arms' motion is all arm motion
    return None


def _effect_objects(name):
    from skimsk.gap.effects import make_effects
    if name == "arm_motion":            # named: whatever the video shows of the arms
        from skimsk.gap.effects_body import ArmMotionEffect
        return [ArmMotionEffect(seen_factor=0.0)]
    return make_effects([name])


class _Stage:
    """One stage's problem as :func:`skimsk.gap.attribution.attribute` sets it up."""

    def __init__(self, case, stage, effects, kw):
        from skimsk.gap.attribution import make_folds, prepare
        from skimsk.gap.fitting import Problem, fit_set, noise_floor
        self.case, self.stage, self.kw = case, stage, kw
        self.folds, fit_names = make_folds(case.windows)
        P = Problem(stage, case.frame_window())
        names = [w[0] for w in case.windows]
        P.win = np.array([names[i] if i >= 0 else "" for i in P.win], dtype=object)
        self.P = P
        self.fw = P.frames(fit_names).astype(float)
        nf = (noise_floor(stage.values, stage.valid) if stage.noise_floor_si is None
              else stage.noise_floor_si) * stage.scale
        self.n_obs = float(np.sum(self.fw[:, None] * P.w))
        self.ss0 = P.ss(P.Y, self.fw)
        self.gap_rms = float(np.sqrt(self.ss0 / max(self.n_obs, 1)))
        self.nf = np.where(np.isfinite(nf), nf, 0.0)
        self.noise_rms = float(np.sqrt(np.sum(self.fw[:, None] * P.w * self.nf ** 2)
                                       / max(self.n_obs, 1)))
        self._fit_set = fit_set
        cands, self.skipped = prepare(case, effects, stage.stage)
        self.ranked = sorted(((self.cv([c])[0], c) for c in cands), key=lambda p: -p[0])

    def cv(self, cs, Y=None):
        from skimsk.gap.fitting import cv_score
        return cv_score(self.P, cs, self.folds, Y)

    def fit(self, cs):
        return self._fit_set(self.P, cs, self.fw)

    def bic(self, cs, xs):
        ss = self.P.ss(self.P.resid(cs, xs), self.fw)
        k = sum(c.effect.n for c in cs)
        return self.n_obs * np.log(max(ss, 1e-300) / self.n_obs) + k * np.log(self.n_obs)

    def rms_over_floor(self, delta) -> float:
        """Signature-to-noise ratio of a normalized residual change: the norm over the channels
        of (its RMS over the fit frames / that channel's noise floor), as the chain's noise gate
        measures an effect (:func:`skimsk.gap.chain.effect_z`): a keypoint's offset is not
        diluted by the 90 channels it leaves alone."""
        w = self.fw[:, None] * self.P.w
        n = np.maximum(w.sum(0), 1.0)
        rms = np.sqrt(np.sum(w * delta ** 2, 0) / n)
        f = np.where(self.nf > 0, self.nf, np.inf)
        return float(np.sqrt(np.sum((rms / f) ** 2)))

    def chance(self, named, xs, own: bool = False):
        """The null test under the hypothesis ``named`` (fitted at ``xs``): the largest held-out
        E of the stage's top candidates and of the named set on phase-randomized surrogates of
        the residual the named set leaves (the attribution's surrogates and linearization).
        ``own``: also (second value) the named set's own largest E on them (no look-elsewhere:
        the chance level of a test told which effect to look for)."""
        from skimsk.gap.attribution import surrogate
        from skimsk.gap.fitting import Linearized, cv_scores_linear, fits_linear
        P, kw = self.P, self.kw
        rng = np.random.default_rng(kw["seed"])
        Yn = P.resid(named, xs) if named else P.Y
        surr = [surrogate(Yn, P.w, rng) for _ in range(kw["n_null"])]
        if not surr:
            return (0.0, float("nan")) if own else 0.0
        lin = lambda c, x: c if c.effect.grid is not None else Linearized(c, x)  # noqa: E731
        top = []
        for _, c in self.ranked[:kw["null_top"]]:
            top.append(lin(c, self.fit([c])[0]))
        Ys = np.stack(surr)
        best = [np.max(cv_scores_linear(P, c, self.folds, Ys)) if fits_linear(c)
                else max(self.cv([c], Y)[0] for Y in surr) for c in top]
        if named:
            ln = [lin(c, x) for c, x in zip(named, xs)]
            if len(ln) == 1 and fits_linear(ln[0]):
                best.append(float(np.max(cv_scores_linear(P, ln[0], self.folds, Ys))))
            else:
                best.append(max(self.cv(ln, Y)[0] for Y in surr))
        level = float(max(best))
        if own:
            return level, (float(best[-1]) if named else float("nan"))
        return level


def _named_candidates(case, name, truth, stage_name):
    """(Candidates naming the withheld effect ``name``, notes)."""
    from skimsk.gap.effect_base import NotApplicable
    from skimsk.gap.fitting import Candidate
    tk = true_key(name, truth)
    out, notes = [], []
    for eff in _effect_objects(name):
        try:
            insts = eff.instances(case)
        except NotApplicable as e:
            notes.append(str(e))
            continue
        for inst in insts:
            if inst.stage != stage_name or key(inst.label) != tk:
                continue
            try:
                out.append(Candidate(inst, inst.prepare(case)))
            except NotApplicable as e:
                notes.append(str(e))
    return out, notes


def oracle(case, kind: str, true_names, truth: dict, effects=None, other_body: bool = False,
           only_stages=None, nuisance: bool = False, **attr_kw) -> dict:
    """The identifiability figures of one case (module doc). ``case``: the GapCase the chain
    built; ``kind``: truth/case.toml kind; ``true_names``: the withheld registered effects;
    ``truth``: truth/effects.toml; ``effects``: the registry's effects (default all) for the
    null test's look-elsewhere candidates; ``other_body``: the skier is another body than the
    model (a null case's body-model findings are then no false alarm); ``only_stages``: judge
    a null case on these stages only; ``nuisance``: the dynamic stage's named set also holds
    the best body-kind candidate (a stand-in for another body's mismatch; each withheld effect
    is then judged by what it adds to it); ``attr_kw`` overrides the attribution's defaults."""
    import warnings
    from skimsk.gap.effects import make_effects
    from gap_bench_family import BODY_FINDINGS
    kw = {**_attr_defaults(), **attr_kw}
    if effects is None or all(isinstance(e, str) for e in effects):
        effects = make_effects(effects)
    out = dict(oracle_explained=float("nan"), oracle_explained_true=float("nan"),
               chance_level=float("nan"), snr=float("nan"), identifiable=None, oracle={})
    cache = {}

    def stage(name):
        if name not in cache:
            cache[name] = _Stage(case, stages[name], effects, kw)
        return cache[name]

    def alarm(c, sn):          # would selecting it be a false alarm on this null case?
        return not (other_body and (sn != "dynamic" or c.effect.name in BODY_FINDINGS
                                    or getattr(c.effect, "kind", "load") == "body"))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stages = {st.stage: st for st in case.stages()}
        if kind == "null" or not true_names:
            per = {}
            for sn in stages:
                if only_stages is not None and sn not in only_stages:
                    continue
                S = stage(sn)
                E, c = S.ranked[0] if S.ranked else (0.0, None)
                # the chance level as the diagnosis draws it (under its best candidate)
                ch = max(S.chance([c], S.fit([c])) if c is not None and E > 0
                         else S.chance([], []), kw["min_explained"])
                Ea, ca = next(((e, k) for e, k in S.ranked if alarm(k, sn)), (0.0, None))
                per[sn] = dict(best=None if ca is None else ca.label, best_explained=float(Ea),
                               chance_level=ch, gap_over_noise=S.gap_rms / max(S.noise_rms,
                                                                              1e-300),
                               significant=bool(Ea > ch))
            out["oracle"] = per
            out["null_clean"] = not any(p["significant"] for p in per.values())
            if per:
                worst = max(per.values(), key=lambda p: p["best_explained"] - p["chance_level"])
                out.update(oracle_explained=worst["best_explained"],
                           chance_level=worst["chance_level"], snr=worst["gap_over_noise"])
            return out
        by_stage = {}
        for n in true_names:
            sn = _stage_name(n)
            by_stage.setdefault(sn, []).append(n)
        ident, snrs, first, own_ok = [], [], None, []
        for sn, names in by_stage.items():
            if sn not in stages:
                for n in names:
                    out["oracle"][n] = dict(stage=sn, identifiable=False,
                                            note=f"the case has no {sn} stage")
                ident.append(False)
                continue
            S = stage(sn)
            chosen = {}
            for n in names:
                cands, notes = _named_candidates(case, n, truth, sn)
                if not cands:
                    out["oracle"][n] = dict(stage=sn, identifiable=False,
                                            note="; ".join(notes) or "no candidate names it")
                    continue
                scored = sorted(((S.cv([c])[0], c) for c in cands), key=lambda p: -p[0])
                chosen[n] = scored[0]
            if len(chosen) < len(names):
                ident.append(False)
            if not chosen:
                continue
            named = [c for _, c in chosen.values()]
            if nuisance and sn == "dynamic":
                # the body-model stand-in the diagnosis may fit beside a load-side effect on
                # another body: the best body-kind candidate of the stage (not the truth's)
                nu = next((k for e, k in S.ranked if e > 0 and k.effect.name not in names
                           and getattr(k.effect, "kind", "load") == "body"), None)
                if nu is not None:
                    named = named + [nu]
                    out["nuisance"] = nu.label
            E_set = S.cv(named)[0]
            xs = S.fit(named)
            null_level, own_level = S.chance(named, xs, own=True)
            ch = max(null_level, kw["min_explained"])
            ch_own = max(own_level, kw["min_explained"])
            own_ok.append(bool(E_set > ch_own) and len(chosen) == len(names))
            xt = [true_x(c.effect, n, truth, case) for n, (_, c) in chosen.items()]
            E_true = float("nan")
            if all(x is not None for x in xt):
                R = S.P.resid(named[:len(xt)], xt)
                E_true = 1.0 - S.P.ss(R, S.fw) / max(S.ss0, 1e-300)
            bic_set = S.bic(named, xs)
            for i, (n, (E1, c)) in enumerate(chosen.items()):
                d0 = c.delta(c.effect.null())
                at = "true" if xt[i] is not None else "fit"
                x_sig = xt[i] if xt[i] is not None else xs[i]
                snr = S.rms_over_floor(S.P.scale * (c.delta(x_sig) - d0))
                snrs.append(snr)
                ok = bool(E_set > ch)
                added = None
                if len(named) > 1:                  # the greedy step's criterion
                    others = [o for o in named if o is not c]
                    E_o = S.cv(others)[0]
                    added = float(E_set - E_o)
                    ok = bool(ok and added >= kw["min_explained"] * (1 - E_o)
                              and bic_set < S.bic(others, S.fit(others)))
                if n == "arm_motion" and "kinematic" in stages:
                    # the diagnosis takes the arms' motion from the video (scale 1, nothing
                    # fitted to the forces): its criterion is that the video shows it
                    from skimsk.gap.chain import arm_motion_seen
                    seen, z_arm, _ = arm_motion_seen(case, stages["kinematic"])
                    ok, snr, at = bool(seen), float(z_arm), "video"
                    snrs[-1] = snr
                ident.append(ok)
                out["oracle"][n] = dict(stage=sn, label=c.label, explained_alone=float(E1),
                                        explained_added=added, snr=float(snr), snr_at=at,
                                        identifiable=ok)
            if first is None:
                first = sn
                out.update(oracle_explained=float(E_set), oracle_explained_true=E_true,
                           chance_level=ch, null_level=null_level, chance_own=ch_own,
                           gap_over_noise=S.gap_rms / max(S.noise_rms, 1e-300),
                           noise_fraction=min((S.noise_rms / max(S.gap_rms, 1e-300)) ** 2, 1.0))
            out["oracle"][f"stage:{sn}"] = dict(explained=float(E_set), explained_true=E_true,
                                                chance_level=ch, chance_own=ch_own,
                                                labels=[c.label for c in named])
        out["snr"] = float(min(snrs)) if snrs else float("nan")
        out["identifiable"] = bool(ident) and all(ident)
        out["identifiable_own"] = bool(own_ok) and all(own_ok) and len(own_ok) == len(by_stage)
    return out


# ------------------------------------------------------------------------------ summaries
def snr_bin(s) -> str:
    if s is None or not np.isfinite(s):
        return "n/a"
    for lo, hi in SNR_BINS:
        if lo <= s < hi:
            if lo == 0:
                return f"<{hi:g}"
            return f">{lo:g}" if not np.isfinite(hi) else f"{lo:g}-{hi:g}"
    return "n/a"


def summary_fields(rows) -> dict:
    """The two figures added to the family's JSON line: top-1 over the single / pair cases the
    data can carry (identifiable) and how many they are (None without the oracle)."""
    sc = [r for r in rows if r["kind"] in ("single", "pair") and r.get("identifiable") is not None]
    idf = [r for r in sc if r["identifiable"]]
    return {"top1_identifiable": round(float(np.mean([r["correct"] for r in idf])), 4)
            if idf else None, "n_identifiable": len(idf) if sc else None}


def oracle_table(rows, family: str) -> str:
    """Per effect: cases, identifiable, top-1 overall / on identifiable ones; top-1 by SNR bin;
    null cases: clean (no candidate above chance) and their false alarms."""
    sc = [r for r in rows if r["kind"] in ("single", "pair", "sub")]
    if not any(r.get("identifiable") is not None for r in sc + [r for r in rows
                                                                 if r["kind"] == "null"]):
        return f"family {family}: no oracle figures"
    lines = [f"family {family}: identifiability (named truth vs the null test's chance level)",
             f"{'effect':<24}{'cases':>6}{'eff id':>7}{'case id':>8}{'top1':>7}{'top1|id':>9}"
             f"{'top1|not':>10}{'med E':>8}{'med chance':>12}{'med snr':>9}{'own':>5}"]
    groups = {}
    for r in sc:
        for n in r["true"]:
            groups.setdefault(n, []).append(r)
    for n in sorted(groups):
        lg = [r for r in groups[n] if r["kind"] in ("single", "pair")]
        idf = [r for r in lg if r.get("identifiable")]
        nid = [r for r in lg if r.get("identifiable") is False]
        f = lambda v: f"{np.mean([r['correct'] for r in v]):.2f}" if v else "-"  # noqa: E731
        per = [r.get("oracle", {}).get(n, {}) for r in lg]
        eff_id = sum(bool(p.get("identifiable")) for p in per)
        snr = [p.get("snr") for p in per if p.get("snr") is not None]
        med = lambda v: f"{np.median(v):.2f}" if v else "-"  # noqa: E731
        # the named set's E and chance level in this effect's own stage
        st = [r.get("oracle", {}).get(f"stage:{p.get('stage')}", {}) for r, p in zip(lg, per)]
        E = [s["explained"] for s in st if s.get("explained") is not None]
        C = [s["chance_level"] for s in st if s.get("chance_level") is not None]
        sub = sum(r["kind"] == "sub" for r in groups[n])
        own = sum(bool(r.get("identifiable_own")) for r in lg)
        lines.append(f"{n + (f' (+{sub} sub)' if sub else ''):<24}{len(lg):>6}{eff_id:>7}"
                     f"{len(idf):>8}{f(lg):>7}{f(idf):>9}{f(nid):>10}{med(E):>8}{med(C):>12}"
                     f"{med(snr):>9}{own:>5}")
    lg = [r for r in sc if r["kind"] in ("single", "pair")]
    idf = [r for r in lg if r.get("identifiable")]
    nid = [r for r in lg if r.get("identifiable") is False]
    lines.append(f"{'all single+pair':<24}{len(lg):>6}{'':>7}{len(idf):>8}"
                 f"{np.mean([r['correct'] for r in lg]) if lg else float('nan'):>7.2f}"
                 f"{np.mean([r['correct'] for r in idf]) if idf else float('nan'):>9.2f}"
                 f"{np.mean([r['correct'] for r in nid]) if nid else float('nan'):>10.2f}"
                 f"{' ' * 29}{sum(bool(r.get('identifiable_own')) for r in lg):>5}")
    lines.append("(eff id: this effect identifiable - E > the null test's chance level, the "
                 "diagnosis's criterion; case id: every withheld effect of the case is, top1|id "
                 "over those; own: cases whose named set beats its own chance level, no "
                 "look-elsewhere - the weaker claim)")
    up = [r for r in lg if r.get("identifiable_upstream") is not None]
    if up:
        ui = [r for r in up if r["identifiable_upstream"]]
        lines.append(f"after the diagnosis's upstream remedies (depends on its upstream "
                     f"selections): identifiable {len(ui)}/{len(up)}, top1|id "
                     + (f"{np.mean([r['correct'] for r in ui]):.2f}" if ui else "-"))
        for n in sorted(groups):
            g = [r for r in groups[n] if r in up]
            gi = [r for r in g if r["identifiable_upstream"]]
            if g:
                lines.append(f"  {n:<22} identifiable {len(gi)}/{len(g)}  top1|id "
                             + (f"{np.mean([r['correct'] for r in gi]):.2f}" if gi else "-"))
    nz = [r for r in lg if r.get("identifiable_nuisance") is not None]
    if nz:
        zi = [r for r in nz if r["identifiable_nuisance"]]
        lines.append(f"another body, the best body-kind candidate named beside the truth: "
                     f"identifiable {len(zi)}/{len(nz)} (raw "
                     f"{sum(bool(r['identifiable']) for r in nz)}/{len(nz)}), top1|id " + (f"{np.mean([r['correct'] for r in zi]):.2f}"
                                                if zi else "-"))
    subs = [r for r in sc if r["kind"] == "sub"]
    if subs:
        lines.append(f"sub-noise cases: {sum(bool(r.get('identifiable')) for r in subs)}/"
                     f"{len(subs)} identifiable")
    lines.append("top1 by SNR bin (single+pair; snr = the weakest withheld effect's signature "
                 "over the stage's noise floors):")
    for lab in [snr_bin(lo + 1e-9) for lo, _ in SNR_BINS] + ["n/a"]:
        b = [r for r in lg if snr_bin(r.get("snr")) == lab]
        if b:
            bi = [r for r in b if r.get("identifiable")]
            t1 = np.mean([r["correct"] for r in b])
            lines.append(f"  snr {lab:<6} n {len(b):>3}  top1 {t1:.2f}  identifiable "
                         f"{len(bi):>3}  top1|id "
                         + (f"{np.mean([r['correct'] for r in bi]):.2f}" if bi else "-"))
    nulls = [r for r in rows if r["kind"] == "null" and r.get("null_clean") is not None]
    if nulls:
        cl = [r for r in nulls if r["null_clean"]]
        dirty = [r for r in nulls if not r["null_clean"]]
        fa = lambda v: f"{np.mean([not r['correct'] for r in v]):.2f}" if v else "-"  # noqa: E731
        lines.append(f"null cases: {len(nulls)}; clean (no candidate above chance) {len(cl)}, "
                     f"false alarm {fa(cl)}; not clean {len(dirty)}, false alarm {fa(dirty)}")
        nu = [r for r in nulls if r.get("null_clean_upstream") is not None]
        if nu:
            cu = [r for r in nu if r["null_clean_upstream"]]
            lines.append(f"  after the upstream remedies: clean {len(cu)}/{len(nu)}, false alarm "
                         f"on them {fa(cu)}")
        for lab in [snr_bin(lo + 1e-9) for lo, _ in SNR_BINS]:
            b = [r for r in nulls if snr_bin(r.get("snr")) == lab]
            if b:
                lines.append(f"  null gap/noise {lab:<6} n {len(b):>3}  false alarm {fa(b)}  "
                             f"clean {sum(r['null_clean'] for r in b)}")
    return "\n".join(lines)


def upstream_cases(case, rep):
    """(case after the diagnosis's kinematic remedy, case after its kinematic and body remedies)
    as :func:`skimsk.gap.report.diagnose` built them for its next stages (the chain's links
    that carry a ``remedy``)."""
    from skimsk.gap.chain import body_remedy, kinematic_remedy
    links = {l["stage"]: l for l in rep.chain}
    kin = case
    if "remedy" in links.get("kinematic", {}):
        kin = kinematic_remedy(case, rep.attributions["kinematic"])
    body = kin
    if "remedy" in links.get("body", {}):
        body = body_remedy(kin, rep.attributions["body"]) or kin
    return kin, body


def oracle_upstream(case, kind, true_names, truth, other_body, raw, effects=None) -> dict:
    """The oracle's dynamic stage after the remedies the diagnosis applied upstream of it (its
    kinematic findings, e.g. the arms' posture or motion from the video; its body findings,
    for load-side effects): what the data carry once the diagnosis's upstream stages did their
    part. This one depends on the upstream selections; :func:`oracle` (``raw``) does not. The
    kinematic stage's findings (:data:`KINEMATIC_FOUND`) keep their raw figures. Keys
    ``*_upstream``."""
    from skimsk.gap.report import diagnose
    rep = diagnose(case, effects)
    kin, body = upstream_cases(case, rep)
    notes = [l["remedy"] for l in rep.chain if "remedy" in l]
    out = {"upstream_remedies": notes}
    if kind == "null" or not true_names:
        o = oracle(body, "null", [], truth, effects, other_body=other_body,
                   only_stages=("dynamic",))
        kin_ok = not (raw.get("oracle", {}).get("kinematic", {}).get("significant", False))
        out.update(null_clean_upstream=bool(o.get("null_clean")) and kin_ok,
                   oracle_explained_upstream=o["oracle_explained"],
                   chance_level_upstream=o["chance_level"])
        return out
    # the kinematic stage's own findings (a keypoint's offset, the arms' motion from the video)
    # are removed by its remedy: their figures are the raw ones
    dyn = [n for n in true_names if _stage_name(n) == "dynamic" and n not in KINEMATIC_FOUND]
    if not dyn:
        out.update(identifiable_upstream=raw["identifiable"],
                   oracle_explained_upstream=raw["oracle_explained"],
                   chance_level_upstream=raw["chance_level"])
        return out
    from skimsk.gap.effects import REGISTRY
    body_kind = any(getattr(REGISTRY[n], "kind", "load") == "body" for n in dyn)
    o = oracle(kin if body_kind else body, kind, dyn, truth, effects, other_body=other_body)
    ok = [bool(o["identifiable"])] + [bool(raw["oracle"].get(n, {}).get("identifiable"))
                                      for n in true_names if n not in dyn]
    out.update(identifiable_upstream=all(ok), oracle_explained_upstream=o["oracle_explained"],
               chance_level_upstream=o["chance_level"],
               oracle_upstream={n: o["oracle"].get(n) for n in dyn})
    return out


def case_oracle(trial_dir, work_dir, effects=None, upstream: bool = False,
                nuisance: bool = False) -> dict:
    """The oracle of a stored trial folder: its case built as ``skimsk gap TRIAL_DIR`` builds
    it (:func:`skimsk.gap.cli.trial_case`; the twin is not re-run), then :func:`oracle` with the
    folder's truth; with ``upstream`` also :func:`oracle_upstream` (one more diagnosis)."""
    import contextlib
    import io
    import warnings
    from skimsk.gap.cli import trial_case
    from skimsk.trial import read_trial
    from skimsk.twin.truth import truth_toml
    tc, te = truth_toml(trial_dir, "case"), truth_toml(trial_dir, "effects")
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        case, _ = trial_case(read_trial(trial_dir), work_dir)
    if tc["kind"] == "unregistered":
        return dict(oracle_explained=float("nan"), oracle_explained_true=float("nan"),
                    chance_level=float("nan"), snr=float("nan"), identifiable=None, oracle={})
    other = bool(tc.get("other_body"))
    out = oracle(case, tc["kind"], list(tc.get("true", [])), te, effects, other_body=other)
    if nuisance and other and tc["kind"] != "null":
        o = oracle(case, tc["kind"], list(tc.get("true", [])), te, effects, other_body=other,
                   nuisance=True)
        out.update(identifiable_nuisance=o["identifiable"], nuisance=o.get("nuisance"),
                   oracle_explained_nuisance=o["oracle_explained"],
                   chance_level_nuisance=o["chance_level"], oracle_nuisance=o["oracle"])
    if upstream:
        with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")
            try:
                out.update(oracle_upstream(case, tc["kind"], list(tc.get("true", [])), te,
                                           other, out, effects))
            except Exception as e:     # the raw figures stand; the upstream ones are unknown
                out["upstream_error"] = f"{type(e).__name__}: {e}"
    return out


def main(argv=None) -> int:
    """Oracle of stored cases: ``python bench/gap_bench_oracle.py CASES --family dev
    [--rows ROWS.json] [--match S ...] [--out OUT.json]``; CASES/<family>/<case> are trial
    folders with truth/ (as ``gap_bench.py --work-dir CASES --reuse`` keeps them); ``--rows``:
    the bench rows to merge (by case name; their ``correct`` gives the top-1 figures)."""
    import argparse
    import json
    import tempfile
    import time
    from pathlib import Path
    from gap_bench_score import summarize
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("cases", nargs="?", default=None)
    ap.add_argument("--family", choices=("dev", "test"), required=True)
    ap.add_argument("--rows", default=None)
    ap.add_argument("--match", nargs="*", default=[])
    ap.add_argument("--out", default=None, help="write the merged rows here (json)")
    ap.add_argument("--nuisance", action="store_true",
                    help="on another body than the model: also the oracle with the best "
                         "body-kind candidate named beside the truth")
    ap.add_argument("--upstream", action="store_true",
                    help="also the oracle after the diagnosis's upstream remedies (one more "
                         "diagnosis per case)")
    ap.add_argument("--from", dest="from_json", default=None,
                    help="print the tables of rows written before with --out (no case is run)")
    a = ap.parse_args(argv)
    if a.from_json:
        rows = json.loads(Path(a.from_json).read_text())
        rows = [r for r in rows if r.get("family", a.family) == a.family
                and (not a.match or any(m in r["name"] for m in a.match))]
        for r in rows:
            for k in ("identifiable", "identifiable_upstream", "null_clean",
                      "null_clean_upstream"):
                if isinstance(r.get(k), str):          # json default=str of numpy bools
                    r[k] = r[k] == "True"
        print(oracle_table(rows, a.family))
        s, _ = summarize(rows, a.family)
        print(json.dumps(s))
        return 0
    if a.cases is None:
        ap.error("CASES is needed unless --from is given")
    root = Path(a.cases) / a.family
    dirs = sorted(p for p in root.iterdir() if (p / "trial.toml").is_file()
                  and (not a.match or any(m in p.name for m in a.match)))
    old = {}
    if a.rows:
        old = {r["name"]: r for r in json.loads(Path(a.rows).read_text())}
    rows = []
    with tempfile.TemporaryDirectory(prefix="gap_oracle_") as tmp:
        for d in dirs:
            t0 = time.process_time()
            from skimsk.twin.truth import truth_toml
            tc = truth_toml(d, "case")
            r = dict(old.get(d.name) or dict(name=d.name, kind=tc["kind"],
                                             true=list(tc.get("true", [])), correct=False,
                                             other_body=bool(tc.get("other_body"))))
            try:
                r.update(case_oracle(d, Path(tmp) / d.name, upstream=a.upstream,
                                     nuisance=a.nuisance))
            except Exception as e:          # reported, and the case counts as unknown
                r.update(identifiable=None, oracle_error=f"{type(e).__name__}: {e}")
            r["oracle_cpu_s"] = round(time.process_time() - t0, 1)
            rows.append(r)
            if a.out:                      # after every case: a long run keeps what it did
                Path(a.out).write_text(json.dumps(rows, indent=1, default=str))
            o = "-" if r.get("identifiable") is None else ("ID " if r["identifiable"] else "not")
            if r["kind"] == "null":
                o = "clean" if r.get("null_clean") else "dirty"
            if "identifiable_nuisance" in r:
                o += "/" + ("N" if r["identifiable_nuisance"] else "-")
            if "identifiable_upstream" in r or "null_clean_upstream" in r:
                u = r.get("identifiable_upstream", r.get("null_clean_upstream"))
                o += "/" + ("y" if u else "n")
            print(f"{d.name[:50]:<51}{o:<8} E {r.get('oracle_explained', np.nan):6.3f} "
                  f"(true {r.get('oracle_explained_true', np.nan):6.3f}) chance "
                  f"{r.get('chance_level', np.nan):6.3f} snr {r.get('snr', np.nan):7.2f} "
                  f"s4 {'ok' if r.get('correct') else 'BAD'} cpu {r['oracle_cpu_s']}s"
                  + (f" {r['oracle_error']}" if r.get("oracle_error") else ""), flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(rows, indent=1, default=str))
    print(oracle_table(rows, a.family))
    if a.rows and not a.match:
        s, _ = summarize(rows, a.family)
        print(json.dumps(s))
    else:
        print(json.dumps({"bench": "gap_bench_oracle", "family": a.family, "cases": len(rows),
                          **summary_fields(rows)}))
    return 0


if __name__ == "__main__":
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    raise SystemExit(main())
