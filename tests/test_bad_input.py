"""Bad input at every public entry point: a BfrError subclass whose message names it.

Each row of the tables below is ``(id, call, exception type, substrings)``: ``call``
receives a context of valid objects (Panda robot, a still nominal path, a region with
tracked, bounded and free axes) and breaks exactly one argument. The test asserts the
exception type (always a subclass of :class:`bfr_qp.exceptions.BfrError`) and that the
message contains every substring (the argument's name and, where sensible, its value).

Documented behaviours that are *not* errors (configuration outside the joint limits)
are tested at the end of the file; docs/robustness.md lists the whole table.
"""

from __future__ import annotations

import importlib
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

import bfr_qp
from bfr_qp import (
    AnalyticController,
    Circle,
    FixedOrientation,
    FixedPoint,
    Frame,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    Waypoints,
    classic_controller,
    load_robot,
    simulate,
)
from bfr_qp.exceptions import (
    BfrError,
    DeadZoneError,
    InvalidConfigurationError,
    InvalidModelError,
    InvalidParameterError,
    InvalidPathError,
    InvalidRegionError,
    UnknownNameError,
)
from bfr_qp.robots import Robot

NAN, INF = float("nan"), float("inf")
OK_LO = [0.0, 0.0, 0.0, -0.1, -0.1, -INF]
OK_HI = [0.0, 0.0, 0.0, 0.1, 0.1, INF]


def _ctx() -> SimpleNamespace:
    robot = load_robot("panda")
    R, p = robot.frame_pose()
    path = NominalPath.hold(R, p, 1.0)
    region = Region(OK_LO, OK_HI)
    law = AnalyticController(robot, path, region, kp=10.0)
    return SimpleNamespace(robot=robot, R=R, p=p, path=path, region=region, law=law)


@pytest.fixture(scope="module")
def ctx() -> SimpleNamespace:
    return _ctx()


def _bounds(axis: int, lo: float, hi: float) -> tuple[list[float], list[float]]:
    lo_v, hi_v = list(OK_LO), list(OK_HI)
    lo_v[axis], hi_v[axis] = lo, hi
    return lo_v, hi_v


def _check(call, c, exc: type[Exception], parts: tuple[str, ...]) -> None:
    assert issubclass(exc, BfrError)
    with pytest.raises(exc) as info:
        call(c)
    assert isinstance(info.value, BfrError)
    message = str(info.value)
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


def _time_varying(bad_at: float):
    """Bounds valid at t = 0, with hi_x < 0 from ``bad_at`` on."""

    def bounds(t: float, s: float):
        lo, hi = _bounds(3, -0.1, 0.1 if t < bad_at else -0.1)
        return lo, hi

    return Region(bounds=bounds)


# ------------------------------------------------------------------ robots and frames
ROBOT_CASES = [
    ("unknown robot", lambda c: load_robot("ur5"), UnknownNameError, ("'ur5'", "panda")),
    ("robot name not str", lambda c: load_robot(3), UnknownNameError, ("3",)),
    (
        "unknown frame",
        lambda c: Robot.from_model(c.robot.model, "gripper"),
        InvalidModelError,
        ("frame_name", "'gripper'", "tool"),
    ),
    (
        "unknown frame type",
        lambda c: Robot.from_model(c.robot.model, "tool", frame_type="geom"),
        InvalidModelError,
        ("frame_type", "'geom'", "site", "body"),
    ),
    (
        "frame fixed to world",
        lambda c: Robot.from_model(c.robot.model, "world", frame_type="body"),
        InvalidModelError,
        ("'world'", "fixed to the world"),
    ),
    (
        "model file missing",
        lambda c: Robot.from_model("/nonexistent/arm.xml", "tool"),
        InvalidModelError,
        ("/nonexistent/arm.xml",),
    ),
    (
        "model not compilable",
        lambda c: Robot.from_model("<mujoco><worldbody><bad/></worldbody></mujoco>", "tool"),
        InvalidModelError,
        ("could not compile",),
    ),
    (
        "model without joints",
        lambda c: Robot.from_model(
            "<mujoco><worldbody><site name='tool'/></worldbody></mujoco>", "tool"
        ),
        InvalidModelError,
        ("no joints",),
    ),
    (
        "free joint",
        lambda c: Robot.from_model(
            "<mujoco><worldbody><body name='b'><freejoint name='f'/>"
            "<geom size='0.1'/><site name='tool'/></body></worldbody></mujoco>",
            "tool",
        ),
        InvalidModelError,
        ("'f' (free)",),
    ),
    (
        "home wrong size",
        lambda c: Robot.from_model(c.robot.model, "tool", home=[0.0] * 3),
        InvalidConfigurationError,
        ("home", "(7,)", "(3,)"),
    ),
    (
        "velocity limit <= 0",
        lambda c: Robot.from_model(c.robot.model, "tool", velocity_limits=[1, 1, 1, 0, 1, 1, 1]),
        InvalidParameterError,
        ("velocity_limits", "[3]"),
    ),
    (
        "velocity limit NaN",
        lambda c: Robot.from_model(c.robot.model, "tool", velocity_limits=[1, 1, NAN, 1, 1, 1, 1]),
        InvalidParameterError,
        ("velocity_limits", "[2]", "nan"),
    ),
    (
        "Frame unknown name",
        lambda c: Frame(c.robot.model, "flange"),
        InvalidModelError,
        ("'flange'", "tool"),
    ),
    (
        "Frame unknown type",
        lambda c: Frame(c.robot.model, "tool", "joint"),
        InvalidModelError,
        ("frame_type", "'joint'"),
    ),
    (
        "frame_pose q wrong size",
        lambda c: c.robot.frame_pose([0.0] * 6),
        InvalidConfigurationError,
        ("q", "(7,)", "(6,)"),
    ),
    (
        "joints a string",
        lambda c: Robot.from_model(c.robot.model, "tool", joints="joint1"),
        InvalidParameterError,
        ("joints", "sequence of joint names", "'joint1'"),
    ),
    (
        "joints unknown name",
        lambda c: c.robot.with_joints(["joint1", "finger"]),
        InvalidModelError,
        ("joints", "'finger'", "joint7"),
    ),
    (
        "controller joints repeated",
        lambda c: AnalyticController(c.robot, c.path, c.region, joints=["joint1", "joint1"]),
        InvalidParameterError,
        ("joints", "'joint1'", "more than once"),
    ),
    (
        "is_within_limits tol < 0",
        lambda c: c.robot.is_within_limits(c.robot.home, tol=-1.0),
        InvalidParameterError,
        ("tol", "-1.0"),
    ),
]

