"""tools/compare_results.py: moved metrics fail, identical reports and timings pass."""

from __future__ import annotations

import copy
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "compare_results.py"
REFERENCE = ROOT / "comparisons" / "reports" / "reference" / "results.json"

_spec = importlib.util.spec_from_file_location("compare_results", TOOL)
assert _spec is not None and _spec.loader is not None
compare_results = importlib.util.module_from_spec(_spec)
sys.modules["compare_results"] = compare_results
_spec.loader.exec_module(compare_results)


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE.read_text())


def _method(doc: dict) -> dict:
    return doc["scenarios"]["iiwa14_polish"]["methods"]["bfr-analytic"]


def _run(tmp_path: Path, old: dict, new: dict) -> subprocess.CompletedProcess:
    a, b = tmp_path / "old.json", tmp_path / "new.json"
    a.write_text(json.dumps(old))
    b.write_text(json.dumps(new))
    return subprocess.run(
        [sys.executable, str(TOOL), str(a), str(b)], capture_output=True, text=True, check=False
    )


def test_identical_reports_pass(tmp_path: Path, reference: dict) -> None:
    out = _run(tmp_path, reference, copy.deepcopy(reference))
    assert out.returncode == 0, out.stdout
    assert "No metric moved" in out.stdout


def test_moved_bound_ratio_fails_and_is_listed(tmp_path: Path, reference: dict) -> None:
    new = copy.deepcopy(reference)
    old_ratio = _method(reference)["bounds"]["worst_ratio"]
    _method(new)["bounds"]["worst_ratio"] = old_ratio + 2e-6
    out = _run(tmp_path, reference, new)
    assert out.returncode == 1
    assert "/scenarios/iiwa14_polish/methods/bfr-analytic/bounds/worst_ratio" in out.stdout
    assert "+2.000e-06" in out.stdout
    assert "1 metric(s) moved" in out.stdout


def test_moves_within_tolerance_pass(reference: dict) -> None:
    new = copy.deepcopy(reference)
    m = _method(new)
    m["bounds"]["worst_ratio"] += 5e-7
    m["bounds"]["worst_excess"] += 5e-10
    m["joints"]["min_margin"] -= 5e-10
    m["motion"]["jerk"]["peak"] *= 1 + 5e-7
    assert compare_results.compare(reference, new) == []


def test_every_kind_of_move_is_caught(reference: dict) -> None:
    new = copy.deepcopy(reference)
    m = _method(new)
    m["bounds"]["worst_excess"] += 2e-9  # length, 1e-9
    m["bounds"]["steps_outside"] += 1  # count, exact
    m["joints"]["mean_H"] += 2e-9
    m["motion"]["jerk"]["peak"] *= 1 + 2e-6  # rate, relative 1e-6
    m["bounds"]["worst_axis"] = "y"  # string, exact
    m["completed"] = False
    del m["effort"]["peak_speed"]  # absent in the new report
    moves = {mv.path.rsplit("/", 1)[-1]: mv for mv in compare_results.compare(reference, new)}
    assert set(moves) == {
        "worst_excess",
        "steps_outside",
        "mean_H",
        "peak",
        "worst_axis",
        "completed",
        "peak_speed",
    }
    assert moves["steps_outside"].difference == 1.0
    assert moves["peak_speed"].new == "<absent>"


def test_timings_versions_and_prose_are_ignored(tmp_path: Path, reference: dict) -> None:
    new = copy.deepcopy(reference)
    new["wall_time_s"] *= 3
    new["versions"]["numpy"] = "0.0"
    new["command"] = "something else"
    new["jobs"] = 1
    for scenario in new["scenarios"].values():
        scenario["wall_time_s"] = 0.0
        scenario["explanations"] = ["costs 99x classic's median step time"]
        for method in scenario["methods"].values():
            method["timing"]["step_time_median"] *= 10
            method["timing"]["step_time_p95"] *= 10
    out = _run(tmp_path, reference, new)
    assert out.returncode == 0, out.stdout


def test_unreadable_input_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    out = subprocess.run(
        [sys.executable, str(TOOL), str(bad), str(bad)], capture_output=True, text=True, check=False
    )
    assert out.returncode == 2
    assert "cannot read input" in out.stderr


def test_index_changed_at_a_tie_passes_but_is_listed(tmp_path: Path, reference: dict) -> None:
    new = copy.deepcopy(reference)
    acc = _method(new)["motion"]["acceleration"]
    acc["peak_step"] += 2  # the same peak value reached at another step
    out = _run(tmp_path, reference, new)
    assert out.returncode == 0, out.stdout
    assert "tie" in out.stdout and "peak_step" in out.stdout
    acc["peak"] *= 1 + 1e-3  # now the value moved too: both fail
    moves = [m for m in compare_results.compare(reference, new) if not m.tie]
    assert {m.path.rsplit("/", 1)[-1] for m in moves} == {"peak", "peak_step"}
