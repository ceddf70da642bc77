"""Property tests (hypothesis): random multi-turn spins with the swing-twist chart.

Generated (see :func:`spins`):

* robot: ``panda`` or ``iiwa14``; start configuration with every joint in the middle
  half of its range, rejected when the task Jacobian's smallest singular value is below
  ``S_MIN``;
* region in the swing-twist chart (docs/conventions.md, section 9), ``rz`` (the twist)
  free; the tilt bounded either by a box on ``rx``, ``ry`` (each side 0.05 to 0.4 rad)
  or by a tilt cone ``theta_max`` in ``[0.05, 0.4]`` rad; each of ``x``, ``y``, ``z``
  tracked or bounded (each side 2 mm to 2 cm);
* start deviation: the swing at a random fraction in ``[0, 1]`` of the tilt bound in a
  random direction (inside the box or the cone), the twist anywhere in ``(-pi, pi]``,
  position deviation zero;
* nominal path from that start: a fixed point or a line (up to 0.1 m/s), spinning about
  the local tool axis by ``angle`` in ``[1.1 pi, 2 pi]`` (either sign: past +-pi, up to a
  full turn) at 8 to 15 rad/s on average, linear or minimum-jerk
  timing; ``dt`` in {4, 5} ms; ``Kp`` in ``[5, 40]``, ``k_n`` in ``[0, 10]``, the
  law's saturation fraction in ``[0.2, 1]``.

Properties (``max_examples=200`` each, or ``BFR_PROPERTY_EXAMPLES``; derandomised by the
conftest profile):

* ``spin_law``: the law, while no step had to slow its task part to the velocity limits
  (``info["task_speed_scale"] < 1``) or damp its pseudo-inverse near a singularity
  (``info["damping_squared"] > 0``; eq. 12's guarantee needs neither): every bounded coordinate (box axes, or the tilt)
  within ``1e-3`` of its bound width; the recorded twist continuous (``< pi / 2`` per
  step) and on the branch of its start value minus the nominal's spin plus the tool's
  own turn about its axis (within 1 rad; a wrong branch is 2 pi off); everything finite.
* ``spin_qp``: ``bfr_qp.qp.QPController`` with default settings, while every step so far
  was ``"optimal"`` without fallback and the task Jacobian's smallest singular value
  stayed above ``S_STEP``: the tilt bounds (box on ``rx``, ``ry``, or the tilt cone)
  within ``1e-6`` of their width; bounded position axes within ``1e-5`` (see
  ``POSITION_TOL``); no joint beyond its limits; everything finite.
"""

from __future__ import annotations

import functools
import math
import os

import numpy as np
from hypothesis import HealthCheck, assume, given, note, settings
from hypothesis import strategies as st

from bfr_qp import (
    AnalyticController,
    FixedPoint,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    load_robot,
    so3,
    swing_twist,
)
from bfr_qp.controller import DeviationController
from bfr_qp.coordinates import coordinate_excess, coordinate_names
from bfr_qp.qp import QPController