# ---------------------------------------------------------------------------- region
REGION_CASES = [
    ("lo > 0", lambda c: Region(*_bounds(3, 0.1, 0.2)), InvalidRegionError, ("'rx'", "lo=0.1")),
    ("hi < 0", lambda c: Region(*_bounds(4, -0.2, -0.1)), InvalidRegionError, ("'ry'", "hi=-0.1")),
    ("lo NaN", lambda c: Region(*_bounds(0, NAN, 0.1)), InvalidRegionError, ("'x'", "NaN")),
    ("hi NaN", lambda c: Region(*_bounds(5, -0.1, NAN)), InvalidRegionError, ("'rz'", "NaN")),
    (
        "lo = hi != 0",
        lambda c: Region(*_bounds(2, -INF, -INF)),
        InvalidRegionError,
        ("'z'", "hi=-inf"),
    ),
    ("lo too short", lambda c: Region([0.0] * 5, [0.0] * 6), InvalidRegionError, ("lo", "6", "5")),
    ("hi too long", lambda c: Region([0.0] * 6, [0.0] * 7), InvalidRegionError, ("hi", "6", "7")),
    ("lo not numeric", lambda c: Region(["a"] * 6, [0.0] * 6), InvalidRegionError, ("lo",)),
    (
        "lo 2-D (was reshaped)",
        lambda c: Region(np.zeros((2, 3)), np.zeros((2, 3))),
        InvalidRegionError,
        ("lo", "6 entries", "(2, 3)"),
    ),
    (
        "hi (6, 1) (was reshaped)",
        lambda c: Region(np.zeros(6), np.zeros((6, 1))),
        InvalidRegionError,
        ("hi", "(6, 1)"),
    ),
    (
        "from_axes three numbers (was truncated)",
        lambda c: Region.from_axes(
            tracked=["x", "y"], bounded={"z": (-0.002, 0.0, 0.002)}, free=["rx", "ry", "rz"]
        ),
        InvalidRegionError,
        ("'z'", "(lo, hi) pair", "(-0.002, 0.0, 0.002)"),
    ),
    ("neither lo/hi nor bounds", lambda c: Region(), InvalidRegionError, ("bounds",)),
    (
        "bounds not callable",
        lambda c: Region(bounds=[OK_LO, OK_HI]),
        InvalidRegionError,
        ("bounds", "callable"),
    ),
    (
        "bounds(t, s) wrong length",
        lambda c: Region(bounds=lambda t, s: (OK_LO, OK_HI[:5])),
        InvalidRegionError,
        ("hi", "6", "5"),
    ),
    (
        "bounds(t, s) returns None",
        lambda c: Region(bounds=lambda t, s: None),
        InvalidRegionError,
        ("bounds(t=0.0, s=0.0)", "(lo, hi) pair", "None"),
    ),
    (
        "from_axes unknown axis",
        lambda c: Region.from_axes(tracked=["x", "y", "z", "rx", "ry", "yaw"]),
        InvalidRegionError,
        ("'yaw'", "rz"),
    ),
    (
        "from_axes axis twice",
        lambda c: Region.from_axes(tracked=["x", "y", "z", "rx", "ry", "rz"], free=["z"]),
        InvalidRegionError,
        ("'z'", "twice"),
    ),
    (
        "from_axes axis missing",
        lambda c: Region.from_axes(tracked=["x", "y", "z"], free=["rx", "ry"]),
        InvalidRegionError,
        ("rz",),
    ),
    (
        "from_axes lo > hi",
        lambda c: Region.from_axes(
            tracked=["x", "y"], bounded={"z": (0.01, -0.01)}, free=["rx", "ry", "rz"]
        ),
        InvalidRegionError,
        ("'z'", "lo=0.01"),
    ),
    (
        "from_axes bounded not a pair",
        lambda c: Region.from_axes(
            tracked=["x", "y"], bounded={"z": 0.01}, free=["rx", "ry", "rz"]
        ),
        InvalidRegionError,
        ("'z'", "(lo, hi)"),
    ),
    (
        "time-varying axis changes kind",
        lambda c: _time_varying(0.5).bounds(0.6, 0.6),
        InvalidRegionError,
        ("'rx'",),
    ),
    (
        "time-varying bounds break during a step",
        lambda c: AnalyticController(c.robot, c.path, _time_varying(0.5)).step(
            c.robot.home, 0.6, 0.01
        ),
        InvalidRegionError,
        ("'rx'",),
    ),
]

