"""The bounded coordinates of region A at one instant: the paper's xi (eq. 4).

Both methods constrain the same scalar coordinates: the law applies eqs. 8-12 to them
and the QP turns them into :class:`~bfr_qp.qp.RegionLimit` rows. Each coordinate ``xi_k``
comes with its value, its Jacobian row ``d xi_k / dq``, the rate at which the nominal's
motion changes it over the step (the discrete feedforward, docs/conventions.md,
section 3) and its bounds at ``t`` and at ``t + dt``. :func:`bounded_coordinates` is the
one place that builds them from a :class:`~bfr_qp.deviation.Deviation`, so every method
sees the same rows.

For a box-bounded deviation axis ``i`` the coordinate is ``delta_i`` itself. Every
coordinate names the deviation axis whose gain ``Kp`` and saturation limits it uses
(``axes``).

A tilt cone (``Region(..., rotation="swing_twist", tilt_cone=theta_max)``,
docs/conventions.md, section 9) replaces the two box coordinates ``rx``, ``ry`` by one,
the tilt ``theta = hypot(rx, ry)`` with bounds ``[-inf, theta_max]`` (``theta >= 0``
always, so no lower row), at the place of ``rx`` in the order, using ``rx``'s gain and
saturation. Its feedforward is the change of the tilt over the step,
``(theta(delta + rate dt) - theta(delta)) / dt``, and its Jacobian row the gradient of
the tilt at that predicted swing ``s' = s + rate dt``: ``u^T J_swing`` with
``u = s' / |s'|``, so that ``theta + feedforward dt + row dq`` is the first-order
expansion of ``theta(delta + rate dt + J dq)`` in ``dq``. When the deviation carries a
guess of the step (:attr:`~bfr_qp.deviation.Deviation.step_guess`), ``u`` is instead
the direction of the swing where that step lands, and the feedforward
``(u . s' - theta) / dt``. Every such row is a tangent of a convex function: an outer
approximation of the cone, exact on the ray of ``u`` and missing
``|b_perp|^2 / (2 theta)`` for a swing motion ``b_perp`` across it (docs/theory.md,
section 8). Where the swing is exactly 0 the direction is undefined and ``u = x`` is
used: any unit vector is a subgradient of the tilt there, so the row is the same kind
of outer approximation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .compiled import kernel
from .deviation import Deviation
from .exceptions import InvalidRegionError
from .region import AXIS_NAMES, BoundRates, Region, RegionBounds


@dataclass(frozen=True)
class BoundedCoordinates:
    """The bounded coordinates of region A at ``(q, t)``, ``m`` of them.

    Attributes:
        names: Name of each coordinate (``"z"``, ``"rx"``, ...).
        axes: Deviation axis (0..5) whose gain and saturation each coordinate uses.
        value: ``xi(q, t)``, shape (m,).
        jacobian: ``d xi / dq``, shape (m, nv).
        feedforward: Rate of ``xi`` over the step at fixed ``q`` (the nominal's motion,
            plus any prediction-error correction the caller folded in), shape (m,).
        lo: Lower bounds at ``t`` (``-inf`` for a one-sided coordinate), shape (m,).
        hi: Upper bounds at ``t`` (``inf`` for a one-sided coordinate), shape (m,).
        lo_next: Lower bounds at ``t + dt``, where the step lands, shape (m,).
        hi_next: Upper bounds at ``t + dt``, shape (m,).
        lo_rate: ``d lo / dt`` along the path at ``t`` (0 for constant bounds and on an
            infinite side), shape (m,); see :meth:`bfr_qp.region.Region.bound_rates`.
        hi_rate: ``d hi / dt`` along the path at ``t``, shape (m,).

    For a box region ``value``, ``jacobian`` and ``feedforward`` are the deviation's and
    the rate's own rows (views where the bounded axes are consecutive, not copies): the
    coordinates are read, never written, by the methods.

    """

    names: tuple[str, ...]
    axes: np.ndarray
    value: np.ndarray
    jacobian: np.ndarray
    feedforward: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lo_next: np.ndarray
    hi_next: np.ndarray
    lo_rate: np.ndarray
    hi_rate: np.ndarray

    @property
    def size(self) -> int:
        """Number of bounded coordinates ``m``."""
        return int(self.value.size)


class _Layout:
    """What :func:`bounded_coordinates` needs of a region that does not change per step.

    Caches the selector of the bounded axes (a slice where they are consecutive, cheaper
    than an index array) and the last few bounds seen with their per-coordinate ``lo``,
    ``hi`` and widths, so that a constant region's are computed once. The cached arrays
    are read-only: every step shares them.
    """

    def __init__(self, region: Region):
        X = region.bounded
        consecutive = X.size > 0 and bool(np.all(np.diff(X) == 1))
        self.rows: slice | np.ndarray = slice(int(X[0]), int(X[-1]) + 1) if consecutive else X
        cone = region.tilt_cone
        # The coordinates' deviation axes and names; a tilt cone's at rx's place (k),
        # without ry.
        self.axes = X if cone is None else np.array(X[X != 4])  # writable: faster into numba
        self.k = int(np.searchsorted(X, 3))
        self.guess_from = math.inf if cone is None else GUESS_FRACTION * cone
        self.names = tuple("tilt" if cone and i == 3 else AXIS_NAMES[i] for i in self.axes)
        self.zero = _read_only(np.zeros(self.axes.size))
        self._shape: tuple[int, int] = (self.axes.size, 0)  # of the tilt's Jacobian rows
        # The fields of the last coordinates that do not depend on the deviation, and
        # the (bounds, bounds_next, rates) they are for.
        self._fields: dict[str, object] = {}
        self._fields_of: tuple[object, object, object] = (None, None, None)
        # (bounds, (lo, hi, width)) of the last few bounds: a step of bounds that move
        # reads those of t and of t + dt.
        self._recent: list[tuple[RegionBounds, tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
        self._empty: BoundedCoordinates | None = None

    def empty(self, nv: int) -> BoundedCoordinates:
        """The (shared, read-only) coordinates of a region without bounded axes."""
        if self._empty is None or self._empty.jacobian.shape[1] != nv:
            z = self.zero
            self._empty = BoundedCoordinates(
                (), z, z, _read_only(np.zeros((0, nv))), z, z, z, z, z, z, z
            )
        return self._empty

    def shape(self, nv: int) -> tuple[int, int]:
        """``(m, nv)``: the shape of the coordinates' Jacobian (kept: one tuple a call less)."""
        shape = self._shape
        if shape[1] != nv:
            shape = self._shape = (self.axes.size, nv)
        return shape

    def fields(
        self,
        region: Region,
        bounds: RegionBounds,
        bounds_next: RegionBounds | None,
        rates: BoundRates | None,
    ) -> dict[str, object]:
        """The fields of :class:`BoundedCoordinates` but ``value``, ``jacobian``, ``feedforward``.

        Names, axes, the bounds at ``t`` and ``t + dt`` (read-only, :meth:`bounds`) and
        their rates (read-only, or the shared zeros without ``rates``); kept for the
        last ``(bounds, bounds_next, rates)`` (the same objects: a constant region's
        every step, moving bounds on a stretch where they do not change).
        """
        of = self._fields_of
        if of[0] is bounds and of[1] is bounds_next and of[2] is rates:
            return self._fields
        lo, hi, _ = self.bounds(region, bounds)
        if bounds_next is None or bounds_next is bounds:
            lo_next, hi_next = lo, hi
        else:
            lo_next, hi_next, _ = self.bounds(region, bounds_next)
        if rates is None:
            lo_rate = hi_rate = self.zero
        else:
            lo_rate, hi_rate = rates.lo_rate[self.axes], rates.hi_rate[self.axes]
            if region.tilt_cone is not None:  # the cone's bound is constant
                lo_rate[self.k] = hi_rate[self.k] = 0.0
            lo_rate.setflags(write=False)
            hi_rate.setflags(write=False)
        fields: dict[str, object] = {
            "names": self.names,
            "axes": self.axes,
            "lo": lo,
            "hi": hi,
            "lo_next": lo_next,
            "hi_next": hi_next,
            "lo_rate": lo_rate,
            "hi_rate": hi_rate,
        }
        self._fields_of, self._fields = (bounds, bounds_next, rates), fields
        return fields

    def select(self, values: np.ndarray) -> np.ndarray:
        """The bounded axes' entries (rows) of ``values``, as a new array."""
        rows = self.rows
        return values[rows].copy() if isinstance(rows, slice) else values[rows]

    def bounds(
        self, region: Region, bounds: RegionBounds
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lo, hi, width)`` of ``region``'s bounded coordinates for ``bounds`` (read-only)."""
        for seen, cached in self._recent:
            if seen is bounds:
                return cached
        if region.tilt_cone is None:  # one kernel call: the rows lo, hi, width
            rows = np.empty((3, region.bounded.size))
            box_bound_rows(bounds.lo, bounds.hi, region.bounded, rows)
            rows.setflags(write=False)
            cached = (rows[0], rows[1], rows[2])  # read-only views
        else:
            lo, hi = _coordinate_bounds(region, bounds)
            cached = (_read_only(lo), _read_only(hi), _read_only(_widths(lo, hi)))
        if len(self._recent) == _RECENT:
            del self._recent[0]
        self._recent.append((bounds, cached))
        return cached


