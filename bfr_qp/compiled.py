"""Optional compiled path: numpy kernels compiled by numba, the same source either way.

A *kernel* is a plain function of arrays and floats, written in the subset of numpy
that numba compiles (no objects, no MuJoCo calls, no Python lists). Its module
declares it with :func:`kernel`; what the module then calls is numba's compilation of
that very function when numba is installed (a dependency of bfr_qp) and not switched
off, and the function itself otherwise (an install without numba runs the numpy path). So the math has one source, the numpy function:
the compiled path is the same code, and the tests run both on the same inputs
(``tests/test_compiled.py``: equal to a stated tolerance; numba may reorder floating
point sums, so results agree to rounding, not bit for bit).

Set the environment variable ``BFR_QP_COMPILED=0`` before importing bfr_qp to run the
numpy path with numba installed (``=1``, the default, compiles when numba is there).
Compiled kernels are cached on disk (numba's ``cache=True``): the first run on a
machine compiles them (about a minute for all; ``make setup`` does it once,
``python -m bfr_qp.harness.warm``), later processes load them. A cached kernel holds
the kernels it calls compiled into it, possibly from other modules, while numba checks
only the kernel's own file for changes; so every kernel of bfr_qp is cached with one
stamp, a hash of all the library's sources (not the harness): a change to any of them
recompiles all, and a kernel never runs with an older copy of one it calls.

numba's cache is a per-kernel index (signature -> data file) that a process reads,
extends and writes back without a lock. Two processes compiling new signatures of one
kernel at once (the workers of ``bfr-qp compare --jobs 2``) can give two signatures the
same data file; the index then maps a signature to code compiled for another one. numba
registers a loaded entry under the signature it holds, so the asked-for signature is
never registered and is loaded again on every call (seconds a call, and the loaded
code is never freed). Each kernel's cache is therefore guarded (:func:`_guard_cache`):
writes take an exclusive lock on a file beside the index, reads a shared one, and an
entry whose signature is not the one asked for counts as a miss (compiled and written
again, which repairs the index).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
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


_PACKAGE = Path(__file__).resolve().parent


def source_stamp(root: Path = _PACKAGE) -> str:
    """SHA-256 of every ``.py`` file under ``root`` outside ``harness/``, names and contents.

    The cache stamp of every kernel (module docstring): it changes when any source a
    kernel could call changes.
    """
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        relative = path.relative_to(root).as_posix()
        if relative.startswith("harness/"):
            continue
        digest.update(relative.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _stamped_locators() -> bool:
    """Put cache locators with the package stamp first in numba's list (module docstring).

    Each one is numba's own locator (user-given ``NUMBA_CACHE_DIR``, the package's
    ``__pycache__``, the user-wide cache) for bfr_qp's files, with :func:`source_stamp`
    instead of the one file's hash. Returns ``False`` when numba's caching module does
    not have the classes this needs (the kernels are then compiled in every process,
    not cached).
    """
    try:
        from numba.core import caching
    except ImportError:
        return False

    def named(name: str) -> Any:  # older numba releases spell these with a leading "_"
        return getattr(caching, name, None) or getattr(caching, "_" + name, None)

    impl = named("CacheImpl")
    bases = [named(n) for n in ("UserProvidedCacheLocator", "InTreeCacheLocator")]
    bases.append(named("UserWideCacheLocator"))
    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list) or None in bases:
        return False
    stamp = source_stamp()

    def stamped(base: Any) -> Any:
        class Stamped(base):
            def get_source_stamp(self) -> str:
                return stamp

            @classmethod
            def from_function(cls, py_func: Any, py_file: str) -> Any:
                if not Path(py_file).resolve().is_relative_to(_PACKAGE):
                    return None
                return super().from_function(py_func, py_file)

        Stamped.__name__ = Stamped.__qualname__ = f"BfrQp{base.__name__}"
        return Stamped

    if not any(getattr(c, "__name__", "").startswith("BfrQp") for c in classes):
        classes[:0] = [stamped(base) for base in bases]
    return True


_NUMBA = _numba()
_CACHED = _NUMBA is not None and _stamped_locators()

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
        compiled = _NUMBA.njit(cache=_CACHED)(function)
        _guard_cache(compiled)
    KERNELS[f"{function.__module__}.{function.__qualname__}"] = (function, compiled)
    return compiled


@contextlib.contextmanager
def _file_lock(path: str, exclusive: bool) -> Iterator[None]:
    """``flock`` on ``path`` (created if needed); no lock where that is not possible."""
    try:
        import fcntl

        handle = open(path, "a+b")  # noqa: SIM115 - closed below
    except (ImportError, OSError):  # no fcntl (Windows), or a read-only cache
        yield
        return
    try:
        fcntl.flock(handle, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        handle.close()  # releases the lock


def _guard_cache(dispatcher: Any) -> bool:
    """Lock a kernel's cache index and refuse entries of another signature (module docstring).

    Returns ``False`` when the dispatcher has no cache this understands (left as it is).
    """
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(cache, "_cache_file", None)
    index_path = getattr(index, "_index_path", None)
    if cache is None or index is None or not isinstance(index_path, str):
        return False
    lock_path = index_path + ".lock"
    load, save = cache.load_overload, index.save

    def checked_load(sig: Any, target_context: Any) -> Any:
        with _file_lock(lock_path, exclusive=False):
            result = load(sig, target_context)
        if result is not None and tuple(result.signature.args) != tuple(sig):
            return None  # code compiled for another signature: compile this one again
        return result

    def locked_save(key: Any, data: Any) -> None:
        with _file_lock(lock_path, exclusive=True):
            save(key, data)

    cache.load_overload = checked_load
    index.save = locked_save
    return True


def numpy_path(compiled: Callable[..., Any]) -> Callable[..., Any]:
    """The numpy function behind a kernel (the kernel itself when it is not compiled)."""
    return getattr(compiled, "py_func", compiled)
