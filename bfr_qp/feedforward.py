"""The discrete feedforward of the nominal's motion, shared by the law and the QP.

In continuous time the paper's feedforward ``v_d`` (eq. 6) is ``-d_t(delta)``, the rate
of the deviation at fixed ``q`` (docs/conventions.md, section 1). A controller that
holds its command over a step ``dt`` needs the *change* of the deviation over that step
instead::

    step feedforward  = (delta(q, t + dt) - delta(q, t)) / dt

It differs from ``d_t(delta)`` by ``a dt / 2 + O(dt^2)`` on a path whose nominal
accelerates at ``a``. Used with the derivative, a bound held for many steps is missed by
that much per step: an O(dt) offset (docs/theory.md, "Discrete time"). Every method of
the library takes the same :func:`step_feedforward`, so the law and the QP command the
same tracked-row rates on any path.

The step form predicts where a step ``dq`` lands from the deviation at ``(q, t + dt)``:
``delta(q + dq, t + dt) = delta(q, t + dt) + J_delta(q, t + dt) dq + O(|dq|^2)``, so the
Jacobian it pairs with is the one at ``t + dt`` (:func:`step_linearisation`). Where the
nominal turns, ``J_delta(q, t)`` is ``J_delta(q, t + dt)`` turned back by the nominal's
rotation over the step: using it misses ``|omega_d| dt |J dq|`` per step, which at a
bound held in a frame spinning at 15 rad/s is a thousandth of a narrow band's width
(docs/theory.md, "The step Jacobian").
"""

from __future__ import annotations

import mujoco
import numpy as np

from . import so3, swing_twist
from .compiled import kernel
from .deviation import (
    Deviation,
    Frame,
    _deviation_in,
    _new_deviation,
    _rotation_vector_deviation,
    _swing_twist_deviation,
    compute_deviation,
    deviation_from_pose,
    position_deviation,
)
from .exceptions import InvalidParameterError
from .paths import FixedOrientation, NominalPath, NominalPose
from .swing_twist import TwistMemory

_END_TOLERANCE = 1e-9  # s: a step ending this close past the path's end ends at its end.

FEEDFORWARDS: tuple[str, ...] = ("step", "derivative")
"""Discrete feedforward forms: ``"step"`` (default) and the paper's literal ``"derivative"``."""


def check_feedforward(name: object) -> str:
    """Return ``name`` if it is one of :data:`FEEDFORWARDS`.

    Raises:
        InvalidParameterError: Any other value; the message lists the valid ones.

    """
    if not isinstance(name, str) or name not in FEEDFORWARDS:
        raise InvalidParameterError(f"feedforward must be one of {FEEDFORWARDS}, got {name!r}")
    return name


def step_feedforward(
    deviation: Deviation, path: NominalPath, t: float, dt: float, form: str = "step"
) -> np.ndarray:
    """Rate of ``delta`` over the step due to the nominal's motion alone (``-v_d``, eq. 6).

    Args:
        deviation: Deviation at ``(q, t)``; its pose ``(R, p)`` and chart are reused at
            ``t + dt`` (a swing-twist twist unwrapped against this step's).
        path: Nominal path.
        t: Time of the step, s.
        dt: Step length, s.
        form: ``"step"``: ``(delta(q, t + dt) - delta(q, t)) / dt``; ``"derivative"``:
            ``d_t(delta)``. Past the end of the path (``t + dt > duration``) both use
            ``d_t(delta)``. With a fixed orientation (rotation-vector chart) the step
            form computes only the position's change: the rotation's is exactly 0.

    Returns:
        The feedforward rate, shape (6,).

    """
    t_next = t + dt
    duration = path.timing.duration
    if form == "derivative" or t_next > duration + _END_TOLERANCE:
        return deviation.time_derivative
    t_end = t_next if t_next < duration else duration
    orientation = path.orientation
    if deviation.chart == "rotation_vector" and isinstance(orientation, FixedOrientation):
        return _fixed_orientation_rate(orientation, deviation, path, t_end, dt)
    nominal_next = path.sample(t_end)
    # The swing-twist chart's twist at t + dt is unwrapped against this step's twist.
    delta_next = deviation_from_pose(
        deviation.R, deviation.p, nominal_next, deviation.chart, float(deviation.delta[5])
    )
    return (delta_next - deviation.delta) / dt


def _fixed_orientation_rate(
    orientation: FixedOrientation, deviation: Deviation, path: NominalPath, t_end: float, dt: float
) -> np.ndarray:
    """The step form under a fixed orientation (rotation-vector chart), to ``t_end``.

    ``delta_r = log(R_d^T R)`` is the same at ``t + dt``, from the same numbers: its
    change is exactly 0, and only the position's is computed, from ``p_d(s(t + dt))``
    (the pose is kept for the landing check at ``t + dt``; no velocities needed).
    """
    _, p_next = path.pose(t_end)
    rate = np.empty(6)
    position_step_rate_into(orientation.rotation, deviation.p, p_next, deviation.delta, dt, rate)
    return rate


