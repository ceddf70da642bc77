"""Deviation coordinates ``delta``, their Jacobian ``J_delta`` and time derivative.

This is the one implementation (docs/conventions.md, section 1) that the analytic law, the QP and
the metrics all call. For a frame with world pose ``(R, p)`` and a nominal pose
``(R_d, p_d)`` moving with world velocities ``(v_d, w_d)``::

    delta      = [ R_d^T (p - p_d) ; log(R_d^T R) ]
    d(delta)/dt = J_delta qdot + d_t(delta)
    J_delta    = [ R_d^T J_p ; Jr^{-1}(delta_r) R^T J_w ]
    d_t(delta) = [ -R_d^T (v_d + w_d x (p - p_d)) ; -Jr^{-1}(delta_r) R^T w_d ]

The paper's error (eq. 7) is ``e = -delta`` and its feedforward ``v_d`` is ``-d_t(delta)``.

The rotational part has two charts (:data:`ROTATION_CHARTS`): the rotation vector
``log(R_d^T R)`` above (the paper's, default) and the swing-twist chart of
:mod:`bfr_qp.swing_twist` (docs/conventions.md, section 9) for a tool that spins freely
about its axis z: ``delta_r = (swing_x, swing_y, twist)``, with the twist unwrapped against
``twist_reference``. Both share the form ``J_delta_r = M(delta_r) R^T J_w``,
``d_t(delta_r) = -M(delta_r) R^T w_d`` with the chart's rate matrix ``M``
(``Jr^{-1}`` for the rotation vector).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from . import so3, swing_twist
from .compiled import kernel
from .exceptions import InvalidModelError, InvalidRegionError
from .paths import NominalPose

SUPPORTED_FRAME_TYPES: tuple[str, ...] = ("site", "body")

ROTATION_CHARTS: tuple[str, ...] = ("rotation_vector", "swing_twist")
"""Charts of the rotational deviation: ``"rotation_vector"`` (default) and ``"swing_twist"``."""


def check_chart(chart: object) -> str:
    """Return ``chart`` if it is one of :data:`ROTATION_CHARTS`.

    Raises:
        InvalidRegionError: Any other value; the message lists the valid ones.

    """
    if not isinstance(chart, str) or chart not in ROTATION_CHARTS:
        raise InvalidRegionError(f"rotation must be one of {ROTATION_CHARTS}, got {chart!r}")
    return chart


def rotation_deviation(
    E: np.ndarray, chart: str = "rotation_vector", twist_reference: float | None = None
) -> np.ndarray:
    """Rotational deviation ``delta_r`` of ``E = R_d^T R`` in ``chart``.

    Args:
        E: Frame rotation in the nominal frame.
        chart: One of :data:`ROTATION_CHARTS`.
        twist_reference: Swing-twist chart only: the twist is unwrapped to the value
            nearest this one (``None``: in ``(-pi, pi]``).

    """
    if chart == "swing_twist":
        return swing_twist.chart(E, twist_reference)
    return so3.log_unchecked(E)  # E = R_d^T R of two rotations


def rotation_rate_matrix(delta_r: np.ndarray, chart: str = "rotation_vector") -> np.ndarray:
    """``M(delta_r)`` with ``d(delta_r)/dt = M(delta_r) omega_body`` in ``chart``."""
    if chart == "swing_twist":
        return swing_twist.rate_matrix(delta_r)
    return so3.right_jacobian_inverse(delta_r)


class Deviation(NamedTuple):
    """Deviation of a frame from its nominal pose at one instant.

    Attributes:
        delta: ``[delta_p; delta_r]`` (m, rad), shape (6,).
        jacobian: ``J_delta``, shape (6, nv).
        time_derivative: ``d_t(delta)``, the rate at fixed ``q``, shape (6,).
        R: World rotation of the frame.
        p: World position of the frame.
        chart: Chart of the rotational part (one of :data:`ROTATION_CHARTS`).
        step_guess: A guess of this step's joint displacement ``dq`` (the last step's,
            or, when a step checked by forward kinematics is solved again, that step's:
            :meth:`~bfr_qp.controller.DeviationController.evaluate`); ``None`` at the
            start of a run. Nonlinear bounded coordinates (a tilt cone) are linearised
            where it lands; for a region without them nothing reads it, and ``evaluate``
            leaves it ``None``.

    """

    delta: np.ndarray
    jacobian: np.ndarray
    time_derivative: np.ndarray
    R: np.ndarray
    p: np.ndarray
    chart: str = "rotation_vector"
    step_guess: np.ndarray | None = None


class Frame:
    """A site or body of a MuJoCo model whose deviation is controlled.

    Args:
        model: MuJoCo model.
        name: Name of the site or body.
        frame_type: ``"site"`` or ``"body"``.

    Raises:
        InvalidModelError: Unknown frame type or name (the message lists valid ones).

    """

    def __init__(self, model: mujoco.MjModel, name: str, frame_type: str = "site"):
        if frame_type not in SUPPORTED_FRAME_TYPES:
            raise InvalidModelError(
                f"frame_type must be one of {SUPPORTED_FRAME_TYPES}, got {frame_type!r}"
            )
        obj = mujoco.mjtObj.mjOBJ_SITE if frame_type == "site" else mujoco.mjtObj.mjOBJ_BODY
        frame_id = mujoco.mj_name2id(model, obj, name) if isinstance(name, str) else -1
        if frame_id < 0:
            count = model.nsite if frame_type == "site" else model.nbody
            names = [mujoco.mj_id2name(model, obj, i) for i in range(count)]
            raise InvalidModelError(
                f"frame_name {name!r} is not a {frame_type} of the model; "
                f"available: {[n for n in names if n]}"
            )
        self.model = model
        self.name = name
        self.frame_type = frame_type
        self.id = int(frame_id)
        self._jac = np.zeros((6, model.nv))
        self._make_views()

    def _make_views(self) -> None:
        """The Jacobian's two halves as views MuJoCo writes into; the pose views forgotten."""
        self._jac_p, self._jac_w = self._jac[:3], self._jac[3:]
        self._views: tuple[mujoco.MjData, np.ndarray, np.ndarray] | None = None

    def __getstate__(self) -> dict:
        """The state without views: a copy or a pickle would hold copies of them, not views."""
        state = self.__dict__.copy()
        for name in ("_jac_p", "_jac_w", "_views"):
            del state[name]
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore a copy, with views of its own arrays (the pose views made when next read)."""
        self.__dict__.update(state)
        self._make_views()

    def pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World ``(R, p)`` of the frame (copies); needs ``mj_kinematics`` on ``data``."""
        R, p = self._pose_views(data)
        return R.copy(), p.copy()

    def _pose_views(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Views of the frame's pose in ``data`` (kept for the last ``data``: they stay valid)."""
        views = self._views
        if views is None or views[0] is not data:
            if self.frame_type == "site":
                R, p = data.site_xmat[self.id].reshape(3, 3), data.site_xpos[self.id]
            else:
                R, p = data.xmat[self.id].reshape(3, 3), data.xpos[self.id]
            views = self._views = (data, R, p)
        return views[1], views[2]

    def jacobian(self, data: mujoco.MjData) -> np.ndarray:
        """World-aligned ``[J_p; J_w]`` (6, nv); needs ``mj_kinematics`` and ``mj_comPos``."""
        return self._jacobian_buffer(data).copy()

    def _jacobian_buffer(self, data: mujoco.MjData) -> np.ndarray:
        if self.frame_type == "site":
            mujoco.mj_jacSite(self.model, data, self._jac_p, self._jac_w, self.id)
        else:
            mujoco.mj_jacBody(self.model, data, self._jac_p, self._jac_w, self.id)
        return self._jac


@kernel
def position_offset(p: np.ndarray, p_d: np.ndarray) -> so3.Vec3:
    """``p - p_d`` as three floats (kernel)."""
    x, y, z = so3.entries3(p)
    a, b, c = so3.entries3(p_d)
    return (x - a, y - b, z - c)


@kernel
def position_deviation(Rd: np.ndarray, p: np.ndarray, p_d: np.ndarray) -> so3.Vec3:
    """``delta_p = R_d^T (p - p_d)`` (kernel: arrays in, three floats out)."""
    return so3.mat_t_vec(so3.entries9(Rd), position_offset(p, p_d))


@kernel
def rotation_vector_pose_deviation(
    R: np.ndarray, p: np.ndarray, Rd: np.ndarray, p_d: np.ndarray
) -> np.ndarray:
    """``[R_d^T (p - p_d); log(R_d^T R)]``: :func:`pose_deviation`'s rotation-vector chart (kernel).

    The arrays as they are (float64, ``R`` and ``Rd`` 3x3, ``p`` and ``p_d`` of 3), a new
    array of 6 out (:func:`rotation_vector_pose_deviation_into`'s).
    """
    out = np.empty(6)
    rotation_vector_pose_deviation_into(R, p, Rd, p_d, out)
    return out


@kernel
def rotation_vector_pose_deviation_into(
    R: np.ndarray, p: np.ndarray, Rd: np.ndarray, p_d: np.ndarray, out: np.ndarray
) -> None:
    """:func:`rotation_vector_pose_deviation` into the caller's ``out`` (6 floats; a kernel).

    Filling an array the caller allocated spares the kernel's boxing of a new one.
    """
    x, y, z = position_deviation(Rd, p, p_d)
    phi = so3.log9(so3.mat_t_mul(so3.entries9(Rd), so3.entries9(R)))
    out[0], out[1], out[2] = x, y, z
    out[3], out[4], out[5] = phi[0], phi[1], phi[2]


def deviation_from_pose(
    R: np.ndarray,
    p: np.ndarray,
    nominal: NominalPose,
    chart: str = "rotation_vector",
    twist_reference: float | None = None,
) -> np.ndarray:
    """``delta = [R_d^T (p - p_d); delta_r(R_d^T R)]`` from a world pose (no Jacobian).

    ``delta_r`` is ``log(R_d^T R)`` or, with ``chart="swing_twist"``, the swing-twist
    coordinates with the twist unwrapped against ``twist_reference``
    (:func:`rotation_deviation`).
    """
    return pose_deviation(R, p, nominal.R, nominal.p, chart, twist_reference)


def pose_deviation(
    R: np.ndarray,
    p: np.ndarray,
    R_d: np.ndarray,
    p_d: np.ndarray,
    chart: str = "rotation_vector",
    twist_reference: float | None = None,
) -> np.ndarray:
    """:func:`deviation_from_pose` of a nominal pose given as ``(R_d, p_d)`` alone."""
    if chart != "swing_twist":
        return rotation_vector_pose_deviation(R, p, R_d, p_d)
    out = np.empty(6)
    swing_twist_pose_angles_into(R, p, R_d, p_d, out)
    out[5] = swing_twist.unwrapped(float(out[5]), twist_reference)
    return out


@kernel
def swing_twist_pose_angles_into(
    R: np.ndarray, p: np.ndarray, Rd: np.ndarray, p_d: np.ndarray, out: np.ndarray
) -> None:
    """``[R_d^T (p - p_d); s_x, s_y, tau]`` into the caller's ``out`` (6 floats; a kernel).

    :func:`pose_deviation`'s swing-twist chart before the twist is unwrapped: ``(s_x,
    s_y, tau)`` as :func:`~bfr_qp.swing_twist.chart_angles` gives them.
    """
    x, y, z = position_deviation(Rd, p, p_d)
    sx, sy, tau = swing_twist.chart_angles(Rd, R)
    out[0], out[1], out[2] = x, y, z
    out[3], out[4], out[5] = sx, sy, tau


@kernel
def _deviation_arrays(
    R: np.ndarray,
    p: np.ndarray,
    Rd: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    jac: np.ndarray,
    delta_r: so3.Vec3,
    M: so3.Mat3,
    out: np.ndarray,
) -> None:
    """``(delta, d_t(delta), J_delta)`` of the module docstring into ``out``, given ``delta_r``, ``M``.

    ``jac`` is the frame's world-aligned ``[J_p; J_w]``, shape (6, nv); ``M`` the chart's
    rate matrix at ``delta_r``, row-major. ``J_delta = blockdiag(R_d^T, M R^T) jac``;
    ``d_t(delta) = -[R_d^T (v_d + w_d x (p - p_d)); M R^T w_d]``. ``out`` (12 + 6 nv
    entries) receives ``delta``, then ``d_t(delta)``, then ``J_delta`` row-major
    (:func:`compute_deviation` hands out views of it).
    """
    r = so3.entries9(Rd)
    dp = position_offset(p, p_d)
    delta_p = so3.mat_t_vec(r, dp)
    m = so3.mat_mul_t(M, so3.entries9(R))  # M(delta_r) R^T
    w = so3.entries3(w_d)
    vx, vy, vz = so3.entries3(v_d)
    c = so3.cross3(w[0], w[1], w[2], dp[0], dp[1], dp[2])
    tp = so3.mat_t_vec(r, (vx + c[0], vy + c[1], vz + c[2]))
    tr = so3.mat_vec(m, w)
    out[0], out[1], out[2] = delta_p[0], delta_p[1], delta_p[2]
    out[3], out[4], out[5] = delta_r[0], delta_r[1], delta_r[2]
    out[6], out[7], out[8] = -tp[0], -tp[1], -tp[2]
    out[9], out[10], out[11] = -tr[0], -tr[1], -tr[2]
    n = jac.shape[1]
    for j in range(n):  # the two 3x3 blocks times jac's columns (no products with zeros)
        a, b, e = jac[0, j], jac[1, j], jac[2, j]
        out[12 + j] = r[0] * a + r[3] * b + r[6] * e
        out[12 + n + j] = r[1] * a + r[4] * b + r[7] * e
        out[12 + 2 * n + j] = r[2] * a + r[5] * b + r[8] * e
        a, b, e = jac[3, j], jac[4, j], jac[5, j]
        out[12 + 3 * n + j] = m[0] * a + m[1] * b + m[2] * e
        out[12 + 4 * n + j] = m[3] * a + m[4] * b + m[5] * e
        out[12 + 5 * n + j] = m[6] * a + m[7] * b + m[8] * e


@kernel
def _rotation_vector_deviation(
    R: np.ndarray,
    p: np.ndarray,
    Rd: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    jac: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`_deviation_arrays` in the rotation-vector chart: ``log(R_d^T R)``, ``Jr^{-1}``."""
    phi = so3.log9(so3.mat_t_mul(so3.entries9(Rd), so3.entries9(R)))
    M = so3.right_jacobian_inverse9(phi[0], phi[1], phi[2])
    _deviation_arrays(R, p, Rd, p_d, v_d, w_d, jac, phi, M, out)


@kernel
def _swing_twist_deviation(
    R: np.ndarray,
    p: np.ndarray,
    Rd: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    jac: np.ndarray,
    sx: float,
    sy: float,
    tau: float,
    out: np.ndarray,
) -> None:
    """:func:`_deviation_arrays` in the swing-twist chart at ``delta_r = (sx, sy, tau)``.

    ``M`` is the chart's :func:`~bfr_qp.swing_twist.rate_matrix9` (docs/conventions.md,
    section 9).
    """
    M = swing_twist.rate_matrix9(sx, sy, tau)
    _deviation_arrays(R, p, Rd, p_d, v_d, w_d, jac, (sx, sy, tau), M, out)


_new_deviation = tuple.__new__  # Deviation's fields as a tuple: its __new__ without the call


def _deviation_in(
    out: np.ndarray,
    nv: int,
    R: np.ndarray,
    p: np.ndarray,
    chart: str,
    step_guess: np.ndarray | None,
) -> Deviation:
    """The :class:`Deviation` whose arrays are views of ``out``, as :func:`_deviation_arrays` fills it.

    ``out[:6]`` is ``delta``, ``out[6:12]`` ``d_t(delta)``, ``out[12:12 + 6 nv]``
    ``J_delta`` row-major (anything after it is the caller's); ``R``, ``p`` are copied.
    """
    jacobian = out[12 : 12 + 6 * nv].reshape(6, nv)
    fields = (out[:6], jacobian, out[6:12], R.copy(), p.copy(), chart, step_guess)
    return _new_deviation(Deviation, fields)


def compute_deviation(
    frame: Frame,
    data: mujoco.MjData,
    nominal: NominalPose,
    chart: str = "rotation_vector",
    twist_reference: float | None = None,
    step_guess: np.ndarray | None = None,
) -> Deviation:
    """Deviation, its Jacobian and its time derivative (docs/conventions.md, sections 1 and 9).

    Args:
        frame: Controlled frame.
        data: MuJoCo data with ``mj_kinematics`` and ``mj_comPos`` already run.
        nominal: Nominal pose and velocities at the current time.
        chart: Chart of the rotational part (:data:`ROTATION_CHARTS`).
        twist_reference: Swing-twist chart: the twist the result is unwrapped against
            (the previous step's in a run; ``None`` at its start).
        step_guess: :attr:`Deviation.step_guess` of the result.

    Returns:
        The :class:`Deviation` at this state.

    """
    R, p = frame._pose_views(data)
    jac = frame._jacobian_buffer(data)
    _, _, Rd, p_d, v_d, w_d = nominal
    nv = jac.shape[1]
    out = np.empty(12 + 6 * nv)  # delta, d_t(delta), J_delta: one array, three views
    if chart == "swing_twist":
        sx, sy, tau = swing_twist.chart_angles(Rd, R)
        tau = swing_twist.unwrapped(tau, twist_reference)
        _swing_twist_deviation(R, p, Rd, p_d, v_d, w_d, jac, sx, sy, tau, out)
    else:
        _rotation_vector_deviation(R, p, Rd, p_d, v_d, w_d, jac, out)
    return _deviation_in(out, nv, R, p, chart, step_guess)
