"""Run scenarios x methods and collect the metrics of docs/conventions.md, section 5.

Within one scenario every method runs in the same process, interleaved step by step
(round robin, the starting method rotating each step), so that their per-step compute
times are measured under the same conditions (docs/conventions.md, section 5: "in one process,
interleaved between methods"). Scenarios run in parallel worker processes
(``concurrent.futures.ProcessPoolExecutor``; the worker is a top-level function, so it
works with the ``spawn`` start method). Nothing is random: the metrics are
deterministic; only the timings vary between runs.
"""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import sys
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bfr_qp import metrics as bmetrics
from bfr_qp.physics import finish_record
from bfr_qp.simulation import Trajectory, TrajectoryRecorder, step_count

from .methods import available_methods, build_method, get_method
from .scenarios import Scenario, load_scenario
from .timings import PhaseClock, task_record
from .workers import worker_pool

__all__ = ["RunOptions", "run_comparison", "run_physics", "run_scenario", "simulate_interleaved"]


@dataclass
class RunOptions:
    """What to run.

    Attributes:
        scenarios: Scenario names (file stems) or TOML paths.
        methods: Method names; ``classic`` is added first if missing (it is the
            reference of the reductions).
        solver: QP solver of ``bfr-qp`` and the mink baselines.
        duration: Run length override, s (at most the scenario's duration).
        jobs: Worker processes (1: run in this process).
        output: Report folder; plots are written there.
        plots: Whether to draw the per-scenario plots.
        progress: Whether to draw the stderr progress bar.
        physics: Also run every method with MuJoCo physics in the loop
            (:mod:`bfr_qp.physics`) at the scenario's ``physics_dt`` (default its
            ``dt``), for the report's physics table.
        keep_trajectories: Return each run's trajectory (``"trajectories"`` of every
            scenario's result; for ``bfr-qp compare --export``, :mod:`bfr_qp.export`).

    """

    scenarios: list[str]
    methods: list[str]
    solver: str = "daqp"
    duration: float | None = None
    jobs: int = 1
    output: Path | None = None
    plots: bool = True
    progress: bool = True
    physics: bool = False
    keep_trajectories: bool = False


# Positional arguments of run_scenario before its progress queue: scenario, methods,
# solver, duration, output folder, plots.
_ScenarioArgs = tuple[Any, list[str], str, "float | None", "str | None", bool]


def _small_info(info: dict[str, Any]) -> dict[str, Any]:
    """The part of a step's ``info`` the report uses (keeps results small across processes)."""
    small: dict[str, Any] = {
        key: info[key] for key in ("status", "fallback", "speed_scale", "solves") if key in info
    }
    if "saturated" in info:
        small["saturated"] = bool(np.count_nonzero(info["saturated"]))  # any(), faster
    return small


def _plants(
    controllers: dict[str, Any], q: dict[str, np.ndarray], dt: float
) -> tuple[dict[str, Any], int]:
    """One physics plant per method, at rest at its start, and the substeps per ``dt``."""
    from bfr_qp.physics import PhysicsPlant, substeps

    n_sub = substeps(dt)
    # One nominal pose and bounds per time for the plants whose controllers share the
    # path and the region (classic may track a region of its own).
    shared: dict[tuple[int, int], dict[float, Any]] = {}
    plants = {
        m: PhysicsPlant(
            c.robot,
            q[m],
            controller=c if n_sub > 1 else None,
            references=shared.setdefault((id(c.path), id(c.region)), {}),
        )
        for m, c in controllers.items()
    }
    return plants, n_sub


def _advance(plant: Any, q: np.ndarray, qdot: np.ndarray, dt: float, n_sub: int) -> np.ndarray:
    """The next configuration: an Euler step, or the plant's measured ``q`` after ``dt``."""
    if plant is None:
        return q + qdot * dt
    plant.advance(qdot, n_sub)
    return plant.q


