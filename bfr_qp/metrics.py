"""Metrics of one closed-loop run (docs/conventions.md, section 5), computed from a :class:`Trajectory`.

Every number is computed from the trajectory's recorded ``delta`` (the one deviation
implementation of docs/conventions.md, section 1; nothing here recomputes it), its configurations
``q`` (through :class:`~bfr_qp.joint_limits.JointLimitPotential` for ``H`` and the
margins ``mu``), its joint velocities and its step times.

* Bound use, per bounded axis ``i``: ``r_i(t) = delta_i / hi_i`` if ``delta_i >= 0``
  else ``delta_i / lo_i`` (1.0 = on the bound); reported are ``max_t r_i``, the number
  of samples with ``r_i > 1 + 1e-6`` and the worst excess ``max_t max(delta_i - hi_i,
  lo_i - delta_i, 0)`` in the axis' units (m or rad).
* Tracking, over the tracked axes: max and RMS over time of ``|delta_p|`` (m, norm of
  the tracked position components) and ``|delta_r|`` (rad, tracked rotation components).
* Joint-limit proximity: ``min_t min_j mu_j``, the time mean of ``H(q)``, the samples
  with any joint beyond its limit, the samples (and the time, samples x dt) with some
  ``mu_j < NEAR_LIMIT_MARGIN`` (0.05: within 5 % of a joint's range of a limit), and,
  against a classic run, the ratio ``min mu / min mu_classic`` and the reductions
  ``1 - mean H / mean H_classic`` and ``1 - (0.5 - min mu) / (0.5 - min mu_classic)``
  (the last barely moves near a limit: docs/comparison.md, "Reading the proximity
  measures").
* Effort and cost: peak ``|qdot_j|`` and the step time's median and 95th percentile.
* Executability (:func:`motion_rates`, :func:`motion_limits`): the joint acceleration
  ``(qdot_k - qdot_(k-1)) / dt`` and jerk ``(qddot_k - qddot_(k-1)) / dt`` of the applied
  commands, the robot starting at rest (``qdot_(-1) = 0``, ``qddot_(-1) = 0``: the jump of
  the first command counts); peaks raw and as ratios to the robot's limits, and the steps
  over each limit.

Example:
    >>> from bfr_qp import metrics  # doctest: +SKIP
    >>> m = metrics.compute_metrics(trajectory, robot.model, region=region, path=path)
    >>> m["bounds"]["worst_ratio"], m["joints"]["min_margin"]  # doctest: +SKIP

"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from ._validation import as_positive_float
from .coordinates import coordinate_bounds, coordinate_names, coordinate_values
from .exceptions import InvalidParameterError
from .joint_limits import JointLimitPotential
from .paths import NominalPath
from .region import AXIS_NAMES, AxisKind, Region, RegionBounds
from .simulation import Trajectory, check_trajectory_model

#: Relative tolerance above which a bound ratio counts as outside the region (docs/conventions.md, section 5).
BOUND_TOLERANCE = 1e-6

#: Normalised joint margin below which a sample counts as near a joint limit
#: (``mu_j < 0.05``: within 5 % of the joint's range of a limit; docs/conventions.md, section 5).
NEAR_LIMIT_MARGIN = 0.05

__all__ = [
    "BOUND_TOLERANCE",
    "NEAR_LIMIT_MARGIN",
    "bound_ratios",
    "bound_use",
    "compute_metrics",
    "coordinate_bound_use",
    "coordinate_bounds_series",
    "effort",
    "joint_proximity",
    "mean_potential_reduction",
    "margin_ratio",
    "margin_reduction",
    "motion_limits",
    "motion_rates",
    "physics_metrics",
    "rate_limit_use",
    "reductions",
    "region_bounds_series",
    "torque_use",
    "step_time_stats",
    "tilt_cone_use",
    "tracking",
]


def region_bounds_series(
    region: Region, t: np.ndarray, path: NominalPath | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` of ``region`` at every time of ``t``, shape (N, 6) each.

    Args:
        region: Region A.
        t: Sample times, s.
        path: Path whose parameter ``s(t)`` feeds a time-varying ``region``.

    Returns:
        The lower and upper bounds at each sample (at its ``t`` and ``s(t)``).

    Raises:
        InvalidParameterError: A time-varying ``region`` without its ``path``.

    """
    if not region.is_time_varying:
        b = region.bounds()
        return np.tile(b.lo, (len(t), 1)), np.tile(b.hi, (len(t), 1))
    lo = np.empty((len(t), 6))
    hi = np.empty((len(t), 6))
    for k, b in enumerate(_bounds_at_samples(region, t, path)):
        lo[k], hi[k] = b.lo, b.hi
    return lo, hi


