"""The tilt cone's bounded coordinates as kernels (bfr_qp.coordinates, docs/theory.md, section 8).

Numbers asserted: ``tilt_coordinates`` and ``tilt_row_into`` compiled against their numpy
path (1e-15 relative: the step guess's product ``J_swing dq`` is numpy's in one and the
BLAS numba links in the other, which may round its last bit differently; everything
else is the same IEEE operations) and against the formulas of the module docstring
written out here (1e-12); every branch of the row's direction (zero swing, zero
predicted swing, a guess below ``GUESS_FRACTION`` of the cone, a guess landing at zero
swing); the value/excess kernels bit for bit; the coordinates a call builds (kept
read-only bounds, the tilt's rates 0, new arrays per call).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bfr_qp import Region
from bfr_qp.compiled import numpy_path
from bfr_qp.coordinates import (
    GUESS_FRACTION,
    bounded_coordinates,
    coordinate_axes,
    coordinate_bounds,
    coordinate_excess,
    coordinate_names,
    coordinate_rows,
    coordinate_values,
    coordinate_values_into,
    tilt_coordinates,
    tilt_index,
    tilt_row_into,
    values_excess_into,
)
from bfr_qp.deviation import Deviation
from bfr_qp.exceptions import InvalidRegionError
from bfr_qp.region import BoundRates, RegionBounds

CONE = Region.from_axes(
    tracked=["x", "y"],
    bounded={"z": (-0.01, 0.01)},
    free=["rz"],
    rotation="swing_twist",
    tilt_cone=0.2,
)
WIDE = Region.from_axes(  # a box axis on each side of the tilt: x before, rz after it
    tracked=["y"],
    bounded={"x": (-0.02, 0.03), "z": (-np.inf, 0.01), "rz": (-0.5, 0.4)},
    rotation="swing_twist",
    tilt_cone=0.3,
)
NO_GUESS = np.zeros(0)


def _formula(delta, J, rate, dt, guess, guess_from):
    """The tilt's (theta, ff, row) as the module docstring states it, in plain numpy."""
    s, s_pred = delta[3:5], delta[3:5] + rate[3:5] * dt
    theta, theta_next = math.hypot(*s), math.hypot(*s_pred)
    if theta_next > 0.0:
        u = s_pred / theta_next
    elif theta > 0.0:
        u = s / theta
    else:
        u = np.array([1.0, 0.0])
    ff = (theta_next - theta) / dt
    if guess is not None and theta >= guess_from:
        P = s_pred + J[3:5] @ guess
        if np.hypot(*P) > 0.0:
            u = P / np.hypot(*P)
            ff = (u @ s_pred - theta) / dt
    return theta, ff, u @ J[3:5]


def _cases(rng, nv):
    """(delta, J, rate, dt, guess) drawn over the row's branches."""
    for n in range(120):
        delta, J = rng.normal(scale=0.1, size=6), rng.normal(size=(6, nv))
        rate, dt = rng.normal(size=6), float(rng.uniform(1e-3, 1e-2))
        guess = rng.normal(scale=1e-2, size=nv) if n % 3 else None
        if n % 10 == 1:  # zero swing
            delta[3:5] = 0.0
        if n % 10 == 2:  # zero predicted swing
            rate[3:5] = -delta[3:5] / dt
            delta[3:5] = rate[3:5] * -dt
        if n % 10 == 3 and guess is not None:  # a guess landing at zero swing
            P = delta[3:5] + rate[3:5] * dt
            guess = np.linalg.lstsq(J[3:5], -P, rcond=None)[0]
        yield delta, J, rate, dt, guess


def test_tilt_row_kernel_equals_its_numpy_path_and_the_formula():
    rng = np.random.default_rng(8)
    branches = set()
    for delta, J, rate, dt, guess in _cases(rng, 7):
        for guess_from in (0.0, 0.1, math.inf):
            g = NO_GUESS if guess is None else guess
            args = (delta[3:5], rate[3:5], J[3:5], dt, g, guess_from)
            fast, slow = np.full(7, np.nan), np.full(7, np.nan)
            theta, ff = tilt_row_into(*args, fast)
            theta_py, ff_py = numpy_path(tilt_row_into)(*args, slow)
            assert theta == theta_py  # the same hypot (np.hypot: the C library's)
            assert abs(ff - ff_py) <= 1e-15 * max(1.0, abs(ff))
            np.testing.assert_allclose(fast, slow, rtol=1e-15, atol=1e-15)
            ref = _formula(delta, J, rate, dt, guess, guess_from)
            assert abs(theta - ref[0]) <= 1e-15 and abs(ff - ref[1]) <= 1e-12
            np.testing.assert_allclose(fast, ref[2], rtol=1e-12, atol=1e-12)
            branches.add((theta == 0.0, guess is not None and theta >= guess_from))
    assert branches == {(False, False), (False, True), (True, False), (True, True)}


