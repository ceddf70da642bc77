"""AccelerationLimit (bfr_qp.qp.acceleration_limit): rows by hand, state, clip rule, plain mink."""

from __future__ import annotations

import math

import mink
import numpy as np
import pytest

from bfr_qp import load_robot
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.qp import QPController
from bfr_qp.qp.acceleration_limit import AccelerationLimit
from bfr_qp.viability import max_viable_displacement

DT = 0.001


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def test_rows_by_hand_far_from_the_limits(panda):
    a = panda.acceleration_limits  # 15, 7.5, 10, 12.5, 15, 20, 20 rad/s^2
    limit = AccelerationLimit(panda.model, a)
    qdot = np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.4, 1.0])
    limit.set_previous_velocity(qdot)
    conf = mink.Configuration(panda.model)
    conf.update(panda.home)
    ineq = limit.compute_qp_inequalities(conf, DT)
    assert ineq.G.shape == (14, 7)
    np.testing.assert_array_equal(ineq.G, np.vstack([np.eye(7), -np.eye(7)]))
    # Joint 1: dq <= 0.1 * 1e-3 + 15 * 1e-6 = 1.15e-4 and -dq <= -1e-4 + 1.5e-5.
    assert ineq.h[0] == pytest.approx(1.15e-4, abs=1e-16)
    assert ineq.h[7] == pytest.approx(-0.85e-4, abs=1e-16)
    np.testing.assert_allclose(ineq.h[:7], qdot * DT + a * DT**2, atol=1e-16)
    np.testing.assert_allclose(ineq.h[7:], -qdot * DT + a * DT**2, atol=1e-16)


def test_rows_near_a_limit_are_viable(panda):
    a = panda.acceleration_limits
    limit = AccelerationLimit(panda.model, a)
    q = panda.home.copy()
    q_max = panda.model.jnt_range[0, 1]
    q[0] = q_max - 0.01  # 0.01 rad from the upper limit of joint 1
    limit.set_previous_velocity(np.r_[0.53, np.zeros(6)])
    conf = mink.Configuration(panda.model)
    conf.update(q)
    ineq = limit.compute_qp_inequalities(conf, DT)
    c = 15.0 * DT**2
    viable = float(max_viable_displacement(0.01, c))
    # n = 36 (1.5e-5 * 36 * 37 / 2 = 9.99e-3 <= 0.01 < 1.5e-5 * 37 * 38 / 2):
    # 0.01 / 37 + 1.5e-5 * 36 / 2.
    assert viable == pytest.approx(0.01 / 37 + 1.5e-5 * 18, rel=1e-12)
    assert 0.53e-3 + c > viable
    assert ineq.h[0] == pytest.approx(viable, rel=1e-12)  # the viability row is tighter
    assert limit.last_clipped.size == 0
    # Without viability only the acceleration row.
    plain = AccelerationLimit(panda.model, a, viable=False, qdot=np.r_[0.5, np.zeros(6)])
    assert plain.compute_qp_inequalities(conf, DT).h[0] == pytest.approx(0.5e-3 + c)


def test_clip_rule_from_a_state_that_cannot_stop(panda):
    a = panda.acceleration_limits
    q = panda.home.copy()
    q[0] = panda.model.jnt_range[0, 1] - 1e-4
    limit = AccelerationLimit(panda.model, a, qdot=np.r_[2.0, np.zeros(6)])
    lb, ub = limit.clip(q, DT)
    # Too fast to stop: the joint brakes at full deceleration (both ends on the edge).
    edge = 2.0 * DT - 15.0 * DT**2
    assert lb[0] == pytest.approx(edge) and ub[0] == pytest.approx(edge)
    assert limit.last_clipped.tolist() == [0]
    assert np.all(lb <= ub)


