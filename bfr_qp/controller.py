"""What every controller shares: the ``step`` interface and its kinematic evaluation.

Both the analytic law (:mod:`bfr_qp.law`) and the QP (:mod:`bfr_qp.qp`) map
``(q, t, dt)`` to a joint velocity. They evaluate the same kinematics through this
module: forward kinematics once per step, then the deviation of docs/conventions.md, section 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn, Protocol, SupportsIndex

import mink
import mujoco
import numpy as np

from ._validation import as_finite_array, as_gain_vector, as_nonnegative_float, as_positive_float
from .compiled import kernel
from .coordinates import excess_bounds, excess_into, excess_within
from .deviation import (
    Deviation,
    Frame,
    compute_deviation,
    pose_deviation,
    rotation_vector_pose_deviation_into,
)
from .exceptions import InvalidParameterError, InvalidRegionError, NotCopyableError
from .feedforward import fixed_orientation_step, step_linearisation, swing_twist_step
from .joint_limits import JointLimitPotential
from .joint_selection import secondary_gains
from .objectives.base import SecondaryObjective, check_objective, secondary_velocity
from .paths import FixedOrientation, NominalPath, NominalPose
from .region import BoundRates, Region, RegionBounds
from .robots import Robot
from .swing_twist import TwistMemory

_FLOAT = np.dtype(np.float64)

#: A step is ``inside`` A when no bounded coordinate exceeds its bounds by more than
#: this, in bound widths (:func:`region_info`).
INSIDE_TOLERANCE = 1e-6


def region_info(
    region: Region, delta: np.ndarray, bounds: RegionBounds, values: np.ndarray | None = None
) -> dict[str, Any]:
    """The ``inside`` and ``excess`` entries of every controller step's ``info``.

    Measured at the step's own ``(q, t)``: ``delta`` is the step's deviation and
    ``bounds`` the region's bounds at ``t``. Both the law and the QP call this.

    Args:
        region: Region A.
        delta: Deviation at the step's ``q``, shape (6,).
        bounds: Region bounds at the step's ``t``.
        values: The bounded coordinates' values at ``delta`` if the caller has them
            (:attr:`~bfr_qp.coordinates.BoundedCoordinates.value`).

    Returns:
        ``{"inside": bool, "excess": array}``: ``excess`` per bounded coordinate (in
        :func:`~bfr_qp.coordinates.bounded_coordinates` order), in bound widths, 0 inside
        (:func:`~bfr_qp.coordinates.coordinate_excess`); ``inside`` is every excess
        ``<= INSIDE_TOLERANCE``.

    """
    excess, inside = excess_within(region, delta, bounds, INSIDE_TOLERANCE, values)
    return {"inside": inside, "excess": excess}


@kernel
def within_box(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether ``lo_i <= x_i <= hi_i`` for every ``i`` (1-D arrays of one size; a kernel).

    A NaN entry is never within.
    """
    for i in range(x.size):
        if not lo[i] <= x[i] <= hi[i]:
            return False
    return True


