"""Region A: per-axis bounds on the deviation coordinates (the paper's eq. 4).

Each of the six deviation axes ``(x, y, z, rx, ry, rz)`` (docs/conventions.md, section 1: position
and rotation-vector deviation in the nominal frame) is one of

- *tracked*: ``lo = hi = 0`` (part of the reduced task space ``T_A``);
- *bounded*: ``lo <= 0 <= hi``, ``lo < hi``, at least one side finite (the paper's xi);
- *free*: ``lo = -inf``, ``hi = +inf`` (left out of the task entirely).

Bounds are constant arrays or a callable ``bounds(t, s) -> (lo, hi)`` of time and path
parameter; an axis keeps its kind over the whole path. The rates of moving bounds
(:meth:`Region.bound_rates`, docs/theory.md, "Bounds that move") come from an optional
``bounds_rate(t, s)`` the user supplies, else from a central difference of ``bounds``.

The rotational axes are read in the region's chart (``rotation``, docs/conventions.md,
sections 1 and 9): the rotation vector (default) or the swing-twist chart, whose ``rz``
is the twist about the tool axis (unwrapped over a run) and ``rx``, ``ry`` the swing.
With the swing-twist chart a *tilt cone* ``tilt_cone = theta_max`` bounds the tilt
``hypot(rx, ry)`` (the angle of the tool axis from the nominal axis, whatever its
direction) instead of boxes on ``rx`` and ``ry``; those two axes are then of kind
bounded with the box ``[-theta_max, theta_max]`` that encloses the cone in
:class:`RegionBounds`, and the bounded coordinates of :mod:`bfr_qp.coordinates` replace
them by the one tilt coordinate.
"""

from __future__ import annotations

import enum
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .compiled import kernel
from .deviation import check_chart
from .exceptions import InvalidRegionError

AXIS_NAMES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
"""Names of the six deviation axes: position then rotation vector, nominal frame."""

BoundsFunction = Callable[[float, float], tuple[ArrayLike, ArrayLike]]
"""``bounds(t, s) -> (lo, hi)``: six lower and six upper bounds."""
BoundsRateFunction = Callable[
    [float, float],
    tuple[tuple[ArrayLike, ArrayLike], tuple[ArrayLike, ArrayLike]],
]
"""``bounds_rate(t, s) -> ((dlo/dt, dhi/dt), (dlo/ds, dhi/ds))``: partial derivatives of ``bounds``."""

#: Step (s) of the central difference that gives the bounds' rates when no
#: ``bounds_rate`` is supplied.
RATE_STEP = 1e-5

_RECENT = 4  # evaluations of a bounds function kept (Region.bounds)
#: Relative difference (4 ulps) within which two times, or two path parameters, are
#: taken as equal up to rounding (Region.bounds): ``k dt + dt`` and ``(k + 1) dt``.
_ROUNDING = 4.0 * sys.float_info.epsilon
_NO_BOUNDS = np.zeros(0)  # a value that is not six bounds (Region._call)


class AxisKind(enum.Enum):
    """Role of a deviation axis in the task."""

    TRACKED = "tracked"
    BOUNDED = "bounded"
    FREE = "free"


@dataclass(frozen=True)
class RegionBounds:
    """Bounds of region A at one instant, restricted to the bounded axes.

    Attributes:
        lo: Lower bounds of all six axes (0 on tracked axes, -inf on free axes).
        hi: Upper bounds of all six axes.

    """

    lo: np.ndarray
    hi: np.ndarray


@dataclass(frozen=True)
class BoundRates:
    """Bounds of region A at one instant and their time derivatives along the path.

    Attributes:
        lo: Lower bounds of all six axes at ``(t, s)``.
        hi: Upper bounds of all six axes.
        lo_rate: ``d lo / dt`` along the path (``d_t lo + d_s lo * sdot``); 0 on tracked
            and free axes and on an infinite side.
        hi_rate: ``d hi / dt`` along the path, likewise.

    """

    lo: np.ndarray
    hi: np.ndarray
    lo_rate: np.ndarray
    hi_rate: np.ndarray


