"""RegionLimit alone in a plain mink.solve_ik loop keeps the promise (docs/qp.md, "The limit's memory").

Next to mink's own position-only FrameTask, PostureTask and CollisionAvoidanceLimit
(a capsule pair of the shipped Panda made collidable), with the limit's memory
(``set_last_integration``) and landing check (``check_landing``), region A is held to
the same order as :class:`~bfr_qp.qp.QPController` on the same case (both within 1e-8
of the bound width); first-order rows alone leave A by more than 1e-6 of the width.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np
import pytest

from bfr_qp import Circle, LinearTiming, NominalPath, Region, RotationAboutAxis, load_robot
from bfr_qp.coordinates import coordinate_excess
from bfr_qp.deviation import Frame
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.qp import QPController, RegionLimit

DT = 2e-3
CLEARANCE = 0.15
REGION = Region.from_axes(
    tracked=["x", "y", "z"], bounded={"rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)}
)


def _case(duration=3.0):
    robot = load_robot("panda")
    model = robot.model
    frame = Frame(model, robot.frame_name, robot.frame_type)
    R0, p0 = frame.pose(mink.Configuration(model, robot.home).data)
    path = NominalPath(
        Circle(p0 - [0.0, 0.1, 0.0], 0.1, start_direction=[0, 1, 0]),
        RotationAboutAxis(R0, [0, 0, 1], np.pi),
        LinearTiming(duration),
    )
    pair = []
    for name in ("link1", "link4"):  # shoulder and forearm capsules
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        geom = int(np.flatnonzero(model.geom_bodyid == body)[0])
        model.geom_contype[geom] = model.geom_conaffinity[geom] = 1
        pair.append(geom)
    posture = mink.PostureTask(model, cost=1e-2)
    posture.set_target(robot.lower + 0.8 * (robot.upper - robot.lower))
    collision = mink.CollisionAvoidanceLimit(
        model,
        [([pair[0]], [pair[1]])],
        minimum_distance_from_collisions=CLEARANCE,
        collision_detection_distance=CLEARANCE + 0.05,
    )
    return robot, frame, path, posture, collision, pair


def _distance(model, data, pair):
    return mujoco.mj_geomDistance(model, data, pair[0], pair[1], 1.0, np.zeros(6))


def _plain_loop(memory: bool, landing_check: bool):
    robot, frame, path, posture, collision, pair = _case()
    model = robot.model
    configuration = mink.Configuration(model, robot.home)
    limit = RegionLimit(frame, path, REGION)
    position = mink.FrameTask(robot.frame_name, robot.frame_type, 1.0, 0.0)
    limits = [
        limit,
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, robot.velocity_limit_map()),
        collision,
    ]
    worst, closest, resolves = 0.0, np.inf, 0
    n = int(round(path.duration / DT))
    for k in range(n + 1):
        t = k * DT
        nominal, dev = limit.cache.get(configuration, t)
        worst = max(worst, float(coordinate_excess(REGION, dev.delta, REGION.bounds()).max()))
        closest = min(closest, _distance(model, configuration.data, pair))
        if k == n:
            break
        limit.set_time(t)
        position.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.identity(), nominal.p))
        v = mink.solve_ik(configuration, [position, posture], DT, "daqp", limits=limits)
        for _ in range(4 if landing_check else 0):
            if limit.check_landing(v, DT):
                break
            resolves += 1
            v = mink.solve_ik(configuration, [position, posture], DT, "daqp", limits=limits)
        configuration.integrate_inplace(v, DT)
        if memory:
            limit.set_last_integration(v, DT)
    return worst, closest, resolves


def _controller_on_the_same_case():
    robot, frame, path, posture, collision, pair = _case()
    # The same problem as the plain loop, which has no acceleration limit (mink's
    # collision rows are not viable under one: docs/qp.md, acceleration limits).
    qp = QPController(
        robot,
        path,
        REGION,
        kp=10.0,
        kn=0.0,
        extra_tasks=[posture],
        extra_limits=[collision],
        acceleration_limits=False,
    )
    q = robot.home.copy()
    worst, closest = 0.0, np.inf
    for k in range(int(round(path.duration / DT))):
        step = qp.step(q, k * DT, DT)
        worst = max(worst, float(step.info["excess"].max()))
        closest = min(closest, _distance(robot.model, qp.configuration.data, pair))
        q = q + step.qdot * DT
    return worst, closest


def test_plain_mink_loop_holds_A_as_tightly_as_the_controller():
    first_order, _, _ = _plain_loop(memory=False, landing_check=False)
    memory_only, _, _ = _plain_loop(memory=True, landing_check=False)
    worst, closest, resolves = _plain_loop(memory=True, landing_check=True)
    controller, controller_closest = _controller_on_the_same_case()
    print(
        f"first order {first_order:.1e}, memory {memory_only:.1e}, "
        f"memory + landing check {worst:.1e} ({resolves} re-solves), "
        f"QPController {controller:.1e} (bound widths)"
    )
    assert first_order > 1e-6  # the failure the memory removes
    assert memory_only < first_order
    assert worst <= 1e-8 and controller <= 1e-8
    assert resolves > 0
    # mink's collision limit is active and held by both.
    for d in (closest, controller_closest):
        assert CLEARANCE - 1e-4 <= d <= CLEARANCE + 1e-3


# ------------------------------------------------------------------ the memory API
def _one_step_limit():
    robot, frame, path, *_ = _case()
    configuration = mink.Configuration(robot.model, robot.home)
    return robot, frame, path, configuration, RegionLimit(frame, path, REGION)


def test_memory_needs_a_solve_and_a_velocity_of_the_right_shape():
    robot, frame, path, configuration, limit = _one_step_limit()
    with pytest.raises(InvalidParameterError, match="compute_qp_inequalities"):
        limit.set_last_integration(np.zeros(robot.nv), DT)
    limit.compute_qp_inequalities(configuration, DT)
    with pytest.raises(InvalidParameterError, match="velocity"):
        limit.set_last_integration(np.zeros(robot.nv + 1), DT)
    with pytest.raises(InvalidParameterError, match="dt"):
        limit.set_last_integration(np.zeros(robot.nv), -1.0)


def test_rows_after_a_recorded_step_carry_that_steps_prediction_error():
    robot, frame, path, configuration, limit = _one_step_limit()
    rng = np.random.default_rng(7)
    v = rng.uniform(-1.0, 1.0, robot.nv)
    limit.set_time(0.0)
    limit.compute_qp_inequalities(configuration, DT)
    limit.set_last_integration(v, DT)
    configuration.integrate_inplace(v, DT)
    limit.set_time(DT)
    with_memory = limit.compute_qp_inequalities(configuration, DT)
    fresh = RegionLimit(frame, path, REGION)
    fresh.set_time(DT)
    first_order = fresh.compute_qp_inequalities(configuration, DT)
    assert np.array_equal(with_memory.G, first_order.G)
    # The rows differ by the prediction error of repeating the same step, e, found
    # by forward kinematics (h = bound - prediction: h_memory = h_first - sign e).
    probe = mink.Configuration(robot.model, configuration.q)
    probe.integrate_inplace(v, DT)
    _, here = fresh.cache.get(configuration, DT)
    landed = fresh._landed_delta(probe.q, 2 * DT)
    ff = fresh.cache.feedforward(configuration, DT, DT, "step")
    J = fresh.cache.step_deviation(configuration, DT, DT, "step").jacobian  # at t + dt
    error = landed - (here.delta + J @ (v * DT) + ff * DT)
    k = np.array([row[0] for row in limit.last_rows])
    sign = np.array([row[1] for row in limit.last_rows])
    X = REGION.bounded
    assert np.abs(error[X]).max() > 1e-7  # the correction is not trivial
    # No row is crossed by the guess here, so no arrival margin either.
    assert np.all(with_memory.G @ (v * DT) <= with_memory.h)
    assert np.allclose(with_memory.h, first_order.h - sign * error[X][k], rtol=0, atol=1e-15)
    # A jump (a state the step did not reach) gets the first-order rows again.
    configuration.update(configuration.q + 1e-3)
    fresh.cache.clear()
    jumped = limit.compute_qp_inequalities(configuration, DT)
    assert np.array_equal(jumped.h, fresh.compute_qp_inequalities(configuration, DT).h)


def test_check_landing_re_aims_a_step_that_lands_outside():
    robot, frame, path, configuration, limit = _one_step_limit()
    limit.set_time(0.0)
    rows = limit.compute_qp_inequalities(configuration, DT)
    assert limit.check_landing(np.zeros(robot.nv), DT)
    # A velocity along the rx row's Jacobian, long enough to leave rx <= 0.2.
    J = rows.G[0]
    v = J / (J @ J) * (rows.h[0] * 1.5) / DT
    assert not limit.check_landing(v, DT)
    re_aimed = limit.compute_qp_inequalities(configuration, DT)
    assert not np.array_equal(re_aimed.h, rows.h)
    limit.reset_memory()
    assert np.array_equal(limit.compute_qp_inequalities(configuration, DT).h, rows.h)


def test_within_bounds_is_the_array_formula():
    """``within_bounds`` and ``lands_inside`` give numpy's verdict (tolerance 1e-9 widths)."""
    from bfr_qp.qp.memory import LANDING_TOLERANCE, lands_inside, within_bounds

    rng = np.random.default_rng(11)
    lo = np.array([-0.01, -0.2, -np.inf])
    hi = np.array([0.01, 0.2, 0.3])
    width = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    tol = LANDING_TOLERANCE * width
    for _ in range(300):
        # Values near the bounds, within a few tolerances either side.
        value = np.where(rng.random(3) < 0.5, hi, np.where(np.isfinite(lo), lo, hi))
        value = value + rng.normal(scale=3.0, size=3) * tol
        expected = bool(np.all((value <= hi + tol) & (value >= lo - tol)))
        assert lands_inside(value, lo, hi) is expected
        margin = np.abs(rng.normal(scale=2.0, size=3)) * tol
        m = np.maximum(margin, tol)
        expected = bool(np.all((value <= hi - m) & (value >= lo + m)))
        assert within_bounds(value.tolist(), lo.tolist(), hi.tolist(), margin.tolist()) is expected
