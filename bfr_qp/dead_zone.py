"""Dead zone (eq. 8), saturation (eq. 11) and the dead-zone limits of eq. 12.

In deviation coordinates (docs/conventions.md, section 3) a bounded axis with bounds ``[lo, hi]``
and saturation limits ``v_lo < 0 < v_hi`` gets the dead zone

    [e_lo, e_hi] = [lo - v_lo / Kp, hi - v_hi / Kp]                       (eq. 12)

so that at ``delta = hi`` the commanded rate ``-Kp (hi - e_hi) + sat(.) = -v_hi + sat(.)``
is ``<= 0`` (and symmetrically at ``lo``): the coordinate cannot leave ``[lo, hi]``.

Bounds that move inwards (docs/theory.md, "Bounds that move"; beyond the paper): with
``r_hi >= 0`` the speed at which ``hi`` closes in and ``r_lo >= 0`` that of ``lo``
(:func:`inward_speeds`), eq. 12 is applied to the bounds shifted inwards by the room
the restoring term needs to follow them, ``lo + r_lo / Kp`` and ``hi - r_hi / Kp``
(:func:`moving_bounds`): at ``delta = hi`` the rate is then ``<= -r_hi``.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import kernel
from .exceptions import DeadZoneError, InvalidParameterError
from .region import AXIS_NAMES


def saturation_limits(
    lo: np.ndarray, hi: np.ndarray, kp: np.ndarray, fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Saturation limits ``v_lo = fraction Kp lo``, ``v_hi = fraction Kp hi``.

    With ``fraction`` in ``(0, 1]`` eq. 12 then always holds and the dead zone is
    ``[(1 - fraction) lo, (1 - fraction) hi]``; an infinite bound gives an infinite limit.
    """
    if not (0.0 < fraction <= 1.0):
        raise DeadZoneError(f"saturation fraction must be in (0, 1], got {fraction!r}")
    return saturation_values(lo, hi, kp, fraction)


