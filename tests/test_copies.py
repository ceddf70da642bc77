"""Copies: controllers refuse them clearly; the pieces they are built from copy soundly.

A controller keeps views of its MuJoCo data and of its buffers (and the QP's DAQP
structures hold raw pointers). A copy made by ``copy.deepcopy`` or ``pickle`` would
compute from copies of those views, stale from the copy on: before the refusal, a
deep-copied classic controller's first step differed from the original's by 1.6 rad/s
on planar3_polish. So every controller raises ``NotCopyableError`` instead. The frame
and the distance queries, which users also hold on their own, copy with views of their
own arrays (``tests/test_objectives.py`` checks ``GeomDistances``).
"""

from __future__ import annotations

import copy
import pickle

import mujoco
import numpy as np
import pytest

from bfr_qp.deviation import Frame
from bfr_qp.exceptions import BfrError, NotCopyableError
from bfr_qp.harness.methods import available_methods, build_method
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.robots import load_robot


@pytest.mark.parametrize("how", ["copy", "deepcopy", "pickle"])
def test_every_controller_refuses_to_be_copied(how: str) -> None:
    sc = load_scenario("iiwa14_weld_clamp")  # a clearance objective, like the QP's pointers
    robot, path, region = sc.build()
    for method in available_methods():
        controller = build_method(method, robot, path, region, sc.gains, "daqp")
        controller.step(np.array(sc.start, dtype=float), 0.0, sc.dt)
        copier = {"copy": copy.copy, "deepcopy": copy.deepcopy, "pickle": pickle.dumps}[how]
        with pytest.raises(NotCopyableError, match="build a new controller") as caught:
            copier(controller)
        assert isinstance(caught.value, BfrError) and isinstance(caught.value, TypeError)
        assert type(controller).__name__ in str(caught.value)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_frame_reads_pose_and_jacobian_of_the_data_it_is_given(how: str) -> None:
    robot = load_robot("panda")
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    data = mujoco.MjData(robot.model)
    rng = np.random.default_rng(3)
    data.qpos[:] = robot.home
    mujoco.mj_kinematics(robot.model, data)
    mujoco.mj_comPos(robot.model, data)
    frame.pose(data), frame.jacobian(data)  # the original's views made
    twin = copy.deepcopy(frame) if how == "deepcopy" else pickle.loads(pickle.dumps(frame))
    for _ in range(3):
        data.qpos[:] = robot.home + 0.3 * rng.standard_normal(robot.nq)
        mujoco.mj_kinematics(robot.model, data)
        mujoco.mj_comPos(robot.model, data)
        fresh = Frame(robot.model, robot.frame_name, robot.frame_type)
        for a, b in zip(twin.pose(data), fresh.pose(data)):
            np.testing.assert_array_equal(a, b)
        jac = twin.jacobian(data)
        assert np.any(jac)
        np.testing.assert_array_equal(jac, fresh.jacobian(data))