def test_step_velocity_is_kept_as_a_copy_and_checked():
    # The QP controller's handover: the limit keeps its own copy of the step's velocity
    # (later writes to the returned qdot do not reach it), read-only to readers; a
    # non-finite velocity set from outside is refused, naming qdot.
    robot, path, region = load_scenario("panda_spray").build()
    controller = QPController(robot, path, region)
    limit = controller.acceleration_limit
    assert limit is not None
    result = controller.step(robot.home, 0.0, DT)
    assert np.abs(result.qdot).max() > 0.0
    qdot = result.qdot.copy()
    np.testing.assert_array_equal(limit.qdot_prev, qdot)
    result.qdot[:] = 9.0
    np.testing.assert_array_equal(limit.qdot_prev, qdot)
    with pytest.raises(ValueError):
        limit.qdot_prev[0] = 1.0
    lo, hi = limit.acceleration_box(DT)
    a = limit.acceleration
    np.testing.assert_allclose(lo, qdot * DT - a * DT**2, rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(hi, qdot * DT + a * DT**2, rtol=0.0, atol=1e-15)
    with pytest.raises(InvalidParameterError, match="qdot"):
        limit.set_previous_velocity(np.full(7, math.nan))


def test_state_reset_and_validation(panda):
    limit = AccelerationLimit(panda.model, {"joint2": 7.5})
    assert limit.indices.tolist() == [1]
    np.testing.assert_array_equal(limit.qdot_prev, np.zeros(7))
    limit.set_previous_velocity(np.ones(7))
    np.testing.assert_array_equal(limit.qdot_prev, np.ones(7))
    limit.reset()
    np.testing.assert_array_equal(limit.qdot_prev, np.zeros(7))
    limit.reset(qdot=np.full(7, 0.5))
    np.testing.assert_array_equal(limit.qdot_prev, np.full(7, 0.5))
    with pytest.raises(ValueError):
        limit.qdot_prev[0] = 1.0
    with pytest.raises(InvalidParameterError, match="qdot"):
        limit.set_previous_velocity(np.ones(3))
    with pytest.raises(InvalidParameterError, match="qdot"):
        limit.set_previous_velocity(np.full(7, math.nan))
    with pytest.raises(InvalidParameterError, match="accelerations"):
        AccelerationLimit(panda.model, np.ones(3))
    with pytest.raises(InvalidParameterError, match="accelerations"):
        AccelerationLimit(panda.model, -np.ones(7))
    with pytest.raises(InvalidParameterError, match="unknown joint"):
        AccelerationLimit(panda.model, {"nope": 1.0})
    empty = AccelerationLimit(panda.model, np.full(7, math.inf))
    conf = mink.Configuration(panda.model)
    assert empty.compute_qp_inequalities(conf, DT).inactive


def test_composes_in_plain_mink(panda):
    """solve_ik with a FrameTask far away: every step within a_max dt, limits held."""
    model = panda.model
    a = panda.acceleration_limits
    conf = mink.Configuration(model)
    conf.update(panda.home)
    task = mink.FrameTask("tool", "site", position_cost=1.0, orientation_cost=1.0)
    target = conf.get_transform_frame_to_world("tool", "site")
    task.set_target(mink.SE3.from_translation(np.array([0.0, 0.25, -0.1])) @ target)
    accel = AccelerationLimit(model, a)
    limits = [
        mink.ConfigurationLimit(model, gain=1.0),
        mink.VelocityLimit(model, panda.velocity_limit_map()),
        accel,
    ]
    dt = 0.004
    first = mink.solve_ik(conf, [task], dt, "daqp", limits=limits[:2])
    assert np.max(np.abs(first) / (a * dt)) > 10.0  # without it: a jump
    worst = 0.0
    qdot_prev = np.zeros(7)
    for _ in range(150):
        qdot = mink.solve_ik(conf, [task], dt, "daqp", limits=limits, primal_tol=1e-12)
        worst = max(worst, float(np.max(np.abs(qdot - qdot_prev) / (a * dt))))
        conf.integrate_inplace(qdot, dt)
        accel.set_previous_velocity(qdot)
        qdot_prev = qdot
        assert np.all(conf.q >= model.jnt_range[:, 0] - 1e-9)
        assert np.all(conf.q <= model.jnt_range[:, 1] + 1e-9)
    assert worst <= 1.0 + 1e-6
    assert worst > 0.99  # the limit was active
    # The task still converges under the limit.
    err = task.compute_error(conf)
    assert np.linalg.norm(err[:3]) < 0.05


def test_previous_velocity_is_copied_and_checked_on_every_path(panda):
    """Float arrays (the usual, cheaply checked case), lists and other dtypes alike."""
    limit = AccelerationLimit(panda.model, panda.acceleration_limits)
    qdot = np.linspace(-1.0, 1.0, 7)
    limit.set_previous_velocity(qdot)
    qdot[0] = 5.0  # the limit keeps its own copy
    assert limit.qdot_prev[0] == -1.0
    limit.set_previous_velocity([0.1] * 7)
    np.testing.assert_array_equal(limit.qdot_prev, np.full(7, 0.1))
    limit.set_previous_velocity(np.arange(7, dtype=np.float32))
    assert limit.qdot_prev.dtype == np.float64
    # Finite values whose sum overflows are accepted; inf and NaN anywhere are not.
    huge = np.full(7, 1e308)
    limit.set_previous_velocity(huge)
    np.testing.assert_array_equal(limit.qdot_prev, huge)
    for bad in (math.inf, -math.inf, math.nan):
        value = np.zeros(7)
        value[3] = bad
        with pytest.raises(InvalidParameterError, match="qdot"):
            limit.set_previous_velocity(value)
    with pytest.raises(InvalidParameterError, match="qdot"):
        limit.set_previous_velocity(np.zeros((7, 1)))
    # The acceleration box follows each new previous velocity.
    limit.set_previous_velocity(np.ones(7))
    lo, hi = limit.acceleration_box(DT)
    np.testing.assert_array_equal(lo, DT - panda.acceleration_limits * DT * DT)
    limit.set_previous_velocity(np.zeros(7))
    np.testing.assert_array_equal(
        limit.acceleration_box(DT)[1], panda.acceleration_limits * DT * DT
    )
