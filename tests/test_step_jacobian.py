"""The step Jacobian (bfr_qp.feedforward.step_linearisation, docs/theory.md "The step Jacobian").

The step form predicts where a step lands as ``delta(q, t + dt) + J dq``. Its error is
second order in ``dq`` only with ``J = J_delta(q, t + dt)``; with ``J_delta(q, t)`` it is
first order, ``|omega_d| dt |J dq|``, wherever the nominal turns.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from bfr_qp import (
    AnalyticController,
    FixedOrientation,
    Line,
    MinimumJerkTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    swing_twist,
)
from bfr_qp.controller import DeviationController
from bfr_qp.coordinates import coordinate_excess
from bfr_qp.deviation import pose_deviation
from bfr_qp.feedforward import step_feedforward, step_linearisation
from bfr_qp.qp import QPController

DT = 0.004


def _spin_path(robot, q: np.ndarray, angle: float = 4.0, duration: float = 0.5) -> NominalPath:
    """A line along world y while the nominal turns ``angle`` about its own z axis."""
    R, p = robot.frame_pose(q)
    return NominalPath(
        Line(p, p + np.array([0.0, 0.046875, 0.0])),
        RotationAboutAxis(R, [0.0, 0.0, 1.0], angle),
        MinimumJerkTiming(duration),
    )


def _landed(robot, q: np.ndarray, path: NominalPath, t: float, chart: str, twist) -> np.ndarray:
    """``delta(q, t)`` by forward kinematics on a fresh state (an independent evaluation)."""
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(robot.model, data)
    site = mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_SITE, robot.frame_name)
    R, p = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
    R_d, p_d = path.pose(t)
    return pose_deviation(R, p, R_d, p_d, chart, twist)


@pytest.mark.parametrize("chart", ["rotation_vector", "swing_twist"])
def test_step_jacobian_is_the_jacobian_at_the_end_of_the_step(iiwa14, chart) -> None:
    q = iiwa14.home + np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.2, 0.4])
    path = _spin_path(iiwa14, iiwa14.home)
    region = Region.from_axes(["x", "y", "z"], {"rx": (-0.3, 0.3), "ry": (-0.3, 0.3)}, ["rz"],
                              rotation=chart)  # fmt: skip
    ctrl = DeviationController(iiwa14, path, region)
    t = 0.2
    _, dev, _ = ctrl.evaluate(q, t)
    rate, J = step_linearisation(dev, path, t, DT, "step", ctrl.frame, ctrl.configuration.data)
    # Its rate is the step feedforward, from the same evaluation at t + dt.
    assert np.abs(rate - step_feedforward(dev, path, t, DT)).max() < 1e-12
    _, later, _ = DeviationController(iiwa14, path, region).evaluate(q, t + DT)
    assert np.abs(J - later.jacobian).max() < 1e-12
    # The nominal turns ~0.06 rad in the step: the Jacobian at t is not the one at t + dt.
    assert np.abs(J - dev.jacobian).max() > 1e-3
    # Finite differences of delta(q, t + dt) in q.
    h = 1e-6
    fd = np.empty_like(J)
    for j in range(iiwa14.nv):
        e = np.zeros(iiwa14.nv)
        e[j] = h
        twist = float(dev.delta[5]) if chart == "swing_twist" else None
        plus = _landed(iiwa14, q + e, path, t + DT, chart, twist)
        minus = _landed(iiwa14, q - e, path, t + DT, chart, twist)
        fd[:, j] = (plus - minus) / (2 * h)
    assert np.abs(J - fd).max() < 1e-7


def test_step_jacobian_is_the_deviations_own_where_it_does_not_change(iiwa14) -> None:
    q = iiwa14.home + np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.2, 0.4])
    R, p = iiwa14.frame_pose(iiwa14.home)
    fixed = NominalPath(Line(p, p + np.array([0.0, 0.1, 0.0])), FixedOrientation(R),
                        MinimumJerkTiming(0.5))  # fmt: skip
    spin = _spin_path(iiwa14, iiwa14.home)
    region = Region.from_axes(["x", "y", "z", "rx", "ry"], {}, ["rz"])
    for path, t, form in ((fixed, 0.2, "step"), (spin, 0.2, "derivative"), (spin, 0.499, "step"),
                          (spin, 0.5, "step")):  # fmt: skip
        ctrl = DeviationController(iiwa14, path, region)
        _, dev, _ = ctrl.evaluate(q, t)
        J = step_linearisation(dev, path, t, DT, form, ctrl.frame, ctrl.configuration.data)[1]
        assert J is dev.jacobian, (t, form)


def test_step_prediction_error_is_second_order_only_with_the_step_jacobian(iiwa14) -> None:
    """Halving dq quarters the miss of ``delta(q, t + dt) + J_step dq``; with ``J(t)`` it
    only halves (a first-order miss, the nominal's turn over the step)."""
    q = iiwa14.home + np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.2, 0.4])
    path = _spin_path(iiwa14, iiwa14.home)
    region = Region.from_axes(["x", "y", "z", "rx", "ry"], {}, ["rz"])
    ctrl = DeviationController(iiwa14, path, region)
    t = 0.25
    _, dev, _ = ctrl.evaluate(q, t)
    J_step = step_linearisation(dev, path, t, DT, "step", ctrl.frame, ctrl.configuration.data)[1]
    ff = step_feedforward(dev, path, t, DT)
    direction = np.random.default_rng(5).normal(size=iiwa14.nv)
    direction *= 0.01 / np.linalg.norm(direction)
    misses: dict[str, list[float]] = {"step": [], "t": []}
    for scale in (1.0, 0.5, 0.25):
        dq = scale * direction
        landed = _landed(iiwa14, q + dq, path, t + DT, "rotation_vector", None)
        for name, J in (("step", J_step), ("t", dev.jacobian)):
            misses[name].append(float(np.abs(landed - (dev.delta + J @ dq + ff * DT)).max()))
    for a, b in zip(misses["step"], misses["step"][1:]):
        assert 0.2 < b / a < 0.3  # O(|dq|^2)
    for a, b in zip(misses["t"], misses["t"][1:]):
        assert 0.4 < b / a < 0.6  # O(|dq|): the frame's turn
    assert misses["t"][0] > 5 * misses["step"][0]


