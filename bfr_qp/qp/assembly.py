"""Assembly of one step's QP from its mink pieces (docs/conventions.md, section 4; docs/qp.md).

Each piece is asked through its own mink API, as :func:`mink.build_ik` would:

- objective: ``compute_qp_objective`` of the :class:`~bfr_qp.qp.JointLimitObjective`
  (plus the damping and any extra task's ``compute_qp_residual`` / objective);
- equality: ``compute_jacobian`` and ``-gain * compute_error`` of the
  :class:`~bfr_qp.qp.TrackingTask` (mink's ``constraints=`` form), or the same rows
  passed in by a caller that evaluated them (``TrackingTask.displacement_at``);
- inequalities: ``compute_qp_inequalities`` of the :class:`~bfr_qp.qp.RegionLimit`
  (first block) and of every extra limit, as named :class:`RowBlock` s;
- box: ``compute_qp_inequalities`` of limits whose rows are ``+-dq_j <= h`` (mink's
  ``ConfigurationLimit`` and ``VelocityLimit``), read into ``lb <= dq <= ub``
  (:class:`JointBox`): identical rows, fewer general constraints for the solver.

The result, a :class:`StepProblem`, is in displacement units (``dq``); the fallback chain
(:mod:`bfr_qp.qp.fallback`) turns it into the velocity-unit problems it solves.

Extension points: a further inequality (e.g. an acceleration limit's viability rows) is
one more :class:`RowBlock` (any ``mink.Limit`` in ``extra_limits``, or appended by a
subclass's :meth:`ProblemAssembler.row_blocks`); a further box (e.g. an acceleration
limit's ``|dq - qdot_prev dt| <= a_max dt^2``) is one more :class:`JointBox` part.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TypeGuard

import mink
import numpy as np

from ..compiled import kernel
from ..deviation import Deviation
from ..exceptions import InvalidParameterError
from ..joint_limits import JointLimitPotential, joint_limit_gradient
from ..viability import _maximum, _minimum
from .acceleration_limit import _NO_DOFS, AccelerationLimit, _read_only, _tracked_clipped_box
from .region_limit import RegionLimit
from .secondary_task import JointLimitObjective
from .tracking_task import TrackingTask, tracked_rows

UNBOUNDED = 1e7
"""Box entry standing for "no bound" (finite for every solver)."""

_EMPTY = np.empty  # called with kept shape tuples on the hot path
_NONE_CLIPPED = np.zeros(0, dtype=int)  # Box.clipped of a box no clip rule moved (shared)
_NONE_CLIPPED.setflags(write=False)
# objective_and_clipped_box's tracked-row inputs when it forms no b (no tracked rows).
_NO_TRACKED_ROWS = (
    np.zeros(6),
    np.zeros(6),
    np.zeros(0, dtype=np.int64),
    np.zeros(0),
    1.0,
    0.0,
    np.zeros(0),
)


@dataclass(slots=True)
class RowBlock:
    """Named rows ``G dq <= h`` of one limit (``name`` as in active-constraint reports)."""

    name: str
    G: np.ndarray
    h: np.ndarray


@dataclass(slots=True)
class Box:
    """``lb <= dq <= ub`` and the named parts it was intersected from."""

    lb: np.ndarray
    ub: np.ndarray
    parts: Mapping[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    clipped: np.ndarray = field(default_factory=lambda: _NONE_CLIPPED)
    """Joints whose box the acceleration limit's clip rule moved (see :class:`JointBox`)."""


