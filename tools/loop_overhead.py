"""Per-step cost of the comparison's loop around the controllers, and of the physics plant.

For one scenario and method: the controller's own step (median), the physics plant's
``advance`` alone (the recorded commands replayed), and the loop of
:func:`bfr_qp.harness.runner.simulate_interleaved` around a controller that replays
recorded steps (so that what is left is the loop: recording, Euler step or plant,
progress), kinematic and with physics. Medians of ``--repeats`` runs, microseconds per
controller step.

Usage::

    python tools/loop_overhead.py [--scenario panda_spray] [--method classic] [--steps 1000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Any

import numpy as np

from bfr_qp.harness.methods import build_method
from bfr_qp.harness.runner import simulate_interleaved
from bfr_qp.harness.scenarios import load_scenario
from bfr_qp.physics import PhysicsPlant, substeps


class _Replay:
    """A controller that returns recorded steps (its own cost is a list lookup)."""

    def __init__(self, controller: Any, steps: list[Any], dt: float):
        self.robot, self.path, self.region = controller.robot, controller.path, controller.region
        self.steps, self.dt = steps, dt

    def step(self, q: np.ndarray, t: float, dt: float) -> Any:
        return self.steps[min(int(round(t / self.dt)), len(self.steps) - 1)]


def _record(controller: Any, q0: np.ndarray, dt: float, n: int) -> tuple[list[Any], list[float]]:
    """``n + 1`` steps of a kinematic run, and each step's time."""
    q, steps, times = q0.copy(), [], []
    for k in range(n + 1):
        start = time.process_time()
        result = controller.step(q, k * dt, dt)
        times.append(time.process_time() - start)
        steps.append(result)
        q = q + result.qdot * dt
    return steps, times


def main(argv: list[str] | None = None) -> int:
    """Print the per-step costs (us): controller, plant alone, loop kinematic and physics."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="panda_spray")
    parser.add_argument("--method", default="classic")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    sc = load_scenario(args.scenario)
    robot, path, region = sc.build()
    dt = sc.physics_dt
    controller = build_method(args.method, robot, path, region, sc.gains, "daqp")
    n = min(args.steps, int(sc.duration / dt) - 1)
    steps, times = _record(controller, sc.start, dt, n)
    n_sub = substeps(dt)
    rows = {"controller step": float(np.median(times)) * 1e6}
    plant_runs, kin_runs, phys_runs = [], [], []
    for _ in range(args.repeats):
        plant = PhysicsPlant(robot, sc.start, controller=controller if n_sub > 1 else None)
        start = time.process_time()
        for s in steps[:-1]:
            plant.advance(s.qdot, n_sub)
        plant_runs.append((time.process_time() - start) / n)
        replay = {"replay": _Replay(controller, steps, dt)}
        for physics, out in ((False, kin_runs), (True, phys_runs)):
            start = time.process_time()
            simulate_interleaved(replay, sc.start, dt, n * dt, physics=physics)
            out.append((time.process_time() - start) / (n + 1))
    rows[f"plant advance alone ({n_sub} physics step(s))"] = statistics.median(plant_runs) * 1e6
    rows["loop, kinematic (replayed steps)"] = statistics.median(kin_runs) * 1e6
    rows["loop, physics (replayed steps, plant included)"] = statistics.median(phys_runs) * 1e6
    print(f"{args.scenario}, {args.method}, dt = {dt:g} s, {n} steps (medians, us per step):")
    for name, value in rows.items():
        print(f"  {name:48s} {value:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
