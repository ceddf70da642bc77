"""What a mink user writes today: the ``mink-soft`` and ``mink-clamp`` baselines (docs/conventions.md, section 6).

Both are :class:`~bfr_qp.controller.DeviationController` subclasses with the common
``step(q, t, dt) -> ControlStep`` interface, so the harness records the same deviation
``delta`` (docs/conventions.md, section 1) for them as for the analytic law and the QP. Each step
solves mink's differential IK (``mink.solve_ik``) with

* a ``mink.FrameTask`` on the controlled frame,
* a ``mink.PostureTask`` towards mid-range (the secondary goal),
* a prebuilt ``mink.ConfigurationLimit`` and ``mink.VelocityLimit``.

Parameter mapping to the law of docs/conventions.md, section 3 (same gains wherever a parameter is
shared):

* Task gain: mink's first-order task dynamics ``J dq = -alpha e`` with ``dq = qdot dt``
  is ``J qdot = -(alpha / dt) e``, so ``alpha = Kp dt`` gives the law's ``Kp``
  (``Kp dt <= 1`` is required anyway). mink's gain is a scalar: a per-axis ``Kp`` is
  replaced by its largest entry. mink has no velocity feedforward for a moving target,
  so a tracked axis lags a moving path by about ``|v_d| / Kp``.
* Secondary goal: the law uses ``qdot_n = -k_n grad H`` with
  ``grad_j H = 2 (q_j - m_j) / w_j^2`` (``w_j`` the range width). The PostureTask pulls
  ``dq_j`` towards ``-alpha_n (q_j - m_j)``; ``alpha_n = 2 k_n dt / w_ref^2`` with
  ``w_ref`` the median width matches the law's rate for a joint of median width. Its
  per-joint cost is ``posture_weight / w_j`` (H's normalisation), and 0 on joints without
  limits (they are not in ``H`` either) and on held joints (``w_ref`` is the median over
  the controlled ones). ``posture_weight`` (default 0.1) has no
  counterpart in the law, which gives the secondary goal strict priority below the task:
  it only sets how much the posture task may trade against the FrameTask's weighted
  residuals, and is kept small so that the FrameTask dominates.
* mink's FrameTask error is a body twist ``log(T_bt)`` in the *current* frame (its
  translation part is coupled to the rotation through the SE(3) logarithm); the
  per-axis costs therefore weight the current frame's axes, not the nominal frame's of
  region A. The two agree to first order in the deviation.

``mink-soft`` puts zero cost on the bounded and free axes: nothing holds the bounded
axes (no guarantee on the bounds). ``mink-clamp`` targets the current pose clamped into
region A with :meth:`mink.SE3.clamp`: the pose is expressed in the nominal frame,
translation is clipped per axis (exactly ``delta_p``), rotation is clipped in mink's
roll-pitch-yaw angles (``R = Rz(yaw) Ry(pitch) Rx(roll)``), which differ from the
rotation-vector bounds of region A at second order (and arbitrarily when a free axis
has turned far), then mapped back to the world.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mink
import numpy as np

from ._validation import as_nonnegative_float
from .controller import ControlStep, DeviationController, region_info
from .exceptions import InvalidParameterError, NumericalError
from .joint_selection import HeldJointsLimit
from .paths import NominalPath, NominalPose
from .region import AxisKind, Region
from .robots import Robot

__all__ = ["MinkBaseline", "MinkClampController", "MinkSoftController"]


def _se3(R: np.ndarray, p: np.ndarray) -> mink.SE3:
    """mink SE3 from a rotation matrix and a translation."""
    return mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R), p)


class MinkBaseline(DeviationController):
    """Common part of the mink baselines: tasks, limits and the IK solve.

    Args:
        robot: Robot model and controlled frame.
        path: Nominal path.
        region: Region A (only decides the FrameTask costs and, for the clamp, the target).
        kp: Task gain ``Kp``, 1/s; mink's task gain is ``alpha = max(Kp) dt``.
        kn: Secondary gain ``k_n``; mapped to the PostureTask gain (module docstring).
        solver: qpsolvers backend name (``"daqp"``, ``"quadprog"``, ``"proxqp"``, ...).
        posture_weight: Scale of the PostureTask cost (module docstring).
        damping: mink's Levenberg-Marquardt damping of ``solve_ik``.
        solver_options: Keyword arguments forwarded to the QP solver.
        joints: Names of the joints to move (default: ``robot.joints``); the others
            are held by :class:`~bfr_qp.joint_selection.HeldJointsLimit`.

    """

    #: FrameTask cost of tracked, bounded and free axes (subclasses set it).
    axis_costs: dict[AxisKind, float] = {
        AxisKind.TRACKED: 1.0,
        AxisKind.BOUNDED: 0.0,
        AxisKind.FREE: 0.0,
    }

    def __init__(
        self,
        robot: Robot,
        path: NominalPath,
        region: Region,
        kp: float | np.ndarray = 10.0,
        kn: float = 5.0,
        solver: str = "daqp",
        posture_weight: float = 0.1,
        damping: float = 1e-12,
        solver_options: dict | None = None,
        joints: Sequence[str] | None = None,
    ):
        super().__init__(robot, path, region, kp, kn, joints)
        robot = self.robot
        if not isinstance(solver, str) or not solver:
            raise InvalidParameterError(f"solver must be a qpsolvers name, got {solver!r}")
        self.solver = solver
        self.solver_options = dict(solver_options or {})
        self.damping = as_nonnegative_float(damping, "damping")
        self.posture_weight = as_nonnegative_float(posture_weight, "posture_weight")
        costs = np.array([self.axis_costs[k] for k in region.kinds])
        self.frame_task = mink.FrameTask(
            frame_name=robot.frame_name,
            frame_type=robot.frame_type,
            position_cost=costs[:3],
            orientation_cost=costs[3:],
            gain=1.0,
        )
        model = robot.model
        pot = self.potential
        posture_cost = np.zeros(model.nv)
        moved = self.controlled[pot.indices]  # held joints: no posture cost, not in w_ref
        posture_cost[pot.indices[moved]] = self.posture_weight / pot.width[moved]
        self.width_ref = float(np.median(pot.width[moved])) if moved.any() else 1.0
        self.posture_task = mink.PostureTask(model, cost=posture_cost, gain=1.0)
        middle = np.array(model.qpos0, dtype=float)
        middle[pot.indices] = pot.middle
        self.posture_task.set_target(middle)
        self.limits: list[mink.Limit] = [mink.ConfigurationLimit(model)]
        velocity_map = robot.velocity_limit_map()
        if velocity_map:
            self.limits.append(mink.VelocityLimit(model, velocity_map))
        if self._holds_joints:
            self.limits.append(HeldJointsLimit(model, self.controlled))
        self.tasks = [self.frame_task, self.posture_task]

    def task_gain(self, dt: float) -> float:
        """mink FrameTask gain ``alpha = max(Kp) dt`` (module docstring)."""
        return min(1.0, float(np.max(self.kp)) * dt)

    def posture_gain(self, dt: float) -> float:
        """PostureTask gain ``alpha_n = 2 k_n dt / w_ref^2`` (module docstring)."""
        return min(1.0, 2.0 * self.kn * dt / self.width_ref**2)

    def frame_target(self, nominal: NominalPose, R: np.ndarray, p: np.ndarray) -> mink.SE3:
        """World target pose of the FrameTask (subclasses choose)."""
        raise NotImplementedError

    def step(self, q: np.ndarray, t: float, dt: float) -> ControlStep:
        """One differential-IK step of mink with this baseline's FrameTask target.

        Args:
            q: Joint configuration, shape (nq,).
            t: Time on the path, s.
            dt: Step length, s (``Kp dt <= 1``).

        Returns:
            The joint velocity; ``info`` has ``status`` (``"ok"`` or the solver failure)
            and ``fallback`` (``True`` when the QP failed and ``qdot = 0`` was applied),
            ``inside`` and ``excess`` (:func:`~bfr_qp.controller.region_info`).

        """
        q = self.check_step_arguments(q, t, dt)
        nominal, dev, bounds = self.evaluate(q, t)  # updates self.configuration at q
        self.frame_task.gain = self.task_gain(dt)
        self.posture_task.gain = self.posture_gain(dt)
        self.frame_task.set_target(self.frame_target(nominal, dev.R, dev.p))
        info: dict = {"status": "ok", "fallback": False}
        try:
            qdot = mink.solve_ik(
                self.configuration,
                self.tasks,
                dt,
                self.solver,
                damping=self.damping,
                limits=self.limits,
                **self.solver_options,
            )
        except mink.NoSolutionFound as exc:
            qdot = np.zeros(self.robot.nv)
            info = {"status": f"no solution: {exc}", "fallback": True}
        if self._holds_joints:  # exactly still (the solver holds the rows to its tolerance)
            qdot = np.where(self.controlled, qdot, 0.0)
        if not np.all(np.isfinite(qdot)):
            raise NumericalError(f"mink produced a non-finite joint velocity at t={t}")
        info.update(region_info(self.region, dev.delta, bounds))
        info.update(self.limits_info(q))
        return ControlStep(qdot=qdot, deviation=dev, nominal=nominal, bounds=bounds, info=info)


class MinkSoftController(MinkBaseline):
    """``mink-soft``: FrameTask on the nominal pose, zero cost on bounded and free axes.

    docs/conventions.md, section 6, method 4. Bounded axes carry no cost, so the PostureTask moves
    them freely: no guarantee on the bounds. See the module docstring for the mapping.
    """

    axis_costs = {AxisKind.TRACKED: 1.0, AxisKind.BOUNDED: 0.0, AxisKind.FREE: 0.0}

    def frame_target(self, nominal: NominalPose, R: np.ndarray, p: np.ndarray) -> mink.SE3:
        """The nominal pose ``(R_d, p_d)``."""
        return _se3(nominal.R, nominal.p)


class MinkClampController(MinkBaseline):
    """``mink-clamp``: FrameTask on the current pose clamped into region A.

    docs/conventions.md, section 6, method 5. Tracked and bounded axes carry cost ``bounded_cost``
    (default 1, as tracked ones), free axes none. Inside the region the target equals
    the current pose on bounded axes, so the FrameTask still resists motion along them
    (its residual is ``J dq + alpha e``); the PostureTask moves them only as far as its
    small weight wins against that residual, and a bound is enforced only after the pose
    has left it.

    Args:
        bounded_cost: FrameTask cost of the bounded axes.
        **kwargs: As :class:`MinkBaseline`.

    """

    def __init__(self, *args: Any, bounded_cost: float = 1.0, **kwargs: Any) -> None:
        self.axis_costs = {
            AxisKind.TRACKED: 1.0,
            AxisKind.BOUNDED: as_nonnegative_float(bounded_cost, "bounded_cost"),
            AxisKind.FREE: 0.0,
        }
        super().__init__(*args, **kwargs)

    def frame_target(self, nominal: NominalPose, R: np.ndarray, p: np.ndarray) -> mink.SE3:
        """Current pose in the nominal frame, clamped by ``SE3.clamp``, back in the world.

        The bounds are region A's at the current ``(t, s)``; rotation is clamped in RPY
        angles (mink's convention), not in the rotation vector of region A.
        """
        b = self.region.bounds(nominal.t, nominal.s)
        nominal_se3 = _se3(nominal.R, nominal.p)
        relative = nominal_se3.inverse() @ _se3(R, p)
        clamped = relative.clamp(
            x_translation=(b.lo[0], b.hi[0]),
            y_translation=(b.lo[1], b.hi[1]),
            z_translation=(b.lo[2], b.hi[2]),
            roll_radians=(b.lo[3], b.hi[3]),
            pitch_radians=(b.lo[4], b.hi[4]),
            yaw_radians=(b.lo[5], b.hi[5]),
        )
        return nominal_se3 @ clamped
