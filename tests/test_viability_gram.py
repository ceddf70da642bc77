"""The viability decelerations from one Gram-matrix factorisation equal the pseudo-inverse definitions.

:func:`bfr_qp.viability.region_deceleration` and :func:`~bfr_qp.viability.joint_deceleration`
compute every braking direction ``u_k = J_k - (J_k H_k^+) H_k`` from one Cholesky factorisation
of ``G = M M^T`` (``M`` the tracked and held rows), and fall back to pseudo-inverses when
``M`` is close to rank deficient. Here they are compared with the definitions, written
with one ``pinv`` (``rcond = 1e-10``) per ``H_k`` (the library's former implementation,
kept in this file only as the reference): on random Jacobians, on the shipped robots'
Jacobians, and at rank-deficient ones (duplicate rows, a singular arm configuration),
where the fallback must give the reference's numbers. The step lengths
(:func:`~bfr_qp.viability.max_viable_displacement`, :func:`~bfr_qp.viability.joint_viable_box`,
:func:`~bfr_qp.viability.region_viable_rows`) are compared with their former numpy
implementation to the bit, and :class:`~bfr_qp.qp.AccelerationLimit`'s clip with its
former implementation to the bit.
"""

from __future__ import annotations

import itertools
import math

import mink
import numpy as np
import pytest

from bfr_qp import FixedOrientation, FixedPoint, LinearTiming, NominalPath, load_robot
from bfr_qp.coordinates import BoundedCoordinates
from bfr_qp.deviation import Frame, compute_deviation
from bfr_qp.qp import AccelerationLimit
from bfr_qp.viability import (
    _orthonormal_rows,
    joint_deceleration,
    joint_viable_box,
    max_viable_displacement,
    region_deceleration,
    region_viable_rows,
)

RTOL = 1e-12
"""Relative agreement with the reference where the rows are well conditioned."""


# --------------------------------------------------------------------- reference
def _reference_region_deceleration(J, a, JA=None, share=0.5, hold_others=False):
    """``share |u_k|^2 / max_j(|u_kj| / a_j)`` with one ``pinv`` per ``H_k``."""
    J = np.asarray(J, dtype=float)
    a = np.asarray(a, dtype=float)
    if JA is not None and not np.asarray(JA).size:
        JA = None
    hold = np.broadcast_to(np.asarray(hold_others, dtype=bool), (J.shape[0],))
    if J.shape[0] > 1 and hold.any():
        U = J.copy()
        for k in range(J.shape[0]):
            others = hold.copy()
            others[k] = False
            H = J[others] if JA is None else np.vstack([JA, J[others]])
            if H.shape[0]:
                U[k] = J[k] - (J[k] @ np.linalg.pinv(H, rcond=1e-10)) @ H
    elif JA is not None:
        U = J - (J @ np.linalg.pinv(JA, rcond=1e-10)) @ JA
    else:
        U = J
    norm_sq = np.einsum("ij,ij->i", U, U)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.max(np.abs(U) / a, axis=1)
        alpha = np.where(ratio > 0.0, norm_sq / ratio, np.where(norm_sq > 0.0, np.inf, 0.0))
    if J.shape[0] > 1 and hold.any():
        alpha = alpha / (1.0 + hold.sum() - hold)
    return share * alpha


def _reference_joint_deceleration(a, JA=None, share=0.5):
    a = np.asarray(a, dtype=float)
    if JA is None or not np.asarray(JA).size:
        return a.copy()
    return np.minimum(_reference_region_deceleration(np.eye(a.size), a, JA, share), a)


def _reference_step_max(d, c):
    """The former numpy ``step_max`` (special cases by masks)."""
    d, c = np.asarray(d, dtype=float), np.asarray(c, dtype=float)
    dd = np.maximum(d, 0.0)
    positive = c > 0.0
    infinite = np.isinf(c)
    c_safe = np.where(positive & ~infinite, c, 1.0)
    with np.errstate(all="ignore"):
        n = np.floor((np.sqrt(1.0 + 8.0 * dd / c_safe) - 1.0) / 2.0)
    n = np.where(np.isfinite(n), np.maximum(n, 0.0), 0.0)
    out = dd / (n + 1.0) + c_safe * n / 2.0
    out = np.where(infinite, dd, out)
    out = np.where(positive, out, 0.0)
    return np.where(d < 0.0, d, np.minimum(out, dd))


