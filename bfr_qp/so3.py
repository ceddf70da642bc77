"""SO(3) helpers: hat map, exponential, logarithm and the inverse right Jacobian.

These are the only rotation formulas in the library; the deviation coordinates of
docs/conventions.md, section 1, (the paper's eq. 7 error, in the nominal frame) are built on them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._validation import as_rotation_matrix
from .compiled import kernel

_SMALL_ANGLE = 1e-4


Vec3 = tuple[float, float, float]
"""A 3-vector as three floats (the scalar forms below)."""

Mat3 = Sequence[float]
"""A 3x3 matrix as its nine entries, row-major (the scalar forms below)."""

# The per-step kinematics work on 3-vectors and 3x3 matrices, where numpy's per-call cost
# is many times that of the arithmetic: the functions ending in 3 or 9 do it in scalar
# arithmetic on tuples; the array functions are thin wrappers around them. The scalar
# forms are kernels (bfr_qp.compiled): the compiled kinematics (bfr_qp.deviation) call
# them from compiled code; pass them tuples or arrays, never lists.


def skew(v: np.ndarray) -> np.ndarray:
    """Return the 3x3 matrix ``[v]x`` such that ``[v]x w = v x w``."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` for 3-vectors (much cheaper than ``np.cross`` on single vectors)."""
    return np.array(cross3(a[0], a[1], a[2], b[0], b[1], b[2]))


@kernel
def cross3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> Vec3:
    """``a x b`` in scalar arithmetic."""
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


def mat9(R: np.ndarray) -> tuple[float, ...]:
    """The nine entries of a 3x3 matrix, row-major, as floats (:func:`entries9` for kernels)."""
    if type(R) is np.ndarray and R.dtype == np.float64:
        return tuple(R.ravel().tolist())
    return tuple(np.asarray(R, dtype=float).reshape(9).tolist())


@kernel
def entries9(A: np.ndarray) -> tuple[float, ...]:
    """The nine entries of a 3x3 array, row-major (:func:`mat9` in a kernel)."""
    a = A.ravel()  # float(): Python floats on the numpy path (no-op compiled)
    return (
        float(a[0]),
        float(a[1]),
        float(a[2]),
        float(a[3]),
        float(a[4]),
        float(a[5]),
        float(a[6]),
        float(a[7]),
        float(a[8]),
    )


@kernel
def entries3(v: np.ndarray) -> Vec3:
    """The three entries of a 3-vector as floats (in a kernel)."""
    return (float(v[0]), float(v[1]), float(v[2]))


@kernel
def mat_vec(A: Mat3, v: Sequence[float]) -> Vec3:
    """``A v`` for a row-major ``A`` (:data:`Mat3`)."""
    x, y, z = v
    return (
        A[0] * x + A[1] * y + A[2] * z,
        A[3] * x + A[4] * y + A[5] * z,
        A[6] * x + A[7] * y + A[8] * z,
    )


@kernel
def mat_t_vec(A: Mat3, v: Sequence[float]) -> Vec3:
    """``A^T v`` for a row-major ``A`` (:data:`Mat3`)."""
    x, y, z = v
    return (
        A[0] * x + A[3] * y + A[6] * z,
        A[1] * x + A[4] * y + A[7] * z,
        A[2] * x + A[5] * y + A[8] * z,
    )


@kernel
def mat_t_mul(A: Mat3, B: Mat3) -> tuple[float, ...]:
    """``A^T B`` for row-major ``A``, ``B`` (:data:`Mat3`), row-major."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a3 * b3 + a6 * b6,
        a0 * b1 + a3 * b4 + a6 * b7,
        a0 * b2 + a3 * b5 + a6 * b8,
        a1 * b0 + a4 * b3 + a7 * b6,
        a1 * b1 + a4 * b4 + a7 * b7,
        a1 * b2 + a4 * b5 + a7 * b8,
        a2 * b0 + a5 * b3 + a8 * b6,
        a2 * b1 + a5 * b4 + a8 * b7,
        a2 * b2 + a5 * b5 + a8 * b8,
    )


@kernel
def mat_mul(A: Mat3, B: Mat3) -> tuple[float, ...]:
    """``A B`` for row-major ``A``, ``B`` (:data:`Mat3`), row-major."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a1 * b3 + a2 * b6,
        a0 * b1 + a1 * b4 + a2 * b7,
        a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6,
        a3 * b1 + a4 * b4 + a5 * b7,
        a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6,
        a6 * b1 + a7 * b4 + a8 * b7,
        a6 * b2 + a7 * b5 + a8 * b8,
    )


