"""Tests of bfr_qp.deviation: delta, J_delta and d_t(delta) against finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bfr_qp import so3
from bfr_qp.deviation import Frame, compute_deviation, deviation_from_pose
from bfr_qp.exceptions import InvalidModelError
from bfr_qp.paths import Circle, LinearTiming, NominalPath, RotationAboutAxis
from bfr_qp.robots import load_robot

H = 1e-6
TOL = 1e-6
ROBOTS = ("panda", "iiwa14")


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_configuration(robot, rng: np.random.Generator) -> np.ndarray:
    lo, hi = robot.lower, robot.upper
    return lo + (hi - lo) * rng.uniform(0.1, 0.9, size=robot.nq)


def kinematics(model: mujoco.MjModel, q: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data


def moving_path(R_at_t: np.ndarray, p_at_t: np.ndarray, phi: np.ndarray, t: float) -> NominalPath:
    """Circle + rotation about the local z axis whose nominal pose at ``t`` is offset.

    At time ``t`` the nominal rotation is ``R_at_t exp(-phi)``, so that
    ``log(R_d^T R) = phi`` for a frame at rotation ``R_at_t``, and the nominal position
    is 3 cm away from ``p_at_t``.
    """
    duration, angle = 4.0, 2.5
    s = t / duration
    R0 = R_at_t @ so3.exp(-phi) @ so3.exp(-np.array([0.0, 0.0, angle * s]))
    circle = Circle(p_at_t + np.array([0.02, -0.1, 0.03]), 0.1, normal=[0.3, 0.2, 1.0])
    return NominalPath(
        circle, RotationAboutAxis(R0, [0.0, 0.0, 1.0], angle), LinearTiming(duration)
    )


def delta_at(frame: Frame, model, q: np.ndarray, path: NominalPath, t: float) -> np.ndarray:
    R, p = frame.pose(kinematics(model, q))
    return deviation_from_pose(R, p, path.sample(t))


def fd_errors(robot, q: np.ndarray, path: NominalPath, t: float) -> tuple[float, float]:
    model = robot.model
    frame = Frame(model, robot.frame_name, robot.frame_type)
    dev = compute_deviation(frame, kinematics(model, q), path.sample(t))
    J_fd = np.empty((6, robot.nv))
    for j in range(robot.nv):
        dq = np.zeros(robot.nq)
        dq[j] = H
        J_fd[:, j] = (
            delta_at(frame, model, q + dq, path, t) - delta_at(frame, model, q - dq, path, t)
        ) / (2.0 * H)
    dt_fd = (delta_at(frame, model, q, path, t + H) - delta_at(frame, model, q, path, t - H)) / (
        2.0 * H
    )
    return (
        float(np.abs(dev.jacobian - J_fd).max()),
        float(np.abs(dev.time_derivative - dt_fd).max()),
    )


def current_pose(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    return frame.pose(kinematics(robot.model, q))


@pytest.mark.parametrize("name", ROBOTS)
def test_jacobian_and_time_derivative_random(name: str) -> None:
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    for _ in range(8):
        q = random_configuration(robot, rng)
        R, p = current_pose(robot, q)
        phi = rng.uniform(0.05, 2.5) * random_unit(rng)
        t = rng.uniform(0.5, 3.5)
        path = moving_path(R, p, phi, t)
        delta = delta_at(Frame(robot.model, "tool"), robot.model, q, path, t)
        assert np.abs(delta[3:] - phi).max() < 1e-9
        err_J, err_t = fd_errors(robot, q, path, t)
        assert err_J < TOL, err_J
        assert err_t < TOL, err_t


@pytest.mark.parametrize("name", ROBOTS)
def test_zero_rotational_deviation(name: str) -> None:
    """Nominal = current pose (delta = 0): the series branch of Jr^{-1} is exercised."""
    robot = load_robot(name)
    rng = np.random.default_rng(11)
    for _ in range(4):
        q = random_configuration(robot, rng)
        R, p = current_pose(robot, q)
        t = rng.uniform(0.5, 3.5)
        path = moving_path(R, p, np.zeros(3), t)
        nominal = path.sample(t)
        # Put the nominal position on the frame too: full delta = 0.
        path_pos = NominalPath(
            Circle(p - (nominal.p - path.position.center), 0.1, normal=[0.3, 0.2, 1.0]),
            path.orientation,
            path.timing,
        )
        frame = Frame(robot.model, "tool")
        assert np.abs(delta_at(frame, robot.model, q, path_pos, t)).max() < 1e-12
        err_J, err_t = fd_errors(robot, q, path_pos, t)
        assert err_J < TOL, err_J
        assert err_t < TOL, err_t


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("gap", [0.05, 0.1])
def test_deviation_near_pi(name: str, gap: float) -> None:
    robot = load_robot(name)
    rng = np.random.default_rng(13)
    for _ in range(4):
        q = random_configuration(robot, rng)
        R, p = current_pose(robot, q)
        phi = (np.pi - gap) * random_unit(rng)
        t = rng.uniform(0.5, 3.5)
        path = moving_path(R, p, phi, t)
        delta = delta_at(Frame(robot.model, "tool"), robot.model, q, path, t)
        assert np.linalg.norm(delta[3:]) == pytest.approx(np.pi - gap, abs=1e-9)
        err_J, err_t = fd_errors(robot, q, path, t)
        assert err_J < TOL, err_J
        assert err_t < TOL, err_t


def test_jacobian_of_a_body_frame() -> None:
    robot = load_robot("panda")
    body = robot.model.body(robot.model.site_bodyid[robot.frame_id]).name
    frame = Frame(robot.model, body, "body")
    q = random_configuration(robot, np.random.default_rng(3))
    data = kinematics(robot.model, q)
    R, p = frame.pose(data)
    path = moving_path(R, p, np.array([0.1, -0.2, 0.3]), 1.0)
    dev = compute_deviation(frame, data, path.sample(1.0))
    J_fd = np.empty((6, robot.nv))
    for j in range(robot.nv):
        dq = np.zeros(robot.nq)
        dq[j] = H
        J_fd[:, j] = (
            delta_at(frame, robot.model, q + dq, path, 1.0)
            - delta_at(frame, robot.model, q - dq, path, 1.0)
        ) / (2.0 * H)
    assert np.abs(dev.jacobian - J_fd).max() < TOL


def test_delta_definition_and_fields() -> None:
    robot = load_robot("panda")
    frame = Frame(robot.model, "tool")
    data = kinematics(robot.model, robot.home)
    R, p = frame.pose(data)
    phi = np.array([0.02, -0.03, 0.4])
    path = moving_path(R, p, phi, 2.0)
    nominal = path.sample(2.0)
    dev = compute_deviation(frame, data, nominal)
    assert np.allclose(dev.delta[:3], nominal.R.T @ (p - nominal.p), atol=1e-15)
    assert np.allclose(dev.delta[3:], phi, atol=1e-12)
    assert np.array_equal(dev.R, R) and np.array_equal(dev.p, p)
    assert dev.jacobian.shape == (6, robot.nv)
    assert dev.time_derivative.shape == (6,)
    assert np.array_equal(dev.delta, deviation_from_pose(R, p, nominal))


def test_frame_errors() -> None:
    model = load_robot("panda").model
    with pytest.raises(InvalidModelError, match="frame_type"):
        Frame(model, "tool", "joint")
    with pytest.raises(InvalidModelError, match="available"):
        Frame(model, "no_such_site")


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_deviation_kernels_compiled_equal_numpy_path(robot_name: str) -> None:
    """The deviation kernels (bfr_qp.compiled) give their numpy functions' results."""
    from bfr_qp import deviation
    from bfr_qp.compiled import numpy_path

    robot = load_robot(robot_name)
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    rng = np.random.default_rng(11)
    for k in range(12):
        data = kinematics(robot.model, random_configuration(robot, rng))
        R, p = frame.pose(data)
        jac = frame.jacobian(data)
        phi = random_unit(rng) * (1e-6, 0.3, 2.0, 3.1)[k % 4]
        nominal = moving_path(R, p, phi, 1.0).sample(1.0)
        args = (R, p, nominal.R, nominal.p, nominal.v, nominal.w, jac)
        for kernel, kargs in (
            (deviation.rotation_vector_pose_deviation, args[:4]),
            (deviation.position_deviation, (nominal.R, p, nominal.p)),
        ):
            fast, slow = kernel(*kargs), numpy_path(kernel)(*kargs)
            if not isinstance(fast[0], np.ndarray):  # one array, or three floats
                fast, slow = (fast,), (slow,)
            for a, b in zip(fast, slow, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
        # The fill form delta_at calls: the same six numbers into the caller's array.
        filled, slow_filled = np.full(6, np.nan), np.full(6, np.nan)
        deviation.rotation_vector_pose_deviation_into(*args[:4], filled)
        numpy_path(deviation.rotation_vector_pose_deviation_into)(*args[:4], slow_filled)
        np.testing.assert_array_equal(filled, deviation.rotation_vector_pose_deviation(*args[:4]))
        np.testing.assert_allclose(slow_filled, filled, rtol=1e-12, atol=1e-15)
        # The kernels that fill an output array: delta, d_t(delta), J_delta row-major.
        for kernel, kargs in (
            (deviation._rotation_vector_deviation, args),
            (deviation._deviation_arrays, (*args, tuple(phi.tolist()), so3.mat9(R))),
        ):
            fast, slow = np.full(12 + 6 * robot.nv, np.nan), np.full(12 + 6 * robot.nv, np.nan)
            kernel(*kargs, fast)
            numpy_path(kernel)(*kargs, slow)
            np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)
        # Independent reference: J_delta = blockdiag(R_d^T, Jr^{-1}(phi) R^T) jac.
        filled = np.empty(12 + 6 * robot.nv)
        deviation._rotation_vector_deviation(*args, filled)
        block = np.zeros((6, 6))
        block[:3, :3] = nominal.R.T
        block[3:, 3:] = so3.right_jacobian_inverse(filled[3:6]) @ R.T
        np.testing.assert_allclose(filled[12:].reshape(6, -1), block @ jac, atol=1e-12)
        # Independent reference: delta = [R_d^T (p - p_d); log(R_d^T R)] in numpy.
        expected = np.concatenate((nominal.R.T @ (p - nominal.p), phi))
        np.testing.assert_allclose(
            deviation.rotation_vector_pose_deviation(*args[:4]), expected, atol=1e-10
        )


