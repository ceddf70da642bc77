"""Per-step compute time of each method against plain mink (docs/conventions.md, section 5, "cost").

The composition is fixed (ratios depend on it; docs/comparison.md, "Benchmark"):

- **Plain mink** is what any mink user runs every control step: ``Configuration.update``,
  a ``FrameTask`` target set to the nominal pose, a ``PostureTask`` towards mid-range and
  a prebuilt ``ConfigurationLimit``, solved by ``mink.solve_ik`` with daqp.
- **Methods**: ``classic``, ``bfr-analytic``, ``mink-soft``, ``mink-clamp`` (daqp),
  ``bfr-qp[daqp]`` with its defaults (acceleration limits on when the robot has them),
  ``bfr-qp[daqp,accel-off]`` (``acceleration_limits=False``) and ``bfr-qp[SOLVER]`` for
  every further solver (defaults).
- **States**: ``states`` points ``(q, t)`` spread along one classic run of the scenario.
  Every method is timed at every state; the methods of one state run interleaved round
  robin, the starting method rotating from state to state (one shared rotation), so that
  cache and frequency effects hit all alike; one untimed warm-up round, then ``rounds``
  timed rounds.
- **State of the QP controllers**: before each (untimed) ``bfr-qp`` step the controller is
  ``reset(qdot=v)`` with ``v`` the classic run's velocity arriving at that state: its
  acceleration limit measures from that velocity and it has no step memory, so every
  step is checked by forward kinematics where it lands (as the first step of a run).
  The law controllers and the mink baselines keep whatever state the last state left.
- **Clock**: a step's time is its thread's CPU time (``time.thread_time``), here and in
  the closed loop: a step that another process pre-empts does not count its wait, so the
  tails measure the controller, not the machine's load.

Targets (issue 11), as ratios of medians to plain mink's: ``classic``, ``bfr-analytic``
and ``bfr-qp[daqp,accel-off]`` <= 0.45; ``bfr-qp[daqp]`` <= 0.55 with acceleration limits
(0.45 on a robot without them).

A closed-loop part runs ``classic`` and ``bfr-qp`` (daqp, defaults) in lockstep on every
shipped scenario (:func:`~bfr_qp.harness.runner.simulate_interleaved`, kinematic, the
scenario's ``dt``, the first ``closed_loop_duration`` seconds), as the comparison report
does, and compares their step times: targets ``bfr-qp / classic`` median <= 1.0 and
``bfr-qp`` p99 / its median <= 3 on every scenario. A second lockstep of ``bfr-qp`` and
plain mink (on its own trajectory, timed around its own step) measures the closed loop's
QP step against the yardstick of the per-step targets (``bfr-qp / plain mink``, no
target of its own).

A cProfile of the analytic law's and of ``bfr-qp[daqp]``'s steps says where their time
goes. The profile names files relative to the folder they were imported from
(site-packages, the standard library or the project), never by an absolute path of the
machine.

Run: ``bfr-qp benchmark`` (or ``python -m bfr_qp.harness benchmark``, or ``make bench``).
"""

from __future__ import annotations

import cProfile
import dataclasses
import io
import json
import os
import pstats
import sys
import sysconfig
import time
import warnings
from pathlib import Path
from typing import Any

import mink
import numpy as np

from bfr_qp import compiled
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.simulation import simulate

from .benchmark_table import attach_to_report, benchmark_lines
from .methods import build_method, get_method
from .report import versions
from .runner import simulate_interleaved
from .scenarios import available_scenarios, load_scenario
from .timings import PhaseClock

__all__ = [
    "ACCEL_OFF",
    "CLOSED_LOOP_TARGETS",
    "DEFAULT_SOLVERS",
    "PlainMink",
    "relative_paths",
    "run_benchmark",
    "run_closed_loop",
    "step_targets",
    "write_benchmark",
]

DEFAULT_SOLVERS = ("daqp", "quadprog", "proxqp", "osqp")
ACCEL_OFF = "bfr-qp[daqp,accel-off]"
"""Name of the ``bfr-qp`` variant with ``acceleration_limits=False`` (daqp)."""

STEP_TARGET = 0.45
"""Largest ratio to plain mink's median of classic, bfr-analytic and bfr-qp (no acceleration limits)."""

STEP_TARGET_ACCELERATION = 0.55
"""Largest ratio to plain mink's median of bfr-qp with acceleration limits on."""