_RECENT = 3  # bounds whose coordinate bounds a _Layout keeps


_FLOAT = np.dtype(np.float64)


def _layout(region: Region) -> _Layout:
    layout = region._coordinates_cache
    if layout is None:
        layout = region._coordinates_cache = _Layout(region)
    return layout


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def bounded_coordinates(
    region: Region,
    deviation: Deviation,
    rate: np.ndarray,
    dt: float,
    bounds: RegionBounds,
    bounds_next: RegionBounds | None = None,
    rates: BoundRates | None = None,
) -> BoundedCoordinates:
    """The bounded coordinates of ``region`` at the deviation ``deviation``.

    Args:
        region: Region A.
        deviation: Deviation, Jacobian and pose at ``(q, t)``.
        rate: Rate of ``delta`` over the step at fixed ``q``, shape (6,): the discrete
            feedforward of :func:`bfr_qp.feedforward.step_feedforward`, plus any
            prediction-error correction divided by ``dt``.
        dt: Step length, s.
        bounds: Region bounds at ``t``.
        bounds_next: Region bounds at ``t + dt`` (default: ``bounds``).
        rates: Bounds and their rates at ``t`` (:meth:`~bfr_qp.region.Region.bound_rates`;
            default: rates 0).

    Returns:
        The :class:`BoundedCoordinates` (empty arrays when the region has none).

    """
    X = region.bounded
    layout = region._coordinates_cache
    if layout is None:
        layout = _layout(region)
    if not X.size:
        return layout.empty(deviation.jacobian.shape[1])
    fields = layout.fields(region, bounds, bounds_next, rates)
    if region.tilt_cone is not None:
        return _tilt_coordinates(layout, fields, deviation, rate, dt)
    rows = layout.rows  # views of the deviation's and the rate's rows
    out = object.__new__(BoundedCoordinates)  # without the frozen dataclass's __init__
    entries = out.__dict__
    entries.update(fields)
    entries["value"] = deviation.delta[rows]
    entries["jacobian"] = deviation.jacobian[rows]
    entries["feedforward"] = (rate if type(rate) is np.ndarray else np.asarray(rate))[rows]
    return out


