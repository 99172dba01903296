"""Input checks shared by the ``uncertainty`` package.

Every bad input raises ``ValueError`` naming the parameter and the value.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np


def check_sigma(value: Any, name: str) -> float:
    """A finite, non-negative real scalar, or ``ValueError`` naming ``name`` and the value."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a finite non-negative real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out) or out < 0.0:
        raise ValueError(f"{name} must be a finite non-negative real number, got {value!r}")
    return out


def check_sigma_vector(value: Any, name: str) -> np.ndarray:
    """A scalar (returned as a 0-d array) or a 1-D sequence of finite non-negative reals."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be a non-negative number or a sequence of them, got {value!r}")
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.asarray(check_sigma(value, name))
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a non-negative number or a sequence of them, got {value!r}") from None
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{name} must be a scalar or a non-empty 1-D sequence, got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{name} must be finite and non-negative, got {value!r}")
    return arr


def check_array(value: Any, name: str, *, ndim: tuple[int, ...] | None = None,
                last_dim: int | None = None) -> np.ndarray:
    """A finite float array; optionally with an allowed number of dimensions and last axis size."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real array, got {value!r}") from None
    if ndim is not None and arr.ndim not in ndim:
        raise ValueError(f"{name} must have {' or '.join(map(str, ndim))} dimension(s), "
                         f"got shape {arr.shape}: {value!r}")
    if last_dim is not None and (arr.ndim == 0 or arr.shape[-1] != last_dim):
        raise ValueError(f"{name} must have last dimension {last_dim}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def check_positive_int(value: Any, name: str) -> int:
    """A positive integer (not a bool), or ``ValueError`` naming ``name`` and the value."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_points(value: Any, name: str) -> tuple[np.ndarray, bool]:
    """``value`` as finite points (..., n), a scalar as one point of one axis: (points, was_scalar),
    so a function of points can hand a scalar back as a scalar."""
    points = check_array(value, name)
    return (points.reshape(1), True) if points.ndim == 0 else (points, False)


def check_positive_fields(obj: Any, names: tuple[str, ...]) -> None:
    """ValueError naming the first of ``obj``'s attributes ``names`` that is not finite and > 0."""
    for name in names:
        value = getattr(obj, name)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value!r}: must be finite and > 0")


def check_rng(rng: Any, name: str = "rng") -> np.random.Generator:
    """``numpy.random.Generator`` (seeded by the caller: reproducibility is the caller's job)."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"{name} must be a numpy.random.Generator, got {rng!r}")
    return rng
