"""The step feedforward's kernel (bfr_qp.feedforward): compiled == numpy path == formula."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bfr_qp import so3
from bfr_qp.compiled import numpy_path
from bfr_qp.feedforward import position_step_rate_into


def test_position_step_rate_compiled_equal_numpy_path_and_formula() -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        R_d = so3.exp(rng.normal(size=3))
        p, p_next, delta = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)
        dt = float(rng.uniform(1e-4, 1e-2))
        fast, slow = np.full(6, np.nan), np.full(6, np.nan)
        position_step_rate_into(R_d, p, p_next, delta, dt, fast)
        numpy_path(position_step_rate_into)(R_d, p, p_next, delta, dt, slow)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)
        expected = np.concatenate(((R_d.T @ (p - p_next) - delta[:3]) / dt, np.zeros(3)))
        np.testing.assert_allclose(fast, expected, rtol=1e-9, atol=1e-9)


def _two_controllers(name: str):
    """Two equal analytic controllers of scenario ``name`` (one per route), and its dt."""
    from bfr_qp.harness.scenarios import load_scenario
    from bfr_qp.law import AnalyticController

    scenario = load_scenario(name)
    robot, path, region = scenario.build()
    pair = [AnalyticController(robot, path, region) for _ in range(2)]
    return robot, path, pair, scenario.dt


def test_fixed_step_deviation_kernel_compiled_equal_numpy_path() -> None:
    """The fused kernel (deviation, then the step rate) = its numpy path, entry by entry."""
    from bfr_qp.deviation import Frame
    from bfr_qp.feedforward import _fixed_step_deviation

    robot, path, _, dt = _two_controllers("panda_spray")
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    data = mujoco.MjData(robot.model)
    rng = np.random.default_rng(5)
    for _ in range(10):
        data.qpos[:] = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.1, 0.9, robot.nq)
        mujoco.mj_kinematics(robot.model, data)
        mujoco.mj_comPos(robot.model, data)
        R, p = frame.pose(data)
        t = float(rng.uniform(0.0, path.duration - dt))
        nominal, p_next = path.sample(t), path.pose(t + dt)[1]
        args = (R, p, nominal.R, nominal.p, nominal.v, nominal.w, frame.jacobian(data), p_next)
        fast, slow = np.full(18 + 6 * robot.nv, np.nan), np.full(18 + 6 * robot.nv, np.nan)
        _fixed_step_deviation(*args, dt, fast)
        numpy_path(_fixed_step_deviation)(*args, dt, slow)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["panda_spray", "panda_rim_spin", "planar3_polish"])
def test_evaluate_step_equals_evaluate_then_step_model(name: str) -> None:
    """evaluate_step = evaluate, then step_model: the same numbers, bit for bit.

    Along the path and at its end (a step past it takes the derivative form), for a
    fixed nominal orientation (panda_spray: the fused kernel) and others.
    """
    robot, path, (fused, plain), dt = _two_controllers(name)
    rng = np.random.default_rng(7)
    times = [*rng.uniform(0.0, path.duration - dt, 6), path.duration - dt, path.duration]
    for t in (float(x) for x in times):
        q = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.2, 0.8, robot.nq)
        nominal, dev, bounds, ff, step = fused.evaluate_step(q, t, dt, "step")
        nominal_2, dev_2, bounds_2 = plain.evaluate(q, t)
        ff_2, step_2 = plain.step_model(dev_2, t, dt, "step")
        np.testing.assert_array_equal(nominal.p, nominal_2.p)
        assert bounds.lo.tolist() == bounds_2.lo.tolist()
        assert bounds.hi.tolist() == bounds_2.hi.tolist()
        np.testing.assert_array_equal(ff, ff_2)
        for a, b in ((dev, dev_2), (step, step_2)):
            for field in ("delta", "jacobian", "time_derivative", "R", "p"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
            assert a.chart == b.chart
            guess, guess_2 = a.step_guess, b.step_guess  # a tilt cone's; else None
            assert (guess is None) == (guess_2 is None)
            assert guess is None or guess.tolist() == guess_2.tolist()
        assert (step is dev) == (step_2 is dev_2)


def test_swing_twist_step_kernels_compiled_equal_numpy_path() -> None:
    """The turning nominal's kernels (chart angles of two nominals; two deviations and the
    step rate) = their numpy paths, entry by entry (1e-12)."""
    from bfr_qp.deviation import Frame
    from bfr_qp.feedforward import _chart_angles_pair, _swing_twist_step

    robot, path, _, dt = _two_controllers("panda_rim_spin")
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    data = mujoco.MjData(robot.model)
    rng = np.random.default_rng(11)
    for _ in range(10):
        data.qpos[:] = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.1, 0.9, robot.nq)
        mujoco.mj_kinematics(robot.model, data)
        mujoco.mj_comPos(robot.model, data)
        R, p = frame.pose(data)
        t = float(rng.uniform(0.0, path.duration - dt))
        a, b = path.sample(t), path.sample(t + dt)
        angles = _chart_angles_pair(R, a.R, b.R)
        np.testing.assert_allclose(
            angles, numpy_path(_chart_angles_pair)(R, a.R, b.R), rtol=1e-12, atol=1e-15
        )
        sx, sy, tau, sx1, sy1, tau1 = angles
        args = (R, p, a.R, a.p, a.v, a.w, b.R, b.p, b.v, b.w, frame.jacobian(data))
        floats = (sx, sy, tau, tau + 0.5, sx1, sy1, tau1, dt)
        size = 2 * (12 + 6 * robot.nv) + 6
        fast, slow = np.full(size, np.nan), np.full(size, np.nan)
        _swing_twist_step(*args, *floats, fast)
        numpy_path(_swing_twist_step)(*args, *floats, slow)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)
        n = 12 + 6 * robot.nv
        assert fast[5] == tau + 0.5  # the twist recorded
        np.testing.assert_array_equal(fast[2 * n :], (fast[n : n + 6] - fast[:6]) / dt)