@kernel
def mat_mul_t(A: Mat3, B: Mat3) -> tuple[float, ...]:
    """``A B^T`` for row-major ``A``, ``B`` (:data:`Mat3`), row-major."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a1 * b1 + a2 * b2,
        a0 * b3 + a1 * b4 + a2 * b5,
        a0 * b6 + a1 * b7 + a2 * b8,
        a3 * b0 + a4 * b1 + a5 * b2,
        a3 * b3 + a4 * b4 + a5 * b5,
        a3 * b6 + a4 * b7 + a5 * b8,
        a6 * b0 + a7 * b1 + a8 * b2,
        a6 * b3 + a7 * b4 + a8 * b5,
        a6 * b6 + a7 * b7 + a8 * b8,
    )


def exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (Rodrigues' formula, :func:`exp9`)."""
    return np.array(exp9(float(phi[0]), float(phi[1]), float(phi[2]))).reshape(3, 3)


@kernel
def exp9(x: float, y: float, z: float) -> tuple[float, ...]:
    """:func:`exp` of the rotation vector ``(x, y, z)``, row-major (:data:`Mat3`)."""
    t2 = x * x + y * y + z * z
    if t2 < _SMALL_ANGLE**2:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        theta = math.sqrt(t2)
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / t2
    return _identity_plus(a, b, x, y, z)


@kernel
def _identity_plus(a: float, b: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """``I + a [v]x + b [v]x^2`` for ``v = (x, y, z)``, row-major (:data:`Mat3`)."""
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return (
        1.0 - b * (yy + zz),
        -a * z + b * xy,
        a * y + b * xz,
        a * z + b * xy,
        1.0 - b * (xx + zz),
        -a * x + b * yz,
        -a * y + b * xz,
        a * x + b * yz,
        1.0 - b * (xx + yy),
    )


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix ``R`` (angle in ``[0, pi]``); see :func:`log9`.

    Raises:
        InvalidParameterError: ``R`` is not a 3x3 rotation matrix (orthonormal, det +1,
            to 1e-6).
    """
    as_rotation_matrix(R, "R")
    return log_unchecked(R)


def log_unchecked(R: np.ndarray) -> np.ndarray:
    """:func:`log` without the check of ``R`` (for rotations built by the library)."""
    return np.array(log9(mat9(R)))


@kernel
def log9(m: Mat3) -> Vec3:
    """Rotation vector of the rotation matrix with row-major entries ``m`` (:data:`Mat3`).

    Goes through a quaternion ``(w, v)`` (from the largest of its components, which stays
    accurate near ``pi`` where the trace-based formula loses precision) with ``w >= 0``:
    ``phi = v 2 atan2(|v|, w) / |v|``, which needs no normalisation of the quaternion.
    """
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    trace = m0 + m4 + m8
    if trace > 0.0:
        w = 0.5 * math.sqrt(1.0 + trace)
        f = 0.25 / w
        x, y, z = (m7 - m5) * f, (m2 - m6) * f, (m3 - m1) * f
    elif m0 > m4 and m0 > m8:
        x = 0.5 * math.sqrt(1.0 + m0 - m4 - m8)
        f = 0.25 / x
        w, y, z = (m7 - m5) * f, (m1 + m3) * f, (m2 + m6) * f
    elif m4 > m8:
        y = 0.5 * math.sqrt(1.0 - m0 + m4 - m8)
        f = 0.25 / y
        w, x, z = (m2 - m6) * f, (m1 + m3) * f, (m5 + m7) * f
    else:
        z = 0.5 * math.sqrt(1.0 - m0 - m4 + m8)
        f = 0.25 / z
        w, x, y = (m3 - m1) * f, (m2 + m6) * f, (m5 + m7) * f
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    sin_half = math.sqrt(x * x + y * y + z * z)
    if sin_half == 0.0:
        return (0.0, 0.0, 0.0)
    k = 2.0 * math.atan2(sin_half, w) / sin_half
    return (x * k, y * k, z * k)


def right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3), ``Jr^{-1}(phi)``; see :func:`right_jacobian_inverse9`."""
    x, y, z = np.asarray(phi, dtype=float).tolist()
    return np.array(right_jacobian_inverse9(x, y, z)).reshape(3, 3)


@kernel
def right_jacobian_inverse9(x: float, y: float, z: float) -> tuple[float, ...]:
    r"""Inverse right Jacobian of SO(3), ``Jr^{-1}(phi)`` at ``phi = (x, y, z)``, row-major.

    ``d/dt log(E) = Jr^{-1}(log E) omega_body`` for ``dE/dt = E [omega_body]x``.

    ``Jr^{-1}(phi) = I + 1/2 [phi]x + (1/|phi|^2 - (1 + cos|phi|)/(2 |phi| sin|phi|)) [phi]x^2``
    with its Taylor series ``1/12 + |phi|^2/720 + |phi|^4/30240`` for the last
    coefficient near zero. It is singular at ``|phi| = 2 pi`` only; at ``|phi| = pi``
    it is finite (the coefficient is written with ``tan(|phi|/2)`` so that it stays
    accurate there) but the logarithm itself jumps at ``pi``.
    """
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
