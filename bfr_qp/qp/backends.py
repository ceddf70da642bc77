"""Solver backends of the QP controller: one problem form, named solvers (docs/qp.md).

Every stage of :class:`~bfr_qp.qp.QPController`'s fallback chain hands a backend one
:class:`QPProblem`::

    min 1/2 x' H x + c' x   s.t.   G x <= h,   A x = b,   lb <= x <= ub

The backend is chosen by name, explicitly, when the controller is built:

- ``"daqp"``: :class:`DaqpBackend`, DAQP called directly (the call qpsolvers' DAQP
  interface makes, without its per-call conversions);
- ``"qpsolvers:NAME"``: :class:`QpsolversBackend`, ``qpsolvers.solve_problem`` with
  ``solver=NAME`` for any solver of ``qpsolvers.available_solvers`` (also DAQP, as
  ``"qpsolvers:daqp"``);
- ``"NAME"`` for any other available qpsolvers solver (``"quadprog"``, ``"proxqp"``,
  ...): short for ``"qpsolvers:NAME"``. Only ``"daqp"`` has a direct backend.

Any object with a ``name`` and a ``solve(problem)`` (a :class:`SolverBackend`) may be
passed instead of a name.
"""

from __future__ import annotations

from collections.abc import Mapping
from ctypes import c_int
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers

from ..compiled import kernel
from ..exceptions import InvalidParameterError, UnknownNameError
from .solver_options import solver_call

try:
    import daqp as _daqp
except ImportError:  # pragma: no cover - daqp is a runtime dependency
    _daqp = None

QPSOLVERS_PREFIX = "qpsolvers:"
_DAQP_INF = 1e30  # DAQP's "no lower bound" (as in qpsolvers' DAQP interface).
_SENSE_DTYPE = np.dtype(c_int)  # DAQP's constraint types (0: inequality, 5: equality).
_QPSOLVERS_ONLY_OPTIONS = frozenset({"initvals", "verbose"})


@dataclass
class QPProblem:
    """``min 1/2 x'Hx + c'x`` s.t. ``Gx <= h``, ``Ax = b``, ``lb <= x <= ub``.

    ``G, h`` and ``A, b`` are both given or both ``None``.
    """

    H: np.ndarray
    c: np.ndarray
    G: np.ndarray | None
    h: np.ndarray | None
    A: np.ndarray | None
    b: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray


class SolverBackend:
    """A QP solver behind one interface.

    Attributes:
        name: Name reported in ``info["solver"]`` and in failure messages.
        options: Keyword options passed to the solver.

    """

    name: str = ""

    def __init__(self, options: Mapping[str, Any] | None = None):
        self.options = dict(options or {})

    def solve(self, problem: QPProblem) -> np.ndarray | None:
        """The minimiser of ``problem``, or ``None`` if the solver found none.

        Reads ``problem``'s arrays without writing to them (the objective's ``H`` is
        shared between steps). May raise: the fallback chain records any exception as
        the stage's outcome.
        """
        raise NotImplementedError


class DaqpBackend(SolverBackend):
    """DAQP called directly: the box as simple bounds, equalities as sense-5 rows."""

    name = "daqp"

    def __init__(self, options: Mapping[str, Any] | None = None):
        super().__init__(options)
        if _daqp is None:  # pragma: no cover - daqp is a runtime dependency
            raise UnknownNameError("solver 'daqp' needs the daqp package, which is not installed")
        self._cache: dict[tuple[int, ...], tuple[np.ndarray, ...]] = {}
        self._last: tuple[tuple[int, ...], tuple[np.ndarray, ...]] | None = None
        bad = sorted(_QPSOLVERS_ONLY_OPTIONS & set(self.options))
        if bad:
            raise InvalidParameterError(
                f"solver_options {bad} are qpsolvers options; use solver='qpsolvers:daqp' "
                "to pass them, or drop them for the direct DAQP backend"
            )

    def solve(self, problem: QPProblem) -> np.ndarray | None:
        """Solve with ``daqp.solve``; ``None`` unless DAQP's exit flag is positive.

        DAQP takes one stacked row matrix with two-sided bounds: the box first (simple
        bounds), then ``G`` (lower bound ``-inf``), then ``A`` (sense 5: equality). The
        stacked arrays are kept per problem shape and filled in place each call.
        """
        p = problem
        if (p.G is None) != (p.h is None) or (p.A is None) != (p.b is None):
            raise ValueError("incomplete constraint pair (G, h) or (A, b)")
        ms = p.ub.size
        mineq = 0 if p.G is None else p.G.shape[0]
        meq = 0 if p.A is None else p.A.shape[0]
        Atot, bupper, blower, _, sense_template = self.buffers(ms, mineq, meq, p.c.size)
        daqp_rows(Atot, bupper, blower, p.lb, p.ub, p.G, p.h, p.A, p.b)
        return self.solve_rows(p.H, p.c, Atot, bupper, blower, sense_template)

    def solve_rows(
        self,
        H: np.ndarray,
        c: np.ndarray,
        rows: np.ndarray,
        bupper: np.ndarray,
        blower: np.ndarray,
        sense_template: np.ndarray,
    ) -> np.ndarray | None:
        """``daqp.solve`` on stacked rows already filled (:meth:`buffers`, :func:`daqp_rows`).

        ``None`` unless DAQP's exit flag is positive.
        """
        # blower[ms:] holds -inf from the buffers' creation (DAQP reads, never writes it);
        # DAQP marks its working set in sense: a fresh copy every call (cheaper than copyto).
        sense = sense_template.copy()
        x, _, exitflag, _ = _daqp.solve(
            H, c, rows, bupper, blower, sense, primal_start=None, **self.options
        )
        return x if exitflag > 0 else None

    def buffers(self, ms: int, mineq: int, meq: int, n: int) -> tuple[np.ndarray, ...]:
        """``(A, bupper, blower, sense, sense_template)`` for this problem shape (kept).

        ``blower`` is ``-inf`` on the general rows (``G``: one-sided, ``A``: equalities,
        which DAQP bounds by ``bupper``); ``sense_template`` is 0 on the box and ``G``,
        5 (equality) on ``A``.
        """
        key = (ms, mineq, meq, n)
        last = self._last
        if last is not None and last[0] == key:  # the common case: the shape of the last call
            return last[1]
        cached = self._cache.get(key)
        if cached is None:
            m = ms + mineq + meq
            blower = np.empty(m)
            blower[ms:] = -_DAQP_INF
            template = np.zeros(m, dtype=_SENSE_DTYPE)
            template[ms + mineq :] = 5
            cached = (
                np.zeros((mineq + meq, n)),
                np.empty(m),
                blower,
                np.zeros(m, dtype=_SENSE_DTYPE),
                template,
            )
            if len(self._cache) > 16:
                self._cache.clear()
            self._cache[key] = cached
        self._last = (key, cached)
        return cached


