"""QPController with hard acceleration limits (docs/qp.md, "Acceleration limits and viability")."""

from __future__ import annotations

import dataclasses

import mink
import numpy as np
import pytest

from bfr_qp import Circle, LinearTiming, NominalPath, Region, RotationAboutAxis, load_robot
from bfr_qp.coordinates import coordinate_excess
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.qp import STATUSES, QPController

DT = 0.004
REGION = Region.from_axes(
    tracked=["x", "y"],
    bounded={"z": (-0.01, 0.01), "rx": (-0.1, 0.1), "ry": (-0.1, 0.1)},
    free=["rz"],
)


def _circle(robot, duration=4.0):
    R0, p0 = robot.frame_pose(robot.home)
    return NominalPath(
        Circle(p0 + np.array([0.0, -0.1, 0.0]), 0.1, start_direction=[0, 1, 0]),
        RotationAboutAxis(R0, [0, 0, 1], np.pi),
        LinearTiming(duration),
    )


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def test_on_by_default_when_the_robot_has_limits(panda):
    path = _circle(panda)
    assert QPController(panda, path, REGION).acceleration_limit is not None
    assert QPController(panda, path, REGION, acceleration_limits=False).acceleration_limit is None
    iiwa = load_robot("iiwa14")
    assert QPController(iiwa, _circle(iiwa), REGION).acceleration_limit is None
    with pytest.raises(InvalidParameterError, match="braking_share"):
        QPController(panda, path, REGION, braking_share=1.5)
    with pytest.raises(InvalidParameterError, match="qdot"):
        QPController(panda, path, REGION).reset(qdot=np.ones(3))


def test_first_step_from_rest_and_after_reset(panda):
    a = panda.acceleration_limits
    qp = QPController(panda, _circle(panda), REGION, kn=20.0)
    first = qp.step(panda.home, 0.0, DT)
    assert np.all(np.abs(first.qdot) <= a * DT * (1 + 1e-9))
    free = QPController(panda, _circle(panda), REGION, kn=20.0, acceleration_limits=False)
    assert np.max(np.abs(free.step(panda.home, 0.0, DT).qdot) / (a * DT)) > 2.0
    # From a given velocity: the next one within a_max dt of it, and the state follows.
    v = np.array([0.2, -0.1, 0.0, 0.3, 0.0, -0.2, 0.4])
    qp.reset(qdot=v)
    np.testing.assert_array_equal(qp.acceleration_limit.qdot_prev, v)
    step = qp.step(panda.home, 0.0, DT)
    assert np.all(np.abs(step.qdot - v) <= a * DT * (1 + 1e-9))
    np.testing.assert_array_equal(qp.acceleration_limit.qdot_prev, step.qdot)
    qp.reset()
    np.testing.assert_array_equal(qp.acceleration_limit.qdot_prev, np.zeros(7))


def test_panda_circle_within_every_limit(panda):
    """The spinning circle: every step within a_max dt, bounds and joint limits held."""
    a = panda.acceleration_limits
    path = _circle(panda)
    qp = QPController(panda, path, REGION, kn=20.0)
    q = panda.home.copy()
    prev = np.zeros(7)
    worst_acc = worst_excess = 0.0
    statuses = []
    n = int(round(path.duration / DT))
    for k in range(n):
        step = qp.step(q, k * DT, DT)
        statuses.append(step.info["status"])
        worst_acc = max(worst_acc, float(np.max(np.abs(step.qdot - prev) / (a * DT))))
        worst_excess = max(
            worst_excess, float(coordinate_excess(REGION, step.deviation.delta, step.bounds).max())
        )
        q = q + step.qdot * DT
        prev = step.qdot
        assert np.all(q >= panda.lower - 1e-9) and np.all(q <= panda.upper + 1e-9)
    assert worst_acc <= 1.0 + 1e-6
    assert worst_acc > 0.999  # the limit is used
    assert worst_excess <= 1e-6
    # From rest on a moving nominal only the first steps give up hard tracking.
    first_optimal = statuses.index("optimal")
    assert first_optimal <= 15 and set(statuses[first_optimal:]) == {"optimal"}