def _reference_viable_rows(coordinates, deceleration, dt):
    c = np.asarray(deceleration, dtype=float) * dt * dt
    x = coordinates.value

    def motion(now, nxt, rate):
        with np.errstate(invalid="ignore"):
            move = np.where(nxt != now, nxt - now, rate * dt)
        return np.where(np.isfinite(now) & np.isfinite(move), move, 0.0)

    d_up, d_lo = coordinates.hi - x, x - coordinates.lo
    up = np.where(
        np.isfinite(d_up) & (d_up >= 0.0),
        _reference_step_max(np.where(np.isfinite(d_up), d_up, 0.0), c)
        + motion(coordinates.hi, coordinates.hi_next, coordinates.hi_rate),
        np.inf,
    )
    down = np.where(
        np.isfinite(d_lo) & (d_lo >= 0.0),
        -_reference_step_max(np.where(np.isfinite(d_lo), d_lo, 0.0), c)
        + motion(coordinates.lo, coordinates.lo_next, coordinates.lo_rate),
        -np.inf,
    )
    return down, up


def _reference_clip(limit, lower, upper, q, dt, lb, ub, deceleration):
    """The former :meth:`AccelerationLimit.clip` (all dofs limited, ``nq == nv``)."""
    a = limit.acceleration
    decel = a if deceleration is None else deceleration
    c = decel * dt * dt
    d_up, d_lo = upper - q, q - lower
    ok_up, ok_lo = np.isfinite(d_up) & (d_up >= 0.0), np.isfinite(d_lo) & (d_lo >= 0.0)
    with np.errstate(invalid="ignore"):
        v_ub = np.where(ok_up, _reference_step_max(d_up, c), np.inf)
        v_lb = np.where(ok_lo, -_reference_step_max(d_lo, c), -np.inf)
    low, high = np.maximum(lb, v_lb), np.minimum(ub, v_ub)
    acc_lo = limit.qdot_prev * dt - a * dt * dt
    acc_hi = limit.qdot_prev * dt + a * dt * dt
    clipped = np.flatnonzero((high < acc_lo) | (low > acc_hi))
    low = np.minimum(np.maximum(low, acc_lo), acc_hi)
    high = np.maximum(np.minimum(high, acc_hi), acc_lo)
    return low, high, clipped, (v_lb, v_ub)


# ---------------------------------------------------------------------- helpers
LOCKED_ATOL = 1e-10
"""Where the reference is 0 up to rounding (a row in the span of the held ones), the
difference in units of the row's unprojected deceleration ``|J_k|^2 / max_j |J_kj| / a_j``."""


def _agreement(got, ref, J, a, share):
    """``(relative error, locked error)`` of ``got`` against ``ref``, per row of ``J``.

    Rows whose reference is below ``1e-8`` of their unprojected deceleration are
    locked (0 up to rounding): their difference is measured in that unit instead. Rows
    of ``J`` that are exactly 0 (no such unit) must agree exactly.
    """
    got, ref = np.asarray(got), np.asarray(ref)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(ref))
    finite = np.isfinite(ref)
    np.testing.assert_array_equal(got[~finite], ref[~finite])
    # A row no joint moves (exactly 0, e.g. a stretched arm's row along itself) has no
    # unit below: there the two must be equal.
    still = ~np.any(J, axis=1)
    np.testing.assert_array_equal(got[still], ref[still])
    finite &= ~still
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = share * np.einsum("ij,ij->i", J, J) / np.max(np.abs(J) / a, axis=1)
    locked = finite & (np.abs(ref) < 1e-8 * scale)
    free = finite & ~locked
    rel = np.abs(got[free] - ref[free]) / np.abs(ref[free])
    lock = np.abs(got[locked] - ref[locked]) / scale[locked]
    return float(np.max(rel, initial=0.0)), float(np.max(lock, initial=0.0))


def _hold_patterns(m, rng):
    yield False
    yield True
    for _ in range(2):
        yield rng.random(m) < 0.5


