"""``skimsk gap TARGET [--setup gap.toml]``: diagnose the sim-to-real gap of a trial.

TARGET is a gap setup (.toml) or a trial folder (``trial.toml``; then ``--setup``, or
``TARGET/gap.toml``, gives the model and the processed motion). A trial's plates measure the
wrench the ski applies to the binding (shared conventions: snow + the ski's weight - its
inertial wrench), so with plates the case's model is the model without the plated skis'
inertia (:func:`skimsk.dynamics.snow_loads.id_model_for_plates`); an unplated ski keeps its inertia.
Setup keys (units in names; paths relative to the setup file)::

    model = "subject.osim"             # .osim (imported into output_dir/model) or a model folder
    ground_up = "y"                    # world up axis of the model ("y" lab, "z" ski trial)
    coordinates_file = "ik.mot"        # kinematics (.mot/.sto, degrees as OpenSim writes them)
    external_loads_file = "grf.xml"    # OpenSim ExternalLoads (optional: none = kinematic stage)
    grf_file = "grf.mot"               # optional, overrides the xml's <datafile>
    # or external_loads_file = "trial.c3d" with c3d_plates = ["calcn_r", "calcn_l"] (body of
    # plate 1, 2, ...), c3d_up = "z", c3d_min_force_N = 10.0 (skimsk.dynamics.loads.loads_from_setup)
    markers_file = "markers.trc"       # optional: the kinematic stage (marker residuals; or .c3d)
    lowpass_cutoff_hz = 15.0           # coordinate low-pass (Hz); negative: none
    processing = "opensim"             # "opensim" | "butterworth" | "spline"
    filter_external_loads = false
    time_range = [0.549, 2.402]        # s, frames diagnosed
    height_m = 1.80                    # optional (moment normalization), else from the model
    air_density_kgpm3 = 1.2
    windows = [["cycle1", 0.549, 1.143], ["cycle2", 1.143, 1.777]]   # or n_windows = 4
    train = ["cycle1", "cycle2"]       # optional: fit windows (blocked CV among them)
    test = ["cycle3"]                  # optional: reported held-out windows
    effects = ["segment_inertia", "time_offset", "filter_mismatch"]  # default: all registered
    output_dir = "gap_out"
    [effect_options.segment_inertia]   # keyword arguments of an effect
    min_mass_frac = 0.03               # bodies lighter than this share of the total are no candidates
    com = true                         # also a COM offset (default: the mass added at the COM)
    [attribution]                      # n_boot, n_null, max_combo, min_explained, block_s, seed
    consistent_kinematics = false      # true: also offer dynamically consistent kinematics as a
                                       # remedy (skimsk.gap.consistent_remedy; ~0.25 s CPU/frame
                                       # on a 37-dof lab model); or a table of tracking weights
                                       # (skimsk.tracking.consistent.TrackingSettings keys)
"""
from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import load_setup
from ..errors import InputError
from ..model.from_setup import model_from_setup
from ..video.smooth import resample_linear as _markers_at
from .case import GapCase, equal_windows

ATTR_KEYS = ("n_boot", "n_null", "max_combo", "min_explained", "block_s", "seed", "null_top")


def _plate_load(model, p):
    """A trial's ForcePlate as a PlateForce on the model's ski body: plate pose = binding toe
    piece (frame ``binding_<s>``) + ``offset_from_binding_m`` in ski axes, plate axes
    ``rotation_ski_plate`` (conventions.md); a known time offset is removed."""
    import pinocchio as pin
    from ..dynamics.loads import PlateForce
    s = p.ski[0]
    pm = model.pin_model
    ski, bind = f"ski_{s}", f"binding_{s}"
    for fr in (ski, bind):
        if not pm.existFrame(fr):
            raise InputError(f"gap: the trial's plate {p.name!r} is on the {p.ski} ski but the "
                             f"model has no frame {fr!r} to carry it")
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, pin.neutral(pm))
    X = data.oMf[pm.getFrameId(ski)].actInv(data.oMf[pm.getFrameId(bind)])   # binding in ski
    placement = pin.SE3(np.asarray(p.rotation_ski_plate, float),
                        X.translation + X.rotation @ np.asarray(p.offset_from_binding_m, float))
    return PlateForce(ski, placement, np.asarray(p.time_s) - p.time_offset_s,
                      p.wrench[:, :3], p.wrench[:, 3:], name=p.name)


