"""Tracked rows ``T_A`` of the task as a mink task (docs/conventions.md, sections 3 and 4, eq. 6).

mink's first-order task dynamics are ``J dq = -alpha e`` with a scalar gain ``alpha``
in ``[0, 1]`` (``b = -alpha e`` in ``constraints=``, or the cost
``|cost (J dq + alpha e)|^2`` in ``tasks=``). The tracked rows of the QP must read::

    J_A dq = (-Kp delta_A - d_t(delta_A)) dt                                  (eq. 6)

i.e. the paper's ``xdot_c = v_d + Kp e`` in deviation coordinates (``e = -delta``,
``v_d = -d_t(delta)``), with feedforward of the moving nominal pose. With
``kp_ref = max(Kp_A)`` this task therefore uses::

    alpha = kp_ref dt,   e_i = (Kp_i / kp_ref) delta_i + d_t(delta_i) / kp_ref,
    J = J_delta[A]

so that ``-alpha e = (-Kp delta_A - d_t(delta_A)) dt`` exactly. ``alpha`` depends on the
step: call :meth:`TrackingTask.set_dt` whenever ``dt`` changes (``kp_ref dt <= 1`` is
what mink requires, and what the discrete law needs too, docs/conventions.md, section 3). With one
gain on all tracked axes ``e`` is ``delta_A + d_t(delta_A)/Kp`` and ``J`` is its
Jacobian (at fixed ``t``).

Here ``d_t(delta)`` stands for the discrete feedforward of
:func:`bfr_qp.feedforward.step_feedforward` (the step form by default, the same the law
uses), which holds a tracked row exactly on an accelerating path.
"""

from __future__ import annotations

import mink
import numpy as np

from .._validation import as_gain_vector, as_nonnegative_float, as_positive_float
from ..compiled import kernel
from ..deviation import Deviation, Frame
from ..exceptions import InvalidParameterError
from ..feedforward import check_feedforward
from ..paths import NominalPath
from ..region import Region
from .kinematics import DeviationCache, resolve_cache


@kernel
def tracked_rows(
    delta: np.ndarray,
    rate: np.ndarray,
    axes: np.ndarray,
    ratio: np.ndarray,
    kp_ref: float,
    scale: float,
    out: np.ndarray,
) -> None:
    """``scale * e`` with ``e_i = (Kp_i / kp_ref) delta_i + rate_i / kp_ref`` on the tracked axes.

    ``scale = 1`` gives the task error ``e`` (the module docstring), ``scale = -gain``
    the right-hand side ``b = (-Kp delta_A - d_t(delta_A)) dt`` of eq. 6's rows. Fills
    ``out``, shape (k,) (an array the caller allocated is cheaper than one handed back).
    """
    for r in range(axes.size):
        i = axes[r]
        out[r] = scale * (ratio[r] * delta[i] + rate[i] / kp_ref)


@kernel
def corrected_rate(feedforward: np.ndarray, error: np.ndarray, dt: float, out: np.ndarray) -> None:
    """``feedforward + error / dt`` into ``out``, entry by entry (the numpy expression's numbers).

    The feedforward rate of ``delta`` with a prediction error folded in
    (:meth:`TrackingTask.set_prediction_error`): the rows then aim at the corrected
    prediction.
    """
    for i in range(out.size):
        out[i] = feedforward[i] + error[i] / dt


