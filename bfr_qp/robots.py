"""Robot models: the shipped arms and a loader for user MuJoCo models.

A :class:`Robot` bundles a compiled :class:`mujoco.MjModel` with the frame that the
controllers drive (a site or a body), a home configuration and optional joint velocity
limits. The controllers of bfr_qp assume that configuration and velocity live in the
same coordinates (``nq == nv``), so only hinge and slide joints are accepted.

Three kinematics-only models ship with the package (``bfr_qp/models``):

* ``"panda"``: Franka Emika Panda, modified DH table of Franka's FCI documentation.
* ``"iiwa14"``: KUKA LBR iiwa 14 R820, standard DH table from KUKA's dimensions.
* ``"planar3"``: a planar 3R teaching arm (link lengths 0.5, 0.4, 0.3 m).

Each drives the site ``"tool"`` at the flange (z axis = tool axis) and defines the
keyframe ``"home"`` and the custom numeric ``"velocity_limits"`` (rad/s); the Panda also
carries its published ``"acceleration_limits"`` (rad/s^2) and ``"jerk_limits"`` (rad/s^3).
KUKA publishes no joint acceleration or jerk limits for the iiwa 14, so its model has
none (pass them to :meth:`Robot.from_model` or with :func:`dataclasses.replace`).

Example:
    >>> from bfr_qp.robots import load_robot
    >>> robot = load_robot("panda")
    >>> robot.nq, robot.frame_name
    (7, 'tool')

"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from bfr_qp.exceptions import (
    BfrWarning,
    InvalidConfigurationError,
    InvalidModelError,
    InvalidParameterError,
    UnknownNameError,
)
from bfr_qp.joint_selection import chain_joints, joint_mask
from bfr_qp.urdf import is_urdf, load_urdf

__all__ = [
    "ACCELERATION_LIMITS_NUMERIC",
    "FRAME_TYPES",
    "HOME_KEY",
    "JERK_LIMITS_NUMERIC",
    "VELOCITY_LIMITS_NUMERIC",
    "Robot",
    "available_robots",
    "load_robot",
    "register_robot",
]

#: Frame types a :class:`Robot` can drive.
FRAME_TYPES: tuple[str, ...] = ("site", "body")

#: Name of the keyframe used as the default home configuration.
HOME_KEY = "home"

#: Name of the MJCF ``<custom><numeric>`` element holding velocity limits (rad/s, nv).
VELOCITY_LIMITS_NUMERIC = "velocity_limits"

#: Name of the MJCF ``<custom><numeric>`` element holding acceleration limits (rad/s^2, nv).
ACCELERATION_LIMITS_NUMERIC = "acceleration_limits"

#: Name of the MJCF ``<custom><numeric>`` element holding jerk limits (rad/s^3, nv).
JERK_LIMITS_NUMERIC = "jerk_limits"

# Per-joint limits a robot may carry: field name -> model numeric name.
_LIMIT_FIELDS: dict[str, str] = {
    "velocity_limits": VELOCITY_LIMITS_NUMERIC,
    "acceleration_limits": ACCELERATION_LIMITS_NUMERIC,
    "jerk_limits": JERK_LIMITS_NUMERIC,
}

# Shipped robots: name -> (MJCF file in bfr_qp/models, frame name, frame type).
_SHIPPED: dict[str, tuple[str, str, str]] = {
    "panda": ("panda.xml", "tool", "site"),
    "iiwa14": ("iiwa14.xml", "tool", "site"),
    "planar3": ("planar3.xml", "tool", "site"),
}

_FRAME_OBJ = {"site": mujoco.mjtObj.mjOBJ_SITE, "body": mujoco.mjtObj.mjOBJ_BODY}
_ALLOWED_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_JOINT_TYPE_NAMES = {
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
}


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    """Return the non-empty names of ``count`` objects of type ``obj``."""
    out = []
    for i in range(count):
        name = mujoco.mj_id2name(model, obj, i)
        if name:
            out.append(name)
    return out


def _model_name(model: mujoco.MjModel) -> str:
    """Return the ``<mujoco model="...">`` name of a compiled model ("" if unset)."""
    raw = bytes(model.names).split(b"\x00", 1)[0]
    return raw.decode("utf-8", errors="replace")


def _as_float_vector(value: object, name: str, size: int, error: type[Exception]) -> np.ndarray:
    """Convert ``value`` to a finite float vector of shape ``(size,)``.

    Args:
        value: Array-like input.
        name: Argument name used in error messages.
        size: Required length.
        error: Exception class to raise.

    Returns:
        A new, contiguous float64 array.

    Raises:
        error: If ``value`` is not numeric, has the wrong shape or is not finite.

    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric array of shape ({size},), got {value!r}") from exc
    if arr.shape != (size,):
        raise error(f"{name} must have shape ({size},), got shape {arr.shape}: {arr!r}")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.flatnonzero(bad).tolist()
        raise error(
            f"{name} must be finite; non-finite entries at indices {idx}: {arr[bad].tolist()}"
        )
    return arr


