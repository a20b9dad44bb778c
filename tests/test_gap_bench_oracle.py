"""The gap bench's identifiability oracle (bench/gap_bench_oracle.py): the withheld effect named
explains the held-out gap far above the null test's chance level when it is strong, and nothing
(below chance) when it is absent; the summary's added figures."""
from __future__ import annotations

import sys
import warnings

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
import gap_bench_oracle as O  # noqa: E402
import gap_bench_score as S  # noqa: E402

warnings.filterwarnings("ignore", category=UserWarning)
EFFECTS = ["air_drag", "gravity_tilt", "time_offset"]      # the null test's other candidates


@pytest.fixture(scope="module")
def skier():
    from skimsk.model import load_model
    return load_model(ROOT / "models" / "skier")


def test_named_strong_effect_is_identifiable_and_absent_one_is_not(skier):
    from skimsk.gap.synthetic import synthetic_case
    case, _ = synthetic_case(skier, withheld="air_drag", value=0.45, seed=3, duration_s=3.0)
    truth = {"air_drag": {"cda_m2": 0.45, "rho_kgpm3": case.air_density_kgpm3}}
    o = O.oracle(case, "single", ["air_drag"], truth, EFFECTS, n_null=9)
    assert o["identifiable"] is True
    assert o["oracle_explained"] > 0.8 > o["chance_level"] + 0.5
    # at the true c_dA (no fit) it explains as much as fitted, to the noise's share
    assert abs(o["oracle_explained_true"] - o["oracle_explained"]) < 0.05
    assert o["snr"] > 5
    # its chance level is the attribution's own null test when the truth ranks first there
    from skimsk.gap.attribution import attribute
    from skimsk.gap.effects import make_effects
    att = attribute(case, case.dynamic(), make_effects(EFFECTS), n_null=9, n_boot=2)
    assert att.ranked[0].label == "air_drag"
    assert o["null_level"] == pytest.approx(att.null_level, rel=1e-9, abs=1e-12)
    # the same diagnosis machinery on the null twin (same kinematics and noise, no drag)
    case0, _ = synthetic_case(skier, withheld=None, seed=3, duration_s=3.0)
    o0 = O.oracle(case0, "single", ["air_drag"], {"air_drag": {"cda_m2": 0.0}}, EFFECTS,
                  n_null=9)
    assert o0["identifiable"] is False
    assert o0["oracle_explained"] < 0.05 and o0["oracle_explained"] <= o0["chance_level"]
    assert o0["snr"] == 0.0
    n0 = O.oracle(case0, "null", [], {}, EFFECTS, n_null=9)
    assert n0["null_clean"] is True and n0["identifiable"] is None


def test_summary_counts_top1_over_identifiable_cases_only():
    def row(correct, ident, snr, true=("lift",)):
        return dict(kind="single", true=list(true), correct=correct, identifiable=ident,
                    snr=snr, param_err=[], shrink=0.5, selected=[], verdict="none",
                    by_group=False, other_body=False, oracle_explained=0.5, chance_level=0.1,
                    oracle={true[0]: {"snr": snr}})
    rows = [row(True, True, 12.0), row(False, True, 6.0), row(False, False, 1.0),
            row(False, False, 0.5, ("time_offset",))]
    s, table = S.summarize(rows, "dev")
    assert s["top1"] == 0.25 and s["top1_identifiable"] == 0.5 and s["n_identifiable"] == 2
    assert "top1 by SNR bin" in table and "snr <2" in table
    s2, _ = S.summarize([dict(r, identifiable=None) for r in rows], "dev")
    assert s2["top1_identifiable"] is None and s2["top1"] == 0.25
    assert [O.snr_bin(x) for x in (1.0, 3.0, 7.0, 20.0)] == ["<2", "2-5", "5-10", ">10"]
