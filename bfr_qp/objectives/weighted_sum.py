"""A weighted sum of secondary objectives, ``H = sum_i w_i H_i``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validation import as_nonnegative_float
from ..exceptions import InvalidParameterError
from .base import SecondaryObjective, check_objective


class WeightedSum:
    """``H(q) = sum_i w_i H_i(q)`` and ``grad H = sum_i w_i grad H_i``.

    Args:
        terms: ``(weight, objective)`` pairs, weights >= 0, every objective of the same
            model (same ``nv``).

    Raises:
        InvalidParameterError: No terms, a negative weight, or objectives of different
            models.

    """

    def __init__(self, terms: Sequence[tuple[float, SecondaryObjective]]):
        terms = list(terms)
        if not terms:
            raise InvalidParameterError("terms must hold at least one (weight, objective)")
        first = terms[0][1]
        nv = int(getattr(first, "nv", -1))
        self.weights = np.array(
            [as_nonnegative_float(w, f"terms[{k}] weight") for k, (w, _) in enumerate(terms)]
        )
        self.objectives = tuple(
            check_objective(obj, nv, f"terms[{k}] objective") for k, (_, obj) in enumerate(terms)
        )
        self.nv = nv

    def value(self, q: np.ndarray) -> float:
        """``sum_i w_i H_i(q)``."""
        return float(sum(w * obj.value(q) for w, obj in zip(self.weights, self.objectives)))

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``sum_i w_i grad H_i(q)``, shape (nv,)."""
        g = np.zeros(self.nv)
        for w, obj in zip(self.weights, self.objectives):
            if w != 0.0:
                g += w * obj.gradient(q)
        return g

    def values(self, q: np.ndarray) -> np.ndarray:
        """Each term's ``H_i(q)`` (unweighted)."""
        return np.array([obj.value(q) for obj in self.objectives])
