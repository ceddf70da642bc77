"""Viability under acceleration limits: how fast a coordinate may move towards its bound.

With the joint velocity as the command, explicit Euler steps ``q+ = q + qdot dt`` and a
bounded change of velocity per step, ``|qdot+ - qdot| <= a dt``, a hard position bound
is only safe if the motion can still stop before it. This module holds the one
implementation of that condition (docs/theory.md, section "Acceleration limits and
viability"; it goes beyond the paper, which works at velocity level):

* :func:`braking_distance` and :func:`max_viable_displacement`: the discrete-time
  braking condition for one coordinate with deceleration ``a``, in displacement units
  (the same reasoning as Del Prete 2018, "Joint position and velocity bounds in
  discrete-time acceleration/torque control of robot manipulators", derived here for
  the explicit Euler velocity command);
* :func:`joint_viable_box`: its application to joint position limits;
* :func:`region_deceleration` and :func:`region_viable_rows`: the analogue for a bounded
  coordinate of region A (:class:`~bfr_qp.coordinates.BoundedCoordinates`), whose
  deceleration follows from the joint acceleration limits through its Jacobian row.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import kernel
from .coordinates import BoundedCoordinates
from .exceptions import InvalidParameterError

__all__ = [
    "braking_distance",
    "joint_deceleration",
    "joint_viable_box",
    "max_viable_displacement",
    "region_deceleration",
    "region_viable_rows",
]


def braking_distance(step: np.ndarray | float, c: np.ndarray | float) -> np.ndarray:
    """Distance still covered after a step of length ``step`` by the fastest discrete stop.

    A coordinate that moved by ``step = v dt > 0`` in the last step can reduce its step
    by at most ``c = a dt^2`` per step. The fastest stop moves by ``step - c``,
    ``step - 2c``, ..., the last positive one, then 0: with ``n = floor(step / c)``
    steps left, the distance is ``n step - c n (n + 1) / 2`` (0 for ``step <= 0``).

    Args:
        step: Displacement of the last step towards the bound (``v dt``).
        c: Largest change of displacement per step, ``a dt^2`` (> 0; ``inf``: no limit).

    Returns:
        The braking distance, same shape as the broadcast arguments.

    """
    step = np.asarray(step, dtype=float)
    c = np.asarray(c, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.where(step > 0.0, np.floor(step / c), 0.0)
    n = np.where(np.isfinite(n), n, 0.0)
    c_n = np.where(n > 0.0, c, 0.0)  # n = 0 for c = inf: nothing left to brake
    return np.where(step > 0.0, n * step - c_n * n * (n + 1.0) / 2.0, 0.0)


def max_viable_displacement(d: np.ndarray | float, c: np.ndarray | float) -> np.ndarray:
    """Largest step towards a bound at distance ``d`` after which the coordinate can stop.

    The condition is ``step + braking_distance(step, c) <= d``. Its left side is
    continuous, increasing and piecewise linear in ``step``, with the value
    ``c n (n + 1) / 2`` at ``step = n c``; so with ``n`` the largest integer such that
    ``c n (n + 1) / 2 <= d`` the answer is::

        step_max(d) = d / (n + 1) + c n / 2

    It is ``d`` for ``d < c`` (the plain position bound), never more than ``d``, and
    ``sqrt(2 c d) - c / 2 + O(c)`` far from the bound (the continuous-time
    ``v <= sqrt(2 a d)``, less about half a step). ``c = inf`` (no acceleration limit)
    gives ``d``; ``c = 0`` gives 0 (a coordinate that cannot decelerate may not move
    towards its bound). For ``d < 0`` (already beyond the bound) the result is ``d``.

    Args:
        d: Distance to the bound (``>= 0`` inside).
        c: Largest change of displacement per step, ``a dt^2``, ``>= 0``.

    Returns:
        ``step_max``, same shape as the broadcast arguments.

    Raises:
        InvalidParameterError: ``c`` negative or NaN, or ``d`` NaN.

    """
    d = np.asarray(d, dtype=float)
    c = np.asarray(c, dtype=float)
    if np.any(np.isnan(d)):
        raise InvalidParameterError(f"d must not be NaN, got {d!r}")
    if np.any(~(c >= 0.0)):
        raise InvalidParameterError(f"c (a dt^2) must be >= 0, got {c!r}")
    return _step_max_of(d, c)


_INF = math.inf


@kernel
def _step_max1(d: float, c: float) -> float:
    """``step_max(d, c)`` of one pair of floats (checked: ``d`` not NaN, ``c >= 0``).

    ``n`` is the largest integer with ``c n (n + 1) / 2 <= d``, the root of the quadratic
    rounded down; the answer is ``min(d / (n + 1) + c n / 2, d)``, with the special
    values of :func:`max_viable_displacement`. A kernel (:mod:`bfr_qp.compiled`).
    """
    if d < 0.0 or c == _INF:
        return d
    if not c > 0.0:
        return 0.0
    if d == _INF:
        return d
    root = (math.sqrt(1.0 + 8.0 * d / c) - 1.0) / 2.0
    n = np.floor(root) if root < _INF else 0.0
    step = d / (n + 1.0) + c * n / 2.0
    return step if step < d else d


@kernel
def _step_max(d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """:func:`_step_max1` of each pair of entries of two float arrays of one size (a kernel)."""
    out = np.empty(d.size)
    for i in range(d.size):
        out[i] = _step_max1(d[i], c[i])
    return out


def _step_max_of(d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """:func:`max_viable_displacement` of checked float arrays (no NaN, ``c >= 0``)."""
    d, c = np.broadcast_arrays(d, c)
    flat = _step_max(np.ascontiguousarray(d.ravel()), np.ascontiguousarray(c.ravel()))
    return flat.reshape(d.shape)


@kernel
def _viable_steps(
    x: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    deceleration: np.ndarray,
    dt: float,
    steps: np.ndarray,
) -> bool:
    """``step_max`` towards both bounds of each row, filled into ``steps`` (a kernel).

    Row ``i`` is at ``x_i`` between ``lower_i`` and ``upper_i`` with
    ``c = deceleration_i dt^2``: ``steps[0]`` (shape (2, n)) gets the step towards the
    lower bound (distance ``x - lower``), ``steps[1]`` towards the upper one
    (``upper - x``), ``inf`` where the distance is infinite, negative or NaN (no
    viability row on that side). Returns ``ok``: false when a ``c`` is negative or NaN
    or a distance is NaN (the caller raises). One loop, no temporary arrays.
    """
    ok = True
    for i in range(x.size):
        xi = float(x[i])
        ci = float(deceleration[i]) * dt * dt
        if not ci >= 0.0:
            ok, ci = False, 0.0
        for side, d in ((0, xi - float(lower[i])), (1, float(upper[i]) - xi)):
            if d != d:
                ok = False
            steps[side, i] = _step_max1(d, ci) if 0.0 <= d < _INF else _INF
    return ok


@kernel
def _joint_box(
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    deceleration: np.ndarray,
    dt: float,
    box: np.ndarray,
) -> bool:
    """:func:`joint_viable_box` of float arrays of one size into ``box = [lb; ub]`` (a kernel).

    Returns ``ok``: false when a deceleration is negative or NaN or a distance is NaN.
    """
    ok = _viable_steps(q, lower, upper, deceleration, dt, box)
    for i in range(q.size):
        box[0, i] = -box[0, i]
    return ok


def _raise_bad_steps(d_up: np.ndarray, d_lo: np.ndarray, c: np.ndarray) -> None:
    """Raise what :func:`max_viable_displacement` raises for these distances and ``c``."""
    max_viable_displacement(np.concatenate((d_up, d_lo)), np.concatenate((c, c)))
    raise InvalidParameterError("a distance to a bound is NaN")


def joint_viable_box(
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    acceleration: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Displacement box ``lb <= dq <= ub`` keeping each joint able to stop at its limits.

    ``ub = step_max(q_max - q, a dt^2)`` and ``lb = -step_max(q - q_min, a dt^2)``
    (:func:`max_viable_displacement`). Both contain 0 while ``q`` is within its limits
    and imply them (``q + dq`` stays in ``[q_min, q_max]``). A side already beyond its
    limit gets no viability row (``inf``): the caller's recovery rule applies there.

    Args:
        q: Joint positions of the limited joints.
        lower: Lower limits (``-inf``: none).
        upper: Upper limits (``inf``: none).
        acceleration: Acceleration limits ``a``, ``> 0`` (``inf``: none).
        dt: Step length, s.

    Returns:
        ``(lb, ub)``.

    Raises:
        InvalidParameterError: A NaN position or limit, or a negative or NaN ``a``.

    """
    q, lower, upper, a = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (q, lower, upper, acceleration))
    )
    q, lower, upper, a = (np.ascontiguousarray(x) for x in (q, lower, upper, a))
    box = np.empty((2, q.size))
    ok = _joint_box(q, lower, upper, a, float(dt), box)
    if not ok:
        _raise_bad_steps(upper - q, q - lower, a * dt * dt)
    return box[0], box[1]


