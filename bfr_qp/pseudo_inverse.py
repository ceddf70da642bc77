"""Moore-Penrose and damped pseudo-inverses (the ``J^#`` of the paper's eq. 5)."""

from __future__ import annotations

import numpy as np


def pseudo_inverse(J: np.ndarray, damping: float = 0.0, threshold: float = 0.0) -> np.ndarray:
    """Return ``J^# = V diag(s / (s^2 + lambda^2)) U^T`` from the SVD of ``J``.

    ``lambda = 0`` gives the Moore-Penrose pseudo-inverse (singular values below
    ``1e-12 * max(s)`` are treated as zero). With ``threshold > 0`` the damping is
    adaptive (Nakamura and Hanafusa): ``lambda^2 = damping^2 (1 - (s_min/threshold)^2)``
    when the smallest singular value ``s_min`` falls below ``threshold``, and zero
    otherwise, so the result is exact away from singularities. With ``threshold = 0``
    the damping ``lambda = damping`` is constant.

    Args:
        J: Matrix of shape (m, n).
        damping: Damping factor ``lambda_max`` (same unit as the singular values).
        threshold: Singular value below which damping starts (0: constant damping).

    Returns:
        ``J^#`` of shape (n, m).

    """
    if J.shape[0] == 0:
        return np.zeros((J.shape[1], 0))
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    lam2 = 0.0
    if damping > 0.0:
        if threshold > 0.0:
            s_min = s[-1]
            if s_min < threshold:
                lam2 = damping**2 * (1.0 - (s_min / threshold) ** 2)
        else:
            lam2 = damping**2
    if lam2 > 0.0:
        inv = s / (s**2 + lam2)
    else:
        cutoff = 1e-12 * (s[0] if s.size else 0.0)
        inv = np.where(s > cutoff, 1.0 / np.where(s > cutoff, s, 1.0), 0.0)
    return (Vt.T * inv) @ U.T


def nullspace_projector(J: np.ndarray, J_pinv: np.ndarray) -> np.ndarray:
    """``I - J^# J``: projector onto the null space of ``J`` (eq. 5)."""
    n = J.shape[1]
    return np.eye(n) - J_pinv @ J
