"""PNG plots of the comparison (matplotlib, Agg backend; no display needed).

Per scenario: every bounded deviation coordinate against its bounds over time for each
method, the minimum joint margin ``min_j mu_j(t)`` (docs/conventions.md, section 5) over time,
and the worst joint's command acceleration over its limit.
For the whole report: a summary bar chart of the worst bound ratio, the minimum margin
and the mean-H reduction per scenario and method.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bfr_qp import metrics as bmetrics  # noqa: E402
from bfr_qp.coordinates import (  # noqa: E402
    coordinate_axes,
    coordinate_bounds,
    coordinate_names,
    coordinate_values,
)
from bfr_qp.joint_limits import JointLimitPotential  # noqa: E402
from bfr_qp.region import AXIS_NAMES, RegionBounds  # noqa: E402

__all__ = ["COLORS", "plot_scenario", "plot_summary"]

#: One colour per method, shared by every plot.
COLORS = {
    "classic": "#7f7f7f",
    "bfr-analytic": "#1f77b4",
    "bfr-analytic-dir": "#9467bd",
    "bfr-qp": "#d62728",
    "mink-soft": "#2ca02c",
    "mink-clamp": "#ff7f0e",
}
_STYLES = {
    "classic": ":",
    "bfr-analytic": "-",
    "bfr-analytic-dir": "-",
    "bfr-qp": "--",
    "mink-soft": "-",
    "mink-clamp": "-.",
}


def _axis_scale(i: int) -> tuple[float, str]:
    """Display scale and unit of deviation axis ``i`` (mm for position, deg for rotation)."""
    return (1e3, "mm") if i < 3 else (180.0 / np.pi, "deg")


def _mark_off_scale(
    ax: Any, row: int, i: int, values: dict[str, np.ndarray], region: Any, bounds: Any
) -> None:
    """Keep a constant region's bounds readable: a method far outside is named, not drawn."""
    lo0, hi0 = bounds[0][row], bounds[1][row]
    if not (np.isfinite(lo0) and np.isfinite(hi0) and not region.is_time_varying):
        return
    scale, _ = _axis_scale(i)
    span = hi0 - lo0
    ymin, ymax = (lo0 - 0.6 * span) * scale, (hi0 + 0.6 * span) * scale
    ax.set_ylim(ymin, ymax)
    off = []
    for m, v in values.items():
        if len(v) and (v.max() * scale > ymax or v.min() * scale < ymin):
            r = bmetrics.bound_ratios(v, lo0, hi0).max()
            off.append(f"{m} off scale (max r = {r:.3g})")
    if off:
        ax.text(
            0.99,
            0.04,
            "; ".join(off),
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=7.5,
            bbox={"facecolor": "white", "alpha": 0.85, "lw": 0},
        )


def _plot_axis(
    ax: Any, row: int, i: int, trajectories: dict[str, Any], region: Any, path: Any
) -> None:
    """Bounded coordinate ``row`` (deviation axis ``i``) of every method against A's bounds."""
    scale, unit = _axis_scale(i)
    values = {m: coordinate_values(region, tr.delta)[:, row] for m, tr in trajectories.items()}
    drawn_bounds = False
    for m, traj in trajectories.items():
        if len(traj.t) == 0:
            continue
        ax.plot(
            traj.t, values[m] * scale, _STYLES.get(m, "-"), color=COLORS.get(m), lw=1.3, label=m
        )
        if not drawn_bounds:
            lo, hi = bmetrics.region_bounds_series(region, traj.t, path)
            pairs = [coordinate_bounds(region, RegionBounds(lo=a, hi=b)) for a, b in zip(lo, hi)]
            lo_s = np.array([pair[0][row] for pair in pairs])
            hi_s = np.array([pair[1][row] for pair in pairs])
            for b in (lo_s, hi_s):
                if np.all(np.isfinite(b)):
                    ax.plot(traj.t, b * scale, color="black", lw=1.0, ls=(0, (5, 3)))
            drawn_bounds = True
    _mark_off_scale(ax, row, i, values, region, coordinate_bounds(region, region.bounds()))
    label = "tilt" if coordinate_names(region)[row] == "tilt" else f"delta_{AXIS_NAMES[i]}"
    ax.set_ylabel(f"{label} [{unit}]")
    ax.grid(alpha=0.3)


def _plot_bounds(
    name: str, trajectories: dict[str, Any], region: Any, path: Any, out: Path
) -> str | None:
    """Every bounded coordinate over time (one panel each); the file name, if any."""
    # One panel per bounded coordinate (bfr_qp.coordinates): box axes, a cone's tilt.
    bounded = list(coordinate_axes(region))
    if not bounded:
        return None
    fig, axes = plt.subplots(
        len(bounded), 1, figsize=(8.0, 2.3 * len(bounded) + 0.8), sharex=True, squeeze=False
    )
    for row, i in enumerate(bounded):
        _plot_axis(axes[row, 0], row, i, trajectories, region, path)
    axes[0, 0].legend(loc="upper left", ncol=3, fontsize=8, framealpha=0.9)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{name}: bounded coordinates (dashed black: bounds of A)")
    fig.tight_layout()
    file = f"{name}_bounds.png"
    fig.savefig(out / file, dpi=110)
    plt.close(fig)
    return file


