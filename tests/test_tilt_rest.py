"""A tilt cone's start at zero swing is well-posed (docs/theory.md, section 8).

At zero swing the tilt ``hypot(rx, ry)`` has no gradient and its row's direction is an
arbitrary choice; below ``TILT_REST_FRACTION`` of the cone the law leaves the row out of
its Jacobian, so the law's command is continuous in the start configuration. (The QP keeps the row: it
carries the viability cap, which acts before the cone; at exactly zero swing its solver
can take another path, see docs/theory.md, section 8.)
"""

from __future__ import annotations

import numpy as np

from bfr_qp.coordinates import TILT_REST_FRACTION, coordinate_names, coordinate_values
from bfr_qp.harness.methods import get_method
from bfr_qp.harness.scenarios import load_scenario

STEPS = 5


def _commands(method: str, offset: float) -> np.ndarray:
    scenario = load_scenario("panda_rim_spin")
    robot, path, region = scenario.build()
    controller = get_method(method).factory(robot, path, region, scenario.gains, "proxqp")
    names, cone = coordinate_names(region), region.tilt_cone
    assert cone is not None
    q = scenario.start.copy()
    q[0] += offset
    out = []
    for k in range(STEPS):
        step = controller.step(q, k * scenario.dt, scenario.dt)
        tilt = coordinate_values(region, step.deviation.delta)[names.index("tilt")]
        assert tilt < TILT_REST_FRACTION * cone  # the row rests
        out.append(step.qdot)
        q = q + step.qdot * scenario.dt
    return np.array(out)


def test_zero_swing_start_gives_law_commands_continuous_in_q0() -> None:
    method = "bfr-analytic"
    exact = _commands(method, 0.0)
    assert np.abs(exact).max() > 1e-3  # the run moves
    for offset in (1e-15, 1e-12, -1e-12):
        moved = _commands(method, offset)
        assert np.abs(moved - exact).max() < 1e-6, f"offset {offset}"
