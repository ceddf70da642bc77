"""Tests of bfr_qp.simulation: sample count, Euler integration, recorded series."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bfr_qp.deviation import Frame
from bfr_qp.exceptions import InvalidConfigurationError, InvalidParameterError
from bfr_qp.law import AnalyticController
from bfr_qp.paths import Circle, LinearTiming, NominalPath, RotationAboutAxis
from bfr_qp.region import Region
from bfr_qp.robots import load_robot
from bfr_qp.simulation import Trajectory, simulate


@pytest.fixture(scope="module")
def controller() -> AnalyticController:
    robot = load_robot("panda")
    data = mujoco.MjData(robot.model)
    data.qpos[:] = robot.home
    mujoco.mj_kinematics(robot.model, data)
    R0, p0 = Frame(robot.model, "tool").pose(data)
    path = NominalPath(
        Circle(p0 + [0.0, -0.1, 0.0], 0.1, start_direction=[0, 1, 0]),
        RotationAboutAxis(R0, [0, 0, 1], np.pi),
        LinearTiming(1.0),
    )
    region = Region.from_axes(
        tracked=["x", "y"],
        bounded={"z": (-0.01, 0.01), "rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)},
    )
    return AnalyticController(robot, path, region)


def test_sample_count_and_times(controller: AnalyticController) -> None:
    traj = simulate(controller, controller.robot.home, 0.01)
    assert isinstance(traj, Trajectory)
    assert len(traj.t) == 101
    assert traj.dt == pytest.approx(0.01)
    assert np.allclose(traj.t, 0.01 * np.arange(101), atol=1e-12)
    assert traj.t[-1] == pytest.approx(1.0)
    n = 101
    assert traj.q.shape == (n, 7) and traj.qdot.shape == (n, 7)
    assert traj.delta.shape == (n, 6) and traj.lo.shape == (n, 6) and traj.hi.shape == (n, 6)
    assert traj.nominal_p.shape == (n, 3) and traj.nominal_R.shape == (n, 3, 3)
    assert traj.p.shape == (n, 3) and traj.step_time.shape == (n,)
    assert len(traj.info) == n
    assert np.all(traj.step_time > 0.0)
    short = simulate(controller, controller.robot.home, 0.01, duration=0.25, keep_info=False)
    assert len(short.t) == 26 and short.info == []


def test_q_integrates_qdot_exactly(controller: AnalyticController) -> None:
    dt = 0.002
    traj = simulate(controller, controller.robot.home, dt, duration=0.2)
    assert np.array_equal(traj.q[0], controller.robot.home)
    for k in range(len(traj.t) - 1):
        assert np.array_equal(traj.q[k + 1], traj.q[k] + traj.qdot[k] * dt)
    assert np.abs(traj.qdot).max() > 0.0


def test_recorded_series_are_the_controller_outputs(controller: AnalyticController) -> None:
    # Replaying single steps needs a memoryless controller: the drift correction
    # (AnalyticController(drift_correction=True), the default) carries one step of state.
    controller.drift_correction = False
    traj = simulate(controller, controller.robot.home, 0.01, duration=0.1)
    for k in (0, 5, 10):
        step = controller.step(traj.q[k], traj.t[k], 0.01)
        assert np.array_equal(step.qdot, traj.qdot[k])
        assert np.array_equal(step.deviation.delta, traj.delta[k])
        assert np.array_equal(step.bounds.lo, traj.lo[k])
        assert np.array_equal(step.bounds.hi, traj.hi[k])
        assert np.array_equal(step.nominal.p, traj.nominal_p[k])
        assert np.array_equal(step.nominal.R, traj.nominal_R[k])
        assert np.array_equal(step.deviation.p, traj.p[k])


def test_duration_longer_than_the_path_raises(controller: AnalyticController) -> None:
    with pytest.raises(InvalidParameterError, match="longer than the path"):
        simulate(controller, controller.robot.home, 0.01, duration=1.5)


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan])
def test_bad_dt_raises(controller: AnalyticController, dt: float) -> None:
    with pytest.raises(InvalidParameterError):
        simulate(controller, controller.robot.home, dt)


def test_duration_shorter_than_a_step_raises(controller: AnalyticController) -> None:
    with pytest.raises(InvalidParameterError, match="shorter than one step"):
        simulate(controller, controller.robot.home, 0.01, duration=0.004)


def test_bad_start_configuration_raises(controller: AnalyticController) -> None:
    with pytest.raises(InvalidConfigurationError):
        simulate(controller, np.zeros(6), 0.01)


def test_times_are_the_integration_times(controller: AnalyticController) -> None:
    """Sample k must be the state at k dt, which is where q[k] was integrated to.

    Fails on the current code when the duration is not a multiple of dt: with a 1 s
    path and dt = 0.6, n = round(1/0.6) = 2 steps integrate q to 1.2 s, but the last
    sample is labelled t = 1.0 (clipped) and the controller is evaluated there.
    """
    slow = AnalyticController(controller.robot, controller.path, controller.region, kp=1.0)
    traj = simulate(slow, controller.robot.home, 0.6)
    assert np.allclose(np.diff(traj.t), 0.6), traj.t
