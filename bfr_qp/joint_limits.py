"""Joint-limit proximity: the secondary objective ``H(q)`` and the normalised margins.

``H(q) = sum_j ((q_j - m_j) / (q_max_j - q_min_j))^2`` with ``m = (q_max + q_min)/2``,
summed over limited joints (docs/conventions.md, section 3). The law's secondary velocity is
``qdot_n = -k_n grad H(q)`` (the ``qdot_n`` of the paper's eqs. 5 and 9).
The margin ``mu_j = min(q_j - q_min_j, q_max_j - q_j) / (q_max_j - q_min_j)`` is in
``[0, 0.5]`` inside the limits and negative beyond them (docs/conventions.md, section 5).
"""

from __future__ import annotations

import mujoco
import numpy as np

from .compiled import kernel
from .exceptions import InvalidModelError, InvalidParameterError

_FLOAT = np.dtype(np.float64)


class JointLimitPotential:
    """``H(q)``, its gradient and the joint margins for the limited joints of a model.

    Only hinge and slide joints are supported (``qpos`` and ``qvel`` coincide), which
    is what the controllers of this library assume.

    Args:
        model: MuJoCo model.

    Raises:
        InvalidModelError: If the model has free or ball joints.

    """

    def __init__(self, model: mujoco.MjModel):
        if model.nq != model.nv or np.any(
            (model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
            | (model.jnt_type == mujoco.mjtJoint.mjJNT_BALL)
        ):
            raise InvalidModelError("only hinge and slide joints are supported (nq == nv)")
        limited = model.jnt_limited.astype(bool)
        self.indices = model.jnt_qposadr[limited].astype(int)
        self.lower = model.jnt_range[limited, 0].astype(float)
        self.upper = model.jnt_range[limited, 1].astype(float)
        widths = self.upper - self.lower
        if np.any(widths <= 0.0):
            raise InvalidModelError("every limited joint needs range[0] < range[1]")
        self.middle = 0.5 * (self.upper + self.lower)
        self.width = widths
        # w_j^2 / 2: (q - m) / (w^2 / 2) is 2 (q - m) / w^2 to the last bit (scaling by 2
        # is exact), in one operation.
        self._half_width_squared = 0.5 * widths**2
        self.nv = model.nv
        self._ones = np.ones(model.nv)  # the unit gain of gradient (read, never written)
        self._shape = (model.nq,)

    def value(self, q: np.ndarray) -> float:
        """``H(q)``."""
        z = (q[self.indices] - self.middle) / self.width
        return float(z @ z)

    def values(self, q: np.ndarray) -> np.ndarray:
        """``H`` of every row of ``q`` (N, nq), shape (N,) (the sum of :meth:`value` per row)."""
        z = (q[..., self.indices] - self.middle) / self.width
        return np.einsum("ij,ij->i", z, z)

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``grad H(q)``, shape (nv,), a new array; zero on unlimited joints.

        :meth:`scaled_gradient` with ``gain = 1``, ``dt = 1`` (exact products).

        Raises:
            InvalidParameterError: ``q`` of the wrong shape.
        """
        if not (type(q) is np.ndarray and q.dtype == _FLOAT and q.shape == self._shape):
            q = self._checked(q, "q")
        out = np.empty(self.nv)
        joint_limit_gradient(
            q, self.indices, self.middle, self._half_width_squared, self._ones, 1.0, out
        )
        return out

    def scaled_gradient(self, q: np.ndarray, gain: float | np.ndarray, dt: float) -> np.ndarray:
        """``grad H(q) * gain * dt`` entry by entry, shape (nv,), a new array.

        ``gain`` is a scalar or one entry per dof (e.g. ``k_n`` per joint); the products
        are taken in that order, so ``gain = 1``, ``dt = 1`` is :meth:`gradient` exactly
        (and ``gain * gradient(q)`` is ``scaled_gradient(q, gain, 1.0)`` bit for bit). One
        kernel call (:func:`joint_limit_gradient`).

        Raises:
            InvalidParameterError: ``q`` or ``gain`` of the wrong shape.
        """
        if not (type(q) is np.ndarray and q.dtype == _FLOAT and q.shape == self._shape):
            q = self._checked(q, "q")
        if not (type(gain) is np.ndarray and gain.dtype == _FLOAT and gain.shape == self._shape):
            gain = self._checked(gain, "gain")
        out = np.empty(self.nv)
        joint_limit_gradient(
            q, self.indices, self.middle, self._half_width_squared, gain, float(dt), out
        )
        return out

    def _checked(self, value: object, name: str) -> np.ndarray:
        """``value`` as a float array of shape (nv,) (``nq == nv``; a scalar is repeated)."""
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self._shape, arr)
        if arr.shape != self._shape:
            raise InvalidParameterError(f"{name} must have shape {self._shape}, got {arr.shape}")
        return arr

    def secondary_velocity(self, q: np.ndarray, gain: float | np.ndarray) -> np.ndarray:
        """``qdot_n = -k_n grad H(q)`` (``gain``: ``k_n``, or one gain per joint)."""
        return -gain * self.gradient(q)

    def margins(self, q: np.ndarray) -> np.ndarray:
        """Normalised margins ``mu_j`` of the limited joints (negative beyond a limit).

        ``q`` of shape (nq,) gives shape (n_limited,); ``q`` of shape (N, nq) gives one
        row per configuration, (N, n_limited).
        """
        qj = q[..., self.indices]
        return np.minimum(qj - self.lower, self.upper - qj) / self.width

    def violation(self, q: np.ndarray) -> np.ndarray:
        """How far each limited joint is beyond its limit (0 inside), in rad or m.

        Shapes as :meth:`margins`: one row per configuration for ``q`` of shape (N, nq).
        """
        qj = q[..., self.indices]
        return np.maximum(np.maximum(self.lower - qj, qj - self.upper), 0.0)


@kernel
def joint_limit_gradient(
    q: np.ndarray,
    indices: np.ndarray,
    middle: np.ndarray,
    half_width_squared: np.ndarray,
    gain: np.ndarray,
    dt: float,
    out: np.ndarray,
) -> None:
    """``grad H(q) * gain * dt`` into ``out``, shape (nv,) (a kernel).

    ``grad H`` is ``(q_j - m_j) / (w_j^2 / 2)`` on the limited joints (``indices``, their
    qpos addresses, which are their dofs as ``nq == nv``; ``middle``, ``half_width_squared``
    per limited joint), 0 on the others (the module docstring). Each entry is
    ``((q_j - m_j) / (w_j^2 / 2)) * gain_j * dt``, in that order.
    """
    for j in range(out.size):
        out[j] = 0.0
    for k in range(indices.size):
        j = indices[k]
        out[j] = (q[j] - middle[k]) / half_width_squared[k] * gain[j] * dt
