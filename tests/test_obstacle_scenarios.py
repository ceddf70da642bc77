"""Obstacle scenarios: the freedom in region A buys clearance, and A still holds.

On panda_spray_fixture and iiwa14_weld_clamp (comparisons/scenarios) every method uses
the same objective, joint limits plus clearance (docs/objectives.md). Classic, whose
null space cannot move the wrist while the tool is pinned, passes within a few
millimetres of the obstacle; the law and the QP move the tool within A and keep more
than three times that distance, while region A holds to the usual tolerances: 1e-3 of
a bound width for the law (tests/test_properties.py, ``LAW_TOL``), 1e-6 for the QP.
Measured (min clearance, mm): panda 3.1 / 10.5 / 28.1, iiwa 2.4 / 23.2 / 25.1
(classic / bfr-analytic / bfr-qp).
"""

from __future__ import annotations

import mink
import numpy as np
import pytest

from bfr_qp.clearance_metrics import clearance_metrics
from bfr_qp.harness.runner import run_scenario
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.objectives import GeomDistances, body_geoms
from bfr_qp.qp import QPController
from bfr_qp.simulation import simulate

LAW_TOL = 1e-3  # of a bound width (symmetric bounds: ratio 1 + 2 LAW_TOL)
QP_TOL = 1e-6


@pytest.mark.parametrize(
    ("name", "obstacle", "duration"),
    [("panda_spray_fixture", "fixture", 6.0), ("iiwa14_weld_clamp", "clamp", 4.0)],
)
def test_region_a_buys_clearance(name: str, obstacle: str, duration: float) -> None:
    """The closest approach is at t = 6.0 s (panda) and 2.5 s (iiwa: 4 s of its 8 s run)."""
    methods = ["classic", "bfr-analytic", "bfr-qp"]
    result = run_scenario(name, methods, duration=duration, plots=False)
    runs = result["methods"]
    clearance = {m: e["clearance"]["min_clearance"] for m, e in runs.items()}
    assert all(e["completed"] for e in runs.values())
    assert 0.0 < clearance["classic"] < 0.005  # within a few millimetres
    assert runs["classic"]["clearance"]["min_pair"][1] == obstacle
    assert clearance["bfr-analytic"] > 3.0 * clearance["classic"]
    assert clearance["bfr-qp"] > 5.0 * clearance["classic"]
    for m in ("bfr-analytic", "bfr-qp"):
        assert runs[m]["clearance"]["samples_in_collision"] == 0
        assert clearance[m] < 0.05  # the penalty acted: the pair came within d_i
    assert runs["bfr-analytic"]["bounds"]["worst_ratio"] <= 1.0 + 2 * LAW_TOL
    assert runs["bfr-qp"]["bounds"]["worst_ratio"] <= 1.0 + 2 * QP_TOL
    assert runs["bfr-qp"]["bounds"]["steps_outside"] == 0


def test_the_qp_holds_a_hard_minimum_distance() -> None:
    """mink.CollisionAvoidanceLimit composed like any other limit, objective joint limits only."""
    scenario = load_scenario("panda_spray_fixture")
    robot, path, region = scenario.build()
    bodies = scenario.secondary.robot_bodies
    limit = mink.CollisionAvoidanceLimit(
        robot.model,
        [(body_geoms(robot.model, bodies), ["fixture"])],
        minimum_distance_from_collisions=0.005,
        collision_detection_distance=0.05,
    )
    qp = QPController(robot, path, region, kp=10.0, kn=20.0, extra_limits=[limit])
    traj = simulate(qp, scenario.start, scenario.dt, scenario.duration)
    pairs = [(g, "fixture") for g in body_geoms(robot.model, bodies)]
    c = clearance_metrics(traj.t, traj.q, GeomDistances(robot.model, pairs))
    assert c["min_clearance"] >= 0.005 - 1e-4
    assert c["min_clearance"] < 0.006  # it was the limit that held it
    assert np.all(np.isfinite(traj.q))
