"""The unmeasured ski of a one-plate trial (issue 13 item 5): its centre of pressure from the
moment left to it (analytic ski pose), and the fitted force and centre of pressure against the
twin's truth (the snow's force on the ski without a plate)."""
from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from skimsk.gap.effects_loads import HALF_WIDTH_M, InnerSkiShareEffect

ROOT = Path(__file__).resolve().parents[1]


def _prep(T=40, seed=2):
    """A ski pose rolled 40° about its long axis, 1 m below and beside the COM, a needed force
    of 700-900 N along the ski's base normal (a prep as InnerSkiShareEffect.prepare makes)."""
    rng = np.random.default_rng(seed)
    a = np.radians(40.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    Rt = np.repeat(R[None], T, 0)
    Fn = rng.uniform(700.0, 900.0, T)[:, None] * R[:, 2][None]
    o = np.repeat(np.array([[0.1, 0.35, -0.95]]), T, 0)
    return dict(phi=np.ones((1, T)), Fn=Fn, o=o, r0=o.copy(), ex=Rt[:, :, 0], ey=Rt[:, :, 1],
                Mres=np.zeros((T, 3)), xr=(-0.8, 0.8), f_min=10.0, body="ski_l", apex=0,
                inside=np.ones(T, bool), bw=700.0)


def test_centre_of_pressure_from_the_moment_left_to_the_ski():
    """A force w F_need at a known point of the ski's base (x fore-aft, y across): the moment it
    makes about the COM is the residual moment; the effect finds that point back exactly, and
    a point the moment would put beyond the tip is held at the running surface's end and
    flagged; a point 10 cm beside the centre line is held at the edge (4 cm) and flagged as
    such."""
    prep = _prep()
    T = prep["o"].shape[0]
    w = 0.3
    xy = np.c_[np.linspace(-0.4, 0.3, T), np.linspace(-0.02, 0.03, T)]
    p = prep["o"] + xy[:, :1] * prep["ex"] + xy[:, 1:] * prep["ey"]
    prep["Mres"] = np.cross(p - (prep["o"] - prep["r0"]), w * prep["Fn"])
    eff = InnerSkiShareEffect()
    F, p_fit, cop, off, M = eff.loads(prep, [w])
    assert np.allclose(cop, xy, atol=1e-9) and not off.any()
    assert np.allclose(p_fit, p, atol=1e-9)
    assert np.allclose(M, prep["Mres"], atol=1e-6)
    assert np.allclose(eff.contribution(prep, [w])[:, :3], -w * prep["Fn"])
    # a moment that needs the point 1.2 m ahead of the ski's middle: held at 0.8 m
    far = prep["o"] + 1.2 * prep["ex"]
    prep["Mres"] = np.cross(far - (prep["o"] - prep["r0"]), w * prep["Fn"])
    _, _, cop2, off2, _ = eff.loads(prep, [w])
    assert np.allclose(cop2[:, 0], 0.8) and np.all(np.abs(cop2[:, 1]) <= HALF_WIDTH_M)
    assert off2[:, 0].all() and not off2[:, 1].any()
    wide = prep["o"] + 0.1 * prep["ey"]
    prep["Mres"] = np.cross(wide - (prep["o"] - prep["r0"]), w * prep["Fn"])
    _, _, cop3, off3, _ = eff.loads(prep, [w])
    assert np.allclose(cop3[:, 1], HALF_WIDTH_M) and off3[:, 1].all() and not off3[:, 0].any()


def test_unmeasured_ski_against_the_twin_truth(tmp_path):
    """A twin trial (1.5 s, one plate on the right ski, the inner ski's share 0.2 at the apex
    with exponent 1.5, no drag): on the truth kinematics and the measured plate, the fitted
    [turn] course gives the unmeasured ski's force within 5 % (RMS of the difference over the
    RMS of the truth's ski force), its share at the apex within 0.03 of the truth's realized
    share, its centre of pressure within 2 cm fore-aft of the truth's (median over the loaded
    frames) and its moment about the COM within 10 % of the truth ski's."""
    from skimsk.config import load_setup
    from skimsk.dynamics.snow_loads import id_model_for_plates
    from skimsk.gap import GapCase, equal_windows
    from skimsk.gap.cli import _plate_load
    from skimsk.gap.fitting import Candidate, Problem, fit_set
    from skimsk.model import load_model
    from skimsk.trial import read_trial
    from skimsk.twin.effects import parse_effects
    from skimsk.twin.generate import generate, spec_from_setup, write_twin
    from skimsk.twin.truth import truth_loads, truth_motion, truth_toml, wrench
    spec = spec_from_setup(load_setup(ROOT / "skimsk" / "twin" / "setups" / "baseline.toml"))
    spec = replace(spec, duration_s=1.5, timing_iterations=0, effects=parse_effects(
        {"air_drag": {"enabled": False}, "inner_ski_share": {"share": 0.2, "exponent": 1.5}}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = write_twin(generate(spec), tmp_path / "one_plate")
        trial = read_trial(path)
        if [p.ski for p in trial.plates] != ["right"]:
            pytest.fail(f"the baseline twin should measure the right ski only: {trial.plates}")
        model = load_model(ROOT / "models" / "skier", ground_up="z")
        mot = truth_motion(path)
        t = mot.time_s
        inner = (t >= t[0] + 0.15) & (t <= t[-1] - 0.15)
        case = GapCase(id_model_for_plates(model, {"r"}), t, mot.q, mot.v, mot.a,
                       loads=(_plate_load(model, trial.plates[0]),),
                       windows=equal_windows(t[inner], 4))
        eff = InnerSkiShareEffect("turn")
        prep = eff.prepare(case)
        P = Problem(case.dynamic(), case.frame_window())
        x = fit_set(P, [Candidate(eff, prep)], (case.frame_window() >= 0).astype(float))[0]
        F, _, cop, _, M = eff.loads(prep, x)
    tl = truth_loads(path)
    W = np.stack([np.interp(t, tl["time"], c) for c in wrench(tl, "ski_l").T], 1)
    Wc = case.wrench_channels(W)                     # force, moment about com0
    ins = case.frame_window() >= 0
    rms = lambda X: float(np.sqrt(np.mean(np.sum(X[ins] ** 2, 1))))   # noqa: E731
    assert rms(F - Wc[:, :3]) < 0.05 * rms(Wc[:, :3])
    assert rms(M - Wc[:, 3:]) < 0.10 * rms(Wc[:, 3:]) + 2.0
    apex = truth_toml(path, "effects")["inner_ski_share"]["realized_at_apex"]
    assert abs(eff.named(x)["share"] - apex) < 0.03
    Rl, ol = prep["ex"], prep["o"]
    cop_true = np.stack([np.interp(t, tl["time"], tl[f"cop_l_{a}"]) for a in "xyz"], 1)
    x_true = np.sum((cop_true - ol) * Rl, 1)
    loaded = ins & (np.linalg.norm(F, axis=1) > 0.1 * case.body_weight_N)
    assert np.median(np.abs(cop[loaded, 0] - x_true[loaded])) < 0.02
