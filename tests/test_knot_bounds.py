"""Bounds at path-parameter knots (bfr_qp.knot_bounds) and their scenario form."""

from __future__ import annotations

import copy
import math
import sys

import numpy as np
import pytest

from bfr_qp.exceptions import InvalidRegionError
from bfr_qp.harness.scenarios import ScenarioError, load_scenario, parse_scenario
from bfr_qp.knot_bounds import KnotBounds
from bfr_qp.region import Region

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

INF = np.inf
LO = [0, 0, -0.01, -0.2, -INF, -INF]
HI = [0, 0, 0.01, 0.2, 0.3, INF]
Z_KNOTS = ([0.0, 0.4, 0.5, 1.0], [-0.004, -0.004, -0.0015, -0.002], [0.004, 0.004, 0.0015, 0.003])


@pytest.mark.parametrize("interpolation", ["linear", "smooth"])
def test_knots_interpolate_between_neighbours(interpolation: str) -> None:
    kb = KnotBounds(
        LO, HI, {"z": Z_KNOTS, "ry": ([0.2, 0.8], [-INF, -INF], [0.3, 0.1])}, interpolation
    )
    for s, lo, hi in zip(*Z_KNOTS):
        b_lo, b_hi = kb(0.0, s)
        assert (b_lo[2], b_hi[2]) == pytest.approx((lo, hi), abs=1e-15)
    mid = 0.45  # halfway between knots 0.4 and 0.5: both forms give the mean there
    assert kb(1.0, mid)[1][2] == pytest.approx(0.00275, rel=1e-12)
    quarter = kb(1.0, 0.425)[1][2]
    expected = 0.004 - 0.0025 * (0.25 if interpolation == "linear" else 0.15625)
    assert quarter == pytest.approx(expected, rel=1e-12)
    # Outside the knots the end values hold; infinite and knot-free axes are untouched.
    assert kb(0.0, 0.1)[1][4] == 0.3 and kb(0.0, 0.9)[1][4] == pytest.approx(0.1)
    assert kb(0.0, 0.5)[0][4] == -INF and kb(0.0, 0.5)[1][3] == 0.2


@pytest.mark.parametrize("interpolation", ["linear", "smooth"])
def test_knot_rates_match_finite_differences(interpolation: str) -> None:
    kb = KnotBounds(LO, HI, {"z": Z_KNOTS}, interpolation)
    exact, fd = kb.region(), Region(bounds=kb)
    assert exact.is_time_varying
    for s in (0.05, 0.43, 0.47, 0.71, 0.95):  # away from the knots (kinks of "linear")
        a = exact.bound_rates(2.0, s, 0.25)
        b = fd.bound_rates(2.0, s, 0.25)
        np.testing.assert_allclose(a.hi_rate, b.hi_rate, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.lo_rate, b.lo_rate, rtol=0, atol=1e-9)
    # In the narrowing, the rate is slope * sdot: linear 0.0025 / 0.1 per unit of s.
    rate = exact.bound_rates(2.0, 0.45, 0.25).hi_rate[2]
    assert rate == pytest.approx(-0.025 * 0.25 * (1.0 if interpolation == "linear" else 1.5))


@pytest.mark.parametrize(
    ("knots", "message"),
    [
        (([0.0, 0.5, 0.4], [-1, -1, -1], [1, 1, 1]), "s must increase strictly"),
        (([0.0, 1.2], [-1, -1], [1, 1]), "within \\[0, 1\\]"),
        (([0.0, 1.0], [-1, -1, -1], [1, 1]), "same length >= 2"),
        (([0.0, 1.0], [-1, 0.1], [1, 1]), "at s=1.0 need lo <= 0 <= hi"),
        (([0.0, 1.0], [-INF, -1], [1, 1]), "lo infinite at one knot"),
        (([0.0, 1.0], [-INF, -INF], [INF, INF]), "needs a finite side"),
        ("zzz", "three lists of numbers"),
    ],
)
def test_bad_knots_are_refused_naming_the_axis(knots, message: str) -> None:
    with pytest.raises(InvalidRegionError, match=f"axis 'z' knots: .*{message}"):
        KnotBounds(LO, HI, {"z": knots})