def axis_index(axis: str | int) -> int:
    """Index in ``0..5`` of an axis given by name (``"x"`` ... ``"rz"``) or index."""
    if isinstance(axis, (int, np.integer)) and not isinstance(axis, bool):
        if 0 <= int(axis) < 6:
            return int(axis)
    elif isinstance(axis, str) and axis in AXIS_NAMES:
        return AXIS_NAMES.index(axis)
    raise InvalidRegionError(f"unknown axis {axis!r}; valid axes are {', '.join(AXIS_NAMES)}")


_TRACKED, _FREE, _BOUNDED = AxisKind.TRACKED, AxisKind.FREE, AxisKind.BOUNDED


def _classify(lo: np.ndarray, hi: np.ndarray) -> tuple[AxisKind, ...]:
    return tuple(_kind(a, b) for a, b in zip(lo.tolist(), hi.tolist()))


def _kind(lo: float, hi: float) -> AxisKind:
    """The kind of an axis with bounds ``[lo, hi]`` (module docstring)."""
    if lo == 0.0 and hi == 0.0:
        return _TRACKED
    return _FREE if lo == -math.inf and hi == math.inf else _BOUNDED


def validate_bounds(
    lo: object, hi: object, kinds: Sequence[AxisKind] | None = None
) -> RegionBounds:
    """Check a pair of bound vectors and return them as arrays.

    Args:
        lo: Six lower bounds.
        hi: Six upper bounds.
        kinds: Axis kinds the bounds must keep (for bounds that vary along the path).

    Raises:
        InvalidRegionError: Wrong length, NaN, ``lo > 0``, ``hi < 0``, ``lo >= hi`` on a
            bounded axis, or an axis that changes kind; the message names the axis.

    """
    arrays = []
    for name, value in (("lo", lo), ("hi", hi)):
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidRegionError(
                f"region bounds {name} must be numeric, got {value!r}"
            ) from exc
        if arr.ndim != 1:
            raise InvalidRegionError(
                f"region bounds {name} must be a vector of 6 entries (x, y, z, rx, ry, rz), "
                f"got an array of shape {arr.shape}"
            )
        if arr.shape != (6,):
            raise InvalidRegionError(
                f"region bounds {name} must have 6 entries (x, y, z, rx, ry, rz), got {arr.size}"
            )
        arrays.append(arr)
    lo_a, hi_a = arrays
    lo_l, hi_l = lo_a.tolist(), hi_a.tolist()
    # lo <= 0 <= hi everywhere with no NaN is all the checks below ask: with it, a
    # bounded axis has lo < hi. Only when it fails is the entry found and named. With
    # lo <= 0 no sum of lo meets +inf and -inf (nor of hi): a NaN sum is a NaN entry.
    sum_lo, sum_hi = sum(lo_l), sum(hi_l)
    if max(lo_l) <= 0.0 <= min(hi_l) and sum_lo == sum_lo and sum_hi == sum_hi:
        if kinds is not None and list(map(_kind, lo_l, hi_l)) != list(kinds):
            _check_kinds(lo_a, hi_a, kinds)
        return RegionBounds(lo=lo_a, hi=hi_a)
    for i, axis in enumerate(AXIS_NAMES):
        where = f"axis '{axis}' (index {i})"
        if np.isnan(lo_a[i]) or np.isnan(hi_a[i]):
            raise InvalidRegionError(f"{where}: bounds must not be NaN, got [{lo_a[i]}, {hi_a[i]}]")
        if lo_a[i] > 0.0:
            raise InvalidRegionError(f"{where}: lower bound lo={lo_a[i]} must be <= 0")
        if hi_a[i] < 0.0:
            raise InvalidRegionError(f"{where}: upper bound hi={hi_a[i]} must be >= 0")
        tracked = lo_a[i] == 0.0 and hi_a[i] == 0.0
        if not tracked and (lo_a[i] >= hi_a[i]):
            raise InvalidRegionError(
                f"{where}: bounded axis needs lo < hi, got [{lo_a[i]}, {hi_a[i]}]"
            )
    if kinds is not None:
        _check_kinds(lo_a, hi_a, kinds)
    return RegionBounds(lo=lo_a, hi=hi_a)


def _check_kinds(lo: np.ndarray, hi: np.ndarray, kinds: Sequence[AxisKind]) -> None:
    """Raise if an axis of ``[lo, hi]`` is not of the kind ``kinds`` gives it."""
    for i, (k0, k1) in enumerate(zip(kinds, _classify(lo, hi))):
        if k0 is not k1:
            raise InvalidRegionError(
                f"axis '{AXIS_NAMES[i]}' (index {i}) changed from {k0.value} to {k1.value}; "
                "an axis must keep its kind along the path"
            )


