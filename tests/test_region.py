"""Tests of bfr_qp.region: axis kinds, index arrays, time-varying bounds, validation."""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp.compiled import numpy_path
from bfr_qp.exceptions import InvalidRegionError
from bfr_qp.region import (
    _KIND_CODES,
    AXIS_NAMES,
    AxisKind,
    Region,
    axis_index,
    bounds_hold,
    validate_bounds,
)

INF = np.inf


def test_axis_names_and_index() -> None:
    assert AXIS_NAMES == ("x", "y", "z", "rx", "ry", "rz")
    for i, name in enumerate(AXIS_NAMES):
        assert axis_index(name) == i
        assert axis_index(i) == i
    for bad in ("q", 6, -1, True, 1.0):
        with pytest.raises(InvalidRegionError, match="unknown axis"):
            axis_index(bad)


def test_from_axes_kinds_and_indices() -> None:
    region = Region.from_axes(
        tracked=["x", "y"],
        bounded={"z": (-0.005, 0.01), "rx": (-0.1, 0.1), 4: (-0.2, 0.1)},
        free=["rz"],
    )
    T, B, F = AxisKind.TRACKED, AxisKind.BOUNDED, AxisKind.FREE
    assert region.kinds == (T, T, B, B, B, F)
    assert region.tracked.tolist() == [0, 1]
    assert region.bounded.tolist() == [2, 3, 4]
    assert region.free.tolist() == [5]
    assert region.task.tolist() == [0, 1, 2, 3, 4]
    for arr in (region.tracked, region.bounded, region.free, region.task):
        assert arr.dtype.kind == "i"
        assert not arr.flags.writeable
    b = region.bounds()
    assert b.lo.tolist() == [0.0, 0.0, -0.005, -0.1, -0.2, -INF]
    assert b.hi.tolist() == [0.0, 0.0, 0.01, 0.1, 0.1, INF]
    assert not region.is_time_varying
    assert "z=[-0.005, 0.01]" in repr(region) and "rz=free" in repr(region)


def test_one_sided_infinite_bound_is_bounded() -> None:
    region = Region.from_axes(tracked=["x", "y", "rx", "ry", "rz"], bounded={"z": (-INF, 0.02)})
    assert region.kinds[2] is AxisKind.BOUNDED
    assert region.bounded.tolist() == [2]
    assert region.bounds().lo[2] == -INF


def test_from_arrays_classifies() -> None:
    region = Region(lo=[0, -INF, -0.1, 0, -0.2, -INF], hi=[0, INF, 0.1, 0, 0.0 + 0.3, 0.5])
    assert region.tracked.tolist() == [0, 3]
    assert region.free.tolist() == [1]
    assert region.bounded.tolist() == [2, 4, 5]


def test_all_tracked_and_as_tracked() -> None:
    full = Region.all_tracked()
    assert full.tracked.tolist() == list(range(6))
    assert full.bounded.size == 0 and full.free.size == 0
    spray = Region.all_tracked(free=["rz"])
    assert spray.tracked.tolist() == [0, 1, 2, 3, 4] and spray.free.tolist() == [5]
    region = Region.from_axes(
        tracked=["x", "y"], bounded={"z": (-0.01, 0.01), "rx": (-0.1, 0.1)}, free=["ry", "rz"]
    )
    classic = region.as_tracked()
    assert classic.tracked.tolist() == [0, 1, 2, 3]
    assert classic.free.tolist() == [4, 5]
    assert classic.bounded.size == 0
    assert classic.task.tolist() == region.task.tolist()


def test_time_varying_bounds() -> None:
    def bounds(t: float, s: float):
        w = 0.01 + 0.02 * s
        return [0, 0, -w, -0.1 - t, 0, -INF], [0, 0, w, 0.1, 0, INF]

    region = Region(bounds=bounds)
    assert region.is_time_varying
    assert region.bounded.tolist() == [2, 3]
    assert region.free.tolist() == [5]
    b = region.bounds(2.0, 0.5)
    assert b.lo[2] == pytest.approx(-0.02) and b.hi[2] == pytest.approx(0.02)
    assert b.lo[3] == pytest.approx(-2.1)
    b0 = region.bounds(0.0, 0.0)
    assert b0.hi[2] == pytest.approx(0.01)
    assert "bounded" in repr(region)