# ----------------------------------------------------------------------------- paths
PATH_CASES = [
    (
        "sample before start",
        lambda c: c.path.sample(-0.1),
        InvalidPathError,
        ("t=-0.1", "[0, 1.0]"),
    ),
    ("sample after end", lambda c: c.path.sample(1.5), InvalidPathError, ("t=1.5", "[0, 1.0]")),
    ("sample at NaN", lambda c: c.path.sample(NAN), InvalidPathError, ("t=nan",)),
    ("duration 0", lambda c: LinearTiming(0.0), InvalidPathError, ("duration", "0.0")),
    (
        "timing duration < 0",
        lambda c: MinimumJerkTiming(-2.0),
        InvalidPathError,
        ("duration", "-2.0"),
    ),
    ("duration inf", lambda c: LinearTiming(INF), InvalidPathError, ("duration", "inf")),
    ("radius 0", lambda c: Circle([0, 0, 0], 0.0), InvalidPathError, ("radius", "0.0")),
    ("radius < 0", lambda c: Circle([0, 0, 0], -0.1), InvalidPathError, ("radius", "-0.1")),
    (
        "circle zero normal",
        lambda c: Circle([0, 0, 0], 0.1, normal=[0, 0, 0]),
        InvalidPathError,
        ("normal", "nonzero"),
    ),
    (
        "circle start parallel to normal",
        lambda c: Circle([0, 0, 0], 0.1, normal=[0, 0, 1], start_direction=[0, 0, 2]),
        InvalidPathError,
        ("start_direction", "normal"),
    ),
    ("circle turns 0", lambda c: Circle([0, 0, 0], 0.1, turns=0.0), InvalidPathError, ("turns",)),
    (
        "circle center NaN",
        lambda c: Circle([0, NAN, 0], 0.1),
        InvalidPathError,
        ("center", "nan"),
    ),
    (
        "rotation zero-length axis",
        lambda c: RotationAboutAxis(np.eye(3), [0, 0, 0], 1.0),
        InvalidPathError,
        ("axis", "nonzero"),
    ),
    (
        "rotation angle NaN",
        lambda c: RotationAboutAxis(np.eye(3), [0, 0, 1], NAN),
        InvalidPathError,
        ("angle", "nan"),
    ),
    (
        "circle turns not numeric",
        lambda c: Circle([0, 0, 0], 0.1, turns="one"),
        InvalidPathError,
        ("turns", "'one'"),
    ),
    (
        "rotation angle not numeric",
        lambda c: RotationAboutAxis(np.eye(3), [0, 0, 1], "pi"),
        InvalidPathError,
        ("angle", "'pi'"),
    ),
    (
        "rotation unknown frame",
        lambda c: RotationAboutAxis(np.eye(3), [0, 0, 1], 1.0, frame="body"),
        InvalidPathError,
        ("frame", "'body'"),
    ),
    (
        "non-orthonormal rotation",
        lambda c: FixedOrientation(2.0 * np.eye(3)),
        InvalidPathError,
        ("rotation", "rotation matrix"),
    ),
    (
        "reflection (det -1)",
        lambda c: FixedOrientation(np.diag([1.0, 1.0, -1.0])),
        InvalidPathError,
        ("rotation", "det +1"),
    ),
    (
        "rotation wrong shape",
        lambda c: RotationAboutAxis(np.eye(2), [0, 0, 1], 1.0),
        InvalidPathError,
        ("rotation", "(3, 3)"),
    ),
    ("point wrong size", lambda c: FixedPoint([0, 0]), InvalidPathError, ("point", "(3,)")),
    ("line end inf", lambda c: Line([0, 0, 0], [0, INF, 0]), InvalidPathError, ("end", "inf")),
    (
        "waypoints repeated",
        lambda c: Waypoints([[0, 0, 0], [0, 0, 0], [1, 0, 0]]),
        InvalidPathError,
        ("points", "differ"),
    ),
    ("one waypoint", lambda c: Waypoints([[0, 0, 0]]), InvalidPathError, ("points", "(1, 3)")),
    (
        "waypoints ragged (was a raw ValueError)",
        lambda c: Waypoints([[0, 0, 0], [1, 0]]),
        InvalidPathError,
        ("points", "numeric", "[1, 0]"),
    ),
    (
        "path position wrong type",
        lambda c: NominalPath("line", FixedOrientation(np.eye(3)), LinearTiming(1.0)),
        InvalidPathError,
        ("position", "PositionCurve"),
    ),
    (
        "path timing wrong type",
        lambda c: NominalPath(FixedPoint([0, 0, 0]), FixedOrientation(np.eye(3)), 1.0),
        InvalidPathError,
        ("timing", "TimeScaling"),
    ),
]

