"""Secondary objectives ``H(q)`` for the null-space motion of the law and the QP.

The law moves with ``qdot_n = -k_n grad H(q)`` (eqs. 5, 9) and the QP follows the same
velocity through its objective (docs/conventions.md, sections 3-4); both take ``H`` from
one :class:`SecondaryObjective` (docs/objectives.md):

- :class:`~bfr_qp.joint_limits.JointLimitPotential`: the joint-limit potential, the
  default of every controller;
- :class:`ClearanceObjective`: a smooth penalty on the distances between robot and
  obstacle geoms (:class:`GeomDistances`, MuJoCo's ``mj_geomDistance``);
- :class:`ManipulabilityObjective`: Yoshikawa's measure of the task rows;
- :class:`WeightedSum`: ``sum_i w_i H_i``.
"""

from ..joint_limits import JointLimitPotential
from .base import SecondaryObjective, check_objective, secondary_velocity
from .clearance import ClearanceObjective
from .distance import GeomDistances, PairDistances, body_geoms, geom_ids, geom_label
from .manipulability import ManipulabilityObjective
from .weighted_sum import WeightedSum

__all__ = [
    "ClearanceObjective",
    "GeomDistances",
    "JointLimitPotential",
    "ManipulabilityObjective",
    "PairDistances",
    "SecondaryObjective",
    "WeightedSum",
    "body_geoms",
    "check_objective",
    "geom_ids",
    "geom_label",
    "secondary_velocity",
]
