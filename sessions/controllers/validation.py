"""Parameter checks shared by the controllers.

Every check raises ``ValueError`` whose message starts with the parameter's name, so a
caller (or a clinician-facing form) can point at the offending field.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def finite_scalar(value: float, name: str) -> float:
    """Return ``value`` as a float, rejecting NaN, infinities and non-scalars."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a real number, got {value!r}") from exc
    if not np.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {x}")
    return x


def positive_scalar(value: float, name: str) -> float:
    """Return ``value`` as a float > 0."""
    x = finite_scalar(value, name)
    if x <= 0.0:
        raise ValueError(f"{name}: must be > 0, got {x}")
    return x


def fraction(value: float, name: str) -> float:
    """Return ``value`` as a float in [0, 1] (assist gains, shares)."""
    x = finite_scalar(value, name)
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"{name}: must lie in [0, 1], got {x}")
    return x


def vector(value: ArrayLike, name: str, size: int | None = None) -> FloatArray:
    """Return a 1-D array of finite floats; a scalar is broadcast when ``size`` is given."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and size is not None:
        arr = np.full(size, float(arr))
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    if size is not None and arr.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {arr}")
    return arr


def nonnegative_vector(value: ArrayLike, name: str, size: int | None = None) -> FloatArray:
    """Return a finite 1-D float array with every entry >= 0 (controller gains)."""
    arr = vector(value, name, size)
    if np.any(arr < 0.0):
        raise ValueError(f"{name}: every entry must be >= 0, got {arr}")
    return arr


def positive_vector(value: ArrayLike, name: str, size: int | None = None) -> FloatArray:
    """Return a finite 1-D float array with every entry > 0 (natural frequencies)."""
    arr = vector(value, name, size)
    if np.any(arr <= 0.0):
        raise ValueError(f"{name}: every entry must be > 0, got {arr}")
    return arr


def float_tuple(values: Sequence[float] | ArrayLike, name: str) -> tuple[float, ...]:
    """Return a tuple of finite floats (frozen dataclass fields must be hashable)."""
    return tuple(float(x) for x in vector(values, name))


def nonnegative_int(value: int, name: str) -> int:
    """Return ``value`` as an int >= 0, rejecting floats such as 1.5."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    if value < 0:
        raise ValueError(f"{name}: must be >= 0, got {value}")
    return int(value)
