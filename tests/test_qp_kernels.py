"""The QP's kernels (bfr_qp.compiled): the compiled path equals the numpy path.

Each kernel is run as its numpy function (:func:`bfr_qp.compiled.numpy_path`) and as
what the library calls (numba's compilation when numba is installed) on seeded random
inputs, and compared with an independent numpy formula of what it computes. Numba may
reorder sums (dot products): the paths agree to ``RTOL`` relative, the verdicts
(booleans) exactly on inputs away from a tie.
"""

from __future__ import annotations

import numpy as np
import pytest

from bfr_qp.compiled import numpy_path
from bfr_qp.qp.assembly import UNBOUNDED, box_intersection, joint_box
from bfr_qp.qp.backends import DaqpBuffers, daqp_rows
from bfr_qp.qp.controller import accepted_step, checked_step
from bfr_qp.qp.fallback import rows_satisfied, stacked_satisfied, velocity_rows, velocity_units
from bfr_qp.qp.memory import (
    aimed_curvature,
    clear_of_bounds,
    coordinates_within,
    landing_margins,
    landing_within_into,
    lands_within,
    observed_curvature,
)
from bfr_qp.qp.region_limit import _capped_rows, _recovered, region_constraint, region_rows
from bfr_qp.qp.tracking_task import corrected_rate, corrected_tracked_rows, tracked_rows

RTOL = 1e-12
SEEDS = range(40)


def _both(kernel, *args):
    """``(numpy path's result, library's result)`` of ``kernel`` on ``args``."""
    return numpy_path(kernel)(*args), kernel(*args)


def _close(a, b) -> None:
    for x, y in zip(
        np.atleast_1d(a) if not isinstance(a, tuple) else a,
        np.atleast_1d(b) if not isinstance(b, tuple) else b,
        strict=True,
    ):
        np.testing.assert_allclose(x, y, rtol=RTOL, atol=1e-300)


