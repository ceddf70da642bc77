"""Solver backends of the QP controller: one problem form, named solvers (docs/qp.md).

Every stage of :class:`~bfr_qp.qp.QPController`'s fallback chain hands a backend one
:class:`QPProblem`::

    min 1/2 x' H x + c' x   s.t.   G x <= h,   A x = b,   lb <= x <= ub

The backend is chosen by name, explicitly, when the controller is built:

- ``"daqp"``: :class:`DaqpBackend`, DAQP called directly (the call qpsolvers' DAQP
  interface makes, without its per-call conversions; the fallback chain's first stage
  calls DAQP's C function on arrays kept per problem shape, :class:`DaqpBuffers`);
- ``"qpsolvers:NAME"``: :class:`QpsolversBackend`, ``qpsolvers.solve_problem`` with
  ``solver=NAME`` for any solver of ``qpsolvers.available_solvers`` (also DAQP, as
  ``"qpsolvers:daqp"``);
- ``"NAME"`` for any other available qpsolvers solver (``"quadprog"``, ``"proxqp"``,
  ...): short for ``"qpsolvers:NAME"``. Only ``"daqp"`` has a direct backend.

Any object with a ``name`` and a ``solve(problem)`` (a :class:`SolverBackend`) may be
passed instead of a name.
"""

from __future__ import annotations

import ctypes
import inspect
from collections.abc import Callable, Mapping
from ctypes import c_double, c_int, c_void_p
from dataclasses import dataclass
from importlib import metadata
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
_DAQP_C_RELEASE = "0.11.0"  # the daqp release whose C structs the classes below lay out


class _DaqpProblem(ctypes.Structure):
    """DAQP's ``DAQPProblem`` (its ``types.h``, release :data:`_DAQP_C_RELEASE`)."""

    _fields_ = [
        ("n", c_int),
        ("m", c_int),
        ("ms", c_int),
        ("H", c_void_p),
        ("f", c_void_p),
        ("A", c_void_p),
        ("bupper", c_void_p),
        ("blower", c_void_p),
        ("sense", c_void_p),
        ("break_points", c_void_p),
        ("nh", c_int),
        ("problem_type", c_int),
    ]


_DAQP_INT_SETTINGS = frozenset({"cycle_tol", "iter_limit", "eq_reduction", "presolve"})
_DAQP_SETTINGS = (  # DAQPSettings' fields in order; daqp.solve takes each as a keyword
    "primal_tol dual_tol zero_tol pivot_tol progress_tol cycle_tol iter_limit fval_bound "
    "eps_prox eta_prox rho_soft rel_subopt abs_subopt sing_tol refactor_tol time_limit "
    "w_soft eq_reduction presolve"
).split()


class _DaqpSettings(ctypes.Structure):
    """DAQP's ``DAQPSettings`` (release :data:`_DAQP_C_RELEASE`)."""

    _fields_ = [
        (name, c_int if name in _DAQP_INT_SETTINGS else c_double) for name in _DAQP_SETTINGS
    ]


class _DaqpResult(ctypes.Structure):
    """DAQP's ``DAQPResult`` (release :data:`_DAQP_C_RELEASE`)."""

    _fields_ = [
        ("x", c_void_p),
        ("lam", c_void_p),
        ("fval", c_double),
        ("soft_slack", c_double),
        ("exitflag", c_int),
        ("iter", c_int),
        ("nodes", c_int),
        ("solve_time", c_double),
        ("setup_time", c_double),
    ]


def _daqp_c_call(options: Mapping[str, Any]) -> tuple[Callable[..., None], Any] | None:
    """DAQP's C function ``daqp_quadprog`` and its settings for ``options``, or ``None``.

    ``daqp.solve`` fills the same three structs and calls that function; its Python
    wrapper costs about three times the solve of a step's problem. The structs are laid
    out as in daqp :data:`_DAQP_C_RELEASE`, so the call is made only with that release
    installed, with every setting named by ``daqp.solve`` (the defaults are its own)
    and with options that are all settings; otherwise ``None`` (``daqp.solve`` is used).
    """
    try:
        if _daqp is None or metadata.version("daqp") != _DAQP_C_RELEASE:
            return None
        defaults = inspect.signature(_daqp.solve).parameters
        settings = {name: defaults[name].default for name in _DAQP_SETTINGS}
        if not set(options) <= settings.keys():
            return None
        settings.update(options)
        struct = _DaqpSettings(**settings)
        function = ctypes.CDLL(_daqp.__file__).daqp_quadprog
    except (ImportError, LookupError, TypeError, ValueError, OSError, AttributeError):
        return None  # no daqp metadata, a setting daqp.solve lacks, no such symbol...
    function.argtypes = (c_void_p, c_void_p, c_void_p)
    function.restype = None
    return function, struct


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