def test_a_start_that_cannot_stop_brakes_at_full_deceleration(panda):
    """The clip rule: too fast for the distance left, the joint brakes as hard as allowed."""
    a = panda.acceleration_limits
    q = panda.home.copy()
    q[0] = panda.upper[0] - 1e-3
    qdot0 = np.zeros(7)
    qdot0[0] = 2.0  # needs 2^2 / (2 * 15) = 0.13 rad to stop
    qp = QPController(panda, _circle(panda), REGION, kn=0.0)
    qp.reset(qdot=qdot0)
    step = qp.step(q, 0.0, DT)
    assert step.info["joint_box_clipped"] == ["joint1"]
    assert step.info["status"] in STATUSES
    assert step.qdot[0] == pytest.approx(2.0 - a[0] * DT, abs=1e-9)
    assert np.all(np.abs(step.qdot - qdot0) <= a * DT * (1 + 1e-9))


def test_joint_box_is_never_empty(panda):
    """Random q (some beyond limits) and random previous velocities: lb <= ub, inside the acceleration box."""
    rng = np.random.default_rng(7)
    qp = QPController(panda, _circle(panda), REGION)
    acc = qp.acceleration_limit
    span = panda.upper - panda.lower
    for _ in range(300):
        q = panda.lower + span * rng.uniform(-0.05, 1.05, 7)
        qdot = rng.normal(0.0, 2.0, 7)
        acc.set_previous_velocity(qdot)
        J = rng.normal(size=(2, 7)) if rng.uniform() < 0.5 else None
        lb, ub, parts = qp.joint_box(q, DT, J)
        lo, hi = parts["joint_acceleration"]
        assert np.all(lb <= ub)
        assert np.all(lb >= lo - 1e-15) and np.all(ub <= hi + 1e-15)


def test_assumed_limits_on_the_iiwa(panda):
    """dataclasses.replace gives a robot without published limits some; the QP enforces them."""
    iiwa = dataclasses.replace(load_robot("iiwa14"), acceleration_limits=np.full(7, 10.0))
    qp = QPController(iiwa, _circle(iiwa), REGION, kn=20.0)
    step = qp.step(iiwa.home, 0.0, DT)
    assert np.all(np.abs(step.qdot) <= 10.0 * DT * (1 + 1e-9))


def test_clip_kernels_equal_their_numpy_functions():
    """The kernels of :class:`AccelerationLimit` against their numpy functions (1e-12 relative)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.qp.acceleration_limit import _acceleration_box, _clipped_box
    from bfr_qp.viability import joint_viable_box

    rng = np.random.default_rng(31)
    for _ in range(100):
        n = int(rng.integers(1, 9))
        q = rng.uniform(-1.2, 1.2, n)
        lower = np.where(rng.random(n) < 0.2, -np.inf, -np.ones(n))
        upper = np.where(rng.random(n) < 0.2, np.inf, np.ones(n))
        decel = rng.uniform(0.0, 20.0, n)
        a = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(1.0, 20.0, n))
        low, high = -rng.uniform(0.0, 0.02, n), rng.uniform(0.0, 0.02, n)
        qdot = rng.uniform(-2.0, 2.0, n)
        args = (q, lower, upper, decel, 0.004, low, high, qdot, a)
        rows_ref, rows_got = np.full((7, n), np.nan), np.full((7, n), np.nan)
        ref = numpy_path(_clipped_box)(*args, rows_ref)
        got = _clipped_box(*args, rows_got)
        np.testing.assert_allclose(rows_got, rows_ref, rtol=1e-12, atol=0.0)
        assert got == ref and ref[1]
        # the rows are the viable box, the acceleration box and the clip of the box
        np.testing.assert_array_equal(
            rows_ref[0:2], np.stack(joint_viable_box(q, lower, upper, decel, 0.004))
        )
        np.testing.assert_allclose(
            rows_ref[2:4],
            np.stack([qdot * 0.004 - a * 0.004**2, qdot * 0.004 + a * 0.004**2]),
            rtol=1e-12,
        )
        lo = np.minimum(np.maximum(np.maximum(low, rows_ref[0]), rows_ref[2]), rows_ref[3])
        np.testing.assert_array_equal(rows_ref[4], lo)
        assert ref[0] == int(rows_ref[6].sum())
        for x, y in zip(
            _acceleration_box(qdot, a, 0.004), numpy_path(_acceleration_box)(qdot, a, 0.004)
        ):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0.0)


def test_tracked_clip_kernel_equals_its_numpy_function_and_the_two_step_clip():
    """``_tracked_clipped_box`` (one call) = ``_clipped_box`` of ``joint_deceleration`` (1e-12)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.qp.acceleration_limit import _clipped_box, _tracked_clipped_box
    from bfr_qp.viability import joint_deceleration

    rng = np.random.default_rng(32)
    for _ in range(100):
        n = int(rng.integers(2, 9))
        q = rng.uniform(-1.2, 1.2, n)
        lower = np.where(rng.random(n) < 0.2, -np.inf, -np.ones(n))
        upper = np.where(rng.random(n) < 0.2, np.inf, np.ones(n))
        a = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(1.0, 20.0, n))
        JA = rng.standard_normal((int(rng.integers(0, n)), n))
        share = float(rng.uniform(0.1, 1.0))
        low, high = -rng.uniform(0.0, 0.02, n), rng.uniform(0.0, 0.02, n)
        qdot = rng.uniform(-2.0, 2.0, n)
        args = (q, lower, upper, JA, share, 0.004, low, high, qdot, a)
        rows_ref, rows_got, rows_two = (np.full((7, n), np.nan) for _ in range(3))
        ref = numpy_path(_tracked_clipped_box)(*args, rows_ref)
        got = _tracked_clipped_box(*args, rows_got)
        assert got == ref
        np.testing.assert_allclose(rows_got, rows_ref, rtol=1e-12, atol=0.0)
        decel = joint_deceleration(a, JA if JA.shape[0] else None, share)
        two_step = _clipped_box(q, lower, upper, decel, 0.004, low, high, qdot, a, rows_two)
        assert ref[1] and ref[0] == two_step[0]
        np.testing.assert_allclose(rows_ref, rows_two, rtol=1e-12, atol=0.0)