_NO_GUESS = np.zeros(0)  # a deviation without a step guess, for the kernels


def _tilt_coordinates(
    layout: _Layout,
    fields: dict[str, object],
    deviation: Deviation,
    rate: np.ndarray,
    dt: float,
) -> BoundedCoordinates:
    """:func:`bounded_coordinates` of a region with a tilt cone (:func:`tilt_coordinates`).

    The value, Jacobian and feedforward are new arrays one kernel call fills; the other
    fields are the layout's kept ones (:meth:`_Layout.fields`), as a box region's.
    """
    if type(rate) is not np.ndarray or rate.dtype is not _FLOAT:
        rate = np.asarray(rate, dtype=float)
    jacobian = deviation.jacobian
    m = layout.zero.size
    value, feedforward, rows = np.empty(m), np.empty(m), np.empty(layout.shape(jacobian.shape[1]))
    guess = deviation.step_guess
    tilt_coordinates(
        deviation.delta,
        jacobian,
        rate,
        dt,
        layout.axes,
        layout.k,
        _NO_GUESS if guess is None else guess,
        layout.guess_from,
        value,
        feedforward,
        rows,
    )
    out = object.__new__(BoundedCoordinates)  # without the frozen dataclass's __init__
    entries = out.__dict__
    entries.update(fields)
    entries["value"] = value
    entries["jacobian"] = rows
    entries["feedforward"] = feedforward
    return out