def _deviation_jacobian(name, q):
    robot = load_robot(name)
    frame = Frame(robot.model, robot.frame_name, robot.frame_type)
    conf = mink.Configuration(robot.model)
    conf.update(q)
    R0, p0 = frame.pose(conf.data)
    path = NominalPath(
        FixedPoint(p0 + R0 @ [0.01, 0, 0.02]), FixedOrientation(R0), LinearTiming(1.0)
    )
    return compute_deviation(frame, conf.data, path.sample(0.0)).jacobian


def _robot_configurations(name, count, rng):
    robot = load_robot(name)
    yield robot.home
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    for _ in range(count):
        yield lo + (hi - lo) * rng.uniform(0.05, 0.95, robot.nv)


def _random_case(rng, full_rank):
    nv = int(rng.integers(4, 9))
    m = int(rng.integers(1, 5))
    k = int(rng.integers(0, 4))
    if full_rank:
        m, k = min(m, nv - 1), min(k, max(nv - 1 - m, 0))
    J = rng.standard_normal((m, nv)) * 10 ** rng.uniform(-1, 1, (m, 1))
    JA = rng.standard_normal((k, nv)) * 10 ** rng.uniform(-1, 1, (k, 1)) if k else None
    a = rng.uniform(1.0, 20.0, nv)
    if rng.random() < 0.2:
        a[rng.integers(nv)] = math.inf
    return J, JA, a


# ------------------------------------------------------------------------ tests
def test_random_jacobians_match_the_pseudo_inverse_definition():
    """Full row rank ``[JA; J]`` (rows of lengths 0.1 to 10): relative 1e-12."""
    rng = np.random.default_rng(11)
    worst, worst_locked, cases = 0.0, 0.0, 0
    for _ in range(200):
        J, JA, a = _random_case(rng, full_rank=True)
        for hold in _hold_patterns(J.shape[0], rng):
            share = float(rng.uniform(0.1, 1.0))
            got = region_deceleration(J, a, JA, share, hold_others=hold)
            ref = _reference_region_deceleration(J, a, JA, share, hold)
            rel, lock = _agreement(got, ref, J, a, share)
            worst, worst_locked, cases = max(worst, rel), max(worst_locked, lock), cases + 1
        eye = np.eye(a.size)
        got = joint_deceleration(a, JA, 0.5)
        rel, lock = _agreement(got, _reference_joint_deceleration(a, JA, 0.5), eye, a, 0.5)
        worst, worst_locked = max(worst, rel), max(worst_locked, lock)
    assert cases == 800
    assert worst <= RTOL, worst
    assert worst_locked <= LOCKED_ATOL, worst_locked


def test_more_rows_than_joints_take_the_pseudo_inverse_path():
    """``[JA; J_held]`` of more rows than joints: rank deficient, the reference's numbers."""
    rng = np.random.default_rng(12)
    fallbacks = 0
    for _ in range(200):
        J, JA, a = _random_case(rng, full_rank=False)
        for hold in _hold_patterns(J.shape[0], rng):
            held = np.broadcast_to(np.asarray(hold), (J.shape[0],)) & (J.shape[0] > 1)
            parts = [x for x in (JA, J[held]) if x is not None and x.size]
            if not parts:
                continue
            M = np.vstack(parts)
            if M.shape[0] > M.shape[1]:
                assert not _orthonormal_rows(M)[2]
                fallbacks += 1
            got = region_deceleration(J, a, JA, 0.5, hold_others=hold)
            ref = _reference_region_deceleration(J, a, JA, 0.5, hold)
            rel, lock = _agreement(got, ref, J, a, 0.5)
            assert rel <= 1e-10 and lock <= LOCKED_ATOL, (rel, lock)
    assert fallbacks >= 20


