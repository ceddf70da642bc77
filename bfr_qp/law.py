"""The paper's velocity-level law (eqs. 5, 8-12) in deviation coordinates.

docs/conventions.md, section 3. With ``J = J_delta`` restricted to the task rows ``T`` (tracked and
bounded axes) and ``J_A`` to the tracked rows ``T_A``::

    qdot   = J^# (u - d_t(delta)) + (I - J^# J) qdot_n                     (eq. 5)
    u_A    = -Kp delta_A                                                   (eq. 6)
    u_xi   = -Kp dz(delta_xi) + sat(xdot_A, v_lo, v_hi)                    (eqs. 8, 10, 11)
    xdot_A = J (I - J_A^# J_A) qdot_n                                      (eq. 9)

with the dead zone ``dz`` of eq. 12. A region whose axes are all tracked reduces this
to the classic law (eqs. 5-6); :func:`classic_controller` builds exactly that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np

from ._validation import as_finite_array, as_nonnegative_float
from .compiled import kernel
from .controller import ControlStep, DeviationController
from .coordinates import (
    TILT_REST_FRACTION,
    BoundedCoordinates,
    bounded_coordinates,
    coordinate_axes,
    coordinate_bounds,
    excess_in_widths,
    tilt_index,
)
from .dead_zone import (
    check_not_nan,
    check_secondary_clip,
    clip_secondary,
    dead_zone_limits,
    dead_zone_values,
    inward_speeds,
    moving_bounds,
    moving_limits,
    saturation_limits,
)
from .deviation import Deviation
from .exceptions import DeadZoneError, InvalidParameterError, NumericalError
from .feedforward import check_feedforward
from .objectives.base import SecondaryObjective
from .paths import NominalPath
from .pseudo_inverse import leading_pinv, pinv_matrix
from .region import Region, RegionBounds
from .robots import Robot
from .scaling import secondary_interval, secondary_scale

#: A step whose damping moves its first-order landing further outside the bounds of
#: ``t + dt`` than this (in bound widths) than the undamped law would is flagged
#: ``info["damping_costs_bounds"]``.
DAMPING_COST_TOLERANCE = 1e-6


class AnalyticController(DeviationController):
    """Bounded-functional-redundancy law of the paper (eqs. 5, 8-12).

    Args:
        robot: Robot model and controlled frame.
        path: Nominal path.
        region: Region A.
        kp: Gain ``Kp`` (scalar or per axis), 1/s; ``Kp dt <= 1`` is enforced per step.
        kn: Secondary gain ``k_n`` in ``qdot_n = -k_n grad H(q)``.
        saturation: Saturation limits of eq. 10: a fraction ``a`` in ``(0, 1]`` giving
            ``v_lo = a Kp lo`` and ``v_hi = a Kp hi`` (always compatible with eq. 12), or a
            pair ``(v_lo, v_hi)`` of six-vectors (entries of non-bounded axes are ignored).
        damping: Damping ``lambda`` of the pseudo-inverses (0: Moore-Penrose).
        damping_threshold: Singular value below which the damping acts (0: always).
        limit_speed: Meet the robot's velocity limits: the secondary part of ``qdot``
            (null-space motion and the saturated term of eq. 10) is scaled down first,
            which keeps eq. 12's guarantee; only when the task part alone is too fast
            is the whole of ``qdot`` scaled (``info["task_speed_scale"] < 1``).
        feedforward: ``"step"`` (default) uses the change of ``delta`` over the step at
            fixed ``q``, ``(delta(q, t + dt) - delta(q, t)) / dt``, as the discrete
            feedforward; ``"derivative"`` uses ``d_t(delta)`` (docs/conventions.md, section 1). Both are
            the paper's ``v_d`` in continuous time; with Euler steps the derivative leaves
            a bias of ``a dt / (2 Kp)`` on a bound held by eq. 12 while the path
            accelerates (``a``: the nominal's acceleration), the step form does not.
        drift_correction: Add the previous step's prediction error divided by ``dt`` to
            the feedforward when ``(q, t)`` follow from that step
            (:meth:`~bfr_qp.controller.DeviationController.prediction_error`): cancels the
            O(dt) offset that the curvature of ``delta(q)`` leaves at a held bound.
        limit_acceleration: Keep the change of the command within the robot's
            acceleration limits, ``|qdot - qdot_prev| <= a_max dt`` per joint, by scaling
            the secondary part only (the scaling of the velocity limits, so eq. 12 keeps
            holding); the task part stays exact. ``qdot_prev`` is the last command,
            controller state (:meth:`reset`; a new controller starts at rest). Where no
            scale of the secondary part meets the limit (the task part breaks it), the
            scale that comes nearest is used and ``info["acceleration_met"]`` is
            ``False``. Off by default: the paper's law as it is (docs/physics.md,
            "Acceleration-limited secondary part"; beyond the paper).
        joints: Names of the joints to move (default: ``robot.joints``); the others
            are held still (:mod:`bfr_qp.joint_selection`).
        objective: Secondary objective ``H`` of ``qdot_n = -k_n grad H``
            (:mod:`bfr_qp.objectives`); ``None``: the joint-limit potential.
        secondary_clip: How ``xdot_A`` is brought within the saturation limits:
            ``"axis"`` (default) is eq. 11, each bounded row clipped alone;
            ``"direction"`` scales all rows by one factor so the clipped ``xdot_A``
            stays parallel to eq. 9's (docs/theory.md, "Direction-preserving
            saturation"; beyond the paper).

    Raises:
        DeadZoneError: Saturation limits that eq. 12 cannot honour.

    """

    def __init__(
        self,
        robot: Robot,
        path: NominalPath,
        region: Region,
        kp: float | np.ndarray = 10.0,
        kn: float = 5.0,
        saturation: float | tuple[Sequence[float], Sequence[float]] = 0.5,
        damping: float = 0.05,
        damping_threshold: float = 0.05,
        limit_speed: bool = True,
        feedforward: str = "step",
        drift_correction: bool = True,
        limit_acceleration: bool = False,
        joints: Sequence[str] | None = None,
        objective: SecondaryObjective | None = None,
        secondary_clip: str = "axis",
    ):
        super().__init__(robot, path, region, kp, kn, joints, objective)
        robot = self.robot
        self.secondary_clip = check_secondary_clip(secondary_clip)
        self.limit_acceleration = bool(limit_acceleration)
        if self.limit_acceleration and robot.acceleration_limits is None:
            raise InvalidParameterError(
                f"limit_acceleration=True needs acceleration limits, and robot "
                f"{robot.name!r} has none; give them with Robot.from_model(..., "
                "acceleration_limits=...) or dataclasses.replace"
            )
        self.reset()
        self.drift_correction = bool(drift_correction)
        self.feedforward = check_feedforward(feedforward)
        self.damping = as_nonnegative_float(damping, "damping")
        self.damping_threshold = as_nonnegative_float(damping_threshold, "damping_threshold")
        self.limit_speed = bool(limit_speed)
        self.saturation_fraction, self.saturation_pair = _saturation_setting(saturation)
        # Validate eq. 12 now for constant regions (time-varying ones are checked per step).
        self._constant_limits = None
        X = region.bounded
        if not region.is_time_varying and X.size:
            lo, hi = coordinate_bounds(region, region.bounds())
            self._constant_limits = self._limits(lo, hi, coordinate_axes(region))
        vmax = robot.velocity_limits
        self._inv_vmax = None if vmax is None else 1.0 / np.asarray(vmax, dtype=float)
        self._inv_vmax_list = [] if self._inv_vmax is None else self._inv_vmax.tolist()
        self._kernel_vmax = np.zeros(0) if self._inv_vmax is None else self._inv_vmax
        self._time_varying = region.is_time_varying
        # Per-step constants of the task rows [tracked axes; bounded coordinates]. A
        # tracked row is a bounded row with a dead zone and saturation limits of width 0
        # (eqs. 8, 10 then reduce to eq. 6): one formula serves every row.
        A, axes = region.tracked, coordinate_axes(region)
        rows = np.concatenate((A, axes))
        self._neg_kp_rows = -self.kp[rows]
        self._row_counts = (A.size, rows.size - A.size)  # tracked rows, bounded coordinates
        self._zero_tracked = np.zeros(A.size)
        self._task_rows: slice | np.ndarray | None = None  # the rows in delta, if they are
        if region.tilt_cone is None:
            consecutive = rows.size > 0 and np.array_equal(rows, np.arange(rows[0], rows[-1] + 1))
            self._task_rows = slice(int(rows[0]), int(rows[-1]) + 1) if consecutive else rows
        self._constant_row_limits: np.ndarray | None = None
        self._row_buffer: np.ndarray | None = None  # limits of moving bounds
        if self._constant_limits is not None:
            self._constant_row_limits = self._stack_tracked(self._constant_limits)
        elif not X.size:
            self._constant_row_limits = np.zeros((4, A.size))

    def _stack_tracked(self, limits: tuple[np.ndarray, ...]) -> np.ndarray:
        """Limits of the bounded rows with the tracked rows' zeros in front, shape (4, rows)."""
        n_A = self._zero_tracked.size
        out = np.zeros((4, n_A + limits[0].size))
        out[:, n_A:] = limits
        return out

    def _row_limits(self, coords: BoundedCoordinates, t: float, dt: float) -> np.ndarray:
        """``[v_lo; v_hi; e_lo; e_hi]`` of every task row (0 on the tracked rows).

        For moving bounds, an array kept per controller (read within a step only).
        """
        if self._constant_row_limits is not None:
            return self._constant_row_limits
        if not coords.size:
            return np.zeros((4, self._zero_tracked.size))
        limits = self._coordinate_limits(coords, t, dt)
        rows = self._row_buffer
        if rows is None or rows.shape[1] != self._zero_tracked.size + coords.size:
            rows = self._row_buffer = self._stack_tracked(limits)
        else:
            rows[:, self._zero_tracked.size :] = limits
        return rows

    def _acting_rows(self, x: np.ndarray, e_hi: np.ndarray) -> np.ndarray | None:
        """The task rows that act, or ``None`` for all of them.

        A tilt cone's row rests (is left out of ``J``) while the tilt is inside its dead
        zone and below half the cone, ``theta < min(e_hi, theta_max / 2)``: there the
        cone cannot be reached within a step, the row's direction ``u`` is arbitrary at
        zero swing and would decide the command (docs/theory.md, section 8). Beyond the
        paper.
        """
        cone = self.region.tilt_cone
        if cone is None:
            return None
        k = self.region.tracked.size + tilt_index(self.region)
        if not (x[k] < e_hi[k] and x[k] < TILT_REST_FRACTION * cone):
            return None
        acting = np.ones(x.size, dtype=bool)
        acting[k] = False
        return acting

    def _task_values(self, per_axis: np.ndarray, bounded: np.ndarray) -> np.ndarray:
        """A quantity on the task rows: tracked axes of ``per_axis``, then ``bounded``."""
        if self._task_rows is not None:  # Box coordinates are deviation axes.
            return per_axis[self._task_rows]
        return np.concatenate((per_axis[self.region.tracked], bounded))

    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Start a new run: the previous command is ``qdot`` (default: at rest).

        Also forgets the drift-correction prediction. Only ``limit_acceleration`` uses
        the previous command.

        Raises:
            InvalidParameterError: ``qdot`` of the wrong shape or not finite.
        """
        nv = self.robot.nv
        if qdot is None:
            self._qdot_prev = np.zeros(nv)
        else:
            arr = as_finite_array(qdot, "qdot")
            if arr.shape != (nv,):
                raise InvalidParameterError(f"qdot must have shape ({nv},), got {arr.shape}")
            self._qdot_prev = np.array(arr, dtype=float)
        self.forget_prediction()

    def _command(
        self, parts: np.ndarray, peak: float, dt: float, info: dict
    ) -> tuple[np.ndarray, float, float]:
        """Eq. 5's ``qdot = task + secondary`` (:func:`law_parts`), within the limits.

        ``parts`` is ``[task; secondary; qdot]`` and ``peak`` the largest ratio of
        ``qdot`` to the velocity limits: when ``qdot`` needs no scaling (the common case)
        it is the command; else :meth:`_meet_limits` scales the parts.

        Returns:
            ``(qdot, c, task_speed_scale)`` as :meth:`_meet_limits`.
        """
        qdot = parts[2]
        if not self.limit_acceleration:
            if not (self.limit_speed and self._inv_vmax is not None and peak > 1.0):
                info["speed_scale"] = info["task_speed_scale"] = 1.0
                self._qdot_prev = qdot
                return qdot, 1.0, 1.0
        return self._meet_limits(parts[0], parts[1], dt, info)

    def _meet_limits(
        self, task: np.ndarray, secondary: np.ndarray, dt: float, info: dict
    ) -> tuple[np.ndarray, float, float]:
        """``task + c secondary`` within the velocity (and acceleration) limits.

        ``c`` in ``[0, 1]`` is :func:`bfr_qp.scaling.secondary_scale` for the velocity
        limits, lowered by :meth:`_acceleration_scale` with ``limit_acceleration``; only
        when the task part alone is too fast is the whole velocity scaled
        (``task_speed_scale < 1``: eq. 12 no longer guarantees the bounds).

        Returns:
            ``(qdot, c, task_speed_scale)``.
        """
        qdot = task + secondary
        scale, task_scale = 1.0, 1.0
        vmax = self.robot.velocity_limits
        speed = self.limit_speed and vmax is not None
        peak = self._peak(qdot) if speed else 0.0
        if peak > 1.0:
            assert vmax is not None
            # Scale the secondary part first: eq. 12 still holds the bounds.
            scale = secondary_scale(task, secondary, -vmax, vmax)
        info["speed_scale"] = scale
        if self.limit_acceleration:
            scale = self._acceleration_scale(task, secondary, scale, dt, info)
        if scale != 1.0:
            qdot = task + scale * secondary
            if speed:
                peak = self._peak(qdot)
        if peak > 1.0:  # The task part alone is too fast: the bounds may be lost.
            task_scale = 1.0 / peak
            qdot = qdot * task_scale
        info["task_speed_scale"] = task_scale
        self._qdot_prev = qdot
        return qdot, scale, task_scale

    def _peak(self, qdot: np.ndarray) -> float:
        """``max_j |qdot_j| / v_max_j``."""
        return max([abs(v) * w for v, w in zip(qdot.tolist(), self._inv_vmax_list)])

    def _acceleration_scale(
        self, task: np.ndarray, secondary: np.ndarray, scale: float, dt: float, info: dict
    ) -> float:
        """Largest ``c`` in ``[0, scale]`` with ``|task + c secondary - qdot_prev| <= a_max dt``.

        Every ``c`` in ``[0, scale]`` meets the velocity limits (their feasible set is an
        interval holding 0 and ``scale``). When no ``c`` there meets the acceleration
        limits, the task part (which stays exact) breaks them whatever the secondary part
        does: then ``c`` minimises the worst ratio ``|qdot_j - qdot_prev_j| / (a_max_j
        dt)`` (on a grid of 201 values) and ``info["acceleration_met"]`` is ``False``.
        """
        assert self.robot.acceleration_limits is not None
        step = self.robot.acceleration_limits * dt
        prev = self._qdot_prev
        c_lo, c_hi = secondary_interval(task, secondary, prev - step, prev + step)
        c_lo, c_hi = max(c_lo, 0.0), min(c_hi, scale)
        met = c_lo <= c_hi
        if met:
            c = c_hi
        else:
            grid = np.linspace(0.0, scale, 201)
            ratios = np.abs(task + grid[:, None] * secondary - prev) / step
            c = float(grid[int(np.argmin(np.max(ratios, axis=1)))])
        info["acceleration_scale"] = c
        info["acceleration_met"] = met
        info["acceleration_ratio"] = float(np.max(np.abs(task + c * secondary - prev) / step))
        return c

    def _limits(
        self,
        lo: np.ndarray,
        hi: np.ndarray,
        axes: np.ndarray,
        r_lo: np.ndarray | None = None,
        r_hi: np.ndarray | None = None,
        t: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(v_lo, v_hi, e_lo, e_hi)`` of the bounded coordinates (eqs. 10 and 12).

        For bounds that close in at speeds ``r_lo``, ``r_hi`` (docs/theory.md, "Bounds
        that move") eq. 12 is applied to the bounds shifted inwards by ``r / Kp``
        (:func:`~bfr_qp.dead_zone.moving_bounds`), and a saturation fraction to them.

        Args:
            lo: Lower bounds of the bounded coordinates.
            hi: Upper bounds of the bounded coordinates.
            axes: Deviation axis whose gain and saturation each coordinate uses.
            r_lo: Inward speeds of ``lo`` (default 0).
            r_hi: Inward speeds of ``hi`` (default 0).
            t: Time of the bounds, for error messages.
        """
        kp = self.kp[axes]
        pair = None
        if self.saturation_pair is not None:
            pair = (self.saturation_pair[0][axes], self.saturation_pair[1][axes])
        if r_lo is not None and r_hi is not None and (any(r_lo.tolist()) or any(r_hi.tolist())):
            lo, hi = moving_bounds(lo, hi, r_lo, r_hi, kp, axes=axes, t=t, saturation=pair)
        if pair is None:
            assert self.saturation_fraction is not None
            v_lo, v_hi = saturation_limits(lo, hi, kp, self.saturation_fraction)
        else:
            v_lo, v_hi = pair
        e_lo, e_hi = dead_zone_limits(lo, hi, v_lo, v_hi, kp, axes=axes, t=t)
        return v_lo, v_hi, e_lo, e_hi

    def _feedforward(
        self, q: np.ndarray, t: float, dt: float, dev: Deviation, ff: np.ndarray
    ) -> np.ndarray:
        """The step feedforward ``ff`` plus the drift correction (``ff`` without one).

        ``ff``: :meth:`~bfr_qp.controller.DeviationController.evaluate_step`'s, at ``dev``.
        """
        applied = ff
        if self.drift_correction:
            error = self.prediction_error(q, t, dev.delta)
            if error is not None:
                applied = ff + error / dt
            self.forget_prediction()
        return applied

    def _coordinate_limits(
        self, coords: BoundedCoordinates, t: float, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(v_lo, v_hi, e_lo, e_hi)`` of eqs. 10-12 (moving bounds: shifted, docs/theory.md)."""
        if self._constant_limits is not None:
            return self._constant_limits
        axes = coords.axes
        kp = self.kp[axes]
        if self.saturation_pair is None:
            assert self.saturation_fraction is not None
            fraction, v_lo, v_hi = self.saturation_fraction, kp, kp  # (v_lo, v_hi unused)
        else:
            fraction = 0.0
            v_lo, v_hi = self.saturation_pair[0][axes], self.saturation_pair[1][axes]
        bounds = (
            coords.lo,
            coords.hi,
            coords.lo_rate,
            coords.hi_rate,
            coords.lo_next,
            coords.hi_next,
        )
        *limits, ok = moving_limits(*bounds, kp, fraction, v_lo, v_hi, dt)
        if not ok:  # the checks of moving_bounds and dead_zone_limits say why
            r_lo, r_hi = inward_speeds(*bounds, dt)
            self._limits(coords.lo, coords.hi, axes, r_lo, r_hi, t)
            raise AssertionError("moving_limits and the checks of _limits disagree")
        return tuple(limits)  # type: ignore[return-value]

    def _coordinates(
        self, dev: Deviation, applied: np.ndarray, bounds: RegionBounds, t: float, dt: float
    ) -> BoundedCoordinates:
        """The bounded coordinates of this step (:func:`~bfr_qp.coordinates.bounded_coordinates`)."""
        rates = bounds_next = None
        if self._time_varying:
            rates, bounds_next = self.bound_rates(t), self.bounds_after(t, dt)
        return bounded_coordinates(self.region, dev, applied, dt, bounds, bounds_next, rates)

    def _rows(
        self, dev: Deviation, applied: np.ndarray, bounds: RegionBounds, t: float, dt: float
    ) -> tuple[BoundedCoordinates | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(coordinates, J, x, rate, [v_lo; v_hi; e_lo; e_hi])`` of the task rows.

        ``J``, ``x`` and ``rate`` are the rows of ``J_delta``, ``delta`` and the applied
        feedforward of the tracked axes, then the bounded coordinates'. For a constant
        box region the coordinates are deviation axes, read straight from ``delta``:
        then ``coordinates`` is ``None`` (:meth:`_coordinates` gives them when needed).
        """
        rows, limits = self._task_rows, self._constant_row_limits
        if rows is not None and limits is not None:
            return None, dev.jacobian[rows], dev.delta[rows], applied[rows], limits
        coords = self._coordinates(dev, applied, bounds, t, dt)
        return (
            coords,
            self._task_values(dev.jacobian, coords.jacobian),
            self._task_values(dev.delta, coords.value),
            self._task_values(applied, coords.feedforward),
            self._row_limits(coords, t, dt),
        )

    def step(self, q: np.ndarray, t: float, dt: float) -> ControlStep:
        """Joint velocity of eq. 5 with the task velocity of eq. 10.

        The task rows are the tracked axes followed by the bounded coordinates of
        region A (:func:`bfr_qp.coordinates.bounded_coordinates`).

        Args:
            q: Joint configuration, shape (nq,).
            t: Time on the path, s.
            dt: Step length, s (``Kp dt <= 1``).

        Returns:
            The joint velocity with diagnostics: ``dead_zone_active`` and ``saturated``
            (per bounded coordinate), ``xdot_A`` (eq. 9, on the task rows: tracked axes,
            then bounded coordinates), ``speed_scale`` (the factor applied to the
            secondary part to meet the velocity limits) and ``task_speed_scale`` (below
            1 only when the task part alone exceeds them: then eq. 12 no longer
            guarantees the bounds), ``inside`` and ``excess`` at the step's ``q``
            (:func:`~bfr_qp.controller.region_info`), ``damping_cost`` (how much further
            outside the bounds of ``t + dt``, in bound widths, the damped step's
            first-order landing is than the landing eq. 10 asked for; 0 undamped) and
            ``damping_costs_bounds`` (``damping_cost > DAMPING_COST_TOLERANCE``).
            For bounds that move, the dead zone is that of docs/theory.md, "Bounds that
            move". With ``limit_acceleration`` also ``acceleration_scale`` (the
            secondary part's scale), ``acceleration_ratio`` (``max_j |qdot_j -
            qdot_prev_j| / (a_max_j dt)`` before any task scaling) and
            ``acceleration_met`` (``False``: the task part alone breaks the limit).

        """
        q = self.check_step_arguments(q, t, dt)
        nominal, dev, bounds, ff, step = self.evaluate_step(q, t, dt, self.feedforward)
        n_A, m = self._row_counts
        qn = self.secondary_velocity(q, dt)
        reported = dev
        applied, dev = self._feedforward(q, t, dt, dev, ff), step
        coords, J, x, rate, limits = self._rows(dev, applied, bounds, t, dt)
        acting = self._acting_rows(x, limits[3])
        if m:
            check_not_nan(x)  # the dead zone's input (eq. 8)
        resting = -1 if acting is None else int(np.flatnonzero(~acting)[0])
        parts, rows, peak, lam2 = law_parts(
            J, x, rate, limits, self._neg_kp_rows, qn, resting, n_A, self.damping,
            self.damping_threshold, self.secondary_clip == "direction", self._kernel_vmax,
        )  # fmt: skip
        info: dict = {"damping_squared": lam2}
        if m:
            xdot_A, bounded = rows[1], rows[:, n_A:]
            info["xdot_A"] = xdot_A
            info["dead_zone_active"] = bounded[0] != 0.0
            info["saturated"] = bounded[3] != bounded[1]
        qdot, scale, task_scale = self._command(parts, peak, dt, info)
        info.update(self.step_info(q, dev.delta, bounds, x[n_A:] if m else None))
        info["damping_cost"] = 0.0
        if m and lam2 > 0.0:
            u_task, u_secondary = rows[2], rows[3]
            if acting is not None:  # a resting tilt row (see _acting_rows) does not act
                u_task, u_secondary = u_task[acting], u_secondary[acting]
            asked = task_scale * (u_task[n_A:] + scale * u_secondary[n_A:])
            coords = coords or self._coordinates(dev, applied, bounds, t, dt)
            info["damping_cost"] = _damping_cost(coords, qdot, asked, dt)
        info["damping_costs_bounds"] = info["damping_cost"] > DAMPING_COST_TOLERANCE
        if not math.isfinite(sum(qdot.tolist())):  # NaN or inf anywhere
            raise NumericalError(f"the law produced a non-finite joint velocity at t={t}")
        if self.drift_correction:
            # Prediction without the correction term: the next error measures the drift.
            self.remember_step(q.copy(), t, dev, qdot, ff, dt)  # (a copy: q must not change)
        return ControlStep(qdot, reported, nominal, bounds, info)


def _saturation_setting(
    saturation: float | tuple[Sequence[float], Sequence[float]],
) -> tuple[float | None, tuple[np.ndarray, np.ndarray] | None]:
    """``(fraction, None)`` or ``(None, (v_lo, v_hi))`` from the law's ``saturation``.

    Raises:
        DeadZoneError: A fraction outside ``(0, 1]``, or not a pair of 6-vectors.
    """
    if isinstance(saturation, (int, float, np.floating)) and not isinstance(saturation, bool):
        fraction = float(saturation)
        saturation_limits(np.zeros(1), np.zeros(1), np.ones(1), fraction)  # checks it
        return fraction, None
    try:
        v_lo, v_hi = cast(tuple[Sequence[float], Sequence[float]], saturation)
    except (TypeError, ValueError) as exc:
        raise DeadZoneError(
            f"saturation must be a fraction or a (v_lo, v_hi) pair, got {saturation!r}"
        ) from exc
    v_lo_a, v_hi_a = np.asarray(v_lo, dtype=float), np.asarray(v_hi, dtype=float)
    if v_lo_a.shape != (6,) or v_hi_a.shape != (6,):
        raise DeadZoneError("saturation (v_lo, v_hi) must be two vectors of 6 entries")
    return None, (v_lo_a, v_hi_a)


def classic_controller(
    robot: Robot,
    path: NominalPath,
    region: Region,
    kp: float | np.ndarray = 10.0,
    kn: float = 5.0,
    damping: float = 0.05,
    damping_threshold: float = 0.05,
    limit_speed: bool = True,
    feedforward: str = "step",
    limit_acceleration: bool = False,
    joints: Sequence[str] | None = None,
    objective: SecondaryObjective | None = None,
) -> AnalyticController:
    """Classic law (eqs. 5-6): the bounded axes of ``region`` tracked, free axes left out.

    The same :class:`AnalyticController` code on ``region.as_tracked()``: with no bounded
    axis, eq. 10 reduces to eq. 6 and the secondary velocity acts only in the null space.
    """
    return AnalyticController(
        robot,
        path,
        region.as_tracked(),
        kp=kp,
        kn=kn,
        damping=damping,
        damping_threshold=damping_threshold,
        limit_speed=limit_speed,
        feedforward=feedforward,
        limit_acceleration=limit_acceleration,
        joints=joints,
        objective=objective,
    )


def _damping_cost(
    coords: BoundedCoordinates, qdot: np.ndarray, asked: np.ndarray, dt: float
) -> float:
    """What the damping costs, in bound widths (docs/theory.md, section 5).

    The first-order landing of ``qdot`` on the bounded coordinates against the landing
    the law asked for (eq. 10's rates ``asked``, scaled as ``qdot`` was), both measured
    against the bounds of ``t + dt``; 0 when the damped step lands no further out.
    """
    got = coords.jacobian @ qdot + coords.feedforward
    lo_n, hi_n = coords.lo_next, coords.hi_next
    cost = excess_in_widths(coords.value + got * dt, lo_n, hi_n) - excess_in_widths(
        coords.value + (asked + coords.feedforward) * dt, lo_n, hi_n
    )
    return float(max(np.max(cost), 0.0))


@kernel
def law_parts(
    J: np.ndarray,
    x: np.ndarray,
    rate: np.ndarray,
    limits: np.ndarray,
    neg_kp: np.ndarray,
    qn: np.ndarray,
    resting: int,
    n_A: int,
    damping: float,
    threshold: float,
    direction: bool,
    inv_vmax: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The numeric core of :meth:`AnalyticController.step`: eqs. 5, 6, 8-11 on the task rows.

    Args:
        J: ``J_delta`` on the task rows (``n_A`` tracked rows, then the bounded ones).
        x: ``delta`` on the task rows.
        rate: Applied feedforward on the task rows.
        limits: ``[v_lo; v_hi; e_lo; e_hi]`` on the task rows (0 on the tracked ones).
        neg_kp: ``-Kp`` of each task row.
        qn: Secondary velocity ``qdot_n``.
        resting: A task row that does not act (a resting tilt row), or -1.
        n_A: Number of tracked rows.
        damping: Damping of the pseudo-inverses.
        threshold: Their damping threshold.
        direction: Saturate ``xdot_A`` by one common scale, not per row (eq. 11)
            (:func:`~bfr_qp.dead_zone.clip_secondary`).
        inv_vmax: ``1 / v_max`` per joint (empty: no velocity limits).

    Returns:
        ``(parts, rows, peak, lambda^2)``: ``parts = [task; secondary; qdot]`` with
        ``task = J^# u_task`` and ``secondary = qdot_n + J^# (u_secondary - J qdot_n)``
        (eq. 5, on the acting rows) and ``qdot = task + secondary``; ``rows = [dz;
        xdot_A; u_task; u_secondary]`` on every task row: eqs. 8 and 12 (``x`` on the
        tracked rows), eq. 9, ``u_task = -Kp dz - rate`` (eqs. 6, 10) and the saturated
        term of eq. 10 (eq. 11; 0 on the tracked rows); ``peak = max |qdot| / v_max``.
    """
    k, m = x.size, x.size - n_A
    acting = np.arange(k) != resting
    J_act = J if resting < 0 else np.ascontiguousarray(J[acting])
    P, lam2, L_inv = pinv_matrix(J_act, damping, threshold, -1.0)
    rows = np.zeros((4, k))
    dz, xdot_A, u_task, u_secondary = rows[0], rows[1], rows[2], rows[3]
    dz[:] = dead_zone_values(x, limits[2], limits[3]) if m else x
    u_task[:] = neg_kp * dz - rate
    J_qn = J.dot(qn)
    if m:
        # Cauchy interlacing: s_min(J_A) >= s_min(J), so J_A needs no damping
        # whenever J needs none (and then shares J's factorisation).
        qn_A = qn.copy()  # (I - J_A^# J_A) qdot_n
        if n_A:
            qn_A -= leading_pinv(J_act, n_A, lam2, L_inv, damping, threshold).dot(J_qn[:n_A])
        xdot_A[:] = J.dot(qn_A)  # eq. 9
        mode = "direction" if direction else "axis"
        u_secondary[n_A:] = clip_secondary(xdot_A[n_A:], limits[0][n_A:], limits[1][n_A:], mode)
    parts = np.empty((3, qn.size))
    r = u_secondary - J_qn
    parts[0] = P.dot(u_task if resting < 0 else u_task[acting])
    parts[1] = qn + P.dot(r if resting < 0 else r[acting])
    parts[2] = parts[0] + parts[1]
    peak = np.max(np.abs(parts[2]) * inv_vmax) if inv_vmax.size else 0.0
    return parts, rows, peak, lam2
