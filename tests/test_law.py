"""Tests of bfr_qp.law: the paper's law (eqs. 5, 8-12) and the classic law (eqs. 5-6)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bfr_qp.controller import DeviationController
from bfr_qp.deviation import Frame, compute_deviation
from bfr_qp.exceptions import (
    DeadZoneError,
    InvalidConfigurationError,
    InvalidParameterError,
    InvalidPathError,
)
from bfr_qp.feedforward import step_feedforward
from bfr_qp.joint_limits import JointLimitPotential
from bfr_qp.law import AnalyticController, classic_controller
from bfr_qp.paths import (
    Circle,
    FixedOrientation,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    OrientationCurve,
    RotationAboutAxis,
)
from bfr_qp.region import Region
from bfr_qp.robots import load_robot
from bfr_qp.simulation import simulate

BOUNDS = {"z": (-0.01, 0.01), "rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)}
DT = 1e-3


def home_pose(robot) -> tuple[np.ndarray, np.ndarray]:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = robot.home
    mujoco.mj_kinematics(robot.model, data)
    return Frame(robot.model, robot.frame_name, robot.frame_type).pose(data)


def circle_path(robot, duration: float = 10.0) -> NominalPath:
    """Circle of 10 cm through the home tool position, tool spinning by pi about its axis."""
    R0, p0 = home_pose(robot)
    return NominalPath(
        Circle(p0 + np.array([0.0, -0.1, 0.0]), 0.1, start_direction=[0, 1, 0]),
        RotationAboutAxis(R0, [0, 0, 1], np.pi),
        LinearTiming(duration),
    )


def scenario_region() -> Region:
    return Region.from_axes(tracked=["x", "y"], bounded=BOUNDS)


def bound_ratio(delta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """docs/conventions.md, section 5: delta/hi above zero, delta/lo below."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(delta >= 0.0, delta / hi, delta / lo)


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def circle_run(panda):
    """The full 10 s Panda circle at dt = 1 ms (about 2-3 s of compute)."""
    region = scenario_region()
    controller = AnalyticController(panda, circle_path(panda), region)
    return region, simulate(controller, panda.home, DT)


def reference_law(J: np.ndarray, rhs: np.ndarray, qn: np.ndarray) -> np.ndarray:
    """Eq. 5 with the Moore-Penrose inverse: J^# rhs + (I - J^# J) qn."""
    J_pinv = np.linalg.pinv(J)
    return J_pinv @ rhs + (np.eye(J.shape[1]) - J_pinv @ J) @ qn


# ------------------------------------------------------------------ the bound guarantee
def test_circle_bounded_axes_stay_within_bounds(circle_run) -> None:
    region, traj = circle_run
    X = region.bounded
    assert len(traj.t) == 10001
    d, lo, hi = traj.delta[:, X], traj.lo[:, X], traj.hi[:, X]
    width = hi - lo
    assert np.all(d <= hi + 1e-4 * width), (d - hi).max(0) / width[0]
    assert np.all(d >= lo - 1e-4 * width), (lo - d).max(0) / width[0]
    ratio = bound_ratio(d, lo, hi).max(axis=0)
    assert np.all(ratio <= 1.0 + 2e-4), dict(zip(["z", "rx", "ry", "rz"], ratio))


def test_circle_dead_zone_is_reached(circle_run) -> None:
    region, traj = circle_run
    X = region.bounded
    active = np.array([info["dead_zone_active"] for info in traj.info])
    assert active.shape == (len(traj.t), X.size)
    assert active.any(axis=1).sum() > 100
    ratio = bound_ratio(traj.delta[:, X], traj.lo[:, X], traj.hi[:, X]).max(axis=0)
    assert ratio.max() > 0.9, ratio
    # The tracked axes are still tracked (first-order error of a 1 ms Euler step).
    assert np.abs(traj.delta[:, region.tracked]).max() < 1e-4


