"""MuJoCo physics in the loop: the arm's rigid-body dynamics under a joint-velocity servo.

The kinematic simulation (:func:`bfr_qp.simulation.simulate`) integrates the commanded
joint velocity exactly. Here MuJoCo integrates the arm's dynamics instead, with the
inertial parameters shipped in ``bfr_qp/models/*.xml`` (docs/physics.md lists their
sources), gravity on, and at every physics step of ``h = 1 ms`` a joint servo that
follows the commanded velocity the way a joint-velocity interface does::

    q_ref  <- q_ref + qdot_cmd h                             (the command, integrated)
    tau    =  b(q, qdot) + M(q) (w^2 (q_ref - q) + 2 zeta w (qdot_cmd - qdot))
    tau_j  <- clip(tau_j, -tau_max_j, tau_max_j)             (datasheet torque limits)

``b = g(q) + C(q, qdot) qdot`` is the model's gravity and velocity-product torque
(gravity compensation; the Coriolis part is small at these speeds) and ``M(q)`` its
joint-space inertia, so that every joint answers as a decoupled critically damped loop
of natural frequency ``w = 2 pi f`` (default ``f = 10 Hz``, ``zeta = 1``). That is an
idealised servo and an assumption of bfr_qp (no manufacturer publishes its velocity
servo): with the same model in the plant it follows a feasible command almost exactly,
so what the physics runs add to the kinematic ones is mainly the torque limits. For a
constant command the error ``q_ref - q`` decays to zero; a command that jumps by
``Delta`` asks for a torque step of ``2 zeta w M Delta``, which the limits may clip:
each physics step with a clipped joint torque is counted.

The controller runs every ``dt`` (a whole multiple of ``h``), sees the measured ``q`` and
its command is held over the ``dt / h`` physics steps. Joint-limit constraints and
contacts are switched off in the physics model: a joint beyond its limit is measured
and reported (as in the kinematic runs), not stopped. No friction and no motor inertia
are modelled. This module goes beyond the paper (whose law is kinematic); see
docs/physics.md.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ._validation import as_positive_float
from .deviation import Frame, deviation_from_pose
from .exceptions import InvalidParameterError
from .robots import Robot

__all__ = [
    "GRAVITY",
    "PHYSICS_STEP",
    "TORQUE_LIMITS_NUMERIC",
    "PhysicsPlant",
    "PhysicsRecord",
    "ServoSettings",
    "dynamics_model",
    "finish_record",
    "substeps",
    "torque_limits",
]

#: Physics step ``h``, s (the Panda's 1 kHz control period).
PHYSICS_STEP = 0.001

#: Gravity of the physics model, m/s^2 (the shipped models keep zero for kinematics).
GRAVITY = (0.0, 0.0, -9.81)

#: Name of the MJCF ``<custom><numeric>`` element holding joint torque limits (Nm, nv).
TORQUE_LIMITS_NUMERIC = "torque_limits"

#: Prefix of the ``<custom><numeric>`` elements holding a body's published inertial
#: parameters, ``inertial_<body>``: (m, cx, cy, cz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz) in the
#: body frame, the inertia about the centre of mass. The ``<inertial>`` elements of the
#: shipped models stay nominal (the kinematic results do not move by a bit);
#: :func:`dynamics_model` puts these into the physics copy.
INERTIAL_NUMERIC_PREFIX = "inertial_"


@dataclass(frozen=True)
class ServoSettings:
    """The joint servo of :class:`PhysicsPlant` (an assumption; docs/physics.md).

    Attributes:
        bandwidth: Natural frequency ``f`` of every joint's closed loop, Hz.
        damping_ratio: Damping ratio ``zeta`` of every joint's closed loop.
        gravity_compensation: Add the model's gravity and velocity-product torque
            ``b(q, qdot)`` to the command.

    """

    bandwidth: float = 10.0
    damping_ratio: float = 1.0
    gravity_compensation: bool = True


def torque_limits(robot: Robot) -> np.ndarray | None:
    """The robot model's joint torque limits (custom numeric ``torque_limits``), if any.

    Raises:
        InvalidParameterError: The numeric has the wrong size or a non-positive entry.

    """
    model = robot.model
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, TORQUE_LIMITS_NUMERIC)
    if nid < 0:
        return None
    data = np.array(model.numeric(nid).data, dtype=float)
    if data.shape != (model.nv,) or not np.all(data > 0.0):
        raise InvalidParameterError(
            f"model numeric {TORQUE_LIMITS_NUMERIC!r} must hold nv={model.nv} positive "
            f"values, got {data.tolist()}"
        )
    return data


def dynamics_model(robot: Robot, step: float = PHYSICS_STEP) -> mujoco.MjModel:
    """The physics copy of the robot's model: published inertials, gravity, no limits.

    Copies ``robot.model``, sets each body that has an ``inertial_<body>`` numeric to
    those parameters (the tensor diagonalised into MuJoCo's principal inertia and frame),
    turns gravity on, sets the Euler integrator and step ``step``, and switches joint
    limits and contacts off.

    Raises:
        InvalidParameterError: An ``inertial_<body>`` numeric of the wrong size, for an
            unknown body, or with a non-positive mass or inertia.
    """
    model = copy.deepcopy(robot.model)
    for nid in range(model.nnumeric):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, nid)
        if name is None or not name.startswith(INERTIAL_NUMERIC_PREFIX):
            continue
        _set_inertial(model, name[len(INERTIAL_NUMERIC_PREFIX) :], model.numeric(nid).data)
    model.opt.timestep = as_positive_float(step, "step")
    model.opt.integrator = int(mujoco.mjtIntegrator.mjINT_EULER)  # mj_step1/2 split
    model.opt.gravity[:] = GRAVITY
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


def _set_inertial(model: mujoco.MjModel, body: str, values: np.ndarray) -> None:
    """Mass, centre of mass and inertia tensor of one body of a compiled model."""
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    values = np.asarray(values, dtype=float)
    if bid < 0 or values.shape != (10,):
        raise InvalidParameterError(
            f"numeric {INERTIAL_NUMERIC_PREFIX}{body}: needs a body {body!r} and 10 values"
        )
    m, c, (ixx, iyy, izz, ixy, ixz, iyz) = values[0], values[1:4], values[4:]
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    principal, axes = np.linalg.eigh(tensor)
    if not (m > 0.0 and np.all(principal > 0.0)):
        raise InvalidParameterError(
            f"{INERTIAL_NUMERIC_PREFIX}{body}: mass and inertia must be > 0"
        )
    if np.linalg.det(axes) < 0.0:
        axes[:, 0] = -axes[:, 0]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, axes.flatten())
    model.body_mass[bid] = m
    model.body_ipos[bid] = c
    model.body_iquat[bid] = quat
    model.body_inertia[bid] = principal


def substeps(dt: float, step: float = PHYSICS_STEP) -> int:
    """Number of physics steps in one controller period ``dt``.

    Raises:
        InvalidParameterError: ``dt`` is not a whole multiple of the physics step.

    """
    dt = as_positive_float(dt, "dt")
    n = round(dt / step)
    if n < 1 or abs(n * step - dt) > 1e-9 * max(1.0, dt):
        raise InvalidParameterError(
            f"dt={dt} s must be a whole multiple of the physics step {step} s "
            "(the controller period is an integer number of servo periods)"
        )
    return int(n)


@dataclass
class PhysicsRecord:
    """What the physics loop measured at every physics step (``M`` steps, ``M + 1`` samples).

    Attributes:
        t: Sample times, s, shape (M+1,).
        q: Measured configurations, shape (M+1, nq).
        qvel: Measured joint velocities, shape (M+1, nv).
        qdot_command: Velocity commanded over each step, shape (M, nv).
        tau: Joint torque the servo asked for in each step (before the limits), Nm,
            shape (M, nv); the applied torque is ``clip(tau, -limits, limits)``.
        saturated: Joints whose torque was clipped in each step, shape (M, nv).
        delta: Deviation at every sample (``None`` unless recorded), shape (M+1, 6).
        lo: Region lower bounds at every sample (with ``delta``), shape (M+1, 6).
        hi: Region upper bounds at every sample (with ``delta``), shape (M+1, 6).
        torque_limits: The limits used, shape (nv,), or ``None``.
        step: Physics step ``h``, s.

    """

    t: np.ndarray
    q: np.ndarray
    qvel: np.ndarray
    qdot_command: np.ndarray
    tau: np.ndarray
    saturated: np.ndarray
    delta: np.ndarray | None
    lo: np.ndarray | None
    hi: np.ndarray | None
    torque_limits: np.ndarray | None
    step: float


class PhysicsPlant:
    """The arm under MuJoCo dynamics and a joint-velocity servo, starting at rest at ``q0``.

    Args:
        robot: Robot whose model carries the inertials (and ``torque_limits``).
        q0: Start configuration (velocity zero).
        servo: Servo settings (:class:`ServoSettings`).
        limits: Joint torque limits, Nm, shape (nv,); default: the model's
            ``torque_limits`` numeric (``None`` there: unlimited torque).
        step: Physics step ``h``, s.
        controller: Optional controller whose ``path`` and ``region`` are used to record
            the deviation at every physics sample (:attr:`PhysicsRecord.delta`).
        references: Optional dictionary ``t -> (nominal pose, region bounds)`` shared by
            plants that follow the same path and region in lockstep (the methods of one
            comparison): each time's nominal pose and bounds are evaluated once for all
            of them, the same numbers.

    """

    def __init__(
        self,
        robot: Robot,
        q0: np.ndarray,
        servo: ServoSettings | None = None,
        limits: np.ndarray | None = None,
        step: float = PHYSICS_STEP,
        controller: Any = None,
        references: dict[float, tuple[Any, Any]] | None = None,
    ):
        self.robot = robot
        self.servo = ServoSettings() if servo is None else servo
        self.step_length = as_positive_float(step, "step")
        model = dynamics_model(robot, self.step_length)
        self.model = model
        self.data = mujoco.MjData(model)
        q = robot.check_configuration(q0, "q0")
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(model, self.data)
        self.limits = torque_limits(robot) if limits is None else np.asarray(limits, float)
        if self.limits is not None and self.limits.shape != (model.nv,):
            raise InvalidParameterError(f"limits must have nv={model.nv} entries")
        w = 2.0 * math.pi * as_positive_float(self.servo.bandwidth, "bandwidth")
        zeta = as_positive_float(self.servo.damping_ratio, "damping_ratio")
        self.kp = w**2
        self.kd = 2.0 * zeta * w
        self._acc = np.zeros(model.nv)
        self._rate = np.zeros(model.nv)
        self._tau = np.zeros(model.nv)
        self.q_ref = q.copy()
        self._neg_limits = None if self.limits is None else -self.limits
        # Views of the state in data (each attribute read would build a new array object).
        d = self.data
        self._qpos, self._qvel, self._bias, self._applied = (
            d.qpos,
            d.qvel,
            d.qfrc_bias,
            d.qfrc_applied,
        )
        self.t = 0.0
        self._controller = controller
        self._references = references
        self._frame = (
            None if controller is None else Frame(model, robot.frame_name, robot.frame_type)
        )
        self._samples: dict[str, list[Any]] = {
            "t": [0.0],
            "q": [q.copy()],
            "qvel": [np.zeros(model.nv)],
            "qdot_command": [],
            "tau": [],
            "saturated": [],
            "delta": [],
            "lo": [],
            "hi": [],
        }
        self._record_deviation()

    @property
    def q(self) -> np.ndarray:
        """Measured configuration (a copy)."""
        return self._qpos.copy()

    @property
    def qvel(self) -> np.ndarray:
        """Measured joint velocity (a copy)."""
        return self._qvel.copy()

    def command_torque(self, qdot_command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Servo torque asked for at the current state, and which joints the limits clip.

        Needs ``mj_step1`` (or ``mj_forward``) on :attr:`data` at the current state.
        """
        acc, rate = self._acc, self._rate
        np.subtract(self.q_ref, self._qpos, out=acc)
        acc *= self.kp
        np.subtract(qdot_command, self._qvel, out=rate)
        rate *= self.kd
        acc += rate
        mujoco.mj_mulM(self.model, self.data, self._tau, acc)
        tau = self._tau + self._bias if self.servo.gravity_compensation else self._tau.copy()
        if self.limits is None:
            return tau, np.zeros(tau.shape, dtype=bool)
        return tau, np.abs(tau) > self.limits

    def step(self, qdot_command: np.ndarray) -> np.ndarray:
        """One physics step ``h`` under the held command; returns the clipped-joint flags."""
        held = np.array(qdot_command, dtype=float)
        return self._step(held, held * self.step_length)

    def advance(self, qdot_command: np.ndarray, n: int) -> int:
        """``n`` physics steps under one held command; returns how many clipped a torque."""
        held = np.array(qdot_command, dtype=float)  # the record's copy, shared by the n
        increment = held * self.step_length
        step, count = self._step, np.count_nonzero  # count_nonzero: a fast any()
        clipped = 0
        for _ in range(n):
            if count(step(held, increment)):
                clipped += 1
        return clipped

    def _step(self, held: np.ndarray, increment: np.ndarray) -> np.ndarray:
        """One physics step under ``held`` (a copy no one changes; ``increment = held h``)."""
        d, applied = self.data, self._applied
        mujoco.mj_step1(self.model, d)
        tau, saturated = self.command_torque(held)
        if self.limits is None or self._neg_limits is None:
            applied[:] = tau
        else:
            np.minimum(tau, self.limits, out=applied)
            np.maximum(applied, self._neg_limits, out=applied)
        mujoco.mj_step2(self.model, d)
        self.q_ref += increment
        self.t += self.step_length
        s = self._samples
        s["t"].append(self.t)
        s["q"].append(self._qpos.copy())
        s["qvel"].append(self._qvel.copy())
        s["qdot_command"].append(held)
        s["tau"].append(tau)
        s["saturated"].append(saturated)
        if self._controller is not None:
            self._record_deviation()
        return saturated

    def _record_deviation(self) -> None:
        """Deviation and bounds at the current sample, when a controller was given."""
        ctrl = self._controller
        if ctrl is None or self._frame is None:
            return
        mujoco.mj_kinematics(self.model, self.data)
        nominal, b = self._reference(min(self.t, ctrl.path.duration))
        R, p = self._frame.pose(self.data)
        self._samples["delta"].append(deviation_from_pose(R, p, nominal))
        self._samples["lo"].append(b.lo)
        self._samples["hi"].append(b.hi)

    def _reference(self, t: float) -> tuple[Any, Any]:
        """Nominal pose and region bounds at ``t`` (from :attr:`references` when shared)."""
        shared = self._references
        if shared is not None and t in shared:
            return shared[t]
        ctrl = self._controller
        nominal = ctrl.path.sample(t)
        entry = (nominal, ctrl.region.bounds(t, nominal.s))
        if shared is not None:
            shared[t] = entry
        return entry

    def record(self) -> PhysicsRecord:
        """Everything measured so far as a :class:`PhysicsRecord`."""
        s, nv = self._samples, self.model.nv

        def stack(key: str, width: int) -> np.ndarray:
            return np.array(s[key]) if s[key] else np.empty((0, width))

        has_dev = bool(s["delta"])
        return PhysicsRecord(
            t=np.array(s["t"], dtype=float),
            q=np.array(s["q"]),
            qvel=np.array(s["qvel"]),
            qdot_command=stack("qdot_command", nv),
            tau=stack("tau", nv),
            saturated=np.array(s["saturated"], dtype=bool).reshape(-1, nv),
            delta=np.array(s["delta"]) if has_dev else None,
            lo=np.array(s["lo"]) if has_dev else None,
            hi=np.array(s["hi"]) if has_dev else None,
            torque_limits=None if self.limits is None else self.limits.copy(),
            step=self.step_length,
        )


def finish_record(plant: PhysicsPlant, trajectory: Any) -> PhysicsRecord:
    """The plant's record of a run, with the deviation of every sample.

    A plant built with a ``controller`` recorded the deviation at every physics sample.
    With one physics step per controller step the controller already evaluated it at
    every sample (at the measured ``q``), so a plant without ``controller`` takes it from
    the trajectory instead: the same numbers, computed once. A run stopped by a
    controller error keeps the samples the trajectory has.
    """
    record = plant.record()
    if record.delta is not None or len(record.t) < len(trajectory.t):
        return record
    n = len(trajectory.t)
    if not np.allclose(record.t[:n], trajectory.t, atol=1e-9, rtol=0.0):
        return record  # not one physics step per controller step: leave it without
    return dataclasses.replace(
        record,
        t=record.t[:n],
        q=record.q[:n],
        qvel=record.qvel[:n],
        qdot_command=record.qdot_command[: n - 1],
        tau=record.tau[: n - 1],
        saturated=record.saturated[: n - 1],
        delta=trajectory.delta,
        lo=trajectory.lo,
        hi=trajectory.hi,
    )