@kernel
def corrected_tracked_rows(
    delta: np.ndarray,
    feedforward: np.ndarray,
    error: np.ndarray,
    dt: float,
    axes: np.ndarray,
    ratio: np.ndarray,
    kp_ref: float,
    scale: float,
    rate: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`corrected_rate` into ``rate``, then :func:`tracked_rows` at it into ``out``."""
    corrected_rate(feedforward, error, dt, rate)
    tracked_rows(delta, rate, axes, ratio, kp_ref, scale, out)


class TrackingTask(mink.Task):
    """Tracking of the nominal pose on the tracked axes of region A (eq. 6).

    Usable in ``tasks=`` (a cost) or in ``constraints=`` (hard tracking) of
    :func:`mink.solve_ik` / :func:`mink.build_ik`. Call :meth:`set_time` and
    :meth:`set_dt` before each solve.

    Args:
        frame: Controlled frame.
        path: Nominal path.
        region: Region A; its tracked axes are this task's rows.
        kp: Gain ``Kp`` (1/s), scalar or one per deviation axis.
        cost: Weight on the squared residual (``1/2 cost |J_A dq - b|^2`` in the
            objective); mink's per-row cost is its square root. Scalar or one per
            tracked axis.
        dt: Initial step length, s (optional; see :meth:`set_dt`).
        cache: Deviation cache shared with a :class:`~bfr_qp.qp.RegionLimit`.
        feedforward: Discrete feedforward (:func:`bfr_qp.feedforward.step_feedforward`):
            ``"step"`` (default) or ``"derivative"``.

    Raises:
        InvalidParameterError: No tracked axis, ``kp <= 0``, ``cost < 0`` or ``dt``
            with ``max(Kp_A) dt > 1``.

    """

    def __init__(
        self,
        frame: Frame,
        path: NominalPath,
        region: Region,
        kp: float | np.ndarray = 10.0,
        cost: float | np.ndarray = 1.0,
        dt: float | None = None,
        cache: DeviationCache | None = None,
        feedforward: str = "step",
    ):
        if not isinstance(region, Region):
            raise InvalidParameterError(f"region must be a Region, got {type(region)}")
        if region.tracked.size == 0:
            raise InvalidParameterError("region has no tracked axis: TrackingTask has no rows")
        self.cache = resolve_cache(cache, frame, path)
        self.frame = frame
        self.path = path
        self.region = region
        self.feedforward = check_feedforward(feedforward)
        self.axes = region.tracked
        self.k = int(self.axes.size)
        kp_all = as_gain_vector(kp, "kp")
        self.kp = kp_all[self.axes]
        self.kp_ref = float(np.max(self.kp))
        self._kp_ratio = self.kp / self.kp_ref
        self._axes_list = [int(i) for i in self.axes]
        first, last = self._axes_list[0], self._axes_list[-1]
        consecutive = self._axes_list == list(range(first, last + 1))
        #: ``axes`` as a slice when they are consecutive (a view of ``J_delta``'s rows,
        #: cheaper than the index array; the same numbers), else the index array.
        self.row_index: slice | np.ndarray = slice(first, last + 1) if consecutive else self.axes
        self._axes_int = np.array(self.axes, dtype=np.int64)  # writable: faster into numba
        super().__init__(cost=np.zeros(self.k), gain=1.0, lm_damping=0.0)
        self.set_cost(cost)
        self.t = 0.0
        self.dt: float | None = None
        self.prediction_error: np.ndarray | None = None
        if dt is not None:
            self.set_dt(dt)

    def set_cost(self, cost: float | np.ndarray) -> None:
        """Set the weight on the squared residual (scalar or one per tracked axis)."""
        arr = np.asarray(cost, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self.k, as_nonnegative_float(float(arr), "cost"))
        if arr.shape != (self.k,) or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
            raise InvalidParameterError(
                f"cost must be >= 0, scalar or {self.k} entries, got {cost!r}"
            )
        self.cost[:] = np.sqrt(arr)

    def set_prediction_error(self, error: np.ndarray | None) -> None:
        """Fold a prediction error of ``delta`` (shape (6,)) into the feedforward.

        The tracked rows then aim at the corrected prediction, as the region rows of a
        :class:`~bfr_qp.qp.RegionLimit` given the same error do (``None``: none).
        """
        self.prediction_error = None if error is None else np.asarray(error, dtype=float)

    def set_time(self, t: float) -> None:
        """Set the time of the nominal pose."""
        self.t = float(t)

    def set_dt(self, dt: float) -> None:
        """Set the step length: mink's gain becomes ``alpha = max(Kp_A) dt``.

        Raises:
            InvalidParameterError: ``dt <= 0`` or ``max(Kp_A) dt > 1``.

        """
        dt = as_positive_float(dt, "dt")
        alpha = self.kp_ref * dt
        if alpha > 1.0 + 1e-12:
            raise InvalidParameterError(
                f"kp * dt must be <= 1 (mink's task gain); got kp={self.kp_ref}, dt={dt}"
            )
        self.dt = dt
        self.gain = min(alpha, 1.0)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        """``e = (Kp_A/kp_ref) delta_A + d_t(delta_A)/kp_ref`` (see the module docstring).

        Raises:
            InvalidParameterError: :meth:`set_dt` was never called.

        """
        if self.dt is None:
            raise InvalidParameterError("TrackingTask needs set_dt(dt) before it is used")
        _, dev = self.cache.get(configuration, self.t, self.region.rotation)
        A = self._axes_int
        rate = self.cache.feedforward(
            configuration, self.t, self.dt, self.feedforward, self.region.rotation
        )
        out = np.empty(self.k)
        error = self.prediction_error
        if error is None:
            tracked_rows(dev.delta, rate, A, self._kp_ratio, self.kp_ref, 1.0, out)
            return out
        corrected = np.empty(rate.size)  # rate + error / dt (corrected_rate)
        corrected_tracked_rows(
            dev.delta, rate, error, self.dt, A, self._kp_ratio, self.kp_ref, 1.0, corrected, out
        )
        return out

    def displacement_at(self, deviation: Deviation, rate: np.ndarray) -> np.ndarray:
        """:meth:`target_displacement` from a computed deviation and feedforward ``rate``.

        ``rate`` is the feedforward with the prediction error folded in (``ff + e / dt``,
        as :meth:`compute_error` forms it); the same :func:`tracked_rows` as
        ``-gain * compute_error``.
        """
        out = np.empty(self.k)
        tracked_rows(
            deviation.delta, rate, self._axes_int, self._kp_ratio, self.kp_ref, -self.gain, out
        )
        return out

    def corrected_displacement(
        self, deviation: Deviation, feedforward: np.ndarray, error: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The corrected rate and :meth:`displacement_at` it, in one kernel call.

        The rate is ``feedforward + error / dt`` (:func:`corrected_rate`, the rate
        :meth:`compute_error` forms with the prediction error ``error``), new arrays both.

        Returns:
            ``(rate, b)``: the rate (shape (6,)) and the tracked rows' right-hand side.

        """
        rate, out = np.empty(feedforward.size), np.empty(self.k)
        corrected_tracked_rows(
            deviation.delta,
            feedforward,
            error,
            dt,
            self._axes_int,
            self._kp_ratio,
            self.kp_ref,
            -self.gain,
            rate,
            out,
        )
        return rate, out

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        """``J_A = J_delta[A]``, the rate of the tracked deviation (docs/conventions.md, section 1).

        After :meth:`set_dt`, ``J_delta`` at ``(q, t + dt)``: the Jacobian the step
        form's prediction pairs with (:func:`bfr_qp.feedforward.step_linearisation`).
        """
        chart = self.region.rotation
        if self.dt is None:
            _, dev = self.cache.get(configuration, self.t, chart)
        else:  # the Jacobian of the step's prediction (bfr_qp.feedforward.step_linearisation)
            dev = self.cache.step_deviation(configuration, self.t, self.dt, self.feedforward, chart)
        return dev.jacobian[self.axes]

    def target_displacement(self, configuration: mink.Configuration) -> np.ndarray:
        """Right-hand side ``b = (-Kp delta_A - d_t(delta_A)) dt`` of the tracked rows."""
        return -self.gain * self.compute_error(configuration)

    def rows(
        self, deviation: Deviation, dt: float, feedforward: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(J_A, b)`` of the tracked rows ``J_A dq = b`` from a computed deviation (eq. 6).

        Same numbers as ``(compute_jacobian, -gain * compute_error)`` at ``dt``; used by
        :class:`~bfr_qp.qp.QPController`, which evaluates the deviation itself.

        Args:
            deviation: Deviation at the current ``(q, t)``.
            dt: Step length, s.
            feedforward: Rate of ``delta`` due to the nominal's motion over the step
                (:func:`bfr_qp.feedforward.step_feedforward`); ``None``: ``d_t(delta)``.
        """
        A = self.axes
        rate = deviation.time_derivative if feedforward is None else feedforward
        b = -(self.kp * deviation.delta[A] + rate[A]) * dt
        return deviation.jacobian[A], b
