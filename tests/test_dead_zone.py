"""Tests of bfr_qp.dead_zone: eq. 8 (dead zone), eq. 11 (saturation), eq. 12 (limits)."""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp.dead_zone import dead_zone, dead_zone_limits, saturate, saturation_limits
from bfr_qp.exceptions import DeadZoneError

INF = np.inf


def test_dead_zone_values() -> None:
    e_lo, e_hi = np.full(7, -0.5), np.full(7, 1.0)
    x = np.array([-2.0, -0.5, -0.2, 0.0, 0.7, 1.0, 3.0])
    assert dead_zone(x, e_lo, e_hi).tolist() == [-1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]


def test_dead_zone_per_axis_and_infinite() -> None:
    x = np.array([5.0, -5.0, 5.0, -5.0])
    e_lo = np.array([-INF, -INF, -1.0, -1.0])
    e_hi = np.array([1.0, 1.0, INF, INF])
    assert dead_zone(x, e_lo, e_hi).tolist() == [4.0, 0.0, 0.0, -4.0]
    # Fully infinite zone: never active.
    assert dead_zone(np.array([1e9]), np.array([-INF]), np.array([INF])).tolist() == [0.0]
    # Empty zone [0, 0]: the dead zone is the identity.
    assert dead_zone(np.array([0.3, -0.2]), np.zeros(2), np.zeros(2)).tolist() == [0.3, -0.2]


def test_dead_zone_is_continuous_at_the_edges() -> None:
    e_lo, e_hi = np.array([-0.3]), np.array([0.2])
    for edge in (-0.3, 0.2):
        for eps in (1e-12, 1e-9):
            assert abs(dead_zone(np.array([edge + eps]), e_lo, e_hi)[0]) <= 2.0 * eps
            assert abs(dead_zone(np.array([edge - eps]), e_lo, e_hi)[0]) <= 2.0 * eps


def test_saturate_values() -> None:
    a = np.array([-3.0, -1.0, 0.0, 0.5, 2.0, 9.0])
    out = saturate(a, np.full(6, -1.0), np.full(6, 2.0))
    assert out.tolist() == [-1.0, -1.0, 0.0, 0.5, 2.0, 2.0]
    # One-sided and infinite limits.
    a = np.array([-1e6, 1e6, -1e6, 1e6])
    out = saturate(a, np.array([-INF, -INF, -2.0, -2.0]), np.array([3.0, 3.0, INF, INF]))
    assert out.tolist() == [-1e6, 3.0, -2.0, 1e6]


def test_saturation_limits() -> None:
    lo, hi, kp = (
        np.array([-0.02, -INF, -0.1]),
        np.array([0.01, 0.3, INF]),
        np.array([10.0, 5.0, 2.0]),
    )
    v_lo, v_hi = saturation_limits(lo, hi, kp, 0.5)
    assert v_lo.tolist() == pytest.approx([-0.1, -INF, -0.1])
    assert v_hi.tolist() == pytest.approx([0.05, 0.75, INF])
    for bad in (0.0, -0.1, 1.5, np.nan):
        with pytest.raises(DeadZoneError, match="fraction"):
            saturation_limits(lo, hi, kp, bad)


def test_dead_zone_limits_eq12_values() -> None:
    lo, hi = np.array([-0.02, -0.2]), np.array([0.01, 0.4])
    v_lo, v_hi = np.array([-0.05, -0.5]), np.array([0.04, 1.0])
    kp = np.array([10.0, 5.0])
    e_lo, e_hi = dead_zone_limits(lo, hi, v_lo, v_hi, kp)
    # e_lo = lo - v_lo/Kp, e_hi = hi - v_hi/Kp
    assert e_lo.tolist() == pytest.approx([-0.015, -0.1])
    assert e_hi.tolist() == pytest.approx([0.006, 0.2])


def test_fraction_gives_scaled_dead_zone() -> None:
    lo, hi, kp = np.array([-0.02, -0.2]), np.array([0.01, 0.5]), np.array([10.0, 3.0])
    for a in (0.1, 0.5, 1.0):
        v_lo, v_hi = saturation_limits(lo, hi, kp, a)
        e_lo, e_hi = dead_zone_limits(lo, hi, v_lo, v_hi, kp)
        assert np.allclose(e_lo, (1.0 - a) * lo, atol=1e-15)
        assert np.allclose(e_hi, (1.0 - a) * hi, atol=1e-15)


