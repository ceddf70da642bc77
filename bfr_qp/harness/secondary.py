"""A scenario's secondary objective and obstacle limits (its ``[secondary]`` table).

Every method that takes a secondary objective (``classic``, ``bfr-analytic``,
``bfr-analytic-dir``, ``bfr-qp``) gets the same one, built here from the scenario's
``[secondary]`` table (docs/objectives.md)::

    [secondary]
    joint_limits = 1.0            # weight of the joint-limit potential (default 1)
    clearance = 0.1               # weight of the clearance penalty (default 0)
    manipulability = 0.0          # weight of -w, Yoshikawa's measure (default 0)
    influence = 0.05              # m: the clearance penalty's influence distance
    robot_bodies = ["link6", "link7"]   # robot bodies whose geoms are checked
    obstacles = ["clamp"]         # obstacle names (default: every [[obstacles]] entry)
    minimum_distance = 0.005      # optional, m: bfr-qp also holds it as a hard limit
                                  # (mink.CollisionAvoidanceLimit)

Without the table (every shipped scenario before obstacles) the objective is the
joint-limit potential alone, as before. The mink baselines keep their posture task and
see no obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco

from bfr_qp.deviation import Frame
from bfr_qp.joint_limits import JointLimitPotential
from bfr_qp.objectives import (
    ClearanceObjective,
    GeomDistances,
    ManipulabilityObjective,
    SecondaryObjective,
    WeightedSum,
    body_geoms,
)
from bfr_qp.region import Region
from bfr_qp.robots import Robot

__all__ = ["SecondarySetup"]


@dataclass(frozen=True)
class SecondarySetup:
    """The weights, pairs and hard distance of a scenario's ``[secondary]`` table.

    Attributes:
        joint_limits: Weight of :class:`~bfr_qp.joint_limits.JointLimitPotential`.
        clearance: Weight of :class:`~bfr_qp.objectives.ClearanceObjective`.
        manipulability: Weight of :class:`~bfr_qp.objectives.ManipulabilityObjective`.
        influence: Influence distance of the clearance penalty, m.
        robot_bodies: Robot bodies whose geoms are paired with the obstacles.
        obstacles: Obstacle geom names.
        minimum_distance: Hard minimum distance of ``bfr-qp`` (``None``: none), m.

    """

    joint_limits: float = 1.0
    clearance: float = 0.0
    manipulability: float = 0.0
    influence: float = 0.05
    robot_bodies: tuple[str, ...] = ()
    obstacles: tuple[str, ...] = ()
    minimum_distance: float | None = None

    @property
    def is_default(self) -> bool:
        """Whether this is the joint-limit potential alone (no obstacles measured)."""
        return (
            self.joint_limits == 1.0
            and self.clearance == 0.0
            and self.manipulability == 0.0
            and not self.obstacles
        )

    def pairs(self, model: mujoco.MjModel) -> list[tuple[int, str]]:
        """``(robot geom id, obstacle name)`` pairs."""
        return [(g, ob) for g in body_geoms(model, self.robot_bodies) for ob in self.obstacles]

    def distances(self, model: mujoco.MjModel) -> GeomDistances | None:
        """The distance query of the pairs, for the clearance metrics (``None``: no pairs)."""
        return GeomDistances(model, self.pairs(model)) if self.obstacles else None

    def objective(self, robot: Robot, region: Region) -> SecondaryObjective:
        """A fresh objective for one controller (each has its own MuJoCo data)."""
        limits = JointLimitPotential(robot.model)
        if self.clearance == 0.0 and self.manipulability == 0.0 and self.joint_limits == 1.0:
            return limits
        terms: list[tuple[float, SecondaryObjective]] = [(self.joint_limits, limits)]
        if self.clearance:
            clearance = ClearanceObjective(robot.model, self.pairs(robot.model), self.influence)
            terms.append((self.clearance, clearance))
        if self.manipulability:
            frame = Frame(robot.model, robot.frame_name, robot.frame_type)
            rows = [int(i) for i in region.task]
            terms.append((self.manipulability, ManipulabilityObjective(frame, rows)))
        return WeightedSum(terms)

    def collision_limits(self, robot: Robot) -> list[mink.Limit]:
        """``[mink.CollisionAvoidanceLimit]`` holding ``minimum_distance``, or ``[]``."""
        if self.minimum_distance is None or not self.obstacles:
            return []
        geoms = body_geoms(robot.model, self.robot_bodies)
        limit = mink.CollisionAvoidanceLimit(
            robot.model,
            [(geoms, list(self.obstacles))],
            minimum_distance_from_collisions=self.minimum_distance,
            collision_detection_distance=max(self.influence, 2.0 * self.minimum_distance),
        )
        return [limit]
