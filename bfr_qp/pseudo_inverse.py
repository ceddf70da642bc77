"""Moore-Penrose and damped pseudo-inverses (the ``J^#`` of the paper's eq. 5).

``J^# = J^T (J J^T + lambda^2 I)^{-1}``: ``lambda = 0`` is the Moore-Penrose inverse of
a full-row-rank ``J``. With a ``threshold > 0`` the damping is adaptive (Nakamura and
Hanafusa): ``lambda^2 = damping^2 (1 - (s_min / threshold)^2)`` when the smallest
singular value ``s_min`` of ``J`` falls below ``threshold``, zero otherwise, so the
result is exact away from singularities. With ``threshold = 0`` it is constant.
Whether ``s_min`` is below ``threshold`` is decided by one Cholesky factorisation of
``J J^T - threshold^2 I`` (:func:`exceeds_threshold`); ``s_min`` itself (an eigenvalue
computation) is needed only when it is, near a singularity.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

_TINY = float(np.finfo(float).tiny)


def damping_squared(s_min_squared: float, damping: float, threshold: float) -> float:
    """``lambda^2`` for the smallest squared singular value ``s_min^2`` of ``J``."""
    if damping <= 0.0:
        return 0.0
    if threshold <= 0.0:
        return damping**2
    ratio = s_min_squared / threshold**2
    return damping**2 * (1.0 - ratio) if ratio < 1.0 else 0.0


def exceeds_threshold(M: np.ndarray, threshold_squared: float) -> bool:
    """Whether the smallest eigenvalue of the symmetric ``M`` is above ``threshold_squared``.

    ``M - threshold_squared I`` is positive definite exactly then, which one Cholesky
    factorisation decides: every pivot positive. A pivot that is not (above the
    smallest normal number) means the smallest eigenvalue is at or below the threshold,
    up to rounding; the caller then computes it (adaptive damping, module docstring).
    """
    m = M.shape[0]
    shifted = M - _scaled_identity(m, threshold_squared)
    return int(mujoco.mju_cholFactor(shifted, _TINY)) == m


@functools.lru_cache(maxsize=64)
def _scaled_identity(m: int, c: float) -> np.ndarray:
    out = c * np.eye(m)
    out.setflags(write=False)
    return out


class DampedLeastSquares:
    """Applies ``J^# y`` for a sequence of right-hand sides, factorising ``J J^T`` once.

    Args:
        J: Matrix of shape (m, n), ``m <= n`` expected.
        damping: Damping factor ``lambda_max`` (0: Moore-Penrose).
        threshold: Singular value below which damping starts (0: constant damping).
        s_min_squared: Smallest eigenvalue of ``J J^T`` if already known (saves one
            eigenvalue computation); computed when damping is adaptive and it is None.

    """

    def __init__(
        self,
        J: np.ndarray,
        damping: float = 0.0,
        threshold: float = 0.0,
        s_min_squared: float | None = None,
    ):
        self.J = J
        self.damping, self.threshold = damping, threshold
        m = J.shape[0]
        M = J.dot(J.T)
        if damping > 0.0 and threshold > 0.0 and s_min_squared is None and m:
            # One Cholesky factorisation decides the adaptive damping (docs/theory.md,
            # "Speed"): away from singularities no eigenvalue is computed.
            if exceeds_threshold(M, threshold**2):
                s_min_squared = threshold**2
            else:
                s_min_squared = float(np.linalg.eigvalsh(M)[0])
        self.lambda_squared = lam2 = damping_squared(
            s_min_squared if s_min_squared is not None else 0.0, damping, threshold
        )
        if lam2 > 0.0:
            M.flat[:: m + 1] += lam2
        self._chol = M
        mindiag = 1e-12 * max(M.diagonal().tolist()) if m else 0.0
        self._rank = mujoco.mju_cholFactor(M, mindiag) if m else 0
        self._pinv: np.ndarray | None = None
        if self._rank < m:  # Rank deficient and undamped: use the SVD-based inverse.
            self._pinv = pseudo_inverse(J, np.sqrt(self.lambda_squared))
        self._x = np.empty(m)

    def apply_leading(self, k: int, y: np.ndarray) -> np.ndarray:
        """``J_k^# y`` for the first ``k`` rows ``J_k`` of ``J`` (:meth:`leading`).

        Undamped and of full rank, it solves with the leading block of this factor directly.
        """
        if self.lambda_squared > 0.0 or self._pinv is not None or k == 0:
            return self.leading(k).apply(y)
        x = self._x[:k]  # scratch, as apply's
        mujoco.mju_cholSolve(x, self._chol[:k, :k].copy(), np.ascontiguousarray(y, dtype=float))
        return x.dot(self.J[:k])

    def leading(self, k: int) -> DampedLeastSquares:
        """The same pseudo-inverse for the first ``k`` rows of ``J``, ``J_k^#``.

        When ``J`` is undamped and of full row rank, so is ``J_k`` (Cauchy interlacing:
        ``s_min(J_k) >= s_min(J)``), and the Cholesky factor of ``J_k J_k^T`` is the
        leading ``k x k`` block of that of ``J J^T``: it is reused, nothing is
        factorised again. Otherwise ``J_k`` gets its own factorisation (and damping).
        """
        if self.lambda_squared > 0.0 or self._pinv is not None:
            return DampedLeastSquares(self.J[:k], self.damping, self.threshold)
        out = DampedLeastSquares.__new__(DampedLeastSquares)
        out.J = self.J[:k]
        out.damping, out.threshold = self.damping, self.threshold
        out.lambda_squared = 0.0
        out._chol = self._chol[:k, :k].copy()
        out._rank = k
        out._pinv = None
        out._x = np.empty(k)
        return out

    def apply(self, y: np.ndarray) -> np.ndarray:
        """``J^# y``, shape (n,)."""
        if self._pinv is not None:
            return self._pinv @ y
        if y.size == 0:
            return np.zeros(self.J.shape[1])
        mujoco.mju_cholSolve(self._x, self._chol, np.ascontiguousarray(y, dtype=float))
        return self._x.dot(self.J)


def pseudo_inverse(J: np.ndarray, damping: float = 0.0, threshold: float = 0.0) -> np.ndarray:
    """Return the matrix ``J^# = V diag(s / (s^2 + lambda^2)) U^T`` from the SVD of ``J``.

    Same damping rule as :class:`DampedLeastSquares` (module docstring); singular values
    below ``1e-12 * max(s)`` are treated as zero when undamped.

    Args:
        J: Matrix of shape (m, n).
        damping: Damping factor ``lambda_max``.
        threshold: Singular value below which damping starts (0: constant damping).

    Returns:
        ``J^#`` of shape (n, m).

    """
    if J.shape[0] == 0:
        return np.zeros((J.shape[1], 0))
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    lam2 = damping_squared(float(s[-1] ** 2), damping, threshold)
    if lam2 > 0.0:
        inv = s / (s**2 + lam2)
    else:
        cutoff = 1e-12 * s[0]
        inv = np.where(s > cutoff, 1.0 / np.where(s > cutoff, s, 1.0), 0.0)
    return (Vt.T * inv) @ U.T