def test_dead_zone_limits_infinite_one_sided_bounds() -> None:
    lo, hi = np.array([-INF, -0.1]), np.array([0.1, INF])
    kp = np.array([10.0, 10.0])
    # Finite saturation on the infinite side: the zone stays infinite there.
    e_lo, e_hi = dead_zone_limits(lo, hi, np.array([-1.0, -0.5]), np.array([0.5, 1.0]), kp)
    assert e_lo.tolist() == [-INF, pytest.approx(-0.05)]
    assert e_hi.tolist() == [pytest.approx(0.05), INF]
    # Infinite saturation on the infinite side (what a fraction gives): no NaN.
    v_lo, v_hi = saturation_limits(lo, hi, kp, 0.5)
    e_lo, e_hi = dead_zone_limits(lo, hi, v_lo, v_hi, kp)
    assert e_lo.tolist() == [-INF, pytest.approx(-0.05)]
    assert e_hi.tolist() == [pytest.approx(0.05), INF]
    assert not np.isnan(e_lo).any() and not np.isnan(e_hi).any()


def test_bound_holds_at_the_edges() -> None:
    """At delta = hi the commanded rate -Kp dz + sat is <= 0; at delta = lo it is >= 0."""
    lo, hi, kp = np.array([-0.02]), np.array([0.01]), np.array([10.0])
    v_lo, v_hi = np.array([-0.08]), np.array([0.05])
    e_lo, e_hi = dead_zone_limits(lo, hi, v_lo, v_hi, kp)
    for xdot in np.linspace(-10.0, 10.0, 41):
        s = saturate(np.array([xdot]), v_lo, v_hi)
        assert (-kp * dead_zone(hi, e_lo, e_hi) + s)[0] <= 1e-15
        assert (-kp * dead_zone(lo, e_lo, e_hi) + s)[0] >= -1e-15


def test_narrow_bounds_raise() -> None:
    # hi - lo = 0.02 < (v_hi - v_lo)/Kp = 0.03
    with pytest.raises(DeadZoneError, match="axis 'z'.*narrower"):
        dead_zone_limits(
            np.array([-0.01]),
            np.array([0.01]),
            np.array([-0.15]),
            np.array([0.15]),
            np.array([10.0]),
            axes=np.array([2]),
        )
    # Exactly at the limit hi - lo = (v_hi - v_lo)/Kp: accepted, zone is one point.
    e_lo, e_hi = dead_zone_limits(
        np.array([-0.01]), np.array([0.01]), np.array([-0.1]), np.array([0.1]), np.array([10.0])
    )
    assert e_lo[0] == pytest.approx(e_hi[0], abs=1e-15)


@pytest.mark.parametrize(
    ("v_lo", "v_hi"), [(0.0, 0.1), (0.1, 0.2), (-0.1, 0.0), (-0.2, -0.1), (np.nan, 0.1)]
)
def test_bad_saturation_signs_raise(v_lo: float, v_hi: float) -> None:
    with pytest.raises(DeadZoneError, match="axis 'rx'.*v_lo < 0 < v_hi"):
        dead_zone_limits(
            np.array([-0.5]),
            np.array([0.5]),
            np.array([v_lo]),
            np.array([v_hi]),
            np.array([1.0]),
            axes=np.array([3]),
        )


