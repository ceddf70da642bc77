"""Controlled joints and the capped secondary pull (issue 12, item 1).

The shipped Panda plus two 0-0.04 m finger slide joints on its flange: with every joint
controlled and the plain gradient, the fingers' joint-limit gradient (125 m/s at kn = 5)
dominated the law's speed scaling and diverged without velocity limits. Here: by default
the fingers are held (they do not move the tool), every method then moves the arm exactly
as on the 7-joint Panda; with the fingers controlled the capped pull keeps them sane.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from bfr_qp import (
    AnalyticController,
    FixedOrientation,
    Line,
    LinearTiming,
    NominalPath,
    Region,
    Robot,
    classic_controller,
    load_robot,
    simulate,
)
from bfr_qp.baselines import MinkClampController, MinkSoftController
from bfr_qp.exceptions import InvalidModelError, InvalidParameterError
from bfr_qp.joint_selection import MAX_PULL, HeldJointsLimit, chain_joints, secondary_gains
from bfr_qp.qp import QPController

FINGERS = """
                    <body name="left_finger" pos="0 0 0.107">
                      <inertial pos="0 0 0.02" mass="0.02" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="finger_left" type="slide" axis="0 1 0" range="0 0.04"/>
                    </body>
                    <body name="right_finger" pos="0 0 0.107">
                      <inertial pos="0 0 0.02" mass="0.02" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="finger_right" type="slide" axis="0 -1 0" range="0 0.04"/>
                    </body>"""

ARM = tuple(f"joint{i}" for i in range(1, 8))
DT = 0.01
KN = 5.0


def _panda_with_fingers(velocity_limits: bool = True) -> str:
    """The shipped Panda's MJCF with two finger slide joints (0-0.04 m) on the flange."""
    xml = (resources.files("bfr_qp") / "models" / "panda.xml").read_text(encoding="utf-8")
    site = 'rgba="1 0 0 1"/>'
    assert xml.count(site) == 1
    xml = xml.replace(site, site + FINGERS)
    velocity = 'size="7"\n             data="2.1750 2.1750 2.1750 2.1750 2.6100 2.6100 2.6100"'
    assert velocity in xml
    new = 'size="9" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61 0.2 0.2"'
    xml = xml.replace(velocity, new if velocity_limits else 'size="7" data="0 0 0 0 0 0 0"')
    if not velocity_limits:
        xml = xml.replace('name="velocity_limits"', 'name="unused_velocity_limits"')
    xml = xml.replace(
        'size="7" data="15 7.5 10 12.5 15 20 20"', 'size="9" data="15 7.5 10 12.5 15 20 20 5 5"'
    )
    xml = xml.replace(
        'size="7" data="7500 3750 5000 6250 7500 10000 10000"',
        'size="9" data="7500 3750 5000 6250 7500 10000 10000 2500 2500"',
    )
    # Fingers closed at home (q = 0, their lower limit: the largest gradient).
    return xml.replace(
        'qpos="0 -0.785 0 -2.356 0 1.571 0.785"', 'qpos="0 -0.785 0 -2.356 0 1.571 0.785 0 0"'
    )


@pytest.fixture(scope="module")
def fingers() -> Robot:
    return Robot.from_model(_panda_with_fingers(), "tool", name="panda_fingers")


def _problem(robot: Robot):
    R, p = robot.frame_pose()
    path = NominalPath(Line(p, p + [0.05, 0.0, 0.0]), FixedOrientation(R), LinearTiming(1.0))
    region = Region.from_axes(
        tracked=["x", "y", "z"], bounded={"rx": (-0.1, 0.1), "ry": (-0.1, 0.1)}, free=["rz"]
    )
    return path, region


def _methods():
    return {
        "analytic": lambda r, p, a, **k: AnalyticController(r, p, a, kp=10.0, kn=KN, **k),
        "classic": lambda r, p, a, **k: classic_controller(r, p, a, kp=10.0, kn=KN, **k),
        "qp": lambda r, p, a, **k: QPController(r, p, a, kp=10.0, kn=KN, **k),
        "mink-soft": lambda r, p, a, **k: MinkSoftController(r, p, a, kp=10.0, kn=KN, **k),
        "mink-clamp": lambda r, p, a, **k: MinkClampController(r, p, a, kp=10.0, kn=KN, **k),
    }


def _tracking_error(traj, region) -> float:
    return float(np.abs(traj.delta[:, region.tracked]).max())


def _bound_ratio(traj, region) -> float:
    X = region.bounded
    b = region.bounds()  # constant region (the classic law's trajectory records zeros)
    d, lo, hi = traj.delta[:, X], b.lo[X], b.hi[X]
    return float(np.where(d >= 0.0, d / hi, d / lo).max())