@pytest.mark.parametrize("name", ["panda", "iiwa14", "planar3"])
def test_robot_jacobians_match_the_pseudo_inverse_definition(name):
    """Every split of the deviation's rows into tracked and bounded ones, every hold."""
    rng = np.random.default_rng(5)
    a = load_robot(name).acceleration_limits
    worst, worst_locked = 0.0, 0.0
    for q in _robot_configurations(name, 6, rng):
        jac = _deviation_jacobian(name, q)
        nv = jac.shape[1]
        a_q = a if a is not None else np.full(nv, 10.0)
        rows = [r for r in range(6) if np.linalg.norm(jac[r]) > 1e-9]
        for k in range(0, min(4, len(rows))):
            for tracked in itertools.combinations(rows, k):
                JA = jac[list(tracked)] if k else None
                bounded = [r for r in rows if r not in tracked][:3]
                J = jac[bounded]
                for hold in (False, True, np.arange(len(bounded)) == 0):
                    got = region_deceleration(J, a_q, JA, 0.5, hold_others=hold)
                    ref = _reference_region_deceleration(J, a_q, JA, 0.5, hold)
                    rel, lock = _agreement(got, ref, J, a_q, 0.5)
                    worst, worst_locked = max(worst, rel), max(worst_locked, lock)
                got = joint_deceleration(a_q, JA, 0.5)
                ref = _reference_joint_deceleration(a_q, JA, 0.5)
                rel, lock = _agreement(got, ref, np.eye(nv), a_q, 0.5)
                worst, worst_locked = max(worst, rel), max(worst_locked, lock)
    assert worst <= RTOL, worst
    assert worst_locked <= LOCKED_ATOL, worst_locked


def test_rank_deficient_rows_take_the_pseudo_inverse_path():
    """Duplicate and dependent rows: no Cholesky solve, the reference's numbers."""
    rng = np.random.default_rng(2)
    a = rng.uniform(5.0, 15.0, 7)
    J = rng.standard_normal((3, 7))
    JA = rng.standard_normal((2, 7))
    # A bounded row equal to a tracked row (locked: no deceleration), a held row
    # duplicated, a dependent tracked set, a held row twice another.
    cases = [
        (np.vstack([J[:2], JA[0]]), JA),
        (np.vstack([J[:2], J[1]]), JA),
        (J, np.vstack([JA, JA[0] + JA[1]])),
        (np.vstack([J[0], 2.0 * J[0], J[2]]), None),
    ]
    checked = 0
    for Jc, JAc in cases:
        for hold in (False, True, np.array([True, True, False])):
            mask = np.broadcast_to(hold, (3,))
            M = Jc[mask] if JAc is None else np.vstack([JAc, Jc[mask]])
            if not M.shape[0] or np.linalg.matrix_rank(M) == M.shape[0]:
                continue  # this hold pattern leaves M of full rank
            assert not _orthonormal_rows(M)[2]
            got = region_deceleration(Jc, a, JAc, 0.5, hold_others=hold)
            ref = _reference_region_deceleration(Jc, a, JAc, 0.5, hold)
            rel, lock = _agreement(got, ref, Jc, a, 0.5)
            assert rel <= RTOL and lock <= LOCKED_ATOL, (rel, lock)
            checked += 1
        if JAc is not None:
            got = joint_deceleration(a, JAc, 0.5)
            ref = _reference_joint_deceleration(a, JAc, 0.5)
            rel, lock = _agreement(got, ref, np.eye(7), a, 0.5)
            assert rel <= RTOL and lock <= LOCKED_ATOL, (rel, lock)
    assert checked >= 6
    # The locked coordinate (a tracked row) gets no deceleration, as in the reference.
    locked = region_deceleration(np.vstack([J[:2], JA[0]]), a, JA, 1.0)[2]
    assert abs(locked) <= 1e-12 * np.max(a) * np.linalg.norm(JA[0])


