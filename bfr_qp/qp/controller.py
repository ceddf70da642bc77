"""The paper's problem as a QP inside mink's differential IK (docs/conventions.md, section 4).

One step solves, for the displacement ``dq = qdot dt``::

    min   1/2 |dq - qdot_n dt|^2_W                         JointLimitObjective
    s.t.  J_A dq = (-Kp delta_A - d_t(delta_A)) dt          TrackingTask   (eq. 6 rows)
          G_xi dq <= h_xi                                   RegionLimit    (eqs. 4, 12)
          joint position limits                             mink.ConfigurationLimit
          joint velocity limits                             mink.VelocityLimit
          |dq - qdot_prev dt| <= a_max dt^2, viable rows    AccelerationLimit (robots with
                                                            acceleration limits)

plus any extra mink tasks (costs) and limits. :class:`QPController` is an assembly of
parts, one module each (docs/qp.md):

- problem assembly through the pieces' own mink API (:mod:`bfr_qp.qp.assembly`);
- a named solver backend (:mod:`bfr_qp.qp.backends`: ``"daqp"`` direct, or
  ``"qpsolvers:NAME"``);
- the fallback chain ``optimal -> soft_tracking -> relaxed_region`` and then
  :class:`~bfr_qp.exceptions.InfeasibleError` (:mod:`bfr_qp.qp.fallback`);
- diagnostics computed on demand (:mod:`bfr_qp.qp.diagnostics`);
- the step memory of the curvature correction (:mod:`bfr_qp.qp.memory`) and the landing
  check (:meth:`QPController.step`).

No state survives a failed stage, so the next step starts from stage 1 again.

Acceleration limits (docs/theory.md, section 9; beyond the paper): when the robot has
them, the joint box also holds ``|qdot - qdot_prev| <= a_max dt`` and keeps every joint
able to stop before its position limits, and the region rows keep every bounded
coordinate able to stop before its bounds. The box is never relaxed (its clip rule keeps
it non-empty); the chain relaxes the tracked rows first, then the region rows with their
viability caps. The previous velocity is controller state: the velocity of the last
step returned, or what :meth:`QPController.reset` set (rest by default).

Recovery rules: outside region A a row asks for a return of ``min(limit_gain, Kp dt)``
of the excess per step (an exponential return at rate ``Kp``, like eq. 6), see
:mod:`bfr_qp.qp.region_limit`. A joint beyond its position limit is asked to move back,
at most as fast as its velocity limit allows (the box is clipped to stay non-empty).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mink
import numpy as np

from .._validation import as_finite_array, as_nonnegative_float, as_positive_float
from ..compiled import kernel
from ..controller import ControlStep, DeviationController
from ..deviation import Deviation
from ..exceptions import InfeasibleError, InvalidParameterError
from ..feedforward import check_feedforward
from ..objectives.base import SecondaryObjective
from ..paths import NominalPath, NominalPose
from ..region import Region, RegionBounds
from ..robots import Robot
from .acceleration_limit import AccelerationLimit
from .assembly import JointBox, ProblemAssembler, StepProblem
from .backends import SolverBackend, make_backend
from .diagnostics import ActiveConstraints
from .fallback import CHECK_TOLERANCE, STATUSES, FallbackChain, stacked_satisfied
from .kinematics import DeviationCache
from .memory import (
    LANDING_TOLERANCE,
    CurvatureEstimate,
    clear_of_bounds,
    landing_within_into,
    lands_within,
)
from .region_limit import RegionLimit, check_gain
from .secondary_task import JointLimitObjective
from .solver_options import check_solver_options
from .tracking_task import TrackingTask, corrected_rate

_LANDING_SOLVES = 4  # Re-solves at most per step when a step lands outside A.

__all__ = ["STATUSES", "QPController"]


class QPController(DeviationController):
    """Bounded functional redundancy as a QP in mink (docs/conventions.md, section 4).

    Args:
        robot: Robot model and controlled frame.
        path: Nominal path.
        region: Region A.
        kp: Gain ``Kp`` (scalar or per axis), 1/s; ``Kp dt <= 1`` is enforced per step.
        kn: Gain ``k_n`` of ``qdot_n = -k_n grad H`` (same meaning as in the law).
        solver: Solver backend (:func:`bfr_qp.qp.backends.make_backend`): ``"daqp"``
            (DAQP called directly), ``"qpsolvers:NAME"`` (any qpsolvers solver; a bare
            ``"NAME"`` other than ``"daqp"`` means the same) or a
            :class:`~bfr_qp.qp.backends.SolverBackend`.
        solver_options: Keyword options passed to the solver.
        hard_tracking: Tracked rows as equality constraints (else as a cost).
        tracking_weight: Weight of the tracking cost (soft tracking and stage 2), > 0.
        limit_gain: Gain of the region rows, in ``(0, 1]``.
        configuration_limit_gain: Gain of ``mink.ConfigurationLimit``, in ``(0, 1]``.
        velocity_limits: Enforce ``robot.velocity_limits`` (if the robot has them).
        damping: Levenberg-Marquardt damping added to the Hessian's diagonal, >= 0.
        extra_tasks: Further mink tasks added to the objective.
        extra_limits: Further mink limits added as inequalities.
        weight: Metric ``W`` of the secondary objective (``None``: identity, the law's
            Moore-Penrose metric).
        slack_weight: Weight of the region slacks in stage 3, > 0.
        active_tolerance: Slack (displacement units) below which a row counts as active.
        curvature_correction: Feed the last step's prediction error into the region rows
            and check by forward kinematics where a step near a bound lands.
        correction_order: How the correction is aimed
            (:class:`~bfr_qp.qp.memory.CurvatureEstimate`): ``0`` (default) feeds the
            last step's error as it is; ``1`` or ``2`` extrapolate the errors of the
            last two or three steps (beyond the paper: docs/theory.md, "Aiming the
            correction").
        feedforward: Discrete feedforward of the nominal's motion, shared with the law
            (:func:`bfr_qp.feedforward.step_feedforward`): ``"step"`` (default) or the
            paper's literal ``"derivative"``.
        check_tolerance: Relative tolerance of the check every stage's solution passes
            before it is accepted (:func:`bfr_qp.qp.fallback.constraint_violation`); a
            solution that fails it moves the step on to the next stage.
        acceleration_limits: Enforce ``robot.acceleration_limits`` (if the robot has
            them) with viable joint and region rows (docs/theory.md, section 9).
        braking_share: Fraction in ``(0, 1]`` of the deceleration available to a bounded
            coordinate (or, with tracked rows, to a joint) that the viability rows count
            on (:func:`bfr_qp.viability.region_deceleration`).
        joints: Names of the joints to move (default: ``robot.joints``); the others
            are held by a zero box (:mod:`bfr_qp.joint_selection`).
        objective: Secondary objective ``H`` of ``qdot_n = -k_n grad H``, the same
            object the law takes (:mod:`bfr_qp.objectives`); ``None``: the joint-limit
            potential. A hard minimum distance to obstacles is one more limit,
            ``extra_limits=[mink.CollisionAvoidanceLimit(...)]`` (docs/objectives.md).

    Attributes:
        backend: The solver backend.
        assembler: Builds each step's problem from the mink pieces.
        chain: The fallback chain.
        memory: Curvature estimate of the first-order prediction (landing check).
        last_qdot: Joint velocity of the last step returned (``None`` before the first
            step or after a failed one); :meth:`previous_velocity` gives it only when
            the current ``(q, t)`` follow from that step.
        acceleration_limit: The :class:`~bfr_qp.qp.AccelerationLimit` holding the
            previous velocity, or ``None`` when acceleration limits are off.

    Raises:
        InvalidParameterError: Out-of-range parameters; the message names the argument.
        UnknownNameError: ``solver`` is no valid backend name (the message lists them).
        InvalidParameterError: ``solver_options`` the solver does not accept (the
            message names the key and, where known, the accepted ones).

    """

    def __init__(
        self,
        robot: Robot,
        path: NominalPath,
        region: Region,
        kp: float | np.ndarray = 10.0,
        kn: float = 5.0,
        solver: str | SolverBackend = "daqp",
        solver_options: dict[str, Any] | None = None,
        hard_tracking: bool = True,
        tracking_weight: float = 1e3,
        limit_gain: float = 1.0,
        configuration_limit_gain: float = 0.95,
        velocity_limits: bool = True,
        damping: float = 1e-12,
        extra_tasks: Sequence[mink.tasks.BaseTask] = (),
        extra_limits: Sequence[mink.Limit] = (),
        weight: np.ndarray | None = None,
        slack_weight: float = 1e6,
        active_tolerance: float = 1e-9,
        curvature_correction: bool = True,
        feedforward: str = "step",
        check_tolerance: float = CHECK_TOLERANCE,
        acceleration_limits: bool = True,
        braking_share: float = 0.5,
        joints: Sequence[str] | None = None,
        objective: SecondaryObjective | None = None,
        correction_order: int = 0,
    ):
        super().__init__(robot, path, region, kp, kn, joints, objective)
        robot = self.robot
        share = as_positive_float(braking_share, "braking_share")
        if share > 1.0:
            raise InvalidParameterError(f"braking_share must be in (0, 1], got {braking_share!r}")
        self.braking_share = share
        self.acceleration_limit: AccelerationLimit | None = None
        if acceleration_limits and robot.acceleration_limits is not None:
            self.acceleration_limit = AccelerationLimit(robot.model, robot.acceleration_limits)
        self.feedforward = check_feedforward(feedforward)
        self.backend = make_backend(solver, solver_options)
        check_solver_options(self.backend)
        self.solver = self.backend.name
        self.solver_options = self.backend.options
        self.hard_tracking = bool(hard_tracking)
        self.tracking_weight = as_positive_float(tracking_weight, "tracking_weight")
        self.limit_gain = check_gain(limit_gain, "limit_gain")
        self.configuration_limit_gain = check_gain(
            configuration_limit_gain, "configuration_limit_gain"
        )
        self.damping = as_nonnegative_float(damping, "damping")
        self.slack_weight = as_positive_float(slack_weight, "slack_weight")
        self.active_tolerance = as_nonnegative_float(active_tolerance, "active_tolerance")
        self.extra_tasks = _checked(extra_tasks, mink.tasks.BaseTask, "extra_tasks", "mink task")
        self.extra_limits = _checked(extra_limits, mink.Limit, "extra_limits", "mink.Limit")
        self.curvature_correction = bool(curvature_correction)
        self.nv = robot.model.nv
        self.joint_names = robot.joint_names
        self._build_pieces(weight, velocity_limits)
        self.check_tolerance = as_positive_float(check_tolerance, "check_tolerance")
        self.chain = FallbackChain(
            self.backend,
            self.hard_tracking,
            self.tracking_weight,
            self.slack_weight,
            self.check_tolerance,
        )
        self.memory = CurvatureEstimate(region, correction_order)
        self.correction_order = self.memory.order
        self.last_qdot: np.ndarray | None = None
        self._kept_qdot = np.zeros(self.nv)  # the last solve's copy of its velocity (_solve)
        self._landed = np.empty(6)  # the landing check's deviation (_landing_at), read at once
        self._dt_set = -1.0  # dt last passed to the objective's and tracking's set_dt

    def _build_pieces(self, weight: np.ndarray | None, velocity_limits: bool) -> None:
        """The mink pieces (one deviation cache shared by all) and their assembler."""
        robot, model = self.robot, self.robot.model
        self.cache = DeviationCache(self.frame, self.path)
        acc = self.acceleration_limit
        self.region_limit = RegionLimit(
            self.frame,
            self.path,
            self.region,
            gain=self.limit_gain,
            recovery_rate=self.kp,
            cache=self.cache,
            feedforward=self.feedforward,
            acceleration_limits=None if acc is None else acc.acceleration,
            braking_share=self.braking_share,
        )
        self.tracking_task: TrackingTask | None = None
        if self.region.tracked.size:
            self.tracking_task = TrackingTask(
                self.frame,
                self.path,
                self.region,
                kp=self.kp,
                cost=self.tracking_weight,
                cache=self.cache,
                feedforward=self.feedforward,
            )
        self.objective = JointLimitObjective(self.secondary_objective, self.kn, weight)
        # Joint limits, built once (mink's solve_ik(limits=None) would rebuild them).
        self.configuration_limit = mink.ConfigurationLimit(
            model, gain=self.configuration_limit_gain
        )
        self.velocity_limit: mink.VelocityLimit | None = None
        if velocity_limits and robot.velocity_limits is not None:
            self.velocity_limit = mink.VelocityLimit(model, robot.velocity_limit_map())
        self.box = JointBox(self.configuration_limit, self.velocity_limit, acc, self.braking_share)
        self.assembler = ProblemAssembler(
            self.objective,
            self.tracking_task,
            self.region_limit,
            self.box,
            self.damping,
            self.extra_tasks,
            self.extra_limits,
        )

    # ---------------------------------------------------------------- QP pieces
    def joint_box(
        self, q: np.ndarray, dt: float, tracked_jacobian: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """Box ``lb <= dq <= ub`` of the joint limits at ``q``.

        Same rows as ``ConfigurationLimit`` and ``VelocityLimit`` (read through their
        ``compute_qp_inequalities``), and with acceleration limits those of the
        :class:`~bfr_qp.qp.AccelerationLimit` from the current previous velocity; see
        :class:`~bfr_qp.qp.assembly.JointBox`.

        Returns:
            ``(lb, ub, parts)`` with ``parts`` the separate ``(lb, ub)`` of
            ``joint_position`` and ``joint_velocity`` (and ``joint_viability``,
            ``joint_acceleration``).

        """
        self.configuration.update(q)
        box = self.box.compute(self.configuration, dt, tracked_jacobian)
        return box.lb, box.ub, dict(box.parts)

    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Start a new run from the joint velocity ``qdot`` (default: rest).

        Sets the previous velocity the acceleration limit measures the next step from
        and forgets the step memory (prediction, curvature estimate).

        Raises:
            InvalidParameterError: ``qdot`` of the wrong shape or not finite.

        """
        if self.acceleration_limit is not None:
            self.acceleration_limit.reset(qdot)
        elif qdot is not None and not _finite_floats(qdot):
            as_finite_array(qdot, "qdot")  # raises, naming the argument
        self.forget_prediction()
        self.memory = CurvatureEstimate(self.region, self.correction_order)
        self.last_qdot = None

    def previous_velocity(self, q: np.ndarray, t: float) -> np.ndarray | None:
        """Joint velocity of the last step, if ``(q, t)`` is where that step landed."""
        last = self._last
        if last is None or self.last_qdot is None:
            return None
        q_next, t_next, _ = last
        if abs(t - t_next) > 1e-9 or not np.abs(q - q_next).max() <= 1e-12:
            return None
        return self.last_qdot

    # --------------------------------------------------------------------- step
    def step(self, q: np.ndarray, t: float, dt: float) -> ControlStep:
        """Joint velocity from the QP of docs/conventions.md, section 4, with the fallback chain.

        The region rows hold the first-order prediction ``delta + J dq + ff dt`` (plus
        the previous step's prediction error); what they miss is the curvature of
        ``delta(q)``, ``O(|dq|^2)``, which changes abruptly on the step that reaches a
        bound. So a step whose prediction comes within :meth:`landing_margin` of a bound
        (an estimate of that miss) is checked by forward kinematics at
        ``(q + dq, t + dt)``; if it lands outside by more than ``1e-9`` of the bound
        width, its own prediction error is fed into the region rows and the step is
        solved again (at most four times; each solve is checked). The step's ``info``
        counts both: ``landing_checks`` (forward kinematics where the step lands, 0 when
        its prediction stayed clear of every bound) and ``solves`` (1, plus one per
        re-solve). See :meth:`_solve_step` for arguments, the rest of the return value
        and exceptions.
        """
        result = self._checked_landing(q, t, dt)
        if self.acceleration_limit is not None:
            self.acceleration_limit._keep_step_velocity(self._kept_qdot)
        return result

    def _checked_landing(self, q: np.ndarray, t: float, dt: float) -> ControlStep:
        """:meth:`_solve_step`, re-solved while the step lands outside A (see :meth:`step`).

        A re-solve changes only the right-hand sides the prediction error enters (the
        region rows, whose viability caps and tilt-cone rows depend on it, and the
        tracked rows' ``b``): the kinematics, the objective, the joint box and the other
        rows of the first solve are reused (:meth:`_resolve`).
        """
        result, state = self._solve_step(q, t, dt)
        checks, solves = 0, 1
        if self.curvature_correction and self.region.bounded.size and self._last is not None:
            cuts: list[mink.Constraint] = []
            for attempt in range(_LANDING_SOLVES + 1):
                q_next, t_next, predicted = self._last
                if attempt == 0 and self._clear_of_bounds(q, q_next, predicted):
                    break
                landed, inside = self._landing_at(q_next, t_next)
                checks += 1
                if attempt == _LANDING_SOLVES or inside:
                    break
                # Solve again with this step's own curvature error (a fixed-point iteration),
                # from the third on also held to the rows of the earlier ones (see _resolve).
                # (the step's displacement: only a tilt cone's row reads it, see _resolve)
                guess = None if self.region.tilt_cone is None else q_next - state.q
                result = self._resolve(state, guess, landed - predicted, cuts, attempt >= 2)
                solves += 1
                if self._last is None:
                    break
        result.info = info = self._finished_info(state)
        info["landing_checks"] = checks  # each a forward kinematics where the step lands
        info["solves"] = solves  # the first solve and its re-solves
        return result

    def _clear_of_bounds(self, q: np.ndarray, q_next: np.ndarray, predicted: np.ndarray) -> bool:
        """Whether the held prediction of the step ``q -> q_next`` stays :meth:`landing_margin` inside.

        The margin is at least the landing tolerance (``1e-9`` of the width), so a step
        whose rows hold it on a bound is always checked, even when the curvature
        estimate is 0 (after steps that did not move); :func:`~bfr_qp.qp.memory.clear_of_bounds`.
        """
        memory = self.memory
        if memory.kappa is None or memory.last_error is None or memory.miss is None:
            return False
        coordinates = self.region_limit.last_coordinates
        assert coordinates is not None
        return clear_of_bounds(
            q,
            q_next,
            memory.kappa,
            memory.miss,
            predicted,
            memory.applied_correction,
            memory.axes,
            memory.tilt,
            coordinates.lo_next,
            coordinates.hi_next,
            LANDING_TOLERANCE,
        )

    def _landing_at(self, q_next: np.ndarray, t_next: float) -> tuple[np.ndarray, bool]:
        """:meth:`delta_at` ``(q_next, t_next)`` and whether it is inside the bounds at ``t + dt``.

        Inside to ``1e-9`` of the widths (:func:`~bfr_qp.qp.memory.lands_within`). In the
        rotation-vector chart the deviation and the test take one kernel call
        (:func:`~bfr_qp.qp.memory.landing_within_into`); a swing-twist chart (its twist
        unwrapped) goes through :meth:`delta_at`.
        """
        coordinates = self.region_limit.last_coordinates
        assert coordinates is not None
        memory = self.memory
        if self.region.rotation == "swing_twist":
            landed = self.delta_at(q_next, t_next)
            inside = lands_within(
                landed,
                memory.axes,
                memory.tilt,
                coordinates.lo_next,
                coordinates.hi_next,
                LANDING_TOLERANCE,
            )
            return landed, inside
        R, p, R_d, p_d = self._pose_at(q_next, t_next)
        landed = self._landed  # overwritten by the next check: the caller reads it at once
        inside = landing_within_into(
            R, p, R_d, p_d, landed, memory.axes, memory.tilt,
            coordinates.lo_next, coordinates.hi_next, LANDING_TOLERANCE,
        )  # fmt: skip
        if memory.tilt:  # only a tilt cone reads the noted landing (_note_landing)
            self._note_landing(q_next)
        return landed, inside

    def landing_margin(self, dq: np.ndarray) -> np.ndarray | None:
        """Estimated miss of this step's first-order prediction (see :mod:`bfr_qp.qp.memory`)."""
        return self.memory.margin(dq)

    def _solve_step(self, q: np.ndarray, t: float, dt: float) -> tuple[ControlStep, _StepState]:
        """One solve of the step's QP through the fallback chain.

        Args:
            q: Joint configuration, shape (nq,).
            t: Time on the path, s.
            dt: Step length, s (``Kp dt <= 1``).

        Returns:
            The joint velocity ``dq / dt`` (its ``info`` filled by :meth:`_checked_landing`
            from the step's last solve, :meth:`_finished_info`: keys ``status``, one of
            :data:`STATUSES`, ``fallback`` (``None`` or what was given up),
            ``tried`` (stage, outcome) pairs, ``active_constraints`` (computed when
            read: ``region``: row names such as ``"z<=hi"``; ``joint_position`` /
            ``joint_velocity``: joint names), ``solver``, ``slack`` (stage 3 only), and
            ``inside`` / ``excess`` (:func:`bfr_qp.controller.region_info`: how far the
            step's own ``q`` is outside A at ``t``, in bound widths)); and the step's
            state, for :meth:`_resolve`.

        Raises:
            InfeasibleError: Every stage of the fallback chain failed.

        """
        q = self.check_step_arguments(q, t, dt)
        nominal, dev, bounds, ff, step = self.evaluate_step(q, t, dt, self.feedforward)
        self.cache.store(self.configuration, t, nominal, dev)
        # The last step's prediction error, aimed (extrapolated) by the memory.
        correction = self.memory.observe(self.prediction_error(q, t, dev.delta))
        self._set_pieces(t, dt, correction)
        reported, dev = dev, step
        state = _StepState(q, t, dt, nominal, dev, bounds, self.region_limit.bounds_after(dt), ff)
        state.reported = reported
        # The rows' rate (ff + correction / dt); the tracked b at it is the assembler's.
        rate = ff
        if correction is not None:
            rate = np.empty(ff.size)
            corrected_rate(ff, correction, dt, rate)
        region = self.region_limit.rows_at(dev, rate, bounds, state.bounds_next, dt)
        tracked, at = None, (dev, rate)
        if self.tracking_task is not None:
            # J_A is read, never written (a view); rows_at took it for the viability cap.
            JA = self.region_limit._tracked_jacobian
            if self.acceleration_limit is None or JA is None:
                JA = dev.jacobian[self.tracking_task.row_index]
            tracked = (JA, None)
        state.problem = problem = self.assembler.assemble(
            self.configuration, dt, region, tracked, at
        )
        if self._holds_joints:  # held joints: 0 <= dq_j <= 0 (bfr_qp.joint_selection)
            problem.box.lb = np.where(self.controlled, problem.box.lb, 0.0)
            problem.box.ub = np.where(self.controlled, problem.box.ub, 0.0)
        values, coordinates = None, self.region_limit.last_coordinates
        if coordinates is not None:
            values = coordinates.value  # the rows' values: coordinate_values of delta
        state.info = self.step_info(q, dev.delta, bounds, values)
        return self._solve(state, dev, correction), state

    def _resolve(
        self,
        state: _StepState,
        guess: np.ndarray | None,
        correction: np.ndarray,
        cuts: list[mink.Constraint] | None = None,
        keep: bool = False,
    ) -> ControlStep:
        """Solve ``state``'s problem again with the rows aimed by ``correction``.

        ``guess`` is the displacement of the step being corrected: a tilt cone's row is
        the tangent where that step landed (:attr:`~bfr_qp.deviation.Deviation.step_guess`;
        without a tilt cone nothing reads it, the caller passes ``None`` and the deviation
        keeps ``None``).
        ``cuts`` collects the region rows of this step's re-solves (the new ones are
        appended); with ``keep`` the rows of the earlier ones are kept with the new ones.
        At a corner of A, a box row and the cone's tangent (which turns with the
        guess), the plain fixed-point iteration can alternate between two steps, each
        landing outside the bound the other's rows held; from the third re-solve on the
        step must satisfy the rows of all of them (docs/theory.md, section 8).

        Raises:
            InfeasibleError: Every stage of the fallback chain failed.

        """
        dev = state.deviation
        if self.region.tilt_cone is not None:  # its one reader (a tilt cone's row)
            dev = dev._replace(step_guess=guess)
        self.region_limit.set_prediction_error(correction)
        if self.tracking_task is not None:
            self.tracking_task.set_prediction_error(correction)
        rate, b = self._corrected(state, correction)
        region = own = self.region_limit.rows_at(
            dev, rate, state.bounds, state.bounds_next, state.dt
        )
        if cuts is not None:
            if keep and cuts:
                region = _stacked([own, *cuts])
            cuts.append(own)
        assert state.problem is not None
        state.problem = self.assembler.resolved(state.problem, region, b)
        return self._solve(state, dev, correction)

    def _corrected(
        self, state: _StepState, correction: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The rows' rate and the tracked rows' right-hand side, corrected by ``correction``.

        The rate is the step's feedforward with the prediction error folded in,
        ``ff + correction / dt`` (:func:`~bfr_qp.qp.tracking_task.corrected_rate`;
        ``ff`` itself without a correction); ``b`` is eq. 6's right-hand side at that
        rate (:meth:`~bfr_qp.qp.TrackingTask.displacement_at`, ``None`` without tracked
        rows). With both, one kernel call forms them.
        """
        task, ff = self.tracking_task, state.feedforward
        if correction is None:
            return ff, None if task is None else task.displacement_at(state.deviation, ff)
        if task is not None:
            return task.corrected_displacement(state.deviation, ff, correction, state.dt)
        rate = np.empty(ff.size)
        corrected_rate(ff, correction, state.dt, rate)
        return rate, None

    def _solve(
        self, state: _StepState, dev: Deviation, correction: np.ndarray | None
    ) -> ControlStep:
        """Run the fallback chain on ``state.problem``; the step and its prediction.

        The common case, stage 1 solved by DAQP directly, is checked and projected by
        one :func:`checked_step`; anything else goes through
        :meth:`~bfr_qp.qp.fallback.FallbackChain.run` and :func:`accepted_step`.
        """
        problem = state.problem
        assert problem is not None
        t, dt, q, ff = state.t, state.dt, state.q, state.feedforward
        self.memory.applied_correction = correction
        self.forget_prediction()  # the step is not taken until it is accepted
        self.last_qdot = None
        chain = self.chain
        box = problem.box
        found = chain.direct(problem)
        n = problem.c.size
        step = np.empty(4 * n + 7)  # v, dq, q + dq, v, predicted (6), |dq|^2
        if found is not None and checked_step(
            found[0],
            found[1].rows,
            found[1].vectors,
            found[2],
            chain.check_tolerance,
            box.lb,
            box.ub,
            dt,
            q,
            dev.delta,
            dev.jacobian,
            ff,
            step,
        ):
            status, tried, slack = "optimal", [("optimal", "solved")], None
        else:
            result = chain.run(problem, direct=False)
            if result.v is None:
                raise InfeasibleError(
                    f"QP step at t={t} failed at every stage: "
                    + "; ".join(f"{stage}: {outcome}" for stage, outcome in result.tried)
                )
            # The box holds exactly (solver tolerances would show as 1e-5 of a_max dt).
            accepted_step(result.v, box.lb, box.ub, dt, q, dev.delta, dev.jacobian, ff, step)
            status, tried, slack = result.status, result.tried, result.slack
        v, x = step[:n], step[n : 2 * n]
        state.solved = (status, tried, slack, x)
        if self.curvature_correction:
            self.remember_prediction(step[2 * n : 3 * n], t + dt, step[4 * n : -1])
            self.memory.record_step(x, float(step[-1]))
        self.last_qdot = v
        self._kept_qdot = step[3 * n : 4 * n]  # v's own copy, for the acceleration limit
        reported = state.reported  # the deviation at (q, t), J_delta at t (the step's)
        if reported is not None and reported is not state.deviation:
            # dev is reported with the step Jacobian (and a re-solve's guess): reported.
            same = dev.step_guess is reported.step_guess
            dev = reported if same else reported._replace(step_guess=dev.step_guess)
        return ControlStep(v, dev, state.nominal, state.bounds, {})  # info: _finished_info

    def _set_pieces(self, t: float, dt: float, correction: np.ndarray | None) -> None:
        """Set the pieces' time, step length and prediction correction."""
        if dt != self._dt_set or self.objective.dt != dt:
            self.objective.set_dt(dt)
            self.objective.gains = self.secondary_gains(dt)
            if self.tracking_task is not None:
                self.tracking_task.set_dt(dt)
            self._dt_set = dt
        self.region_limit.set_time(t)
        if self.acceleration_limit is not None:
            # The kept copy itself (a contiguous float64 array, never written).
            self.region_limit.previous_velocity = self.acceleration_limit._qdot_prev
        # The rows hold the prediction corrected by the last step's error (drift correction).
        self.region_limit.set_prediction_error(correction)
        if self.tracking_task is not None:
            self.tracking_task.set_time(t)
            self.tracking_task.set_prediction_error(correction)

    def _finished_info(self, state: _StepState) -> dict[str, Any]:
        """The ``info`` of ``state``'s last solve (active constraints computed when read).

        Built once per step, for the solve the step returns (not for each re-solve):
        ``state.solved`` holds that solve's ``status``, ``tried`` and ``slack`` (the
        fallback chain's, :class:`~bfr_qp.qp.fallback.ChainResult`) and ``x``, the
        accepted displacement; ``state.problem`` is the problem it solved.
        """
        assert state.solved is not None and state.problem is not None
        status, tried, slack, x = state.solved
        problem = state.problem
        G = h = None
        if problem.n_region:
            G, h = problem.blocks[0].G, problem.blocks[0].h
        box = problem.box
        assert state.info is not None
        info: dict[str, Any] = {
            "status": status,
            "fallback": None if len(tried) == 1 else _describe_fallback(tried),
            "tried": tried,
            "solver": self.backend.name,
            "active_constraints": ActiveConstraints(
                x,
                G,
                h,
                slack,
                _LazyRowNames(self.region_limit),
                box,
                self.joint_names,
                self.active_tolerance,
            ),
            **state.info,
        }
        if slack is not None:
            info["slack"] = slack
        if self.acceleration_limit is not None:
            clipped, names = box.clipped, self.joint_names
            info["joint_box_clipped"] = [names[j] for j in clipped.tolist()] if clipped.size else []
        return info


@dataclass(slots=True)
class _StepState:
    """What one step's solves share: the state, its kinematics and the assembled problem.

    ``info`` holds the step's ``inside``, ``excess`` and ``joints_beyond_limits``.
    """

    q: np.ndarray
    t: float
    dt: float
    nominal: NominalPose
    deviation: Deviation
    bounds: RegionBounds
    bounds_next: RegionBounds
    feedforward: np.ndarray
    problem: StepProblem | None = None
    info: dict[str, Any] | None = None
    reported: Deviation | None = None  # the deviation at (q, t), J_delta at t (the step's)
    # The last solve's (status, tried, slack, x), for QPController._finished_info.
    solved: tuple[str, list[tuple[str, str]], np.ndarray | None, np.ndarray] | None = None


class _LazyRowNames(Sequence[str]):
    """The region limit's row names of this step, built on first access."""

    __slots__ = ("_rows", "_coordinates", "_names")  # one per step: no instance dict to build

    def __init__(self, limit: RegionLimit):
        self._rows = limit.last_rows
        self._coordinates = limit.last_coordinates
        self._names: list[str] | None = None

    def _get(self) -> list[str]:
        if self._names is None:
            names = () if self._coordinates is None else self._coordinates.names
            self._names = [f"{names[k]}{'<=hi' if s > 0 else '>=lo'}" for k, s in self._rows]
        return self._names

    def __getitem__(self, k):  # noqa: ANN001, ANN204 - Sequence protocol
        names = self._get()
        if isinstance(k, int) and k >= len(names) > 0:
            return names[k % len(names)]  # a kept row of an earlier re-solve (a cut)
        return names[k]

    def __len__(self) -> int:
        return len(self._rows)


@kernel
def accepted_step(
    v: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    dt: float,
    q: np.ndarray,
    delta: np.ndarray,
    jacobian: np.ndarray,
    feedforward: np.ndarray,
    out: np.ndarray,
) -> None:
    """The solver's velocity ``v`` clipped into the box, and the step's prediction.

    Fills ``out``, shape ``(4 n + m + 1,)`` (one array the caller allocated: cheaper
    than six, or one handed back): ``[v, dq, q + dq, v, predicted, |dq|^2]`` with ``v``
    clipped into ``[lb / dt, ub / dt]`` (the box holds exactly), its displacement
    ``dq = v dt``, where it lands (a model with ``nq == nv``, as the QP's), ``v`` once
    more (the copy the acceleration limit keeps as the previous velocity, while the
    caller hands the first out), and the first-order prediction ``delta + J dq + ff dt``
    of the deviation there (docs/conventions.md, section 1). Entry by entry, the operations of
    ``np.minimum(np.maximum(v, lb / dt), ub / dt)``, ``v dt``, ``q + dq`` and
    ``delta + J dq + ff dt`` (the same numbers, without temporaries).

    """
    n, m = v.size, delta.size
    for j in range(n):
        w = np.minimum(np.maximum(v[j], lb[j] / dt), ub[j] / dt)
        out[j] = w
        out[n + j] = w * dt
        out[2 * n + j] = q[j] + w * dt
        out[3 * n + j] = w
    dq = out[n : 2 * n]
    moved = np.dot(jacobian, dq)
    for i in range(m):
        out[4 * n + i] = delta[i] + moved[i] + feedforward[i] * dt
    out[4 * n + m] = np.dot(dq, dq)


@kernel
def checked_step(
    x: np.ndarray,
    rows: np.ndarray,
    vectors: np.ndarray,
    mineq: int,
    tolerance: float,
    lb: np.ndarray,
    ub: np.ndarray,
    dt: float,
    q: np.ndarray,
    delta: np.ndarray,
    jacobian: np.ndarray,
    feedforward: np.ndarray,
    out: np.ndarray,
) -> bool:
    """:func:`accepted_step` of DAQP's stage-1 solution ``x``, if it passes the stage's check.

    The check is :func:`~bfr_qp.qp.fallback.stacked_satisfied` on the rows DAQP solved
    (``rows``, ``vectors``, ``mineq`` of :meth:`~bfr_qp.qp.fallback.FallbackChain.direct`);
    the rest are :func:`accepted_step`'s arguments. One call instead of two.

    Returns:
        Whether ``x`` passed the check (then ``out`` holds :func:`accepted_step`'s
        entries; else it is not written).

    """
    if not stacked_satisfied(x, rows, vectors, mineq, tolerance):
        return False
    accepted_step(x, lb, ub, dt, q, delta, jacobian, feedforward, out)
    return True


def _finite_floats(value: object) -> bool:
    """Whether ``value`` is a float64 array of finite numbers (a quick test, no copy).

    ``False`` also for anything else (a list, an overflowing sum): the caller then
    checks it the long way, with a clear message.
    """
    return (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and math.isfinite(sum(value.tolist()))
    )


def _checked(items: Sequence[Any], kind: type, name: str, what: str) -> tuple[Any, ...]:
    """``items`` as a tuple, each checked to be a ``kind``.

    Raises:
        InvalidParameterError: An item is not a ``kind``; names ``name[k]``.

    """
    items = tuple(items)
    for k, item in enumerate(items):
        if not isinstance(item, kind):
            raise InvalidParameterError(f"{name}[{k}] must be a {what}, got {item!r}")
    return items


def _describe_fallback(tried: list[tuple[str, str]]) -> str:
    """One line saying which stages failed and which one produced the step."""
    failed = "; ".join(f"{stage} failed ({outcome})" for stage, outcome in tried[:-1])
    return f"{failed}; used {tried[-1][0]}"


def _stacked(constraints: list[mink.Constraint]) -> mink.Constraint:
    """The rows of ``constraints`` stacked (inactive ones left out)."""
    active = [c for c in constraints if not c.inactive]
    if not active:
        return mink.Constraint()
    G = np.vstack([c.G for c in active if c.G is not None])
    h = np.concatenate([c.h for c in active if c.h is not None])
    return mink.Constraint(G=G, h=h)
