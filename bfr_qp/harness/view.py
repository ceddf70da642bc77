"""``bfr-qp view SCENARIO --method M``: a run replayed in ``mujoco.viewer`` with region A drawn.

The run is the harness's own (:func:`bfr_qp.harness.runner.run_scenario` with its trajectory
kept); the viewer then replays it at ``--speed`` times real time, every frame drawing the
overlay of :func:`bfr_qp.scene.draw_trajectory_sample` (region A at the current nominal
pose, the nominal path, the tool frame) into the viewer's ``user_scn``. The replay starts
once the run is computed (a few seconds); the controller is not stepped live inside the
viewer, which would be a second copy of the run loop.

``--snapshot FILE.png`` renders one frame offscreen instead (``mujoco.Renderer``; set
``MUJOCO_GL=egl`` on a machine without a display), which is how the drawing is checked
where no window can open.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from bfr_qp.robots import Robot
from bfr_qp.scene import OverlayStyle, draw_trajectory_sample
from bfr_qp.simulation import Trajectory

from .runner import run_scenario
from .scenarios import Scenario, load_scenario

__all__ = [
    "RecordedRun",
    "add_arguments",
    "default_camera",
    "record_run",
    "render_frame",
    "replay",
    "run",
]


@dataclass
class RecordedRun:
    """One method's run of a scenario, kept for replay or rendering.

    Attributes:
        scenario: The scenario.
        robot: Its robot.
        method: Method name.
        trajectory: The recorded run.
        error: Why the run stopped early, or ``None``.
        bounds: The scenario's region A bounds ``(lo, hi)`` at every sample, (N, 6) each
            (:func:`region_series`).

    """

    scenario: Scenario
    robot: Robot
    method: str
    trajectory: Trajectory
    error: str | None
    bounds: tuple[np.ndarray, np.ndarray]


def record_run(
    scenario: str | Scenario,
    methods: list[str],
    solver: str = "daqp",
    duration: float | None = None,
) -> dict[str, RecordedRun]:
    """Run ``methods`` on a scenario with the harness and keep their trajectories.

    Raises:
        UnknownNameError: Unknown scenario or method.
        BfrError: A method the harness had to skip (the message says why).

    """
    from bfr_qp.exceptions import BfrError

    from .methods import get_method

    sc = load_scenario(scenario)
    for m in methods:
        get_method(m)
    result = run_scenario(sc, methods, solver, duration, None, False, None, keep_trajectories=True)
    if result["skipped"]:
        raise BfrError(f"methods skipped on {sc.name}: {result['skipped']}")
    robot = sc.robot()
    return {
        m: RecordedRun(sc, robot, m, traj, result["methods"][m]["error"], region_series(sc, traj))
        for m, traj in result["trajectories"].items()
    }


def region_series(
    scenario: Scenario, trajectory: Trajectory, samples: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The scenario's region A bounds ``(lo, hi)`` at the run's samples, (N, 6) each.

    ``samples``: indices of the samples wanted (default: all of them).
    """
    from bfr_qp.metrics import region_bounds_series

    _, path, region = scenario.build()
    t = trajectory.t if samples is None else trajectory.t[samples]
    return region_bounds_series(region, t, path)


def default_camera(trajectory: Trajectory, model: Any = None) -> mujoco.MjvCamera:
    """A free camera framing the nominal path (and, given ``model``, the arm at ``q[0]``)."""
    points = [trajectory.nominal_p]
    if model is not None:
        data = mujoco.MjData(model)
        data.qpos[:] = trajectory.q[0]
        mujoco.mj_kinematics(model, data)
        points.append(data.xpos[1:])
    cloud = np.concatenate(points)
    lo, hi = cloud.min(axis=0), cloud.max(axis=0)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = 0.5 * (lo + hi)
    cam.distance = 0.4 + 1.1 * float(np.max(hi - lo))
    cam.azimuth = 135.0
    cam.elevation = -30.0
    return cam