def test_unknown_interpolation_is_refused() -> None:
    with pytest.raises(InvalidRegionError, match="interpolation must be one of linear, smooth"):
        KnotBounds(LO, HI, {"z": Z_KNOTS}, "cubic")


# ------------------------------------------------------------------ scenario form
NAME = "iiwa14_weld_narrowing"


def _data() -> dict:
    return tomllib.loads(load_scenario(NAME).source.read_text())


def test_narrowing_scenario_has_bounds_that_move() -> None:
    sc = load_scenario(NAME)
    robot, path, region = sc.build()
    assert region.is_time_varying
    assert region.bounded.tolist() == [2, 3, 4]
    b = region.bounds(4.0, 0.55)
    np.testing.assert_allclose(b.hi[[2, 3, 4]], [0.0015, 0.1, 0.1])
    np.testing.assert_allclose(region.bounds(0.0, 0.0).hi[[2, 3, 4]], [0.004, 0.26, 0.26])
    # Fastest closing along the path (s = 0.35, sdot = 1/8): 1.5 * 2.5 mm / 0.1 / 8 s.
    rates = region.bound_rates(2.8, 0.35, 1.0 / 8.0)
    assert -rates.hi_rate[2] == pytest.approx(0.0046875)
    assert -rates.hi_rate[3] == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda z: z.update(colour="red"), r"region\.bounded\.z: unknown keys \['colour'\]"),
        (lambda z: z.pop("lo"), r"region\.bounded\.z: missing keys \['lo'\]"),
        (lambda z: z.update(s=[0.0, 0.3, 0.2, 0.7, 0.8, 1.0]), r"region\.bounded\.z: .*s must"),
        (
            lambda z: z.update(interpolation="cubic"),
            r"region\.bounded\.z\.interpolation: expected one of 'linear', 'smooth'",
        ),
    ],
)
def test_bad_knot_table_is_rejected_naming_the_key(edit, message: str) -> None:
    data = copy.deepcopy(_data())
    edit(data["region"]["bounded"]["z"])
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data, "bad")


def test_mixed_interpolations_are_rejected() -> None:
    data = copy.deepcopy(_data())
    data["region"]["bounded"]["rx"]["interpolation"] = "linear"
    with pytest.raises(ScenarioError, match="the same interpolation"):
        parse_scenario(data, "bad")


