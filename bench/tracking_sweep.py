"""The seed's sensitivity study of the tracking simulation on the twin's turn (issue 18), as one
sweep, and its qualitative findings checked from what the sweep wrote.

1. The baseline twin (skimsk/twin/setups/baseline.toml) is generated into OUT/twin (kept: a
   re-run reuses it, and the sweep skips its finished runs).
2. OUT/sweep.toml: tracking/sweep.toml's task, studies and plots on its base
   tracking/twin_turn.toml, with ``[set] trial.dir`` = that twin; run by
   ``skimsk.tracking.sweep.run_sweep`` (a Dask LocalCluster of --workers processes, or
   --scheduler), plots drawn.
3. The seed's findings, each with its numbers (studies found by the key they vary):
   - effort weight w2: lower w2 -> higher mean activation, lower tracking error
     (rmsd_deg_max), higher peak ACL force: Spearman rank correlations with w2 < 0, > 0, < 0;
   - effort exponent p: a higher p redistributes activation: the coefficient of variation of
     the actuators' time-mean |excitation| (controls.sto) is lower at the largest p than at
     the smallest (the load spread more evenly);
   - mesh points: 50 -> 125 changes the kinematics marginally: the largest RMS difference of a
     simulated joint angle (simulated.mot, rotations, the coarsest mesh's times; the finest
     mesh interpolated linearly) between the coarsest and the finest mesh < 1 deg (the
     tracking target is 2.5 deg RMSD);
   - initial guess: each guess's status, objective and rmsd_deg_max (reported; the seed
     compared them).
``--sweep FILE`` checks the findings of another sweep file's results instead (no twin, no
run unless --run).

What the torque-driven sweep shows: "activation" is the joint-torque actuators' excitation
(torque / its tau_max), so "redistributes among synergists" is read there as the excitations
spread over the actuators (no muscles, no synergists); the ACL force is
skimsk.knee.acl on the ID knee loads of the simulated motion and snow forces (no muscle
forces). ``--muscles`` runs the seed's two effort studies muscle-driven instead (the 94
muscles, boot and reserves as bench/tracking_muscles.py, ``--muscle-nodes`` mesh points,
default 10, OUT/sweep_muscles): the w2 finding on the muscles' activations, and the exponent's
redistribution among synergists from muscles.sto: per synergist group of each leg (quadriceps,
hamstrings, triceps surae, gluteus maximus, hip abductors, adductors, hip flexors,
dorsiflexors) the coefficient of variation of the muscles' time-mean activations, averaged
over the groups, lower at the largest p than at the smallest. Its ACL force is the same ID-based
estimate (skimsk.tracking.outputs adds no muscle forces to the knee), so its w2 trend follows
the simulated motion and snow forces, not the muscles. No mesh or initial-guess study
muscle-driven (their cost). Last line: one JSON object.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MESH_TOL_DEG = 1.0


def _study(sweep, key):
    return next((s for s in sweep.studies if s.keys == (key,)), None)


def _points(sweep, study):
    """[(value, run, summary or None)] of a one-key study, sorted by value when numeric."""
    from skimsk.tracking.sweep import read_result
    out = []
    for p, rid in zip(study.points, study.run_ids):
        run = sweep.run(rid)
        rec = read_result(run)
        out.append((next(iter(p.values())), run, None if rec is None else rec["summary"]))
    if all(isinstance(v, (int, float)) for v, _, _ in out):
        out.sort(key=lambda x: x[0])
    return out


def _series(sweep, key, value, what):
    """(value of the study's setting, value(run, summary)) of the finished runs of the one-key
    study ``key`` where ``value`` is not None, or a result dict saying why there are fewer
    than two (``what``: what a run must have)."""
    st = _study(sweep, key)
    if st is None:
        return None, {"holds": None, "note": f"no study of {key} in this sweep"}
    pts = [(v, value(r, s)) for v, r, s in _points(sweep, st) if s is not None]
    pts = [(v, x) for v, x in pts if x is not None]
    if len(pts) < 2:
        return None, {"holds": None, "note": f"{len(pts)} finished runs {what}"}
    return pts, None


def _spearman(x, y):
    from scipy.stats import spearmanr
    if len(x) < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def effort_weight(sweep) -> dict:
    pts, why = _series(sweep, "objective.w2", lambda run, s: s, "of the w2 study")
    if why:
        return why
    w2 = [v for v, _ in pts]
    rho = {}
    for k in ("mean_activation", "rmsd_deg_max", "peak_acl_N"):
        vals = [s.get(k) for _, s in pts]
        rho[k] = (_spearman(w2, vals) if all(isinstance(v, (int, float)) for v in vals)
                  else float("nan"))
    holds = rho["mean_activation"] < 0 and rho["rmsd_deg_max"] > 0 and rho["peak_acl_N"] < 0
    return {"w2": w2, "spearman_vs_w2": {k: round(v, 3) for k, v in rho.items()},
            "values": {k: [s.get(k) for _, s in pts]
                       for k in ("mean_activation", "rmsd_deg_max", "peak_acl_N")},
            "holds": bool(holds)}


def _excitation_cv(run) -> float | None:
    from skimsk.tracking.sweep_plots import read_series
    f = run.dir / "controls.sto"
    if not f.is_file():
        return None
    _, cols = read_series(f)
    m = np.array([np.mean(np.abs(v)) for c, v in cols.items() if c.endswith("_excitation")])
    return float(np.std(m) / np.mean(m)) if m.size and np.mean(m) > 0 else None


def effort_exponent(sweep) -> dict:
    pts, why = _series(sweep, "objective.effort_exponent", lambda run, s: _excitation_cv(run),
                       "with controls.sto")
    if why:
        return why
    return {"p": [v for v, _ in pts], "excitation_cv": [round(cv, 4) for _, cv in pts],
            "holds": bool(pts[-1][1] < pts[0][1])}


def _angles_deg(run):
    from skimsk.io import read_sto
    f = run.dir / "simulated.mot"
    if not f.is_file():
        return None
    t = read_sto(f)
    rot = [j for j, c in enumerate(t.columns) if not c.endswith(("_tx", "_ty", "_tz"))]
    data = t.data[:, rot] if t.in_degrees is not False else np.degrees(t.data[:, rot])
    return np.asarray(t.time, float), [t.columns[j] for j in rot], data


def mesh(sweep) -> dict:
    pts, why = _series(sweep, "collocation.nodes", lambda run, s: _angles_deg(run),
                       "with simulated.mot")
    if why:
        return why
    (n0, (t0, c0, q0)), (n1, (t1, c1, q1)) = pts[0], pts[-1]
    diff = {}
    for j, c in enumerate(c0):
        if c in c1:
            fine = np.interp(t0, t1, q1[:, c1.index(c)])
            diff[c] = float(np.sqrt(np.mean((q0[:, j] - fine) ** 2)))
    worst = max(diff, key=diff.get)
    return {"nodes": [n0, n1], "max_rms_diff_deg": round(diff[worst], 4), "worst": worst,
            "tolerance_deg": MESH_TOL_DEG, "holds": bool(diff[worst] < MESH_TOL_DEG)}


def initial_guess(sweep) -> dict:
    st = _study(sweep, "initial_guess.kind")
    if st is None:
        return {"note": "no study of initial_guess.kind in this sweep"}
    return {str(v): (None if s is None else {k: s.get(k) for k in
                                             ("status", "objective", "rmsd_deg_max",
                                              "iterations", "solve_s")})
            for v, _, s in _points(sweep, st)}


MUSCLE_GROUPS = {           # synergists per leg (Hamner 2010 names, suffix _r / _l)
    "quadriceps": ("rect_fem", "vas_med", "vas_int", "vas_lat"),
    "hamstrings": ("semimem", "semiten", "bifemlh", "bifemsh"),
    "triceps_surae": ("med_gas", "lat_gas", "soleus"),
    "gluteus_maximus": ("glut_max1", "glut_max2", "glut_max3"),
    "hip_abductors": ("glut_med1", "glut_med2", "glut_med3", "glut_min1", "glut_min2",
                      "glut_min3"),
    "adductors": ("add_brev", "add_long", "add_mag1", "add_mag2", "add_mag3"),
    "hip_flexors": ("iliacus", "psoas"),
    "dorsiflexors": ("tib_ant", "ext_dig", "ext_hal", "per_tert"),
}


def _synergist_spread(run) -> dict | None:
    """Per synergist group and leg, the coefficient of variation of the muscles' time-mean
    activations (muscles.sto) and the most active muscle's share of the group's sum; their
    means over the groups. None without muscles.sto."""
    from skimsk.tracking.sweep_plots import read_series
    f = run.dir / "muscles.sto"
    if not f.is_file():
        return None
    _, cols = read_series(f)
    cv, top = {}, {}
    for g, names in MUSCLE_GROUPS.items():
        for side in "rl":
            m = np.array([np.mean(np.abs(cols[f"{n}_{side}_activation"])) for n in names
                          if f"{n}_{side}_activation" in cols])
            if m.size < 2 or m.sum() <= 0:
                continue
            cv[f"{g}_{side}"] = float(np.std(m) / np.mean(m))
            top[f"{g}_{side}"] = float(m.max() / m.sum())
    if not cv:
        return None
    return {"cv_mean": float(np.mean(list(cv.values()))),
            "top_share_mean": float(np.mean(list(top.values()))), "cv": cv}


def synergists(sweep) -> dict:
    """The effort exponent's redistribution of activation among synergists (muscle-driven)."""
    pts, why = _series(sweep, "objective.effort_exponent",
                       lambda run, s: _synergist_spread(run), "with muscles.sto")
    if why:
        return why
    lo, hi = pts[0][1], pts[-1][1]
    changed = {g: round(hi["cv"][g] - lo["cv"][g], 4) for g in lo["cv"] if g in hi["cv"]}
    return {"p": [v for v, _ in pts], "synergist_cv": [round(d["cv_mean"], 4) for _, d in pts],
            "top_share": [round(d["top_share_mean"], 4) for _, d in pts],
            "groups_more_even": sum(d < 0 for d in changed.values()),
            "groups": len(changed), "cv_change_by_group": changed,
            "holds": bool(hi["cv_mean"] < lo["cv_mean"])}


def write_muscle_sweep(out: Path, twin: Path, nodes: int) -> Path:
    """OUT/sweep_muscles.toml on OUT/twin_turn_muscles.toml: tracking/twin_turn.toml made
    muscle-driven (boot 200 N·m, reserves 20 N·m, hip and lumbar 50 N·m: bench/tracking_muscles.py's
    defaults) at ``nodes`` mesh points; the effort exponent and effort weight studies of
    tracking/sweep.toml; plots of a few muscles' activations and the ACL force."""
    text = (ROOT / "tracking" / "twin_turn.toml").read_text(encoding="utf-8")
    subs = {'model = "../models/skier"': f"model = {json.dumps(str(ROOT / 'models' / 'skier'))}",
            'output_dir = "../out/tracking/twin_turn"':
                f"output_dir = {json.dumps(str(out / 'twin_turn_muscles'))}",
            "nodes = 75 ": f"nodes = {int(nodes)} ",
            "enabled = false ": "enabled = true ",
            "# boot_Nm = 200.0 ": "boot_Nm = 200.0 ",
            "# reserve_Nm = 20.0 ": "reserve_Nm = 20.0 ",
            "# reserve_max_Nm = {hip = 50.0, lumbar = 50.0}": "reserve_max_Nm = {hip = 50.0, "
                                                             "lumbar = 50.0}"}
    for a, b in subs.items():
        if a not in text:
            raise SystemExit(f"tracking/twin_turn.toml has no line {a!r} to make muscle-driven")
        text = text.replace(a, b, 1)
    base = out / "twin_turn_muscles.toml"
    base.write_text(text, encoding="utf-8")
    acts = ", ".join(json.dumps(f"{m}_r_activation") for m in (
        "vas_lat", "vas_med", "rect_fem", "semimem", "bifemlh", "med_gas", "soleus", "glut_max2"))
    f = out / "sweep_muscles.toml"
    f.write_text(f'task = "skimsk.tracking.turn:simulate_setup"\nbase = {json.dumps(str(base))}\n'
                 f'output = "sweep_muscles"\n\n[set]\ntrial.dir = {json.dumps(str(twin))}\n\n'
                 "[study.effort_exponent]\nobjective.effort_exponent = [2, 3, 5]\n\n"
                 "[study.effort_weight]\nobjective.w2 = [2.5, 5, 10, 20, 40]\n\n"
                 '[plots]\nsummary = ["rmsd_deg_max", "peak_acl_N", "mean_activation", '
                 '"peak_activation", "solve_s"]\n\n'
                 f'[plots.series.activations]\nfile = "muscles.sto"\ncolumns = [{acts}]\n'
                 'ylabel = "activation (-)"\n\n'
                 '[plots.series.acl]\nfile = "acl.sto"\ncolumns = ["acl_r_total_N", '
                 '"acl_l_total_N"]\nylabel = "ACL force (N)"\n', encoding="utf-8")
    return f


def write_twin_sweep(out: Path, twin: Path) -> Path:
    """OUT/sweep.toml: tracking/sweep.toml with base = tracking/twin_turn.toml (absolute) and
    [set] trial.dir = the generated twin."""
    text = (ROOT / "tracking" / "sweep.toml").read_text(encoding="utf-8")
    body = text[re.search(r"^\[study\.", text, re.MULTILINE).start():]
    head = (f'task = "skimsk.tracking.turn:simulate_setup"\n'
            f'base = {json.dumps(str(ROOT / "tracking" / "twin_turn.toml"))}\n'
            f'output = "sweep"\n\n[set]\ntrial.dir = {json.dumps(str(twin))}\n\n')
    f = out / "sweep.toml"
    f.write_text(head + body, encoding="utf-8")
    return f


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "tracking_sweep"),
                    help="twin, sweep file and results (default out/tracking_sweep)")
    ap.add_argument("--sweep", default=None,
                    help="check the findings of this sweep file's results instead")
    ap.add_argument("--run", action="store_true", help="with --sweep: run it first")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--muscles", action="store_true",
                    help="the effort studies muscle-driven (OUT/sweep_muscles; see the docstring)")
    ap.add_argument("--muscle-nodes", type=int, default=10,
                    help="--muscles: mesh points (default 10: ~1 min CPU a run)")
    args = ap.parse_args()
    from skimsk.tracking.sweep import load_sweep, run_sweep
    from skimsk.tracking.sweep_plots import plot_sweep
    t0 = time.perf_counter()
    if args.sweep:
        f, run = Path(args.sweep), args.run
    else:
        from skimsk.pipeline.turn import generate_twin
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        trial = out / "twin" / "trial"
        if not (trial / "trial.toml").is_file():
            trial = generate_twin(out / "twin")
            print(f"twin generated: {trial}")
        f = (write_muscle_sweep(out, trial, args.muscle_nodes) if args.muscles
             else write_twin_sweep(out, trial))
        run = True
    sw = load_sweep(f)
    ran = failed = 0
    if run:
        res = run_sweep(sw, scheduler=args.scheduler, workers=args.workers, log=print)
        ran, failed = len(res.ran), len(res.failed)
        plot_sweep(sw, log=print)
    from skimsk.tracking.sweep import read_result
    finished = sum(read_result(r) is not None for r in sw.runs)
    found = {"effort_weight": effort_weight(sw), "effort_exponent": effort_exponent(sw),
             "mesh": mesh(sw), "initial_guess": initial_guess(sw)}
    if args.muscles:     # muscle-driven: the exponent's finding is the synergists'
        found = {"actuation": "muscles", "effort_weight": found["effort_weight"],
                 "synergists": synergists(sw),
                 "reserve_boot_excitation_spread": dict(
                     found["effort_exponent"], note="controls.sto of a muscle-driven run: the "
                     "reserves' and boot's excitations, not the muscles'"),
                 "mesh": found["mesh"]}
    print(f"sweep {f}: {len(sw.runs)} runs, {finished} finished ({ran} run now, {failed} "
          f"failed); tables in {sw.output_dir}")
    for k, v in found.items():
        print(f"{k}: {json.dumps(v)}")
    keys = (("effort_weight", "synergists") if args.muscles
            else ("effort_weight", "effort_exponent", "mesh"))
    checked = [found[k]["holds"] for k in keys]
    verdict = (f"all {len(keys)} findings checked hold ({', '.join(keys)})"
               if all(h is True for h in checked) else
               "NOT all findings hold or could be checked: "
               + ", ".join(f"{k} {found[k].get('holds')}" for k in keys))
    print(verdict)
    wall = time.perf_counter() - t0

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x
    print(json.dumps(clean({"bench": "tracking_sweep", "runs": len(sw.runs), "finished": finished,
                            "failed": failed, "wall_s": round(wall, 1), **found})))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