def _readonly(arr: np.ndarray) -> np.ndarray:
    """Return ``arr`` with its write flag cleared."""
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Robot:
    """A MuJoCo model plus the frame, home and velocity limits a controller needs.

    Instances are validated on construction (directly or through
    :meth:`from_model`). ``home`` and ``velocity_limits`` are stored as read-only
    float copies. The model itself is not copied: do not change its joints or frames
    after building the robot. Equality is identity (``eq=False``) because the fields
    hold arrays and a mutable model.

    Attributes:
        name: Human-readable robot name.
        model: Compiled MuJoCo model with hinge/slide joints only (``nq == nv``).
        frame_name: Name of the driven frame.
        frame_type: ``"site"`` or ``"body"``.
        home: Home configuration, shape ``(nq,)``. Not required to be within limits.
        velocity_limits: Joint speed limits, shape ``(nv,)``, rad/s for hinges and
            m/s for slides, or ``None`` if the robot has none.
        acceleration_limits: Joint acceleration limits, shape ``(nv,)``, rad/s^2 (m/s^2),
            or ``None``.
        jerk_limits: Joint jerk limits, shape ``(nv,)``, rad/s^3 (m/s^3), or ``None``.
        joints: Names of the joints the controllers move, in qpos order; the others
            are held still (docs/robustness.md, "Controlled joints"). ``None`` (the
            default) means the joints on the kinematic chain of the driven frame, i.e.
            those whose motion moves it: for the shipped arms all seven (three), for an
            arm with a gripper the arm without the fingers. Stored as a tuple (``None``
            if the default chain has an unnamed joint); :attr:`controlled` is the mask.

    """

    name: str
    model: mujoco.MjModel
    frame_name: str
    frame_type: str
    home: np.ndarray
    velocity_limits: np.ndarray | None = None
    acceleration_limits: np.ndarray | None = None
    jerk_limits: np.ndarray | None = None
    joints: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        """Validate every field; see :meth:`from_model` for the rules."""
        if not isinstance(self.name, str):
            raise InvalidParameterError(f"name must be a str, got {type(self.name).__name__}")
        if not isinstance(self.model, mujoco.MjModel):
            raise InvalidModelError(
                f"model must be a mujoco.MjModel, got {type(self.model).__name__}"
            )
        _check_joints(self.model)
        _check_frame(self.model, self.frame_name, self.frame_type)
        home = _as_float_vector(self.home, "home", self.model.nq, InvalidConfigurationError)
        object.__setattr__(self, "home", _readonly(home))
        for field_name in _LIMIT_FIELDS:
            value = getattr(self, field_name)
            if value is not None:
                object.__setattr__(
                    self, field_name, _readonly(_positive_limits(value, field_name, self.model.nv))
                )
        self._set_joints()

    def _set_joints(self) -> None:
        """Resolve :attr:`joints` (default: the frame's chain) and its dof mask."""
        body = self.frame_id
        if self.frame_type == "site":
            body = int(self.model.site_bodyid[body])
        chain = chain_joints(self.model, body)
        mask = chain if self.joints is None else joint_mask(self.model, self.joints)
        if not (mask & chain).any():
            raise InvalidModelError(
                f"joints {list(self.joints or ())} of robot {self.name!r}: none of them "
                f"moves the frame {self.frame_name!r}"
            )
        dof_names = [""] * self.nv
        for j in range(self.model.njnt):
            dof_names[int(self.model.jnt_dofadr[j])] = self.model.joint(j).name
        names = tuple(n for n, m in zip(dof_names, mask) if m)
        # A default chain with an unnamed joint cannot be named: it stays None.
        object.__setattr__(self, "joints", None if "" in names else names)
        object.__setattr__(self, "_controlled", _readonly(mask))

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel | str | os.PathLike[str],
        frame_name: str,
        frame_type: str = "site",
        home: np.ndarray | list[float] | tuple[float, ...] | None = None,
        velocity_limits: np.ndarray | list[float] | tuple[float, ...] | None = None,
        name: str | None = None,
        acceleration_limits: np.ndarray | list[float] | tuple[float, ...] | None = None,
        jerk_limits: np.ndarray | list[float] | tuple[float, ...] | None = None,
        package_dirs: tuple[str | os.PathLike[str], ...] = (),
        joints: Sequence[str] | None = None,
    ) -> Robot:
        """Build a robot from a user model or an MJCF/URDF file.

        Args:
            model: A compiled :class:`mujoco.MjModel`, a path to an MJCF (or URDF)
                file, or a string holding MJCF XML (detected by a leading ``<``).
                The model must contain only hinge and slide joints, at least one.
            frame_name: Name of the driven site or body. It must move with at least
                one joint.
            frame_type: ``"site"`` (default) or ``"body"``.
            home: Home configuration, shape ``(nq,)``, finite. Defaults to the
                keyframe ``"home"`` if the model has one, else ``model.qpos0``. It is
                not checked against the joint limits.
            velocity_limits: Joint speed limits, shape ``(nv,)``, finite and > 0.
                Defaults to the model's ``<custom><numeric name="velocity_limits">``
                if present, else ``None``.
            name: Robot name. Defaults to the file stem for a path, else the model's
                ``<mujoco model="...">`` name, else ``"robot"``.
            acceleration_limits: Joint acceleration limits, shape ``(nv,)``, > 0.
                Defaults to the model's ``<custom><numeric name="acceleration_limits">``
                if present, else ``None``.
            jerk_limits: Joint jerk limits, shape ``(nv,)``, > 0. Defaults to the
                model's ``<custom><numeric name="jerk_limits">`` if present, else ``None``.
            package_dirs: Folders holding ROS packages, to resolve a URDF's
                ``package://`` mesh paths (see :mod:`bfr_qp.urdf`: a URDF is recognised by
                its ``.urdf`` suffix or its ``<robot>`` root; its fixed-joint links stay
                bodies, its velocity limits are read, unresolved meshes are dropped).
            joints: Names of the controlled joints (default: the frame's kinematic
                chain); the others are held still. See :attr:`Robot.joints`.

        Warns:
            BfrWarning: The robot has no joint velocity limits (controllers then command
                any speed), or its home configuration is outside the joint limits.

        Returns:
            The validated robot.

        Raises:
            InvalidModelError: The file cannot be read or compiled, the model has a
                free/ball joint or no joint, the frame type is not site/body, the frame
                does not exist (the message lists the available names) or is fixed
                to the world, the model's velocity-limit numeric has the wrong size, a
                name in ``joints`` is no joint of the model or none of them moves the frame.
            InvalidConfigurationError: ``home`` has the wrong shape or is not finite.
            InvalidParameterError: ``velocity_limits``, ``acceleration_limits`` or
                ``jerk_limits`` has the wrong shape, is not finite or is not positive,
                or ``joints`` is not a non-empty sequence of distinct names.

        """
        mj_model, urdf_velocity, default_name = _load_model(model, package_dirs)
        _check_joints(mj_model)
        _check_frame(mj_model, frame_name, frame_type)

        if home is None:
            key_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
            home = mj_model.key_qpos[key_id].copy() if key_id >= 0 else mj_model.qpos0.copy()

        limits = {
            "velocity_limits": velocity_limits,
            "acceleration_limits": acceleration_limits,
            "jerk_limits": jerk_limits,
        }
        for field_name, numeric in _LIMIT_FIELDS.items():
            if limits[field_name] is None:
                limits[field_name] = _numeric_limits(mj_model, numeric)
        if limits["velocity_limits"] is None and urdf_velocity:
            limits["velocity_limits"] = _urdf_velocity_limits(mj_model, urdf_velocity)

        if name is None:
            name = _model_name(mj_model) if default_name == "robot" else default_name
            name = name or "robot"

        robot = cls(
            name=name,
            model=mj_model,
            frame_name=frame_name,
            frame_type=frame_type,
            home=np.asarray(home, dtype=float),
            joints=joints,  # type: ignore[arg-type]  # validated in __post_init__
            **{k: (None if v is None else np.asarray(v, dtype=float)) for k, v in limits.items()},
        )
        _warn_about_limits(robot)
        return robot

    # ---------------------------------------------------------------- properties
    @property
    def nq(self) -> int:
        """Number of configuration coordinates (equals :attr:`nv`)."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of degrees of freedom."""
        return int(self.model.nv)

    @property
    def controlled(self) -> np.ndarray:
        """Boolean mask, shape ``(nv,)``: ``True`` for the joints in :attr:`joints`."""
        return self._controlled  # type: ignore[attr-defined]

    def with_joints(self, joints: Sequence[str] | None) -> Robot:
        """This robot with other controlled joints (``None``: the frame's chain).

        Raises:
            InvalidParameterError: ``joints`` is not a non-empty sequence of distinct names.
            InvalidModelError: A name is not a joint of the model.
        """
        return replace(self, joints=joints)  # type: ignore[arg-type]  # validated

    @property
    def limited(self) -> np.ndarray:
        """Boolean mask, shape ``(nv,)``: ``True`` where the joint has a range."""
        mask = np.zeros(self.nv, dtype=bool)
        mask[self.model.jnt_dofadr] = self.model.jnt_limited.astype(bool)
        return mask

    @property
    def lower(self) -> np.ndarray:
        """Lower joint bounds, shape ``(nq,)``; ``-inf`` for unlimited joints."""
        lo = np.full(self.nq, -np.inf)
        lim = self.model.jnt_limited.astype(bool)
        lo[self.model.jnt_qposadr[lim]] = self.model.jnt_range[lim, 0]
        return lo

    @property
    def upper(self) -> np.ndarray:
        """Upper joint bounds, shape ``(nq,)``; ``+inf`` for unlimited joints."""
        hi = np.full(self.nq, np.inf)
        lim = self.model.jnt_limited.astype(bool)
        hi[self.model.jnt_qposadr[lim]] = self.model.jnt_range[lim, 1]
        return hi

    @property
    def frame_id(self) -> int:
        """MuJoCo id of the driven frame (site id or body id)."""
        return int(mujoco.mj_name2id(self.model, _FRAME_OBJ[self.frame_type], self.frame_name))

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names in qpos order (``""`` for an unnamed joint)."""
        order = np.argsort(self.model.jnt_qposadr, kind="stable")
        return tuple(self.model.joint(int(j)).name for j in order)

    # ------------------------------------------------------------------- methods
    def velocity_limit_map(self) -> dict[str, float]:
        """Return the velocity limits keyed by joint name, as ``mink.VelocityLimit`` wants.

        Returns:
            ``{joint_name: limit}`` for every joint, or ``{}`` if the robot has no
            velocity limits.

        Raises:
            InvalidModelError: A joint has no name (it cannot be keyed).

        """
        if self.velocity_limits is None:
            return {}
        out: dict[str, float] = {}
        for j in range(self.model.njnt):
            jname = self.model.joint(j).name
            if not jname:
                raise InvalidModelError(
                    f"joint {j} of robot {self.name!r} has no name; velocity_limit_map "
                    "needs named joints"
                )
            out[jname] = float(self.velocity_limits[self.model.jnt_dofadr[j]])
        return out

    def check_configuration(self, q: object, name: str = "q") -> np.ndarray:
        """Validate a configuration's shape and finiteness (not its limits).

        Args:
            q: Array-like configuration.
            name: Argument name used in the error message.

        Returns:
            A new float64 array of shape ``(nq,)``.

        Raises:
            InvalidConfigurationError: ``q`` is not numeric, not of shape ``(nq,)``
                or not finite. The message names ``name`` and shows the shape/values.

        """
        return _as_float_vector(q, name, self.nq, InvalidConfigurationError)

    def frame_pose(self, q: object | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World pose ``(R, p)`` of the controlled frame at ``q`` (default: home).

        Args:
            q: Configuration, shape ``(nq,)``; ``None`` for :attr:`home`.

        Returns:
            Rotation matrix (3, 3) and position (3,).
        """
        qv = self.home if q is None else self.check_configuration(q)
        data = mujoco.MjData(self.model)
        data.qpos[:] = qv
        mujoco.mj_kinematics(self.model, data)
        if self.frame_type == "site":
            R, p = data.site_xmat[self.frame_id], data.site_xpos[self.frame_id]
        else:
            R, p = data.xmat[self.frame_id], data.xpos[self.frame_id]
        return R.reshape(3, 3).copy(), p.copy()

    def is_within_limits(self, q: object, tol: float = 0.0) -> bool:
        """Tell whether ``lower - tol <= q <= upper + tol`` for every coordinate.

        Args:
            q: Array-like configuration, shape ``(nq,)``.
            tol: Non-negative slack added to both bounds.

        Returns:
            ``True`` if every coordinate is within its (slackened) bounds.

        Raises:
            InvalidConfigurationError: ``q`` is malformed (see
                :meth:`check_configuration`).
            InvalidParameterError: ``tol`` is negative or not finite.

        """
        tol_f = float(tol)
        if not np.isfinite(tol_f) or tol_f < 0.0:
            raise InvalidParameterError(f"tol must be finite and >= 0, got {tol!r}")
        qv = self.check_configuration(q)
        return bool(np.all(qv >= self.lower - tol_f) and np.all(qv <= self.upper + tol_f))


