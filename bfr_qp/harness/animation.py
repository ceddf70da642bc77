"""Short clips of a comparison's runs, rendered offscreen (docs/export_and_sweeps.md, "Clips").

Per scenario one clip, the methods side by side (same camera, each panel labelled): the
arm, region A at the current nominal pose, the nominal path and the tool frame, drawn by
:func:`bfr_qp.scene.draw_trajectory_sample` (the viewer's drawing). ``mujoco.Renderer``
renders each panel at low resolution and few frames (:class:`ClipOptions`); imageio writes
a looping GIF (or an MP4 through imageio-ffmpeg, with a PNG poster frame).

Rendering runs in spawned worker processes: on a machine without a display
(``DISPLAY`` and ``WAYLAND_DISPLAY`` unset) they get ``MUJOCO_GL=egl`` (Mesa's software
EGL) unless ``MUJOCO_GL`` is set already, which the parent process, whose MuJoCo is
imported, could no longer change.

Report hook: ``bfr-qp compare`` calls :func:`render_report_clips` (through
:func:`compare_clips` and :func:`bfr_qp.harness.compare_outputs.render_clips`) before it
writes the report, unless ``--no-video`` or ``--no-plots``; it writes
``OUTPUT/clips/<scenario>.gif`` and returns their paths relative to ``OUTPUT``, which the
report embeds in each scenario's section (:func:`clips_markdown`).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bfr_qp.exceptions import InvalidParameterError, UnknownNameError
from bfr_qp.simulation import Trajectory

from .scenarios import Scenario, load_scenario
from .workers import worker_pool

__all__ = [
    "CLIP_FORMATS",
    "ClipOptions",
    "add_video_arguments",
    "compare_clips",
    "clip_frames",
    "clips_markdown",
    "render_clip",
    "render_report_clips",
    "write_clip",
]

#: Clip formats: a looping GIF, or an H.264 MP4 (imageio-ffmpeg) with a PNG poster frame.
CLIP_FORMATS: tuple[str, ...] = ("gif", "mp4")


@dataclass(frozen=True)
class ClipOptions:
    """Size and pace of a clip (kept small: docs/export_and_sweeps.md, "Clips", gives the time).

    Attributes:
        frames: Frames per clip, spread evenly over the run.
        width: Width of one method's panel, pixels (a multiple of 16 suits MP4).
        height: Height of one panel, pixels.
        frame_time: Seconds each frame is shown.
        format: ``"gif"`` or ``"mp4"``.
        skin: Draw the Panda and the iiwa 14 with their meshes
            (:func:`bfr_qp.mesh_models.skin_model`, extra ``bfr_qp[models]``) where
            installed; the shipped capsule models otherwise.

    """

    frames: int = 10
    width: int = 192
    height: int = 144
    frame_time: float = 0.3
    format: str = "gif"
    skin: bool = True

    def __post_init__(self) -> None:
        for name in ("frames", "width", "height"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise InvalidParameterError(f"{name} must be an integer >= 1, got {value!r}")
        if not self.frame_time > 0:
            raise InvalidParameterError(f"frame_time must be > 0, got {self.frame_time!r}")
        if self.format not in CLIP_FORMATS:
            raise UnknownNameError(
                f"unknown clip format {self.format!r}; valid: {', '.join(CLIP_FORMATS)}"
            )


def sample_indices(n_samples: int, frames: int) -> np.ndarray:
    """Indices of ``frames`` samples spread evenly over ``n_samples`` (first and last kept)."""
    return np.unique(np.linspace(0, n_samples - 1, min(frames, n_samples)).round().astype(int))


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    pil = Image.fromarray(image)
    ImageDraw.Draw(pil).text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(pil)


def _drawn_model(scenario: Scenario, skin: bool) -> Any:
    """The model drawn: the robot's mesh skin if asked for and installed, else its own."""
    from bfr_qp.mesh_models import skin_model

    robot = scenario.robot()
    meshed = skin_model(scenario.robot_name) if skin else None
    model = robot.model if meshed is None or meshed.nq != robot.nq else meshed
    # No multisampling: software rendering of the meshes takes about half the time.
    model.vis.quality.offsamples = 0
    return model