@pytest.mark.parametrize("interpolation", ["linear", "smooth"])
def test_knot_values_kernel_equals_its_numpy_path_and_the_formula(interpolation: str) -> None:
    """knot_values_into compiled = its numpy path (bit for bit) = the interpolation formula."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.knot_bounds import knot_values_into

    knots = {"z": Z_KNOTS, "ry": ([0.2, 0.8], [-INF, -INF], [0.3, 0.1])}
    kb = KnotBounds(LO, HI, knots, interpolation)
    args = (kb._base, kb._packed, kb._layout, kb._smooth)
    sk, _, hk = Z_KNOTS
    for s in [*np.linspace(-0.1, 1.1, 241).tolist(), *sk, 0.2, 0.8]:
        values, slow = np.full((4, 6), np.nan), np.full((4, 6), np.nan)
        knot_values_into(s, *args, values)
        numpy_path(knot_values_into)(s, *args, slow)
        np.testing.assert_array_equal(values, slow)
        np.testing.assert_array_equal(values[:2], np.stack(kb(0.0, s)))
        np.testing.assert_array_equal(values[2:], np.stack(kb.rate(0.0, s)[1]))
        k = int(np.searchsorted(sk, s, side="right")) - 1
        if 0 <= k < len(sk) - 1:  # between knots k and k + 1: the module's formula
            u = (s - sk[k]) / (sk[k + 1] - sk[k])
            w, dw = (
                (u, 1.0) if interpolation == "linear" else (u * u * (3 - 2 * u), 6 * u * (1 - u))
            )
            assert values[1, 2] == pytest.approx(hk[k] + (hk[k + 1] - hk[k]) * w, abs=1e-15)
            slope = (hk[k + 1] - hk[k]) * dw / (sk[k + 1] - sk[k])
            assert values[3, 2] == pytest.approx(slope, abs=1e-12)
        else:  # outside the knots: the end values, slope 0
            assert values[1, 2] == (hk[0] if s < sk[0] else hk[-1]) and values[3, 2] == 0.0
        assert values[0, 4] == -INF and values[2, 4] == 0.0  # an infinite side stays
        assert values[1, 5] == INF and values[2:, 5].tolist() == [0.0, 0.0]  # no knots


@pytest.mark.parametrize("interpolation", ["linear", "smooth"])
def test_checked_bounds_kernel_equals_numpy_path_and_the_plain_call(interpolation: str) -> None:
    """knot_bounds_into compiled = its numpy path (bit for bit), its outcome = bounds_hold's
    (0 fails, else 1; 2 when every value equals the earlier ones given, never for NaN);
    checked_bounds gives the plain call's arrays when they hold, None when they do not."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.knot_bounds import knot_bounds_into, knot_values_into
    from bfr_qp.region import bounds_hold

    knots = {"z": Z_KNOTS, "ry": ([0.2, 0.8], [-INF, -INF], [0.3, 0.1])}
    kb = KnotBounds(LO, HI, knots, interpolation)
    region = kb.region()
    kinds = region._function_kinds
    wrong = kinds.copy()
    wrong[2] = 0  # z claimed tracked: never holds
    args = (kb._base, kb._packed, kb._layout, kb._smooth)
    for s in [*np.linspace(-0.1, 1.1, 121).tolist(), *Z_KNOTS[0]]:
        plain = np.full((4, 6), np.nan)
        knot_values_into(s, *args, plain)
        other = plain.copy()
        other[3, 2] += 1e-9  # one rate differs
        for codes in (kinds, wrong):
            for before, same in ((np.full((4, 6), np.nan), False), (plain, True), (other, False)):
                fast, slow = np.full((4, 6), np.nan), np.full((4, 6), np.nan)
                flat_fast, flat_slow = np.empty(2), np.empty(2)
                found = knot_bounds_into(s, *args, codes, fast, before, flat_fast)
                assert found == numpy_path(knot_bounds_into)(
                    s, *args, codes, slow, before, flat_slow
                )
                np.testing.assert_array_equal(flat_fast, flat_slow)
                np.testing.assert_array_equal(fast, slow)
                np.testing.assert_array_equal(fast, plain)
                holds = bounds_hold(fast[0], fast[1], codes)
                assert holds is (codes is kinds)
                assert found == (0 if not holds else 2 if same else 1)
        kb._last = None
        lo, hi = kb.checked_bounds(0.0, s, kinds)
        np.testing.assert_array_equal(np.stack([lo, hi]), np.stack(kb(0.0, s)))
        assert kb.checked_bounds(0.0, s, wrong) is None  # the kept values, checked again
        b = region.bounds(0.5, s)
        np.testing.assert_array_equal(np.stack([b.lo, b.hi]), np.stack(kb(0.0, s)))


def test_knot_bounds_values_are_read_only_and_fresh_per_s() -> None:
    kb = KnotBounds(LO, HI, {"z": Z_KNOTS}, "smooth")
    lo, hi = kb(0.0, 0.45)
    with pytest.raises(ValueError):
        hi[2] = 1.0
    assert kb(0.0, 0.45)[1][2] == hi[2] and kb(0.0, 0.3)[1][2] == 0.004
    assert kb(3.0, 0.45)[1][2] == hi[2]  # constant in t