# ---------------------------------------------------------------------- helpers


def _load_model(
    model: object, package_dirs: tuple[str | os.PathLike[str], ...]
) -> tuple[mujoco.MjModel, dict[str, float] | None, str]:
    """``(model, URDF velocity limits or None, default name)`` from what the user gave."""
    if isinstance(model, mujoco.MjModel):
        return model, None, "robot"
    if not isinstance(model, (str, os.PathLike)):
        raise InvalidModelError(
            "model must be a mujoco.MjModel, an MJCF file path or an MJCF string, "
            f"got {type(model).__name__}"
        )
    text = os.fspath(model)
    if isinstance(text, str) and text.lstrip().startswith("<"):
        if is_urdf(text):
            mj_model, velocity = load_urdf(text, package_dirs, from_string=True)
            return mj_model, velocity, "robot"
        return _compile(text, from_string=True), None, "robot"
    path = Path(text)
    if not path.is_file():
        raise InvalidModelError(f"model file not found: {str(path)!r}")
    if path.suffix.lower() == ".urdf":
        mj_model, velocity = load_urdf(path, package_dirs)
        return mj_model, velocity, path.stem
    return _compile(str(path), from_string=False), None, path.stem


def _warn_about_limits(robot: Robot) -> None:
    """Warn about a robot without velocity limits or with a home outside its joint limits."""
    if robot.velocity_limits is None:
        warnings.warn(
            f"robot {robot.name!r} has no joint velocity limits: the controllers will "
            "command any joint speed; pass velocity_limits=... (or a model numeric "
            "'velocity_limits')",
            BfrWarning,
            stacklevel=3,
        )
    if not robot.is_within_limits(robot.home):
        beyond = np.flatnonzero((robot.home < robot.lower) | (robot.home > robot.upper))
        warnings.warn(
            f"robot {robot.name!r}: the home configuration is outside the joint limits "
            f"on joints {[robot.joint_names[j] for j in beyond]}",
            BfrWarning,
            stacklevel=3,
        )


