"""Which joints a controller moves, and the per-joint scale of the secondary pull.

docs/robustness.md, "Controlled joints". A model may carry joints that the driven frame
does not need (a gripper's fingers, a camera pan): the controllers move only the
*controlled* joints and hold the others still (zero velocity). One mask, applied in one
place per method:

* the law (eqs. 5, 9) sees the columns of ``J_delta`` of held joints as zero and their
  secondary velocity as zero, so its pseudo-inverses give them exactly zero velocity;
* the QP holds them by a zero box ``0 <= dq_j <= 0``;
* the mink baselines by :class:`HeldJointsLimit`, rows ``+-dq_j <= 0``.

Secondary pull (beyond the paper). ``qdot_n = -k_n grad H`` with ``grad_j H = 2 (q_j -
m_j) / w_j^2`` (docs/conventions.md, section 3) moves joint ``j`` by at most ``k_n dt /
w_j`` per step (at a limit), that is a fraction ``k_n dt / w_j^2`` of its range ``w_j``.
For an arm joint (``w_j`` of a few radians) that fraction is about 1e-2; for a 4 cm
finger it is hundreds of ranges per step, and the explicit Euler iteration of the
gradient, ``z+ = (1 - 2 k_n dt / w_j^2) z`` in ``z = (q_j - m_j) / w_j``, diverges once
the fraction exceeds 1. :func:`secondary_gains` therefore caps the pull of every joint
at :data:`MAX_PULL` of its range per step: joint ``j``'s gain is
``k_n min(1, MAX_PULL w_j^2 / (k_n dt))``. Joints whose fraction is below the cap keep
exactly ``k_n`` (every shipped arm and scenario: at most 0.011).
"""

from __future__ import annotations

from collections.abc import Sequence

import mink
import mujoco
import numpy as np

from .exceptions import InvalidModelError, InvalidParameterError
from .joint_limits import JointLimitPotential

__all__ = ["MAX_PULL", "HeldJointsLimit", "chain_joints", "joint_mask", "secondary_gains"]

#: Largest fraction of a joint's range the secondary velocity moves it by in one step.
MAX_PULL = 0.05


def chain_joints(model: mujoco.MjModel, body: int) -> np.ndarray:
    """Dof mask, shape ``(nv,)``: the joints on the kinematic chain from the world to ``body``.

    These are the joints whose motion moves the body (its default controlled joints).
    """
    mask = np.zeros(model.nv, dtype=bool)
    b = int(body)
    while b > 0:
        start, count = int(model.body_jntadr[b]), int(model.body_jntnum[b])
        for j in range(start, start + count):
            mask[int(model.jnt_dofadr[j])] = True
        b = int(model.body_parentid[b])
    return mask


def joint_mask(model: mujoco.MjModel, joints: object, name: str = "joints") -> np.ndarray:
    """Dof mask, shape ``(nv,)``, of the joints named in ``joints``.

    Args:
        model: The robot's model (hinge and slide joints).
        joints: A non-empty sequence of distinct joint names.
        name: Argument name for error messages.

    Raises:
        InvalidParameterError: ``joints`` is not a sequence of strings, is empty or
            repeats a name.
        InvalidModelError: A name is not a joint of the model (the message lists them).

    """
    if isinstance(joints, (str, bytes)) or not isinstance(joints, Sequence):
        raise InvalidParameterError(
            f"{name} must be a sequence of joint names, got {type(joints).__name__}: {joints!r}"
        )
    names = list(joints)
    if not names:
        raise InvalidParameterError(f"{name} must name at least one joint, got {joints!r}")
    bad = [n for n in names if not isinstance(n, str)]
    if bad:
        raise InvalidParameterError(f"{name} must hold joint names (str), got {bad!r}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InvalidParameterError(f"{name} names joints {twice} more than once")
    mask = np.zeros(model.nv, dtype=bool)
    known = [model.joint(j).name for j in range(model.njnt)]
    for n in names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
        if jid < 0:
            raise InvalidModelError(
                f"{name}: {n!r} is not a joint of the model; its joints are {known}"
            )
        mask[int(model.jnt_dofadr[jid])] = True
    return mask


def secondary_gains(
    potential: JointLimitPotential, kn: float, dt: float | None, controlled: np.ndarray
) -> np.ndarray:
    """Per-joint gain of ``qdot_n = -gains * grad H``, shape ``(nv,)`` (module docstring).

    Args:
        potential: The joint-limit potential ``H`` (its range widths ``w_j``).
        kn: Gain ``k_n``, >= 0.
        dt: Step length, s; ``None`` leaves the pull uncapped.
        controlled: Dof mask of the controlled joints; held joints get gain 0.

    Returns:
        ``k_n min(1, MAX_PULL w_j^2 / (k_n dt))`` on limited controlled joints, ``k_n`` on
        unlimited ones (their gradient is 0), 0 on held joints.

    """
    gains = np.full(potential.nv, float(kn))
    if dt is not None and kn > 0.0 and potential.indices.size:
        cap = MAX_PULL * potential.width**2 / (kn * dt)
        gains[potential.indices] = kn * np.minimum(1.0, cap)
    gains[~controlled] = 0.0
    return gains


class HeldJointsLimit(mink.Limit):
    """Rows ``dq_j <= 0`` and ``-dq_j <= 0`` for every held joint (a mink limit).

    Args:
        model: The robot's model.
        controlled: Dof mask of the controlled joints.

    """

    def __init__(self, model: mujoco.MjModel, controlled: np.ndarray):
        held = np.flatnonzero(~np.asarray(controlled, dtype=bool))
        eye = np.eye(model.nv)[held]
        self.G = np.vstack((eye, -eye))
        self.h = np.zeros(2 * held.size)

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        """``G dq <= 0`` on the held joints (inactive when every joint is controlled)."""
        if not self.h.size:
            return mink.Constraint()
        return mink.Constraint(G=self.G, h=self.h)