def _spin_case(iiwa14):
    """The multi-turn spin on which the law left its x bound by 1.08e-3 of the width with
    the Jacobian at t (found by tests/test_properties_spin.py): a 10 mm band on x held
    while the nominal turns 4 rad in 0.5 s (15 rad/s at its peak) along a line."""
    q0 = np.array([-1.4835298641951802, 0.0, 0.0, 1.0471975511965979, 0.7417649320975901,
                   1.0471975511965979, 0.7635815477475192])  # fmt: skip
    R, p = iiwa14.frame_pose(q0)
    R0 = R @ swing_twist.rotation(np.array([0.0, 0.0, 1.0])).T
    path = NominalPath(
        Line(p, p + np.array([0.0, 0.046875, 0.0])),
        RotationAboutAxis(R0, [0.0, 0.0, 1.0], 4.0),
        MinimumJerkTiming(0.5),
    )
    region = Region.from_axes(
        ["y"], {"x": (-0.002, 0.0078125), "z": (-0.015625, 0.015625)}, ["rz"],
        rotation="swing_twist", tilt_cone=0.25,
    )  # fmt: skip
    return q0, path, region


def _worst_excess(controller, q0: np.ndarray, region: Region, steps: int) -> float:
    q, worst = q0.copy(), 0.0
    for k in range(steps + 1):
        step = controller.step(q, min(k * DT, 0.5), DT)
        assert step.info.get("task_speed_scale", 1.0) == 1.0
        worst = max(
            worst, float(coordinate_excess(region, step.deviation.delta, step.bounds).max())
        )
        q = q + step.qdot * DT
    return worst


def test_law_holds_a_band_through_a_fast_spin(iiwa14) -> None:
    q0, path, region = _spin_case(iiwa14)
    law = AnalyticController(iiwa14, path, region, kp=19.0, kn=1.0, saturation=0.5)
    assert _worst_excess(law, q0, region, int(math.ceil(0.5 / DT))) <= 1e-6


def test_qp_holds_a_band_through_a_fast_spin(iiwa14) -> None:
    q0, path, region = _spin_case(iiwa14)
    qp = QPController(iiwa14, path, region, kp=19.0, kn=1.0)
    assert _worst_excess(qp, q0, region, int(math.ceil(0.5 / DT))) <= 1e-6