def _compile(source: str, *, from_string: bool) -> mujoco.MjModel:
    """Compile an MJCF string or file, mapping MuJoCo's errors to InvalidModelError."""
    try:
        if from_string:
            return mujoco.MjModel.from_xml_string(source)
        return mujoco.MjModel.from_xml_path(source)
    except ValueError as exc:
        where = "model string" if from_string else f"model file {source!r}"
        raise InvalidModelError(f"could not compile {where}: {exc}") from exc


def _check_joints(model: mujoco.MjModel) -> None:
    """Require at least one joint and only hinge/slide joints (so ``nq == nv``)."""
    if model.njnt == 0 or model.nv == 0:
        raise InvalidModelError("model has no joints; a robot needs at least one hinge/slide")
    bad = [
        (model.joint(j).name or f"#{j}", _JOINT_TYPE_NAMES.get(int(t), str(int(t))))
        for j, t in enumerate(model.jnt_type)
        if int(t) not in _ALLOWED_JOINTS
    ]
    if bad:
        listing = ", ".join(f"{n!r} ({t})" for n, t in bad)
        raise InvalidModelError(
            f"model has unsupported joints {listing}; only hinge and slide joints are "
            "allowed because the controllers assume qpos and qvel share coordinates"
        )
    if model.nq != model.nv:  # pragma: no cover - implied by the joint check
        raise InvalidModelError(f"model has nq={model.nq} != nv={model.nv}")


