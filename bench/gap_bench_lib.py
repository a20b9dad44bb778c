"""``skimsk gap-bench``: the gap diagnosis scored on what the user reads, over randomized twin
families (issue 13). The case draws are bench/gap_bench_family.py, the scoring
bench/gap_bench_score.py.

Each case is a twin trial folder in the documented trial format (docs/trial-format.md: a
randomized rig, rates, noise, body and withheld effect; :mod:`skimsk.twin`) with its truth in
``truth/`` (``effects.toml``, ``case.toml``). The folder is diagnosed exactly as
``skimsk gap TRIAL_DIR`` does (:func:`skimsk.gap.cli.run_setup` on the folder: DLT, IK of the
committed skier, ID with the measured plates, the diagnosis with every registered candidate;
no setup, default settings); the bench then reads the ``gap_report.json`` it wrote and scores
it against the truth, read only afterwards; then (unless ``--no-oracle``) the case's
identifiability, the withheld effect named (bench/gap_bench_oracle.py). The test of a method
against data with a known withheld cause is the "twin experiment" of data assimilation (e.g.
Kalnay 2003, ch. 5).
"""
from __future__ import annotations

import argparse
import json
import os
import time
import traceback
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from gap_bench_family import FAMILY_SEED, case_toml, draw_case, twin_spec
from gap_bench_score import case_lines, score_report, summarize

ROOT = Path(__file__).resolve().parents[1]
MODEL_DIR = ROOT / "models" / "skier"
MAX_ATTEMPTS = 6     # draws of the turn per case (a turn the twin cannot carve is redrawn)
DEFAULT_CASES = {"dev": 40, "test": 120}


def make_trial(case, root) -> Path:
    """Write the case's trial folder (and the body's model folder, when the skier is another
    body) under ``root``; returns the trial folder."""
    from skimsk.twin import write_twin
    from skimsk.twin.generate import generate
    from skimsk.twin.truth import write_truth
    root = Path(root)
    model_dir = MODEL_DIR
    if case.body is not None:
        from skimsk.twin.body import BodySpec, write_body
        model_dir = write_body(MODEL_DIR, root / "bodies" / case.name, BodySpec(**case.body))
    twin = generate(twin_spec(case, model_dir))
    path = write_twin(twin, root / case.name, overwrite=True)
    write_truth(path, {"case": case_toml(case)})
    return path


def diagnose_trial(trial_dir, out_dir) -> dict:
    """``skimsk gap TRIAL_DIR --output-dir OUT --no-plot`` (same run path); the report JSON."""
    from skimsk.gap.cli import run_setup
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, paths = run_setup(trial_dir, output_dir=out_dir, plots=False)
    return json.loads(Path(paths["json"]).read_text(encoding="utf-8"))


