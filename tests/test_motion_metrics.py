"""Acceleration and jerk metrics of the commanded joint velocity (bfr_qp.metrics.motion_*)."""

import numpy as np
import pytest

from bfr_qp import metrics
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.law import AnalyticController
from bfr_qp.simulation import simulate

DT = 0.01


def test_ramp_from_rest_has_known_acceleration_and_jerk():
    # qdot_k = a k dt on joint 0 (a = 2) and b k dt on joint 1 (b = 1), 11 samples.
    k = np.arange(11)[:, None]
    qdot = k * DT * np.array([[2.0, 1.0]])
    qddot, jerk = metrics.motion_rates(qdot, DT)
    assert qddot.shape == (10, 2)  # the last sample is not applied
    np.testing.assert_allclose(qddot[0], [0.0, 0.0], atol=1e-12)  # qdot_0 = 0: no jump
    np.testing.assert_allclose(qddot[1:], np.tile([2.0, 1.0], (9, 1)), rtol=1e-12)
    np.testing.assert_allclose(jerk[1], [2.0 / DT, 1.0 / DT], rtol=1e-12)
    np.testing.assert_allclose(jerk[2:], 0.0, atol=1e-9)
    out = metrics.motion_limits(qdot, DT, acceleration_limits=[1.0, 4.0], jerk_limits=[400, 50])
    acc, jrk = out["acceleration"], out["jerk"]
    assert acc["peak"] == pytest.approx(2.0)
    assert acc["peak_joint"] == 0
    assert acc["peak_ratio"] == pytest.approx(2.0)  # 2 / 1 on joint 0 beats 1 / 4 on joint 1
    assert acc["peak_ratio_joint"] == 0
    assert acc["steps_over"] == 9
    assert acc["steps_over_per_joint"] == [9, 0]
    # jerk: 200 on joint 0 (limit 400: 0.5), 100 on joint 1 (limit 50: 2.0), one step
    assert jrk["peak"] == pytest.approx(200.0)
    assert jrk["peak_ratio"] == pytest.approx(2.0)
    assert jrk["peak_ratio_joint"] == 1
    assert jrk["steps_over"] == 1
    assert jrk["steps_over_per_joint"] == [0, 1]


def test_jump_of_the_first_command_counts():
    qdot = np.tile([0.5, -0.2, 0.0], (6, 1))  # constant from the first step on
    qddot, jerk = metrics.motion_rates(qdot, DT)
    np.testing.assert_allclose(qddot[0], [50.0, -20.0, 0.0])
    np.testing.assert_allclose(qddot[1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(jerk[0], [5000.0, -2000.0, 0.0])
    np.testing.assert_allclose(jerk[1], [-5000.0, 2000.0, 0.0])
    out = metrics.motion_limits(qdot, DT, acceleration_limits=[10.0, 10.0, 10.0])
    acc = out["acceleration"]
    assert acc["peak_ratio"] == pytest.approx(5.0)
    assert acc["peak_ratio_step"] == 0
    assert acc["steps_over"] == 1
    assert acc["later_peak_ratio"] == pytest.approx(0.0)  # nothing after the start
    assert out["jerk"]["later_peak"] == pytest.approx(0.0)


def test_last_sample_is_not_applied_and_without_limits_raw_peaks_only():
    qdot = np.zeros((5, 2))
    qdot[-1] = [100.0, 100.0]  # computed but never applied
    out = metrics.motion_limits(qdot, DT)
    assert out["acceleration"]["peak"] == 0.0
    assert out["acceleration"]["limited"] is False
    assert out["acceleration"]["peak_ratio"] is None
    assert out["acceleration"]["steps_over"] is None
    assert out["jerk"]["peak_ratio"] is None


def test_tolerance_on_the_limit():
    qdot = np.array([[0.1], [0.1]])  # one applied step, jump 0.1 / 0.01 = 10
    on = metrics.motion_limits(qdot, DT, acceleration_limits=[10.0])["acceleration"]
    assert on["peak_ratio"] == pytest.approx(1.0)
    assert on["steps_over"] == 0
    over = metrics.motion_limits(qdot, DT, acceleration_limits=[9.99])["acceleration"]
    assert over["steps_over"] == 1


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), float("inf")])
def test_bad_dt_raises(dt):
    with pytest.raises(InvalidParameterError, match="dt"):
        metrics.motion_rates(np.zeros((3, 2)), dt)


def test_compute_metrics_reports_motion_against_the_robot_limits():
    sc = load_scenario("panda_spray")
    robot, path, region = sc.build()
    ctrl = AnalyticController(robot, path, region, kp=10.0, kn=20.0)
    traj = simulate(ctrl, sc.start, sc.dt, duration=0.2)
    m = metrics.compute_metrics(
        traj,
        robot.model,
        acceleration_limits=robot.acceleration_limits,
        jerk_limits=robot.jerk_limits,
    )
    qddot = np.diff(np.vstack([np.zeros(7), traj.qdot[:-1]]), axis=0) / sc.dt
    expected = np.max(np.abs(qddot) / robot.acceleration_limits)
    assert m["motion"]["acceleration"]["peak_ratio"] == pytest.approx(expected, rel=1e-12)
    assert m["motion"]["dt"] == pytest.approx(sc.dt)
    # The law's first command jumps to the null-space velocity at once (issue 9).
    assert m["motion"]["acceleration"]["peak_ratio_step"] == 0
    assert m["motion"]["acceleration"]["peak_ratio"] > 1.0
    no_limits = metrics.compute_metrics(traj, robot.model)
    assert no_limits["motion"]["acceleration"]["peak_ratio"] is None
    assert no_limits["motion"]["acceleration"]["peak"] == pytest.approx(np.max(np.abs(qddot)))


def test_scenario_robot_limits_table_is_applied_and_validated(tmp_path):
    sc = load_scenario("planar3_polish")
    np.testing.assert_array_equal(sc.robot().acceleration_limits, [15.0, 15.0, 15.0])
    assert sc.describe()["robot_limits"]["jerk_limits"] == [7500.0, 7500.0, 7500.0]
    assert load_scenario("panda_spray").physics_dt == pytest.approx(0.001)
    assert load_scenario("iiwa14_weld").physics_dt == pytest.approx(0.004)  # default: dt
    text = sc.source.read_text(encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[15.0, 15.0, 15.0]", "[15.0, -1.0, 15.0]"), encoding="utf-8")
    from bfr_qp.harness.scenarios import ScenarioError

    with pytest.raises(
        ScenarioError, match=r"robot_limits\.acceleration_limits\[1\]: expected a number > 0"
    ):
        load_scenario(bad)
    bad.write_text(text.replace("[robot_limits]", "[robot_limits]\nspeed = 1"), encoding="utf-8")
    with pytest.raises(ScenarioError, match="unknown keys"):
        load_scenario(bad)
    bad.write_text(text.replace("dt = 0.004", "dt = 0.004\nphysics_dt = 0.0025"), encoding="utf-8")
    with pytest.raises(ScenarioError, match="multiple of the physics step"):
        load_scenario(bad)
