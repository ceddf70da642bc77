"""The QP pieces compose with plain mink (docs/conventions.md, section 4)."""

from __future__ import annotations

import mink
import numpy as np
import qpsolvers

from bfr_qp import (
    Circle,
    LinearTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    load_robot,
)
from bfr_qp.deviation import Frame
from bfr_qp.feedforward import step_feedforward
from bfr_qp.qp import DeviationCache, QPController, RegionLimit, TrackingTask

DT = 1e-3
REGION = Region.from_axes(
    tracked=["x", "y"],
    bounded={"z": (-0.01, 0.01), "rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)},
)


def _panda_circle():
    robot = load_robot("panda")
    conf = mink.Configuration(robot.model, robot.home)
    R0 = conf.data.site_xmat[robot.frame_id].reshape(3, 3).copy()
    p0 = conf.data.site_xpos[robot.frame_id].copy()
    path = NominalPath(
        Circle(p0 - [0.0, 0.1, 0.0], 0.1, start_direction=[0, 1, 0]),
        RotationAboutAxis(R0, [0, 0, 1], np.pi),
        LinearTiming(10.0),
    )
    return robot, conf, path


def test_region_limit_in_plain_solve_ik_satisfies_every_row():
    robot, conf, path = _panda_circle()
    model = robot.model
    frame = Frame(model, robot.frame_name, robot.frame_type)
    region_limit = RegionLimit(frame, path, REGION, gain=1.0)
    posture = mink.PostureTask(model, cost=1.0)
    # A posture target far from home pushes the frame to the region's bounds.
    posture.set_target(0.5 * (robot.lower + robot.upper) + 0.4 * (robot.upper - robot.lower))
    limits = [
        region_limit,
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, robot.velocity_limit_map()),
    ]
    q = robot.home.copy()
    worst = -np.inf
    active_steps = 0
    for k in range(1500):
        t = k * DT
        conf.update(q)
        region_limit.set_time(t)
        problem = mink.build_ik(conf, [posture], DT, limits=limits)
        dq = mink.solve_ik(conf, [posture], DT, "daqp", limits=limits) * DT
        # Same displacement as solving the built problem: nothing else changed.
        x = qpsolvers.solve_problem(problem, solver="daqp").x
        assert np.allclose(dq, x, atol=1e-12)
        worst = max(worst, float(np.max(problem.G @ dq - problem.h)))
        ineq = region_limit.compute_qp_inequalities(conf, DT)
        active_steps += int(np.any(ineq.h - ineq.G @ dq <= 1e-9))
        q = q + dq
    assert worst <= 1e-9, worst
    assert active_steps > 100  # the region rows did constrain the motion


def test_region_limit_has_no_rows_without_bounded_axes():
    robot, conf, path = _panda_circle()
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    limit = RegionLimit(
        frame, path, Region.from_axes(tracked=["x", "y", "z"], free=["rx", "ry", "rz"])
    )
    assert limit.compute_qp_inequalities(conf, DT).inactive
    one_sided = Region.from_axes(
        tracked=["x", "y", "z", "rx", "ry"], bounded={"rz": (-np.inf, 0.3)}
    )
    ineq = RegionLimit(frame, path, one_sided).compute_qp_inequalities(conf, DT)
    assert ineq.G.shape == (1, robot.nv)  # the infinite side gives no row


