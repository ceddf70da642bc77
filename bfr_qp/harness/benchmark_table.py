"""Markdown of a per-step benchmark result (:func:`bfr_qp.harness.benchmark.run_benchmark`).

Kept apart from the timing code so that the comparison report (``report.py``) can attach
an earlier benchmark's table without importing the benchmark, and the benchmark can
record the report's version table without a circular import.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = [
    "attach_to_report",
    "benchmark_lines",
    "benchmark_summary",
    "closed_loop_lines",
    "target_words",
]

_SECTION = "## Per-step benchmark"


def attach_to_report(result: dict[str, Any], output: Path) -> None:
    """Put the benchmark table into ``report.md`` of ``output`` (replacing an older one)."""
    report = Path(output) / "report.md"
    if not report.is_file():
        return
    text = report.read_text(encoding="utf-8")
    text = text.split("\n" + _SECTION, 1)[0].rstrip("\n")
    lines = [
        "",
        _SECTION,
        "",
        f"Command: `{result.get('command', '')}`  ",
        *benchmark_lines(result),
    ]
    lines.append(
        "Details and the profiles of bfr-analytic and bfr-qp: [benchmark.md](benchmark.md)."
    )
    report.write_text(text + "\n" + "\n".join(lines) + "\n", encoding="utf-8")


def target_words(value: float, target: float | None, unit: str = "x plain mink") -> str:
    """``"target <= 0.45 x plain mink: met"`` or ``"... not met (0.62)"``; ``"-"`` without target."""
    if target is None:
        return "-"
    met = "met" if value <= target else f"not met ({value:.2f})"
    return f"target <= {target:g} {unit}: {met}"


def benchmark_lines(result: dict[str, Any]) -> list[str]:
    """Markdown description and tables of a benchmark result."""
    accel = "on" if result.get("acceleration_limits", True) else "off (the robot has none)"
    md = [
        f"Scenario `{result['scenario']}` (robot `{result['robot']}`, dt = {result['dt']} s): "
        f"{result['states']} states along a classic run, {result['rounds']} timed round(s), "
        "all methods interleaved round robin in one process (one rotation for all); each "
        "bfr-qp step starts from `reset(qdot=v)`, `v` the classic run's velocity there. "
        "Step times are the thread's CPU time (a pre-empted step does not count its wait). "
        "Plain mink = FrameTask + PostureTask + prebuilt ConfigurationLimit, daqp, "
        f"`mink.solve_ik`. `bfr-qp[daqp]` is the default controller (acceleration limits "
        f"{accel}); `bfr-qp[daqp,accel-off]` has `acceleration_limits=False`. "
        f"Kernels (`bfr_qp.compiled`): {result.get('kernels', 'numpy')}"
        " (`BFR_QP_COMPILED=0` times the numpy path).",
        "",
        "| method | median [µs] | p95 [µs] | p99 [µs] | ratio to plain mink | target |",
        "|---|---|---|---|---|---|",
    ]
    for n, e in result["entries"].items():
        p99 = e.get("p99_s", float("nan"))
        md.append(
            f"| {n} | {e['median_s'] * 1e6:.1f} | {e['p95_s'] * 1e6:.1f} | {p99 * 1e6:.1f} "
            f"| {e['ratio_to_plain_mink']:.2f} "
            f"| {target_words(e['ratio_to_plain_mink'], e['target'])} |"
        )
    md.append("")
    md += closed_loop_lines(result.get("closed_loop"))
    return md


def closed_loop_lines(closed: dict[str, Any] | None) -> list[str]:
    """Markdown of the closed-loop part (``[]`` when it was skipped)."""
    if not closed:
        return []
    targets = closed["targets"]
    md = [
        f"Closed loop: `classic` and `bfr-qp` (daqp, defaults) in lockstep, the first "
        f"{closed['duration_s']:g} s of every scenario (kinematic, the scenario's dt), one "
        "process; then `bfr-qp` and plain mink in a lockstep of their own.",
        "",
        "| scenario | steps | plain mink median [µs] | classic median [µs] "
        "| bfr-qp median [µs] | bfr-qp p99 [µs] | bfr-qp - classic [µs] | bfr-qp / classic "
        "| bfr-qp / plain mink | bfr-qp p99 / median | bfr-qp solves per step |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in closed["scenarios"].items():
        md.append(
            f"| {name} | {r['steps']} | {_us(r, 'plain_mink_median_s')} "
            f"| {r['classic_median_s'] * 1e6:.1f} "
            f"| {r['bfr_qp_median_s'] * 1e6:.1f} | {r['bfr_qp_p99_s'] * 1e6:.1f} "
            f"| {_us(r, 'extra_over_classic_s')} | {r['ratio_to_classic']:.2f} "
            f"| {_ratio(r, 'ratio_to_plain_mink')} | {r['p99_over_median']:.2f} "
            f"| {_ratio(r, 'bfr_qp_solves_per_step')} |"
        )
    ratio = target_words(
        closed["worst_ratio_to_classic"], targets["ratio_to_classic"], "x classic (worst scenario)"
    )
    tail = target_words(
        closed["worst_p99_over_median"], targets["p99_over_median"], "x median (worst scenario)"
    )
    md += [
        "",
        f"- bfr-qp / classic: {ratio}",
        f"- bfr-qp p99 / median: {tail}",
        "- bfr-qp - classic is the QP's own work a step beyond the law's (difference of the "
        "medians): work both share, such as the forward kinematics or an obstacle-clearance "
        "objective, cancels from it, while the ratio rises when that shared work gets faster.",
        "- bfr-qp / plain mink measures the closed loop's QP step with the yardstick of the "
        "per-step targets, from the second lockstep (plain mink on its own trajectory, "
        "timed around its own step; no target): a third method between each method's "
        "steps would cool the others' caches.",
        '- bfr-qp solves per step: the mean of `info["solves"]` over the QP\'s steps, 1 plus '
        "the landing check's re-solves (a step that would land outside A is solved again "
        "with its own prediction error); each re-solve adds its rows, its QP solve and "
        "another landing check to the step.",
        "",
    ]
    return md


def _us(row: dict[str, Any], key: str) -> str:
    """A closed-loop row's time ``key`` in µs (``-`` for a record without it)."""
    value = row.get(key)
    return "-" if value is None else f"{value * 1e6:.1f}"