def test_checked_bounds_on_a_constant_stretch_give_the_same_arrays_and_region_bounds() -> None:
    """Where the knots give the same bounds and rates as at the last s (a stretch between
    equal knots), checked_bounds gives the same read-only arrays again and the region
    the same RegionBounds; where they change, new arrays (the earlier ones unchanged)."""
    kb = KnotBounds(LO, HI, {"z": Z_KNOTS}, "smooth")
    region = kb.region()
    kinds = region._function_kinds
    first = region.bounds(0.0, 0.05)
    kept = (first.lo.copy(), first.hi.copy())
    flat = region.bounds(0.004, 0.1)  # z's knots equal up to 0.4: the same values
    assert flat is first and flat.lo.tolist() == kb(0.0, 0.1)[0].tolist()
    pair = kb.checked_bounds(0.0, 0.2, kinds)
    assert pair is not None and pair[0] is first.lo and pair[1] is first.hi
    moved = region.bounds(0.5, 0.45)  # inside the narrowing: other values
    assert moved is not first and moved.hi[2] < first.hi[2]
    assert not moved.lo.flags.writeable and not moved.hi.flags.writeable
    np.testing.assert_array_equal(first.lo, kept[0])
    np.testing.assert_array_equal(first.hi, kept[1])
    rates = region.bound_rates(0.6, 0.46, 0.2)
    expected = kb.rate(0.6, 0.46)[1]
    assert rates.hi_rate[2] == pytest.approx(expected[1][2] * 0.2, rel=1e-15)
    assert not rates.lo_rate.flags.writeable and not rates.hi_rate.flags.writeable
    assert region.bound_rates(0.61, 0.47, 0.2) is not rates  # the knots move: new rates
    flat_rates = region.bound_rates(0.0, 0.1, 0.2)  # (new arrays: not the last values)
    assert flat_rates.lo.tolist() == first.lo.tolist()
    assert flat_rates.hi_rate.tolist() == [0.0] * 6
    assert region.bound_rates(0.01, 0.2, 0.2) is flat_rates  # the same stretch, same sdot
    other = region.bound_rates(0.02, 0.3, 0.25)
    assert other is not flat_rates and other.lo is flat_rates.lo  # another sdot: formed again


@pytest.mark.parametrize("interpolation", ["linear", "smooth"])
def test_flat_interval_is_where_the_knots_give_the_same_values(interpolation: str) -> None:
    """flat_interval compiled = its numpy path bit for bit; on the stretch a <= s' < b it
    gives around s, knot_values_into(s') = knot_values_into(s) (bounds and rates) bit
    for bit; NaN where a knotted axis' bounds change around s (or s is NaN)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.knot_bounds import flat_interval, knot_values_into

    ry = ([0.2, 0.6, 0.8], [-INF, -INF, -INF], [0.3, 0.3, 0.1])
    kb = KnotBounds(LO, HI, {"z": Z_KNOTS, "ry": ry}, interpolation)
    packed, layout = kb._packed, kb._layout
    args = (kb._base, packed, layout, kb._smooth)
    rng = np.random.default_rng(7)
    flat_count = 0
    for s in [*np.linspace(-0.2, 1.2, 141).tolist(), 0.2, 0.4, 0.6, 1.0, math.nan]:
        fast, slow = np.empty(2), np.empty(2)
        flat_interval(s, packed, layout, fast)
        numpy_path(flat_interval)(s, packed, layout, slow)
        np.testing.assert_array_equal(fast, slow)
        a, b = fast.tolist()
        moving = 0.4 <= s < 1.0 or 0.6 <= s < 0.8  # z moves on [0.4, 1), ry on [0.6, 0.8)
        if math.isnan(s) or moving:
            assert math.isnan(a) and math.isnan(b)
            continue
        assert a <= s < b
        flat_count += 1
        here = np.empty((4, 6))
        knot_values_into(s, *args, here)
        for u in rng.uniform(max(a, -5.0), min(b, 5.0), 20).tolist():
            there = np.empty((4, 6))
            knot_values_into(u, *args, there)
            assert (there == here).all()
    assert flat_count > 40
