"""Distances between robot geoms and obstacle geoms, with their Jacobians.

One implementation of the distance query, used by the clearance objective
(:class:`~bfr_qp.objectives.ClearanceObjective`) and the clearance metrics
(:mod:`bfr_qp.clearance_metrics`). Distances are MuJoCo's own,
``mujoco.mj_geomDistance`` (signed: negative when the geoms overlap), which also gives
the witness points ``p1`` on the first geom and ``p2`` on the second. Their difference
is ``p2 - p1 = d n`` with ``n`` the unit direction from the first geom to the second
(for ``d < 0`` the points are swapped by the penetration, and ``(p2 - p1) / d`` is still
that direction). With ``J1``, ``J2`` the translational Jacobians (``mujoco.mj_jac``) of
the witness points on their bodies, the distance changes at the rate

    d(d)/dt = n^T (J2 - J1) qdot,     grad d = (J2 - J1)^T n.

(The witness points slide on the surfaces as ``q`` changes, but that motion is tangent
to both surfaces at the closest points, so it does not change ``d`` to first order.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from .._validation import as_positive_float
from ..compiled import kernel
from ..exceptions import InvalidModelError, InvalidParameterError

#: ``distmax`` of :class:`GeomDistances` when no influence distance is given, m.
FAR = 10.0


def geom_ids(model: mujoco.MjModel, geoms: Iterable[str | int], name: str) -> list[int]:
    """Geom ids of ``geoms`` (names or ids), checked against ``model``.

    Raises:
        InvalidModelError: An unknown geom name or an id out of range (names ``name``).

    """
    ids = []
    for g in geoms:
        if isinstance(g, str):
            k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            if k < 0:
                raise InvalidModelError(f"{name}: {g!r} is not a geom of the model")
        elif isinstance(g, (int, np.integer)) and not isinstance(g, bool) and 0 <= g < model.ngeom:
            k = int(g)
        else:
            raise InvalidModelError(f"{name}: {g!r} is neither a geom name nor a geom id")
        ids.append(int(k))
    return ids


def body_geoms(model: mujoco.MjModel, bodies: Iterable[str]) -> list[int]:
    """Ids of every geom attached to the named bodies, in model order.

    Raises:
        InvalidModelError: An unknown body name (the message lists the bodies).

    """
    out: list[int] = []
    for b in bodies:
        k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) if isinstance(b, str) else -1
        if k < 0:
            names = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)
            ]
            raise InvalidModelError(f"body {b!r} is not a body of the model; available: {names}")
        out.extend(int(g) for g in np.flatnonzero(model.geom_bodyid == k))
    return out


def geom_label(model: mujoco.MjModel, geom: int) -> str:
    """A readable name of a geom: its name, else ``"<body>/geom<k>"``."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    if name:
        return name
    body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[geom]))
    index = int(geom - np.flatnonzero(model.geom_bodyid == model.geom_bodyid[geom])[0])
    return f"{body or 'world'}/geom{index}"


@dataclass(frozen=True)
class PairDistances:
    """Distances of every pair at one configuration.

    Attributes:
        distance: Signed distance per pair, m, shape (P,); capped at ``distmax``.
        gradient: ``grad d`` per pair, shape (P, nv); zero where ``d >= distmax``.
        points: Witness points ``(p1, p2)`` per pair, shape (P, 6); zero where capped.

    """

    distance: np.ndarray
    gradient: np.ndarray
    points: np.ndarray