def region_deceleration(
    jacobian: np.ndarray,
    acceleration: np.ndarray,
    tracked_jacobian: np.ndarray | None = None,
    share: float = 0.5,
    hold_others: bool | np.ndarray = False,
) -> np.ndarray:
    """Deceleration each bounded coordinate is granted by the joint acceleration limits.

    For the row ``J_k`` of a coordinate, the joint velocity change
    ``dv = -s u`` with ``u = N_A J_k^T`` (``N_A`` the null-space projector of the tracked
    rows, identity without them) changes the coordinate's rate by ``-s |u|^2`` and the
    tracked rates not at all; the largest ``s`` inside the acceleration box
    ``|dv_j| <= a_j dt`` is ``dt / max_j(|u_j| / a_j)``. So the coordinate can be slowed
    at the rate ``alpha_k = |u|^2 / max_j(|u_j| / a_j)`` at the current configuration,
    whatever the tracked rows do (an achievable value, below the optimum of the linear
    program it approximates). The tracked rows' own needs (a nominal that accelerates),
    the change of ``J`` during the stop and other coordinates braking at the same time
    also use acceleration: only the fraction ``share`` of ``alpha_k`` is granted.

    Args:
        jacobian: ``d xi / dq`` of the bounded coordinates, shape (m, nv).
        acceleration: Joint acceleration limits, shape (nv,) (``inf``: unlimited).
        tracked_jacobian: Jacobian of the tracked rows, shape (k, nv), or ``None``.
        share: Fraction of the deceleration granted, in ``(0, 1]``.
        hold_others: Also keep the other coordinates' rates while one brakes (``N_A``
            then projects out the tracked rows and the other rows of ``jacobian``): the
            corner of a region, where several coordinates brake at once, is covered.
            ``True`` for all, or a mask of the coordinates to hold (e.g. those moving
            towards a bound). The ``m`` coordinates that may brake at once (the held
            ones and ``k``) share the acceleration box: each is granted ``1/m`` of its
            value (the mean of ``m`` changes inside the box is inside the box).

    Returns:
        ``share * alpha``, shape (m,), in coordinate units per s^2 (``inf`` when no
        limited joint moves the coordinate but some unlimited one does).

    Raises:
        InvalidParameterError: ``share`` outside ``(0, 1]``.

    """
    J = np.ascontiguousarray(jacobian, dtype=float)
    held = _held_mask(hold_others, J.shape[0])
    return _region_decelerations(J, acceleration, tracked_jacobian, share, held)


