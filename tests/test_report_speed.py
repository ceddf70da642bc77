"""What makes ``make report`` faster gives the same numbers: shared bounds, shared references,
clip bounds at the shown frames only, task order, and the ``--timings`` record.

Nothing here is timed: the speed is measured by ``tools/report_timings.py`` and
``tools/loop_overhead.py``; these tests pin that the shortcuts change no result.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from bfr_qp import metrics
from bfr_qp.coordinates import coordinate_bounds
from bfr_qp.exceptions import InvalidParameterError
from bfr_qp.harness import cli, runner
from bfr_qp.harness.animation import _frame_bounds, sample_indices
from bfr_qp.harness.methods import build_method
from bfr_qp.harness.scenarios import available_scenarios, load_scenario
from bfr_qp.harness.view import region_series
from bfr_qp.physics import PhysicsPlant
from bfr_qp.region import Region


def _knot_scenario():
    sc = load_scenario("iiwa14_weld_narrowing")  # bounds that narrow along the path
    robot, path, region = sc.build()
    assert region.is_time_varying
    return sc, robot, path, region


def test_coordinate_bounds_from_a_series_equal_those_sample_by_sample():
    cone = Region.from_axes(
        tracked=["x", "y"],
        bounded={"z": (-0.01, 0.01)},
        free=["rz"],
        rotation="swing_twist",
        tilt_cone=0.2,
    )
    _, _, path, knots = _knot_scenario()
    t = np.linspace(0.0, path.duration, 7)
    for region in (cone, knots):
        series = metrics.region_bounds_series(region, t, path)
        c_lo, c_hi = metrics.coordinate_bounds_series(region, t, path, series)
        for k, tk in enumerate(t):
            lo, hi = coordinate_bounds(region, region.bounds(tk, path.parameter(tk)[0]))
            np.testing.assert_array_equal(c_lo[k], lo)
            np.testing.assert_array_equal(c_hi[k], hi)


def test_a_series_of_the_wrong_shape_is_refused():
    _, _, path, region = _knot_scenario()
    t = np.array([0.0, 0.1, 0.2])
    lo, hi = metrics.region_bounds_series(region, t[:2], path)
    with pytest.raises(InvalidParameterError, match="shape"):
        metrics.coordinate_bounds_series(region, t, path, (lo, hi))


def _short_runs(physics: bool = False, duration: float = 0.2):
    sc, robot, path, region = _knot_scenario()
    methods = ("classic", "bfr-analytic", "bfr-qp")
    controllers = {m: build_method(m, robot, path, region, sc.gains, "daqp") for m in methods}
    dt = sc.physics_dt if physics else sc.dt
    runs = runner.simulate_interleaved(controllers, sc.start, dt, duration, physics=physics)
    return sc, robot, path, region, runs


def test_shared_bounds_give_the_metrics_computed_alone():
    _, robot, path, region, runs = _short_runs()
    shared = runner._SharedBounds(region, path)
    for traj, _ in runs.values():
        alone = metrics.compute_metrics(traj, robot.model, region=region, path=path)
        with_series = metrics.compute_metrics(
            traj, robot.model, region=region, path=path, bounds_series=shared.at(traj.t)
        )
        assert json.dumps(alone, sort_keys=True) == json.dumps(with_series, sort_keys=True)
    # a run stopped early samples a prefix: its bounds are a slice of the longest grid
    t = next(iter(runs.values()))[0].t
    lo, hi = shared.at(t[:5])
    np.testing.assert_array_equal(lo, metrics.region_bounds_series(region, t[:5], path)[0])
    assert not lo.flags.writeable  # shared by the runs: nobody may change them


def test_plants_sharing_references_record_what_each_records_alone():
    sc, robot, path, region = _knot_scenario()
    controller = build_method("classic", robot, path, region, sc.gains, "daqp")
    shared: dict = {}
    plants = [PhysicsPlant(robot, sc.start, controller=controller, references=shared)]
    plants.append(PhysicsPlant(robot, sc.start, controller=controller, references=shared))
    alone = PhysicsPlant(robot, sc.start, controller=controller)
    command = np.linspace(-0.2, 0.2, robot.nv)
    for plant in (*plants, alone):
        for _ in range(3):
            plant.advance(command, 4)
    records = [p.record() for p in (*plants, alone)]
    assert len(shared) == len(records[0].t)  # one entry per time, for both plants
    for rec in records[:2]:
        for key in ("t", "q", "qvel", "tau", "delta", "lo", "hi", "qdot_command"):
            np.testing.assert_array_equal(getattr(rec, key), getattr(records[2], key))


def test_clip_bounds_at_the_shown_frames_are_the_region_series_there():
    sc, _, _, region, runs = _short_runs()
    trajectories = [(m, traj) for m, (traj, _) in runs.items()]
    shown = sample_indices(len(trajectories[0][1].t), 4)
    bounds = _frame_bounds(sc, trajectories, shown)
    lo_all, hi_all = region_series(sc, trajectories[0][1])
    for m, _ in trajectories:
        np.testing.assert_array_equal(bounds[m][0][shown], lo_all[shown])
        np.testing.assert_array_equal(bounds[m][1][shown], hi_all[shown])


def test_tasks_are_ordered_longest_first_and_none_is_lost():
    names = available_scenarios()
    args = {n: (n, [], "daqp", None, None, False) for n in names}
    order = runner._longest_first(names, args, True)
    assert sorted(order) == sorted([(n, p) for n in names for p in (False, True)])

    def steps(task):
        sc = load_scenario(task[0])
        return sc.duration / (sc.physics_dt if task[1] else sc.dt)

    counts = [steps(task) for task in order]
    assert counts == sorted(counts, reverse=True)


def test_timings_record_the_phases_and_leave_the_report_alone(tmp_path: Path):
    out, timings = tmp_path / "report", tmp_path / "timings.json"
    argv = ["compare", "--scenarios", "planar3_polish", "--duration", "0.2", "--quiet"]
    argv += ["--no-video", "--physics", "--output", str(out), "--timings", str(timings)]
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        assert cli.main(argv) == 0
    record = json.loads(timings.read_text(encoding="utf-8"))
    kinematic = record["tasks"]["planar3_polish"]["phases"]
    physics = record["tasks"]["planar3_polish (physics)"]["phases"]
    for key in ("build", "simulate", "steps", "metrics", "plots"):
        assert kinematic[key] >= 0.0
    assert 0.0 < physics["steps"] + physics["plant"] <= physics["simulate"]
    assert {"check", "run", "clips", "report"} <= set(record["main"])
    assert "Worker tasks" in err.getvalue()
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    scenario = doc["scenarios"]["planar3_polish"]
    assert "timings" not in scenario and "physics_timings" not in scenario
    assert "timings" not in scenario["physics"]