class DaqpBuffers:
    """DAQP's stacked problem of one shape, filled in place by each solve (kept per shape).

    The arrays DAQP reads and writes (:meth:`DaqpBackend.buffers`): ``rows`` is
    ``[G; A]``; ``vectors`` is ``[c; bupper; blower]`` with views ``c`` (the linear
    term), ``bupper`` (``[ub; h; b]``) and ``blower`` (``lb``, then ``-inf`` on the
    general rows: ``G`` is one-sided and DAQP bounds an equality by ``bupper``);
    ``sense`` holds DAQP's constraint types, 0 on the box and ``G``, 5 (equality) on
    ``A`` (as ``template``), and DAQP marks its working set in it, so it is written
    again before every solve (:func:`~bfr_qp.qp.fallback.velocity_rows`); ``x``
    receives the solution of a C call (:meth:`DaqpBackend.solve_filled`), whose
    structs point at these arrays.
    """

    def __init__(self, ms: int, mineq: int, meq: int, n: int):
        m = ms + mineq + meq
        self.rows = np.zeros((mineq + meq, n))
        self.vectors = np.empty(n + 2 * m)
        self.c, self.bupper = self.vectors[:n], self.vectors[n : n + m]
        self.blower = self.vectors[n + m :]
        self.blower[ms:] = -_DAQP_INF
        self.template = np.zeros(m, dtype=_SENSE_DTYPE)
        self.template[ms + mineq :] = 5
        self.sense = self.template.copy()
        self.x, self.lam = np.empty(n), np.empty(m)
        address = _address
        self.problem = _DaqpProblem(
            n, m, ms, None, address(self.c), address(self.rows) if mineq + meq else None,
            address(self.bupper), address(self.blower), address(self.sense), None, 0, 0,
        )  # fmt: skip
        self.result = _DaqpResult(address(self.x), address(self.lam))
        # The C call's pointer arguments, built once (converting ints costs every call).
        self.addresses = (
            c_void_p(ctypes.addressof(self.result)),
            c_void_p(ctypes.addressof(self.problem)),
        )
        self.H: np.ndarray | None = None  # the Hessian the problem struct points at
        self._H_data: np.ndarray | None = None

    def point_at(self, H: np.ndarray) -> None:
        """Point the problem struct at the Hessian ``H`` (kept while it is the same object).

        Raises:
            ValueError: ``H`` is not ``(n, n)``.

        """
        n = self.c.size
        if H.shape != (n, n):
            raise ValueError(f"H must have shape ({n}, {n}), got {H.shape}")
        own = H.dtype == np.float64 and H.flags.c_contiguous
        data = H if own else np.ascontiguousarray(H, dtype=np.float64)
        self.problem.H = _address(data)
        self._H_data = data  # keeps the memory the struct points at alive
        self.H = H if own else None  # a copy is made again for every solve


def _address(array: np.ndarray) -> int:
    """Address of ``array``'s first element."""
    return int(array.__array_interface__["data"][0])