def test_circle_uses_the_region_better_than_classic(circle_run, panda) -> None:
    """On this path joint 7 is driven towards its limit: the law keeps a larger margin."""
    region, traj = circle_run
    pot = JointLimitPotential(panda.model)
    classic = simulate(classic_controller(panda, circle_path(panda), region), panda.home, 0.002)
    mu_law = min(pot.margins(q).min() for q in traj.q)
    mu_classic = min(pot.margins(q).min() for q in classic.q)
    assert mu_law > mu_classic + 0.02, (mu_law, mu_classic)


# ------------------------------------------------------------------ structure of the law
def test_xdot_A_has_no_tracked_component(circle_run, panda) -> None:
    region, traj = circle_run
    controller = AnalyticController(panda, circle_path(panda), region)
    rows_tracked = np.searchsorted(region.task, region.tracked)
    rows_bounded = np.searchsorted(region.task, region.bounded)
    worst = 0.0
    bounded_size = 0.0
    for k in range(0, len(traj.t), 500):
        step = controller.step(traj.q[k], traj.t[k], DT)
        xdot_A = step.info["xdot_A"]
        assert xdot_A.shape == (region.task.size,)
        worst = max(worst, float(np.abs(xdot_A[rows_tracked]).max()))
        bounded_size = max(bounded_size, float(np.abs(xdot_A[rows_bounded]).max()))
    assert worst < 1e-10, worst
    assert bounded_size > 1e-3  # the projected motion does reach the bounded rows


def test_xdot_A_is_eq9(panda) -> None:
    region = scenario_region()
    controller = AnalyticController(panda, circle_path(panda), region, damping=0.0)
    q = panda.home + np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.2, 0.4])
    step = controller.step(q, 3.0, DT)
    # The law's rows take J_delta at (q, t + dt), where its step lands (step_linearisation).
    J_next = (
        DeviationController(panda, circle_path(panda), region).evaluate(q, 3.0 + DT)[1].jacobian
    )
    J, J_A = J_next[region.task], J_next[region.tracked]
    qn = controller.secondary_velocity(q)
    expected = J @ (qn - np.linalg.pinv(J_A) @ (J_A @ qn))
    assert np.abs(step.info["xdot_A"] - expected).max() < 1e-12


def test_all_tracked_region_is_the_classic_law(panda) -> None:
    path = circle_path(panda)
    # The paper's eqs. 5-6 literally: feedforward v_d = -d_t(delta).
    opts = {"damping": 0.0, "limit_speed": False, "feedforward": "derivative"}
    law = AnalyticController(panda, path, Region.all_tracked(), **opts)
    classic = classic_controller(panda, path, scenario_region(), **opts)
    q = panda.home + np.array([0.05, 0.1, -0.1, 0.2, 0.1, -0.3, 0.2])
    for t in (0.0, 2.5, 7.0):
        a, b = law.step(q, t, DT), classic.step(q, t, DT)
        assert np.abs(a.qdot - b.qdot).max() < 1e-12
        assert "xdot_A" not in a.info
        # And both are eqs. 5-6 written out.
        dev = a.deviation
        qn = law.secondary_velocity(q)
        expected = reference_law(dev.jacobian, -10.0 * dev.delta - dev.time_derivative, qn)
        assert np.abs(a.qdot - expected).max() < 1e-10


def test_classic_equals_the_law_on_the_tracked_region(panda) -> None:
    path = circle_path(panda)
    region = Region.from_axes(
        tracked=["x", "y"], bounded={"z": (-0.01, 0.01), "rx": (-0.2, 0.2)}, free=["ry", "rz"]
    )
    classic = classic_controller(panda, path, region, kp=[5, 6, 7, 8, 9, 10], kn=3.0)
    law = AnalyticController(panda, path, region.as_tracked(), kp=[5, 6, 7, 8, 9, 10], kn=3.0)
    assert classic.region.tracked.tolist() == [0, 1, 2, 3]
    assert classic.region.free.tolist() == [4, 5]
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = panda.home + rng.uniform(-0.3, 0.3, size=7)
        t = rng.uniform(0.0, 10.0)
        assert np.abs(classic.step(q, t, DT).qdot - law.step(q, t, DT).qdot).max() < 1e-12