@kernel
def tilt_coordinates(
    delta: np.ndarray,
    jacobian: np.ndarray,
    rate: np.ndarray,
    dt: float,
    axes: np.ndarray,
    k: int,
    guess: np.ndarray,
    guess_from: float,
    value: np.ndarray,
    feedforward: np.ndarray,
    rows: np.ndarray,
) -> None:
    """Value, feedforward and Jacobian rows of the coordinates of a region with a tilt cone.

    Coordinate ``i`` is the deviation axis ``axes[i]`` (its entries of ``delta``,
    ``rate`` and ``jacobian``), except ``k`` (rx's place), the tilt: its row by
    :func:`tilt_row_into` from the swing's entries (axes 3, 4), aimed by the step
    ``guess`` (shape (nv,), or (0,) without one) from a tilt of ``guess_from`` on
    (the module docstring). Fills ``value``, ``feedforward`` (m,) and ``rows`` (m, nv),
    which the caller allocates.
    """
    for i in range(axes.size):
        if i != k:
            a = axes[i]
            value[i] = delta[a]
            feedforward[i] = rate[a]
            rows[i] = jacobian[a]
    theta, ff = tilt_row_into(delta[3:5], rate[3:5], jacobian[3:5], dt, guess, guess_from, rows[k])
    value[k] = theta
    feedforward[k] = ff


def tilt_row(
    swing: np.ndarray, swing_rate: np.ndarray, swing_jacobian: np.ndarray, dt: float
) -> tuple[float, float, np.ndarray]:
    """Value, step feedforward and Jacobian row of the tilt ``theta = |swing|``.

    Args:
        swing: ``(rx, ry)`` of the swing-twist chart.
        swing_rate: Rate of ``(rx, ry)`` over the step at fixed ``q``.
        swing_jacobian: ``d(rx, ry)/dq``, shape (2, nv).
        dt: Step length, s.

    Returns:
        ``(theta, (theta(swing + swing_rate dt) - theta) / dt, u^T swing_jacobian)`` with
        ``u`` the unit direction of ``swing + swing_rate dt`` (of ``swing`` if that is 0,
        else ``x``): see the module docstring (:func:`tilt_row_into` without a guess).

    """
    J = np.ascontiguousarray(swing_jacobian, dtype=float)
    row = np.empty(J.shape[1])
    s, r = (np.ascontiguousarray(a, dtype=float) for a in (swing, swing_rate))
    theta, ff = tilt_row_into(s, r, J, float(dt), _NO_GUESS, math.inf, row)
    return theta, ff, row


TILT_REST_FRACTION = 0.5
"""Below this fraction of ``theta_max`` (and inside its dead zone) the law leaves the tilt
row out of its Jacobian: the cone cannot be reached within a step there, and at zero swing
the row's direction is arbitrary (docs/theory.md, section 8). The QP keeps the row: it
carries the viability cap, which acts before the cone is reached."""

GUESS_FRACTION = 0.5
"""The step guess sets the tilt row's direction only from this fraction of ``theta_max``
on: near the cone, where the row's exactness matters; near its axis the guessed
landing's direction can differ much from the swing's and the law's row would turn with it."""


