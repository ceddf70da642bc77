"""The step feedforward's kernel (bfr_qp.feedforward): compiled == numpy path == formula."""

from __future__ import annotations

import numpy as np

from bfr_qp import so3
from bfr_qp.compiled import numpy_path
from bfr_qp.feedforward import position_step_rate, position_step_rate_into


def test_position_step_rate_compiled_equal_numpy_path_and_formula() -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        R_d = so3.exp(rng.normal(size=3))
        p, p_next, delta = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)
        dt = float(rng.uniform(1e-4, 1e-2))
        fast = position_step_rate(R_d, p, p_next, delta, dt)
        slow = numpy_path(position_step_rate)(R_d, p, p_next, delta, dt)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-15)
        expected = np.concatenate(((R_d.T @ (p - p_next) - delta[:3]) / dt, np.zeros(3)))
        np.testing.assert_allclose(fast, expected, rtol=1e-9, atol=1e-9)
        # The fill form the feedforward calls: the same numbers into the caller's array.
        filled, slow_filled = np.full(6, np.nan), np.full(6, np.nan)
        position_step_rate_into(R_d, p, p_next, delta, dt, filled)
        numpy_path(position_step_rate_into)(R_d, p, p_next, delta, dt, slow_filled)
        np.testing.assert_array_equal(filled, fast)
        np.testing.assert_allclose(slow_filled, filled, rtol=1e-12, atol=1e-15)