def test_free_axes_are_left_out(panda) -> None:
    path = circle_path(panda)
    region = Region.all_tracked(free=["rz"])
    law = AnalyticController(
        panda,
        path,
        region,
        kp=4.0,
        kn=2.0,
        damping=0.0,
        limit_speed=False,
        feedforward="derivative",
    )
    q = panda.home + np.array([0.05, 0.1, -0.1, 0.2, 0.1, -0.3, 0.2])
    step = law.step(q, 4.0, DT)
    dev = step.deviation
    T = region.task
    expected = reference_law(
        dev.jacobian[T], -4.0 * dev.delta[T] - dev.time_derivative[T], law.secondary_velocity(q)
    )
    assert np.abs(step.qdot - expected).max() < 1e-10


def test_still_nominal_zero_delta_gives_projected_secondary_velocity(panda) -> None:
    """delta = 0, still nominal, no dead zone or saturation: qdot = (I - J_A^# J_A) qdot_n."""
    R0, p0 = home_pose(panda)
    path = NominalPath.hold(R0, p0, 1.0)
    region = scenario_region()
    q = panda.home
    for damping in (0.0, 0.05):  # default adaptive damping is inactive away from singularities
        law = AnalyticController(panda, path, region, kn=0.05, damping=damping)
        step = law.step(q, 0.5, DT)
        assert np.abs(step.deviation.delta).max() < 1e-12
        assert not step.info["dead_zone_active"].any()
        assert not step.info["saturated"].any()
        assert step.info["speed_scale"] == 1.0
        J_A = step.deviation.jacobian[region.tracked]
        qn = law.secondary_velocity(q)
        expected = qn - np.linalg.pinv(J_A) @ (J_A @ qn)
        assert np.abs(expected).max() > 1e-3  # a real self-motion, not zero == zero
        assert np.abs(step.qdot - expected).max() < 1e-9
        # The classic law only moves in the null space of the full J.
        classic = classic_controller(panda, path, region, kn=0.05, damping=damping)
        qd_c = classic.step(q, 0.5, DT).qdot
        J = step.deviation.jacobian
        assert np.abs(J @ qd_c).max() < 1e-9
        assert np.abs(J[region.bounded] @ step.qdot).max() > 1e-4


def test_saturation_limits_the_bounded_rate(panda) -> None:
    """With a large secondary gain the bounded rows move at exactly the saturation limit."""
    R0, p0 = home_pose(panda)
    path = NominalPath.hold(R0, p0, 1.0)
    region = scenario_region()
    law = AnalyticController(panda, path, region, kn=50.0, damping=0.0, limit_speed=False)
    step = law.step(panda.home, 0.5, DT)
    sat = step.info["saturated"]
    assert sat.any()
    X = region.bounded
    rate = step.deviation.jacobian[X] @ step.qdot + step.deviation.time_derivative[X]
    v_hi = 0.5 * 10.0 * np.array([b[1] for b in BOUNDS.values()])
    xdot = step.info["xdot_A"][np.searchsorted(region.task, X)]
    expected = np.clip(xdot, -v_hi, v_hi)
    assert np.abs(rate - expected).max() < 1e-9
    assert np.all(np.abs(rate[sat]) == pytest.approx(v_hi[sat]))


# ------------------------------------------------------------------ parameter checks
def test_eq12_violation_raises_at_construction(panda) -> None:
    path = circle_path(panda)
    region = scenario_region()
    # z: hi - lo = 0.02 < (v_hi - v_lo)/Kp = (0.2 + 0.2)/10 = 0.04
    v = np.array([0.0, 0.0, 0.2, 0.5, 0.5, 1.0])
    with pytest.raises(DeadZoneError, match="axis 'z'.*narrower"):
        AnalyticController(panda, path, region, kp=10.0, saturation=(-v, v))
    # Wide enough once the limits are lowered: (0.1 + 0.1)/10 = 0.02.
    v[2] = 0.1
    AnalyticController(panda, path, region, kp=10.0, saturation=(-v, v))