@kernel
def tilt_row_into(
    swing: np.ndarray,
    swing_rate: np.ndarray,
    swing_jacobian: np.ndarray,
    dt: float,
    guess: np.ndarray,
    guess_from: float,
    row: np.ndarray,
) -> tuple[float, float]:
    """The tilt's value ``theta`` and feedforward; its Jacobian row into ``row`` (a kernel).

    The row is the tangent ``u^T J_swing`` of ``|s|`` at a point ``P``, with
    ``u = P / |P|``; every such row is an outer approximation of the cone, exact where
    ``s`` lands on the ray of ``P`` (docs/theory.md, section 8). With the predicted
    swing ``s' = s + rate dt``, ``P = s'`` (``s`` if that is 0, else ``u = x``) and the
    feedforward ``(|s'| - theta) / dt``. With a step ``guess`` (the
    :attr:`~bfr_qp.deviation.Deviation.step_guess`, shape (nv,); (0,) for none) and
    ``theta >= guess_from``, ``P = s' + J_swing guess`` is where this step is expected
    to land (the last step's ``dq``, or the checked step's when the QP solves it again,
    so that its re-solves are Newton steps on the cone), and the feedforward
    ``(u . s' - theta) / dt`` (unless that ``P`` is 0).
    """
    theta = np.hypot(swing[0], swing[1])
    ax = swing[0] + swing_rate[0] * dt
    ay = swing[1] + swing_rate[1] * dt
    theta_next = np.hypot(ax, ay)
    if theta_next > 0.0:
        ux, uy = ax / theta_next, ay / theta_next
    elif theta > 0.0:
        ux, uy = swing[0] / theta, swing[1] / theta
    else:
        ux, uy = 1.0, 0.0  # a subgradient of |s| at s = 0
    ff = (theta_next - theta) / dt
    if guess.size and theta >= guess_from:
        step = np.dot(swing_jacobian, guess)  # numpy's product (the same sums)
        px, py = ax + step[0], ay + step[1]
        norm = np.hypot(px, py)
        if norm != 0.0:
            ux, uy = px / norm, py / norm
            ff = ((ux * ax + uy * ay) - theta) / dt
    for j in range(row.size):
        row[j] = ux * swing_jacobian[0, j] + uy * swing_jacobian[1, j]
    return theta, ff


def coordinate_axes(region: Region) -> np.ndarray:
    """Deviation axis whose gain and saturation each bounded coordinate uses, in order."""
    X = region.bounded
    return X if region.tilt_cone is None else _layout(region).axes.copy()


def tilt_index(region: Region) -> int:
    """Index of the tilt among the bounded coordinates (rx's place) of a region with a tilt cone.

    Raises:
        InvalidRegionError: The region has no tilt cone.
    """
    if region.tilt_cone is None:
        raise InvalidRegionError("tilt_index: the region has no tilt cone")
    return _layout(region).k


def coordinate_names(region: Region) -> tuple[str, ...]:
    """Names of the bounded coordinates (``"z"``, ``"tilt"``, ...), in order."""
    return _layout(region).names


def coordinate_values(region: Region, delta: np.ndarray) -> np.ndarray:
    """Values of the bounded coordinates at a deviation ``delta`` (no Jacobian).

    The same coordinates, in the same order, as :func:`bounded_coordinates`; used where
    only the pose is known (where a step lands, recorded trajectories).

    Args:
        region: Region A.
        delta: Deviation, shape (6,) or (N, 6).

    Returns:
        Shape (m,) or (N, m).

    """
    delta = np.asarray(delta)
    if region.tilt_cone is None:
        return _layout(region).select(delta) if delta.ndim == 1 else delta[..., region.bounded]
    axes = _layout(region).axes
    if delta.ndim == 1 and delta.dtype is _FLOAT and delta.shape == (6,):
        out = np.empty(axes.size)  # one kernel call fills it
        coordinate_values_into(delta, axes, True, out)
        return out
    rows = np.ascontiguousarray(delta, dtype=float).reshape(-1, 6)
    values = coordinate_rows(rows, axes, True)
    return values.reshape(delta.shape[:-1] + (axes.size,))


@kernel
def coordinate_values_into(
    delta: np.ndarray, axes: np.ndarray, tilt: bool, out: np.ndarray
) -> None:
    """Values of the bounded coordinates at ``delta``, shape (6,), into ``out`` (m,).

    Coordinate ``i`` is ``delta[axes[i]]``; with ``tilt`` (a tilt cone) the one of
    axis 3 is the tilt ``hypot(rx, ry)`` (the module docstring; ``axes`` is then
    :func:`coordinate_axes`, without axis 4).
    """
    for i in range(axes.size):
        a = axes[i]
        if tilt and a == 3:
            out[i] = np.hypot(delta[3], delta[4])
        else:
            out[i] = delta[a]


