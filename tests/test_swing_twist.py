"""The swing-twist chart (bfr_qp.swing_twist, docs/conventions.md, section 9) and the tilt cone.

Numbers asserted: the chart's rate matrix and the deviation's ``J_delta`` and
``d_t(delta)`` in the chart against central finite differences to 1e-6 (at tilt 0,
with the twist beyond +-pi and after several turns); its agreement with the rotation
vector for small rotations (first order, with the stated second-order term); the twist
unwrapped over several turns in a controller, the step feedforward and ``delta_at``;
the tilt coordinate's value, feedforward and row against finite differences; errors on
bad input.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from bfr_qp import (
    AnalyticController,
    FixedPoint,
    Line,
    LinearTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    load_robot,
    metrics,
    so3,
    swing_twist,
)
from bfr_qp.controller import DeviationController
from bfr_qp.coordinates import (
    bounded_coordinates,
    coordinate_bounds,
    coordinate_excess,
    coordinate_names,
    coordinate_values,
    tilt_row,
)
from bfr_qp.deviation import Frame, compute_deviation, deviation_from_pose
from bfr_qp.exceptions import InvalidRegionError
from bfr_qp.feedforward import step_feedforward
from bfr_qp.harness.scenarios import ScenarioError, build_region
from bfr_qp.qp import QPController

H = 1e-6
TOL = 1e-6
ROBOTS = ("panda", "iiwa14")
CONE = Region.from_axes(
    tracked=["x", "y"],
    bounded={"z": (-0.01, 0.01)},
    free=["rz"],
    rotation="swing_twist",
    tilt_cone=0.2,
)

# (s_x, s_y, tau): tilt 0, small tilt on both sides of the series switch, large tilt,
# twist beyond +-pi and after several turns.
CHARTS = [
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 4.0),
    (0.0, 0.0, -6 * math.pi - 0.7),
    (3e-4, -5e-4, 2.0),
    (2e-3, 1e-3, -3.5),
    (0.3, -0.2, 3.3),
    (-1.1, 1.7, 6 * math.pi + 2.9),
    (0.05, 0.1, -4 * math.pi + 0.1),
]


@pytest.mark.parametrize("chi", CHARTS)
def test_chart_round_trip_and_unwrapping(chi):
    chi = np.array(chi)
    E = swing_twist.rotation(chi)
    # Any reference within pi of the twist recovers it, whatever the number of turns.
    for offset in (-3.0, -1.0, 0.0, 1.0, 3.0):
        back = swing_twist.chart(E, chi[2] + offset)
        assert np.abs(back - chi).max() < 1e-12
    wrapped = swing_twist.chart(E)
    assert -math.pi < wrapped[2] <= math.pi
    assert abs(math.remainder(wrapped[2] - chi[2], 2 * math.pi)) < 1e-12
    assert np.abs(swing_twist.rotation(wrapped) - E).max() < 1e-12
    # The swing is perpendicular to z and its norm is the tilt of the axis.
    tilt = math.acos(np.clip(E[2, 2], -1.0, 1.0))
    assert abs(math.hypot(*back[:2]) - tilt) < 1e-7


@pytest.mark.parametrize("chi", CHARTS)
def test_rate_matrix_against_finite_differences(chi):
    chi = np.array(chi)
    E = swing_twist.rotation(chi)
    M = swing_twist.rate_matrix(chi)
    fd = np.empty((3, 3))
    for i in range(3):
        w = np.zeros(3)
        w[i] = H
        plus = swing_twist.chart(E @ so3.exp(w), chi[2])
        minus = swing_twist.chart(E @ so3.exp(-w), chi[2])
        fd[:, i] = (plus - minus) / (2 * H)
    assert np.abs(M - fd).max() < TOL


def test_small_rotations_agree_with_the_rotation_vector_to_first_order():
    rng = np.random.default_rng(3)
    for _ in range(20):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        for eps in (1e-1, 1e-2, 1e-3):
            chi = eps * direction
            phi = so3.log(swing_twist.rotation(chi))
            # Equal to first order; the second-order term is 1/2 tau (s_y, -s_x, 0).
            assert np.abs(phi - chi).max() <= eps**2
            second = 0.5 * chi[2] * np.array([chi[1], -chi[0], 0.0])
            assert np.abs(phi - chi - second).max() <= 0.5 * eps**3
    # At 0 the rate matrices agree (both the identity).
    assert np.array_equal(swing_twist.rate_matrix(np.zeros(3)), np.eye(3))


def _kinematics(model, q):
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data


def _spinning_path(R, p, chi, t, duration=4.0, angle=7.0):
    """Line + spin about the local z axis with ``R_d(t)^T R = rotation(chi)`` at ``t``."""
    s = t / duration
    R0 = R @ swing_twist.rotation(chi).T @ so3.rotation_z(-angle * s)
    line = Line(p + np.array([0.02, -0.03, 0.01]), p + np.array([-0.1, 0.1, 0.05]))
    return NominalPath(line, RotationAboutAxis(R0, [0, 0, 1], angle), LinearTiming(duration))


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize(
    "chi", [(0.0, 0.0, 0.5), (0.0, 0.0, -4.0), (0.2, -0.1, 4.0), (0.4, 0.3, -15.0)]
)
def test_deviation_jacobian_and_time_derivative(name, chi):
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    q = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.2, 0.8, robot.nq)
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    R, p = frame.pose(_kinematics(robot.model, q))
    t = 1.3
    path = _spinning_path(R, p, np.array(chi), t)
    dev = compute_deviation(
        frame, _kinematics(robot.model, q), path.sample(t), "swing_twist", chi[2]
    )
    assert dev.chart == "swing_twist"
    assert np.abs(dev.delta[3:] - chi).max() < 1e-9

    def delta(qq, tt):
        Rq, pq = frame.pose(_kinematics(robot.model, qq))
        return deviation_from_pose(Rq, pq, path.sample(tt), "swing_twist", chi[2])

    J_fd = np.empty((6, robot.nv))
    for j in range(robot.nv):
        dq = np.zeros(robot.nq)
        dq[j] = H
        J_fd[:, j] = (delta(q + dq, t) - delta(q - dq, t)) / (2 * H)
    dt_fd = (delta(q, t + H) - delta(q, t - H)) / (2 * H)
    assert np.abs(dev.jacobian - J_fd).max() < TOL
    assert np.abs(dev.time_derivative - dt_fd).max() < TOL


def test_twist_unwrapped_over_several_turns_in_a_controller():
    """A frame held still under a nominal spinning three turns: twist = tau0 - angle(t)."""
    robot = load_robot("panda")
    R, p = robot.frame_pose()
    tau0, s0 = 0.4, np.array([0.1, -0.05, 0.0])
    angle, duration, dt = 6 * math.pi, 3.0, 0.01
    R0 = R @ swing_twist.rotation(np.array([s0[0], s0[1], tau0])).T
    path = NominalPath(
        FixedPoint(p), RotationAboutAxis(R0, [0, 0, 1], angle), LinearTiming(duration)
    )
    ctrl = DeviationController(robot, path, CONE)
    q = robot.home
    twists = []
    for k in range(int(duration / dt) + 1):
        t = k * dt
        _, dev, _ = ctrl.evaluate(q, t)
        expected = tau0 - angle * t / duration
        assert abs(dev.delta[5] - expected) < 1e-9
        # The swing turns with the nominal; its norm (the tilt) does not move.
        assert abs(math.hypot(*dev.delta[3:5]) - math.hypot(*s0[:2])) < 1e-12
        # Step feedforward and delta_at see the same branch of the twist.
        ff = step_feedforward(dev, path, t, dt)
        assert abs(ff[5] + angle / duration) < 1e-6
        if t + dt <= duration:
            landed = ctrl.delta_at(q, t + dt)
            assert abs(landed[5] - (expected - angle * dt / duration)) < 1e-9
            assert np.abs(landed - (dev.delta + ff * dt)).max() < 1e-9
        twists.append(dev.delta[5])
    assert twists[-1] < -5.5 * math.pi  # three turns, unwrapped
    # A new run (time going back) reads the twist afresh, in (-pi, pi].
    _, dev, _ = ctrl.evaluate(q, 0.5 * duration)
    _, dev, _ = ctrl.evaluate(q, 0.0)
    assert abs(dev.delta[5] - tau0) < 1e-9
    ctrl.reset_twist()
    _, dev, _ = ctrl.evaluate(q, duration)
    assert -math.pi < dev.delta[5] <= math.pi
    assert abs(math.remainder(dev.delta[5] - (tau0 - angle), 2 * math.pi)) < 1e-9


def test_twist_memory_restarts_on_a_jump():
    memory = swing_twist.TwistMemory()
    assert memory.reference(0.0) is None
    memory.update(0.0, np.array([0.0, 0.0, 3.0]))
    assert memory.reference(0.01) == 3.0
    chi = memory.update(0.01, np.array([0.0, 0.0, 3.0 + 0.1]))
    assert chi[2] == 3.1
    jumped = memory.update(0.02, np.array([0.0, 0.0, 3.1 + 2.0]))  # moved by 2 rad: a jump
    assert abs(jumped[2] - math.remainder(5.1, 2 * math.pi)) < 1e-12
    assert memory.reference(0.0) is None  # time went back: a new run


def test_tilt_row_against_finite_differences():
    robot = load_robot("iiwa14")
    rng = np.random.default_rng(11)
    q = robot.lower + (robot.upper - robot.lower) * rng.uniform(0.2, 0.8, robot.nq)
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    R, p = frame.pose(_kinematics(robot.model, q))
    t, dt = 1.0, 0.004
    chi = np.array([0.15, -0.08, 4.5])
    path = _spinning_path(R, p, chi, t)
    ctrl = DeviationController(robot, path, CONE)
    _, dev, bounds = ctrl.evaluate(q, t)
    rate = step_feedforward(dev, path, t, dt) + np.array([0, 0, 0, 0.3, -0.2, 0.0])
    c = bounded_coordinates(CONE, dev, rate, dt, bounds)
    assert c.names == ("z", "tilt") == coordinate_names(CONE)
    np.testing.assert_array_equal(c.axes, [2, 3])
    theta = math.hypot(*dev.delta[3:5])
    assert c.value[1] == theta
    predicted = dev.delta + rate * dt
    assert abs(c.feedforward[1] - (math.hypot(*predicted[3:5]) - theta) / dt) < 1e-12
    assert (c.lo[1], c.hi[1], c.lo_next[1], c.hi_next[1]) == (-np.inf, 0.2, -np.inf, 0.2)

    # The row is d/d(dq) of tilt(delta + rate dt + J dq) at dq = 0.
    def tilt_after(dq):
        return math.hypot(*(predicted[3:5] + dev.jacobian[3:5] @ dq))

    fd = np.empty(robot.nv)
    for j in range(robot.nv):
        e = np.zeros(robot.nv)
        e[j] = H
        fd[j] = (tilt_after(e) - tilt_after(-e)) / (2 * H)
    assert np.abs(c.jacobian[1] - fd).max() < TOL
    # With no rate it is the tilt's own Jacobian d theta / dq (against FK).
    c0 = bounded_coordinates(CONE, dev, np.zeros(6), dt, bounds)
    for j in range(robot.nv):
        e = np.zeros(robot.nq)
        e[j] = H
        plus = ctrl.delta_at(q + e, t)
        minus = ctrl.delta_at(q - e, t)
        fd[j] = (math.hypot(*plus[3:5]) - math.hypot(*minus[3:5])) / (2 * H)
    assert np.abs(c0.jacobian[1] - fd).max() < TOL


def test_tilt_row_at_zero_tilt_is_a_subgradient():
    J = np.arange(14.0).reshape(2, 7)
    theta, ff, row = tilt_row(np.zeros(2), np.zeros(2), J, 0.01)
    assert theta == 0.0 and ff == 0.0
    np.testing.assert_array_equal(row, J[0])  # u = x: |s| >= x . s for every s
    theta, ff, row = tilt_row(np.zeros(2), np.array([0.0, -2.0]), J, 0.01)
    assert abs(ff - 2.0) < 1e-12
    np.testing.assert_allclose(row, -J[1])


def test_cone_values_bounds_and_excess():
    delta = np.array([0.0, 0.0, 0.0105, 0.18, 0.12, 9.0])
    values = coordinate_values(CONE, delta)
    np.testing.assert_allclose(values, [0.0105, math.hypot(0.18, 0.12)])
    lo, hi = coordinate_bounds(CONE, CONE.bounds())
    np.testing.assert_array_equal(lo, [-0.01, -np.inf])
    np.testing.assert_array_equal(hi, [0.01, 0.2])
    excess = coordinate_excess(CONE, delta, CONE.bounds())
    np.testing.assert_allclose(excess, [0.0005 / 0.02, (math.hypot(0.18, 0.12) - 0.2) / 0.2])
    # Each of rx, ry is inside its box of +-0.2, the cone is not: it is not the box.
    assert np.all(np.abs(delta[3:5]) <= 0.2)
    series = np.tile(delta, (3, 1))
    lo6, hi6 = metrics.region_bounds_series(CONE, np.zeros(3))
    use = metrics.tilt_cone_use(series, lo6, hi6, 0.2)
    assert set(use["axes"]) == {"z", "tilt"} and use["worst_axis"] == "tilt"
    assert use["steps_outside"] == 3
    assert abs(use["axes"]["tilt"]["max_ratio"] - math.hypot(0.18, 0.12) / 0.2) < 1e-12


def test_region_with_a_cone():
    assert CONE.rotation == "swing_twist" and CONE.tilt_cone == 0.2
    assert list(CONE.bounded) == [2, 3, 4]
    b = CONE.bounds()
    np.testing.assert_array_equal(b.lo[3:5], [-0.2, -0.2])
    classic = CONE.as_tracked()
    assert classic.rotation == "swing_twist" and classic.tilt_cone is None
    assert list(classic.tracked) == [0, 1, 2, 3, 4] and list(classic.free) == [5]
    assert "tilt<=0.2" in repr(CONE)
    default = Region.from_axes(tracked=["x", "y", "z", "rx", "ry"], free=["rz"])
    assert default.rotation == "rotation_vector" and default.tilt_cone is None

    def tv(t, s):
        return [0, 0, -0.01 - t, -np.inf, -np.inf, -np.inf], [0, 0, 0.01, np.inf, np.inf, np.inf]

    moving = Region(bounds=tv, rotation="swing_twist", tilt_cone=0.3)
    np.testing.assert_array_equal(moving.bounds(1.0, 0.0).hi[3:5], [0.3, 0.3])
    assert moving.bounds(1.0, 0.0).lo[2] == -1.01


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rotation": "euler"}, "rotation must be one of"),
        ({"rotation": 3}, "rotation must be one of"),
        ({"tilt_cone": 0.2}, "needs rotation='swing_twist'"),
        ({"rotation": "swing_twist", "tilt_cone": 0.0}, r"in \(0, pi\)"),
        ({"rotation": "swing_twist", "tilt_cone": 3.2}, r"in \(0, pi\)"),
        ({"rotation": "swing_twist", "tilt_cone": "wide"}, r"in \(0, pi\)"),
        ({"rotation": "swing_twist", "tilt_cone": True}, r"in \(0, pi\)"),
        ({"rotation": "swing_twist", "tilt_cone": float("nan")}, r"in \(0, pi\)"),
    ],
)
def test_region_errors(kwargs, match):
    with pytest.raises(InvalidRegionError, match=match):
        Region.from_axes(tracked=["x", "y", "z"], free=["rz"], **kwargs)


def test_region_cone_axes_must_not_be_named():
    with pytest.raises(InvalidRegionError, match="do not name them"):
        Region.from_axes(
            tracked=["x", "y", "z", "rx"],
            free=["ry", "rz"],
            rotation="swing_twist",
            tilt_cone=0.1,
        )
    lo, hi = [0, 0, 0, -0.1, -np.inf, -np.inf], [0, 0, 0, 0.1, np.inf, np.inf]
    with pytest.raises(InvalidRegionError, match="must give them as free"):
        Region(lo, hi, rotation="swing_twist", tilt_cone=0.1)


def test_scenario_region_table():
    region = build_region(
        {
            "tracked": ["x", "y"],
            "free": ["rz"],
            "rotation": "swing_twist",
            "tilt_cone": 0.17,
            "bounded": {"z": [-0.003, 0.003]},
        }
    )
    assert region.rotation == "swing_twist" and region.tilt_cone == 0.17
    box = build_region(
        {
            "tracked": ["x", "y", "z"],
            "free": ["rz"],
            "rotation": "swing_twist",
            "bounded": {"rx": [-0.2, 0.2], "ry": [-0.2, 0.2]},
        }
    )
    assert box.rotation == "swing_twist" and box.tilt_cone is None
    base = {"tracked": ["x", "y", "z"], "free": ["rz"]}
    for extra, match in (
        ({"rotation": 1}, r"region\.rotation: expected one of 'rotation_vector'"),
        ({"rotation": "quaternion"}, r"region\.rotation: expected one of .*got 'quaternion'"),
        ({"tilt_cone": "0.1"}, r"region\.tilt_cone: expected a finite number"),
        ({"tilt_cone": True}, r"region\.tilt_cone: expected a finite number"),
        ({"tilt_cone": 0.1}, "needs rotation='swing_twist'"),
        (
            {"rotation": "swing_twist", "tilt_cone": -0.1},
            r"region\.tilt_cone: expected a number > 0",
        ),
        ({"cone": 0.1}, "unknown keys"),
    ):
        with pytest.raises(ScenarioError, match=match):
            build_region({**base, **extra, "free": ["rz"], "tracked": ["x", "y", "z"]})


@pytest.mark.parametrize("controller", ["law", "qp"])
def test_cone_held_on_a_multi_turn_spin(controller):
    """Panda; the nominal spins 1.5 turns, rz free, tilt cone 0.15 rad, z +-5 mm."""
    robot = load_robot("panda")
    R, p = robot.frame_pose()
    duration, dt = 3.0, 0.004
    path = NominalPath(
        Line(p, p + np.array([-0.05, 0.15, -0.15])),
        RotationAboutAxis(R, [0, 0, 1], 3 * math.pi),
        LinearTiming(duration),
    )
    region = Region.from_axes(
        tracked=["x", "y"],
        bounded={"z": (-0.005, 0.005)},
        free=["rz"],
        rotation="swing_twist",
        tilt_cone=0.15,
    )
    if controller == "law":
        ctrl = AnalyticController(robot, path, region, kp=10.0, kn=20.0, saturation=0.8)
        tol = 1e-3
    else:
        ctrl = QPController(robot, path, region, kp=10.0, kn=20.0)
        tol = 1e-6
    q = robot.home.copy()
    worst, tilt_max, twist = 0.0, 0.0, []
    for k in range(int(duration / dt) + 1):
        step = ctrl.step(q, k * dt, dt)
        worst = max(
            worst, float(coordinate_excess(region, step.deviation.delta, step.bounds).max())
        )
        tilt_max = max(tilt_max, math.hypot(*step.deviation.delta[3:5]))
        twist.append(step.deviation.delta[5])
        q = q + step.qdot * dt
    assert worst <= tol
    assert tilt_max > 0.7 * 0.15  # the secondary task does use the cone
    assert np.abs(np.diff(twist)).max() < 0.05  # continuous through +-pi
    assert twist[-1] < -2.5 * math.pi


def test_re_solved_step_linearises_the_tilt_at_its_landing():
    """A step sliding along the cone lands outside its tangent row by ~|b_perp|^2/(2 theta);
    re-evaluated for a re-solve, the tilt row is the tangent at the landing: exact there."""
    robot = load_robot("panda")
    q = robot.home + 0.1
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    R, p = frame.pose(_kinematics(robot.model, q))
    path = _spinning_path(R, p, np.array([0.2, 0.0, 1.0]), 0.0)
    ctrl = DeviationController(robot, path, CONE)
    dt = 0.004
    _, dev, bounds = ctrl.evaluate(q, 0.0)
    assert dev.step_guess is None  # start of a run
    rate = step_feedforward(dev, path, 0.0, dt)
    c = bounded_coordinates(CONE, dev, rate, dt, bounds)
    dq = np.linalg.pinv(dev.jacobian[3:5]) @ np.array([0.0, 0.01])  # across the tilt
    landed = ctrl.delta_at(q + dq, dt)
    held = c.value + c.jacobian @ dq + c.feedforward * dt
    miss = coordinate_values(CONE, landed) - held
    # Outside by the cone's curvature (plus a little curvature of delta(q)).
    assert 0.5 * 0.01**2 / (2 * 0.2) < miss[1] < 2.0 * 0.01**2 / (2 * 0.2)
    # The QP's re-solve: same (q, t), the step's own error folded into the rate.
    _, again, _ = ctrl.evaluate(q, 0.0)
    np.testing.assert_allclose(again.step_guess, dq, atol=1e-15)
    predicted = dev.delta + dev.jacobian @ dq + rate * dt
    c2 = bounded_coordinates(CONE, again, rate + (landed - predicted) / dt, dt, bounds)
    held2 = c2.value + c2.jacobian @ dq + c2.feedforward * dt
    assert abs(held2[1] - math.hypot(*landed[3:5])) < 1e-12  # exact at the checked step
    assert abs(held2[0] - landed[2]) < 1e-12  # box axis: the 6-vector correction
    # The tangent at the landing is still an outer approximation of the tilt.
    base = predicted[3:5] + (landed - predicted)[3:5]
    for scale in (-2.0, 0.5, 3.0):
        tilt_true = math.hypot(*(base + dev.jacobian[3:5] @ ((scale - 1.0) * dq)))
        row = c2.value[1] + c2.jacobian[1] @ (scale * dq) + c2.feedforward[1] * dt
        assert row <= tilt_true + 1e-12
    # The next step's guess is the last step's displacement.
    _, nxt, _ = ctrl.evaluate(q + dq, dt)
    np.testing.assert_allclose(nxt.step_guess, dq, atol=1e-15)
    # Time going back (a new run): no guess.
    _, fresh, _ = ctrl.evaluate(q, 0.0)
    assert fresh.step_guess is None


def test_a_box_region_gets_no_step_guess_and_the_same_step():
    """Without a tilt cone nothing reads step_guess: evaluate leaves it None, and the
    deviation is the same as with a guess (the guess enters only the cone's row)."""
    robot = load_robot("panda")
    q = robot.home + 0.1
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    R, p = frame.pose(_kinematics(robot.model, q))
    path = _spinning_path(R, p, np.array([0.2, 0.0, 1.0]), 0.0)
    box = Region.from_axes(
        tracked=["x", "y"], bounded={"z": (-0.01, 0.01), "rx": (-0.2, 0.2)}, free=["ry", "rz"]
    )
    ctrl = DeviationController(robot, path, box)
    _, first, _ = ctrl.evaluate(q, 0.0)
    dq = np.full(robot.nv, 1e-3)
    ctrl.delta_at(q + dq, 0.004)
    _, again, _ = ctrl.evaluate(q, 0.0)  # the re-solve's state
    _, nxt, _ = ctrl.evaluate(q + dq, 0.004)  # the next step's
    assert first.step_guess is None and again.step_guess is None and nxt.step_guess is None
    np.testing.assert_array_equal(again.delta, first.delta)
    np.testing.assert_array_equal(again.jacobian, first.jacobian)


KERNEL_RTOL = 1e-12  # compiled against numpy path: numba may reorder sums (rounding only)


def test_chart_kernels_compiled_equal_numpy_path_and_the_quaternion_twist():
    from bfr_qp.compiled import numpy_path

    rng = np.random.default_rng(11)
    for _ in range(200):
        chi = np.array([*rng.normal(scale=0.8, size=2), rng.uniform(-12.0, 12.0)])
        if rng.uniform() < 0.2:
            chi[:2] *= 1e-4  # the series branch of the tilt
        R_d = so3.exp(rng.normal(size=3))
        R = R_d @ swing_twist.rotation(chi)
        E = R_d.T @ R
        fast = swing_twist.chart_angles(R_d, R)
        slow = numpy_path(swing_twist.chart_angles)(R_d, R)
        np.testing.assert_allclose(fast, slow, rtol=KERNEL_RTOL, atol=1e-15)
        e9 = tuple(E.ravel().tolist())
        np.testing.assert_allclose(
            swing_twist.chart_angles9(e9), numpy_path(swing_twist.chart_angles9)(e9), atol=1e-15
        )
        # The twist is twice the angle of the quaternion's (w, z), wrapped, to rounding.
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, E.ravel())
        tau = math.remainder(2.0 * math.atan2(quat[3], quat[0]), 2 * math.pi)
        assert abs(math.remainder(fast[2] - tau, 2 * math.pi)) < 1e-12
        assert abs(math.remainder(fast[2] - chi[2], 2 * math.pi)) < 1e-9
        assert np.abs(np.array(fast[:2]) - chi[:2]).max() < 1e-9
        M = swing_twist.rate_matrix9(*chi.tolist())
        np.testing.assert_allclose(
            M, numpy_path(swing_twist.rate_matrix9)(*chi.tolist()), rtol=KERNEL_RTOL, atol=1e-15
        )
        # M = N Rz(tau) of the module docstring, N built from c1 and c2.
        theta = math.hypot(chi[0], chi[1])
        c1 = (theta / math.sin(theta) - 1.0) / theta**2 if theta > 1e-8 else 1.0 / 6.0
        c2 = math.tan(theta / 2) / theta if theta > 1e-8 else 0.5
        n = np.array([-chi[1], chi[0]])
        N = np.eye(3)
        N[:2, :2] += c1 * np.outer(n, n)
        N[2, :2] = c2 * n
        np.testing.assert_allclose(
            np.reshape(M, (3, 3)), N @ so3.rotation_z(chi[2]), rtol=1e-9, atol=1e-12
        )
        theta_k, sx, sy = swing_twist.swing_of_axis(*E[:, 2].tolist())
        slow_axis = numpy_path(swing_twist.swing_of_axis)(*E[:, 2].tolist())
        np.testing.assert_allclose((theta_k, sx, sy), slow_axis, rtol=KERNEL_RTOL, atol=1e-15)
        assert abs(theta_k - theta) < 1e-9