def _plot_margin(name: str, trajectories: dict[str, Any], robot: Any, out: Path) -> str:
    """Minimum normalised joint margin over time; the file name."""
    potential = JointLimitPotential(robot.model)
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    for m, traj in trajectories.items():
        if len(traj.t) == 0 or potential.indices.size == 0:
            continue
        mu = np.array([potential.margins(qk).min() for qk in traj.q])
        ax.plot(traj.t, mu, _STYLES.get(m, "-"), color=COLORS.get(m), lw=1.4, label=m)
    ax.axhline(0.05, color="black", lw=0.8, ls=(0, (5, 3)))
    ax.axhline(0.0, color="black", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min_j mu_j")
    ax.set_title(f"{name}: minimum normalised joint margin (dashed: 0.05)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=3)
    fig.tight_layout()
    file = f"{name}_margin.png"
    fig.savefig(out / file, dpi=110)
    plt.close(fig)
    return file


def _plot_acceleration(name: str, trajectories: dict[str, Any], robot: Any, out: Path) -> str:
    """Worst-joint ``|qddot_j| / a_max_j`` of the commands over time (raw without limits)."""
    limits = robot.acceleration_limits
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    for m, traj in trajectories.items():
        if len(traj.t) < 2:
            continue
        qddot, _ = bmetrics.motion_rates(traj.qdot, traj.dt)
        mag = np.abs(qddot) if limits is None else np.abs(qddot) / limits[None, :]
        ax.plot(
            traj.t[: len(mag)],
            np.max(mag, axis=1),
            _STYLES.get(m, "-"),
            color=COLORS.get(m),
            lw=1.2,
            label=m,
        )
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    if limits is None:
        ax.set_ylabel("max_j |qddot_j| [rad/s^2]")
        ax.set_title(f"{name}: worst-joint command acceleration (no published limit)")
    else:
        ax.axhline(1.0, color="black", lw=1.0, ls=(0, (5, 3)))
        ax.set_ylabel("max_j |qddot_j| / a_max_j")
        ax.set_title(f"{name}: worst-joint command acceleration / limit (dashed: limit)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8, ncol=3)
    fig.tight_layout()
    file = f"{name}_acceleration.png"
    fig.savefig(out / file, dpi=110)
    plt.close(fig)
    return file


def plot_scenario(
    scenario: Any, trajectories: dict[str, Any], region: Any, path: Any, robot: Any, out: Path
) -> dict[str, str]:
    """Bounded coordinates and minimum joint margin of one scenario.

    Args:
        scenario: The :class:`~bfr_qp.harness.scenarios.Scenario`.
        trajectories: Method name -> :class:`~bfr_qp.simulation.Trajectory`.
        region: Scenario region A (the classic run is drawn against it too).
        path: Nominal path (for time-varying bounds).
        robot: The robot (joint limits).
        out: Folder for the PNG files.

    Returns:
        ``{"bounds": ..., "margin": ..., "acceleration": ...}`` file names (relative to
        ``out``); ``acceleration`` is the worst joint's ``|qddot_j| / a_max_j`` of the
        commands over time (:func:`bfr_qp.metrics.motion_rates`, raw without limits).

    """
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    bounds = _plot_bounds(scenario.name, trajectories, region, path, out)
    if bounds is not None:
        files["bounds"] = bounds
    files["margin"] = _plot_margin(scenario.name, trajectories, robot, out)
    files["acceleration"] = _plot_acceleration(scenario.name, trajectories, robot, out)
    return files


def plot_summary(results: dict[str, Any], out: Path) -> str:
    """Bar chart: worst bound ratio, minimum margin and mean-H reduction per scenario.

    Args:
        results: The result of :func:`bfr_qp.harness.runner.run_comparison`.
        out: Report folder.

    Returns:
        The file name (relative to ``out``).

    """
    scenarios = list(results["scenarios"])
    methods = results["methods"]
    panels = [
        ("worst bound ratio max_t r_i (1 = on the bound)", lambda e: e["bounds"]["worst_ratio"]),
        ("min joint margin min_t min_j mu_j", lambda e: e["joints"]["min_margin"]),
        ("mean H reduction vs classic", lambda e: e["reductions"]["mean_H_reduction"]),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(max(8.0, 1.6 * len(scenarios) + 2), 9.5))
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(scenarios))
    for ax, (title, get) in zip(axes, panels):
        for j, m in enumerate(methods):
            vals = []
            for s in scenarios:
                entry = results["scenarios"][s]["methods"].get(m)
                v = get(entry) if entry is not None else None
                vals.append(np.nan if v is None else v)
            ax.bar(
                x + (j - (len(methods) - 1) / 2) * width, vals, width, label=m, color=COLORS.get(m)
            )
        ax.set_title(title, fontsize=10)
        ax.set_xticks(x)
        ax.set_xticklabels(scenarios, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
        ax.axhline(0.0, color="black", lw=0.8)
    axes[0].axhline(1.0, color="black", lw=1.0, ls=(0, (5, 3)))
    axes[1].axhline(0.05, color="black", lw=1.0, ls=(0, (5, 3)))
    ratios = [
        e["bounds"]["worst_ratio"]
        for s in scenarios
        for e in results["scenarios"][s]["methods"].values()
        if e["bounds"]["worst_ratio"] is not None
    ]
    if ratios and max(ratios) > 5.0:
        axes[0].set_yscale("log")
    axes[0].legend(ncol=len(methods), fontsize=8, loc="upper left")
    fig.tight_layout()
    name = "summary.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name