# ---------------------------------------------------------------- law: construction
LAW_CASES = [
    (
        "kp = 0",
        lambda c: AnalyticController(c.robot, c.path, c.region, kp=0.0),
        InvalidParameterError,
        ("kp", "0.0"),
    ),
    (
        "kp < 0 on one axis",
        lambda c: AnalyticController(c.robot, c.path, c.region, kp=[10, 10, 10, -1, 10, 10]),
        InvalidParameterError,
        ("kp", "-1.0"),
    ),
    (
        "kp NaN",
        lambda c: AnalyticController(c.robot, c.path, c.region, kp=NAN),
        InvalidParameterError,
        ("kp", "nan"),
    ),
    (
        "kp wrong length",
        lambda c: AnalyticController(c.robot, c.path, c.region, kp=[10, 10]),
        InvalidParameterError,
        ("kp", "(6,)", "(2,)"),
    ),
    (
        "kn < 0",
        lambda c: AnalyticController(c.robot, c.path, c.region, kn=-1.0),
        InvalidParameterError,
        ("kn", "-1.0"),
    ),
    (
        "kn NaN",
        lambda c: AnalyticController(c.robot, c.path, c.region, kn=NAN),
        InvalidParameterError,
        ("kn", "nan"),
    ),
    (
        "damping < 0",
        lambda c: AnalyticController(c.robot, c.path, c.region, damping=-0.01),
        InvalidParameterError,
        ("damping", "-0.01"),
    ),
    (
        "damping_threshold < 0",
        lambda c: AnalyticController(c.robot, c.path, c.region, damping_threshold=-1.0),
        InvalidParameterError,
        ("damping_threshold", "-1.0"),
    ),
    (
        "saturation fraction 0",
        lambda c: AnalyticController(c.robot, c.path, c.region, saturation=0.0),
        DeadZoneError,
        ("saturation", "0.0"),
    ),
    (
        "saturation fraction > 1",
        lambda c: AnalyticController(c.robot, c.path, c.region, saturation=1.5),
        DeadZoneError,
        ("saturation", "1.5"),
    ),
    (
        "saturation not a pair",
        lambda c: AnalyticController(c.robot, c.path, c.region, saturation="wide"),
        DeadZoneError,
        ("saturation", "'wide'"),
    ),
    (
        "saturation pair wrong length",
        lambda c: AnalyticController(c.robot, c.path, c.region, saturation=([-1.0] * 3, [1.0] * 3)),
        DeadZoneError,
        ("saturation", "6"),
    ),
    (
        "saturation v_lo >= 0",
        lambda c: AnalyticController(
            c.robot, c.path, c.region, saturation=([-1.0] * 3 + [0.2] * 3, [1.0] * 6)
        ),
        DeadZoneError,
        ("'rx'", "v_lo=0.2"),
    ),
    (
        "saturation too wide for eq. 12",
        # (v_hi - v_lo) / Kp = 2 / 10 = 0.2 > hi - lo = 0.2 - 1e-3 on rx.
        lambda c: AnalyticController(
            c.robot,
            c.path,
            Region(*_bounds(3, -0.0995, 0.0995)),
            saturation=([-1.0] * 6, [1.0] * 6),
        ),
        DeadZoneError,
        ("'rx'", "narrower", "eq. 12"),
    ),
    (
        "one-sided lo = 0 with a fraction",
        lambda c: AnalyticController(c.robot, c.path, Region(*_bounds(3, 0.0, 0.1))),
        DeadZoneError,
        ("'rx'", "v_lo=0.0"),
    ),
    (
        "robot not a Robot",
        lambda c: AnalyticController("panda", c.path, c.region),
        InvalidParameterError,
        ("robot",),
    ),
    (
        "path not a NominalPath",
        lambda c: AnalyticController(c.robot, None, c.region),
        InvalidParameterError,
        ("path",),
    ),
    (
        "region not a Region",
        lambda c: AnalyticController(c.robot, c.path, (OK_LO, OK_HI)),
        InvalidParameterError,
        ("region",),
    ),
    (
        "region None",
        lambda c: AnalyticController(c.robot, c.path, None),
        InvalidParameterError,
        ("region", "Region", "None"),
    ),
    (
        "region with every axis free",
        lambda c: AnalyticController(c.robot, c.path, Region([-INF] * 6, [INF] * 6)),
        InvalidRegionError,
        ("every axis free",),
    ),
    (
        "classic kp < 0",
        lambda c: classic_controller(c.robot, c.path, c.region, kp=-5.0),
        InvalidParameterError,
        ("kp", "-5.0"),
    ),
]

