"""The swing-twist chart of a rotation, for a tool that spins freely about its axis z.

docs/conventions.md, section 9; derivation in docs/theory.md ("A chart for a tool that
spins freely"; it goes beyond the paper, whose eq. 7 error is a rotation vector). A
rotation ``E`` (here ``R_d^T R``, the frame's rotation in the nominal frame) is written

    E = R_swing R_twist,   R_twist = Rz(tau),   R_swing = exp([s]x),  s = (s_x, s_y, 0)

with ``R_swing`` the smallest rotation taking z to the tool's current axis ``a = E z``.
The chart's coordinates are ``chi = (s_x, s_y, tau)``: the swing's rotation vector,
whose norm is the *tilt* ``theta = |s|`` (the angle between ``a`` and z, independent of
the twist), and the twist ``tau``, unwrapped against a reference so that it runs
continuously over any number of turns. The chart is singular only at tilt ``pi``.

Its rate for a body angular velocity ``omega_b`` (``dE/dt = E [omega_b]x``) is
``d chi / dt = M(chi) omega_b`` with (``n = (-s_y, s_x)``, ``w = Rz(tau) omega_b``)::

    d(s_x, s_y)/dt = w_xy + c1(theta) n (n . w_xy),   c1 = (theta / sin(theta) - 1) / theta^2
    d tau / dt     = w_z + c2(theta) n . w_xy,        c2 = tan(theta / 2) / theta

:func:`rate_matrix` returns ``M``; it is the identity at ``chi = 0``, like the
rotation-vector chart's ``Jr^{-1}(0)``.
"""

from __future__ import annotations

import math

import numpy as np

from . import so3
from .compiled import kernel

_SERIES = 1e-3  # tilt below which the series of theta / sin(theta), c1 and c2 are used
TWIST_JUMP = 0.5 * math.pi
"""A twist that moves more than this between two evaluations is a jump: unwrapping restarts."""


@kernel
def swing_of_axis(ax: float, ay: float, az: float) -> so3.Vec3:
    """Tilt ``theta`` of the unit axis ``(ax, ay, az)`` from z and the swing's ``(s_x, s_y)`` (kernel)."""
    sin_t = math.hypot(ax, ay)
    theta = math.atan2(sin_t, az)
    if theta < _SERIES:
        k = 1.0 + theta * theta / 6.0
    else:
        k = theta / sin_t
    return theta, -k * ay, k * ax


@kernel
def chart_angles9(E: so3.Mat3) -> so3.Vec3:
    """``(s_x, s_y, tau)`` of ``E`` given row-major, ``tau`` in ``[-pi, pi]`` (kernel).

    The swing from ``E``'s third column (:func:`swing_of_axis`); the twist from
    ``E = R_swing Rz(tau)``: with ``E``'s quaternion ``(w, x, y, z)``, ``E_10 - E_01 = 4 w z``
    and ``E_00 + E_11 = 2 (w^2 - z^2)``, and ``(w, z) = cos(theta / 2) (cos(tau / 2),
    sin(tau / 2))`` (the swing's axis lies in the xy plane), so ``tau = atan2(E_10 - E_01,
    E_00 + E_11)`` (0 at tilt ``pi``, where the chart is singular). :func:`chart_of`
    wraps and unwraps it.
    """
    _, sx, sy = swing_of_axis(E[2], E[5], E[8])
    return sx, sy, math.atan2(E[3] - E[1], E[0] + E[4])


@kernel
def chart_angles(R_d: np.ndarray, R: np.ndarray) -> so3.Vec3:
    """:func:`chart_angles9` of ``E = R_d^T R`` (kernel: two 3x3 arrays in, three floats out)."""
    return chart_angles9(so3.mat_t_mul(so3.entries9(R_d), so3.entries9(R)))


def unwrapped(tau: float, twist_reference: float | None) -> float:
    """A twist ``tau`` read in ``(-pi, pi]``, then unwrapped against ``twist_reference`` if given."""
    tau = so3.wrap_angle(tau)
    if twist_reference is not None:
        tau = so3.unwrap_angle(tau, float(twist_reference))
    return tau