def test_default_joints_are_the_frames_chain(fingers) -> None:
    assert fingers.nv == 9
    assert fingers.joints == ARM
    assert fingers.controlled.tolist() == [True] * 7 + [False] * 2
    assert load_robot("panda").joints == ARM
    assert load_robot("planar3").controlled.all()
    body = int(fingers.model.site_bodyid[fingers.frame_id])
    assert chain_joints(fingers.model, body).sum() == 7
    every = fingers.with_joints([*ARM, "finger_left", "finger_right"])
    assert every.controlled.all()
    assert every.joints == (*ARM, "finger_left", "finger_right")


@pytest.mark.parametrize("method", list(_methods()))
def test_fingers_held_and_arm_moves_as_without_them(fingers, method) -> None:
    """Every method: fingers exactly still, the arm's run that of the 7-joint Panda."""
    panda = load_robot("panda")
    build = _methods()[method]
    path, region = _problem(panda)
    plain = simulate(build(panda, path, region), panda.home, DT)
    path9, region9 = _problem(fingers)
    traj = simulate(build(fingers, path9, region9), fingers.home, DT)
    assert np.all(traj.qdot[:, 7:] == 0.0)
    assert np.all(traj.q[:, 7:] == 0.0)
    error, ratio = _tracking_error(traj, region9), _bound_ratio(traj, region9)
    if method.startswith("mink"):
        # mink's QP carries the held fingers as variables pinned by rows: its (soft,
        # nearly singular) solve takes another numerical path; same run to 3e-3 rad.
        assert np.abs(traj.q[:, :7] - plain.q).max() <= 3e-3
        assert error <= _tracking_error(plain, region) * 1.05 + 1e-6
    else:
        assert np.abs(traj.q[:, :7] - plain.q).max() <= 1e-8
        assert error <= _tracking_error(plain, region) + 1e-9
        assert error <= 1e-4, f"{method}: tracking error {error:.3g} m"
        assert ratio <= 1.0 + 1e-6, f"{method}: bound ratio {ratio}"


@pytest.mark.parametrize("method", ["analytic", "qp", "mink-soft"])
def test_controller_joints_argument(fingers, method) -> None:
    """``joints=[...]`` on a controller: only those move (here joint 7 held too)."""
    path, region = _problem(fingers)
    ctrl = _methods()[method](fingers, path, region, joints=ARM[:6])
    assert ctrl.robot.joints == ARM[:6]
    traj = simulate(ctrl, fingers.home, DT, duration=0.3)
    assert np.all(traj.qdot[:, 6:] == 0.0)
    assert np.abs(traj.qdot[:, :6]).max() > 1e-3


def test_plain_gradient_reproduces_the_issue(fingers, monkeypatch) -> None:
    """Uncapped (the plain gradient), the fingers' pull scales the secondary part to 0.0016."""
    import bfr_qp.joint_selection as selection

    monkeypatch.setattr(selection, "MAX_PULL", np.inf)
    every = fingers.with_joints([*ARM, "finger_left", "finger_right"])
    path, region = _problem(every)
    traj = simulate(AnalyticController(every, path, region, kp=10.0, kn=KN), every.home, DT)
    scale = np.array([i["speed_scale"] for i in traj.info])
    assert scale.min() == pytest.approx(0.2 / (KN / 0.04), rel=1e-6)  # 0.2 m/s over 125 m/s
    assert np.abs(traj.qdot[:, 7:]).max() == pytest.approx(0.2)  # fingers at full speed


def test_fingers_controlled_pull_is_capped(fingers) -> None:
    """With the fingers controlled: no joint pulled by more than MAX_PULL of its range."""
    every = fingers.with_joints([*ARM, "finger_left", "finger_right"])
    path, region = _problem(every)
    law = AnalyticController(every, path, region, kp=10.0, kn=KN)
    gains = law.secondary_gains(DT)
    pot = law.potential
    # At a limit |grad_j H| = 1 / w_j: the pull per step is gains_j dt / w_j.
    pull = gains[pot.indices] * DT / pot.width
    assert np.all(pull <= MAX_PULL * pot.width + 1e-15)
    # The arm keeps the plain gain kn (its pull is 5 * 0.01 / 3.0^2 = 0.0056 of a range).
    assert np.all(gains[:7] == KN)
    # Uncapped, a finger would move 0.05 / 0.04 = 1.25 m per step (31 ranges).
    assert KN * DT / 0.04 > 30 * 0.04
    traj = simulate(law, every.home, DT)
    plain_panda = load_robot("panda")
    p7, r7 = _problem(plain_panda)
    plain = simulate(AnalyticController(plain_panda, p7, r7, kp=10.0, kn=KN), plain_panda.home, DT)
    scale = np.array([i["speed_scale"] for i in traj.info])
    assert scale.min() >= 0.99, f"speed scaling dropped to {scale.min():.3g}"
    assert _tracking_error(traj, region) <= _tracking_error(plain, r7) + 1e-6
    assert _bound_ratio(traj, region) <= 1.0 + 1e-6
    fingers_q = traj.q[:, 7:]
    assert fingers_q.min() >= -1e-12 and fingers_q.max() <= 0.04
    assert np.abs(traj.qdot[:, 7:]).max() <= MAX_PULL * 0.04 / DT + 1e-12  # 0.2 m/s