def clip_frames(
    scenario: Scenario, trajectories: dict[str, Trajectory], options: ClipOptions | None = None
) -> list[np.ndarray]:
    """Frames of a clip: one labelled panel per method, side by side (needs an OpenGL context).

    All panels share the camera of the first run (the nominal path is the same for every
    method), show the samples at the same times and draw the scenario's region A (also
    for the classic law, which tracks it). The arm is the scenario robot's mesh skin
    (``options.skin``, :mod:`bfr_qp.mesh_models`) when there is one: same joints, same
    flange pose.

    Returns:
        ``options.frames`` images (or fewer for short runs), each of shape
        ``(height, width * len(trajectories), 3)``.

    """
    import mujoco

    from .view import _fit_offscreen, default_camera, render_frame

    options = options or ClipOptions()
    if not trajectories:
        raise InvalidParameterError("trajectories must hold at least one run")
    runs = list(trajectories.items())
    model = _drawn_model(scenario, options.skin)
    camera = default_camera(runs[0][1], model)
    n = min(len(traj.t) for _, traj in runs)
    shown = sample_indices(n, options.frames)
    bounds = _frame_bounds(scenario, runs, shown)
    _fit_offscreen(model, (options.height, options.width))
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, options.height, options.width) as renderer:
        for k in shown:
            panels = [
                _label(
                    render_frame(renderer, data, traj, int(k), camera, None, bounds[method]),
                    method,
                )
                for method, traj in runs
            ]
            frames.append(np.concatenate(panels, axis=1))
    return frames