def test_swing_twist_deviation_kernel_compiled_equal_numpy_path() -> None:
    """The swing-twist chart's fill kernel against its numpy path (rtol 1e-12) and the formula."""
    from bfr_qp import swing_twist
    from bfr_qp.compiled import numpy_path
    from bfr_qp.deviation import _swing_twist_deviation

    rng = np.random.default_rng(5)
    for _ in range(30):
        R, Rd = so3.exp(rng.normal(size=3)), so3.exp(rng.normal(size=3))
        p, p_d, v_d, w_d = (rng.normal(size=3) for _ in range(4))
        jac = rng.normal(size=(6, 7))
        sx, sy, tau = swing_twist.chart_angles(Rd, R)
        fast, slow = np.empty(54), np.empty(54)
        _swing_twist_deviation(R, p, Rd, p_d, v_d, w_d, jac, sx, sy, tau, fast)
        numpy_path(_swing_twist_deviation)(R, p, Rd, p_d, v_d, w_d, jac, sx, sy, tau, slow)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-14)
        M = swing_twist.rate_matrix(np.array([sx, sy, tau]))
        J = np.vstack((Rd.T @ jac[:3], M @ R.T @ jac[3:]))
        np.testing.assert_allclose(fast[12:].reshape(6, 7), J, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fast[:6], [*(Rd.T @ (p - p_d)), sx, sy, tau], atol=1e-14)
        rate = -np.concatenate((Rd.T @ (v_d + np.cross(w_d, p - p_d)), M @ R.T @ w_d))
        np.testing.assert_allclose(fast[6:12], rate, rtol=1e-10, atol=1e-12)


