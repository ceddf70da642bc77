"""Nominal paths ``x_d(s)`` (the paper's eq. 3) with their timing ``s(t)``.

A :class:`NominalPath` combines a position curve ``p_d(s)``, an orientation curve
``R_d(s)`` and a time scaling ``s(t)`` on ``[0, duration]``. Sampling it at time ``t``
gives a :class:`NominalPose`: pose, world linear velocity ``v_d`` and world angular
velocity ``w_d``, the feedforward terms of the deviation rate (docs/conventions.md, section 1).
"""

from __future__ import annotations

import abc
import bisect
import math
import struct
from collections.abc import Sequence
from typing import Any, NamedTuple, cast

import numpy as np

from . import so3
from ._validation import as_finite_array, as_positive_float, as_rotation_matrix
from .compiled import kernel
from .exceptions import InvalidPathError

_TIME_TOLERANCE = 1e-9


def _read_only(arr: np.ndarray) -> np.ndarray:
    """``arr`` made read-only: curves return it to every caller without copying it."""
    arr.setflags(write=False)
    return arr


def _shared(arr: np.ndarray) -> np.ndarray:
    """A curve's ``arr``, read-only: the library's curves' (already so) as is, others copied."""
    return _read_only(arr.copy()) if arr.flags.writeable else arr


_PACK3 = struct.Struct("3d").pack
_FLOAT = np.dtype(np.float64)
_FROM_BYTES = np.frombuffer


def _frozen3(x: float, y: float, z: float) -> np.ndarray:
    """A new read-only float array ``[x, y, z]``.

    Read-only from the start (an array over immutable bytes): about half the cost of
    ``np.array`` followed by ``setflags``, a sample's largest share.
    """
    return _FROM_BYTES(_PACK3(x, y, z))


def _scaled(arr: np.ndarray, k: float) -> np.ndarray:
    """``arr * k``, read-only (for a 3-vector entry by entry in floats: the same numbers)."""
    if type(arr) is np.ndarray and arr.dtype is _FLOAT and arr.shape == (3,):
        x, y, z = arr.tolist()
        return _frozen3(x * k, y * k, z * k)
    return _read_only(arr * k)


_ZERO3 = _read_only(np.zeros(3))


class NominalPose(NamedTuple):
    """Nominal pose on the path at one instant.

    Attributes:
        t: Time in s.
        s: Path parameter in [0, 1].
        R: World rotation of the nominal frame, ``R_d``.
        p: World position of the nominal frame, ``p_d`` (m).
        v: World linear velocity ``v_d`` (m/s).
        w: World angular velocity ``w_d`` (rad/s).

    """

    t: float
    s: float
    R: np.ndarray
    p: np.ndarray
    v: np.ndarray
    w: np.ndarray


_new_pose = tuple.__new__  # NominalPose's fields as a tuple: its __new__ without the call


class TimeScaling(abc.ABC):
    """Maps time ``t`` in ``[0, duration]`` to the path parameter ``s`` in ``[0, 1]``."""

    def __init__(self, duration: float):
        self.duration = as_positive_float(duration, "duration", InvalidPathError)

    @abc.abstractmethod
    def evaluate(self, t: float) -> tuple[float, float]:
        """Return ``(s, ds/dt)`` at time ``t``."""


class LinearTiming(TimeScaling):
    """Constant speed: ``s = t / duration``."""

    def evaluate(self, t: float) -> tuple[float, float]:
        """Return ``(s, ds/dt)`` at time ``t``."""
        return t / self.duration, 1.0 / self.duration


class MinimumJerkTiming(TimeScaling):
    """Quintic ``s = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / duration``: starts and ends at rest."""

    def evaluate(self, t: float) -> tuple[float, float]:
        """Return ``(s, ds/dt)`` at time ``t``."""
        u = t / self.duration
        s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        ds = 30.0 * u**2 * (1.0 - u) ** 2 / self.duration
        return s, ds


class PositionCurve(abc.ABC):
    """Position ``p_d(s)`` of the nominal frame, ``s`` in ``[0, 1]``."""

    @abc.abstractmethod
    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), dp_d/ds)``."""

    def sample(self, s: float, sdot: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), dp_d/ds * sdot)``, read-only: the position and its velocity.

        :meth:`evaluate`'s numbers (``dp_d/ds * sdot`` entry by entry); a curve may
        compute them more directly (:class:`Line`).
        """
        p, dp = self.evaluate(s)
        return _shared(p), _scaled(dp, sdot)

    def position_at(self, s: float) -> np.ndarray:
        """Return ``p_d(s)``, read-only (:meth:`evaluate`'s, without the derivative)."""
        return _shared(self.evaluate(s)[0])