def fixed_orientation_step(
    frame: Frame,
    data: mujoco.MjData,
    nominal: NominalPose,
    p_next: np.ndarray,
    dt: float,
) -> tuple[Deviation, np.ndarray]:
    """:func:`~bfr_qp.deviation.compute_deviation` and the step form's rate, by one kernel.

    For a fixed nominal orientation in the rotation-vector chart, where the step's
    Jacobian is the deviation's own (:func:`step_linearisation`): the deviation at
    ``nominal`` (``step_guess`` ``None``) and :func:`_fixed_orientation_rate`'s numbers
    (``p_next``: the nominal position at the step's end, ``t + dt`` held at the path's
    end). The rate is a view of the deviation's buffer.

    Args:
        frame: Controlled frame.
        data: MuJoCo data at ``q`` (``mj_kinematics`` and ``mj_comPos`` run).
        nominal: Nominal pose and velocities at ``t``; its orientation the fixed one.
        p_next: Nominal position at the step's end.
        dt: Step length, s.

    Returns:
        ``(deviation, rate)``.

    """
    R, p = frame._pose_views(data)
    jac = frame._jacobian_buffer(data)
    _, _, Rd, p_d, v_d, w_d = nominal
    nv = jac.shape[1]
    n = 12 + 6 * nv  # delta, d_t(delta), J_delta, then the rate: one array, four views
    out = np.empty(n + 6)
    _fixed_step_deviation(R, p, Rd, p_d, v_d, w_d, jac, p_next, dt, out)
    return _deviation_in(out, nv, R, p, "rotation_vector", None), out[n:]


@kernel
def _fixed_step_deviation(
    R: np.ndarray,
    p: np.ndarray,
    Rd: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    jac: np.ndarray,
    p_next: np.ndarray,
    dt: float,
    out: np.ndarray,
) -> None:
    """The rotation-vector deviation into ``out[:12 + 6 nv]``, the step rate after it.

    :func:`~bfr_qp.deviation.compute_deviation`'s kernel, then
    :func:`position_step_rate_into` from its ``delta`` into the last 6 entries.
    """
    n = out.shape[0] - 6
    _rotation_vector_deviation(R, p, Rd, p_d, v_d, w_d, jac, out[:n])
    position_step_rate_into(Rd, p, p_next, out[:6], dt, out[n:])


def swing_twist_step(
    frame: Frame,
    data: mujoco.MjData,
    nominal: NominalPose,
    nominal_next: NominalPose,
    twist: TwistMemory,
    step_guess: np.ndarray | None,
    dt: float,
) -> tuple[Deviation, np.ndarray, Deviation]:
    """The swing-twist deviation at ``t`` and :func:`step_linearisation`'s numbers, by two kernels.

    For a turning nominal in the swing-twist chart (docs/conventions.md, section 9),
    the step inside the path: :func:`~bfr_qp.deviation.compute_deviation` at
    ``nominal`` with the twist unwrapped against ``twist``'s reference at its time and
    then recorded in ``twist`` (re-read in ``(-pi, pi]`` after a jump, as
    :meth:`~bfr_qp.swing_twist.TwistMemory.update` does), and at ``nominal_next``
    (``t + dt``, the twist unwrapped against this step's) for the rate ``(delta(q, t +
    dt) - delta) / dt`` and the step Jacobian ``J_delta(q, t + dt)``. One frame
    Jacobian serves both; the chart angles of both nominals come from one kernel, the
    rest from :func:`_swing_twist_step`.

    Returns:
        ``(deviation, rate, step)``: ``step`` is ``deviation`` with the Jacobian at
        ``t + dt``; the arrays are views of one buffer.

    """
    R, p = frame._pose_views(data)
    jac = frame._jacobian_buffer(data)
    t, _, Rd, p_d, v_d, w_d = nominal
    _, _, Rd1, p_d1, v_d1, w_d1 = nominal_next
    sx, sy, tau, sx1, sy1, tau1 = _chart_angles_pair(R, Rd, Rd1)
    tau = swing_twist.unwrapped(tau, twist.reference(t))
    kept = float(twist.update(t, np.array((sx, sy, tau)))[2])  # after a jump: re-read
    tau1 = swing_twist.unwrapped(tau1, kept)
    nv = jac.shape[1]
    n = 12 + 6 * nv  # delta, d_t(delta), J_delta at t; the same at t + dt; the rate
    out = np.empty(2 * n + 6)
    args = (R, p, Rd, p_d, v_d, w_d, Rd1, p_d1, v_d1, w_d1, jac)
    _swing_twist_step(*args, sx, sy, tau, kept, sx1, sy1, tau1, dt, out)
    deviation = _deviation_in(out, nv, R, p, "swing_twist", step_guess)
    J = out[n + 12 : 2 * n].reshape(6, nv)
    fields = (deviation.delta, J, deviation.time_derivative, deviation.R, deviation.p)
    step = _new_deviation(Deviation, (*fields, "swing_twist", step_guess))
    return deviation, out[2 * n :], step