def case_from_setup(cfg: dict, out_dir: Path, *, trial=None) -> GapCase:
    """A GapCase from a loaded setup dict (and optionally a Trial for windows/plates)."""
    from ..io import motion_from_table, read_sto
    from ..dynamics.kinfilter import motion_grid, process_coordinates
    from ..dynamics.loads import loads_from_setup
    for key in ("model", "coordinates_file"):
        if key not in cfg:
            raise InputError(f"gap setup {cfg.get('_setup_path', '')}: missing '{key}'")
    model = model_from_setup(cfg, out_dir)
    motion = motion_from_table(read_sto(cfg["coordinates_file"]))
    from ..dynamics.id import select_coordinates
    q_all, _, _ = select_coordinates(motion, model.coordinates)
    cutoff = cfg.get("lowpass_cutoff_hz", -1.0)
    cutoff = None if cutoff is None or cutoff < 0 else float(cutoff)
    method = cfg.get("processing", "opensim")
    t_all, grid_note = motion_grid(motion)    # 6-decimal times of a 120 Hz file: nominal grid
    q, v, a = process_coordinates(t_all, q_all, cutoff, method)
    sel = np.ones(t_all.size, bool)
    if cfg.get("time_range"):
        t0, t1 = cfg["time_range"]
        sel = (t_all >= t0 - 1e-9) & (t_all <= t1 + 1e-9)
        if sel.sum() < 10:
            raise InputError(f"gap: time_range {cfg['time_range']} keeps {sel.sum()} frames")
    t, q, v, a = t_all[sel], q[sel], v[sel], a[sel]
    loads, notes = [], [grid_note] if grid_note else []
    if cfg.get("external_loads_file"):
        loads = loads_from_setup(cfg)      # ExternalLoads .xml, or a .c3d with c3d_plates
        if cfg.get("filter_external_loads") and cutoff is not None:
            loads = [ld.lowpass(cutoff, "opensim" if method == "opensim" else "butterworth")
                     for ld in loads]
    height = cfg.get("height_m")
    windows = [tuple(w) for w in cfg.get("windows", [])]
    if trial is not None:
        m = trial.meta
        height = height or m.skier_height_m
        if not windows and m.phases:
            for ph in ("initiation_s", "steering_s", "completion_s"):
                spans = m.phases.get(ph) or []
                spans = [spans] if spans and not isinstance(spans[0], (list, tuple)) else spans
                windows += [(f"{ph[:-2]}{i + 1}", float(s0), float(s1))
                            for i, (s0, s1) in enumerate(spans)]
            windows.sort(key=lambda w: w[1])
        for p in trial.plates:
            loads.append(_plate_load(model, p))
            if p.time_offset_s:
                notes.append(f"plate {p.name}: known time offset {p.time_offset_s} s applied")
        plated = {p.ski[0] for p in trial.plates}
        if plated:
            from ..dynamics.snow_loads import id_model_for_plates
            model = id_model_for_plates(model, plated)
            notes.append("ID model without the inertia of the plated ski(s) "
                         f"{', '.join(f'ski_{s}' for s in sorted(plated))} (the plates carry it)")
    if not windows:
        windows = list(equal_windows(t, int(cfg.get("n_windows", 4))))
    markers = None
    if cfg.get("markers_file"):
        from ..io.c3d import read_marker_file
        markers = _markers_at(read_marker_file(cfg["markers_file"], c3d_up=cfg.get("c3d_up", "z"),
                                               ground_up=cfg.get("ground_up")), t)
    elif trial is not None and trial.trajectory is not None:
        markers = _markers_at(trial.trajectory, t)
    if not loads:
        notes.append("no external loads given: kinematic stage only")
    return GapCase(model, t, q, v, a, loads=tuple(loads), windows=tuple(windows),
                   markers=markers, height_m=height,
                   air_density_kgpm3=float(cfg.get("air_density_kgpm3", 1.2)),
                   processing=method, cutoff_hz=cutoff, notes=tuple(notes))


