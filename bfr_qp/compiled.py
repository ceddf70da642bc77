"""Optional compiled path: numpy kernels compiled by numba, the same source either way.

A *kernel* is a plain function of arrays and floats, written in the subset of numpy
that numba compiles (no objects, no MuJoCo calls, no Python lists). Its module
declares it with :func:`kernel`; what the module then calls is numba's compilation of
that very function when numba is installed (the ``fast`` extra) and not switched off,
and the function itself otherwise. So the math has one source, the numpy function:
the compiled path is the same code, and the tests run both on the same inputs
(``tests/test_compiled.py``: equal to a stated tolerance; numba may reorder floating
point sums, so results agree to rounding, not bit for bit).

Set the environment variable ``BFR_QP_COMPILED=0`` before importing bfr_qp to run the
numpy path with numba installed (``=1``, the default, compiles when numba is there).
Compiled kernels are cached on disk (numba's ``cache=True``): the first run on a
machine compiles them (seconds), later processes load them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

from bfr_qp.exceptions import InvalidParameterError

F = TypeVar("F", bound=Callable[..., Any])

_SWITCH = "BFR_QP_COMPILED"


def _wanted() -> bool:
    """Whether the environment asks for the compiled path (``BFR_QP_COMPILED``)."""
    value = os.environ.get(_SWITCH, "1").strip().lower()
    if value in ("1", "true", "yes", "on", ""):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise InvalidParameterError(f"{_SWITCH} must be 0 or 1, got {value!r}")


def _numba() -> Any:
    """The numba module, or ``None`` when it is not installed or not wanted."""
    if not _wanted():
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


_NUMBA = _numba()

#: Every kernel declared so far: name -> (numpy function, what the library calls).
KERNELS: dict[str, tuple[Callable[..., Any], Callable[..., Any]]] = {}


def enabled() -> bool:
    """Whether kernels run compiled in this process (numba installed and not switched off)."""
    return _NUMBA is not None


def backend() -> str:
    """What runs the kernels: ``"numba X.Y.Z"`` or ``"numpy"`` (the benchmark prints it)."""
    return f"numba {_NUMBA.__version__}" if _NUMBA is not None else "numpy"


def kernel(function: F) -> F:
    """Declare ``function`` a kernel; return its compilation, or itself without numba.

    Args:
        function: A numpy function numba can compile in nopython mode (module docstring).

    Returns:
        ``numba.njit(function, cache=True)`` when :func:`enabled`, else ``function``.
        Either way :data:`KERNELS` maps its qualified name to ``(function, returned)``.
    """
    compiled = function
    if _NUMBA is not None:
        compiled = _NUMBA.njit(cache=True, nogil=True)(function)
    KERNELS[f"{function.__module__}.{function.__qualname__}"] = (function, compiled)
    return compiled


def numpy_path(compiled: Callable[..., Any]) -> Callable[..., Any]:
    """The numpy function behind a kernel (the kernel itself when it is not compiled)."""
    return getattr(compiled, "py_func", compiled)
