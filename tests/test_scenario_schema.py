"""Scenario files are validated against the schema at load (issue 12, item 4).

Every malformed file exits ``bfr-qp compare`` with status 2 and one line naming the
file, the key (dotted path) and what was expected (docs/robustness.md, section 6).
"""

from __future__ import annotations

import copy
import sys

import pytest

import bfr_qp
from bfr_qp.harness import cli
from bfr_qp.harness.scenario_schema import (
    MAX_STEPS,
    TOP_LEVEL,
    ScenarioValidator,
    first_error,
    number,
    scenario_schema,
    schema_markdown,
    table,
)
from bfr_qp.harness.scenarios import (
    SCENARIO_DIR,
    ScenarioError,
    available_scenarios,
    load_scenario,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SPRAY = (SCENARIO_DIR / "panda_spray.toml").read_text(encoding="utf-8")

# (name, text replaced, replacement, key named, what the line says was expected)
CASES = [
    ("duration_text", "duration = 6.0", 'duration = "three"', "duration", "a finite number"),
    ("gains_number", "[gains]\nkp = 10.0\nkn = 20.0", "gains = 5", "gains", "a table"),
    ("kp_text", "kp = 10.0", 'kp = "ten"', "gains.kp", "a number > 0 or a list of 6"),
    ("kn_negative", "kn = 20.0", "kn = -1", "gains.kn", "a number >= 0"),
    ("damping_text", "kn = 20.0", 'kn = 20.0\ndamping = "lots"', "gains.damping", "a finite"),
    ("saturation_2", "kn = 20.0", "kn = 20.0\nsaturation = 2", "gains.saturation", "<= 1"),
    ("joint_text", "classic_joint = 3", 'classic_joint = "four"', "classic_joint", "an integer"),
    ("joint_float", "classic_joint = 3", "classic_joint = 3.0", "classic_joint", "an integer"),
    ("joint_range", "classic_joint = 3", "classic_joint = 9", "classic_joint", "index < 7"),
    ("z_three", "z = [-0.02, 0.02]", "z = [-0.002, 0, 0.002]", "region.bounded.z", "[lo, hi]"),
    ("z_one", "z = [-0.02, 0.02]", "z = [-0.002]", "region.bounded.z", "a pair [lo, hi]"),
    ("duration_huge", "duration = 6.0", "duration = 1e12", "duration", f"{MAX_STEPS} steps"),
    ("duration_nan", "duration = 6.0", "duration = nan", "duration", "a finite number"),
    ("duration_inf", "duration = 6.0", "duration = inf", "duration", "a finite number"),
    ("dt_bool", "dt = 0.004", "dt = true", "dt", "a finite number"),
    ("dt_zero", "dt = 0.004", "dt = 0", "dt", "a number > 0"),
    ("dt_long", "duration = 6.0", "duration = 0.003", "dt", "dt < duration"),
    ("kp_dt", "kp = 10.0", "kp = 500.0", "gains.kp", "kp * dt must be <= 1"),
    ("robot", 'robot = "panda"', 'robot = "ur5"', "robot", "one of 'panda'"),
    ("start_short", 'start = "home"', "start = [0, 1]", "start", "7 numbers"),
    ("start_word", 'start = "home"', 'start = "away"', "start", 'a list of numbers or "home"'),
    ("spiral", 'type = "line"', 'type = "spiral"', "path.position.type", "one of 'line'"),
    ("no_end", "end = [-0.05, 0.22, -0.35]", "", "path.position", "missing keys ['end']"),
    ("extra_key", 'task = "spray painting"', 'task = "x"\ncolour = 1', "(top level)", "unknown"),
    ("axis", "z = [-0.02, 0.02]", "w = [-0.02, 0.02]", "region.bounded", "one of 'x'"),
    ("axis_twice", 'free = ["rz"]', 'free = ["rz", "rz"]', "region.free", "no entry twice"),
    ("lo_positive", "z = [-0.02, 0.02]", "z = [0.01, 0.02]", "region", "lo=0.01"),
    ("frame", 'frame = "tool"', 'frame = "gripper"', "frame", "'gripper'"),
    ("note_blank", 'note = "The stroke', 'note = " "\nnot_note = "', "(top level)", "unknown"),
    ("physics_dt", "physics_dt = 0.001", "physics_dt = 0.0015", "physics_dt", "multiple"),
    ("physics_long", "physics_dt = 0.001", "physics_dt = 7.0", "physics_dt", "< duration"),
    (
        "timing_key",
        'type = "minimum_jerk"',
        'type = "minimum_jerk"\nspeed = 3',
        "path.timing",
        "['speed']",
    ),
    (
        "two_rotations",
        'rotation = "start"',
        'rotation = "start"\nrotvec = [0, 0, 1]',
        "path.orientation",
        "exactly one",
    ),
    ("not_toml", 'frame = "tool"', "frame = ", "not valid TOML", "line 7"),
    (
        "tilt_cone",
        'free = ["rz"]',
        'free = ["rz"]\ntilt_cone = "wide"',
        "region.tilt_cone",
        "finite",
    ),
]


def _compare(path, tmp_path, capsys) -> tuple[int, list[str]]:
    argv = ["compare", "--scenarios", str(path), "--output", str(tmp_path / "out"), "--quiet"]
    status = cli.main(argv)
    return status, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize(("name", "old", "new", "key", "expected"), CASES)
def test_bad_file_exits_2_with_one_line(name, old, new, key, expected, tmp_path, capsys):
    assert old in SPRAY, name
    path = tmp_path / f"{name}.toml"
    path.write_text(SPRAY.replace(old, new, 1), encoding="utf-8")
    status, lines = _compare(path, tmp_path, capsys)
    assert status == 2
    assert len(lines) == 1, lines
    assert str(path) in lines[0]
    assert f": {key}" in lines[0] and expected in lines[0], lines[0]
    assert not (tmp_path / "out").exists()  # refused before anything ran or was written


def test_errors_name_every_wrong_key_in_one_line():
    data = tomllib.loads(SPRAY)
    data["gains"]["kn"] = -1
    data["dt"] = "fast"
    line = first_error(data, scenario_schema())
    assert line is not None and "\n" not in line
    assert "also wrong:" in line and "gains.kn" in line and "dt" in line


@pytest.mark.parametrize("name", available_scenarios())
def test_shipped_files_are_valid_against_the_schema(name):
    data = tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text(encoding="utf-8"))
    assert first_error(data, scenario_schema()) is None