class DaqpBackend(SolverBackend):
    """DAQP called directly: the box as simple bounds, equalities as sense-5 rows."""

    name = "daqp"

    def __init__(self, options: Mapping[str, Any] | None = None):
        super().__init__(options)
        if _daqp is None:  # pragma: no cover - daqp is a runtime dependency
            raise UnknownNameError("solver 'daqp' needs the daqp package, which is not installed")
        self._cache: dict[tuple[int, ...], DaqpBuffers] = {}
        self._last: tuple[tuple[int, ...], DaqpBuffers] | None = None
        bad = sorted(_QPSOLVERS_ONLY_OPTIONS & set(self.options))
        if bad:
            raise InvalidParameterError(
                f"solver_options {bad} are qpsolvers options; use solver='qpsolvers:daqp' "
                "to pass them, or drop them for the direct DAQP backend"
            )
        self._set_c_call()

    def _set_c_call(self) -> None:
        """The C call and its settings struct for the current :attr:`options`."""
        self._c_options = dict(self.options)
        self._c_call = _daqp_c_call(self._c_options)
        settings = None if self._c_call is None else self._c_call[1]
        self._settings_address = c_void_p(0 if settings is None else ctypes.addressof(settings))

    @property
    def calls_c(self) -> bool:
        """Whether :meth:`solve_filled` calls DAQP's C function (else ``daqp.solve``)."""
        if self.options != self._c_options:  # options changed since: settings again
            self._set_c_call()
        return self._c_call is not None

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
        buf = self.buffers(ms, mineq, meq, p.c.size)
        daqp_rows(buf.rows, buf.bupper, buf.blower, p.lb, p.ub, p.G, p.h, p.A, p.b, 1.0)
        # DAQP marks its working set in sense: a fresh copy every call.
        x, _, exitflag, _ = _daqp.solve(
            p.H, p.c, buf.rows, buf.bupper, buf.blower, buf.template.copy(), **self.options
        )
        return x if exitflag > 0 else None

    def solve_filled(self, H: np.ndarray, buffers: DaqpBuffers) -> np.ndarray | None:
        """DAQP on ``buffers`` as filled (``c``, rows, bounds; ``sense`` set to its template).

        Calls DAQP's C function on the buffers' structs when :attr:`calls_c`, else
        ``daqp.solve`` on the same arrays: the same function on the same numbers
        either way. Returns the solution (a new array) or ``None`` unless DAQP's exit
        flag is positive.
        """
        x = self.solve_in_place(H, buffers)
        return x.copy() if x is buffers.x else x

    def solve_in_place(self, H: np.ndarray, buffers: DaqpBuffers) -> np.ndarray | None:
        """:meth:`solve_filled` without the copy: the C call's solution is ``buffers.x``.

        That array is overwritten by the next solve on the same buffers: the caller
        reads it before (the fallback chain's first stage forms the accepted step from
        it, :func:`~bfr_qp.qp.controller.checked_step`).
        """
        buf = buffers
        if self.options != self._c_options:  # options changed since: settings again
            self._set_c_call()
        if self._c_call is None:
            x, _, exitflag, _ = _daqp.solve(
                H, buf.c, buf.rows, buf.bupper, buf.blower, buf.sense, **self.options
            )
            return x if exitflag > 0 else None
        if H is not buf.H:
            buf.point_at(H)
        self._c_call[0](*buf.addresses, self._settings_address)
        return buf.x if buf.result.exitflag > 0 else None

    def buffers(self, ms: int, mineq: int, meq: int, n: int) -> DaqpBuffers:
        """The :class:`DaqpBuffers` of this problem shape (kept, the last 17 shapes)."""
        key = (ms, mineq, meq, n)
        last = self._last
        if last is not None and last[0] == key:  # the common case: the shape of the last call
            return last[1]
        cached = self._cache.get(key)
        if cached is None:
            cached = DaqpBuffers(ms, mineq, meq, n)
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
    scale: float,
) -> None:
    """Fill DAQP's stacked problem in place: the box, then ``G x <= h``, then ``A x = b``.

    ``rows`` holds ``[G; A]``; ``bupper`` is ``[ub; h; b]`` and ``blower`` starts with
    ``lb`` (its entries for the general rows are left as they are: ``-inf``). The bounds
    and right-hand sides are written times ``scale`` (entry by entry; 1 writes them as
    they are, exactly), e.g. ``1 / dt`` for a stage in velocity units
    (:func:`~bfr_qp.qp.fallback.velocity_rows`).
    """
    ms = ub.size
    for j in range(ms):
        bupper[j] = ub[j] * scale
        blower[j] = lb[j] * scale
    mineq = 0
    if G is not None and h is not None:
        mineq = h.size
        for i in range(mineq):
            bupper[ms + i] = h[i] * scale
        rows[:mineq] = G
    if A is not None and b is not None:
        for i in range(b.size):
            bupper[ms + mineq + i] = b[i] * scale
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
