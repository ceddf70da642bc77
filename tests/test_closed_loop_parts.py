"""``tools/closed_loop_parts.py``: the closed loop's step split into parts (nothing timed).

The tool's figures are times and are not asserted; what is pinned is that its timers change
no trajectory, that the parts of a step add up without overlapping, and that every wrapped
callable is put back.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import bfr_qp.law

TOOL = Path(__file__).resolve().parents[1] / "tools" / "closed_loop_parts.py"
_spec = importlib.util.spec_from_file_location("closed_loop_parts", TOOL)
assert _spec is not None and _spec.loader is not None
closed_loop_parts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(closed_loop_parts)


def test_parts_add_up_and_timers_change_no_trajectory() -> None:
    law_parts = bfr_qp.law.law_parts
    result = closed_loop_parts.measure("iiwa14_weld_narrowing", seconds=0.5, repeats=1)
    assert result["trajectories_equal"]
    assert bfr_qp.law.law_parts is law_parts  # put back
    assert result["steps"] == 125
    for method, table in (
        ("classic", closed_loop_parts.CLASSIC_PARTS),
        ("bfr-qp", closed_loop_parts.QP_PARTS),
    ):
        parts = result["parts"][method]
        assert result["kept_steps"][method] + result["dropped_steps"][method] == 125
        top = [label for label, _, parent in table if parent is None]
        assert all(parts[label] > 0.0 for label in top), parts  # each part ran and was timed
        # The top-level parts are disjoint stretches of the step: what is left is >= 0.
        assert parts["rest"] >= 0.0
        assert abs(sum(parts[label] for label in top) + parts["rest"] - parts["total"]) < 1e-12
        for label, _, parent in table:
            if parent is not None:  # a nested part lies inside its parent
                assert 0.0 < parts[label] <= parts[parent]
    # A held bound is re-solved on some of the narrowing's first 0.5 s.
    assert result["parts"]["bfr-qp"]["re-solves"] > 0.0


def test_table_lists_every_part() -> None:
    result = closed_loop_parts.measure("planar3_polish", seconds=0.05, repeats=1)
    text = closed_loop_parts.table(result)
    for label, _, _ in (*closed_loop_parts.QP_PARTS, *closed_loop_parts.CLASSIC_PARTS):
        assert label in text
    assert "WARNING" not in text


def test_correction_order_reaches_the_qp() -> None:
    """``--correction-order 2`` runs the QP with that order: its run differs, classic's not."""
    from bfr_qp.harness.scenarios import load_scenario

    scenario = load_scenario("iiwa14_weld_narrowing")
    plain = closed_loop_parts._lockstep(scenario, 0.5, None)
    aimed = closed_loop_parts._lockstep(scenario, 0.5, None, order=2)
    assert (plain["q"]["classic"] == aimed["q"]["classic"]).all()
    # Another aim, the same task: the two runs part by micro-radians (5.8e-6 rad at 0.5 s).
    assert 0.0 < abs(plain["q"]["bfr-qp"] - aimed["q"]["bfr-qp"]).max() < 1e-4
