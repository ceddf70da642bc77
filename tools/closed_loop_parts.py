"""Where the closed loop's step time goes, for classic and bfr-qp, part by part.

The benchmark's closed loop (``bfr-qp benchmark``) gives each method's median step and
the ratio ``bfr-qp / classic``. This tool splits both steps into their parts, so that a
reader sees which of the QP's parts have no counterpart in the law: the QP solve, the
landing check's forward kinematics, the re-solves of a held bound, the bounds at
``t + dt``. It runs the same lockstep as the benchmark (classic and bfr-qp with daqp and
the defaults, from the scenario's start, Euler steps over the first ``--seconds`` of
path time) twice: once as it is, for the medians, and once with a timer around each
part (the controllers' own methods, wrapped on the instance; nothing else changes, and
the trajectories are the same).

Per part it prints the mean time a step spends in it (``perf_counter``, over the steps
that ran without being preempted: those whose wall-clock time is within 2 us of their
thread's CPU time) and the share of the step. Means, not
medians, because they add up: the parts of one method sum to its instrumented step,
``rest`` being the glue between them, and a re-solve that happens on a third of the steps
shows as a third of its cost. The header gives the plain run's median and mean (thread
CPU time, the largest 1 % left out): the mean is above the median where some steps
re-solve, and the instrumented total is above the plain mean by the timers' cost (about
0.1 us each) and the steps' own calls of the two clocks.

Usage::

    python tools/closed_loop_parts.py [--scenarios iiwa14_weld_narrowing panda_spray]
        [--seconds 2] [--repeats 3] [--correction-order 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import bfr_qp.law
from bfr_qp.harness.methods import build_method
from bfr_qp.harness.scenarios import available_scenarios, load_scenario

#: (label, attribute, parent) of each timed part: a part with a parent is timed only while
#: its parent runs (the QP's region rows and solve also run inside each re-solve).
QP_PARTS = (
    ("first solve", "_solve_step", None),
    ("front: kinematics, path, deviation", "evaluate_step", "first solve"),
    ("bounds at t + dt", "region_limit.bounds_after", "first solve"),
    ("region rows", "region_limit.rows_at", "first solve"),
    ("assembly", "assembler.assemble", "first solve"),
    ("QP solve and step check", "_solve", "first solve"),
    ("landing checks", "_landing_at", None),
    ("re-solves", "_resolve", None),
    ("step info", "_finished_info", None),
)
CLASSIC_PARTS = (
    ("front: kinematics, path, deviation", "evaluate_step", None),
    ("secondary velocity", "secondary_velocity", None),
    ("feedforward", "_feedforward", None),
    ("task rows", "_rows", None),
    ("law (eqs. 5-12)", "law.law_parts", None),
    ("command and scaling", "_command", None),
    ("step info", "step_info", None),
)


class _Timers:
    """Per-step sums of the time spent in each wrapped callable."""

    def __init__(self) -> None:
        self.current: dict[str, float] = {}
        self.running: set[str] = set()
        self.steps: list[dict[str, float]] = []
        self.dropped = 0

    def wrap(
        self, label: str, parent: str | None, function: Callable[..., Any]
    ) -> Callable[..., Any]:
        clock, current, running = time.perf_counter, self.current, self.running

        def timed(*args: Any, **kwargs: Any) -> Any:
            if parent is not None and parent not in running:
                return function(*args, **kwargs)
            running.add(label)
            start = clock()
            try:
                return function(*args, **kwargs)
            finally:
                current[label] = current.get(label, 0.0) + clock() - start
                running.discard(label)

        return timed

    def close_step(self, total: float, clean: bool) -> None:
        """End a step of ``total`` seconds; only a ``clean`` one (not preempted) is kept."""
        if clean:
            self.current["total"] = total
            self.steps.append(dict(self.current))
        else:
            self.dropped += 1
        self.current.clear()


def _instrument(controller: Any, parts: tuple, timers: _Timers) -> list[tuple[Any, str, Any]]:
    """Wrap each part's callable on its owner; what to put back afterwards.

    ``law.NAME`` is a function of :mod:`bfr_qp.law` (looked up there at each call);
    ``a.b.NAME`` a method of the controller's attribute ``a.b``, wrapped on the instance.
    """
    undo = []
    for label, path, parent in parts:
        *parents, name = path.split(".")
        owner: Any = bfr_qp.law if parents == ["law"] else controller
        if owner is controller:
            for attribute in parents:
                owner = getattr(owner, attribute)
        own = owner.__dict__.get(name, _MISSING)
        undo.append((owner, name, own))
        setattr(owner, name, timers.wrap(label, parent, getattr(owner, name)))
    return undo


_MISSING = object()

#: A step whose wall-clock time exceeds its thread's CPU time by more than this (s) was
#: preempted: its parts' wall-clock times are not its own, and it is left out.
_PREEMPTED = 2e-6


def _restore(undo: list[tuple[Any, str, Any]]) -> None:
    for owner, name, own in reversed(undo):
        if own is _MISSING:
            delattr(owner, name)
        else:
            setattr(owner, name, own)


def _lockstep(
    scenario: Any, seconds: float, timers: dict[str, _Timers] | None, order: int = 0
) -> dict:
    """One lockstep run of classic and bfr-qp; per method its steps' times (s) and ``q``.

    ``order``: the QP's ``correction_order`` (docs/theory.md, "Aiming the correction").
    """
    robot, path, region = scenario.build()
    dt = scenario.dt
    n = int(round(min(seconds, scenario.duration) / dt))
    controllers = {
        name: build_method(name, robot, path, region, scenario.gains, "daqp")
        for name in ("classic", "bfr-qp")
    }
    if order:  # the memory is made again with the order on reset (at rest, as built)
        controllers["bfr-qp"].correction_order = order
        controllers["bfr-qp"].reset()
    undo = []
    if timers is not None:
        undo += _instrument(controllers["classic"], CLASSIC_PARTS, timers["classic"])
        undo += _instrument(controllers["bfr-qp"], QP_PARTS, timers["bfr-qp"])
    q = {name: np.array(scenario.start, dtype=float) for name in controllers}
    times: dict[str, list[float]] = {name: [] for name in controllers}
    wall, cpu = time.perf_counter, time.thread_time
    try:
        for k in range(n):
            t = k * dt
            for name, controller in controllers.items():
                if timers is None:
                    start = cpu()
                    qdot = controller.step(q[name], t, dt).qdot
                    times[name].append(cpu() - start)
                else:
                    start_cpu, start = cpu(), wall()
                    qdot = controller.step(q[name], t, dt).qdot
                    elapsed, elapsed_cpu = wall() - start, cpu() - start_cpu
                    times[name].append(elapsed)
                    timers[name].close_step(elapsed, elapsed <= elapsed_cpu + _PREEMPTED)
                q[name] = q[name] + qdot * dt
    finally:
        _restore(undo)
    return {"times": times, "q": q}


def _trimmed_mean(values: list[float]) -> float:
    """Mean of ``values`` without the largest 1 %."""
    array = np.array(values)
    return float(np.mean(array[array <= np.quantile(array, 0.99)]))


def _means(steps: list[dict[str, float]], labels: list[str]) -> dict[str, float]:
    """Mean per step of each part over the steps that were not preempted."""
    return {label: float(np.mean([s.get(label, 0.0) for s in steps])) for label in labels}


def measure(name: str, seconds: float = 2.0, repeats: int = 3, order: int = 0) -> dict:
    """Medians of the plain lockstep and the parts of the instrumented one, in seconds.

    Returns:
        ``{"scenario", "steps", "median": {method: s}, "mean": {method: s},
        "parts": {method: {part: s}},
        "trajectories_equal": bool}``; each method's parts include ``total`` (the
        instrumented step's mean) and ``rest`` (total minus its top-level parts).
    """
    scenario = load_scenario(name)
    _lockstep(scenario, min(seconds, 0.2), None, order)  # warm: kernels, caches
    plain: dict[str, list[float]] = {"classic": [], "bfr-qp": []}
    steps = {"classic": _Timers(), "bfr-qp": _Timers()}
    equal = True
    for _ in range(repeats):
        run = _lockstep(scenario, seconds, None, order)
        timed = _lockstep(scenario, seconds, steps, order)
        for method in plain:
            plain[method] += run["times"][method]
            equal &= bool(np.array_equal(run["q"][method], timed["q"][method]))
    parts: dict[str, dict[str, float]] = {}
    for method, table in (("classic", CLASSIC_PARTS), ("bfr-qp", QP_PARTS)):
        labels = [label for label, _, _ in table]
        means = _means(steps[method].steps, [*labels, "total"])
        top = sum(means[label] for label, _, parent in table if parent is None)
        means["rest"] = means["total"] - top
        parts[method] = means
    return {
        "scenario": name,
        "correction_order": order,
        "steps": len(plain["classic"]) // repeats,
        "median": {method: float(np.median(values)) for method, values in plain.items()},
        "mean": {method: _trimmed_mean(values) for method, values in plain.items()},
        "parts": parts,
        "trajectories_equal": equal,
        "kept_steps": {m: len(steps[m].steps) for m in steps},
        "dropped_steps": {m: steps[m].dropped for m in steps},
    }


def table(result: dict) -> str:
    """A Markdown table of one scenario's parts, microseconds and shares."""
    lines = [
        f"### {result['scenario']}"
        + (f", correction_order={result['correction_order']}" if result["correction_order"] else "")
        + f" ({result['steps']} steps; plain run, median / mean: "
        + ", ".join(
            f"{m} {result['median'][m] * 1e6:.1f} / {result['mean'][m] * 1e6:.1f} us"
            for m in ("classic", "bfr-qp")
        )
        + ")",
        "",
        "| method | part | mean [us] | share of step |",
        "|---|---|---|---|",
    ]
    for method, parts in (("classic", CLASSIC_PARTS), ("bfr-qp", QP_PARTS)):
        means = result["parts"][method]
        total = means["total"]
        for label, _, parent in (*parts, ("rest", "", None), ("total", "", None)):
            value = means[label]
            shown = f"&nbsp;&nbsp;{label}" if parent is not None else label
            lines.append(
                f"| {method} | {shown} | {value * 1e6:.1f} | {100 * value / total:.0f} % |"
            )
    if not result["trajectories_equal"]:
        lines.append("")
        lines.append("WARNING: the instrumented run's trajectory differs from the plain run's.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the tables; exit 1 when an instrumented trajectory differs from the plain one."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=None, help="default: every scenario")
    parser.add_argument("--seconds", type=float, default=2.0, help="path time per run, s")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each kind")
    parser.add_argument(
        "--correction-order", type=int, default=0, help="the QP's correction_order (0: default)"
    )
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    names = args.scenarios or available_scenarios()
    results = []
    for name in names:
        result = measure(name, args.seconds, args.repeats, args.correction_order)
        results.append(result)
        print(table(result), end="\n\n", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(results, handle, indent=2)
    return 0 if all(r["trajectories_equal"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