@kernel
def saturation_values(
    lo: np.ndarray, hi: np.ndarray, kp: np.ndarray, fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(fraction Kp lo, fraction Kp hi)``: :func:`saturation_limits` without the check."""
    return fraction * kp * lo, fraction * kp * hi


def dead_zone_limits(
    lo: np.ndarray,
    hi: np.ndarray,
    v_lo: np.ndarray,
    v_hi: np.ndarray,
    kp: np.ndarray,
    axes: np.ndarray | None = None,
    t: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Dead-zone limits ``(e_lo, e_hi)`` of eq. 12 for the bounded axes.

    Args:
        lo: Lower bounds of the bounded axes.
        hi: Upper bounds of the bounded axes.
        v_lo: Lower saturation limits (< 0).
        v_hi: Upper saturation limits (> 0).
        kp: Gains ``Kp`` of the bounded axes (> 0).
        axes: Indices ``0..5`` of these axes, for error messages.
        t: Time of these bounds, for error messages (time-varying regions).

    Raises:
        DeadZoneError: ``v_lo >= 0``, ``v_hi <= 0`` or ``hi - lo < (v_hi - v_lo) / Kp``.

    """
    lo, hi, v_lo, v_hi, kp = (np.asarray(a, dtype=float) for a in (lo, hi, v_lo, v_hi, kp))
    e_lo, e_hi, k, narrow = dead_zone_limit_values(lo, hi, v_lo, v_hi, kp)
    if k >= 0 and not narrow:
        raise DeadZoneError(
            f"{_names(lo, axes, t)[k]}: saturation limits need v_lo < 0 < v_hi, "
            f"got v_lo={v_lo[k]}, v_hi={v_hi[k]}"
        )
    if k >= 0:
        raise DeadZoneError(
            f"{_names(lo, axes, t)[k]}: bounds [{lo[k]}, {hi[k]}] are narrower than "
            f"(v_hi - v_lo)/Kp = ({v_hi[k]} - {v_lo[k]})/{kp[k]}; eq. 12 cannot hold "
            "the bound: widen the bounds, lower the saturation limits or raise Kp"
        )
    return e_lo, e_hi


@kernel
def dead_zone_limit_values(
    lo: np.ndarray, hi: np.ndarray, v_lo: np.ndarray, v_hi: np.ndarray, kp: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """``(e_lo, e_hi, k, narrow)``: eq. 12, and the first entry ``k`` it fails on (or -1).

    ``narrow`` tells how entry ``k`` fails: ``False`` when ``v_lo < 0 < v_hi`` does not
    hold (checked on every entry first, NaN fails it), ``True`` when ``e_lo > e_hi``
    (beyond ``1e-15``). An infinite bound keeps its dead-zone limit infinite (eq. 12 at
    infinity).
    """
    n = lo.size
    for k in range(n):
        if not v_lo[k] < 0.0 < v_hi[k]:
            return np.zeros(n), np.zeros(n), k, False
    e_lo, e_hi = np.empty(n), np.empty(n)
    for k in range(n):
        a, b = lo[k], hi[k]
        e_lo[k] = a if math.isinf(a) else a - v_lo[k] / kp[k]
        e_hi[k] = b if math.isinf(b) else b - v_hi[k] / kp[k]
    for k in range(n):
        if e_lo[k] > e_hi[k] + 1e-15:
            return e_lo, e_hi, k, True
    return e_lo, e_hi, -1, False


def _names(lo: np.ndarray, axes: np.ndarray | None, t: float | None) -> list[str]:
    """``axis 'z'`` (with `` at t=... s`` when a time is given) for each axis, for messages."""
    names = [AXIS_NAMES[i] for i in axes] if axes is not None else [str(i) for i in range(len(lo))]
    when = "" if t is None else f" at t={t:.6g} s"
    return [f"axis '{name}'{when}" for name in names]


@kernel
def inward_speeds(
    lo: np.ndarray,
    hi: np.ndarray,
    lo_rate: np.ndarray,
    hi_rate: np.ndarray,
    lo_next: np.ndarray,
    hi_next: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Speeds ``(r_lo, r_hi) >= 0`` at which the bounds close in over a step.

    Each is the faster of the bound's inward rate at ``t`` (``d lo / dt``, ``-d hi / dt``)
    and its mean inward rate over the step (``(lo_next - lo) / dt``,
    ``(hi - hi_next) / dt``); 0 for a bound that widens, stays or is infinite. The
    first makes eq. 12 hold the bound in continuous time, the second makes an Euler
    step from inside land inside the bound of ``t + dt`` (docs/theory.md, "Bounds that
    move").
    """
    n = lo.size
    r_lo, r_hi = np.empty(n), np.empty(n)
    for k in range(n):
        r_lo[k] = _speed(lo_rate[k], lo[k], lo_next[k], dt)
        r_hi[k] = _speed(-hi_rate[k], hi_next[k], hi[k], dt)  # inward: hi - hi_next
    return r_lo, r_hi


@kernel
def _speed(rate: float, start: float, end: float, dt: float) -> float:
    """``max(rate, (end - start) / dt, 0)`` for finite ``start``, ``end``; else 0."""
    if not (-math.inf < start < math.inf and -math.inf < end < math.inf):
        return 0.0
    return _maximum(_maximum(rate, (end - start) / dt), 0.0) + 0.0  # + 0.0: no -0.0


@kernel
def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN wins, ``a`` on a tie)."""
    return a if a >= b or a != a else b


def moving_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    r_lo: np.ndarray,
    r_hi: np.ndarray,
    kp: np.ndarray,
    axes: np.ndarray | None = None,
    t: float | None = None,
    saturation: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo + r_lo / Kp, hi - r_hi / Kp)`` that eq. 12 is applied to.

    Checks the feasibility condition of docs/theory.md, "Bounds that move": with a
    saturation *fraction* (``saturation=None``, limits ``a Kp`` times the shifted
    bounds) each bound must close in slower than ``Kp`` times its distance from the
    nominal, ``r_hi < Kp hi`` and ``r_lo < Kp |lo|``; with given limits
    ``(v_lo, v_hi)`` the room must cover them, ``r_lo + r_hi <= Kp (hi - lo) - (v_hi -
    v_lo)`` (:func:`shifted_bounds`).

    Args:
        lo: Lower bounds at ``t``.
        hi: Upper bounds at ``t``.
        r_lo: Inward speed of ``lo`` (:func:`inward_speeds`).
        r_hi: Inward speed of ``hi``.
        kp: Gains ``Kp``.
        axes: Indices ``0..5`` of these axes, for error messages.
        t: Time, for error messages.
        saturation: Given saturation limits ``(v_lo, v_hi)``, or ``None`` for a fraction.

    Raises:
        DeadZoneError: A bound closing in faster than the condition allows; the message
            names the axis, the time and both speeds.

    """
    lo, hi, r_lo, r_hi, kp = (np.asarray(a, dtype=float) for a in (lo, hi, r_lo, r_hi, kp))
    given = saturation is not None
    v_lo, v_hi = (np.zeros(lo.size), np.zeros(lo.size)) if saturation is None else saturation
    v_lo, v_hi = np.asarray(v_lo, dtype=float), np.asarray(v_hi, dtype=float)
    lo_s, hi_s, k, side = shifted_bounds(lo, hi, r_lo, r_hi, kp, v_lo, v_hi, given)
    names = _names(lo, axes, t) if k >= 0 else []
    if side == 1 or side == 2:
        name, bound, speed = ("upper", hi[k], r_hi[k]) if side == 1 else ("lower", lo[k], r_lo[k])
        raise DeadZoneError(
            f"{names[k]}: the {name} bound {bound:.6g} closes in at "
            f"{speed:.6g}/s, not slower than Kp |bound| = {kp[k] * abs(bound):.6g}/s; "
            "the law cannot hold it (docs/theory.md, 'Bounds that move'): raise "
            "Kp or slow the bound"
        )
    if side == 3:
        room = kp[k] * (hi[k] - lo[k]) - float(v_hi[k] - v_lo[k])
        raise DeadZoneError(
            f"{names[k]}: the bounds [{lo[k]:.6g}, {hi[k]:.6g}] close in at "
            f"{r_lo[k] + r_hi[k]:.6g}/s together, faster than Kp (hi - lo) - "
            f"(v_hi - v_lo) = {room:.6g}/s; the law cannot hold them (docs/theory.md, "
            "'Bounds that move'): raise Kp, lower the saturation limits or slow the bounds"
        )
    return lo_s, hi_s


@kernel
def shifted_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    r_lo: np.ndarray,
    r_hi: np.ndarray,
    kp: np.ndarray,
    v_lo: np.ndarray,
    v_hi: np.ndarray,
    given: bool,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """``(lo + r_lo / Kp, hi - r_hi / Kp, k, side)``: :func:`moving_bounds` without messages.

    ``k`` is the first entry that breaks the feasibility condition (-1: none) and
    ``side`` how: 1 the upper bound, 2 the lower one (saturation fraction; the upper
    bound is checked first), 3 the pair against the given limits ``v_lo``, ``v_hi``
    (``given``); 0 when none breaks it.
    """
    lo_s = lo + r_lo / kp
    hi_s = hi - r_hi / kp
    for k in range(lo.size):
        if not given:
            if r_hi[k] > 0.0 and not (hi_s[k] * hi[k] > 0.0):
                return lo_s, hi_s, k, 1
            if r_lo[k] > 0.0 and not (lo_s[k] * lo[k] > 0.0):
                return lo_s, hi_s, k, 2
        else:
            room = kp[k] * (hi[k] - lo[k]) - (v_hi[k] - v_lo[k])
            if r_lo[k] + r_hi[k] > 0.0 and not r_lo[k] + r_hi[k] <= room:
                return lo_s, hi_s, k, 3
    return lo_s, hi_s, -1, 0


@kernel
def moving_limits(
    lo: np.ndarray,
    hi: np.ndarray,
    lo_rate: np.ndarray,
    hi_rate: np.ndarray,
    lo_next: np.ndarray,
    hi_next: np.ndarray,
    kp: np.ndarray,
    fraction: float,
    v_lo: np.ndarray,
    v_hi: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """``(v_lo, v_hi, e_lo, e_hi, ok)`` of eqs. 10 and 12 for bounds that move.

    :func:`inward_speeds`, then (when a bound closes in) eq. 12 on the bounds of
    :func:`shifted_bounds`, with saturation limits ``fraction Kp`` times them
    (:func:`saturation_limits`; ``fraction <= 0``: the given ``v_lo``, ``v_hi``).
    ``ok`` is ``False`` when a condition of :func:`moving_bounds` or
    :func:`dead_zone_limits` fails: those then say which, with the message.
    """
    r_lo, r_hi = inward_speeds(lo, hi, lo_rate, hi_rate, lo_next, hi_next, dt)
    given = fraction <= 0.0
    lo_s, hi_s = lo.copy(), hi.copy()
    if np.any(r_lo != 0.0) or np.any(r_hi != 0.0):
        lo_s, hi_s, k, _ = shifted_bounds(lo, hi, r_lo, r_hi, kp, v_lo, v_hi, given)
        if k >= 0:
            return lo_s, hi_s, lo_s, hi_s, False
    s_lo, s_hi = v_lo.copy(), v_hi.copy()
    if not given:
        s_lo, s_hi = saturation_values(lo_s, hi_s, kp, fraction)
    e_lo, e_hi, k, _ = dead_zone_limit_values(lo_s, hi_s, s_lo, s_hi, kp)
    return s_lo, s_hi, e_lo, e_hi, k < 0


def dead_zone(x: np.ndarray, e_lo: np.ndarray, e_hi: np.ndarray) -> np.ndarray:
    """Eq. 8: ``x - e_hi`` above ``e_hi``, ``x - e_lo`` below ``e_lo``, 0 in between.

    :func:`dead_zone_values` after :func:`check_not_nan`.

    Raises:
        InvalidParameterError: ``x`` holds NaN (it is neither inside nor outside).
    """
    x = np.asarray(x, dtype=float)
    check_not_nan(x)
    return dead_zone_values(x, np.asarray(e_lo, dtype=float), np.asarray(e_hi, dtype=float))


def check_not_nan(x: np.ndarray) -> None:
    """Raise :class:`InvalidParameterError` if ``x`` holds NaN (the dead zone's input)."""
    values = x.tolist()
    total = sum(values)  # NaN if an entry is (or if +inf meets -inf: then look closer)
    if total != total and any(v != v for v in values):
        raise InvalidParameterError(f"dead_zone: x must not be NaN, got {x!r}")


@kernel
def dead_zone_values(x: np.ndarray, e_lo: np.ndarray, e_hi: np.ndarray) -> np.ndarray:
    """Eq. 8 as ``x - clip(x, e_lo, e_hi)`` (``e_lo <= e_hi``), which is exactly it (no checks)."""
    return x - np.minimum(np.maximum(x, e_lo), e_hi)


def saturate(a: np.ndarray, a_min: np.ndarray, a_max: np.ndarray) -> np.ndarray:
    """Eq. 11: ``a`` clipped to ``[a_min, a_max]`` (array-likes of broadcastable shapes).

    :func:`saturate_values` on float arrays.
    """
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a, a_min, a_max)))
    shape = arrays[0].shape
    flat = [np.ascontiguousarray(x).reshape(-1) for x in arrays]
    return saturate_values(*flat).reshape(shape)


@kernel
def saturate_values(a: np.ndarray, a_min: np.ndarray, a_max: np.ndarray) -> np.ndarray:
    """Eq. 11 on float vectors of one shape: ``a`` clipped to ``[a_min, a_max]``."""
    return np.minimum(np.maximum(a, a_min), a_max)


#: How :func:`clip_secondary` brings ``xdot_A`` within its limits: ``"axis"`` is eq. 11
#: (each entry clipped alone), ``"direction"`` one common factor (beyond the paper).
SECONDARY_CLIPS = ("axis", "direction")


def check_secondary_clip(mode: object) -> str:
    """``mode`` if it is one of :data:`SECONDARY_CLIPS` (see :func:`clip_secondary`).

    Raises:
        InvalidParameterError: Any other value.
    """
    if mode not in SECONDARY_CLIPS:
        raise InvalidParameterError(
            f"secondary_clip must be one of {SECONDARY_CLIPS}, got {mode!r}"
        )
    return str(mode)


@kernel
def direction_scale(a: np.ndarray, a_min: np.ndarray, a_max: np.ndarray) -> float:
    """Largest ``c`` in ``[0, 1]`` with ``a_min <= c a <= a_max`` (``a_min < 0 < a_max``).

    The direction-preserving alternative to eq. 11 (docs/theory.md, "Direction-preserving
    saturation"; beyond the paper): ``c a`` stays parallel to ``a`` and inside the limits
    of eq. 12, entry by entry, because ``0`` is inside them.
    """
    safe = np.where(a == 0.0, 1.0, a)  # a = 0 is inside the limits: ratio 1
    ratio = np.where(a > a_max, a_max / safe, np.where(a < a_min, a_min / safe, 1.0))
    c = min(np.min(ratio), 1.0) if ratio.size else 1.0
    return min(max(c, 0.0), 1.0)


@kernel
def clip_secondary(a: np.ndarray, a_min: np.ndarray, a_max: np.ndarray, mode: str) -> np.ndarray:
    """``xdot_A`` of the bounded rows within ``[a_min, a_max]``: eq. 11 or one common scale.

    Args:
        a: Unclipped ``xdot_A`` on the bounded coordinates (eq. 9).
        a_min: Lower saturation limits ``v_lo`` (< 0).
        a_max: Upper saturation limits ``v_hi`` (> 0).
        mode: ``"axis"`` (eq. 11, :func:`saturate_values`) or ``"direction"``
            (``direction_scale(a) * a``).

    """
    if mode == "direction":
        return direction_scale(a, a_min, a_max) * a
    return saturate_values(a, a_min, a_max)
