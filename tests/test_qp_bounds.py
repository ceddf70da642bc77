"""The QP holds region A and the joint limits on the Panda circle (docs/conventions.md, sections 4-5).

Circle of 0.1 m in 10 s with a half turn about the tool axis, x and y tracked, z and
the three rotation axes bounded; QP at dt = 1 ms for 10 s (10001 steps) with daqp.
"""

from __future__ import annotations

import mink
import numpy as np
import pytest

from bfr_qp import (
    AnalyticController,
    Circle,
    FixedOrientation,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    load_robot,
    simulate,
)
from bfr_qp.qp import QPController

DT = 1e-3
KN = 5.0  # large enough that the bounds are used (max ratio > 0.9)


def _scenario():
    robot = load_robot("panda")
    conf = mink.Configuration(robot.model, robot.home)
    sid = robot.frame_id
    R0 = conf.data.site_xmat[sid].reshape(3, 3).copy()
    p0 = conf.data.site_xpos[sid].copy()
    center = p0 - 0.1 * np.array([0.0, 1.0, 0.0])
    path = NominalPath(
        Circle(center, 0.1, start_direction=[0, 1, 0]),
        RotationAboutAxis(R0, [0, 0, 1], np.pi),
        LinearTiming(10.0),
    )
    region = Region.from_axes(
        tracked=["x", "y"],
        bounded={"z": (-0.01, 0.01), "rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)},
    )
    return robot, path, region


def _bound_use(traj, region):
    X = region.bounded
    d, lo, hi = traj.delta[:, X], traj.lo[:, X], traj.hi[:, X]
    ratio = np.where(d >= 0.0, d / hi, d / lo)
    excess = (np.maximum(d - hi, 0.0) + np.maximum(lo - d, 0.0)) / (hi - lo)
    return ratio.max(axis=0), excess.max(axis=0)


@pytest.fixture(scope="module")
def runs():
    robot, path, region = _scenario()
    qp = QPController(robot, path, region, kp=10.0, kn=KN, solver="daqp", acceleration_limits=False)
    traj = simulate(qp, robot.home, DT)
    law = AnalyticController(robot, path, region, kp=10.0, kn=KN)
    traj_law = simulate(law, robot.home, DT, keep_info=False)
    return robot, region, qp, traj, traj_law


def test_every_bound_held_to_1e6_of_its_width(runs):
    robot, region, qp, traj, _ = runs
    assert traj.t.size == 10001
    ratio, excess = _bound_use(traj, region)
    print("max ratio per bounded axis", ratio, "worst excess / width", excess)
    assert np.all(excess <= 1e-6), excess
    assert ratio.max() > 0.9, ratio  # the bounds are actually used
    assert {info["status"] for info in traj.info} == {"optimal"}
    # The region rows were active on the bound (not only near it).
    assert any(info["active_constraints"]["region"] for info in traj.info)


def test_tracked_axes_follow_the_path(runs):
    _, _, _, traj, _ = runs
    assert np.abs(traj.delta[:, :2]).max() < 1e-4


def test_no_joint_beyond_its_limits(runs):
    robot, _, qp, traj, traj_law = runs
    assert np.all(traj.q >= robot.lower - 1e-9)
    assert np.all(traj.q <= robot.upper + 1e-9)
    # The scenario is informative: the law, with the same gains, does cross a limit.
    mu_qp = min(qp.potential.margins(q).min() for q in traj.q)
    mu_law = min(qp.potential.margins(q).min() for q in traj_law.q)
    print("min normalised margin: qp", mu_qp, "law", mu_law)
    assert mu_law < 0.0 <= mu_qp


@pytest.mark.parametrize("feedforward", ["step", "derivative"])
def test_regression_short_accelerating_line_on_iiwa_holds_the_bound(feedforward):
    """The case a newer hypothesis found (iiwa 14, 7.5 mm minimum-jerk line, 30 steps).

    The landing check used to be triggered only within a fixed 1e-3 of the bound width;
    the derivative feedforward's own miss (a dt^2 / 2 on a path accelerating at about
    12 m/s^2) was larger, so a step predicted just inside landed 2.9e-4 of the width
    outside. The step feedforward removes that miss at its source, and the trigger is
    now an estimate of the prediction error (QPController.landing_margin), so both
    feedforward forms hold the bound. Checked for the original direction and 63 others.
    """
    robot = load_robot("iiwa14")
    q0 = np.array([0.0, 1.04719755, 1.48352986, -1.04719755, 0.74176493, 0.0, 0.38179077])
    region = Region([-0.0078125, 0, 0, 0, -np.inf, 0], [0.00390625, 0, 0, 0, np.inf, 0])
    R0, p0 = robot.frame_pose(q0)
    rng = np.random.default_rng(14)
    directions = [np.array([1.0, 0.0, 0.0])] + list(rng.normal(size=(63, 3)))
    dt, steps = 0.002, 30
    worst = 0.0
    for d in directions:
        d = d / np.linalg.norm(d)
        path = NominalPath(
            Line(p0, p0 + 0.0075 * d), FixedOrientation(R0), MinimumJerkTiming(steps * dt)
        )
        ctrl = QPController(
            robot, path, region, kp=5.0, kn=0.0, feedforward=feedforward, acceleration_limits=False
        )
        q = q0.copy()
        for k in range(steps + 1):
            step = ctrl.step(q, min(k * dt, path.duration), dt)
            assert step.info["status"] == "optimal"
            x, lo, hi = step.deviation.delta[0], step.bounds.lo[0], step.bounds.hi[0]
            worst = max(worst, max(x - hi, lo - x, 0.0) / (hi - lo))
            q = q + step.qdot * dt
    assert worst <= 1e-8, worst  # 1.3e-9 (step) and 9.6e-10 (derivative) measured


def test_region_rows_follow_a_changing_pattern_of_finite_bounds():
    """A time-varying region whose z side turns infinite and finite again: the rows of
    each constraint are those of the finite bounds at t + dt (the layout is kept per
    pattern, and an all-finite pattern is recognised without comparing it)."""
    from bfr_qp import Line, LinearTiming, NominalPath, Region, load_robot
    from bfr_qp.deviation import Frame
    from bfr_qp.paths import FixedOrientation
    from bfr_qp.qp import RegionLimit

    robot = load_robot("panda")
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    configuration = mink.Configuration(robot.model, robot.home)
    R0, p0 = frame.pose(configuration.data)
    path = NominalPath(Line(p0, p0 + [0.1, 0.0, 0.0]), FixedOrientation(R0), LinearTiming(1.0))

    def bounds(t: float, s: float):
        hi_z = np.inf if 0.3 <= t < 0.6 else 0.01
        return [0, 0, -0.01, -0.1, -0.1, -np.inf], [0, 0, hi_z, 0.1, 0.1, np.inf]

    limit = RegionLimit(frame, path, Region(bounds=bounds))
    expected = {True: [(0, 1), (1, 1), (2, 1), (0, -1), (1, -1), (2, -1)]}
    expected[False] = [(1, 1), (2, 1), (0, -1), (1, -1), (2, -1)]
    for t in (0.1, 0.2, 0.4, 0.5, 0.7, 0.8, 0.45, 0.1):
        limit.set_time(t)
        constraint = limit.compute_qp_inequalities(configuration, 0.01)
        finite = not 0.3 <= t + 0.01 < 0.6
        assert limit.last_rows == expected[finite], t
        assert constraint.G is not None and constraint.G.shape[0] == len(expected[finite])
