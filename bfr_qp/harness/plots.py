"""PNG plots of the comparison (matplotlib, Agg backend; no display needed).

Per scenario: every bounded deviation coordinate against its bounds over time for each
method, the minimum joint margin ``min_j mu_j(t)`` (docs/conventions.md, section 5) over time,
and the worst joint's command acceleration over its limit.
For the whole report: a summary figure (:func:`plot_summary`) with a Pareto plot of the
worst bound ratio against the minimum margin over classic's, and the proximity measures
per scenario and method, the methods that leave A drawn apart.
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
from bfr_qp.region import AXIS_NAMES  # noqa: E402

__all__ = [
    "COLORS",
    "LEAVES_A_RATIO",
    "leaves_region",
    "plot_scenario",
    "plot_summary",
    "save_png",
]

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


def save_png(fig: Any, path: Path, dpi: int) -> None:
    """Write ``fig`` as a PNG and close it.

    zlib level 1 instead of PIL's default 6: the same pixels, a few per cent larger
    files, and the encoding no longer a third of a plot's time.
    """
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def finish_time_plot(fig: Any, ax: Any, out: Path, file: str, grid_which: str = "major") -> str:
    """Grid, legend and layout of a per-method time series, written to ``out / file``; ``file``."""
    ax.grid(alpha=0.3, which=grid_which)
    ax.legend(loc="best", fontsize=8, ncol=3)
    fig.tight_layout()
    save_png(fig, out / file, dpi=110)
    return file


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
    ax: Any,
    row: int,
    i: int,
    trajectories: dict[str, Any],
    region: Any,
    coordinate_series: tuple[np.ndarray, np.ndarray],
) -> None:
    """Bounded coordinate ``row`` (deviation axis ``i``) of every method against A's bounds.

    ``coordinate_series``: the coordinates' bounds at the first run's samples (N, m).
    """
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
            for b in (coordinate_series[0][:, row], coordinate_series[1][:, row]):
                if np.all(np.isfinite(b)):
                    ax.plot(traj.t, b * scale, color="black", lw=1.0, ls=(0, (5, 3)))
            drawn_bounds = True
    _mark_off_scale(ax, row, i, values, region, coordinate_bounds(region, region.bounds()))
    label = "tilt" if coordinate_names(region)[row] == "tilt" else f"delta_{AXIS_NAMES[i]}"
    ax.set_ylabel(f"{label} [{unit}]")
    ax.grid(alpha=0.3)


def _plot_bounds(
    name: str,
    trajectories: dict[str, Any],
    region: Any,
    path: Any,
    out: Path,
    bounds_series: tuple[np.ndarray, np.ndarray] | None = None,
) -> str | None:
    """Every bounded coordinate over time (one panel each); the file name, if any."""
    # One panel per bounded coordinate (bfr_qp.coordinates): box axes, a cone's tilt.
    bounded = list(coordinate_axes(region))
    if not bounded:
        return None
    first = next((tr for tr in trajectories.values() if len(tr.t)), None)
    t = np.zeros(0) if first is None else first.t
    series = bmetrics.coordinate_bounds_series(region, t, path, bounds_series)
    fig, axes = plt.subplots(
        len(bounded), 1, figsize=(8.0, 2.3 * len(bounded) + 0.8), sharex=True, squeeze=False
    )
    for row, i in enumerate(bounded):
        _plot_axis(axes[row, 0], row, i, trajectories, region, series)
    axes[0, 0].legend(loc="upper left", ncol=3, fontsize=8, framealpha=0.9)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{name}: bounded coordinates (dashed black: bounds of A)")
    fig.tight_layout()
    file = f"{name}_bounds.png"
    save_png(fig, out / file, dpi=110)
    return file


def _plot_margin(name: str, trajectories: dict[str, Any], robot: Any, out: Path) -> str:
    """Minimum normalised joint margin over time; the file name."""
    potential = JointLimitPotential(robot.model)
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    for m, traj in trajectories.items():
        if len(traj.t) == 0 or potential.indices.size == 0:
            continue
        mu = potential.margins(np.asarray(traj.q, dtype=float)).min(axis=1)
        ax.plot(traj.t, mu, _STYLES.get(m, "-"), color=COLORS.get(m), lw=1.4, label=m)
    ax.axhline(0.05, color="black", lw=0.8, ls=(0, (5, 3)))
    ax.axhline(0.0, color="black", lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min_j mu_j")
    ax.set_title(f"{name}: minimum normalised joint margin (dashed: 0.05)")
    return finish_time_plot(fig, ax, out, f"{name}_margin.png")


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
    return finish_time_plot(fig, ax, out, f"{name}_acceleration.png", grid_which="both")


def plot_scenario(
    scenario: Any,
    trajectories: dict[str, Any],
    region: Any,
    path: Any,
    robot: Any,
    out: Path,
    bounds_series: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, str]:
    """Bounded coordinates and minimum joint margin of one scenario.

    Args:
        scenario: The :class:`~bfr_qp.harness.scenarios.Scenario`.
        trajectories: Method name -> :class:`~bfr_qp.simulation.Trajectory`.
        region: Scenario region A (the classic run is drawn against it too).
        path: Nominal path (for time-varying bounds).
        robot: The robot (joint limits).
        out: Folder for the PNG files.
        bounds_series: Region A's bounds at the first run's samples
            (:func:`bfr_qp.metrics.region_bounds_series`), when already computed.

    Returns:
        ``{"bounds": ..., "margin": ..., "acceleration": ...}`` file names (relative to
        ``out``); ``acceleration`` is the worst joint's ``|qddot_j| / a_max_j`` of the
        commands over time (:func:`bfr_qp.metrics.motion_rates`, raw without limits).

    """
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    bounds = _plot_bounds(scenario.name, trajectories, region, path, out, bounds_series)
    if bounds is not None:
        files["bounds"] = bounds
    files["margin"] = _plot_margin(scenario.name, trajectories, robot, out)
    files["acceleration"] = _plot_acceleration(scenario.name, trajectories, robot, out)
    return files


#: Worst bound ratio above which the summary draws a method apart (hatched, pale):
#: it leaves A by more than 1 % of a bound.
LEAVES_A_RATIO = 1.01


def leaves_region(entry: dict[str, Any]) -> str:
    """How a method's kinematic run uses region A: ``"inside"``, ``"overshoot"`` or ``"leaves"``.

    ``"leaves"``: its worst bound ratio exceeds :data:`LEAVES_A_RATIO` (beyond a bound by
    more than 1 % of it); ``"overshoot"``: some sample is outside (``r > 1 + 1e-6``,
    docs/conventions.md, section 5) but never by more than that; ``"inside"`` otherwise.
    """
    ratio = entry["bounds"]["worst_ratio"]
    if ratio is None or not entry["bounds"]["steps_outside"]:
        return "inside"
    return "leaves" if ratio > LEAVES_A_RATIO else "overshoot"


_HATCH = {"inside": None, "overshoot": "..", "leaves": "///"}
_MARKERS = "osD^vP*Xh<>"


def _summary_values(results: dict[str, Any], key: Any) -> dict[str, list[tuple[float, str]]]:
    """Method -> per scenario ``(value, region use)``; NaN where the method has no entry."""
    out: dict[str, list[tuple[float, str]]] = {}
    for m in results["methods"]:
        row = []
        for res in results["scenarios"].values():
            e = res["methods"].get(m)
            v = None if e is None else key(e)
            row.append(
                (np.nan if v is None else float(v), "inside" if e is None else leaves_region(e))
            )
        out[m] = row
    return out


def _summary_bars(ax: Any, results: dict[str, Any], title: str, key: Any) -> None:
    """Grouped bars per scenario; methods that leave A hatched and pale."""
    scenarios, methods = list(results["scenarios"]), results["methods"]
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(scenarios))
    for j, (m, row) in enumerate(_summary_values(results, key).items()):
        for i, (v, use) in enumerate(row):
            ax.bar(
                x[i] + (j - (len(methods) - 1) / 2) * width,
                v,
                width,
                color=COLORS.get(m),
                alpha=0.35 if use == "leaves" else 1.0,
                hatch=_HATCH[use],
                edgecolor="black" if use != "inside" else COLORS.get(m),
                lw=0.5,
                label=m if i == 0 else None,
            )
    ax.set_title(title, fontsize=9.5)
    ax.set_xticks(x)
    ax.set_xticklabels(scenarios, fontsize=7, rotation=20, ha="right")
    ax.grid(axis="y", alpha=0.3)


def _summary_pareto(ax: Any, results: dict[str, Any]) -> None:
    """Worst bound ratio against min margin / classic's, one point per scenario and method."""
    floor = 1e-2
    ax.axvspan(LEAVES_A_RATIO, 1e4, facecolor="0.85", hatch="///", edgecolor="0.6", lw=0)
    ax.axvline(1.0, color="black", lw=1.0, ls=(0, (5, 3)))
    ax.axhline(1.0, color="black", lw=0.8)
    names = list(results["scenarios"])
    biggest = LEAVES_A_RATIO
    for m in results["methods"]:
        if m == "classic":
            continue
        for i, name in enumerate(names):
            e = results["scenarios"][name]["methods"].get(m)
            if e is None or e["reductions"].get("margin_ratio") is None:
                continue
            r = max(floor, e["bounds"]["worst_ratio"] or 0.0)
            biggest = max(biggest, r)
            ax.plot(
                r,
                e["reductions"]["margin_ratio"],
                _MARKERS[i % len(_MARKERS)],
                color=COLORS.get(m),
                ms=6,
                mec="black",
                mew=0.4,
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(floor / 1.5, biggest * 3)
    ax.set_xlabel("worst bound ratio max_t r_i (1 = on the bound; hatched: leaves A)")
    ax.set_ylabel("min margin / classic's")
    ax.set_title("Pareto: stay inside A (left) and away from the joint limits (up)", fontsize=9.5)
    for i, name in enumerate(names):
        ax.plot([], [], _MARKERS[i % len(_MARKERS)], color="0.5", mec="black", label=name)
    ax.legend(fontsize=6.5, loc="upper left", ncol=2, framealpha=0.9)
    ax.grid(alpha=0.3, which="both")


def plot_summary(results: dict[str, Any], out: Path) -> str:
    """The summary figure: a Pareto plot and the proximity measures per scenario and method.

    Top left: every method but classic as a point (worst bound ratio, min margin over
    classic's), the region beyond :data:`LEAVES_A_RATIO` hatched: a method there buys
    its joint margin with deviations that A forbids. The other panels are bars per
    scenario of the min margin over classic's, the share of the run with some
    ``mu_j < 0.05`` (:data:`bfr_qp.metrics.NEAR_LIMIT_MARGIN`) and the mean of ``H``; a
    method that leaves A is drawn pale and hatched (``///``), one that overshoots a
    bound by at most 1 % dotted (``..``), so that its bar cannot be read as a result
    within A (docs/comparison.md, "Reading the summary").

    Args:
        results: The result of :func:`bfr_qp.harness.runner.run_comparison`.
        out: Report folder.

    Returns:
        The file name (relative to ``out``).

    """
    n = len(results["scenarios"])
    fig, axes = plt.subplots(2, 2, figsize=(max(11.0, 1.3 * n + 6), 8.6))
    _summary_pareto(axes[0, 0], results)
    _summary_bars(
        axes[0, 1],
        results,
        "min joint margin / classic's, log scale (above 1: further from the limits)",
        lambda e: e["reductions"].get("margin_ratio"),
    )
    axes[0, 1].axhline(1.0, color="black", lw=1.0, ls=(0, (5, 3)))
    axes[0, 1].set_yscale("log")
    _summary_bars(
        axes[1, 0],
        results,
        "share of the run with some joint within 5 % of a limit (mu_j < 0.05)",
        lambda e: e["joints"].get("near_limit_fraction"),
    )
    _summary_bars(
        axes[1, 1], results, "mean H (lower: nearer mid-range)", lambda e: e["joints"]["mean_H"]
    )
    axes[0, 1].legend(fontsize=7, loc="upper left", ncol=2)
    fig.suptitle(
        "Summary (kinematic runs). Pale and hatched ///: the method leaves A (worst ratio > "
        f"{LEAVES_A_RATIO:g}); dotted ..: overshoots a bound by at most 1 %",
        fontsize=9.5,
    )
    fig.tight_layout()
    name = "summary.png"
    save_png(fig, out / name, dpi=100)
    return name
