"""Memory of the first-order prediction between steps (docs/qp.md).

The region rows hold the first-order prediction ``delta + J dq + ff dt`` of where a step
lands; its error is the curvature of ``delta(q, t)``, ``O(|dq|^2)``. A
:class:`CurvatureEstimate` keeps what the last steps showed of that error, so that a
step can tell whether its prediction comes near enough to a bound to be checked by
forward kinematics (the landing check of :class:`~bfr_qp.qp.QPController`).

A :class:`PredictionMemory` is what a :class:`~bfr_qp.qp.RegionLimit` used on its own
in a plain ``mink.solve_ik`` loop keeps: the user tells the limit which velocity was
applied (``set_last_integration``, as for pink's limits that keep state) and the next
solve linearises the region at the point that displacement would reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..compiled import kernel
from ..coordinates import coordinate_axes, coordinate_rows
from ..deviation import rotation_vector_pose_deviation_into
from ..exceptions import InvalidParameterError
from ..region import Region

KAPPA_DECAY = 0.9
"""Per-step decay of the remembered curvature coefficient."""

LANDING_TOLERANCE = 1e-9
"""Excess (in bound widths) a checked landing may leave to the next step."""

CORRECTION_ORDERS = (0, 1, 2)
"""Orders of the aimed correction :class:`CurvatureEstimate` accepts."""


def lands_inside(value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether coordinates ``value`` are within ``[lo, hi]`` to :data:`LANDING_TOLERANCE` widths.

    A one-sided coordinate (infinite width) uses an absolute tolerance of the same size.
    """
    return within_bounds(value, lo, hi)


def within_bounds(
    value: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: np.ndarray | None = None
) -> bool:
    """Whether every ``value`` is at least ``margin`` inside ``[lo, hi]``.

    The margin of a coordinate is never below :data:`LANDING_TOLERANCE` widths (absolute
    for a one-sided coordinate); without ``margin`` the coordinates may be up to that
    tolerance *outside* (:func:`lands_inside`). See :func:`coordinates_within`.
    """
    return coordinates_within(
        _floats(value),
        _floats(lo),
        _floats(hi),
        None if margin is None else _floats(margin),
        LANDING_TOLERANCE,
    )


def _floats(values: np.ndarray | list[float]) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=float)


@kernel
def coordinates_within(
    value: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    margin: np.ndarray | None,
    tolerance: float,
) -> bool:
    """Whether each ``value`` is ``max(margin, tolerance width)`` inside ``[lo, hi]``.

    The width of a one-sided coordinate counts as 1 (an absolute tolerance); without
    ``margin`` each value may instead be up to ``tolerance`` widths *outside*.
    """
    for k in range(value.size):
        width = hi[k] - lo[k]
        tol = tolerance * (width if math.isfinite(width) else 1.0)
        if margin is None:
            tol = -tol
        else:
            tol = max(margin[k], tol)
        if not (value[k] <= hi[k] - tol and value[k] >= lo[k] + tol):
            return False
    return True


@kernel
def observed_curvature(
    error: np.ndarray,
    axes: np.ndarray,
    tilt: bool,
    last_dq_sq: float,
    kappa: np.ndarray | None,
    decay: float,
    out: np.ndarray,
) -> None:
    """``[miss, kappa]`` of :meth:`CurvatureEstimate.observe`, filled into ``out``, shape (2, m).

    ``miss`` bounds the error of each bounded coordinate: the coordinates of ``|error|``
    (:func:`~bfr_qp.coordinates.coordinate_rows`; exact for a box axis, and the
    coordinates are 1-Lipschitz in ``delta``). The new coefficient is
    ``miss / |dq_prev|^2``, at least ``decay`` times the last one (``kappa``, if any;
    not a view of ``out``). A caller's array, not one handed back (numba boxes a
    returned array for about 1 us).
    """
    out[0] = coordinate_rows(np.abs(error).reshape(1, error.size), axes, tilt)[0]
    out[1] = out[0] / max(last_dq_sq, 1e-300)
    if kappa is not None:
        out[1] = np.maximum(out[1], decay * kappa)