class OrientationCurve(abc.ABC):
    """Orientation ``R_d(s)`` of the nominal frame, ``s`` in ``[0, 1]``."""

    @abc.abstractmethod
    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(R_d(s), w_s)`` with ``w_s`` the world angular velocity per unit ``s``."""

    def sample(self, s: float, sdot: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(R_d(s), w_s * sdot)``, read-only: the rotation and its world angular velocity.

        :meth:`evaluate`'s numbers (``w_s * sdot`` entry by entry; a ``w_s`` that is the
        shared zero vector as it is).
        """
        R, w_s = self.evaluate(s)
        return _shared(R), w_s if w_s is _ZERO3 else _scaled(w_s, sdot)

    def rotation_at(self, s: float) -> np.ndarray:
        """Return ``R_d(s)``, read-only (:meth:`evaluate`'s, without the angular velocity)."""
        return _shared(self.evaluate(s)[0])


class FixedPoint(PositionCurve):
    """A position that does not move."""

    def __init__(self, point: Sequence[float] | np.ndarray):
        self.point = _read_only(as_finite_array(point, "point", (3,), InvalidPathError))

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), dp_d/ds)`` (read-only arrays, shared between calls)."""
        return self.point, _ZERO3


class Line(PositionCurve):
    """Straight segment from ``start`` to ``end``."""

    def __init__(self, start: Sequence[float] | np.ndarray, end: Sequence[float] | np.ndarray):
        self.start = as_finite_array(start, "start", (3,), InvalidPathError)
        self.end = as_finite_array(end, "end", (3,), InvalidPathError)
        self._d = _read_only(self.end - self.start)
        self._scalars = (*self.start.tolist(), *self._d.tolist())

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), dp_d/ds)`` (read-only; ``dp_d/ds`` shared between calls)."""
        return self.position_at(s), self._d

    def sample(self, s: float, sdot: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), (end - start) * sdot)``, read-only (entry by entry in floats)."""
        _, _, _, dx, dy, dz = self._scalars
        return self.position_at(s), _frozen3(dx * sdot, dy * sdot, dz * sdot)

    def position_at(self, s: float) -> np.ndarray:
        """Return ``p_d(s) = start + s (end - start)``, read-only, in scalar arithmetic."""
        x, y, z, dx, dy, dz = self._scalars
        return _frozen3(x + s * dx, y + s * dy, z + s * dz)


class _ScalarCurve(PositionCurve):
    """A position curve computed in scalar arithmetic: :meth:`_point` gives six floats.

    :meth:`evaluate`, :meth:`sample` and :meth:`position_at` build their arrays from
    ``p_d(s)`` and ``dp_d/ds`` as floats, with no numpy per sample.
    """

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), dp_d/ds)`` (``p_d`` read-only)."""
        x, y, z, dx, dy, dz = self._point(s)
        return _frozen3(x, y, z), np.array([dx, dy, dz])

    def sample(self, s: float, sdot: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(p_d(s), dp_d/ds * sdot)``, read-only (:meth:`evaluate`'s, entry by entry)."""
        x, y, z, dx, dy, dz = self._point(s)
        return _frozen3(x, y, z), _frozen3(dx * sdot, dy * sdot, dz * sdot)

    def position_at(self, s: float) -> np.ndarray:
        """Return ``p_d(s)``, read-only (:meth:`evaluate`'s, without the derivative)."""
        x, y, z, _, _, _ = self._point(s)
        return _frozen3(x, y, z)

    @abc.abstractmethod
    def _point(self, s: float) -> tuple[float, float, float, float, float, float]:
        """``p_d(s)`` and ``dp_d/ds`` as six floats."""


class Circle(_ScalarCurve):
    """Circle (or arc) of ``radius`` about ``center`` in the plane normal to ``normal``.

    The point at angle ``a`` is ``center + radius (cos a e1 + sin a e2)`` where ``e1`` is
    ``start_direction`` made orthogonal to ``normal`` and ``e2 = normal x e1``; ``a`` runs
    from 0 to ``turns * 2 pi`` (counter-clockwise about ``normal``).
    """

    def __init__(
        self,
        center: Sequence[float] | np.ndarray,
        radius: float,
        normal: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0),
        start_direction: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0),
        turns: float = 1.0,
    ):
        self.center = as_finite_array(center, "center", (3,), InvalidPathError)
        self.radius = as_positive_float(radius, "radius", InvalidPathError)
        n = _unit(normal, "normal")
        e1 = as_finite_array(start_direction, "start_direction", (3,), InvalidPathError)
        e1 = e1 - (e1 @ n) * n
        if np.linalg.norm(e1) < 1e-9:
            raise InvalidPathError("start_direction must not be parallel to normal")
        self.e1 = e1 / np.linalg.norm(e1)
        self.e2 = so3.cross(n, self.e1)
        self.normal = n
        turns_f = _as_float(turns, "turns")
        if turns_f == 0.0:
            raise InvalidPathError(f"turns must be finite and nonzero, got {turns!r}")
        self.turns = turns_f
        self._scalars = (*self.center.tolist(), *self.e1.tolist(), *self.e2.tolist())

    def _point(self, s: float) -> tuple[float, float, float, float, float, float]:
        """``p_d(s)`` and ``dp_d/ds`` as six floats, in scalar arithmetic."""
        span = 2.0 * math.pi * self.turns
        a = span * s
        c, si = math.cos(a), math.sin(a)
        # center + (r c) e1 + (r si) e2 and its derivative.
        cx, cy, cz, ax, ay, az, bx, by, bz = self._scalars
        rc, rs = self.radius * c, self.radius * si
        k = self.radius * span
        kc, ks = k * c, -k * si
        return (
            cx + rc * ax + rs * bx,
            cy + rc * ay + rs * by,
            cz + rc * az + rs * bz,
            ks * ax + kc * bx,
            ks * ay + kc * by,
            ks * az + kc * bz,
        )