@pytest.mark.parametrize("seed", SEEDS)
def test_region_rows(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, nv, dt, gain = 4, 7, 1e-3, rng.uniform(0.1, 1.0)
    value, ff = rng.normal(size=m), rng.normal(size=m)
    lo, hi = -rng.uniform(0.1, 1.0, m), rng.uniform(0.1, 1.0, m)
    J = rng.normal(size=(m, nv))
    k = np.array([0, 2, 3, 0, 1], dtype=np.int64)
    sign = np.array([1.0, 1.0, 1.0, -1.0, -1.0])
    filled = []
    for fill in (numpy_path(region_rows), region_rows):
        G, rows = np.empty((k.size, nv)), np.empty((4, k.size))
        filled.append((G, rows, fill(value, ff, lo, hi, J, k, sign, gain, dt, G, rows)))
    for a, b in zip(*filled, strict=True):
        np.testing.assert_array_equal(a, b)  # elementwise: the same IEEE operations
    G, rows, d_min = filled[0]
    bound = np.where(sign > 0, hi[k], lo[k])
    d = sign * (bound - value[k])
    np.testing.assert_array_equal(G, J[k] * sign[:, None])
    np.testing.assert_allclose(rows[0], d, rtol=RTOL)
    np.testing.assert_allclose(rows[3], gain * d - sign * ff[k] * dt, rtol=RTOL, atol=1e-15)
    assert d_min == d.min()


@pytest.mark.parametrize("seed", SEEDS)
def test_rows_satisfied(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, e = 7, 4, 2
    x = rng.normal(scale=0.7, size=n)
    G, A = rng.normal(size=(m, n)), rng.normal(size=(e, n))
    h, b = rng.normal(size=m), A @ x + rng.normal(scale=1e-3, size=e)
    lb, ub = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    h[rng.uniform(size=m) < 0.2] = np.inf
    for tol in (1e-6, 1e-2, 1.0):
        for args in ((G, h, A, b), (None, None, A, b), (G, h, None, None), (None,) * 4):
            py, nb = _both(rows_satisfied, x, lb, ub, *args, tol)
            ref = bool(
                np.all(x - ub <= tol * (1 + abs(ub))) and np.all(lb - x <= tol * (1 + abs(lb)))
            )
            if args[0] is not None:
                ref = ref and bool(np.all(G @ x - h <= tol * (1 + abs(h))))
            if args[2] is not None:
                ref = ref and bool(np.all(abs(A @ x - b) <= tol * (1 + abs(b))))
            assert py == nb == ref
    x_nan = x.copy()
    x_nan[3] = np.nan
    assert not any(_both(rows_satisfied, x_nan, lb, ub, G, h, A, b, 1.0))


@pytest.mark.parametrize("seed", SEEDS)
def test_accepted_step(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nv, dt = 7, 2e-3
    v = rng.normal(size=nv)
    lb, ub = -rng.uniform(0.0, 2e-3, nv), rng.uniform(0.0, 2e-3, nv)
    q, delta, J, ff = (
        rng.normal(size=nv),
        rng.normal(size=6),
        rng.normal(size=(6, nv)),
        rng.normal(size=6),
    )
    py, nb = np.full(4 * nv + 7, np.nan), np.full(4 * nv + 7, np.nan)
    assert numpy_path(accepted_step)(v, lb, ub, dt, q, delta, J, ff, py) is None
    accepted_step(v, lb, ub, dt, q, delta, J, ff, nb)
    np.testing.assert_allclose(py, nb, rtol=RTOL)
    vc = np.minimum(np.maximum(v, lb / dt), ub / dt)
    dq = vc * dt
    np.testing.assert_array_equal(py[:nv], vc)
    np.testing.assert_array_equal(py[nv : 2 * nv], dq)
    np.testing.assert_array_equal(py[2 * nv : 3 * nv], q + dq)
    np.testing.assert_array_equal(py[3 * nv : 4 * nv], vc)  # the copy the limit keeps
    np.testing.assert_allclose(py[4 * nv : -1], delta + J @ dq + ff * dt, rtol=RTOL)
    np.testing.assert_allclose(py[-1], dq @ dq, rtol=RTOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_joint_box(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nv = 7
    qpos = rng.normal(size=nv)
    idx = np.sort(rng.choice(nv, size=rng.integers(1, nv + 1), replace=False)).astype(np.int64)
    lower, upper = (
        qpos[idx] - rng.uniform(-0.1, 1.0, idx.size),
        qpos[idx] + rng.uniform(-0.1, 1.0, idx.size),
    )
    vel = rng.uniform(0.01, 0.2, nv)
    table = limit_table(nv, idx, lower, upper, -vel, vel)
    py, nb = np.empty((4, nv)), np.empty((4, nv))
    numpy_path(joint_box)(qpos, table, 0.95, py)
    joint_box(qpos, table, 0.95, nb)
    np.testing.assert_array_equal(py, nb)
    pos_lb, pos_ub = np.full(nv, -UNBOUNDED), np.full(nv, UNBOUNDED)
    pos_lb[idx], pos_ub[idx] = 0.95 * (lower - qpos[idx]), 0.95 * (upper - qpos[idx])
    np.testing.assert_array_equal(py[2], pos_lb)
    np.testing.assert_array_equal(py[3], pos_ub)
    np.testing.assert_array_equal(py[0], np.minimum(np.maximum(pos_lb, -vel), vel))
    np.testing.assert_array_equal(py[1], np.maximum(np.minimum(pos_ub, vel), -vel))
    box = py
    py, nb = _both(box_intersection, pos_lb, pos_ub, -vel, vel)
    np.testing.assert_array_equal(py, nb)
    np.testing.assert_array_equal(py, box[:2])


def limit_table(nv, idx, lower, upper, vel_lb, vel_ub, acc_lower=None, acc_upper=None, a=None):
    """:meth:`~bfr_qp.qp.assembly.JointBox.limit_table` as its docstring describes it."""
    table = np.empty((5 if a is None else 8, nv))
    table[0], table[1], table[2] = -np.inf, np.inf, 0.0
    table[0, idx], table[1, idx], table[2, idx] = lower, upper, 1.0
    table[3], table[4] = vel_lb, vel_ub
    if a is not None:
        table[5], table[6], table[7] = acc_lower, acc_upper, a
    return table


def test_limit_table_of_a_joint_box() -> None:
    """A Panda's JointBox table: its limits, velocity box and acceleration limit, as documented."""
    import mink

    from bfr_qp import load_robot
    from bfr_qp.qp import AccelerationLimit
    from bfr_qp.qp.assembly import JointBox

    model = load_robot("panda").model
    acc = AccelerationLimit(model, np.full(model.nv, 10.0))
    vel = np.linspace(0.01, 0.07, model.nv)
    idx = np.arange(model.nv)
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    for a in (None, acc):
        box = JointBox(mink.ConfigurationLimit(model, gain=0.95), None, a)
        got = box.limit_table(-vel, vel)
        more = () if a is None else (lo, hi, acc.acceleration)
        np.testing.assert_array_equal(got, limit_table(model.nv, idx, lo, hi, -vel, vel, *more))


def _bounds(rng, m):
    lo, hi = -rng.uniform(0.1, 1.0, m), rng.uniform(0.1, 1.0, m)
    lo[rng.uniform(size=m) < 0.2] = -np.inf
    return lo, hi


def _within_reference(value, lo, hi, margin, tolerance):
    width = hi - lo
    tol = tolerance * np.where(np.isfinite(width), width, 1.0)
    tol = -tol if margin is None else np.maximum(margin, tol)
    return bool(np.all((value <= hi - tol) & (value >= lo + tol)))


@pytest.mark.parametrize("seed", SEEDS)
def test_landing_kernels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, nv, tol = 3, 7, 1e-9
    axes = np.array([2, 3, 4], dtype=np.int64)
    lo, hi = _bounds(rng, m)
    dq = rng.normal(scale=1e-3, size=nv)
    kappa, miss = rng.uniform(0, 10, m), rng.uniform(0, 1e-4, m)
    margin_py, margin_nb = _both(landing_margins, dq, kappa, miss)
    np.testing.assert_allclose(margin_py, margin_nb, rtol=RTOL)
    np.testing.assert_allclose(margin_py, 2.0 * (kappa * (dq @ dq) + miss), rtol=RTOL)
    for scale in (0.3, 0.9, 1.2):
        delta = rng.normal(size=6)
        delta[axes] = scale * np.where(rng.uniform(size=m) < 0.5, hi, np.maximum(lo, -1.0))
        value = delta[axes]
        for margin in (None, margin_py):
            ref = _within_reference(value, lo, hi, margin, tol)
            assert _both(coordinates_within, value, lo, hi, margin, tol) == (ref, ref)
        q = rng.normal(size=nv)
        q_next = q + dq
        margin = 2.0 * (kappa * ((q_next - q) @ (q_next - q)) + miss)
        ref = _within_reference(value, lo, hi, margin, tol)
        args = (q, q_next, kappa, miss, delta, None, axes, False, lo, hi, tol)
        assert _both(clear_of_bounds, *args) == (ref, ref)
        # the rows held the prediction plus the correction fed into them
        correction = rng.normal(scale=1e-3, size=6)
        ref = _within_reference((delta + correction)[axes], lo, hi, margin, tol)
        args = (q, q_next, kappa, miss, delta, correction, axes, False, lo, hi, tol)
        assert _both(clear_of_bounds, *args) == (ref, ref)
        ref = _within_reference(value, lo, hi, None, tol)
        assert _both(lands_within, delta, axes, False, lo, hi, tol) == (ref, ref)


@pytest.mark.parametrize("seed", SEEDS)
def test_landing_within_into(seed: int) -> None:
    """The landing check's one call: compiled = numpy path (1e-12), = the deviation kernel
    then lands_within bit for bit, the same verdict (boxes and a tilt cone)."""
    from scipy.spatial.transform import Rotation

    from bfr_qp.deviation import rotation_vector_pose_deviation_into

    rng = np.random.default_rng(seed)
    R_d = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    R = R_d @ Rotation.from_rotvec(rng.normal(scale=0.2, size=3)).as_matrix()
    p_d, p = rng.normal(size=3), rng.normal(size=3)
    separate = np.empty(6)
    rotation_vector_pose_deviation_into(R, p, R_d, p_d, separate)
    for axes, tilt in (
        (np.array([0, 1, 3, 4], dtype=np.int64), False),
        (np.array([0, 1, 3], dtype=np.int64), True),
    ):
        lo, hi = _bounds(rng, axes.size)
        expected = lands_within(separate, axes, tilt, lo, hi, 1e-9)
        found = []
        for kernel in (numpy_path(landing_within_into), landing_within_into):
            out = np.empty(6)
            found.append((kernel(R, p, R_d, p_d, out, axes, tilt, lo, hi, 1e-9), out))
        (slow, slow_out), (fast, fast_out) = found
        assert slow is fast is expected
        np.testing.assert_allclose(fast_out, slow_out, rtol=RTOL, atol=1e-15)
        assert np.array_equal(fast_out, separate)


@pytest.mark.parametrize("seed", SEEDS)
def test_observed_curvature(seed: int) -> None:
    rng = np.random.default_rng(seed)
    error = rng.normal(scale=1e-6, size=6)
    for axes, tilt in (
        (np.array([2, 3, 4], dtype=np.int64), False),
        (np.array([2, 3], dtype=np.int64), True),
    ):
        for kappa in (None, rng.uniform(0, 10, axes.size)):
            py, nb = np.full((2, axes.size), np.nan), np.full((2, axes.size), np.nan)
            assert numpy_path(observed_curvature)(error, axes, tilt, 1e-7, kappa, 0.9, py) is None
            observed_curvature(error, axes, tilt, 1e-7, kappa, 0.9, nb)
            (miss_py, k_py), (miss_nb, k_nb) = py, nb
            np.testing.assert_array_equal(miss_py, miss_nb)
            np.testing.assert_allclose(k_py, k_nb, rtol=RTOL)
            e = np.abs(error)
            ref = e[axes].copy()
            if tilt:
                ref[1] = np.hypot(e[3], e[4])
            np.testing.assert_array_equal(miss_py, ref)
            ref_k = ref / 1e-7 if kappa is None else np.maximum(ref / 1e-7, 0.9 * kappa)
            np.testing.assert_array_equal(k_py, ref_k)


def _box_and_tilt(x: np.ndarray, axes: np.ndarray, tilt: bool) -> np.ndarray:
    """The coordinates of ``|x|``: the box axes, and with a tilt cone ``hypot(x_3, x_4)``."""
    ref = np.abs(x)[axes].copy()
    if tilt:
        ref[1] = np.hypot(x[3], x[4])
    return ref


@pytest.mark.parametrize("seed", SEEDS)
def test_aimed_curvature(seed: int) -> None:
    rng = np.random.default_rng(seed)
    error = rng.normal(scale=1e-6, size=6)
    before = rng.normal(scale=1e-6, size=(2, 6))  # the errors of the two steps before
    # The aims of orders 0, 1, 2 (docs/theory.md, "Aiming the correction").
    aims = (error, 2 * error - before[0], 3 * error - 3 * before[0] + before[1])
    for axes, tilt in (
        (np.array([2, 3, 4], dtype=np.int64), False),
        (np.array([2, 3], dtype=np.int64), True),
    ):
        for kappa, (rows, count) in zip(
            (None, rng.uniform(0, 10, axes.size), None, rng.uniform(0, 10, axes.size)),
            ((1, 0), (1, 1), (2, 1), (2, 2)),
            strict=True,
        ):
            results = []
            for kernel in (numpy_path(aimed_curvature), aimed_curvature):
                out, aim, history = (
                    np.full((2, axes.size), np.nan),
                    np.full(6, np.nan),
                    before[:rows].copy(),
                )
                assert kernel(error, history, count, axes, tilt, 1e-7, kappa, 0.9, out, aim) is None
                results.append((out, aim, history))
            (py, aim_py, history_py), (nb, aim_nb, history_nb) = results
            (miss_py, k_py), (miss_nb, k_nb) = py, nb
            np.testing.assert_allclose(miss_nb, miss_py, rtol=RTOL, atol=1e-300)
            np.testing.assert_allclose(k_py, k_nb, rtol=RTOL)
            np.testing.assert_allclose(aim_nb, aim_py, rtol=RTOL, atol=1e-300)
            # The aim of the order the history allows; the history shifted, error in front.
            np.testing.assert_allclose(aim_py, aims[count], rtol=1e-12, atol=1e-21)
            if count == 0:
                assert np.array_equal(aim_py, error)
            shifted = np.vstack((error, before[: rows - 1]))[:rows]
            assert np.array_equal(history_py, shifted) and np.array_equal(history_nb, shifted)
            np.testing.assert_allclose(
                miss_py, _box_and_tilt(aim_py, axes, tilt), rtol=1e-15, atol=0
            )
            ref = _box_and_tilt(error, axes, tilt)
            ref_k = ref / 1e-7 if kappa is None else np.maximum(ref / 1e-7, 0.9 * kappa)
            np.testing.assert_allclose(k_py, ref_k, rtol=1e-15)
            if count == 0:  # the last error itself: observed_curvature's numbers, to the bit
                plain = np.full((2, axes.size), np.nan)
                observed_curvature(error, axes, tilt, 1e-7, kappa, 0.9, plain)
                np.testing.assert_array_equal(nb, plain)


@pytest.mark.parametrize("seed", SEEDS)
def test_velocity_units_and_daqp_rows(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, e, inv = 7, 4, 2, 1.0 / 4e-3
    c, lb, ub = rng.normal(size=n), -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    G, h, A, b = (
        rng.normal(size=(m, n)),
        rng.normal(size=m),
        rng.normal(size=(e, n)),
        rng.normal(size=e),
    )
    for hh, bb in ((h, b), (None, b), (h, None), (None, None)):
        py, nb = _both(velocity_units, inv, c, lb, ub, hh, bb)
        ref = [c, lb, ub] + [a for a in (hh, bb) if a is not None]
        np.testing.assert_array_equal(py, nb)
        np.testing.assert_array_equal(py, np.concatenate(ref) * inv)
    for GG, hh, AA, bb in ((G, h, A, b), (None, None, A, b), (G, h, None, None)):
        mi, me = (0 if hh is None else m), (0 if bb is None else e)
        bufs = []
        for fill in (numpy_path(daqp_rows), daqp_rows):
            rows, bup, blo = (
                np.zeros((mi + me, n)),
                np.zeros(n + mi + me),
                np.full(n + mi + me, -1e30),
            )
            for scale in (1.0, inv):
                fill(rows, bup, blo, lb, ub, GG, hh, AA, bb, scale)
                bufs.append((rows.copy(), bup.copy(), blo.copy()))
        for x, y in zip(bufs[:2], bufs[2:], strict=True):
            for a, b_ in zip(x, y, strict=True):
                np.testing.assert_array_equal(a, b_)  # elementwise: the same IEEE operations
        parts = [a for a in (GG, AA) if a is not None]
        for (rows, bup, blo), scale in zip(bufs[:2], (1.0, inv), strict=True):
            np.testing.assert_array_equal(rows, np.vstack(parts))
            np.testing.assert_array_equal(
                bup, np.concatenate([ub] + [a for a in (hh, bb) if a is not None]) * scale
            )
            np.testing.assert_array_equal(blo[:n], lb * scale)
            assert np.all(blo[n:] == -1e30)


@pytest.mark.parametrize("seed", SEEDS)
def test_tracked_rows(seed: int) -> None:
    rng = np.random.default_rng(seed)
    delta, rate = rng.normal(size=6), rng.normal(size=6)
    axes = np.array([0, 1, 5], dtype=np.int64)
    kp = rng.uniform(1, 20, 3)
    ratio, kp_ref, gain = kp / kp.max(), float(kp.max()), 0.01
    for scale in (1.0, -gain):
        py, nb = np.empty(3), np.empty(3)
        numpy_path(tracked_rows)(delta, rate, axes, ratio, kp_ref, scale, py)
        tracked_rows(delta, rate, axes, ratio, kp_ref, scale, nb)
        np.testing.assert_array_equal(py, nb)
        np.testing.assert_array_equal(py, scale * (ratio * delta[axes] + rate[axes] / kp_ref))


@pytest.mark.parametrize("seed", SEEDS)
def test_corrected_rate_and_tracked_rows(seed: int) -> None:
    """``ff + e / dt`` entry by entry, and the tracked rows at it, in one call: numpy's numbers."""
    rng = np.random.default_rng(seed)
    delta, ff, error = rng.normal(size=6), rng.normal(size=6), rng.normal(scale=1e-6, size=6)
    axes = np.array([0, 1, 5], dtype=np.int64)
    kp = rng.uniform(1, 20, 3)
    ratio, kp_ref, dt = kp / kp.max(), float(kp.max()), 1e-3
    rates, rows = [], []
    for rate_fill, rows_fill in (
        (numpy_path(corrected_rate), numpy_path(corrected_tracked_rows)),
        (corrected_rate, corrected_tracked_rows),
    ):
        rate = np.full(6, np.nan)
        rate_fill(ff, error, dt, rate)
        rates.append(rate)
        both, out = np.full(6, np.nan), np.full(3, np.nan)
        rows_fill(delta, ff, error, dt, axes, ratio, kp_ref, -kp_ref * dt, both, out)
        rows.append((both, out))
    for rate, (both, out) in zip(rates, rows, strict=True):
        np.testing.assert_array_equal(rate, ff + error / dt)  # elementwise: exact
        np.testing.assert_array_equal(both, rate)
        ref = np.empty(3)
        tracked_rows(delta, rate, axes, ratio, kp_ref, -kp_ref * dt, ref)
        np.testing.assert_array_equal(out, ref)


@pytest.mark.parametrize("seed", SEEDS)
def test_velocity_rows_and_stacked_satisfied(seed: int) -> None:
    """DAQP's rows filled in velocity units and checked there: the QPProblem path's numbers."""
    rng = np.random.default_rng(seed)
    n, m, e, inv = 7, 4, 2, 1.0 / 4e-3
    c, lb, ub = rng.normal(size=n), -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    G, h = rng.normal(size=(m, n)), rng.normal(size=m)
    A, b = rng.normal(size=(e, n)), rng.normal(size=e)
    for GG, hh, AA, bb in ((G, h, A, b), (None, None, A, b), (G, h, None, None), (None,) * 4):
        mi, me = (0 if hh is None else m), (0 if bb is None else e)
        filled = []
        for fill in (numpy_path(velocity_rows), velocity_rows):
            buf = DaqpBuffers(n, mi, me, n)
            buf.sense[:] = 1  # DAQP's marks of an earlier solve: overwritten
            assert fill(buf.rows, buf.vectors, buf.sense, inv, c, lb, ub, GG, hh, AA, bb) is None
            filled.append((buf.rows, buf.vectors, buf.sense))
        for x, y in zip(*filled, strict=True):
            np.testing.assert_array_equal(x, y)
        rows, vectors, sense = filled[0]
        c_v, bup, blo = vectors[:n], vectors[n : 2 * n + mi + me], vectors[2 * n + mi + me :]
        units = velocity_units(inv, c, lb, ub, hh, bb)
        np.testing.assert_array_equal(c_v, c * inv)
        np.testing.assert_array_equal(bup, units[2 * n :])  # [ub; h; b] / dt
        np.testing.assert_array_equal(blo[:n], lb * inv)
        assert np.all(blo[n:] == -1e30)
        np.testing.assert_array_equal(sense, [0] * (n + mi) + [5] * me)
        np.testing.assert_array_equal(
            rows, np.vstack([np.zeros((0, n))] + [a for a in (GG, AA) if a is not None])
        )
        h_v = None if hh is None else units[3 * n : 3 * n + mi]
        b_v = None if bb is None else units[3 * n + mi :]
        for scale in (0.0, 0.5, 3.0, 50.0):
            x = rng.normal(size=n) * scale
            expected = rows_satisfied(x, lb * inv, ub * inv, GG, h_v, AA, b_v, 1e-6)
            py, nb = _both(stacked_satisfied, x, rows, vectors, mi, 1e-6)
            assert py == nb == expected
            # independent formula: every row's miss within tol (1 + |rhs|)
            tol = 1e-6
            ok = np.all(x - ub * inv <= tol * (1 + np.abs(ub * inv)))
            ok &= np.all(lb * inv - x <= tol * (1 + np.abs(lb * inv)))
            if hh is not None:
                ok &= np.all(GG @ x - h_v <= tol * (1 + np.abs(h_v)))
            if bb is not None:
                ok &= np.all(np.abs(AA @ x - b_v) <= tol * (1 + np.abs(b_v)))
            assert bool(ok) == expected


@pytest.mark.parametrize("seed", SEEDS)
def test_checked_step(seed: int) -> None:
    """The direct stage's check and projection in one call: stacked_satisfied, then accepted_step."""
    rng = np.random.default_rng(seed)
    n, m, e, dt = 7, 4, 2, 4e-3
    c, lb, ub = rng.normal(size=n), -rng.uniform(0, 1e-3, n), rng.uniform(0, 1e-3, n)
    x0 = rng.uniform(lb, ub) / dt  # a velocity inside the box, on the equalities, below G
    G, A = rng.normal(size=(m, n)), rng.normal(size=(e, n))
    h, b = (G @ x0 + rng.uniform(0, 1e-3, m)) * dt, (A @ x0) * dt
    q, delta, J = rng.normal(size=n), rng.normal(size=6), rng.normal(size=(6, n))
    ff = rng.normal(size=6)
    buf = DaqpBuffers(n, m, e, n)
    velocity_rows(buf.rows, buf.vectors, buf.sense, 1.0 / dt, c, lb, ub, G, h, A, b)
    verdicts = set()
    for scale in (0.0, 1e-9, 1e-3, 1.0):
        x = x0 + rng.normal(size=n) * scale
        args = (x, buf.rows, buf.vectors, m, 1e-6, lb, ub, dt, q, delta, J, ff)
        py, nb = np.full(4 * n + 7, np.nan), np.full(4 * n + 7, np.nan)
        ok_py, ok_nb = numpy_path(checked_step)(*args, py), checked_step(*args, nb)
        ok = stacked_satisfied(x, buf.rows, buf.vectors, m, 1e-6)
        assert ok_py == ok_nb == ok
        verdicts.add(ok)
        if ok:
            ref = np.empty(4 * n + 7)
            numpy_path(accepted_step)(x, lb, ub, dt, q, delta, J, ff, ref)
            np.testing.assert_array_equal(py, ref)
            np.testing.assert_allclose(nb, py, rtol=RTOL)
        else:
            assert np.isnan(py).all() and np.isnan(nb).all()  # not written
    assert verdicts == {True, False}


def _recovery_reference(d, gd, value, lo, hi, lo_next, hi_next, k, sign, rate, gain, band, dt):
    """The recovery rule of the region rows, row by row in Python floats (module docstring)."""
    out = []
    for row, (i, s) in enumerate(zip(k.tolist(), sign.tolist(), strict=True)):
        hk = gd[row]
        if d[row] < 0.0:
            width = hi_next[i] - lo_next[i]
            scale = width if np.isfinite(width) else abs(hi_next[i] if s > 0 else lo_next[i])
            d_now = s * ((hi[i] if s > 0 else lo[i]) - value[i])
            r = min(gain, rate[row] * dt)
            back = (min(r * d_now, -band * scale) if d_now < 0.0 else 0.0) + (d[row] - d_now)
            hk = max(d[row], back)
        out.append(hk)
    return np.array(out)


def _region_inputs(rng):
    m, nv, dt = 3, 7, 4e-3
    J, JA = rng.normal(size=(m, nv)), rng.normal(size=(int(rng.integers(0, 3)), nv))
    a, share, velocity = rng.uniform(1.0, 20.0, nv), rng.uniform(0.1, 1.0), rng.normal(size=nv)
    value, ff = rng.normal(scale=0.05, size=m), rng.normal(size=m)
    lo, hi = -rng.uniform(0.01, 0.1, m), rng.uniform(0.01, 0.1, m)
    hi[rng.uniform(size=m) < 0.2] = np.inf
    lo_next, hi_next = lo + rng.normal(scale=1e-3, size=m), hi.copy()
    rates = rng.normal(size=(2, m))
    k = np.array([0, 1, 2, 0, 2], dtype=np.int64)
    sign = np.array([1.0, 1.0, 1.0, -1.0, -1.0])
    keep = np.isfinite(np.where(sign > 0, hi_next[k], lo_next[k]))
    k, sign = k[keep], sign[keep]
    coords = (value, ff, lo, hi, lo_next, hi_next, rates[0], rates[1], J)
    return coords, JA, a, share, velocity, k, sign, dt


@pytest.mark.parametrize("seed", SEEDS)
def test_recovered(seed: int) -> None:
    """The recovery rule's kernel = the rule row by row (Python floats), both paths."""
    rng = np.random.default_rng(seed)
    coords, _, _, _, _, k, sign, dt = _region_inputs(rng)
    value, ff, lo, hi, lo_next, hi_next, _, _, J = coords
    value = value + rng.choice([0.0, 0.2, -0.2], size=value.size)  # some beyond a bound
    rate, gain, band = rng.uniform(1.0, 50.0, k.size), rng.uniform(0.1, 1.0), 1e-3
    G, rows = np.empty((k.size, J.shape[1])), np.empty((4, k.size))
    region_rows(value, ff, lo_next, hi_next, J, k, sign, gain, dt, G, rows)
    args = (rows, value, lo, hi, lo_next, hi_next, k, sign, rate, gain, band, dt)
    py, nb = _both(_recovered, *args)
    np.testing.assert_array_equal(py, nb)
    ref = _recovery_reference(rows[0], rows[1], *args[1:])
    np.testing.assert_array_equal(py, ref)


@pytest.mark.parametrize("seed", SEEDS)
def test_region_constraint(seed: int) -> None:
    """The region rows with recovery and viability cap in one call = its pieces (numpy formula)."""
    from bfr_qp.coordinates import BoundedCoordinates
    from bfr_qp.viability import _approaching, _held_decelerations, region_viable_rows

    rng = np.random.default_rng(seed)
    coords, JA, a, share, velocity, k, sign, dt = _region_inputs(rng)
    value, ff, lo, hi, lo_next, hi_next, lo_rate, hi_rate, J = coords
    r, nv, gain, band = k.size, J.shape[1], rng.uniform(0.1, 1.0), 1e-3
    rate = rng.uniform(1.0, 50.0, r) if seed % 2 else np.zeros(0)
    filled = []
    for kernel in (numpy_path(region_constraint), region_constraint):
        G, out = np.empty((r, nv)), np.empty((4, r))
        layout = (k, sign, rate, gain, band, dt)
        ok = kernel(*coords, *layout, JA, a, share, velocity, G, out)
        filled.append((ok, G, out))
    assert filled[0][0] and filled[1][0]
    _close(filled[0][1:], filled[1][1:])
    _, G, out = filled[0]
    # The independent formula: rows, recovery, then the cap min(h, cap) - shift.
    G_ref, rows = np.empty((r, nv)), np.empty((4, r))
    region_rows(value, ff, lo_next, hi_next, J, k, sign, gain, dt, G_ref, rows)
    np.testing.assert_array_equal(G, G_ref)
    h = rows[1]
    if rate.size and rows[0].min() < 0.0:
        h = _recovery_reference(
            rows[0], rows[1], value, lo, hi, lo_next, hi_next, k, sign, rate, gain, band, dt
        )
    np.testing.assert_allclose(out[2], h, rtol=RTOL)
    np.testing.assert_array_equal(out[3], sign * ff[k] * dt)
    alpha, ok = _held_decelerations(J, JA, _approaching(J, velocity, ff, lo, hi), a, share)
    names = tuple("xyz"[: value.size])
    bc = BoundedCoordinates(
        names, np.arange(value.size), value, J, ff, lo, hi, lo_next, hi_next, lo_rate, hi_rate
    )
    down, up = region_viable_rows(bc, alpha, dt)
    cap = np.where(sign > 0, up[k], -down[k])
    np.testing.assert_allclose(out[0], np.minimum(h, cap) - out[3], rtol=RTOL, atol=1e-15)
    np.testing.assert_array_equal(out[1], (cap < h).astype(float))
    _close(_capped_rows(h, out[3], np.vstack([down, up]), k, sign), out[:2])