def test_swing_twist_pose_angles_kernel_compiled_equal_numpy_path_and_parts() -> None:
    """pose_deviation's swing-twist kernel: its numpy path (rtol 1e-12), its two parts'
    numbers bit for bit (position_deviation, chart_angles) and the formula (1e-14)."""
    from bfr_qp import swing_twist
    from bfr_qp.compiled import numpy_path
    from bfr_qp.deviation import pose_deviation, position_deviation, swing_twist_pose_angles_into

    rng = np.random.default_rng(9)
    for _ in range(30):
        R, Rd = so3.exp(rng.normal(size=3)), so3.exp(rng.normal(size=3))
        p, p_d = rng.normal(size=3), rng.normal(size=3)
        fast, slow = np.full(6, np.nan), np.full(6, np.nan)
        swing_twist_pose_angles_into(R, p, Rd, p_d, fast)
        numpy_path(swing_twist_pose_angles_into)(R, p, Rd, p_d, slow)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)
        parts = (*position_deviation(Rd, p, p_d), *swing_twist.chart_angles(Rd, R))
        assert fast.tolist() == list(parts)
        np.testing.assert_allclose(fast[:3], Rd.T @ (p - p_d), atol=1e-14)
        reference = float(rng.uniform(-20.0, 20.0))
        delta = pose_deviation(R, p, Rd, p_d, "swing_twist", reference)
        assert delta[:5].tolist() == list(parts[:5])
        assert delta[5] == swing_twist.unwrapped(parts[5], reference)