class Waypoints(_ScalarCurve):
    """Straight segments through waypoints, each traversed with minimum-jerk timing.

    The parameter is split among segments in proportion to their lengths; within a
    segment the blend ``10 u^3 - 15 u^4 + 6 u^5`` brings the frame to rest at every
    waypoint, so the curve is continuous in position and velocity.
    """

    def __init__(self, points: Sequence[Sequence[float]] | np.ndarray):
        pts = as_finite_array(cast(Any, points), "points", error=InvalidPathError)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise InvalidPathError(f"points must have shape (n >= 2, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise InvalidPathError("points must be finite")
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(lengths <= 0.0):
            raise InvalidPathError("points: consecutive waypoints must differ")
        self.points = pts
        self.knots = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum()])
        self._knot_list = self.knots.tolist()
        # Each segment's start a and its b - a, as six floats (numpy's per-entry numbers).
        self._segments = [
            (*a, *d) for a, d in zip(pts[:-1].tolist(), np.diff(pts, axis=0).tolist())
        ]

    def _point(self, s: float) -> tuple[float, float, float, float, float, float]:
        """``p_d(s) = a + blend (b - a)`` and ``dp_d/ds = dblend (b - a)``, in scalar arithmetic.

        ``a``, ``b`` the waypoints of the segment holding ``s`` (the end ones extended).
        """
        knots = self._knot_list
        k = min(max(bisect.bisect_right(knots, s) - 1, 0), len(knots) - 2)
        width = knots[k + 1] - knots[k]
        u = (s - knots[k]) / width
        blend = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        dblend = 30.0 * u**2 * (1.0 - u) ** 2 / width
        ax, ay, az, dx, dy, dz = self._segments[k]
        return (
            ax + blend * dx,
            ay + blend * dy,
            az + blend * dz,
            dblend * dx,
            dblend * dy,
            dblend * dz,
        )


class FixedOrientation(OrientationCurve):
    """An orientation that does not change."""

    def __init__(self, rotation: np.ndarray):
        self.rotation = _read_only(as_rotation_matrix(rotation, "rotation", InvalidPathError))

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(R_d(s), w_s)`` (read-only arrays, shared between calls)."""
        return self.rotation, _ZERO3

    def sample(self, s: float, sdot: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(R_d, 0)`` (read-only arrays, shared between calls)."""
        return self.rotation, _ZERO3

    def rotation_at(self, s: float) -> np.ndarray:
        """Return ``R_d`` (read-only, shared between calls)."""
        return self.rotation


