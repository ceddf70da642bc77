"""The landing check's re-solves reuse the step (docs/qp.md, "How a step is solved").

A step whose first solve lands outside A is solved again with its own prediction error.
Only the right-hand sides that error enters are rebuilt: the kinematics are evaluated
once per step, and the re-solve gives the same velocity as solving the whole step from
scratch with that error.
"""

from __future__ import annotations

import numpy as np

import bfr_qp.controller as base
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.qp import QPController, QpsolversBackend
from bfr_qp.qp.backends import SOLVER_DEFAULTS


def _spray(acceleration_limits: bool = True) -> tuple:
    scenario = load_scenario("panda_spray")
    robot, path, region = scenario.build()
    gains = scenario.gains
    controller = QPController(
        robot,
        path,
        region,
        kp=gains["kp"],
        kn=gains["kn"],
        acceleration_limits=acceleration_limits,
    )
    return scenario, controller


def _run(controller: QPController, scenario, steps: int, monkeypatch) -> tuple[int, int]:
    """Closed-loop steps; returns (deviation evaluations, solves)."""
    counts = {"deviation": 0, "solve": 0}
    compute = base.compute_deviation
    direct = controller.chain.direct  # every solve with DAQP starts with its direct stage

    def counting_compute(*args, **kwargs):
        counts["deviation"] += 1
        return compute(*args, **kwargs)

    def counting_direct(problem):
        counts["solve"] += 1
        return direct(problem)

    monkeypatch.setattr(base, "compute_deviation", counting_compute)
    fused = base.fixed_orientation_step  # the deviation with its step rate (evaluate_step)

    def counting_fused(*args, **kwargs):
        counts["deviation"] += 1
        return fused(*args, **kwargs)

    monkeypatch.setattr(base, "fixed_orientation_step", counting_fused)
    monkeypatch.setattr(controller.chain, "direct", counting_direct)
    q = scenario.start.copy()
    dt = scenario.dt
    for k in range(steps):
        q = q + controller.step(q, k * dt, dt).qdot * dt
    return counts["deviation"], counts["solve"]


def test_one_kinematic_evaluation_per_step_however_often_it_is_solved(monkeypatch):
    scenario, controller = _spray()
    steps = 400
    evaluations, solves = _run(controller, scenario, steps, monkeypatch)
    assert evaluations == steps
    assert solves > steps  # the check did re-solve some steps
    # The controller keeps the one step memory; the limit's own (for plain mink) stays empty.
    assert controller.region_limit.memory.record is None


def test_a_resolve_equals_the_whole_step_solved_with_that_error():
    scenario, controller = _spray()
    dt = scenario.dt
    q = scenario.start.copy()
    for k in range(300):
        q = q + controller.step(q, k * dt, dt).qdot * dt
    t = 300 * dt
    first, state = controller._solve_step(q, t, dt)
    q_next, _, predicted = controller._last
    error = np.full(6, 2e-6) - 1e-6 * np.arange(6)  # an error that moves the rows
    resolved = controller._resolve(state, q_next - q, error)
    # From scratch: the same state, the whole problem assembled with that error.
    nominal, dev, bounds = controller.evaluate(q, t)
    controller.cache.store(controller.configuration, t, nominal, dev)
    controller._set_pieces(t, dt, error)
    ff = controller.cache.feedforward(controller.configuration, t, dt, "step", "rotation_vector")
    dev = dev._replace(step_guess=q_next - q)
    region = controller.region_limit.rows_at(
        dev, ff + error / dt, bounds, controller.region_limit.bounds_after(dt), dt
    )
    problem = controller.assembler.assemble(controller.configuration, dt, region)
    scratch = controller.chain.run(problem)
    assert scratch.v is not None
    v = np.minimum(np.maximum(scratch.v, problem.box.lb / dt), problem.box.ub / dt)
    assert np.array_equal(resolved.qdot, v)
    assert not np.array_equal(resolved.qdot, first.qdot)


def test_iterative_qpsolvers_default_to_tolerances_below_the_check():
    assert QpsolversBackend("proxqp").options == SOLVER_DEFAULTS["proxqp"]
    assert QpsolversBackend("proxqp").options["eps_abs"] <= 1e-9
    assert QpsolversBackend("osqp", {"eps_abs": 1e-7}).options == {"eps_abs": 1e-7, "eps_rel": 0.0}
    assert QpsolversBackend("quadprog").options == {}


def test_proxqp_steps_pass_the_check_at_the_benchmark_states():
    from bfr_qp.harness.benchmark import _states

    scenario, _ = _spray()
    robot, path, region = scenario.build()
    controller = QPController(
        robot, path, region, kp=scenario.gains["kp"], kn=scenario.gains["kn"], solver="proxqp"
    )
    statuses = []
    for q, t, v in _states(scenario, robot, path, region, 12):
        controller.reset(v)
        statuses.append(controller.step(q, t, scenario.dt).info["status"])
    assert statuses == ["optimal"] * 12