# --------------------------------------------------------------------- law: step()
STEP_CASES = [
    ("dt = 0", lambda c: c.law.step(c.robot.home, 0.0, 0.0), InvalidParameterError, ("dt", "0.0")),
    ("dt < 0", lambda c: c.law.step(c.robot.home, 0.0, -0.01), InvalidParameterError, ("dt",)),
    ("dt NaN", lambda c: c.law.step(c.robot.home, 0.0, NAN), InvalidParameterError, ("dt", "nan")),
    ("dt inf", lambda c: c.law.step(c.robot.home, 0.0, INF), InvalidParameterError, ("dt", "inf")),
    ("dt str", lambda c: c.law.step(c.robot.home, 0.0, "1ms"), InvalidParameterError, ("dt",)),
    (
        "Kp dt > 1",
        lambda c: c.law.step(c.robot.home, 0.0, 0.2),
        InvalidParameterError,
        ("kp * dt", "kp=10.0", "dt=0.2"),
    ),
    (
        "t outside the path",
        lambda c: c.law.step(c.robot.home, 2.0, 0.01),
        InvalidPathError,
        ("t=2.0", "[0, 1.0]"),
    ),
    ("t NaN", lambda c: c.law.step(c.robot.home, NAN, 0.01), InvalidParameterError, ("t", "nan")),
    (
        "t numeric string (was a raw TypeError)",
        lambda c: c.law.step(c.robot.home, "0.5", 0.01),
        InvalidParameterError,
        ("t", "text", "'0.5'"),
    ),
    (
        "t a list",
        lambda c: c.law.step(c.robot.home, [0.5], 0.01),
        InvalidParameterError,
        ("t", "shape ()"),
    ),
    (
        "dt numeric string (was a raw TypeError)",
        lambda c: c.law.step(c.robot.home, 0.0, "0.01"),
        InvalidParameterError,
        ("dt", "text", "'0.01'"),
    ),
    (
        "q wrong size",
        lambda c: c.law.step(np.zeros(6), 0.0, 0.01),
        InvalidConfigurationError,
        ("q", "(7,)", "(6,)"),
    ),
    (
        "q 2-D",
        lambda c: c.law.step(np.zeros((7, 1)), 0.0, 0.01),
        InvalidConfigurationError,
        ("q", "(7, 1)"),
    ),
    (
        "q NaN",
        lambda c: c.law.step(np.r_[c.robot.home[:3], NAN, c.robot.home[4:]], 0.0, 0.01),
        InvalidConfigurationError,
        ("q", "indices [3]", "nan"),
    ),
    (
        "q inf in a list",
        lambda c: c.law.step([0, 0, 0, -1, 0, INF, 0], 0.0, 0.01),
        InvalidConfigurationError,
        ("q", "indices [5]", "inf"),
    ),
    (
        "q not numeric",
        lambda c: c.law.step(["a"] * 7, 0.0, 0.01),
        InvalidConfigurationError,
        ("q", "numeric"),
    ),
]

# ---------------------------------------------------------------------- simulate()
SIMULATE_CASES = [
    (
        "duration longer than the path",
        lambda c: simulate(c.law, c.robot.home, 0.01, duration=2.0),
        InvalidParameterError,
        ("duration=2.0", "1.0 s"),
    ),
    (
        "duration shorter than a step",
        lambda c: simulate(c.law, c.robot.home, 0.01, duration=0.001),
        InvalidParameterError,
        ("duration=0.001", "dt=0.01"),
    ),
    (
        "simulate duration < 0",
        lambda c: simulate(c.law, c.robot.home, 0.01, duration=-1.0),
        InvalidParameterError,
        ("duration", "-1.0"),
    ),
    (
        "simulate dt = 0",
        lambda c: simulate(c.law, c.robot.home, 0.0),
        InvalidParameterError,
        ("dt", "0.0"),
    ),
    (
        "simulate dt NaN",
        lambda c: simulate(c.law, c.robot.home, NAN),
        InvalidParameterError,
        ("dt", "nan"),
    ),
    (
        "simulate Kp dt > 1",
        lambda c: simulate(c.law, c.robot.home, 0.25),
        InvalidParameterError,
        ("kp * dt", "dt=0.25"),
    ),
    (
        "simulate(None) (was an AttributeError)",
        lambda c: simulate(None, c.robot.home, 0.01),
        InvalidParameterError,
        ("controller", "NoneType"),
    ),
    (
        "simulate dt string (was accepted)",
        lambda c: simulate(c.law, c.robot.home, "0.01"),
        InvalidParameterError,
        ("dt", "text"),
    ),
    (
        "q0 wrong size",
        lambda c: simulate(c.law, c.robot.home[:3], 0.01),
        InvalidConfigurationError,
        ("q0", "(7,)", "(3,)"),
    ),
    (
        "q0 NaN",
        lambda c: simulate(c.law, np.full(7, NAN), 0.01),
        InvalidConfigurationError,
        ("q0", "nan"),
    ),
]


# ------------------------------------------ math helpers, metrics and the QP's rows
def _region_limit(c):
    import mink

    from bfr_qp.qp import RegionLimit

    limit = RegionLimit(Frame(c.robot.model, "tool"), c.path, c.region)
    configuration = mink.Configuration(c.robot.model)
    configuration.update(c.robot.home)
    limit.set_time(0.0)
    return limit, configuration


def _metrics_with(model_name: str):
    def call(c):
        from bfr_qp.metrics import compute_metrics

        traj = simulate(c.law, c.robot.home, 0.01, duration=0.05)
        return compute_metrics(traj, load_robot(model_name).model)

    return call


def _qp(**kwargs):
    def call(c):
        from bfr_qp.qp import QPController

        return QPController(c.robot, c.path, c.region, **kwargs)

    return call


def _qp_none_region(c):
    from bfr_qp.qp import QPController

    return QPController(c.robot, c.path, None)