def test_deviation_computed_once_per_step_when_shared():
    robot, conf, path = _panda_circle()
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    cache = DeviationCache(frame, path)
    limit = RegionLimit(frame, path, REGION, cache=cache)
    tracking = TrackingTask(frame, path, REGION, kp=10.0, dt=DT, cache=cache)
    posture = mink.PostureTask(robot.model, cost=1e-2)
    posture.set_target(robot.home)
    q = robot.home.copy()
    for k in range(20):
        conf.update(q)
        limit.set_time(k * DT)
        tracking.set_time(k * DT)
        v = mink.solve_ik(
            conf,
            [posture],
            DT,
            "daqp",
            limits=[limit, mink.ConfigurationLimit(robot.model)],
            constraints=[tracking],
        )
        assert cache.evaluations == k + 1
        q = q + v * DT
    # Hard tracked rows read J_A dq = (-Kp delta_A - ff_A) dt with the step feedforward
    # ff = (delta(q, t + dt) - delta(q, t)) / dt shared with the law.
    conf.update(q)
    _, dev = cache.get(conf, 20 * DT)
    tracking.set_time(20 * DT)
    A = tracking.compute_jacobian(conf)
    b = -tracking.gain * tracking.compute_error(conf)
    ff = step_feedforward(dev, path, 20 * DT, DT)
    expected = -(10.0 * dev.delta[:2] + ff[:2]) * DT
    assert np.allclose(b, expected, rtol=0, atol=1e-15)
    # ... and the Jacobian of the step's prediction, J_delta at (q, t + dt).
    assert np.array_equal(A, cache.step_deviation(conf, 20 * DT, DT, "step").jacobian[:2])
    _, landed = DeviationCache(frame, path).get(conf, 21 * DT)
    assert np.abs(A - landed.jacobian[:2]).max() < 1e-12
    assert np.abs(A - dev.jacobian[:2]).max() > 1e-6  # the circle's frame turns


def test_all_tracked_tracking_task_matches_frame_task_on_still_target():
    robot = load_robot("panda")
    model = robot.model
    frame = Frame(model, robot.frame_name, robot.frame_type)
    conf = mink.Configuration(model, robot.home)
    q_goal = robot.home + np.array([0.2, -0.15, 0.1, 0.2, -0.1, 0.15, 0.1])
    conf.update(q_goal)
    R, p = frame.pose(conf.data)
    path = NominalPath.hold(R, p, 100.0)
    dt, kp = 0.01, 20.0
    tracking = TrackingTask(frame, path, Region.all_tracked(), kp=kp, dt=dt)
    frame_task = mink.FrameTask(robot.frame_name, "site", 1.0, 1.0, gain=kp * dt)
    frame_task.set_target(conf.get_transform_frame_to_world(robot.frame_name, "site"))
    limits = [mink.ConfigurationLimit(model)]
    finals = []
    for task, as_constraint in ((tracking, True), (tracking, False), (frame_task, False)):
        q = robot.home.copy()
        conf_k = mink.Configuration(model, q)
        for _ in range(400):
            conf_k.update(q)
            if as_constraint:
                v = mink.solve_ik(conf_k, [], dt, "daqp", limits=limits, constraints=[task])
            else:
                v = mink.solve_ik(conf_k, [task], dt, "daqp", limits=limits)
            q = q + v * dt
        conf_k.update(q)
        finals.append(frame.pose(conf_k.data))
    for R_k, p_k in finals:
        assert np.linalg.norm(p_k - p) < 1e-6
        assert np.linalg.norm(R_k - R) < 1e-6
    (Ra, pa), (Rb, pb) = finals[1], finals[2]
    assert np.linalg.norm(pa - pb) < 1e-6 and np.linalg.norm(Ra - Rb) < 1e-6


def test_controller_joint_box_equals_mink_limit_rows():
    robot, conf, path = _panda_circle()
    qp = QPController(robot, path, REGION, acceleration_limits=False)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.05, 0.95, robot.nq)
        qp.configuration.update(q)
        lb, ub, _ = qp.joint_box(q, DT)
        for limit in (qp.configuration_limit, qp.velocity_limit):
            ineq = limit.compute_qp_inequalities(qp.configuration, DT)
            n = robot.nv
            # Rows are [P; -P] dq <= [h_up; h_low]; the box must be inside both.
            assert np.all(ub <= ineq.h[:n] + 1e-15)
            assert np.all(-lb <= ineq.h[n:] + 1e-15)
        # and equal to the tighter of the two.
        cl = qp.configuration_limit.compute_qp_inequalities(qp.configuration, DT).h
        vl = qp.velocity_limit.compute_qp_inequalities(qp.configuration, DT).h
        assert np.allclose(ub, np.minimum(cl[:7], vl[:7]), atol=1e-15)
        assert np.allclose(-lb, np.minimum(cl[7:], vl[7:]), atol=1e-15)