def test_kernels_compiled_equal_numpy_path() -> None:
    """dead_zone_values, saturate, direction_scale, clip_secondary: compiled == numpy."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.dead_zone import clip_secondary, dead_zone_values, direction_scale, saturate_values

    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(1, 6))
        x = rng.normal(size=n)
        lo, hi = -rng.uniform(0.0, 1.0, size=n), rng.uniform(0.0, 1.0, size=n)
        lo[rng.uniform(size=n) < 0.2] = -INF
        x[rng.uniform(size=n) < 0.2] = 0.0
        for kernel, args in (
            (dead_zone_values, (x, lo, hi)),
            (saturate_values, (x, lo, hi)),
            (direction_scale, (x, lo, hi)),
            (clip_secondary, (x, lo, hi, "axis")),
            (clip_secondary, (x, lo, hi, "direction")),
        ):
            np.testing.assert_allclose(kernel(*args), numpy_path(kernel)(*args), rtol=1e-12)
        # Independent reference of eq. 8.
        expected = np.where(x > hi, x - hi, np.where(x < lo, x - lo, 0.0))
        np.testing.assert_array_equal(dead_zone_values(x, lo, hi), expected)


def test_moving_bound_kernels_compiled_equal_numpy_path() -> None:
    """inward_speeds, shifted_bounds, dead_zone_limit_values, moving_limits: both paths."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.dead_zone import (
        dead_zone_limit_values,
        inward_speeds,
        moving_limits,
        saturation_values,
        shifted_bounds,
    )

    rng = np.random.default_rng(8)
    dt, checked = 0.004, 0
    for trial in range(80):
        n = int(rng.integers(1, 4))
        lo, hi = -rng.uniform(0.01, 0.1, size=n), rng.uniform(0.01, 0.1, size=n)
        if trial % 5 == 0:
            lo[0] = -INF
        lo_rate, hi_rate = rng.normal(scale=0.05, size=n), rng.normal(scale=0.05, size=n)
        lo_next, hi_next = lo + lo_rate * dt, hi + hi_rate * dt
        kp = np.full(n, 10.0)
        fraction = (0.5, 1.0, 0.0)[trial % 3]
        v_lo, v_hi = -0.2 * np.ones(n), 0.2 * np.ones(n)
        bounds = (lo, hi, lo_rate, hi_rate, lo_next, hi_next)
        r_lo, r_hi = inward_speeds(*bounds, dt)
        cases = [
            (inward_speeds, (*bounds, dt)),
            (shifted_bounds, (lo, hi, r_lo, r_hi, kp, v_lo, v_hi, fraction == 0.0)),
            (dead_zone_limit_values, (lo, hi, v_lo, v_hi, kp)),
            (saturation_values, (lo, hi, kp, 0.5)),
            (moving_limits, (*bounds, kp, fraction, v_lo, v_hi, dt)),
        ]
        for kernel, args in cases:
            for a, b in zip(kernel(*args), numpy_path(kernel)(*args), strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=0.0)
        # Independent reference: docs/theory.md, "Bounds that move", in numpy.
        with np.errstate(invalid="ignore"):  # -inf - (-inf) on an infinite bound
            mean_rate = (lo_next - lo) / dt
        expected_r_lo = np.where(
            np.isfinite(lo), np.maximum.reduce([lo_rate, mean_rate, np.zeros(n)]), 0
        )
        np.testing.assert_allclose(r_lo, expected_r_lo, rtol=1e-12)
        inward_hi = np.maximum.reduce([-hi_rate, (hi - hi_next) / dt, np.zeros(n)])
        np.testing.assert_allclose(r_hi, inward_hi, rtol=1e-12)
        s_lo, s_hi, e_lo, e_hi, ok = moving_limits(*bounds, kp, fraction, v_lo, v_hi, dt)
        if ok:
            checked += 1
            lo_s, hi_s = lo + r_lo / kp, hi - r_hi / kp
            if fraction:
                np.testing.assert_allclose(
                    (s_lo, s_hi), (fraction * kp * lo_s, fraction * kp * hi_s)
                )
            with np.errstate(invalid="ignore"):
                ref_lo = np.where(np.isinf(lo_s), lo_s, lo_s - s_lo / kp)
            np.testing.assert_allclose(e_lo, ref_lo, rtol=1e-12)
            np.testing.assert_allclose(e_hi, hi_s - s_hi / kp, rtol=1e-12)
    assert checked > 20


def test_saturate_takes_array_likes() -> None:
    """The public eq. 11 broadcasts lists and scalars, as numpy's clip does."""
    assert saturate([-2.0, 0.5, 3.0], -1.0, [1.0, 1.0, 2.0]).tolist() == [-1.0, 0.5, 2.0]
    assert saturate(5.0, -1.0, 1.0).shape == ()
    np.testing.assert_array_equal(saturate(np.ones((2, 3)), 0.0, 0.5), np.full((2, 3), 0.5))
