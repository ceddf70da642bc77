"""What ``bfr-qp compare`` writes besides the report: exported trajectories and clips.

Four calls hook it into the ``compare`` command (docs/export_and_sweeps.md):
:func:`add_arguments` (``--export``, ``--no-video``, ``--video-format``),
:func:`keeps_trajectories` (the runner's ``RunOptions.keep_trajectories``),
:func:`render_clips` before the report is written (the report embeds the clips) and
:func:`write_outputs` after it.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from .animation import add_video_arguments, compare_clips
from .export import add_export_argument, export_comparison, export_formats

__all__ = ["add_arguments", "keeps_trajectories", "render_clips", "write_outputs"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--export [FORMAT ...]``, ``--no-video`` and ``--video-format`` of ``compare``."""
    add_export_argument(parser)
    add_video_arguments(parser)


def _video(args: argparse.Namespace) -> bool:
    return not (args.no_video or args.no_plots)


def keeps_trajectories(args: argparse.Namespace) -> bool:
    """Whether the run must keep its trajectories (for ``--export`` or the clips)."""
    return args.export is not None or _video(args)


def render_clips(
    args: argparse.Namespace,
    trajectories: dict[str, dict[str, Any]],
    scenarios: Sequence[Any],
) -> dict[str, str] | None:
    """Render the clips for the report: ``None`` with ``--no-video`` or ``--no-plots``.

    Returns:
        Scenario -> clip path relative to ``args.output`` (``{}`` when rendering was not
        possible: :func:`bfr_qp.harness.animation.compare_clips` warns on stderr), or
        ``None`` when no clips were asked for. Put it into the results as ``"clips"``
        for :func:`bfr_qp.harness.report.write_report`.

    """
    if not _video(args):
        return None
    return compare_clips(args, trajectories, scenarios)


def write_outputs(
    args: argparse.Namespace,
    trajectories: dict[str, dict[str, Any]],
    scenarios: Sequence[Any],
) -> int:
    """Write the exported trajectories (``--export``); exit status of ``compare``.

    Args:
        args: Parsed ``compare`` arguments.
        trajectories: Scenario -> method -> trajectory
            (:func:`bfr_qp.harness.export.pop_trajectories` of the results).
        scenarios: The scenarios run.

    Returns:
        0.

    """
    formats = export_formats(args.export)
    if formats is not None:
        folder = args.output / "trajectories"
        export_comparison(trajectories, scenarios, folder, formats)
        print(f"trajectories: {folder}")
    return 0