def test_singular_arm_configuration_takes_the_pseudo_inverse_path():
    """The planar 3R arm stretched out cannot move along itself: its x row vanishes."""
    jac = _deviation_jacobian("planar3", np.array([0.3, 0.0, 0.0]))
    x, y, rz = jac[0], jac[1], jac[5]
    assert np.linalg.norm(x) < 1e-12 * np.linalg.norm(y)  # pinv's rcond drops it
    a = np.array([10.0, 8.0, 6.0])
    for J, JA, hold in (
        (np.vstack([rz]), np.vstack([x, y]), False),
        (np.vstack([x, rz]), np.vstack([y]), True),
        (np.vstack([x, y, rz]), None, True),
    ):
        M = J if JA is None else np.vstack([JA, J] if hold else [JA])
        assert not _orthonormal_rows(M)[2]
        got = region_deceleration(J, a, JA, 0.5, hold_others=hold)
        ref = _reference_region_deceleration(J, a, JA, 0.5, hold)
        rel, lock = _agreement(got, ref, J, a, 0.5)
        assert rel <= RTOL and lock <= LOCKED_ATOL, (rel, lock)
    got = joint_deceleration(a, np.vstack([x, y]), 0.5)
    ref = _reference_joint_deceleration(a, np.vstack([x, y]), 0.5)
    np.testing.assert_allclose(got, ref, rtol=RTOL)
    # Bent, the Cholesky solve is used again.
    JA = _deviation_jacobian("planar3", np.array([0.3, 0.6, -0.4]))[[0, 1]]
    assert _orthonormal_rows(JA)[2]
    got = joint_deceleration(a, JA, 0.5)
    np.testing.assert_allclose(got, _reference_joint_deceleration(a, JA, 0.5), rtol=RTOL)


def test_nearly_dependent_rows_switch_to_the_fallback():
    """Two rows at an angle ``eps``: the Cholesky solve while ``cond(G)`` is moderate."""
    rng = np.random.default_rng(8)
    a = rng.uniform(5.0, 15.0, 6)
    base = rng.standard_normal(6)
    other = rng.standard_normal(6)
    for eps, cholesky in (
        (0.3, True),
        (0.1, True),
        (0.03, True),
        (0.01, False),
        (1e-6, False),
        (1e-12, False),
    ):
        JA = np.vstack([base, base + eps * other])
        assert _orthonormal_rows(JA)[2] == cholesky
        got = joint_deceleration(a, JA, 0.5)
        ref = _reference_joint_deceleration(a, JA, 0.5)
        # Both lose precision with cond(JA) ~ 1 / eps (the reference too).
        np.testing.assert_allclose(got, ref, rtol=max(RTOL, 1e-15 / eps**2))


def test_step_max_equals_the_former_numpy_implementation_to_the_bit():
    rng = np.random.default_rng(4)
    d = np.concatenate([rng.uniform(-0.1, 1.0, 400), [0.0, -0.0, np.inf, 1e300, 1e-300]])
    c = np.concatenate([10 ** rng.uniform(-9, 0, 400), [0.0, np.inf, 1e-310, 1e-320, 0.5]])
    for dd, cc in ((d, c), (d, c[::-1]), (d[:, None], c[None, :50])):
        np.testing.assert_array_equal(max_viable_displacement(dd, cc), _reference_step_max(dd, cc))
    cc = np.array([0.0, np.inf, 1e-4])
    for dd in (0.0, 1.0, np.inf, -1.0):
        np.testing.assert_array_equal(max_viable_displacement(dd, cc), _reference_step_max(dd, cc))


def test_viable_rows_equal_the_former_numpy_implementation_to_the_bit():
    rng = np.random.default_rng(6)
    for _ in range(200):
        m = int(rng.integers(1, 5))
        value = rng.uniform(-1.0, 1.0, m)
        lo = np.where(rng.random(m) < 0.2, -np.inf, rng.uniform(-1.2, 0.2, m))
        hi = np.where(rng.random(m) < 0.2, np.inf, rng.uniform(-0.2, 1.2, m))
        moving = rng.random() < 0.5
        lo_next = lo + (rng.uniform(-0.01, 0.01, m) if moving else 0.0)
        hi_next = hi + (rng.uniform(-0.01, 0.01, m) if moving else 0.0)
        rates = rng.uniform(-1, 1, (2, m)) * (rng.random((2, m)) < 0.5)
        coords = BoundedCoordinates(
            names=("x",) * m,
            axes=np.zeros(m, dtype=int),
            value=value,
            jacobian=np.ones((m, 1)),
            feedforward=np.zeros(m),
            lo=lo,
            hi=hi,
            lo_next=lo_next if moving else lo,
            hi_next=hi_next if moving else hi,
            lo_rate=np.where(np.isfinite(lo), rates[0], 0.0),
            hi_rate=np.where(np.isfinite(hi), rates[1], 0.0),
        )
        alpha = np.where(rng.random(m) < 0.1, np.inf, 10 ** rng.uniform(-1, 3, m))
        alpha[rng.random(m) < 0.1] = 0.0
        dt = float(rng.choice([0.001, 0.004, 0.01]))
        for got, ref in zip(
            region_viable_rows(coords, alpha, dt), _reference_viable_rows(coords, alpha, dt)
        ):
            np.testing.assert_array_equal(got, ref)
        q = rng.uniform(-1.2, 1.2, m)
        lb, ub = joint_viable_box(q, lo, hi, np.where(np.isfinite(alpha), alpha, 1.0), dt)
        c = np.where(np.isfinite(alpha), alpha, 1.0) * dt * dt
        d_up, d_lo = hi - q, q - lo
        with np.errstate(invalid="ignore"):
            ref_ub = np.where(np.isfinite(d_up) & (d_up >= 0), _reference_step_max(d_up, c), np.inf)
            ref_lb = np.where(
                np.isfinite(d_lo) & (d_lo >= 0), -_reference_step_max(d_lo, c), -np.inf
            )
        np.testing.assert_array_equal(ub, ref_ub)
        np.testing.assert_array_equal(lb, ref_lb)