def test_tilt_coordinates_kernel_fills_every_coordinate():
    rng = np.random.default_rng(9)
    for region in (CONE, WIDE):
        axes = coordinate_axes(region)
        k = int(np.flatnonzero(axes == 3)[0])
        names = coordinate_names(region)
        assert names[k] == "tilt" and "ry" not in names and len(names) == axes.size
        guess_from = GUESS_FRACTION * region.tilt_cone
        for delta, J, rate, dt, guess in _cases(rng, 9):
            g = NO_GUESS if guess is None else guess
            out = [np.full(axes.size, np.nan), np.full(axes.size, np.nan)]
            out.append(np.full((axes.size, 9), np.nan))
            slow = [np.full_like(a, np.nan) for a in out]
            tilt_coordinates(delta, J, rate, dt, axes, k, g, guess_from, *out)
            numpy_path(tilt_coordinates)(delta, J, rate, dt, axes, k, g, guess_from, *slow)
            for a, b in zip(out, slow, strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-15)
            box = axes != 3  # the box axes: the deviation's own entries, exactly
            np.testing.assert_array_equal(out[0][box], delta[axes[box]])
            np.testing.assert_array_equal(out[1][box], rate[axes[box]])
            np.testing.assert_array_equal(out[2][box], J[axes[box]])
            theta, ff, row = _formula(delta, J, rate, dt, guess, guess_from)
            assert abs(out[0][k] - theta) <= 1e-15 and abs(out[1][k] - ff) <= 1e-12
            np.testing.assert_allclose(out[2][k], row, rtol=1e-12, atol=1e-12)


def _deviation(rng, nv, guess):
    J = rng.normal(size=(6, nv))
    return Deviation(rng.normal(scale=0.1, size=6), J, np.zeros(6), np.eye(3), np.zeros(3),
                     "swing_twist", guess)  # fmt: skip


