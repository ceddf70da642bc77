"""Where the time of ``make report`` goes: rerun its two commands and print the phases.

Runs ``bfr-qp compare`` and ``bfr-qp benchmark`` with the arguments of the Makefile's
``report`` target (``--jobs 2 --physics``, ``--states 40 --rounds 3``) and ``--timings``,
``--runs`` times, into a temporary folder, and prints the median of every phase: the
process start and imports (launch to the command's first line), the main process's
phases, every worker task's phases and the sums over the tasks (the controllers' own
steps against the loop around them). Nothing is cached between runs.

Usage::

    python tools/report_timings.py [--runs 3] [--no-video] [--no-physics] [--compare-only]
        [--bench-only] [--json FILE] [--keep FOLDER]

Times depend on the machine and its load: quote medians (docs/comparison.md, "Where the
time goes").
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

BIN = Path(sys.executable).parent / "bfr-qp"


def _run(cmd: list[str], timings: Path) -> dict[str, Any]:
    launched = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ended = time.time()
    record = json.loads(timings.read_text(encoding="utf-8"))
    record["wall"] = ended - launched
    record["start_and_imports"] = record["started"] - launched
    return record


def _compare_phases(rec: dict[str, Any]) -> dict[str, float]:
    """Flat phase -> seconds of one compare run."""
    out = {"compare wall": rec["wall"], "compare start+imports": rec["start_and_imports"]}
    out.update({f"compare main {k}": v for k, v in rec["main"].items()})
    out.update({f"compare main cpu {k}": v for k, v in rec.get("main_cpu", {}).items()})
    pool = rec.get("pool") or {}
    tasks = rec["tasks"]
    if tasks and pool:
        first = min(t["start"] for t in tasks.values())
        out["compare pool start (spawn, worker imports)"] = first - pool["start"]
    sums: dict[str, float] = {}
    for name, task in tasks.items():
        kind = "physics" if name.endswith("(physics)") else "kinematic"
        out[f"task {name} total"] = task["end"] - task["start"]
        for k, v in task["phases"].items():
            sums[f"sum {kind} {k}"] = sums.get(f"sum {kind} {k}", 0.0) + v
        for k, v in task.get("cpu", {}).items():
            sums[f"cpu sum {kind} {k}"] = sums.get(f"cpu sum {kind} {k}", 0.0) + v
    if tasks and pool:
        busy: dict[int, float] = {}
        for task in tasks.values():
            busy[task["pid"]] = busy.get(task["pid"], 0.0) + task["end"] - task["start"]
        span = pool["end"] - pool["start"]
        out["compare workers idle (sum over workers)"] = sum(span - b for b in busy.values())
    for kind in ("kinematic", "physics"):
        sim = sums.get(f"sum {kind} simulate")
        if sim is not None:
            rest = sums.get(f"sum {kind} steps", 0.0) + sums.get(f"sum {kind} plant", 0.0)
            sums[f"sum {kind} loop overhead"] = sim - rest
    out.update(sums)
    return out


def _bench_phases(rec: dict[str, Any]) -> dict[str, float]:
    out = {"benchmark wall": rec["wall"], "benchmark start+imports": rec["start_and_imports"]}
    out.update({f"benchmark {k}": v for k, v in rec["main"].items()})
    out.update({f"benchmark cpu {k}": v for k, v in rec.get("main_cpu", {}).items()})
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the commands ``--runs`` times and print the median of every phase."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--no-video", action="store_true")
    parser.add_argument("--no-physics", action="store_true")
    parser.add_argument("--compare-only", action="store_true")
    parser.add_argument("--bench-only", action="store_true")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None, help="write every run's phases")
    parser.add_argument(
        "--keep", type=Path, default=None, help="copy the last run's report folder here"
    )
    args = parser.parse_args(argv)
    runs: list[dict[str, float]] = []
    raw: list[dict[str, Any]] = []
    for _ in range(args.runs):
        phases: dict[str, float] = {}
        with tempfile.TemporaryDirectory() as tmp:
            out, timings = Path(tmp) / "report", Path(tmp) / "timings.json"
            if not args.bench_only:
                cmd = [str(BIN), "compare", "--output", str(out), "--jobs", str(args.jobs)]
                cmd += [] if args.no_physics else ["--physics"]
                cmd += ["--no-video"] if args.no_video else []
                record = _run(cmd + ["--timings", str(timings)], timings)
                raw.append(record)
                phases.update(_compare_phases(record))
            if not args.compare_only:
                cmd = [str(BIN), "benchmark", "--output", str(out), "--states", "40"]
                cmd += ["--rounds", "3", "--timings", str(timings)]
                phases.update(_bench_phases(_run(cmd, timings)))
            if args.keep is not None:
                shutil.rmtree(args.keep, ignore_errors=True)
                shutil.copytree(out, args.keep)
        phases["make report (compare + benchmark)"] = phases.get("compare wall", 0.0) + phases.get(
            "benchmark wall", 0.0
        )
        runs.append(phases)
        print(f"run {len(runs)}: {phases['make report (compare + benchmark)']:.1f} s", flush=True)
    keys = list(dict.fromkeys(k for r in runs for k in r))
    print(f"\n| phase | median of {len(runs)} (s) | min | max |\n|---|---|---|---|")
    for k in keys:
        values = [r[k] for r in runs if k in r]
        print(f"| {k} | {statistics.median(values):.2f} | {min(values):.2f} | {max(values):.2f} |")
    if args.json is not None:
        doc = {"phases": runs, "compare_records": raw}
        args.json.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