def run_setup(target, setup=None, output_dir=None, plots: bool = True,
              edge_s: float | None = None, consistent: bool | None = None):
    """Diagnose; returns (GapReport, {artifact: path}). ``edge_s``: for a trial folder run
    through the turn pipeline, the trial ends (s) left out of the windows (default
    :data:`skimsk.pipeline.turn.EDGE_S`). ``consistent``: also offer dynamically consistent
    kinematics as a remedy (None: the setup's ``consistent_kinematics``, default off)."""
    from .report import diagnose, write_report
    target = Path(target)
    trial = None
    if target.is_dir():
        from ..trial import read_trial
        trial = read_trial(target)
        setup = Path(setup) if setup else target / "gap.toml"
        if not setup.is_file():
            return _run_trial_pipeline(trial, target, output_dir, plots, edge_s, consistent)
    else:
        setup = target
    cfg = load_setup(setup)
    out_dir = Path(output_dir or cfg.get("output_dir") or Path(setup).parent / "gap_out")
    out_dir.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        case = case_from_setup(cfg, out_dir, trial=trial)
        att = {k: cfg["attribution"][k] for k in ATTR_KEYS if k in cfg.get("attribution", {})}
        from .effects import make_effects
        effects = make_effects(cfg.get("effects"), cfg.get("effect_options"))
        ck = cfg.get("consistent_kinematics", False)
        if consistent is not None:
            ck = (ck if isinstance(ck, dict) else True) if consistent else False
        from .consistent_remedy import offer, settings_from
        ck = settings_from(ck)          # checked before the diagnosis runs
        rep = diagnose(case, effects, train=cfg.get("train"), test=cfg.get("test"), **att)
        if ck is not None:
            offer(rep, case, ck, cfg.get("test"))
    return rep, write_report(rep, case, out_dir, plots=plots)


def trial_case(trial, work_dir, edge_s=None, progress=None):
    """The gap case of a trial folder as ``skimsk gap TRIAL_DIR`` builds it (the one chain for
    the CLI, the demo and the benches): DLT + smoothing, the keypoints' noise
    (:func:`skimsk.gap.noise.keypoint_noise`), IK of the committed skier, the person fitted
    (:func:`fit_person`), ID with the measured plates low-passed with the keypoints' cut-off
    (ends padded by their trend), the end margin from that low-pass (``edge_s`` overrides) and
    the noise floors from the chain. ``work_dir``: where a scaled model is written;
    ``progress(name)``: called before each step. Returns (GapCase, {"log": [...]})."""
    from ..pipeline import turn as pipeline
    from ..model import load_model
    from ..paths import skier_model_dir
    from .noise import keypoint_noise
    log: list = []

    def step(name, fn, *a, **kw):
        if progress is not None:
            progress(name)
        return fn(*a, log=log, **kw)
    step.log = log

    model = load_model(skier_model_dir(), ground_up="z")
    dlt = step("DLT reconstruction and smoothing", pipeline.reconstruct, trial)
    kn = keypoint_noise(dlt)
    ik = step("inverse kinematics", pipeline.kinematics, model, dlt.smoothed)
    model, ik, fit_notes = fit_person(model, ik, dlt, trial, kn, out_dir=Path(work_dir) / "model",
                                      step=step)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tl = step("inverse dynamics with the measured plate(s)", pipeline.dynamics, model,
                  ik.motion, trial, cutoff_hz=pipeline.kinematics_cutoff_hz(dlt.smoothed),
                  filter_method="extrapolated")
        case = pipeline.gap_case(model, trial, tl, dlt.smoothed,
                                 None if edge_s is None else float(edge_s), keypoint_noise=kn)
    case = replace(case, notes=case.notes + tuple(fit_notes), _cache={})
    return case, {"log": log}


