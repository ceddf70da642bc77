"""The paper's law against the classic law on a Panda drawing a circle.

The tool follows a 10 cm circle through its home position while the nominal
orientation spins by pi about the tool axis. Joint 7 of the Panda turns the tool, so
following the spin exactly drives it towards its upper limit (home 0.785 rad, limit
2.8973 rad). Region A bounds the height z and the three rotation axes; x and y are
tracked. The bounded-functional-redundancy law (eqs. 5, 8-12) may use that freedom
for the joint-limit gradient; the classic law (eqs. 5-6) tracks everything.

Run:  python examples/analytic_law_panda.py
"""

from __future__ import annotations

import time

import numpy as np

from bfr_qp import (
    AXIS_NAMES,
    AnalyticController,
    Circle,
    JointLimitPotential,
    LinearTiming,
    NominalPath,
    Region,
    RotationAboutAxis,
    classic_controller,
    load_robot,
    simulate,
)

DT = 1e-3  # s; Kp dt = 0.01 <= 1
DURATION = 10.0  # s


def main() -> None:
    robot = load_robot("panda")
    R0, p0 = robot.frame_pose(robot.home)
    path = NominalPath(
        Circle(p0 + np.array([0.0, -0.1, 0.0]), 0.1, start_direction=[0.0, 1.0, 0.0]),
        RotationAboutAxis(R0, [0.0, 0.0, 1.0], np.pi),
        LinearTiming(DURATION),
    )
    region = Region.from_axes(
        tracked=["x", "y"],
        bounded={"z": (-0.01, 0.01), "rx": (-0.2, 0.2), "ry": (-0.2, 0.2), "rz": (-0.5, 0.5)},
    )
    print(region)
    bounds = region.bounds()
    X = region.bounded
    potential = JointLimitPotential(robot.model)

    methods = {
        "bfr law": AnalyticController(robot, path, region, kp=10.0, kn=5.0),
        "classic": classic_controller(robot, path, region, kp=10.0, kn=5.0),
    }
    for name, controller in methods.items():
        start = time.perf_counter()
        traj = simulate(controller, robot.home, DT, keep_info=False)
        elapsed = time.perf_counter() - start
        # Bound use against region A's bounds (the classic law tracks these axes).
        d = traj.delta[:, X]
        ratio = np.where(d >= 0.0, d / bounds.hi[X], d / bounds.lo[X]).max(axis=0)
        margins = np.array([potential.margins(q) for q in traj.q])
        worst_joint = int(np.unravel_index(np.argmin(margins), margins.shape)[1])
        print(f"\n{name}: {len(traj.t) - 1} steps in {elapsed:.2f} s")
        print("  worst bound ratio (1.0 = on the bound):")
        for axis, r in zip(X, ratio):
            print(f"    {AXIS_NAMES[axis]:>2}: {r:.6f}")
        tracked = np.abs(traj.delta[:, region.tracked]).max()
        print(f"  max |delta| on tracked axes: {tracked:.2e}")
        print(
            f"  min joint margin: {margins.min():+.4f} (joint {worst_joint + 1}; "
            "0.5 = mid-range, < 0 = beyond a limit)"
        )


if __name__ == "__main__":
    main()