def _call_bounds(
    function: BoundsFunction, t: float, s: float, kinds: Sequence[AxisKind] | None = None
) -> RegionBounds:
    """Evaluate a ``bounds(t, s)`` function and validate what it returns."""
    return _checked_value(function(t, s), t, s, kinds)


def _checked_value(
    value: Any, t: float, s: float, kinds: Sequence[AxisKind] | None = None
) -> RegionBounds:
    """What a ``bounds(t, s)`` function returned, validated (:func:`validate_bounds`)."""
    try:
        lo, hi = value
    except (TypeError, ValueError) as exc:
        raise InvalidRegionError(
            f"bounds(t={t}, s={s}) must return a (lo, hi) pair, got {value!r}"
        ) from exc
    return validate_bounds(lo, hi, kinds=kinds)


_KIND_CODES = {AxisKind.TRACKED: 0, AxisKind.BOUNDED: 1, AxisKind.FREE: 2}


@kernel
def bounds_hold(lo: np.ndarray, hi: np.ndarray, kinds: np.ndarray) -> bool:
    """Whether ``[lo, hi]`` (shape (6,) each) passes :func:`validate_bounds` with ``kinds`` (a kernel).

    ``kinds`` codes each axis: 0 tracked, 1 bounded, 2 free. True when every axis has
    ``lo <= 0 <= hi`` (no NaN) and is of its kind: ``lo = hi = 0`` tracked,
    ``lo = -inf, hi = inf`` free, else bounded (which then has ``lo < hi``: the
    module docstring). False: :func:`validate_bounds` finds and names what is wrong.
    """
    for i in range(6):
        a, b = lo[i], hi[i]
        if not (a <= 0.0 <= b):
            return False
        code = 1
        if a == 0.0 and b == 0.0:
            code = 0
        elif a == -math.inf and b == math.inf:
            code = 2
        if code != kinds[i]:
            return False
    return True


@kernel
def rates_along(
    lo: np.ndarray,
    hi: np.ndarray,
    d_t: np.ndarray,
    d_s: np.ndarray,
    sdot: float,
    bounded: np.ndarray,
    out: np.ndarray,
) -> bool:
    """Rates of the bounds along the path, ``d_t b + d_s b sdot``, into ``out`` (2, 6) (a kernel).

    Rows lo, hi; ``d_t``, ``d_s`` (2, 6) the partial derivatives (rows lo, hi); 0 where
    the axis is not ``bounded`` (booleans, shape (6,)) or the bound is infinite
    (:meth:`Region.bound_rates`). Returns whether every rate is finite.
    """
    finite = True
    for i in range(6):
        out[0, i] = 0.0
        out[1, i] = 0.0
        if bounded[i]:
            if -math.inf < lo[i] < math.inf:
                out[0, i] = d_t[0, i] + d_s[0, i] * sdot
            if -math.inf < hi[i] < math.inf:
                out[1, i] = d_t[1, i] + d_s[1, i] * sdot
        if not (math.isfinite(out[0, i]) and math.isfinite(out[1, i])):
            finite = False
    return finite


def _bounds_of(lo: np.ndarray, hi: np.ndarray) -> RegionBounds:
    """``RegionBounds(lo, hi)`` of checked arrays, without the frozen dataclass's ``__init__``."""
    out = object.__new__(RegionBounds)
    fields = out.__dict__
    fields["lo"], fields["hi"] = lo, hi
    return out