def _bounds_at_samples(region: Region, t: np.ndarray, path: NominalPath | None) -> list:
    """``region.bounds(t_k, s(t_k))`` at every sample (time-varying regions)."""
    if path is None:
        raise InvalidParameterError(
            "path is required for a time-varying region: its bounds depend on s(t), "
            "which only the path gives"
        )
    return [region.bounds(float(tk), path.parameter(float(tk))[0]) for tk in t]


def coordinate_bounds_series(
    region: Region,
    t: np.ndarray,
    path: NominalPath | None = None,
    series: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` of the bounded coordinates at every time of ``t``, shape (N, m).

    The coordinates of :func:`bfr_qp.coordinates.coordinate_bounds` (docs/conventions.md,
    section 8: at each sample's ``t`` and ``s(t)``).

    Args:
        region: Region A.
        t: Sample times, s.
        path: Path whose parameter ``s(t)`` feeds a time-varying ``region``.
        series: :func:`region_bounds_series` at ``t`` when the caller has it already
            (the region is then not evaluated again).

    Raises:
        InvalidParameterError: A time-varying ``region`` without its ``path``, or a
            ``series`` of the wrong shape.

    """
    lo, hi = region_bounds_series(region, t, path) if series is None else series
    if np.shape(lo) != (len(t), 6) or np.shape(hi) != (len(t), 6):
        raise InvalidParameterError(
            f"series must be two arrays of shape ({len(t)}, 6), got {np.shape(lo)} and "
            f"{np.shape(hi)}"
        )
    # coordinate_bounds indexes the axes first: with (6, N) bounds it gives (m, N), the
    # same numbers as sample by sample (one implementation of the coordinates' bounds).
    c_lo, c_hi = coordinate_bounds(region, RegionBounds(lo=np.asarray(lo).T, hi=np.asarray(hi).T))
    return np.ascontiguousarray(c_lo.T), np.ascontiguousarray(c_hi.T)


def _axis_kinds(lo: np.ndarray, hi: np.ndarray) -> list[AxisKind]:
    """Kind of each axis from bound series (kind taken from the first sample)."""
    kinds = []
    for i in range(6):
        if lo[0, i] == 0.0 and hi[0, i] == 0.0:
            kinds.append(AxisKind.TRACKED)
        elif np.isneginf(lo[0, i]) and np.isposinf(hi[0, i]):
            kinds.append(AxisKind.FREE)
        else:
            kinds.append(AxisKind.BOUNDED)
    return kinds


def bound_ratios(delta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``r(t) = delta/hi`` where ``delta >= 0`` else ``delta/lo`` (docs/conventions.md, section 5).

    Args:
        delta: Deviation of one axis over time, shape (N,).
        lo: Lower bound over time (< 0 or -inf), shape (N,) or scalar.
        hi: Upper bound over time (> 0 or +inf), shape (N,) or scalar.

    Returns:
        The ratios, shape (N,): 1.0 on the bound, 0 at the nominal or against an
        infinite bound, ``inf`` for a nonzero deviation towards a zero bound.

    """
    delta = np.asarray(delta, dtype=float)
    lo = np.broadcast_to(np.asarray(lo, dtype=float), delta.shape)
    hi = np.broadcast_to(np.asarray(hi, dtype=float), delta.shape)
    bound = np.where(delta >= 0.0, hi, lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(delta == 0.0, 0.0, delta / bound)
    return np.where(np.isnan(r), np.inf, r)


def bound_use(
    delta: np.ndarray, lo: np.ndarray, hi: np.ndarray, tolerance: float = BOUND_TOLERANCE
) -> dict[str, Any]:
    """Bound-use metrics of every bounded axis (docs/conventions.md, section 5, "Bound use").

    Args:
        delta: Deviations, shape (N, 6).
        lo: Lower bounds, shape (N, 6).
        hi: Upper bounds, shape (N, 6).
        tolerance: A sample is outside when ``r > 1 + tolerance``.

    Returns:
        ``{"axes": {name: {"max_ratio", "steps_outside", "worst_excess"}},
        "worst_ratio", "steps_outside", "worst_excess", "worst_axis"}``; ``steps_outside``
        counts samples with any bounded axis outside; the totals are ``None`` when no
        axis is bounded.

    """
    kinds = _axis_kinds(lo, hi)
    X = [i for i, kind in enumerate(kinds) if kind is AxisKind.BOUNDED]
    names = [AXIS_NAMES[i] for i in X]
    return coordinate_bound_use(delta[:, X], lo[:, X], hi[:, X], names, tolerance)


def coordinate_bound_use(
    values: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    names: list[str] | tuple[str, ...],
    tolerance: float = BOUND_TOLERANCE,
) -> dict[str, Any]:
    """Bound-use metrics of bounded coordinates (the same dictionary as :func:`bound_use`).

    Args:
        values: Coordinate values over time, shape (N, m)
            (:func:`bfr_qp.coordinates.coordinate_values`).
        lo: Their lower bounds over time, shape (N, m).
        hi: Their upper bounds over time, shape (N, m).
        names: Name of each coordinate.
        tolerance: A sample is outside when ``r > 1 + tolerance``.

    """
    axes: dict[str, dict[str, Any]] = {}
    any_outside = np.zeros(len(values), dtype=bool)
    for k, name in enumerate(names):
        r = bound_ratios(values[:, k], lo[:, k], hi[:, k])
        outside = r > 1.0 + tolerance
        any_outside |= outside
        excess = np.maximum(np.maximum(values[:, k] - hi[:, k], lo[:, k] - values[:, k]), 0.0)
        axes[name] = {
            "max_ratio": float(np.max(r)),
            "steps_outside": int(np.count_nonzero(outside)),
            "worst_excess": float(np.max(excess)),
        }
    if not axes:
        return {
            "axes": {},
            "worst_ratio": None,
            "steps_outside": 0,
            "worst_excess": None,
            "worst_axis": None,
        }
    worst_axis = max(axes, key=lambda a: axes[a]["max_ratio"])
    return {
        "axes": axes,
        "worst_ratio": axes[worst_axis]["max_ratio"],
        "steps_outside": int(np.count_nonzero(any_outside)),
        "worst_excess": max(a["worst_excess"] for a in axes.values()),
        "worst_axis": worst_axis,
    }


def tilt_cone_use(
    delta: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    theta_max: float,
    tolerance: float = BOUND_TOLERANCE,
) -> dict[str, Any]:
    """:func:`bound_use` of a region with a tilt cone (docs/conventions.md, section 9).

    The tilt ``hypot(rx, ry)`` of the recorded swing-twist deviation is judged against
    ``[0, theta_max]`` as the coordinate ``"tilt"``, in place of the box ``rx``, ``ry``
    entries; the other bounded axes as in :func:`bound_use`.

    Args:
        delta: Deviations in the swing-twist chart, shape (N, 6).
        lo: Lower bounds, shape (N, 6).
        hi: Upper bounds, shape (N, 6).
        theta_max: Half-angle of the tilt cone, rad.
        tolerance: A sample is outside when ``r > 1 + tolerance``.

    Returns:
        As :func:`bound_use`, with the axis ``"tilt"`` instead of ``"rx"`` and ``"ry"``.

    """
    delta = np.array(delta, dtype=float)
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    delta[:, 3] = np.hypot(delta[:, 3], delta[:, 4])
    delta[:, 4] = 0.0
    lo[:, 3], hi[:, 3] = -np.inf, theta_max
    lo[:, 4], hi[:, 4] = -np.inf, np.inf
    use = bound_use(delta, lo, hi, tolerance)
    use["axes"] = {("tilt" if a == "rx" else a): v for a, v in use["axes"].items()}
    if use["worst_axis"] == "rx":
        use["worst_axis"] = "tilt"
    return use


def tracking(delta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict[str, Any]:
    """Tracking error over the tracked axes (docs/conventions.md, section 5, "Tracking").

    Args:
        delta: Deviations, shape (N, 6).
        lo: Lower bounds, shape (N, 6) (tracked axes have ``lo = hi = 0``).
        hi: Upper bounds, shape (N, 6).

    Returns:
        ``{"position_max", "position_rms", "rotation_max", "rotation_rms",
        "tracked_axes"}``: ``|delta_p|`` (m) is the norm of the tracked position
        components, ``|delta_r|`` (rad) of the tracked rotation components, RMS is
        ``sqrt(mean_t |.|^2)``; ``None`` for a group without tracked axes.

    """
    kinds = _axis_kinds(lo, hi)
    tracked = [i for i, k in enumerate(kinds) if k is AxisKind.TRACKED]
    out: dict[str, Any] = {"tracked_axes": [AXIS_NAMES[i] for i in tracked]}
    for group, idx in (("position", [0, 1, 2]), ("rotation", [3, 4, 5])):
        cols = [i for i in idx if i in tracked]
        if not cols:
            out[f"{group}_max"] = None
            out[f"{group}_rms"] = None
            continue
        norm = np.linalg.norm(delta[:, cols], axis=1)
        out[f"{group}_max"] = float(np.max(norm))
        out[f"{group}_rms"] = float(np.sqrt(np.mean(norm**2)))
    return out


def joint_proximity(
    q: np.ndarray, potential: JointLimitPotential, dt: float | None = None
) -> dict[str, Any]:
    """Joint-limit proximity (docs/conventions.md, section 5): margins ``mu``, ``H`` and violations.

    Args:
        q: Configurations, shape (N, nq).
        potential: ``H`` and margins of the robot's limited joints.
        dt: Sample period, s; gives ``near_limit_time`` (``None`` without it).

    Returns:
        ``{"min_margin", "min_margin_joint", "min_margin_time_index", "mean_H",
        "steps_beyond_limit", "max_violation", "near_limit_samples",
        "near_limit_fraction", "near_limit_time"}``; joints are indexed in ``qpos`` order.
        ``near_limit_samples`` counts the samples with some ``mu_j < NEAR_LIMIT_MARGIN``,
        ``near_limit_fraction`` is their share of the samples and ``near_limit_time``
        their number times ``dt``. ``min_margin_joint`` is ``None`` (and ``min_margin``
        0.5) without limited joints.

    """
    if potential.indices.size == 0:
        return {
            "min_margin": 0.5,
            "min_margin_joint": None,
            "min_margin_time_index": None,
            "mean_H": 0.0,
            "steps_beyond_limit": 0,
            "max_violation": 0.0,
            "near_limit_samples": 0,
            "near_limit_fraction": 0.0,
            "near_limit_time": None if dt is None else 0.0,
        }
    q = np.asarray(q, dtype=float)
    margins = potential.margins(q)
    H = potential.values(q)
    violation = potential.violation(q)
    k, j = np.unravel_index(int(np.argmin(margins)), margins.shape)
    near = int(np.count_nonzero(np.min(margins, axis=1) < NEAR_LIMIT_MARGIN))
    return {
        "min_margin": float(margins[k, j]),
        "min_margin_joint": int(potential.indices[j]),
        "min_margin_time_index": int(k),
        "mean_H": float(np.mean(H)),
        "steps_beyond_limit": int(np.count_nonzero(np.any(violation > 0.0, axis=1))),
        "max_violation": float(np.max(violation)),
        "near_limit_samples": near,
        "near_limit_fraction": near / len(margins),
        "near_limit_time": None if dt is None else near * float(dt),
    }


def effort(qdot: np.ndarray, velocity_limits: np.ndarray | None = None) -> dict[str, Any]:
    """Peak joint speed over the applied velocities (docs/conventions.md, section 5, "Effort").

    The trajectory's last velocity is computed but never applied, so it is left out
    (unless the run has a single sample).

    Args:
        qdot: Joint velocities, shape (N, nv).
        velocity_limits: Optional speed limits, shape (nv,), for the ratio to the limit.

    Returns:
        ``{"peak_speed", "peak_speed_joint", "peak_speed_ratio"}``; the ratio is
        ``max_t max_j |qdot_j| / vmax_j`` (``None`` without limits).

    """
    applied = qdot[:-1] if len(qdot) > 1 else qdot
    speed = np.abs(applied)
    k, j = np.unravel_index(int(np.argmax(speed)), speed.shape)
    ratio = None
    if velocity_limits is not None:
        ratio = float(np.max(speed / np.asarray(velocity_limits)[None, :]))
    return {
        "peak_speed": float(speed[k, j]),
        "peak_speed_joint": int(j),
        "peak_speed_ratio": ratio,
    }


def motion_rates(qdot: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint acceleration and jerk of the applied commands, the robot starting at rest.

    The applied velocities are ``qdot[:-1]`` (the last sample is computed but never
    applied; a single-sample run keeps its one velocity), each held over one step ``dt``.
    Before the first step the arm is at rest: ``qdot_(-1) = 0`` and ``qddot_(-1) = 0``, so
    the jump to the first command counts as an acceleration ``qdot_0 / dt``.

    Args:
        qdot: Joint velocities, shape (N, nv).
        dt: Step, s (> 0).

    Returns:
        ``(qddot, jerk)``, each of shape (M, nv) with ``M`` the number of applied steps:
        ``qddot_k = (qdot_k - qdot_(k-1)) / dt`` and ``jerk_k = (qddot_k - qddot_(k-1)) / dt``.

    Raises:
        InvalidParameterError: ``dt`` not finite and > 0.

    """
    dt = as_positive_float(dt, "dt")
    qdot = np.asarray(qdot, dtype=float)
    applied = qdot[:-1] if len(qdot) > 1 else qdot
    qddot = np.diff(applied, axis=0, prepend=np.zeros((1, applied.shape[1]))) / dt
    jerk = np.diff(qddot, axis=0, prepend=np.zeros((1, applied.shape[1]))) / dt
    return qddot, jerk


def rate_limit_use(
    rate: np.ndarray,
    limits: np.ndarray | None,
    tolerance: float = BOUND_TOLERANCE,
    start_steps: int = 0,
) -> dict[str, Any]:
    """Peak of one rate (acceleration or jerk) and its use of per-joint limits.

    Args:
        rate: Rate per step and joint, shape (M, nv).
        limits: Limits, shape (nv,), > 0; ``None`` for a robot without published limits.
        tolerance: A step counts as over the limit when ``|rate_j| / limit_j > 1 + tolerance``.
        start_steps: How many leading steps hold the start from rest (1 for an
            acceleration, 2 for a jerk); ``later_peak`` and ``later_peak_ratio`` leave
            them out.

    Returns:
        ``{"peak", "peak_joint", "peak_step", "limited", "peak_ratio", "peak_ratio_joint",
        "peak_ratio_step", "steps_over", "steps_over_per_joint"}``: ``peak`` is the raw
        ``max |rate|`` (units of the rate); the ratio entries are ``max_k max_j |rate_j| /
        limit_j`` and where it occurs; ``steps_over`` counts the steps with any joint over
        its limit; ``later_peak`` and ``later_peak_ratio`` are the peaks after the first
        ``start_steps`` (``None`` if nothing is left). Without limits, ``limited`` is
        ``False`` and the ratio entries are ``None`` (the report says "no published limit").

    """
    mag = np.abs(np.asarray(rate, dtype=float))
    k, j = np.unravel_index(int(np.argmax(mag)), mag.shape)
    out: dict[str, Any] = {
        "peak": float(mag[k, j]),
        "peak_joint": int(j),
        "peak_step": int(k),
        "limited": limits is not None,
        "peak_ratio": None,
        "peak_ratio_joint": None,
        "peak_ratio_step": None,
        "steps_over": None,
        "steps_over_per_joint": None,
        "later_peak": float(np.max(mag[start_steps:])) if len(mag) > start_steps else None,
        "later_peak_ratio": None,
    }
    if limits is None:
        return out
    ratio = mag / np.asarray(limits, dtype=float)[None, :]
    if len(ratio) > start_steps:
        out["later_peak_ratio"] = float(np.max(ratio[start_steps:]))
    kr, jr = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    over = ratio > 1.0 + tolerance
    out.update(
        peak_ratio=float(ratio[kr, jr]),
        peak_ratio_joint=int(jr),
        peak_ratio_step=int(kr),
        steps_over=int(np.count_nonzero(np.any(over, axis=1))),
        steps_over_per_joint=[int(c) for c in np.count_nonzero(over, axis=0)],
    )
    return out


def motion_limits(
    qdot: np.ndarray,
    dt: float,
    acceleration_limits: np.ndarray | None = None,
    jerk_limits: np.ndarray | None = None,
) -> dict[str, Any]:
    """Executability of the commanded joint velocities: acceleration and jerk use.

    Args:
        qdot: Joint velocities as recorded (the last one is not applied), shape (N, nv).
        dt: Step, s.
        acceleration_limits: Joint acceleration limits, shape (nv,), or ``None``.
        jerk_limits: Joint jerk limits, shape (nv,), or ``None``.

    Returns:
        ``{"acceleration": rate_limit_use(qddot, ...), "jerk": rate_limit_use(jerk, ...),
        "dt": dt}`` with the rates of :func:`motion_rates` (robot starting at rest).

    """
    qddot, jerk = motion_rates(qdot, dt)
    return {
        "dt": float(dt),
        "acceleration": rate_limit_use(qddot, acceleration_limits, start_steps=1),
        "jerk": rate_limit_use(jerk, jerk_limits, start_steps=2),
    }


def torque_use(tau: np.ndarray, saturated: np.ndarray, limits: np.ndarray | None) -> dict[str, Any]:
    """Torque saturation of a physics run: steps with a clipped joint, peak asked/limit.

    Args:
        tau: Torque the servo asked for in each physics step, shape (M, nv).
        saturated: Joints clipped in each step, shape (M, nv).
        limits: Torque limits, shape (nv,), or ``None``.

    Returns:
        ``{"limited", "saturated_steps", "saturated_steps_per_joint", "peak_ratio",
        "peak_ratio_joint"}`` (``peak_ratio`` ``max |tau| / tau_max``, ``None`` without
        limits).

    """
    sat = np.asarray(saturated, dtype=bool).reshape(len(tau), -1)
    out: dict[str, Any] = {
        "limited": limits is not None,
        "saturated_steps": int(np.count_nonzero(np.any(sat, axis=1))),
        "saturated_steps_per_joint": [int(c) for c in np.count_nonzero(sat, axis=0)],
        "peak_ratio": None,
        "peak_ratio_joint": None,
    }
    if limits is not None and len(tau):
        ratio = np.abs(tau) / np.asarray(limits)[None, :]
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        out.update(peak_ratio=float(ratio[k, j]), peak_ratio_joint=int(j))
    return out


def _record_bound_use(
    delta: np.ndarray, lo: np.ndarray, hi: np.ndarray, region: Region | None
) -> dict[str, Any]:
    """Bound use of a physics record, judged as :func:`compute_metrics` judges a run."""
    if region is not None and region.tilt_cone is not None:
        return tilt_cone_use(delta, lo, hi, region.tilt_cone)
    return bound_use(delta, lo, hi)


def physics_metrics(
    record: Any,
    model: mujoco.MjModel,
    region: Region | None = None,
    path: NominalPath | None = None,
    acceleration_limits: np.ndarray | None = None,
    bounds_series: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Metrics of a physics run at every physics step (:class:`bfr_qp.physics.PhysicsRecord`).

    Args:
        record: The run's physics record (deviation recorded at every sample).
        model: MuJoCo model of the robot (joint limits).
        region: Region to judge the run against (default: the record's own bounds).
        path: Path for the parameter ``s(t)`` of a time-varying ``region``.
        acceleration_limits: Joint acceleration limits for the measured acceleration.
        bounds_series: ``region``'s bounds at the record's samples
            (:func:`region_bounds_series`) when the caller has them already.

    Returns:
        ``{"samples", "bounds", "tracking", "joints", "torque", "servo",
        "measured_acceleration"}``: bound use, tracking and joint proximity as in
        :func:`compute_metrics` but over the measured 1 ms samples (``bounds`` and
        ``tracking`` are ``None`` for a record without deviation); ``torque``:
        ``saturated_steps`` (physics steps with any joint torque clipped),
        ``saturated_steps_per_joint``, ``peak_ratio`` ``max |tau_asked| / tau_max`` and its
        joint (``None`` without torque limits); ``servo``: max and RMS of
        ``|qvel - qdot_command|`` (rad/s); ``measured_acceleration``:
        :func:`rate_limit_use` of the measured ``Delta qvel / h``.

    """
    has_dev = record.delta is not None
    if region is None or not has_dev:
        lo, hi = record.lo, record.hi
    else:
        lo, hi = _series(region, record.t, path, bounds_series)
    follow = np.abs(record.qvel[1:] - record.qdot_command)
    servo = {
        "velocity_error_max": float(np.max(follow)) if follow.size else 0.0,
        "velocity_error_rms": float(np.sqrt(np.mean(follow**2))) if follow.size else 0.0,
    }
    measured = np.diff(record.qvel, axis=0) / record.step
    return {
        "samples": len(record.t),
        "bounds": _record_bound_use(record.delta, lo, hi, region) if has_dev else None,
        "tracking": tracking(record.delta, lo, hi) if has_dev else None,
        "joints": joint_proximity(record.q, JointLimitPotential(model), record.step),
        "torque": torque_use(record.tau, record.saturated, record.torque_limits),
        "servo": servo,
        "measured_acceleration": (
            rate_limit_use(measured, acceleration_limits) if len(measured) else None
        ),
    }


def _series(
    region: Region,
    t: np.ndarray,
    path: NominalPath | None,
    series: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """``series`` checked against ``t``, or :func:`region_bounds_series` when ``None``."""
    if series is None:
        return region_bounds_series(region, t, path)
    lo, hi = series
    if np.shape(lo) != (len(t), 6) or np.shape(hi) != (len(t), 6):
        raise InvalidParameterError(
            f"bounds_series must be two arrays of shape ({len(t)}, 6), got {np.shape(lo)} "
            f"and {np.shape(hi)}"
        )
    return lo, hi


def step_time_stats(step_time: np.ndarray) -> dict[str, float]:
    """Median and 95th percentile of the per-step compute time, s."""
    st = np.asarray(step_time, dtype=float)
    return {
        "step_time_median": float(np.median(st)),
        "step_time_p95": float(np.percentile(st, 95.0)),
    }


def compute_metrics(
    trajectory: Trajectory,
    model: mujoco.MjModel,
    region: Region | None = None,
    path: NominalPath | None = None,
    velocity_limits: np.ndarray | None = None,
    acceleration_limits: np.ndarray | None = None,
    jerk_limits: np.ndarray | None = None,
    bounds_series: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Every metric of docs/conventions.md, section 5 for one run (except the reductions vs classic).

    Args:
        trajectory: The run (its ``delta`` is used as recorded).
        model: MuJoCo model of the robot (joint limits for ``H`` and ``mu``).
        region: Region to judge the run against. Defaults to the trajectory's own
            ``lo``/``hi``; pass the scenario's region for a classic run, whose
            controller tracks the bounded axes (its recorded bounds are zero there).
        path: Path for the parameter ``s(t)`` of a time-varying ``region`` (required
            then: the bounds are taken at each sample's ``t`` and ``s(t)``).
        velocity_limits: Joint speed limits for ``peak_speed_ratio``.
        acceleration_limits: Joint acceleration limits for the ratios of ``motion``
            (``None``: raw peaks only).
        jerk_limits: Joint jerk limits, likewise.
        bounds_series: ``region``'s bounds at the trajectory's samples
            (:func:`region_bounds_series`) when the caller has them already (the runs
            of one scenario share them); computed here otherwise.

    Returns:
        ``{"bounds": ..., "tracking": ..., "joints": ..., "effort": ..., "timing": ...,
        "motion": ..., "samples": N}``; see :func:`bound_use`, :func:`tracking`,
        :func:`joint_proximity`, :func:`effort`, :func:`step_time_stats` and
        :func:`motion_limits` (``motion`` is ``None`` for a single-sample run); with a
        ``region`` the bound use is that of its bounded coordinates
        (:func:`coordinate_bound_use`).

    Raises:
        InvalidParameterError: A time-varying ``region`` without its ``path``, or a
            ``model`` that is not the one the trajectory was recorded with
            (:func:`~bfr_qp.simulation.check_trajectory_model`).

    """
    check_trajectory_model(trajectory, model)
    if region is None:
        lo, hi = trajectory.lo, trajectory.hi
        bounds = bound_use(trajectory.delta, lo, hi)
    else:
        lo, hi = _series(region, trajectory.t, path, bounds_series)
        c_lo, c_hi = coordinate_bounds_series(region, trajectory.t, series=(lo, hi))
        values = coordinate_values(region, trajectory.delta)
        bounds = coordinate_bound_use(values, c_lo, c_hi, coordinate_names(region))
    potential = JointLimitPotential(model)
    return {
        "samples": len(trajectory.t),
        "bounds": bounds,
        "tracking": tracking(trajectory.delta, lo, hi),
        "joints": joint_proximity(trajectory.q, potential, trajectory.dt),
        "effort": effort(trajectory.qdot, velocity_limits),
        "timing": step_time_stats(trajectory.step_time),
        "motion": (
            motion_limits(trajectory.qdot, trajectory.dt, acceleration_limits, jerk_limits)
            if len(trajectory.t) > 1
            else None
        ),
    }


def mean_potential_reduction(mean_H: float, mean_H_classic: float) -> float | None:
    """``1 - mean H / mean H_classic`` (positive: further from the limits than classic)."""
    if mean_H_classic == 0.0:
        return None
    return 1.0 - mean_H / mean_H_classic


def margin_reduction(min_margin: float, min_margin_classic: float) -> float | None:
    """``1 - (0.5 - min mu) / (0.5 - min mu_classic)``: reduction of the worst approach.

    Positive when the method keeps every joint further from its limits than classic;
    ``None`` if classic never leaves mid-range (``min mu_classic = 0.5``). Measured from
    mid-range, it barely moves near a limit (0.019 against 0.0225 reads as +1 %): prefer
    :func:`margin_ratio` there.
    """
    denom = 0.5 - min_margin_classic
    if denom == 0.0:
        return None
    return 1.0 - (0.5 - min_margin) / denom


def margin_ratio(min_margin: float, min_margin_classic: float) -> float | None:
    """``min mu / min mu_classic``: how many times classic's closest approach is kept.

    Above 1 the method stays further from the joint limits than classic (0.0225 against
    0.019 is 1.18); ``None`` unless classic's minimum margin is positive (classic at or
    beyond a limit leaves the ratio undefined).
    """
    if not min_margin_classic > 0.0:
        return None
    return min_margin / min_margin_classic


def reductions(metrics: Mapping[str, Any], classic: Mapping[str, Any]) -> dict[str, Any]:
    """The proximity measures of docs/conventions.md, section 5 of a run against classic's.

    Args:
        metrics: Result of :func:`compute_metrics` for the method.
        classic: Result of :func:`compute_metrics` for the classic law, same scenario.

    Returns:
        ``{"mean_H_reduction", "margin_reduction", "margin_ratio"}`` (``None`` where
        undefined; see :func:`mean_potential_reduction`, :func:`margin_reduction`,
        :func:`margin_ratio`).

    """
    j, c = metrics["joints"], classic["joints"]
    out = {
        "mean_H_reduction": mean_potential_reduction(j["mean_H"], c["mean_H"]),
        "margin_reduction": margin_reduction(j["min_margin"], c["min_margin"]),
        "margin_ratio": margin_ratio(j["min_margin"], c["min_margin"]),
    }
    for key, value in out.items():
        if value is not None and not math.isfinite(value):
            out[key] = None
    return out
