"""The pseudo-inverse of eq. 5 (bfr_qp.pseudo_inverse, docs/theory.md, section 5)."""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp.pseudo_inverse import DampedLeastSquares, damping_squared, pseudo_inverse

RNG = np.random.default_rng(20261213)


def _matrix(m: int, n: int, rank: int | None = None) -> np.ndarray:
    A = RNG.standard_normal((m, n))
    if rank is not None:  # keep `rank` singular values, zero the rest
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        s[rank:] = 0.0
        A = (U * s) @ Vt
    return A


def _penrose(J: np.ndarray, X: np.ndarray, tol: float) -> None:
    """The four Moore-Penrose conditions."""
    np.testing.assert_allclose(J @ X @ J, J, atol=tol)
    np.testing.assert_allclose(X @ J @ X, X, atol=tol)
    np.testing.assert_allclose((J @ X).T, J @ X, atol=tol)
    np.testing.assert_allclose((X @ J).T, X @ J, atol=tol)


@pytest.mark.parametrize(("m", "n"), [(6, 7), (3, 3), (5, 7), (1, 4)])
def test_undamped_is_moore_penrose(m: int, n: int) -> None:
    J = _matrix(m, n)
    X = pseudo_inverse(J)
    _penrose(J, X, 1e-10)
    np.testing.assert_allclose(X, np.linalg.pinv(J), atol=1e-10)
    dls = DampedLeastSquares(J)
    y = RNG.standard_normal(m)
    np.testing.assert_allclose(dls.apply(y), np.linalg.pinv(J) @ y, atol=1e-10)
    assert dls.lambda_squared == 0.0


@pytest.mark.parametrize(("m", "n", "rank"), [(6, 7, 4), (3, 3, 2), (6, 6, 1)])
def test_rank_deficient_matches_numpy(m: int, n: int, rank: int) -> None:
    J = _matrix(m, n, rank)
    X = pseudo_inverse(J)
    _penrose(J, X, 1e-9)
    np.testing.assert_allclose(X, np.linalg.pinv(J, rcond=1e-12), atol=1e-9)
    # the Cholesky path detects the rank deficiency and falls back to the SVD
    y = RNG.standard_normal(m)
    np.testing.assert_allclose(DampedLeastSquares(J).apply(y), X @ y, atol=1e-9)


def test_damped_is_tikhonov_regularised_least_squares() -> None:
    J = _matrix(6, 7)
    lam = 0.3
    expected = J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(6))
    np.testing.assert_allclose(pseudo_inverse(J, damping=lam), expected, atol=1e-12)
    y = RNG.standard_normal(6)
    dls = DampedLeastSquares(J, damping=lam)
    np.testing.assert_allclose(dls.apply(y), expected @ y, atol=1e-12)
    assert dls.lambda_squared == pytest.approx(lam**2)
    # J^# y minimises |J x - y|^2 + lam^2 |x|^2: the normal equations hold
    x = dls.apply(y)
    np.testing.assert_allclose(J.T @ (J @ x - y) + lam**2 * x, 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("s_min", "damping", "threshold", "expected"),
    [
        (0.10, 0.05, 0.05, 0.0),  # above the threshold: no damping
        (0.05, 0.05, 0.05, 0.0),  # at the threshold
        (0.025, 0.05, 0.05, 0.05**2 * (1 - 0.25)),  # lambda^2 = d^2 (1 - (s/th)^2)
        (0.0, 0.05, 0.05, 0.05**2),  # at a singularity: full damping
        (0.5, 0.05, 0.0, 0.05**2),  # threshold 0: constant damping
        (0.0, 0.0, 0.05, 0.0),  # damping 0: Moore-Penrose
    ],
)
def test_damping_rule(s_min: float, damping: float, threshold: float, expected: float) -> None:
    assert damping_squared(s_min**2, damping, threshold) == pytest.approx(expected, abs=1e-15)


def test_adaptive_damping_uses_the_smallest_singular_value() -> None:
    U, _ = np.linalg.qr(RNG.standard_normal((3, 3)))
    V, _ = np.linalg.qr(RNG.standard_normal((5, 5)))
    s = np.array([1.0, 0.5, 0.02])
    J = (U * s) @ V[:3]
    dls = DampedLeastSquares(J, damping=0.1, threshold=0.04)
    lam2 = 0.1**2 * (1 - (0.02 / 0.04) ** 2)
    assert dls.lambda_squared == pytest.approx(lam2, rel=1e-9)
    expected = V[:3].T @ np.diag(s / (s**2 + lam2)) @ U.T
    np.testing.assert_allclose(pseudo_inverse(J, 0.1, 0.04), expected, atol=1e-12)
    y = RNG.standard_normal(3)
    np.testing.assert_allclose(dls.apply(y), expected @ y, atol=1e-12)
    # a known s_min^2 is used as given
    assert DampedLeastSquares(J, 0.1, 0.04, s_min_squared=1.0).lambda_squared == 0.0


