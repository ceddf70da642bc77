"""Tests of bfr_qp.so3: hat map, exp/log and the inverse right Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp import so3

RNG_SEED = 20240601


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def test_skew_is_cross_product() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        K = so3.skew(a)
        assert np.allclose(K @ b, np.cross(a, b), atol=1e-15)
        assert np.allclose(K, -K.T, atol=0.0)


def test_exp_is_a_rotation() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        R = so3.exp(rng.normal(size=3) * 2.0)
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_exp_log_round_trip_random() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        theta = rng.uniform(0.0, np.pi - 1e-3)
        phi = theta * random_unit(rng)
        assert np.abs(so3.log(so3.exp(phi)) - phi).max() < 1e-12
        # And the other way: exp(log(R)) == R for any rotation.
        R = so3.exp(rng.normal(size=3) * 3.0)
        assert np.abs(so3.exp(so3.log(R)) - R).max() < 1e-12


@pytest.mark.parametrize("theta", [0.0, 1e-12, 1e-9, 1e-6, 1e-5, 9.9e-5, 1e-4, 1.01e-4, 1e-3])
def test_exp_log_round_trip_near_zero(theta: float) -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        phi = theta * random_unit(rng)
        assert np.abs(so3.log(so3.exp(phi)) - phi).max() < 1e-15 + 1e-12 * theta
    # The small-angle branch of exp agrees with Rodrigues' closed form.
    phi = theta * random_unit(rng)
    K = so3.skew(phi)
    if theta > 0.0:
        closed = np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * (K @ K)
    else:
        closed = np.eye(3)
    assert np.abs(so3.exp(phi) - closed).max() < 1e-15


@pytest.mark.parametrize("gap", [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.05, 0.1])
def test_exp_log_round_trip_near_pi(gap: float) -> None:
    rng = np.random.default_rng(RNG_SEED)
    theta = np.pi - gap
    for _ in range(20):
        phi = theta * random_unit(rng)
        out = so3.log(so3.exp(phi))
        assert np.abs(out - phi).max() < 1e-9, (gap, out, phi)
        assert np.linalg.norm(out) <= np.pi


def test_log_at_pi_is_a_valid_logarithm() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        axis = random_unit(rng)
        R = so3.exp(np.pi * axis)
        phi = so3.log(R)
        assert np.linalg.norm(phi) == pytest.approx(np.pi, abs=1e-9)
        assert np.abs(so3.exp(phi) - R).max() < 1e-12
        assert abs(abs(phi @ axis) - np.pi) < 1e-9


def fd_right_jacobian_inverse(E: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Columns (log(E exp(h e_i)) - log(E exp(-h e_i))) / 2h."""
    out = np.empty((3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        out[:, i] = (so3.log(E @ so3.exp(e)) - so3.log(E @ so3.exp(-e))) / (2.0 * h)
    return out


def test_right_jacobian_inverse_matches_finite_differences() -> None:
    rng = np.random.default_rng(RNG_SEED)
    worst = 0.0
    thetas = list(rng.uniform(0.0, np.pi - 0.05, size=40)) + [
        0.0,
        1e-7,
        1e-4,
        9.99e-4,
        1.001e-3,
        0.5,
        np.pi - 0.1,
        np.pi - 0.05,
    ]
    for theta in thetas:
        phi = theta * random_unit(rng)
        E = so3.exp(phi)
        err = np.abs(so3.right_jacobian_inverse(phi) - fd_right_jacobian_inverse(E)).max()
        worst = max(worst, err)
    assert worst < 1e-6, worst


def test_right_jacobian_inverse_is_the_inverse_of_the_right_jacobian() -> None:
    # Jr(phi) = I - (1 - cos t)/t^2 [phi]x + (t - sin t)/t^3 [phi]x^2.
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        theta = rng.uniform(0.01, np.pi - 0.01)
        phi = theta * random_unit(rng)
        K = so3.skew(phi)
        Jr = (
            np.eye(3)
            - (1.0 - np.cos(theta)) / theta**2 * K
            + (theta - np.sin(theta)) / theta**3 * (K @ K)
        )
        assert np.abs(so3.right_jacobian_inverse(phi) @ Jr - np.eye(3)).max() < 1e-12


def closed_form_coefficient(theta: float) -> float:
    """Coefficient of [phi]x^2 as written in docs/conventions.md, section 1 (no series)."""
    return 1.0 / theta**2 - (1.0 + np.cos(theta)) / (2.0 * theta * np.sin(theta))


def test_series_near_zero_is_continuous_with_closed_form() -> None:
    rng = np.random.default_rng(RNG_SEED)
    axis = random_unit(rng)
    # Across the switch at |phi| = 1e-3 the coefficient must not jump.
    below = so3.right_jacobian_inverse((1e-3 * (1.0 - 1e-9)) * axis)
    above = so3.right_jacobian_inverse((1e-3 * (1.0 + 1e-9)) * axis)
    assert np.abs(below - above).max() < 1e-12
    # Series and closed form agree where both are accurate.
    for theta in (2e-3, 5e-3, 1e-2, 0.05, 0.1):
        phi = theta * axis
        K = so3.skew(phi)
        expected = np.eye(3) + 0.5 * K + closed_form_coefficient(theta) * (K @ K)
        assert np.abs(so3.right_jacobian_inverse(phi) - expected).max() < 1e-12
    # The 1/12 limit and the 1/2 [phi]x term are kept near zero.
    for theta in (0.0, 1e-8, 1e-6, 5e-4):
        phi = theta * axis
        K = so3.skew(phi)
        expected = np.eye(3) + 0.5 * K + (1.0 / 12.0 + theta**2 / 720.0) * (K @ K)
        assert np.abs(so3.right_jacobian_inverse(phi) - expected).max() < 1e-15
    assert np.array_equal(so3.right_jacobian_inverse(np.zeros(3)), np.eye(3))


def test_right_jacobian_inverse_finite_near_pi() -> None:
    rng = np.random.default_rng(RNG_SEED)
    axis = random_unit(rng)
    for gap in (1e-6, 1e-3, 0.05):
        theta = np.pi - gap
        phi = theta * axis
        K = so3.skew(phi)
        expected = np.eye(3) + 0.5 * K + closed_form_coefficient(theta) * (K @ K)
        J = so3.right_jacobian_inverse(phi)
        assert np.all(np.isfinite(J))
        assert np.abs(J - expected).max() < 1e-9


def test_log_matches_the_quaternion_route_of_mujoco() -> None:
    import mujoco

    rng = np.random.default_rng(RNG_SEED + 1)
    angles = list(rng.uniform(0.0, np.pi, size=200)) + [0.0, 1e-9, np.pi - 1e-9, np.pi]
    for theta in angles:
        R = so3.exp(theta * random_unit(rng))
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, R.reshape(9))
        quat = -quat if quat[0] < 0.0 else quat
        expected = np.empty(3)
        mujoco.mju_quat2Vel(expected, quat, 1.0)
        if theta > np.pi - 1e-6:  # at pi, phi and -phi are the same rotation
            assert np.abs(so3.exp(so3.log(R)) - R).max() < 1e-12
            continue
        np.testing.assert_allclose(so3.log(R), expected, atol=1e-12)


def test_scalar_forms_match_numpy() -> None:
    rng = np.random.default_rng(RNG_SEED + 2)
    A, B, v = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
    a9, b9 = so3.mat9(A), so3.mat9(B)
    np.testing.assert_allclose(so3.mat_t_mul(a9, b9), (A.T @ B).ravel(), atol=1e-14)
    np.testing.assert_allclose(so3.mat_mul_t(a9, b9), (A @ B.T).ravel(), atol=1e-14)
    np.testing.assert_allclose(so3.mat_vec(a9, v), A @ v, atol=1e-14)
    np.testing.assert_allclose(so3.mat_t_vec(a9, v), A.T @ v, atol=1e-14)
    np.testing.assert_allclose(so3.cross3(*v, *A[0]), np.cross(v, A[0]), atol=1e-14)


# Compiled and numpy paths of a kernel agree to this, relative (numba may reorder sums).
KERNEL_RTOL = 1e-12


def test_scalar_kernels_compiled_equal_numpy_path() -> None:
    """Every scalar kernel of so3 gives its numpy function's result (bfr_qp.compiled)."""
    from bfr_qp.compiled import numpy_path

    rng = np.random.default_rng(RNG_SEED + 3)
    for k in range(40):
        scale = (1e-5, 1e-2, 1.0, 3.1)[k % 4]
        phi = random_unit(rng) * scale
        R, A = so3.exp(phi), rng.normal(size=(3, 3))
        r9, a9, v = so3.mat9(R), so3.mat9(A), tuple(rng.normal(size=3).tolist())
        cases = [
            (so3.log9, (r9,)),
            (so3.right_jacobian_inverse9, tuple(phi.tolist())),
            (so3._identity_plus, (0.5, 0.1, *v)),
            (so3.mat_t_mul, (a9, r9)),
            (so3.mat_mul_t, (a9, r9)),
            (so3.mat_vec, (a9, v)),
            (so3.mat_t_vec, (a9, v)),
            (so3.cross3, (*v, *r9[:3])),
            (so3.entries9, (A,)),
        ]
        for kernel, args in cases:
            np.testing.assert_allclose(
                kernel(*args), numpy_path(kernel)(*args), rtol=KERNEL_RTOL, atol=1e-15
            )
        np.testing.assert_array_equal(so3.entries9(A), A.ravel())


def test_exp9_and_mat_mul_compiled_equal_numpy_path() -> None:
    """Rodrigues' kernel and the 3x3 product: compiled = numpy path (rtol 1e-12) = numpy's."""
    from bfr_qp.compiled import numpy_path

    rng = np.random.default_rng(12)
    for scale in (1e-6, 1e-3, 1.0, 3.0):
        for _ in range(10):
            phi = rng.normal(size=3) * scale
            fast = so3.exp9(*phi.tolist())
            np.testing.assert_allclose(
                fast, numpy_path(so3.exp9)(*phi.tolist()), rtol=1e-12, atol=1e-15
            )
            R = np.reshape(fast, (3, 3))
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
            if np.linalg.norm(phi) < 3.0:  # log's angle is in [0, pi]
                np.testing.assert_allclose(so3.log(R), phi, atol=1e-12)
            A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
            a9, b9 = tuple(A.ravel().tolist()), tuple(B.ravel().tolist())
            prod = so3.mat_mul(a9, b9)
            np.testing.assert_allclose(
                prod, numpy_path(so3.mat_mul)(a9, b9), rtol=1e-12, atol=1e-15
            )
            np.testing.assert_allclose(np.reshape(prod, (3, 3)), A @ B, rtol=1e-12, atol=1e-14)