class RotationAboutAxis(OrientationCurve):
    """Orientation turning by ``angle * s`` about a fixed axis.

    With ``frame="local"`` the axis is expressed in the nominal frame (for instance
    ``(0, 0, 1)``: spin about the tool axis), ``R_d(s) = R0 exp(angle s axis)``; with
    ``frame="world"`` it is a world axis, ``R_d(s) = exp(angle s axis) R0``.
    """

    def __init__(
        self,
        rotation: np.ndarray,
        axis: Sequence[float] | np.ndarray,
        angle: float,
        frame: str = "local",
    ):
        self.rotation = as_rotation_matrix(rotation, "rotation", InvalidPathError)
        self.axis = _unit(axis, "axis")
        angle = _as_float(angle, "angle")
        if frame not in ("local", "world"):
            raise InvalidPathError(f"frame must be 'local' or 'world', got {frame!r}")
        self.angle = float(angle)
        self.frame = frame

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(R_d(s), w_s)`` (``R_d`` read-only; :func:`turned_rotation`)."""
        values = turned_rotation(self.rotation, self.axis, self.angle, s, self.frame == "local")
        return _frozen33(values), np.array(values[9:])

    def sample(self, s: float, sdot: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(R_d(s), w_s * sdot)``, read-only (:meth:`evaluate`'s numbers)."""
        values = turned_rotation(self.rotation, self.axis, self.angle, s, self.frame == "local")
        return _frozen33(values), _frozen3(values[9] * sdot, values[10] * sdot, values[11] * sdot)

    def rotation_at(self, s: float) -> np.ndarray:
        """Return ``R_d(s)``, read-only (:meth:`evaluate`'s, without the angular velocity)."""
        values = turned_rotation(self.rotation, self.axis, self.angle, s, self.frame == "local")
        return _frozen33(values)


_PACK9 = struct.Struct("9d").pack


def _frozen33(values: Sequence[float]) -> np.ndarray:
    """A new read-only 3x3 float array of the first nine ``values``, row-major."""
    return _FROM_BYTES(_PACK9(*values[:9])).reshape(3, 3)


@kernel
def turned_rotation(
    R0: np.ndarray, axis: np.ndarray, angle: float, s: float, local: bool
) -> tuple[float, ...]:
    """:class:`RotationAboutAxis`'s ``R_d(s)`` (row-major) and ``w_s``: twelve floats (kernel).

    ``turn = exp(axis angle s)``; ``frame="local"``: ``R_d = R0 turn``, ``w_s = R_d axis
    angle``; ``"world"``: ``R_d = turn R0``, ``w_s = axis angle``.
    """
    ax, ay, az = so3.entries3(axis)
    k = angle * s
    turn = so3.exp9(ax * k, ay * k, az * k)
    r0 = so3.entries9(R0)
    wx, wy, wz = ax * angle, ay * angle, az * angle
    if local:
        R = so3.mat_mul(r0, turn)
        w = so3.mat_vec(R, (wx, wy, wz))
    else:
        R = so3.mat_mul(turn, r0)
        w = (wx, wy, wz)
    return R + (w[0], w[1], w[2])


