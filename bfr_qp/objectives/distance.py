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
        self._q: np.ndarray | None = None
        self._result: PairDistances | None = None
        self._jac1 = np.zeros((3, model.nv))
        self._jac2 = np.zeros((3, model.nv))

    def labels(self) -> list[tuple[str, str]]:
        """``(robot geom, obstacle geom)`` labels of the pairs (:func:`geom_label`)."""
        return [(geom_label(self.model, a), geom_label(self.model, b)) for a, b in self.pairs]

    def evaluate(self, q: np.ndarray) -> PairDistances:
        """Distances, gradients and witness points at ``q`` (cached for the last ``q``)."""
        q = np.asarray(q, dtype=float)
        if self._result is not None and self._q is not None and np.array_equal(q, self._q):
            return self._result
        m, d = self.model, self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        P = len(self.pairs)
        dist = np.full(P, self.distmax)
        grad = np.zeros((P, self.nv))
        points = np.zeros((P, 6))
        fromto = np.zeros(6)
        for k, (g1, g2, b1, b2) in enumerate(self._pair_ids):
            fromto[:] = 0.0
            dk = mujoco.mj_geomDistance(m, d, g1, g2, self.distmax, fromto)
            if dk >= self.distmax:
                continue
            dist[k] = dk
            points[k] = fromto
            grad[k] = self._distance_gradient(g1, g2, b1, b2, fromto, dk)
        self._q, self._result = q.copy(), PairDistances(dist, grad, points)
        return self._result

    def _distance_gradient(
        self, g1: int, g2: int, b1: int, b2: int, fromto: np.ndarray, dist: float
    ) -> np.ndarray:
        """``(J2 - J1)^T n`` at the witness points of geoms ``g1``, ``g2`` (bodies ``b1``, ``b2``)."""
        m, d = self.model, self.data
        diff = fromto[3:] - fromto[:3]
        length = math.sqrt(diff.dot(diff))  # |diff|, as np.linalg.norm forms it
        if length > 1e-12 and abs(dist) > 1e-12:
            n = diff / dist
        else:  # Touching: the witness points coincide; use the line between the centres.
            c = d.geom_xpos[g2] - d.geom_xpos[g1]
            n = c / max(float(np.linalg.norm(c)), 1e-12)
        mujoco.mj_jac(m, d, self._jac1, None, fromto[:3], b1)
        mujoco.mj_jac(m, d, self._jac2, None, fromto[3:], b2)
        return (self._jac2 - self._jac1).T @ n
