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
from ..compiled import kernel
from ..exceptions import InvalidParameterError
from ..viability import (
    _checked_share,
    _joint_box,
    _joint_decelerations,
    _raise_bad_steps,
    _tracked,
    joint_deceleration,
)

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
        self._a = _read_only(full)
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
        if pos.size and np.all(np.diff(qpos_of_dof[pos]) == 1):  # then a slice
            self._pos_qpos = slice(int(qpos_of_dof[pos[0]]), int(qpos_of_dof[pos[-1]]) + 1)
        self._all_dofs = pos.size == nv  # then pos is 0..nv-1
        # The viability rows' limits on every dof: -inf/inf (no row) off the limited ones.
        self._lower = np.full(nv, -np.inf)
        self._upper = np.full(nv, np.inf)
        if self.viable:
            self._lower[pos], self._upper[pos] = lower[pos], upper[pos]
        self._open = (np.full(nv, -np.inf), np.full(nv, np.inf))  # passed, never written
        self._has_rows = self.viable and pos.size > 0
        self._share_memo: tuple[float, float] | None = None  # (share given, checked)
        # qpos is the dofs' positions, in order (hinge and slide joints only).
        qpos = self._pos_qpos
        self._q_is_dofs = isinstance(qpos, slice) and qpos == slice(0, nv) == slice(0, model.nq)
        self._shape = (nv,)
        self._box: tuple[float, np.ndarray, np.ndarray] | None = None
        # The last evaluation's rows (see _record): the viable box at row ``_offset``,
        # the acceleration box, the clipped box and the moved mask after it.
        self._rows = np.vstack([np.full(nv, -np.inf), np.full(nv, np.inf)])
        self._offset = 0
        self._clipped = 0
        self._last_box: tuple[float, np.ndarray, int] | None = None  # (dt, rows, row)
        self._qdot_prev = np.zeros(nv)
        self.reset(qdot)

    # ------------------------------------------------------------------ state
    @property
    def acceleration(self) -> np.ndarray:
        """The limits ``a_max`` on every dof, shape (nv,) (``inf``: none; read-only)."""
        return self._a

    @property
    def last_viable(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` of the viable position box of the last evaluation (class docstring)."""
        rows, o = self._rows, self._offset
        return rows[o], rows[o + 1]

    @property
    def last_clipped(self) -> np.ndarray:
        """Dofs whose bound the clip rule moved in the last evaluation (class docstring)."""
        if not self._clipped:
            return _NO_DOFS
        return np.flatnonzero(self._rows[self._offset + 6])

    @property
    def qdot_prev(self) -> np.ndarray:
        """The previous joint velocity the next step's acceleration is measured from (read-only).

        A read-only view of the kept copy (the kernels take the copy itself: numba
        enters a writable array faster).
        """
        view = self._qdot_prev.view()
        view.flags.writeable = False
        return view

    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Start again from the velocity ``qdot`` (default: rest)."""
        if qdot is None:
            self._qdot_prev = np.zeros(self.nv)
            self._box = self._last_box = None
        else:
            self.set_previous_velocity(qdot)

    def set_previous_velocity(self, qdot: np.ndarray) -> None:
        """Record the joint velocity applied over the last step, shape (nv,).

        Raises:
            InvalidParameterError: Wrong shape or not finite.

        """
        if (
            type(qdot) is np.ndarray
            and qdot.dtype == _FLOAT  # not "is": arrays made by numba carry an equal copy
            and qdot.shape == self._shape
            and math.isfinite(sum(qdot.tolist()))  # the usual case, checked cheaply
        ):
            self._qdot_prev = qdot.copy()  # a copy nobody else holds (never written)
        else:
            arr = as_finite_array(qdot, "qdot")
            if arr.shape != (self.nv,):
                raise InvalidParameterError(f"qdot must have shape ({self.nv},), got {arr.shape}")
            self._qdot_prev = arr.astype(float, copy=True)
        self._box = self._last_box = None

    def _keep_step_velocity(self, qdot: np.ndarray) -> None:
        """Keep ``qdot``, the QP controller's own copy of its step's velocity, as the previous one.

        The QP controller's path (:meth:`~bfr_qp.qp.QPController.step`): a float64 array of
        shape (nv,) that no one else holds or writes (the second copy of ``v`` that
        :func:`~bfr_qp.qp.controller.accepted_step` fills beside the step's ``qdot``), and
        finite: every stage's solution passed the check of its finite box and rows
        (:func:`~bfr_qp.qp.fallback.rows_satisfied` fails on a NaN or an infinity) and was
        clipped into that box. Anything else goes through :meth:`set_previous_velocity`,
        its checks and errors.
        """
        self._qdot_prev = qdot
        self._box = self._last_box = None

    # ------------------------------------------------------------------- rows
    def acceleration_box(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``dq_prev -/+ a_max dt^2`` on every dof (``-inf``/``inf`` where unlimited).

        Computed once per previous velocity and ``dt`` (read-only arrays): by the last
        evaluation's kernel when it had this ``dt``.
        """
        box = self._box
        if box is None or box[0] != dt:
            last = self._last_box
            if last is not None and last[0] == dt:
                lo, hi = last[1][last[2]], last[1][last[2] + 1]
            else:
                lo, hi = _acceleration_box(self._qdot_prev, self._a, float(dt))
            box = self._box = (dt, _read_only(lo), _read_only(hi))
        return box[1], box[2]

    def clip(
        self,
        q: np.ndarray,
        dt: float,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
        deceleration: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A displacement box intersected with the viable box, then clipped into the acceleration box.

        One kernel call (:func:`_clipped_box`).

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

        Raises:
            InvalidParameterError: A NaN position or a negative or NaN deceleration on
                a joint with viability rows.

        """
        low = self._open[0] if lb is None else np.ascontiguousarray(lb, dtype=float)
        high = self._open[1] if ub is None else np.ascontiguousarray(ub, dtype=float)
        a = self._a
        if deceleration is not None and self._has_rows:
            a = np.ascontiguousarray(deceleration, dtype=float)
        q_dof = np.ascontiguousarray(q, dtype=float)
        if not self._q_is_dofs:
            q_dof = self._dof_positions(q_dof)
        rows = np.empty((7, self.nv))
        clipped, ok = _clipped_box(
            q_dof, self._lower, self._upper, a, float(dt), low, high, self._qdot_prev, self._a, rows
        )
        if not ok:
            _raise_bad_steps(self._upper - q_dof, q_dof - self._lower, a * dt * dt)
        self._record(rows, 0, clipped, dt)
        return rows[4], rows[5]

    def _clip_tracked(
        self,
        q: np.ndarray,
        dt: float,
        lb: np.ndarray,
        ub: np.ndarray,
        tracked_jacobian: np.ndarray | None,
        share: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`clip` with ``deceleration = joint_deceleration(a, tracked_jacobian, share)``.

        One kernel call (:func:`_tracked_clipped_box`); where its Gram factorisation is not
        safe, or a position is NaN, :func:`bfr_qp.viability.joint_deceleration` and
        :meth:`clip` one after the other (its fallback, its errors).
        """
        q_dof, JA, share = self._clip_inputs(q, tracked_jacobian, share)
        low = np.ascontiguousarray(lb, dtype=float)
        high = np.ascontiguousarray(ub, dtype=float)
        args = (self._lower, self._upper, JA, share, float(dt), low, high, self._qdot_prev)
        rows = np.empty((7, self.nv))
        clipped, ok = _tracked_clipped_box(q_dof, *args, self._a, rows)
        if not ok:
            decel = joint_deceleration(self._a, tracked_jacobian, share)
            return self.clip(q, dt, lb, ub, decel)
        self._record(rows, 0, clipped, dt)
        return rows[4], rows[5]

    def _clip_inputs(
        self, q: np.ndarray, tracked_jacobian: np.ndarray | None, share: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """``(q_dof, JA, share)`` of :func:`_tracked_clipped_box` for :meth:`_clip_tracked`.

        The dofs' positions (:meth:`_dof_positions`), the tracked rows (none when no
        joint has viability rows: the deceleration is not used) and the checked share.
        """
        JA, share = self._tracked_inputs(tracked_jacobian, share)
        q_dof = np.ascontiguousarray(q, dtype=float)
        if not self._q_is_dofs:
            q_dof = self._dof_positions(q_dof)
        return q_dof, JA, share

    def _tracked_inputs(
        self, tracked_jacobian: np.ndarray | None, share: float
    ) -> tuple[np.ndarray, float]:
        """``(JA, share)`` of :meth:`_clip_inputs`: the tracked rows and the checked share.

        No rows when no joint has viability rows (the deceleration is not used); the
        share is checked whenever tracked rows are given (once per value given: a step
        passes the same ``braking_share`` object every time).
        """
        JA = _tracked(tracked_jacobian, self.nv)
        if JA.shape[0]:
            checked = self._share_memo
            if checked is None or checked[0] is not share:  # checked once per value given
                checked = self._share_memo = (share, _checked_share(share))
            share = checked[1]
        else:
            share = 1.0
        if not self._has_rows:
            JA = _tracked(None, self.nv)
        return JA, share

    def _record(self, rows: np.ndarray, offset: int, clipped: int, dt: float) -> None:
        """Keep the boxes of :func:`_clipped_box`'s rows, found at ``rows[offset:offset + 7]``.

        :attr:`last_viable`, :attr:`last_clipped` and :meth:`acceleration_box` read them
        when asked for (``clipped``: how many dofs the clip rule moved).
        """
        self._rows, self._offset, self._clipped = rows, offset, clipped
        self._last_box = (dt, rows, offset + 2)
        self._box = None

    def _dof_positions(self, q: np.ndarray) -> np.ndarray:
        """The positions of the dofs with viability rows, shape (nv,) (0 on the others)."""
        if self._all_dofs:
            return np.ascontiguousarray(q[self._pos_qpos])
        out = np.zeros(self.nv)
        out[self._pos_dofs] = q[self._pos_qpos]
        return out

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


@kernel
def _acceleration_box(
    qdot_prev: np.ndarray, a: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(dq_prev - a dt^2, dq_prev + a dt^2)`` with ``dq_prev = qdot_prev dt`` (a kernel)."""
    box = np.empty((2, a.size))
    _acceleration_rows(qdot_prev, a, dt, box)
    return box[0], box[1]


@kernel
def _acceleration_rows(qdot_prev: np.ndarray, a: np.ndarray, dt: float, box: np.ndarray) -> None:
    """:func:`_acceleration_box` filled into ``box``, shape (2, nv) (a kernel; one loop)."""
    for j in range(a.size):
        c = a[j] * dt * dt
        dq_prev = qdot_prev[j] * dt
        box[0, j] = dq_prev - c
        box[1, j] = dq_prev + c


@kernel
def _clipped_box(
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    deceleration: np.ndarray,
    dt: float,
    low: np.ndarray,
    high: np.ndarray,
    qdot_prev: np.ndarray,
    a: np.ndarray,
    rows: np.ndarray,
) -> tuple[int, bool]:
    """:meth:`AccelerationLimit.clip` on arrays of shape (nv,), filled into ``rows`` (a kernel).

    ``q``, ``lower``, ``upper``: each dof's position and viability limits (``-inf``/``inf``
    where it has none); ``low``, ``high``: the box to intersect; ``a``: the acceleration
    limits. ``rows`` (shape (7, nv)) gets the viable box
    (:func:`bfr_qp.viability.joint_viable_box`), the acceleration box, the clipped box
    and the mask of the dofs the clip rule moved (1.0). Returns ``(clipped, ok)``:
    ``clipped`` counts those dofs; ``ok`` is false for a NaN distance or a negative or
    NaN deceleration.
    """
    ok = _joint_box(q, lower, upper, deceleration, dt, rows[0:2])
    _acceleration_rows(qdot_prev, a, dt, rows[2:4])
    clipped = 0
    for j in range(q.size):
        acc_lo, acc_hi = rows[2, j], rows[3, j]
        lo = max(low[j], rows[0, j])
        hi = min(high[j], rows[1, j])
        moved = hi < acc_lo or lo > acc_hi
        clipped += moved
        rows[4, j] = min(max(lo, acc_lo), acc_hi)
        rows[5, j] = max(min(hi, acc_hi), acc_lo)
        rows[6, j] = 1.0 if moved else 0.0
    return clipped, ok


@kernel
def _tracked_clipped_box(
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    JA: np.ndarray,
    share: float,
    dt: float,
    low: np.ndarray,
    high: np.ndarray,
    qdot_prev: np.ndarray,
    a: np.ndarray,
    rows: np.ndarray,
) -> tuple[int, bool]:
    """:func:`_clipped_box` with the deceleration of the tracked rows ``JA`` (a kernel).

    The deceleration is :func:`bfr_qp.viability.joint_deceleration` of ``JA`` (shape
    (k, nv)) and ``share``, by its Gram factorisation; ``a`` itself when ``k = 0``.
    ``ok`` is false when that factorisation is not safe or :func:`_clipped_box` is not ok
    (``rows`` then not filled).
    """
    if not JA.shape[0]:
        return _clipped_box(q, lower, upper, a, dt, low, high, qdot_prev, a, rows)
    deceleration, ok = _joint_decelerations(JA, a, share)
    if not ok:
        return 0, False
    return _clipped_box(q, lower, upper, deceleration, dt, low, high, qdot_prev, a, rows)


_FLOAT = np.dtype(np.float64)
_NO_DOFS = np.zeros(0, dtype=np.int64)
_NO_DOFS.setflags(write=False)


def _read_only(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr
