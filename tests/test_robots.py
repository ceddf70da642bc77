"""Tests of bfr_qp.robots and the shipped MJCF models."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from bfr_qp.exceptions import (
    BfrError,
    InvalidConfigurationError,
    InvalidModelError,
    InvalidParameterError,
    UnknownNameError,
)
from bfr_qp.robots import Robot, available_robots, load_robot

MODELS_DIR = Path(__file__).resolve().parents[1] / "bfr_qp" / "models"
PI = math.pi

# --------------------------------------------------------------- published data
# Franka FCI "Robot and interface specifications": modified DH rows (a, d, alpha).
PANDA_MDH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -PI / 2),
    (0.0, 0.316, PI / 2),
    (0.0825, 0.0, PI / 2),
    (-0.0825, 0.384, -PI / 2),
    (0.0, 0.0, PI / 2),
    (0.088, 0.0, PI / 2),
]
PANDA_FLANGE = (0.0, 0.107, 0.0)  # theta = 0
PANDA_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
PANDA_VEL = [2.1750] * 4 + [2.6100] * 3
PANDA_HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]

# KUKA LBR iiwa 14 R820, standard DH (d, alpha), a = 0, theta offset 0.
IIWA_D = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126]
IIWA_ALPHA = [-PI / 2, PI / 2, PI / 2, -PI / 2, -PI / 2, PI / 2, 0.0]
IIWA_RANGE_DEG = [170, 120, 170, 120, 170, 120, 175]
IIWA_VEL_DEG = [85, 85, 100, 75, 130, 135, 135]

PLANAR_L = [0.5, 0.4, 0.3]
PLANAR_LOWER = [-2.6, -2.4, -2.4]
PLANAR_UPPER = [2.6, 2.4, 2.4]


# ------------------------------------------------------------ hand-written DH
def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)


def rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def modified_dh(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig: RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    return rot_x(alpha) @ trans(a, 0, 0) @ rot_z(theta) @ trans(0, 0, d)


def standard_dh(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Classic: RotZ(theta) TransZ(d) TransX(a) RotX(alpha)."""
    return rot_z(theta) @ trans(0, 0, d) @ trans(a, 0, 0) @ rot_x(alpha)