@dataclass(slots=True)
class StepProblem:
    """One step's QP in displacement units: ``min 1/2 dq'H dq + c'dq`` subject to the rows.

    Its arrays are read, never written, by the fallback chain and the solvers (``H`` is
    shared by every step without extra tasks, see
    :meth:`ProblemAssembler.objective_terms`).

    Attributes:
        H, c: Objective.
        blocks: Inequality blocks; the region block (if any) first.
        n_region: Number of region rows (rows ``0..n_region-1`` of the stacked ``G``).
        A, b: Tracked rows ``A dq = b`` (``None`` without tracked axis).
        box: Joint box.
        dt: Step length, s.

    """

    H: np.ndarray
    c: np.ndarray
    blocks: list[RowBlock]
    n_region: int
    A: np.ndarray | None
    b: np.ndarray | None
    box: Box
    dt: float

    def stacked_inequalities(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """All blocks as one ``(G, h)``, or ``(None, None)``."""
        if not self.blocks:
            return None, None
        if len(self.blocks) == 1:
            return self.blocks[0].G, self.blocks[0].h
        return (
            np.vstack([blk.G for blk in self.blocks]),
            np.concatenate([blk.h for blk in self.blocks]),
        )


class BoxRows:
    """Reads rows ``G dq <= h`` that each bound one joint (``+-dq_j <= h``) as a box.

    The rows' structure (which joint, which side) is read from ``G`` once and reused
    while ``G`` keeps its shape (mink's joint limits build the same ``G`` every call).

    Args:
        nv: Dimension of ``dq``.

    """

    def __init__(self, nv: int):
        self.nv = nv
        self._shape: tuple[int, ...] | None = None
        self._structure: tuple[np.ndarray, ...] = ()

    def __call__(self, constraint: mink.Constraint) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` equivalent to ``constraint`` (``+-UNBOUNDED`` where it says nothing).

        Raises:
            InvalidParameterError: A row is not ``+-1`` on a single joint.

        """
        lb = np.full(self.nv, -UNBOUNDED)
        ub = np.full(self.nv, UNBOUNDED)
        if constraint.inactive:
            return lb, ub
        G, h = constraint.G, constraint.h
        assert G is not None and h is not None
        if G.shape != self._shape:
            self._structure = self._read(G)
            self._shape = G.shape
        up_rows, up_cols, down_rows, down_cols = self._structure
        ub[up_cols] = h[up_rows]
        lb[down_cols] = -h[down_rows]
        return lb, ub

    @staticmethod
    def _read(G: np.ndarray) -> tuple[np.ndarray, ...]:
        rows, cols = np.nonzero(G)
        sign = G[rows, cols]
        if rows.size != G.shape[0] or np.any(np.abs(sign) != 1.0):
            raise InvalidParameterError("a joint box needs rows of the form +-dq_j <= h")
        up, down = sign > 0.0, sign < 0.0
        if np.unique(cols[up]).size != up.sum() or np.unique(cols[down]).size != down.sum():
            raise InvalidParameterError("a joint box needs at most one row per joint and side")
        return rows[up], cols[up], rows[down], cols[down]


class JointBox:
    """The joint position, velocity (and acceleration) limits as one box on ``dq``.

    Reads the rows of mink's ``ConfigurationLimit`` and ``VelocityLimit`` through their
    ``compute_qp_inequalities`` (the velocity rows, which depend only on ``dt``, once
    per ``dt``). For a model of hinge and slide joints only (``nq == nv``), where
    mink's configuration difference is a plain subtraction, the position rows are
    evaluated as mink defines them, ``gain (lower - q) <= dq <= gain (upper - q)`` on
    the limit's ``indices``, without the general call (about 85 us per step on a Panda;
    the test suite checks both give the same box). Where a joint is so far beyond its position limit that both cannot
    hold, the position side is clipped to the velocity bound (move back at full speed):
    the velocity part is physical and always wins.

    With an :class:`~bfr_qp.qp.AccelerationLimit` the box is then intersected with the
    viable position box (parts ``joint_viability``; the deceleration each joint counts on
    is :func:`bfr_qp.viability.joint_deceleration` of the tracked rows) and clipped into
    the acceleration box (part ``joint_acceleration``): acceleration > velocity >
    position, the box is never empty (docs/theory.md, section 9); ``Box.clipped`` lists
    the joints where the clip rule moved it. For the direct position rows all of this
    is one kernel call (:func:`clipped_joint_box`), and the parts are views of its rows
    made when read.

    Args:
        configuration_limit: mink position limit (hinge and slide joints).
        velocity_limit: mink velocity limit, or ``None``.
        acceleration_limit: Acceleration limit with its previous velocity, or ``None``.
        braking_share: Share of the deceleration counted on with tracked rows, ``(0, 1]``.

    """

    def __init__(
        self,
        configuration_limit: mink.ConfigurationLimit,
        velocity_limit: mink.VelocityLimit | None,
        acceleration_limit: AccelerationLimit | None = None,
        braking_share: float = 0.5,
    ):
        self.configuration_limit = configuration_limit
        self.velocity_limit = velocity_limit
        self.acceleration_limit = acceleration_limit
        self.braking_share = braking_share
        self.nv = configuration_limit.model.nv
        self._position_rows = BoxRows(self.nv)
        self._velocity_rows = BoxRows(self.nv)
        self._velocity: tuple[float, np.ndarray, np.ndarray] | None = None
        model = configuration_limit.model
        self._direct = model.nq == model.nv and configuration_limit.projection_matrix is not None
        if self._direct:
            idx = np.asarray(configuration_limit.indices, dtype=int)
            self._idx = idx
            self._lower = configuration_limit.lower[idx].copy()
            self._upper = configuration_limit.upper[idx].copy()
        # "No bound" on every joint: the velocity part position_part intersects with.
        self._free = (np.full(self.nv, -UNBOUNDED), np.full(self.nv, UNBOUNDED))
        # The direct kernels' table of limits (limit_table) for the last velocity part.
        self._table: tuple[np.ndarray, np.ndarray] | None = None
        self._shapes = ((4, self.nv), (11, self.nv))  # of joint_box's and clipped_joint_box's rows

    def limit_table(self, vel_lb: np.ndarray, vel_ub: np.ndarray) -> np.ndarray:
        """The limits :func:`joint_box` and :func:`clipped_joint_box` read, as one array.

        Rows: the position limits ``lower``, ``upper`` (``-inf``/``inf`` off the limited
        joints), 1.0 on the limited joints (mink's ``indices``, else 0.0), the velocity box
        ``vel_lb``, ``vel_ub``; with an acceleration limit also its viability limits and
        ``a_max`` (:class:`~bfr_qp.qp.AccelerationLimit`), shape (8, nv), else (5, nv).
        Only for a direct box (``nq == nv``, position rows).
        """
        acc = self.acceleration_limit
        table = np.empty((5 if acc is None else 8, self.nv))
        table[0], table[1], table[2] = -np.inf, np.inf, 0.0
        table[0, self._idx], table[1, self._idx], table[2, self._idx] = (
            self._lower,
            self._upper,
            1.0,
        )
        table[3], table[4] = vel_lb, vel_ub
        if acc is not None:
            table[5], table[6], table[7] = acc._lower, acc._upper, acc._a
        return table

    def _limits(self, vel_lb: np.ndarray, vel_ub: np.ndarray) -> np.ndarray:
        """:meth:`limit_table` of this velocity part, built once per velocity part."""
        memo = self._table
        if memo is None or memo[0] is not vel_lb:
            memo = self._table = (vel_lb, self.limit_table(vel_lb, vel_ub))
        return memo[1]

    def position_part(
        self, configuration: mink.Configuration, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` of the position limit at the configuration's ``q``."""
        limit = self.configuration_limit
        if not self._direct:
            return self._position_rows(limit.compute_qp_inequalities(configuration, dt))
        box = np.empty((4, self.nv))
        table = self.limit_table(*self._free)
        joint_box(configuration.data.qpos, table, limit.gain, box)
        return box[2], box[3]

    def velocity_part(
        self, configuration: mink.Configuration, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` of the velocity limit for a step ``dt``."""
        if self._velocity is None or self._velocity[0] != dt:
            if self.velocity_limit is None:
                lb, ub = np.full(self.nv, -UNBOUNDED), np.full(self.nv, UNBOUNDED)
            else:
                lb, ub = self._velocity_rows(
                    self.velocity_limit.compute_qp_inequalities(configuration, dt)
                )
            self._velocity = (dt, lb, ub)
        return self._velocity[1], self._velocity[2]

    def compute(
        self,
        configuration: mink.Configuration,
        dt: float,
        tracked_jacobian: np.ndarray | None = None,
    ) -> Box:
        """Box at the configuration's ``q``; parts ``joint_position``, ``joint_velocity``.

        With an acceleration limit also ``joint_viability`` and ``joint_acceleration``;
        ``tracked_jacobian`` (the hard tracked rows) sets the deceleration the joint
        viability counts on.
        """
        vel_lb, vel_ub = self.velocity_part(configuration, dt)
        acc = self.acceleration_limit
        if self._direct:
            table = self._limits(vel_lb, vel_ub)
            if acc is not None:
                return self._clipped(configuration, dt, table, vel_lb, vel_ub, tracked_jacobian)
            box = _EMPTY(self._shapes[0])
            joint_box(configuration.data.qpos, table, self.configuration_limit.gain, box)
            return Box(box[0], box[1], _JointBoxParts(box, vel_lb, vel_ub))  # parts when read
        pos_lb, pos_ub = self.position_part(configuration, dt)
        lb, ub = box_intersection(pos_lb, pos_ub, vel_lb, vel_ub)
        parts = {"joint_position": (pos_lb, pos_ub), "joint_velocity": (vel_lb, vel_ub)}
        if acc is None:
            return Box(lb, ub, parts)
        lb, ub = acc._clip_tracked(
            configuration.q, dt, lb, ub, tracked_jacobian, self.braking_share
        )
        parts["joint_viability"] = acc.last_viable
        parts["joint_acceleration"] = acc.acceleration_box(dt)
        return Box(lb, ub, parts, acc.last_clipped)

    def _clipped(
        self,
        configuration: mink.Configuration,
        dt: float,
        table: np.ndarray,
        vel_lb: np.ndarray,
        vel_ub: np.ndarray,
        tracked_jacobian: np.ndarray | None,
    ) -> Box:
        """:meth:`compute` of a direct box with an acceleration limit: one kernel call.

        :func:`clipped_joint_box` fills the position, velocity and clipped boxes in one
        array, which the box's parts read when asked for (:class:`_JointBoxParts`); where
        its Gram factorisation is not safe (or a position is not finite) the clip is
        :meth:`~bfr_qp.qp.AccelerationLimit._clip_tracked`'s, with its fallback and errors
        (:meth:`_clipped_box`).
        """
        acc = self.acceleration_limit
        assert acc is not None
        qpos = configuration.data.qpos
        JA, share = acc._tracked_inputs(tracked_jacobian, self.braking_share)
        out = _EMPTY(self._shapes[1])
        gain = self.configuration_limit.gain
        clipped = clipped_joint_box(qpos, table, JA, acc._qdot_prev, gain, share, float(dt), out)
        return self._clipped_box(qpos, dt, out, clipped, tracked_jacobian, vel_lb, vel_ub)

    def _clipped_box(
        self,
        qpos: np.ndarray,
        dt: float,
        out: np.ndarray,
        clipped: int,
        tracked_jacobian: np.ndarray | None,
        vel_lb: np.ndarray,
        vel_ub: np.ndarray,
    ) -> Box:
        """The :class:`Box` of :func:`clipped_joint_box`'s rows ``out`` and its result ``clipped``.

        ``clipped < 0`` (the kernel was not ok): the clip is
        :meth:`~bfr_qp.qp.AccelerationLimit._clip_tracked`'s, into ``out[4:]``.
        """
        acc = self.acceleration_limit
        assert acc is not None
        if clipped < 0:
            acc._clip_tracked(qpos, dt, out[0], out[1], tracked_jacobian, self.braking_share)
            out[4:] = acc._rows[acc._offset : acc._offset + 7]
            clipped = acc._clipped
        acc._record(out, 4, clipped, dt)
        moved = _NO_DOFS if not clipped else np.flatnonzero(out[10])
        return Box(out[8], out[9], _JointBoxParts(out, vel_lb, vel_ub), moved)


class _JointBoxParts(Mapping[str, tuple[np.ndarray, np.ndarray]]):
    """:attr:`Box.parts` of a direct :class:`JointBox`: views of its rows, made when read.

    The rows of :func:`joint_box` (parts ``joint_position``, ``joint_velocity``) or of
    :func:`clipped_joint_box` (also ``joint_viability`` and ``joint_acceleration``, the
    latter as read-only views, as :meth:`~bfr_qp.qp.AccelerationLimit.acceleration_box`
    gives it).
    """

    __slots__ = ("_rows", "_velocity", "_keys")
    _ROWS = {"joint_position": 2, "joint_velocity": -1, "joint_viability": 4}
    _KEYS = ("joint_position", "joint_velocity", "joint_viability", "joint_acceleration")

    def __init__(self, rows: np.ndarray, vel_lb: np.ndarray, vel_ub: np.ndarray):
        self._rows = rows
        self._velocity = (vel_lb, vel_ub)
        self._keys = self._KEYS if rows.shape[0] > 4 else self._KEYS[:2]

    def __getitem__(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        if key not in self._keys:
            raise KeyError(key)
        if key == "joint_acceleration":
            return _read_only(self._rows[6]), _read_only(self._rows[7])
        row = self._ROWS[key]
        if row < 0:
            return self._velocity
        return self._rows[row], self._rows[row + 1]

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)


@kernel
def clipped_joint_box(
    qpos: np.ndarray,
    table: np.ndarray,
    JA: np.ndarray,
    qdot_prev: np.ndarray,
    gain: float,
    share: float,
    dt: float,
    out: np.ndarray,
) -> int:
    """:func:`joint_box`, then the acceleration limit's clip of it, into ``out`` (a kernel).

    ``table`` is :meth:`JointBox.limit_table` with an acceleration limit (shape (8, nv)).
    ``out`` (shape (11, nv)) gets :func:`joint_box`'s rows (``lb``, ``ub``, ``pos_lb``,
    ``pos_ub``), then those of
    :func:`~bfr_qp.qp.acceleration_limit._tracked_clipped_box` of that box (the viable
    box, the acceleration box, the clipped box and the moved mask) at the dofs'
    positions ``qpos`` (``nq == nv``: dof ``j`` is ``qpos[j]``), with the tracked rows
    ``JA``, ``share``, the previous velocity and the table's viability limits and
    ``a_max``. Returns how many dofs the clip rule moved, or -1 when that kernel is not
    ok (a position that is not finite on a dof without viability rows gives -1 too;
    ``out[4:]`` then not filled).
    """
    joint_box(qpos, table, gain, out[0:4])
    clipped, ok = _tracked_clipped_box(
        qpos, table[5], table[6], JA, share, dt, out[0], out[1], qdot_prev, table[7], out[4:11]
    )
    return clipped if ok else -1


@kernel
def joint_box(qpos: np.ndarray, table: np.ndarray, gain: float, out: np.ndarray) -> None:
    """The box of the position and velocity limits (hinge and slide joints, ``nq == nv``).

    The position rows are mink's ``ConfigurationLimit``'s,
    ``gain (lower - q) <= dq <= gain (upper - q)`` on the limited joints (``table``'s
    rows 0-2, :meth:`JointBox.limit_table`), ``+-UNBOUNDED`` elsewhere; the box is their
    :func:`box_intersection` with the velocity box (rows 3, 4). Fills ``out``, shape
    (4, nv), with ``lb``, ``ub``, ``pos_lb``, ``pos_ub``.
    """
    for j in range(table.shape[1]):
        if table[2, j] > 0.0:
            out[2, j] = gain * (table[0, j] - qpos[j])
            out[3, j] = gain * (table[1, j] - qpos[j])
        else:
            out[2, j] = -UNBOUNDED
            out[3, j] = UNBOUNDED
    _box_intersection(out[2], out[3], table[3], table[4], out)


@kernel
def box_intersection(
    pos_lb: np.ndarray, pos_ub: np.ndarray, vel_lb: np.ndarray, vel_ub: np.ndarray
) -> np.ndarray:
    """``[min(max(pos_lb, vel_lb), vel_ub), max(min(pos_ub, vel_ub), vel_lb)]``, shape (2, nv).

    The position box clipped into the velocity box: never empty, the velocity part wins
    (:class:`JointBox`).
    """
    out = np.empty((2, vel_lb.size))
    _box_intersection(pos_lb, pos_ub, vel_lb, vel_ub, out)
    return out


@kernel
def _box_intersection(
    pos_lb: np.ndarray, pos_ub: np.ndarray, vel_lb: np.ndarray, vel_ub: np.ndarray, out: np.ndarray
) -> None:
    """:func:`box_intersection` filled into ``out[0:2]`` (a kernel).

    numpy's ``minimum`` and ``maximum`` entry by entry (NaN kept), in one loop.
    """
    for j in range(vel_lb.size):
        lo, hi = vel_lb[j], vel_ub[j]
        out[0, j] = _minimum(_maximum(pos_lb[j], lo), hi)
        out[1, j] = _maximum(_minimum(pos_ub[j], hi), lo)


class ProblemAssembler:
    """Builds each step's :class:`StepProblem` from the controller's mink pieces.

    Args:
        objective: Secondary objective ``1/2 |dq - qdot_n dt|^2_W``.
        tracking: Tracked rows (``None`` without tracked axis).
        region_limit: Region rows.
        joint_box: Joint position and velocity box.
        damping: Levenberg-Marquardt damping on the Hessian's diagonal.
        extra_tasks: Further mink tasks (costs).
        extra_limits: Further mink limits (rows).

    """

    def __init__(
        self,
        objective: JointLimitObjective,
        tracking: TrackingTask | None,
        region_limit: RegionLimit,
        joint_box: JointBox,
        damping: float,
        extra_tasks: Sequence[mink.tasks.BaseTask] = (),
        extra_limits: Sequence[mink.Limit] = (),
    ):
        self.objective = objective
        self.tracking = tracking
        self.region_limit = region_limit
        self.joint_box = joint_box
        self.damping = damping
        self.extra_tasks = tuple(extra_tasks)
        self.extra_limits = tuple(extra_limits)
        self._hessian: tuple | None = None  # W, damping, H, whether W = I
        self._qpos: tuple | None = None  # (MjData, its qpos view), kept: _objective_and_box

    def assemble(
        self,
        configuration: mink.Configuration,
        dt: float,
        region: mink.Constraint | None = None,
        tracked: tuple[np.ndarray, np.ndarray | None] | None = None,
        tracked_at: tuple[Deviation, np.ndarray] | None = None,
    ) -> StepProblem:
        """The QP at the configuration's ``q`` (pieces' times and ``dt`` already set).

        Args:
            configuration: mink configuration, forward kinematics up to date.
            dt: Step length, s.
            region: The region rows, if the caller built them (``RegionLimit.rows_at``);
                default: ``region_limit.compute_qp_inequalities``.
            tracked: The tracked rows ``(A, b)``, if the caller built them
                (``TrackingTask.displacement_at``); default: the tracking task's
                ``compute_jacobian`` and ``-gain * compute_error``.
            tracked_at: ``(deviation, rate)``: ``b`` is formed here, as
                ``TrackingTask.displacement_at(deviation, rate)`` (in the objective's and
                box's kernel call where that applies), and ``tracked`` gives ``A`` alone.

        """
        if region is not None and region.G is not None and not self.extra_limits:
            assert region.h is not None  # the region rows alone (row_blocks' result)
            blocks, n_region = [RowBlock("region", region.G, region.h)], region.h.size
        else:
            blocks = self.row_blocks(configuration, dt, region)
            n_region = blocks[0].h.size if blocks and blocks[0].name == "region" else 0
        A = b = None
        if tracked is not None:
            A, b = tracked
        elif self.tracking is not None:
            A = self.tracking.compute_jacobian(configuration)
            b = -self.tracking.gain * self.tracking.compute_error(configuration)
        fused = self._objective_and_box(configuration, dt, A, tracked_at)
        if fused is None:
            H, c = self.objective_terms(configuration)
            box = self.joint_box.compute(configuration, dt, A)
            if tracked_at is not None and self.tracking is not None:
                b = self.tracking.displacement_at(*tracked_at)
        else:
            H, c, box, b_at = fused
            if tracked_at is not None:
                b = b_at
        return StepProblem(H, c, blocks, n_region, A, b, box, dt)

    def _objective_and_box(
        self,
        configuration: mink.Configuration,
        dt: float,
        A: np.ndarray | None,
        tracked_at: tuple[Deviation, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, Box, np.ndarray | None] | None:
        """:meth:`objective_terms` and ``joint_box.compute`` by one kernel call, where it applies.

        The common case of the default QP: no extra tasks, ``W = I`` (``c`` is
        :meth:`~bfr_qp.qp.JointLimitObjective.negative_target` of the joint-limit
        potential), a direct box, and float64 arrays of the model's shape.
        :func:`objective_and_clipped_box` (with an acceleration limit) or
        :func:`objective_and_joint_box` (without) fills ``c`` and the box's rows;
        the same numbers as the two calls (one kernel entry fewer a step), and with
        ``tracked_at`` also the tracked rows' ``b`` (:func:`~bfr_qp.qp.tracking_task.tracked_rows`
        as ``TrackingTask.displacement_at`` calls it; ``None`` without it). ``None``
        otherwise: the caller makes the separate calls, with their checks and errors.
        """
        memo, objective, joint_box = self._hessian, self.objective, self.joint_box
        acc, potential = joint_box.acceleration_limit, objective.potential
        if (
            self.extra_tasks
            or memo is None
            or memo[0] is not objective.weight
            or memo[1] != self.damping
            or not memo[3]
            or not joint_box._direct
            or type(potential) is not JointLimitPotential
            or objective.dt is None
        ):
            return None
        gain = objective.kn if objective.gains is None else objective.gains
        data, view = configuration.data, self._qpos
        if view is None or view[0] is not data:  # MjData.qpos makes a new view at each read
            view = self._qpos = (data, data.qpos)
        q = view[1]
        shape = potential._shape
        if not (_float_vector(q, shape) and _float_vector(gain, shape)):
            return None
        vel_lb, vel_ub = joint_box.velocity_part(configuration, dt)
        table = joint_box._limits(vel_lb, vel_ub)
        task, b = self.tracking, None
        rows = _NO_TRACKED_ROWS
        if tracked_at is not None and task is not None:
            b = _EMPTY(task.k)
            dev, rate = tracked_at
            rows = (dev.delta, rate, task._axes_int, task._kp_ratio, task.kp_ref, -task.gain, b)
        indices, middle, hw2 = potential.indices, potential.middle, potential._half_width_squared
        c, sdt = _EMPTY(potential.nv), float(objective.dt)
        limit_gain = joint_box.configuration_limit.gain
        if acc is None:
            box = _EMPTY(joint_box._shapes[0])
            args = (q, indices, middle, hw2, gain, sdt, table, limit_gain, c, box)
            objective_and_joint_box(*args, *rows)
            return memo[2], c, Box(box[0], box[1], _JointBoxParts(box, vel_lb, vel_ub)), b
        JA, share = acc._tracked_inputs(A, joint_box.braking_share)
        out = _EMPTY(joint_box._shapes[1])
        clipped = objective_and_clipped_box(
            q,
            indices,
            middle,
            hw2,
            gain,
            sdt,
            table,
            JA,
            acc._qdot_prev,
            limit_gain,
            share,
            float(dt),
            c,
            out,
            *rows,
        )
        return memo[2], c, joint_box._clipped_box(q, dt, out, clipped, A, vel_lb, vel_ub), b

    def objective_terms(self, configuration: mink.Configuration) -> tuple[np.ndarray, np.ndarray]:
        """``(H, c)``: the secondary objective, the damping, then every extra task.

        Without extra tasks ``H = W + damping I`` does not change between steps: it is
        built once (again when ``W`` or the damping is replaced) and shared by the
        steps, which never write to it; ``c = -W qdot_n dt`` is
        :meth:`~bfr_qp.qp.JointLimitObjective.compute_qp_objective`'s.
        """
        if not self.extra_tasks:
            W = self.objective.weight
            memo = self._hessian
            if memo is None or memo[0] is not W or memo[1] != self.damping:
                H = W.copy()
                H.flat[:: H.shape[0] + 1] += self.damping
                identity = bool(np.array_equal(W, np.eye(W.shape[0])))
                memo = self._hessian = (W, self.damping, H, identity)
            if memo[3]:  # W = I: W @ target is target exactly (one product 1 * t_j per entry)
                return memo[2], self.objective.negative_target(configuration.data.qpos)
            target = self.objective.target_displacement(configuration.data.qpos)
            return memo[2], -W.dot(target)
        H, c = self.objective.compute_qp_objective(configuration)
        nv = H.shape[0]
        H.flat[:: nv + 1] += self.damping
        for task in self.extra_tasks:
            residual = task.compute_qp_residual(configuration)
            if residual is None:
                Ht, ct = task.compute_qp_objective(configuration)
                H = H + Ht
                c = c + ct
            else:
                Wj, We, mu = residual
                H = H + Wj.T @ Wj
                if mu:
                    H = H + mu * np.eye(nv)
                c = c - We @ Wj
        return H, c

    def resolved(
        self, problem: StepProblem, region: mink.Constraint, b: np.ndarray | None
    ) -> StepProblem:
        """``problem`` with new region rows and tracked right-hand side ``b``; the rest reused.

        A step solved again from the same state (the landing check of
        :class:`~bfr_qp.qp.QPController`) changes only what its prediction error enters:
        the objective, the tracked rows' Jacobian, the joint box and the extra limits'
        rows are those of ``problem``.
        """
        blocks = list(problem.blocks)
        if blocks and blocks[0].name == "region":  # the region block is always the first
            del blocks[0]
        region_block = _region_block(region)
        n_region = 0
        if region_block is not None:
            blocks.insert(0, region_block)
            n_region = region_block.h.size
        p = problem
        return StepProblem(p.H, p.c, blocks, n_region, p.A, b, p.box, p.dt)

    def row_blocks(
        self,
        configuration: mink.Configuration,
        dt: float,
        region: mink.Constraint | None = None,
    ) -> list[RowBlock]:
        """The region rows, then each extra limit's rows (inactive ones left out)."""
        if region is None:
            region = self.region_limit.compute_qp_inequalities(configuration, dt)
        region_block = _region_block(region)
        blocks = [] if region_block is None else [region_block]
        for k, limit in enumerate(self.extra_limits):
            ineq = limit.compute_qp_inequalities(configuration, dt)
            if not ineq.inactive:
                assert ineq.G is not None and ineq.h is not None
                blocks.append(RowBlock(f"extra_limits[{k}]", ineq.G, ineq.h))
        return blocks


def _region_block(region: mink.Constraint) -> RowBlock | None:
    """The region rows as the block ``"region"`` (``None`` when inactive)."""
    if region.inactive:
        return None
    assert region.G is not None and region.h is not None
    return RowBlock("region", region.G, region.h)


_FLOAT = np.dtype(np.float64)


def _float_vector(value: object, shape: tuple[int]) -> TypeGuard[np.ndarray]:
    """Whether ``value`` is a float64 array of ``shape`` (the kernels' inputs as they are).

    The dtype is tested by identity with numpy's native float64 descriptor (the one
    every float64 array made here carries; any other goes the separate calls' way).
    """
    return type(value) is np.ndarray and value.dtype is _FLOAT and value.shape == shape


@kernel
def objective_and_clipped_box(
    q: np.ndarray,
    indices: np.ndarray,
    middle: np.ndarray,
    half_width_squared: np.ndarray,
    gain: np.ndarray,
    scale_dt: float,
    table: np.ndarray,
    JA: np.ndarray,
    qdot_prev: np.ndarray,
    limit_gain: float,
    share: float,
    dt: float,
    c: np.ndarray,
    out: np.ndarray,
    delta: np.ndarray,
    rate: np.ndarray,
    axes: np.ndarray,
    ratio: np.ndarray,
    kp_ref: float,
    scale: float,
    b: np.ndarray,
) -> int:
    """The objective's ``c``, the clipped joint box and the tracked ``b`` in one call (a kernel).

    :func:`~bfr_qp.joint_limits.joint_limit_gradient` of ``q`` (the joint-limit
    potential's ``indices``, ``middle``, ``half_width_squared``, times ``gain`` and
    ``scale_dt``) into ``c``: ``k_n grad H dt``, the linear term ``-W qdot_n dt`` when
    ``W = I`` (:meth:`~bfr_qp.qp.JointLimitObjective.negative_target`); then
    :func:`clipped_joint_box` of ``q`` with the rest into ``out``, whose result it
    returns (both read the same configuration, ``nq == nv``); then
    :func:`~bfr_qp.qp.tracking_task.tracked_rows` of ``delta``, ``rate``, ``axes``,
    ``ratio``, ``kp_ref``, ``scale`` into ``b`` (nothing for empty ``axes``).
    """
    joint_limit_gradient(q, indices, middle, half_width_squared, gain, scale_dt, c)
    clipped = clipped_joint_box(q, table, JA, qdot_prev, limit_gain, share, dt, out)
    tracked_rows(delta, rate, axes, ratio, kp_ref, scale, b)
    return clipped


@kernel
def objective_and_joint_box(
    q: np.ndarray,
    indices: np.ndarray,
    middle: np.ndarray,
    half_width_squared: np.ndarray,
    gain: np.ndarray,
    scale_dt: float,
    table: np.ndarray,
    limit_gain: float,
    c: np.ndarray,
    out: np.ndarray,
    delta: np.ndarray,
    rate: np.ndarray,
    axes: np.ndarray,
    ratio: np.ndarray,
    kp_ref: float,
    scale: float,
    b: np.ndarray,
) -> None:
    """:func:`objective_and_clipped_box` without acceleration limits (a kernel).

    :func:`~bfr_qp.joint_limits.joint_limit_gradient` into ``c``, :func:`joint_box` of
    ``q`` (``table`` of shape (5, nv)) into ``out`` (shape (4, nv)), then
    :func:`~bfr_qp.qp.tracking_task.tracked_rows` into ``b``.
    """
    joint_limit_gradient(q, indices, middle, half_width_squared, gain, scale_dt, c)
    joint_box(q, table, limit_gain, out)
    tracked_rows(delta, rate, axes, ratio, kp_ref, scale, b)