@kernel
def _chart_angles_pair(R: np.ndarray, Rd: np.ndarray, Rd1: np.ndarray) -> tuple[float, ...]:
    """:func:`~bfr_qp.swing_twist.chart_angles` of ``R`` against ``Rd``, then ``Rd1`` (kernel)."""
    a = swing_twist.chart_angles(Rd, R)
    b = swing_twist.chart_angles(Rd1, R)
    return (a[0], a[1], a[2], b[0], b[1], b[2])


@kernel
def _swing_twist_step(
    R: np.ndarray,
    p: np.ndarray,
    Rd: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    Rd1: np.ndarray,
    p_d1: np.ndarray,
    v_d1: np.ndarray,
    w_d1: np.ndarray,
    jac: np.ndarray,
    sx: float,
    sy: float,
    tau: float,
    kept: float,
    sx1: float,
    sy1: float,
    tau1: float,
    dt: float,
    out: np.ndarray,
) -> None:
    """:func:`swing_twist_step`'s buffer: two swing-twist deviations, then the step rate.

    ``out[:n]`` (``n = 12 + 6 nv``) is :func:`~bfr_qp.deviation._swing_twist_deviation`
    at ``(Rd, p_d, v_d, w_d)`` and ``(sx, sy, tau)``, its twist entry then set to
    ``kept`` (the twist recorded); ``out[n:2 n]`` the same at the next nominal and
    ``(sx1, sy1, tau1)``; ``out[2 n:]`` ``(delta_next - delta) / dt`` entry by entry.
    """
    n = (out.shape[0] - 6) // 2
    _swing_twist_deviation(R, p, Rd, p_d, v_d, w_d, jac, sx, sy, tau, out[:n])
    out[5] = kept
    _swing_twist_deviation(R, p, Rd1, p_d1, v_d1, w_d1, jac, sx1, sy1, tau1, out[n : 2 * n])
    for i in range(6):
        out[2 * n + i] = (out[n + i] - out[i]) / dt


@kernel
def position_step_rate_into(
    R_d: np.ndarray,
    p: np.ndarray,
    p_next: np.ndarray,
    delta: np.ndarray,
    dt: float,
    out: np.ndarray,
) -> None:
    """``[(R_d^T (p - p_next) - delta_p) / dt; 0, 0, 0]`` into ``out``: the fixed orientation's step form.

    ``out`` holds 6 floats (a kernel; filling the caller's array spares boxing a new one).
    """
    x, y, z = position_deviation(R_d, p, p_next)
    a, b, c = so3.entries3(delta)  # delta_p, the first three entries
    out[0], out[1], out[2] = (x - a) / dt, (y - b) / dt, (z - c) / dt
    out[3], out[4], out[5] = 0.0, 0.0, 0.0


def step_linearisation(
    deviation: Deviation,
    path: NominalPath,
    t: float,
    dt: float,
    form: str,
    frame: Frame,
    data: mujoco.MjData,
) -> tuple[np.ndarray, np.ndarray]:
    """The step's linear prediction: its feedforward and ``J_delta(q, t + dt)``.

    Args:
        deviation: Deviation at ``(q, t)``.
        path: Nominal path.
        t: Time of the step, s.
        dt: Step length, s.
        form: As in :func:`step_feedforward`.
        frame: Controlled frame.
        data: MuJoCo data at ``q`` (``mj_kinematics`` and ``mj_comPos`` run).

    Returns:
        ``(rate, J)``. Where the Jacobian is the deviation's own (a fixed nominal
        orientation: ``R_d`` and ``delta_r`` do not change; the ``"derivative"`` form, the
        paper's literal discretisation; past the end of the path, where the feedforward is
        ``d_t(delta)``), ``rate`` is :func:`step_feedforward`'s and ``J`` is
        ``deviation.jacobian`` itself. Otherwise both come from one
        :func:`~bfr_qp.deviation.compute_deviation` at the nominal of ``t + dt`` (a
        swing-twist twist unwrapped against this step's): ``rate = (delta(q, t + dt) -
        delta) / dt`` and ``J`` its Jacobian.

    """
    t_next = t + dt
    duration = path.timing.duration
    if form == "derivative" or t_next > duration + _END_TOLERANCE:
        return deviation.time_derivative, deviation.jacobian  # step_feedforward's
    t_end = t_next if t_next < duration else duration
    orientation = path.orientation
    if isinstance(orientation, FixedOrientation):
        if deviation.chart == "rotation_vector":  # step_feedforward's, without its checks
            rate = _fixed_orientation_rate(orientation, deviation, path, t_end, dt)
            return rate, deviation.jacobian
        return step_feedforward(deviation, path, t, dt, form), deviation.jacobian
    nominal_next = path.sample(t_end)
    reference = float(deviation.delta[5]) if deviation.chart == "swing_twist" else None
    later = compute_deviation(frame, data, nominal_next, deviation.chart, reference)
    return (later.delta - deviation.delta) / dt, later.jacobian
