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

import functools
import math

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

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
    return _step_max(d, c)


_INF = math.inf


def _step_maxes(ds: list[float], cs: list[float], beyond: float | None = None) -> list[float]:
    """``step_max(d, c)`` of each pair of Python floats (checked: ``d`` not NaN, ``c >= 0``).

    ``n`` is the largest integer with ``c n (n + 1) / 2 <= d``, the root of the quadratic
    rounded down; the answer is ``min(d / (n + 1) + c n / 2, d)``, with the special
    values of :func:`max_viable_displacement`. With ``beyond`` given, a distance that is
    negative or infinite (a crossed or absent bound: no viability row) gives ``beyond``
    instead. Python floats in one loop: the viability rows apply it to a few
    coordinates per step, where this is several times faster than numpy's small-array
    operations (the numbers are the same IEEE operations).
    """
    sqrt, floor = math.sqrt, math.floor
    out = []
    for d, c in zip(ds, cs):
        if beyond is not None and not 0.0 <= d < _INF:
            out.append(beyond)
        elif d < 0.0 or c == _INF:
            out.append(d)
        elif not c > 0.0:
            out.append(0.0)
        elif d == _INF:
            out.append(d)
        else:
            root = (sqrt(1.0 + 8.0 * d / c) - 1.0) / 2.0
            n = float(floor(root)) if root < _INF else 0.0
            step = d / (n + 1.0) + c * n / 2.0
            out.append(step if step < d else d)
    return out


