"""Metrics of docs/conventions.md, section 5 on hand-built trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp import metrics
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.region import Region
from bfr_qp.robots import load_robot
from bfr_qp.simulation import Trajectory

INF = np.inf


def make_trajectory(delta, q, lo, hi, qdot=None, step_time=None):
    delta = np.asarray(delta, dtype=float)
    n = len(delta)
    q = np.asarray(q, dtype=float)
    nq = q.shape[1]
    return Trajectory(
        t=np.arange(n) * 0.01,
        q=q,
        qdot=np.zeros((n, nq)) if qdot is None else np.asarray(qdot, dtype=float),
        delta=delta,
        lo=np.tile(np.asarray(lo, dtype=float), (n, 1)),
        hi=np.tile(np.asarray(hi, dtype=float), (n, 1)),
        nominal_p=np.zeros((n, 3)),
        nominal_R=np.tile(np.eye(3), (n, 1, 1)),
        p=np.zeros((n, 3)),
        step_time=np.full(n, 1e-4) if step_time is None else np.asarray(step_time, dtype=float),
    )


@pytest.fixture(scope="module")
def planar():
    return load_robot("planar3")  # limits [-2.6, 2.6], [-2.4, 2.4], [-2.4, 2.4]


# x tracked, y tracked, z bounded [-0.01, 0.02], rx free, ry free, rz bounded [-0.2, 0.1]
LO = [0.0, 0.0, -0.01, -INF, -INF, -0.2]
HI = [0.0, 0.0, 0.02, INF, INF, 0.1]


def test_bound_ratios_definition():
    r = metrics.bound_ratios(np.array([0.0, 0.01, 0.02, 0.03, -0.005, -0.01, -0.02]), -0.01, 0.02)
    np.testing.assert_allclose(r, [0.0, 0.5, 1.0, 1.5, 0.5, 1.0, 2.0])
    # against an infinite bound the ratio is 0; towards a zero bound it is infinite
    np.testing.assert_allclose(metrics.bound_ratios(np.array([5.0, -1.0]), -2.0, INF), [0.0, 0.5])
    assert np.isinf(metrics.bound_ratios(np.array([1e-3]), -1.0, 0.0))[0]


def test_bound_use_counts_and_excess(planar):
    delta = np.zeros((5, 6))
    delta[:, 2] = [0.0, 0.02, 0.025, -0.01, -0.012]  # r = 0, 1, 1.25, 1, 1.2
    delta[:, 5] = [0.0, 0.05, 0.1 + 1e-8, -0.1, -0.2]  # r = 0, .5, 1+1e-7, .5, 1
    traj = make_trajectory(delta, np.zeros((5, 3)), LO, HI)
    b = metrics.compute_metrics(traj, planar.model)["bounds"]
    assert set(b["axes"]) == {"z", "rz"}
    assert b["axes"]["z"]["max_ratio"] == pytest.approx(1.25)
    assert b["axes"]["z"]["steps_outside"] == 2
    assert b["axes"]["z"]["worst_excess"] == pytest.approx(0.005)
    # 1 + 1e-7 is within the 1e-6 tolerance: not outside, but the excess is recorded
    assert b["axes"]["rz"]["steps_outside"] == 0
    assert b["axes"]["rz"]["max_ratio"] == pytest.approx(1.0 + 1e-7)
    assert b["axes"]["rz"]["worst_excess"] == pytest.approx(1e-8, abs=1e-12)
    assert b["worst_ratio"] == pytest.approx(1.25) and b["worst_axis"] == "z"
    assert b["steps_outside"] == 2
    assert b["worst_excess"] == pytest.approx(0.005)


def test_no_bounded_axis(planar):
    traj = make_trajectory(np.zeros((3, 6)), np.zeros((3, 3)), [0.0] * 6, [0.0] * 6)
    b = metrics.compute_metrics(traj, planar.model)["bounds"]
    assert b["axes"] == {} and b["worst_ratio"] is None and b["steps_outside"] == 0


def test_tracking_norms_over_tracked_axes_only(planar):
    delta = np.zeros((4, 6))
    delta[:, 0] = [0.0, 3e-3, 0.0, 6e-3]
    delta[:, 1] = [0.0, 4e-3, 0.0, 8e-3]
    delta[:, 2] = 1.0  # bounded: must not count
    delta[:, 3] = 7.0  # free: must not count
    traj = make_trajectory(delta, np.zeros((4, 3)), LO, HI)
    tr = metrics.compute_metrics(traj, planar.model)["tracking"]
    assert tr["tracked_axes"] == ["x", "y"]
    assert tr["position_max"] == pytest.approx(0.01)
    assert tr["position_rms"] == pytest.approx(np.sqrt((5e-3**2 + 1e-2**2) / 4))
    assert tr["rotation_max"] is None and tr["rotation_rms"] is None


def test_tracking_rotation_group():
    delta = np.zeros((2, 6))
    delta[1, 3:] = [0.01, 0.0, 0.0]
    out = metrics.tracking(delta, np.zeros((2, 6)), np.zeros((2, 6)))
    assert out["rotation_max"] == pytest.approx(0.01)
    assert out["rotation_rms"] == pytest.approx(0.01 / np.sqrt(2))
    assert out["position_max"] == 0.0


def test_joint_proximity_known_values(planar):
    # joint 1 range width 5.2, joints 2-3 width 4.8
    q = np.array([[0.0, 0.0, 0.0], [2.6 - 0.52, 0.0, -1.2], [0.0, 2.5, 0.0]])
    traj = make_trajectory(np.zeros((3, 6)), q, LO, HI)
    j = metrics.compute_metrics(traj, planar.model)["joints"]
    # margins: sample 1 joint 1: 0.52/5.2 = 0.1; sample 2 joint 2: (2.4-2.5)/4.8 < 0
    assert j["min_margin"] == pytest.approx(-0.1 / 4.8)
    assert j["min_margin_joint"] == 1 and j["min_margin_time_index"] == 2
    H = [0.0, (2.08 / 5.2) ** 2 + (1.2 / 4.8) ** 2, (2.5 / 4.8) ** 2]
    assert j["mean_H"] == pytest.approx(np.mean(H))
    assert j["steps_beyond_limit"] == 1
    assert j["max_violation"] == pytest.approx(0.1)


def test_near_limit_time_counts_samples_within_5_percent(planar):
    # joint 1 range width 5.2 (limits +-2.6): mu_1 = (2.6 - |q_1|) / 5.2
    q1 = np.array([0.0, 2.6 - 0.26, 2.6 - 0.2599, 2.6 - 0.25, -2.6 + 0.1, 0.0])
    q = np.zeros((len(q1), 3))
    q[:, 0] = q1
    traj = make_trajectory(np.zeros((len(q1), 6)), q, LO, HI)
    j = metrics.compute_metrics(traj, planar.model)["joints"]
    # mu_1 = 0.5, 0.05 (not < 0.05), 0.04998, 0.0481, 0.0192, 0.5: three samples near
    assert j["near_limit_samples"] == 3
    assert j["near_limit_fraction"] == pytest.approx(3 / 6)
    assert j["near_limit_time"] == pytest.approx(3 * traj.dt)
    assert metrics.NEAR_LIMIT_MARGIN == 0.05


def test_margin_ratio_moves_where_the_reduction_does_not():
    # the numbers: classic 0.019, bfr-qp 0.0225
    assert metrics.margin_ratio(0.0225, 0.019) == pytest.approx(0.0225 / 0.019)
    assert metrics.margin_reduction(0.0225, 0.019) == pytest.approx(0.0073, abs=1e-4)
    assert metrics.margin_ratio(0.01, 0.0) is None
    assert metrics.margin_ratio(0.01, -0.02) is None
    red = metrics.reductions(
        {"joints": {"mean_H": 0.1, "min_margin": 0.0225}},
        {"joints": {"mean_H": 0.2, "min_margin": 0.019}},
    )
    assert red["margin_ratio"] == pytest.approx(1.1842, abs=1e-4)


def test_effort_ignores_unapplied_last_velocity(planar):
    qdot = np.array([[0.1, -0.5, 0.2], [0.3, 0.0, -0.4], [9.0, 9.0, 9.0]])
    traj = make_trajectory(np.zeros((3, 6)), np.zeros((3, 3)), LO, HI, qdot=qdot)
    e = metrics.compute_metrics(traj, planar.model, velocity_limits=planar.velocity_limits)
    assert e["effort"]["peak_speed"] == pytest.approx(0.5)
    assert e["effort"]["peak_speed_joint"] == 1
    assert e["effort"]["peak_speed_ratio"] == pytest.approx(0.5 / 2.0)


def test_step_time_stats():
    st = np.arange(1, 101) * 1e-6
    out = metrics.step_time_stats(st)
    assert out["step_time_median"] == pytest.approx(50.5e-6)
    assert out["step_time_p95"] == pytest.approx(np.percentile(st, 95))


def test_reductions_formulas():
    m = {"joints": {"mean_H": 0.1, "min_margin": 0.2}}
    c = {"joints": {"mean_H": 0.2, "min_margin": 0.0}}
    red = metrics.reductions(m, c)
    assert red["mean_H_reduction"] == pytest.approx(0.5)
    assert red["margin_reduction"] == pytest.approx(1.0 - 0.3 / 0.5)
    # classic itself: both zero; undefined denominators give None
    assert red["margin_ratio"] is None  # classic at the limit: ratio undefined
    assert metrics.reductions(c, c) == {
        "mean_H_reduction": 0.0,
        "margin_reduction": 0.0,
        "margin_ratio": None,
    }
    assert metrics.margin_reduction(0.3, 0.5) is None
    assert metrics.mean_potential_reduction(0.1, 0.0) is None


def test_region_override_judges_classic_runs(planar):
    # a classic run records its own (all tracked) bounds; judged against region A instead
    delta = np.zeros((2, 6))
    delta[1, 2] = 0.03
    traj = make_trajectory(delta, np.zeros((2, 3)), [0.0] * 6, [0.0] * 6)
    region = Region(LO, HI)
    own = metrics.compute_metrics(traj, planar.model)
    judged = metrics.compute_metrics(traj, planar.model, region=region)
    assert own["bounds"]["worst_ratio"] is None
    assert judged["bounds"]["axes"]["z"]["max_ratio"] == pytest.approx(1.5)


def _linear_path(duration: float):
    from bfr_qp import FixedOrientation, Line, LinearTiming, NominalPath

    return NominalPath(
        Line([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), FixedOrientation(np.eye(3)), LinearTiming(duration)
    )


def test_time_varying_region_series():
    region = Region(
        bounds=lambda t, s: (
            [0, 0, -0.01 - t, -INF, -INF, -0.1],
            [0, 0, 0.01 + t + s, INF, INF, 0.1],
        )
    )
    path = _linear_path(2.0)  # s = t / 2
    lo, hi = metrics.region_bounds_series(region, np.array([0.0, 0.5]), path)
    np.testing.assert_allclose(hi[:, 2], [0.01, 0.01 + 0.5 + 0.25])
    np.testing.assert_allclose(lo[:, 2], [-0.01, -0.51])
    c_lo, c_hi = metrics.coordinate_bounds_series(region, np.array([0.0, 0.5]), path)
    np.testing.assert_allclose(c_hi, [[0.01, 0.1], [0.76, 0.1]])
    np.testing.assert_allclose(c_lo, [[-0.01, -0.1], [-0.51, -0.1]])


def test_time_varying_region_needs_the_path(planar):
    region = Region(bounds=lambda t, s: (LO, [0, 0, 0.02 - 0.01 * s, INF, INF, 0.1]))
    traj = make_trajectory(np.zeros((3, 6)), np.zeros((3, 3)), LO, HI)
    for call in (
        lambda: metrics.compute_metrics(traj, planar.model, region=region),
        lambda: metrics.region_bounds_series(region, traj.t),
        lambda: metrics.coordinate_bounds_series(region, traj.t),
    ):
        with pytest.raises(InvalidParameterError, match="path is required"):
            call()


def test_metrics_use_the_bounds_at_each_samples_s_and_t(planar):
    """z narrows from 2 cm to 1 cm along the path; a run at z = 1.5 cm is outside for the
    second half of the samples: 50 of 101 (at s = 0 the bound would say none)."""
    n = 101
    duration = 1.0
    region = Region(bounds=lambda t, s: (LO, [0, 0, 0.02 - 0.01 * s, INF, INF, 0.1]))
    delta = np.zeros((n, 6))
    delta[:, 2] = 0.015
    traj = make_trajectory(delta, np.zeros((n, 3)), LO, HI)
    traj.t = np.linspace(0.0, duration, n)
    b = metrics.compute_metrics(traj, planar.model, region=region, path=_linear_path(duration))
    # hi(s) = 0.02 - 0.01 s < 0.015 (by more than the tolerance) for s > 0.5
    assert b["bounds"]["axes"]["z"]["steps_outside"] == 50
    assert b["bounds"]["axes"]["z"]["max_ratio"] == pytest.approx(1.5)
    assert b["bounds"]["worst_excess"] == pytest.approx(0.005)
    assert b["bounds"]["axes"]["rz"]["steps_outside"] == 0