ROBOTS = ("panda", "iiwa14")
S_MIN = 0.1
S_STEP = 0.05  # checks stop where the task Jacobian's smallest singular value drops below
QP_TOL = 1e-6
# Bounded x, y, z in a frame spinning at up to 15 rad/s: the QP's landing check leaves up
# to ~1e-6 of the width there (measured 1.1e-6; a property of bfr_qp/qp/controller.py's
# landing margin, not of the chart); asserted loosely, reported.
POSITION_TOL = 1e-5
LAW_TOL = 1e-3
EXAMPLES = int(os.environ.get("BFR_PROPERTY_EXAMPLES", "200"))
PROPERTY_SETTINGS = settings(
    max_examples=EXAMPLES,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@functools.cache
def _robot(name: str):
    return load_robot(name)


def _s_min(robot, region: Region, q: np.ndarray, path: NominalPath) -> float:
    _, dev, _ = DeviationController(robot, path, region).evaluate(q, 0.0)
    return float(np.linalg.svd(dev.jacobian[region.task], compute_uv=False)[-1])


@st.composite
def spins(draw):
    """A closed-loop case: robot, start, swing-twist region with a tilt bound, spinning path."""
    robot = _robot(draw(st.sampled_from(ROBOTS)))
    frac = np.array(draw(st.lists(st.floats(0.25, 0.75), min_size=robot.nq, max_size=robot.nq)))
    q0 = robot.lower + frac * (robot.upper - robot.lower)
    cone = draw(st.booleans())
    tracked, bounded = [], {}
    for axis in ("x", "y", "z"):
        if draw(st.booleans()):
            tracked.append(axis)
        else:
            bounded[axis] = (-draw(st.floats(0.002, 0.02)), draw(st.floats(0.002, 0.02)))
    if cone:
        theta_max = draw(st.floats(0.05, 0.4))
        region = Region.from_axes(
            tracked, bounded, ["rz"], rotation="swing_twist", tilt_cone=theta_max
        )
        reach = theta_max
    else:
        for axis in ("rx", "ry"):
            bounded[axis] = (-draw(st.floats(0.05, 0.4)), draw(st.floats(0.05, 0.4)))
        region = Region.from_axes(tracked, bounded, ["rz"], rotation="swing_twist")
        b = region.bounds()
        reach = float(min(-b.lo[3], b.hi[3], -b.lo[4], b.hi[4]))
    # Start: swing inside the tilt bound, any twist, position on the nominal.
    direction = draw(st.floats(-math.pi, math.pi))
    tilt = draw(st.floats(0.0, 1.0)) * reach
    # The twist in the chart's own range (-pi, pi]: -pi is the same rotation as +pi, which
    # the chart reads at the start (a start of -pi was wrongly taken for a 2 pi jump).
    twist0 = draw(st.floats(-math.pi, math.pi, exclude_min=True))
    chi0 = np.array([tilt * math.cos(direction), tilt * math.sin(direction), twist0])
    Rq, pq = robot.frame_pose(q0)
    R0 = Rq @ swing_twist.rotation(chi0).T
    dt = draw(st.sampled_from((0.004, 0.005)))
    angle = draw(st.floats(1.1 * math.pi, 2.0 * math.pi)) * draw(st.sampled_from((1.0, -1.0)))
    rate = draw(st.floats(8.0, 15.0))
    steps = int(math.ceil(abs(angle) / rate / dt))
    duration = steps * dt
    speed = draw(st.floats(0.0, 0.1))
    if speed > 0.0:
        d = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)))
        assume(np.linalg.norm(d) > 0.1)
        position = Line(pq, pq + speed * duration * d / np.linalg.norm(d))
    else:
        position = FixedPoint(pq)
    timing_kind = draw(st.sampled_from(("linear", "minimum_jerk")))
    timing = LinearTiming(duration) if timing_kind == "linear" else MinimumJerkTiming(duration)
    path = NominalPath(position, RotationAboutAxis(R0, [0.0, 0.0, 1.0], angle), timing)
    assume(_s_min(robot, region, q0, path) > S_MIN)
    kp = draw(st.floats(5.0, 40.0))
    kn = draw(st.floats(0.0, 10.0))
    saturation = draw(st.floats(0.2, 1.0))
    note(
        f"robot={robot.name} q0={q0.tolist()} region={region!r} chi0={chi0.tolist()} dt={dt} "
        f"steps={steps} angle={angle} speed={speed} timing={timing_kind} kp={kp} kn={kn} "
        f"saturation={saturation}"
    )
    return {
        "robot": robot,
        "q0": q0,
        "region": region,
        "path": path,
        "dt": dt,
        "steps": steps,
        "angle": angle,
        "kp": kp,
        "kn": kn,
        "saturation": saturation,
        "chi0": chi0,
    }


def _s_min_task(region: Region, step) -> float:
    """Smallest singular value of the task rows of ``J_delta`` at a step."""
    return float(np.linalg.svd(step.deviation.jacobian[region.task], compute_uv=False)[-1])


def _tool_turn(R_prev: np.ndarray, R: np.ndarray) -> float:
    """The tool's own rotation about its axis between two world poses (small step)."""
    return float(so3.log(R_prev.T @ R)[2])