def _same(a, b, rel=1e-12) -> bool:
    """Equal TOML values (floats to ``rel``)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], rel) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return (not isinstance(a, bool) and not isinstance(b, bool)
                and isinstance(a, (int, float)) and isinstance(b, (int, float))
                and abs(a - b) <= rel * max(abs(a), abs(b), 1e-300))
    return a == b


def reusable_trial(case, root) -> Path | None:
    """The trial folder of ``case`` under ``root`` when one was generated from the same draw:
    its truth/case.toml equals what the draw writes (by value), and its trial.toml is there."""
    import tomllib
    from skimsk.trial._io import toml_dumps
    path = Path(root) / case.name
    doc = path / "truth" / "case.toml"
    if not (doc.is_file() and (path / "trial.toml").is_file()):
        return None
    try:
        old = tomllib.loads(doc.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return None
    return path if _same(old, tomllib.loads(toml_dumps(case_toml(case)))) else None


def build_case(family: str, index: int, root, override: dict | None = None,
               reuse: bool = False):
    """Draw case ``index`` and write its trial folder, redrawing the turn (same withheld
    effects and body) when the twin cannot carve or reach it. ``override``: twin settings
    replaced in every draw. ``reuse``: a folder under ``root`` generated from the same draw
    (:func:`reusable_trial`, any attempt) is kept as it is. Returns (CaseSpec, trial folder or
    None, failure messages)."""
    import dataclasses
    from skimsk.errors import InputError, SolverError

    def draw(attempt):
        c = draw_case(family, index, attempt)
        return dataclasses.replace(c, twin={**c.twin, **override}) if override else c

    if reuse:
        for attempt in range(MAX_ATTEMPTS):
            case = draw(attempt)
            path = reusable_trial(case, root)
            if path is not None:
                return case, path, [f"reused ({path.name}, attempt {attempt})"]
    case, fails = None, []
    for attempt in range(MAX_ATTEMPTS):
        case = draw(attempt)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return case, make_trial(case, root), fails
        except (InputError, SolverError) as e:       # not carvable / reachable: redraw
            fails.append(f"attempt {attempt}: {e}"[:200])
    return case, None, fails


def run_case(args) -> dict:
    """Draw (redrawing twins that cannot be carved), generate, diagnose and score one case;
    with ``oracle`` also its identifiability (bench/gap_bench_oracle.py: the withheld effect
    named, on the case the chain builds from the same folder; after the scoring)."""
    family, index, root, keep, reuse, *rest = args
    with_oracle = bool(rest[0]) if rest else False
    import contextlib
    import io
    from skimsk.twin.truth import truth_toml
    t0 = time.perf_counter()
    case, trial, fails = build_case(family, index, root, reuse=reuse)
    reused = bool(fails) and fails[0].startswith("reused")
    row = dict(name=case.name, family=family, index=index, kind=case.kind, true=list(case.true),
               unregistered=case.unregistered or "", other_body=case.other_body,
               verdict="error", selected=[], correct=False, by_group=False, param_err=[],
               shrink=float("nan"), redraws=case.attempt if reused else len(fails),
               reused=reused)
    t1 = time.perf_counter()
    row["twin_s"] = round(t1 - t0, 1)
    if trial is None:
        row["error"] = "twin: " + " | ".join(fails)
        return row
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            rep = diagnose_trial(trial, Path(root) / f"{case.name}_gap")
        row.update(score_report(rep, truth_toml(trial, "case"), truth_toml(trial, "effects")))
        row["reason"] = rep.get("reason", "")
    except Exception as e:               # a failed diagnosis is scored as wrong, and reported
        row["error"] = f"{type(e).__name__}: {e}"
        row["traceback"] = traceback.format_exc(limit=3)
    row["gap_s"] = round(time.perf_counter() - t1, 1)
    if with_oracle:
        from gap_bench_oracle import case_oracle
        t2 = time.perf_counter()
        try:
            row.update(case_oracle(trial, Path(root) / f"{case.name}_oracle"))
        except Exception as e:           # the oracle's failure leaves the case unknown
            row.update(identifiable=None, oracle_error=f"{type(e).__name__}: {e}")
        row["oracle_s"] = round(time.perf_counter() - t2, 1)
    if not (keep or reuse):
        import shutil
        for p in (Path(root) / case.name, Path(root) / f"{case.name}_gap",
                  Path(root) / f"{case.name}_oracle", Path(root) / "bodies" / case.name):
            shutil.rmtree(p, ignore_errors=True)
    return row


def run_family(family: str, n: int, root, jobs: int = 2, keep: bool = False,
               log=print, reuse: bool = False, oracle: bool = True) -> list[dict]:
    """Cases 0..n-1 of ``family`` over ``jobs`` processes; rows in case order. ``oracle``:
    each case's identifiability too (bench/gap_bench_oracle.py)."""
    root = Path(root) / family
    root.mkdir(parents=True, exist_ok=True)
    tasks = [(family, i, str(root), keep, reuse, oracle) for i in range(n)]
    rows, t0 = [], time.perf_counter()

    def done(r):
        rows.append(r)
        ok = "error" if r.get("error") else ("ok" if r["correct"] else "WRONG")
        idf = {True: "; identifiable", False: "; not identifiable"}.get(r.get("identifiable"), "")
        log(f"  [{family} {len(rows)}/{n}] {r['name']}: {r['verdict']} "
            f"{','.join(r['selected'][:3]) or '-'} -> {ok}{idf} (twin {r['twin_s']} s, gap "
            f"{r.get('gap_s', 0)} s; {time.perf_counter() - t0:.0f} s so far)")

    if jobs > 1:
        import multiprocessing as mp
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
            for f in as_completed([ex.submit(run_case, a) for a in tasks]):
                done(f.result())
    else:
        for a in tasks:
            done(run_case(a))
    return sorted(rows, key=lambda r: r["index"])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--family", choices=("dev", "test", "both"), default="both",
                        help="which family (default both: dev first, test last)")
    parser.add_argument("--cases", type=int, default=None,
                        help=f"cases per family (default dev {DEFAULT_CASES['dev']}, test "
                             f"{DEFAULT_CASES['test']})")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="processes (default 2)")
    parser.add_argument("--work-dir", default=None,
                        help="folder for the generated trials (default: a temporary folder)")
    parser.add_argument("--keep", action="store_true",
                        help="keep each case's trial folder and gap report (with --work-dir)")
    parser.add_argument("--reuse", action="store_true",
                        help="with --work-dir: keep the generated trial folders and reuse those "
                             "whose truth/case.toml matches the draw (a re-run only re-diagnoses)")
    parser.add_argument("--rows", default=None, help="write every case's row here (json)")
    parser.add_argument("--no-oracle", action="store_true",
                        help="skip each case's identifiability (the withheld effect named: "
                             "bench/gap_bench_oracle.py; ~3-5 s of CPU per case)")


def run(args) -> int:
    import tempfile
    if args.reuse and not args.work_dir:
        raise SystemExit("gap-bench: --reuse needs --work-dir (the folder of the kept trials)")
    fams = ["dev", "test"] if args.family == "both" else [args.family]
    t0 = time.perf_counter()
    out = []
    with tempfile.TemporaryDirectory(prefix="gap_bench_") as tmp:
        work = Path(args.work_dir or tmp)
        for fam in fams:
            n = args.cases or DEFAULT_CASES[fam]
            print(f"gap-bench: family {fam} (seed {FAMILY_SEED[fam]}), {n} cases, "
                  f"{args.jobs} process(es), trials in {work / fam}", flush=True)
            rows = run_family(fam, n, work, jobs=args.jobs, keep=args.keep,
                              log=lambda s: print(s, flush=True), reuse=args.reuse,
                              oracle=not getattr(args, "no_oracle", False))
            summary, table = summarize(rows, fam)
            print(case_lines(rows))
            print(table)
            out.append((summary, rows))
        if args.rows:
            Path(args.rows).write_text(json.dumps([r for _, rows in out for r in rows],
                                                  indent=1, default=str))
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    for summary, _ in out:           # the test family's line last
        print(json.dumps(summary))
    return 0
