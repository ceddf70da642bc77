"""Moore-Penrose and damped pseudo-inverses (the ``J^#`` of the paper's eq. 5).

``J^# = J^T (J J^T + lambda^2 I)^{-1}``: ``lambda = 0`` is the Moore-Penrose inverse of
a full-row-rank ``J``. With a ``threshold > 0`` the damping is adaptive (Nakamura and
Hanafusa): ``lambda^2 = damping^2 (1 - (s_min / threshold)^2)`` when the smallest
singular value ``s_min`` of ``J`` falls below ``threshold``, zero otherwise, so the
result is exact away from singularities. With ``threshold = 0`` it is constant.
Whether ``s_min`` is below ``threshold`` is decided by one Cholesky factorisation of
``J J^T - threshold^2 I`` (:func:`exceeds_threshold`); ``s_min`` itself (an eigenvalue
computation) is needed only when it is, near a singularity.

The numeric work is done by kernels (:mod:`bfr_qp.compiled`): :func:`pinv_matrix` forms
``J^#`` itself, which the law's compiled step applies (:mod:`bfr_qp.law`).
"""

from __future__ import annotations

import numpy as np

from .compiled import kernel

_TINY = float(np.finfo(float).tiny)


@kernel
def damping_squared(s_min_squared: float, damping: float, threshold: float) -> float:
    """``lambda^2`` for the smallest squared singular value ``s_min^2`` of ``J``."""
    if damping <= 0.0:
        return 0.0
    if threshold <= 0.0:
        return damping**2
    ratio = s_min_squared / threshold**2
    return damping**2 * (1.0 - ratio) if ratio < 1.0 else 0.0


@kernel
def cholesky(M: np.ndarray, mindiag: float) -> tuple[np.ndarray, bool]:
    """``(L, full)``: lower ``L`` with ``L L^T = M``; ``full`` when every pivot is ``>= mindiag``.

    A symmetric ``M`` that is not positive definite (or holds NaN) gives ``full = False``
    and ``L`` of zeros.
    """
    try:
        L = np.linalg.cholesky(M)
    except Exception:  # not positive definite
        return np.zeros_like(M), False
    for i in range(M.shape[0]):  # the pivots are the squares of L's diagonal
        if not L[i, i] * L[i, i] >= mindiag:
            return L, False
    return L, True


@kernel
def exceeds_threshold(M: np.ndarray, threshold_squared: float) -> bool:
    """Whether the smallest eigenvalue of the symmetric ``M`` is above ``threshold_squared``.

    ``M - threshold_squared I`` is positive definite exactly then, which one Cholesky
    factorisation decides: every pivot positive. A pivot that is not (above the
    smallest normal number) means the smallest eigenvalue is at or below the threshold,
    up to rounding; the caller then computes it (adaptive damping, module docstring).
    """
    shifted = M.copy()
    for i in range(M.shape[0]):
        shifted[i, i] -= threshold_squared
    return cholesky(shifted, _TINY)[1]


@kernel
def _damped_gram(
    J: np.ndarray, damping: float, threshold: float, s_min_squared: float
) -> tuple[np.ndarray, float]:
    """``(J J^T + lambda^2 I, lambda^2)`` with the damping rule of the module docstring.

    ``s_min_squared < 0``: unknown; one Cholesky factorisation decides whether the
    adaptive damping acts, an eigenvalue only when it does (docs/theory.md, section 5,
    "How the law computes this fast").
    """
    M = J.dot(J.T)
    m = M.shape[0]
    if damping > 0.0 and threshold > 0.0 and s_min_squared < 0.0 and m:
        if exceeds_threshold(M, threshold**2):
            s_min_squared = threshold**2
        else:
            s_min_squared = np.linalg.eigvalsh(M)[0]
    lam2 = damping_squared(max(s_min_squared, 0.0), damping, threshold)
    for i in range(m):
        M[i, i] += lam2
    return M, lam2


@kernel
def _largest_diagonal(M: np.ndarray) -> float:
    """The largest diagonal entry of the square ``M`` (0 for 0 x 0)."""
    largest = 0.0
    for i in range(M.shape[0]):
        largest = max(largest, M[i, i])
    return largest