def test_controller_with_extra_task_and_limit():
    robot, conf, path = _panda_circle()
    posture = mink.PostureTask(robot.model, cost=0.1)
    posture.set_target(robot.home)
    # Extra limit: joint 1 may not move faster than 0.05 rad/s.
    slow = mink.VelocityLimit(robot.model, {"joint1": 0.05})
    qp = QPController(
        robot,
        path,
        REGION,
        kn=5.0,
        extra_tasks=[posture],
        extra_limits=[slow],
        acceleration_limits=False,
    )
    q = robot.home.copy()
    for k in range(300):
        qp.configuration.update(q)
        step = qp.step(q, k * DT, DT)
        assert abs(step.qdot[0]) <= 0.05 + 1e-9
        assert step.info["status"] == "optimal"
        q = q + step.qdot * DT
    assert np.abs(step.deviation.delta[:2]).max() < 1e-4


def test_controller_rows_are_the_mink_pieces_own_numbers():
    """The rows the controller builds from its evaluation equal the pieces' mink API, bitwise.

    Tracked ``b`` (``TrackingTask.displacement_at`` vs ``-gain * compute_error``), the
    feedforward (``DeviationCache.feedforward_of`` vs ``feedforward``) and the objective
    (the shared Hessian ``W + damping I`` and ``c`` vs ``compute_qp_objective``), with and
    without a prediction error folded in.
    """
    robot, conf, path = _panda_circle()
    qp = QPController(robot, path, REGION, acceleration_limits=False, damping=1e-6)
    tracking = qp.tracking_task
    assert tracking is not None
    rng = np.random.default_rng(7)
    q = robot.home.copy()
    for k in range(5):
        t = 0.3 + k * DT
        q = q + rng.normal(scale=1e-3, size=robot.nq)
        step = qp.step(q, t, DT)
        dev = step.deviation
        ff = qp.cache.feedforward(qp.configuration, t, DT, "step", REGION.rotation)
        assert np.array_equal(qp.cache.feedforward_of(dev, t, DT, "step"), ff)
        for error in (None, rng.normal(scale=1e-6, size=6)):
            tracking.set_prediction_error(error)
            rate = ff if error is None else ff + error / DT
            b = -tracking.gain * tracking.compute_error(qp.configuration)
            assert np.array_equal(tracking.displacement_at(dev, rate), b)
            if error is not None:  # the rate and b formed by one kernel call: the same
                rate_c, b_c = tracking.corrected_displacement(dev, ff, error, DT)
                assert np.array_equal(rate_c, rate) and np.array_equal(b_c, b)
        H, c = qp.assembler.objective_terms(qp.configuration)
        H_ref, c_ref = qp.objective.compute_qp_objective(qp.configuration)
        H_ref.flat[:: robot.nv + 1] += 1e-6
        assert np.array_equal(H, H_ref) and np.array_equal(c, c_ref)
    # The shared Hessian is never written by a step (the solvers only read it).
    H_before = qp.assembler.objective_terms(qp.configuration)[0].copy()
    qp.step(q, 0.3 + 6 * DT, DT)
    assert np.array_equal(qp.assembler.objective_terms(qp.configuration)[0], H_before)


def test_a_new_weight_rebuilds_the_shared_hessian():
    robot, conf, path = _panda_circle()
    qp = QPController(robot, path, REGION, acceleration_limits=False, damping=0.0)
    qp.step(robot.home, 0.0, DT)
    W = np.diag(np.linspace(1.0, 2.0, robot.nv))
    qp.objective.weight = W
    H, c = qp.assembler.objective_terms(qp.configuration)
    target = qp.objective.target_displacement(qp.configuration.data.qpos)
    assert np.array_equal(H, W) and np.array_equal(c, -(W @ target))
