"""Input validation shared by the public entry points (raises the project's exceptions)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .exceptions import InvalidParameterError


def _is_text(value: Sequence[object]) -> bool:
    """Whether a list or tuple holds text (a ragged one is left to the conversion)."""
    try:
        return np.asarray(value).dtype.kind in "US"
    except ValueError:
        return False


def as_finite_array(
    value: Sequence[float] | np.ndarray | float,
    name: str,
    shape: tuple[int, ...] | None = None,
    error: type[Exception] = InvalidParameterError,
) -> np.ndarray:
    """Return ``value`` as a float array, checking its shape and that it is finite.

    Text (``"0.5"``, ``["1", "2"]``) is refused, although numpy would parse it.
    """
    if isinstance(value, (str, bytes)) or (isinstance(value, (list, tuple)) and _is_text(value)):
        raise error(f"{name} must be numeric, got text {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be numeric, got {value!r}") from exc
    if shape is not None and arr.shape != shape:
        raise error(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} must be finite, got {arr.tolist()}")
    return arr


def as_positive_float(
    value: float, name: str, error: type[Exception] = InvalidParameterError
) -> float:
    """Return ``value`` as a float, checking that it is finite and strictly positive."""
    if isinstance(value, (str, bytes)):
        raise error(f"{name} must be a number, got text {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(x) or x <= 0.0:
        raise error(f"{name} must be finite and > 0, got {value!r}")
    return x


def as_nonnegative_float(
    value: float, name: str, error: type[Exception] = InvalidParameterError
) -> float:
    """Return ``value`` as a float, checking that it is finite and >= 0."""
    if isinstance(value, (str, bytes)):
        raise error(f"{name} must be a number, got text {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(x) or x < 0.0:
        raise error(f"{name} must be finite and >= 0, got {value!r}")
    return x


def as_rotation_matrix(
    value: np.ndarray, name: str, error: type[Exception] = InvalidParameterError
) -> np.ndarray:
    """Return ``value`` as a 3x3 rotation matrix (orthonormal, det +1 to 1e-6)."""
    R = as_finite_array(value, name, (3, 3), error)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
        raise error(f"{name} must be a rotation matrix (orthonormal, det +1)")
    return R


def as_gain_vector(
    value: float | Sequence[float] | np.ndarray, name: str, size: int = 6
) -> np.ndarray:
    """Return a per-axis gain vector of ``size`` entries from a scalar or a vector (> 0)."""
    arr = as_finite_array(value, name)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise InvalidParameterError(
            f"{name} must be a scalar or have shape ({size},), got {arr.shape}"
        )
    if np.any(arr <= 0.0):
        raise InvalidParameterError(f"{name} must be > 0, got {arr.tolist()}")
    return arr
