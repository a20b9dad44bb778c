"""A tracking simulation's files and summary (used by :func:`skimsk.tracking.turn.simulate_setup`,
the entry point of ``skimsk simulate SETUP`` and of the sweep: one setup -> one output folder).

The ACL force comes from the simulated motion and loads: inverse dynamics (skimsk.dynamics.id,
RNEA) of the simulated motion with the simulated snow wrenches and air drag gives the
intersegmental knee loads, which :func:`skimsk.knee.acl.acl_force` turns into the ACL force
(sagittal plane; the torque-driven skier has no muscle forces to add). Every file is written
atomically (skimsk._atomic); summary.json last, so its presence marks a finished run.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .._atomic import atomic_savefig, atomic_write_text

SIDES = ("r", "l")
TRANSLATIONS = ("_tx", "_ty", "_tz")


def _is_rot(c: str) -> bool:
    return not c.endswith(TRANSLATIONS)


def acl_from_result(model, res) -> tuple[dict, object]:
    """(side -> :class:`skimsk.knee.acl.AclForce`, the ID ``Loads``) of a
    :class:`skimsk.tracking.turn.TrackingResult` (module doc)."""
    from ..dynamics.id import inverse_dynamics, knee_loads
    from ..dynamics.loads import AirDrag, MeasuredForce
    from ..knee.acl import acl_force, knee_input_from_id
    o = res.options
    loads = [MeasuredForce(f"ski_{s}", res.time_s, res.ski_force_N[s], point_m=res.ski_cop_m[s],
                           torque_Nm=res.ski_free_moment_Nm[s][:, None] * _normals(model, res, s),
                           name=f"snow on ski_{s}") for s in SIDES]
    if o.cda_m2 > 0:
        loads.append(AirDrag(cda_m2=o.cda_m2, rho_kgpm3=o.rho_kgpm3))
    idl = inverse_dynamics(model, res.motion, loads, method="given")
    return {s: acl_force(knee_input_from_id(knee_loads(model, idl, s)), planes=("sagittal",))
            for s in SIDES}, idl


def _normals(model, res, side):
    import pinocchio as pin
    pm = model.pin_model
    d = pm.createData()
    fid = pm.getFrameId(f"ski_{side}")
    out = np.empty((len(res.time_s), 3))
    for k, q in enumerate(res.q):
        pin.framesForwardKinematics(pm, d, q)
        out[k] = d.oMf[fid].rotation[:, 2]
    return out


def summary(res, acl: dict | None = None, solve_s: float | None = None) -> dict:
    """The small JSON-able summary of a run (keys in docs/tracking.md)."""
    rm = res.rmsd()
    rot = {c: math.degrees(v) for c, v in rm.items() if _is_rot(c)}
    tr = res.track_rmsd_m()
    out_s = res.outside_side()
    in_s = "l" if out_s == "r" else "r"
    a = np.abs(res.excitation if res.activation is None else res.activation)
    st = res.stats
    return {
        "status": st["return_status"], "iterations": st["iterations"],
        "solve_s": round(float(solve_s if solve_s is not None else st["solve_cpu_s"]), 3),
        "solve_cpu_s": round(st["solve_cpu_s"], 3), "build_cpu_s": round(st["build_cpu_s"], 3),
        "guess_cpu_s": round(st.get("guess_cpu_s", 0.0), 3),
        "objective": st["objective"], "nodes": st["nodes"], "scheme": st["scheme"],
        "rmsd_deg": {c: round(v, 4) for c, v in rot.items()},
        "rmsd_deg_max": round(max(rot.values()), 4),
        "rmsd_translation_m": {c: round(v, 5) for c, v in rm.items() if not _is_rot(c)},
        "track_rmsd_m": round(max(tr.values()), 5),
        "track_rmsd_outside_m": round(tr[out_s], 5), "track_rmsd_inside_m": round(tr[in_s], 5),
        "outside": out_s,
        "mean_activation": round(float(np.mean(a)), 5), "peak_activation": round(float(a.max()), 5),
        "peak_acl_N": None if acl is None else round(float(max(acl[s].total_N.max()
                                                               for s in SIDES)), 2),
        "max_dynamics_residual": st["max_dynamics_residual"],
        "actuators": st.get("actuators", "torque"),
        **({"actuator_share": st["actuator_share"], "actuator_peak_Nm": st["actuator_peak_Nm"]}
           if "actuator_share" in st else {}),
    }


def _table(columns, t, data, in_degrees=False):
    from ..io import Table
    return Table(tuple(columns), np.asarray(t, float), np.asarray(data, float), {}, in_degrees)


def write_outputs(model, res, out_dir, acl=None, idl=None, extra=None) -> dict:
    """Write motion (.mot), loads, controls, ACL (.sto), IPOPT stats and plots into ``out_dir``
    (atomically); returns name -> path."""
    from ..io import write_mot, write_sto
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trans = {c for c in res.coordinates if not _is_rot(c)}
    p = {"motion": write_mot(out / "simulated.mot", res.motion, trans, "skimsk tracking"),
         "tracked": write_mot(out / "tracked.mot", type(res.motion)(
             res.coordinates, res.time_s, res.q_data), trans, "skimsk tracked data")}
    cols, data = [], []
    for s in SIDES:
        for nm, arr in (("force", res.ski_force_N[s]), ("cop", res.ski_cop_m[s])):
            cols += [f"ski_{s}_{nm}_{x}" for x in "xyz"]
            data.append(arr)
        cols.append(f"ski_{s}_free_moment")
        data.append(res.ski_free_moment_Nm[s][:, None])
    cols += [f"drag_force_{x}" for x in "xyz"] + [f"{c}_moment" for c in res.actuators]
    data += [res.drag_N, res.torque_Nm]
    p["loads"] = write_sto(out / "loads.sto", _table(cols, res.time_s, np.hstack(data)))
    p["controls"] = write_sto(out / "controls.sto", _table(
        [f"{c}_excitation" for c in res.actuators], res.time_s, res.excitation))
    if res.activation is not None:
        p["muscles"] = write_sto(out / "muscles.sto", _table(
            [f"{m}_{k}" for k in ("activation", "excitation", "tendon_force_N")
             for m in res.muscles], res.time_s,
            np.hstack([res.activation, res.muscle_excitation, res.muscle_force_N])))
    if idl is not None:
        p["joint_moments"] = write_sto(out / "inverse_dynamics.sto", _table(
            [f"{c}_force" if not _is_rot(c) else f"{c}_moment" for c in idl.coordinates],
            idl.time_s, idl.tau))
    if acl is not None:
        p["acl"] = write_sto(out / "acl.sto", _table(
            [f"acl_{s}_{k}" for s in SIDES for k in ("total_N", "sagittal_N", "flexion_deg")],
            res.time_s, np.column_stack([x for s in SIDES for x in (
                acl[s].total_N, acl[s].sagittal_N, np.degrees(acl[s].flexion_rad))])))
    stats = {**res.stats, **(extra or {})}
    p["stats"] = atomic_write_text(out / "ipopt_stats.json", json.dumps(stats, indent=1,
                                                                          default=str))
    p["plot"] = plot_tracking(res, out / "tracking.png")
    return p


def plot_tracking(res, path) -> Path:
    """Simulated vs tracked coordinates (deg, cm) and the ski forces, one PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(res.coordinates)
    cols = 5
    rows = math.ceil((n + 2) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.2 * rows), squeeze=False)
    t = res.time_s
    for i, c in enumerate(res.coordinates):
        ax = axs.flat[i]
        k = (100.0 if not _is_rot(c) else 180.0 / math.pi)
        ax.plot(t, k * res.q_data[:, i], "k--", lw=1, label="tracked")
        ax.plot(t, k * res.q[:, i], "C0", lw=1.2, label="simulated")
        ax.set_title(f"{c} ({'cm' if not _is_rot(c) else 'deg'})", fontsize=8)
        ax.tick_params(labelsize=7)
    axs.flat[0].legend(fontsize=7)
    for j, s in enumerate(SIDES):
        ax = axs.flat[n + j]
        ax.plot(t, np.linalg.norm(res.ski_force_N[s], axis=1), "C3")
        ax.set_title(f"|snow force| ski_{s} (N)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axs.flat)[n + 2:]:
        ax.axis("off")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)
    return Path(path)
