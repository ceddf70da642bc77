"""Diagnostics of a QP step, computed only when asked for (docs/qp.md).

``info["active_constraints"]`` of a :class:`~bfr_qp.qp.QPController` step is an
:class:`ActiveConstraints`: a read-only mapping that keeps references to the step's
solution and rows and names the active ones on first access, so a run that never
looks at them never pays for them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from .assembly import Box


class ActiveConstraints(Mapping[str, list[str]]):
    """Names of the rows active at a step's solution, per kind (computed lazily).

    Keys: ``"region"`` (row names such as ``"z<=hi"``), then one per part of the joint
    box (``"joint_position"``, ``"joint_velocity"``: joint names). A row is active when its slack is at most
    ``tolerance`` (displacement units).

    Args:
        dq: The step's displacement.
        region_G: Region rows (``None`` without region rows).
        region_h: Their right-hand side.
        slack: Region slacks of a relaxed step (``None`` otherwise).
        region_names: Name of each region row.
        box: The joint box of the step.
        joint_names: Name of each joint.
        tolerance: Activity tolerance.

    """

    __slots__ = ("_args", "_names")  # one per step: no instance dict to build

    def __init__(
        self,
        dq: np.ndarray,
        region_G: np.ndarray | None,
        region_h: np.ndarray | None,
        slack: np.ndarray | None,
        region_names: Sequence[str],
        box: Box,
        joint_names: Sequence[str],
        tolerance: float,
    ):
        self._args = (dq, region_G, region_h, slack, region_names, box, joint_names, tolerance)
        self._names: dict[str, list[str]] | None = None

    def _computed(self) -> dict[str, list[str]]:
        if self._names is None:
            self._names = active_names(*self._args)
        return self._names

    def __getitem__(self, key: str) -> list[str]:
        return self._computed()[key]

    def _keys(self) -> tuple[str, ...]:
        """``"region"`` and the box's parts (read when asked for, as the names)."""
        return ("region", *self._args[5].parts)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys())

    def __len__(self) -> int:
        return len(self._keys())

    def __repr__(self) -> str:
        return f"ActiveConstraints({self._computed()!r})"


def active_names(
    dq: np.ndarray,
    region_G: np.ndarray | None,
    region_h: np.ndarray | None,
    slack: np.ndarray | None,
    region_names: Sequence[str],
    box: Box,
    joint_names: Sequence[str],
    tolerance: float,
) -> dict[str, list[str]]:
    """The mapping :class:`ActiveConstraints` stands for (see its arguments)."""
    tol = tolerance
    out: dict[str, list[str]] = {key: [] for key in ("region", *box.parts)}
    if region_G is not None and region_h is not None and region_h.size:
        gap = region_h - region_G @ dq
        if slack is not None:
            gap = gap + slack
        out["region"] = [region_names[int(k)] for k in np.flatnonzero(gap <= tol)]
    # Strictly inside the box by tol: no joint limit is active.
    if ((dq > box.lb + tol) & (dq < box.ub - tol)).all():
        return out
    for key, (lo, hi) in box.parts.items():
        hit = (dq >= hi - tol) | (dq <= lo + tol)
        out[key] = [joint_names[int(j)] for j in np.flatnonzero(hit)]
    return out