MISC_CASES = [
    (
        "so3.log of a non-rotation (was silently 0)",
        lambda c: bfr_qp.so3.log(2.0 * np.eye(3)),
        InvalidParameterError,
        ("R", "rotation matrix"),
    ),
    (
        "dead_zone(NaN) (was silently 0)",
        lambda c: bfr_qp.dead_zone.dead_zone(np.array([NAN]), np.array([-1.0]), np.array([1.0])),
        InvalidParameterError,
        ("dead_zone", "NaN"),
    ),
    (
        "compute_metrics with another 7-joint robot's model (was accepted)",
        _metrics_with("iiwa14"),
        InvalidParameterError,
        ("model", "joint limits differ"),
    ),
    (
        "compute_metrics with a 3-joint model",
        _metrics_with("planar3"),
        InvalidParameterError,
        ("model", "nq=3", "7"),
    ),
    (
        "RegionLimit dt = 0 (was accepted, inf rows)",
        lambda c: (lambda lc: lc[0].compute_qp_inequalities(lc[1], 0.0))(_region_limit(c)),
        InvalidParameterError,
        ("dt", "0.0"),
    ),
    (
        "RegionLimit dt < 0",
        lambda c: (lambda lc: lc[0].compute_qp_inequalities(lc[1], -0.01))(_region_limit(c)),
        InvalidParameterError,
        ("dt", "-0.01"),
    ),
    (
        "RegionLimit NaN prediction error (was NaN rows: no bound held)",
        lambda c: _region_limit(c)[0].set_prediction_error(np.full(6, NAN)),
        InvalidParameterError,
        ("prediction error", "nan"),
    ),
    (
        "QP unknown solver_options key, daqp (was InfeasibleError every step)",
        _qp(solver_options={"max_iter": 10}),
        InvalidParameterError,
        ("solver_options", "'max_iter'", "'daqp'", "iter_limit"),
    ),
    (
        "QP unknown solver_options key, osqp",
        _qp(solver="osqp", solver_options={"iter_limit": 10}),
        InvalidParameterError,
        ("solver_options", "'iter_limit'", "osqp", "max_iter"),
    ),
    (
        "QP solver_options refused by a solver without a known list",
        _qp(solver="quadprog", solver_options={"tolerance": 1e-9}),
        InvalidParameterError,
        ("solver_options", "'tolerance'", "quadprog", "refused"),
    ),
    (
        "QP region None",
        _qp_none_region,
        InvalidParameterError,
        ("region",),
    ),
]

ALL_CASES = {
    "robot": ROBOT_CASES,
    "region": REGION_CASES,
    "path": PATH_CASES,
    "law": LAW_CASES,
    "step": STEP_CASES,
    "simulate": SIMULATE_CASES,
    "misc": MISC_CASES,
}


def _params(table):
    return [pytest.param(call, exc, parts, id=name) for name, call, exc, parts in table]


@pytest.mark.parametrize(("call", "exc", "parts"), _params(ROBOT_CASES))
def test_robot_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


@pytest.mark.parametrize(("call", "exc", "parts"), _params(REGION_CASES))
def test_region_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


@pytest.mark.parametrize(("call", "exc", "parts"), _params(PATH_CASES))
def test_path_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


@pytest.mark.parametrize(("call", "exc", "parts"), _params(LAW_CASES))
def test_law_construction_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


@pytest.mark.parametrize(("call", "exc", "parts"), _params(STEP_CASES))
def test_law_step_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


@pytest.mark.parametrize(("call", "exc", "parts"), _params(SIMULATE_CASES))
def test_simulate_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


@pytest.mark.parametrize(("call", "exc", "parts"), _params(MISC_CASES))
def test_misc_input(ctx, call, exc, parts) -> None:
    _check(call, ctx, exc, parts)


def test_osqp_steps_print_no_warnings(ctx) -> None:
    """OSQP through qpsolvers: no SparseConversionWarning or raise_error warning per step."""
    import warnings

    from bfr_qp.qp import QPController

    ctrl = QPController(ctx.robot, ctx.path, ctx.region, solver="osqp")
    q = ctx.robot.home
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k in range(3):
            step = ctrl.step(q, 0.01 * k, 0.01)
            q = q + step.qdot * 0.01
    assert [str(w.message) for w in caught] == []
    assert np.all(np.isfinite(q))


def test_errors_are_also_builtin_errors() -> None:
    """Generic handlers keep working: every error is also a ValueError or a KeyError."""
    with pytest.raises(ValueError):
        Region(*_bounds(3, 0.1, 0.2))
    with pytest.raises(KeyError):
        load_robot("ur5")


# --------------------------------------------- configurations beyond the joint limits
def _beyond_limits(robot) -> np.ndarray:
    """Home with joint 4 of the Panda 0.3 rad above its upper limit."""
    q = robot.home.copy()
    q[3] = robot.upper[3] + 0.3
    return q


def test_law_accepts_configuration_beyond_limits_and_harness_reports_it(ctx) -> None:
    """Documented: the law takes ``q`` beyond the limits (it never checks them).

    It returns a finite joint velocity within the velocity limits; the violation is for
    the harness to report, which :func:`bfr_qp.metrics.compute_metrics` does.
    """
    robot = ctx.robot
    q = _beyond_limits(robot)
    assert not robot.is_within_limits(q)
    law = AnalyticController(robot, ctx.path, ctx.region)
    step = law.step(q, 0.0, 0.01)
    assert np.all(np.isfinite(step.qdot))
    assert np.all(np.abs(step.qdot) <= robot.velocity_limits + 1e-9)
    assert step.info["joints_beyond_limits"] == ("joint4",)
    assert law.step(robot.home, 0.0, 0.01).info["joints_beyond_limits"] == ()
    from bfr_qp import metrics
    from bfr_qp.exceptions import BfrWarning

    with pytest.warns(BfrWarning, match="joint4 by 0.5"):
        traj = simulate(law, q, 0.01, duration=0.1)
    assert list(traj.beyond_limits) == ["joint4"]
    assert traj.beyond_limits["joint4"] == pytest.approx(
        np.max(traj.q[:, 3] - robot.upper[3]), abs=1e-15
    )
    assert [i["joints_beyond_limits"] for i in traj.info] == [("joint4",)] * len(traj.t)
    report = metrics.compute_metrics(traj, robot.model)
    assert report["joints"]["steps_beyond_limit"] >= 1
    # Nothing in the law stops a joint at its limit (docs/conventions.md, section 3): here the
    # tracking task even drives joint 4 further out (0.3 -> about 0.52 rad).
    assert report["joints"]["max_violation"] >= 0.3 - 1e-9
    assert report["joints"]["min_margin"] < 0.0


