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

from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from . import so3, swing_twist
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
            where it lands.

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
        self._jac_p, self._jac_w = self._jac[:3], self._jac[3:]
        self._views: tuple[mujoco.MjData, np.ndarray, np.ndarray] | None = None
        self._blocks = np.zeros((6, 6))  # blockdiag(R_d^T, M R^T) of compute_deviation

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


#: Flat indices of the two 3x3 diagonal blocks of a 6x6 matrix, row-major.
_BLOCK_ENTRIES = np.array(
    [6 * i + j for i in range(3) for j in range(3)]
    + [6 * i + j + 21 for i in range(3) for j in range(3)]
)


def _rotation_part(
    E: so3.Mat3, chart: str, twist_reference: float | None, rate: bool = True
) -> tuple[Sequence[float], so3.Mat3 | None]:
    """``delta_r`` of ``E = R_d^T R`` (row-major) and, with ``rate``, its ``M(delta_r)``."""
    if chart == "swing_twist":
        chi = swing_twist.chart(np.array(E).reshape(3, 3), twist_reference)
        return chi.tolist(), (so3.mat9(swing_twist.rate_matrix(chi)) if rate else None)
    phi = so3.log9(E)
    return phi, (so3.right_jacobian_inverse9(*phi) if rate else None)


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
    Rd = so3.mat9(nominal.R)
    delta_p = position_deviation(Rd, p, nominal.p)
    delta_r, _ = _rotation_part(so3.mat_t_mul(Rd, so3.mat9(R)), chart, twist_reference, False)
    return np.array([*delta_p, *delta_r])


def position_deviation(Rd: so3.Mat3, p: np.ndarray, p_d: np.ndarray) -> so3.Vec3:
    """``delta_p = R_d^T (p - p_d)`` with ``R_d`` row-major (:data:`~bfr_qp.so3.Mat3`)."""
    px, py, pz = p.tolist()
    dx, dy, dz = p_d.tolist()
    return so3.mat_t_vec(Rd, (px - dx, py - dy, pz - dz))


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
    # 3-vectors and 3x3 matrices in scalar arithmetic (bfr_qp.so3), row-major.
    Rw = so3.mat9(R)
    Rd = so3.mat9(nominal.R)
    px, py, pz = p.tolist()
    npx, npy, npz = nominal.p.tolist()
    dp = (px - npx, py - npy, pz - npz)
    delta_p = so3.mat_t_vec(Rd, dp)
    delta_r, M = _rotation_part(so3.mat_t_mul(Rd, Rw), chart, twist_reference)
    assert M is not None
    MRt = so3.mat_mul_t(M, Rw)  # M(delta_r) R^T
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = Rd
    # J_delta = blockdiag(R_d^T, M R^T) [J_p; J_w]: one matrix product (T's zeros stay).
    T = frame._blocks
    T.flat[_BLOCK_ENTRIES] = (r0, r3, r6, r1, r4, r7, r2, r5, r8, *MRt)
    # d_t(delta) = -[R_d^T (v_d + w_d x (p - p_d)); M R^T w_d]
    wx, wy, wz = w = nominal.w.tolist()
    vx, vy, vz = nominal.v.tolist()
    cx, cy, cz = so3.cross3(wx, wy, wz, *dp)
    tp = so3.mat_t_vec(Rd, (vx + cx, vy + cy, vz + cz))
    tr = so3.mat_vec(MRt, w)
    delta = np.array([*delta_p, *delta_r])
    J = T.dot(jac)
    rate = np.array([-tp[0], -tp[1], -tp[2], -tr[0], -tr[1], -tr[2]])
    R, p = R.copy(), p.copy()
    return Deviation(delta, J, rate, R, p, chart, step_guess)
