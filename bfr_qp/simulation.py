"""Closed-loop simulation: integrate a controller's joint velocity and record time series.

Kinematic by default (explicit Euler, ``q += qdot dt``); with ``physics=True`` MuJoCo
integrates the arm's dynamics under a joint-velocity servo (:mod:`bfr_qp.physics`,
docs/physics.md) and the controller sees the measured ``q``.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import as_positive_float
from .controller import Controller, ControlStep
from .exceptions import BfrWarning, InvalidParameterError


@dataclass
class Trajectory:
    """Time series of one closed-loop run (sample ``k`` is the state at ``t[k]``).

    Attributes:
        t: Times, shape (N+1,).
        q: Configurations, shape (N+1, nq).
        qdot: Joint velocities commanded at each sample, shape (N+1, nv) (the last one is
            computed but not applied).
        delta: Deviations at each sample, shape (N+1, 6).
        lo: Region lower bounds at each sample, shape (N+1, 6).
        hi: Region upper bounds at each sample, shape (N+1, 6).
        nominal_p: Nominal positions, shape (N+1, 3).
        nominal_R: Nominal rotations, shape (N+1, 3, 3).
        p: Frame positions, shape (N+1, 3).
        step_time: Wall-clock time of each controller step, s, shape (N+1,).
        info: The controller's diagnostics at each sample.
        physics: What the physics loop measured at every physics step
            (:class:`~bfr_qp.physics.PhysicsRecord`), or ``None`` for a kinematic run.
        joint_range: ``(nq, 2)`` lower and upper joint limits of the robot the run was
            recorded with (set by :func:`simulate`; ``None`` when unknown), so that
            :func:`bfr_qp.metrics.compute_metrics` can refuse another robot's model.
        beyond_limits: Summary of the joints that went beyond their limits during the
            run: ``{joint name: largest excess}`` in rad (m for slides); empty when
            every sample is within the limits (set by :func:`simulate`).

    """

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    delta: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    nominal_p: np.ndarray
    nominal_R: np.ndarray
    p: np.ndarray
    step_time: np.ndarray
    info: list[dict[str, Any]] = field(default_factory=list)
    physics: Any = None
    joint_range: np.ndarray | None = None
    beyond_limits: dict[str, float] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        """Step length, s."""
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0


def step_count(duration: float, dt: float, path_duration: float) -> int:
    """Number of Euler steps of a run: ``floor(duration / dt)`` (validated).

    Raises:
        InvalidParameterError: ``dt`` or ``duration`` not > 0, a run longer than the path
            or shorter than one step.
    """
    dt = as_positive_float(dt, "dt")
    duration = as_positive_float(duration, "duration")
    if duration > path_duration + 1e-9:
        raise InvalidParameterError(
            f"duration={duration} is longer than the path ({path_duration} s)"
        )
    n = int(math.floor(duration / dt + 1e-9))
    if n < 1:
        raise InvalidParameterError(f"duration={duration} is shorter than one step dt={dt}")
    return n


class TrajectoryRecorder:
    """Fills the arrays of a :class:`Trajectory` one controller step at a time.

    Args:
        n: Number of steps (``n + 1`` samples at most).
        nq: Configuration size.
        nv: Velocity size.
        keep_info: What to keep of each step's ``info``: ``True`` (all of it), ``False``
            (nothing) or a callable ``info -> dict``.
    """

    def __init__(
        self,
        n: int,
        nq: int,
        nv: int,
        keep_info: bool | Callable[[dict[str, Any]], dict[str, Any]] = True,
    ):
        self.k = 0
        self.keep_info = keep_info
        self.arrays = {
            "t": np.empty(n + 1),
            "q": np.empty((n + 1, nq)),
            "qdot": np.empty((n + 1, nv)),
            "delta": np.empty((n + 1, 6)),
            "lo": np.empty((n + 1, 6)),
            "hi": np.empty((n + 1, 6)),
            "nominal_p": np.empty((n + 1, 3)),
            "nominal_R": np.empty((n + 1, 3, 3)),
            "p": np.empty((n + 1, 3)),
            "step_time": np.empty(n + 1),
        }
        self.info: list[dict[str, Any]] = []

    def record(self, t: float, q: np.ndarray, result: ControlStep, step_time: float) -> None:
        """Store sample ``k``: the state ``(t, q)`` and what the controller returned there."""
        k, out = self.k, self.arrays
        out["t"][k] = t
        out["q"][k] = q
        out["qdot"][k] = result.qdot
        out["delta"][k] = result.deviation.delta
        out["lo"][k] = result.bounds.lo
        out["hi"][k] = result.bounds.hi
        out["nominal_p"][k] = result.nominal.p
        out["nominal_R"][k] = result.nominal.R
        out["p"][k] = result.deviation.p
        out["step_time"][k] = step_time
        if callable(self.keep_info):
            self.info.append(self.keep_info(result.info or {}))
        elif self.keep_info:
            self.info.append(result.info)
        self.k = k + 1

    def trajectory(self) -> Trajectory:
        """The samples recorded so far as a :class:`Trajectory`."""
        n, out = self.k, self.arrays
        full = n == len(out["t"])
        arrays = {key: (arr if full else arr[:n].copy()) for key, arr in out.items()}
        return Trajectory(**arrays, info=self.info)  # type: ignore[arg-type]


def simulate(
    controller: Controller,
    q0: np.ndarray,
    dt: float,
    duration: float | None = None,
    keep_info: bool = True,
    physics: bool = False,
    servo: Any = None,
) -> Trajectory:
    """Run ``controller`` from ``q0``: explicit Euler steps ``q += qdot dt``, or physics.

    Args:
        controller: Any object with ``step(q, t, dt) -> ControlStep`` and a ``path``.
        q0: Start configuration.
        dt: Step length, s (with ``physics``, a whole multiple of the 1 ms physics step).
        duration: Length of the run, s (default: the path's duration).
        keep_info: Keep each step's diagnostics dictionary.
        physics: Let MuJoCo integrate the arm's dynamics under the joint-velocity servo
            of :class:`bfr_qp.physics.PhysicsPlant`, the arm starting at rest; the
            controller sees the measured ``q`` and its command is held over ``dt``.
            The controllers' drift correction then switches itself off (the measured
            ``q`` never equals their own prediction exactly).
        servo: :class:`bfr_qp.physics.ServoSettings` of a physics run (default settings
            when ``None``).

    Returns:
        The recorded :class:`Trajectory` (``floor(duration / dt) + 1`` samples); with
        ``physics``, its ``physics`` attribute holds the 1 ms record.

    Raises:
        InvalidParameterError: ``dt`` not a multiple of the physics step (with ``physics``).

    """
    if not (callable(getattr(controller, "step", None)) and hasattr(controller, "path")):
        raise InvalidParameterError(
            "controller must be a controller (step(q, t, dt), robot, path), "
            f"got {type(controller).__name__}: {controller!r}"
        )
    path_duration = controller.path.duration
    n = step_count(path_duration if duration is None else duration, dt, path_duration)
    dt = float(dt)
    q = controller.robot.check_configuration(q0, "q0").copy()
    plant = None
    if physics:
        from .physics import PhysicsPlant, finish_record, substeps

        n_sub = substeps(dt)
        fine = controller if n_sub > 1 else None  # at n_sub = 1 the controller sees them all
        plant = PhysicsPlant(controller.robot, q, servo=servo, controller=fine)
    recorder = TrajectoryRecorder(n, q.size, controller.robot.model.nv, keep_info)
    for k in range(n + 1):
        t = min(k * dt, path_duration)
        start = time.perf_counter()
        result = controller.step(q, t, dt)
        recorder.record(t, q, result, time.perf_counter() - start)
        if k < n:
            if plant is None:
                q = q + result.qdot * dt
            else:
                plant.advance(result.qdot, n_sub)
                q = plant.q
    trajectory = recorder.trajectory()
    if plant is not None:
        trajectory.physics = finish_record(plant, trajectory)
    _summarise_limits(trajectory, controller.robot)
    return trajectory


def _summarise_limits(trajectory: Trajectory, robot: Any) -> None:
    """Set ``joint_range`` and ``beyond_limits``; warn when a joint went beyond a limit."""
    lower, upper = robot.lower, robot.upper
    trajectory.joint_range = np.column_stack((lower, upper))
    excess = np.maximum(trajectory.q - upper, lower - trajectory.q).max(axis=0)
    names = robot.joint_names
    trajectory.beyond_limits = {names[j]: float(excess[j]) for j in np.flatnonzero(excess > 0)}
    if trajectory.beyond_limits:
        worst = ", ".join(f"{n} by {e:.3g}" for n, e in trajectory.beyond_limits.items())
        warnings.warn(
            f"simulate: joints went beyond their limits during the run ({worst}; rad or "
            "m); see Trajectory.beyond_limits and each step's info['joints_beyond_limits']",
            BfrWarning,
            stacklevel=3,
        )


def check_trajectory_model(trajectory: Trajectory, model: Any, name: str = "model") -> None:
    """Refuse a model that is not the one ``trajectory`` was recorded with.

    Raises:
        InvalidParameterError: ``model`` has another number of joints than the
            trajectory's ``q``, or (when the trajectory knows them) other joint limits.
    """
    nq = trajectory.q.shape[1]
    if int(model.nq) != nq:
        raise InvalidParameterError(
            f"{name} has nq={int(model.nq)} joints but the trajectory's q has {nq}: "
            "pass the model of the robot that ran it"
        )
    if trajectory.joint_range is None:
        return
    limited = model.jnt_limited.astype(bool)
    lo, hi = np.full(nq, -np.inf), np.full(nq, np.inf)
    lo[model.jnt_qposadr[limited]] = model.jnt_range[limited, 0]
    hi[model.jnt_qposadr[limited]] = model.jnt_range[limited, 1]
    if not np.array_equal(np.column_stack((lo, hi)), trajectory.joint_range):
        raise InvalidParameterError(
            f"{name}'s joint limits differ from those of the robot that ran the trajectory: "
            "pass the model of that robot"
        )
