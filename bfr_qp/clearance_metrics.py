"""Clearance metrics: how near a run's robot geoms come to the obstacles.

For a trajectory ``q(t)`` and the ``(robot geom, obstacle geom)`` pairs of a
:class:`~bfr_qp.objectives.GeomDistances` (MuJoCo's signed ``mj_geomDistance``, negative
when the geoms overlap), :func:`clearance_metrics` reports the minimum distance over
time and pairs, the pair and time where it occurs, and the samples in collision
(some pair at distance < 0). docs/objectives.md, "Clearance metrics".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .objectives.distance import GeomDistances


def clearance_series(q: np.ndarray, distances: GeomDistances) -> np.ndarray:
    """Signed distance of every pair at every sample, shape (T, P), m.

    Distances beyond the query's ``distmax`` read ``distmax``.
    """
    return np.array([distances.evaluate(qk).distance for qk in np.atleast_2d(q)])


def clearance_metrics(t: np.ndarray, q: np.ndarray, distances: GeomDistances) -> dict[str, Any]:
    """Minimum clearance, the pair that has it, and the samples in collision.

    Args:
        t: Sample times, s, shape (T,).
        q: Configurations, shape (T, nq).
        distances: The pairs to measure.

    Returns:
        ``{"min_clearance" (m), "min_pair" ([robot geom, obstacle geom] labels),
        "min_time" (s), "samples_in_collision" (samples with some distance < 0),
        "time_in_collision" (s, samples in collision times the mean step), "samples",
        "series" (the per-sample minimum over pairs, m, a list)}``.

    """
    t = np.asarray(t, dtype=float)
    D = clearance_series(q, distances)
    if D.size == 0:
        return {
            "min_clearance": None,
            "min_pair": None,
            "min_time": None,
            "samples_in_collision": 0,
            "time_in_collision": 0.0,
            "samples": 0,
            "series": [],
        }
    k, p = np.unravel_index(int(np.argmin(D)), D.shape)
    per_sample = D.min(axis=1)
    colliding = int(np.count_nonzero(per_sample < 0.0))
    step = float(np.mean(np.diff(t))) if t.size > 1 else 0.0
    labels = distances.labels()
    return {
        "min_clearance": float(D[k, p]),
        "min_pair": list(labels[p]),
        "min_time": float(t[k]),
        "samples_in_collision": colliding,
        "time_in_collision": colliding * step,
        "samples": int(D.shape[0]),
        "series": per_sample.tolist(),
    }
