"""Where the time of ``bfr-qp compare`` and ``bfr-qp benchmark`` goes (``--timings``).

Each worker task of a comparison (the kinematic runs of one scenario, or its physics
runs) records its phases (:class:`PhaseClock`): ``build`` (scenario, robot, path,
controllers), ``simulate`` (the interleaved loop), within it ``steps`` (the controllers'
own steps, summed from the recorded step times) and ``plant`` (MuJoCo physics steps),
then ``metrics``, ``plots`` and ``clearance``; the main process adds the pool's start,
the clips and the report writing; the benchmark its own parts. :func:`timings_lines`
prints them as a table (docs/comparison.md, "Where the time goes";
``tools/report_timings.py`` reruns ``make report`` and gives medians). The timings are
never part of the report: the report's content does not depend on ``--timings``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["PhaseClock", "task_record", "timings_lines"]


class PhaseClock:
    """Wall-clock and CPU seconds per named phase (a phase entered twice adds up).

    The CPU time (of this process) is what a phase costs on a machine shared with other
    work; the wall-clock time what it takes there.
    """

    def __init__(self) -> None:
        self.phases: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self.began = time.time()

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        """Time the ``with`` block as phase ``name``."""
        start, start_cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.phases[name] = self.phases.get(name, 0.0) + time.perf_counter() - start
            self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - start_cpu


def task_record(clock: PhaseClock, **extra: Any) -> dict[str, Any]:
    """A task's timings: phases (wall, CPU), process id, start and end (epoch s), ``extra``."""
    return {
        "phases": dict(clock.phases),
        "cpu": dict(clock.cpu),
        "pid": os.getpid(),
        "start": clock.began,
        "end": time.time(),
        **extra,
    }


def _task_rows(tasks: dict[str, dict[str, Any]]) -> list[str]:
    keys = ("build", "simulate", "steps", "plant", "metrics", "plots", "clearance")
    rows = [
        "| task | worker | total | " + " | ".join(keys) + " |",
        "|---|---|---|" + "---|" * len(keys),
    ]
    for name, rec in sorted(tasks.items(), key=lambda kv: kv[1]["start"]):
        ph = rec["phases"]
        cells = [f"{ph[k]:.2f}" if k in ph else "-" for k in keys]
        total = rec["end"] - rec["start"]
        rows.append(f"| {name} | {rec['pid']} | {total:.2f} | " + " | ".join(cells) + " |")
    return rows


def _sums(tasks: dict[str, dict[str, Any]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for rec in tasks.values():
        for k, v in rec["phases"].items():
            out[k] = out.get(k, 0.0) + v
    return out


def timings_lines(timings: dict[str, Any]) -> list[str]:
    """Markdown lines of a ``timings`` record (compare: ``tasks`` and ``main``; benchmark)."""
    lines: list[str] = []
    if "tasks" in timings:
        lines += ["Worker tasks (s; steps and plant are inside simulate):", ""]
        lines += _task_rows(timings["tasks"]) + [""]
        sums = _sums(timings["tasks"])
        steps = sums.get("steps", 0.0)
        overhead = sums.get("simulate", 0.0) - steps - sums.get("plant", 0.0)
        lines += [
            "Summed over the tasks (s): "
            + ", ".join(f"{k} {v:.1f}" for k, v in sorted(sums.items()))
            + f"; loop overhead (simulate - steps - plant) {overhead:.1f}",
            "",
        ]
    main = timings.get("main", {})
    if main:
        lines += ["Main process (s): " + ", ".join(f"{k} {v:.2f}" for k, v in main.items()), ""]
    return lines