def test_cone_coordinates_of_a_call():
    rng = np.random.default_rng(10)
    bounds = WIDE.bounds()
    first: tuple | None = None
    for guess in (None, rng.normal(scale=1e-2, size=7)):
        dev, rate, dt = _deviation(rng, 7, guess), rng.normal(size=6), 0.004
        c = bounded_coordinates(WIDE, dev, rate, dt, bounds)
        axes = coordinate_axes(WIDE)
        assert c.names == coordinate_names(WIDE) == ("x", "z", "tilt", "rz")
        np.testing.assert_array_equal(c.axes, axes)
        np.testing.assert_array_equal(c.lo, [-0.02, -np.inf, -np.inf, -0.5])
        np.testing.assert_array_equal(c.hi, [0.03, 0.01, 0.3, 0.4])
        assert c.lo_next is c.lo and c.hi_next is c.hi  # bounds at t + dt: the same
        np.testing.assert_array_equal(c.lo_rate, 0.0)
        for a in (c.lo, c.hi, c.lo_rate, c.hi_rate):
            assert not a.flags.writeable  # shared by every call: read-only
        theta, ff, row = _formula(dev.delta, dev.jacobian, rate, dt, guess, 0.15)
        np.testing.assert_allclose(c.value, [dev.delta[0], dev.delta[2], theta, dev.delta[5]],
                                   rtol=1e-15, atol=1e-17)  # fmt: skip
        assert abs(c.feedforward[2] - ff) <= 1e-12
        np.testing.assert_allclose(c.jacobian[2], row, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(c.value, coordinate_values(WIDE, dev.delta))
        if first is not None:  # new arrays a call: the earlier coordinates stay
            assert first[0].value is not c.value and first[0].jacobian is not c.jacobian
            np.testing.assert_array_equal(first[0].value, first[1])
        first = (c, c.value.copy())
    # Rates: the box axes' own, the tilt's 0.
    lo_rate, hi_rate = np.arange(6.0) + 1.0, -np.arange(6.0) - 1.0
    rates = BoundRates(bounds.lo, bounds.hi, lo_rate, hi_rate)
    c = bounded_coordinates(WIDE, dev, rate, dt, bounds, bounds, rates)
    np.testing.assert_array_equal(c.lo_rate, [1.0, 3.0, 0.0, 6.0])
    np.testing.assert_array_equal(c.hi_rate, [-1.0, -3.0, 0.0, -6.0])


def test_value_and_excess_kernels_equal_numpy_path_and_the_formula():
    rng = np.random.default_rng(12)
    for region in (CONE, WIDE):
        axes = coordinate_axes(region)
        lo, hi = (np.asarray(b) for b in _bounds(region))
        width = np.where(np.isfinite(hi - lo), hi - lo, np.where(np.isfinite(hi), hi, -lo))
        for _ in range(40):
            delta = rng.normal(scale=0.2, size=6)
            out, slow = np.full(axes.size, np.nan), np.full(axes.size, np.nan)
            coordinate_values_into(delta, axes, True, out)
            numpy_path(coordinate_values_into)(delta, axes, True, slow)
            np.testing.assert_array_equal(out, slow)
            ref = delta[axes].copy()
            ref[axes == 3] = np.hypot(delta[3], delta[4])
            np.testing.assert_array_equal(out, ref)
            np.testing.assert_array_equal(coordinate_rows(delta[None], axes, True)[0], ref)
            excess = np.abs(ref - np.clip(ref, lo, hi)) / width
            for tol in (0.0, 0.5, np.inf):
                fast, slow = np.full(axes.size, np.nan), np.full(axes.size, np.nan)
                within = values_excess_into(delta, axes, True, lo, hi, width, tol, fast)
                slow_within = numpy_path(values_excess_into)(
                    delta, axes, True, lo, hi, width, tol, slow
                )
                assert within is slow_within and within == bool(np.all(excess <= tol))
                np.testing.assert_array_equal(fast, slow)
                np.testing.assert_array_equal(fast, excess)
            np.testing.assert_array_equal(coordinate_excess(region, delta, region.bounds()), excess)
            np.testing.assert_array_equal(coordinate_values(region, np.tile(delta, (2, 1)))[1], ref)


def _bounds(region):
    return coordinate_bounds(region, region.bounds())


def test_tilt_index_is_the_tilts_place():
    for region, k in ((CONE, 1), (WIDE, 2)):
        assert tilt_index(region) == k == coordinate_names(region).index("tilt")
    box = Region.from_axes(tracked=["x", "y", "z"], bounded={"rx": (-0.1, 0.1)}, free=["ry", "rz"])
    with pytest.raises(InvalidRegionError, match="no tilt cone"):
        tilt_index(box)


def test_kept_fields_follow_the_bounds_and_rates():
    """The fields kept between calls are those of the call's own bounds and rates."""
    rng = np.random.default_rng(13)
    box = Region.from_axes(
        tracked=["x", "y"], bounded={"z": (-0.01, 0.02), "rx": (-0.1, 0.1)}, free=["ry", "rz"]
    )
    for region in (box, WIDE):
        dev, rate = _deviation(rng, 7, None), rng.normal(size=6)
        b1 = region.bounds()
        b2 = RegionBounds(b1.lo * 0.5, b1.hi * 0.5)
        axes = coordinate_axes(region)
        lo1, hi1 = coordinate_bounds(region, b1)
        lo2, hi2 = coordinate_bounds(region, b2)
        assert not np.array_equal(lo1, lo2)
        for bounds, bounds_next, lo_n, hi_n in (
            (b1, None, lo1, hi1),
            (b1, b2, lo2, hi2),
            (b1, None, lo1, hi1),
            (b2, b1, lo1, hi1),
        ):
            c = bounded_coordinates(region, dev, rate, 0.004, bounds, bounds_next)
            lo_t = lo1 if bounds is b1 else lo2
            np.testing.assert_array_equal(c.lo, lo_t)
            np.testing.assert_array_equal(c.lo_next, lo_n)
            np.testing.assert_array_equal(c.hi_next, hi_n)
            np.testing.assert_array_equal(c.lo_rate, 0.0)
        rates = BoundRates(b1.lo, b1.hi, np.arange(6.0), -np.arange(6.0))
        c = bounded_coordinates(region, dev, rate, 0.004, b1, None, rates)
        ref = np.where(axes == 3, 0.0, np.arange(6.0)[axes]) if region.tilt_cone else axes * 1.0
        np.testing.assert_array_equal(c.lo_rate, ref)
        np.testing.assert_array_equal(c.hi_rate, -ref)
        c0 = bounded_coordinates(region, dev, rate, 0.004, b1)  # rates 0 again
        np.testing.assert_array_equal(c0.lo_rate, 0.0)
        np.testing.assert_array_equal(c.lo_rate, ref)  # the earlier call's rates stay
