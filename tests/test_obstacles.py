"""Obstacles as data (bfr_qp.obstacles) and their scenario keys (docs/objectives.md)."""

from __future__ import annotations

import copy
import sys

import mink
import mujoco
import numpy as np
import pytest

from bfr_qp.exceptions import InvalidModelError, InvalidParameterError, UnknownNameError
from bfr_qp.harness.scenarios import SCENARIO_DIR, ScenarioError, parse_scenario
from bfr_qp.objectives import body_geoms
from bfr_qp.obstacles import OBSTACLE_BIT, Obstacle, robot_with_obstacles

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _data(name: str) -> dict:
    return tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8"))


def test_obstacles_enter_the_model_where_and_as_given() -> None:
    box = Obstacle("b", "box", [0.5, 0.1, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0, np.pi / 2])
    bar = Obstacle("c", "capsule", [0.4, -0.3, 0.6], [0.02, 0.1])
    robot = robot_with_obstacles("panda", [box, bar], ["link7"])
    model, data = robot.model, mujoco.MjData(robot.model)
    mujoco.mj_kinematics(model, data)
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "b")
    assert np.allclose(data.geom_xpos[b], [0.5, 0.1, 0.2])
    assert np.allclose(model.geom_size[b], [0.1, 0.2, 0.3])
    assert np.allclose(data.geom_xmat[b].reshape(3, 3) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert model.geom_bodyid[b] == 0 and model.geom_contype[b] == OBSTACLE_BIT
    for g in body_geoms(model, ["link7"]):
        assert model.geom_conaffinity[g] & OBSTACLE_BIT
    for g in body_geoms(model, ["link5"]):
        assert model.geom_conaffinity[g] == 0  # not named: untouched
    # The robot itself is unchanged: same limits, home and frame.
    assert robot.nq == 7 and robot.frame_name == "tool" and robot.velocity_limits is not None


def test_mink_sees_the_pairs() -> None:
    box = Obstacle("b", "box", [0.5, 0.0, 0.5], [0.05, 0.05, 0.05])
    robot = robot_with_obstacles("panda", [box], ["link6", "link7"])
    limit = mink.CollisionAvoidanceLimit(
        robot.model, [(body_geoms(robot.model, ["link6", "link7"]), ["b"])]
    )
    assert len(limit.geom_id_pairs) == 2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kind": "sphere"}, "kind"),
        ({"size": [0.1, 0.1]}, "size"),
        ({"size": [0.1, -0.1, 0.1]}, "sizes"),
        ({"position": [0.0, np.nan, 0.0]}, "position"),
        ({"name": ""}, "name"),
    ],
)
def test_bad_obstacles_raise(kwargs: dict, match: str) -> None:
    args = {"name": "b", "kind": "box", "position": [0, 0, 0], "size": [0.1, 0.1, 0.1]}
    args.update(kwargs)
    with pytest.raises(InvalidParameterError, match=match):
        Obstacle(**args)


def test_bad_models_raise() -> None:
    box = Obstacle("b", "box", [0.5, 0.0, 0.5], [0.05, 0.05, 0.05])
    with pytest.raises(InvalidModelError, match="no_body"):
        robot_with_obstacles("panda", [box], ["no_body"])
    with pytest.raises(InvalidModelError, match="already"):
        robot_with_obstacles("panda", [box, box])
    with pytest.raises(UnknownNameError, match="robot"):
        robot_with_obstacles("ur5", [box])


def test_scenario_obstacle_keys_are_checked() -> None:
    data = _data("panda_spray_fixture")
    bad = copy.deepcopy(data)
    bad["obstacles"][0]["type"] = "cone"
    with pytest.raises(ScenarioError, match="obstacles"):
        parse_scenario(bad, "bad")
    bad = copy.deepcopy(data)
    bad["obstacles"][0]["size"] = [0.1, 0.1]
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]"):
        parse_scenario(bad, "bad")
    bad = copy.deepcopy(data)
    bad["secondary"]["obstacles"] = ["wall"]
    with pytest.raises(ScenarioError, match="secondary.obstacles"):
        parse_scenario(bad, "bad")
    bad = copy.deepcopy(data)
    bad["secondary"]["colour"] = "red"
    with pytest.raises(ScenarioError, match="secondary"):
        parse_scenario(bad, "bad")
    bad = copy.deepcopy(data)
    del bad["secondary"]["robot_bodies"]
    with pytest.raises(ScenarioError, match="robot_bodies"):
        parse_scenario(bad, "bad")


def test_scenario_without_secondary_keeps_the_default() -> None:
    scenario = parse_scenario(_data("panda_spray"), "panda_spray")
    assert scenario.secondary is None and scenario.obstacles == ()
    assert "secondary" not in scenario.gains
    loaded = parse_scenario(_data("panda_spray_fixture"), "panda_spray_fixture")
    assert loaded.secondary is not None and loaded.secondary.clearance == 0.1
    assert "secondary" not in loaded.describe()["gains"]
    assert loaded.describe()["obstacles"][0]["name"] == "fixture"