CLOSED_LOOP_TARGETS = {"ratio_to_classic": 1.0, "p99_over_median": 3.0}
"""Closed-loop targets: bfr-qp's median over classic's, bfr-qp's p99 over its median."""


def step_targets(has_acceleration_limits: bool) -> dict[str, float]:
    """The per-step targets (ratio of medians to plain mink's) of the module docstring."""
    return {
        "classic": STEP_TARGET,
        "bfr-analytic": STEP_TARGET,
        "bfr-qp[daqp]": STEP_TARGET_ACCELERATION if has_acceleration_limits else STEP_TARGET,
        ACCEL_OFF: STEP_TARGET,
    }


class PlainMink:
    """The plain mink step the methods are compared with (module docstring).

    Args:
        robot: Robot (same model as the methods).
        path: Nominal path (the FrameTask target is its pose at ``t``).
        kp: Task gain; mink's gain is ``kp dt``.
        solver: QP solver (daqp).

    """

    def __init__(self, robot: Any, path: Any, kp: float, solver: str = "daqp"):
        model = robot.model
        self.path = path
        self.kp = float(np.max(kp))
        self.solver = solver
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(
            robot.frame_name, robot.frame_type, position_cost=1.0, orientation_cost=1.0
        )
        self.posture_task = mink.PostureTask(model, cost=1e-2)
        middle = np.array(model.qpos0, dtype=float)
        limited = model.jnt_limited.astype(bool)
        middle[model.jnt_qposadr[limited]] = model.jnt_range[limited].mean(axis=1)
        self.posture_task.set_target(middle)
        self.limits = [mink.ConfigurationLimit(model)]
        self.tasks = [self.frame_task, self.posture_task]

    def step(self, q: np.ndarray, t: float, dt: float) -> np.ndarray:
        """One IK step at ``(q, t)``; returns the joint velocity."""
        self.configuration.update(q)
        nominal = self.path.sample(t)
        self.frame_task.gain = min(1.0, self.kp * dt)
        self.frame_task.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(nominal.R), nominal.p)
        )
        return mink.solve_ik(self.configuration, self.tasks, dt, self.solver, limits=self.limits)


def _states(scenario: Any, robot: Any, path: Any, region: Any, count: int) -> list[tuple]:
    """``count`` states ``(q, t, v)`` along a classic run; ``v`` the velocity arriving there."""
    classic = get_method("classic").factory(robot, path, region, scenario.gains, "daqp")
    traj = simulate(classic, scenario.start, scenario.dt, scenario.duration, keep_info=False)
    idx = np.linspace(0, len(traj.t) - 1, count).round().astype(int)
    out = []
    for k in idx:
        v = np.zeros(robot.nv) if k == 0 else (traj.q[k] - traj.q[k - 1]) / scenario.dt
        out.append((traj.q[k].copy(), float(traj.t[k]), v))
    return out


def _entries(scenario: Any, robot: Any, path: Any, region: Any, solvers: tuple) -> dict:
    """Every timed controller of the module docstring, by name (plain mink first)."""
    from bfr_qp.qp import QPController

    gains = scenario.gains
    entries: dict[str, Any] = {"plain-mink": PlainMink(robot, path, gains["kp"], "daqp")}
    for m in ("classic", "bfr-analytic", "mink-soft", "mink-clamp"):
        entries[m] = build_method(m, robot, path, region, gains, "daqp")
    for solver in solvers:
        entries[f"bfr-qp[{solver}]"] = build_method("bfr-qp", robot, path, region, gains, solver)
        if solver == "daqp":
            entries[ACCEL_OFF] = QPController(
                robot, path, region, kp=gains["kp"], kn=gains["kn"], acceleration_limits=False
            )
    return entries