def test_empty_rows() -> None:
    J = np.zeros((0, 4))
    assert pseudo_inverse(J).shape == (4, 0)
    np.testing.assert_array_equal(DampedLeastSquares(J).apply(np.zeros(0)), np.zeros(4))


def test_cholesky_decides_the_adaptive_damping_as_the_eigenvalue_does() -> None:
    from bfr_qp.pseudo_inverse import exceeds_threshold

    rng = np.random.default_rng(11)
    decided = {True: 0, False: 0}
    for _ in range(300):
        J = rng.normal(size=(5, 7)) * rng.uniform(0.01, 1.0, size=(5, 1))
        M = J @ J.T
        threshold = float(rng.uniform(0.01, 0.6))
        s2 = float(np.linalg.eigvalsh(M)[0])
        if abs(s2 - threshold**2) < 1e-9:
            continue
        assert exceeds_threshold(M, threshold**2) == (s2 > threshold**2)
        decided[s2 > threshold**2] += 1
        dls = DampedLeastSquares(J, 0.05, threshold)
        assert dls.lambda_squared == pytest.approx(damping_squared(s2, 0.05, threshold), abs=1e-15)
    assert min(decided.values()) > 20  # both sides of the threshold were exercised


@pytest.mark.parametrize("damping", [0.0, 0.05])
def test_leading_rows_share_the_factorisation(damping: float) -> None:
    rng = np.random.default_rng(12)
    for scale in (1.0, 0.02):  # undamped, then damped near a singularity
        J = rng.normal(size=(5, 7))
        J[4] = J[3] + scale * 1e-2 * rng.normal(size=7)
        dls = DampedLeastSquares(J, damping, 0.05)
        for k in (0, 2, 4, 5):
            y = rng.normal(size=k)
            own = DampedLeastSquares(J[:k], damping, 0.05)
            np.testing.assert_allclose(dls.leading(k).apply(y), own.apply(y), atol=1e-10)
            np.testing.assert_allclose(dls.apply_leading(k, y), own.apply(y), atol=1e-10)
            if damping == 0.0 and k:
                np.testing.assert_allclose(own.apply(y), np.linalg.pinv(J[:k]) @ y, atol=1e-8)


def test_kernels_compiled_equal_numpy_path() -> None:
    """pinv_matrix, leading_pinv, cholesky and pseudo_inverse: compiled == numpy (1e-12)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.pseudo_inverse import (
        cholesky,
        exceeds_threshold,
        leading_pinv,
        pinv_matrix,
        svd_pseudo_inverse,
    )

    rng = np.random.default_rng(13)
    for trial in range(60):
        m = 1 + trial % 6
        J = rng.normal(size=(m, 7)) * rng.uniform(0.01, 1.0, size=(m, 1))
        if trial % 5 == 0 and m > 1:  # rank deficient
            J[-1] = J[0]
        damping, threshold = (0.0, 0.05)[trial % 2], (0.0, 0.05, 0.3)[trial % 3]
        fast = pinv_matrix(J, damping, threshold, -1.0)
        slow = numpy_path(pinv_matrix)(J, damping, threshold, -1.0)
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        P, lam2, L_inv = fast
        # Independent reference: the SVD formula of the module docstring.
        np.testing.assert_allclose(P, pseudo_inverse(J, np.sqrt(lam2)), atol=1e-8)
        for k in range(m + 1):
            args = (J, k, lam2, L_inv, damping, threshold)
            np.testing.assert_allclose(
                leading_pinv(*args), numpy_path(leading_pinv)(*args), rtol=1e-12, atol=1e-12
            )
        M = J @ J.T
        for kernel, kargs in (
            (cholesky, (M, 1e-12)),
            (exceeds_threshold, (M, threshold**2)),
            (svd_pseudo_inverse, (J, damping, threshold)),
            (damping_squared, (float(np.linalg.eigvalsh(M)[0]), damping, threshold)),
        ):
            fast, slow = kernel(*kargs), numpy_path(kernel)(*kargs)
            for a, b in zip(*((r,) if not isinstance(r, tuple) else r for r in (fast, slow))):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_trace_bound_proves_no_damping() -> None:
    """trace((J J^T)^{-1}) < 1 / threshold^2 implies s_min > threshold: lambda = 0 then."""
    from bfr_qp.pseudo_inverse import exceeds_threshold, pinv_matrix

    rng = np.random.default_rng(14)
    proved = 0
    for _ in range(300):
        J = rng.normal(size=(5, 7)) * rng.uniform(0.05, 1.0, size=(5, 1))
        M = J @ J.T
        threshold = float(rng.uniform(0.01, 0.4))
        if np.trace(np.linalg.inv(M)) * threshold**2 < 1.0:
            proved += 1
            assert exceeds_threshold(M, threshold**2)
            assert np.linalg.eigvalsh(M)[0] > threshold**2
        _, lam2, _ = pinv_matrix(J, 0.05, threshold, -1.0)
        assert lam2 == pytest.approx(
            damping_squared(float(np.linalg.eigvalsh(M)[0]), 0.05, threshold), abs=1e-15
        )
    assert 20 < proved < 280  # both cases exercised
