"""Fallback chain of the QP controller and rejection of bad input (docs/conventions.md, section 4)."""

from __future__ import annotations

import mink
import numpy as np
import pytest
import qpsolvers

from bfr_qp import NominalPath, Region, load_robot
from bfr_qp.deviation import Frame
from bfr_qp.exceptions import InfeasibleError, InvalidParameterError, UnknownNameError
from bfr_qp.qp import JointLimitObjective, QPController, RegionLimit, TrackingTask

PLANAR_REGION = Region.from_axes(
    tracked=["x", "y"], bounded={"rz": (-0.01, 0.01)}, free=["z", "rx", "ry"]
)


def _pose(robot, q):
    conf = mink.Configuration(robot.model, np.asarray(q, dtype=float))
    return Frame(robot.model, robot.frame_name, robot.frame_type).pose(conf.data)


def test_nominal_needing_a_joint_beyond_its_limit_falls_back_to_soft_tracking():
    # Planar 3R: x, y and the tool angle fix the configuration; the nominal one has
    # joint3 at 2.7 rad, beyond its limit of 2.4 rad.
    robot = load_robot("planar3")
    R, p = _pose(robot, [0.0, 0.3, 2.7])
    path = NominalPath.hold(R, p, 10.0)
    qp = QPController(robot, path, PLANAR_REGION, kp=10.0, kn=1.0)
    q = np.array([0.0, 0.61, 2.39])  # same tool angle (3.0 rad), joint3 near its limit
    statuses = []
    for k in range(1000):
        step = qp.step(q, k * 1e-2, 1e-2)
        statuses.append(step.info["status"])
        q = q + step.qdot * 1e-2
        assert np.all(q <= robot.upper + 1e-9) and np.all(q >= robot.lower - 1e-9)
        assert abs(step.deviation.delta[5]) <= 0.01 + 1e-6  # region still hard
    assert "soft_tracking" in statuses
    assert step.info["status"] == "soft_tracking"
    assert step.info["fallback"].startswith("optimal failed")
    assert step.info["tried"][0][0] == "optimal"
    assert "joint3" in step.info["active_constraints"]["joint_position"]
    # The tracking error left is what the joint limit forces, not garbage.
    assert 1e-3 < np.linalg.norm(step.deviation.delta[:2]) < 0.2


def test_start_outside_region_with_velocity_limits_relaxes_then_recovers():
    robot = load_robot("planar3")
    q0 = np.array([0.3, 0.9, 0.8])
    R, p = _pose(robot, q0)
    # Nominal tool angle 0.5 rad away: the frame starts far outside rz in [-0.01, 0.01].
    R_d = R @ np.array([[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0], [0, 0, 1]])
    path = NominalPath.hold(R_d, p, 10.0)
    qp = QPController(robot, path, PLANAR_REGION, kp=100.0, kn=0.0)
    dt = 1e-2  # kp dt = 1: the recovery rule asks for the whole excess in one step
    q = q0.copy()
    first = qp.step(q, 0.0, dt)
    assert first.info["status"] == "relaxed_region"
    assert first.info["fallback"].endswith("used relaxed_region")
    assert first.info["slack"].max() > 0.0
    assert np.abs(first.qdot).max() <= 2.0 + 1e-9  # velocity limits still hard
    excess, statuses = [], []
    for k in range(100):
        step = qp.step(q, k * dt, dt)
        excess.append(max(abs(step.deviation.delta[5]) - 0.01, 0.0))
        statuses.append(step.info["status"])
        q = q + step.qdot * dt
    assert excess[0] > 0.4
    assert excess[-1] <= 1e-6  # back inside the region
    assert "relaxed_region" not in statuses[-50:]  # the region rows hold again