def _frame_bounds(
    scenario: Scenario, runs: list[tuple[str, Trajectory]], shown: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per run, region A's bounds ``(lo, hi)`` at the shown samples (NaN elsewhere).

    :func:`~bfr_qp.harness.view.region_series` at those samples only, once for the runs
    that show the same times (every run of a comparison).
    """
    from .view import region_series

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    done: list[tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]] = []
    for method, traj in runs:
        times = traj.t[shown]
        at = next((b for t, b in done if np.array_equal(t, times)), None)
        if at is None:
            at = region_series(scenario, traj, shown)
            done.append((times, at))
        lo = np.full((len(traj.t), 6), np.nan)
        hi = np.full((len(traj.t), 6), np.nan)
        lo[shown], hi[shown] = at
        out[method] = (lo, hi)
    return out


def write_clip(frames: Sequence[np.ndarray], path: str | Path, options: ClipOptions) -> Path:
    """Write frames as a looping GIF or an MP4 (plus ``<name>.png``, its first frame)."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if options.format == "gif":
        iio.imwrite(path, np.stack(frames), duration=int(1000 * options.frame_time), loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=1.0 / options.frame_time, extension=".mp4")
        iio.imwrite(path.with_suffix(".png"), frames[0])
    return path


def render_clip(
    scenario: str | Scenario,
    trajectories: dict[str, Trajectory],
    path: str | Path,
    options: ClipOptions | None = None,
) -> Path:
    """Render and write one scenario's clip in this process (needs an OpenGL context)."""
    options = options or ClipOptions()
    return write_clip(clip_frames(load_scenario(scenario), trajectories, options), path, options)


def _render_task(args: tuple[Any, dict[str, Trajectory], str, ClipOptions]) -> tuple[str, float]:
    began = time.perf_counter()
    scenario, trajectories, path, options = args
    render_clip(scenario, trajectories, path, options)
    return path, time.perf_counter() - began


@contextlib.contextmanager
def _offscreen_environment() -> Iterator[None]:
    """``MUJOCO_GL=egl`` for the workers spawned inside, on a machine without a display."""
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if not headless or "MUJOCO_GL" in os.environ:
        yield
        return
    os.environ["MUJOCO_GL"] = "egl"
    try:
        yield
    finally:
        os.environ.pop("MUJOCO_GL", None)


def render_report_clips(
    trajectories: dict[str, dict[str, Trajectory]],
    scenarios: Sequence[str | Scenario],
    output: str | Path,
    options: ClipOptions | None = None,
    jobs: int = 1,
) -> dict[str, str]:
    """Render every scenario's clip into ``output/clips`` (the report hook).

    Args:
        trajectories: Scenario name -> method -> trajectory (e.g. from
            :func:`bfr_qp.harness.export.pop_trajectories`).
        scenarios: The scenarios run (names, TOML paths or :class:`Scenario` objects).
        output: Report folder.
        options: Clip size and pace.
        jobs: Worker processes (at least one: rendering never runs in this process).

    Returns:
        Scenario name -> clip path relative to ``output`` (``clips/<scenario>.gif``).

    """
    options = options or ClipOptions()
    if jobs < 1:
        raise InvalidParameterError(f"jobs must be >= 1, got {jobs}")
    by_name = {sc.name: sc for sc in (load_scenario(s) for s in scenarios)}
    output = Path(output)
    tasks = [
        (by_name[name], runs, str(output / "clips" / f"{name}.{options.format}"), options)
        for name, runs in trajectories.items()
        if runs
    ]
    if not tasks:
        return {}
    with _offscreen_environment():
        with worker_pool(min(jobs, len(tasks))) as pool:  # Ctrl-C ends the renderers
            done = list(pool.map(_render_task, tasks))
    return {
        name: str(Path(path).relative_to(output))
        for name, (path, _) in zip([t[0].name for t in tasks], done)
    }


def add_video_arguments(parser: Any) -> None:
    """The ``--no-video`` and ``--video-format`` options of ``bfr-qp compare``."""
    parser.add_argument(
        "--no-video",
        action="store_true",
        help="do not render the per-scenario clips (OUTPUT/clips; also off with --no-plots)",
    )
    parser.add_argument(
        "--video-format", choices=CLIP_FORMATS, default="gif", help="clip format (default: gif)"
    )


def compare_clips(
    args: Any, trajectories: dict[str, dict[str, Trajectory]], scenarios: Any
) -> dict[str, str]:
    """Render the clips of ``bfr-qp compare`` (before its report, which embeds them).

    The clips are an addition to the report: without the ``video`` extra (imageio) or
    without an OpenGL context they are left out with a warning on stderr that says how
    to get them, and the command still succeeds (its report is complete).

    Returns:
        Scenario name -> clip path relative to ``args.output`` (``{}`` when none could
        be rendered).

    """
    import importlib.util
    import sys

    if importlib.util.find_spec("imageio") is None:
        print(
            "warning: no clips: they need imageio (pip install 'bfr_qp[video]'); "
            "--no-video silences this",
            file=sys.stderr,
        )
        return {}
    began = time.perf_counter()
    try:
        clips = render_report_clips(
            trajectories, scenarios, args.output, ClipOptions(format=args.video_format), args.jobs
        )
    except Exception as exc:  # no OpenGL context here: say how to get one
        print(
            f"warning: no clips: rendering failed ({type(exc).__name__}: {exc}); they need "
            "a display or MUJOCO_GL=egl with Mesa's libEGL; --no-video silences this",
            file=sys.stderr,
        )
        return {}
    folder = Path(args.output) / "clips"
    print(f"clips: {len(clips)} in {folder} ({time.perf_counter() - began:.1f} s)")
    return clips


def clips_markdown(clips: dict[str, str], scenario: str) -> list[str]:
    """Markdown lines embedding a scenario's clip (empty when it has none)."""
    if scenario not in clips:
        return []
    path = clips[scenario]
    if path.endswith(".mp4"):
        poster = str(Path(path).with_suffix(".png"))
        return [f"[![{scenario}: the methods side by side]({poster})]({path})", ""]
    return [f"![{scenario}: the methods side by side, region A drawn]({path})", ""]
