"""The load-side effects' building blocks against analytic cases: the B-spline basis of the
free share course, and a remedy judged per axis (issue 13 items 5 and 7)."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from skimsk.dynamics.loads import PlateForce
from skimsk.gap.effects_loads import _bspline_basis
from skimsk.gap.report import _judged_per_axis


def test_bspline_basis_is_a_partition_of_unity():
    s = np.linspace(0.0, 1.0, 201)
    for n in (4, 6, 9):
        B = _bspline_basis(s, n)
        assert B.shape == (n, s.size)
        assert np.allclose(B.sum(axis=0), 1.0)
        assert np.all(B >= -1e-12)
        # a quadratic (degree < 4) is reproduced exactly by a least-squares fit
        y = 0.3 - 0.8 * s + 0.5 * s ** 2
        coef = np.linalg.lstsq(B.T, y, rcond=None)[0]
        assert np.allclose(B.T @ coef, y, atol=1e-10)


def test_remedy_judged_on_every_axis():
    """Force axis x better, moment axis z worse beyond its floor (RMS 1 -> 3 with floor 1), axis
    y's signed mean moved off zero by 2 floors: both reported; the counted shrink is the
    attributable sum in units of each axis's floor."""
    axes = [dict(channel="Fx", unit="N", rms_before=10.0, rms_after=2.0, mean_before=0.0,
                 mean_after=0.0),
            dict(channel="Fy", unit="N", rms_before=3.0, rms_after=3.0, mean_before=0.0,
                 mean_after=2.0),
            dict(channel="Mz", unit="N·m", rms_before=1.0, rms_after=3.0, mean_before=0.0,
                 mean_after=0.0)]
    out = _judged_per_axis(axes, np.array([1.0, 1.0, 1.0]))
    assert [w["channel"] for w in out["worsened_axes"]] == ["Fy", "Mz"]
    A_b = (100 - 1) + (9 - 1) + 0.0
    A_a = (4 - 1) + (9 - 1) + (9 - 1)
    assert out["heldout_shrink_counted"] == pytest.approx(1 - np.sqrt(A_a / A_b))
    assert np.isnan(_judged_per_axis(axes, None)["heldout_shrink_counted"])


def test_remedy_loads_are_no_instruments():
    """A load a remedy added (``gap_*``) is neither calibrated, shifted nor filtered as a plate:
    the per-load effects see the plates only."""
    from types import SimpleNamespace
    from skimsk.dynamics.loads import MeasuredForce
    from skimsk.gap.effects_loads import PlateGainEffect
    t = np.linspace(0.0, 1.0, 11)
    F = np.ones((t.size, 3))
    plates = [PlateForce(n, pin.SE3.Identity(), t, F, 0 * F, name=n) for n in ("plate_r", "plate_l")]
    arm = MeasuredForce("torso", t, F, name="gap_arm_posture")
    case = SimpleNamespace(loads=tuple(plates) + (arm,))
    labels = [e.label for e in PlateGainEffect().instances(case)]
    assert labels == ["plate_gain[plate_r]", "plate_gain[plate_r,scale]", "plate_gain[plate_l]",
                      "plate_gain[plate_l,scale]", "plate_gain[all]", "plate_gain[all,scale]"]
    assert [ld.name for ld in PlateGainEffect().instances(case)[-1].which] == ["plate_r", "plate_l"]


def test_a_weak_selection_is_no_explanation():
    """A selection explaining 30 % of a gap twice its noise floor (40 % of the part above the
    floor) is rejected; 60 % of a gap ten times the floor is kept; a dynamic selection whose
    re-run is worse counted per axis is rejected."""
    from skimsk.gap.report import _reject_weak

    def link(stage, E, g, n):
        return {"stage": stage, "selected": ["x"], "explained": E, "gap_rms": g, "noise_rms": n}

    weak, good = link("kinematic", 0.3, 2.0, 1.0), link("dynamic", 0.6, 10.0, 1.0)
    _reject_weak([weak, good], {"heldout_shrink_counted": 0.2})
    assert weak["selected"] == [] and weak["rejected"] == ["x"] and "40%" in weak["rejected_why"]
    assert good["selected"] == ["x"]
    worse = link("dynamic", 0.9, 10.0, 1.0)
    _reject_weak([worse], {"heldout_shrink_counted": -0.1})
    assert worse["selected"] == [] and "worse" in worse["rejected_why"]