# ------------------------------------------------------------------------ the QP
def _qp_module():
    from bfr_qp import qp

    return qp


QP_CASES = [
    ("unknown solver", {"solver": "gurobi_x"}, UnknownNameError, ("gurobi_x", "daqp")),
    ("kp <= 0", {"kp": 0.0}, InvalidParameterError, ("kp",)),
    ("kn < 0", {"kn": -1.0}, InvalidParameterError, ("kn", "-1.0")),
]


@pytest.mark.parametrize(
    ("kwargs", "exc", "parts"),
    [pytest.param(k, e, p, id=n) for n, k, e, p in QP_CASES],
)
def test_qp_construction_input(ctx, kwargs, exc, parts) -> None:
    qp = _qp_module()
    _check(lambda c: qp.QPController(c.robot, c.path, c.region, **kwargs), ctx, exc, parts)


@pytest.mark.parametrize("value", [-1.0, NAN])
def test_qp_tracking_weight_negative(ctx, value) -> None:
    qp = _qp_module()
    _check(
        lambda c: qp.QPController(c.robot, c.path, c.region, tracking_weight=value),
        ctx,
        InvalidParameterError,
        ("tracking_weight",),
    )


@pytest.mark.parametrize("gain", [0.0, -0.5, 1.5, NAN])
def test_qp_limit_gain_outside_unit_interval(ctx, gain) -> None:
    qp = _qp_module()
    frame = Frame(ctx.robot.model, "tool")
    _check(
        lambda c: qp.RegionLimit(frame, c.path, c.region, gain=gain),
        ctx,
        InvalidParameterError,
        ("gain", repr(gain)),
    )


@pytest.mark.parametrize(
    ("dt", "parts"), [(0.0, ("dt", "0.0")), (NAN, ("dt", "nan")), (-0.001, ("dt",))]
)
def test_qp_step_bad_dt(ctx, dt, parts) -> None:
    qp = _qp_module()
    ctrl = qp.QPController(ctx.robot, ctx.path, ctx.region)
    _check(lambda c: ctrl.step(c.robot.home, 0.0, dt), ctx, InvalidParameterError, parts)


@pytest.mark.parametrize(
    ("q", "parts"),
    [(np.zeros(6), ("q", "(7,)", "(6,)")), (np.full(7, NAN), ("q", "nan"))],
    ids=["wrong size", "NaN"],
)
def test_qp_step_bad_configuration(ctx, q, parts) -> None:
    qp = _qp_module()
    ctrl = qp.QPController(ctx.robot, ctx.path, ctx.region)
    _check(lambda c: ctrl.step(q, 0.0, 0.01), ctx, InvalidConfigurationError, parts)


def test_qp_step_outside_path(ctx) -> None:
    qp = _qp_module()
    ctrl = qp.QPController(ctx.robot, ctx.path, ctx.region)
    _check(lambda c: ctrl.step(c.robot.home, 3.0, 0.01), ctx, InvalidPathError, ("t=3.0",))


def test_qp_recovers_from_configuration_beyond_limits(ctx) -> None:
    """Documented: the QP accepts ``q`` beyond a limit and drives the joint back."""
    qp = _qp_module()
    robot = ctx.robot
    q = _beyond_limits(robot)
    ctrl = qp.QPController(robot, ctx.path, ctx.region)
    dt = 0.01
    excess = [q[3] - robot.upper[3]]
    for k in range(100):
        step = ctrl.step(q, min(k * dt, 1.0), dt)
        beyond = q[3] > robot.upper[3]
        assert step.info["joints_beyond_limits"] == (("joint4",) if beyond else ())
        assert np.all(np.isfinite(step.qdot))
        assert np.all(np.abs(step.qdot) <= robot.velocity_limits + 1e-9), step.info["status"]
        q = q + step.qdot * dt
        excess.append(q[3] - robot.upper[3])
    assert excess[-1] < excess[0]
    assert excess[-1] <= 1e-6, f"joint 4 still {excess[-1]:.3g} rad beyond its limit"


# ------------------------------------------------------------------------- harness
def _harness():
    return (
        importlib.import_module("bfr_qp.harness.scenarios"),
        importlib.import_module("bfr_qp.harness.methods"),
        importlib.import_module("bfr_qp.harness.cli"),
    )


def test_harness_unknown_scenario() -> None:
    scenarios, _, _ = _harness()
    with pytest.raises(UnknownNameError) as info:
        scenarios.load_scenario("no-such-scenario")
    message = str(info.value)
    assert "'no-such-scenario'" in message
    for name in scenarios.available_scenarios():
        assert name in message


def test_harness_unknown_method() -> None:
    _, methods, _ = _harness()
    with pytest.raises(UnknownNameError) as info:
        methods.get_method("no-such-method")
    message = str(info.value)
    assert "'no-such-method'" in message
    for name in methods.available_methods():
        assert name in message


