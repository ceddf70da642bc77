"""Bounds that move (docs/theory.md, "Bounds that move"): rates, feasibility, the law.

* :meth:`Region.bound_rates` from the user's derivative and from the central difference
  agree (to 1e-7 of the rate) on bounds depending on ``t`` and ``s`` along a moving path;
* the feasibility condition: with a saturation fraction a bound may close in at any
  speed below ``Kp`` times its distance from the nominal; at 0.99 of it the law holds a
  coordinate that starts on the bound (to 1e-6 of the width), at 1.01 of it the law
  refuses with :class:`DeadZoneError` naming the axis and the time;
* without the bounds' rates (eq. 12 as the paper writes it) the same run leaves A;
* every step's ``info`` has ``inside`` and ``excess``; near a singularity of the iiwa 14
  (elbow stretched, wrist straight) the damped law leaves A and flags the steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import bfr_qp.law
from bfr_qp import (
    AnalyticController,
    FixedOrientation,
    Line,
    LinearTiming,
    NominalPath,
    Region,
    load_robot,
)
from bfr_qp.controller import INSIDE_TOLERANCE, region_info
from bfr_qp.dead_zone import inward_speeds, moving_bounds
from bfr_qp.exceptions import DeadZoneError, InvalidRegionError
from bfr_qp.simulation import simulate

INF = math.inf
KP = 10.0
DT = 1e-3
H0 = 0.005  # initial half-width of z, m


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


# ------------------------------------------------------------------ rates of the bounds
def _bounds(t: float, s: float):
    hi_z = 0.004 + 0.002 * math.cos(3.0 * s) + 0.0005 * math.sin(2.0 * t)
    lo_rx = -0.2 + 0.05 * s**2 - 0.01 * t
    return [0, 0, -0.004, lo_rx, -INF, -INF], [0, 0, hi_z, 0.2, 0.1, INF]


def _bounds_rate(t: float, s: float):
    d_t = ([0, 0, 0, -0.01, 0, 0], [0, 0, 0.001 * math.cos(2.0 * t), 0, 0, 0])
    d_s = ([0, 0, 0, 0.1 * s, 0, 0], [0, 0, -0.006 * math.sin(3.0 * s), 0, 0, 0])
    return d_t, d_s


@pytest.mark.parametrize(("t", "s", "sdot"), [(0.3, 0.2, 0.5), (1.7, 0.9, -0.3), (0.0, 0.0, 0.4)])
def test_rates_from_derivative_and_finite_difference_agree(t: float, s: float, sdot: float) -> None:
    exact = Region(bounds=_bounds, bounds_rate=_bounds_rate).bound_rates(t, s, sdot)
    fd = Region(bounds=_bounds).bound_rates(t, s, sdot)
    expected_hi = 0.001 * math.cos(2.0 * t) - 0.006 * math.sin(3.0 * s) * sdot
    expected_lo = -0.01 + 0.1 * s * sdot
    assert exact.hi_rate[2] == pytest.approx(expected_hi, rel=1e-12)
    assert exact.lo_rate[3] == pytest.approx(expected_lo, rel=1e-12)
    # One-sided at t = 0 (error O(h)); central elsewhere (O(h^2)); rates are ~1e-3 /s.
    atol = 1e-6 if t == 0.0 else 1e-10
    np.testing.assert_allclose(fd.hi_rate, exact.hi_rate, rtol=0, atol=atol)
    np.testing.assert_allclose(fd.lo_rate, exact.lo_rate, rtol=0, atol=atol)
    # Tracked, free and infinite sides have rate 0; constant sides too.
    for rates in (exact, fd):
        assert rates.lo_rate[[0, 1, 2, 4, 5]].tolist() == [0.0] * 5
        assert rates.hi_rate[[0, 1, 3, 4, 5]].tolist() == [0.0] * 5


def test_constant_region_has_zero_rates() -> None:
    r = Region.from_axes(tracked=["x", "y"], bounded={"z": (-0.01, 0.01)}, free=["rx", "ry", "rz"])
    rates = r.bound_rates(1.0, 0.5, 2.0)
    assert not rates.lo_rate.any() and not rates.hi_rate.any()


def test_bad_bounds_rate_is_refused() -> None:
    with pytest.raises(InvalidRegionError, match="give bounds too"):
        Region(lo=[0] * 6, hi=[0] * 6, bounds_rate=_bounds_rate)
    with pytest.raises(InvalidRegionError, match="bounds_rate must be callable"):
        Region(bounds=_bounds, bounds_rate=3.0)
    short = Region(bounds=_bounds, bounds_rate=lambda t, s: (([0] * 6, [0] * 6), ([0] * 5,)))
    with pytest.raises(InvalidRegionError, match="d/ds part"):
        short.bound_rates(0.1, 0.1, 1.0)
    nan = Region(
        bounds=_bounds,
        bounds_rate=lambda t, s: (([0] * 6, [0, 0, math.nan, 0, 0, 0]), ([0] * 6, [0] * 6)),
    )
    with pytest.raises(InvalidRegionError, match="hi on axis 'z' must be finite"):
        nan.bound_rates(0.1, 0.1, 1.0)


# ------------------------------------------------------------------ the feasibility condition
def test_inward_speeds_take_the_faster_of_rate_and_step() -> None:
    lo, hi = np.array([-1.0, -INF]), np.array([1.0, 2.0])
    r_lo, r_hi = inward_speeds(
        lo, hi, np.array([0.5, 0.0]), np.array([-0.2, 1.0]), np.array([-0.9, -INF]), hi, 0.1
    )
    np.testing.assert_allclose(r_lo, [1.0, 0.0])  # (lo_next - lo) / dt = 1 beats 0.5
    np.testing.assert_allclose(r_hi, [0.2, 0.0])  # widening upper bound: 0
    lo_s, hi_s = moving_bounds(lo[:1], hi[:1], r_lo[:1], r_hi[:1], np.array([10.0]))
    np.testing.assert_allclose([lo_s[0], hi_s[0]], [-0.9, 0.98])


def _shrinking_run(panda, rate_factor: float, start: float, saturation: float = 0.5):
    """z starts on its lower bound, where the secondary motion pushes it outwards at the
    full saturation limit; from ``start`` the bound closes in at ``rate_factor * Kp *
    |lo|`` (an exponential, so the factor holds at every instant)."""
    c = rate_factor * KP

    def lo_z(t: float) -> float:
        return -H0 * math.exp(-c * max(t - start, 0.0))

    def bounds(t: float, s: float):
        return [0, 0, lo_z(t), -0.1, -0.1, -INF], [0, 0, H0, 0.1, 0.1, INF]

    def bounds_rate(t: float, s: float):
        d = -c * lo_z(t) if t >= start else 0.0
        return ([0, 0, d, 0, 0, 0], [0] * 6), ([0] * 6, [0] * 6)

    R0, p0 = panda.frame_pose(panda.home)
    above = p0 + R0[:, 2] * H0 * (1.0 - 1e-9)  # the tool sits on z = lo at t = 0
    path = NominalPath(
        Line(above, above + 0.04 * R0[:, 0]), FixedOrientation(R0), LinearTiming(0.4)
    )
    region = Region(bounds=bounds, bounds_rate=bounds_rate)
    controller = AnalyticController(panda, path, region, kp=KP, kn=5.0, saturation=saturation)
    traj = simulate(controller, panda.home, DT)
    width = traj.hi[:, 2] - traj.lo[:, 2]
    return traj, float(np.max((traj.lo[:, 2] - traj.delta[:, 2]) / width))


@pytest.mark.parametrize("saturation", [0.5, 1.0])
def test_bound_closing_in_just_within_the_condition_is_held(panda, saturation: float) -> None:
    traj, worst = _shrinking_run(panda, 0.99, 0.0, saturation)
    assert traj.lo[-1, 2] > -0.05 * H0  # the bound did close in by a factor of 50
    assert worst <= 1e-6, worst
    saturated = np.array([info["saturated"][0] for info in traj.info])
    assert saturated.mean() > 0.9  # pushed outwards at the saturation limit throughout
    assert all(info["inside"] for info in traj.info)


def test_bound_closing_in_just_beyond_the_condition_raises(panda) -> None:
    with pytest.raises(DeadZoneError, match=r"axis 'z' at t=0\.2 s: the lower bound"):
        _shrinking_run(panda, 1.01, 0.2)


def test_without_the_rates_the_law_lags_a_closing_bound(panda, monkeypatch) -> None:
    """Eq. 12 as the paper writes it (no bound rates): the coordinate lags the bound."""
    limits = bfr_qp.law.moving_limits  # with no rate and no change over the step: r = 0

    def without_rates(lo, hi, lo_rate, hi_rate, lo_next, hi_next, *rest):
        zero = np.zeros_like(lo_rate)
        return limits(lo, hi, zero, zero.copy(), lo.copy(), hi.copy(), *rest)

    monkeypatch.setattr(bfr_qp.law, "moving_limits", without_rates)
    traj, worst = _shrinking_run(panda, 0.99, 0.0)
    assert worst > 0.1, worst
    assert not all(info["inside"] for info in traj.info)


def test_pair_saturation_condition_counts_both_bounds() -> None:
    lo, hi, kp = np.array([-0.01]), np.array([0.01]), np.array([10.0])
    pair = (np.array([-0.05]), np.array([0.05]))  # room: Kp (hi - lo) - 0.1 = 0.1 /s
    moving_bounds(lo, hi, np.array([0.05]), np.array([0.0499]), kp, saturation=pair)
    with pytest.raises(DeadZoneError, match=r"axis '0' at t=1\.5 s: the bounds .* together"):
        moving_bounds(lo, hi, np.array([0.05]), np.array([0.0501]), kp, t=1.5, saturation=pair)


# ------------------------------------------------------------------ info: inside, excess
def test_region_info_measures_excess_in_widths() -> None:
    region = Region.from_axes(
        tracked=["x", "y"], bounded={"z": (-0.01, 0.01), "rx": (-0.2, INF)}, free=["ry", "rz"]
    )
    b = region.bounds()
    info = region_info(region, np.array([0, 0, 0.01 + 2e-8, -0.1, 0, 0]), b)
    assert info["inside"] and info["excess"] == pytest.approx([1e-6, 0.0])
    info = region_info(region, np.array([0, 0, -0.015, -0.3, 0, 0]), b)
    assert not info["inside"]
    np.testing.assert_allclose(info["excess"], [0.25, 0.5])
    assert INSIDE_TOLERANCE == 1e-6


# ------------------------------------------------------------------ damping near a singularity
SINGULAR_REGION = Region(
    np.array([0, 0, -0.005, -0.1, -0.1, -INF]), np.array([0, 0, 0.005, 0.1, 0.1, INF])
)


def _push_along_tool_axis(q0: np.ndarray, speed: float = 0.02):
    robot = load_robot("iiwa14")
    R0, p0 = robot.frame_pose(q0)
    path = NominalPath(Line(p0, p0 - speed * R0[:, 2]), FixedOrientation(R0), LinearTiming(1.0))
    controller = AnalyticController(robot, path, SINGULAR_REGION, kp=KP, kn=5.0)
    return simulate(controller, q0, 0.005)


def test_damped_law_near_singularity_flags_the_steps_it_leaves_A() -> None:
    """iiwa 14 with the elbow stretched and the wrist straight (q4 = 0, q6 = 0.01): the arm
    has lost the tool axis z; the nominal moves 2 cm along it. The damped law leaves A
    (1.45 widths out on z) and flags every step outside; the damping costs it reports
    add up to at least the excess reached."""
    traj = _push_along_tool_axis(np.array([0.1, -1.0, 1.5, 0.0, -1.0, 0.01, -1.4]))
    excess = np.array([info["excess"] for info in traj.info])
    assert excess[:, 0].max() > 1.3, excess[:, 0].max()
    outside = excess.max(axis=1) > INSIDE_TOLERANCE
    assert outside.sum() > 100
    flagged = np.array([info["damping_costs_bounds"] for info in traj.info])
    assert np.all(flagged[outside])
    assert flagged[~outside].sum() <= 1  # the step that leaves A, flagged before it lands
    costs = sum(info["damping_cost"] for info in traj.info)
    assert costs >= excess[:, 0].max()


def test_away_from_singularities_no_step_is_flagged() -> None:
    traj = _push_along_tool_axis(np.array([0.1, -1.0, 1.5, -1.2, -1.0, 0.8, -1.4]))
    assert all(info["inside"] and not info["damping_costs_bounds"] for info in traj.info)
    assert max(info["damping_cost"] for info in traj.info) == 0.0


@pytest.mark.parametrize("method", ["classic", "bfr-analytic", "bfr-qp", "mink-soft", "mink-clamp"])
def test_every_controller_step_reports_inside_and_excess(method: str) -> None:
    """On the narrowing weld, every method's steps carry ``inside`` and ``excess``, measured
    at the step's own q and t (against the bounds of that instant)."""
    from bfr_qp.harness.methods import get_method
    from bfr_qp.harness.scenarios import load_scenario

    sc = load_scenario("iiwa14_weld_narrowing")
    robot, path, region = sc.build()
    controller = get_method(method).factory(robot, path, region, sc.gains, "daqp")
    traj = simulate(controller, sc.start, sc.dt, duration=0.4)
    own = controller.region  # classic: the all-tracked task, so no bounded coordinate
    for k, info in enumerate(traj.info):
        bounds = own.bounds(traj.t[k], path.parameter(traj.t[k])[0])
        expected = region_info(own, traj.delta[k], bounds)
        assert info["inside"] == expected["inside"]
        np.testing.assert_array_equal(info["excess"], expected["excess"])
        assert info["excess"].shape == ((0,) if method == "classic" else (3,))
