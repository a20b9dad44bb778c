"""Gap diagnosis on real running data (Hamner & Delp 2013 subject01, Run_5, 5 m/s), beside the
published residual-reduction figures.

skimsk: model imported from the .osim, published IK, GRF from Run_5_grf.xml, ID with OpenSim's
15 Hz coordinate filter (skimsk.dynamics.id); candidate effects that apply to running: segment masses /
COM (what RRA and AddBiomechanics adjust), GRF time offset, filter mismatch; markers give the
kinematic stage (keypoint offsets). Fitted on gait cycles 1-2 (blocked CV between them), reported
on cycle 3 (held out): pelvis residual force / moment RMS before and after re-running ID with
the chosen effects. Published (shared/data/.../run5/SOURCE.md): RRA (Fox 2024) mean residual
forces 1-5 N after, RMS of the RRA residual actuators 11-18 N; AddBiomechanics 8.22 N and
42.7 N·m (frame-averaged magnitudes after its own kinematics + mass optimisation).
After the registered effects, the report offers dynamically consistent kinematics as a remedy
(skimsk.gap.consistent_remedy, ``--consistent-kinematics`` of ``skimsk gap``): how much of the
held-out residual kinematics that obey Newton's laws with the measured GRFs remove, and the
marker RMS that costs against the IK's (the markers' own error); ``--no-consistent`` skips it.

    python bench/gap_running.py [--shared ../shared/data] [--out out/gap_running] [--no-consistent]
Last line: JSON {"bench": "gap_running", ...}.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETUP = """# gap setup written by bench/gap_running.py (units: s, Hz)
model = "{m}"
ground_up = "y"
coordinates_file = "{ik}"
external_loads_file = "{grf}"
markers_file = "{trc}"
lowpass_cutoff_hz = 15.0
processing = "opensim"
time_range = [0.549, 2.402]
windows = [["cycle1", 0.549, 1.143], ["cycle2", 1.143, 1.777], ["cycle3", 1.777, 2.402]]
train = ["cycle1", "cycle2"]
test = ["cycle3"]
effects = ["segment_inertia", "time_offset", "filter_mismatch", "keypoint_offset"]
output_dir = "{out}"
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", default=os.environ.get("SKIMSK_SHARED_DATA",
                                                       str(ROOT.parent / "shared" / "data")))
    ap.add_argument("--out", default=str(ROOT.parent / "out" / "gap_running"))
    ap.add_argument("--no-consistent", action="store_true",
                    help="skip the dynamically consistent kinematics remedy (a ~45 s solve)")
    args = ap.parse_args(argv)
    h = Path(args.shared) / "hamner2013_subject01"
    r5 = h / "run5"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    setup = out / "gap_run5.toml"
    setup.write_text(SETUP.format(m=h / "model" / "subject01_adjusted_scaled.osim",
                                  ik=r5 / "published" / "ik" / "Run_5.mot",
                                  grf=r5 / "Run_5_grf.xml", trc=r5 / "Run_5.trc", out=out))
    from skimsk.gap.cli import run_setup
    t0 = time.time()
    rep, paths = run_setup(setup, consistent=not args.no_consistent)
    wall = time.time() - t0
    s = rep.selected or {}
    chans = {(r["stage"], r["channel"], r["window"]): r for r in rep.channels}
    print(f"Run_5 gap diagnosis ({wall:.1f} s): verdict {rep.verdict} - {rep.reason}")
    print(f"selected: {s.get('label', 'none')}")
    for e in rep.effects:
        if e["selected"]:
            print(f"  {e['label']}: {e['params']}  CI {e['ci']}  at bound {e['at_bound']}")
    print("\nheld-out cycle 3, pelvis residual (skimsk ID, 15 Hz), RMS per axis:")
    print("| channel | before | after (re-run) | unit |")
    print("|---|---|---|---|")
    for ch, u in (("Fx", "N"), ("Fy", "N"), ("Fz", "N"), ("Mx", "N·m"), ("My", "N·m"), ("Mz", "N·m")):
        r = chans[("dynamic", ch, "cycle3")]
        after = r["after_si"] if r["after_si"] is not None else float("nan")
        print(f"| {ch} | {r['before_si']:.1f} | {after:.1f} | {u} |")
    bF, aF = s.get("before_force_rms_N", np.nan), s.get("after_force_rms_N", np.nan)
    bM, aM = s.get("before_moment_rms_Nm", np.nan), s.get("after_moment_rms_Nm", np.nan)
    print("\n| source | residual force | residual moment |")
    print("|---|---|---|")
    print(f"| skimsk before (cycle 3, RMS of |F|, |M| about COM) | {bF:.1f} N | {bM:.1f} N·m |")
    print(f"| skimsk after {s.get('label', '-')} (held out) | {aF:.1f} N | {aM:.1f} N·m |")
    if "dynamic" in rep.traces:
        before, after = rep.traces["dynamic"]
        t = rep.traces["time_s"]
        sel = (t >= 1.777 - 1e-9) & (t <= 2.402 + 1e-9)
        for lab, X in (("before", before), ("after", after)):
            if X is None:
                continue
            m = X[sel].mean(axis=0)
            print(f"| skimsk {lab}: signed means FX FY FZ / MX MY MZ (as RRA's avgResiduals) | "
                  f"{m[0]:.1f} {m[1]:.1f} {m[2]:.1f} N | {m[3]:.1f} {m[4]:.1f} {m[5]:.1f} N·m |")
            print(f"| skimsk {lab}: frame-averaged magnitude (as AddBiomechanics) | "
                  f"{np.linalg.norm(X[sel, :3], axis=1).mean():.1f} N | "
                  f"{np.linalg.norm(X[sel, 3:], axis=1).mean():.1f} N·m |")
    print("| RRA, Fox 2024 cycle 3 avg residuals before COM adj.: 3.95 -4.42 -3.30 N / "
          "-3.71 1.36 -15.81 N·m; after RRA 5.04 -0.60 -0.50 / -1.74 -1.60 6.02 | | |")
    print("| RRA, Fox 2024 (mean residual forces after) | 1-5 N | - |")
    print("| RRA, Fox 2024 (RMS of residual actuators, per axis) | 11-18 N | 13-18 N·m |")
    print("| AddBiomechanics run500 (frame-averaged magnitude) | 8.22 N | 42.7 N·m |")
    print("(RRA and AddBiomechanics also change the kinematics; skimsk here changes only the "
          "named effects, kinematics kept.)")
    kin = [e for e in rep.effects if e["stage"] == "kinematic" and e["significant"]][:5]
    if kin:
        print("\nkinematic stage, significant keypoint offsets (held out):")
        for e in kin:
            print(f"  {e['label']}: {np.round(e['params']['offset_m'], 4).tolist()} m, "
                  f"explained {100 * e['heldout_explained']:.1f}%")
    extra = {}
    for r in rep.remedies:
        if not r.get("applicable"):
            print(f"\nremedy: {r['summary']}")
            continue
        x, mk = r["residual"], r["markers"]
        print("\nremedy about the kinematics (not part of the verdict): " + r["summary"])
        print("| held-out cycle 3 | force RMS X Y Z (N) | moment RMS X Y Z (N·m) | "
              "force mean (N) | moment mean (N·m) |")
        print("|---|---|---|---|---|")
        pa = x["per_axis"]
        for lab, k in (("before (ID on the IK, 15 Hz)", "before"),
                       ("consistent kinematics (ID on q, v, a)", "after"),
                       ("consistent q, spline derivatives", "after_spline")):
            rk, mkey = ("rms_" + k, "mean_" + k) if k != "after_spline" else (
                "rms_after_spline", "mean_after_spline")
            def f3(c, key, pa=pa):
                return " ".join(f"{pa[i][key]:.2f}" for i in c)
            print(f"| {lab} | {f3(range(3), rk)} | {f3(range(3, 6), rk)} | "
                  f"{f3(range(3), mkey)} | {f3(range(3, 6), mkey)} |")
        print("| RRA, Fox 2024 (RMS of residual actuators; mean forces after) | 11-18 | 13-18 | "
              "1-5 | - |")
        print(f"markers: RMS {100 * mk['rms_after_m']:.2f} cm (consistent) vs "
              f"{100 * mk['rms_before_m']:.2f} cm (IK, {mk['error_source']}); coordinates "
              f"changed {r['coordinate_change_rms_deg']:.2f} deg RMS; solve "
              f"{r['solver']['cpu_s_total']:.1f} s CPU")
        def rnd(v):
            return [round(float(u), 3) for u in v]
        extra = {"consistent_force_removed_fraction": round(x["force_removed_fraction"], 4),
                 "consistent_moment_removed_fraction": round(x["moment_removed_fraction"], 4),
                 "consistent_after_force_rms_N": round(x["force_rms_after_N"], 3),
                 "consistent_after_moment_rms_Nm": round(x["moment_rms_after_Nm"], 3),
                 "consistent_force_rms_axes_N": rnd(a["rms_after"] for a in pa[:3]),
                 "consistent_moment_rms_axes_Nm": rnd(a["rms_after"] for a in pa[3:]),
                 "consistent_force_mean_axes_N": rnd(a["mean_after"] for a in pa[:3]),
                 "consistent_moment_mean_axes_Nm": rnd(a["mean_after"] for a in pa[3:]),
                 "consistent_spline_force_rms_N": round(x["force_rms_after_spline_N"], 3),
                 "consistent_spline_moment_rms_Nm": round(x["moment_rms_after_spline_Nm"], 3),
                 "consistent_marker_rms_m": round(mk["rms_after_m"], 5),
                 "ik_marker_rms_m": round(mk["rms_before_m"], 5),
                 "consistent_beyond_marker_error_m": round(mk["beyond_error_m"], 5),
                 "consistent_within_marker_error": mk["within_error"],
                 "consistent_solve_cpu_s": round(r["solver"]["cpu_s_total"], 1)}
    for k, p in paths.items():
        print(f"{k}: {p}")
    print(json.dumps({"bench": "gap_running", "before_force_rms_N": round(float(bF), 3),
                      "after_force_rms_N": round(float(aF), 3),
                      "before_moment_rms_Nm": round(float(bM), 3),
                      "after_moment_rms_Nm": round(float(aM), 3),
                      "effects": list(s.get("effects", [])), "verdict": rep.verdict, **extra}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