def test_time_varying_axis_changing_kind_raises() -> None:
    def bounds(t: float, s: float):
        if s < 0.5:
            return [0, 0, -0.01, 0, 0, 0], [0, 0, 0.01, 0, 0, 0]
        return [0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]  # z becomes tracked

    region = Region(bounds=bounds)
    region.bounds(0.1, 0.2)
    with pytest.raises(InvalidRegionError, match="axis 'z'.*changed from bounded to tracked"):
        region.bounds(1.0, 0.7)

    def to_free(t: float, s: float):
        if t < 1.0:
            return [0, 0, 0, -0.1, 0, 0], [0, 0, 0, 0.1, 0, 0]
        return [0, 0, 0, -INF, 0, 0], [0, 0, 0, INF, 0, 0]

    with pytest.raises(InvalidRegionError, match="axis 'rx'.*changed from bounded to free"):
        Region(bounds=to_free).bounds(2.0, 0.5)


@pytest.mark.parametrize("seed", range(10))
def test_bounds_hold_kernel_is_validate_bounds_verdict(seed: int) -> None:
    """The evaluation check (one kernel call) passes exactly the bounds validate_bounds
    accepts with the same kinds; its numpy path and the compiled one agree exactly."""
    rng = np.random.default_rng(seed)
    values = np.array([0.0, -0.0, 0.1, -0.1, 1e-300, -1e-300, INF, -INF, np.nan])
    kinds = (AxisKind.TRACKED, AxisKind.BOUNDED, AxisKind.BOUNDED, AxisKind.FREE) + tuple(
        rng.choice(list(AxisKind), 2)
    )
    codes = np.array([_KIND_CODES[k] for k in kinds], dtype=np.int64)
    for _ in range(300):
        lo, hi = rng.choice(values, 6), rng.choice(values, 6)
        if rng.random() < 0.5:  # mostly valid: each axis of its kind, one entry changed
            lo, hi = np.where(codes == 2, -INF, -0.1), np.where(codes == 2, INF, 0.1)
            lo[codes == 0] = hi[codes == 0] = 0.0
            i = rng.integers(6)
            lo[i], hi[i] = rng.choice(values), rng.choice(values)
        try:
            validate_bounds(lo, hi, kinds)
            expected = True
        except InvalidRegionError:
            expected = False
        assert numpy_path(bounds_hold)(lo, hi, codes) is expected, (lo, hi)
        assert bool(bounds_hold(lo, hi, codes)) is expected, (lo, hi)


def test_time_varying_tilt_cone_checked_at_every_evaluation() -> None:
    """A bounds function of a tilt-cone region must give rx, ry free at every (t, s)."""

    def bounds(t: float, s: float):
        lo, hi = [0, 0, -0.01, -INF, -INF, -INF], [0, 0, 0.01, INF, INF, INF]
        if t > 1.0:
            lo[3] = -0.1
        return lo, hi

    region = Region(bounds=bounds, rotation="swing_twist", tilt_cone=0.2)
    b = region.bounds(0.5, 0.1)
    assert b.lo.tolist() == [0, 0, -0.01, -0.2, -0.2, -INF]
    assert b.hi.tolist() == [0, 0, 0.01, 0.2, 0.2, INF]
    with pytest.raises(InvalidRegionError, match="axis 'rx'.*must give them as free"):
        region.bounds(2.0, 0.5)


def test_time_varying_invalid_later_raises() -> None:
    def bounds(t: float, s: float):
        return [0, 0, -0.01 + t, 0, 0, 0], [0, 0, 0.01, 0, 0, 0]

    region = Region(bounds=bounds)
    with pytest.raises(InvalidRegionError, match="axis 'z'.*lo=.*must be <= 0"):
        region.bounds(0.5, 0.0)


@pytest.mark.parametrize(
    ("lo", "hi", "pattern"),
    [
        ([0, 0, 0.01, 0, 0, 0], [0, 0, 0.02, 0, 0, 0], r"axis 'z'.*must be <= 0"),
        ([0, 0, 0, 0, -0.2, 0], [0, 0, 0, 0, -0.1, 0], r"axis 'ry'.*must be >= 0"),
        ([0, np.nan, 0, 0, 0, 0], [0, 0.1, 0, 0, 0, 0], r"axis 'y'.*NaN"),
        ([0, 0, 0, 0, 0, -0.1], [0, 0, 0, 0, 0, np.nan], r"axis 'rz'.*NaN"),
        ([0, 0, 0, -INF, 0, 0], [0, 0, 0, -INF, 0, 0], r"axis 'rx'"),
        ([-INF, 0, 0, 0, 0, 0], [-INF, 0, 0, 0, 0, 0], r"axis 'x'"),
    ],
)
def test_bad_bounds_raise_naming_the_axis(lo, hi, pattern) -> None:
    with pytest.raises(InvalidRegionError, match=pattern):
        Region(lo=lo, hi=hi)
    with pytest.raises(InvalidRegionError, match=pattern):
        validate_bounds(lo, hi)