@kernel
def aimed_curvature(
    error: np.ndarray,
    history: np.ndarray,
    count: int,
    axes: np.ndarray,
    tilt: bool,
    last_dq_sq: float,
    kappa: np.ndarray | None,
    decay: float,
    out: np.ndarray,
    aim: np.ndarray,
) -> None:
    """:func:`observed_curvature` with the aim of an extrapolated correction, by one call.

    ``history`` (shape (p, 6), ``p >= 1``) holds the errors of the steps before, newest
    first, the first ``count`` rows valid (``count <= p``). ``aim`` (6,) gets the
    extrapolation of order ``count`` of ``error`` and those rows (docs/theory.md,
    "Aiming the correction"): ``error``, ``2 error - h_0``, ``3 error - 3 h_0 + h_1``,
    the coefficients ``(-1)^j C(count + 1, j + 1)``. ``out`` gets
    :func:`observed_curvature`'s ``[miss, kappa]`` of ``error``, then ``miss`` the
    coordinates of ``|aim|``: the next step's error ``e`` is at most ``kappa |dq|^2``,
    so the aim misses it by at most ``kappa |dq|^2 + |aim|``. Then ``history`` is
    shifted by one row and ``error`` put in front.
    """
    observed_curvature(error, axes, tilt, last_dq_sq, kappa, decay, out)
    if count == 0:  # the aim is error itself: miss is out[0] already
        aim[:] = error
    else:
        coefficient = float(count + 1)  # C(count + 1, j + 1), j = 0
        aim[:] = coefficient * error
        sign = 1.0
        for j in range(1, count + 1):
            coefficient = coefficient * (count + 1 - j) / (j + 1)
            sign = -sign
            aim[:] = aim + sign * coefficient * history[j - 1]
        out[0] = coordinate_rows(np.abs(aim).reshape(1, aim.size), axes, tilt)[0]
    for r in range(history.shape[0] - 1, 0, -1):
        history[r] = history[r - 1]
    history[0] = error


@kernel
def landing_margins(dq: np.ndarray, kappa: np.ndarray, miss: np.ndarray) -> np.ndarray:
    """``2 (kappa |dq|^2 + miss)``: twice the estimated miss of a step ``dq``'s prediction."""
    return 2.0 * (kappa * np.dot(dq, dq) + miss)


@kernel
def clear_of_bounds(
    q: np.ndarray,
    q_next: np.ndarray,
    kappa: np.ndarray,
    miss: np.ndarray,
    predicted: np.ndarray,
    correction: np.ndarray | None,
    axes: np.ndarray,
    tilt: bool,
    lo: np.ndarray,
    hi: np.ndarray,
    tolerance: float,
) -> bool:
    """Whether the deviation a step's rows held stays :func:`landing_margins` inside every bound.

    The step is ``dq = q_next - q``; its rows held ``predicted + correction`` (shape
    (6,); ``predicted`` alone without a correction), whose coordinates
    (:func:`~bfr_qp.coordinates.coordinate_rows`) are compared with ``[lo, hi]`` by
    :func:`coordinates_within`.
    """
    margin = landing_margins(q_next - q, kappa, miss)
    held = predicted if correction is None else predicted + correction
    values = coordinate_rows(held.reshape(1, held.size), axes, tilt)[0]
    return coordinates_within(values, lo, hi, margin, tolerance)


@kernel
def lands_within(
    landed: np.ndarray,
    axes: np.ndarray,
    tilt: bool,
    lo: np.ndarray,
    hi: np.ndarray,
    tolerance: float,
) -> bool:
    """Whether the coordinates of the deviation ``landed`` are within ``tolerance`` of ``[lo, hi]``."""
    values = coordinate_rows(landed.reshape(1, landed.size), axes, tilt)[0]
    return coordinates_within(values, lo, hi, None, tolerance)


@kernel
def landing_within_into(
    R: np.ndarray,
    p: np.ndarray,
    R_d: np.ndarray,
    p_d: np.ndarray,
    out: np.ndarray,
    axes: np.ndarray,
    tilt: bool,
    lo: np.ndarray,
    hi: np.ndarray,
    tolerance: float,
) -> bool:
    """The landed deviation into ``out`` and :func:`lands_within` of it, by one kernel call.

    ``out`` (6,) gets :func:`~bfr_qp.deviation.rotation_vector_pose_deviation_into` of the
    landed pose ``(R, p)`` against the nominal ``(R_d, p_d)`` (the rotation-vector chart,
    docs/conventions.md, section 1); returns whether its bounded coordinates are within
    ``tolerance`` of ``[lo, hi]``.
    """
    rotation_vector_pose_deviation_into(R, p, R_d, p_d, out)
    return lands_within(out, axes, tilt, lo, hi, tolerance)