def _run_trial_pipeline(trial, target: Path, output_dir, plots: bool, edge_s=None,
                        consistent: bool | None = None):
    """A trial folder without a gap setup: :func:`trial_case`, then the diagnosis with every
    registered candidate (and, when ``consistent``, the consistent-kinematics remedy). Progress
    on stderr."""
    import sys
    from .report import diagnose, write_report
    out_dir = Path(output_dir or target / "gap")
    case, _ = trial_case(trial, out_dir, edge_s, progress=lambda n: print(
        f"  gap: {n} ...", file=sys.stderr, flush=True))
    print("  gap: diagnosis ...", file=sys.stderr, flush=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rep = diagnose(case)
        if consistent:
            from .consistent_remedy import offer, settings_from
            print("  gap: dynamically consistent kinematics ...", file=sys.stderr, flush=True)
            offer(rep, case, settings_from(True))
    out_dir.mkdir(parents=True, exist_ok=True)
    return rep, write_report(rep, case, out_dir, plots=plots)


FIT_RATIO = 2.0     # IK keypoint RMS / the keypoints' noise floor above which the model is scaled


def ik_fit_ratio(ik, kn) -> tuple[float, float]:
    """(RMS of the IK-weighted keypoints' residual (m), that / their smoothed noise floor)."""
    rms = float(np.sqrt(np.nanmean(np.asarray(ik.rms_m, float) ** 2)))
    sd = kn.smoothed_sd_m()
    idx = [kn.names.index(n) for n in ik.markers if n in kn.names]
    floor = float(np.sqrt(np.nanmean(np.sum(sd[idx] ** 2, axis=1)))) if idx else float("nan")
    return rms, rms / floor if floor > 0 else float("inf")


def fit_person(model, ik, dlt, trial, kn, *, out_dir, step):
    """Fit the person before judging the world (issue 13 item 9): when the committed skier's
    IK leaves the keypoints above FIT_RATIO x their noise floor, or the trial states a body
    mass more than 1 % off the model's, the model is scaled to the skier
    (:func:`skimsk.pipeline.turn.scale`: segment lengths from the keypoints, the trial's stated
    mass) and kept when its IK fits better (a model that already fits is not rescaled: scale
    factors from noisy keypoints would only add their noise). A model that keeps its lengths
    keeps its mass: the case states the weighed mass (``GapCase.stated_mass_kg``) and the body
    stage places the difference (``segment_inertia``, ``body_mass``) before the loads are judged.
    Returns (model, ik, notes); the notes report the fit."""
    from ..pipeline import turn as pipeline
    rms0, ratio0 = ik_fit_ratio(ik, kn)
    notes = [f"body model fit: IK keypoint RMS {1000 * rms0:.1f} mm = {ratio0:.1f}x the "
             "keypoints' noise floor (committed skier)"]
    stated = trial.meta.skier_mass_kg
    body0 = pipeline.model_body_mass_kg(model)
    mass_off = stated is not None and abs(stated - body0) > 0.01 * body0
    if ratio0 > FIT_RATIO or mass_off:
        scaled = step("scaling the model to the skier", pipeline.scale, model, dlt.smoothed, trial,
                      out_dir / "scaled")
        if scaled is model:
            why = [n for r in getattr(step, "log", None) or []
                   if getattr(r, "name", "") == "scale" for n in r.notes]
            notes.append("scaling to the skier failed: " + ("; ".join(why) or "no reason given")
                         + " - the committed skier is used; what it cannot reproduce is a body "
                         "finding")
        else:
            ik1 = step("inverse kinematics (scaled model)", pipeline.kinematics, scaled,
                       dlt.smoothed)
            rms1, ratio1 = ik_fit_ratio(ik1, kn)
            keep = rms1 < 0.9 * rms0
            notes.append(f"scaled model: IK keypoint RMS {1000 * rms1:.1f} mm = {ratio1:.1f}x the "
                         f"floor; {'kept' if keep else 'not kept (no better)'}")
            if keep:
                return scaled, ik1, notes
    if mass_off:
        notes.append(f"the trial states a body mass of {stated:g} kg, the model has {body0:.1f} "
                     "kg: the body stage places the difference (segment_inertia, body_mass) "
                     "before the loads")
    return model, ik, notes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", nargs="+",
                        help="a gap setup (.toml) or a trial folder; several, or a folder of "
                             "trial folders, run in parallel (one report each + a summary)")
    parser.add_argument("--setup", default=None,
                        help="gap setup for a trial folder (default: TRIAL/gap.toml if present, "
                             "else the turn pipeline DLT -> IK -> ID on the committed skier)")
    parser.add_argument("--output-dir", default=None,
                        help="override output_dir (several trials: OUTPUT_DIR/<trial>/)")
    parser.add_argument("--no-plot", action="store_true", help="skip the plots")
    parser.add_argument("--edge-s", type=float, default=None,
                        help="trial folder: seconds left out at each end of the trial (the "
                             "smoothing's end effects; default: the half-width of the common "
                             "low-pass's impulse response, skimsk.pipeline.turn.end_margin_s)")
    parser.add_argument("--workers", type=int, default=None,
                        help="several trials: processes (default: all cores)")
    parser.add_argument("--scheduler", default=None, metavar="ADDR",
                        help="several trials: submit to this dask.distributed scheduler "
                             "(e.g. tcp://host:8786; needs skimsk[cluster])")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--consistent-kinematics", dest="consistent", action="store_true",
                        default=None,
                        help="also offer dynamically consistent kinematics as a remedy: how much "
                             "of the residual it removes within the markers' error (a tracking "
                             "solve: ~45 s on a 2 s lab trial; off unless asked, or the setup's "
                             "consistent_kinematics = true)")
    parser.add_argument("--no-consistent-kinematics", dest="consistent", action="store_false",
                        help="do not, even when the setup asks for it")


def _is_target(p: Path) -> bool:
    return p.is_file() or (p / "trial.toml").is_file() or (p / "gap.toml").is_file()


