"""The QP controller's fallback chain (docs/conventions.md, section 4; docs/qp.md).

Stages, tried in order until one gives a solution (``info["status"]``):

1. ``"optimal"``: the assembled problem (tracked rows as equalities if hard tracking);
2. ``"soft_tracking"``: the tracked rows as the cost ``1/2 w |J_A dq - b|^2``; region
   and joint limits stay hard;
3. ``"relaxed_region"``: as 2, with a slack ``s >= 0`` on each region row, cost
   ``1/2 slack_weight |s|^2``; joint limits stay hard.

Every stage solves in velocity units (``v = dq / dt``, objective divided by ``dt^2``) so
that the solvers' absolute tolerances are velocity tolerances.

A stage's solution is checked against the stage's own equalities, inequalities and box
before it is accepted (:func:`constraint_violation`): row ``i`` may miss its right-hand
side ``r_i`` by at most ``tolerance (1 + |r_i|)`` (velocity units; default
:data:`CHECK_TOLERANCE`, above DAQP's own primal tolerance of 1e-6). A solution that
misses by more is not a solution: the stage fails (``"... violates its constraints"``)
and the chain moves on, as if the solver had found none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..compiled import kernel
from .assembly import UNBOUNDED, StepProblem
from .backends import DaqpBackend, DaqpBuffers, QPProblem, SolverBackend, daqp_rows

CHECK_TOLERANCE = 1e-6
"""Default relative tolerance of the solution check (see the module docstring)."""

STATUSES: tuple[str, ...] = ("optimal", "soft_tracking", "relaxed_region")
"""Values of ``info["status"]``, in the order of the fallback chain."""


@dataclass
class ChainResult:
    """Outcome of the chain: ``v`` (``None`` if every stage failed), the stage used."""

    v: np.ndarray | None
    status: str
    tried: list[tuple[str, str]]
    slack: np.ndarray | None = None


def constraint_violation(problem: QPProblem, x: np.ndarray) -> float:
    """Largest miss of ``x`` on the problem's rows, each divided by ``1 + |rhs|``.

    Equalities ``|a_i x - b_i|``, inequalities ``max(g_i x - h_i, 0)`` and the box
    ``max(lb - x, x - ub, 0)``; 0 when ``x`` satisfies every row exactly. Infinite
    right-hand sides (rows that bound nothing) are skipped; a non-finite miss counts
    as infinite.
    """
    misses = [
        _relative_miss(x - problem.ub, problem.ub),
        _relative_miss(problem.lb - x, problem.lb),
    ]
    if problem.G is not None and problem.h is not None:
        misses.append(_relative_miss(problem.G @ x - problem.h, problem.h))
    if problem.A is not None and problem.b is not None:
        misses.append(_relative_miss(np.abs(problem.A @ x - problem.b), problem.b))
    return max(misses)


def satisfies(problem: QPProblem, x: np.ndarray, tolerance: float) -> bool:
    """Whether ``constraint_violation(problem, x) <= tolerance``, tested row by row.

    The same test without forming the ratios (:func:`rows_satisfied`, one kernel call).
    Infinite right-hand sides pass, a NaN fails.
    """
    p = problem
    return rows_satisfied(x, p.lb, p.ub, p.G, p.h, p.A, p.b, tolerance)


@kernel
def rows_satisfied(
    x: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    G: np.ndarray | None,
    h: np.ndarray | None,
    A: np.ndarray | None,
    b: np.ndarray | None,
    tolerance: float,
) -> bool:
    """Whether ``x`` misses no row by more than ``tolerance (1 + |rhs|)`` (:func:`satisfies`).

    Box ``lb <= x <= ub``, inequalities ``G x <= h`` and equalities ``A x = b``
    (``G, h`` and ``A, b`` may be ``None``); each row is tested as written, so a NaN
    fails and an infinite right-hand side passes.
    """
    tol = tolerance
    n = x.size
    for j in range(n):
        hi, lo = ub[j], lb[j]
        if not (x[j] - hi <= tol * (1.0 + abs(hi)) and lo - x[j] <= tol * (1.0 + abs(lo))):
            return False
    if G is not None and h is not None:
        gx = np.dot(G, x)
        for i in range(h.size):
            if not gx[i] - h[i] <= tol * (1.0 + abs(h[i])):
                return False
    if A is not None and b is not None:
        ax = np.dot(A, x)
        for i in range(b.size):
            if not abs(ax[i] - b[i]) <= tol * (1.0 + abs(b[i])):
                return False
    return True


def _relative_miss(miss: np.ndarray, rhs: np.ndarray) -> float:
    """``max(miss / (1 + |rhs|), 0)`` over rows with a finite ``rhs``."""
    finite = np.isfinite(rhs)
    if not finite.all():
        miss, rhs = miss[finite], rhs[finite]
    if miss.size == 0:
        return 0.0
    worst = float(np.max(miss / (1.0 + np.abs(rhs))))
    return max(worst, 0.0) if worst == worst else math.inf


def solve_stage(
    backend: SolverBackend, problem: QPProblem, tolerance: float = CHECK_TOLERANCE
) -> tuple[np.ndarray | None, str]:
    """Solve one stage and check the solution; ``(x, "solved")`` or ``(None, why not)``."""
    try:
        x = backend.solve(problem)
    except Exception as exc:  # noqa: BLE001 - any solver failure goes to the fallback
        return None, f"{backend.name} raised {type(exc).__name__}: {exc}"
    if x is None:
        return None, f"{backend.name} found no solution"
    if not satisfies(problem, x, tolerance):  # a non-finite x never satisfies a row
        if not np.all(np.isfinite(x)):
            return None, f"{backend.name} returned a non-finite solution"
        violation = constraint_violation(problem, x)
        return None, (
            f"{backend.name} returned a solution that violates its constraints "
            f"(by {violation:.1e} > {tolerance:.0e} relative)"
        )
    return x, "solved"


@kernel
def velocity_units(
    inv: float,
    c: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    h: np.ndarray | None,
    b: np.ndarray | None,
) -> np.ndarray:
    """``[c, lb, ub, h, b]`` times ``inv = 1 / dt``, one array (``h``, ``b`` may be ``None``).

    The stages solve in velocity units (the module docstring): the objective's linear
    term, the box and the right-hand sides are the displacement problem's over ``dt``.
    """
    n = c.size
    m = 0
    if h is not None:
        m = h.size
    e = 0
    if b is not None:
        e = b.size
    out = np.empty(3 * n + m + e)
    out[:n] = c * inv
    out[n : 2 * n] = lb * inv
    out[2 * n : 3 * n] = ub * inv
    if h is not None:
        out[3 * n : 3 * n + m] = h * inv
    if b is not None:
        out[3 * n + m :] = b * inv
    return out


@kernel
def velocity_rows(
    rows: np.ndarray,
    vectors: np.ndarray,
    sense: np.ndarray,
    inv: float,
    c: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    G: np.ndarray | None,
    h: np.ndarray | None,
    A: np.ndarray | None,
    b: np.ndarray | None,
) -> None:
    """DAQP's stacked problem of a stage in velocity units, filled in place.

    :func:`velocity_units` of the displacement problem (``inv = 1 / dt``; ``G, h`` and
    ``A, b`` may be ``None``) written into a :class:`~bfr_qp.qp.backends.DaqpBuffers`'
    arrays: ``vectors = [c / dt; bupper; blower]`` (:func:`~bfr_qp.qp.backends.daqp_rows`
    fills ``rows``, ``bupper`` and ``blower``'s box part, scaled by ``inv``: the same
    products, entry by entry, without :func:`velocity_units`' array) and ``sense`` set
    to 0 on the box and ``G``, 5 on ``A``.
    """
    n = c.size
    m = (vectors.size - n) // 2
    for j in range(n):
        vectors[j] = c[j] * inv
    daqp_rows(rows, vectors[n : n + m], vectors[n + m :], lb, ub, G, h, A, b, inv)
    mineq = 0
    if h is not None:
        mineq = h.size
    sense[: ub.size + mineq] = 0
    sense[ub.size + mineq :] = 5


@kernel
def stacked_satisfied(
    x: np.ndarray, rows: np.ndarray, vectors: np.ndarray, mineq: int, tolerance: float
) -> bool:
    """:func:`rows_satisfied` on DAQP's stacked rows (box, ``mineq`` inequalities, equalities).

    ``vectors`` is ``[c; bupper; blower]`` as :func:`velocity_rows` fills it.
    """
    ms = x.size
    m = (vectors.size - ms) // 2
    bupper, blower = vectors[ms : ms + m], vectors[ms + m :]
    return rows_satisfied(
        x,
        blower[:ms],
        bupper[:ms],
        rows[:mineq],
        bupper[ms : ms + mineq],
        rows[mineq:],
        bupper[ms + mineq :],
        tolerance,
    )


class FallbackChain:
    """Runs the stages of the module docstring on a :class:`StepProblem`.

    Args:
        backend: Solver backend used at every stage.
        hard_tracking: Stage 1 holds the tracked rows as equalities.
        tracking_weight: Weight ``w`` of the tracking cost.
        slack_weight: Weight of the region slacks.
        check_tolerance: Relative tolerance of the solution check.

    """

    def __init__(
        self,
        backend: SolverBackend,
        hard_tracking: bool,
        tracking_weight: float,
        slack_weight: float,
        check_tolerance: float = CHECK_TOLERANCE,
    ):
        self.backend = backend
        self.check_tolerance = check_tolerance
        self.hard_tracking = hard_tracking
        self.tracking_weight = tracking_weight
        self.slack_weight = slack_weight

    def direct(self, step: StepProblem) -> tuple[np.ndarray, DaqpBuffers, int] | None:
        """Stage 1 by DAQP on its own arrays, when that applies; the solution unchecked.

        With a :class:`~bfr_qp.qp.backends.DaqpBackend` and stage 1's rows (the tracked
        rows as equalities, or none): :func:`velocity_rows` fills DAQP's arrays with the
        stage's velocity-unit problem (the numbers :func:`solve_stage` would hand it as a
        :class:`~bfr_qp.qp.backends.QPProblem`, without the problem's objects) and
        :meth:`~bfr_qp.qp.backends.DaqpBackend.solve_in_place` solves them.

        Returns:
            ``(x, buffers, mineq)``: the solution (``buffers.x`` itself, overwritten by
            the next solve), the filled buffers and the number of inequality rows, for
            :func:`stacked_satisfied`, the check every stage's solution passes; ``None``
            when this does not apply or DAQP failed (then :meth:`run` with
            ``direct=False`` solves the stage again, the general way, and says why).

        """
        backend = self.backend
        if not isinstance(backend, DaqpBackend) or (step.A is not None and not self.hard_tracking):
            return None
        G, h = step.stacked_inequalities()
        c, lb, ub, b = step.c, step.box.lb, step.box.ub, step.b
        mineq = 0 if h is None else h.size
        buf = backend.buffers(ub.size, mineq, 0 if b is None else b.size, c.size)
        velocity_rows(buf.rows, buf.vectors, buf.sense, 1.0 / step.dt, c, lb, ub, G, h, step.A, b)
        try:
            x = backend.solve_in_place(step.H, buf)
        except Exception:  # noqa: BLE001 - solve_stage records it
            return None
        return None if x is None else (x, buf, mineq)

    def run(self, step: StepProblem, direct: bool = True) -> ChainResult:
        """Try the stages in order; the first solution found is the result.

        ``step``'s arrays are only read; the stages' velocity-unit arrays come from one
        :func:`velocity_units` call. With ``direct`` (and DAQP), stage 1 is first tried
        by :meth:`direct` and checked by :func:`stacked_satisfied`; a failure there is
        solved again the general way (by :func:`solve_stage`, which says why).
        """
        if direct:
            found = self.direct(step)
            if found is not None:
                x, buf, mineq = found
                if stacked_satisfied(x, buf.rows, buf.vectors, mineq, self.check_tolerance):
                    return ChainResult(x.copy(), "optimal", [("optimal", "solved")])
        inv = 1.0 / step.dt
        G, h = step.stacked_inequalities()
        hard = step.A is not None and self.hard_tracking
        n = step.c.size
        units = velocity_units(inv, step.c, step.box.lb, step.box.ub, h, step.b)
        c_v, lb_v, ub_v = units[:n], units[n : 2 * n], units[2 * n : 3 * n]
        m = 3 * n if h is None else 3 * n + h.size
        h_v = None if h is None else units[3 * n : m]
        b_v = None if step.b is None else units[m:]
        tried: list[tuple[str, str]] = []
        v = None
        status = ""
        if hard:
            problem = QPProblem(step.H, c_v, G, h_v, step.A, b_v, lb_v, ub_v)
            v, outcome = solve_stage(self.backend, problem, self.check_tolerance)
            tried.append(("optimal", outcome))
            status = "optimal"
        H_soft, c_soft = step.H, c_v
        if v is None and step.A is not None:
            assert step.b is not None
            w = self.tracking_weight
            H_soft = step.H + w * (step.A.T @ step.A)
            c_soft = c_v - (w * inv) * (step.A.T @ step.b)
        if v is None:
            status = "soft_tracking" if tried else "optimal"
            problem = QPProblem(H_soft, c_soft, G, h_v, None, None, lb_v, ub_v)
            v, outcome = solve_stage(self.backend, problem, self.check_tolerance)
            tried.append((status, outcome))
        slack = None
        if v is None and step.n_region:
            assert G is not None and h_v is not None
            v, slack, outcome = self.relaxed(H_soft, c_soft, G, h_v, lb_v, ub_v, step.n_region, inv)
            status = "relaxed_region"
            tried.append((status, outcome))
            slack = None if slack is None else slack * step.dt
        return ChainResult(v, status, tried, slack)

    def relaxed(
        self,
        H: np.ndarray,
        c: np.ndarray,
        G: np.ndarray,
        h: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        m: int,
        inv: float,
    ) -> tuple[np.ndarray | None, np.ndarray | None, str]:
        """Stage 3: slacks ``s >= 0`` on the first ``m`` rows (velocity units, ``inv = 1/dt``).

        A row already violated may not get worse: its slack is capped at ``-h`` (the
        excess stays where it is at worst); if that is infeasible, no cap.

        Returns:
            ``(v, s, outcome)``, ``v`` and ``s`` (velocity units) ``None`` on failure.

        """
        nv = H.shape[0]
        H3 = np.zeros((nv + m, nv + m))
        H3[:nv, :nv] = H
        H3[nv:, nv:] = self.slack_weight * np.eye(m)
        c3 = np.concatenate((c, np.zeros(m)))
        G3 = np.zeros((G.shape[0], nv + m))
        G3[:, :nv] = G
        G3[:m, nv:] = -np.eye(m)
        lb3 = np.concatenate((lb, np.zeros(m)))
        ub3 = np.concatenate((ub, np.full(m, UNBOUNDED * inv)))
        violated = np.flatnonzero(h[:m] < 0.0)
        x3 = None
        if violated.size:
            ub3_capped = ub3.copy()
            ub3_capped[nv + violated] = -h[violated]
            x3, outcome = solve_stage(
                self.backend,
                QPProblem(H3, c3, G3, h, None, None, lb3, ub3_capped),
                self.check_tolerance,
            )
        if x3 is None:
            x3, outcome = solve_stage(
                self.backend, QPProblem(H3, c3, G3, h, None, None, lb3, ub3), self.check_tolerance
            )
        if x3 is None:
            return None, None, outcome
        return x3[:nv], x3[nv:], outcome