class CurvatureEstimate:
    """Last prediction error, the curvature coefficient it implies and the step's aim.

    The coefficient is ``kappa = |e| / |dq_prev|^2`` per bounded coordinate, kept as a
    slowly decaying maximum. Call :meth:`observe` with the prediction error seen at the
    start of a step (``None`` after a jump or on a new run): it returns the correction
    the step's rows aim with (the *aim*, docs/theory.md, "Aiming the correction"); call
    :meth:`record_step` with the displacement the step applied.

    Args:
        region: Region A (its bounded coordinates).
        order: Order of the aim (:data:`CORRECTION_ORDERS`): ``0`` (default), the last
            error ``e_1`` itself (the correction of docs/theory.md, "Discrete time:
            step feedforward and drift correction"); ``1``, its first-order
            extrapolation ``2 e_1 - e_2``; ``2``, ``3 e_1 - 3 e_2 + e_3`` (beyond the
            paper), from the errors of the last steps that follow each other.

    Attributes:
        last_error: The last observed prediction error of ``delta``, or ``None``.
        kappa: Curvature coefficient per bounded coordinate, or ``None``.
        miss: What the aim may miss of the next error beyond ``kappa |dq|^2``, per
            bounded coordinate (the coordinates of ``|aim|``), or ``None``.
        applied_correction: The correction fed into the current step's rows.

    Raises:
        InvalidParameterError: ``order`` is not one of :data:`CORRECTION_ORDERS`.

    """

    def __init__(self, region: Region, order: int = 0):
        if (
            isinstance(order, bool)
            or not isinstance(order, int | np.integer)
            or order not in CORRECTION_ORDERS
        ):
            raise InvalidParameterError(
                f"correction_order must be one of {CORRECTION_ORDERS}, got {order!r}"
            )
        self.region = region
        self.order = int(order)
        self.axes = np.array(coordinate_axes(region))  # writable: faster into numba
        self.tilt = region.tilt_cone is not None
        self.last_error: np.ndarray | None = None
        self.kappa: np.ndarray | None = None
        self.applied_correction: np.ndarray | None = None
        self._last_dq_sq = 0.0
        self.miss: np.ndarray | None = None
        self._shape = (2, self.axes.size)  # of observed_curvature's rows
        self._history = np.zeros((self.order, 6))  # the errors before the last, newest first
        self._count = 0  # how many of them follow each other up to the last

    def observe(self, error: np.ndarray | None) -> np.ndarray | None:
        """Record the prediction error of the last step; the correction to aim with.

        ``None`` (no estimate, no correction) for ``error=None``, which also forgets the
        errors before. The aim is ``error`` itself with ``order=0``, else the
        extrapolation of the errors of the last steps that follow each other, of the
        order they allow (:func:`aimed_curvature`; a new array).
        """
        self.last_error = error
        if error is None:
            self.kappa = self.miss = None
            self._count = 0
            return None
        observed = np.empty(self._shape)  # a new one: readers may hold the last miss, kappa
        if not self.order:
            observed_curvature(
                error, self.axes, self.tilt, self._last_dq_sq, self.kappa, KAPPA_DECAY, observed
            )
            self.miss, self.kappa = observed[0], observed[1]
            return error
        count = self._count
        aim = error if count == 0 else np.empty(6)
        aimed_curvature(
            error,
            self._history,
            count,
            self.axes,
            self.tilt,
            self._last_dq_sq,
            self.kappa,
            KAPPA_DECAY,
            observed,
            aim,
        )
        if count < self.order:
            self._count = count + 1
        self.miss, self.kappa = observed[0], observed[1]
        return aim

    def record_step(self, dq: np.ndarray, dq_sq: float | None = None) -> None:
        """Record the displacement of the step just solved (``dq_sq``: ``|dq|^2`` if known)."""
        self._last_dq_sq = float(dq.dot(dq)) if dq_sq is None else dq_sq

    def margin(self, dq: np.ndarray) -> np.ndarray | None:
        """Estimated miss of a step ``dq``'s prediction on the bounded coordinates.

        After the correction by the last error ``e`` the miss is at most
        ``kappa |dq|^2 + |e|`` (``+ |e - e_prev|`` when the aim extrapolates,
        :attr:`miss`); the margin is twice that (:func:`landing_margins`).
        ``None`` without an estimate (first step of a run, after a jump): the landing is
        then always checked.
        """
        if self.kappa is None or self.last_error is None or self.miss is None:
            return None
        return landing_margins(dq, self.kappa, self.miss)