def test_clip_equals_the_former_implementation_and_follows_the_previous_velocity():
    robot = load_robot("panda")
    limit = AccelerationLimit(robot.model, robot.acceleration_limits)
    rng = np.random.default_rng(9)
    for i in range(100):
        dt = float(rng.choice([0.002, 0.004]))
        qdot = rng.uniform(-1.0, 1.0, 7) * (i % 3 != 0)
        limit.set_previous_velocity(qdot)
        box_before = limit.acceleration_box(dt)
        q = robot.lower + (robot.upper - robot.lower) * rng.uniform(-0.02, 1.02, 7)
        lb = -rng.uniform(0.0, 0.02, 7)
        ub = rng.uniform(0.0, 0.02, 7)
        decel = None if i % 2 else robot.acceleration_limits * rng.uniform(0.0, 1.0, 7)
        low, high = limit.clip(q, dt, lb, ub, decel)
        ref = _reference_clip(limit, robot.lower, robot.upper, q, dt, lb, ub, decel)
        np.testing.assert_array_equal(low, ref[0])
        np.testing.assert_array_equal(high, ref[1])
        np.testing.assert_array_equal(limit.last_clipped, ref[2])
        np.testing.assert_array_equal(limit.last_viable[0], ref[3][0])
        np.testing.assert_array_equal(limit.last_viable[1], ref[3][1])
        # The acceleration box follows the previous velocity and dt (it is cached).
        np.testing.assert_array_equal(
            box_before[0], ref[0] * 0 + (qdot * dt - limit.acceleration * dt * dt)
        )
        other = limit.acceleration_box(2 * dt)
        np.testing.assert_array_equal(
            other[1], qdot * (2 * dt) + limit.acceleration * (2 * dt) * (2 * dt)
        )
    limit.reset()
    np.testing.assert_array_equal(
        limit.acceleration_box(0.004)[1], limit.acceleration * 0.004 * 0.004
    )


# ------------------------------------------------------------- compiled kernels
KERNEL_RTOL = 1e-12
"""Agreement of a kernel's numba compilation with its numpy function (numba may reorder
sums; the inputs here are well conditioned)."""


def _assert_same(got, ref, where=""):
    """Equal structure; floats to :data:`KERNEL_RTOL` (same infinities), the rest exactly."""
    if isinstance(ref, tuple):
        assert isinstance(got, tuple) and len(got) == len(ref), where
        for i, (g, r) in enumerate(zip(got, ref)):
            _assert_same(g, r, f"{where}[{i}]")
        return
    got, ref = np.asarray(got), np.asarray(ref)
    assert got.shape == ref.shape, where
    if ref.dtype.kind == "f":
        np.testing.assert_allclose(got, ref, rtol=KERNEL_RTOL, atol=0.0, err_msg=where)
    else:
        np.testing.assert_array_equal(got, ref, err_msg=where)


def _both(k, *args):
    """``k``'s numpy function and ``k`` itself (numba's compilation) on the same inputs."""
    from bfr_qp.compiled import numpy_path

    copies = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    return numpy_path(k)(*copies), k(*args)