def _check_frame(model: mujoco.MjModel, frame_name: object, frame_type: object) -> None:
    """Validate ``frame_type`` and that ``frame_name`` exists and moves."""
    if not isinstance(frame_type, str) or frame_type not in _FRAME_OBJ:
        raise InvalidModelError(
            f"frame_type must be one of {list(FRAME_TYPES)}, got {frame_type!r}"
        )
    obj = _FRAME_OBJ[frame_type]
    count = model.nsite if frame_type == "site" else model.nbody
    fid = mujoco.mj_name2id(model, obj, frame_name) if isinstance(frame_name, str) else -1
    if fid < 0:
        available = _names(model, obj, count)
        raise InvalidModelError(
            f"frame_name {frame_name!r} is not a {frame_type} of the model; available "
            f"{frame_type} names: {available}"
        )
    body = int(model.site_bodyid[fid]) if frame_type == "site" else fid
    if int(model.body_weldid[body]) == 0:
        raise InvalidModelError(
            f"frame_name {frame_name!r} ({frame_type}) is fixed to the world; no joint moves it"
        )


def _positive_limits(value: object, name: str, nv: int) -> np.ndarray:
    """A finite, strictly positive limit vector of shape ``(nv,)``."""
    arr = _as_float_vector(value, name, nv, InvalidParameterError)
    if (arr <= 0.0).any():
        idx = np.flatnonzero(arr <= 0.0).tolist()
        raise InvalidParameterError(
            f"{name} must be > 0; entries at indices {idx} are {arr[idx].tolist()}"
        )
    return arr