def render_frame(
    renderer: mujoco.Renderer,
    data: mujoco.MjData,
    trajectory: Trajectory,
    k: int,
    camera: mujoco.MjvCamera,
    style: OverlayStyle | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Image (H, W, 3) of sample ``k``: the arm at ``q[k]`` and the overlay.

    ``bounds``: region A's ``(lo, hi)`` per sample (default: the trajectory's own).
    """
    data.qpos[:] = trajectory.q[k]
    mujoco.mj_forward(renderer.model, data)
    renderer.update_scene(data, camera)
    lo, hi = (None, None) if bounds is None else (bounds[0][k], bounds[1][k])
    draw_trajectory_sample(renderer.scene, trajectory, k, style, lo, hi)
    return renderer.render()


def replay(recorded: RecordedRun, speed: float = 1.0, loop: bool = True) -> None:
    """Replay a run in ``mujoco.viewer`` (needs a display) until the window is closed."""
    import mujoco.viewer

    model = recorded.robot.model
    data = mujoco.MjData(model)
    traj = recorded.trajectory
    with mujoco.viewer.launch_passive(model, data) as viewer:
        cam = default_camera(traj, model)
        viewer.cam.lookat[:], viewer.cam.distance = cam.lookat, cam.distance
        viewer.cam.azimuth, viewer.cam.elevation = cam.azimuth, cam.elevation
        while viewer.is_running():
            began = time.perf_counter()
            for k in range(len(traj.t)):
                if not viewer.is_running():
                    return
                data.qpos[:] = traj.q[k]
                mujoco.mj_forward(model, data)
                with viewer.lock():
                    viewer.user_scn.ngeom = 0
                    lo, hi = recorded.bounds[0][k], recorded.bounds[1][k]
                    draw_trajectory_sample(viewer.user_scn, traj, k, None, lo, hi)
                viewer.sync()
                wait = (traj.t[k] - traj.t[0]) / speed - (time.perf_counter() - began)
                if wait > 0:
                    time.sleep(wait)
            if not loop:
                return


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bfr-qp view``."""
    parser.add_argument("scenario", help="scenario name or TOML file")
    parser.add_argument("--method", default="bfr-qp", help="method to replay (default: bfr-qp)")
    parser.add_argument("--solver", default="daqp", help="QP solver (default: daqp)")
    parser.add_argument("--duration", type=float, default=None, help="run length override, s")
    parser.add_argument("--speed", type=float, default=1.0, help="replay speed (default: 1)")
    parser.add_argument("--once", action="store_true", help="replay once instead of looping")
    parser.add_argument(
        "--snapshot",
        type=Path,
        default=None,
        metavar="PNG",
        help="render one frame offscreen to PNG instead of opening the viewer",
    )
    parser.add_argument("--time", type=float, default=None, help="snapshot time, s (default: mid)")


def run(args: argparse.Namespace) -> int:
    """Run ``bfr-qp view`` from parsed arguments (exit status 2 on bad input)."""
    import os

    from bfr_qp.exceptions import BfrError

    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if args.snapshot is None and sys.platform.startswith("linux") and not display:
        print(
            "error: bfr-qp view opens a window and needs a display (DISPLAY is unset); "
            "use --snapshot FILE.png with MUJOCO_GL=egl to render a frame offscreen",
            file=sys.stderr,
        )
        return 2
    if not args.speed > 0:
        print(f"error: --speed must be > 0, got {args.speed}", file=sys.stderr)
        return 2
    try:
        recorded = record_run(args.scenario, [args.method], args.solver, args.duration)[args.method]
    except BfrError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.snapshot is None:
        replay(recorded, args.speed, loop=not args.once)
        return 0
    save_snapshot(recorded, args.snapshot, args.time)
    print(f"snapshot: {args.snapshot}")
    return 0


def save_snapshot(
    recorded: RecordedRun, path: Path, t: float | None = None, size: tuple[int, int] = (480, 640)
) -> np.ndarray:
    """Render the frame nearest to time ``t`` (default: the middle) to a PNG; return it."""
    import imageio.v3 as iio

    traj = recorded.trajectory
    k = len(traj.t) // 2 if t is None else int(np.argmin(np.abs(traj.t - t)))
    model = recorded.robot.model
    image = _render_one(model, traj, k, size, recorded.bounds)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, image)
    return image


def _render_one(
    model: Any,
    traj: Trajectory,
    k: int,
    size: tuple[int, int],
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    _fit_offscreen(model, size)
    with mujoco.Renderer(model, *size) as renderer:
        camera = default_camera(traj, model)
        return render_frame(renderer, mujoco.MjData(model), traj, k, camera, None, bounds)


def _fit_offscreen(model: Any, size: tuple[int, int]) -> None:
    """Grow the model's offscreen buffer to ``size`` (height, width) if it is smaller."""
    model.vis.global_.offheight = max(model.vis.global_.offheight, size[0])
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size[1])
