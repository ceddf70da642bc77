"""Scenarios as data (docs/conventions.md, section 7): TOML files under ``comparisons/scenarios/``.

A scenario names the robot and frame, the nominal path (a primitive of
:mod:`bfr_qp.paths` with its parameters), region A, duration, step, gains, the start
configuration and a ``note`` saying which joint the classic law drives near its limit
and how near. The whole file is validated at load against the schema of
:mod:`bfr_qp.harness.scenario_schema` (every key, type, range and length; unknown keys
are errors; docs/scenarios.md lists them); an error is one line naming the file, the
key and what was expected. An example::

    title = "Spray painting a panel"      # one line
    task = "spray painting"              # the real task the tolerances come from
    robot = "panda"                      # bfr_qp.load_robot name
    frame = "tool"                       # site (or body, with frame_type = "body")
    duration = 8.0                       # s
    dt = 0.004                           # s, Kp dt <= 1
    start = [0.0, -0.3, ...]             # start configuration, or "home"
    note = "classic drives joint 4 to mu = 0.03"
    classic_joint = 3                    # optional: qpos index named in the note
    classic_min_margin = 0.03            # optional: the figure measured for the note

    [gains]                              # kp, kn required; saturation optional
    kp = 10.0
    kn = 20.0

    [path]
    origin = "start"                     # "start": coordinates relative to the tool
                                         # position at the start configuration; "world"
    [path.position]                      # line | circle | waypoints | fixed_point
    type = "line"
    start = [0.0, 0.0, 0.0]
    end = [0.0, 0.4, 0.0]
    [path.orientation]                   # fixed | rotation_about_axis
    type = "fixed"
    rotation = "start"                   # "start", or rotvec = [...], or matrix = [[...]]
    [path.timing]                        # linear | minimum_jerk
    type = "minimum_jerk"

    [region]                             # every axis named once (Region.from_axes)
    tracked = ["x", "y", "z"]
    free = ["rz"]
    # rotation = "swing_twist"           # optional chart (default "rotation_vector")
    # tilt_cone = 0.2                    # optional, swing_twist only: rx, ry not named
    [region.bounded]
    rx = [-0.2, 0.2]
    ry = [-0.2, 0.2]
    [region.bounded.z]                   # bounds that vary along the path: at knots
    s = [0.0, 0.4, 0.5, 1.0]             # of the path parameter (strictly increasing
    lo = [-0.004, -0.004, -0.0015, -0.0015]  # in [0, 1]), interpolated "linear" or
    hi = [0.004, 0.004, 0.0015, 0.0015]  # "smooth" (bfr_qp.knot_bounds.KnotBounds)
    interpolation = "smooth"             # optional, default "linear"

    physics_dt = 0.001                   # optional: controller period of the physics
                                         # runs (bfr-qp compare --physics), default dt
    [robot_limits]                       # optional: limits the robot model lacks,
    acceleration_limits = [...]          # applied with dataclasses.replace; each one an
    jerk_limits = [...]                  # assumption, documented in the file
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from bfr_qp import paths as bpaths
from bfr_qp import so3
from bfr_qp.deviation import Frame
from bfr_qp.exceptions import BfrError, InvalidParameterError, UnknownNameError
from bfr_qp.knot_bounds import KnotBounds
from bfr_qp.obstacles import Obstacle, robot_with_obstacles
from bfr_qp.physics import substeps
from bfr_qp.region import Region, RegionBounds
from bfr_qp.robots import Robot, load_robot

from .scenario_schema import MAX_STEPS, first_error, scenario_schema, validate_table
from .secondary import SecondarySetup

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

__all__ = [
    "SCENARIO_DIR",
    "Scenario",
    "ScenarioError",
    "available_scenarios",
    "load_scenario",
    "load_scenarios",
]

#: Folder of the shipped scenario files (``comparisons/scenarios`` of the repository,
#: installed with the package as ``bfr_qp/harness/scenario_files``).
SCENARIO_DIR = Path(__file__).resolve().parent / "scenario_files"


class ScenarioError(InvalidParameterError):
    """A scenario file is missing a key, has an unknown key or an invalid value.

    The message is one line: ``scenario file '<path>': <dotted key>: <what was
    expected>, got <value>`` (``scenario '<name>'`` for a scenario built in memory).
    """


@dataclass
class Scenario:
    """A loaded, validated scenario.

    Attributes:
        name: File stem.
        title: One-line title.
        task: The real task the tolerances come from.
        robot_name: ``bfr_qp.load_robot`` name.
        frame: Controlled frame name.
        frame_type: ``"site"`` or ``"body"``.
        duration: Run length, s (also the path's duration).
        dt: Step, s.
        start: Start configuration, shape (nq,).
        gains: ``kp``, ``kn`` and optional ``saturation``, ``damping``; with a
            ``[secondary]`` table also ``"secondary"``, its
            :class:`~bfr_qp.harness.secondary.SecondarySetup` (the methods read it).
        note: Which joint the classic law drives near its limit, and how near.
        classic_joint: qpos index named in the note, if given.
        classic_min_margin: Classic law's minimum margin quoted in the note, if given.
        physics_dt: Controller period of the physics runs, s (default ``dt``).
        robot_limits: Assumed ``acceleration_limits`` / ``jerk_limits`` of the
            ``[robot_limits]`` table, applied to the robot with ``dataclasses.replace``.
        data: The raw TOML table.
        source: File the scenario was read from.
        obstacles: The ``[[obstacles]]``, added to the robot's model.
        secondary: The ``[secondary]`` setup (``None``: the joint-limit potential).

    """

    name: str
    title: str
    task: str
    robot_name: str
    frame: str
    frame_type: str
    duration: float
    dt: float
    start: np.ndarray
    gains: dict[str, Any]
    note: str
    classic_joint: int | None
    classic_min_margin: float | None
    data: dict[str, Any] = field(repr=False)
    source: Path | None = None
    physics_dt: float | None = None
    robot_limits: dict[str, np.ndarray] = field(default_factory=dict)
    obstacles: tuple[Obstacle, ...] = ()
    secondary: SecondarySetup | None = None

    def __post_init__(self) -> None:
        if self.physics_dt is None:
            self.physics_dt = self.dt

    def robot(self) -> Robot:
        """A fresh robot model driving the scenario's frame, with the assumed limits."""
        robot = self._base_robot()
        if self.robot_limits:
            robot = dataclasses.replace(robot, **self.robot_limits)  # type: ignore[arg-type]
        return robot

    def _base_robot(self) -> Robot:
        if self.obstacles:
            bodies = () if self.secondary is None else self.secondary.robot_bodies
            base = robot_with_obstacles(self.robot_name, self.obstacles, bodies)
        else:
            base = load_robot(self.robot_name)
        if base.frame_name == self.frame and base.frame_type == self.frame_type:
            return base
        return Robot.from_model(
            base.model,
            frame_name=self.frame,
            frame_type=self.frame_type,
            home=base.home,
            velocity_limits=base.velocity_limits,
            name=base.name,
        )

    def build(self) -> tuple[Robot, bpaths.NominalPath, Region]:
        """Robot, nominal path (lasting ``duration``) and region A of the scenario."""
        robot = self.robot()
        region = build_region(self.data["region"], _where(self.name, self.source))
        return robot, build_path(self.data["path"], robot, self), region

    def describe(self) -> dict[str, Any]:
        """JSON-friendly summary of the scenario for the report."""
        return {
            "name": self.name,
            "title": self.title,
            "task": self.task,
            "robot": self.robot_name,
            "frame": self.frame,
            "duration": self.duration,
            "dt": self.dt,
            "gains": {k: v for k, v in self.gains.items() if k != "secondary"},
            "note": self.note,
            "classic_joint": self.classic_joint,
            "classic_min_margin": self.classic_min_margin,
            "physics_dt": self.physics_dt,
            "robot_limits": {k: v.tolist() for k, v in self.robot_limits.items()},
            "start": self.start.tolist(),
            "path": self.data["path"],
            "region": self.data["region"],
            **{k: self.data[k] for k in ("obstacles", "secondary") if k in self.data},
        }


def _where(name: str, source: Path | None) -> str:
    return f"scenario file {str(source)!r}" if source is not None else f"scenario {name!r}"


def _fail(where: str, key: str, message: str) -> ScenarioError:
    """The one-line error ``<where>: <key>: <message>``."""
    return ScenarioError(f"{where}: {key}: {message}".replace("\n", " "))


def _check(line: str | None, where: str) -> None:
    if line is not None:
        raise ScenarioError(f"{where}: {line}")


def _length(value: Any, size: int, where: str, key: str, what: str) -> np.ndarray:
    """A validated list of numbers as an array of ``size`` entries (``what``: why ``size``)."""
    arr = np.array(value, dtype=float)
    if arr.shape != (size,):
        raise _fail(where, key, f"expected {size} numbers ({what}), got {len(value)}")
    return arr


def start_pose(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World ``(R, p)`` of the robot's frame at configuration ``q``."""
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(robot.model, data)
    return Frame(robot.model, robot.frame_name, robot.frame_type).pose(data)


def _rotation(table: dict[str, Any], R_start: np.ndarray, where: str) -> np.ndarray:
    given = [k for k in ("rotation", "rotvec", "matrix") if k in table]
    if len(given) != 1:
        raise _fail(
            where,
            "path.orientation",
            f"expected exactly one of rotation = 'start', rotvec or matrix, got {given}",
        )
    if "rotation" in table:
        return R_start
    if "rotvec" in table:
        return so3.exp(np.array(table["rotvec"], dtype=float))
    return np.array(table["matrix"], dtype=float)


def build_path(table: dict[str, Any], robot: Robot, scenario: Scenario) -> bpaths.NominalPath:
    """Nominal path of a scenario's ``[path]`` table (docs/conventions.md, section 7).

    Raises:
        ScenarioError: A key of the table is invalid (the message names it).

    """
    where = _where(scenario.name, scenario.source)
    _check(validate_table(table, "path"), where)
    R0, p0 = start_pose(robot, scenario.start)
    offset = p0 if table.get("origin", "start") == "start" else np.zeros(3)
    parts = (
        ("position", lambda t: _position_curve(t, offset)),
        ("orientation", lambda t: _orientation_curve(t, R0, where)),
        ("timing", lambda t: _timing(t, scenario.duration)),
    )
    built: list[Any] = []
    for key, make in parts:
        try:
            built.append(make(dict(table[key])))
        except ScenarioError:
            raise
        except (BfrError, TypeError, ValueError) as exc:
            raise _fail(where, f"path.{key}", str(exc)) from exc
    return bpaths.NominalPath(*built)


def _position_curve(pos: dict[str, Any], offset: np.ndarray) -> bpaths.PositionCurve:
    """The ``[path.position]`` curve (validated), shifted by ``offset`` (the path's origin)."""
    kind = pos.pop("type")
    if kind == "line":
        return bpaths.Line(offset + np.array(pos["start"]), offset + np.array(pos["end"]))
    if kind == "circle":
        return bpaths.Circle(
            offset + np.array(pos["center"], dtype=float),
            float(pos["radius"]),
            normal=pos.get("normal", (0.0, 0.0, 1.0)),
            start_direction=pos.get("start_direction", (1.0, 0.0, 0.0)),
            turns=float(pos.get("turns", 1.0)),
        )
    if kind == "waypoints":
        return bpaths.Waypoints(offset + np.array(pos["points"], dtype=float))
    return bpaths.FixedPoint(offset + np.array(pos.get("point", [0, 0, 0]), dtype=float))


def _orientation_curve(ori: dict[str, Any], R0: np.ndarray, where: str) -> bpaths.OrientationCurve:
    """The ``[path.orientation]`` curve (validated; ``R0``: the start orientation)."""
    kind = ori.pop("type")
    if kind == "fixed":
        return bpaths.FixedOrientation(_rotation(ori, R0, where))
    rot: dict[str, Any] = {k: ori[k] for k in ("rotation", "rotvec", "matrix") if k in ori}
    return bpaths.RotationAboutAxis(
        _rotation(rot, R0, where),
        np.array(ori["axis"], dtype=float),
        float(ori["angle"]),
        frame=ori.get("frame", "local"),
    )


def _timing(tim: dict[str, Any], duration: float) -> bpaths.TimeScaling:
    """The ``[path.timing]`` scaling over the scenario's duration."""
    if tim["type"] == "linear":
        return bpaths.LinearTiming(duration)
    return bpaths.MinimumJerkTiming(duration)


def build_region(table: dict[str, Any], where: str = "scenario") -> Region:
    """Region A of a scenario's ``[region]`` table (:meth:`Region.from_axes`).

    A bounded axis given as a table ``{s, lo, hi, interpolation}`` has bounds that vary
    along the path (:class:`~bfr_qp.knot_bounds.KnotBounds`); the region is then
    time-varying, with the knots' exact rates. Optional keys: ``rotation``
    (``"rotation_vector"``, the default, or ``"swing_twist"``, docs/conventions.md,
    section 9) and ``tilt_cone`` (rad, with ``rotation = "swing_twist"``; ``rx`` and
    ``ry`` are then not named).

    Args:
        table: The ``[region]`` table.
        where: Start of the error messages (the file).

    Raises:
        ScenarioError: A key the schema refuses, or a value :meth:`Region.from_axes`
            refuses.

    """
    _check(validate_table(table, "region"), where)
    rotation = table.get("rotation", "rotation_vector")
    bounded: dict[str | int, tuple[float, float]] = {}
    knots: dict[str, tuple] = {}
    interpolation: dict[str, str] = {}
    for axis, value in table.get("bounded", {}).items():
        if isinstance(value, dict):
            interpolation[axis] = value.get("interpolation", "linear")
            knots[axis] = (value["s"], value["lo"], value["hi"])
            bounded[axis] = (-1.0, 1.0)  # a bounded axis; its knots are checked below
        else:
            bounded[axis] = (float(value[0]), float(value[1]))
    try:
        region = Region.from_axes(
            tracked=table.get("tracked", []),
            bounded=bounded,
            free=table.get("free", []),
            rotation=rotation,
            tilt_cone=table.get("tilt_cone"),
        )
    except BfrError as exc:
        raise _fail(where, "region", str(exc)) from exc
    if not knots:
        return region
    return _knot_region(region, knots, interpolation, where)


def _knot_region(
    region: Region, knots: dict[str, tuple], interpolation: dict[str, str], where: str
) -> Region:
    """The time-varying region of bounds given at knots of the path parameter."""
    b = region.bounds()
    if region.tilt_cone is not None:  # the cone bounds rx, ry itself: free in the knots' box
        b = RegionBounds(b.lo.copy(), b.hi.copy())
        b.lo[3:5], b.hi[3:5] = -np.inf, np.inf
    for axis in knots:
        try:
            KnotBounds(b.lo, b.hi, {axis: knots[axis]}, interpolation[axis])
        except BfrError as exc:
            raise _fail(where, f"region.bounded.{axis}", str(exc)) from exc
    kinds = set(interpolation.values())
    if len(kinds) > 1:
        raise _fail(
            where,
            "region.bounded",
            f"every axis with knots needs the same interpolation, got {interpolation}",
        )
    return KnotBounds(b.lo, b.hi, knots, kinds.pop()).region(region.rotation, region.tilt_cone)


def _check_steps(duration: float, step: float, where: str, key: str) -> None:
    """Refuse a run of more than :data:`MAX_STEPS` steps (each one is recorded)."""
    steps = duration / step
    if steps > MAX_STEPS:
        raise _fail(
            where,
            "duration",
            f"{duration:g} s at {key} = {step:g} s is {steps:.3g} steps; at most "
            f"{MAX_STEPS} steps per run (shorten duration or lengthen {key})",
        )


def _timing_entries(data: dict[str, Any], where: str) -> tuple[float, float, float | None]:
    """``duration``, ``dt`` and ``physics_dt`` (validated types), checked together."""
    duration, dt = float(data["duration"]), float(data["dt"])
    if not dt < duration:
        raise _fail(where, "dt", f"expected dt < duration = {duration:g} s, got {dt:g}")
    _check_steps(duration, dt, where, "dt")
    kp = float(np.max(data["gains"]["kp"]))
    if kp * dt > 1.0 + 1e-12:
        raise _fail(where, "gains.kp", f"kp * dt must be <= 1, got kp={kp:g}, dt={dt:g}")
    physics_dt = data.get("physics_dt")
    if physics_dt is None:
        return duration, dt, None
    physics_dt = float(physics_dt)
    if not physics_dt < duration:
        raise _fail(
            where,
            "physics_dt",
            f"expected physics_dt < duration = {duration:g} s, got {physics_dt:g}",
        )
    if kp * physics_dt > 1 + 1e-12:
        raise _fail(where, "physics_dt", f"kp * physics_dt must be <= 1, got {physics_dt:g}")
    _check_steps(duration, physics_dt, where, "physics_dt")
    try:
        substeps(physics_dt)
    except BfrError as exc:
        raise _fail(where, "physics_dt", str(exc)) from exc
    return duration, dt, physics_dt


def _robot_entries(
    data: dict[str, Any], where: str
) -> tuple[Robot, np.ndarray, dict[str, np.ndarray]]:
    """The robot, the start configuration and the ``[robot_limits]``, checked against it."""
    try:
        robot = load_robot(data["robot"])
    except BfrError as exc:
        raise _fail(where, "robot", str(exc)) from exc
    if data["start"] == "home":
        start = np.array(robot.home, dtype=float)
    else:
        start = _length(data["start"], robot.nq, where, "start", f"{data['robot']} nq")
    limits = {
        key: _length(value, robot.nv, where, f"robot_limits.{key}", f"{data['robot']} nv")
        for key, value in data.get("robot_limits", {}).items()
    }
    joint = data.get("classic_joint")
    if joint is not None and joint >= robot.nq:
        raise _fail(where, "classic_joint", f"expected a qpos index < {robot.nq}, got {joint}")
    return robot, start, limits


def _secondary_entries(
    data: dict[str, Any], where: str
) -> tuple[tuple[Obstacle, ...], SecondarySetup | None]:
    """The ``[[obstacles]]`` and the ``[secondary]`` setup, checked against each other."""
    obstacles = []
    for k, entry in enumerate(data.get("obstacles", [])):
        try:
            obstacles.append(
                Obstacle(
                    entry["name"],
                    entry["type"],
                    entry["position"],
                    entry["size"],
                    entry.get("rotvec", [0.0, 0.0, 0.0]),
                )
            )
        except BfrError as exc:
            raise _fail(where, f"obstacles[{k}]", str(exc)) from exc
    names = [ob.name for ob in obstacles]
    if len(set(names)) != len(names):
        raise _fail(where, "obstacles", f"obstacle names must be unique, got {names}")
    table = data.get("secondary")
    if table is None:
        return tuple(obstacles), None
    chosen = tuple(table.get("obstacles", names))
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        raise _fail(where, "secondary.obstacles", f"no [[obstacles]] named {unknown}")
    if chosen and not table.get("robot_bodies"):
        raise _fail(where, "secondary.robot_bodies", "expected the robot bodies to check")
    setup = SecondarySetup(
        joint_limits=float(table.get("joint_limits", 1.0)),
        clearance=float(table.get("clearance", 0.0)),
        manipulability=float(table.get("manipulability", 0.0)),
        influence=float(table.get("influence", 0.05)),
        robot_bodies=tuple(table.get("robot_bodies", ())),
        obstacles=chosen,
        minimum_distance=table.get("minimum_distance"),
    )
    return tuple(obstacles), setup


def parse_scenario(data: dict[str, Any], name: str, source: Path | None = None) -> Scenario:
    """Validate a scenario table and build the :class:`Scenario` (builds path and region).

    The table is checked against :func:`~bfr_qp.harness.scenario_schema.scenario_schema`
    first, then the entries that depend on each other or on the robot.

    Raises:
        ScenarioError: On any missing, unknown or invalid entry (one line naming the
            file, the key and what was expected).

    """
    where = _where(name, source)
    _check(first_error(data, scenario_schema()), where)
    duration, dt, physics_dt = _timing_entries(data, where)
    robot, start, robot_limits = _robot_entries(data, where)
    obstacles, secondary = _secondary_entries(data, where)
    gains = dict(data["gains"])
    if secondary is not None:
        gains["secondary"] = secondary
    scenario = Scenario(
        name=name,
        title=data["title"],
        task=data["task"],
        robot_name=data["robot"],
        frame=data["frame"],
        frame_type=data.get("frame_type", "site"),
        duration=duration,
        dt=dt,
        start=start,
        gains=gains,
        note=data["note"].strip(),
        classic_joint=data.get("classic_joint"),
        classic_min_margin=data.get("classic_min_margin"),
        data=data,
        source=source,
        physics_dt=physics_dt,
        robot_limits=robot_limits,
        obstacles=obstacles,
        secondary=secondary,
    )
    try:
        robot = scenario.robot()
    except BfrError as exc:
        raise _fail(where, "frame", str(exc)) from exc
    if not robot.is_within_limits(start):
        raise _fail(where, "start", "the start configuration is outside the joint limits")
    scenario.build()  # validates path and region
    return scenario


def available_scenarios(folder: Path | None = None) -> list[str]:
    """Names (file stems) of the scenario files in ``folder`` (default: shipped ones)."""
    folder = SCENARIO_DIR if folder is None else Path(folder)
    return sorted(p.stem for p in folder.glob("*.toml"))


def load_scenario(name_or_path: str | Path | Scenario, folder: Path | None = None) -> Scenario:
    """Load one scenario by name (file stem in ``folder``) or by path to a TOML file.

    A :class:`Scenario` is returned as it is (so the runner also takes scenarios built in
    memory, e.g. the parameter variants of ``bfr-qp sweep``).

    Raises:
        UnknownNameError: No such scenario (the message lists the valid names).
        ScenarioError: The file is invalid.

    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    path = Path(name_or_path)
    if path.suffix != ".toml" or not path.is_file():
        folder = SCENARIO_DIR if folder is None else Path(folder)
        path = folder / f"{name_or_path}.toml"
        if not path.is_file():
            valid = ", ".join(available_scenarios(folder))
            raise UnknownNameError(
                f"unknown scenario {str(name_or_path)!r}; valid scenarios: {valid}"
            )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario file {str(path)!r}: not valid TOML: {exc}") from exc
    except OSError as exc:
        raise ScenarioError(f"scenario file {str(path)!r}: cannot be read: {exc}") from exc
    return parse_scenario(data, path.stem, path)


def load_scenarios(names: list[str] | None = None, folder: Path | None = None) -> list[Scenario]:
    """Load the named scenarios (default: every shipped one), in the given order."""
    names = available_scenarios(folder) if not names else names
    return [load_scenario(n, folder) for n in names]
