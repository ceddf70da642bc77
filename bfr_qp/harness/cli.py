"""Command line of the harness: ``bfr-qp compare|benchmark`` and ``python -m comparisons``.

``compare`` runs scenarios x methods and writes the report (docs/conventions.md, sections 5-7);
``benchmark`` times one step of each method against plain mink (``benchmark.py``).
Both write into ``./bfr_qp_report`` unless ``--output`` says otherwise.

Exit status: 0 on success; 2 for bad arguments (unknown scenario, method or solver: the
message lists the valid names; a scenario file the schema refuses; an output folder
that is a file, read-only or in use), always one line on stderr; 1 when a requested
method cannot be imported or built, or stops before its first step (a comparison never
silently drops a method; the previous report stays); 130 after Ctrl-C; 141 when stdout's
reader has gone.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bfr_qp.exceptions import BfrError, MethodUnavailableError

__all__ = [
    "DEFAULT_OUTPUT",
    "add_benchmark_arguments",
    "add_compare_arguments",
    "main",
    "main_compare",
    "run_benchmark_command",
    "run_compare",
]

#: Default report folder: ``bfr_qp_report`` in the current directory.
DEFAULT_OUTPUT = Path("bfr_qp_report")


def _names(values: list[str] | None) -> list[str] | None:
    """Accept ``--x a b``, ``--x a,b`` or repeated ``--x``."""
    if not values:
        return None
    out: list[str] = []
    for v in values:
        out += [s for s in v.split(",") if s]
    return out


def add_compare_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the ``compare`` command."""
    parser.add_argument(
        "--scenarios",
        nargs="+",
        metavar="NAME",
        help="scenario names or TOML files (default: all shipped scenarios)",
    )
    parser.add_argument(
        "--methods",
        nargs="+",
        metavar="NAME",
        help="methods (default: all); classic is always run as the reference",
    )
    parser.add_argument(
        "--solver",
        default="daqp",
        help="QP solver of bfr-qp and the mink baselines (default: daqp)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="run length override in s (at most each scenario's duration)",
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=DEFAULT_OUTPUT,
        help=f"report folder (default: {DEFAULT_OUTPUT})",
    )
    parser.add_argument(
        "--jobs", type=int, default=1, help="worker processes, one scenario each (default: 1)"
    )
    parser.add_argument("--no-plots", action="store_true", help="do not draw PNG plots")
    parser.add_argument(
        "--physics", action="store_true", help="also run with MuJoCo physics in the loop"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_timings_argument(parser)
    parser.add_argument("--list", action="store_true", help="list scenarios and methods, exit")
    from . import compare_outputs

    compare_outputs.add_arguments(parser)  # --export, --no-video, --video-format


def _add_timings_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timings",
        type=Path,
        default=None,
        metavar="FILE",
        help="write where the time went (phases, JSON) to FILE and print it on stderr; "
        "the report does not change",
    )


def _write_timings(args: argparse.Namespace, record: dict) -> None:
    """``--timings``: the JSON record into its file and the table on stderr."""
    import json

    from .timings import timings_lines

    if getattr(args, "timings", None) is None:
        return
    Path(args.timings).write_text(json.dumps(record, indent=1), encoding="utf-8")
    print("\n".join(timings_lines(record)), file=sys.stderr)


def _list() -> int:
    from .methods import METHODS, check_method
    from .scenarios import available_scenarios, load_scenario

    print("scenarios:")
    names = available_scenarios()
    width = max((len(name) for name in names), default=0)
    for name in names:
        sc = load_scenario(name)
        print(f"  {name:{width}s}  {sc.robot_name:8s} {sc.title}")
    print("methods:")
    unavailable = 0
    width = max(len(name) for name in METHODS)
    for name, m in METHODS.items():
        try:
            check_method(name)
            note = ""
        except MethodUnavailableError as exc:
            note, unavailable = f"  [unavailable: {exc}]", unavailable + 1
        print(f"  {name:{width}s}  {m.description}{note}")
    return 1 if unavailable else 0


def _check_methods(methods: list[str], scenarios: list[str], solver: str) -> None:
    """Import and build every method on every scenario before running anything.

    Raises:
        MethodUnavailableError: A method cannot be imported or built (names which, where).
        ScenarioError: A controller refuses the scenario's gains.

    """
    from .methods import build_method, check_method
    from .scenarios import ScenarioError, load_scenario

    for m in methods:
        check_method(m)
    for s in scenarios:
        scenario = load_scenario(s)
        robot, path, region = scenario.build()
        for m in methods:
            try:
                build_method(m, robot, path, region, scenario.gains, solver)
            except MethodUnavailableError as exc:
                raise MethodUnavailableError(f"scenario {scenario.name!r}: {exc}") from exc
            except BfrError as exc:  # a gain the controllers refuse: the file's fault
                where = scenario.source or scenario.name
                raise ScenarioError(f"scenario file {str(where)!r}: gains: {exc}") from exc


def _compare_request(args: argparse.Namespace) -> tuple[list[str], list[str]] | int:
    """The scenarios and methods ``compare`` asked for, or the exit status of a bad request.

    Unknown names and bad options: 2; a method that cannot run: 1.
    """
    from .methods import available_methods, get_method
    from .scenarios import available_scenarios, load_scenario

    scenarios = _names(args.scenarios) or available_scenarios()
    methods = _names(args.methods) or available_methods()
    try:
        for m in methods:
            get_method(m)
        loaded = [load_scenario(s) for s in scenarios]
    except BfrError as exc:  # UnknownNameError, ScenarioError among them
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import qpsolvers

    if args.solver not in qpsolvers.available_solvers:
        valid = ", ".join(sorted(qpsolvers.available_solvers))
        print(f"error: --solver {args.solver!r} is not available; valid: {valid}", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print("error: --jobs must be >= 1", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print("error: --duration must be > 0", file=sys.stderr)
        return 2
    for sc in loaded if args.duration is not None else []:
        step = max(sc.dt, sc.physics_dt or 0.0) if args.physics else sc.dt
        if args.duration < step:
            print(
                f"error: --duration {args.duration:g} s is shorter than one step of scenario "
                f"{sc.name!r} ({step:g} s)",
                file=sys.stderr,
            )
            return 2
    try:
        _check_methods(methods, scenarios, args.solver)
    except MethodUnavailableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except BfrError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return scenarios, methods


def run_compare(args: argparse.Namespace, command: str) -> int:
    """Run the ``compare`` command from parsed arguments.

    The report is built in a staging folder beside ``--output`` and moved in when the
    run succeeds (:class:`~bfr_qp.harness.report_folder.ReportFolder`): a failed or
    interrupted run leaves the previous report whole; a second run into a folder in use
    is refused.
    """
    from .report_folder import OutputFolderError, ReportFolder
    from .timings import PhaseClock

    if args.list:
        return _list()
    clock = PhaseClock()
    with clock("check"):  # every method built on every scenario
        request = _compare_request(args)
    if isinstance(request, int):
        return request
    folder = ReportFolder(args.output)
    try:
        staging = folder.__enter__()
    except OutputFolderError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        status, shown = _compare_into(args, command, request, staging, clock)
        if status == 0:
            folder.commit()
    finally:
        folder.__exit__(None, None, None)
    # the lines printed while the report was built name the staging folder
    sys.stdout.write(shown.replace(str(staging), str(folder.target)))
    if status == 1:
        print(
            f"error: no report written to {str(folder.target)!r} (a previous one stays whole)",
            file=sys.stderr,
        )
    return status


def _compare_into(
    args: argparse.Namespace,
    command: str,
    request: tuple[list[str], list[str]],
    staging: Path,
    clock: Any,
) -> tuple[int, str]:
    """Run the comparison and write its report into ``staging``; (exit status, stdout)."""
    import contextlib
    import io

    from . import compare_outputs
    from .export import pop_trajectories
    from .report import write_report
    from .runner import RunOptions, run_comparison

    scenarios, methods = request
    options = RunOptions(
        scenarios=scenarios,
        methods=methods,
        solver=args.solver,
        duration=args.duration,
        jobs=args.jobs,
        output=staging,
        plots=not args.no_plots,
        progress=not args.quiet,
        physics=args.physics,
        keep_trajectories=compare_outputs.keeps_trajectories(args),
    )
    try:
        with clock("run"):
            results = run_comparison(options)
    except MethodUnavailableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1, ""
    trajectories = pop_trajectories(results)  # the report stays as it was
    staged = argparse.Namespace(**{**vars(args), "output": staging})
    shown = io.StringIO()
    with contextlib.redirect_stdout(shown):
        with clock("clips"):
            results["clips"] = compare_outputs.render_clips(staged, trajectories, scenarios)
        with clock("report"):
            files = write_report(results, staging, command)
        print(f"report: {files['report']}")
    _write_timings(args, _compare_timings(results, clock))
    dropped = [
        f"{name}: {m} ({why})"
        for name, res in results["scenarios"].items()
        for m, why in res["skipped"].items()
    ]
    for line in dropped:
        print(f"error: method missing from the report, {line}", file=sys.stderr)
    if dropped:
        return 1, ""
    with contextlib.redirect_stdout(shown):
        status = compare_outputs.write_outputs(staged, trajectories, scenarios)
    return status, shown.getvalue()


def _compare_timings(results: dict[str, Any], clock: Any) -> dict[str, Any]:
    """The ``--timings`` record of a comparison: its worker tasks and the main phases."""
    tasks = {}
    for name, res in results["scenarios"].items():
        tasks[name] = res.get("timings")
        if res.get("physics_timings"):
            tasks[f"{name} (physics)"] = res["physics_timings"]
    return {
        "command": "compare",
        "started": clock.began,
        "pool": results.get("timings"),
        "tasks": {k: v for k, v in tasks.items() if v},
        "main": dict(clock.phases),
        "main_cpu": dict(clock.cpu),
    }


def _at_least_one(text: str) -> int:
    """An integer >= 1 (argparse type: anything else exits 2 with the reason)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def add_benchmark_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the ``benchmark`` command."""
    from .benchmark import DEFAULT_SOLVERS

    parser.add_argument(
        "--scenario",
        default="panda_spray",
        help="scenario giving robot, path and states (default: panda_spray)",
    )
    parser.add_argument(
        "--states", type=_at_least_one, default=200, help="states along the run (>= 1)"
    )
    parser.add_argument(
        "--rounds", type=_at_least_one, default=10, help="timed passes over the states (>= 1)"
    )
    parser.add_argument(
        "--closed-loop",
        type=float,
        default=2.0,
        metavar="SECONDS",
        help="seconds of the closed-loop classic/bfr-qp runs on every scenario (0: skip; "
        "default 2)",
    )
    parser.add_argument(
        "--solvers", nargs="+", default=list(DEFAULT_SOLVERS), help="QP solvers of bfr-qp"
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=DEFAULT_OUTPUT,
        help=f"folder for benchmark.md/json (default: {DEFAULT_OUTPUT})",
    )
    parser.add_argument("--no-profile", action="store_true", help="skip the cProfile")
    _add_timings_argument(parser)


def run_benchmark_command(args: argparse.Namespace, command: str) -> int:
    """Run the ``benchmark`` command from parsed arguments and print the table."""
    from .benchmark import run_benchmark, write_benchmark
    from .benchmark_table import benchmark_summary
    from .report_folder import OutputFolderError, ReportFolder
    from .timings import PhaseClock

    clock = PhaseClock()
    solvers = tuple(s for v in args.solvers for s in v.split(",") if s)
    if not args.closed_loop >= 0.0:
        print(f"error: --closed-loop must be >= 0, got {args.closed_loop}", file=sys.stderr)
        return 2
    folder = ReportFolder(args.output)
    try:
        folder.check_writable()  # before the minutes of timing
    except OutputFolderError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        result = run_benchmark(
            args.scenario,
            args.states,
            args.rounds,
            solvers,
            not args.no_profile,
            args.closed_loop,
            clock=clock,
        )
    except MethodUnavailableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except BfrError as exc:  # UnknownNameError, ScenarioError: a bad --scenario
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        with clock("write"), folder.locked():  # not while a compare run builds its report
            md, _ = write_benchmark(result, args.output, command)
    except OutputFolderError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    _write_timings(
        args,
        {
            "command": "benchmark",
            "started": clock.began,
            "main": clock.phases,
            "main_cpu": clock.cpu,
        },
    )
    for line in benchmark_summary(result):
        print(line)
    print(f"benchmark: {md}")
    return 0


def _guarded(run: Callable[[], int], console: bool) -> int:
    """Exit status of ``run()``: 130 on Ctrl-C, 141 when stdout's reader has gone.

    Args:
        run: The command.
        console: Called as the console script (``argv`` from ``sys.argv``): after a
            Ctrl-C a further one is ignored while the process exits.

    """
    try:
        return run()
    except KeyboardInterrupt:
        if console:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `bfr-qp compare --list | head`: stop quietly
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes
        except (OSError, ValueError):
            pass
        return 141


def main_compare(argv: list[str] | None = None, prog: str = "python -m comparisons") -> int:
    """Entry point of ``python -m comparisons`` (the ``compare`` command)."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    add_compare_arguments(parser)
    console = argv is None
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    return _guarded(lambda: run_compare(args, " ".join([prog] + list(argv))), console)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bfr-qp`` console script (subcommands ``compare``, ``benchmark``).

    Exit status 130 after Ctrl-C (worker processes ended, the previous report whole),
    141 when the reader of stdout has gone (``bfr-qp compare --list | head``).
    """
    parser = argparse.ArgumentParser(
        prog="bfr-qp", description="bfr_qp: comparison harness and per-step benchmark"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    add_compare_arguments(sub.add_parser("compare", help="run scenarios x methods, write a report"))
    add_benchmark_arguments(sub.add_parser("benchmark", help="per-step time against plain mink"))
    from . import sweep, view

    sweep.add_arguments(sub.add_parser("sweep", help="parameter grid on Dask, tidy table, Pareto"))
    view.add_arguments(sub.add_parser("view", help="replay a run in mujoco.viewer, A drawn"))
    console = argv is None
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    command = " ".join(["bfr-qp"] + list(argv))

    def run() -> int:
        if args.command == "compare":
            return run_compare(args, command)
        if args.command in ("sweep", "view"):
            return int({"sweep": sweep, "view": view}[args.command].run(args))
        return run_benchmark_command(args, command)

    return _guarded(run, console)


if __name__ == "__main__":
    sys.exit(main())