class NominalPath:
    """Nominal pose ``x_d(t) = (R_d(s(t)), p_d(s(t)))`` over ``[0, duration]``.

    Args:
        position: Position curve ``p_d(s)``.
        orientation: Orientation curve ``R_d(s)``.
        timing: Time scaling ``s(t)``; its ``duration`` is the path's.

    """

    def __init__(self, position: PositionCurve, orientation: OrientationCurve, timing: TimeScaling):
        if not isinstance(position, PositionCurve):
            raise InvalidPathError(f"position must be a PositionCurve, got {type(position)}")
        if not isinstance(orientation, OrientationCurve):
            raise InvalidPathError(
                f"orientation must be an OrientationCurve, got {type(orientation)}"
            )
        if not isinstance(timing, TimeScaling):
            raise InvalidPathError(f"timing must be a TimeScaling, got {type(timing)}")
        self.position = position
        self.orientation = orientation
        self.timing = timing
        # The curves' sample and pose methods, where they agree with their evaluate.
        self._position_sample = _paired(position, "sample", PositionCurve)
        self._position_at = _paired(position, "position_at", PositionCurve)
        self._orientation_sample = _paired(orientation, "sample", OrientationCurve)
        self._rotation_at = _paired(orientation, "rotation_at", OrientationCurve)
        self._last_sample: NominalPose | None = None  # sample's one-entry memo
        # pose's memo: (t, R, p, s, sdot); its (s, sdot) serve a later sample at that t.
        self._last_pose: tuple[float, np.ndarray, np.ndarray, float, float] | None = None
        # (t, s, sdot) of the last sample (parameter's memo; NaN: none yet).
        self._sampled: tuple[float, float, float] = (math.nan, 0.0, 0.0)

    @property
    def duration(self) -> float:
        """Length of the path in time (s)."""
        return self.timing.duration

    @classmethod
    def hold(cls, rotation: np.ndarray, point: Sequence[float], duration: float) -> NominalPath:
        """A nominal pose that stays still for ``duration`` seconds."""
        return cls(FixedPoint(point), FixedOrientation(rotation), LinearTiming(duration))

    def parameter(self, t: float) -> tuple[float, float]:
        """Return ``(s, ds/dt)`` at time ``t``, validating ``t``.

        At the ``t`` of the last :meth:`pose` or :meth:`sample` (a step reads the
        parameter where it lands, and at its own ``t``) those are that call's, not
        evaluated again (the same numbers).

        Raises:
            InvalidPathError: If ``t`` is not finite or lies outside ``[0, duration]``.

        """
        kept = self._last_pose
        if kept is not None and kept[0] == t:
            return kept[3], kept[4]
        sampled = self._sampled
        if sampled[0] == t:
            return sampled[1], sampled[2]
        return self._parameter(t)

    def _parameter(self, t: float) -> tuple[float, float]:
        """:meth:`parameter` evaluated: ``t`` validated, then the timing's ``(s, ds/dt)``."""
        duration = self.timing.duration
        if not -_TIME_TOLERANCE <= t <= duration + _TIME_TOLERANCE:  # also NaN
            raise InvalidPathError(f"t={t!r} is outside the path's time range [0, {duration}]")
        t = float(t)
        return self.timing.evaluate(0.0 if t < 0.0 else duration if t > duration else t)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Nominal ``(R_d, p_d)`` at time ``t`` (read-only), without the velocities.

        The same numbers as :meth:`sample`'s ``R`` and ``p``; the last pose is kept and
        returned again for the same ``t`` (a step's feedforward and its landing check
        both need the pose at ``t + dt``), as is the last sample's.
        """
        last = self._last_sample
        if last is not None and last.t == t:
            return last.R, last.p
        kept = self._last_pose
        if kept is not None and kept[0] == t:
            return kept[1], kept[2]
        s, sdot = self._parameter(t)
        R, p = self._rotation_at(s), self._position_at(s)
        self._last_pose = (t, R, p, s, sdot)
        return R, p

    def sample(self, t: float) -> NominalPose:
        """Nominal pose and world velocities at time ``t`` (chain rule through ``s(t)``).

        The last sample is kept and returned again for the same ``t`` (a step samples
        ``t + dt`` for its feedforward and where it lands); its arrays are read-only. At
        the ``t`` of the last :meth:`pose` (the next step's, in a closed loop) ``(s,
        ds/dt)`` are that pose's, not evaluated again (the same numbers).
        """
        last = self._last_sample
        if last is not None and last.t == t:
            return last
        kept = self._last_pose
        if kept is not None and kept[0] == t:
            s, sdot = kept[3], kept[4]
        else:
            s, sdot = self._parameter(t)
        p, v = self._position_sample(s, sdot)
        R, w = self._orientation_sample(s, sdot)
        pose = _new_pose(NominalPose, (float(t), s, R, p, v, w))
        self._last_sample = pose
        self._sampled = (t, s, sdot)
        return pose


def _paired(curve: object, name: str, base: type) -> Any:
    """``curve``'s method ``name`` if it agrees with its ``evaluate``, else ``base``'s.

    A curve's own ``sample`` (or ``position_at``, ``rotation_at``) computes
    :meth:`~PositionCurve.evaluate`'s numbers more directly; a subclass that overrides
    ``evaluate`` alone (a user's curve derived from :class:`Line`) gets the base class's
    method, which calls its ``evaluate``. Returns a bound method.
    """
    mro = type(curve).__mro__
    own = next(k for k in mro if name in k.__dict__)
    evaluates = next(k for k in mro if "evaluate" in k.__dict__)
    if issubclass(own, evaluates):
        return getattr(curve, name)
    return getattr(base, name).__get__(curve)


def _unit(v: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = as_finite_array(v, name, (3,), InvalidPathError)
    n = float(np.linalg.norm(arr))
    if n < 1e-12:
        raise InvalidPathError(f"{name} must be a nonzero vector, got {arr.tolist()}")
    return arr / n


def _as_float(value: float, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidPathError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(x):
        raise InvalidPathError(f"{name} must be finite, got {value!r}")
    return x
