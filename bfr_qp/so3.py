"""SO(3) helpers: hat map, exponential, logarithm and the inverse right Jacobian.

These are the only rotation formulas in the library; the deviation coordinates of
docs/conventions.md, section 1, (the paper's eq. 7 error, in the nominal frame) are built on them.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ._validation import as_rotation_matrix

_SMALL_ANGLE = 1e-4


def skew(v: np.ndarray) -> np.ndarray:
    """Return the 3x3 matrix ``[v]x`` such that ``[v]x w = v x w``."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` for 3-vectors (much cheaper than ``np.cross`` on single vectors)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (Rodrigues' formula)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    if t2 < _SMALL_ANGLE**2:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        theta = math.sqrt(t2)
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / t2
    return _identity_plus(a, b, x, y, z)


def _identity_plus(a: float, b: float, x: float, y: float, z: float) -> np.ndarray:
    """``I + a [v]x + b [v]x^2`` for ``v = (x, y, z)``, in scalar arithmetic."""
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return np.array(
        [
            [1.0 - b * (yy + zz), -a * z + b * xy, a * y + b * xz],
            [a * z + b * xy, 1.0 - b * (xx + zz), -a * x + b * yz],
            [-a * y + b * xz, a * x + b * yz, 1.0 - b * (xx + yy)],
        ]
    )


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix ``R`` (angle in ``[0, pi]``).

    Goes through a unit quaternion, which stays accurate near ``pi`` where the
    trace-based formula loses precision.

    Raises:
        InvalidParameterError: ``R`` is not a 3x3 rotation matrix (orthonormal, det +1,
            to 1e-6).
    """
    as_rotation_matrix(R, "R")
    return log_unchecked(R)


def log_unchecked(R: np.ndarray) -> np.ndarray:
    """:func:`log` without the check of ``R`` (for rotations built by the library)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).reshape(9))
    if quat[0] < 0.0:
        quat = -quat
    phi = np.empty(3)
    mujoco.mju_quat2Vel(phi, quat, 1.0)
    return phi


def right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    r"""Inverse right Jacobian of SO(3), ``Jr^{-1}(phi)``.

    ``d/dt log(E) = Jr^{-1}(log E) omega_body`` for ``dE/dt = E [omega_body]x``.

    ``Jr^{-1}(phi) = I + 1/2 [phi]x + (1/|phi|^2 - (1 + cos|phi|)/(2 |phi| sin|phi|)) [phi]x^2``
    with its Taylor series ``1/12 + |phi|^2/720 + |phi|^4/30240`` for the last
    coefficient near zero. It is singular at ``|phi| = 2 pi`` only; at ``|phi| = pi``
    it is finite (the coefficient is written with ``tan(|phi|/2)`` so that it stays
    accurate there) but the logarithm itself jumps at ``pi``.
    """
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-6:  # |phi| < 1e-3
        c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    else:
        theta = math.sqrt(t2)
        # (1 + cos t) / sin t = 1 / tan(t/2): this form stays finite at t = pi.
        c = 1.0 / t2 - 1.0 / (2.0 * theta * math.tan(0.5 * theta))
    return _identity_plus(0.5, c, x, y, z)


def rotation_z(angle: float) -> np.ndarray:
    """Rotation matrix of a rotation by ``angle`` (rad) about the z axis."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into ``(-pi, pi]``."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def unwrap_angle(angle: float, reference: float) -> float:
    """The angle equal to ``angle`` modulo ``2 pi`` nearest to ``reference``."""
    return reference + math.remainder(angle - reference, 2.0 * math.pi)