@dataclass
class StepRecord:
    """The step a limit was told was applied: where it started, its displacement."""

    q: np.ndarray
    t: float
    dq: np.ndarray
    q_next: np.ndarray
    t_next: float


class PredictionMemory:
    """A limit's memory of the last applied step, kept between solves (docs/qp.md).

    The pattern of pink's limits that keep state (the last integrated velocity of an
    acceleration limit): the limit notes the state it built its rows at
    (:meth:`note_state`), the user tells it which velocity was applied
    (:meth:`integrate`, through ``RegionLimit.set_last_integration``), and the next
    solve, if it starts where that step landed, takes the same displacement as its
    guess of the new step (:meth:`guess`). A state that does not follow from the
    recorded step (a jump, a new run) gives no guess.
    """

    def __init__(self) -> None:
        self._state: tuple[mujoco.MjModel, np.ndarray, float] | None = None
        self._record: StepRecord | None = None
        self._retry: StepRecord | None = None

    @property
    def record(self) -> StepRecord | None:
        """The recorded step, or ``None``."""
        return self._record

    def reset(self) -> None:
        """Forget the noted state and the recorded step (a new run)."""
        self._state = self._record = self._retry = None

    def note_state(self, model: mujoco.MjModel, q: np.ndarray, t: float) -> None:
        """Keep the state ``(q, t)`` the current solve's rows were built at."""
        self._state = (model, q.copy(), float(t))

    def integrate(self, velocity: np.ndarray, dt: float) -> None:
        """Record that ``velocity`` was applied for ``dt`` from the noted state.

        Raises:
            InvalidParameterError: See :meth:`step_from_state`.

        """
        self._record = self.step_from_state(velocity, dt)
        self._state = self._retry = None

    def step_from_state(self, velocity: np.ndarray, dt: float) -> StepRecord:
        """The step ``velocity * dt`` from the noted state.

        Raises:
            InvalidParameterError: No state was noted (no ``compute_qp_inequalities``
                since the last record), or ``velocity`` is not ``nv`` finite numbers.

        """
        if self._state is None:
            raise InvalidParameterError(
                "the limit has built no rows since the last recorded step: "
                "call compute_qp_inequalities (solve) first"
            )
        model, q, t = self._state
        v = np.asarray(velocity, dtype=float)
        if v.shape != (model.nv,) or not np.all(np.isfinite(v)):
            raise InvalidParameterError(
                f"velocity must be {model.nv} finite numbers, got shape {v.shape}"
            )
        q_next = q.copy()
        mujoco.mj_integratePos(model, q_next, v, dt)
        return StepRecord(q, t, v * dt, q_next, t + dt)

    def retry_with(self, step: StepRecord) -> None:
        """Use ``step`` as the guess of the next solve from the same state."""
        self._retry = step

    def guess(self, q: np.ndarray, t: float, dt: float) -> np.ndarray | None:
        """The guess of the step from ``(q, t)``.

        A step being retried from this very state (:meth:`retry_with`), else the last
        recorded displacement if ``(q, t)`` is where it landed and ``dt`` is unchanged.
        """
        retry = self._retry
        if retry is not None:
            same = abs(t - retry.t) <= 1e-12 and abs((retry.t_next - retry.t) - dt) <= 1e-12
            if same and np.array_equal(q, retry.q):
                return retry.dq
            self._retry = None
        rec = self._record
        if rec is None or abs(t - rec.t_next) > 1e-9 or abs((rec.t_next - rec.t) - dt) > 1e-12:
            return None
        if not np.abs(q - rec.q_next).max() <= 1e-12:
            return None
        return rec.dq