@pytest.mark.parametrize("n", [5, 7])
def test_wrong_length_raises(n: int) -> None:
    with pytest.raises(InvalidRegionError, match="6 entries"):
        Region(lo=np.zeros(n), hi=np.zeros(n))
    with pytest.raises(InvalidRegionError, match="6 entries"):
        Region(lo=np.zeros(6), hi=np.zeros(n))


def test_non_numeric_raises() -> None:
    with pytest.raises(InvalidRegionError, match="numeric"):
        Region(lo=["a"] * 6, hi=[0] * 6)


def test_from_axes_axis_given_twice_raises() -> None:
    with pytest.raises(InvalidRegionError, match=r"axis 'z' is given twice"):
        Region.from_axes(
            tracked=["x", "y", "z", "rx", "ry"], bounded={"z": (-0.1, 0.1)}, free=["rz"]
        )
    with pytest.raises(InvalidRegionError, match=r"axis 'rx' is given twice"):
        Region.from_axes(tracked=["x", "y", "z", "rx", "ry", 3], free=["rz"])


def test_from_axes_missing_axis_raises() -> None:
    with pytest.raises(InvalidRegionError, match=r"\['ry', 'rz'\]"):
        Region.from_axes(tracked=["x", "y", "z", "rx"])


def test_from_axes_bad_pair_and_bad_bounds_raise() -> None:
    tracked = ["x", "y", "rx", "ry", "rz"]
    with pytest.raises(InvalidRegionError, match=r"axis 'z'.*\(lo, hi\) pair"):
        Region.from_axes(tracked=tracked, bounded={"z": 0.1})
    with pytest.raises(InvalidRegionError, match=r"axis 'z'.*must be <= 0"):
        Region.from_axes(tracked=tracked, bounded={"z": (0.01, 0.02)})
    with pytest.raises(InvalidRegionError, match=r"axis 'z'.*must be >= 0"):
        Region.from_axes(tracked=tracked, bounded={"z": (-0.02, -0.01)})
    with pytest.raises(InvalidRegionError, match=r"axis 'z'.*NaN"):
        Region.from_axes(tracked=tracked, bounded={"z": (np.nan, 0.01)})
    with pytest.raises(InvalidRegionError, match="unknown axis"):
        Region.from_axes(tracked=tracked, bounded={"w": (-0.1, 0.1)})


@pytest.mark.parametrize("pair", [(0.0, 0.0), (-INF, INF)])
def test_from_axes_bounded_axis_must_stay_bounded(pair) -> None:
    """An axis named *bounded* must not silently become tracked (lo == hi) or free.

    Fails on the current code: ``Region.from_axes(bounded={"z": (0, 0)})`` returns a
    region whose z axis is TRACKED (lo >= hi on a bounded axis is not refused), and
    ``(-inf, inf)`` gives a FREE axis although a bounded axis needs a finite side.
    """
    with pytest.raises(InvalidRegionError, match=r"axis 'z'"):
        Region.from_axes(tracked=["x", "y", "rx", "ry", "rz"], bounded={"z": pair})


def test_constructor_argument_errors() -> None:
    with pytest.raises(InvalidRegionError, match="either lo and hi"):
        Region(lo=np.zeros(6))
    with pytest.raises(InvalidRegionError, match="either lo and hi"):
        Region(lo=np.zeros(6), hi=np.zeros(6), bounds=lambda t, s: (np.zeros(6), np.zeros(6)))
    with pytest.raises(InvalidRegionError, match="callable"):
        Region(bounds=42)


