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

import bisect
import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from .exceptions import InvalidRegionError
from .region import AXIS_NAMES, Region, axis_index, validate_bounds

INTERPOLATIONS = ("linear", "smooth")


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
        # The knots as floats: evaluated per step in scalar arithmetic (the same numbers).
        self._tables = [
            (i, sk.tolist(), lk.tolist(), hk.tolist()) for i, (sk, lk, hk) in self._knots.items()
        ]
        self._smooth = interpolation == "smooth"

    def __call__(self, t: float, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(lo, hi)`` at path parameter ``s`` (any ``t``)."""
        lo, hi = self.lo.tolist(), self.hi.tolist()
        for i, sk, lk, hk in self._tables:
            seg = self._segment(s, sk)
            lo[i], hi[i] = self._interpolate(s, seg, sk, lk), self._interpolate(s, seg, sk, hk)
        return np.array(lo), np.array(hi)

    def rate(
        self, t: float, s: float
    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Partial derivatives ``((d_t lo, d_t hi), (d_s lo, d_s hi))`` (``bounds_rate``)."""
        d_lo, d_hi = [0.0] * 6, [0.0] * 6
        for i, sk, lk, hk in self._tables:
            seg = self._segment(s, sk)
            d_lo[i], d_hi[i] = self._slope(seg, sk, lk), self._slope(seg, sk, hk)
        return (np.zeros(6), np.zeros(6)), (np.array(d_lo), np.array(d_hi))

    def region(self, rotation: str = "rotation_vector", tilt_cone: float | None = None) -> Region:
        """The :class:`~bfr_qp.region.Region` with these bounds and their exact rates.

        Args:
            rotation: Chart of the rotational axes (see :class:`~bfr_qp.region.Region`).
            tilt_cone: Tilt cone ``theta_max`` (swing-twist chart; ``rx``, ``ry`` free).
        """
        return Region(bounds=self, bounds_rate=self.rate, rotation=rotation, tilt_cone=tilt_cone)

    @staticmethod
    def _segment(s: float, sk: list[float]) -> tuple[int, float] | None:
        """Segment index and ``u`` in ``[0, 1)`` of ``s``, ``None`` outside the knots."""
        if s < sk[0] or s >= sk[-1]:
            return None
        k = bisect.bisect_right(sk, s) - 1
        return k, (s - sk[k]) / (sk[k + 1] - sk[k])

    def _interpolate(
        self, s: float, seg: tuple[int, float] | None, sk: list[float], values: list[float]
    ) -> float:
        first = values[0]
        if first == math.inf or first == -math.inf:
            return first
        if seg is None:
            return first if s < sk[0] else values[-1]
        k, u = seg
        w = u * u * (3.0 - 2.0 * u) if self._smooth else u
        return values[k] + (values[k + 1] - values[k]) * w

    def _slope(self, seg: tuple[int, float] | None, sk: list[float], values: list[float]) -> float:
        first = values[0]
        if first == math.inf or first == -math.inf or seg is None:
            return 0.0
        k, u = seg
        dw = 6.0 * u * (1.0 - u) if self._smooth else 1.0
        return (values[k + 1] - values[k]) * dw / (sk[k + 1] - sk[k])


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