def simulate_interleaved(
    controllers: dict[str, Any],
    q0: np.ndarray,
    dt: float,
    duration: float,
    progress: Any = None,
    physics: bool = False,
    plant_time: dict[str, float] | None = None,
) -> dict[str, tuple[Trajectory, str | None]]:
    """Run several controllers from ``q0`` in lockstep, interleaving their steps.

    Each controller follows exactly the explicit Euler loop of
    :func:`bfr_qp.simulation.simulate` (``floor(duration / dt) + 1`` samples,
    ``q += qdot dt``, ``t = min(k dt, path duration)``); step ``k`` of every method runs
    before step ``k + 1`` of any, the starting method rotating each step.

    Args:
        controllers: Method name -> controller (``step(q, t, dt)``).
        q0: Start configuration.
        dt: Step, s.
        duration: Run length, s.
        progress: Optional callable ``progress(k, n)``.
        physics: Integrate each arm with MuJoCo physics (``simulate(..., physics=True)``).
        plant_time: Optional dictionary receiving, per method, the seconds spent in its
            physics plant (``--timings``).

    Returns:
        Method name -> ``(trajectory, error)``: ``error`` is ``None``, or the message of
        the exception that stopped the method (its trajectory then ends at the last
        completed step).

    """
    names = list(controllers)
    first = controllers[names[0]]
    path_duration = first.path.duration
    n = step_count(duration, dt, path_duration)
    rec = {m: TrajectoryRecorder(n, first.robot.nq, first.robot.nv, _small_info) for m in names}
    q = {m: first.robot.check_configuration(q0, "q0").copy() for m in names}
    errors: dict[str, str | None] = {m: None for m in names}
    plants, n_sub = _plants(controllers, q, dt) if physics else ({}, 0)
    every = max(1, n // 50)
    spent = {m: 0.0 for m in names}
    # Step times are the stepping thread's CPU time: a step another process pre-empts does
    # not count its wait (the tails measure the controller, not the machine's load).
    clock = time.thread_time
    for k in range(n + 1):
        t = min(k * dt, path_duration)
        shift = k % len(names)
        for m in names[shift:] + names[:shift]:
            if errors[m] is not None:
                continue
            try:
                start = clock()
                result = controllers[m].step(q[m], t, dt)
                elapsed = clock() - start
            except Exception as exc:  # a failing method must not stop the others
                errors[m] = f"{type(exc).__name__} at t={t:.4f} s: {exc}"
                continue
            rec[m].record(t, q[m], result, elapsed)
            if k < n:
                start = clock()
                q[m] = _advance(plants.get(m), q[m], result.qdot, dt, n_sub)
                spent[m] += clock() - start
        if progress is not None and (k % every == 0 or k == n):
            progress(k, n)
    if plant_time is not None and physics:
        plant_time.update(spent)
    out = {m: (rec[m].trajectory(), errors[m]) for m in names}
    for m, plant in plants.items():
        out[m][0].physics = finish_record(plant, out[m][0])
    return out


class _SharedBounds:
    """Region A's bounds at a scenario's samples, evaluated once for all its runs.

    Every method of a scenario samples the same times (a run stopped early samples a
    prefix of them), so :func:`bfr_qp.metrics.region_bounds_series` is evaluated on the
    longest grid asked for and sliced for the others.
    """

    def __init__(self, region: Any, path: Any):
        self.region, self.path = region, path
        self.t: np.ndarray | None = None
        self.series: tuple[np.ndarray, np.ndarray] | None = None

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds ``(lo, hi)`` at the times ``t``, shape (len(t), 6) each (read-only)."""
        n = len(t)
        if self.t is None or len(self.t) < n or not np.array_equal(self.t[:n], t):
            self.t = np.array(t, dtype=float)
            lo, hi = bmetrics.region_bounds_series(self.region, self.t, self.path)
            lo.flags.writeable = hi.flags.writeable = False  # shared by the runs
            self.series = (lo, hi)
        assert self.series is not None
        return self.series[0][:n], self.series[1][:n]


def _info_summary(traj: Trajectory) -> dict[str, Any]:
    fallbacks = sum(1 for i in traj.info if i.get("fallback"))
    scaled = sum(1 for i in traj.info if i.get("speed_scale", 1.0) < 1.0)
    saturated = sum(1 for i in traj.info if i.get("saturated"))
    statuses: dict[str, int] = {}
    for i in traj.info:
        if "status" in i:
            s = str(i["status"])
            statuses[s] = statuses.get(s, 0) + 1
    return {
        "fallback_steps": fallbacks,
        "speed_scaled_steps": scaled,
        "saturated_steps": saturated,
        "statuses": statuses,
    }


def _method_metrics(
    runs: dict[str, tuple[Trajectory, str | None]],
    robot: Any,
    region: Any,
    path: Any,
    skipped: dict[str, str],
    series: _SharedBounds | None = None,
) -> dict[str, Any]:
    """Metrics of every run that completed at least one step, with reductions vs classic."""
    results: dict[str, Any] = {}
    series = series or _SharedBounds(region, path)
    for m, (traj, error) in runs.items():
        if len(traj.t) == 0:
            skipped[m] = f"failed at the first step: {error}"
            continue
        entry = bmetrics.compute_metrics(
            traj,
            robot.model,
            region=region,
            path=path,
            velocity_limits=robot.velocity_limits,
            acceleration_limits=robot.acceleration_limits,
            jerk_limits=robot.jerk_limits,
            bounds_series=series.at(traj.t),
        )
        entry["info"] = _info_summary(traj)
        entry["error"] = error
        entry["completed"] = error is None
        entry["duration"] = float(traj.t[-1])
        results[m] = entry
    for entry in results.values():
        if "classic" in results:
            entry["reductions"] = bmetrics.reductions(entry, results["classic"])
        else:
            entry["reductions"] = {
                "mean_H_reduction": None,
                "margin_reduction": None,
                "margin_ratio": None,
            }
    return results


def _nominal_speeds(traj: Trajectory | None, region: Any) -> tuple[float, float]:
    """Peak speed of the nominal position, and its peak along the tracked position axes."""
    nominal_speed = tracked_speed = 0.0
    if traj is not None and len(traj.t) > 1:
        v = np.diff(traj.nominal_p, axis=0) / np.diff(traj.t)[:, None]
        nominal_speed = float(np.max(np.linalg.norm(v, axis=1)))
        # nominal velocity in the nominal frame, along the tracked position axes
        v_local = np.einsum("kji,kj->ki", traj.nominal_R[:-1], v)
        cols = [i for i in region.tracked if i < 3]
        if cols:
            tracked_speed = float(np.max(np.linalg.norm(v_local[:, cols], axis=1)))
    return nominal_speed, tracked_speed


def _physics_runs(
    scenario: Any,
    methods: list[str],
    solver: str,
    run_duration: float,
    progress: Any,
    clock: PhaseClock,
) -> dict[str, Any]:
    """Every method again with MuJoCo physics in the loop, and the physics metrics."""
    with clock("build"):
        robot, path, region = scenario.build()
        dt = scenario.physics_dt
        controllers = {
            m: build_method(m, robot, path, region, scenario.gains, solver) for m in methods
        }
    skipped: dict[str, str] = {}
    plant_time: dict[str, float] = {}
    with clock("simulate"):
        runs = simulate_interleaved(
            controllers, scenario.start, dt, run_duration, progress, True, plant_time
        )
    clock.phases["steps"] = sum(float(np.sum(tr.step_time)) for tr, _ in runs.values())
    clock.phases["plant"] = sum(plant_time.values())
    results: dict[str, Any] = {}
    with clock("metrics"):
        series = _SharedBounds(region, path)
        for m, (traj, error) in runs.items():
            if len(traj.t) == 0:
                skipped[m] = f"failed at the first step: {error}"
                continue
            record = traj.physics
            entry = bmetrics.physics_metrics(
                record,
                robot.model,
                region,
                path,
                robot.acceleration_limits,
                bounds_series=series.at(record.t) if record.delta is not None else None,
            )
            entry["command"] = bmetrics.motion_limits(
                traj.qdot, dt, robot.acceleration_limits, robot.jerk_limits
            )
            entry["error"] = error
            entry["completed"] = error is None
            entry["duration"] = float(traj.t[-1])
            results[m] = entry
    return {"dt": dt, "methods": results, "skipped": skipped}


def run_physics(
    scenario_name: str,
    methods: list[str],
    solver: str = "daqp",
    duration: float | None = None,
    progress_queue: Any = None,
) -> dict[str, Any]:
    """The physics runs of one scenario alone (spawn-safe worker; see :func:`run_scenario`).

    Returns:
        ``{"dt", "methods": {name: physics metrics}, "skipped", "timings"}``
        (``timings``: :func:`.timings.task_record`); progress goes to
        ``progress_queue`` as ``("<scenario> (physics)", k, n)``.

    """
    clock = PhaseClock()
    warnings.filterwarnings("ignore", message="Converted matrix")  # qpsolvers -> osqp
    scenario = load_scenario(scenario_name)
    run_duration = scenario.duration if duration is None else min(duration, scenario.duration)

    def progress(k: int, n: int) -> None:
        if progress_queue is not None:
            progress_queue.put((f"{scenario.name} (physics)", k, n))

    result = _physics_runs(scenario, methods, solver, run_duration, progress, clock)
    return {**result, "timings": task_record(clock)}


def run_scenario(
    scenario_name: str | Scenario,
    methods: list[str],
    solver: str = "daqp",
    duration: float | None = None,
    output: str | None = None,
    plots: bool = True,
    progress_queue: Any = None,
    keep_trajectories: bool = False,
) -> dict[str, Any]:
    """Run every method on one scenario and compute its metrics (spawn-safe worker).

    Args:
        scenario_name: Scenario name, TOML path or a :class:`Scenario` (a sweep's variant).
        methods: Method names (``classic`` among them for the reductions).
        solver: QP solver name for the methods that use one.
        duration: Run length override, s.
        output: Report folder for the plots (``None``: no plots).
        plots: Whether to draw plots.
        progress_queue: Queue receiving ``(scenario, k, n)`` progress messages.
        keep_trajectories: Add ``"trajectories"``: method -> :class:`Trajectory`.

    Returns:
        ``{"scenario", "methods": {name: metrics}, "skipped", "max_nominal_speed", ...,
        "physics": None, "wall_time", "timings"}`` (:func:`run_comparison` fills
        ``physics``; ``timings``: :func:`.timings.task_record`, not part of the report).

    """
    began = time.perf_counter()
    clock = PhaseClock()
    warnings.filterwarnings("ignore", message="Converted matrix")  # qpsolvers -> osqp
    with clock("build"):
        scenario = load_scenario(scenario_name)
        robot, path, region = scenario.build()
        # MethodUnavailableError: a comparison never silently drops a method
        controllers = {
            m: build_method(m, robot, path, region, scenario.gains, solver) for m in methods
        }
    run_duration = scenario.duration if duration is None else min(duration, scenario.duration)
    skipped: dict[str, str] = {}

    def progress(k: int, n: int) -> None:
        if progress_queue is not None:
            progress_queue.put((scenario.name, k, n))

    with clock("simulate"):
        runs = simulate_interleaved(
            controllers, scenario.start, scenario.dt, run_duration, progress
        )
    clock.phases["steps"] = sum(float(np.sum(tr.step_time)) for tr, _ in runs.values())
    series = _SharedBounds(region, path)
    with clock("metrics"):
        results = _method_metrics(runs, robot, region, path, skipped, series)
        nominal_speed, tracked_speed = _nominal_speeds(
            next(iter(runs.values()))[0] if runs else None, region
        )
    trajectories = {m: runs[m][0] for m in results}
    plot_files: dict[str, str] = {}
    with clock("plots"):
        if plots and output is not None and runs:
            from .plots import plot_scenario

            first = next(iter(trajectories.values()), None)
            shared = None if first is None else series.at(first.t)
            plot_files = plot_scenario(
                scenario, trajectories, region, path, robot, Path(output), shared
            )
    with clock("clearance"):
        from .clearance_report import add_clearance  # matplotlib, like plots

        figures = Path(output) if plots and output is not None else None
        add_clearance(scenario, robot, trajectories, results, plot_files, figures)
    kept = {"trajectories": trajectories} if keep_trajectories else {}
    return {
        **kept,
        "scenario": scenario.describe(),
        "run_duration": run_duration,
        "methods": results,
        "skipped": skipped,
        "max_nominal_speed": nominal_speed,
        "max_tracked_speed": tracked_speed,
        "plots": plot_files,
        "physics": None,
        "wall_time": time.perf_counter() - began,
        "timings": task_record(clock),
    }


class _ProgressBar:
    """Progress on stderr (no dependency).

    On a terminal, one line redrawn in place (carriage returns); in a log or a pipe, one
    plain line per finished task and no carriage return.
    """

    def __init__(self, names: list[str], enabled: bool, stream: Any = None):
        self.fraction = {n: 0.0 for n in names}
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False
        self.finished: set[str] = set()
        self.began = time.perf_counter()
        self.last = ""
        self.last_time = 0.0

    def update(self, name: str, k: int, n: int) -> None:
        self.fraction[name] = (k / n) if n else 1.0
        self.draw()

    def done(self, name: str) -> None:
        self.fraction[name] = 1.0
        self.finished.add(name)
        self.last_time = 0.0
        if self.enabled and not self.tty:
            finished, elapsed = len(self.finished), time.perf_counter() - self.began
            self.stream.write(f"[{finished}/{len(self.fraction)}] {name} done, {elapsed:.1f} s\n")
            self.stream.flush()
        self.draw()

    def draw(self, final: bool = False) -> None:
        if not (self.enabled and self.tty):
            return
        now = time.perf_counter()
        if not final and now - self.last_time < 0.5:
            return
        self.last_time = now
        total = sum(self.fraction.values()) / max(1, len(self.fraction))
        width = 30
        filled = int(round(total * width))
        finished = len(self.finished)
        line = (
            f"\r[{'#' * filled}{'.' * (width - filled)}] {100 * total:5.1f}% "
            f"{finished}/{len(self.fraction)} scenarios, {time.perf_counter() - self.began:6.1f} s"
        )
        if line != self.last:
            self.stream.write(line)
            self.stream.flush()
            self.last = line
        if final:
            self.stream.write("\n")
            self.stream.flush()


def _drain(q: Any, bar: _ProgressBar) -> None:
    while True:
        try:
            name, k, n = q.get_nowait()
        except queue_module.Empty:
            return
        except (EOFError, OSError):  # manager gone
            return
        bar.update(name, k, n)


def _run_serial(
    names: list[str],
    args: dict[str, _ScenarioArgs],
    bar: _ProgressBar,
    physics: bool,
    keep: bool = False,
) -> dict[str, Any]:
    """Run the scenarios one after the other in this process."""

    class _Direct:
        @staticmethod
        def put(msg: tuple[str, int, int]) -> None:
            bar.update(*msg)

    results: dict[str, Any] = {}
    for name in names:
        results[name] = run_scenario(*args[name], progress_queue=_Direct, keep_trajectories=keep)
        bar.done(name)
        if physics:
            results[name]["physics"] = run_physics(*args[name][:4], _Direct)
            bar.done(f"{name} (physics)")
    _split_timings(results)
    return results


#: The progress queue of a worker process (set by :func:`_set_worker_queue` at its start).
_WORKER_QUEUE: Any = None


def _set_worker_queue(q: Any) -> None:
    global _WORKER_QUEUE
    q.cancel_join_thread()  # a worker ended early must not wait to flush progress lines
    _WORKER_QUEUE = q


def _in_worker(fn: Any, args: tuple, kwargs: dict[str, Any]) -> Any:
    """Run ``fn(*args, progress_queue=<the worker's queue>, **kwargs)`` in a worker."""
    return fn(*args, progress_queue=_WORKER_QUEUE, **kwargs)


def _run_parallel(
    names: list[str],
    args: dict[str, _ScenarioArgs],
    jobs: int,
    bar: _ProgressBar,
    physics: bool,
    keep: bool = False,
) -> dict[str, Any]:
    """Run the scenarios in ``jobs`` spawned worker processes, one scenario each.

    With ``physics`` the physics runs of each scenario are tasks of their own, merged into
    the scenario's result as ``"physics"``. Tasks are submitted longest first
    (:func:`_longest_first`), so that the last ones to finish are short.
    Ctrl-C or a failing task ends every worker at once (:func:`.workers.worker_pool`).
    """
    results: dict[str, Any] = {}
    physics_results: dict[str, Any] = {}
    q = multiprocessing.get_context("spawn").Queue()
    with worker_pool(jobs, _set_worker_queue, (q,)) as pool:
        futures = {}
        for name, is_physics in _longest_first(names, args, physics):
            if is_physics:
                futures[f"{name} (physics)"] = (
                    name,
                    physics_results,
                    pool.submit(_in_worker, run_physics, args[name][:4], {}),
                )
            else:
                futures[name] = (
                    name,
                    results,
                    pool.submit(_in_worker, run_scenario, args[name], {"keep_trajectories": keep}),
                )
        pending = set(futures)
        while pending:
            time.sleep(0.2)
            _drain(q, bar)
            for task in list(pending):
                name, into, fut = futures[task]
                if not fut.done():
                    continue
                pending.discard(task)
                exc = fut.exception()
                if exc is not None:
                    raise RuntimeError(
                        f"scenario {task!r} failed: " + "".join(traceback.format_exception(exc))
                    )
                into[name] = fut.result()
                bar.done(task)
    for name, phys in physics_results.items():
        results[name]["physics"] = phys
    _split_timings(results)
    return results


def _longest_first(
    names: list[str], args: dict[str, _ScenarioArgs], physics: bool
) -> list[tuple[str, bool]]:
    """The tasks ``(scenario, is_physics)``, most controller steps first (physics on ties).

    A scenario's kinematic run takes ``duration / dt`` steps of every method, its physics
    run ``duration / physics_dt``; the order does not change any result.
    """
    tasks = []
    for name in names:
        sc = load_scenario(args[name][0])
        override = args[name][3]
        duration = sc.duration if override is None else min(override, sc.duration)
        tasks.append((duration / sc.dt, 1, name, False))
        if physics:
            tasks.append((duration / (sc.physics_dt or sc.dt), 0, name, True))
    return [
        (name, is_physics) for _, _, name, is_physics in sorted(tasks, key=lambda t: (-t[0], t[1]))
    ]


def _split_timings(results: dict[str, Any]) -> None:
    """Move each physics result's ``timings`` out of it (the report keeps ``physics`` whole)."""
    for res in results.values():
        phys = res.get("physics")
        if phys is not None and "timings" in phys:
            res["physics_timings"] = phys.pop("timings")


def run_comparison(options: RunOptions) -> dict[str, Any]:
    """Run every requested scenario with every requested method.

    Args:
        options: What to run (:class:`RunOptions`).

    Returns:
        ``{"scenarios": {name: run_scenario(...)}, "methods": [...], "solver": ...,
        "wall_time": ..., "timings": {"start", "end"}}`` in the requested scenario
        order (each scenario's physics task's timings as its ``"physics_timings"``).

    """
    for m in options.methods:
        get_method(m)  # raises UnknownNameError listing the valid ones
    methods = list(options.methods)
    if "classic" not in methods:
        methods.insert(0, "classic")
    order = {m: i for i, m in enumerate(available_methods())}
    methods.sort(key=lambda m: order[m])
    names = [load_scenario(s).name for s in options.scenarios]  # validate early
    sources = dict(zip(names, options.scenarios))
    output = str(options.output) if options.output is not None else None
    if output is not None:
        os.makedirs(output, exist_ok=True)
    tasks = names + ([f"{n} (physics)" for n in names] if options.physics else [])
    bar = _ProgressBar(tasks, options.progress)
    began, began_epoch = time.perf_counter(), time.time()
    args = {
        name: (sources[name], methods, options.solver, options.duration, output, options.plots)
        for name in names
    }
    physics = options.physics
    if options.jobs <= 1 or len(names) == 1:
        results = _run_serial(names, args, bar, physics, options.keep_trajectories)
    else:
        results = _run_parallel(names, args, options.jobs, bar, physics, options.keep_trajectories)
    bar.draw(final=True)
    return {
        "scenarios": {name: results[name] for name in names},
        "methods": methods,
        "solver": options.solver,
        "duration_override": options.duration,
        "physics": options.physics,
        "jobs": options.jobs,
        "wall_time": time.perf_counter() - began,
        "timings": {"start": began_epoch, "end": time.time()},
    }