def test_eq12_violation_raises_for_time_varying_bounds(panda) -> None:
    def bounds(t: float, s: float):
        w = 0.05 - 0.045 * s  # the z bound narrows along the path
        return [0, 0, -w, 0, 0, 0], [0, 0, w, 0, 0, 0]

    v = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    law = AnalyticController(panda, circle_path(panda), Region(bounds=bounds), saturation=(-v, v))
    law.step(panda.home, 0.0, DT)
    with pytest.raises(DeadZoneError, match="axis 'z'"):
        law.step(panda.home, 9.0, DT)


@pytest.mark.parametrize(
    "saturation", [0.0, 1.5, -0.5, "half", (np.zeros(6),), (np.full(5, -1.0), np.full(5, 1.0))]
)
def test_bad_saturation_raises(panda, saturation) -> None:
    with pytest.raises(DeadZoneError):
        AnalyticController(panda, circle_path(panda), scenario_region(), saturation=saturation)


def test_bad_saturation_signs_raise(panda) -> None:
    v = np.full(6, 0.05)
    with pytest.raises(DeadZoneError, match="v_lo < 0 < v_hi"):
        AnalyticController(panda, circle_path(panda), scenario_region(), saturation=(v, v))


def test_step_argument_checks(panda) -> None:
    law = AnalyticController(panda, circle_path(panda), scenario_region(), kp=10.0)
    q = panda.home
    law.step(q, 0.0, 0.1)  # Kp dt = 1 is allowed
    with pytest.raises(InvalidParameterError, match="kp \\* dt"):
        law.step(q, 0.0, 0.11)
    for dt in (0.0, -1e-3, np.nan, np.inf):
        with pytest.raises(InvalidParameterError):
            law.step(q, 0.0, dt)
    for bad_q in (q[:6], np.append(q, 0.0), np.full(7, np.nan), [0.0] * 6):
        with pytest.raises(InvalidConfigurationError):
            law.step(bad_q, 0.0, DT)
    with pytest.raises(InvalidPathError):
        law.step(q, 10.5, DT)
    with pytest.raises(InvalidPathError):
        law.step(q, -0.1, DT)


def test_per_axis_gain_checks(panda) -> None:
    law = AnalyticController(panda, circle_path(panda), scenario_region(), kp=[1, 1, 1, 1, 1, 50])
    with pytest.raises(InvalidParameterError, match="kp \\* dt"):
        law.step(panda.home, 0.0, 0.05)
    for kp in (0.0, -1.0, [1.0] * 5, np.nan):
        with pytest.raises(InvalidParameterError):
            AnalyticController(panda, circle_path(panda), scenario_region(), kp=kp)
    with pytest.raises(InvalidParameterError):
        AnalyticController(panda, circle_path(panda), scenario_region(), kn=-1.0)


def test_constructor_type_checks(panda) -> None:
    path, region = circle_path(panda), scenario_region()
    with pytest.raises(InvalidParameterError, match="robot"):
        AnalyticController("panda", path, region)
    with pytest.raises(InvalidParameterError, match="path"):
        AnalyticController(panda, None, region)
    with pytest.raises(InvalidParameterError, match="region"):
        AnalyticController(panda, path, BOUNDS)


def test_speed_limit_scales_the_task_part_only_when_it_alone_is_too_fast(panda) -> None:
    R0, p0 = home_pose(panda)
    path = NominalPath.hold(R0, p0 + np.array([0.3, 0.0, 0.0]), 1.0)  # far off: large qdot
    opts = {"kn": 0.0}
    free = AnalyticController(panda, path, Region.all_tracked(), limit_speed=False, **opts)
    limited = AnalyticController(panda, path, Region.all_tracked(), limit_speed=True, **opts)
    a, b = free.step(panda.home, 0.0, DT), limited.step(panda.home, 0.0, DT)
    scale = b.info["task_speed_scale"]
    assert scale < 1.0
    assert np.allclose(b.qdot, scale * a.qdot, atol=1e-12)
    assert np.max(np.abs(b.qdot) / panda.velocity_limits) == pytest.approx(1.0)