def expand_targets(targets) -> list[Path]:
    """The trials of the command line: each target itself, or for a folder that is neither a
    trial nor has a gap.toml, its sub-folders that are (sorted; a sub-folder with a gap.toml
    and no trial.toml stands for its gap.toml)."""
    out = []
    for t in map(Path, targets):
        if t.is_dir() and not _is_target(t):
            subs = sorted(p for p in t.iterdir() if p.is_dir() and _is_target(p))
            if not subs:
                raise InputError(f"gap: {t} is no trial folder (trial.toml), has no gap.toml and "
                                 "no sub-folder that is one")
            out += [p if (p / "trial.toml").is_file() else p / "gap.toml" for p in subs]
        elif not t.exists():
            raise InputError(f"gap: {t} does not exist")
        else:
            out.append(t)
    return out


def run_one(target: str, setup=None, output_dir=None, plots: bool = True, edge_s=None,
            consistent: bool | None = None) -> dict:
    """One trial's diagnosis (what a worker of ``skimsk gap T1 T2 ...`` runs): its report
    written, a small summary returned (verdict, reason, selected effects, artefact paths)."""
    rep, paths = run_setup(target, setup, output_dir, plots=plots, edge_s=edge_s,
                           consistent=consistent)
    return {"verdict": rep.verdict, "reason": rep.reason,
            "selected": [e["label"] for e in rep.effects if e["selected"]],
            "paths": {k: str(p) for k, p in paths.items()}}


def summary_markdown(rows: list[dict]) -> str:
    """The summary table of many trials (trial, verdict, selected effects, time, report)."""
    out = ["| trial | verdict | selected effects | time (s) | report |", "|---|---|---|---:|---|"]
    for r in rows:
        sel = ", ".join(r["selected"]) if r["ok"] else f"error: {r['error']}"
        out.append(f"| {r['trial']} | {r['verdict']} | {sel or '-'} | {r['wall_s']:.1f} | "
                   f"{r.get('report', '') or '-'} |")
    return "\n".join(out) + "\n"


def run_many(args, targets: list[Path]) -> int:
    """Several trials in parallel (:mod:`skimsk.runner`): one report per trial, the summary
    table printed and written as gap_summary.md / .json."""
    import json
    from .._atomic import atomic_write_text
    from ..runner import Job, run_jobs
    names, jobs = [], []
    for t in targets:
        name = t.parent.name if t.name == "gap.toml" else (t.stem if t.is_file() else t.name)
        k, base = 2, name
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names.append(name)
        out = str(Path(args.output_dir) / name) if args.output_dir else None
        jobs.append(Job(name, "skimsk.gap.cli:run_one", (str(t), args.setup, out),
                        dict(plots=not args.no_plot, edge_s=args.edge_s,
                             consistent=getattr(args, "consistent", None))))
    results = run_jobs(jobs, workers=args.workers, scheduler=args.scheduler,
                       progress=not args.no_progress, desc="gap")
    rows = []
    for r in results:
        v = r.value or {}
        rows.append({"trial": r.name, "ok": r.ok, "verdict": v.get("verdict", "failed"),
                     "selected": v.get("selected", []), "wall_s": r.wall_s,
                     "report": v.get("paths", {}).get("md", ""),
                     "error": r.error.splitlines()[0] if r.error else ""})
    table = summary_markdown(rows)
    print(table, end="")
    if args.output_dir:
        where = Path(args.output_dir)
    else:
        import os
        where = Path(os.path.commonpath([str(t.resolve().parent) for t in targets]))
    atomic_write_text(where / "gap_summary.md", "# Gap summary\n\n" + table)
    atomic_write_text(where / "gap_summary.json", json.dumps(rows, indent=1))
    print(f"summary: {where / 'gap_summary.md'}")
    for r in results:
        if not r.ok:
            print(f"{r.name}: {r.error}", file=sys.stderr)
    return 0 if all(r.ok for r in results) else 1


def run(args) -> int:
    targets = expand_targets(args.target)
    if len(targets) > 1:
        return run_many(args, targets)
    rep, paths = run_setup(targets[0], args.setup, args.output_dir, plots=not args.no_plot,
                           edge_s=args.edge_s, consistent=getattr(args, "consistent", None))
    print(f"verdict: {rep.verdict} - {rep.reason}")
    for e in rep.effects[:5]:
        print(f"  {e['label']:<32} CV explained {100 * e['cv_explained']:6.2f}%  held-out "
              f"explained {100 * e['heldout_explained']:6.2f}%  shrink "
              f"{100 * e['heldout_shrink']:5.1f}%{'  (selected)' if e['selected'] else ''}")
    for n in rep.notes:
        print(f"  note: {n}")
    for r in rep.remedies:
        print(f"  remedy (kinematics, not part of the verdict): {r['summary']}")
    for k, p in paths.items():
        print(f"{k}: {p}")
    return 0
