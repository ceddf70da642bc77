"""bfr_qp: kinematic control with bounded functional redundancy.

The paper's analytic law (eqs. 5-12) and the same problem as a QP inside mink's
differential IK, sharing one implementation of the deviation coordinates.
"""

from . import exceptions, mesh_models
from .controller import Controller, ControlStep, DeviationController
from .dead_zone import dead_zone_limits, saturate, saturation_limits
from .deviation import Deviation, Frame, compute_deviation, deviation_from_pose
from .joint_limits import JointLimitPotential
from .knot_bounds import KnotBounds
from .law import AnalyticController, classic_controller
from .paths import (
    Circle,
    FixedOrientation,
    FixedPoint,
    Line,
    LinearTiming,
    MinimumJerkTiming,
    NominalPath,
    NominalPose,
    RotationAboutAxis,
    Waypoints,
)
from .pseudo_inverse import DampedLeastSquares
from .region import AXIS_NAMES, AxisKind, BoundRates, Region, RegionBounds
from .robots import Robot, available_robots, load_robot
from .simulation import Trajectory, simulate

__version__ = "0.1.0"

__all__ = [
    "AXIS_NAMES",
    "AnalyticController",
    "AxisKind",
    "BoundRates",
    "Circle",
    "ControlStep",
    "Controller",
    "Deviation",
    "DampedLeastSquares",
    "DeviationController",
    "FixedOrientation",
    "FixedPoint",
    "Frame",
    "JointLimitPotential",
    "KnotBounds",
    "Line",
    "LinearTiming",
    "MinimumJerkTiming",
    "NominalPath",
    "NominalPose",
    "Region",
    "RegionBounds",
    "Robot",
    "RotationAboutAxis",
    "Trajectory",
    "Waypoints",
    "available_robots",
    "classic_controller",
    "compute_deviation",
    "dead_zone_limits",
    "deviation_from_pose",
    "exceptions",
    "load_robot",
    "mesh_models",
    "saturate",
    "saturation_limits",
    "simulate",
]