def panda_fk(q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    for (a, d, alpha), qi in zip(PANDA_MDH, q, strict=True):
        T = T @ modified_dh(a, d, alpha, qi)
    a, d, alpha = PANDA_FLANGE
    return T @ modified_dh(a, d, alpha, 0.0)


def iiwa_fk(q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    for d, alpha, qi in zip(IIWA_D, IIWA_ALPHA, q, strict=True):
        T = T @ standard_dh(0.0, d, alpha, qi)
    return T


def site_pose(robot: Robot, q: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(robot.model, data)
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[robot.frame_id].reshape(3, 3)
    T[:3, 3] = data.site_xpos[robot.frame_id]
    return T


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix, robust near 0."""
    skew = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return math.atan2(0.5 * np.linalg.norm(skew), 0.5 * (np.trace(R) - 1.0))


def random_configs(robot: Robot, n: int = 20, seed: int = 12345) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))


def site_jacobian(robot: Robot, q: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q
    mujoco.mj_forward(robot.model, data)
    jp = np.zeros((3, robot.nv))
    jr = np.zeros((3, robot.nv))
    mujoco.mj_jacSite(robot.model, data, jp, jr, robot.frame_id)
    return np.vstack([jp, jr])


@pytest.fixture(scope="module")
def panda() -> Robot:
    return load_robot("panda")


@pytest.fixture(scope="module")
def iiwa() -> Robot:
    return load_robot("iiwa14")


@pytest.fixture(scope="module")
def planar() -> Robot:
    return load_robot("planar3")


# ----------------------------------------------------------------- shipped FK
@pytest.mark.parametrize(("robot_name", "fk"), [("panda", panda_fk), ("iiwa14", iiwa_fk)])
def test_fk_matches_dh_table(robot_name: str, fk) -> None:
    robot = load_robot(robot_name)
    configs = random_configs(robot)
    assert configs.shape == (20, 7)
    for q in configs:
        assert robot.is_within_limits(q)
        T_mj = site_pose(robot, q)
        T_dh = fk(q)
        assert np.linalg.norm(T_mj[:3, 3] - T_dh[:3, 3]) < 1e-9
        assert rotation_angle(T_dh[:3, :3].T @ T_mj[:3, :3]) < 1e-9


def test_fk_at_zero_known_values(panda: Robot, iiwa: Robot) -> None:
    # Panda at q = 0 (outside q4's range, but FK is defined): flange at
    # x = 0.0825 - 0.0825 + 0.088 = 0.088, z = 0.333 + 0.316 + 0.384 - 0.107 = 0.926.
    T = site_pose(panda, np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [0.088, 0.0, 0.926], atol=1e-12)
    # Flange normal points down at q = 0.
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    # iiwa at q = 0 is straight up: 0.36 + 0.42 + 0.40 + 0.126 = 1.306 m.
    T = site_pose(iiwa, np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 1.306], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_planar3_fk_closed_form(planar: Robot) -> None:
    l1, l2, l3 = PLANAR_L
    for q in random_configs(planar, seed=7):
        c1, c12, c123 = np.cos(np.cumsum(q))
        s1, s12, s123 = np.sin(np.cumsum(q))
        expected = np.array([l1 * c1 + l2 * c12 + l3 * c123, l1 * s1 + l2 * s12 + l3 * s123, 0])
        T = site_pose(planar, q)
        assert np.linalg.norm(T[:3, 3] - expected) < 1e-12
        yaw = q.sum()
        R_expected = rot_z(yaw)[:3, :3]
        assert rotation_angle(R_expected.T @ T[:3, :3]) < 1e-12
        # Tool x along the last link, z along world z.
        np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-12)
    # Hinge axes along world z.
    data = mujoco.MjData(planar.model)
    mujoco.mj_kinematics(planar.model, data)
    np.testing.assert_allclose(data.xaxis, np.tile([0, 0, 1.0], (3, 1)), atol=1e-12)


# ---------------------------------------------------------------- limits data
def test_panda_limits(panda: Robot) -> None:
    np.testing.assert_allclose(panda.lower, PANDA_LOWER, atol=1e-4)
    np.testing.assert_allclose(panda.upper, PANDA_UPPER, atol=1e-4)
    np.testing.assert_allclose(panda.velocity_limits, PANDA_VEL, atol=1e-4)
    assert panda.limited.tolist() == [True] * 7


def test_iiwa_limits(iiwa: Robot) -> None:
    np.testing.assert_allclose(np.rad2deg(iiwa.upper), IIWA_RANGE_DEG, atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(iiwa.lower), [-r for r in IIWA_RANGE_DEG], atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(iiwa.velocity_limits), IIWA_VEL_DEG, atol=1e-4)
    assert iiwa.limited.tolist() == [True] * 7


def test_planar3_limits(planar: Robot) -> None:
    np.testing.assert_allclose(planar.lower, PLANAR_LOWER, atol=1e-12)
    np.testing.assert_allclose(planar.upper, PLANAR_UPPER, atol=1e-12)
    np.testing.assert_allclose(planar.velocity_limits, [2.0, 2.0, 2.0], atol=1e-12)


def test_model_options_and_joints() -> None:
    for name in ("panda", "iiwa14", "planar3"):  # the shipped capsule models
        robot = load_robot(name)
        m = robot.model
        assert m.opt.timestep == pytest.approx(0.001)
        np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, 0.0])
        assert all(int(t) == int(mujoco.mjtJoint.mjJNT_HINGE) for t in m.jnt_type)
        assert m.ngeom > 0
        assert all(int(t) == int(mujoco.mjtGeom.mjGEOM_CAPSULE) for t in m.geom_type)
        assert robot.frame_name == "tool"
        assert robot.frame_type == "site"
        assert robot.name == name


# ---------------------------------------------------------------------- homes
def test_panda_home(panda: Robot) -> None:
    np.testing.assert_allclose(panda.home, PANDA_HOME, atol=0)


@pytest.mark.parametrize("name", ["panda", "iiwa14"])
def test_home_inside_limits_and_not_singular(name: str) -> None:
    robot = load_robot(name)
    margin = 0.05
    assert np.all(robot.home > robot.lower + margin)
    assert np.all(robot.home < robot.upper - margin)
    J = site_jacobian(robot, robot.home)
    assert J.shape == (6, 7)
    assert np.linalg.matrix_rank(J) == 6
    assert np.linalg.svd(J, compute_uv=False).min() > 0.05


def test_planar3_home(planar: Robot) -> None:
    np.testing.assert_allclose(planar.home, [0.3, 0.9, 0.8])
    assert planar.is_within_limits(planar.home)
    J = site_jacobian(planar, planar.home)
    J_planar = J[[0, 1, 5]]  # x, y, yaw
    l1, l2, _ = PLANAR_L
    # det of the planar 3R task Jacobian is l1 l2 sin(q2).
    assert np.linalg.det(J_planar) == pytest.approx(l1 * l2 * math.sin(0.9), abs=1e-12)
    assert np.linalg.svd(J_planar, compute_uv=False).min() > 0.05


# ---------------------------------------------------------------- Robot API
def test_api_shapes_and_names(panda: Robot) -> None:
    # the shipped models, then the mesh robots of bfr_qp.mesh_models (tests/test_mesh_models.py)
    assert available_robots() == ("panda", "iiwa14", "planar3", "panda_mesh", "iiwa14_mesh")
    assert panda.nq == panda.nv == 7
    assert panda.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    assert panda.frame_id == mujoco.mj_name2id(panda.model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    vmap = panda.velocity_limit_map()
    assert vmap == dict(zip(panda.joint_names, PANDA_VEL, strict=True))
    assert not panda.home.flags.writeable
    with pytest.raises(AttributeError):
        panda.name = "other"  # type: ignore[misc]


def test_velocity_limit_map_works_with_mink(panda: Robot) -> None:
    import mink

    limit = mink.VelocityLimit(panda.model, panda.velocity_limit_map())
    np.testing.assert_array_equal(limit.indices, np.arange(7))
    np.testing.assert_allclose(limit.limit, PANDA_VEL)


def test_check_configuration(panda: Robot) -> None:
    q = panda.check_configuration([0.0] * 7)
    assert q.dtype == np.float64
    assert q.shape == (7,)
    # Limits are not enforced (q4 = 0 is outside [-3.0718, -0.0698]).
    assert not panda.is_within_limits(q)
    with pytest.raises(InvalidConfigurationError, match=r"q_goal must have shape \(7,\).*\(6,\)"):
        panda.check_configuration(np.zeros(6), name="q_goal")
    with pytest.raises(InvalidConfigurationError, match=r"q must be finite.*\[3\].*nan"):
        panda.check_configuration([0, 0, 0, np.nan, 0, 0, 0])
    with pytest.raises(InvalidConfigurationError, match="q must be a numeric"):
        panda.check_configuration(["a"] * 7)


def test_is_within_limits(panda: Robot) -> None:
    q = panda.home.copy()
    assert panda.is_within_limits(q)
    q[0] = 2.8973 + 1e-3
    assert not panda.is_within_limits(q)
    assert panda.is_within_limits(q, tol=2e-3)
    with pytest.raises(InvalidParameterError, match="tol"):
        panda.is_within_limits(q, tol=-1.0)


# -------------------------------------------------------------- from_model
USER_XML = """
<mujoco model="user_arm">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <body name="arm">
        <joint name="shoulder" type="hinge" axis="0 0 1" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02"/>
        <body name="slider" pos="0.5 0 0">
          <joint name="slide" type="slide" axis="1 0 0"/>
          <geom type="sphere" size="0.03"/>
          <site name="tip" pos="0.1 0 0"/>
          <site name="tip2" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

FREE_XML = """
<mujoco>
  <worldbody>
    <body name="floating">
      <freejoint name="root"/>
      <geom type="sphere" size="0.1"/>
      <site name="tool"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture()
def user_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(USER_XML)


def test_from_model_with_user_mjmodel(user_model: mujoco.MjModel) -> None:
    robot = Robot.from_model(user_model, "tip")
    assert robot.model is user_model
    assert robot.name == "user_arm"
    assert robot.nq == 2
    np.testing.assert_array_equal(robot.home, user_model.qpos0)
    assert robot.velocity_limits is None
    assert robot.velocity_limit_map() == {}
    np.testing.assert_array_equal(robot.lower, [-1.0, -np.inf])
    np.testing.assert_array_equal(robot.upper, [1.0, np.inf])
    assert robot.limited.tolist() == [True, False]
    assert robot.joint_names == ("shoulder", "slide")

    body_robot = Robot.from_model(
        user_model, "slider", frame_type="body", home=[0.2, 0.1], velocity_limits=[1.0, 0.5]
    )
    assert body_robot.frame_id == user_model.body("slider").id
    assert body_robot.velocity_limit_map() == {"shoulder": 1.0, "slide": 0.5}
    np.testing.assert_array_equal(body_robot.home, [0.2, 0.1])
    assert body_robot.is_within_limits([0.2, 100.0])


def test_from_model_with_file_path(tmp_path: Path) -> None:
    path = tmp_path / "my_arm.xml"
    path.write_text(USER_XML)
    robot = Robot.from_model(path, "tip")
    assert robot.name == "my_arm"
    assert robot.nq == 2
    robot_str = Robot.from_model(str(path), "tip", name="custom")
    assert robot_str.name == "custom"
    # The shipped file loads the same as load_robot, keyframe and numeric included.
    panda = Robot.from_model(MODELS_DIR / "panda.xml", "tool")
    np.testing.assert_allclose(panda.home, PANDA_HOME)
    np.testing.assert_allclose(panda.velocity_limits, PANDA_VEL)
    # MJCF given as a string.
    assert Robot.from_model(USER_XML, "tip").name == "user_arm"


def test_from_model_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InvalidModelError, match="model file not found"):
        Robot.from_model(tmp_path / "nope.xml", "tool")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='bogus'/></body></worldbody></mujoco>")
    with pytest.raises(InvalidModelError, match="could not compile"):
        Robot.from_model(bad, "tool")
    with pytest.raises(InvalidModelError, match="model must be"):
        Robot.from_model(42, "tool")  # type: ignore[arg-type]


# --------------------------------------------------------------------- errors
def test_unknown_robot_name() -> None:
    with pytest.raises(UnknownNameError) as info:
        load_robot("ur5")
    message = str(info.value)
    assert "'ur5'" in message
    for valid in ("panda", "iiwa14", "planar3"):
        assert valid in message
    assert isinstance(info.value, KeyError)
    assert isinstance(info.value, BfrError)


def test_unknown_frame_lists_available(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidModelError, match="frame_name 'flange'") as info:
        Robot.from_model(user_model, "flange")
    assert "'tip'" in str(info.value)
    assert "'tip2'" in str(info.value)
    with pytest.raises(InvalidModelError, match="frame_name 'tip'") as info:
        Robot.from_model(user_model, "tip", frame_type="body")
    for body in ("'base'", "'arm'", "'slider'"):
        assert body in str(info.value)


def test_bad_frame_type(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidModelError, match=r"frame_type.*'joint'"):
        Robot.from_model(user_model, "tip", frame_type="joint")


def test_frame_fixed_to_world(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidModelError, match="frame_name 'base'.*fixed to the world"):
        Robot.from_model(user_model, "base", frame_type="body")


def test_home_wrong_length(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidConfigurationError, match=r"home must have shape \(2,\).*\(3,\)"):
        Robot.from_model(user_model, "tip", home=[0.0, 0.0, 0.0])


def test_home_nan(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidConfigurationError, match=r"home must be finite.*\[1\]"):
        Robot.from_model(user_model, "tip", home=[0.0, np.nan])


def test_negative_velocity_limit(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidParameterError, match=r"velocity_limits must be > 0.*\[0\]"):
        Robot.from_model(user_model, "tip", velocity_limits=[-1.0, 1.0])
    with pytest.raises(InvalidParameterError, match=r"velocity_limits must have shape \(2,\)"):
        Robot.from_model(user_model, "tip", velocity_limits=[1.0])
    with pytest.raises(InvalidParameterError, match="velocity_limits must be finite"):
        Robot.from_model(user_model, "tip", velocity_limits=[np.inf, 1.0])


def test_free_joint_rejected() -> None:
    model = mujoco.MjModel.from_xml_string(FREE_XML)
    with pytest.raises(InvalidModelError, match=r"unsupported joints 'root' \(free\)"):
        Robot.from_model(model, "tool")


def test_direct_construction_is_validated(user_model: mujoco.MjModel) -> None:
    with pytest.raises(InvalidConfigurationError, match="home"):
        Robot("x", user_model, "tip", "site", home=np.zeros(5))
    robot = Robot("x", user_model, "tip", "site", home=np.zeros(2))
    assert robot.velocity_limits is None


def test_panda_carries_its_published_acceleration_and_jerk_limits():
    panda = load_robot("panda")
    np.testing.assert_array_equal(panda.acceleration_limits, [15, 7.5, 10, 12.5, 15, 20, 20])
    np.testing.assert_array_equal(panda.jerk_limits, [7500, 3750, 5000, 6250, 7500, 10000, 10000])
    assert not panda.acceleration_limits.flags.writeable


def test_iiwa_has_no_acceleration_limits_unless_given():
    import dataclasses

    iiwa = load_robot("iiwa14")
    assert iiwa.acceleration_limits is None and iiwa.jerk_limits is None
    limited = dataclasses.replace(iiwa, acceleration_limits=np.full(7, 10.0))
    np.testing.assert_array_equal(limited.acceleration_limits, np.full(7, 10.0))
    with pytest.raises(InvalidParameterError, match=r"acceleration_limits must be > 0"):
        dataclasses.replace(iiwa, acceleration_limits=np.zeros(7))
    with pytest.raises(InvalidParameterError, match=r"jerk_limits must have shape \(7,\)"):
        dataclasses.replace(iiwa, jerk_limits=[1.0])


def test_user_model_limits_from_arguments_or_numerics():
    xml = """
    <mujoco><custom><numeric name="acceleration_limits" size="1" data="3"/></custom>
    <worldbody><body name="b"><joint name="j" type="hinge" range="-1 1"/>
    <geom size="0.1" mass="1"/><site name="tip" pos="0.5 0 0"/></body></worldbody></mujoco>
    """
    robot = Robot.from_model(xml, "tip")
    np.testing.assert_array_equal(robot.acceleration_limits, [3.0])
    assert robot.jerk_limits is None
    robot = Robot.from_model(xml, "tip", acceleration_limits=[5.0], jerk_limits=[50.0])
    np.testing.assert_array_equal(robot.acceleration_limits, [5.0])
    np.testing.assert_array_equal(robot.jerk_limits, [50.0])
    bad = xml.replace('size="1" data="3"', 'size="2" data="3 4"')
    with pytest.raises(InvalidModelError, match="acceleration_limits"):
        Robot.from_model(bad, "tip")