def _ratio(row: dict[str, Any], key: str) -> str:
    """A closed-loop row's ratio ``key`` (``-`` for a record without it)."""
    value = row.get(key)
    return "-" if value is None else f"{value:.2f}"


def benchmark_summary(result: dict[str, Any]) -> list[str]:
    """Plain-text lines of the result for the terminal: medians, ratios, targets in words."""
    lines = [
        f"kernels: {result.get('kernels', 'numpy')}",
        f"{'method':24s} {'median us':>10s} {'ratio':>6s}  target",
    ]
    for n, e in result["entries"].items():
        words = target_words(e["ratio_to_plain_mink"], e["target"])
        lines.append(
            f"{n:24s} {e['median_s'] * 1e6:10.1f} {e['ratio_to_plain_mink']:6.2f}  "
            f"{'' if words == '-' else words}".rstrip()
        )
    closed = result.get("closed_loop")
    if closed:
        lines.append(f"closed loop ({closed['duration_s']:g} s of each scenario, kinematic):")
        for name, r in closed["scenarios"].items():
            lines.append(
                f"  {name:24s} bfr-qp / classic {r['ratio_to_classic']:5.2f}   "
                f"bfr-qp - classic {_us(r, 'extra_over_classic_s'):>6s} us   "
                f"bfr-qp / plain mink {_ratio(r, 'ratio_to_plain_mink'):>5s}   "
                f"bfr-qp p99 / median {r['p99_over_median']:5.2f}   "
                f"solves per step {_ratio(r, 'bfr_qp_solves_per_step'):>4s}"
            )
        targets = closed["targets"]
        lines.append(
            "  bfr-qp / classic: "
            + target_words(
                closed["worst_ratio_to_classic"], targets["ratio_to_classic"], "x classic"
            )
        )
        lines.append(
            "  bfr-qp p99 / median: "
            + target_words(closed["worst_p99_over_median"], targets["p99_over_median"], "x median")
        )
    return lines
