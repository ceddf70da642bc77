"""Solver backends and on-demand diagnostics of the QP controller (docs/qp.md)."""

from __future__ import annotations

import mink
import numpy as np
import pytest
import qpsolvers

from bfr_qp import NominalPath, Region, load_robot
from bfr_qp.deviation import Frame
from bfr_qp.exceptions import InvalidParameterError, UnknownNameError
from bfr_qp.qp import DaqpBackend, QPController, QpsolversBackend, SolverBackend, make_backend
from bfr_qp.qp.diagnostics import ActiveConstraints

REGION = Region.from_axes(
    tracked=["x", "y", "z"], bounded={"rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)}
)


def _panda_hold():
    robot = load_robot("panda")
    conf = mink.Configuration(robot.model, robot.home)
    R, p = Frame(robot.model, robot.frame_name, robot.frame_type).pose(conf.data)
    return robot, NominalPath.hold(R, p, 10.0)


def test_backend_names_are_explicit():
    assert isinstance(make_backend("daqp"), DaqpBackend)
    routed = make_backend("qpsolvers:daqp")
    assert isinstance(routed, QpsolversBackend) and routed.solver == "daqp"
    assert make_backend("quadprog").name == "qpsolvers:quadprog"
    with pytest.raises(UnknownNameError) as err:
        make_backend("qpsolvers:no_such_solver")
    message = str(err.value)
    assert "'daqp'" not in message.split("valid solvers:")[0]
    for name in ["daqp", *(f"qpsolvers:{s}" for s in qpsolvers.available_solvers)]:
        assert name in message
    with pytest.raises(InvalidParameterError, match="qpsolvers:daqp"):
        make_backend("daqp", {"verbose": True})
    with pytest.raises(InvalidParameterError, match="solver_options"):
        make_backend("daqp", ["not", "a", "dict"])


def test_direct_and_qpsolvers_daqp_give_the_same_steps():
    robot, path = _panda_hold()
    runs = {}
    for solver in ("daqp", "qpsolvers:daqp", "quadprog"):
        qp = QPController(robot, path, REGION, kn=5.0, solver=solver)
        q = robot.home.copy()
        for k in range(50):
            step = qp.step(q, k * 1e-2, 1e-2)
            assert step.info["solver"] == qp.backend.name
            q = q + step.qdot * 1e-2
        runs[solver] = q
    assert np.abs(runs["daqp"] - runs["qpsolvers:daqp"]).max() <= 1e-12
    assert np.abs(runs["daqp"] - runs["quadprog"]).max() <= 1e-8


def test_a_backend_object_is_used_as_given():
    class Counting(SolverBackend):
        name = "counting"

        def __init__(self):
            super().__init__()
            self.inner = DaqpBackend()
            self.calls = 0

        def solve(self, problem):
            self.calls += 1
            return self.inner.solve(problem)

    robot, path = _panda_hold()
    backend = Counting()
    qp = QPController(robot, path, REGION, solver=backend)
    step = qp.step(robot.home, 0.0, 1e-2)
    assert backend.calls >= 1 and step.info["solver"] == "counting"
    with pytest.raises(InvalidParameterError, match="SolverBackend"):
        QPController(robot, path, REGION, solver=backend, solver_options={"iter_limit": 10})


def test_active_constraints_are_named_only_when_read():
    robot, path = _panda_hold()
    qp = QPController(robot, path, REGION, kn=50.0, acceleration_limits=False)
    q = robot.home.copy()
    q[3] = robot.lower[3] + 0.02  # near a limit: the secondary velocity is large
    step = qp.step(q, 0.0, 1e-2)
    active = step.info["active_constraints"]
    assert isinstance(active, ActiveConstraints)
    assert active._names is None  # nothing computed yet
    assert set(active) == {"region", "joint_position", "joint_velocity"}
    names = dict(active)
    assert active._names is not None
    # The same names the rule gives from the solution: a joint is listed iff it is on
    # its box face.
    dq = step.qdot * 1e-2
    lb, ub, parts = qp.joint_box(q, 1e-2)
    on_velocity = np.abs(dq) >= parts["joint_velocity"][1] - qp.active_tolerance
    assert names["joint_velocity"] == [robot.joint_names[j] for j in np.flatnonzero(on_velocity)]
    assert names["joint_velocity"] == ["joint2", "joint4", "joint6"]
    assert names["region"] == [] and names["joint_position"] == []


def _random_stage(rng, n=7, mineq=8, meq=2):
    """A stage as FallbackChain.direct fills it: H, and DaqpBuffers holding its rows."""
    from bfr_qp.qp.backends import DaqpBuffers
    from bfr_qp.qp.fallback import velocity_rows

    M = rng.normal(size=(n, n))
    H = M @ M.T + 0.1 * np.eye(n)
    c = rng.normal(size=n)
    lb, ub = -rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    G, h = rng.normal(size=(mineq, n)), rng.uniform(-0.5, 1.0, mineq)
    A, b = (rng.normal(size=(meq, n)), 0.1 * rng.normal(size=meq)) if meq else (None, None)
    buf = DaqpBuffers(n, mineq, meq, n)
    velocity_rows(buf.rows, buf.vectors, buf.sense, 1.0, c, lb, ub, G, h, A, b)
    return H, buf


@pytest.mark.parametrize("seed", range(32))
def test_daqp_c_call_equals_daqp_solve(seed):
    # The direct stage calls DAQP's C function on its structs; daqp.solve fills the same
    # structs: the solution, bit for bit, and the verdict (feasible or not) agree.
    import daqp

    rng = np.random.default_rng(seed)
    mineq, meq = ((8, 0), (8, 1), (8, 2), (0, 2), (0, 0), (3, 0), (1, 1), (12, 3))[seed % 8]
    H, buf = _random_stage(rng, mineq=mineq, meq=meq)
    backend = DaqpBackend()
    assert backend.calls_c  # the pinned daqp release: the C call is made
    sense = buf.sense.copy()
    x_ref, _, flag, _ = daqp.solve(H, buf.c, buf.rows, buf.bupper, buf.blower, sense)
    x = backend.solve_filled(H, buf)
    if flag > 0:
        assert x is not None and x is not buf.x  # a new array, not the buffer
        np.testing.assert_array_equal(x, x_ref)
    else:
        assert x is None
    # Again with another Hessian object (the struct follows it) and a strided one.
    H2 = np.asfortranarray(H + np.eye(H.shape[0]))
    buf.sense[:] = buf.template
    x_ref2, _, flag2, _ = daqp.solve(
        np.ascontiguousarray(H2), buf.c, buf.rows, buf.bupper, buf.blower, buf.template.copy()
    )
    x2 = backend.solve_filled(H2, buf)
    assert (x2 is None) == (flag2 <= 0)
    if x2 is not None:
        np.testing.assert_array_equal(x2, x_ref2)


def test_daqp_settings_reach_the_c_call_and_others_use_daqp_solve(monkeypatch):
    import bfr_qp.qp.backends as backends

    rng = np.random.default_rng(3)
    H, buf = _random_stage(rng, meq=0)
    assert DaqpBackend({"iter_limit": 1}).calls_c
    # One iteration is not enough for this problem: DAQP's exit flag says so, both ways.
    limited = DaqpBackend({"iter_limit": 1}).solve_filled(H, buf)
    buf.sense[:] = buf.template
    assert limited is None
    assert DaqpBackend({"iter_limit": 1, "dual_start": None}).calls_c is False
    changed = DaqpBackend({"iter_limit": 1})
    changed.options["iter_limit"] = 10000  # options changed after construction: followed
    buf.sense[:] = buf.template
    assert changed.solve_filled(H, buf) is not None and changed.calls_c
    changed.options["dual_start"] = None  # not a setting: daqp.solve takes it
    assert changed.calls_c is False
    monkeypatch.setattr(backends.metadata, "version", lambda name: "0.10.0")
    other = DaqpBackend()
    assert other.calls_c is False  # another release: its structs may differ
    buf.sense[:] = buf.template
    x = other.solve_filled(H, buf)
    buf.sense[:] = buf.template
    np.testing.assert_array_equal(x, DaqpBackend({}).solve_filled(H, buf))
    monkeypatch.undo()
    with pytest.raises(ValueError, match="shape"):
        DaqpBackend().solve_filled(np.eye(3), buf)
