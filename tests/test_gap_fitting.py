"""skimsk.gap.fitting's shared-work paths against the plain ones: the null test's batched scores
of normal-equation candidates (``cv_scores_linear``) equal one ``cv_score`` per surrogate."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from skimsk.gap import make_effects
from skimsk.gap.attribution import make_folds, prepare, surrogate
from skimsk.gap.fitting import (Linearized, Problem, cv_score, cv_scores_linear, fit_set,
                                fits_linear)
from skimsk.gap.synthetic import synthetic_case

from conftest import ROOT

warnings.filterwarnings("ignore", category=UserWarning)


@pytest.fixture(scope="module")
def problem():
    from skimsk.model import load_model
    case, _ = synthetic_case(load_model(ROOT / "models" / "skier"), duration_s=0.6)
    stage = case.dynamic()
    P = Problem(stage, case.frame_window())
    names = [w[0] for w in case.windows]
    P.win = np.array([names[i] if i >= 0 else "" for i in P.win], dtype=object)
    folds, fit = make_folds(case.windows)
    cands, _ = prepare(case, make_effects(), stage.stage)
    return P, folds, fit, cands


def test_batched_null_scores_equal_one_score_per_surrogate(problem):
    P, folds, fit, cands = problem
    rng = np.random.default_rng(2)
    Ys = np.stack([surrogate(P.Y, P.w, rng) for _ in range(3)])
    fw = P.frames(fit).astype(float)
    np.testing.assert_array_equal(P.frames(fit), np.isin(P.win, fit))
    tried = 0
    for c in cands:
        cl = c if c.basis is not None else Linearized(c, fit_set(P, [c], fw)[0])
        if not fits_linear(cl):
            continue
        ref = [cv_score(P, [cl], folds, Y)[0] for Y in Ys]
        np.testing.assert_allclose(cv_scores_linear(P, cl, folds, Ys), ref, rtol=0, atol=1e-10)
        tried += 1
    assert tried >= 3


@pytest.mark.parametrize("axis", ["linear", "log"])
def test_grid_refinement_closed_form_matches_bounded_scalar_search(axis):
    """The grid effects' refinement (an SS quadratic on each grid segment, minimized in closed
    form) finds the minimizer that scipy's bounded Brent search finds on each segment of the
    same objective (the contribution evaluated by the effects' own interpolation)."""
    from scipy.optimize import minimize_scalar
    from skimsk.gap.effects_loads import _interp_rows
    from skimsk.gap.fitting import _grid_refine
    rng = np.random.default_rng(5)
    grid = np.geomspace(2.0, 30.0, 9) if axis == "log" else np.linspace(-0.05, 0.05, 11)
    u = np.log(grid) if axis == "log" else grid
    T, C = 60, 4
    tab = rng.normal(size=(grid.size, T, C))
    scale = np.array([1.0, 2.0, 0.5, 3.0])
    sw = np.sqrt(rng.random((T, C)) * (rng.random((T, C)) > 0.2))
    for trial in range(12):
        # a residual minimized between two grid rows (or at a row, or at the ends)
        g0 = rng.uniform(u[0] - 0.2 * (u[1] - u[0]), u[-1])
        Y = -scale * _interp_rows(u, tab, g0) + 0.3 * rng.normal(size=(T, C))
        def ss(g, Y=Y):
            return float(np.sum((sw * (Y + scale * _interp_rows(
                u, tab, np.log(g) if axis == "log" else g))) ** 2))
        vals = np.array([ss(g) for g in grid])
        j = int(np.argmin(vals))
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
        ref, fref = grid[j], vals[j]
        for lo, hi in ((a, grid[j]), (grid[j], b)):     # each segment: one quadratic's minimum
            if hi > lo:
                r = minimize_scalar(ss, bounds=(lo, hi), method="bounded",
                                    options={"xatol": 1e-10 * (hi - lo)})
                if r.fun < fref:
                    ref, fref = r.x, r.fun
        x = _grid_refine(grid, axis, tab, sw, Y, scale, vals, j)
        assert a <= x <= b
        assert ss(x) <= ss(ref) * (1 + 1e-12) + 1e-12
        assert abs(x - ref) <= 1e-6 * (b - a)


def test_batched_grid_scores_equal_one_score_per_surrogate(problem):
    """The null test's batched scores of grid candidates (time_offset: grid search only;
    filter_mismatch: grid search + closed-form refinement) from per-frame terms equal one
    ``cv_score`` per surrogate."""
    from skimsk.gap.fitting import cv_scores_grid, fits_grid
    P, folds, _, cands = problem
    rng = np.random.default_rng(3)
    Ys = np.stack([surrogate(P.Y, P.w, rng) for _ in range(3)] + [P.Y])
    names = set()
    for c in cands:
        if not fits_grid(c):
            continue
        ref = [cv_score(P, [c], folds, Y)[0] for Y in Ys]
        np.testing.assert_allclose(cv_scores_grid(P, c, folds, Ys), ref, rtol=0, atol=1e-9)
        names.add(c.effect.name)
    assert {"time_offset", "filter_mismatch"} <= names
