"""Direction-preserving saturation of xdot_A (docs/theory.md, "Direction-preserving
saturation"; beyond the paper) against eq. 11's clip per axis.

``direction_scale(a)`` is the largest ``c`` in ``[0, 1]`` with ``v_lo <= c a <= v_hi``:
``c a`` is parallel to ``a``, inside eq. 12's limits, and on one of them when ``c < 1``.
On iiwa14_polish the clip per axis turns the secondary motion uphill and the law ends
below classic's joint margin; the direction-preserving clip does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp.dead_zone import clip_secondary, direction_scale, saturate
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.law import AnalyticController, classic_controller
from bfr_qp.metrics import compute_metrics
from bfr_qp.simulation import simulate


def test_direction_scale_keeps_the_direction_within_the_limits() -> None:
    rng = np.random.default_rng(4)
    for _ in range(500):
        n = int(rng.integers(1, 6))
        v_lo, v_hi = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
        a = rng.normal(0.0, 1.0, n)
        c = direction_scale(a, v_lo, v_hi)
        clipped = clip_secondary(a, v_lo, v_hi, "direction")
        assert 0.0 <= c <= 1.0
        assert np.allclose(clipped, c * a, rtol=0.0, atol=0.0)
        assert np.all(clipped <= v_hi + 1e-15) and np.all(clipped >= v_lo - 1e-15)
        if c < 1.0:  # the largest such factor: some entry is on its limit
            on = np.isclose(clipped, v_hi, rtol=1e-12) | np.isclose(clipped, v_lo, rtol=1e-12)
            assert on.any()
        else:
            assert np.all((a <= v_hi) & (a >= v_lo))


def test_infinite_limits_and_the_default_clip() -> None:
    a = np.array([3.0, -0.5])
    assert direction_scale(a, np.array([-np.inf, -1.0]), np.array([np.inf, 1.0])) == 1.0
    assert direction_scale(a, np.array([-1.0, -1.0]), np.array([1.0, 1.0])) == pytest.approx(1 / 3)
    lo, hi = np.array([-1.0, -0.1]), np.array([1.0, 0.1])
    assert np.array_equal(clip_secondary(a, lo, hi, "axis"), saturate(a, lo, hi))


def test_unknown_clip_is_refused(panda) -> None:
    scenario = load_scenario("panda_spray")
    robot, path, region = scenario.build()
    with pytest.raises(InvalidParameterError, match="secondary_clip"):
        AnalyticController(robot, path, region, secondary_clip="diagonal")


def test_iiwa14_polish_direction_clip_keeps_the_joint_margin() -> None:
    """Measured: axis clip 0.0126, direction clip 0.0186, classic 0.0190 (min margin)."""
    scenario = load_scenario("iiwa14_polish")
    robot, path, region = scenario.build()
    gains = {"kp": scenario.gains["kp"], "kn": scenario.gains["kn"]}
    runs = {
        "classic": classic_controller(robot, path, region, **gains),
        "axis": AnalyticController(robot, path, region, **gains),
        "direction": AnalyticController(robot, path, region, secondary_clip="direction", **gains),
    }
    out = {}
    for name, controller in runs.items():
        traj = simulate(controller, scenario.start, scenario.dt, scenario.duration)
        out[name] = compute_metrics(traj, robot.model, region=region, path=path)
    margin = {k: v["joints"]["min_margin"] for k, v in out.items()}
    assert margin["axis"] < 0.013 < 0.018 < margin["direction"]
    assert margin["direction"] > 0.95 * margin["classic"]
    for name in ("axis", "direction"):  # region A held to the law's tolerance
        assert out[name]["bounds"]["worst_ratio"] < 1.0 + 1e-3
