"""The secondary objective of the QP: follow the law's joint-limit velocity (docs/conventions.md, section 3-4).

The paper projects ``qdot_n = -k_n grad H(q)`` into the null space of the task
(eqs. 5 and 9). The QP obtains the same projection from the objective::

    min 1/2 |dq - qdot_n dt|^2_W

subject to the tracked rows: with ``W = I`` its minimiser is the Moore-Penrose
projection ``(I - J_A^# J_A) qdot_n dt`` of the law when no inequality is active
(docs/conventions.md, section 4). A user weight ``W`` (symmetric positive definite) changes the metric
of that projection, like a weighted pseudo-inverse.
"""

from __future__ import annotations

import mink
import numpy as np

from .._validation import as_finite_array, as_nonnegative_float, as_positive_float
from ..exceptions import InvalidParameterError
from ..joint_limits import JointLimitPotential
from ..objectives.base import SecondaryObjective, check_objective, secondary_velocity


class JointLimitObjective(mink.tasks.BaseTask):
    """``1/2 |dq - qdot_n dt|^2_W`` with ``qdot_n = -k_n grad H(q)`` (docs/conventions.md, section 3).

    ``H`` is :class:`~bfr_qp.joint_limits.JointLimitPotential` and ``k_n`` has the
    same meaning as in the analytic law. Call :meth:`set_dt` before each solve when
    ``dt`` changes.

    Args:
        potential: Secondary objective ``H`` of the model (a
            :class:`~bfr_qp.objectives.SecondaryObjective`; the controllers' default is
            the joint-limit potential :class:`~bfr_qp.joint_limits.JointLimitPotential`).
        kn: Gain ``k_n`` (1/s), >= 0.
        weight: ``W`` as an (nv, nv) symmetric positive definite matrix or a vector of
            nv positive diagonal entries; ``None`` is the identity.
        dt: Initial step length, s (optional).

    Raises:
        InvalidParameterError: Negative ``kn``, a weight of the wrong shape or not
            positive definite, or ``dt <= 0``.

    """

    def __init__(
        self,
        potential: SecondaryObjective,
        kn: float = 5.0,
        weight: np.ndarray | None = None,
        dt: float | None = None,
    ):
        nv = int(getattr(potential, "nv", -1))
        self.potential = check_objective(potential, nv, "potential")
        self.kn = as_nonnegative_float(kn, "kn")
        if weight is None:
            W = np.eye(nv)
        else:
            W = as_finite_array(weight, "weight")
            if W.shape == (nv,):
                W = np.diag(W)
            if W.shape != (nv, nv) or not np.allclose(W, W.T, rtol=0.0, atol=1e-12):
                raise InvalidParameterError(
                    f"weight must be a symmetric ({nv}, {nv}) matrix or {nv} diagonal "
                    f"entries, got shape {np.shape(weight)}"
                )
        try:
            L = np.linalg.cholesky(W)
        except np.linalg.LinAlgError as exc:
            raise InvalidParameterError("weight must be positive definite") from exc
        self.weight = W
        self.is_identity = weight is None
        self._LT = L.T.copy()
        self.dt: float | None = None
        #: Per-joint gains replacing ``kn`` (``(nv,)``, e.g. the controller's
        #: :meth:`~bfr_qp.controller.DeviationController.secondary_gains`), or ``None``.
        self.gains: np.ndarray | None = None
        if dt is not None:
            self.set_dt(dt)

    def set_dt(self, dt: float) -> None:
        """Set the step length ``dt`` (s) of ``qdot_n dt``."""
        self.dt = as_positive_float(dt, "dt")

    def target_displacement(self, q: np.ndarray) -> np.ndarray:
        """``qdot_n dt`` at ``q``.

        Raises:
            InvalidParameterError: :meth:`set_dt` was never called.

        """
        if self.dt is None:
            raise InvalidParameterError("JointLimitObjective needs set_dt(dt) before it is used")
        gain = self.kn if self.gains is None else self.gains
        return secondary_velocity(self.potential, q, gain) * self.dt

    def negative_target(self, q: np.ndarray) -> np.ndarray:
        """``-qdot_n dt`` at ``q``: :meth:`target_displacement` negated, the same numbers.

        ``k_n grad H dt`` (a sign change is exact), without the two negations; the
        objective's linear term ``c`` when ``W = I``. For the joint-limit potential the
        products are its :meth:`~bfr_qp.joint_limits.JointLimitPotential.scaled_gradient`
        (one kernel call; the same numbers).

        Raises:
            InvalidParameterError: :meth:`set_dt` was never called.

        """
        if self.dt is None:
            raise InvalidParameterError("JointLimitObjective needs set_dt(dt) before it is used")
        gain = self.kn if self.gains is None else self.gains
        if type(self.potential) is JointLimitPotential:  # one kernel call
            return self.potential.scaled_gradient(q, gain, self.dt)
        return secondary_velocity(self.potential, q, gain, gain) * self.dt

    def compute_qp_objective(self, configuration: mink.Configuration) -> mink.tasks.Objective:
        """``H = W``, ``c = -W qdot_n dt`` (the constant term is dropped)."""
        target = self.target_displacement(configuration.data.qpos)
        return mink.tasks.Objective(self.weight.copy(), -(self.weight @ target))

    def compute_qp_residual(
        self, configuration: mink.Configuration
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Residual ``L^T (dq - qdot_n dt)`` with ``W = L L^T`` (mink's fused form)."""
        target = self.target_displacement(configuration.data.qpos)
        return self._LT, self._LT @ target, 0.0
