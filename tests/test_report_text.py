"""The report's generated text says what is true of each method; the summary draws leavers apart."""

from __future__ import annotations

import pytest

from bfr_qp.harness import report
from bfr_qp.harness.plots import LEAVES_A_RATIO, leaves_region, plot_summary


def entry(worst=1.0, outside=0, min_mu=0.02, mean_H=0.2, median=400e-6, ratio=None, near=0.1):
    return {
        "bounds": {"worst_ratio": worst, "steps_outside": outside},
        "joints": {
            "min_margin": min_mu,
            "min_margin_joint": 3,
            "mean_H": mean_H,
            "near_limit_fraction": near,
            "near_limit_time": 1.0,
        },
        "timing": {"step_time_median": median},
        "reductions": {"mean_H_reduction": None, "margin_reduction": None, "margin_ratio": ratio},
    }


def scenario(bounded):
    return {"scenario": {"region": {"bounded": bounded}}}


CONSTANT = scenario({"z": [-0.01, 0.01]})
KNOTS = scenario({"z": {"s": [0, 1], "lo": [-1, -1], "hi": [1, 1]}})


def test_step_time_sentence_is_true_of_each_method():
    classic = entry(median=400e-6)
    slow = entry(median=1200e-6)
    analytic = report._explain_step_time("bfr-analytic", slow, classic, CONSTANT)
    assert "3.0x" in analytic and "solves no QP" in analytic and "builds" not in analytic
    moving = report._explain_step_time("bfr-analytic", slow, classic, KNOTS)
    assert "solves no QP" in moving and "knot bounds at t and t + dt" in moving
    qp = report._explain_step_time("bfr-qp", slow, classic, CONSTANT)
    assert "builds a QP every step" in qp and "landing check" in qp
    clamp = report._explain_step_time("mink-clamp", slow, classic, CONSTANT)
    assert "mink's differential-IK QP" in clamp and "classic law solves no QP" in clamp
    assert report._explain_step_time("bfr-qp", entry(median=700e-6), classic, CONSTANT) is None


def test_margin_sentence_names_what_is_worse_and_what_is_better():
    classic = entry(min_mu=0.019, mean_H=0.2074)
    analytic = entry(min_mu=0.0126, mean_H=0.1966)
    analytic["reductions"]["mean_H_reduction"] = 1 - 0.1966 / 0.2074
    text = report._explain_margin("bfr-analytic", analytic, classic)
    assert "comes nearer a joint limit than classic" in text
    assert "although its mean H is lower" in text and "saturat" not in text
    worse_h = entry(min_mu=0.03, mean_H=0.25)
    worse_h["reductions"]["mean_H_reduction"] = 1 - 0.25 / 0.2074
    text = report._explain_margin("bfr-qp", worse_h, classic)
    assert "further from mid-range than classic on average" in text
    better = entry(min_mu=0.03, mean_H=0.19)
    better["reductions"]["mean_H_reduction"] = 0.08
    assert report._explain_margin("bfr-qp", better, classic) is None


def test_leaves_region_and_marks():
    assert leaves_region(entry(worst=0.99)) == "inside"
    assert leaves_region(entry(worst=1.00002, outside=3)) == "overshoot"
    assert leaves_region(entry(worst=LEAVES_A_RATIO * 1.001, outside=3)) == "leaves"
    assert report._mark(entry(worst=47.0, outside=10)) == " †"
    assert report._mark(entry(worst=1.00002, outside=1)) == " °"
    assert report._mark(entry()) == ""


@pytest.fixture
def results():
    classic = entry(min_mu=0.019, ratio=1.0, near=0.16)
    return {
        "methods": ["classic", "bfr-qp", "mink-soft"],
        "jobs": 1,
        "scenarios": {
            "a": {
                "methods": {
                    "classic": classic,
                    "bfr-qp": entry(min_mu=0.0225, ratio=0.0225 / 0.019, near=0.16),
                    "mink-soft": entry(worst=47.0, outside=1995, min_mu=0.21, ratio=11.2, near=0.0),
                }
            },
            "b": {"methods": {"classic": classic, "bfr-qp": entry(ratio=1.5, near=0.0)}},
        },
    }


def test_summary_section_tables_and_clip_note(results, tmp_path):
    md = "\n".join(report._summary_section(results, "summary.png"))
    assert "![summary](summary.png)" in md
    assert "| bfr-qp | 1.18 | 1.5 |" in md  # min mu / classic's: 0.0225 / 0.019
    assert "| mink-soft | 11.2 † | - |" in md  # leaves A: marked; no entry: "-"
    assert "| classic | 16% | 16% |" in md
    assert "made with `--no-video` or `--no-plots`). `make report`" in md
    results["clips"] = {"a": "clips/a.gif"}
    assert "Clips: one per scenario" in "\n".join(report._summary_section(results, "s.png"))
    assert report._clip_lines("a", "clips/a.gif")[0].endswith("(clips/a.gif)")
    assert report._clip_lines("b", None) == []
    assert (tmp_path / plot_summary(results, tmp_path)).stat().st_size > 10_000


def test_physics_caption_says_where_the_dynamics_come_from():
    assert "published inertials" in report._dynamics_source({"robot": "panda"})
    assert "published inertials" in report._dynamics_source({"robot": "iiwa14_mesh"})
    planar = report._dynamics_source({"robot": "planar3"})
    assert "published" not in planar and "`planar3` model file" in planar