def test_speed_limit_scales_the_secondary_part_first(panda) -> None:
    """A fast secondary motion is slowed; the tracked and dead-zone rows stay exact."""
    region = scenario_region()
    q = panda.home + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0])  # joint 7 near its limit
    path = NominalPath.hold(*panda.frame_pose(q), 1.0)
    free = AnalyticController(panda, path, region, kn=200.0, limit_speed=False)
    limited = AnalyticController(panda, path, region, kn=200.0, limit_speed=True)
    a, b = free.step(q, 0.0, DT), limited.step(q, 0.0, DT)
    assert np.max(np.abs(a.qdot) / panda.velocity_limits) > 1.0
    assert 0.0 < b.info["speed_scale"] < 1.0 and b.info["task_speed_scale"] == 1.0
    assert np.max(np.abs(b.qdot) / panda.velocity_limits) == pytest.approx(1.0)
    J_A = b.deviation.jacobian[region.tracked]
    assert np.allclose(J_A @ b.qdot, J_A @ a.qdot, rtol=0, atol=1e-9)


def test_deviation_is_the_shared_implementation(panda) -> None:
    path = circle_path(panda)
    law = AnalyticController(panda, path, scenario_region())
    q = panda.home + 0.1
    step = law.step(q, 1.0, DT)
    data = mujoco.MjData(panda.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(panda.model, data)
    mujoco.mj_comPos(panda.model, data)
    ref = compute_deviation(Frame(panda.model, "tool"), data, path.sample(1.0))
    assert np.array_equal(step.deviation.delta, ref.delta)
    assert np.array_equal(step.deviation.jacobian, ref.jacobian)
    assert np.array_equal(step.deviation.time_derivative, ref.time_derivative)


def test_step_feedforward_is_the_change_of_delta_over_the_step(panda) -> None:
    """Default feedforward: (delta(q, t + dt) - delta(q, t)) / dt, -> d_t(delta) as dt -> 0."""
    path = circle_path(panda)
    q = panda.home + np.array([0.05, 0.1, -0.1, 0.2, 0.1, -0.3, 0.2])
    law = AnalyticController(panda, path, Region.all_tracked(), damping=0.0, limit_speed=False)
    step = law.step(q, 3.0, DT)
    nxt = law.evaluate(q, 3.0 + DT)[1]
    expected = reference_law(
        nxt.jacobian,  # the step form pairs with J_delta at (q, t + dt)
        -10.0 * step.deviation.delta - (nxt.delta - step.deviation.delta) / DT,
        law.secondary_velocity(q),
    )
    assert np.abs(step.qdot - expected).max() < 1e-9
    for h in (1e-4, 1e-6):
        ff = step_feedforward(step.deviation, path, 3.0, h)
        assert np.abs(ff - step.deviation.time_derivative).max() < 50.0 * h


def test_step_feedforward_of_a_fixed_orientation_is_the_general_one_exactly(panda) -> None:
    """A fixed R_d: the step feedforward computes only the position's change, and gives the
    numbers of the general formula (delta at t + dt from the pose) to the last bit."""

    class SameRotation(OrientationCurve):  # a fixed orientation the shortcut does not know
        def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
            return fixed.rotation, np.zeros(3)

    R0, p0 = panda.frame_pose(panda.home)
    fixed = FixedOrientation(R0)
    line = Line(p0, p0 + np.array([-0.05, 0.22, -0.35]))
    shortcut = NominalPath(line, fixed, MinimumJerkTiming(6.0))
    general = NominalPath(line, SameRotation(), MinimumJerkTiming(6.0))
    q = panda.home + np.array([0.05, 0.1, -0.1, 0.2, 0.1, -0.3, 0.2])
    for t in (0.0, 1.3, 3.0, 5.999):
        dev = AnalyticController(panda, shortcut, Region.all_tracked()).evaluate(q, t)[1]
        ff = step_feedforward(dev, shortcut, t, DT)
        assert np.array_equal(ff, step_feedforward(dev, general, t, DT))
        assert np.array_equal(ff[3:], np.zeros(3)) and np.abs(ff[:3]).max() > 0.0


def test_derivative_feedforward_biases_a_held_bound_on_an_accelerating_path() -> None:
    """docs/conventions.md, section 3 says only O(dt^2) curvature remains. At a bound held by eq. 12
    (saturation at its limit, dead zone edge) the per-step misses of the derivative
    feedforward (a dt^2 / 2 for a nominal accelerating at a, plus the curvature of
    delta(q)) accumulate to an O(dt) offset outside the bound. The default step
    feedforward with drift correction holds the bound."""
    robot = load_robot("planar3")
    R0, p0 = robot.frame_pose()
    path = NominalPath(
        Line(p0, p0 + np.array([0.0, -0.25, 0.0])), FixedOrientation(R0), MinimumJerkTiming(2.0)
    )
    region = Region.from_axes(
        tracked=["y"], bounded={"x": (-0.002, 0.002), "rz": (-0.3, 0.3)}, free=["z", "rx", "ry"]
    )

    def worst_ratio(**opts) -> float:
        law = AnalyticController(robot, path, region, kp=10.0, kn=5.0, **opts)
        x = simulate(law, robot.home, dt=0.01).delta[:, 0]
        return float(np.max(np.maximum(x / 0.002, -x / 0.002)))

    literal = worst_ratio(feedforward="derivative", drift_correction=False)
    default = worst_ratio()
    assert literal > 1.05  # 7.6 % of the half-width outside, measured
    assert default < 1.0 + 1e-3  # 9.5e-5 measured


@pytest.mark.parametrize("clip", ["axis", "direction"])
def test_law_parts_compiled_equal_numpy_path(clip: str) -> None:
    """The law's kernel (bfr_qp.compiled) against its numpy function and eqs. 5-11 in numpy."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.dead_zone import clip_secondary
    from bfr_qp.law import law_parts

    rng = np.random.default_rng(17)
    for trial in range(40):
        n_A, m, nv = trial % 3, 1 + trial % 4, 7
        k = n_A + m
        J = rng.normal(size=(k, nv))
        x = rng.normal(scale=0.05, size=k)
        rate = rng.normal(scale=0.01, size=k)
        limits = np.zeros((4, k))
        width = rng.uniform(0.01, 0.1, size=m)
        limits[:, n_A:] = (-0.5 * width, 0.5 * width, -0.3 * width, 0.3 * width)
        neg_kp = np.full(k, -10.0)
        qn = rng.normal(scale=0.3, size=nv)
        resting = k - 1 if trial % 7 == 6 else -1
        acting = np.arange(k) != resting
        vmax = np.full(nv, 1.0 / 2.0) if trial % 2 else np.zeros(0)
        args = (J, x, rate, limits, neg_kp, qn, resting, n_A, 0.05, 0.05, clip == "direction", vmax)
        fast, slow = law_parts(*args), numpy_path(law_parts)(*args)
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
        # Independent reference (undamped: random J is far from singular): eqs. 5-11.
        (task, secondary, qdot), (dz, xdot_A, u_task, u_sec), peak, lam2 = fast
        assert lam2 == 0.0
        pinv, pinv_A = np.linalg.pinv(J[acting]), np.linalg.pinv(J[:n_A])
        e_lo, e_hi = limits[2], limits[3]
        np.testing.assert_allclose(dz, x - np.clip(x, e_lo, e_hi), atol=1e-15)
        np.testing.assert_allclose(u_task, -10.0 * dz - rate, atol=1e-15)
        expected_xdot = J @ (qn - pinv_A @ (J[:n_A] @ qn))
        np.testing.assert_allclose(xdot_A, expected_xdot, atol=1e-10)
        sat = clip_secondary(xdot_A[n_A:], limits[0][n_A:], limits[1][n_A:], clip)
        np.testing.assert_allclose(u_sec[n_A:], sat, atol=1e-12)
        np.testing.assert_allclose(task, pinv @ u_task[acting], atol=1e-10)
        np.testing.assert_allclose(secondary, qn + pinv @ (u_sec - J @ qn)[acting], atol=1e-10)
        assert peak == pytest.approx(float(np.max(np.abs(qdot) * vmax)) if vmax.size else 0.0)
        np.testing.assert_allclose(qdot, task + secondary, atol=0.0)