def _region_decelerations(
    J: np.ndarray,
    acceleration: np.ndarray,
    tracked_jacobian: np.ndarray | None,
    share: float,
    held: np.ndarray,
) -> np.ndarray:
    """:func:`region_deceleration` of a C-contiguous ``J`` and a boolean mask ``held``.

    One kernel call (:func:`_held_decelerations`); the pseudo-inverse fallback
    (:func:`_pinv_decelerations`) when ``[JA; J_held]`` is close to rank deficient.
    """
    share = _checked_share(share)
    a = np.ascontiguousarray(acceleration, dtype=float)
    JA = _tracked(tracked_jacobian, J.shape[1])
    alpha, ok = _held_decelerations(J, JA, held, a, share)
    return alpha if ok else _pinv_decelerations(J, JA, held, a, share)


def _approach_decelerations(
    coordinates: BoundedCoordinates,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    tracked_jacobian: np.ndarray | None,
    share: float,
) -> np.ndarray:
    """:func:`region_deceleration` holding the coordinates that approach a bound.

    A coordinate approaches a bound when its rate ``feedforward + J velocity`` (the
    previous joint velocity; zeros when unknown) points towards a finite one
    (:func:`_approaching`): one kernel call (:func:`_approaching_decelerations`) for
    :class:`~bfr_qp.qp.RegionLimit`. ``share`` must already be checked, ``velocity`` and
    ``acceleration`` float arrays of shape (nv,).
    """
    J = np.ascontiguousarray(coordinates.jacobian, dtype=float)
    JA = _tracked(tracked_jacobian, J.shape[1])
    args = (velocity, coordinates.feedforward, coordinates.lo, coordinates.hi)
    alpha, ok = _approaching_decelerations(J, JA, acceleration, share, *args)
    if ok:
        return alpha
    return _pinv_decelerations(J, JA, _approaching(J, *args), acceleration, share)


