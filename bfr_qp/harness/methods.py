"""Registry of the methods the harness compares (docs/conventions.md, section 6).

Each method is a factory ``factory(robot, path, region, gains, solver) -> controller``
whose controller has ``step(q, t, dt) -> ControlStep``. ``gains`` is the scenario's
``[gains]`` table: ``kp`` and ``kn`` are shared by every method (mapped to mink's task
and posture gains by :mod:`bfr_qp.baselines`); ``saturation`` and ``damping`` only
concern the analytic law. A scenario with a ``[secondary]`` table adds its
:class:`~bfr_qp.harness.secondary.SecondarySetup` under the key ``"secondary"``: the
law's and the QP's methods take their objective from it, and ``bfr-qp`` its hard
minimum distance (the mink baselines ignore it).

A method that cannot be imported or built is an error
(:class:`~bfr_qp.exceptions.MethodUnavailableError`), never a silent omission: a
comparison without one of its methods is not the comparison that was asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from bfr_qp.controller import Controller
from bfr_qp.exceptions import MethodUnavailableError, UnknownNameError
from bfr_qp.paths import NominalPath
from bfr_qp.region import Region
from bfr_qp.robots import Robot

Factory = Callable[[Robot, NominalPath, Region, Mapping[str, Any], str], Controller]

__all__ = [
    "METHODS",
    "Method",
    "available_methods",
    "build_method",
    "check_method",
    "get_method",
]


@dataclass(frozen=True)
class Method:
    """A compared method.

    Attributes:
        name: Registry name (``classic``, ``bfr-analytic``, ...).
        description: One line for ``--list`` and the report.
        factory: Builds the controller.
        uses_solver: Whether ``--solver`` changes it.
        module: The module that implements it (imported by :func:`check_method`).

    """

    name: str
    description: str
    factory: Factory
    uses_solver: bool
    module: str


def _law_kwargs(gains: Mapping[str, Any], robot: Robot, region: Region) -> dict[str, Any]:
    out: dict[str, Any] = {"kp": gains["kp"], "kn": gains["kn"]}
    if "damping" in gains:
        out["damping"] = gains["damping"]
    out.update(_objective(gains, robot, region))
    return out


def _objective(gains: Mapping[str, Any], robot: Robot, region: Region) -> dict[str, Any]:
    """``{"objective": ...}`` from the scenario's secondary setup, or ``{}`` (the default)."""
    setup = gains.get("secondary")
    return {} if setup is None else {"objective": setup.objective(robot, region)}


def _classic(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], solver: str
) -> Controller:
    from bfr_qp.law import classic_controller

    return classic_controller(robot, path, region, **_law_kwargs(gains, robot, region))


def _analytic_law(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], clip: str
) -> Controller:
    """The paper's law with the scenario's gains and the given ``secondary_clip``."""
    from bfr_qp.law import AnalyticController

    kwargs = _law_kwargs(gains, robot, region)
    if "saturation" in gains:
        kwargs["saturation"] = gains["saturation"]
    return AnalyticController(robot, path, region, secondary_clip=clip, **kwargs)


def _analytic(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], solver: str
) -> Controller:
    return _analytic_law(robot, path, region, gains, "axis")


def _analytic_direction(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], solver: str
) -> Controller:
    return _analytic_law(robot, path, region, gains, "direction")


def _qp(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], solver: str
) -> Controller:
    from bfr_qp.qp import QPController  # lazy: the QP lives in its own module

    setup = gains.get("secondary")
    limits = () if setup is None else tuple(setup.collision_limits(robot))
    return QPController(
        robot,
        path,
        region,
        kp=gains["kp"],
        kn=gains["kn"],
        solver=solver,
        extra_limits=limits,
        **_objective(gains, robot, region),
    )


def _mink_soft(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], solver: str
) -> Controller:
    from bfr_qp.baselines import MinkSoftController

    return MinkSoftController(robot, path, region, kp=gains["kp"], kn=gains["kn"], solver=solver)


def _mink_clamp(
    robot: Robot, path: NominalPath, region: Region, gains: Mapping[str, Any], solver: str
) -> Controller:
    from bfr_qp.baselines import MinkClampController

    return MinkClampController(robot, path, region, kp=gains["kp"], kn=gains["kn"], solver=solver)


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method(
            "classic",
            "full-task tracking, eqs. 5-6, null-space gradient of H",
            _classic,
            False,
            "bfr_qp.law",
        ),
        Method(
            "bfr-analytic",
            "the paper's law, eqs. 5, 8-12 (docs/conventions.md, section 3)",
            _analytic,
            False,
            "bfr_qp.law",
        ),
        Method(
            "bfr-analytic-dir",
            "the paper's law with xdot_A scaled as a whole, not clipped per axis "
            "(docs/theory.md, direction-preserving saturation)",
            _analytic_direction,
            False,
            "bfr_qp.law",
        ),
        Method(
            "bfr-qp",
            "region A as QP inequalities inside mink (docs/conventions.md, section 4)",
            _qp,
            True,
            "bfr_qp.qp",
        ),
        Method(
            "mink-soft",
            "mink FrameTask, zero cost on bounded/free axes + posture",
            _mink_soft,
            True,
            "bfr_qp.baselines",
        ),
        Method(
            "mink-clamp",
            "mink FrameTask on the pose clamped into A (SE3.clamp) + posture",
            _mink_clamp,
            True,
            "bfr_qp.baselines",
        ),
    )
}


def available_methods() -> list[str]:
    """Registry names in comparison order."""
    return list(METHODS)


def get_method(name: str) -> Method:
    """The method called ``name``.

    Raises:
        UnknownNameError: Unknown name (the message lists the valid ones).

    """
    if name not in METHODS:
        raise UnknownNameError(
            f"unknown method {name!r}; valid methods: {', '.join(available_methods())}"
        )
    return METHODS[name]


def check_method(name: str) -> Method:
    """The method called ``name``, after importing the module that implements it.

    Raises:
        UnknownNameError: Unknown name (the message lists the valid ones).
        MethodUnavailableError: Its module cannot be imported (the message says why).

    """
    method = get_method(name)
    try:
        importlib.import_module(method.module)
    except Exception as exc:
        raise MethodUnavailableError(
            f"method {name!r} is unavailable: importing {method.module} failed "
            f"({type(exc).__name__}: {exc})"
        ) from exc
    return method


def build_method(
    name: str,
    robot: Robot,
    path: NominalPath,
    region: Region,
    gains: Mapping[str, Any],
    solver: str,
) -> Controller:
    """Build the controller of method ``name`` for one scenario.

    Args:
        name: Registry name.
        robot: Robot of the scenario.
        path: Nominal path.
        region: Region A.
        gains: The scenario's ``[gains]`` table.
        solver: QP solver name (ignored by the methods without a QP).

    Returns:
        The controller.

    Raises:
        UnknownNameError: Unknown name.
        MethodUnavailableError: The method cannot be imported, or its factory raised
            (the original exception is chained and named in the message).

    """
    method = check_method(name)
    try:
        return method.factory(robot, path, region, gains, solver)
    except Exception as exc:
        raise MethodUnavailableError(
            f"method {name!r} could not be built ({type(exc).__name__}: {exc})"
        ) from exc
