"""Checking ``solver_options`` when a controller is built, and quiet solver calls.

An unknown option used to be accepted and then fail every solve (each step ending in
:class:`~bfr_qp.exceptions.InfeasibleError`). :func:`check_solver_options` rejects it at
construction with :class:`~bfr_qp.exceptions.InvalidParameterError`, naming the key and,
where bfr_qp knows them, the solver's accepted keys (DAQP: the settings of
``daqp.solve``; OSQP: its settings); for the other solvers a trial solve of a
one-variable QP with the options finds what the solver refuses.

:func:`solver_call` gives what a qpsolvers solver needs to run without warnings on every
call: solvers that take only sparse matrices (OSQP) get ``scipy.sparse`` CSC matrices
(qpsolvers warns each time it converts dense ones), and OSQP gets ``raise_error=False`` (OSQP warns that its default
will change; bfr_qp reads a failed solve from the result, as that default does).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from functools import cache
from types import SimpleNamespace
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sparse

from ..exceptions import InvalidParameterError

__all__ = ["accepted_options", "check_solver_options", "solver_call"]

# daqp.solve arguments that describe the problem, not settings (the backend sets them).
_DAQP_PROBLEM_ARGS = frozenset(
    {"H", "f", "A", "bupper", "blower", "sense", "break_points", "is_avi", "primal_start"}
)
_QPSOLVERS_COMMON = frozenset({"initvals", "verbose"})


@cache
def _daqp_settings() -> frozenset[str]:
    import daqp

    return frozenset(inspect.signature(daqp.solve).parameters) - _DAQP_PROBLEM_ARGS


@cache
def _osqp_settings() -> frozenset[str]:
    import osqp

    solver = osqp.OSQP()
    eye = sparse.csc_matrix(np.eye(1))
    solver.setup(eye, np.zeros(1), eye, -np.ones(1), np.ones(1), verbose=False)
    names = {k for k in dir(solver.settings) if not k.startswith("_")}
    return frozenset(names | {"raise_error"})


def accepted_options(backend_name: str) -> frozenset[str] | None:
    """The option names a backend accepts, or ``None`` where bfr_qp does not know them.

    Args:
        backend_name: ``"daqp"`` (direct DAQP) or ``"qpsolvers:NAME"``.
    """
    if backend_name == "daqp":
        return _daqp_settings()
    if backend_name == "qpsolvers:daqp":
        return _daqp_settings() | _QPSOLVERS_COMMON
    if backend_name == "qpsolvers:osqp":
        return _osqp_settings() | _QPSOLVERS_COMMON
    return None


def solver_call(
    solver: str, matrices: tuple[np.ndarray | None, ...], options: Mapping[str, Any]
) -> tuple[tuple[Any, ...], dict[str, Any]]:
    """Matrices and options for ``qpsolvers.solve_problem`` with ``solver``, warning-free.

    Args:
        solver: qpsolvers solver name.
        matrices: ``(P, G, A)`` (any may be ``None``).
        options: The user's solver options.

    Returns:
        ``(matrices, options)``: CSC matrices for a sparse-only solver, and for OSQP the
        option ``raise_error=False`` unless the user set it.
    """
    out = dict(options)
    if solver in qpsolvers.sparse_solvers and solver not in qpsolvers.dense_solvers:
        matrices = tuple(None if M is None else sparse.csc_matrix(M) for M in matrices)
    if solver == "osqp":
        out.setdefault("raise_error", False)
    return matrices, out


def check_solver_options(backend: Any, argument: str = "solver_options") -> None:
    """Reject options the backend's solver does not accept (module docstring).

    Args:
        backend: A :class:`~bfr_qp.qp.backends.SolverBackend` (its ``name``, ``options``
            and ``solve``).
        argument: Argument name for the message.

    Raises:
        InvalidParameterError: An option is not among the solver's accepted keys, or the
            solver refuses the options on a one-variable trial problem.
    """
    options = dict(backend.options)
    if not options:
        return
    accepted = accepted_options(backend.name)
    if accepted is not None:
        unknown = sorted(set(options) - accepted)
        if unknown:
            raise InvalidParameterError(
                f"{argument} {unknown} are not options of solver {backend.name!r}; "
                f"accepted: {sorted(accepted)}"
            )
    # A one-variable problem with the fields of bfr_qp.qp.backends.QPProblem.
    trial = SimpleNamespace(
        H=np.eye(1), c=np.zeros(1), G=None, h=None, A=None, b=None, lb=-np.ones(1), ub=np.ones(1)
    )
    try:
        backend.solve(trial)
    except Exception as exc:  # noqa: BLE001 - any refusal of the options is reported
        raise InvalidParameterError(
            f"{argument} {sorted(options)} are refused by solver {backend.name!r}: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