class Region:
    """Region A around the nominal path.

    Args:
        lo: Six lower bounds, or ``None`` when ``bounds`` is given.
        hi: Six upper bounds, or ``None`` when ``bounds`` is given.
        bounds: Callable ``(t, s) -> (lo, hi)`` for bounds that change along the path.
        bounds_rate: Optional callable ``(t, s) -> ((dlo/dt, dhi/dt), (dlo/ds, dhi/ds))``,
            the partial derivatives of ``bounds`` (six entries each; entries of tracked
            and free axes are ignored). Without it :meth:`bound_rates` takes a central
            difference of ``bounds`` along the path.

        rotation: Chart of the rotational axes: ``"rotation_vector"`` (default, the
            paper's ``log(R_d^T R)``) or ``"swing_twist"`` (docs/conventions.md, section 9).
        tilt_cone: Swing-twist chart only: the largest tilt ``theta_max`` (rad, in
            ``(0, pi)``) of the tool axis from the nominal axis. ``rx`` and ``ry`` must
            then be given as free (``-inf, inf``): the cone bounds them.

    Attributes:
        rotation: The chart of the rotational axes.
        tilt_cone: ``theta_max``, or ``None`` without a cone.

    Raises:
        InvalidRegionError: On inconsistent bounds (see :func:`validate_bounds`), a
            ``bounds_rate`` without ``bounds``, an unknown chart, or a tilt cone that
            is not in ``(0, pi)``, without the swing-twist chart or with ``rx``/``ry``
            not free.

    """

    # The RegionBounds of the last arrays a checked evaluation gave (_call), and the last
    # rates _given_rates formed, with what they came from (set per instance when formed).
    _checked_last: RegionBounds | None = None
    _rates_kept: tuple[Any, Any, Any, float, BoundRates] | None = None

    def __init__(
        self,
        lo: Sequence[float] | np.ndarray | None = None,
        hi: Sequence[float] | np.ndarray | None = None,
        bounds: BoundsFunction | None = None,
        bounds_rate: BoundsRateFunction | None = None,
        rotation: str = "rotation_vector",
        tilt_cone: float | None = None,
    ):
        if bounds_rate is not None:
            if bounds is None:
                raise InvalidRegionError(
                    "bounds_rate is the derivative of a bounds(t, s) function: give bounds too"
                )
            if not callable(bounds_rate):
                raise InvalidRegionError(
                    "bounds_rate must be callable (t, s) -> ((dlo/dt, dhi/dt), "
                    f"(dlo/ds, dhi/ds)), got {bounds_rate!r}"
                )
        self._rate_function: BoundsRateFunction | None = bounds_rate
        # The partial derivatives as arrays, where bounds_rate is a KnotBounds' own rate.
        own = getattr(bounds, "partial_derivatives", None)
        if own is not None and bounds_rate != getattr(bounds, "rate", None):
            own = None
        self._derivatives: Callable[[float, float], tuple[np.ndarray, np.ndarray]] | None = own
        self.rotation = check_chart(rotation)
        self.tilt_cone = _check_tilt_cone(tilt_cone, self.rotation)
        # A bounds function's own checked evaluation (_call) if any, and no cone box is set.
        checked = getattr(bounds, "checked_bounds", None) if self.tilt_cone is None else None
        self._checked: Callable[..., tuple[np.ndarray, np.ndarray] | None] | None = checked
        if self.tilt_cone is not None and bounds is None and lo is not None and hi is not None:
            lo, hi = self._cone_box(lo, hi, "the bounds")
        if bounds is None:
            if lo is None or hi is None:
                raise InvalidRegionError("give either lo and hi, or a bounds(t, s) function")
            self._constant: RegionBounds | None = validate_bounds(lo, hi)
            self._function: BoundsFunction | None = None
            first = self._constant
        else:
            if lo is not None or hi is not None:
                raise InvalidRegionError("give either lo and hi, or a bounds(t, s) function")
            if not callable(bounds):
                raise InvalidRegionError(
                    f"bounds must be callable (t, s) -> (lo, hi), got {bounds!r}"
                )
            self._constant = None
            self._function = bounds
            first = self._call(0.0, 0.0, None)
        self.kinds: tuple[AxisKind, ...] = _classify(first.lo, first.hi)
        self.tracked = np.array([i for i, k in enumerate(self.kinds) if k is AxisKind.TRACKED], int)
        self.bounded = np.array([i for i, k in enumerate(self.kinds) if k is AxisKind.BOUNDED], int)
        self.free = np.array([i for i, k in enumerate(self.kinds) if k is AxisKind.FREE], int)
        self.task = np.array([i for i, k in enumerate(self.kinds) if k is not AxisKind.FREE], int)
        for arr in (self.tracked, self.bounded, self.free, self.task):
            arr.setflags(write=False)
        self._coordinates_cache: Any = None  # bfr_qp.coordinates' per-region constants
        self._bounded_list = [k is AxisKind.BOUNDED for k in self.kinds]
        self._bounded_flags = np.array(self._bounded_list)
        self._bounded_flags.setflags(write=False)
        # The kinds a bounds function's values must have (bounds_hold's codes): those of
        # the region, with a tilt cone's rx, ry free (the cone's box is set after).
        codes = [_KIND_CODES[k] for k in self.kinds]
        if self.tilt_cone is not None:
            codes[3] = codes[4] = _KIND_CODES[AxisKind.FREE]
        self._function_kinds = np.array(codes, dtype=np.int64)
        # The last few evaluations of the bounds function, by (t, s) up to rounding: a step
        # asks for the bounds at t several times, and at t + dt, the next step's t.
        self._recent: list[tuple[float, float, RegionBounds]] = []

    def _cone_box(self, lo: object, hi: object, where: str) -> tuple[Any, Any]:
        """``(lo, hi)`` with ``rx``, ``ry`` set to the cone's box; they must come free."""
        try:
            lo_a = np.array(lo, dtype=float)
            hi_a = np.array(hi, dtype=float)
        except (TypeError, ValueError):
            return lo, hi  # validate_bounds reports it
        if lo_a.shape != (6,) or hi_a.shape != (6,):
            return lo, hi  # validate_bounds reports it
        for i in (3, 4):
            if not (np.isneginf(lo_a[i]) and np.isposinf(hi_a[i])):
                raise InvalidRegionError(
                    f"axis '{AXIS_NAMES[i]}': with tilt_cone the cone bounds rx and ry; "
                    f"{where} must give them as free (-inf, inf), got [{lo_a[i]}, {hi_a[i]}]"
                )
        assert self.tilt_cone is not None
        lo_a[3:5], hi_a[3:5] = -self.tilt_cone, self.tilt_cone
        return lo_a, hi_a

    def _call(self, t: float, s: float, kinds: Sequence[AxisKind] | None) -> RegionBounds:
        """Evaluate the bounds function (with the cone's box on ``rx``, ``ry``), validated.

        With ``kinds`` (every evaluation after the first) the usual case, six floats per
        side that hold, is checked by one kernel call (:func:`bounds_hold`); anything
        else goes through :func:`validate_bounds`, which names what is wrong. A function
        with a ``checked_bounds(t, s, kinds)`` method (a
        :class:`~bfr_qp.knot_bounds.KnotBounds`) evaluates and checks itself: it returns
        its bounds (arrays it never changes afterwards) when they pass
        :func:`bounds_hold` with ``kinds``, else ``None`` (then validated as above);
        the same arrays as its last ones (bounds that did not change) give the same
        :class:`RegionBounds` (what is computed from them is kept by identity).
        """
        assert self._function is not None
        checked = self._checked
        if checked is not None and kinds is not None:  # a function that checks itself
            pair = checked(t, s, self._function_kinds)
            if pair is not None:
                kept = self._checked_last  # the same arrays again: the same RegionBounds
                if kept is None or kept.lo is not pair[0] or kept.hi is not pair[1]:
                    kept = self._checked_last = _bounds_of(pair[0], pair[1])
                return kept
        value = self._function(t, s)
        if kinds is not None and type(value) in (tuple, list) and len(value) == 2:
            try:
                lo, hi = np.array(value[0], dtype=float), np.array(value[1], dtype=float)
            except (TypeError, ValueError):
                lo = hi = _NO_BOUNDS  # validate_bounds names the argument
            if lo.shape == hi.shape == (6,) and bounds_hold(lo, hi, self._function_kinds):
                if self.tilt_cone is not None:
                    lo[3:5], hi[3:5] = -self.tilt_cone, self.tilt_cone
                return _bounds_of(lo, hi)
        if self.tilt_cone is None:
            return _checked_value(value, t, s, kinds)
        raw = _checked_value(value, t, s)
        lo, hi = self._cone_box(raw.lo, raw.hi, f"bounds(t={t}, s={s})")
        return validate_bounds(lo, hi, kinds=kinds)

    @classmethod
    def from_axes(
        cls,
        tracked: Sequence[str | int] = (),
        bounded: Mapping[str | int, tuple[float, float]] | None = None,
        free: Sequence[str | int] = (),
        rotation: str = "rotation_vector",
        tilt_cone: float | None = None,
    ) -> Region:
        """Build a constant region by naming each axis.

        Every one of the six axes must be named exactly once, e.g.
        ``Region.from_axes(tracked=["x", "y"], bounded={"z": (-0.005, 0.005),
        "rx": (-0.1, 0.1), "ry": (-0.1, 0.1)}, free=["rz"])``. With a tilt cone
        (``rotation="swing_twist", tilt_cone=theta_max``) ``rx`` and ``ry`` are not
        named: ``Region.from_axes(tracked=["x", "y"], bounded={"z": (-0.005, 0.005)},
        free=["rz"], rotation="swing_twist", tilt_cone=0.17)``.
        """
        bounded = dict(bounded or {})
        cone = _check_tilt_cone(tilt_cone, check_chart(rotation))
        lo = np.full(6, np.nan)
        hi = np.full(6, np.nan)
        named: dict[int, str] = {}

        def mark(axis: str | int, how: str) -> int:
            i = axis_index(axis)
            if i in named:
                raise InvalidRegionError(
                    f"axis '{AXIS_NAMES[i]}' is given twice ({named[i]} and {how})"
                )
            named[i] = how
            return i

        for axis in tracked:
            i = mark(axis, "tracked")
            lo[i] = hi[i] = 0.0
        for axis, pair in bounded.items():
            i = mark(axis, "bounded")
            try:
                if isinstance(pair, (str, bytes)) or len(pair) != 2:
                    raise ValueError(f"{len(pair)} entries")
                lo[i], hi[i] = (float(pair[0]), float(pair[1]))
            except (TypeError, ValueError, IndexError) as exc:
                raise InvalidRegionError(
                    f"axis '{AXIS_NAMES[i]}': bounded axis needs a (lo, hi) pair, got {pair!r}"
                ) from exc
        for axis in free:
            i = mark(axis, "free")
            lo[i], hi[i] = -np.inf, np.inf
        if cone is not None:
            taken = [AXIS_NAMES[i] for i in (3, 4) if i in named]
            if taken:
                raise InvalidRegionError(
                    f"axes {taken}: with tilt_cone the cone bounds rx and ry; do not name them"
                )
            lo[3:5], hi[3:5] = -np.inf, np.inf
            named[3] = named[4] = "cone"
        missing = [AXIS_NAMES[i] for i in range(6) if i not in named]
        if missing:
            raise InvalidRegionError(
                f"axes {missing} are not given a kind (tracked, bounded or free)"
            )
        region = cls(lo, hi, rotation=rotation, tilt_cone=cone)
        for i, how in named.items():
            if how == "bounded" and region.kinds[i] is not AxisKind.BOUNDED:
                raise InvalidRegionError(
                    f"axis '{AXIS_NAMES[i]}': a bounded axis needs lo < hi and a finite side, "
                    f"got [{lo[i]}, {hi[i]}]; name it tracked or free instead"
                )
        return region

    @classmethod
    def all_tracked(
        cls, free: Sequence[str | int] = (), rotation: str = "rotation_vector"
    ) -> Region:
        """Region with every axis tracked except those listed as free (the classic task)."""
        free_idx = {axis_index(a) for a in free}
        return cls.from_axes(
            tracked=[i for i in range(6) if i not in free_idx],
            free=sorted(free_idx),
            rotation=rotation,
        )

    def as_tracked(self) -> Region:
        """The same task with every bounded axis (and a tilt cone's rx, ry) tracked.

        The classic law's task space T, in the same rotation chart.
        """
        return Region.all_tracked(free=self.free.tolist(), rotation=self.rotation)

    @property
    def is_time_varying(self) -> bool:
        """Whether the bounds are given by a function of ``(t, s)``."""
        return self._function is not None

    def bounds(self, t: float = 0.0, s: float = 0.0) -> RegionBounds:
        """Bounds at time ``t`` and path parameter ``s``, validated.

        A ``bounds(t, s)`` function is evaluated once per ``(t, s)`` among the last few
        asked for (a step reads the bounds of ``t`` several times): the same
        :class:`RegionBounds` is returned again, as a constant region's always is.
        Times and parameters equal up to rounding (within 4 ulps, relative) count as
        the same: the bounds at ``t + dt`` a step reads (where it lands) are those of
        the next step at its ``t``, though a loop's ``k dt + dt`` and ``(k + 1) dt``
        differ in the last bit now and then (:meth:`_entry`).
        """
        if self._constant is not None:
            return self._constant
        return self._entry(t, s)[2]

    def _entry(self, t: float, s: float) -> tuple[float, float, RegionBounds]:
        """``(t0, s0, bounds)``: a kept evaluation at ``(t, s)`` up to rounding, else a new one.

        A kept ``(t0, s0)`` with ``|t - t0| <= 4 eps |t|`` and ``|s - s0| <= 4 eps |s|``
        (``eps`` the float64 machine epsilon) is returned as it is (:meth:`bounds`);
        otherwise the bounds function is evaluated at ``(t, s)`` and kept.
        """
        recent = self._recent
        if recent:  # the latest evaluation, most often the one asked for
            entry = recent[-1]
            if entry[0] == t and entry[1] == s:
                return entry
        tol_t, tol_s = _ROUNDING * abs(t), _ROUNDING * abs(s)
        for entry in reversed(recent):
            if -tol_t <= entry[0] - t <= tol_t and -tol_s <= entry[1] - s <= tol_s:
                return entry
        entry = (t, s, self._call(t, s, self.kinds))
        if len(recent) == _RECENT:
            del recent[0]
        recent.append(entry)
        return entry

    def bound_rates(self, t: float = 0.0, s: float = 0.0, sdot: float = 0.0) -> BoundRates:
        """Bounds at ``(t, s)`` and their rates along a path moving at ``ds/dt = sdot``.

        The rate of a bound is its total derivative ``d_t b(t, s) + d_s b(t, s) sdot``
        (docs/theory.md, "Bounds that move"): from ``bounds_rate`` when supplied, else
        the central difference ``(b(t + h, s + sdot h) - b(t - h, s - sdot h)) / (2 h)``
        with ``h = RATE_STEP`` (one-sided where ``t - h < 0`` or ``s`` would leave
        ``[0, 1]``). Rates are 0 on tracked and free axes, on infinite sides and for a
        constant region. Bounds kept for a ``(t, s)`` equal to this one up to rounding
        (:meth:`bounds`) come with the rates at that kept ``(t, s)``.

        Raises:
            InvalidRegionError: ``bounds_rate`` returning the wrong shape or non-finite
                values; the message names the entry and ``(t, s)``.

        """
        if self._function is None:
            b = self.bounds(t, s)
            zero = np.zeros(6)
            return BoundRates(b.lo, b.hi, zero, zero.copy())
        t, s, b = self._entry(t, s)  # (the kept t, s where the bounds were evaluated)
        if self._rate_function is not None:
            return self._given_rates(b, t, s, sdot)
        finite_lo = np.isfinite(b.lo) & self._bounded_flags
        finite_hi = np.isfinite(b.hi) & self._bounded_flags
        h = RATE_STEP
        t0, s0, t1, s1 = t - h, s - sdot * h, t + h, s + sdot * h
        span = 2.0 * h
        if t0 < 0.0 or not 0.0 <= s0 <= 1.0:
            t0, s0, span = t, s, h
        if not 0.0 <= s1 <= 1.0:
            t1, s1, span = t, s, span - h
        if span <= 0.0:  # Both neighbours outside the path: no motion measurable.
            zero = np.zeros(6)
            return BoundRates(b.lo, b.hi, zero, zero.copy())
        b0 = b if (t0, s0) == (t, s) else self.bounds(t0, s0)
        b1 = b if (t1, s1) == (t, s) else self.bounds(t1, s1)
        with np.errstate(invalid="ignore"):
            lo_rate = (b1.lo - b0.lo) / span
            hi_rate = (b1.hi - b0.hi) / span
        return BoundRates(
            b.lo,
            b.hi,
            np.where(finite_lo, lo_rate, 0.0),
            np.where(finite_hi, hi_rate, 0.0),
        )

    def _given_rates(self, b: RegionBounds, t: float, s: float, sdot: float) -> BoundRates:
        """:meth:`bound_rates` from ``bounds_rate``: ``d_t b + d_s b sdot`` per entry.

        A :class:`~bfr_qp.knot_bounds.KnotBounds`' own rate hands its partial derivatives
        over as arrays (``partial_derivatives``): taken as they are when every rate comes
        out finite, else (never for finite knots) ``bounds_rate`` is called and checked.
        The rates (read-only) are kept: the same bounds and derivative arrays (a stretch
        of equal knots) at the same ``sdot`` give the same :class:`BoundRates` again.
        """
        rates = np.empty((2, 6))
        derivatives = self._derivatives
        if derivatives is not None:
            d_t, d_s = derivatives(t, s)
            kept = self._rates_kept  # the same bounds, derivative arrays and sdot: the same
            if kept is not None and kept[0] is b and kept[1] is d_t and kept[2] is d_s:
                if kept[3] == sdot:
                    return kept[4]
            if not rates_along(b.lo, b.hi, d_t, d_s, sdot, self._bounded_flags, rates):
                derivatives = None
        if derivatives is None:
            d_t, d_s = self._call_rate(t, s)
            rates_along(b.lo, b.hi, d_t, d_s, sdot, self._bounded_flags, rates)
        rates.setflags(write=False)
        out = object.__new__(BoundRates)
        out.__dict__.update(lo=b.lo, hi=b.hi, lo_rate=rates[0], hi_rate=rates[1])
        if derivatives is not None:
            self._rates_kept = (b, d_t, d_s, sdot, out)
        return out

    def _call_rate(self, t: float, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate ``bounds_rate(t, s)``: ``(d_t, d_s)``, each shape (2, 6): rows lo, hi.

        Non-finite entries of axes that are not bounded are replaced by 0.
        """
        assert self._rate_function is not None
        value = self._rate_function(t, s)
        out = []
        for which, part in (("d/dt", 0), ("d/ds", 1)):
            try:
                arr = np.array(value[part], dtype=float)
            except (TypeError, ValueError, IndexError, KeyError) as exc:
                raise InvalidRegionError(
                    f"bounds_rate(t={t}, s={s}) must return ((dlo/dt, dhi/dt), "
                    f"(dlo/ds, dhi/ds)), got {value!r}"
                ) from exc
            if arr.shape != (2, 6):
                raise InvalidRegionError(
                    f"bounds_rate(t={t}, s={s}): the {which} part must be a (lo, hi) pair "
                    f"of 6 entries each, got shape {arr.shape}"
                )
            rows = arr.tolist()
            if not math.isfinite(sum(rows[0]) + sum(rows[1])):  # some entry is not finite
                # (or the sum overflows: then nothing is replaced and nothing raised)
                bad = ~np.isfinite(arr) & self._bounded_flags[None, :]
                if bad.any():
                    side, i = (int(v[0]) for v in np.nonzero(bad))
                    raise InvalidRegionError(
                        f"bounds_rate(t={t}, s={s}): {which} of {('lo', 'hi')[side]} on axis "
                        f"'{AXIS_NAMES[i]}' must be finite, got {arr[side, i]}"
                    )
                arr = np.where(np.isfinite(arr), arr, 0.0)
            out.append(arr)
        return out[0], out[1]

    def __repr__(self) -> str:
        b = self.bounds() if self._constant is not None else None
        parts = []
        for i, axis in enumerate(AXIS_NAMES):
            kind = self.kinds[i]
            if self.tilt_cone is not None and i in (3, 4):
                if i == 3:
                    parts.append(f"tilt<={self.tilt_cone:g}")
            elif kind is AxisKind.BOUNDED and b is not None:
                parts.append(f"{axis}=[{b.lo[i]:g}, {b.hi[i]:g}]")
            else:
                parts.append(f"{axis}={kind.value}")
        if self.rotation != "rotation_vector":
            parts.append(f"rotation={self.rotation!r}")
        return f"Region({', '.join(parts)})"


def _check_tilt_cone(tilt_cone: object, rotation: str) -> float | None:
    """``tilt_cone`` as a float in ``(0, pi)``, or ``None``.

    Raises:
        InvalidRegionError: Not a number in ``(0, pi)``, or given without the
            swing-twist chart (the rotation vector's rx, ry mix tilt and spin).

    """
    if tilt_cone is None:
        return None
    if rotation != "swing_twist":
        raise InvalidRegionError(
            f"tilt_cone needs rotation='swing_twist' (the rotation vector's rx, ry mix tilt "
            f"and spin), got rotation={rotation!r}"
        )
    try:
        value = float(tilt_cone)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidRegionError(
            f"tilt_cone must be an angle in (0, pi) rad, got {tilt_cone!r}"
        ) from exc
    if isinstance(tilt_cone, bool) or not (0.0 < value < math.pi):
        raise InvalidRegionError(f"tilt_cone must be an angle in (0, pi) rad, got {tilt_cone!r}")
    return value
