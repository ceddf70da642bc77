"""Fuzz of the scenario loader (issue 12, item 4): mutated copies of the shipped files.

Each mutant either loads and runs 0.05 s with every method (a method that cannot follow
the mutated path stops with the project's exception, recorded in its result), or
``bfr-qp compare`` exits 2 with one line naming the file. Nothing else: no traceback, no
silent truncation, no raw TypeError later in the run. ``BFR_FUZZ_EXAMPLES=2000`` searches
deeper than the default 200.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import sys
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from bfr_qp.exceptions import BfrError
from bfr_qp.harness import cli
from bfr_qp.harness.methods import available_methods, build_method
from bfr_qp.harness.runner import run_scenario
from bfr_qp.harness.scenarios import SCENARIO_DIR, available_scenarios, load_scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EXAMPLES = int(os.environ.get("BFR_FUZZ_EXAMPLES", "200"))  # more: a deeper search
SHIPPED = {
    n: tomllib.loads((SCENARIO_DIR / f"{n}.toml").read_text(encoding="utf-8"))
    for n in available_scenarios()
}
METHODS = available_methods()


def _subclasses(cls: type) -> set[str]:
    return {cls.__name__}.union(*(_subclasses(c) for c in cls.__subclasses__()))


BFR_ERRORS = _subclasses(BfrError)


# ------------------------------------------------------------------ a small TOML writer
def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(str(k))} = {_value(x)}" for k, x in v.items()) + "}"


def to_toml(data: dict[str, Any], header: tuple[str, ...] = ()) -> str:
    """TOML text of a table: its plain keys, then its sub-tables under ``[a.b]`` headers."""
    out = [f"[{'.'.join(json.dumps(h) for h in header)}]"] if header else []
    for k, v in data.items():
        if not isinstance(v, dict):
            out.append(f"{json.dumps(str(k))} = {_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            out.append(to_toml(v, (*header, str(k))))
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ mutations
_text = st.text(st.characters(codec="utf-8", exclude_categories=("Cc", "Cs")), max_size=8)
_scalar = st.one_of(
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.sampled_from([0, -1, 1, 3, 6, 7, 1e12, 1e-9, -0.5, math.nan, math.inf, -math.inf]),
    st.floats(-10, 10),
    _text,
    st.sampled_from(["home", "start", "line", "smooth", "swing_twist", "x", "rz", "tool"]),
)
_values = st.one_of(
    _scalar,
    st.lists(_scalar, max_size=7),
    st.lists(st.floats(-1, 1), min_size=0, max_size=7),
    st.dictionaries(st.sampled_from(["type", "s", "lo", "hi", "a"]), _scalar, max_size=2),
)


def _nodes(node: Any, path: tuple = ()) -> list[tuple]:
    """Paths of every value in a nested table (its tables, lists and leaves)."""
    out = [path] if path else []
    if isinstance(node, (dict, list)):
        for k, v in node.items() if isinstance(node, dict) else enumerate(node):
            out += _nodes(v, (*path, k))
    return out


def _parent(data: Any, path: tuple) -> Any:
    for k in path[:-1]:
        data = data[k]
    return data


@st.composite
def mutants(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
    """A shipped scenario with one to three mutations of its keys and values."""
    name = draw(st.sampled_from(sorted(SHIPPED)))
    data = copy.deepcopy(SHIPPED[name])
    for _ in range(draw(st.integers(1, 3))):
        nodes = _nodes(data)
        if not nodes:
            break
        path = draw(st.sampled_from(nodes))
        parent, key = _parent(data, path), path[-1]
        kind = draw(st.sampled_from(["replace", "delete", "add", "scale", "grow", "shrink"]))
        value = parent[key]
        if kind == "replace":
            parent[key] = draw(_values)
        elif kind == "delete":
            del parent[key]
        elif kind == "add" and isinstance(value, dict):
            value[draw(st.sampled_from(["colour", "kp", "type", "z", "extra"]))] = draw(_values)
        elif kind == "scale" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[key] = value * draw(st.sampled_from([-1, 0, 0.5, 2, 1e3, 1e9, math.nan]))
        elif kind == "grow" and isinstance(value, list) and value:
            value.append(copy.deepcopy(value[-1]))
        elif kind == "shrink" and isinstance(value, list) and value:
            value.pop()
    return name, data


def _exits_2_with_one_line(path, tmp_path) -> None:
    out = tmp_path / "out"
    argv = ["compare", "--scenarios", str(path), "--output", str(out), "--quiet", "--no-video"]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = cli.main([*argv, "--duration", "0.05", "--no-plots"])
    lines = err.getvalue().strip().splitlines()
    assert status == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0], lines
    assert not out.exists()


@settings(max_examples=EXAMPLES)
@given(mutant=mutants())
def test_mutated_file_runs_or_exits_2_with_one_line(mutant, tmp_path_factory, property_stats):
    name, data = mutant
    tmp_path = tmp_path_factory.mktemp("fuzz")
    path = tmp_path / f"{name}_mutant.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    try:
        scenario = load_scenario(path)
        robot, nominal, region = scenario.build()
        for m in METHODS:
            build_method(m, robot, nominal, region, scenario.gains, "daqp")
    except BfrError:
        _exits_2_with_one_line(path, tmp_path)
        property_stats.count("scenario fuzz: exit 2, one line")
        return
    result = run_scenario(path, METHODS, duration=0.05, output=None, plots=False)
    # A method may stop on a path it cannot follow (e.g. a waypoint 1e12 m away: the QP
    # is infeasible): the run records the project's exception and goes on; a raw
    # TypeError or IndexError there would be a bug.
    stopped = {m: e["error"] for m, e in result["methods"].items() if e["error"] is not None}
    assert all(error.split()[0] in BFR_ERRORS for error in stopped.values()), stopped
    assert result["skipped"] == {} and sorted(result["methods"]) == sorted(METHODS)
    property_stats.count("scenario fuzz: loaded and ran 0.05 s")
    if stopped:
        property_stats.count("scenario fuzz: a method stopped with a BfrError")


def test_the_writer_round_trips_every_shipped_file():
    for data in SHIPPED.values():
        assert tomllib.loads(to_toml(data)) == data