@pytest.mark.parametrize(
    ("argv", "parts"),
    [
        (["--scenarios", "no-such-scenario"], ("no-such-scenario",)),
        (["--methods", "no-such-method"], ("no-such-method",)),
        (["--jobs", "0"], ("--jobs",)),
        (["--duration", "-1"], ("--duration",)),
        (["--solver", "no-such-solver"], ("no-such-solver", "daqp")),
    ],
    ids=["scenario", "method", "jobs", "duration", "solver"],
)
def test_harness_cli_rejects_bad_arguments(argv, parts, tmp_path, capsys) -> None:
    """Bad names and values exit with status 2 before running, naming the argument."""
    scenarios, _, cli = _harness()
    base = ["--scenarios", scenarios.available_scenarios()[0]] if "--scenarios" not in argv else []
    args = base + argv + ["--duration", "0.05"] * ("--duration" not in argv)
    args += ["--no-plots", "--quiet", "--output", str(tmp_path / "report")]
    status = cli.main_compare(args)
    err = capsys.readouterr().err
    assert status == 2, f"exit status {status}; stderr: {err}"
    for part in parts:
        assert part in err
    assert not (tmp_path / "report").exists(), "a report was written for bad input"


def test_every_table_row_has_a_unique_id() -> None:
    names = [row[0] for table in ALL_CASES.values() for row in table]
    assert len(names) == len(set(names))
    assert mujoco.__version__  # the models compile with this MuJoCo
    assert bfr_qp.__version__


def test_within_box_kernel_compiled_equal_numpy_path_and_formula(ctx) -> None:
    """limits_info's test ``lower <= q <= upper`` (controller.within_box): compiled = numpy
    path = the formula, a NaN entry never within; limits_info names exactly the joints
    outside (none for a q on its limits)."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.controller import within_box

    robot = ctx.robot
    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    rng = np.random.default_rng(4)
    law = AnalyticController(robot, ctx.path, ctx.region)
    for k in range(60):
        q = rng.uniform(lower - 0.2, upper + 0.2)
        if k % 5 == 0:
            q = np.where(rng.random(q.size) < 0.5, lower, upper)  # on the limits: within
        if k % 7 == 0:
            q[rng.integers(q.size)] = np.nan
        expected = bool(np.all((lower <= q) & (q <= upper)))
        assert within_box(q, lower, upper) is expected
        assert numpy_path(within_box)(q, lower, upper) is expected
        outside = [robot.joint_names[j] for j in np.flatnonzero((q < lower) | (q > upper))]
        assert law.limits_info(q) == {"joints_beyond_limits": tuple(outside)}


def test_step_info_one_kernel_call_equals_region_info_and_limits_info(ctx) -> None:
    """step_info's one kernel call (controller.excess_and_limits_into): compiled = numpy
    path (1e-12) = excess_into and within_box bit for bit; step_info = region_info then
    limits_info (same keys in the same order, the same excess bit for bit), inside and
    outside A and the joint limits, with a NaN entry never within."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.controller import excess_and_limits_into, region_info, within_box
    from bfr_qp.coordinates import coordinate_values, excess_bounds, excess_into

    robot, region, law = ctx.robot, ctx.region, ctx.law
    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    bounds = region.bounds(0.0)
    lo, hi, width = excess_bounds(region, bounds)
    assert lo.size == 2  # rx, ry
    rng = np.random.default_rng(11)
    for k in range(60):
        q = rng.uniform(lower - 0.1, upper + 0.1) if k % 3 else rng.uniform(lower, upper)
        delta = rng.normal(0.0, 0.12, 6)
        if k % 7 == 0:
            (q if k % 2 else delta)[rng.integers(4)] = np.nan
        values = coordinate_values(region, delta)
        fast, slow, parts = np.empty(2), np.empty(2), np.empty(2)
        found = excess_and_limits_into(values, lo, hi, width, 1e-6, fast, q, lower, upper)
        assert found == numpy_path(excess_and_limits_into)(
            values, lo, hi, width, 1e-6, slow, q, lower, upper
        )
        np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-12)
        expected = (excess_into(values, lo, hi, width, 1e-6, parts), within_box(q, lower, upper))
        assert found == expected
        assert np.array_equal(fast, parts, equal_nan=True)
        info = law.step_info(q, delta, bounds, values)
        both = region_info(region, delta, bounds, values)
        both.update(law.limits_info(q))
        assert list(info) == list(both) == ["inside", "excess", "joints_beyond_limits"]
        assert info["inside"] is both["inside"]
        assert info["joints_beyond_limits"] == both["joints_beyond_limits"]
        assert np.array_equal(info["excess"], both["excess"], equal_nan=True)
        # without the values (or of another shape): the two calls' way, the same dict
        assert law.step_info(q, delta, bounds, None)["inside"] is both["inside"]


def test_close_to_kernel_compiled_equal_numpy_path_and_formula() -> None:
    """prediction_error's test that q follows from the last step (controller.close_to):
    compiled = numpy path = ``all(|a - b| <= tol)``, a NaN difference never within."""
    from bfr_qp.compiled import numpy_path
    from bfr_qp.controller import close_to

    rng = np.random.default_rng(8)
    for k in range(80):
        a = rng.normal(size=7)
        b = a + rng.normal(size=7) * (1e-13, 1e-12, 1e-11)[k % 3]
        if k % 9 == 0:
            b[rng.integers(7)] = np.nan
        for tol in (0.0, 1e-12, 1e-11):
            expected = bool(np.all(np.abs(a - b) <= tol))
            assert close_to(a, b, tol) is expected
            assert numpy_path(close_to)(a, b, tol) is expected