def _both_filled(k, args, shape):
    """:func:`_both` of a kernel that fills its last argument: ``(result, filled)`` each."""
    from bfr_qp.compiled import numpy_path

    out = []
    for f in (numpy_path(k), k):
        filled = np.full(shape, -7.0)
        out.append(
            (f(*(a.copy() if isinstance(a, np.ndarray) else a for a in args), filled), filled)
        )
    return out[0], out[1]


def test_step_kernels_equal_their_numpy_functions():
    from bfr_qp import viability as v

    rng = np.random.default_rng(21)
    for _ in range(100):
        n = int(rng.integers(1, 9))
        d = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(-0.1, 1.0, n))
        d[rng.random(n) < 0.1] = np.nan
        c = np.where(rng.random(n) < 0.1, np.inf, 10 ** rng.uniform(-8, -1, n))
        c[rng.random(n) < 0.1] = 0.0
        if rng.random() < 0.1:
            c[0] = -1.0  # not ok
        d_lo = rng.uniform(-0.1, 1.0, n)
        clean = np.where(np.isnan(d), 0.5, d)
        ref, got = _both(v._step_max, clean, np.where(c >= 0.0, c, 0.0))
        _assert_same(got, ref, "step_max")
        for x, y in zip(clean, np.where(c >= 0.0, c, 0.0)):
            _assert_same(*_both(v._step_max1, float(x), float(y))[::-1], "step_max1")
        x = rng.uniform(-0.1, 0.1, n)
        lower, upper = x - d_lo, x + d  # distances d_lo and d (to rounding), inf and NaN kept
        steps = _both_filled(v._viable_steps, (x, lower, upper, c / 1.6e-5, 0.004), (2, n))
        _assert_same(*steps[::-1], "viable_steps")
        # the independent formula: step_max of each finite distance >= 0, inf elsewhere
        ok, filled = steps[0]
        assert ok == bool(np.all(c >= 0.0) and not np.any(np.isnan(d)))
        if ok:
            for side, dist in ((0, x - lower), (1, upper - x)):
                usable = (dist >= 0.0) & np.isfinite(dist)
                ref = np.full(n, np.inf)
                ref[usable] = max_viable_displacement(dist[usable], (c / 1.6e-5 * 0.004**2)[usable])
                np.testing.assert_allclose(filled[side], ref, rtol=1e-12, atol=0.0)
        q = rng.uniform(-1.5, 1.5, n)
        lower, upper = -np.ones(n), np.where(rng.random(n) < 0.2, np.inf, np.ones(n))
        box = _both_filled(v._joint_box, (q, lower, upper, 1e3 * c, 0.004), (2, n))
        _assert_same(*box[::-1], "joint_box")
        if box[0][0]:
            np.testing.assert_array_equal(
                np.stack(joint_viable_box(q, lower, upper, 1e3 * c, 0.004)), box[0][1]
            )
        for y in (0.5, -np.inf, np.inf, np.nan):
            for x in (float(q[0]), np.nan):
                for k, ref in ((v._minimum, np.minimum(x, y)), (v._maximum, np.maximum(x, y))):
                    _assert_same(*_both(k, x, y)[::-1], k.__name__)
                    np.testing.assert_array_equal(k(x, y), ref)
        value = rng.uniform(-1.0, 1.0, n)
        lo, hi = lower, upper
        lo_next = lo + rng.uniform(-0.01, 0.01, n) * (rng.random(n) < 0.5)
        hi_next = hi + rng.uniform(-0.01, 0.01, n) * (rng.random(n) < 0.5)
        rates = rng.uniform(-1.0, 1.0, (2, n))
        args = (value, lo, hi, lo_next, hi_next, rates[0], rates[1], 1e3 * c, 0.004)
        _assert_same(*_both(v._viable_rows, *args)[::-1], "viable_rows")
        for now, nxt, rate in zip(hi, hi_next, rates[1]):
            args = (float(now), float(nxt), float(rate), 0.004)
            _assert_same(*_both(v._bound_motion, *args)[::-1], "bound_motion")


