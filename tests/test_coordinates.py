"""The bounded coordinates of region A (bfr_qp.coordinates): one description for all methods."""

from __future__ import annotations

import numpy as np

from bfr_qp import NominalPath, Region, load_robot
from bfr_qp.controller import DeviationController
from bfr_qp.coordinates import (
    bounded_coordinates,
    coordinate_bounds,
    coordinate_excess,
    coordinate_values,
    excess_in_widths,
)

REGION = Region.from_axes(
    tracked=["x", "y"],
    bounded={"z": (-0.01, 0.02), "rx": (-0.1, np.inf), "ry": (-0.2, 0.2)},
    free=["rz"],
)


def _deviation():
    robot = load_robot("panda")
    R, p = robot.frame_pose()
    path = NominalPath.hold(R, p + [0.0, 0.0, 0.005], 1.0)
    ctrl = DeviationController(robot, path, REGION)
    q = robot.home + 0.05
    return ctrl.evaluate(q, 0.0)


def test_box_axes_are_the_deviation_rows():
    _, dev, bounds = _deviation()
    rate = np.arange(6.0)
    c = bounded_coordinates(REGION, dev, rate, 1e-3, bounds)
    assert c.names == ("z", "rx", "ry") and c.size == 3
    np.testing.assert_array_equal(c.axes, [2, 3, 4])
    np.testing.assert_array_equal(c.value, dev.delta[[2, 3, 4]])
    np.testing.assert_array_equal(c.jacobian, dev.jacobian[[2, 3, 4]])
    np.testing.assert_array_equal(c.feedforward, [2.0, 3.0, 4.0])
    np.testing.assert_array_equal(c.lo, [-0.01, -0.1, -0.2])
    np.testing.assert_array_equal(c.hi, [0.02, np.inf, 0.2])
    np.testing.assert_array_equal(c.hi_next, c.hi)  # no next bounds given: the same
    np.testing.assert_array_equal(coordinate_values(REGION, dev.delta), c.value)
    lo, hi = coordinate_bounds(REGION, bounds)
    np.testing.assert_array_equal(lo, c.lo)
    np.testing.assert_array_equal(hi, c.hi)


def test_excess_in_bound_widths():
    bounds = REGION.bounds()
    inside = np.array([0.0, 0.0, 0.019, -0.09, 0.19, 3.0])
    np.testing.assert_array_equal(coordinate_excess(REGION, inside, bounds), 0.0)
    outside = np.array([0.0, 0.0, 0.05, -0.3, -0.3, 0.0])
    # z: 0.03 over a width of 0.03; rx one-sided: 0.2 over the distance 0.1 of its bound;
    # ry: 0.1 over 0.4.
    np.testing.assert_allclose(coordinate_excess(REGION, outside, bounds), [1.0, 2.0, 0.25])
    series = coordinate_values(REGION, np.tile(outside, (4, 1)))
    assert series.shape == (4, 3)


def test_coordinate_kernels_compiled_equal_numpy_and_the_formulas():
    """coordinate_rows, excess_of, excess_into: compiled = numpy path (same numbers)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.coordinates import coordinate_rows, excess_into, excess_of

    rng = np.random.default_rng(3)
    for _ in range(40):
        delta = rng.normal(size=(5, 6))
        for axes, tilt in ((np.array([2, 3, 4]), False), (np.array([0, 3, 5]), True)):
            py = numpy_path(coordinate_rows)(delta, axes, tilt)
            np.testing.assert_array_equal(py, coordinate_rows(delta, axes, tilt))
            ref = delta[:, axes].copy()
            if tilt:
                ref[:, 1] = np.hypot(delta[:, 3], delta[:, 4])
            np.testing.assert_array_equal(py, ref)
        value = rng.normal(size=4)
        lo, hi = -rng.uniform(0.1, 1.0, 4), rng.uniform(0.1, 1.0, 4)
        width = hi - lo
        py = numpy_path(excess_of)(value, lo, hi, width)
        np.testing.assert_array_equal(py, excess_of(value, lo, hi, width))
        np.testing.assert_array_equal(py, np.abs(value - np.clip(value, lo, hi)) / width)
        # excess_into: the same entries into the caller's array, and whether all are
        # within a tolerance (a NaN never is); compiled = numpy path bit for bit.
        value[rng.random(4) < 0.2] = np.nan
        ref = np.abs(value - np.clip(value, lo, hi)) / width
        for tol in (0.0, 0.3, np.inf):
            fast, slow = np.full(4, -1.0), np.full(4, -1.0)
            within = excess_into(value, lo, hi, width, tol, fast)
            assert within is numpy_path(excess_into)(value, lo, hi, width, tol, slow)
            np.testing.assert_array_equal(fast, slow)
            np.testing.assert_array_equal(fast, ref)
            assert within == bool(np.all(ref <= tol))


def test_bound_width_kernels_compiled_equal_numpy_and_the_formula():
    """widths_of and box_bound_rows: compiled = numpy path (bit for bit), and the
    width rule: hi - lo, else the finite bound's distance from 0 (one-sided), else inf."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.coordinates import box_bound_rows, widths_of

    rng = np.random.default_rng(5)
    inf = np.inf
    for _ in range(40):
        lo, hi = -rng.uniform(0.1, 1.0, 6), rng.uniform(0.1, 1.0, 6)
        lo[rng.random(6) < 0.3] = -inf
        hi[rng.random(6) < 0.3] = inf
        ref = np.where(np.isfinite(hi - lo), hi - lo, np.where(np.isfinite(hi), hi, -lo))
        for kernel in (widths_of, numpy_path(widths_of)):
            np.testing.assert_array_equal(kernel(lo, hi), ref)
        axes = np.flatnonzero(rng.random(6) < 0.6)
        rows, slow = np.full((3, axes.size), np.nan), np.full((3, axes.size), np.nan)
        box_bound_rows(lo, hi, axes, rows)
        numpy_path(box_bound_rows)(lo, hi, axes, slow)
        np.testing.assert_array_equal(rows, slow)
        np.testing.assert_array_equal(rows, np.stack([lo[axes], hi[axes], ref[axes]]))
    # excess_in_widths broadcasts (a recorded run against one set of bounds).
    lo, hi = np.array([-0.1, -inf]), np.array([0.3, 0.2])
    got = excess_in_widths(np.array([[0.5, 0.0], [0.0, 0.6]]), lo, hi)
    np.testing.assert_allclose(got, [[0.5, 0.0], [0.0, 2.0]], rtol=1e-15)