def _check_sizes(states: int, rounds: int) -> None:
    """Raises InvalidParameterError unless ``states >= 1`` and ``rounds >= 1``."""
    for name, value in (("states", states), ("rounds", rounds)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise InvalidParameterError(f"{name} must be an integer >= 1, got {value!r}")


def _time_states(entries: dict[str, Any], points: list[tuple], dt: float, rounds: int) -> tuple:
    """Step times and failures of every entry (module docstring: rotation, resets)."""
    names = list(entries)
    qp = {n for n in names if n.startswith("bfr-qp")}
    times: dict[str, list[float]] = {n: [] for n in names}
    failures: dict[str, int] = {n: 0 for n in names}
    clock = time.thread_time  # CPU time of the thread (see the module docstring)
    for r in range(rounds + 1):
        for i, (q, t, v) in enumerate(points):
            shift = (i + r) % len(names)
            for n in names[shift:] + names[:shift]:
                controller = entries[n]
                if n in qp:
                    controller.reset(v)
                start = clock()
                try:
                    controller.step(q, t, dt)
                except Exception:
                    failures[n] += 1
                    continue
                elapsed = clock() - start
                if r > 0:
                    times[n].append(elapsed)
    return times, failures


def _entry_stats(times: dict[str, list[float]], failures: dict[str, int], targets: dict) -> dict:
    """Median, p95, p99, ratio to plain mink and target of every entry's step times."""
    base = float(np.median(times["plain-mink"]))
    result: dict[str, Any] = {}
    for n in times:
        arr = np.array(times[n]) if times[n] else np.array([np.nan])
        med = float(np.median(arr))
        target = targets.get(n)
        result[n] = {
            "median_s": med,
            "p95_s": float(np.percentile(arr, 95)),
            "p99_s": float(np.percentile(arr, 99)),
            "samples": len(times[n]),
            "failures": failures[n],
            "ratio_to_plain_mink": med / base,
            "target": target,
            "meets_target": None if target is None else bool(med / base <= target),
        }
    return result


def run_benchmark(
    scenario_name: str = "panda_spray",
    states: int = 200,
    rounds: int = 10,
    solvers: tuple[str, ...] = DEFAULT_SOLVERS,
    profile: bool = True,
    closed_loop_duration: float | None = 2.0,
    clock: PhaseClock | None = None,
) -> dict[str, Any]:
    """Time every method's step against plain mink, interleaved, in this process.

    Args:
        scenario_name: Scenario giving robot, path, region, gains and the states.
        states: Number of states along the classic run, >= 1.
        rounds: Passes over all states (each after one untimed warm-up pass), >= 1.
        solvers: QP solvers of ``bfr-qp``.
        profile: Profile the analytic law's and bfr-qp's steps (where the time goes).
        closed_loop_duration: Seconds of each scenario's closed-loop run
            (:func:`run_closed_loop`); ``None`` or 0 skips it.
        clock: Optional :class:`~bfr_qp.harness.timings.PhaseClock` receiving the time
            of each part (``bfr-qp benchmark --timings``).

    Returns:
        ``{"entries": {name: {"median_s", "p95_s", "ratio_to_plain_mink", "target",
        "meets_target"}}, "closed_loop": ..., "profile_bfr_analytic": text or None, ...}``.

    Raises:
        InvalidParameterError: ``states`` or ``rounds`` below 1.

    """
    _check_sizes(states, rounds)
    clock = clock or PhaseClock()
    warnings.filterwarnings("ignore", message="Converted matrix")  # qpsolvers -> osqp
    warnings.filterwarnings("ignore", message="OSQP exited with status")
    with clock("build"):
        scenario = load_scenario(scenario_name)
        robot, path, region = scenario.build()
        dt = scenario.dt
        entries = _entries(scenario, robot, path, region, tuple(solvers))
    with clock("states"):
        points = _states(scenario, robot, path, region, states)
    with clock("timed rounds"):
        times, failures = _time_states(entries, points, dt, rounds)
    targets = step_targets(robot.acceleration_limits is not None)
    result = _entry_stats(times, failures, targets)
    profiles = {}
    with clock("profiles"):
        if profile:
            profiles["bfr-analytic"] = _profile(entries["bfr-analytic"], points, dt, reset=False)
            if "bfr-qp[daqp]" in entries:
                profiles["bfr-qp[daqp]"] = _profile(entries["bfr-qp[daqp]"], points, dt, reset=True)
    closed = None
    with clock("closed loop"):
        if closed_loop_duration:
            closed = run_closed_loop(closed_loop_duration)
    return {
        "scenario": scenario.name,
        "robot": scenario.robot_name,
        "dt": dt,
        "states": len(points),
        "rounds": rounds,
        "acceleration_limits": robot.acceleration_limits is not None,
        "kernels": compiled.backend(),
        "entries": result,
        "closed_loop": closed,
        "profile_bfr_analytic": profiles.get("bfr-analytic"),
        "profile_bfr_qp": profiles.get("bfr-qp[daqp]"),
    }


class _LoopedPlainMink:
    """:class:`PlainMink` as a controller of the closed loop, timed around its own step.

    Its joint velocity drives its own run (``q += qdot dt``) in the lockstep; ``times``
    holds the seconds of each :meth:`PlainMink.step`, nothing else. The rest of the
    :class:`~bfr_qp.controller.ControlStep` it returns is a fixed record made once
    (plain mink knows no deviation or bounds): only its step times are read.
    """

    def __init__(self, plain: PlainMink, robot: Any, path: Any, region: Any, scenario: Any):
        self.plain, self.robot, self.path, self.region = plain, robot, path, region
        classic = build_method("classic", robot, path, region, scenario.gains, "daqp")
        self._record = classic.step(np.array(scenario.start, dtype=float), 0.0, scenario.dt)
        self.times: list[float] = []

    def step(self, q: np.ndarray, t: float, dt: float) -> Any:
        """Plain mink's step at ``(q, t)``, timed; the fixed record with its velocity."""
        start = time.thread_time()
        qdot = self.plain.step(q, t, dt)
        self.times.append(time.thread_time() - start)
        return dataclasses.replace(self._record, qdot=qdot)


def _beside_plain_mink(
    scenario: Any, robot: Any, path: Any, region: Any, duration: float
) -> tuple[float, float]:
    """Medians of plain mink's and of a new ``bfr-qp``'s steps in a lockstep of the two.

    A lockstep of its own, apart from classic's: a third method's steps between each
    method's would cool the caches of both others (in a lockstep of the three, classic's
    and the QP's medians rose by about 7-16 us), and the ratio to classic would compare
    other conditions than it always has.
    """
    plain = _LoopedPlainMink(
        PlainMink(robot, path, scenario.gains["kp"]), robot, path, region, scenario
    )
    qp = build_method("bfr-qp", robot, path, region, scenario.gains, "daqp")
    runs = simulate_interleaved(
        {"bfr-qp": qp, "plain-mink": plain}, scenario.start, scenario.dt, duration
    )
    plain_med = float(np.median(plain.times)) if plain.times else float("nan")
    return plain_med, float(np.median(runs["bfr-qp"][0].step_time))


def run_closed_loop(duration: float, scenarios: list[str] | None = None) -> dict[str, Any]:
    """``classic`` and ``bfr-qp`` (daqp) in lockstep on each scenario, step times compared.

    Args:
        duration: Seconds of each run (at most the scenario's duration), kinematic.
        scenarios: Scenario names (default: every shipped scenario).

    Returns:
        ``{"duration_s", "targets", "scenarios": {name: {"classic_median_s",
        "bfr_qp_median_s", "bfr_qp_p99_s", "plain_mink_median_s", "ratio_to_classic",
        "extra_over_classic_s", "ratio_to_plain_mink", "p99_over_median",
        "bfr_qp_solves_per_step", "steps"}},
        "worst_ratio_to_classic", "worst_p99_over_median", "meets_targets"}``.
        ``extra_over_classic_s`` is the difference of the medians, the QP's own work a
        step beyond the law's: work both methods share (forward kinematics, an objective
        such as obstacle clearance) cancels from it, while the ratio rises when that
        shared work gets faster. ``ratio_to_plain_mink`` measures the QP against plain
        mink (:class:`PlainMink` on its own trajectory, timed around its own step), the
        yardstick of the per-step targets: ``bfr_qp_beside_plain_mink_median_s`` over
        ``plain_mink_median_s``, from a second lockstep of a new ``bfr-qp`` and plain
        mink alone (:func:`_beside_plain_mink`), so that each ratio compares two methods
        stepping under the same conditions. ``bfr_qp_solves_per_step`` is the mean of the
        QP's ``info["solves"]`` (1 plus the landing check's re-solves).

    """
    rows: dict[str, Any] = {}
    for name in scenarios or available_scenarios():
        sc = load_scenario(name)
        robot, path, region = sc.build()
        controllers = {
            m: build_method(m, robot, path, region, sc.gains, "daqp") for m in ("classic", "bfr-qp")
        }
        length = min(duration, sc.duration)
        runs = simulate_interleaved(controllers, sc.start, sc.dt, length)
        classic, qp = runs["classic"][0].step_time, runs["bfr-qp"][0].step_time
        qp_med, classic_med = float(np.median(qp)), float(np.median(classic))
        plain_med, qp_beside_plain = _beside_plain_mink(sc, robot, path, region, length)
        rows[sc.name] = {
            "steps": int(qp.size),
            "classic_median_s": classic_med,
            "bfr_qp_median_s": qp_med,
            "bfr_qp_p99_s": float(np.percentile(qp, 99)),
            "plain_mink_median_s": plain_med,
            "ratio_to_classic": qp_med / classic_med,
            "extra_over_classic_s": qp_med - classic_med,
            "bfr_qp_beside_plain_mink_median_s": qp_beside_plain,
            "ratio_to_plain_mink": qp_beside_plain / plain_med,
            "p99_over_median": float(np.percentile(qp, 99)) / qp_med,
            "bfr_qp_solves_per_step": _mean_solves(runs["bfr-qp"][0].info),
            "error": runs["bfr-qp"][1] or runs["classic"][1],
        }
    worst_ratio = max(r["ratio_to_classic"] for r in rows.values())
    worst_tail = max(r["p99_over_median"] for r in rows.values())
    targets = CLOSED_LOOP_TARGETS
    return {
        "duration_s": float(duration),
        "targets": dict(targets),
        "scenarios": rows,
        "worst_ratio_to_classic": worst_ratio,
        "worst_p99_over_median": worst_tail,
        "meets_targets": {
            "ratio_to_classic": bool(worst_ratio <= targets["ratio_to_classic"]),
            "p99_over_median": bool(worst_tail <= targets["p99_over_median"]),
        },
    }


def _mean_solves(infos: list[dict[str, Any]]) -> float:
    """Mean of the steps' ``info["solves"]`` (what the harness keeps of each QP step)."""
    return float(np.mean([info["solves"] for info in infos])) if infos else float("nan")


def _profile(controller: Any, points: list[tuple], dt: float, reset: bool, top: int = 18) -> str:
    """cProfile of the controller's steps: top functions by cumulative and own time."""
    prof = cProfile.Profile()
    for _ in range(3):
        for q, t, v in points:
            if reset:
                controller.reset(v)
            prof.enable()
            controller.step(q, t, dt)
            prof.disable()
    parts = []
    for key in ("cumulative", "tottime"):
        out = io.StringIO()
        pstats.Stats(prof, stream=out).sort_stats(key).print_stats(top)
        lines = [ln for ln in out.getvalue().splitlines() if ln.strip()]
        start = next((i for i, ln in enumerate(lines) if "ncalls" in ln), 0)
        parts.append(f"sorted by {key}:\n" + "\n".join(lines[start:]))
    return relative_paths("\n\n".join(parts))


def _import_roots() -> list[str]:
    """Folders modules are imported from, longest first (``sys.path``, stdlib, this project)."""
    roots = {str(Path(__file__).resolve().parents[2])}
    roots.update(p for p in sys.path if p and os.path.isabs(p))
    roots.update(str(v) for v in sysconfig.get_paths().values())
    roots.update(str(Path(r).resolve()) for r in list(roots) if os.path.isdir(r))
    return sorted(roots, key=len, reverse=True)


def relative_paths(text: str) -> str:
    """``text`` with every import root (site-packages, stdlib, project) stripped from paths.

    ``<site-packages>/numpy/linalg/_linalg.py`` becomes ``numpy/linalg/_linalg.py`` and
    ``<project>/bfr_qp/law.py`` becomes ``bfr_qp/law.py``: the profile then names modules the
    way they are imported, whatever machine ran it.
    """
    for root in _import_roots():
        text = text.replace(root.rstrip(os.sep) + os.sep, "")
    return text


def write_benchmark(result: dict[str, Any], output: Path, command: str) -> tuple[Path, Path]:
    """Write ``benchmark.json`` and ``benchmark.md`` into ``output``.

    Args:
        result: Result of :func:`run_benchmark`.
        output: Folder (created if missing); a ``report.md`` there gets the table too.
        command: The command line, recorded verbatim.

    Returns:
        Paths of ``benchmark.md`` and ``benchmark.json``.

    """
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    doc = dict(result, command=command, versions=versions("daqp"))
    (output / "benchmark.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    md = ["# Per-step benchmark", "", f"Command: `{command}`  ", *benchmark_lines(result)]
    for key, who in (("profile_bfr_analytic", "the analytic law"), ("profile_bfr_qp", "bfr-qp")):
        if result.get(key):
            md += [
                "",
                f"## Where {who}'s time goes (cProfile)",
                "",
                "Profiling overhead inflates the absolute times; the shares are what matter.",
                "",
                "```",
                result[key],
                "```",
            ]
    (output / "benchmark.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    attach_to_report(doc, output)
    return output / "benchmark.md", output / "benchmark.json"
