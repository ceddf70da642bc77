"""Command line of the harness: ``bfr-qp compare|benchmark`` and ``python -m comparisons``.

``compare`` runs scenarios x methods and writes the report (docs/conventions.md, sections 5-7);
``benchmark`` times one step of each method against plain mink (``benchmark.py``).
Both write into ``./bfr_qp_report`` unless ``--output`` says otherwise.

Exit status: 0 on success; 2 for bad arguments (unknown scenario, method or solver: the
message lists the valid names); 1 when a requested method cannot be imported or built,
or stops before its first step (a comparison never silently drops a method).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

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
    parser.add_argument("--list", action="store_true", help="list scenarios and methods, exit")
    from . import compare_outputs

    compare_outputs.add_arguments(parser)  # --export, --no-video, --video-format


def _list() -> int:
    from .methods import METHODS, check_method
    from .scenarios import available_scenarios, load_scenario

    print("scenarios:")
    for name in available_scenarios():
        sc = load_scenario(name)
        print(f"  {name:18s} {sc.robot_name:8s} {sc.title}")
    print("methods:")
    unavailable = 0
    for name, m in METHODS.items():
        try:
            check_method(name)
            note = ""
        except MethodUnavailableError as exc:
            note, unavailable = f"  [unavailable: {exc}]", unavailable + 1
        print(f"  {name:13s} {m.description}{note}")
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
        for s in scenarios:
            load_scenario(s)
    except BfrError as exc:  # UnknownNameError among them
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
    """Run the ``compare`` command from parsed arguments."""
    from . import compare_outputs
    from .export import pop_trajectories
    from .report import write_report
    from .runner import RunOptions, run_comparison

    if args.list:
        return _list()
    request = _compare_request(args)
    if isinstance(request, int):
        return request
    scenarios, methods = request
    options = RunOptions(
        scenarios=scenarios,
        methods=methods,
        solver=args.solver,
        duration=args.duration,
        jobs=args.jobs,
        output=args.output,
        plots=not args.no_plots,
        progress=not args.quiet,
        physics=args.physics,
        keep_trajectories=compare_outputs.keeps_trajectories(args),
    )
    try:
        results = run_comparison(options)
    except MethodUnavailableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    trajectories = pop_trajectories(results)  # the report stays as it was
    results["clips"] = compare_outputs.render_clips(args, trajectories, scenarios)
    files = write_report(results, args.output, command)
    print(f"report: {files['report']}")
    dropped = [
        f"{name}: {m} ({why})"
        for name, res in results["scenarios"].items()
        for m, why in res["skipped"].items()
    ]
    for line in dropped:
        print(f"error: method missing from the report, {line}", file=sys.stderr)
    if dropped:
        return 1
    return compare_outputs.write_outputs(args, trajectories, scenarios)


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


def run_benchmark_command(args: argparse.Namespace, command: str) -> int:
    """Run the ``benchmark`` command from parsed arguments and print the table."""
    from .benchmark import run_benchmark, write_benchmark
    from .benchmark_table import benchmark_summary

    solvers = tuple(s for v in args.solvers for s in v.split(",") if s)
    if not args.closed_loop >= 0.0:
        print(f"error: --closed-loop must be >= 0, got {args.closed_loop}", file=sys.stderr)
        return 2
    try:
        result = run_benchmark(
            args.scenario,
            args.states,
            args.rounds,
            solvers,
            not args.no_profile,
            args.closed_loop,
        )
    except MethodUnavailableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except BfrError as exc:  # UnknownNameError, ScenarioError: a bad --scenario
        print(f"error: {exc}", file=sys.stderr)
        return 2
    md, _ = write_benchmark(result, args.output, command)
    for line in benchmark_summary(result):
        print(line)
    print(f"benchmark: {md}")
    return 0


def main_compare(argv: list[str] | None = None, prog: str = "python -m comparisons") -> int:
    """Entry point of ``python -m comparisons`` (the ``compare`` command)."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    add_compare_arguments(parser)
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    return run_compare(args, " ".join([prog] + list(argv)))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bfr-qp`` console script (subcommands ``compare``, ``benchmark``)."""
    parser = argparse.ArgumentParser(
        prog="bfr-qp", description="bfr_qp: comparison harness and per-step benchmark"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    add_compare_arguments(sub.add_parser("compare", help="run scenarios x methods, write a report"))
    add_benchmark_arguments(sub.add_parser("benchmark", help="per-step time against plain mink"))
    from . import sweep, view

    sweep.add_arguments(sub.add_parser("sweep", help="parameter grid on Dask, tidy table, Pareto"))
    view.add_arguments(sub.add_parser("view", help="replay a run in mujoco.viewer, A drawn"))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    command = " ".join(["bfr-qp"] + list(argv))
    if args.command == "compare":
        return run_compare(args, command)
    if args.command in ("sweep", "view"):
        return {"sweep": sweep, "view": view}[args.command].run(args)
    return run_benchmark_command(args, command)


if __name__ == "__main__":
    sys.exit(main())
