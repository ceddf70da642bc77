"""The step's first-order prediction and its error (bfr_qp.controller, docs/conventions.md, section 1).

``DeviationController.remember_step`` keeps a step; ``prediction_error`` forms the next
step's error ``delta - (delta_last + (J qdot + rate) dt)`` when ``q`` lands where the
step went (one kernel, ``prediction_error_into``), and ``_last`` the stored prediction
(``step_prediction_into``). Both kernels are tested against their numpy paths and the
numpy formula.
"""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp import AnalyticController
from bfr_qp.compiled import numpy_path
from bfr_qp.controller import close_to, prediction_error_into, step_prediction_into

DT = 0.004


def _layouts(rng: np.random.Generator) -> list[np.ndarray]:
    """A 6 x 7 Jacobian in C order, in Fortran order and as a strided view."""
    return [
        rng.normal(size=(6, 7)),
        np.asfortranarray(rng.normal(size=(6, 7))),
        rng.normal(size=(6, 14))[:, ::2],
    ]


@pytest.mark.parametrize("seed", range(4))
def test_step_prediction_kernel_is_its_numpy_path_and_the_formula(seed: int) -> None:
    """step_prediction_into: compiled = numpy path (1e-12), and the numpy path = the
    formula ``q + qdot dt``, ``delta + (J qdot + rate) dt`` bit for bit."""
    rng = np.random.default_rng(seed)
    for J in _layouts(rng):
        q, qdot = rng.normal(size=7), rng.normal(size=7)
        delta, rate = rng.normal(0.0, 0.01, 6), rng.normal(0.0, 0.1, 6)
        fast = (np.empty(7), np.empty(6))
        slow = (np.empty(7), np.empty(6))
        step_prediction_into(q, qdot, DT, delta, J, rate, *fast)
        numpy_path(step_prediction_into)(q, qdot, DT, delta, J, rate, *slow)
        for a, b in zip(fast, slow):
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)
        assert np.array_equal(slow[0], q + qdot * DT)
        assert np.array_equal(slow[1], delta + (J.dot(qdot) + rate) * DT)


@pytest.mark.parametrize("seed", range(4))
def test_prediction_error_kernel_is_its_numpy_path_and_the_formula(seed: int) -> None:
    """prediction_error_into: the verdict is close_to(q, q_last + qdot dt, tol), compiled
    = numpy path; when it holds the error is compiled = numpy path (1e-12) and the numpy
    path = ``delta - (delta_last + (J qdot + rate) dt)`` bit for bit; when it does not
    (a q off by more than tol, or NaN) ``out`` is left as it is."""
    rng = np.random.default_rng(10 + seed)
    tol = 1e-12
    for k, J in enumerate(_layouts(rng) * 3):
        q_last, qdot = rng.normal(size=7), rng.normal(size=7)
        delta_last, rate = rng.normal(0.0, 0.01, 6), rng.normal(0.0, 0.1, 6)
        delta = rng.normal(0.0, 0.01, 6)
        q = q_last + qdot * DT
        if k % 3 == 1:
            q[rng.integers(7)] += 3e-12
        elif k % 3 == 2:
            q[rng.integers(7)] = np.nan
        expected = close_to(q, q_last + qdot * DT, tol)
        assert expected is (k % 3 == 0)
        fast, slow = np.full(6, 7.0), np.full(6, 7.0)
        args = (q_last, qdot, DT, delta_last, J, rate, delta, tol)
        assert prediction_error_into(q, *args, fast) is expected
        assert numpy_path(prediction_error_into)(q, *args, slow) is expected
        if expected:
            np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-12)
            formula = delta - (delta_last + (J.dot(qdot) + rate) * DT)
            assert np.array_equal(slow, formula)
        else:
            assert np.all(fast == 7.0) and np.all(slow == 7.0)


def test_prediction_error_after_remember_step_is_the_stored_predictions(
    panda, standard_path, standard_region
) -> None:
    """After remember_step, prediction_error (one kernel call) = ``delta - predicted``
    of the stored prediction (``_last``, formed by step_prediction_into) bit for bit, and
    the kept step stays kept; ``None`` for a q or a t that does not follow."""
    law = AnalyticController(panda, standard_path, standard_region)
    rng = np.random.default_rng(3)
    q = np.array(panda.home, dtype=float)
    t = 0.2
    step = law.step(q, t, DT)
    dev = step.deviation
    ff = rng.normal(0.0, 0.01, 6)
    delta = dev.delta + rng.normal(0.0, 1e-4, 6)
    law.remember_step(q.copy(), t, dev, step.qdot, ff, DT)
    q_next = q + step.qdot * DT
    error = law.prediction_error(q_next, t + DT, delta)
    assert error is not None
    assert law._pending is not None  # the kept step stays as it was
    assert law.prediction_error(q_next + 1e-9, t + DT, delta) is None
    assert law.prediction_error(q_next, t + 2 * DT, delta) is None
    kept = law._last  # formed now: (q + qdot dt, t + dt, predicted)
    assert kept is not None and law._pending is None
    assert np.array_equal(kept[0], q_next) and kept[1] == t + DT
    assert np.array_equal(kept[2], dev.delta + (dev.jacobian.dot(step.qdot) + ff) * DT)
    assert np.array_equal(error, delta - kept[2])
    again = law.prediction_error(q_next, t + DT, delta)  # from the stored prediction
    assert again is not None and np.array_equal(again, error)
