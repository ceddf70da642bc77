"""Bounds of region A given at path-parameter knots (docs/conventions.md, section 8).

A task often states its tolerances per stretch of the path: the standoff of a weld
narrows where the seam passes a fixture, the tilt of a spray gun near an edge.
:class:`KnotBounds` takes, for some bounded axes, the bounds at knots ``s_0 < s_1 <
... < s_n`` of the path parameter and interpolates between them, piecewise linearly or
smoothly (``3 u^2 - 2 u^3`` between neighbouring knots: continuous rate, zero at the
knots); outside the knots the end values hold. Both interpolations stay between the
neighbouring knot values, so bounds valid at the knots are valid everywhere. It supplies
the exact rate ``d_s`` of the bounds, which :class:`~bfr_qp.region.Region` uses as
``bounds_rate``.

Example:
    >>> bounds = KnotBounds(
    ...     lo=[0, 0, -0.004, -0.2, -0.2, -np.inf], hi=[0, 0, 0.004, 0.2, 0.2, np.inf],
    ...     knots={"z": ([0.0, 0.4, 0.5, 1.0], [-0.004, -0.004, -0.0015, -0.0015],
    ...                  [0.004, 0.004, 0.0015, 0.0015])},
    ...     interpolation="smooth",
    ... )
    >>> region = bounds.region()
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from .compiled import kernel
from .exceptions import InvalidRegionError
from .region import AXIS_NAMES, Region, axis_index, bounds_hold, validate_bounds

INTERPOLATIONS = ("linear", "smooth")
_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)
_ZERO26 = np.zeros((2, 6))
_ZERO26.setflags(write=False)


class KnotBounds:
    """Bounds ``(t, s) -> (lo, hi)`` interpolated in ``s`` between knots; constant in ``t``.

    Args:
        lo: Six lower bounds (entries of axes with knots are ignored).
        hi: Six upper bounds, likewise.
        knots: Per bounded axis (name or index): ``(s, lo, hi)``, three sequences of the
            same length >= 2, ``s`` strictly increasing in ``[0, 1]``; at every knot
            ``lo <= 0 <= hi`` and ``lo < hi``; a side infinite at one knot must be
            infinite at all of them.
        interpolation: ``"linear"`` or ``"smooth"``.

    Raises:
        InvalidRegionError: On any invalid entry; the message names the axis and the entry.

    """

    def __init__(
        self,
        lo: ArrayLike,
        hi: ArrayLike,
        knots: Mapping[str, tuple[ArrayLike, ArrayLike, ArrayLike]]
        | Mapping[int, tuple[ArrayLike, ArrayLike, ArrayLike]],
        interpolation: str = "linear",
    ):
        if interpolation not in INTERPOLATIONS:
            raise InvalidRegionError(
                f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}"
            )
        self.interpolation = interpolation
        self._knots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for axis, table in knots.items():
            i = axis_index(axis)
            self._knots[i] = _check_knots(AXIS_NAMES[i], table)
        try:
            base_lo = np.array(lo, dtype=float).reshape(-1)
            base_hi = np.array(hi, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidRegionError("lo and hi must be six numbers each") from exc
        if base_lo.shape != (6,) or base_hi.shape != (6,):
            raise InvalidRegionError("lo and hi must be six numbers each")
        for i, (_, lk, hk) in self._knots.items():  # a knotted axis: its first knot
            base_lo[i], base_hi[i] = lk[0], hk[0]
        base = validate_bounds(base_lo, base_hi)
        self.lo, self.hi = base.lo, base.hi
        # The knots packed for knot_values_into: rows s, lo, hi of every knotted axis one
        # after the other; per axis (index, first column, end column).
        self._base = np.stack([self.lo, self.hi])
        self._packed = np.concatenate([np.stack(table) for table in self._knots.values()], axis=1)
        ends = np.cumsum([table[0].size for table in self._knots.values()])
        self._layout = np.array(
            [[i, end - sk.size, end] for (i, (sk, _, _)), end in zip(self._knots.items(), ends)],
            dtype=np.int64,
        ).reshape(-1, 3)
        self._smooth = interpolation == "smooth"
        self._last: tuple[float, np.ndarray] | None = None  # (s, knot_values_into at s)
        # checked_bounds' next output buffer (never handed out until filled with new
        # values), and the values it compares against (NaN: none yet).
        self._spare = np.empty((4, 6))
        self._unset = np.full((4, 6), np.nan)
        self._unset.setflags(write=False)
        # (values, (lo, hi), kinds, a, b): the last values checked_bounds gave, their
        # views, the kinds they passed, and the stretch a <= s < b of equal knots they
        # hold on (NaN: none); flat_interval's output buffer.
        self._given: tuple[np.ndarray, tuple[np.ndarray, np.ndarray], Any, float, float] | None
        self._given = None
        self._flat = np.empty(2)
        self._slopes: tuple[np.ndarray, np.ndarray] | None = None  # (values, values[2:])

    def _values(self, s: float) -> np.ndarray:
        """:func:`knot_values_into` at ``s`` (read-only); the last ``s`` is not evaluated again."""
        last = self._last
        if last is not None and last[0] == s:
            return last[1]
        values = np.empty((4, 6))
        knot_values_into(float(s), self._base, self._packed, self._layout, self._smooth, values)
        values.setflags(write=False)
        self._last = (s, values)
        return values

    def checked_bounds(
        self, t: float, s: float, kinds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The bounds of ``self(t, s)`` if they pass :func:`~bfr_qp.region.bounds_hold` with ``kinds``.

        :class:`~bfr_qp.region.Region` validates every evaluation of its bounds function
        (docs/conventions.md, section 2); this gives it the same arrays as ``self(t, s)``
        (read-only, never changed afterwards) and the check's outcome from one kernel
        call, :func:`knot_bounds_into`. Where the knots give the same values (bounds
        and rates) as those it gave last (a stretch of constant bounds), the same
        arrays are given again; within the stretch of equal knots those lie on
        (:func:`flat_interval`), for the same ``kinds``, without a kernel call. ``None``
        when they do not pass: the region then validates ``self(t, s)`` itself, naming
        what is wrong.
        """
        given = self._given
        if given is not None and given[2] is kinds and given[3] <= s < given[4]:
            self._last = (s, given[0])  # the same values (a stretch of equal knots)
            return given[1]
        last = self._last
        flat = self._flat
        if last is not None and last[0] == s:
            values = last[1]
            holds = bounds_hold(values[0], values[1], kinds)
            flat[:] = math.nan  # (not known here)
        else:
            values, before = self._spare, self._unset if last is None else last[1]
            args = (self._base, self._packed, self._layout, self._smooth)
            found = knot_bounds_into(float(s), *args, kinds, values, before, flat)
            if found == _SAME:
                values = before  # (the spare stays spare)
            else:
                values.setflags(write=False)
                self._spare = np.empty((4, 6))
            holds = found != _FAILS
            self._last = (s, values)
        if not holds:
            return None
        pair = (values[0], values[1]) if given is None or given[0] is not values else given[1]
        self._given = (values, pair, kinds, float(flat[0]), float(flat[1]))
        return pair

    def __call__(self, t: float, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(lo, hi)`` at path parameter ``s`` (any ``t``), read-only arrays."""
        values = self._values(s)
        return values[0], values[1]

    def rate(
        self, t: float, s: float
    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Partial derivatives ``((d_t lo, d_t hi), (d_s lo, d_s hi))`` (``bounds_rate``).

        The ``d_s`` pair comes from the same evaluation of the knots as the bounds at
        ``s`` (read-only arrays).
        """
        values = self._values(s)
        return (_ZERO6, _ZERO6), (values[2], values[3])

    def partial_derivatives(self, t: float, s: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`rate` as two read-only (2, 6) arrays, rows lo, hi: ``d_t`` (0) and ``d_s``.

        What :meth:`~bfr_qp.region.Region.bound_rates` takes when :meth:`rate` is the
        region's ``bounds_rate`` (no conversion of the pairs). The same values (a
        stretch of equal knots, :meth:`checked_bounds`) give the same ``d_s`` array.
        """
        values = self._values(s)
        kept = self._slopes
        if kept is None or kept[0] is not values:
            kept = self._slopes = (values, values[2:])
        return _ZERO26, kept[1]

    def region(self, rotation: str = "rotation_vector", tilt_cone: float | None = None) -> Region:
        """The :class:`~bfr_qp.region.Region` with these bounds and their exact rates.

        Args:
            rotation: Chart of the rotational axes (see :class:`~bfr_qp.region.Region`).
            tilt_cone: Tilt cone ``theta_max`` (swing-twist chart; ``rx``, ``ry`` free).
        """
        return Region(bounds=self, bounds_rate=self.rate, rotation=rotation, tilt_cone=tilt_cone)


@kernel
def knot_values_into(
    s: float,
    base: np.ndarray,
    packed: np.ndarray,
    layout: np.ndarray,
    smooth: bool,
    out: np.ndarray,
) -> None:
    """Bounds and their ``d_s`` at ``s`` from knots into ``out`` (4, 6): rows lo, hi, d_s lo, d_s hi (a kernel).

    ``base`` (2, 6) holds the bounds of the axes without knots; ``packed`` (3, n) the
    knots ``s``, ``lo``, ``hi`` of every knotted axis, axis ``a`` in the columns
    ``layout[a, 1]`` to ``layout[a, 2]`` of ``packed`` for the axis index ``layout[a, 0]``.
    Between neighbouring knots ``s_k <= s < s_k+1``, with ``u = (s - s_k) / (s_k+1 - s_k)``,
    a value is ``v_k + (v_k+1 - v_k) w`` with ``w = u`` (linear) or ``u^2 (3 - 2 u)``
    (smooth), its slope ``(v_k+1 - v_k) w' / (s_k+1 - s_k)``; outside the knots the end
    values hold with slope 0, and an infinite side stays infinite with slope 0 (the
    module docstring).
    """
    out[:, :] = 0.0
    out[0, :] = base[0]
    out[1, :] = base[1]
    for a in range(layout.shape[0]):
        i, first, end = layout[a, 0], layout[a, 1], layout[a, 2]
        inside = packed[0, first] <= s < packed[0, end - 1]
        k = first
        while inside and packed[0, k + 1] <= s:
            k += 1
        width = packed[0, k + 1] - packed[0, k]
        u = (s - packed[0, k]) / width
        w = u * u * (3.0 - 2.0 * u) if smooth else u
        dw = 6.0 * u * (1.0 - u) if smooth else 1.0
        for side in range(2):
            v = packed[1 + side]
            if v[first] == math.inf or v[first] == -math.inf:
                out[side, i] = v[first]
            elif not inside:
                out[side, i] = v[first] if s < packed[0, first] else v[end - 1]
            else:
                out[side, i] = v[k] + (v[k + 1] - v[k]) * w
                out[2 + side, i] = (v[k + 1] - v[k]) * dw / width


_FAILS, _NEW, _SAME = 0, 1, 2  # knot_bounds_into's outcomes


@kernel
def knot_bounds_into(
    s: float,
    base: np.ndarray,
    packed: np.ndarray,
    layout: np.ndarray,
    smooth: bool,
    kinds: np.ndarray,
    out: np.ndarray,
    before: np.ndarray,
    flat: np.ndarray,
) -> int:
    """:func:`knot_values_into`, its :func:`~bfr_qp.region.bounds_hold` and a comparison (a kernel).

    Returns 0 when the bounds in ``out`` do not pass ``bounds_hold`` with ``kinds``; 1
    when they do; 2 when they do and every entry of ``out`` (4, 6) equals ``before``'s
    (the values of an earlier evaluation; a NaN entry never equals). ``flat`` (2,)
    gets :func:`flat_interval` at ``s``.
    """
    knot_values_into(s, base, packed, layout, smooth, out)
    flat_interval(s, packed, layout, flat)
    if not bounds_hold(out[0], out[1], kinds):
        return 0
    for r in range(4):
        for i in range(6):
            if out[r, i] != before[r, i]:
                return 1
    return 2


@kernel
def flat_interval(s: float, packed: np.ndarray, layout: np.ndarray, out: np.ndarray) -> None:
    """The stretch ``out[0] <= s' < out[1]`` around ``s`` where the knots give the same values (a kernel).

    Per knotted axis (``packed``, ``layout`` as in :func:`knot_values_into`) the
    segment that holds ``s``: before the first knot, ``s_k <= s < s_k+1``, or from the
    last knot on; on it the axis' bounds are constant (slope 0) when both sides are
    constant there (outside the knots always; between knots when ``v_k == v_k+1`` on
    each side, an infinite side included), since ``v_k + (v_k+1 - v_k) w = v_k`` for
    every ``w``. ``out`` is the intersection of those segments, or NaN (no such stretch)
    when an axis' bounds change on its segment or ``s`` is NaN.
    """
    a, b = -math.inf, math.inf
    if not s == s:
        a = b = math.nan
    for ax in range(layout.shape[0] if s == s else 0):
        first, end = layout[ax, 1], layout[ax, 2]
        if s < packed[0, first]:
            b = min(b, packed[0, first])
        elif s >= packed[0, end - 1]:
            a = max(a, packed[0, end - 1])
        else:
            k = first
            while packed[0, k + 1] <= s:
                k += 1
            same = packed[1, k] == packed[1, k + 1] and packed[2, k] == packed[2, k + 1]
            if not same:
                a = b = math.nan
                break
            a, b = max(a, packed[0, k]), min(b, packed[0, k + 1])
    out[0], out[1] = a, b


def _check_knots(name: str, table: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate one axis' ``(s, lo, hi)`` knots; messages name the axis and the entry."""
    where = f"axis '{name}' knots"
    try:
        s, lo, hi = (np.array(v, dtype=float).reshape(-1) for v in cast(Sequence[Any], table))
    except (TypeError, ValueError) as exc:
        raise InvalidRegionError(f"{where}: need (s, lo, hi), three lists of numbers") from exc
    if not (s.size == lo.size == hi.size) or s.size < 2:
        raise InvalidRegionError(
            f"{where}: s, lo and hi need the same length >= 2, got {s.size}, {lo.size}, {hi.size}"
        )
    if not np.all(np.isfinite(s)) or s[0] < 0.0 or s[-1] > 1.0 or np.any(np.diff(s) <= 0.0):
        raise InvalidRegionError(
            f"{where}: s must increase strictly within [0, 1], got {s.tolist()}"
        )
    for side, values in (("lo", lo), ("hi", hi)):
        if np.any(np.isnan(values)):
            raise InvalidRegionError(f"{where}: {side} must not be NaN, got {values.tolist()}")
        if np.any(np.isinf(values)) and not np.all(values == values[0]):
            raise InvalidRegionError(
                f"{where}: {side} infinite at one knot must be the same infinity at every "
                f"knot, got {values.tolist()}"
            )
    for k in range(s.size):
        if not (lo[k] <= 0.0 <= hi[k]) or not lo[k] < hi[k]:
            raise InvalidRegionError(
                f"{where}: at s={s[k]} need lo <= 0 <= hi and lo < hi, got [{lo[k]}, {hi[k]}]"
            )
    if np.all(np.isinf(lo)) and np.all(np.isinf(hi)):
        raise InvalidRegionError(f"{where}: a bounded axis needs a finite side")
    return s, lo, hi
