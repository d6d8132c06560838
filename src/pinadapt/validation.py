"""Checks at the boundary: shapes, finiteness and ranges, each failing with the argument's name."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from .exceptions import InvalidParameterError, UnknownNameError


def vector(name: str, value, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite float vector, of length ``size`` if given."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, value, f"expected numbers, got {value!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise InvalidParameterError(name, value, f"expected a vector, got an array of shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise InvalidParameterError(name, value, f"expected {size} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(name, value, "must be finite (no NaN or infinity)")
    return arr


def matrix(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    """Return ``value`` as a finite float matrix of the given shape."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, value, f"expected numbers, got {value!r}") from exc
    if arr.shape != shape:
        raise InvalidParameterError(name, value, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(name, value, "must be finite (no NaN or infinity)")
    return arr


def weight(name: str, value, size: int) -> np.ndarray:
    """A weighting matrix (Q, R, P0): a scalar, a diagonal vector or a full symmetric matrix; positive definite."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.ndim == 1:
        arr = np.diag(vector(name, arr, size))
    arr = matrix(name, arr, (size, size))
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-14):
        raise InvalidParameterError(name, value, "must be symmetric")
    if np.linalg.eigvalsh(arr).min() <= 0.0:
        raise InvalidParameterError(name, value, "must be positive definite")
    return arr


def scalar(
    name: str,
    value,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return a finite float within [low, high] (ends open where asked); a bool is not a number here."""
    if isinstance(value, (bool, np.bool_)):
        raise InvalidParameterError(name, value, f"expected a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(name, value, f"expected a number, got {value!r}") from exc
    if not math.isfinite(x):
        raise InvalidParameterError(name, value, "must be finite (no NaN or infinity)")
    if low is not None and (x < low or (low_open and x == low)):
        rng = _range(low, high, low_open, high_open)
        raise InvalidParameterError(name, value, f"must be in {rng}, got {x:g}")
    if high is not None and (x > high or (high_open and x == high)):
        rng = _range(low, high, low_open, high_open)
        raise InvalidParameterError(name, value, f"must be in {rng}, got {x:g}")
    return x


def positive(name: str, value) -> float:
    """A finite float > 0."""
    return scalar(name, value, low=0.0, low_open=True)


def integer(name: str, value, *, low: int = 0) -> int:
    """An int >= low."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise InvalidParameterError(name, value, f"expected an integer, got {value!r}")
    if value < low:
        raise InvalidParameterError(name, value, f"must be >= {low}, got {value}")
    return int(value)


def inertia_problem(I: np.ndarray, rtol: float = 1e-6) -> str | None:
    """Why a (3, 3) rotational inertia about the centre of mass [kg m^2] is not a rigid body's, or None.

    It must be symmetric, positive semi-definite and its principal moments (eigenvalues) a <= b <= c must satisfy
    the triangle inequality a + b >= c (both to ``rtol`` of the largest moment, the rounding of printed values).
    """
    I = np.asarray(I, dtype=float)
    scale = max(float(np.abs(I).max()), 1e-300)
    if not np.allclose(I, I.T, rtol=0.0, atol=rtol * scale):
        return "the inertia tensor is not symmetric"
    w = np.linalg.eigvalsh(0.5 * (I + I.T))
    moments = "(" + ", ".join(f"{x:.6g}" for x in w) + ") kg m^2"
    if w[0] < -rtol * scale:
        return f"the inertia tensor is not positive semi-definite (principal moments {moments})"
    if w[0] + w[1] < w[2] * (1 - rtol) - 1e-300:
        return (
            f"the inertia violates the triangle inequality (principal moments {moments}: "
            f"{w[0]:.6g} + {w[1]:.6g} < {w[2]:.6g}); no rigid body has it"
        )
    return None


def choice(kind: str, name: str, choices: Iterable[str]) -> str:
    """``name`` if it is one of ``choices``, else an :class:`UnknownNameError` listing them."""
    choices = list(choices)
    if name not in choices:
        raise UnknownNameError(kind, name, choices)
    return name


def _range(low, high, low_open, high_open) -> str:
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"
