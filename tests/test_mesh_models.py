"""The meshed Panda and iiwa 14 (bfr_qp[models]): same kinematics, limits and physics."""

from __future__ import annotations

import copy
from importlib import metadata

import mujoco
import numpy as np
import pytest

from bfr_qp import mesh_models
from bfr_qp.exceptions import MissingDependencyError, UnknownNameError
from bfr_qp.harness.runner import run_scenario
from bfr_qp.harness.scenarios import load_scenario, parse_scenario
from bfr_qp.physics import dynamics_model, torque_limits
from bfr_qp.robots import available_robots, load_robot

PAIRS = [("panda_mesh", "panda"), ("iiwa14_mesh", "iiwa14")]
# Flange poses and Jacobians agree to round-off: both chains are the same products of
# rotations and translations, written with other intermediate frames for the iiwa.
POSE_TOL = 1e-12


@pytest.fixture(scope="module", params=PAIRS, ids=[p[0] for p in PAIRS])
def pair(request):
    mesh, shipped = request.param
    return load_robot(mesh), load_robot(shipped)


def test_registered_names_and_offline_files():
    assert {"panda_mesh", "iiwa14_mesh"} <= set(available_robots())
    assert mesh_models.available()
    for name in mesh_models.MESH_ROBOTS:
        path = mesh_models.model_file(name)
        assert path.is_file() and path.suffix == ".xml"
    dist = metadata.distribution(mesh_models.DISTRIBUTION)
    assert dist.metadata["License-Expression"] == "MIT"


def test_flange_poses_and_jacobians_equal_the_shipped_models(pair):
    mesh, shipped = pair
    rng = np.random.default_rng(7)
    dm, ds = mujoco.MjData(mesh.model), mujoco.MjData(shipped.model)
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(shipped.lower, shipped.upper)
        R1, p1 = mesh.frame_pose(q)
        R2, p2 = shipped.frame_pose(q)
        jm, js = np.zeros((2, 3, mesh.nv)), np.zeros((2, 3, shipped.nv))
        for robot, data, jac in ((mesh, dm, jm), (shipped, ds, js)):
            data.qpos[:] = q
            mujoco.mj_kinematics(robot.model, data)
            mujoco.mj_comPos(robot.model, data)
            mujoco.mj_jacSite(robot.model, data, jac[0], jac[1], robot.frame_id)
        worst = max(worst, np.abs(p1 - p2).max(), np.abs(R1 - R2).max(), np.abs(jm - js).max())
    assert worst < POSE_TOL


def test_limits_home_and_frame_are_the_shipped_ones(pair):
    mesh, shipped = pair
    assert mesh.frame_name == "tool" and mesh.frame_type == "site"
    np.testing.assert_array_equal(mesh.home, shipped.home)
    np.testing.assert_array_equal(mesh.lower, shipped.lower)
    np.testing.assert_array_equal(mesh.upper, shipped.upper)
    assert mesh.joint_names == shipped.joint_names
    for field in ("velocity_limits", "acceleration_limits", "jerk_limits"):
        a, b = getattr(mesh, field), getattr(shipped, field)
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(torque_limits(mesh), torque_limits(shipped))
    assert mesh.model.nu == 0 and mesh.model.nsensor == 0
    assert mesh.model.nmesh > 0
    assert set(mesh.model.geom_group) == {2}  # visual meshes only, no collision geoms


def test_physics_model_has_the_shipped_dynamics(pair):
    """The published inertials are re-expressed in the skin's body frames: same M(q), b(q)."""
    mesh, shipped = pair
    mm, ms = dynamics_model(mesh), dynamics_model(shipped)
    dm, ds = mujoco.MjData(mm), mujoco.MjData(ms)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(shipped.lower, shipped.upper)
        v = rng.uniform(-1.0, 1.0, shipped.nv)
        M = []
        for model, data in ((mm, dm), (ms, ds)):
            data.qpos[:], data.qvel[:] = q, v
            mujoco.mj_forward(model, data)
            full = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, data, full)
            M.append((full, data.qfrc_bias.copy()))
        np.testing.assert_allclose(M[0][0], M[1][0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(M[0][1], M[1][1], rtol=1e-9, atol=1e-9)


def test_each_load_is_a_fresh_model():
    a, b = load_robot("panda_mesh"), load_robot("panda_mesh")
    assert a.model is not b.model
    a.model.jnt_range[0] = [-0.1, 0.1]
    assert b.model.jnt_range[0, 1] == pytest.approx(2.8973)
    assert load_robot("panda_mesh").model.jnt_range[0, 1] == pytest.approx(2.8973)


def test_every_method_runs_on_the_mesh_robots_with_the_shipped_results():
    """A scenario on "panda_mesh" gives the figures of the same scenario on "panda"."""
    methods = ["classic", "bfr-analytic", "bfr-qp", "mink-soft", "mink-clamp"]
    for base_name, mesh_name in (("panda_spray", "panda_mesh"), ("iiwa14_weld", "iiwa14_mesh")):
        base = load_scenario(base_name)
        data = copy.deepcopy(base.data)
        data["robot"] = mesh_name
        meshed = parse_scenario(data, base.name, base.source)
        assert meshed.robot().name == mesh_name
        runs = [run_scenario(sc, methods, duration=0.6, plots=False) for sc in (base, meshed)]
        assert not runs[0]["skipped"] and not runs[1]["skipped"]
        for m in methods:
            a, b = runs[0]["methods"][m], runs[1]["methods"][m]
            assert b["completed"] and b["samples"] == a["samples"]
            assert b["bounds"]["worst_ratio"] == pytest.approx(a["bounds"]["worst_ratio"], rel=1e-6)
            assert b["joints"]["min_margin"] == pytest.approx(a["joints"]["min_margin"], rel=1e-9)
            assert b["joints"]["mean_H"] == pytest.approx(a["joints"]["mean_H"], rel=1e-9)
            assert b["tracking"]["position_max"] == pytest.approx(
                a["tracking"]["position_max"], rel=1e-5, abs=1e-12
            )


def test_skins_of_the_clips():
    for shipped, mesh in mesh_models.SKINS.items():
        model = mesh_models.skin_model(shipped)
        assert model is not None and model.nmesh > 0
        assert model.nq == load_robot(shipped).nq
        assert mesh_models.skin_model(mesh).nmesh == model.nmesh
    assert mesh_models.skin_model("planar3") is None


def test_missing_extra_is_a_clear_error(monkeypatch):
    real = metadata.distribution

    def distribution(name):
        if name == mesh_models.DISTRIBUTION:
            raise metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(metadata, "distribution", distribution)
    mesh_models._compiled.cache_clear()
    try:
        assert not mesh_models.available()
        assert mesh_models.skin_model("panda") is None
        with pytest.raises(MissingDependencyError, match=r"bfr_qp\[models\]"):
            load_robot("iiwa14_mesh")
    finally:
        mesh_models._compiled.cache_clear()
    with pytest.raises(UnknownNameError, match="panda_mesh"):
        load_robot("panda_meshed")
