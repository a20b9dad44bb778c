"""The selection among near-collinear candidates and the pair completion (issue 13 items 1, 6, 7):
against twin truth (skimsk.gap.synthetic, the withheld loads written there, not by the effect
classes diagnosed) and an analytic chain."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import ROOT

from skimsk.gap import diagnose
from skimsk.gap.report import _reject_weak
from skimsk.gap.synthetic import synthetic_case


@pytest.fixture(scope="module")
def skier():
    from skimsk.model import load_model
    return load_model(ROOT / "models" / "skier")


def test_drag_and_plate_gain_pair_both_named(skier):
    """Drag withheld and both plates reading 6 % high vertically (gain written here on the
    twin's plate forces): the selection names both, each near its true value."""
    case, _ = synthetic_case(skier, withheld="air_drag", value=0.45, seed=21)
    loads = tuple(dataclasses.replace(ld, force_N=ld.force_N * np.array([1.0, 1.0, 1.06]))
                  for ld in case.loads)
    case = dataclasses.replace(case, loads=loads)
    rep = diagnose(case, ["air_drag", "plate_gain", "time_offset", "gravity_tilt"], n_boot=5)
    names = [e.split("[")[0] for e in rep.selected["effects"]]
    assert {"air_drag", "plate_gain"} <= set(names), rep.reason
    got = {e["name"]: e["params"] for e in rep.effects if e["selected"]}
    assert abs(got["air_drag"]["cda_m2"] - 0.45) / 0.45 < 0.10
    assert abs(np.atleast_1d(got["plate_gain"]["gain"])[-1] - 1.06) < 0.1 * 0.06


def test_single_effect_gets_no_spurious_partner(skier):
    """One withheld effect: nothing is added beside it (the second effect must explain the
    remainder above its chance level)."""
    case, _ = synthetic_case(skier, withheld="time_offset", value=0.02, seed=3)
    rep = diagnose(case, ["time_offset", "filter_mismatch", "air_drag", "gravity_tilt"], n_boot=5)
    assert rep.selected["effects"] == ["time_offset"], rep.reason


def _link(sel):
    return {"stage": "dynamic", "selected": list(sel), "gap_rms": 3.0, "noise_rms": 0.3,
            "explained": 0.9}


def test_rigid_remedy_that_worsens_an_axis_is_no_explanation():
    """A plate gain or a rigid mass is fixed on all six axes: when its re-run makes an axis
    worse beyond noise it is rejected; a remedy with a free time course (drag) is not."""
    info = {"heldout_shrink_counted": 0.5, "worsened_axes": [
        {"channel": "My", "rms_before": 5.7, "rms_after": 6.1, "mean_before": -4.0,
         "mean_after": -4.0, "unit": "N·m"}]}
    rigid, drag = [_link(["segment_inertia[torso]"])], [_link(["air_drag"])]
    _reject_weak(rigid, info)
    _reject_weak(drag, info)
    assert rigid[0]["selected"] == [] and "My" in rigid[0]["rejected_why"]
    assert drag[0]["selected"] == ["air_drag"]
    clean = [_link(["plate_gain[all]"])]
    _reject_weak(clean, dict(info, worsened_axes=[]))
    assert clean[0]["selected"] == ["plate_gain[all]"]