@kernel
def coordinate_rows(delta: np.ndarray, axes: np.ndarray, tilt: bool) -> np.ndarray:
    """:func:`coordinate_values_into` of each row of ``delta``, shape (N, 6).

    Returns:
        Shape (N, len(axes)).

    """
    out = np.empty((delta.shape[0], axes.size))
    for r in range(delta.shape[0]):
        coordinate_values_into(delta[r], axes, tilt, out[r])
    return out


def coordinate_bounds(region: Region, bounds: RegionBounds) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` of the bounded coordinates, in :func:`bounded_coordinates` order.

    A tilt cone's coordinate has the bounds ``[-inf, theta_max]``.
    """
    lo, hi = _coordinate_bounds(region, bounds)
    return lo.copy(), hi.copy()


def _coordinate_bounds(region: Region, bounds: RegionBounds) -> tuple[np.ndarray, np.ndarray]:
    X = region.bounded
    lo, hi = bounds.lo[X], bounds.hi[X]
    if region.tilt_cone is None:
        return lo, hi
    keep, k = X != 4, int(np.searchsorted(X, 3))
    lo, hi = lo[keep].copy(), hi[keep].copy()
    lo[k], hi[k] = -np.inf, region.tilt_cone
    return lo, hi


def coordinate_excess(
    region: Region, delta: np.ndarray, bounds: RegionBounds, values: np.ndarray | None = None
) -> np.ndarray:
    """How far each bounded coordinate is outside its bounds, in bound widths (0 inside).

    The width of a one-sided coordinate is the distance of its finite bound from 0.

    Args:
        region: Region A.
        delta: Deviation, shape (6,).
        bounds: Region bounds at the same instant.
        values: The coordinates' values at ``delta`` when already known
            (:attr:`BoundedCoordinates.value`), else computed (:func:`coordinate_values`).

    Returns:
        Shape (m,), in :func:`bounded_coordinates` order.

    """
    return excess_within(region, delta, bounds, math.inf, values)[0]


def excess_bounds(
    region: Region, bounds: RegionBounds
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(lo, hi, width)`` of the bounded coordinates for ``bounds``, as :func:`excess_within` reads them.

    Read-only arrays of shape (m,) (kept for the region's last few bounds); the widths
    are :func:`widths_of`'s. For a caller that fuses :func:`excess_into` into its own
    kernel call (:meth:`bfr_qp.controller.DeviationController.step_info`).
    """
    layout = region._coordinates_cache
    if layout is None:
        layout = _layout(region)
    return layout.bounds(region, bounds)


def excess_within(
    region: Region,
    delta: np.ndarray,
    bounds: RegionBounds,
    tolerance: float,
    values: np.ndarray | None = None,
) -> tuple[np.ndarray, bool]:
    """:func:`coordinate_excess` and whether every excess is ``<= tolerance`` (no NaN).

    The rows' own values (a float array of the coordinates' shape) take one kernel call,
    :func:`excess_into`, filling a new array, and so does a deviation of shape (6,)
    without them (:func:`values_excess_into`); anything else is broadcast
    (:func:`excess_in_widths`' rule).
    """
    layout = region._coordinates_cache
    if layout is None:
        layout = _layout(region)
    if not layout.zero.size:
        return layout.zero, True
    lo, hi, width = layout.bounds(region, bounds)
    if values is None:
        if type(delta) is np.ndarray and delta.shape == (6,) and delta.dtype is _FLOAT:
            out = np.empty(lo.size)  # the values, then their excess, by one kernel call
            cone = region.tilt_cone is not None
            return out, values_excess_into(delta, layout.axes, cone, lo, hi, width, tolerance, out)
        values = coordinate_values(region, delta)
    if type(values) is np.ndarray and values.shape == lo.shape and values.dtype is _FLOAT:
        out = np.empty(lo.size)
        return out, excess_into(values, lo, hi, width, tolerance, out)
    excess = _excess(values, lo, hi, width)
    return excess, all(e <= tolerance for e in excess.tolist())


@kernel
def values_excess_into(
    delta: np.ndarray,
    axes: np.ndarray,
    tilt: bool,
    lo: np.ndarray,
    hi: np.ndarray,
    width: np.ndarray,
    tolerance: float,
    out: np.ndarray,
) -> bool:
    """:func:`excess_into` of the coordinates' values at ``delta`` (:func:`coordinate_values_into`).

    The values are written into ``out`` (m,) and replaced by their excess in place.
    """
    coordinate_values_into(delta, axes, tilt, out)
    return excess_into(out, lo, hi, width, tolerance, out)


def excess_in_widths(value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """How far ``value`` is outside ``[lo, hi]``, in bound widths (0 inside).

    The width of a one-sided coordinate is the distance of its finite bound from 0.
    Works on any leading shape (e.g. a predicted landing, shape (m,), or a recorded
    run, shape (N, m)).
    """
    return _excess(value, lo, hi, _widths(lo, hi))


def _widths(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Bound widths (:func:`widths_of`) of broadcast ``lo``, ``hi`` of any shape."""
    if type(lo) is np.ndarray and type(hi) is np.ndarray and lo.ndim == 1 == hi.ndim:
        if lo.shape == hi.shape and lo.dtype == _FLOAT == hi.dtype:
            return widths_of(lo, hi)
    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    flat = [np.ascontiguousarray(a).ravel() for a in (lo, hi)]
    return widths_of(*flat).reshape(lo.shape)


@kernel
def widths_of(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Bound widths: ``hi - lo``, or the finite bound's distance from 0 (one-sided).

    1-D arrays of one size; where ``hi - lo`` is not finite the width is ``hi`` if
    that is finite, else ``-lo``.
    """
    out = np.empty(lo.size)
    for i in range(lo.size):
        width = hi[i] - lo[i]
        if not np.isfinite(width):
            width = hi[i] if np.isfinite(hi[i]) else -lo[i]
        out[i] = width
    return out


@kernel
def box_bound_rows(lo: np.ndarray, hi: np.ndarray, axes: np.ndarray, out: np.ndarray) -> None:
    """``[lo; hi; width]`` of the bounded axes ``axes`` of a box region into ``out`` (3, m).

    ``lo`` and ``hi`` are a :class:`~bfr_qp.region.RegionBounds`' six entries; the
    widths are :func:`widths_of`'s. The caller allocates ``out`` (a kernel filling an
    array is cheaper to call than one returning a new one).
    """
    m = axes.size
    for i in range(m):
        out[0, i] = lo[axes[i]]
        out[1, i] = hi[axes[i]]
    out[2] = widths_of(out[0], out[1])


def _excess(value: np.ndarray, lo: np.ndarray, hi: np.ndarray, width: np.ndarray) -> np.ndarray:
    """The excess of :func:`excess_in_widths` (:func:`excess_of`, on broadcast arrays)."""
    if value.ndim == 1 and value.shape == lo.shape == hi.shape == width.shape:
        return excess_of(value, lo, hi, width)
    parts = np.broadcast_arrays(value, lo, hi, width)
    flat = [np.ascontiguousarray(a, dtype=float).ravel() for a in parts]
    return excess_of(*flat).reshape(parts[0].shape)


@kernel
def excess_of(value: np.ndarray, lo: np.ndarray, hi: np.ndarray, width: np.ndarray) -> np.ndarray:
    """``|value - clip(value, lo, hi)| / width`` entry by entry (1-D arrays of one size).

    A NaN value gives NaN (it is never inside). :func:`excess_into` into a new array.
    """
    out = np.empty(value.size)
    excess_into(value, lo, hi, width, math.inf, out)
    return out


@kernel
def excess_into(
    value: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    width: np.ndarray,
    tolerance: float,
    out: np.ndarray,
) -> bool:
    """:func:`excess_of` into ``out``; whether every entry is ``<= tolerance`` (a kernel).

    Entry ``i`` is ``|value_i - min(max(value_i, lo_i), hi_i)| / width_i`` (NaN for a
    NaN value: never within any tolerance). 1-D arrays of one size.
    """
    within = True
    for i in range(value.size):
        v = value[i]
        e = np.abs(v - np.minimum(np.maximum(v, lo[i]), hi[i])) / width[i]
        out[i] = e
        if not e <= tolerance:
            within = False
    return within