def test_deceleration_kernels_equal_their_numpy_functions():
    from bfr_qp import viability as v

    rng = np.random.default_rng(22)
    for _ in range(100):
        J, JA, a = _random_case(rng, full_rank=rng.random() < 0.8)
        JA = np.zeros((0, J.shape[1])) if JA is None else JA
        m = J.shape[0]
        held = rng.random(m) < 0.5
        share = float(rng.uniform(0.1, 1.0))
        velocity = rng.standard_normal(J.shape[1])
        ff, lo, hi = rng.standard_normal(m), -np.ones(m), np.where(held, np.inf, 1.0)
        for k, args in (
            (v._deceleration_along, (J, a)),
            (v._deceleration_of, (J[0], a)),
            (v._deceleration_of_residuals, (J, a)),
            (v._held_rows, (held,)),
            (v._shared, (rng.uniform(0, 5, m), np.flatnonzero(held), share)),
            (v._held_decelerations, (J, JA, held, a, share)),
            (v._approaching, (J, velocity, ff, lo, hi)),
            (v._approaching_decelerations, (J, JA, a, share, velocity, ff, lo, hi)),
            (v._capped_along, (np.eye(a.size) - J.T.dot(np.linalg.pinv(J.T)), a, share)),
        ):
            ref, got = _both(k, *args)
            _assert_same(got, ref, k.__name__)
        if JA.shape[0]:
            ref, got = _both(v._joint_decelerations, JA, a, share)
            assert got[1] == ref[1]
            if ref[1]:
                _assert_same(got[0], ref[0], "joint_decelerations")
        M = np.vstack([JA, J])
        ref, got = _both(v._orthonormal_rows, M)
        assert got[2] == ref[2]
        if ref[2]:
            _assert_same(got[:2], ref[:2], "orthonormal_rows")


def test_orthonormal_rows_against_numpy_cholesky():
    """``Y = L^{-1} M``: orthonormal rows, ``L`` numpy's Cholesky factor of ``M M^T``."""
    from bfr_qp.viability import _orthonormal_rows

    rng = np.random.default_rng(23)
    for p in range(1, 7):
        M = rng.standard_normal((p, 7)) * 10 ** rng.uniform(-0.3, 0.3, (p, 1))
        Y, Linv, ok = _orthonormal_rows(M)
        assert ok
        L = np.linalg.cholesky(M @ M.T)
        np.testing.assert_allclose(Linv @ L, np.eye(p), atol=1e-12)
        np.testing.assert_allclose(Y @ Y.T, np.eye(p), atol=1e-12)
        np.testing.assert_allclose(L @ Y, M, atol=1e-12 * np.abs(M).max())
    # A zero row and a duplicate row: no factorisation.
    assert not _orthonormal_rows(np.vstack([M[:2], np.zeros(7)]))[2]
    assert not _orthonormal_rows(np.vstack([M[:2], M[1]]))[2]


def test_product_kernels_equal_their_numpy_functions_and_numpy_products():
    """The Gram kernels' small products (loops, not BLAS): the numpy path and the
    compiled one agree to ``KERNEL_RTOL``, and both equal numpy's products to 1e-13 of
    the operands' scale (the sums are taken in another order than BLAS's)."""
    from bfr_qp import viability as v

    rng = np.random.default_rng(24)
    for _ in range(60):
        p = int(rng.integers(1, 6))
        n = p + int(rng.integers(1, 9))
        M = rng.standard_normal((p, n))
        L = np.tril(rng.standard_normal((p, p)))
        J = rng.standard_normal((int(rng.integers(1, 5)), n))
        Y = np.linalg.qr(M.T)[0].T  # orthonormal rows
        first = int(rng.integers(0, p + 1))
        cases = (
            (v._gram, (M,), M @ M.T),
            (v._lower_times, (L, M), L @ M),
            (v._lower_transposed_times, (L, first, M), L[:, first:].T @ M),
            (v._projected_off, (J, Y), J - (J @ Y.T) @ Y),
            (v._null_space_projector, (Y,), np.eye(n) - Y.T @ Y),
        )
        for k, args, expected in cases:
            ref, got = _both(k, *args)
            _assert_same(got, ref, k.__name__)
            scale = max(np.abs(expected).max(initial=0.0), 1.0)
            np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-13 * scale)
