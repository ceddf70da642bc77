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

import numpy as np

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


def _steps(d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Largest integer ``n >= 0`` with ``c n (n + 1) / 2 <= d`` (``d >= 0``, ``c > 0``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.floor((np.sqrt(1.0 + 8.0 * d / c) - 1.0) / 2.0)
    return np.where(np.isfinite(n), np.maximum(n, 0.0), 0.0)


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


def _step_max(d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """:func:`max_viable_displacement` of checked float arrays (no NaN, ``c >= 0``)."""
    dd = np.maximum(d, 0.0)
    positive = c > 0.0
    infinite = np.isinf(c)
    c_safe = np.where(positive & ~infinite, c, 1.0)
    n = _steps(dd, c_safe)
    out = dd / (n + 1.0) + c_safe * n / 2.0
    out = np.where(infinite, dd, out)
    out = np.where(positive, out, 0.0)
    return np.where(d < 0.0, d, np.minimum(out, dd))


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
    c = np.asarray(acceleration, dtype=float) * dt * dt
    d_up = np.asarray(upper, dtype=float) - q
    d_lo = q - np.asarray(lower, dtype=float)
    if np.isnan(d_up.sum() + d_lo.sum()) or not (c >= 0.0).all():
        max_viable_displacement(np.concatenate((d_up, d_lo)), c)  # raises with the reason
    # Both sides in one evaluation (the same numbers as two).
    n = d_up.size
    d = np.concatenate((d_up, d_lo))
    ok = np.isfinite(d) & (d >= 0.0)
    with np.errstate(invalid="ignore"):
        step = _step_max(d, np.concatenate((c, c)))
    return np.where(ok[n:], -step[n:], -np.inf), np.where(ok[:n], step[:n], np.inf)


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
    if not (0.0 < float(share) <= 1.0):
        raise InvalidParameterError(f"share must be in (0, 1], got {share!r}")
    J = np.asarray(jacobian, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    JA = None
    if tracked_jacobian is not None and np.asarray(tracked_jacobian).size:
        JA = np.asarray(tracked_jacobian, dtype=float)
    hold = np.broadcast_to(np.asarray(hold_others, dtype=bool), (J.shape[0],))
    if J.shape[0] > 1 and hold.any():
        # Coordinate k brakes while the tracked rows and the other held coordinates keep
        # their rates (a corner of the region: several may have to brake at once).
        U = _held_null_space_rows(J, JA, hold)
    elif JA is not None:
        # u = N_A J_k^T for every k at once: J - (J JA^+) JA.
        U = J - _row_space_part(J, JA)
    else:
        U = J
    norm_sq = np.einsum("ij,ij->i", U, U)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.max(np.abs(U) / a, axis=1) if U.shape[1] else np.zeros(U.shape[0])
        alpha = np.where(ratio > 0.0, norm_sq / ratio, np.where(norm_sq > 0.0, np.inf, 0.0))
    if J.shape[0] > 1 and hold.any():
        # The m coordinates braking at once share the acceleration box: the mean of
        # their m braking changes dv_k is in the box (it is convex), so each gets 1/m.
        alpha = alpha / (1.0 + hold.sum() - hold)
    return float(share) * alpha


_RCOND = 1e-10
"""Relative cut-off of the singular values in the projections (``pinv(rcond=1e-10)``)."""


def _row_space_part(J: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``(J H^+) H``: the part of each row of ``J`` in the row space of ``H``."""
    return (J @ np.linalg.pinv(H, rcond=_RCOND)) @ H


def _held_null_space_rows(J: np.ndarray, JA: np.ndarray | None, hold: np.ndarray) -> np.ndarray:
    """Row ``k``: ``J_k - (J_k H_k^+) H_k`` with ``H_k = [JA; J_others(k)]``.

    ``others(k)`` are the held rows but ``k``. The pseudo-inverses of the ``H_k`` of one
    shape are computed as one stack (``pinv`` of a stack is, matrix by matrix, the
    ``pinv`` of each, to the bit), so a region with ``m`` coordinates takes one or two
    ``pinv`` calls instead of ``m``.
    """
    m = J.shape[0]
    held = []
    for k in range(m):
        others = hold.copy()
        others[k] = False
        rows = J[others]
        held.append(rows if JA is None else np.vstack([JA, rows]))
    groups: dict[tuple[int, ...], list[int]] = {}
    for k, rows in enumerate(held):
        groups.setdefault(rows.shape, []).append(k)
    U = J.copy()
    for shape, ks in groups.items():
        if shape[0] == 0:
            continue  # nothing held: J_k itself
        pinvs = np.linalg.pinv(np.stack([held[k] for k in ks]), rcond=_RCOND)
        for P, k in zip(pinvs, ks):
            U[k] = J[k] - (J[k] @ P) @ held[k]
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
    if tracked_jacobian is None or not np.asarray(tracked_jacobian).size:
        return a.copy()
    alpha = region_deceleration(np.eye(a.size), a, tracked_jacobian, share)
    return np.minimum(alpha, a)


def _bound_motion(now: np.ndarray, nxt: np.ndarray, rate: np.ndarray, dt: float) -> np.ndarray:
    """A bound's motion over the step: ``next - now`` if known, else ``rate dt`` (0 if infinite)."""
    with np.errstate(invalid="ignore"):
        move = np.where(nxt != now, nxt - now, rate * dt)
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
    c = np.asarray(deceleration, dtype=float) * dt * dt
    x = coordinates.value
    m = x.size
    with np.errstate(invalid="ignore"):
        move_hi = _bound_motion(coordinates.hi, coordinates.hi_next, coordinates.hi_rate, dt)
        move_lo = _bound_motion(coordinates.lo, coordinates.lo_next, coordinates.lo_rate, dt)
        # Both sides in one evaluation (the same numbers as two).
        d = np.concatenate((coordinates.hi - x, x - coordinates.lo))
        ok = np.isfinite(d) & (d >= 0.0)
        cc = np.concatenate((c, c))
        if not (cc >= 0.0).all():
            max_viable_displacement(d, cc)  # raises with the reason
        step = _step_max(np.where(ok, d, 0.0), cc)
        up = np.where(ok[:m], step[:m] + move_hi, np.inf)
        down = np.where(ok[m:], -step[m:] + move_lo, -np.inf)
    return down, up
