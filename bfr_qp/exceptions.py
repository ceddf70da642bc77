"""Exception hierarchy of bfr_qp.

Every error the library raises on bad input derives from :class:`BfrError`, so a
caller can catch one class. The subclasses also derive from the matching builtin
(``ValueError``, ``KeyError``, ``RuntimeError``) so generic handlers keep working.
"""

from __future__ import annotations


class BfrError(Exception):
    """Base class of every exception raised by bfr_qp."""


class InvalidParameterError(BfrError, ValueError):
    """A scalar or array parameter is out of range, NaN or of the wrong shape."""


class InvalidRegionError(InvalidParameterError):
    """Bounds of region A are inconsistent (lo > 0, hi < 0, NaN, lo >= hi, ...)."""


class DeadZoneError(InvalidParameterError):
    """Saturation limits and gain that eq. 12 cannot honour for the given bounds."""


class InvalidPathError(InvalidParameterError):
    """A nominal path is ill-defined or sampled outside its time range."""


class InvalidModelError(BfrError, ValueError):
    """A robot model, frame or frame type cannot be used."""


class UnknownNameError(BfrError, KeyError):
    """A name (robot, scenario, method, solver) is not known; lists the valid ones."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable.
        return str(self.args[0]) if self.args else ""


class InvalidConfigurationError(InvalidParameterError):
    """A joint configuration has the wrong size, is not finite or is out of limits."""


class InfeasibleError(BfrError, RuntimeError):
    """No fallback could produce a joint velocity (QP infeasible at every stage)."""


class NumericalError(BfrError, RuntimeError):
    """A computation produced NaN or inf."""


class MethodUnavailableError(BfrError, RuntimeError):
    """A compared method of the harness cannot be imported or built (never skipped)."""


class MissingDependencyError(BfrError, ImportError):
    """An optional extra a call needs is not installed (the message names the extra)."""


class NotCopyableError(BfrError, TypeError):
    """An object that cannot be copied or pickled soundly (a controller: build a new one)."""


class BfrWarning(UserWarning):
    """Something bfr_qp can work with but the user should know (missing limits, ...)."""
