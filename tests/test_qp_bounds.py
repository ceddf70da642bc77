"""The QP holds region A and the joint limits on the Panda circle (DESIGN sections 4-5).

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
    LinearTiming,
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
    qp = QPController(robot, path, region, kp=10.0, kn=KN, solver="daqp")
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
