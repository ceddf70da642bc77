"""Region A as linear inequalities of mink's differential IK (docs/conventions.md, sections 2 and 4).

For each bounded axis ``i`` (the paper's xi directions, eq. 4) the next deviation, to
first order over a step ``dt``, is ``delta_i + J_i dq + d_t(delta_i) dt`` (docs/conventions.md,
section 1). :class:`RegionLimit` keeps it in ``[lo_i, hi_i]`` evaluated where the step
lands, at ``t + dt`` (bounds that move along the path or in time, docs/qp.md)::

    J_i dq <=  g (hi_i(t + dt) - delta_i) - d_t(delta_i) dt
   -J_i dq <=  g (delta_i - lo_i(t + dt)) + d_t(delta_i) dt

with the gain ``g`` in ``(0, 1]`` acting on the distance to the bound (``g = 1``: the
linearised deviation may reach the bound in one step; ``g < 1``: it approaches the bound
geometrically, like mink's ``ConfigurationLimit``). These rows play the role of the
law's dead zone and saturation (eqs. 8, 10-12): they stop the motion at the bound.

Recovery rule: when the frame is outside the region (``delta_i > hi_i``, e.g. at the
start or after a relaxed step) the distance is negative and the row asks for a return
of a fraction ``r = min(g, recovery_rate dt)`` of the excess per step: an exponential
return with rate ``recovery_rate`` (1/s) instead of a jump back in one step, which could
be impossible with velocity limits. An excess below ``recovery_band`` times the bound
width (the ``O(dt^2)`` curvature leftovers) is still removed in one step. The excess is
the one at ``t`` (signed distance ``d_now`` to the bound at ``t``); a bound that moves
over the step is followed in full (``d - d_now``, with ``d`` the signed distance to the
bound at ``t + dt``), so the row bound is ``max(d, min(r d_now, -band) + d - d_now)``
when ``d_now < 0`` and ``d`` when only the bound at ``t + dt`` has passed the frame
(for constant bounds: ``max(d, min(r d, -band))``). With ``recovery_rate=None``
(default), the row is ``g d`` on both sides, as in mink's ``ConfigurationLimit`` (use
``g = 1`` with bounds that move, or a ``g d`` row lags a bound closing in).

Viability (docs/theory.md, "Acceleration limits and viability"; beyond the paper): given
joint ``acceleration_limits``, each row is also capped so that the coordinate can still
stop before its bound with the deceleration the joint limits grant it
(:func:`bfr_qp.viability.region_deceleration`, a fraction ``braking_share`` of it) and
:func:`bfr_qp.viability.region_viable_rows` gives the cap. The rows keep their ``G``;
only ``h`` becomes ``min(h, cap)``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import mink
import mujoco
import numpy as np

from .._validation import as_finite_array, as_nonnegative_float, as_positive_float
from ..compiled import kernel
from ..coordinates import (
    BoundedCoordinates,
    bounded_coordinates,
    coordinate_axes,
    coordinate_bounds,
    coordinate_values,
)
from ..deviation import Deviation, Frame, deviation_from_pose
from ..exceptions import InvalidParameterError
from ..feedforward import check_feedforward
from ..paths import NominalPath
from ..region import Region, RegionBounds
from ..viability import (
    _approach_decelerations,
    _approaching_decelerations,
    _checked_viable_rows,
    _tracked,
    _viable_rows,
)
from .kinematics import DeviationCache, resolve_cache
from .memory import PredictionMemory, lands_inside


def check_gain(value: float, name: str) -> float:
    """Return ``value`` as a float in ``(0, 1]``.

    Raises:
        InvalidParameterError: ``value`` is not a number in ``(0, 1]``; names ``name``.

    """
    try:
        g = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number in (0, 1], got {value!r}") from exc
    if not (0.0 < g <= 1.0):
        raise InvalidParameterError(f"{name} must be in (0, 1], got {value!r}")
    return g


def _row_list(idx: np.ndarray, sign: np.ndarray) -> list[tuple[int, int]]:
    return [(int(i), int(sg)) for i, sg in zip(idx, sign, strict=True)]


def _constraint(G: np.ndarray, h: np.ndarray) -> mink.Constraint:
    """``mink.Constraint(G, h)``, built by ``tuple.__new__`` (the same tuple, faster)."""
    return _NEW_TUPLE(mink.Constraint, (G, h))


_NEW_TUPLE = tuple.__new__
_EMPTY = np.empty
_FLOAT = np.dtype(float)
_SIX = (6,)


class _RowLayout(NamedTuple):
    """Which rows the bounded coordinates give: ``hi`` rows first, then ``lo`` rows."""

    k: np.ndarray  # coordinate of each row
    sign: np.ndarray  # +1 for a hi row, -1 for a lo row
    rate: np.ndarray  # recovery rate of each row, shape (r,) (shape (0,): recovery off)
    pairs: list[tuple[int, int]]  # (k, side) of each row, as Python ints
    parts_shape: tuple[int, int]  # (4, r): the shape of region_rows' and region_constraint's rows


@kernel
def region_rows(
    value: np.ndarray,
    feedforward: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    jacobian: np.ndarray,
    k: np.ndarray,
    sign: np.ndarray,
    gain: float,
    dt: float,
    G: np.ndarray,
    rows: np.ndarray,
) -> float:
    """The rows ``G dq <= h`` of the bounded coordinates, before recovery and viability.

    Row ``r`` bounds coordinate ``i = k_r`` on side ``s = sign_r`` (``+1``: ``hi``,
    ``-1``: ``lo``, bounds at ``t + dt``): with the signed distance
    ``d = s (bound - xi_i)`` and the feedforward shift ``s ff_i dt`` the row is
    ``s J_i dq <= g d - s ff_i dt`` (the module docstring; eq. 4's bounds).

    Args:
        value: ``xi``, shape (m,).
        feedforward: Feedforward rate of ``xi`` over the step, shape (m,).
        lo: Lower bounds at ``t + dt``, shape (m,).
        hi: Upper bounds at ``t + dt``, shape (m,).
        jacobian: ``d xi / dq``, shape (m, nv).
        k: Coordinate of each row, shape (r,), integers.
        sign: Side of each row, ``+1.0`` or ``-1.0``, shape (r,).
        gain: Gain ``g`` in ``(0, 1]``.
        dt: Step length, s.
        G: Filled with ``s J_k``, shape (r, nv).
        rows: Filled with the distances ``d``, the gained distances ``g d``, the shifts
            ``s ff dt`` and the right-hand sides ``g d - s ff dt``, shape (4, r).

    Returns:
        The smallest ``d`` (``inf`` without rows; negative: the frame is beyond a bound,
        the recovery rule applies).

    """
    d_min = np.inf
    for row in range(k.size):
        i = k[row]
        s = sign[row]
        d = s * ((hi[i] if s > 0.0 else lo[i]) - value[i])
        shift = s * feedforward[i] * dt
        rows[0, row] = d
        rows[1, row] = gain * d
        rows[2, row] = shift
        rows[3, row] = gain * d - shift
        d_min = min(d_min, d)
        for j in range(G.shape[1]):
            G[row, j] = s * jacobian[i, j]
    return d_min


@kernel
def _recovered(
    rows: np.ndarray,
    value: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    lo_next: np.ndarray,
    hi_next: np.ndarray,
    k: np.ndarray,
    sign: np.ndarray,
    rate: np.ndarray,
    gain: float,
    band: float,
    dt: float,
) -> np.ndarray:
    """The rows' ``h`` (before the feedforward shift) with the recovery rule (a kernel).

    ``rows`` as :func:`region_rows` fills it. A row whose distance ``d`` (to the bound
    at ``t + dt``) is negative gets ``max(d, min(r d_now, -b) + d - d_now)`` (``d_now < 0``,
    the distance to the bound at ``t``) or ``max(d, d - d_now)``, with
    ``r = min(g, rate dt)`` and the band ``b``: ``band`` times the bound width at
    ``t + dt`` (a one-sided coordinate: its finite bound's magnitude); the others keep
    ``g d`` (the module docstring). ``min``/``max`` are Python's (first argument on ties).
    """
    out = rows[1].copy()
    for row in range(k.size):
        di = rows[0, row]
        if di < 0.0:
            i = k[row]
            s = sign[row]
            # Recovery is measured from the bound at t (the excess the frame has now);
            # the bound's own motion over the step, d - d_now, is followed in full.
            width = hi_next[i] - lo_next[i]
            scale = width if math.isfinite(width) else abs(hi_next[i] if s > 0.0 else lo_next[i])
            b = band * scale
            d_now = s * ((hi[i] if s > 0.0 else lo[i]) - value[i])
            step = rate[row] * dt
            r = step if step < gain else gain
            back = 0.0
            if d_now < 0.0:
                back = -b if -b < r * d_now else r * d_now
            back = back + (di - d_now)
            out[row] = back if back > di else di
    return out


@kernel
def _capped_rows(
    h: np.ndarray, shift: np.ndarray, caps: np.ndarray, k: np.ndarray, sign: np.ndarray
) -> np.ndarray:
    """``min(h, cap) - shift`` per row and where the cap is below ``h`` (a kernel).

    Row ``r`` caps coordinate ``i = k_r``: ``cap = up_i`` for a hi row, ``-down_i`` for a
    lo row (``caps = [down; up]`` of :func:`~bfr_qp.viability.region_viable_rows`).
    ``h if h <= cap else cap`` is numpy's ``minimum(h, cap)``, a NaN cap included.

    Returns:
        Shape (2, r): the capped right-hand sides less ``shift``, and 1.0 where the row
        brakes (``cap < h``), else 0.0.

    """
    out = np.empty((2, k.size))
    for row in range(k.size):
        i = k[row]
        c = caps[1, i] if sign[row] > 0.0 else -caps[0, i]
        hr = h[row]
        out[0, row] = (hr if hr <= c else c) - shift[row]
        out[1, row] = 1.0 if c < hr else 0.0
    return out


@kernel
def region_constraint(
    value: np.ndarray,
    feedforward: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    lo_next: np.ndarray,
    hi_next: np.ndarray,
    lo_rate: np.ndarray,
    hi_rate: np.ndarray,
    J: np.ndarray,
    k: np.ndarray,
    sign: np.ndarray,
    rate: np.ndarray,
    gain: float,
    band: float,
    dt: float,
    JA: np.ndarray,
    a: np.ndarray,
    share: float,
    velocity: np.ndarray,
    G: np.ndarray,
    out: np.ndarray,
) -> bool:
    """:meth:`RegionLimit.constraint`'s rows in one call, filled into ``G`` and ``out`` (a kernel).

    :func:`region_rows`, the recovery rule (:func:`_recovered`, when ``rate`` has an
    entry per row and a distance is negative) and the viability cap of the acceleration
    limits ``a``: the deceleration of each coordinate holding those that approach a
    bound (:func:`bfr_qp.viability.region_deceleration`, by its Gram factorisation),
    the caps of :func:`bfr_qp.viability.region_viable_rows` and :func:`_capped_rows` of
    them. The arguments are those of the pieces (the bounded
    coordinates' arrays, the row layout, ``JA`` the tracked rows, shape (k, nv),
    ``velocity`` the previous joint velocity).

    ``G`` (shape (r, nv)) gets the rows, ``out`` (shape (4, r)) the right-hand sides,
    1.0 where the cap brakes a row (else 0.0), and ``h`` before the cap and the shift
    ``s ff dt``. Returns false when the factorisation is not safe or a deceleration or
    distance is bad: ``out[0:2]`` are then not filled and the caller caps ``out[2]``
    the long way (fallback or error).
    """
    rows = np.empty((4, k.size))
    d_min = region_rows(value, feedforward, lo_next, hi_next, J, k, sign, gain, dt, G, rows)
    h = rows[1]
    if rate.size and d_min < 0.0:
        h = _recovered(rows, value, lo, hi, lo_next, hi_next, k, sign, rate, gain, band, dt)
    out[2] = h
    out[3] = rows[2]
    alpha, ok = _approaching_decelerations(J, JA, a, share, velocity, feedforward, lo, hi)
    if not ok:
        return False
    caps, ok = _viable_rows(value, lo, hi, lo_next, hi_next, lo_rate, hi_rate, alpha, dt)
    if not ok:
        return False
    out[0:2] = _capped_rows(h, rows[2], caps, k, sign)
    return True


class RegionLimit(mink.Limit):
    """Bounds of region A on the bounded deviation axes, as a ``mink.Limit``.

    Works in plain :func:`mink.solve_ik` next to any other task or limit: call
    :meth:`set_time` before each solve and, to hold A as tightly as
    :class:`~bfr_qp.qp.QPController` does, :meth:`set_last_integration` after applying
    each step (its memory of the last prediction, docs/qp.md)::

        limit.set_time(t)
        velocity = mink.solve_ik(configuration, tasks, dt, "daqp", limits=[..., limit])
        configuration.integrate_inplace(velocity, dt)
        limit.set_last_integration(velocity, dt)

    Tracked and free axes give no rows, nor do infinite bounds; with no row left
    :meth:`compute_qp_inequalities` returns an inactive ``mink.Constraint()``.

    Args:
        frame: Controlled frame.
        path: Nominal path.
        region: Region A.
        gain: Fraction in ``(0, 1]`` of the distance to a bound that one step may use.
        recovery_rate: Return rate (1/s, scalar or one per axis) used when the frame is
            outside the region; ``None`` uses ``gain`` (see the module docstring).
        cache: Deviation cache shared with a :class:`~bfr_qp.qp.TrackingTask` so the
            kinematics are evaluated once per step (a private one if ``None``).
        recovery_band: With ``recovery_rate``, an excess up to this fraction of the
            bound width is still returned in one step (numerical and curvature excess).
        feedforward: Discrete feedforward used by :meth:`compute_qp_inequalities`
            (:func:`bfr_qp.feedforward.step_feedforward`): ``"step"`` or ``"derivative"``.
        acceleration_limits: Joint acceleration limits, shape (nv,) (``inf``: none), to
            make the rows viable; ``None`` (default): no viability cap.
        braking_share: Fraction in ``(0, 1]`` of a coordinate's available deceleration
            the viability cap counts on (the rest is left to the tracked rows, the
            nominal's motion and the change of the Jacobian).

    Attributes:
        last_rows: ``(coordinate index, side)`` of each row of the last constraint,
            side ``+1`` for ``hi`` and ``-1`` for ``lo``.
        last_coordinates: The bounded coordinates used for the last constraint.
        last_braking: For each row of the last constraint, whether the viability cap was
            tighter than the position row (empty without acceleration limits).
        memory: The :class:`~bfr_qp.qp.memory.PredictionMemory` kept by
            :meth:`set_last_integration`.
        prediction_error: The prediction error folded into the rows (as given to
            :meth:`set_prediction_error`; not used when the memory gives a guess).

    Raises:
        InvalidParameterError: ``gain`` outside ``(0, 1]``, a negative or non-finite
            ``recovery_rate``, or arguments of the wrong type.

    """

    def __init__(
        self,
        frame: Frame,
        path: NominalPath,
        region: Region,
        gain: float = 1.0,
        recovery_rate: float | np.ndarray | None = None,
        cache: DeviationCache | None = None,
        recovery_band: float = 1e-3,
        feedforward: str = "step",
        acceleration_limits: np.ndarray | None = None,
        braking_share: float = 0.5,
    ):
        if not isinstance(region, Region):
            raise InvalidParameterError(f"region must be a Region, got {type(region)}")
        self.cache = resolve_cache(cache, frame, path)
        self.recovery_band = as_nonnegative_float(recovery_band, "recovery_band")
        self.frame = frame
        self.path = path
        self.region = region
        self.feedforward = check_feedforward(feedforward)
        self.gain = check_gain(gain, "gain")
        if recovery_rate is None:
            self.recovery_rate: np.ndarray | None = None
        else:
            rate = as_finite_array(recovery_rate, "recovery_rate")
            rate = np.broadcast_to(rate, (6,)).astype(float) if rate.ndim == 0 else rate
            if rate.shape != (6,) or np.any(rate <= 0.0):
                raise InvalidParameterError(
                    f"recovery_rate must be > 0, scalar or 6 entries, got {recovery_rate!r}"
                )
            self.recovery_rate = rate
        self.acceleration_limits: np.ndarray | None = None
        if acceleration_limits is not None:
            acc = np.asarray(acceleration_limits, dtype=float)
            if acc.ndim != 1 or np.any(np.isnan(acc)) or np.any(acc <= 0.0):
                raise InvalidParameterError(
                    f"acceleration_limits must be a vector of limits > 0, got {acceleration_limits!r}"
                )
            self.acceleration_limits = np.array(acc)  # its own writable copy (faster into numba)
        share = float(braking_share)
        if not (0.0 < share <= 1.0):
            raise InvalidParameterError(f"braking_share must be in (0, 1], got {braking_share!r}")
        self.braking_share = share
        self._braking: np.ndarray | None = None  # out of the last capped constraint
        self.previous_velocity: np.ndarray | None = None
        self._tracked_jacobian: np.ndarray | None = None
        tracked = region.tracked
        consecutive = tracked.size > 0 and bool(np.all(np.diff(tracked) == 1))
        # The tracked rows of J_delta: a view where the axes are consecutive (rows_at).
        self._tracked_rows: slice | np.ndarray = (
            slice(int(tracked[0]), int(tracked[-1]) + 1) if consecutive else tracked
        )
        self.t = 0.0
        self.prediction_error: np.ndarray | None = None
        self.memory = PredictionMemory()
        self._probe: mink.Configuration | None = None
        self.last_rows: list[tuple[int, int]] = []
        self.last_coordinates: BoundedCoordinates | None = None
        # Which rows there are (constant region: once; else per pattern of finite bounds).
        self._rows: _RowLayout | None = None
        # (names and pattern of finite bounds, rows, whether that pattern is all finite)
        self._layout_memo: tuple[tuple, _RowLayout, bool] | None = None
        if not region.is_time_varying:
            lo, hi = coordinate_bounds(region, region.bounds())
            self._rows = self._make_rows(lo, hi, coordinate_axes(region))

    def _make_rows(self, lo: np.ndarray, hi: np.ndarray, axes: np.ndarray) -> _RowLayout:
        """The rows of the bounded coordinates with bounds ``lo``, ``hi`` (finite ones only).

        ``hi`` rows first, then ``lo`` rows; each row's coordinate, side and recovery rate.
        """
        m = np.arange(lo.size)
        up, down = m[np.isfinite(hi)], m[np.isfinite(lo)]
        k = np.concatenate((up, down)).astype(int)
        sign = np.concatenate((np.ones(up.size), -np.ones(down.size)))
        rate = np.zeros(0) if self.recovery_rate is None else self.recovery_rate[axes[k]]
        rate = np.ascontiguousarray(rate, dtype=float)
        return _RowLayout(k, sign, rate, _row_list(k, sign), (4, k.size))

    def _layout(self, coordinates: BoundedCoordinates) -> _RowLayout:
        """The rows of the coordinates' bounds at ``t + dt`` (their pattern of finite bounds)."""
        if self._rows is not None:
            return self._rows
        lo, hi = coordinates.lo_next.tolist(), coordinates.hi_next.tolist()
        memo = self._layout_memo
        # Every bound finite (a finite sum; an overflow only takes the long way), as in
        # the memo: the same rows. Else the pattern of finite bounds is compared.
        if memo is not None and memo[2] and math.isfinite(sum(lo) + sum(hi)):
            if memo[0][0] == coordinates.names:
                return memo[1]
        key = (coordinates.names, tuple(map(math.isfinite, lo)), tuple(map(math.isfinite, hi)))
        if memo is None or memo[0] != key:
            rows = self._make_rows(coordinates.lo_next, coordinates.hi_next, coordinates.axes)
            memo = self._layout_memo = (key, rows, all(key[1]) and all(key[2]))
        return memo[1]

    def set_last_integration(self, velocity: np.ndarray, dt: float) -> None:
        """Tell the limit which velocity was applied, for ``dt``, after the last solve.

        The limit records that step. The next :meth:`compute_qp_inequalities` that
        starts where the step landed (``q`` reached by integrating ``velocity`` over
        ``dt``, time ``t + dt``, same ``dt``) takes the same displacement as its guess
        and linearises the bounded coordinates where the guess lands
        (:meth:`coordinates_at_guess`): the second-order correction
        :class:`~bfr_qp.qp.QPController` gets from its own memory and landing check,
        held by the limit alone. A configuration or time that does not follow from the
        recorded step (a jump, a new run) uses the plain first-order rows;
        :meth:`reset_memory` forgets the step.

        Args:
            velocity: The joint velocity applied, shape (nv,).
            dt: How long it was applied, s.

        Raises:
            InvalidParameterError: No solve since the last call, a velocity of the
                wrong shape, or ``dt <= 0``.

        """
        self.memory.integrate(velocity, as_positive_float(dt, "dt"))

    def check_landing(self, velocity: np.ndarray, dt: float) -> bool:
        """Whether the step ``velocity`` of the last solve lands inside A; if not, re-aim.

        Evaluates the deviation where the step lands, ``(q + velocity dt, t + dt)``, by
        forward kinematics and compares it with the bounds at ``t + dt`` (to ``1e-9``
        of the width, :data:`~bfr_qp.qp.memory.LANDING_TOLERANCE`). If it lands
        outside, the next :meth:`compute_qp_inequalities` from the same state is
        corrected by this step's own prediction error: solve again (the landing check
        of :class:`~bfr_qp.qp.QPController`, a few times at most)::

            velocity = mink.solve_ik(configuration, tasks, dt, solver, limits=limits)
            for _ in range(4):
                if limit.check_landing(velocity, dt):
                    break
                velocity = mink.solve_ik(configuration, tasks, dt, solver, limits=limits)

        Args:
            velocity: The velocity the last solve returned, shape (nv,).
            dt: The step length of that solve, s.

        Returns:
            ``True`` when the step lands inside A (nothing to do).

        Raises:
            InvalidParameterError: No solve yet, or a velocity of the wrong shape.

        """
        coordinates = self.last_coordinates
        step = self.memory.step_from_state(velocity, as_positive_float(dt, "dt"))
        if coordinates is None or coordinates.size == 0:
            return True
        landed = self._landed_delta(step.q_next, step.t_next)
        value = coordinate_values(self.region, landed)
        if lands_inside(value, coordinates.lo_next, coordinates.hi_next):
            return True
        self.memory.retry_with(step)
        return False

    def reset_memory(self) -> None:
        """Forget the recorded step and the curvature estimate."""
        self.memory.reset()
        self.prediction_error = None

    def set_prediction_error(self, error: np.ndarray | None) -> None:
        """Add an estimate of the second-order (curvature) part of the next deviation.

        The rows constrain the first-order prediction ``delta + J dq + d_t(delta) dt``;
        its error is ``O(dq^2)``. A caller that keeps its own memory of the last step's
        prediction (``QPController`` does) passes the error here; it is added to the
        prediction of the next step and kept until replaced (``None``: no correction).
        Once :meth:`set_last_integration` is used, the limit's memory sets it instead.
        """
        if error is not None and not (
            type(error) is np.ndarray
            and error.dtype is _FLOAT
            and error.shape == _SIX
            and math.isfinite(sum(error.tolist()))  # the usual case, checked cheaply
        ):
            error = np.asarray(error, dtype=float)
            if error.shape != _SIX or not all(map(math.isfinite, error.tolist())):
                # A NaN here would turn every region row into NaN: no bound held.
                raise InvalidParameterError(
                    f"prediction error must be 6 finite numbers, got {error.tolist()}"
                )
        self.prediction_error = error

    def set_time(self, t: float) -> None:
        """Set the time at which the nominal pose and the bounds are evaluated."""
        self.t = float(t)

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        """Rows ``G dq <= h`` keeping the bounded axes in region A (docs/conventions.md, section 4).

        Args:
            configuration: mink configuration (forward kinematics up to date).
            dt: Step length, s (multiplies the feedforward rate).

        Returns:
            ``mink.Constraint(G, h)`` in displacement units, or ``mink.Constraint()``.

        Raises:
            InvalidParameterError: ``dt`` is not a finite number > 0.

        """
        if not (isinstance(dt, float) and 0.0 < dt < math.inf):
            dt = as_positive_float(dt, "dt")
        chart = self.region.rotation
        nominal, _ = self.cache.get(configuration, self.t, chart)
        dev = self.cache.step_deviation(configuration, self.t, dt, self.feedforward, chart)
        self._tracked_jacobian = dev.jacobian[self.region.tracked]
        bounds = self.region.bounds(self.t, nominal.s)
        bounds_next = self.bounds_after(dt)
        self.memory.note_state(configuration.model, configuration.q, self.t)
        guess = self.memory.guess(configuration.q, self.t, dt)
        if guess is not None:
            return self.constraint_at_guess(configuration, guess, dt, bounds, bounds_next)
        rate = self.cache.feedforward(configuration, self.t, dt, self.feedforward, chart)
        if self.prediction_error is not None:
            rate = rate + self.prediction_error / dt
        return self.rows_at(dev, rate, bounds, bounds_next, dt)

    def rows_at(
        self,
        deviation: Deviation,
        rate: np.ndarray,
        bounds: RegionBounds,
        bounds_next: RegionBounds,
        dt: float,
    ) -> mink.Constraint:
        """The rows of :meth:`compute_qp_inequalities` from an evaluated deviation.

        What :meth:`compute_qp_inequalities` does once it has the deviation (without the
        memory's guess): :class:`~bfr_qp.qp.QPController` evaluates the kinematics
        itself and calls this, once per solve of a step.

        Args:
            deviation: Deviation at the current ``(q, t)`` (its ``step_guess`` aims a
                tilt cone's row).
            rate: Feedforward rate of ``delta`` over the step, with any prediction-error
                correction folded in (``error / dt``).
            bounds: Region bounds at ``t``.
            bounds_next: Region bounds at ``t + dt`` (:meth:`bounds_after`).
            dt: Step length, s.

        Returns:
            ``mink.Constraint(G, h)`` in displacement units, or ``mink.Constraint()``.

        """
        if self.acceleration_limits is not None:  # what the viability cap needs
            # (a view of J_A, read, never written: QPController's tracked rows take it too)
            self._tracked_jacobian = deviation.jacobian[self._tracked_rows]
        coordinates = bounded_coordinates(self.region, deviation, rate, dt, bounds, bounds_next)
        return self.constraint(coordinates, dt)

    def constraint_at_guess(
        self,
        configuration: mink.Configuration,
        guess: np.ndarray,
        dt: float,
        bounds: RegionBounds,
        bounds_next: RegionBounds,
    ) -> mink.Constraint:
        """Rows corrected by the prediction error of the guessed step ``guess``.

        With ``xi(q + guess, t + dt)`` evaluated by forward kinematics, the next value
        of the coordinates is ``xi(q + guess, t + dt) + J (dq - guess)`` up to the
        change of the curvature error between ``guess`` and ``dq``: the rows take the
        value ``xi(q + guess, t + dt) - J guess`` at ``dq = 0``, the Jacobian ``J`` at
        ``q`` and no feedforward (the nominal's motion is inside the landed value).

        When the guess crosses a row (the step must change by at least that row's
        overshoot ``Delta``, measured in joint space), the change of the curvature error
        is bounded as ``2 kappa Delta (Delta + 2 |guess|)``, with ``kappa`` the
        coordinate's curvature along the guess (its prediction error over
        ``|guess|^2``); every row keeps that margin from its bound on this step.
        """
        chart = self.region.rotation
        here = self.cache.step_deviation(configuration, self.t, dt, self.feedforward, chart)
        self._tracked_jacobian = here.jacobian[self.region.tracked]
        ff = self.cache.feedforward(configuration, self.t, dt, self.feedforward, chart)
        landed = self._delta_at_guess(configuration, guess, dt)
        coordinates = bounded_coordinates(self.region, here, np.zeros(6), dt, bounds, bounds_next)
        landed_values = coordinate_values(self.region, landed)
        value = landed_values - coordinates.jacobian @ guess
        constraint = self.constraint(replace(coordinates, value=value), dt)
        if constraint.inactive:
            return constraint
        assert constraint.G is not None and constraint.h is not None
        overshoot = (constraint.G @ guess - constraint.h) / np.maximum(
            np.linalg.norm(constraint.G, axis=1), 1e-12
        )
        change = float(np.max(overshoot, initial=0.0))
        if change <= 0.0:
            return constraint
        error = landed_values - coordinate_values(
            self.region, here.delta + here.jacobian @ guess + ff * dt
        )
        g2 = max(float(guess @ guess), 1e-300)
        kappa = np.abs(error) / g2
        margin = 2.0 * kappa * change * (change + 2.0 * math.sqrt(g2))
        k = np.array([row[0] for row in self.last_rows], dtype=int)
        return mink.Constraint(G=constraint.G, h=constraint.h - margin[k])

    def _delta_at_guess(
        self, configuration: mink.Configuration, guess: np.ndarray, dt: float
    ) -> np.ndarray:
        """Deviation at ``(q + guess, t + dt)``."""
        q_guess = configuration.q.copy()
        mujoco.mj_integratePos(configuration.model, q_guess, guess, 1.0)
        return self._landed_delta(q_guess, self.t + dt)

    def _landed_delta(self, q: np.ndarray, t: float) -> np.ndarray:
        """Deviation at ``(q, t)`` by forward kinematics on a second state.

        In the swing-twist chart the twist is unwrapped against the last deviation the
        cache computed (the step's own).
        """
        if self._probe is None:
            self._probe = mink.Configuration(self.frame.model)
        self._probe.update(q)
        nominal = self.path.sample(min(t, self.path.duration))
        chart = self.region.rotation
        reference = None
        last = self.cache.last_deviation
        if chart == "swing_twist" and last is not None:
            reference = float(last.delta[5])
        return deviation_from_pose(*self.frame.pose(self._probe.data), nominal, chart, reference)

    def bounds_after(self, dt: float) -> RegionBounds:
        """Bounds at ``t + dt`` (path parameter ``s(t + dt)``, held at the path's end)."""
        if not self.region.is_time_varying:
            return self.region.bounds()
        s_next, _ = self.path.parameter(min(self.t + dt, self.path.duration))
        return self.region.bounds(self.t + dt, s_next)

    def constraint(
        self,
        coordinates: BoundedCoordinates,
        dt: float,
        tracked_jacobian: np.ndarray | None = None,
    ) -> mink.Constraint:
        """The rows of :meth:`compute_qp_inequalities` from computed bounded coordinates.

        Args:
            coordinates: Bounded coordinates at the current ``(q, t)``
                (:func:`bfr_qp.coordinates.bounded_coordinates`); their feedforward
                includes any prediction-error correction. The rows hold the bounds at
                ``t + dt`` (``lo_next``, ``hi_next``).
            dt: Step length, s.
            tracked_jacobian: Jacobian of the tracked rows, shape (k, nv); used by the
                viability cap (the deceleration that leaves the tracked rates alone);
                default: the one of the last :meth:`compute_qp_inequalities`.

        Returns:
            ``mink.Constraint(G, h)`` in displacement units, or ``mink.Constraint()``.

        """
        self.last_coordinates = coordinates
        rows = self._layout(coordinates)
        self.last_rows = rows.pairs
        if not rows.pairs:
            return mink.Constraint()
        c = coordinates
        J = c.jacobian
        nv = J.shape[1]
        G = _EMPTY((len(rows.pairs), nv))
        a = self.acceleration_limits
        if a is None:  # no viability cap: the rows and the recovery rule alone
            parts = _EMPTY(rows.parts_shape)
            k, sign, gain = rows.k, rows.sign, self.gain
            d_min = region_rows(
                c.value, c.feedforward, c.lo_next, c.hi_next, J, k, sign, gain, float(dt), G, parts
            )
            if not (rows.rate.size and d_min < 0.0):
                return _constraint(G, parts[3])
            args = (c.value, c.lo, c.hi, c.lo_next, c.hi_next, k, sign, rows.rate)
            h = _recovered(parts, *args, gain, self.recovery_band, float(dt))
            return _constraint(G, h - parts[2])
        if tracked_jacobian is None:
            tracked_jacobian = self._tracked_jacobian
        JA = _tracked(tracked_jacobian, nv)
        velocity = self.previous_velocity
        if velocity is None:
            velocity = np.zeros(nv)
        out = _EMPTY(rows.parts_shape)
        if not region_constraint(
            c.value,
            c.feedforward,
            c.lo,
            c.hi,
            c.lo_next,
            c.hi_next,
            c.lo_rate,
            c.hi_rate,
            J,
            rows.k,
            rows.sign,
            rows.rate,
            self.gain,
            self.recovery_band,
            float(dt),
            JA,
            a,
            self.braking_share,
            velocity,
            G,
            out,
        ):
            alpha = self._deceleration(coordinates, tracked_jacobian)
            caps = _checked_viable_rows(coordinates, alpha, dt)
            out[0:2] = _capped_rows(out[2], out[3], caps, rows.k, rows.sign)
        self._braking = out  # row 1: where the cap brakes (last_braking reads it)
        return _constraint(G, out[0])

    @property
    def last_braking(self) -> np.ndarray:
        """For each row of the last constraint, whether the viability cap was tighter.

        Empty without acceleration limits (the class docstring).
        """
        if self._braking is None:
            return np.zeros(0, dtype=bool)
        return self._braking[1] > 0.0

    def _deceleration(
        self, coordinates: BoundedCoordinates, tracked_jacobian: np.ndarray | None
    ) -> np.ndarray:
        """:func:`~bfr_qp.viability.region_deceleration` of the coordinates, one kernel call.

        The coordinates held while another brakes are those moving towards one of their
        finite bounds at the rate ``feedforward + J qdot_prev`` (``feedforward`` without
        a previous velocity).
        """
        assert self.acceleration_limits is not None
        velocity = self.previous_velocity
        if velocity is None:
            velocity = np.zeros(coordinates.jacobian.shape[1])
        return _approach_decelerations(
            coordinates, velocity, self.acceleration_limits, tracked_jacobian, self.braking_share
        )

    def set_previous_velocity(self, qdot: np.ndarray | None) -> None:
        """The joint velocity of the last step (``None``: unknown, treated as rest).

        With acceleration limits, the coordinates moving towards a bound at that velocity
        keep their rates while another one brakes (a corner of the region,
        :func:`bfr_qp.viability.region_deceleration` with ``hold_others``).
        """
        self.previous_velocity = None if qdot is None else np.ascontiguousarray(qdot, dtype=float)

    def row_names(self) -> list[str]:
        """Readable names (``"z<=hi"``, ``"rx>=lo"``) of the rows of the last constraint."""
        names = () if self.last_coordinates is None else self.last_coordinates.names
        return [f"{names[k]}{'<=hi' if side > 0 else '>=lo'}" for k, side in self.last_rows]
