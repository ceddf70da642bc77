"""The clearance part of the comparison: metrics, plot and report section.

For a scenario with obstacles (its ``[secondary]`` table names robot bodies and
obstacles, :class:`~bfr_qp.harness.secondary.SecondarySetup`), every method's run gets
``entry["clearance"]`` from :func:`bfr_qp.clearance_metrics.clearance_metrics` (minimum
distance, the pair of geoms and the time, samples in collision), a plot of the minimum
distance over time, and its own table in the report (:func:`clearance_section`), beside
the scenario's other tables. docs/objectives.md, "In the comparison".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bfr_qp.clearance_metrics import clearance_metrics  # noqa: E402

from .plots import COLORS, finish_time_plot  # noqa: E402

__all__ = ["add_clearance", "clearance_section", "plot_clearance"]


def add_clearance(
    scenario: Any,
    robot: Any,
    trajectories: dict[str, Any],
    results: dict[str, Any],
    plot_files: dict[str, str],
    output: Path | None,
) -> None:
    """Add ``"clearance"`` to each method's entry and the plot to ``plot_files`` (in place).

    Does nothing for a scenario without obstacles.
    """
    setup = getattr(scenario, "secondary", None)
    distances = None if setup is None else setup.distances(robot.model)
    if distances is None:
        return
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for m, traj in trajectories.items():
        if m not in results or len(traj.t) == 0:
            continue
        entry = clearance_metrics(traj.t, traj.q, distances)
        series[m] = (np.asarray(traj.t), np.asarray(entry.pop("series")))
        results[m]["clearance"] = entry
    if output is not None and series:
        plot_files["clearance"] = plot_clearance(scenario.name, series, Path(output))


def plot_clearance(name: str, series: dict[str, tuple[np.ndarray, np.ndarray]], out: Path) -> str:
    """Minimum robot-obstacle distance over time per method (mm); the file name."""
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    for m, (t, d) in series.items():
        ax.plot(t, 1e3 * d, color=COLORS.get(m), lw=1.4, label=m)
    ax.axhline(0.0, color="black", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min distance [mm]")
    ax.set_title(f"{name}: minimum distance robot - obstacles (below 0: in collision)")
    return finish_time_plot(fig, ax, out, f"{name}_clearance.png")


def clearance_section(name: str, res: dict[str, Any]) -> list[str]:
    """Markdown table of the clearance per method, and the plot (empty without obstacles)."""
    rows = [(m, e["clearance"]) for m, e in res["methods"].items() if "clearance" in e]
    if not rows:
        return []
    md = [
        "Clearance to the obstacles (kinematic runs; below 0: in collision):",
        "",
        "| method | min clearance (mm) | closest pair (robot / obstacle) | at t (s) "
        "| samples in collision |",
        "|---|---|---|---|---|",
    ]
    for m, c in rows:
        pair = " / ".join(c["min_pair"]) if c["min_pair"] else "-"
        value = "-" if c["min_clearance"] is None else f"{1e3 * c['min_clearance']:.2f}"
        at = "-" if c["min_time"] is None else f"{c['min_time']:.2f}"
        md.append(f"| {m} | {value} | {pair} | {at} | {c['samples_in_collision']} |")
    md.append("")
    if "clearance" in res.get("plots", {}):
        md += [f"![{name} clearance]({res['plots']['clearance']})", ""]
    return md