@kernel
def excess_and_limits_into(
    values: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    width: np.ndarray,
    tolerance: float,
    out: np.ndarray,
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> tuple[bool, bool]:
    """:func:`~bfr_qp.coordinates.excess_into` and :func:`within_box` by one kernel call.

    Fills ``out`` with the excess of ``values`` in bound widths and returns (whether
    every excess is ``<= tolerance``, whether ``lower <= q <= upper``): the two tests of
    a step's ``info`` (:meth:`DeviationController.step_info`).
    """
    return excess_into(values, lo, hi, width, tolerance, out), within_box(q, lower, upper)


@kernel
def close_to(a: np.ndarray, b: np.ndarray, tolerance: float) -> bool:
    """Whether ``|a_i - b_i| <= tolerance`` for every ``i`` (1-D arrays of one size; a kernel).

    A NaN difference is never within.
    """
    for i in range(a.size):
        if not -tolerance <= a[i] - b[i] <= tolerance:
            return False
    return True


@kernel
def step_prediction_into(
    q: np.ndarray,
    qdot: np.ndarray,
    dt: float,
    delta: np.ndarray,
    jacobian: np.ndarray,
    rate: np.ndarray,
    q_out: np.ndarray,
    predicted_out: np.ndarray,
) -> None:
    """Where a step ``qdot`` held over ``dt`` from ``q`` lands, and its prediction (a kernel).

    Fills ``q_out`` with ``q + qdot dt`` and ``predicted_out`` with the first-order
    prediction ``delta + (J qdot + rate) dt`` of the deviation there (``J = jacobian``,
    ``rate`` the nominal's; docs/conventions.md, section 1): entry by entry the
    operations of ``q + qdot * dt`` and ``delta + (jacobian.dot(qdot) + rate) * dt``
    (the same numbers, without temporaries; :meth:`DeviationController.remember_step`).
    """
    for j in range(q.size):
        q_out[j] = q[j] + qdot[j] * dt
    moved = np.dot(jacobian, qdot)
    for i in range(delta.size):
        predicted_out[i] = delta[i] + (moved[i] + rate[i]) * dt


@kernel
def prediction_error_into(
    q: np.ndarray,
    q_last: np.ndarray,
    qdot: np.ndarray,
    dt: float,
    delta_last: np.ndarray,
    jacobian: np.ndarray,
    rate: np.ndarray,
    delta: np.ndarray,
    tolerance: float,
    out: np.ndarray,
) -> bool:
    """Whether ``q`` follows from the step ``qdot`` over ``dt`` from ``q_last``; its error (a kernel).

    :func:`step_prediction_into` of the step from ``(q_last, delta_last)``, then
    :func:`close_to` of ``q`` and where it lands; when that holds, ``out`` gets the
    error ``delta - predicted`` and True is returned, else ``out`` is left as it is and
    False returned (:meth:`DeviationController.prediction_error`).
    """
    q_next = np.empty(q_last.size)
    predicted = np.empty(delta_last.size)
    step_prediction_into(q_last, qdot, dt, delta_last, jacobian, rate, q_next, predicted)
    if not close_to(q, q_next, tolerance):
        return False
    for i in range(delta.size):
        out[i] = delta[i] - predicted[i]
    return True


@dataclass
class ControlStep:
    """Result of one controller step.

    Attributes:
        qdot: Joint velocity to apply over the step, shape (nv,).
        deviation: Deviation (and its Jacobian) at the step's ``(q, t)``.
        nominal: Nominal pose at ``t``.
        bounds: Region bounds at ``t``.
        info: Method-specific diagnostics (dead zone, saturation, solver status, ...).

    """

    qdot: np.ndarray
    deviation: Deviation
    nominal: NominalPose
    bounds: RegionBounds
    info: dict[str, Any] = field(default_factory=dict)


class Controller(Protocol):
    """Anything with a ``step(q, t, dt) -> ControlStep``, a ``robot`` and a ``path``."""

    robot: Robot
    path: NominalPath
    region: Region

    def step(self, q: np.ndarray, t: float, dt: float) -> ControlStep:
        """Joint velocity for configuration ``q`` at time ``t`` over a step ``dt``."""
        ...


class DeviationController:
    """Base of the controllers: validation, kinematics and the secondary velocity.

    Args:
        robot: Robot model and controlled frame.
        path: Nominal path.
        region: Region A around the path.
        kp: Task gain ``Kp`` (eq. 6), scalar or one per deviation axis, 1/s.
        kn: Gain ``k_n`` of the secondary velocity ``qdot_n = -k_n grad H``.
        joints: Names of the joints to move (default: ``robot.joints``); the others
            are held still (:mod:`bfr_qp.joint_selection`). ``self.robot`` is then
            ``robot.with_joints(joints)``.
        objective: The secondary objective ``H`` (:mod:`bfr_qp.objectives`); ``None``
            is the joint-limit potential of docs/conventions.md, section 3.

    """

    def __reduce_ex__(self, protocol: SupportsIndex) -> NoReturn:
        """Refuse ``copy.copy``, ``copy.deepcopy`` and ``pickle``: build a new controller.

        A controller keeps views of its MuJoCo data (``qpos``, the frame's pose) and of
        its own buffers, and the QP's DAQP structures hold raw pointers; a copy would
        compute from copies of those views, stale from then on, or share the
        original's data. So copying raises rather than giving a controller that steps
        differently from the original without a sign.

        Raises:
            NotCopyableError: Always.
        """
        raise NotCopyableError(
            f"{type(self).__name__} cannot be copied or pickled (it keeps views of its "
            "MuJoCo data and buffers); build a new controller with the same arguments"
        )

    def __init__(
        self,
        robot: Robot,
        path: NominalPath,
        region: Region,
        kp: float | np.ndarray = 10.0,
        kn: float = 5.0,
        joints: Sequence[str] | None = None,
        objective: SecondaryObjective | None = None,
    ):
        if not isinstance(robot, Robot):
            raise InvalidParameterError(f"robot must be a bfr_qp.Robot, got {type(robot)}")
        if joints is not None:
            robot = robot.with_joints(joints)
        if not isinstance(path, NominalPath):
            raise InvalidParameterError(f"path must be a NominalPath, got {type(path)}")
        if not isinstance(region, Region):
            raise InvalidParameterError(f"region must be a Region, got {type(region)}")
        if region.free.size == 6:
            raise InvalidRegionError(
                "region has every axis free: it does not constrain the frame at all; "
                "track or bound at least one axis"
            )
        self.robot = robot
        self.path = path
        self.region = region
        self.kp = as_gain_vector(kp, "kp")
        self.kn = as_nonnegative_float(kn, "kn")
        self._kp_max = float(np.max(self.kp))
        self._stored: tuple[np.ndarray, float, np.ndarray] | None = None
        # A prediction kept as its ingredients (remember_step): formed when read.
        self._pending: tuple[np.ndarray, float, Deviation, np.ndarray, np.ndarray, float] | None
        self._pending = None
        self._q_shape = (robot.nq,)
        self.frame = Frame(robot.model, robot.frame_name, robot.frame_type)
        self.potential = JointLimitPotential(robot.model)
        # Controlled joints (bfr_qp.joint_selection): held ones get zero Jacobian columns
        # (evaluate) and zero secondary velocity; the secondary gains per step length.
        self.controlled = robot.controlled
        self._lower, self._upper = robot.lower, robot.upper
        self._limit_lists = (np.asarray(robot.lower).tolist(), np.asarray(robot.upper).tolist())
        self._limit_arrays = tuple(np.array(v, dtype=float) for v in self._limit_lists)
        self._holds_joints = not bool(robot.controlled.all())
        self._gains: tuple[float | None, np.ndarray, np.ndarray] | None = None
        self.secondary_objective: SecondaryObjective = (
            self.potential if objective is None else check_objective(objective, robot.nv)
        )
        self.configuration = mink.Configuration(robot.model)
        # evaluate's kinematic state: (model, data, its qpos (a view), whether it has equalities).
        data = self.configuration.data
        self._kinematics = (robot.model, data, data.qpos, robot.model.neq > 0)
        # delta_at's kinematic state: (model, data, its qpos, the frame's R and p in it).
        self._probe: tuple[Any, mujoco.MjData, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._frame_args = (robot.model, robot.frame_name, robot.frame_type)
        # Swing-twist chart: the unwrapped twist of the last evaluation (docs/conventions.md,
        # section 9), the reference of the next one and of delta_at.
        self._twist = TwistMemory()
        # (q, t) of the last evaluate (kept for a region with a tilt cone, its one
        # reader), and the displacement of a step from there that delta_at checked (for
        # Deviation.step_guess).
        self._evaluated: tuple[np.ndarray, float] | None = None
        self._landing: tuple[np.ndarray, float, np.ndarray] | None = None

    def check_step_arguments(self, q: np.ndarray, t: float, dt: float) -> np.ndarray:
        """Validate ``(q, t, dt)`` and return ``q`` as a float array.

        Raises:
            InvalidConfigurationError: ``q`` of the wrong shape or not finite.
            InvalidParameterError: ``dt <= 0`` or not finite, or ``Kp dt > 1``.
            InvalidPathError: ``t`` outside the path's time range.

        """
        q_arr = q if type(q) is np.ndarray and q.dtype is _FLOAT else None
        if q_arr is None and isinstance(q, np.ndarray):
            q_arr = np.asarray(q, dtype=float)  # the same array for an equal float64 dtype
        if q_arr is None or q_arr.shape != self._q_shape or not math.isfinite(sum(q_arr.tolist())):
            q_arr = self.robot.check_configuration(q, "q")  # Raises with a clear message.
        if not (isinstance(dt, float) and 0.0 < dt < math.inf):
            dt = as_positive_float(dt, "dt")
        if self._kp_max * dt > 1.0 + 1e-12:
            raise InvalidParameterError(
                f"kp * dt must be <= 1 for the discrete law to hold the bounds; "
                f"got kp={self._kp_max} and dt={dt}"
            )
        if not (isinstance(t, float) and math.isfinite(t)):
            as_finite_array(t, "t", shape=())
        return q_arr

    def evaluate(self, q: np.ndarray, t: float) -> tuple[NominalPose, Deviation, RegionBounds]:
        """Forward kinematics at ``q`` (once), then nominal pose, deviation and bounds at ``t``.

        With the swing-twist chart the twist is unwrapped against the previous
        evaluation's (re-evaluating the same ``(q, t)`` gives the same twist); a new run
        (``t`` going back) or a jump restarts it (:class:`~bfr_qp.swing_twist.TwistMemory`).
        The deviation carries a :attr:`~bfr_qp.deviation.Deviation.step_guess` where a
        bounded coordinate reads it (a tilt cone), else ``None``.
        """
        if type(q) is not np.ndarray or q.dtype is not _FLOAT:
            q = np.asarray(q, dtype=float)
        data = self._forward_kinematics(q)
        nominal = self.path.sample(t)
        region = self.region
        if region.rotation == "swing_twist":  # (a tilt cone needs this chart)
            guess = None if region.tilt_cone is None else self._step_guess(q, t)
            twist = self._twist
            deviation = compute_deviation(
                self.frame, data, nominal, "swing_twist", twist.reference(t), guess
            )
            deviation.delta[3:] = twist.update(t, deviation.delta[3:])
            if region.tilt_cone is not None:  # its one reader (_step_guess, delta_at)
                self._evaluated = (q.copy(), t)
        else:
            deviation = compute_deviation(self.frame, data, nominal, "rotation_vector", None, None)
        if self._holds_joints:  # held joints: zero Jacobian columns (bfr_qp.joint_selection)
            deviation = deviation._replace(jacobian=deviation.jacobian * self.controlled)
        return nominal, deviation, region.bounds(t, nominal.s)

    def step_model(
        self, deviation: Deviation, t: float, dt: float, form: str
    ) -> tuple[np.ndarray, Deviation]:
        """The step's feedforward and ``deviation`` with the Jacobian its prediction pairs with.

        The step form's prediction of the step's landing is ``delta(q, t + dt) +
        J_delta(q, t + dt) dq`` (:func:`~bfr_qp.feedforward.step_linearisation`, one
        evaluation at ``t + dt`` for both): the rows of the law and the QP take this
        Jacobian (held joints' columns zero, as in :meth:`evaluate`); ``deviation``
        itself where the Jacobian does not change over the step. Call it right after
        :meth:`evaluate` (it reads the same kinematic state).
        """
        data = self._kinematics[1]  # self.configuration.data
        rate, J = step_linearisation(deviation, self.path, t, dt, form, self.frame, data)
        if J is deviation.jacobian:
            return rate, deviation
        if self._holds_joints:
            J = J * self.controlled
        return rate, deviation._replace(jacobian=J)

    def _forward_kinematics(self, q: np.ndarray) -> mujoco.MjData:
        """Forward kinematics at ``q`` on the controller's data (:meth:`evaluate`'s), returned.

        ``self.configuration.update(q)``'s MuJoCo calls without its lookups; ``q`` a
        float array (``np.asarray`` to float otherwise).
        """
        if type(q) is not np.ndarray or q.dtype is not _FLOAT:
            q = np.asarray(q, dtype=float)
        model, data, qpos, constrained = self._kinematics
        qpos[...] = q  # (faster than qpos[:] = q: no slice object)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        if constrained:
            mujoco.mj_makeConstraint(model, data)
        return data

    def evaluate_step(
        self, q: np.ndarray, t: float, dt: float, form: str
    ) -> tuple[NominalPose, Deviation, RegionBounds, np.ndarray, Deviation]:
        """:meth:`evaluate`, then :meth:`step_model`: ``(nominal, deviation, bounds, ff, step)``.

        The same numbers as the two calls. For the step form with the step inside the
        path and no held joints, fewer calls form them: under a fixed nominal
        orientation in the rotation-vector chart the step's Jacobian is the deviation's
        own and its feedforward a change of position alone: one kernel forms both with
        the deviation (:func:`~bfr_qp.feedforward.fixed_orientation_step`), and
        ``step`` is ``deviation``; under a turning nominal in the swing-twist chart one
        frame Jacobian and two kernels form the deviations at ``t`` and ``t + dt``
        (:func:`~bfr_qp.feedforward.swing_twist_step`).
        """
        path = self.path
        orientation = path.orientation
        t_next = t + dt
        chart = self.region.rotation
        if form == "step" and t_next <= path.timing.duration and not self._holds_joints:
            if type(orientation) is FixedOrientation:  # (sampled as its own rotation)
                if chart == "rotation_vector":
                    data = self._forward_kinematics(q)  # as evaluate does
                    nominal = path.sample(t)
                    p_next = path.pose(t_next)[1]
                    deviation, rate = fixed_orientation_step(self.frame, data, nominal, p_next, dt)
                    return nominal, deviation, self.region.bounds(t, nominal.s), rate, deviation
            elif chart == "swing_twist" and not isinstance(orientation, FixedOrientation):
                return self._swing_twist_step(q, t, dt)
        nominal, deviation, bounds = self.evaluate(q, t)
        rate, step = self.step_model(deviation, t, dt, form)
        return nominal, deviation, bounds, rate, step

    def _swing_twist_step(
        self, q: np.ndarray, t: float, dt: float
    ) -> tuple[NominalPose, Deviation, RegionBounds, np.ndarray, Deviation]:
        """:meth:`evaluate_step` under a turning nominal in the swing-twist chart.

        :meth:`evaluate`'s steps (the step guess and the kept ``(q, t)`` of a tilt cone,
        the twist's memory) with :func:`~bfr_qp.feedforward.swing_twist_step` for the
        deviation and :meth:`step_model`'s numbers.
        """
        if type(q) is not np.ndarray or q.dtype is not _FLOAT:
            q = np.asarray(q, dtype=float)
        data = self._forward_kinematics(q)
        path = self.path
        nominal = path.sample(t)
        region = self.region
        guess = None if region.tilt_cone is None else self._step_guess(q, t)
        nominal_next = path.sample(t + dt)
        deviation, rate, step = swing_twist_step(
            self.frame, data, nominal, nominal_next, self._twist, guess, dt
        )
        if region.tilt_cone is not None:  # its one reader (_step_guess, delta_at)
            self._evaluated = (q.copy(), t)
        return nominal, deviation, region.bounds(t, nominal.s), rate, step

    def _step_guess(self, q: np.ndarray, t: float) -> np.ndarray | None:
        """Where this step will likely go (:attr:`~bfr_qp.deviation.Deviation.step_guess`).

        A checked step from this very state being solved again (delta_at saw it land),
        else the last step's displacement; ``None`` at the start of a run.
        """
        landing, self._landing = self._landing, None
        if landing is not None and landing[1] == t and landing[0].tolist() == q.tolist():
            return landing[2] - landing[0]  # the checked step's displacement
        last = self._evaluated
        if last is not None and last[1] < t and last[0].shape == q.shape:
            return q - last[0]
        return None

    def bound_rates(self, t: float) -> BoundRates:
        """Bounds at ``t`` and their rates along the path (:meth:`Region.bound_rates`)."""
        if not self.region.is_time_varying:
            return self.region.bound_rates()
        s, sdot = self.path.parameter(t)
        return self.region.bound_rates(t, s, sdot)

    def bounds_after(self, t: float, dt: float) -> RegionBounds:
        """Bounds at ``t + dt``, where a step taken at ``t`` lands.

        The path parameter is ``s(t + dt)``, held at its end value past the path's end.
        """
        if not self.region.is_time_varying:
            return self.region.bounds()
        s, _ = self.path.parameter(min(t + dt, self.path.duration))
        return self.region.bounds(t + dt, s)

    def delta_at(self, q: np.ndarray, t: float) -> np.ndarray:
        """Deviation ``delta`` (no Jacobian) at ``(q, t)``, e.g. where a step lands.

        Uses a second kinematic state, so the controller's own configuration (and what
        its tasks cached) stays as it is. A swing-twist twist is unwrapped against the
        current step's (the last :meth:`evaluate`), as the step feedforward's is. The
        step ``q - q_evaluated`` from the last evaluated state is remembered (for a
        region with a tilt cone, the one reader): if that state is evaluated again (the
        step is solved again), its :class:`~bfr_qp.deviation.Deviation` carries it as
        ``step_guess`` (:meth:`_step_guess` forms it then).
        """
        R, p, R_d, p_d = self._pose_at(q, t)
        if self.region.rotation == "swing_twist":
            delta = pose_deviation(R, p, R_d, p_d, "swing_twist", self._twist.twist)
        else:
            delta = np.empty(6)
            rotation_vector_pose_deviation_into(R, p, R_d, p_d, delta)
        self._note_landing(q)
        return delta

    def _pose_at(
        self, q: np.ndarray, t: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(R, p, R_d, p_d)``: the frame's pose at ``q`` and the nominal pose at ``t``.

        The inputs of :meth:`delta_at`'s deviation, from the second kinematic state
        (``R`` and ``p`` are views into it, overwritten by the next call).
        """
        probe = self._probe
        if probe is None:  # the pose needs mj_kinematics alone (no mj_comPos)
            model = self.robot.model
            data = mujoco.MjData(model)
            frame = Frame(*self._frame_args)
            probe = self._probe = (model, data, data.qpos, *frame._pose_views(data))
        model, data, qpos, R, p = probe
        qpos[...] = q
        mujoco.mj_kinematics(model, data)
        path = self.path
        duration = path.timing.duration
        R_d, p_d = path.pose(t if t < duration else duration)
        return R, p, R_d, p_d

    def _note_landing(self, q: np.ndarray) -> None:
        """Remember the step to ``q`` from the last evaluated state (:meth:`delta_at`).

        Only a region with a tilt cone reads it (:meth:`_step_guess`).
        """
        evaluated = self._evaluated
        if self.region.tilt_cone is not None and evaluated is not None:
            if evaluated[0].shape == np.shape(q):  # (evaluated q, t, where the step lands):
                self._landing = (evaluated[0], evaluated[1], np.array(q, dtype=float))

    def reset_twist(self) -> None:
        """Forget the swing-twist chart's twist: the next step reads it in ``(-pi, pi]``."""
        self._twist.reset()

    def remember_prediction(self, q_next: np.ndarray, t_next: float, predicted: np.ndarray) -> None:
        """Store the deviation this step predicts for ``(q_next, t_next)`` (first order)."""
        self._last = (q_next, t_next, predicted)

    def remember_step(
        self,
        q: np.ndarray,
        t: float,
        deviation: Deviation,
        qdot: np.ndarray,
        rate: np.ndarray,
        dt: float,
    ) -> None:
        """:meth:`remember_prediction` of the step ``qdot`` held over ``dt`` from ``(q, t)``.

        The prediction is ``delta + (J_delta qdot + rate) dt`` for ``(q + qdot dt, t + dt)``
        (``rate``: the nominal's, :func:`step_prediction_into`), formed only when read:
        :meth:`prediction_error` forms its error from the kept step by one kernel call
        (:func:`prediction_error_into`), without it. ``q`` must not change afterwards
        (the controller's own copy of the step's configuration).
        """
        self._stored = None
        self._pending = (q, t + dt, deviation, qdot, rate, dt)

    @property
    def _last(self) -> tuple[np.ndarray, float, np.ndarray] | None:
        """``(q_next, t_next, predicted)`` of the last step, or ``None``."""
        pending = self._pending
        if pending is not None:
            q, t_next, dev, qdot, rate, dt = pending
            self._pending = None
            q_next, predicted = np.empty(q.shape), np.empty(dev.delta.shape)
            step_prediction_into(q, qdot, dt, dev.delta, dev.jacobian, rate, q_next, predicted)
            self._stored = (q_next, t_next, predicted)
        return self._stored

    @_last.setter
    def _last(self, value: tuple[np.ndarray, float, np.ndarray] | None) -> None:
        self._pending = None
        self._stored = value

    def forget_prediction(self) -> None:
        """Drop the stored prediction (a step that failed or was not applied)."""
        self._last = None

    def prediction_error(self, q: np.ndarray, t: float, delta: np.ndarray) -> np.ndarray | None:
        """Last step's prediction error ``delta - predicted``, if ``(q, t)`` follow from it.

        The first-order prediction ``delta + J_delta dq + (rate of the nominal) dt`` misses
        the curvature of ``delta(q, t)``, O(dt^2) per step; at a bound held by eq. 12 (or
        by a QP row) those misses accumulate to an O(dt) offset. Feeding the error of the
        previous step forward cancels the slowly varying part. ``None`` when ``q`` or
        ``t`` do not follow from the last step (a jump, a new run). After
        :meth:`remember_step` (a float64 ``q``) one kernel call tests and forms it
        (:func:`prediction_error_into`).
        """
        pending = self._pending  # formed only when the time follows
        if pending is not None:
            q_last, t_next, dev, qdot, rate, dt = pending
            if abs(t - t_next) > 1e-9:
                return None
            if type(q) is np.ndarray and q.dtype is _FLOAT and q.shape == q_last.shape:
                error = np.empty(delta.shape)  # one kernel call (the pending stays pending)
                args = (q_last, qdot, dt, dev.delta, dev.jacobian, rate, delta, 1e-12, error)
                return error if prediction_error_into(q, *args) else None
        last = self._last
        if last is None:
            return None
        q_next, t_next, predicted = last
        if abs(t - t_next) > 1e-9:
            return None
        if q is not q_next:
            if type(q) is np.ndarray and q.shape == q_next.shape and q.dtype is _FLOAT:
                follows = close_to(q, q_next, 1e-12)
            else:
                follows = all(-1e-12 <= d <= 1e-12 for d in (q - q_next).tolist())
            if not follows:
                return None
        return delta - predicted

    def limits_info(self, q: np.ndarray) -> dict[str, Any]:
        """``{"joints_beyond_limits": names}``: the joints of ``q`` beyond their limits.

        Every controller's step ``info`` carries it (an empty tuple inside the limits).
        """
        lower, upper = self._limit_arrays
        if type(q) is np.ndarray and q.shape == lower.shape and q.dtype is _FLOAT:
            if within_box(q, lower, upper):
                return {"joints_beyond_limits": ()}
        limits, values = self._limit_lists, q.tolist()
        beyond = [j for j, (x, lo, hi) in enumerate(zip(values, *limits)) if x < lo or x > hi]
        if not beyond:
            return {"joints_beyond_limits": ()}
        names = self.robot.joint_names
        return {"joints_beyond_limits": tuple(names[j] for j in beyond)}

    def step_info(
        self, q: np.ndarray, delta: np.ndarray, bounds: RegionBounds, values: np.ndarray | None
    ) -> dict[str, Any]:
        """:func:`region_info` and :meth:`limits_info` of a step, in one dict (in that order).

        With the bounded coordinates' values at ``delta`` known (a float64 array of their
        shape) and a float64 ``q`` of the limits' shape, both tests take one kernel call
        (:func:`excess_and_limits_into`); anything else goes the two calls' way.
        """
        lower, upper = self._limit_arrays
        if (
            type(values) is np.ndarray
            and values.dtype is _FLOAT
            and type(q) is np.ndarray
            and q.shape == lower.shape
            and q.dtype is _FLOAT
        ):
            lo, hi, width = excess_bounds(self.region, bounds)
            if lo.size and values.shape == lo.shape:
                out = np.empty(lo.size)
                inside, within = excess_and_limits_into(
                    values, lo, hi, width, INSIDE_TOLERANCE, out, q, lower, upper
                )
                info: dict[str, Any] = {"inside": inside, "excess": out}
                if within:
                    info["joints_beyond_limits"] = ()
                else:
                    info.update(self.limits_info(q))
                return info
        info = region_info(self.region, delta, bounds, values)
        info.update(self.limits_info(q))
        return info

    def secondary_gains(self, dt: float | None = None) -> np.ndarray:
        """Per-joint gains of ``qdot_n`` (:func:`bfr_qp.joint_selection.secondary_gains`).

        ``k_n`` on every controlled joint whose pull per step stays within
        :data:`~bfr_qp.joint_selection.MAX_PULL` of its range, less on a joint of tiny
        range, 0 on held joints.
        """
        kept = self._gains
        if kept is None or kept[0] != dt:
            gains = secondary_gains(self.potential, self.kn, dt, self.controlled)
            self._gains = kept = (dt, gains, -gains)
        return kept[1]

    def secondary_velocity(self, q: np.ndarray, dt: float | None = None) -> np.ndarray:
        """``qdot_n = -k_n grad H(q)`` of the secondary objective (docs/conventions.md, section 3).

        With the step length ``dt`` each joint's pull is capped at
        :data:`~bfr_qp.joint_selection.MAX_PULL` of its range per step; held joints get 0.
        """
        gains = self._gains
        if gains is None or gains[0] != dt:
            self.secondary_gains(dt)
            gains = self._gains
        assert gains is not None
        return secondary_velocity(self.secondary_objective, q, gains[1], gains[2])
