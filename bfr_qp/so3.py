"""SO(3) helpers: hat map, exponential, logarithm and the inverse right Jacobian.

These are the only rotation formulas in the library; the deviation coordinates of
``DESIGN.md`` section 1 (the paper's eq. 7 error, in the nominal frame) are built on them.
"""

from __future__ import annotations

import mujoco
import numpy as np

_SMALL_ANGLE = 1e-4


def skew(v: np.ndarray) -> np.ndarray:
    """Return the 3x3 matrix ``[v]x`` such that ``[v]x w = v x w``."""
    return np.array(
        [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]],
    )


def exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` (Rodrigues' formula)."""
    phi = np.asarray(phi, dtype=float)
    theta = float(np.sqrt(phi @ phi))
    K = skew(phi)
    if theta < _SMALL_ANGLE:
        a = 1.0 - theta**2 / 6.0
        b = 0.5 - theta**2 / 24.0
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / theta**2
    return np.eye(3) + a * K + b * (K @ K)


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix ``R`` (angle in ``[0, pi]``).

    Goes through a unit quaternion, which stays accurate near ``pi`` where the
    trace-based formula loses precision.
    """
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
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
    phi = np.asarray(phi, dtype=float)
    t2 = float(phi @ phi)
    K = skew(phi)
    if t2 < _SMALL_ANGLE**2 * 100.0:  # |phi| < 1e-3
        c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    else:
        theta = np.sqrt(t2)
        # (1 + cos t) / sin t = 1 / tan(t/2): this form stays finite at t = pi.
        c = 1.0 / t2 - 1.0 / (2.0 * theta * np.tan(0.5 * theta))
    return np.eye(3) + 0.5 * K + c * (K @ K)