def _urdf_velocity_limits(model: mujoco.MjModel, by_name: dict[str, float]) -> np.ndarray | None:
    """Velocity limits in dof order from a URDF's per-joint values (all joints or none)."""
    out = np.empty(model.nv)
    missing = []
    for j in range(model.njnt):
        name = model.joint(j).name
        if name in by_name:
            out[model.jnt_dofadr[j]] = by_name[name]
        else:
            missing.append(name)
    if missing:
        warnings.warn(
            f"URDF joints {missing} give no velocity limit; the URDF's limits are not used",
            BfrWarning,
            stacklevel=3,
        )
        return None
    return out


def _numeric_limits(model: mujoco.MjModel, numeric: str) -> np.ndarray | None:
    """Read a per-joint limit custom numeric (``velocity_limits`` ...) of a model, if any."""
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, numeric)
    if nid < 0:
        return None
    data = np.array(model.numeric(nid).data, dtype=np.float64)
    if data.shape != (model.nv,):
        raise InvalidModelError(
            f"model numeric {numeric!r} has {data.size} entries, expected nv={model.nv}"
        )
    return data


# ---------------------------------------------------------------- shipped robots
# Robots other modules add (bfr_qp.mesh_models: "panda_mesh", "iiwa14_mesh"): name -> loader.
_REGISTERED: dict[str, Callable[[], Robot]] = {}


def register_robot(name: str, loader: Callable[[], Robot]) -> None:
    """Make :func:`load_robot` accept ``name``, built by ``loader()`` (a fresh robot each call).

    Raises:
        InvalidParameterError: ``name`` is a shipped robot's or is registered already.

    """
    if name in _SHIPPED or name in _REGISTERED:
        raise InvalidParameterError(f"robot name {name!r} is taken")
    _REGISTERED[name] = loader


def available_robots() -> tuple[str, ...]:
    """Return the names accepted by :func:`load_robot`.

    Returns:
        ``("panda", "iiwa14", "planar3")`` and the registered robots, e.g.
        ``"panda_mesh"`` and ``"iiwa14_mesh"`` of :mod:`bfr_qp.mesh_models` (these need
        the extra ``bfr_qp[models]``).

    """
    return tuple(_SHIPPED) + tuple(_REGISTERED)


def load_robot(name: str) -> Robot:
    """Load one of the robots shipped in ``bfr_qp/models`` (or a registered one).

    Each call compiles a fresh model, so callers may modify it freely.

    Args:
        name: One of :func:`available_robots`; ``"panda_mesh"`` and ``"iiwa14_mesh"``
            (:mod:`bfr_qp.mesh_models`) need the extra ``bfr_qp[models]``.

    Returns:
        The robot, driving its ``"tool"`` site, with the ``"home"`` keyframe as home
        and the published velocity limits.

    Raises:
        UnknownNameError: ``name`` is not a shipped robot; the message lists the valid
            names.
        MissingDependencyError: A mesh robot without the extra ``bfr_qp[models]``.

    """
    if isinstance(name, str) and name in _REGISTERED:
        return _REGISTERED[name]()
    if not isinstance(name, str) or name not in _SHIPPED:
        valid = ", ".join(repr(n) for n in available_robots())
        raise UnknownNameError(f"unknown robot name {name!r}; valid names: {valid}")
    filename, frame_name, frame_type = _SHIPPED[name]
    xml = (resources.files("bfr_qp") / "models" / filename).read_text(encoding="utf-8")
    model = _compile(xml, from_string=True)
    return Robot.from_model(model, frame_name=frame_name, frame_type=frame_type, name=name)