def test_clip_with_tracked_rows_equals_clip_with_their_deceleration():
    """JointBox's one-call clip (tracked rows given) = :meth:`clip` with ``joint_deceleration``."""
    from bfr_qp.qp import AccelerationLimit
    from bfr_qp.viability import joint_deceleration

    panda = load_robot("panda")
    model = panda.model
    limit = AccelerationLimit(model, np.full(model.nv, 10.0))
    rng = np.random.default_rng(33)
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    for trial in range(30):
        q = rng.uniform(lo, hi)
        limit.reset(rng.uniform(-1.0, 1.0, model.nv))
        lb, ub = -rng.uniform(0.0, 0.01, model.nv), rng.uniform(0.0, 0.01, model.nv)
        JA = rng.standard_normal((int(rng.integers(0, 4)), model.nv))
        tracked = None if trial % 5 == 0 else JA
        got = limit._clip_tracked(q, DT, lb, ub, tracked, 0.5)
        got_viable, got_clipped = limit.last_viable, limit.last_clipped
        decel = joint_deceleration(limit.acceleration, tracked, 0.5)
        ref = limit.clip(q, DT, lb, ub, decel)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(got_viable, limit.last_viable, rtol=1e-12, atol=1e-300)
        np.testing.assert_array_equal(got_clipped, limit.last_clipped)
    with pytest.raises(InvalidParameterError, match="share"):
        limit._clip_tracked(q, DT, lb, ub, np.ones((1, model.nv)), 0.0)