@kernel
def pinv_matrix(
    J: np.ndarray, damping: float, threshold: float, s_min_squared: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """``(J^#, lambda^2, L^{-1})`` for ``J`` of shape (m, n), ``J^#`` of shape (n, m).

    ``J^# = (L^{-1} J)^T L^{-1}`` from the Cholesky factor ``L`` of ``J J^T + lambda^2 I``
    (:func:`_damped_gram`; ``s_min_squared < 0`` when unknown). Undamped and rank
    deficient (a pivot below ``1e-12`` of the largest diagonal entry), ``J^#`` is the
    SVD-based :func:`svd_pseudo_inverse` and ``L^{-1}`` is empty (0 x 0).

    With adaptive damping and ``s_min`` unknown the undamped factor is tried first:
    ``|L^{-1}|_F^2 = trace((J J^T)^{-1}) >= 1 / s_min^2``, so a value below
    ``1 / threshold^2`` proves ``s_min > threshold`` (no damping) without the
    factorisation of :func:`exceeds_threshold` (docs/theory.md, section 5).
    """
    m, n = J.shape
    if m == 0:
        return np.zeros((n, 0)), 0.0, np.zeros((0, 0))
    if damping > 0.0 and threshold > 0.0 and s_min_squared < 0.0:
        M = J.dot(J.T)
        L, full = cholesky(M, 1e-12 * _largest_diagonal(M))
        if full:
            L_inv = np.linalg.inv(L)  # lower triangular, as L
            if np.sum(L_inv * L_inv) * threshold**2 < 1.0:
                return L_inv.dot(J).T.dot(L_inv), 0.0, L_inv
    M, lam2 = _damped_gram(J, damping, threshold, s_min_squared)
    L, full = cholesky(M, 1e-12 * _largest_diagonal(M))
    if not full:  # rank deficient and undamped: the SVD-based inverse
        return svd_pseudo_inverse(J, np.sqrt(lam2), 0.0), lam2, np.zeros((0, 0))
    L_inv = np.linalg.inv(L)  # lower triangular, as L
    return L_inv.dot(J).T.dot(L_inv), lam2, L_inv


@kernel
def leading_pinv(
    J: np.ndarray, k: int, lam2: float, L_inv: np.ndarray, damping: float, threshold: float
) -> np.ndarray:
    """``J_k^#`` for the first ``k`` rows ``J_k`` of ``J`` (``lam2``, ``L_inv``: :func:`pinv_matrix`'s).

    When ``J`` is undamped and of full row rank, so is ``J_k`` (Cauchy interlacing:
    ``s_min(J_k) >= s_min(J)``), and the inverse Cholesky factor of ``J_k J_k^T`` is the
    leading ``k x k`` block of that of ``J J^T``: nothing is factorised again. Otherwise
    ``J_k`` gets its own factorisation (and damping).
    """
    J_k = J[:k]
    if lam2 > 0.0 or L_inv.shape[0] == 0 or k == 0:
        return pinv_matrix(J_k, damping, threshold, -1.0)[0]
    B = np.ascontiguousarray(L_inv[:k, :k])
    return B.dot(J_k).T.dot(B)


class DampedLeastSquares:
    """``J^# y`` for a sequence of right-hand sides, ``J^#`` formed once (:func:`pinv_matrix`).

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
        self.J = J = np.ascontiguousarray(J, dtype=float)
        self.damping, self.threshold = float(damping), float(threshold)
        known = -1.0 if s_min_squared is None else float(s_min_squared)
        self._pinv, self.lambda_squared, self._L_inv = pinv_matrix(
            J, self.damping, self.threshold, known
        )

    def apply_leading(self, k: int, y: np.ndarray) -> np.ndarray:
        """``J_k^# y`` for the first ``k`` rows ``J_k`` of ``J`` (:meth:`leading`)."""
        return self.leading(k).apply(y)

    def leading(self, k: int) -> DampedLeastSquares:
        """The same pseudo-inverse for the first ``k`` rows of ``J``, ``J_k^#`` (:func:`leading_pinv`).

        Undamped and of full rank, the factorisation of ``J`` is reused; otherwise
        ``J_k`` gets its own (and its own damping).
        """
        if self.lambda_squared > 0.0 or self._L_inv.shape[0] == 0:
            return DampedLeastSquares(self.J[:k], self.damping, self.threshold)
        out = DampedLeastSquares.__new__(DampedLeastSquares)
        out.J = self.J[:k]
        out.damping, out.threshold = self.damping, self.threshold
        out.lambda_squared = 0.0
        out._pinv = leading_pinv(self.J, k, 0.0, self._L_inv, self.damping, self.threshold)
        out._L_inv = np.ascontiguousarray(self._L_inv[:k, :k])
        return out

    def apply(self, y: np.ndarray) -> np.ndarray:
        """``J^# y``, shape (n,)."""
        if y.size == 0:
            return np.zeros(self.J.shape[1])
        return self._pinv.dot(y)


def pseudo_inverse(J: np.ndarray, damping: float = 0.0, threshold: float = 0.0) -> np.ndarray:
    """Return the matrix ``J^# = V diag(s / (s^2 + lambda^2)) U^T`` from the SVD of ``J``.

    :func:`svd_pseudo_inverse` of ``J`` as a float array (any array-like of shape (m, n)).
    """
    J = np.ascontiguousarray(J, dtype=float)
    return svd_pseudo_inverse(J, float(damping), float(threshold))


@kernel
def svd_pseudo_inverse(J: np.ndarray, damping: float, threshold: float) -> np.ndarray:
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
    lam2 = damping_squared(s[-1] ** 2, damping, threshold)
    if lam2 > 0.0:
        inv = s / (s**2 + lam2)
    else:
        cutoff = 1e-12 * s[0]
        inv = np.where(s > cutoff, 1.0 / np.where(s > cutoff, s, 1.0), 0.0)
    return (Vt.T * inv).dot(U.T)
