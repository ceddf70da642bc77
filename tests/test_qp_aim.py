"""The aimed correction (docs/theory.md, "Aiming the correction"; beyond the paper).

``QPController(correction_order=p)`` feeds the region and tracked rows the extrapolation
of order ``p`` of the last steps' prediction errors instead of the last error itself
(``p = 0``, the default). Along a held bound the error changes smoothly, so the first
solve of a step lands inside A far more often and the landing check re-solves far less;
its acceptance test is unchanged, so the landings stay inside A to the same tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.qp import QPController
from bfr_qp.qp.memory import CORRECTION_ORDERS, CurvatureEstimate


def _held_run(order: int, seconds: float = 1.0) -> tuple[int, int, float]:
    """iiwa14_weld_narrowing (a bound held most of the time): (steps, re-solves, worst excess).

    The worst excess is the largest ``info["excess"]`` (bound widths, at each step's own
    ``(q, t)``) after the first 10 steps (the start may be outside A).
    """
    scenario = load_scenario("iiwa14_weld_narrowing")
    robot, path, region = scenario.build()
    gains = scenario.gains
    controller = QPController(
        robot, path, region, kp=gains["kp"], kn=gains["kn"], correction_order=order
    )
    assert controller.correction_order == order
    resolves = 0
    resolve = controller._resolve

    def counting(*args, **kwargs):
        nonlocal resolves
        resolves += 1
        return resolve(*args, **kwargs)

    controller._resolve = counting  # type: ignore[method-assign]
    dt = scenario.dt
    steps = int(round(seconds / dt))
    q = np.array(scenario.start, dtype=float)
    worst = 0.0
    for k in range(steps):
        step = controller.step(q, k * dt, dt)
        if k >= 10:
            worst = max(worst, float(np.max(step.info["excess"], initial=0.0)))
        q = q + step.qdot * dt
    return steps, resolves, worst


def test_the_aimed_correction_re_solves_far_less_on_a_held_bound():
    steps, plain, worst_plain = _held_run(0)
    assert steps == 250
    # The last error alone: most steps along the held bound (193 of 250) land outside by
    # 1e-9 to 3e-6 of the width (the error's change from step to step) and re-solve.
    assert plain >= 0.6 * steps
    for order in (1, 2):
        _, aimed, worst = _held_run(order)
        # Extrapolated, the first solve lands inside (or within the landing tolerance).
        assert aimed <= 3, (order, aimed)
        # The acceptance test is the same: every landing inside A to 1e-9 of the width.
        assert worst <= 1e-9 and worst_plain <= 1e-9


def test_the_aim_extrapolates_the_errors_of_steps_that_follow_each_other():
    _, _, region = load_scenario("panda_spray").build()
    rng = np.random.default_rng(3)
    e1, e2, e3, e4 = rng.normal(scale=1e-7, size=(4, 6))
    memory = CurvatureEstimate(region, 2)
    memory.record_step(np.full(7, 1e-3))
    assert memory.observe(e1) is e1  # no error before: the last error itself
    np.testing.assert_allclose(memory.observe(e2), 2 * e2 - e1, rtol=1e-14, atol=1e-22)
    np.testing.assert_allclose(memory.observe(e3), 3 * e3 - 3 * e2 + e1, rtol=1e-14, atol=1e-22)
    np.testing.assert_allclose(memory.observe(e4), 3 * e4 - 3 * e3 + e2, rtol=1e-14, atol=1e-22)
    # The miss the landing margin counts on is |aim| on the bounded coordinates (z, rx, ry).
    aim = 3 * e4 - 3 * e3 + e2
    assert memory.miss is not None
    np.testing.assert_allclose(memory.miss, np.abs(aim)[[2, 3, 4]], rtol=1e-14)
    # A step that does not follow (a jump, a new run) starts the extrapolation again.
    assert memory.observe(None) is None and memory.miss is None
    assert memory.observe(e1) is e1
    np.testing.assert_allclose(memory.observe(e2), 2 * e2 - e1, rtol=1e-14, atol=1e-22)
    # Order 0 is the last error itself, always.
    plain = CurvatureEstimate(region)
    assert plain.order == 0
    assert all(plain.observe(e) is e for e in (e1, e2, e3))


@pytest.mark.parametrize("order", [3, -1, 1.5, True, "2", None])
def test_a_bad_correction_order_is_refused_by_name(order):
    scenario = load_scenario("panda_spray")
    robot, path, region = scenario.build()
    with pytest.raises(InvalidParameterError, match="correction_order"):
        QPController(robot, path, region, correction_order=order)
    assert CORRECTION_ORDERS == (0, 1, 2)


def test_step_info_counts_the_landing_checks_and_solves():
    """``info["solves"]`` is 1 plus the re-solves; ``info["landing_checks"]`` the FK checks."""
    scenario = load_scenario("iiwa14_weld_narrowing")
    robot, path, region = scenario.build()
    controller = QPController(robot, path, region, kp=scenario.gains["kp"], kn=scenario.gains["kn"])
    calls = {"resolve": 0, "landing": 0}
    resolve, landing = controller._resolve, controller._landing_at

    def counting_resolve(*args, **kwargs):
        calls["resolve"] += 1
        return resolve(*args, **kwargs)

    def counting_landing(*args, **kwargs):
        calls["landing"] += 1
        return landing(*args, **kwargs)

    controller._resolve = counting_resolve  # type: ignore[method-assign]
    controller._landing_at = counting_landing  # type: ignore[method-assign]
    dt, q = scenario.dt, np.array(scenario.start, dtype=float)
    for k in range(125):
        before = dict(calls)
        step = controller.step(q, k * dt, dt)
        assert step.info["solves"] == 1 + calls["resolve"] - before["resolve"]
        assert step.info["landing_checks"] == calls["landing"] - before["landing"]
        # A re-solve follows a check that found the step outside; the last check passed
        # (or was the fifth): at most one check more than re-solves, never fewer.
        assert step.info["solves"] - 1 <= step.info["landing_checks"] <= step.info["solves"]
        q = q + step.qdot * dt
    assert calls["resolve"] > 0 and calls["landing"] > calls["resolve"]


def test_a_step_clear_of_every_bound_is_solved_once_unchecked():
    """planar3_polish's bounds are not approached on its first steps: 1 solve, no check.

    Only the first step of a run is checked (it lands inside): no curvature estimate yet.
    """
    scenario = load_scenario("planar3_polish")
    robot, path, region = scenario.build()
    controller = QPController(robot, path, region, kp=scenario.gains["kp"], kn=scenario.gains["kn"])
    dt, q = scenario.dt, np.array(scenario.start, dtype=float)
    for k in range(50):
        step = controller.step(q, k * dt, dt)
        assert (step.info["solves"], step.info["landing_checks"]) == (1, int(k == 0)), k
        q = q + step.qdot * dt