def test_clipped_joint_box_kernel():
    """``clipped_joint_box`` (one call) = its numpy path (1e-12) = ``joint_box`` then the clip."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.qp import AccelerationLimit
    from bfr_qp.qp.assembly import JointBox, clipped_joint_box, joint_box

    panda = load_robot("panda")
    model = panda.model
    limit = AccelerationLimit(model, np.full(model.nv, 10.0))
    joint_box_of = JointBox(mink.ConfigurationLimit(model, gain=0.95), None, limit)
    rng = np.random.default_rng(21)
    lower, upper = model.jnt_range[:, 0].copy(), model.jnt_range[:, 1].copy()
    for trial in range(30):
        q = rng.uniform(lower - 0.05, upper + 0.05)
        limit.reset(rng.uniform(-1.0, 1.0, model.nv))
        vel = rng.uniform(0.001, 0.01, model.nv)
        JA = rng.standard_normal((int(rng.integers(0, 4)), model.nv))
        tracked = None if trial % 5 == 0 else JA
        q_dof, JA_k, share = limit._clip_inputs(q, tracked, 0.5)
        np.testing.assert_array_equal(q_dof, q)  # every dof of the Panda has viability rows
        table = joint_box_of.limit_table(-vel, vel)
        outs = []
        for kernel in (numpy_path(clipped_joint_box), clipped_joint_box):
            out = np.empty((11, model.nv))
            outs.append((kernel(q, table, JA_k, limit.qdot_prev, 0.95, share, DT, out), out))
        assert outs[0][0] == outs[1][0] >= 0
        np.testing.assert_allclose(outs[0][1], outs[1][1], rtol=1e-12, atol=1e-300)
        clipped, out = outs[0]
        box = np.empty((4, model.nv))
        joint_box(q, table[:5], 0.95, box)
        np.testing.assert_array_equal(out[:4], box)
        lb, ub = limit._clip_tracked(q, DT, box[0], box[1], tracked, 0.5)
        np.testing.assert_allclose(out[8], lb, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(out[9], ub, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(out[4:6], limit.last_viable, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(out[6:8], limit.acceleration_box(DT), rtol=1e-12, atol=1e-300)
        assert np.flatnonzero(out[10]).tolist() == limit.last_clipped.tolist()
        assert clipped == limit.last_clipped.size


def test_joint_box_parts_follow_the_step(panda):
    """The box's parts (read when asked for) are this step's, whatever the limit does next."""
    qp = QPController(panda, _circle(panda), REGION)
    acc = qp.acceleration_limit
    rng = np.random.default_rng(5)
    q = panda.lower + (panda.upper - panda.lower) * rng.uniform(0.1, 0.9, 7)
    qdot = rng.normal(0.0, 0.5, 7)
    acc.set_previous_velocity(qdot)
    lb, ub, parts = qp.joint_box(q, DT)
    assert list(parts) == [
        "joint_position",
        "joint_velocity",
        "joint_viability",
        "joint_acceleration",
    ]
    lo, hi = parts["joint_acceleration"]
    assert not lo.flags.writeable and not hi.flags.writeable
    np.testing.assert_array_equal(lo, qdot * DT - acc.acceleration * DT * DT)
    np.testing.assert_array_equal(parts["joint_viability"][0], acc.last_viable[0])
    acc.set_previous_velocity(-qdot)
    qp.joint_box(q + 0.01, DT)  # the next evaluation leaves the first one's parts alone
    np.testing.assert_array_equal(lo, qdot * DT - acc.acceleration * DT * DT)
    assert np.all(lb <= ub)


def test_objective_and_clipped_box_kernel():
    """``objective_and_clipped_box`` = its numpy path (1e-12) = the three kernels, bit for bit."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.joint_limits import JointLimitPotential, joint_limit_gradient
    from bfr_qp.qp import AccelerationLimit
    from bfr_qp.qp.assembly import JointBox, clipped_joint_box, objective_and_clipped_box
    from bfr_qp.qp.tracking_task import tracked_rows

    panda = load_robot("panda")
    model = panda.model
    potential = JointLimitPotential(model)
    limit = AccelerationLimit(model, np.full(model.nv, 10.0))
    box_of = JointBox(mink.ConfigurationLimit(model, gain=0.95), None, limit)
    rng = np.random.default_rng(8)
    lower, upper = model.jnt_range[:, 0].copy(), model.jnt_range[:, 1].copy()
    for _ in range(20):
        q = rng.uniform(lower - 0.05, upper + 0.05)
        limit.reset(rng.uniform(-1.0, 1.0, model.nv))
        vel = rng.uniform(0.001, 0.01, model.nv)
        JA = rng.standard_normal((int(rng.integers(0, 4)), model.nv))
        gain = rng.uniform(0.0, 5.0, model.nv)
        table = box_of.limit_table(-vel, vel)
        grad = (potential.indices, potential.middle, potential._half_width_squared, gain, DT)
        rest = (table, JA, limit.qdot_prev, 0.95, 0.5, DT)
        axes = np.sort(rng.choice(6, size=int(rng.integers(0, 4)), replace=False)).astype(np.int64)
        delta, rate = rng.normal(size=6), rng.normal(size=6)
        rows = (delta, rate, axes, rng.uniform(0.1, 1.0, axes.size), 10.0, -0.01)
        results = []
        for kernel in (numpy_path(objective_and_clipped_box), objective_and_clipped_box):
            c, out, b = np.empty(model.nv), np.empty((11, model.nv)), np.empty(axes.size)
            results.append((kernel(q, *grad, *rest, c, out, *rows, b), c, out, b))
        (k_py, c_py, out_py, b_py), (k_nb, c_nb, out_nb, b_nb) = results
        assert k_py == k_nb
        np.testing.assert_allclose(c_nb, c_py, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(out_nb, out_py, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(b_nb, b_py, rtol=1e-12, atol=1e-300)
        c_ref, out_ref, b_ref = np.empty(model.nv), np.empty((11, model.nv)), np.empty(axes.size)
        numpy_path(joint_limit_gradient)(q, *grad, c_ref)
        assert numpy_path(clipped_joint_box)(q, *rest, out_ref) == k_py
        numpy_path(tracked_rows)(*rows, b_ref)
        np.testing.assert_array_equal(c_py, c_ref)
        np.testing.assert_array_equal(out_py, out_ref)
        np.testing.assert_array_equal(b_py, b_ref)
        np.testing.assert_array_equal(c_py, potential.scaled_gradient(q, gain, DT))


def test_assembled_objective_and_box_by_one_call_equal_the_two(panda):
    """The default QP's objective and box (one kernel call) = objective_terms and compute."""
    qp = QPController(panda, _circle(panda), REGION)
    assembler, acc = qp.assembler, qp.acceleration_limit
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = panda.lower + (panda.upper - panda.lower) * rng.uniform(0.05, 0.95, 7)
        qdot = rng.normal(0.0, 0.5, 7)
        qp.step(q, 0.5, DT)  # sets dt, gains and the Hessian memo
        qp.configuration.update(q)
        JA = rng.standard_normal((2, 7))
        acc.set_previous_velocity(qdot)
        dev, rate = qp.evaluate_step(q, 0.5, DT, qp.feedforward)[4], rng.normal(size=6)
        fused = assembler._objective_and_box(qp.configuration, DT, JA, (dev, rate))
        assert fused is not None
        H, c, box, b = fused
        np.testing.assert_array_equal(b, qp.tracking_task.displacement_at(dev, rate))
        assert assembler._objective_and_box(qp.configuration, DT, JA)[3] is None
        H_ref, c_ref = assembler.objective_terms(qp.configuration)
        box_ref = qp.box.compute(qp.configuration, DT, JA)
        assert H is H_ref
        np.testing.assert_array_equal(c, c_ref)
        np.testing.assert_array_equal(box.lb, box_ref.lb)
        np.testing.assert_array_equal(box.ub, box_ref.ub)
        np.testing.assert_array_equal(box.clipped, box_ref.clipped)
        assert list(box.parts) == list(box_ref.parts)
        for key in box.parts:
            np.testing.assert_array_equal(box.parts[key], box_ref.parts[key])


def test_objective_and_joint_box_kernel_and_route(panda):
    """Without acceleration limits: the one call = its numpy path = the three kernels,
    and the assembler's route = objective_terms, compute and displacement_at, bit for bit."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.qp.assembly import objective_and_joint_box

    qp = QPController(panda, _circle(panda), REGION, acceleration_limits=False)
    assembler, task = qp.assembler, qp.tracking_task
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = panda.lower + (panda.upper - panda.lower) * rng.uniform(0.05, 0.95, 7)
        qp.step(q, 0.5, DT)
        qp.configuration.update(q)
        dev, rate = qp.evaluate_step(q, 0.5, DT, qp.feedforward)[4], rng.normal(size=6)
        JA = dev.jacobian[task.row_index]
        fused = assembler._objective_and_box(qp.configuration, DT, JA, (dev, rate))
        assert fused is not None
        H, c, box, b = fused
        H_ref, c_ref = assembler.objective_terms(qp.configuration)
        box_ref = qp.box.compute(qp.configuration, DT, JA)
        assert H is H_ref
        np.testing.assert_array_equal(c, c_ref)
        np.testing.assert_array_equal(b, task.displacement_at(dev, rate))
        np.testing.assert_array_equal(box.lb, box_ref.lb)
        np.testing.assert_array_equal(box.ub, box_ref.ub)
        assert list(box.parts) == list(box_ref.parts)
        for key in box.parts:
            np.testing.assert_array_equal(box.parts[key], box_ref.parts[key])
        potential = qp.objective.potential
        vel_lb, vel_ub = qp.box.velocity_part(qp.configuration, DT)
        table = qp.box._limits(vel_lb, vel_ub)
        grad = (q, potential.indices, potential.middle, potential._half_width_squared)
        rows = (dev.delta, rate, task._axes_int, task._kp_ratio, task.kp_ref, -task.gain)
        outs = []
        for kernel in (numpy_path(objective_and_joint_box), objective_and_joint_box):
            c_k, box_k, b_k = np.empty(7), np.empty((4, 7)), np.empty(task.k)
            gains = qp.objective.gains
            kernel(*grad, gains, DT, table, 0.95, c_k, box_k, *rows, b_k)
            outs.append((c_k, box_k, b_k))
        for x, y in zip(outs[0], outs[1], strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-300)
        np.testing.assert_array_equal(outs[0][0], c_ref)
        np.testing.assert_array_equal(outs[0][1][0], box_ref.lb)
        np.testing.assert_array_equal(outs[0][2], b)