@pytest.mark.parametrize("method", ["analytic", "qp"])
def test_no_velocity_limits_no_divergence(method) -> None:
    """Without velocity limits and with the fingers controlled the run stays finite and tame.

    The uncapped gradient step of a finger is ``z+ = (1 - 2 kn dt / w^2) z`` = -61.5 z
    per step (it diverged to 5.7e11 m/s); capped it is ``(1 - 2 MAX_PULL) z``.
    """
    with pytest.warns(UserWarning, match="no joint velocity limits"):
        robot = Robot.from_model(_panda_with_fingers(velocity_limits=False), "tool")
    robot = robot.with_joints([*ARM, "finger_left", "finger_right"])
    path, region = _problem(robot)
    ctrl = _methods()[method](robot, path, region)
    traj = simulate(ctrl, robot.home, DT)
    assert np.all(np.isfinite(traj.qdot))
    assert np.abs(traj.qdot[:, 7:]).max() <= MAX_PULL * 0.04 / DT + 1e-9
    assert np.abs(traj.qdot).max() < 2.0
    assert traj.q[:, 7:].min() >= -1e-9 and traj.q[:, 7:].max() <= 0.04 + 1e-9
    # The fingers converge to mid-range (0.02 m).
    assert np.abs(traj.q[-1, 7:] - 0.02).max() < 1e-3
    assert _tracking_error(traj, region) <= 1e-4


def test_secondary_gains_unchanged_on_shipped_arms() -> None:
    """The cap never bites on the shipped arms at the scenarios' kn dt (<= 20 * 0.005)."""
    for name in ("panda", "iiwa14", "planar3"):
        robot = load_robot(name)
        path, region = _problem(robot) if name != "planar3" else (None, None)
        from bfr_qp.joint_limits import JointLimitPotential

        pot = JointLimitPotential(robot.model)
        gains = secondary_gains(pot, 20.0, 0.005, robot.controlled)
        assert np.all(gains == 20.0), name
        assert (20.0 * 0.005 / pot.width**2).max() < MAX_PULL / 4


def test_held_joints_limit_rows(fingers) -> None:
    limit = HeldJointsLimit(fingers.model, fingers.controlled)
    assert limit.G.shape == (4, 9) and np.all(limit.h == 0.0)
    assert limit.compute_qp_inequalities(None, DT).G is limit.G
    assert limit.compute_qp_inequalities(None, DT) is not None
    assert (
        HeldJointsLimit(fingers.model, np.ones(9, bool)).compute_qp_inequalities(None, DT).inactive
    )


def test_home_outside_limits_and_missing_velocity_limits_warn() -> None:
    """An MJCF robot: a home beyond a joint limit and missing velocity limits both warn."""
    from bfr_qp.exceptions import BfrWarning

    panda = load_robot("panda")
    home = panda.home.copy()
    home[3] = 0.0  # joint4's range is [-3.0718, -0.0698]
    with pytest.warns(BfrWarning, match=r"outside the joint limits on joints \['joint4'\]"):
        Robot.from_model(panda.model, "tool", home=home)
    xml = _panda_with_fingers(velocity_limits=False)
    with pytest.warns(BfrWarning, match="no joint velocity limits"):
        Robot.from_model(xml, "tool")


@pytest.mark.parametrize(
    ("joints", "exc", "part"),
    [
        ("joint1", InvalidParameterError, "sequence of joint names"),
        ([], InvalidParameterError, "at least one"),
        (["joint1", "joint1"], InvalidParameterError, "more than once"),
        (["joint1", 3], InvalidParameterError, "joint names"),
        (["gripper"], InvalidModelError, "'gripper'"),
        (["finger_left"], InvalidModelError, "none of them moves the frame"),
    ],
)
def test_bad_joints(fingers, joints, exc, part) -> None:
    with pytest.raises(exc, match=part):
        fingers.with_joints(joints)
    path, region = _problem(fingers)
    with pytest.raises(exc, match=part):
        AnalyticController(fingers, path, region, joints=joints)