def test_schema_is_a_valid_json_schema_and_documented():
    schema = scenario_schema()
    ScenarioValidator.check_schema(schema)
    text = schema_markdown()
    for key in TOP_LEVEL:
        assert f"| `{key}` |" in text
    for key in ("gains.kn", "region.bounded.<axis>", "path.position.radius", "path.timing.type"):
        assert f"`{key}`" in text, key


def test_robot_names_come_from_available_robots_at_load(monkeypatch):
    data = tomllib.loads(SPRAY)
    data["robot"] = "my_arm"
    assert "robot: expected one of" in first_error(data, scenario_schema())
    shipped = bfr_qp.available_robots()
    assert "my_arm" not in shipped
    monkeypatch.setattr(bfr_qp, "available_robots", lambda: (*shipped, "my_arm"))
    assert first_error(data, scenario_schema()) is None
    data["robot"] = "panda_mesh"  # registered by bfr_qp.mesh_models (the models extra)
    assert first_error(data, scenario_schema()) is None


def test_a_table_added_to_the_schema_is_validated(monkeypatch):
    obstacle = table(
        {"center": {"type": "array"}, "radius": number("radius (m)", exclusive_minimum=0)},
        ["center", "radius"],
        "a sphere",
    )
    monkeypatch.setitem(TOP_LEVEL, "obstacles", ({"type": "array", "items": obstacle}, False))
    data = tomllib.loads(SPRAY)
    data["obstacles"] = [{"center": [0, 0, 0], "radius": 0.1}]
    assert first_error(data, scenario_schema()) is None
    data["obstacles"].append({"center": [0, 0, 0], "radius": -1})
    line = first_error(data, scenario_schema())
    assert line == "obstacles[1].radius: expected a number > 0, got -1"


def test_a_variant_in_memory_names_the_scenario():
    data = copy.deepcopy(load_scenario("panda_spray").data)
    data["gains"]["kn"] = -1.0
    from bfr_qp.harness.scenarios import parse_scenario

    with pytest.raises(ScenarioError, match=r"^scenario 'x': gains\.kn: expected a number >= 0"):
        parse_scenario(data, "x")