@kernel
def daqp_rows(
    rows: np.ndarray,
    bupper: np.ndarray,
    blower: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    G: np.ndarray | None,
    h: np.ndarray | None,
    A: np.ndarray | None,
    b: np.ndarray | None,
) -> None:
    """Fill DAQP's stacked problem in place: the box, then ``G x <= h``, then ``A x = b``.

    ``rows`` holds ``[G; A]``; ``bupper`` is ``[ub; h; b]`` and ``blower`` starts with
    ``lb`` (its entries for the general rows are left as they are: ``-inf``).
    """
    ms = ub.size
    bupper[:ms] = ub
    blower[:ms] = lb
    mineq = 0
    if G is not None and h is not None:
        mineq = h.size
        bupper[ms : ms + mineq] = h
        rows[:mineq] = G
    if A is not None and b is not None:
        bupper[ms + mineq :] = b
        rows[mineq:] = A


SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
}
"""Default options of the iterative qpsolvers solvers (user ``options`` override them).

Every stage's solution must pass the fallback chain's check, ``1e-6 (1 + |rhs|)`` per
row in velocity units (:data:`~bfr_qp.qp.fallback.CHECK_TOLERANCE`). ProxQP's and OSQP's
own default tolerances are coarser (absolute 1e-5 and 1e-3 in qpsolvers' defaults):
their solutions then failed the check, the chain moved on to its relaxed stages and to
:class:`~bfr_qp.exceptions.InfeasibleError` (in the benchmark, 12 of 40 Panda states
with ProxQP, 22 of 40 with OSQP), and the iterations on those ill-conditioned stages are
where ProxQP's steps of seconds came from. With 1e-9 absolute both pass the check on
every benchmark state.
"""


class QpsolversBackend(SolverBackend):
    """Any qpsolvers solver, through ``qpsolvers.solve_problem``.

    Args:
        solver: qpsolvers solver name (``qpsolvers.available_solvers``).
        options: Keyword options passed to ``qpsolvers.solve_problem``, on top of the
            solver's :data:`SOLVER_DEFAULTS`.

    """

    def __init__(self, solver: str, options: Mapping[str, Any] | None = None):
        super().__init__({**SOLVER_DEFAULTS.get(solver, {}), **(options or {})})
        self.solver = solver
        self.name = QPSOLVERS_PREFIX + solver

    def solve(self, problem: QPProblem) -> np.ndarray | None:
        """Solve with qpsolvers; ``None`` unless it reports a solution found."""
        p = problem
        # Sparse matrices for sparse solvers, OSQP's raise_error: no warning per call.
        (H, G, A), options = solver_call(self.solver, (p.H, p.G, p.A), self.options)
        qp = qpsolvers.Problem(H, p.c, G, p.h, A, p.b, p.lb, p.ub)
        result = qpsolvers.solve_problem(qp, solver=self.solver, **options)
        return result.x if result.found else None


def backend_names() -> list[str]:
    """Every valid solver name: ``"daqp"``, then ``"qpsolvers:NAME"`` and ``"NAME"``."""
    available = sorted(qpsolvers.available_solvers)
    names = ["daqp"] if _daqp is not None else []
    names += [QPSOLVERS_PREFIX + s for s in available]
    names += [s for s in available if s != "daqp"]
    return names


def make_backend(
    solver: str | SolverBackend, options: Mapping[str, Any] | None = None
) -> SolverBackend:
    """The backend named ``solver`` (see the module docstring), with ``options``.

    Raises:
        UnknownNameError: ``solver`` is no valid name; the message lists the valid ones.
        InvalidParameterError: ``options`` is not a dict, or holds qpsolvers-only
            options for the direct DAQP backend.

    """
    if options is not None and not isinstance(options, Mapping):
        raise InvalidParameterError(f"solver_options must be a dict or None, got {type(options)}")
    if isinstance(solver, SolverBackend):
        if options:
            raise InvalidParameterError("solver_options must be None with a SolverBackend object")
        return solver
    if isinstance(solver, str):
        if solver == "daqp" and _daqp is not None:
            return DaqpBackend(options)
        name = solver.removeprefix(QPSOLVERS_PREFIX)
        if name in qpsolvers.available_solvers:
            return QpsolversBackend(name, options)
    raise UnknownNameError(
        f"solver {solver!r} is not available; valid solvers: {', '.join(backend_names())}"
    )
