"""The schema of a scenario file (docs/scenarios.md), as JSON Schema checked by jsonschema.

A scenario TOML file is read into a table and the whole table is validated against
:func:`scenario_schema` before anything is built (docs/conventions.md, section 7): every
key, its type, its range, its length. Checks that need two entries or the robot model
(``kp * dt <= 1``, the number of steps, the length of ``start``) follow in
:mod:`bfr_qp.harness.scenarios`, with messages of the same form (docs/robustness.md, section 6).

The first error becomes one line naming the file, the key (dotted path, e.g.
``gains.kn``) and what was expected (:func:`first_error`).

Adding a table (an extension of the file format) is a local change here: write its
schema with the helpers below (:func:`table`, :func:`number`, :func:`vector`...) and add
one entry to :data:`TOP_LEVEL` (an array of tables such as ``[[obstacles]]`` is
``{"type": "array", "items": table(...)}``). The robot name is checked against
:func:`bfr_qp.available_robots` when a file is validated, so robots registered at run
time are accepted. Every schema carries a ``description``; docs/scenarios.md is
generated from them (:func:`schema_markdown`).
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Iterable, Sequence
from typing import Any

import jsonschema
from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError

__all__ = [
    "AXES",
    "MAX_STEPS",
    "TOP_LEVEL",
    "ScenarioValidator",
    "either",
    "first_error",
    "integer",
    "number",
    "scenario_schema",
    "schema_markdown",
    "string",
    "table",
    "tagged",
    "validate_table",
    "vector",
]

#: Axes of the deviation coordinates (docs/conventions.md, section 1).
AXES = ("x", "y", "z", "rx", "ry", "rz")

#: Most steps one run may take (``duration / dt`` and ``duration / physics_dt``): each
#: step is recorded, so a longer run is refused at load rather than allocated.
MAX_STEPS = 100_000

#: Largest magnitude of a TOML integer (64-bit signed).
_INT_MAX = 2**63


# ------------------------------------------------------------------ schema helpers
def number(
    description: str,
    *,
    minimum: float | None = None,
    exclusive_minimum: float | None = None,
    maximum: float | None = None,
    exclusive_maximum: float | None = None,
) -> dict[str, Any]:
    """A finite number (a TOML integer or float; ``nan``, ``inf`` and booleans refused)."""
    out: dict[str, Any] = {"type": "number", "description": description}
    for key, value in (
        ("minimum", minimum),
        ("exclusiveMinimum", exclusive_minimum),
        ("maximum", maximum),
        ("exclusiveMaximum", exclusive_maximum),
    ):
        if value is not None:
            out[key] = value
    return out


def integer(description: str, minimum: int | None = None) -> dict[str, Any]:
    """A TOML integer (``3``; ``3.0`` is refused)."""
    out: dict[str, Any] = {"type": "integer", "description": description}
    if minimum is not None:
        out["minimum"] = minimum
    return out


def string(description: str, enum: Sequence[str] | None = None) -> dict[str, Any]:
    """A non-blank string, or one of ``enum``."""
    if enum is not None:
        words = "one of " + ", ".join(repr(e) for e in enum)
        return {
            "type": "string",
            "enum": list(enum),
            "description": description,
            "x-expected": words,
        }
    return {"type": "string", "pattern": r"\S", "description": description}


def vector(
    description: str,
    size: int | None = None,
    *,
    min_items: int = 1,
    item: dict[str, Any] | None = None,
    expected: str | None = None,
) -> dict[str, Any]:
    """A list of numbers (``item``, default any finite number) of ``size`` entries."""
    out: dict[str, Any] = {
        "type": "array",
        "items": item or {"type": "number"},
        "description": description,
    }
    if size is not None:
        out["minItems"] = out["maxItems"] = size
    else:
        out["minItems"] = min_items
    out["x-expected"] = expected or (
        f"a list of {size} numbers" if size is not None else "a list of numbers"
    )
    return out


def table(
    properties: dict[str, dict[str, Any]],
    required: Iterable[str] = (),
    description: str = "",
) -> dict[str, Any]:
    """A TOML table with exactly these keys (unknown keys are errors)."""
    return {
        "type": "object",
        "description": description,
        "properties": properties,
        "required": list(required),
        "additionalProperties": False,
        "x-expected": "a table",
    }


def tagged(
    tag: str, variants: dict[str, dict[str, Any]], description: str, expected: str
) -> dict[str, Any]:
    """A table whose ``tag`` key (e.g. ``type``) picks one of ``variants`` (each a :func:`table`).

    Each variant lists its own keys (the tag among them), so that an unknown key of a
    variant is named as such.
    """
    branches = []
    for name, variant in variants.items():
        then = dict(variant)
        then["properties"] = {tag: {"const": name}, **variant["properties"]}
        branches.append(
            {"if": {"properties": {tag: {"const": name}}, "required": [tag]}, "then": then}
        )
    return {
        "type": "object",
        "description": description,
        "properties": {tag: string(f"one of {', '.join(variants)}", enum=list(variants))},
        "required": [tag],
        "allOf": branches,
        "x-expected": expected,
        "x-variants": variants,
    }


def either(
    first_type: str, first: dict[str, Any], other: dict[str, Any], expected: str
) -> dict[str, Any]:
    """``first`` when the value is of JSON type ``first_type``, else ``other``."""
    other = {**other, "x-expected": expected}
    return {
        "if": {"type": first_type},
        "then": first,
        "else": other,
        "description": f"{first['description']}; or {other['description']}",
        "x-expected": expected,
    }


_POINT = vector("x, y, z (m)", 3, expected="a list of 3 numbers [x, y, z]")
_ROTATION_KEYS: dict[str, dict[str, Any]] = {
    "rotation": {
        "const": "start",
        "description": '"start": the orientation at the start configuration',
    },
    "rotvec": vector("rotation vector (rad)", 3),
    "matrix": {
        "type": "array",
        "items": vector("matrix row", 3),
        "minItems": 3,
        "maxItems": 3,
        "description": "3x3 rotation matrix (rows)",
        "x-expected": "a 3x3 matrix (a list of 3 rows of 3 numbers)",
    },
}

POSITION = tagged(
    "type",
    {
        "line": table(
            {"start": _POINT, "end": _POINT}, ["start", "end"], "straight line, start to end"
        ),
        "circle": table(
            {
                "center": _POINT,
                "radius": number("radius (m)", exclusive_minimum=0),
                "normal": vector("normal of the circle's plane (default [0, 0, 1])", 3),
                "start_direction": vector(
                    "direction from the center to the start point (default [1, 0, 0])", 3
                ),
                "turns": number("turns (default 1; negative: the other way)"),
            },
            ["center", "radius"],
            "circle",
        ),
        "waypoints": table(
            {
                "points": {
                    "type": "array",
                    "items": _POINT,
                    "minItems": 2,
                    "description": "points, at rest at each (minimum-jerk blend)",
                    "x-expected": "a list of at least 2 points [x, y, z]",
                }
            },
            ["points"],
            "polyline through waypoints",
        ),
        "fixed_point": table({"point": _POINT}, (), "a fixed point (default [0, 0, 0])"),
    },
    "the position curve, relative to the origin",
    "a table with type = line, circle, waypoints or fixed_point",
)

ORIENTATION = tagged(
    "type",
    {
        "fixed": table(dict(_ROTATION_KEYS), (), "a fixed orientation"),
        "rotation_about_axis": table(
            {
                **_ROTATION_KEYS,
                "axis": vector("rotation axis", 3),
                "angle": number("total angle (rad)"),
                "frame": string("axis in the nominal frame or the world", ["local", "world"]),
            },
            ["axis", "angle"],
            "a rotation about an axis, by angle over the path",
        ),
    },
    "the orientation curve (one of rotation, rotvec, matrix: its start)",
    "a table with type = fixed or rotation_about_axis",
)

TIMING = tagged(
    "type",
    {
        "linear": table({}, (), "constant speed along the path"),
        "minimum_jerk": table({}, (), "at rest at both ends"),
    },
    "the time scaling over the scenario's duration",
    "a table with type = linear or minimum_jerk",
)

PATH = table(
    {
        "origin": string(
            '"start": positions relative to the tool at the start configuration; "world"',
            ["start", "world"],
        ),
        "position": POSITION,
        "orientation": ORIENTATION,
        "timing": TIMING,
    },
    ["position", "orientation", "timing"],
    "the nominal path (bfr_qp.paths)",
)

_KNOTS = table(
    {
        "s": vector("knots of the path parameter, strictly increasing in [0, 1]", min_items=2),
        "lo": vector("lower bound at each knot", min_items=2),
        "hi": vector("upper bound at each knot", min_items=2),
        "interpolation": string("between the knots (default linear)", ["linear", "smooth"]),
    },
    ["s", "lo", "hi"],
    "bounds that vary along the path: a table of knots {s, lo, hi}",
)
_PAIR = vector(
    "constant bounds [lo, hi] (lo <= 0 <= hi; m or rad)",
    2,
    expected="a pair [lo, hi] of numbers",
)
_AXIS_LIST = {
    "type": "array",
    "items": {"enum": list(AXES)},
    "uniqueItems": True,
    "description": f"axes among {', '.join(AXES)}",
    "x-expected": "a list of axis names",
}

REGION = table(
    {
        "tracked": _AXIS_LIST,
        "free": _AXIS_LIST,
        "bounded": {
            "type": "object",
            "propertyNames": {"enum": list(AXES)},
            "additionalProperties": either(
                "array", _PAIR, _KNOTS, "a pair [lo, hi] or a table of knots {s, lo, hi}"
            ),
            "description": "axis -> bounds (every axis named once in tracked, bounded, free)",
            "x-expected": "a table axis = [lo, hi]",
        },
        "rotation": string(
            "rotation chart (default rotation_vector)", ["rotation_vector", "swing_twist"]
        ),
        "tilt_cone": number(
            "tilt cone half-angle (rad), with rotation = swing_twist; rx, ry not named",
            exclusive_minimum=0,
            exclusive_maximum=math.pi,
        ),
    },
    (),
    "region A (Region.from_axes)",
)

_GAIN_VECTOR = vector(
    "one gain per axis x..rz (> 0)",
    6,
    item={"type": "number", "exclusiveMinimum": 0},
    expected="a number > 0 or a list of 6 numbers > 0",
)
GAINS = table(
    {
        "kp": either(
            "array",
            _GAIN_VECTOR,
            number("task gain Kp (1/s)", exclusive_minimum=0),
            "a number > 0 or a list of 6 numbers > 0",
        ),
        "kn": number("secondary (joint-limit) gain kn (1/s)", minimum=0),
        "saturation": either(
            "array",
            {
                "type": "array",
                "items": vector("6 speeds", 6),
                "minItems": 2,
                "maxItems": 2,
                "description": "[v_lo, v_hi], two lists of 6 speeds",
                "x-expected": "a pair [v_lo, v_hi] of lists of 6 numbers",
            },
            number("saturation fraction in (0, 1] (eq. 12)", exclusive_minimum=0, maximum=1),
            "a fraction in (0, 1] or a pair [v_lo, v_hi]",
        ),
        "damping": number("damping of the pseudo-inverse (>= 0)", minimum=0),
    },
    ["kp", "kn"],
    "gains shared by every method",
)

ROBOT_LIMITS = table(
    {
        "acceleration_limits": vector(
            "assumed joint acceleration limits (rad/s^2), one per joint",
            item={"type": "number", "exclusiveMinimum": 0},
            expected="a list of numbers > 0",
        ),
        "jerk_limits": vector(
            "assumed joint jerk limits (rad/s^3), one per joint",
            item={"type": "number", "exclusiveMinimum": 0},
            expected="a list of numbers > 0",
        ),
    },
    (),
    "limits the robot model lacks (each an assumption, documented in the file)",
)

_NAMES = {
    "type": "array",
    "items": {"type": "string", "pattern": r"\S"},
    "uniqueItems": True,
    "minItems": 1,
    "x-expected": "a list of names",
}
OBSTACLE = table(
    {
        "name": string("geom name of the obstacle (unique in the model)"),
        "type": string("kind of geom", ["box", "capsule", "plane"]),
        "position": vector("world position of the centre (m)", 3),
        "size": vector(
            "box: 3 half-lengths; capsule: radius, half-length (along local z); plane: "
            "2 half-extents drawn (m, > 0)",
            min_items=2,
            item={"type": "number", "exclusiveMinimum": 0},
            expected="a list of 2 or 3 numbers > 0",
        ),
        "rotvec": vector("orientation, world from geom, as a rotation vector (rad)", 3),
    },
    ["name", "type", "position", "size"],
    "a static obstacle in the world frame (bfr_qp.obstacles.Obstacle)",
)
SECONDARY = table(
    {
        "joint_limits": number("weight of the joint-limit potential (default 1)", minimum=0),
        "clearance": number("weight of the clearance penalty (default 0)", minimum=0),
        "manipulability": number("weight of -w, Yoshikawa's measure (default 0)", minimum=0),
        "influence": number(
            "influence distance of the clearance penalty (m, default 0.05)", exclusive_minimum=0
        ),
        "robot_bodies": {**_NAMES, "description": "robot bodies whose geoms are checked"},
        "obstacles": {
            **_NAMES,
            "description": "obstacle names (default: every [[obstacles]] entry)",
        },
        "minimum_distance": number(
            "hard minimum distance bfr-qp holds (m, mink.CollisionAvoidanceLimit)",
            exclusive_minimum=0,
        ),
    },
    (),
    "the secondary objective of the methods (docs/objectives.md)",
)

#: Top-level keys: name -> (schema, required). ``robot`` is filled in at validation.
TOP_LEVEL: dict[str, tuple[dict[str, Any], bool]] = {
    "title": (string("one-line title"), True),
    "task": (string("the real task the tolerances come from"), True),
    "robot": ({"type": "string", "description": "robot name (bfr_qp.available_robots)"}, True),
    "frame": (string("controlled site (or body, with frame_type)"), True),
    "frame_type": (string("kind of frame (default site)", ["site", "body"]), False),
    "duration": (number("run length and path duration (s)", exclusive_minimum=0), True),
    "dt": (number("controller step (s), kp dt <= 1", exclusive_minimum=0, maximum=1), True),
    "start": (
        either(
            "string",
            {
                "const": "home",
                "description": '"home": the robot\'s home configuration',
                "x-expected": 'a list of numbers or "home"',
            },
            vector("start configuration, one entry per qpos"),
            'a list of numbers or "home"',
        ),
        True,
    ),
    "note": (string("which joint the classic law drives near its limit, how near"), True),
    "classic_joint": (integer("qpos index named in the note", minimum=0), False),
    "classic_min_margin": (
        number("classic law's minimum margin quoted in the note", minimum=0, maximum=1),
        False,
    ),
    "gains": (GAINS, True),
    "path": (PATH, True),
    "region": (REGION, True),
    "physics_dt": (
        number("controller period of the physics runs (s), default dt", exclusive_minimum=0),
        False,
    ),
    "robot_limits": (ROBOT_LIMITS, False),
    "obstacles": (
        {
            "type": "array",
            "items": OBSTACLE,
            "minItems": 1,
            "description": "static obstacles added to the robot's model ([[obstacles]])",
            "x-expected": "a list of [[obstacles]] tables",
        },
        False,
    ),
    "secondary": (SECONDARY, False),
}


def scenario_schema(robots: Sequence[str] | None = None) -> dict[str, Any]:
    """The JSON Schema of a whole scenario file.

    Args:
        robots: Valid robot names (default: :func:`bfr_qp.available_robots` now, so
            robots registered at run time are valid).

    """
    if robots is None:
        from bfr_qp import available_robots

        robots = available_robots()
    props = {k: schema for k, (schema, _) in TOP_LEVEL.items()}
    props["robot"] = {
        **props["robot"],
        "enum": list(robots),
        "x-expected": "one of " + ", ".join(repr(r) for r in robots),
    }
    out = table(props, [k for k, (_, req) in TOP_LEVEL.items() if req], "a scenario file")
    out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return out


# ------------------------------------------------------------------ validation
def _is_number(checker: Any, instance: Any) -> bool:  # noqa: ARG001
    if isinstance(instance, bool):
        return False
    if isinstance(instance, int):
        return abs(instance) < _INT_MAX
    return isinstance(instance, float) and math.isfinite(instance)


def _is_integer(checker: Any, instance: Any) -> bool:  # noqa: ARG001
    return isinstance(instance, int) and not isinstance(instance, bool) and abs(instance) < _INT_MAX


_TYPES = Draft202012Validator.TYPE_CHECKER.redefine_many(
    {"number": _is_number, "integer": _is_integer}
)
#: Draft 2020-12 with finite numbers only and integers that are TOML integers.
ScenarioValidator = jsonschema.validators.extend(Draft202012Validator, type_checker=_TYPES)

_TYPE_WORDS = {
    "number": "a finite number",
    "integer": "an integer",
    "string": "a string",
    "array": "a list",
    "object": "a table",
    "boolean": "true or false",
}
_SHORT = reprlib.Repr()
_SHORT.maxstring = _SHORT.maxother = 60
_SHORT.maxlist = 8


def _key(path: Iterable[Any], prefix: str = "") -> str:
    out = prefix
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _bound_message(error: ValidationError) -> str:
    words = {
        "minimum": ">=",
        "exclusiveMinimum": ">",
        "maximum": "<=",
        "exclusiveMaximum": "<",
    }
    return f"expected a number {words[str(error.validator)]} {error.validator_value:g}"


def _message(error: ValidationError) -> str:
    """What was expected, in words, for one jsonschema error."""
    schema: Any = error.schema
    schema = schema if isinstance(schema, dict) else {}
    validator, value = str(error.validator), error.instance
    if validator == "additionalProperties" and isinstance(value, dict):
        allowed = sorted(schema.get("properties", {}))
        unknown = sorted(str(k) for k in value if k not in allowed)
        return f"unknown keys {unknown}; allowed: {allowed}"
    if validator == "required" and isinstance(value, dict):
        return f"missing keys {[k for k in error.validator_value if k not in value]}"
    if validator in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        return _bound_message(error)
    if validator == "type":
        expected = schema.get("x-expected") or _TYPE_WORDS.get(str(error.validator_value))
        return f"expected {expected}"
    if validator in ("enum", "const") and "x-expected" in schema:
        return f"expected {schema['x-expected']}"
    if validator in ("enum", "const"):
        options = error.validator_value if validator == "enum" else [error.validator_value]
        return f"expected one of {', '.join(repr(o) for o in options)}"
    if validator in ("minItems", "maxItems"):
        return f"expected {schema.get('x-expected', 'another number of items')}"
    if validator == "pattern":
        return "expected a non-blank string"
    if validator == "uniqueItems":
        return "expected no entry twice"
    return error.message


def _line(error: ValidationError, prefix: str) -> str:
    tail = ""
    if error.validator not in ("additionalProperties", "required"):
        tail = f", got {_SHORT.repr(error.instance)}"
    return f"{_key(error.absolute_path, prefix)}: {_message(error)}{tail}"


def first_error(data: Any, schema: dict[str, Any], prefix: str = "") -> str | None:
    """One line for the first error of ``data`` against ``schema`` (``None``: valid).

    The line is ``"<dotted key>: expected ..., got <value>"``; when there are more
    errors it ends with how many and at which keys.
    """
    errors = list(ScenarioValidator(schema).iter_errors(data))
    if not errors:
        return None
    best = jsonschema.exceptions.best_match(errors)
    best_key = _key(best.absolute_path, prefix)
    others = sorted({_key(e.absolute_path, prefix) for e in errors} - {best_key})
    line = _line(best, prefix)
    if others:
        more = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
        line += f" (also wrong: {more})"
    return line.replace("\n", " ")


def validate_table(data: Any, key: str) -> str | None:
    """:func:`first_error` of one top-level table (e.g. ``"region"``), its keys prefixed."""
    return first_error(data, TOP_LEVEL[key][0], key)


# ------------------------------------------------------------------ documentation
def _type_text(schema: dict[str, Any]) -> str:
    if "x-expected" in schema:
        return str(schema["x-expected"])
    if "enum" in schema:
        return "one of " + ", ".join(f"`{e}`" for e in schema["enum"])
    if "const" in schema:
        return f"`{schema['const']!r}`"
    if "if" in schema:
        return f"{_type_text(schema['then'])}, or {_type_text(schema['else'])}"
    words = _TYPE_WORDS.get(schema.get("type", ""), "")
    ranges = [
        f"{op} {schema[key]:g}"
        for key, op in (
            ("minimum", ">="),
            ("exclusiveMinimum", ">"),
            ("maximum", "<="),
            ("exclusiveMaximum", "<"),
        )
        if key in schema
    ]
    return f"{words} {' and '.join(ranges)}".strip()


def _rows(schema: dict[str, Any], prefix: str, required: bool) -> list[str]:
    rows = [
        f"| `{prefix}` | {'yes' if required else 'no'} | {_type_text(schema)} | "
        f"{schema.get('description', '')} |"
    ]
    if "x-variants" in schema:
        (tag,) = schema["required"]
        rows += _rows(schema["properties"][tag], f"{prefix}.{tag}", True)
        for name, variant in schema["x-variants"].items():
            rows.append(f"| `{prefix}`, {tag} = `{name}` | | | {variant['description']} |")
            for key, sub in variant["properties"].items():
                rows += _rows(sub, f"{prefix}.{key}", key in variant["required"])
    elif "if" in schema:
        for branch in (schema["then"], schema["else"]):
            if branch.get("type") == "object":
                for key, sub in branch["properties"].items():
                    rows += _rows(sub, f"{prefix}.{key}", key in branch.get("required", ()))
    elif schema.get("type") == "object" and "properties" in schema:
        for key, sub in schema["properties"].items():
            rows += _rows(sub, f"{prefix}.{key}", key in schema.get("required", ()))
    elif schema.get("type") == "object" and "additionalProperties" in schema:
        rows += _rows(schema["additionalProperties"], f"{prefix}.<axis>", False)
    return rows


def schema_markdown(robots: Sequence[str] | None = None) -> str:
    """The schema as a Markdown table (key, required, expected, meaning) for the docs."""
    schema = scenario_schema(robots)
    lines = ["| key | required | expected | meaning |", "|---|---|---|---|"]
    for key, sub in schema["properties"].items():
        lines += _rows(sub, key, key in schema["required"])
    return "\n".join(lines) + "\n"
