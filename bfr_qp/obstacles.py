"""Obstacles as data: boxes, capsules and planes added to a robot's MuJoCo model.

An :class:`Obstacle` is a static geom in the world frame (position, size, orientation
as a rotation vector). :func:`robot_with_obstacles` compiles a shipped robot's MJCF with
the obstacles added to its world body, so MuJoCo's own distance queries
(``mj_geomDistance``, :mod:`bfr_qp.objectives.distance`) and mink's
``CollisionAvoidanceLimit`` see them. Obstacle geoms get ``contype = 2``,
``conaffinity = 0``; the geoms of the named robot bodies get the ``conaffinity`` bit 2,
so the robot-obstacle pairs pass the contype/conaffinity test mink applies (and collide
in a physics run), while robot-robot and obstacle-obstacle pairs still do not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources

import mujoco
import numpy as np

from ._validation import as_finite_array
from .exceptions import InvalidModelError, InvalidParameterError, UnknownNameError
from .robots import Robot, available_robots
from .so3 import exp

#: Obstacle kinds and the number of size entries each takes (MuJoCo's geom sizes).
OBSTACLE_SIZES = {"box": 3, "capsule": 2, "plane": 2}

#: The contype/conaffinity bit shared by obstacles and the robot geoms that see them.
OBSTACLE_BIT = 2


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle geom in the world frame.

    Attributes:
        name: Geom name (unique in the model).
        kind: ``"box"`` (size: three half-lengths), ``"capsule"`` (radius, half-length
            of the segment along the local z axis) or ``"plane"`` (the half-space below
            the local x-y plane; size: the half-extents drawn, it is unbounded).
        position: World position of the geom's centre, m.
        size: Sizes as above, m, all > 0.
        rotvec: Orientation as a rotation vector (world from geom), rad.

    Raises:
        InvalidParameterError: Unknown kind, wrong number of sizes, non-positive or
            non-finite entries.

    """

    name: str
    kind: str
    position: np.ndarray
    size: np.ndarray
    rotvec: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidParameterError(
                f"obstacle name must be a non-empty string, got {self.name!r}"
            )
        if self.kind not in OBSTACLE_SIZES:
            raise InvalidParameterError(
                f"obstacle {self.name!r}: kind must be one of {sorted(OBSTACLE_SIZES)}, "
                f"got {self.kind!r}"
            )
        n = OBSTACLE_SIZES[self.kind]
        size = as_finite_array(self.size, f"obstacle {self.name!r} size", (n,))
        if np.any(size <= 0.0):
            raise InvalidParameterError(f"obstacle {self.name!r}: sizes must be > 0, got {size}")
        object.__setattr__(self, "size", size)
        object.__setattr__(
            self,
            "position",
            as_finite_array(self.position, f"obstacle {self.name!r} position", (3,)),
        )
        object.__setattr__(
            self, "rotvec", as_finite_array(self.rotvec, f"obstacle {self.name!r} rotvec", (3,))
        )

    @property
    def rotation(self) -> np.ndarray:
        """World-from-geom rotation matrix."""
        return exp(self.rotvec)


def add_obstacles(
    spec: mujoco.MjSpec, obstacles: Sequence[Obstacle], robot_bodies: Sequence[str] = ()
) -> None:
    """Add ``obstacles`` to the world body of ``spec`` (in place).

    Args:
        spec: The model's spec (``mujoco.MjSpec``).
        obstacles: The obstacles.
        robot_bodies: Bodies whose geoms get the conaffinity bit of the obstacles
            (module docstring).

    Raises:
        InvalidModelError: An unknown body, or a name already used by a geom.

    """
    kinds = {
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
        "plane": mujoco.mjtGeom.mjGEOM_PLANE,
    }
    names = {g.name for g in spec.geoms}
    for ob in obstacles:
        if ob.name in names:
            raise InvalidModelError(f"obstacle name {ob.name!r} is already a geom of the model")
        names.add(ob.name)
        geom = spec.worldbody.add_geom()
        geom.name = ob.name
        geom.type = kinds[ob.kind]
        size = np.zeros(3)
        size[: ob.size.size] = ob.size
        if ob.kind == "plane":
            size[2] = 0.05  # grid spacing of the drawing
        geom.size = size
        geom.pos = ob.position
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, ob.rotation.reshape(-1))
        geom.quat = quat
        geom.contype = OBSTACLE_BIT
        geom.conaffinity = 0
        geom.rgba = [0.6, 0.3, 0.3, 0.6]
    for body_name in robot_bodies:
        body = spec.body(body_name)
        if body is None:
            raise InvalidModelError(f"robot body {body_name!r} is not a body of the model")
        for geom in body.geoms:
            geom.conaffinity = int(geom.conaffinity) | OBSTACLE_BIT


def robot_with_obstacles(
    name: str, obstacles: Sequence[Obstacle], robot_bodies: Sequence[str] = ()
) -> Robot:
    """A shipped robot (:func:`~bfr_qp.robots.load_robot`) with ``obstacles`` in its model.

    Raises:
        UnknownNameError: ``name`` is not a shipped robot.
        InvalidModelError: See :func:`add_obstacles`.

    """
    if name not in available_robots():
        raise UnknownNameError(f"unknown robot name {name!r}; valid names: {available_robots()}")
    xml = (resources.files("bfr_qp") / "models" / f"{name}.xml").read_text(encoding="utf-8")
    spec = mujoco.MjSpec.from_string(xml)
    add_obstacles(spec, obstacles, robot_bodies)
    try:
        model = spec.compile()
    except Exception as exc:  # mujoco raises ValueError with the compiler's message
        raise InvalidModelError(f"the model with obstacles does not compile: {exc}") from exc
    return Robot.from_model(model, frame_name="tool", frame_type="site", name=name)


def obstacle_geoms(model: mujoco.MjModel, obstacles: Sequence[Obstacle]) -> list[int]:
    """Geom ids of ``obstacles`` in ``model``."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, ob.name) for ob in obstacles]
    if any(k < 0 for k in ids):
        raise InvalidModelError("an obstacle is not in the model (build it with add_obstacles)")
    return ids