def _step_max(d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """:func:`max_viable_displacement` of checked float arrays (no NaN, ``c >= 0``)."""
    d, c = np.broadcast_arrays(d, c)
    return np.array(_step_maxes(d.ravel().tolist(), c.ravel().tolist()), dtype=float).reshape(
        d.shape
    )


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

    """
    d_up = np.asarray(upper, dtype=float) - q
    d_lo = q - np.asarray(lower, dtype=float)
    lo_steps, up_steps = _viable_steps(d_up, d_lo, acceleration, dt, nan_raises=True)
    return np.array([-x for x in lo_steps]), np.array(up_steps)


def _viable_steps(
    d_up: np.ndarray,
    d_lo: np.ndarray,
    deceleration: np.ndarray | list[float],
    dt: float,
    nan_raises: bool,
) -> tuple[list[float], list[float]]:
    """``step_max`` of the distances to both bounds of each row, ``c = deceleration dt^2``.

    Returns ``(lo_steps, up_steps)``, ``inf`` where the distance is infinite, negative
    (no viability row on that side) or, unless ``nan_raises``, NaN; raises as
    :func:`max_viable_displacement` for a negative or NaN ``c`` (and a NaN distance
    with ``nan_raises``).
    """
    if not isinstance(deceleration, list):
        deceleration = np.asarray(deceleration, dtype=float).tolist()
    cs = [x * dt * dt for x in deceleration]
    ups, los = d_up.tolist(), d_lo.tolist()
    total = sum(cs)  # NaN if any is
    if not (min(cs, default=0.0) >= 0.0 and total == total) or (
        nan_raises and math.isnan(sum(ups) + sum(los))
    ):
        max_viable_displacement(np.concatenate((d_up, d_lo)), np.array(cs + cs))  # raises
    return _step_maxes(los, cs, _INF), _step_maxes(ups, cs, _INF)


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
    return np.array(
        _region_decelerations(jacobian, acceleration, tracked_jacobian, share, hold_others)
    )


def _region_decelerations(
    jacobian: np.ndarray,
    acceleration: np.ndarray,
    tracked_jacobian: np.ndarray | None,
    share: float,
    hold_others: bool | np.ndarray | tuple[bool, ...],
) -> list[float]:
    """:func:`region_deceleration` as a list of Python floats (what the region rows read)."""
    share = _checked_share(share)
    J = np.asarray(jacobian, dtype=float)
    m = J.shape[0]
    held = _held_rows(hold_others, m)
    alpha = _decelerations(J, _tracked(tracked_jacobian), held, np.asarray(acceleration, float))
    h = held.size
    if not h:
        return [share * x for x in alpha]
    # The m coordinates braking at once share the acceleration box: the mean of
    # their m braking changes dv_k is in the box (it is convex), so each gets 1/m.
    shares = [share / (1.0 + h)] * m
    for k in held.tolist():
        shares[k] = share / h
    return [s * x for s, x in zip(shares, alpha)]


_NONE_HELD = np.zeros(0, dtype=int)
_NONE_HELD.setflags(write=False)


def _held_rows(hold_others: bool | np.ndarray | tuple[bool, ...], m: int) -> np.ndarray:
    """Indices of the rows held while another brakes (none for a single row)."""
    if m < 2 or hold_others is False:
        return _NONE_HELD
    if hold_others is True:
        return np.arange(m)
    hold = np.asarray(hold_others, dtype=bool)
    if hold.shape != (m,):
        hold = np.broadcast_to(hold, (m,))
    return hold.nonzero()[0]


def _checked_share(share: float) -> float:
    """``share`` as a float in ``(0, 1]``, else :class:`InvalidParameterError`."""
    value = float(share)
    if not (0.0 < value <= 1.0):
        raise InvalidParameterError(f"share must be in (0, 1], got {share!r}")
    return value


def _tracked(tracked_jacobian: np.ndarray | None) -> np.ndarray | None:
    """The tracked rows as a float array, ``None`` when there are none."""
    if tracked_jacobian is None:
        return None
    JA = np.asarray(tracked_jacobian, dtype=float)
    return JA if JA.size else None


def _deceleration_along(U: np.ndarray, a: np.ndarray) -> list[float]:
    """``|u|^2 / max_j(|u_j| / a_j)`` for each row ``u`` of ``U``.

    ``inf`` where only unlimited joints move along ``u``, 0 where ``u = 0``. The
    reductions run on Python floats (faster than numpy's for a few rows of ``nv``).
    """
    if not U.shape[1]:
        return [0.0] * U.shape[0]
    ratios = map(max, (np.abs(U) / a).tolist())
    norms = map(sum, (U * U).tolist())
    return [n / r if r > 0.0 else (_INF if n > 0.0 else 0.0) for n, r in zip(norms, ratios)]


def _deceleration_of_residuals(W: np.ndarray, a: np.ndarray, first: int) -> list[float]:
    """:func:`_deceleration_along` of the rows ``u = W_p / |W_p|^2``, ``p >= first`` (``W_p != 0``).

    The scale cancels: ``|u|^2 / max_j(|u_j| / a_j) = 1 / max_j(|W_pj| / a_j)``.
    """
    ratios = map(max, (np.abs(W) / a)[first:].tolist())  # whole W: one contiguous pass
    return [1.0 / r if r > 0.0 else _INF for r in ratios]


_RCOND = 1e-10
"""Relative cut-off of the singular values in the projections (``pinv(rcond=1e-10)``)."""

_GRAM_LIMIT = 1e4
"""Largest ``trace(G) trace(G^{-1})`` (``G = M M^T``) for which the Cholesky solve is used.

It bounds ``cond(G) = cond(M)^2`` from above, so below it the pseudo-inverses keep every
singular value (they cut those under ``1e-10`` of the largest) and the normal equations
lose about ``1e-12`` relative at most (the shipped scenarios stay below 400); above it
(rows close to dependent, e.g. near a singular configuration, or of very different
lengths) :func:`_null_space_rows_pinv` is used."""


def _decelerations(
    J: np.ndarray, JA: np.ndarray | None, held: np.ndarray, a: np.ndarray
) -> list[float]:
    """``|u_k|^2 / max_j(|u_kj| / a_j)`` with ``u_k = J_k - (J_k H_k^+) H_k``.

    ``H_k = [JA; J_held]`` without row ``k``. With ``M = [JA; J_held]`` and its Gram
    matrix ``G = M M^T``, one Cholesky solve ``W = G^{-1} M`` gives every row at once
    (docs/theory.md, section 9): a row ``k`` not held is projected on the row space of
    ``M``, ``u_k = J_k - (J_k M^T) W``; a held one, row ``p`` of ``M``, is its residual
    against the other rows of ``M``, ``u_k = W_p / (G^{-1})_pp`` (``W_p`` is orthogonal
    to the other rows, ``W_p J_k^T = 1`` and ``|W_p|^2 = (G^{-1})_pp`` as
    ``W W^T = G^{-1}``). When ``G`` is not safely positive definite
    (:func:`_gram_solve`) the pseudo-inverse of each ``H_k`` is used instead
    (:func:`_null_space_rows_pinv`).
    """
    m, h = J.shape[0], held.size
    if JA is None:
        if not h:
            return _deceleration_along(J, a)
        M = J if h == m else J[held]
    elif h:
        M = np.concatenate((JA, J if h == m else J[held]))
    else:
        M = JA
    W = _gram_solve(M)
    if W is None:
        return _deceleration_along(_null_space_rows_pinv(J, JA, held), a)
    first = M.shape[0] - h  # the held rows of M
    if h == m:  # every row held
        return _deceleration_of_residuals(W, a, first)
    alpha = _deceleration_along(J - J.dot(M.T).dot(W), a)
    for k, value in zip(held.tolist(), _deceleration_of_residuals(W, a, first)):
        alpha[k] = value
    return alpha


def _gram_solve(M: np.ndarray) -> np.ndarray | None:
    """``W = G^{-1} M`` with ``G = M M^T``, by one Cholesky solve ``G = R^T R``.

    ``None`` when the rows of ``M`` are close to dependent: the factorisation fails, a
    pivot ``R_pp^2`` (the squared distance of row ``p`` to the span of the rows before
    it) is below ``G_pp / _GRAM_LIMIT`` (this catches rank deficiency, where ``W`` is
    not reliable), or ``trace(G) trace(G^{-1})`` exceeds :data:`_GRAM_LIMIT`
    (``trace(G^{-1}) = |W|^2`` as ``W W^T = G^{-1}``). NaN also gives ``None``.
    """
    G = M.dot(M.T)
    R, W, info = _dposv(G, M)
    if info:
        return None
    diagonal = G.diagonal().tolist()
    pivots = [r * r * _GRAM_LIMIT >= g for r, g in zip(R.diagonal().tolist(), diagonal)]
    if all(pivots):
        w = W.ravel("K")  # a view of the (Fortran-ordered) solution: no copy as in vdot
        if sum(diagonal) * float(w.dot(w)) <= _GRAM_LIMIT:
            return W
    return None


def _null_space_rows_pinv(J: np.ndarray, JA: np.ndarray | None, held: np.ndarray) -> np.ndarray:
    """The rows ``u_k`` of :func:`_decelerations` by pseudo-inverses (``rcond`` :data:`_RCOND`), rank deficiency included.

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
    a = np.asarray(acceleration, dtype=float)
    JA = _tracked(tracked_jacobian)
    if JA is None:
        return a.copy()
    share = _checked_share(share)
    # The rows N_A e_j of N_A = I - JA^T (JA JA^T)^{-1} JA (symmetric). Their squared
    # norms are N_jj, but summed from the entries they keep more digits near 0.
    W = _gram_solve(JA)
    eye = _identity(a.size)
    N = _null_space_rows_pinv(eye, JA, _NONE_HELD) if W is None else eye - JA.T.dot(W)
    alpha = _deceleration_along(N, a)
    return np.array([min(share * x, y) for x, y in zip(alpha, a.tolist())])


@functools.lru_cache(maxsize=8)
def _identity(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


def _bound_motion(
    now: np.ndarray, nxt: np.ndarray, rate: np.ndarray, dt: float
) -> np.ndarray | None:
    """A bound's motion over the step: ``next - now`` if known, else ``rate dt`` (0 if infinite).

    ``None`` for a bound that does not move (``next is now``, rate 0).
    """
    if nxt is now and not any(rate.tolist()):
        return None  # a constant bound (the usual case)
    move = rate * dt
    # next - now only where they differ: never inf - inf.
    np.subtract(nxt, now, out=move, where=nxt != now)
    return np.where(np.isfinite(now) & np.isfinite(move), move, 0.0)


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
    down, up = _region_caps(coordinates, np.asarray(deceleration, dtype=float).tolist(), dt)
    return np.array(down), np.array(up)


def _region_caps(
    coordinates: BoundedCoordinates, deceleration: list[float], dt: float
) -> tuple[list[float], list[float]]:
    """:func:`region_viable_rows` as lists of Python floats (what the region rows read)."""
    x = coordinates.value
    lo_steps, up_steps = _viable_steps(
        coordinates.hi - x, x - coordinates.lo, deceleration, dt, nan_raises=False
    )
    down = [-v for v in lo_steps]
    move = _bound_motion(coordinates.hi, coordinates.hi_next, coordinates.hi_rate, dt)
    if move is not None:
        up_steps = [v + w for v, w in zip(up_steps, move.tolist())]
    move = _bound_motion(coordinates.lo, coordinates.lo_next, coordinates.lo_rate, dt)
    if move is not None:
        down = [v + w for v, w in zip(down, move.tolist())]
    return down, up_steps