def test_rates_along_kernel_equals_its_numpy_path_and_the_formula() -> None:
    """rates_along compiled = its numpy path (bit for bit) = d_t + d_s sdot where bounded."""
    from bfr_qp.region import rates_along

    rng = np.random.default_rng(7)
    lo = np.array([0.0, -0.1, -np.inf, -0.2, -np.inf, -0.3])
    hi = np.array([0.0, 0.1, 0.2, np.inf, np.inf, 0.3])
    bounded = np.array([False, True, True, True, False, True])
    for k in range(50):
        d_t, d_s = rng.normal(size=(2, 6)), rng.normal(size=(2, 6))
        sdot = float(rng.normal())
        if k % 10 == 0:  # an infinite partial derivative: counted where it is used
            d_s[rng.integers(2), rng.integers(6)] = np.inf
        out, slow = np.full((2, 6), np.nan), np.full((2, 6), np.nan)
        finite = rates_along(lo, hi, d_t, d_s, sdot, bounded, out)
        assert finite is numpy_path(rates_along)(lo, hi, d_t, d_s, sdot, bounded, slow)
        np.testing.assert_array_equal(out, slow)
        assert finite is bool(np.all(np.isfinite(out)))
        keep = np.isfinite(np.stack([lo, hi])) & bounded
        expected = np.where(keep, d_t + d_s * sdot, 0.0)
        np.testing.assert_allclose(out, expected, rtol=1e-15, atol=0.0)
        assert out[0, 2] == 0.0 and out[1, 3] == 0.0 and not out[:, [0, 4]].any()


def test_knot_region_rates_are_its_rate_functions() -> None:
    """A KnotBounds region's rates (partial_derivatives, no conversion) = those of the
    same knots given as a plain bounds_rate callable (converted and checked), bit for bit."""
    from bfr_qp.knot_bounds import KnotBounds

    lo, hi = [0, 0, -0.004, -0.2, -0.2, -np.inf], [0, 0, 0.004, 0.2, 0.2, np.inf]
    knots = {"z": ([0.0, 0.4, 0.5, 1.0], [-0.004, -0.004, -0.0015, -0.0015], [0.004] * 4)}
    kb = KnotBounds(lo, hi, knots, "smooth")
    own = kb.region()
    plain = Region(bounds=lambda t, s: kb(t, s), bounds_rate=lambda t, s: kb.rate(t, s))
    assert own._derivatives is not None and plain._derivatives is None
    for s in np.linspace(0.0, 1.0, 57).tolist():
        a, b = own.bound_rates(0.1, s, 0.3), plain.bound_rates(0.1, s, 0.3)
        for name in ("lo", "hi", "lo_rate", "hi_rate"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_bounds_at_times_equal_up_to_rounding_are_evaluated_once() -> None:
    """A loop's k dt + dt and (k + 1) dt differ in the last bit now and then: the bounds
    a step reads at t + dt (and s(t + dt)) serve the next step at its t, one evaluation
    (the same RegionBounds, and bound_rates' rates of the kept (t, s)); times or
    parameters that differ by more than rounding (1e-12 relative) are evaluated anew."""
    calls: list[tuple[float, float]] = []

    def bounds(t: float, s: float):
        calls.append((t, s))
        w = 0.01 + 0.02 * s + 0.001 * t
        return [0, 0, -w, -0.1, 0, -INF], [0, 0, w, 0.1, 0, INF]

    def rate(t: float, s: float):
        return ([0, 0, -0.001, 0, 0, 0], [0, 0, 0.001, 0, 0, 0]), (
            [0, 0, -0.02, 0, 0, 0],
            [0, 0, 0.02, 0, 0, 0],
        )

    region = Region(bounds=bounds, bounds_rate=rate)
    dt, duration = 0.001, 8.0
    differ = [k for k in range(1, 3000) if (k - 1) * dt + dt != k * dt]
    assert len(differ) > 300  # the case this is for
    for k in differ[:50]:
        t_after, t = (k - 1) * dt + dt, k * dt
        s_after, s = t_after / duration, t / duration
        calls.clear()
        after = region.bounds(t_after, s_after)
        assert calls == [(t_after, s_after)]
        assert region.bounds(t, s) is after and len(calls) == 1
        rates = region.bound_rates(t, s, 1.0 / duration)
        assert rates.lo is after.lo and rates.hi is after.hi and len(calls) == 1
        assert rates.hi_rate[2] == pytest.approx(0.001 + 0.02 / duration, rel=1e-12)
        assert region.bounds(t * (1.0 + 1e-12), s) is not after and len(calls) == 2
        assert region.bounds(t, s * (1.0 + 1e-12)) is not after and len(calls) == 3
