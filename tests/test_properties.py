"""Property tests (hypothesis): random regions, paths and starts on the three arms.

Generated (see :func:`scenarios`):

* robot: ``planar3``, ``panda`` or ``iiwa14``;
* start configuration: every joint in the middle half of its range (``harsh``: in
  ``[2 %, 98 %]`` of it), rejected when the task Jacobian's smallest singular value is
  below ``S_MIN`` (tracking must stay feasible; near-singular starts are covered by
  ``harsh`` and by tests/test_singularity.py);
* region: each axis tracked, bounded or free at random (planar3: z, rx, ry always free,
  their Jacobian rows are zero); a bounded axis gets ``lo`` and ``hi`` drawn
  independently, 2 mm to 5 cm for positions, 0.03 to 0.5 rad for rotations;
* start deviation: each bounded axis at a random fraction in ``[-1, 1]`` of its bound
  (1: on the bound), tracked axes exact;
* nominal path starting at that offset from the frame pose at ``q0``: a fixed point, a line or a circle
  arc (radius 5 mm to 3 cm), with a fixed orientation or a rotation about a random axis
  (local or world), linear or minimum-jerk timing; the path speed is at most
  ``0.2 m/s`` and ``0.5 rad/s`` on average (``harsh``: 1 m/s, 2 rad/s); planar3 paths
  stay in the xy plane and turn about z;
* 30 to 60 steps of ``dt`` in {2, 3, 4, 5} ms, ``Kp`` in ``[5, 50]`` (``Kp dt <= 0.25``),
  ``k_n`` in ``[0, 10]``, the law's saturation fraction in ``[0.2, 1]`` (1: no dead zone,
  the secondary motion may push the axis right onto its bound).

Properties (each with ``max_examples=200``, or ``BFR_PROPERTY_EXAMPLES``; the terminal
summary prints the count):

* ``qp_region``: QP (daqp): while every step so far was ``"optimal"`` with no fallback,
  no bounded axis is beyond its bound by more than ``1e-6`` of its width and no joint
  beyond its limits; everything finite.
* ``law_region``: analytic law: while no step so far had to slow its task part to the
  velocity limits (``info["task_speed_scale"] < 1``, where eq. 12 no longer holds), no
  bounded axis beyond its bound by more than ``1e-3`` of its width; everything finite.
* ``harsh_finite``: both controllers on harsher inputs: every ``qdot``, ``delta`` and
  ``q`` finite and ``|qdot_j| <= vmax_j + 1e-9``.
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
    Circle,
    FixedOrientation,
    FixedPoint,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    load_robot,
    so3,
)
from bfr_qp.controller import DeviationController
from bfr_qp.qp import QPController

INF = math.inf
ROBOTS = ("planar3", "panda", "iiwa14")
PLANAR_FREE = (2, 3, 4)  # z, rx, ry: zero Jacobian rows for the planar arm
S_MIN = 0.1
QP_TOL = 1e-6
LAW_TOL = 1e-3
SPEED_TOL = 1e-9
JOINT_TOL = 1e-9
# 200 in CI; a deeper search (not in CI): BFR_PROPERTY_EXAMPLES=5000 make property-search
EXAMPLES = int(os.environ.get("BFR_PROPERTY_EXAMPLES", "200"))

PROPERTY_SETTINGS = settings(
    max_examples=EXAMPLES,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@functools.cache
def _robot(name: str):
    return load_robot(name)


def _unit(theta: float, phi: float) -> np.ndarray:
    return np.array(
        [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
    )


def _perpendicular(n: np.ndarray) -> np.ndarray:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e = a - (a @ n) * n
    return e / np.linalg.norm(e)


def _task_s_min(robot, region: Region, q: np.ndarray, path: NominalPath) -> float:
    ctrl = DeviationController(robot, path, region)
    _, dev, _ = ctrl.evaluate(q, 0.0)
    J = dev.jacobian[region.task]
    return float(np.linalg.svd(J, compute_uv=False)[-1]) if J.size else INF


@st.composite
def scenarios(draw, harsh: bool = False):
    """A closed-loop test case: robot, start, region, path, dt, steps, gains."""
    name = draw(st.sampled_from(ROBOTS))
    robot = _robot(name)
    planar = name == "planar3"
    margin = 0.02 if harsh else 0.25
    frac = np.array(
        draw(st.lists(st.floats(margin, 1.0 - margin), min_size=robot.nq, max_size=robot.nq))
    )
    q0 = robot.lower + frac * (robot.upper - robot.lower)

    lo, hi = np.zeros(6), np.zeros(6)
    kinds = []
    for i in range(6):
        if planar and i in PLANAR_FREE:
            kind = "free"
        else:
            kind = draw(st.sampled_from(("tracked", "bounded", "free")))
        kinds.append(kind)
        if kind == "free":
            lo[i], hi[i] = -INF, INF
        elif kind == "bounded":
            width = st.floats(0.002, 0.05) if i < 3 else st.floats(0.03, 0.5)
            lo[i], hi[i] = -draw(width), draw(width)
    # A region with every axis free constrains nothing; the controllers refuse it.
    assume(any(kind != "free" for kind in kinds))
    region = Region(lo, hi)

    dt = draw(st.sampled_from((0.002, 0.003, 0.004, 0.005)))
    steps = draw(st.integers(30, 60))
    duration = steps * dt
    kp = draw(st.floats(5.0, 50.0))
    kn = draw(st.floats(0.0, 10.0))
    saturation = draw(st.floats(0.2, 1.0))  # law only; 1.0: no dead zone, drives to the bound

    # Start deviation: each bounded axis at a random fraction of its bound (1 = on it).
    delta0 = np.zeros(6)
    for i in region.bounded:
        f = draw(st.floats(-1.0, 1.0))
        delta0[i] = f * (hi[i] if f >= 0.0 else -lo[i])
    Rq, pq = robot.frame_pose(q0)
    # Nominal start pose with [R0^T (pq - p0); log(R0^T Rq)] = delta0.
    R0 = Rq @ so3.exp(-delta0[3:])
    p0 = pq - R0 @ delta0[:3]
    v_max, w_max = (1.0, 2.0) if harsh else (0.2, 0.5)
    length = draw(st.floats(0.0, v_max)) * duration
    position_kind = draw(st.sampled_from(("fixed", "line", "circle")))
    if planar:
        direction = _unit(math.pi / 2, draw(st.floats(-math.pi, math.pi)))
        normal = np.array([0.0, 0.0, 1.0])
    else:
        direction = _unit(draw(st.floats(0.0, math.pi)), draw(st.floats(-math.pi, math.pi)))
        normal = direction
    if position_kind == "line" and length > 0.0:
        position = Line(p0, p0 + length * direction)
    elif position_kind == "circle" and length > 0.0:
        radius = draw(st.floats(0.005, 0.03))
        e1 = _perpendicular(normal)
        turns = length / (2 * math.pi * radius) * draw(st.sampled_from((1.0, -1.0)))
        position = Circle(p0 - radius * e1, radius, normal=normal, start_direction=e1, turns=turns)
    else:
        position_kind = "fixed"
        position = FixedPoint(p0)
    angle = draw(st.floats(0.0, w_max)) * duration
    rotate = draw(st.booleans()) and angle > 0.0
    if rotate:
        if planar:
            axis, frame = np.array([0.0, 0.0, 1.0]), "world"
        else:
            axis = _unit(draw(st.floats(0.0, math.pi)), draw(st.floats(-math.pi, math.pi)))
            frame = draw(st.sampled_from(("local", "world")))
        orientation = RotationAboutAxis(R0, axis, angle * draw(st.sampled_from((1.0, -1.0))), frame)
    else:
        orientation = FixedOrientation(R0)
    timing_kind = draw(st.sampled_from(("linear", "minimum_jerk")))
    timing = LinearTiming(duration) if timing_kind == "linear" else MinimumJerkTiming(duration)
    path = NominalPath(position, orientation, timing)

    if not harsh:
        assume(_task_s_min(robot, region, q0, path) > S_MIN)
    note(
        f"robot={name} q0={q0.tolist()} kinds={kinds} lo={lo.tolist()} hi={hi.tolist()} "
        f"delta0={delta0.tolist()} "
        f"dt={dt} steps={steps} kp={kp} kn={kn} saturation={saturation} position={position_kind} "
        f"length={length} rotate={rotate} angle={angle} timing={timing_kind}"
    )
    return {
        "robot": robot,
        "q0": q0,
        "region": region,
        "path": path,
        "dt": dt,
        "steps": steps,
        "kp": kp,
        "kn": kn,
        "saturation": saturation,
    }


def _ratio(delta: np.ndarray, lo: np.ndarray, hi: np.ndarray, axes: np.ndarray) -> float:
    """Largest bound ratio ``r_i`` (docs/conventions.md, section 5) over the bounded axes (1 = on the bound)."""
    d = delta[axes]
    r = np.where(d >= 0.0, d / hi[axes], d / lo[axes])
    return float(r.max()) if r.size else 0.0


def _excess(delta: np.ndarray, lo: np.ndarray, hi: np.ndarray, axes: np.ndarray) -> np.ndarray:
    d, a, b = delta[axes], lo[axes], hi[axes]
    return np.maximum(np.maximum(d - b, a - d), 0.0) / (b - a)


def _closed_loop(controller, case: dict, on_sample) -> None:
    """Run ``case`` and call ``on_sample(k, q, step)`` at every sample (k = 0..steps)."""
    robot, dt = case["robot"], case["dt"]
    q = case["q0"].copy()
    for k in range(case["steps"] + 1):
        step = controller.step(q, min(k * dt, controller.path.duration), dt)
        for key, value in (("qdot", step.qdot), ("delta", step.deviation.delta), ("q", q)):
            assert np.all(np.isfinite(value)), f"non-finite {key} at step {k}: {value}"
        assert np.all(np.isfinite(step.deviation.jacobian)), f"non-finite J at step {k}"
        over = np.abs(step.qdot) - robot.velocity_limits
        assert np.all(over <= SPEED_TOL), f"step {k}: speed over the limit by {over.max():.3g}"
        on_sample(k, q, step)
        q = q + step.qdot * dt


@PROPERTY_SETTINGS
@given(case=scenarios())
def test_qp_holds_region_and_joint_limits(case, property_stats) -> None:
    property_stats.count("qp_region")
    robot, region = case["robot"], case["region"]
    ctrl = QPController(robot, case["path"], region, kp=case["kp"], kn=case["kn"], solver="daqp")
    feasible = [True]  # every step so far "optimal" without fallback

    def check(k, q, step) -> None:
        if feasible[0]:
            ex = _excess(step.deviation.delta, step.bounds.lo, step.bounds.hi, region.bounded)
            worst = float(ex.max()) if ex.size else 0.0
            property_stats.record("qp_region bound excess / width", worst)
            property_stats.record(
                "qp_region bound ratio",
                _ratio(step.deviation.delta, step.bounds.lo, step.bounds.hi, region.bounded),
            )
            assert worst <= QP_TOL, f"step {k}: bound exceeded by {worst:.3g} of the width"
            assert robot.is_within_limits(q, tol=JOINT_TOL), f"step {k}: joint beyond limit"
        ok = step.info["status"] == "optimal" and step.info["fallback"] is None
        if feasible[0] and not ok:
            property_stats.count("qp_region (runs with a fallback)")
        feasible[0] = feasible[0] and ok

    _closed_loop(ctrl, case, check)


@PROPERTY_SETTINGS
@given(case=scenarios())
def test_law_holds_region(case, property_stats) -> None:
    property_stats.count("law_region")
    robot, region = case["robot"], case["region"]
    law = AnalyticController(
        robot, case["path"], region, kp=case["kp"], kn=case["kn"], saturation=case["saturation"]
    )
    beyond = [False]
    guaranteed = [True]  # no step so far had its task part slowed to the velocity limits

    def check(k, q, step) -> None:
        if guaranteed[0]:
            ex = _excess(step.deviation.delta, step.bounds.lo, step.bounds.hi, region.bounded)
            worst = float(ex.max()) if ex.size else 0.0
            property_stats.record("law_region bound excess / width", worst)
            property_stats.record(
                "law_region bound ratio",
                _ratio(step.deviation.delta, step.bounds.lo, step.bounds.hi, region.bounded),
            )
            assert worst <= LAW_TOL, f"step {k}: bound exceeded by {worst:.3g} of the width"
        if guaranteed[0] and step.info["task_speed_scale"] < 1.0:
            property_stats.count("law_region (runs whose task part hit the velocity limits)")
            guaranteed[0] = False
        beyond[0] = beyond[0] or not robot.is_within_limits(q)

    _closed_loop(law, case, check)
    if beyond[0]:  # documented: the law does not stop joints at their limits
        property_stats.count("law_region (runs with a joint beyond its limit)")


@PROPERTY_SETTINGS
@given(case=scenarios(harsh=True))
def test_harsh_inputs_stay_finite(case, property_stats) -> None:
    property_stats.count("harsh_finite")
    robot = case["robot"]
    args = (robot, case["path"], case["region"])
    speed = [0.0]

    def check(k, q, step) -> None:
        speed[0] = max(speed[0], float(np.max(np.abs(step.qdot) / robot.velocity_limits)))
        if step.info.get("fallback"):
            property_stats.count("harsh_finite (QP steps with a fallback)")

    for ctrl in (
        AnalyticController(*args, kp=case["kp"], kn=case["kn"], saturation=case["saturation"]),
        QPController(*args, kp=case["kp"], kn=case["kn"], solver="daqp"),
    ):
        _closed_loop(ctrl, case, check)
    property_stats.record("harsh_finite peak |qdot| / vmax", speed[0])