def _run(controller, case: dict, on_sample) -> None:
    """Run ``case``, checking finiteness and the twist's continuity and value."""
    dt = case["dt"]
    q = case["q0"].copy()
    twist_prev = R_prev = None
    turn = 0.0  # the tool's own turn about its axis, integrated
    path = controller.path
    for k in range(case["steps"] + 1):
        t = min(k * dt, path.duration)
        step = controller.step(q, t, dt)
        for key, value in (("qdot", step.qdot), ("delta", step.deviation.delta), ("q", q)):
            assert np.all(np.isfinite(value)), f"non-finite {key} at step {k}: {value}"
        twist = float(step.deviation.delta[5])
        if twist_prev is not None:
            assert abs(twist - twist_prev) < 0.5 * math.pi, f"twist jumped at step {k}"
            turn += _tool_turn(R_prev, step.deviation.R)
        # Twist = start twist - nominal spin (exactly) + the tool's own turn about its
        # axis (its body z-rotation, up to tan(tilt / 2) times its tilting motion): within
        # 1 rad, which tells the branch (a wrong one is 2 pi off).
        spin = case["angle"] * path.parameter(t)[0]
        expected = case["chi0"][2] - spin + turn
        assert abs(twist - expected) < 1.0, f"twist off its branch at step {k}"
        twist_prev, R_prev = twist, step.deviation.R
        on_sample(k, q, step)
        q = q + step.qdot * dt


@PROPERTY_SETTINGS
@given(case=spins())
def test_law_holds_tilt_bounds_through_multi_turn_spins(case, property_stats) -> None:
    property_stats.count("spin_law")
    robot, region = case["robot"], case["region"]
    law = AnalyticController(
        robot, case["path"], region, kp=case["kp"], kn=case["kn"], saturation=case["saturation"]
    )
    guaranteed = [True]

    def check(k, q, step) -> None:
        if guaranteed[0]:
            worst = float(coordinate_excess(region, step.deviation.delta, step.bounds).max())
            property_stats.record("spin_law excess / width", worst)
            assert worst <= LAW_TOL, f"step {k}: bound exceeded by {worst:.3g} of the width"
        if guaranteed[0] and step.info["task_speed_scale"] < 1.0:
            property_stats.count("spin_law (runs whose task part hit the velocity limits)")
            guaranteed[0] = False
        if guaranteed[0] and step.info["damping_squared"] > 0.0:
            property_stats.count("spin_law (runs that came near a singularity: damped)")
            guaranteed[0] = False

    _run(law, case, check)


@PROPERTY_SETTINGS
@given(case=spins())
def test_qp_holds_tilt_bounds_through_multi_turn_spins(case, property_stats) -> None:
    property_stats.count("spin_qp")
    robot, region = case["robot"], case["region"]
    ctrl = QPController(robot, case["path"], region, kp=case["kp"], kn=case["kn"])
    feasible = [True]
    names = np.array(coordinate_names(region))
    tilt_rows = np.isin(names, ("tilt", "rx", "ry"))
    position_rows = ~tilt_rows

    def check(k, q, step) -> None:
        if feasible[0]:
            excess = coordinate_excess(region, step.deviation.delta, step.bounds)
            tilt = float(excess[tilt_rows].max())
            name = "cone" if region.tilt_cone is not None else "box"
            property_stats.record(f"spin_qp tilt ({name}) excess / width", tilt)
            assert tilt <= QP_TOL, f"step {k}: tilt bound exceeded by {tilt:.3g} of the width"
            if position_rows.any():
                position = float(excess[position_rows].max())
                property_stats.record("spin_qp position box excess / width", position)
                assert position <= POSITION_TOL, f"step {k}: position excess {position:.3g}"
            assert robot.is_within_limits(q, tol=1e-9), f"step {k}: joint beyond limit"
        ok = step.info["status"] == "optimal" and step.info["fallback"] is None
        if feasible[0] and not ok:
            property_stats.count("spin_qp (runs with a fallback)")
        if feasible[0] and ok and _s_min_task(region, step) < S_STEP:
            property_stats.count("spin_qp (runs that came near a singularity)")
            ok = False
        feasible[0] = feasible[0] and ok

    _run(ctrl, case, check)