def chart(E: np.ndarray, twist_reference: float | None = None) -> np.ndarray:
    """Swing-twist coordinates ``(s_x, s_y, tau)`` of the rotation ``E``.

    Args:
        E: Rotation matrix (the frame's rotation in the nominal frame).
        twist_reference: Twist the result is unwrapped against (the previous twist of
            the run, or the current step's when evaluating at ``t + dt``); ``None``:
            ``tau`` in ``(-pi, pi]``.

    Returns:
        ``chi``, shape (3,) (:func:`chart_angles9`, :func:`unwrapped`).

    """
    sx, sy, tau = chart_angles9(so3.mat9(E))
    return np.array([sx, sy, unwrapped(tau, twist_reference)])


def rotation(chi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp([s]x) Rz(tau)`` of the coordinates ``chi = (s_x, s_y, tau)``."""
    return so3.exp(np.array([chi[0], chi[1], 0.0])) @ so3.rotation_z(float(chi[2]))


@kernel
def rate_matrix9(sx: float, sy: float, tau: float) -> tuple[float, ...]:
    """:func:`rate_matrix` at ``chi = (sx, sy, tau)``, row-major (kernel: floats in and out)."""
    t2 = sx * sx + sy * sy
    if t2 < _SERIES**2:
        c1 = 1.0 / 6.0 + 7.0 * t2 / 360.0
        c2 = 0.5 + t2 / 24.0
    else:
        theta = math.sqrt(t2)
        c1 = (theta / math.sin(theta) - 1.0) / t2
        c2 = math.tan(0.5 * theta) / theta
    nx, ny = -sy, sx
    a, b, d = 1.0 + c1 * nx * nx, c1 * nx * ny, 1.0 + c1 * ny * ny
    e, f = c2 * nx, c2 * ny
    c, s = math.cos(tau), math.sin(tau)  # N Rz(tau), N's third column (0, 0, 1)
    return (a * c + b * s, b * c - a * s, 0.0, b * c + d * s, d * c - b * s, 0.0,
            e * c + f * s, f * c - e * s, 1.0)  # fmt: skip


def rate_matrix(chi: np.ndarray) -> np.ndarray:
    """``M(chi)`` with ``d chi / dt = M(chi) omega_b`` (module docstring), shape (3, 3).

    ``M = N Rz(tau)`` with ``N = [[I + c1 n n^T, 0]; [c2 n^T, 1]]`` (:func:`rate_matrix9`).
    """
    return np.array(rate_matrix9(float(chi[0]), float(chi[1]), float(chi[2]))).reshape(3, 3)


class TwistMemory:
    """The unwrapped twist of the last evaluation of a run, the reference of the next one.

    Unwrapping keeps ``tau`` within ``pi`` of the previous value. A new run (time going
    back) or a jump (the twist moving by more than :data:`TWIST_JUMP` between two
    evaluations, which no continuous motion does in one control step) restarts it, so
    that the twist is then read in ``(-pi, pi]``.
    """

    def __init__(self) -> None:
        self._t: float | None = None
        self._twist: float | None = None

    def reference(self, t: float) -> float | None:
        """Twist to unwrap against at time ``t`` (``None``: start afresh)."""
        if self._t is None or t < self._t - 1e-12:
            return None
        return self._twist

    @property
    def twist(self) -> float | None:
        """The last twist recorded (``None`` before the first evaluation)."""
        return self._twist

    def update(self, t: float, chi: np.ndarray) -> np.ndarray:
        """Record the twist of ``chi`` (evaluated with :meth:`reference`) at ``t``.

        Returns ``chi``, with the twist re-read in ``(-pi, pi]`` after a jump.
        """
        reference = self.reference(t)
        twist = float(chi[2])
        if reference is not None and abs(twist - reference) > TWIST_JUMP:
            chi = chi.copy()
            chi[2] = twist = so3.wrap_angle(twist)
        self._t, self._twist = float(t), twist
        return chi

    def reset(self) -> None:
        """Forget the twist: the next evaluation starts afresh."""
        self._t = None
        self._twist = None
