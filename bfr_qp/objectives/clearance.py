"""Obstacle clearance as a secondary objective: a smooth penalty on small distances.

For each ``(robot geom, obstacle geom)`` pair with signed distance ``d``
(:class:`~bfr_qp.objectives.distance.GeomDistances`, MuJoCo's ``mj_geomDistance``) and
an influence distance ``d_i``,

    phi(d) = ((d_i - d) / d_i)^2   for d < d_i,      phi(d) = 0   for d >= d_i,

    H(q) = sum_pairs phi(d(q)),     grad H = sum_pairs phi'(d) grad d,
    phi'(d) = -2 (d_i - d) / d_i^2.

``phi`` is 1 at contact, keeps growing inside an obstacle, and vanishes with its slope
at ``d_i``, so ``H`` is continuously differentiable and far obstacles do not act at
all. ``qdot_n = -k_n grad H`` then moves the robot away from the obstacles with the
freedom the task leaves (docs/objectives.md). This objective goes beyond the paper,
which names obstacle avoidance as a use of region A but gives no potential for it.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from .._validation import as_positive_float
from ..compiled import kernel
from .distance import GeomDistances, PairDistances


class ClearanceObjective:
    """``H(q) = sum phi(d)`` over robot-obstacle geom pairs (module docstring).

    Args:
        model: MuJoCo model holding the robot and the obstacles.
        pairs: ``(robot_geom, obstacle_geom)`` pairs, names or ids.
        influence: Influence distance ``d_i``, m: pairs farther apart do not act.

    Raises:
        InvalidModelError: Unknown geoms.
        InvalidParameterError: No pair, or ``influence <= 0``.

    """

    def __init__(
        self,
        model: mujoco.MjModel,
        pairs: Sequence[tuple[str | int, str | int]],
        influence: float = 0.1,
    ):
        self.influence = as_positive_float(influence, "influence")
        # distmax a little beyond d_i: MuJoCo then computes every pair that acts exactly.
        self.distances = GeomDistances(model, pairs, distmax=2.0 * self.influence)
        self.nv = model.nv

    def evaluate(self, q: np.ndarray) -> PairDistances:
        """Distances of the pairs at ``q`` (capped at ``2 d_i``), with their gradients."""
        return self.distances.evaluate(q)

    def value(self, q: np.ndarray) -> float:
        """``H(q) = sum phi(d)``."""
        d = self.evaluate(q).distance
        z = np.maximum(self.influence - d, 0.0) / self.influence
        return float(z @ z)

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``sum phi'(d) grad d``, shape (nv,)."""
        result = self.evaluate(q)
        return clearance_gradient(result.distance, result.gradient, self.influence)


@kernel
def clearance_gradient(distance: np.ndarray, gradient: np.ndarray, influence: float) -> np.ndarray:
    """``grad H = sum_pairs phi'(d) grad d`` (module docstring), a new array of shape (nv,).

    Args:
        distance: Distance of each pair, shape (P,).
        gradient: ``grad d`` of each pair, shape (P, nv).
        influence: ``d_i``, m.

    """
    P, nv = gradient.shape
    out = np.zeros(nv)
    square = influence * influence
    for k in range(P):
        excess = influence - distance[k]
        if excess < 0.0:  # not max(): a NaN distance stays NaN, as np.maximum keeps it
            excess = 0.0
        slope = -2.0 * excess / square  # phi'(d)
        for j in range(nv):
            out[j] += slope * gradient[k, j]
    return out