def _pinv_decelerations(
    J: np.ndarray, JA: np.ndarray, held: np.ndarray, a: np.ndarray, share: float
) -> np.ndarray:
    """:func:`region_deceleration` by pseudo-inverses (:func:`_null_space_rows_pinv`)."""
    rows = _held_rows(held)
    U = _null_space_rows_pinv(J, JA if JA.shape[0] else None, rows)
    return _shared(_deceleration_along(U, a), rows, share)


@kernel
def _approaching(
    J: np.ndarray, velocity: np.ndarray, feedforward: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Mask of the coordinates whose rate ``feedforward + J velocity`` points to a finite bound (a kernel)."""
    out = np.empty(J.shape[0], dtype=np.bool_)
    for i in range(J.shape[0]):
        moved = 0.0
        for j in range(J.shape[1]):
            moved += J[i, j] * velocity[j]
        rate = feedforward[i] + moved
        out[i] = (rate > 0.0 and math.isfinite(hi[i])) or (rate < 0.0 and math.isfinite(lo[i]))
    return out


@kernel
def _approaching_decelerations(
    J: np.ndarray,
    JA: np.ndarray,
    a: np.ndarray,
    share: float,
    velocity: np.ndarray,
    feedforward: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, bool]:
    """:func:`_held_decelerations` holding the :func:`_approaching` coordinates (a kernel)."""
    held = _approaching(J, velocity, feedforward, lo, hi)
    return _held_decelerations(J, JA, held, a, share)


def _held_mask(hold_others: bool | np.ndarray | tuple[bool, ...], m: int) -> np.ndarray:
    """The rows held while another brakes, as a boolean mask of shape (m,)."""
    if hold_others is False or hold_others is True:
        return np.full(m, hold_others)
    hold = np.asarray(hold_others, dtype=bool)
    return np.ascontiguousarray(np.broadcast_to(hold, (m,)))


@kernel
def _held_rows(held: np.ndarray) -> np.ndarray:
    """Indices of the rows held while another brakes (none for a single row; a kernel)."""
    if held.size < 2:
        return np.zeros(0, dtype=np.int64)
    return np.nonzero(held)[0]


def _checked_share(share: float) -> float:
    """``share`` as a float in ``(0, 1]``, else :class:`InvalidParameterError`."""
    value = float(share)
    if not (0.0 < value <= 1.0):
        raise InvalidParameterError(f"share must be in (0, 1], got {share!r}")
    return value


_EMPTY_ROWS: dict[int, np.ndarray] = {}


def _tracked(tracked_jacobian: np.ndarray | None, nv: int) -> np.ndarray:
    """The tracked rows as a C-contiguous float array, shape (0, nv) when there are none."""
    if tracked_jacobian is not None:
        JA = np.ascontiguousarray(tracked_jacobian, dtype=float)
        if JA.size:
            return JA
    empty = _EMPTY_ROWS.get(nv)
    if empty is None:
        empty = _EMPTY_ROWS[nv] = np.zeros((0, nv))
    return empty


@kernel
def _deceleration_along(U: np.ndarray, a: np.ndarray) -> np.ndarray:
    """:func:`_deceleration_of` each row ``u`` of ``U`` (a kernel)."""
    out = np.empty(U.shape[0])
    for i in range(U.shape[0]):
        out[i] = _deceleration_of(U[i], a)
    return out


@kernel
def _deceleration_of(u: np.ndarray, a: np.ndarray) -> float:
    """``|u|^2 / max_j(|u_j| / a_j)`` of one row ``u`` (a kernel).

    ``inf`` where only unlimited joints move along ``u``, 0 where ``u = 0``. Loops over
    the entries as floats (``nv`` entries: no temporary arrays when compiled).
    """
    ratio, norm = 0.0, 0.0
    for j in range(u.size):
        uj = float(u[j])
        norm += uj * uj
        r = abs(uj) / float(a[j])
        if r > ratio:
            ratio = r
    return norm / ratio if ratio > 0.0 else (_INF if norm > 0.0 else 0.0)


@kernel
def _minimum(x: float, y: float) -> float:
    """numpy's ``minimum`` of two floats (NaN if either is NaN; a kernel)."""
    return x if (x <= y or x != x) else y


@kernel
def _maximum(x: float, y: float) -> float:
    """numpy's ``maximum`` of two floats (NaN if either is NaN; a kernel)."""
    return x if (x >= y or x != x) else y


@kernel
def _deceleration_of_residuals(W: np.ndarray, a: np.ndarray) -> np.ndarray:
    """:func:`_deceleration_along` of the rows ``u = W_p / |W_p|^2`` (``W_p != 0``; a kernel).

    The scale cancels: ``|u|^2 / max_j(|u_j| / a_j) = 1 / max_j(|W_pj| / a_j)``.
    """
    out = np.empty(W.shape[0])
    for i in range(W.shape[0]):
        ratio = 0.0
        for j in range(W.shape[1]):
            r = abs(float(W[i, j])) / float(a[j])
            if r > ratio:
                ratio = r
        out[i] = 1.0 / ratio if ratio > 0.0 else _INF
    return out


@kernel
def _shared(alpha: np.ndarray, held: np.ndarray, share: float) -> np.ndarray:
    """``alpha`` times each coordinate's share of the acceleration box (a kernel).

    The ``m`` coordinates braking at once (the ``h`` held ones and the one braking)
    share the box: the mean of their ``m`` braking changes ``dv_k`` is in the box (it
    is convex), so each gets ``1/m``: ``share / h`` for a held one, ``share / (1 + h)``
    for one not held; ``share`` when none is held.
    """
    h = held.size
    out = np.empty(alpha.size)
    scale = share / (1.0 + h) if h else share
    for i in range(alpha.size):
        out[i] = alpha[i] * scale
    for r in range(h):
        i = held[r]
        out[i] = alpha[i] * (share / h)
    return out


_RCOND = 1e-10
"""Relative cut-off of the singular values in the projections (``pinv(rcond=1e-10)``)."""

_GRAM_LIMIT = 1e4
"""Largest ``trace(G) trace(G^{-1})`` (``G = M M^T``) for which the Cholesky solve is used.

It bounds ``cond(G) = cond(M)^2`` from above, so below it the pseudo-inverses keep every
singular value (they cut those under ``1e-10`` of the largest) and the normal equations
lose about ``1e-12`` relative at most (the shipped scenarios stay below 400); above it
(rows close to dependent, e.g. near a singular configuration, or of very different
lengths) :func:`_null_space_rows_pinv` is used."""


@kernel
def _held_decelerations(
    J: np.ndarray, JA: np.ndarray, held: np.ndarray, a: np.ndarray, share: float
) -> tuple[np.ndarray, bool]:
    """:func:`region_deceleration` by one factorisation; ``ok`` false: use the fallback (a kernel).

    ``u_k = J_k - (J_k H_k^+) H_k`` with ``H_k = [JA; J_held]`` without row ``k``. With
    ``M = [JA; J_held]``, its Gram matrix ``G = M M^T = L L^T`` and the orthonormal rows
    ``Y = L^{-1} M`` (:func:`_orthonormal_rows`), ``W = G^{-1} M = L^{-T} Y`` gives
    every row at once (docs/theory.md, section 9): a row ``k`` not held is projected
    off the row space of ``M``, ``u_k = J_k - (J_k Y^T) Y``; a held one, row ``p`` of
    ``M``, is its residual against the other rows of ``M``, ``u_k = W_p / (G^{-1})_pp``
    (``W_p`` is orthogonal to the other rows, ``W_p J_k^T = 1`` and
    ``|W_p|^2 = (G^{-1})_pp`` as ``W W^T = G^{-1}``). When ``G`` is not safely positive
    definite ``ok`` is false and the caller takes the pseudo-inverse of each ``H_k``
    (:func:`_null_space_rows_pinv`).
    """
    rows = _held_rows(held)
    h = rows.size
    if not JA.shape[0] and not h:
        return _shared(_deceleration_along(J, a), rows, share), True
    Y, Linv, ok = _orthonormal_rows(_stacked_rows(JA, J, rows))
    if not ok:
        return np.empty(0), False
    W = _lower_transposed_times(Linv, JA.shape[0], Y)  # the held rows of G^-1 M
    residual = _deceleration_of_residuals(W, a)
    if h == J.shape[0]:  # every row held
        return _shared(residual, rows, share), True
    alpha = _deceleration_along(_projected_off(J, Y), a)
    for p in range(h):
        alpha[rows[p]] = residual[p]
    return _shared(alpha, rows, share), True


@kernel
def _stacked_rows(JA: np.ndarray, J: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``M = [JA; J[rows]]`` (a kernel; one array filled row by row)."""
    k, n = JA.shape
    M = np.empty((k + rows.size, n))
    for i in range(k):
        for j in range(n):
            M[i, j] = JA[i, j]
    for p in range(rows.size):
        for j in range(n):
            M[k + p, j] = J[rows[p], j]
    return M


@kernel
def _orthonormal_rows(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(Y, L^{-1}, ok)``: ``Y = L^{-1} M`` with ``G = M M^T = L L^T`` (Cholesky; a kernel).

    The rows of ``Y`` are orthonormal and span those of ``M``; ``G^{-1} M = L^{-T} Y``.
    ``ok`` is false (and the arrays meaningless) when the rows of ``M`` are close to
    dependent: a pivot ``L_pp^2`` (the squared distance of row ``p`` to the span of
    the rows before it) is not positive or below ``G_pp / _GRAM_LIMIT`` (this catches
    rank deficiency), or ``trace(G) trace(G^{-1})`` exceeds :data:`_GRAM_LIMIT`
    (``trace(G^{-1}) = |L^{-1}|^2``). NaN also gives ``ok`` false. The factorisation
    and ``L^{-1}`` of the few rows are written out (no LAPACK call).
    """
    L = _gram(M)  # G, factorised in place: L's lower triangle replaces G's (read first)
    p = L.shape[0]
    trace = 0.0
    for j in range(p):
        g = float(L[j, j])
        trace += g
        pivot = g
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not (pivot > 0.0 and pivot * _GRAM_LIMIT >= g):
            return M, L, False
        L[j, j] = math.sqrt(pivot)
        for i in range(j + 1, p):
            t = float(L[i, j])
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    Linv = np.zeros((p, p))
    inverse_trace = 0.0  # trace(G^-1) = |L^-1|^2
    for i in range(p):
        Linv[i, i] = 1.0 / L[i, i]
        inverse_trace += Linv[i, i] * Linv[i, i]
        for j in range(i):
            t = 0.0
            for k in range(j, i):
                t += L[i, k] * Linv[k, j]
            Linv[i, j] = -t / L[i, i]
            inverse_trace += Linv[i, j] * Linv[i, j]
    if trace * inverse_trace <= _GRAM_LIMIT:
        return _lower_times(Linv, M), Linv, True
    return M, L, False


# The small products of the Gram kernels, as loops over the few rows (numba's ``dot``
# calls BLAS, which costs more than these sums on a 2-by-7 or 7-by-7 matrix).


@kernel
def _gram(M: np.ndarray) -> np.ndarray:
    """``M M^T`` (a kernel; each entry summed over the columns in order, symmetric)."""
    p, n = M.shape
    G = np.empty((p, p))
    for i in range(p):
        for j in range(i + 1):
            t = 0.0
            for k in range(n):
                t += M[i, k] * M[j, k]
            G[i, j] = t
            G[j, i] = t
    return G


@kernel
def _lower_times(L: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``L M`` for a lower-triangular ``L`` (a kernel; the zeros above its diagonal skipped)."""
    p, n = M.shape
    out = np.empty((p, n))
    for i in range(p):
        for j in range(n):
            t = 0.0
            for k in range(i + 1):
                t += L[i, k] * M[k, j]
            out[i, j] = t
    return out


@kernel
def _lower_transposed_times(L: np.ndarray, first: int, Y: np.ndarray) -> np.ndarray:
    """``L[:, first:]^T Y`` for a lower-triangular ``L`` (a kernel; its zeros skipped)."""
    p, n = Y.shape
    out = np.empty((p - first, n))
    for i in range(first, p):
        for j in range(n):
            t = 0.0
            for k in range(i, p):
                t += L[k, i] * Y[k, j]
            out[i - first, j] = t
    return out


@kernel
def _projected_off(J: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``J - (J Y^T) Y``: the rows of ``J`` less their part in the span of ``Y``'s orthonormal rows (a kernel)."""
    m, n = J.shape
    p = Y.shape[0]
    C = np.empty((m, p))
    for i in range(m):
        for r in range(p):
            t = 0.0
            for k in range(n):
                t += J[i, k] * Y[r, k]
            C[i, r] = t
    out = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            t = 0.0
            for r in range(p):
                t += C[i, r] * Y[r, j]
            out[i, j] = J[i, j] - t
    return out


def _null_space_rows_pinv(J: np.ndarray, JA: np.ndarray | None, held: np.ndarray) -> np.ndarray:
    """The rows ``u_k`` of :func:`_held_decelerations` by pseudo-inverses (``rcond`` :data:`_RCOND`), rank deficiency included.

    The pseudo-inverses of the ``H_k`` of one shape are computed as one stack (``pinv``
    of a stack is, matrix by matrix, the ``pinv`` of each).
    """
    m = J.shape[0]
    hold = np.zeros(m, dtype=bool)
    hold[held] = True
    stacks: list[np.ndarray] = []
    for k in range(m):
        others = hold.copy()
        others[k] = False
        rows = J[others]
        stacks.append(rows if JA is None else np.concatenate((JA, rows)))
    groups: dict[tuple[int, ...], list[int]] = {}
    for k, rows in enumerate(stacks):
        groups.setdefault(rows.shape, []).append(k)
    U = J.copy()
    for shape, ks in groups.items():
        if shape[0] == 0:
            continue  # nothing held: J_k itself
        pinvs = np.linalg.pinv(np.stack([stacks[k] for k in ks]), rcond=_RCOND)
        for P, k in zip(pinvs, ks):
            U[k] = J[k] - (J[k] @ P) @ stacks[k]
    return U


def joint_deceleration(
    acceleration: np.ndarray,
    tracked_jacobian: np.ndarray | None = None,
    share: float = 0.5,
) -> np.ndarray:
    """Deceleration each joint is granted for its viability condition.

    Without tracked rows a joint can use its whole limit ``a_j`` (the condition of
    :func:`joint_viable_box` is then exact). Hard tracked rows make the joints brake
    together: joint ``j`` can only be slowed along ``N_A e_j``, which
    :func:`region_deceleration` turns into a deceleration (at most ``a_j``); as for a
    region coordinate, only the fraction ``share`` of it is counted on.

    Args:
        acceleration: Joint acceleration limits, shape (nv,) (``inf``: unlimited).
        tracked_jacobian: Jacobian of the hard tracked rows, shape (k, nv), or ``None``.
        share: Fraction in ``(0, 1]`` granted when there are tracked rows.

    Returns:
        Shape (nv,).

    """
    a = np.ascontiguousarray(acceleration, dtype=float)
    JA = _tracked(tracked_jacobian, a.size)
    if not JA.shape[0]:
        return a.copy()
    share = _checked_share(share)
    alpha, ok = _joint_decelerations(JA, a, share)
    if ok:
        return alpha
    N = _null_space_rows_pinv(np.eye(a.size), JA, np.zeros(0, dtype=np.int64))
    return _capped_along(N, a, share)


@kernel
def _capped_along(N: np.ndarray, a: np.ndarray, share: float) -> np.ndarray:
    """``min(share |u_j|^2 / max_i(|u_ji| / a_i), a_j)`` for the rows ``u_j`` of ``N`` (a kernel)."""
    out = np.empty(N.shape[0])
    for j in range(N.shape[0]):
        out[j] = _minimum(share * _deceleration_of(N[j], a), float(a[j]))
    return out


@kernel
def _joint_decelerations(JA: np.ndarray, a: np.ndarray, share: float) -> tuple[np.ndarray, bool]:
    """:func:`joint_deceleration` by one Gram solve; ``ok`` false: use the fallback (a kernel).

    The rows ``N_A e_j`` of ``N_A = I - JA^T (JA JA^T)^{-1} JA = I - Y^T Y`` (symmetric;
    ``Y`` the orthonormal rows of :func:`_orthonormal_rows`). Their squared norms are
    ``N_jj``, but summed from the entries they keep more digits near 0.
    """
    Y, _, ok = _orthonormal_rows(JA)
    if not ok:
        return np.empty(0), False
    return _capped_along(_null_space_projector(Y), a, share), True


@kernel
def _null_space_projector(Y: np.ndarray) -> np.ndarray:
    """``I - Y^T Y`` for orthonormal rows ``Y`` (a kernel; symmetric, summed over the rows).

    ``Y^T Y`` is the Gram matrix of ``Y``'s columns (:func:`_gram`), turned into
    ``I - Y^T Y`` in place.
    """
    N = _gram(Y.T)
    for i in range(N.shape[0]):
        for j in range(N.shape[1]):
            N[i, j] = (1.0 if i == j else 0.0) - N[i, j]
    return N


@kernel
def _bound_motion(now: float, nxt: float, rate: float, dt: float) -> float:
    """A bound's motion over the step: ``next - now`` if known, else ``rate dt`` (a kernel).

    0 where the bound or its motion is infinite (``next - now`` only where they differ:
    never ``inf - inf``).
    """
    move = nxt - now if nxt != now else rate * dt
    return move if math.isfinite(now) and math.isfinite(move) else 0.0


def region_viable_rows(
    coordinates: BoundedCoordinates,
    deceleration: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Largest displacements of each bounded coordinate towards its bounds over the step.

    The coordinate moves by ``J dq + f dt`` over the step (``f`` its feedforward rate).
    A bound ``hi`` moving from ``hi`` to ``hi_next`` is taken to keep that rate,
    ``hi_dot = (hi_next - hi) / dt`` (``hi_rate`` of the coordinates when
    ``hi_next = hi`` is all the caller gave); relative to it the coordinate is a point at
    distance ``hi - xi`` whose step can change by at most ``c = alpha dt^2`` per step. The
    condition of :func:`max_viable_displacement` on the relative motion gives::

        J dq + f dt <= step_max(hi - xi, alpha dt^2) + (hi_next - hi)
        J dq + f dt >= -step_max(xi - lo, alpha dt^2) + (lo_next - lo)

    Args:
        coordinates: Bounded coordinates at the current ``(q, t)``.
        deceleration: Deceleration granted to each coordinate (:func:`region_deceleration`).
        dt: Step length, s.

    Returns:
        ``(down, up)``: the allowed coordinate displacement ``J dq + f dt`` lies in
        ``[down, up]``; ``inf`` / ``-inf`` where the bound is infinite or already
        crossed (the region rows' recovery rule applies there).

    """
    rows = _checked_viable_rows(coordinates, deceleration, dt)
    return rows[0], rows[1]


def _checked_viable_rows(
    coordinates: BoundedCoordinates, deceleration: np.ndarray, dt: float
) -> np.ndarray:
    """``[down; up]`` of :func:`region_viable_rows`, shape (2, m): one kernel call (:func:`_viable_rows`).

    Raises:
        InvalidParameterError: A negative or NaN deceleration.

    """
    x = coordinates.value
    args = (x, coordinates.lo, coordinates.hi, coordinates.lo_next, coordinates.hi_next)
    rates = (coordinates.lo_rate, coordinates.hi_rate)
    alpha = np.ascontiguousarray(deceleration, dtype=float)
    rows, ok = _viable_rows(*args, *rates, alpha, float(dt))
    if not ok:
        _raise_bad_steps(coordinates.hi - x, x - coordinates.lo, alpha * dt * dt)
    return rows


@kernel
def _viable_rows(
    value: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    lo_next: np.ndarray,
    hi_next: np.ndarray,
    lo_rate: np.ndarray,
    hi_rate: np.ndarray,
    alpha: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, bool]:
    """``([down; up], ok)`` of :func:`region_viable_rows` (a kernel; ``ok`` as :func:`_viable_steps`)."""
    rows = np.empty((2, value.size))
    ok = _viable_steps(value, lo, hi, alpha, dt, rows)
    for i in range(value.size):
        rows[0, i] = -rows[0, i] + _bound_motion(lo[i], lo_next[i], lo_rate[i], dt)
        rows[1, i] = rows[1, i] + _bound_motion(hi[i], hi_next[i], hi_rate[i], dt)
    return rows, ok
