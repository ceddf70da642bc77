"""Manipulability as a secondary objective: Yoshikawa's measure of the task rows.

With ``J_T`` the task rows ``T`` (tracked and bounded axes, docs/conventions.md,
section 2) of the deviation Jacobian ``J_delta``, Yoshikawa's measure is

    w(q) = sqrt(det(J_T J_T^T)),          H(q) = -w(q)   (decreasing H raises w).

``J_delta`` also depends on the nominal pose and on the rotational deviation
(docs/conventions.md, section 1); this objective takes it at zero rotational
deviation, where ``R_d = R`` and ``Jr^{-1} = I``: ``J_delta = [R^T J_p; R^T J_w]``, the
Jacobian in the tool's own frame, a function of ``q`` alone (inside a region A of a
few degrees the two differ by the order of the tilt). Its gradient is analytic:
``dR/dq_k = [w_k]x R`` with ``w_k`` the k-th column of ``J_w``, so

    d(R^T J)/dq_k = R^T (dJ/dq_k - [w_k]x J),

with ``dJ/dq_k`` from ``mujoco.mj_jacDot`` at the unit joint velocity ``e_k``, and

    dw/dq_k = w tr((J_T J_T^T)^{-1} dJ_T/dq_k J_T^T).

This objective goes beyond the paper, whose case study uses joint limits only.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from ..deviation import Frame
from ..exceptions import InvalidModelError, InvalidParameterError
from ..so3 import skew


class ManipulabilityObjective:
    """``H(q) = -w(q)``, Yoshikawa's measure of the task rows (module docstring).

    Args:
        frame: The controlled frame (:class:`~bfr_qp.deviation.Frame`).
        rows: Deviation axes (``0..5``: ``x, y, z, rx, ry, rz``) of the task rows, e.g.
            ``region.task``; at most six, at least one.

    Raises:
        InvalidParameterError: ``rows`` empty, repeated or out of ``0..5``.
        InvalidModelError: A model with free or ball joints.

    """

    def __init__(self, frame: Frame, rows: Sequence[int]):
        rows_a = np.asarray(list(rows), dtype=int)
        if (
            rows_a.size == 0
            or rows_a.size != np.unique(rows_a).size
            or np.any((rows_a < 0) | (rows_a > 5))
        ):
            raise InvalidParameterError(f"rows must be distinct axes in 0..5, got {list(rows)}")
        model = frame.model
        if model.nq != model.nv:
            raise InvalidModelError("only hinge and slide joints are supported (nq == nv)")
        self.frame = frame
        self.rows = rows_a
        self.model = model
        self.nv = model.nv
        self.data = mujoco.MjData(model)
        self._cache: tuple[np.ndarray, float, np.ndarray] | None = None

    def _kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool-frame task rows ``J_T`` and the world rotation ``R`` at ``q``."""
        m, d = self.model, self.data
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        R, _ = self.frame.pose(d)
        J = self.frame.jacobian(d)
        return J, R

    def evaluate(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """``(w, grad w)`` at ``q`` (cached for the last ``q``)."""
        q = np.asarray(q, dtype=float)
        if self._cache is not None and np.array_equal(q, self._cache[0]):
            return self._cache[1], self._cache[2]
        J, R = self._kinematics(q)
        M = np.zeros((6, 6))
        M[:3, :3] = R.T
        M[3:, 3:] = R.T
        J_T = (M @ J)[self.rows]
        A = J_T @ J_T.T
        det = float(np.linalg.det(A))
        w = float(np.sqrt(max(det, 0.0)))
        grad = np.zeros(self.nv)
        if det > 1e-300:
            B = np.linalg.solve(A, J_T)  # A^{-1} J_T
            for k, dJ in enumerate(self._jacobian_derivatives(J)):
                dJ_T = (M @ dJ)[self.rows]
                grad[k] = w * float(np.sum(B * dJ_T))  # w tr(A^-1 dJ_T J_T^T)
        self._cache = (q.copy(), w, grad)
        return w, grad

    def _jacobian_derivatives(self, J: np.ndarray) -> list[np.ndarray]:
        """``dJ/dq_k - [w_k]x-terms`` per joint, world-aligned (module docstring).

        Returns, per ``k``, the matrix ``D_k`` with ``d(M J)/dq_k = M D_k`` where
        ``M = diag(R^T, R^T)``: ``D_k = dJ/dq_k - diag([w_k]x, [w_k]x) J``.
        """
        m, d = self.model, self.data
        frame = self.frame
        if frame.frame_type == "site":
            point, body = d.site_xpos[frame.id].copy(), int(m.site_bodyid[frame.id])
        else:
            point, body = d.xpos[frame.id].copy(), frame.id
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        out = []
        for k in range(m.nv):
            d.qvel[:] = 0.0
            d.qvel[k] = 1.0
            mujoco.mj_comVel(m, d)
            mujoco.mj_jacDot(m, d, jacp, jacr, point, body)
            W = skew(J[3:, k])
            D = np.concatenate((jacp - W @ J[:3], jacr - W @ J[3:]))
            out.append(D)
        d.qvel[:] = 0.0
        return out

    def measure(self, q: np.ndarray) -> float:
        """Yoshikawa's measure ``w(q) = sqrt(det(J_T J_T^T))``."""
        return self.evaluate(q)[0]

    def value(self, q: np.ndarray) -> float:
        """``H(q) = -w(q)``."""
        return -self.evaluate(q)[0]

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``-grad w(q)``, shape (nv,)."""
        return -self.evaluate(q)[1]
