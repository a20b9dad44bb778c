"""Muscle-driven tracking of the twin's turn (issue 18): can the 94 muscles carry the turn?

1. The baseline twin is generated and its kinematics reconstructed (DLT + smooth IK), as
   bench/tracking.py does.
2. Independent check of the actuation: the torque-driven tracking simulation (the default
   problem, ``--torque-nodes`` mesh points) gives joint moments along a dynamically consistent
   motion; static optimization (:func:`skimsk.muscles.redundancy.static_optimization`,
   rigid tendon, sum a^2 + sum u^2, reserve optimal force 1 N m, so a reserve costs as much as
   a fully active muscle per N m) on those moments, with the surrogate paths the OCP uses,
   reports per coordinate the reserve moment the muscles leave (max |.|, RMS share of the
   moment) and the muscles at full activation. Large reserves at a coordinate = the model lacks
   actuation there, whatever the OCP does.
3. The OCP's moment arms (``path_reference``: dL/dq at the tracked q per mesh point) against
   central differences of the surrogate's lengths (step 1e-6 rad).
4. The muscle-driven OCP (``--nodes`` mesh points, default the seed's 75, implicit Euler)
   with the settings given (``--boot-Nm``: explicit ideal ankle "boot" actuator;
   ``--reserve-hip``, ``--reserve-lumbar``: reserve capacities) from the data-driven guess
   ``--guess tracking`` (the seed's "PD tracking then muscle redundancy": the torque-driven
   tracking solution on the same mesh, static optimization, muscle states consistent with the
   defects; :mod:`skimsk.tracking.guess`) or ``data``, scored against the twin's truth
   (joint-angle RMSD, ski-track RMSD) with the reserves' and boot's shares of the joint moments.
Timing: process CPU time (one core) of the whole muscle-driven simulation: the guess (its
torque-driven solve and static optimization), the NLP's build and IPOPT (``solve_s``), and the
call with the result's reconstruction (``cpu_s``); the reference is the seed's 40 min on one
core, target a tenth. Last line: one JSON object.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# one core, as the target says: CasADi's OpenBLAS (MUMPS' dense fronts) would otherwise spin
# threads, which on a loaded machine costs CPU time for nothing; set before casadi loads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="keep the trial here")
    ap.add_argument("--nodes", type=int, default=75)
    ap.add_argument("--scheme", default="implicit_euler")
    ap.add_argument("--guess", default="tracking", choices=("tracking", "data"))
    ap.add_argument("--torque-nodes", type=int, default=25)
    ap.add_argument("--boot-Nm", type=float, default=200.0)
    ap.add_argument("--reserve-hip", type=float, default=50.0)
    ap.add_argument("--reserve-lumbar", type=float, default=50.0)
    ap.add_argument("--skip-ocp", action="store_true", help="only the checks 2-3")
    args = ap.parse_args()
    from scipy.interpolate import CubicSpline

    from skimsk.config import load_setup
    from skimsk.model import load_model
    from skimsk.muscles.params import muscle_set
    from skimsk.muscles.redundancy import static_optimization
    from skimsk.muscles.surrogate import skier_surrogate
    from skimsk.pipeline.turn import generate_twin
    from skimsk.tracking import turn as T
    from skimsk.twin.truth import truth_motion
    from tracking import ski_origins

    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="skimsk_trmus_"))
    trial = generate_twin(root / "twin")
    setup = load_setup(ROOT / "tracking" / "twin_turn.toml")
    setup["trial"] = {"dir": str(trial)}
    model = load_model(ROOT / "models" / "skier", ground_up="z")
    coords = model.coordinates
    motion = T.measured_motion(trial, model, setup)

    # ------------------------------------------------ 2. SO on the torque-driven solution
    tq = T.simulate(model, motion, T.TrackingOptions(nodes=args.torque_nodes))
    ms = muscle_set(model)
    sur = skier_surrogate().select(ms.names)
    act = list(coords[T.ROOT_NV:])
    ci = [coords.index(c) for c in act]
    L, R, VL = sur.evaluate(tq.q, coords, tq.v)
    tau = tq.torque_Nm
    so = static_optimization(tq.time_s, L, VL, R[:, :, ci], tau, ms, tuple(act), exponent=2,
                             reserve_Nm=1.0)
    rms = lambda x: np.sqrt(np.mean(x ** 2, axis=0))
    res_max = dict(zip(act, np.abs(so.reserves_Nm).max(0).round(1).tolist()))
    res_share = dict(zip(act, (rms(so.reserves_Nm) / np.maximum(rms(tau), 1e-9)).round(3)
                         .tolist()))
    sat = [ms.names[i] for i in np.where(so.activation.max(0) > 0.99)[0]]
    from skimsk.muscles.problem import muscle_force_terms
    _, pas, _ = muscle_force_terms(L, VL, ms)
    pas_m = np.einsum("tmc,tm->tc", R[:, :, ci], pas)
    print("passive muscle moments, range (N m):",
          {c: [round(float(pas_m[:, k].min()), 1), round(float(pas_m[:, k].max()), 1)]
           for k, c in enumerate(act)})
    print("torque-driven joint moments, peak |tau| (N m):",
          dict(zip(act, np.abs(tau).max(0).round(1).tolist())))
    print("SO reserves max |.| (N m):", res_max)
    print("SO reserves RMS share of the moment:", res_share)
    print(f"SO: {len(sat)} muscles at a > 0.99: {sat}")

    # ------------------------------------------------ 3. OCP moment arms vs finite differences
    mus = T.muscle_model(model)
    qd = motion.q[np.linspace(0, len(motion.q) - 1, 3).astype(int)]
    _, D = T.path_reference(mus, qd)
    D = np.array(D.full())                           # (m, nv * 3), node-major columns
    nv = len(coords)
    fd_err = 0.0
    for k, q in enumerate(qd):
        Dk = D[:, k * nv:(k + 1) * nv]
        for j in range(nv):
            dq = np.zeros(nv)
            dq[j] = 1e-6
            fd = (np.array(mus.paths.length(q + dq)).ravel()
                  - np.array(mus.paths.length(q - dq)).ravel()) / 2e-6
            fd_err = max(fd_err, float(np.max(np.abs(fd - Dk[:, j]))))
    print(f"OCP dL/dq vs central differences of the surrogate lengths: max |diff| "
          f"{fd_err:.2e} m/rad")
    out = {"bench": "tracking_muscles", "so_reserve_max_Nm": res_max,
           "so_reserve_rms_share": res_share, "so_saturated": len(sat),
           "passive_moment_min_Nm": dict(zip(act, pas_m.min(0).round(1).tolist())),
           "moment_arm_fd_max_err_m": float(f"{fd_err:.2e}")}
    if args.skip_ocp:
        print(json.dumps(out))
        return 0

    # ------------------------------------------------ 4. the muscle-driven OCP
    opts = T.TrackingOptions(nodes=args.nodes, scheme=args.scheme, muscles=True,
                             boot_Nm=args.boot_Nm, initial_guess=args.guess,
                             reserve_max_Nm={"hip": args.reserve_hip,
                                             "lumbar": args.reserve_lumbar})
    c0, w0 = time.process_time(), time.perf_counter()
    res = T.simulate(model, motion, opts)
    cpu_s, wall_s = time.process_time() - c0, time.perf_counter() - w0
    tru = truth_motion(trial)
    idx = [tru.coordinates.index(c) for c in coords]
    qt = CubicSpline(tru.time_s, tru.q[:, idx], axis=0)(res.time_s)
    rot = [i for i, c in enumerate(coords) if not c.endswith(("_tx", "_ty", "_tz"))]
    rmsd_t = {coords[i]: math.degrees(float(np.sqrt(np.mean((res.q[:, i] - qt[:, i]) ** 2))))
              for i in rot}
    trk = {s: float(np.sqrt(np.mean(np.sum((ski_origins(model.pin_model, res.q, s)
                                            - ski_origins(model.pin_model, qt, s))[:, :2] ** 2,
                                           1)))) for s in "rl"}
    st = res.stats
    solve_s = st["guess_cpu_s"] + st["build_cpu_s"] + st["solve_cpu_s"]
    sat_ocp = [res.muscles[i] for i in np.where(res.activation.max(0) > 0.99)[0]]
    print("muscle-driven RMSD vs truth (deg):", {c: round(v, 2) for c, v in rmsd_t.items()})
    print("shares of the joint moments (RMS):", res.stats["actuator_share"])
    print("peaks (N m):", res.stats["actuator_peak_Nm"])
    print(f"{len(sat_ocp)} muscles at a > 0.99: {sat_ocp}")
    print(f"guess {st['guess_cpu_s']:.1f} s CPU ({st['guess']}), build {st['build_cpu_s']:.1f} s, "
          f"IPOPT {st['solve_cpu_s']:.1f} s ({st['iterations']} iterations); whole call "
          f"{cpu_s:.1f} s CPU, {wall_s:.1f} s wall; seed 2400 s: ratio {2400.0 / solve_s:.1f}")
    out.update({"nodes": args.nodes, "scheme": args.scheme, "guess": args.guess,
                "solve_s": round(solve_s, 2), "cpu_s": round(cpu_s, 2),
                "wall_s": round(wall_s, 1), "guess_cpu_s": round(st["guess_cpu_s"], 2),
                "build_cpu_s": round(st["build_cpu_s"], 2),
                "ipopt_cpu_s": round(st["solve_cpu_s"], 2),
                "torque_guess_iterations": st["guess"].get("torque_iterations"),
                "iterations": res.stats["iterations"],
                "rmsd_deg_max": round(max(rmsd_t.values()), 3),
                "rmsd_deg_worst": max(rmsd_t, key=rmsd_t.get),
                "track_rmsd_m": round(max(trk.values()), 4),
                "rmsd_deg_max_vs_tracked": round(math.degrees(max(
                    v for c, v in res.rmsd().items() if not c.endswith(("_tx", "_ty", "_tz")))), 3),
                "boot_Nm": args.boot_Nm, "reserve_hip_Nm": args.reserve_hip,
                "reserve_lumbar_Nm": args.reserve_lumbar,
                "actuator_share": res.stats["actuator_share"],
                "ocp_saturated": len(sat_ocp),
                "max_contraction_residual_exact_paths":
                    round(res.stats["max_contraction_residual_exact_paths"], 4)})
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