class GeomDistances:
    """Signed distances between geom pairs and their gradients in ``q``.

    Args:
        model: MuJoCo model holding the robot and the obstacles.
        pairs: ``(robot_geom, obstacle_geom)`` pairs, names or ids.
        distmax: Distances beyond this are not computed exactly (reported as
            ``distmax``, gradient 0), m; MuJoCo's ``distmax``.

    Raises:
        InvalidModelError: Unknown geoms, or models with free or ball joints.
        InvalidParameterError: No pair, or ``distmax <= 0``.

    """

    def __init__(
        self,
        model: mujoco.MjModel,
        pairs: Sequence[tuple[str | int, str | int]],
        distmax: float = FAR,
    ):
        if model.nq != model.nv:
            raise InvalidModelError("only hinge and slide joints are supported (nq == nv)")
        pairs = list(pairs)
        if not pairs:
            raise InvalidParameterError("pairs must hold at least one (robot, obstacle) geom pair")
        first = geom_ids(model, [p[0] for p in pairs], "pairs (robot geom)")
        second = geom_ids(model, [p[1] for p in pairs], "pairs (obstacle geom)")
        self.model = model
        self.pairs = np.array(list(zip(first, second)), dtype=int).reshape(-1, 2)
        body = model.geom_bodyid  # each pair's geom and body ids as Python ints, once
        self._pair_ids = [(a, b, int(body[a]), int(body[b])) for a, b in zip(first, second)]
        self.distmax = as_positive_float(distmax, "distmax")
        self.nv = model.nv
        self.data = mujoco.MjData(model)
        self._key: bytes | None = None
        self._result: PairDistances | None = None
        # Buffers MuJoCo writes into: each pair's witness points and the translational
        # Jacobians at them, with one view per pair (made again for a copy: __setstate__).
        P = len(first)
        self._distances = np.zeros(P)
        self._fromto = np.zeros((P, 6))
        self._jacobians = np.zeros((P, 2, 3, model.nv))
        self._make_views()

    def _make_views(self) -> None:
        """The per-pair views of the buffers that :meth:`evaluate` hands to MuJoCo."""
        f, J = self._fromto, self._jacobians
        self._calls = [
            (a, b, body1, body2, f[k], f[k, :3], f[k, 3:], J[k, 0], J[k, 1])
            for k, (a, b, body1, body2) in enumerate(self._pair_ids)
        ]

    def __getstate__(self) -> dict:
        """The state without the views: a copy or a pickle would hold copies of them."""
        state = self.__dict__.copy()
        del state["_calls"]
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore a copy, with views of its own buffers."""
        self.__dict__.update(state)
        self._make_views()

    def labels(self) -> list[tuple[str, str]]:
        """``(robot geom, obstacle geom)`` labels of the pairs (:func:`geom_label`)."""
        return [(geom_label(self.model, a), geom_label(self.model, b)) for a, b in self.pairs]

    def evaluate(self, q: np.ndarray) -> PairDistances:
        """Distances, gradients and witness points at ``q`` (cached for the last ``q``).

        MuJoCo gives each pair's distance and witness points (``mj_geomDistance``) and,
        for the pairs within ``distmax``, the Jacobians at those points (``mj_jac``);
        :func:`pair_distances` forms the gradients (module docstring). Each evaluation
        returns new arrays: a caller may keep an earlier result.
        """
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key == self._key and self._result is not None:
            return self._result
        m, d = self.model, self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        distmax, distances, fromto = self.distmax, self._distances, self._fromto
        fromto[:] = 0.0
        for k, (g1, g2, b1, b2, row, p1, p2, jac1, jac2) in enumerate(self._calls):
            dk = distances[k] = mujoco.mj_geomDistance(m, d, g1, g2, distmax, row)
            if not dk >= distmax:  # the pairs pair_distances computes (NaN too)
                mujoco.mj_jac(m, d, jac1, None, p1, b1)
                mujoco.mj_jac(m, d, jac2, None, p2, b2)
        P = len(self._calls)
        dist, grad, points = np.empty(P), np.empty((P, self.nv)), np.empty((P, 6))
        pair_distances(
            distances, fromto, self._jacobians, d.geom_xpos, self.pairs, distmax, dist, grad, points
        )
        self._key, self._result = key, PairDistances(dist, grad, points)
        return self._result


@kernel
def pair_distances(
    distances: np.ndarray,
    fromto: np.ndarray,
    jacobians: np.ndarray,
    geom_xpos: np.ndarray,
    pairs: np.ndarray,
    distmax: float,
    dist: np.ndarray,
    grad: np.ndarray,
    points: np.ndarray,
) -> None:
    """Fill ``dist``, ``grad`` and ``points`` of :class:`PairDistances` (a kernel).

    For a pair with ``d < distmax``: ``dist = d``, ``points = (p1, p2)`` and
    ``grad = (J2 - J1)^T n`` with ``n = (p2 - p1) / d`` (module docstring); where the
    witness points coincide (``|p2 - p1|`` or ``|d|`` below ``1e-12``, touching geoms)
    ``n`` is the unit direction between the geoms' centres instead. Every other pair
    is capped: ``dist = distmax``, zero gradient and points.

    Args:
        distances: ``mj_geomDistance`` of each pair, shape (P,).
        fromto: Its witness points ``(p1, p2)``, shape (P, 6).
        jacobians: ``(J1, J2)`` at them, shape (P, 2, 3, nv); read for pairs within
            ``distmax`` only.
        geom_xpos: MuJoCo's geom centres, shape (ngeom, 3).
        pairs: Geom ids of each pair, shape (P, 2).
        distmax: Cap of the distances, m.
        dist: Output, shape (P,).
        grad: Output, shape (P, nv).
        points: Output, shape (P, 6).

    """
    P, nv = grad.shape
    for k in range(P):
        d = distances[k]
        if d >= distmax:  # beyond distmax (a NaN distance is not capped: it shows)
            dist[k] = distmax
            grad[k, :] = 0.0
            points[k, :] = 0.0
            continue
        dist[k] = d
        points[k, :] = fromto[k]
        x = fromto[k, 3] - fromto[k, 0]
        y = fromto[k, 4] - fromto[k, 1]
        z = fromto[k, 5] - fromto[k, 2]
        if math.sqrt(x * x + y * y + z * z) > 1e-12 and abs(d) > 1e-12:
            nx, ny, nz = x / d, y / d, z / d
        else:  # touching: the witness points coincide; the line between the centres
            a, b = pairs[k, 0], pairs[k, 1]
            x = geom_xpos[b, 0] - geom_xpos[a, 0]
            y = geom_xpos[b, 1] - geom_xpos[a, 1]
            z = geom_xpos[b, 2] - geom_xpos[a, 2]
            length = max(math.sqrt(x * x + y * y + z * z), 1e-12)
            nx, ny, nz = x / length, y / length, z / length
        J1, J2 = jacobians[k, 0], jacobians[k, 1]
        for j in range(nv):
            grad[k, j] = (
                (J2[0, j] - J1[0, j]) * nx + (J2[1, j] - J1[1, j]) * ny + (J2[2, j] - J1[2, j]) * nz
            )