def _panda_hold():
    robot = load_robot("panda")
    R, p = _pose(robot, robot.home)
    region = Region.from_axes(
        tracked=["x", "y", "z"], bounded={"rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)}
    )
    return robot, NominalPath.hold(R, p, 10.0), region


def test_solver_failure_once_is_reported_and_next_step_works(monkeypatch):
    robot, path, region = _panda_hold()
    qp = QPController(robot, path, region, solver="qpsolvers:daqp")
    real = qpsolvers.solve_problem
    calls = {"n": 0}

    def fail_once(problem, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:
            result = qpsolvers.Solution(problem)
            result.found = False
            return result
        return real(problem, **kwargs)

    monkeypatch.setattr(qpsolvers, "solve_problem", fail_once)
    first = qp.step(robot.home, 0.0, 1e-3)
    assert first.info["status"] == "soft_tracking"
    assert first.info["fallback"] == (
        "optimal failed (qpsolvers:daqp found no solution); used soft_tracking"
    )
    assert np.all(np.isfinite(first.qdot))
    # What survives the applied soft step is its prediction (the drift correction's
    # memory) and its velocity (the acceleration limit's previous velocity), nothing of
    # the failed stage: a fresh controller given the same two computes the same second step.
    reference_controller = QPController(robot, path, region, solver="qpsolvers:daqp")
    reference_controller.reset(qdot=first.qdot)
    reference_controller.remember_prediction(*qp._last)
    second = qp.step(robot.home + first.qdot * 1e-3, 1e-3, 1e-3)
    assert second.info["status"] == "optimal" and second.info["fallback"] is None
    reference = reference_controller.step(robot.home + first.qdot * 1e-3, 1e-3, 1e-3)
    assert np.allclose(second.qdot, reference.qdot, rtol=0, atol=1e-12)


def test_solver_failing_at_every_stage_raises_and_controller_recovers(monkeypatch):
    robot, path, region = _panda_hold()
    qp = QPController(robot, path, region, solver="qpsolvers:daqp")

    def broken(problem, **kwargs):
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(qpsolvers, "solve_problem", broken)
    with pytest.raises(InfeasibleError) as err:
        qp.step(robot.home, 0.0, 1e-3)
    message = str(err.value)
    for stage in ("optimal", "soft_tracking", "relaxed_region", "solver crashed"):
        assert stage in message
    monkeypatch.undo()
    step = qp.step(robot.home, 0.0, 1e-3)
    assert step.info["status"] == "optimal"


def test_direct_daqp_stage_failing_is_solved_again_and_says_why(monkeypatch):
    # The direct DAQP stage (FallbackChain.direct) leaves any failure to solve_stage,
    # which records it: a crash of the direct call, then DAQP as usual (daqp.solve).
    import bfr_qp.qp.backends as backends

    robot, path, region = _panda_hold()
    qp = QPController(robot, path, region)
    reference = QPController(robot, path, region).step(robot.home, 0.0, 1e-3)
    real, calls, direct = backends._daqp.solve, [], []

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    def crash(*args, **kwargs):
        direct.append(1)
        raise RuntimeError("daqp crashed")

    monkeypatch.setattr(backends._daqp, "solve", counted)
    monkeypatch.setattr(qp.backend, "solve_in_place", crash)
    step = qp.step(robot.home, 0.0, 1e-3)
    assert step.info["status"] == "optimal" and step.info["fallback"] is None
    assert step.info["tried"] == [("optimal", "solved")]
    assert len(direct) == 1 and len(calls) == 1  # the direct crash, then solve_stage's solve
    np.testing.assert_array_equal(step.qdot, reference.qdot)


# ----------------------------------------------------------------------- bad input
def test_negative_tracking_weight_is_rejected():
    robot, path, region = _panda_hold()
    with pytest.raises(InvalidParameterError, match="tracking_weight"):
        QPController(robot, path, region, tracking_weight=-1.0)


@pytest.mark.parametrize("gain", [0.0, -0.5, 1.5, float("nan")])
def test_gains_outside_unit_interval_are_rejected(gain):
    robot, path, region = _panda_hold()
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    with pytest.raises(InvalidParameterError, match="gain"):
        RegionLimit(frame, path, region, gain=gain)
    with pytest.raises(InvalidParameterError, match="limit_gain"):
        QPController(robot, path, region, limit_gain=gain)
    with pytest.raises(InvalidParameterError, match="configuration_limit_gain"):
        QPController(robot, path, region, configuration_limit_gain=gain)


def test_unknown_solver_lists_available_ones():
    robot, path, region = _panda_hold()
    with pytest.raises(UnknownNameError, match="solver") as err:
        QPController(robot, path, region, solver="no_such_solver")
    for name in qpsolvers.available_solvers:
        assert name in str(err.value)


def test_tracking_gain_and_weight_checks():
    robot, path, region = _panda_hold()
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    task = TrackingTask(frame, path, region, kp=10.0)
    with pytest.raises(InvalidParameterError, match="kp \\* dt"):
        task.set_dt(0.2)
    conf = mink.Configuration(robot.model, robot.home)
    with pytest.raises(InvalidParameterError, match="set_dt"):
        task.compute_error(conf)
    with pytest.raises(InvalidParameterError, match="no tracked axis"):
        TrackingTask(frame, path, Region.from_axes(free=["x", "y", "z", "rx", "ry", "rz"]))
    qp = QPController(robot, path, region)
    with pytest.raises(InvalidParameterError, match="positive definite"):
        JointLimitObjective(qp.potential, 1.0, weight=-np.ones(robot.nv))


# --------------------------------------------------------------- honest statuses
def _iiwa_lost_rotation():
    """iiwa 14 stretched (q = 0): no joint axis along x, so rx cannot be tracked."""
    from bfr_qp.so3 import exp as so3_exp

    robot = load_robot("iiwa14")
    q = np.zeros(robot.nq)
    R, p = _pose(robot, q)
    path = NominalPath.hold(R @ so3_exp(np.array([0.05, 0.0, 0.0])), p, 1.0)
    region = Region.from_axes(tracked=["x", "y", "z", "rx", "ry", "rz"])
    return robot, path, region, q


@pytest.mark.parametrize("solver", ["daqp", "qpsolvers:daqp", "quadprog", "proxqp"])
def test_tracking_a_lost_direction_falls_back_for_every_solver(solver):
    robot, path, region, q = _iiwa_lost_rotation()
    qp = QPController(robot, path, region, kp=10.0, kn=0.0, solver=solver)
    step = qp.step(q, 0.0, 1e-2)
    # The hard tracking equality cannot hold: J_delta has a zero rx row at q = 0.
    J = step.deviation.jacobian
    assert np.abs(J[3]).max() <= 1e-12
    assert step.info["status"] == "soft_tracking", step.info
    assert step.info["fallback"].startswith("optimal failed")
    # The soft step does what can be done: ry, rz and position stay tracked, and the
    # rx rate is 0 (nothing moves it).
    b = -10.0 * step.deviation.delta
    rates = J @ step.qdot
    assert np.abs(rates[[0, 1, 2, 4, 5]] - b[[0, 1, 2, 4, 5]]).max() <= 1e-6
    assert abs(rates[3]) <= 1e-9


def test_daqp_optimal_with_a_violated_equality_is_rejected_by_the_check():
    robot, path, region, q = _iiwa_lost_rotation()
    qp = QPController(robot, path, region, kp=10.0, kn=0.0)
    step = qp.step(q, 0.0, 1e-2)
    outcome = step.info["tried"][0]
    assert outcome[0] == "optimal"
    assert "violates its constraints" in outcome[1]
    # What DAQP returned missed b by |b| on rx (0.5 rad/s): relative 0.5 / 1.5.
    assert "3.3e-01" in outcome[1]


def test_constraint_violation_measures_each_kind_of_row():
    from bfr_qp.qp.backends import QPProblem
    from bfr_qp.qp.fallback import constraint_violation

    eye = np.eye(2)
    problem = QPProblem(
        eye,
        np.zeros(2),
        np.array([[1.0, 1.0]]),
        np.array([1.0]),
        np.array([[1.0, -1.0]]),
        np.array([0.0]),
        np.array([-1.0, -1.0]),
        np.array([1.0, 1.0]),
    )
    assert constraint_violation(problem, np.array([0.5, 0.5])) == 0.0
    # Inequality missed by 0.2 (rhs 1: relative 0.1).
    assert np.isclose(constraint_violation(problem, np.array([0.6, 0.6])), 0.1)
    # Equality missed by 0.3 (rhs 0: relative 0.3).
    assert np.isclose(constraint_violation(problem, np.array([0.1, -0.2])), 0.3)
    # Box missed by 0.4 (bound 1: relative 0.2).
    assert np.isclose(constraint_violation(problem, np.array([-1.4, -1.4])), 0.2)


def test_constraint_violation_skips_rows_that_bound_nothing_and_flags_nan():
    from bfr_qp.qp.backends import QPProblem
    from bfr_qp.qp.fallback import constraint_violation

    inf = np.inf
    problem = QPProblem(
        np.eye(2),
        np.zeros(2),
        np.array([[1.0, 0.0], [0.0, 1.0]]),
        np.array([inf, 1.0]),  # first row bounds nothing (as mink's collision rows far away)
        None,
        None,
        np.array([-inf, -1.0]),
        np.array([inf, 1.0]),
    )
    assert constraint_violation(problem, np.array([1e9, 0.5])) == 0.0
    assert np.isclose(constraint_violation(problem, np.array([0.0, 1.5])), 0.25)
    assert constraint_violation(problem, np.array([0.0, np.nan])) == np.inf


def test_satisfies_agrees_with_constraint_violation():
    from bfr_qp.qp.backends import QPProblem
    from bfr_qp.qp.fallback import constraint_violation, satisfies

    rng = np.random.default_rng(5)
    for _ in range(200):
        n, m, e = 4, 3, 2
        h = rng.normal(size=m)
        h[rng.uniform(size=m) < 0.2] = np.inf
        problem = QPProblem(
            np.eye(n),
            np.zeros(n),
            rng.normal(size=(m, n)),
            h,
            rng.normal(size=(e, n)),
            rng.normal(size=e),
            -rng.uniform(0.5, 2.0, n),
            rng.uniform(0.5, 2.0, n),
        )
        x = rng.normal(scale=0.7, size=n)
        for tol in (1e-6, 0.1, 1.0):
            assert satisfies(problem, x, tol) == (constraint_violation(problem, x) <= tol)
