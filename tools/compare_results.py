"""Compare two comparison reports' ``results.json``, metric by metric.

Usage::

    python tools/compare_results.py OLD/results.json NEW/results.json

Exits 0 when no metric moved beyond its tolerance, 1 when one did (every moved metric is
listed with its old value, new value, difference and tolerance), 2 on unreadable input.
Made for changes that must not move results (issue 11, performance): rerun
``bfr-qp compare`` on the changed code and compare with a report of the code before it.

What is compared. Every leaf of the two JSON documents, walked together (dicts by key,
lists element by element); a key present in one report only, a list of another length or a
value of another type counts as moved. Ignored (they change from run to run or name the
run, not its results): ``versions``, ``platform``, ``command``, ``jobs``, every
``wall_time_s``, every ``timing`` subtree and ``step_time_*`` key, and the report's prose
(``explanations``, ``physics_explanations``: sentences built from the compared metrics and
from step times).

Tolerances (``|new - old| <= tol``; a relative tolerance reads ``max(abs, rel * |old|)``),
by the metric's key (docs/conventions.md, section 5 defines the metrics):

* bound ratios ``max_ratio``, ``worst_ratio`` (in units of the bound, so 1e-6 of a ratio is
  at most 1e-6 of the bound width): 1e-6;
* lengths and angles: ``worst_excess`` (m or rad), ``tracking`` ``position_*`` (m) and
  ``rotation_*`` (rad), ``joints`` ``min_margin`` (fraction of the joint range, of the
  order of radians), ``max_violation`` (rad): 1e-9;
* the joint-limit potential ``mean_H`` (dimensionless, of the order of 0.1): 1e-9;
* the ``reductions`` (dimensionless quotients of differences of the above): 1e-8;
* rates derived from the trajectory by finite differences (joint speed, acceleration,
  jerk, torque, servo velocity error, path speeds): ``peak``, ``later_peak``,
  ``peak_ratio``, ``later_peak_ratio``, ``peak_speed``, ``peak_speed_ratio``,
  ``velocity_error_*``, ``max_nominal_speed``, ``max_tracked_speed``: relative 1e-6 (abs
  1e-9). A 1e-9 rad move of q is 1e-9 / dt^k in a k-th derivative (up to 1 rad/s^3 at
  dt = 1 ms), so an absolute tolerance would be either meaningless or too tight;
* integers (counts, joint and step indices), booleans, strings and ``None``: exact;
* any other number (scenario settings, new metrics): relative 1e-9 (abs 1e-12).

Ties. An index that says *where* a maximum or minimum is (``peak_step``, ``peak_joint``,
``peak_ratio_step``, ``peak_ratio_joint``, ``min_margin_joint``,
``min_margin_time_index``, ``peak_speed_joint``, ``worst_axis``) can change by rounding
alone when several samples share the extreme value (an acceleration held exactly at
its limit). When the value it locates did not move beyond its tolerance, a changed
index is listed as a tie and does not fail the comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

#: Keys whose subtree is not compared (run identity, timings, prose).
IGNORED_KEYS = frozenset(
    {
        "versions",
        "platform",
        "command",
        "jobs",
        "wall_time_s",
        "timing",
        "explanations",
        "physics_explanations",
    }
)
IGNORED_PREFIXES = ("step_time",)

#: (absolute, relative) tolerance by leaf key.
BOUND_RATIO = (1e-6, 0.0)
LENGTH_ANGLE = (1e-9, 0.0)
REDUCTION = (1e-8, 0.0)
RATE = (1e-9, 1e-6)
DEFAULT = (1e-12, 1e-9)

TOLERANCES: dict[str, tuple[float, float]] = {
    "max_ratio": BOUND_RATIO,
    "worst_ratio": BOUND_RATIO,
    "worst_excess": LENGTH_ANGLE,
    "position_max": LENGTH_ANGLE,
    "position_rms": LENGTH_ANGLE,
    "rotation_max": LENGTH_ANGLE,
    "rotation_rms": LENGTH_ANGLE,
    "min_margin": LENGTH_ANGLE,
    "max_violation": LENGTH_ANGLE,
    "mean_H": LENGTH_ANGLE,
    "mean_H_reduction": REDUCTION,
    "margin_reduction": REDUCTION,
    "peak": RATE,
    "later_peak": RATE,
    "peak_ratio": RATE,
    "later_peak_ratio": RATE,
    "peak_speed": RATE,
    "peak_speed_ratio": RATE,
    "velocity_error_max": RATE,
    "velocity_error_rms": RATE,
    "max_nominal_speed": RATE,
    "max_tracked_speed": RATE,
}

#: Index keys and the value whose extreme they locate (see "Ties" above).
LOCATES = {
    "peak_step": "peak",
    "peak_joint": "peak",
    "peak_ratio_step": "peak_ratio",
    "peak_ratio_joint": "peak_ratio",
    "min_margin_joint": "min_margin",
    "min_margin_time_index": "min_margin",
    "peak_speed_joint": "peak_speed",
    "worst_axis": "worst_ratio",
}


@dataclass(frozen=True)
class Move:
    """One metric that moved beyond its tolerance (or differs in kind or presence)."""

    path: str
    old: Any
    new: Any
    difference: float | None
    tolerance: float | None
    tie: bool = False

    def line(self) -> str:
        """One human-readable line: path, old, new, difference and tolerance."""
        if self.tie:
            return f"{self.path}: {self.old!r} -> {self.new!r} (tie: its value did not move)"
        if self.difference is None:
            return f"{self.path}: {self.old!r} -> {self.new!r}"
        return (
            f"{self.path}: {self.old!r} -> {self.new!r} "
            f"(difference {self.difference:+.3e}, tolerance {self.tolerance:.1e})"
        )


_MISSING = object()


def _ignored(key: str) -> bool:
    return key in IGNORED_KEYS or key.startswith(IGNORED_PREFIXES)


def _tolerance(key: str, old: float) -> float:
    absolute, relative = TOLERANCES.get(key, DEFAULT)
    return max(absolute, relative * abs(old))


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _compare_leaf(path: str, key: str, old: Any, new: Any) -> Move | None:
    if isinstance(old, float) or isinstance(new, float):
        if not (_is_number(old) and _is_number(new)):
            return Move(path, old, new, None, None)
        if math.isnan(old) or math.isnan(new) or math.isinf(old) or math.isinf(new):
            same = (math.isnan(old) and math.isnan(new)) or old == new
            return None if same else Move(path, old, new, None, None)
        diff = float(new) - float(old)
        tol = _tolerance(key, float(old))
        return None if abs(diff) <= tol else Move(path, old, new, diff, tol)
    if type(old) is not type(new) or old != new:
        diff = float(new - old) if _is_number(old) and _is_number(new) else None
        return Move(path, old, new, diff, 0.0 if diff is not None else None)
    return None


def compare(old: Any, new: Any, path: str = "", key: str = "") -> list[Move]:
    """Every metric that moved between two ``results.json`` documents.

    Args:
        old: The reference document (or a subtree of it).
        new: The document to check (the same subtree).
        path: Where the subtrees sit, for the listing ("" at the root).
        key: The subtree's own key (selects the tolerance of a leaf).

    Returns:
        The moved metrics, in document order; empty when nothing moved.

    """
    if old is _MISSING or new is _MISSING:
        return [
            Move(
                path,
                "<absent>" if old is _MISSING else old,
                "<absent>" if new is _MISSING else new,
                None,
                None,
            )
        ]
    if isinstance(old, dict) and isinstance(new, dict):
        moves: list[Move] = []
        for k in list(old) + [k for k in new if k not in old]:
            if _ignored(k):
                continue
            found = compare(old.get(k, _MISSING), new.get(k, _MISSING), f"{path}/{k}", k)
            value = LOCATES.get(k)
            if found and value in old and value in new and _is_tie(old, new, value, path):
                found = [replace(m, tie=True) for m in found]
            moves += found
        return moves
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return [Move(path, f"<{len(old)} items>", f"<{len(new)} items>", None, None)]
        moves = []
        for i, (a, b) in enumerate(zip(old, new)):
            moves += compare(a, b, f"{path}[{i}]", key)
        return moves
    if isinstance(old, (dict, list)) or isinstance(new, (dict, list)):
        return [Move(path, old, new, None, None)]
    move = _compare_leaf(path, key, old, new)
    return [] if move is None else [move]


def _is_tie(old: dict, new: dict, value: str, path: str) -> bool:
    """Whether the located value is present in both and did not move (a tie-break)."""
    a, b = old[value], new[value]
    return _is_number(a) and _is_number(b) and not compare(a, b, f"{path}/{value}", value)


def main(argv: list[str] | None = None) -> int:
    """Command line: compare two files, print the moved metrics, return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="reference results.json")
    parser.add_argument("new", type=Path, help="results.json to check")
    args = parser.parse_args(argv)
    try:
        old = json.loads(args.old.read_text())
        new = json.loads(args.new.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        print(f"compare_results: cannot read input: {exc}", file=sys.stderr)
        return 2
    found = compare(old, new)
    ties = [m for m in found if m.tie]
    moves = [m for m in found if not m.tie]
    if ties:
        print(f"{len(ties)} index(es) changed at a tie (not a moved result):")
        for move in ties:
            print("  " + move.line())
    if not moves:
        print(f"No metric moved beyond its tolerance ({args.old} vs {args.new}).")
        return 0
    print(f"{len(moves)} metric(s) moved beyond their tolerance ({args.old} -> {args.new}):")
    for move in moves:
        print("  " + move.line())
    return 1


if __name__ == "__main__":
    sys.exit(main())
