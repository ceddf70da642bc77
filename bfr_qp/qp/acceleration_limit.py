"""Joint acceleration limits as a ``mink.Limit`` (docs/theory.md, "Acceleration limits and viability").

With the joint velocity as the command and explicit Euler steps, the acceleration over
a step is ``(qdot - qdot_prev) / dt``. :class:`AccelerationLimit` bounds it,
``|qdot - qdot_prev| <= a_max dt``, in mink's displacement units ``dq = qdot dt``::

    dq_prev - a_max dt^2 <= dq <= dq_prev + a_max dt^2,      dq_prev = qdot_prev dt

and, with ``viable=True`` (default), keeps every joint with position limits able to stop
before them (:func:`bfr_qp.viability.joint_viable_box`, the discrete-time condition
after Del Prete 2018). The previous velocity is explicit state: :meth:`reset` (from rest
by default) and :meth:`set_previous_velocity` after each applied step.

Clip rule: the acceleration box always holds. If the viable box (intersected with any
box the caller passes to :meth:`clip`) lies entirely outside it, which happens only
from a state that is not viable (a velocity too fast for the distance left, e.g. given
to :meth:`reset`), the bound is moved to the nearest edge of the acceleration box: the
joint brakes at full deceleration (``last_clipped`` names it). From a viable state
within the velocity limits the fastest stop is always inside every box, so the rule
changes nothing there (docs/theory.md gives the proof).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import mink
import mujoco
import numpy as np

from .._validation import as_finite_array
from ..exceptions import InvalidParameterError
from ..viability import joint_viable_box

__all__ = ["AccelerationLimit"]

_SUPPORTED = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


class AccelerationLimit(mink.Limit):
    """``|qdot - qdot_prev| <= a_max dt`` (and viable position limits) as a ``mink.Limit``.

    Composes with any mink task or limit in :func:`mink.solve_ik`; call
    :meth:`set_previous_velocity` with the velocity actually applied after each step.
    With ``viable=True`` it also implies the joint position limits, so a
    ``mink.ConfigurationLimit`` next to it is redundant; one with a gain below 1 can make
    the problem infeasible right after a fast approach (its rows ask for more braking
    than the acceleration allows), so pass ``gain=1.0`` to one used alongside.

    Args:
        model: MuJoCo model (hinge and slide joints carry the limits).
        accelerations: Limits ``a_max`` (rad/s^2 or m/s^2): an array of shape (nv,)
            (``inf``: none for that dof), or a mapping of joint name to limit, like
            ``mink.VelocityLimit``.
        viable: Keep every position-limited joint able to stop before its limits.
        qdot: Previous velocity to start from (default: rest).

    Attributes:
        indices: Dofs with a finite acceleration limit.
        limit: Their limits ``a_max``.
        projection_matrix: Rows of the identity of those dofs, or ``None``.
        qdot_prev: Previous joint velocity, shape (nv,) (read-only view).
        last_clipped: Dofs whose bound the clip rule moved in the last evaluation.
        last_viable: ``(lb, ub)`` of the viable position box of the last evaluation
            (``-inf``/``inf`` where none), shape (nv,) each.

    Raises:
        InvalidParameterError: Limits not positive, of the wrong shape, or naming an
            unknown or unsupported joint.

    """

    def __init__(
        self,
        model: mujoco.MjModel,
        accelerations: Mapping[str, float] | np.ndarray,
        viable: bool = True,
        qdot: np.ndarray | None = None,
    ):
        nv = model.nv
        full = _limits_per_dof(model, accelerations)
        self.nv = nv
        self.viable = bool(viable)
        self._a = full
        idx = np.flatnonzero(np.isfinite(full))
        self.indices = idx
        self.indices.setflags(write=False)
        self.limit = full[idx].copy()
        self.limit.setflags(write=False)
        self.projection_matrix = np.eye(nv)[idx] if idx.size else None
        self._G = (
            None
            if self.projection_matrix is None
            else np.vstack([self.projection_matrix, -self.projection_matrix])
        )
        # Position limits per dof (hinge and slide joints with a range).
        lower = np.full(nv, -np.inf)
        upper = np.full(nv, np.inf)
        qpos_of_dof = np.full(nv, -1, dtype=int)
        for jid in range(model.njnt):
            if int(model.jnt_type[jid]) not in _SUPPORTED:
                continue
            dof, adr = int(model.jnt_dofadr[jid]), int(model.jnt_qposadr[jid])
            qpos_of_dof[dof] = adr
            if model.jnt_limited[jid]:
                lower[dof], upper[dof] = model.jnt_range[jid]
        pos = idx[np.isfinite(lower[idx]) | np.isfinite(upper[idx])]
        self._pos_dofs = pos
        self._pos_qpos: np.ndarray | slice = qpos_of_dof[pos]
        if pos.size and np.all(np.diff(qpos_of_dof[pos]) == 1):
            self._pos_qpos = slice(int(qpos_of_dof[pos[0]]), int(qpos_of_dof[pos[-1]]) + 1)
        self._all_dofs = pos.size == nv  # then pos is 0..nv-1
        self._lower = lower[pos]
        self._upper = upper[pos]
        self._unbounded = (_read_only(np.full(nv, -np.inf)), _read_only(np.full(nv, np.inf)))
        self._box: tuple[float, np.ndarray, np.ndarray] | None = None
        self._c: tuple[float, np.ndarray] = (np.nan, self._a)
        self._qdot_prev = np.zeros(nv)
        self.last_clipped = np.zeros(0, dtype=int)
        self.last_viable = (np.full(nv, -np.inf), np.full(nv, np.inf))
        self.reset(qdot)

    # ------------------------------------------------------------------ state
    @property
    def acceleration(self) -> np.ndarray:
        """The limits ``a_max`` on every dof, shape (nv,) (``inf``: none)."""
        view = self._a.view()
        view.setflags(write=False)
        return view

    @property
    def qdot_prev(self) -> np.ndarray:
        """The previous joint velocity the next step's acceleration is measured from."""
        view = self._qdot_prev.view()
        view.setflags(write=False)
        return view

    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Start again from the velocity ``qdot`` (default: rest)."""
        if qdot is None:
            self._qdot_prev = np.zeros(self.nv)
            self._box = None
        else:
            self.set_previous_velocity(qdot)

    def set_previous_velocity(self, qdot: np.ndarray) -> None:
        """Record the joint velocity applied over the last step, shape (nv,).

        Raises:
            InvalidParameterError: Wrong shape or not finite.

        """
        if (
            isinstance(qdot, np.ndarray)
            and qdot.dtype == np.float64
            and qdot.shape == (self.nv,)
            and math.isfinite(sum(qdot.tolist()))  # the usual case, checked cheaply
        ):
            self._qdot_prev = qdot.copy()
        else:
            arr = as_finite_array(qdot, "qdot")
            if arr.shape != (self.nv,):
                raise InvalidParameterError(f"qdot must have shape ({self.nv},), got {arr.shape}")
            self._qdot_prev = arr.astype(float, copy=True)
        self._box = None

    # ------------------------------------------------------------------- rows
    def acceleration_box(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``dq_prev -/+ a_max dt^2`` on every dof (``-inf``/``inf`` where unlimited).

        Computed once per previous velocity and ``dt`` (read-only arrays).
        """
        box = self._box
        if box is None or box[0] != dt:
            c = self._step_change(dt)
            dq_prev = self._qdot_prev * dt
            box = self._box = (dt, _read_only(dq_prev - c), _read_only(dq_prev + c))
        return box[1], box[2]

    def _step_change(self, dt: float) -> np.ndarray:
        """``a_max dt^2`` (cached per ``dt``)."""
        if self._c[0] != dt:
            self._c = (dt, self._a * dt * dt)
        return self._c[1]

    def clip(
        self,
        q: np.ndarray,
        dt: float,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
        deceleration: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A displacement box intersected with the viable box, then clipped into the acceleration box.

        Args:
            q: Configuration (qpos), shape (nq,).
            dt: Step length, s.
            lb: Lower displacement bounds of another box (e.g. position and velocity
                limits), shape (nv,); default none.
            ub: Upper displacement bounds, shape (nv,); default none.
            deceleration: Deceleration the viability condition counts on, shape (nv,)
                (default: the limits themselves; a caller with hard tracked rows passes
                :func:`bfr_qp.viability.joint_deceleration`).

        Returns:
            ``(lb, ub)``, never empty: where the intersection misses the acceleration
            box, both ends sit on its nearest edge (see the module docstring).

        """
        low = self._unbounded[0] if lb is None else np.asarray(lb, dtype=float)
        high = self._unbounded[1] if ub is None else np.asarray(ub, dtype=float)
        if self.viable and self._pos_dofs.size:
            viable_lb, viable_ub = self._viable_box(q, dt, deceleration)
            low = np.maximum(low, viable_lb)
            high = np.minimum(high, viable_ub)
        else:
            viable_lb, viable_ub = self._unbounded
        self.last_viable = (viable_lb, viable_ub)
        acc_lo, acc_hi = self.acceleration_box(dt)
        self.last_clipped = ((high < acc_lo) | (low > acc_hi)).nonzero()[0]
        low = np.minimum(np.maximum(low, acc_lo), acc_hi)
        high = np.maximum(np.minimum(high, acc_hi), acc_lo)
        return low, high

    def _viable_box(
        self, q: np.ndarray, dt: float, deceleration: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`~bfr_qp.viability.joint_viable_box` on every dof (``-inf``/``inf`` where none)."""
        p = self._pos_dofs
        if deceleration is None:
            a = self._a if self._all_dofs else self._a[p]
        else:
            a = np.asarray(deceleration, dtype=float)
            a = a if self._all_dofs else a[p]
        q_pos = np.asarray(q, dtype=float)[self._pos_qpos]
        lb, ub = joint_viable_box(q_pos, self._lower, self._upper, a, dt)
        if self._all_dofs:
            return lb, ub
        viable_lb, viable_ub = np.full(self.nv, -np.inf), np.full(self.nv, np.inf)
        viable_lb[p], viable_ub[p] = lb, ub
        return viable_lb, viable_ub

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        """Rows ``G dq <= h`` of the acceleration (and viable position) limits.

        Args:
            configuration: mink configuration at the current ``q``.
            dt: Integration step, s.

        Returns:
            ``mink.Constraint(G, h)`` with ``G = [P; -P]`` on the limited dofs, in
            displacement units, or an inactive ``mink.Constraint()`` without limits.

        """
        if self.projection_matrix is None:
            return mink.Constraint()
        lb, ub = self.clip(configuration.q, dt)
        idx = self.indices
        assert self._G is not None
        return mink.Constraint(G=self._G.copy(), h=np.concatenate([ub[idx], -lb[idx]]))


def _limits_per_dof(
    model: mujoco.MjModel, accelerations: Mapping[str, float] | np.ndarray
) -> np.ndarray:
    """The acceleration limits as an array of shape (nv,), checked (``inf``: none)."""
    nv = model.nv
    full = np.full(nv, np.inf)
    if isinstance(accelerations, Mapping):
        for name, value in accelerations.items():
            try:
                jid = model.joint(name).id
            except KeyError as exc:
                raise InvalidParameterError(
                    f"accelerations names an unknown joint {name!r}"
                ) from exc
            if int(model.jnt_type[jid]) not in _SUPPORTED:
                raise InvalidParameterError(
                    f"accelerations: joint {name!r} is not a hinge or slide joint"
                )
            full[model.jnt_dofadr[jid]] = float(value)
    else:
        arr = np.asarray(accelerations, dtype=float)
        if arr.shape != (nv,):
            raise InvalidParameterError(
                f"accelerations must have shape ({nv},), got shape {arr.shape}"
            )
        full = arr.copy()
    if np.any(np.isnan(full)) or np.any(full <= 0.0):
        raise InvalidParameterError(f"accelerations must be > 0 (inf: none), got {full!r}")
    return full


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr
