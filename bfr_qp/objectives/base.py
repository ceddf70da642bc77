"""The interface of a secondary objective ``H(q)`` and the secondary velocity it gives.

The paper's law moves in the null space of the reduced task with
``qdot_n = -k_n grad H(q)`` (eqs. 5 and 9); the QP follows the same velocity through its
objective (docs/conventions.md, sections 3-4). Any object with ``nv``, ``value(q)`` and
``gradient(q)`` is a secondary objective: the joint-limit potential
(:class:`~bfr_qp.joint_limits.JointLimitPotential`, the default), obstacle clearance
(:class:`~bfr_qp.objectives.ClearanceObjective`), manipulability
(:class:`~bfr_qp.objectives.ManipulabilityObjective`) and their weighted sum
(:class:`~bfr_qp.objectives.WeightedSum`). :func:`secondary_velocity` is the one place
where ``qdot_n`` is computed from it, for the law and the QP alike.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..exceptions import InvalidParameterError
from ..joint_limits import JointLimitPotential


@runtime_checkable
class SecondaryObjective(Protocol):
    """A scalar ``H(q)`` to decrease with the freedom left by the task.

    Attributes:
        nv: Number of degrees of freedom of the model (length of the gradient).

    """

    nv: int

    def value(self, q: np.ndarray) -> float:
        """``H(q)``."""
        ...

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``grad H(q)``, shape (nv,)."""
        ...


def check_objective(objective: object, nv: int, name: str = "objective") -> SecondaryObjective:
    """``objective`` if it is a :class:`SecondaryObjective` of a model with ``nv`` dofs.

    Raises:
        InvalidParameterError: It lacks ``value``/``gradient``/``nv`` or has another ``nv``.

    """
    if not isinstance(objective, SecondaryObjective):
        raise InvalidParameterError(
            f"{name} must have nv, value(q) and gradient(q) (a SecondaryObjective such as "
            f"JointLimitPotential), "
            f"got {type(objective).__name__}"
        )
    if int(objective.nv) != nv:
        raise InvalidParameterError(f"{name} is for nv={objective.nv}, the robot has nv={nv}")
    return objective


def secondary_velocity(
    objective: SecondaryObjective,
    q: np.ndarray,
    gain: float | np.ndarray,
    negative_gain: float | np.ndarray | None = None,
) -> np.ndarray:
    """``qdot_n = -k_n grad H(q)`` (the ``qdot_n`` of eqs. 5 and 9).

    Args:
        objective: The secondary objective ``H``.
        q: Joint configuration.
        gain: ``k_n``, or one gain per joint.
        negative_gain: ``-gain`` when the caller keeps it (a controller, per step
            length): the same product without negating ``gain`` every step.

    """
    scale = -gain if negative_gain is None else negative_gain
    if type(objective) is JointLimitPotential:  # one kernel call, the same products
        return objective.scaled_gradient(q, scale, 1.0)
    return scale * objective.gradient(q)
