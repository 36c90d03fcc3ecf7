"""Small argument checks shared across the package.

They turn bad input into :class:`~nashseek.errors.InputError` with a message
that names the argument, and they leave traced JAX values alone so that the
same constructors can be used under ``jit`` and ``vmap``.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import numpy as np

from .errors import InputError


def is_traced(value: Any) -> bool:
    """Whether ``value`` is an abstract JAX value (inside jit/vmap/grad)."""
    return isinstance(value, jax.core.Tracer)


def check_gain(name: str, value: Any) -> Any:
    """Check that a gain is a positive, finite real number (or a batch of them).

    Traced values are returned unchanged: their values are not known yet.
    Returns the value as a float64 array (a scalar unless a batch was given).
    """
    if is_traced(value):
        return value
    if isinstance(value, bool | np.bool_) or (
        isinstance(value, np.ndarray) and value.dtype == bool
    ):
        raise InputError(f"{name} must be a positive finite number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive finite number, got {value!r}") from None
    if arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        shown = arr.item() if arr.ndim == 0 else arr
        raise InputError(f"{name} must be a positive finite number, got {shown!r}")
    return jax.numpy.asarray(arr)


def as_vector(name: str, value: Any, size: int, *, what: str = "") -> np.ndarray:
    """Convert ``value`` to a finite float64 vector of length ``size``.

    A traced value (inside ``jit``/``vmap``) is only checked for its shape.
    """
    if is_traced(value):
        if tuple(value.shape) != (size,):
            raise InputError(f"{name} must have shape ({size},){what}, got shape {value.shape}")
        return value
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            f"{name} must be an array of {size} real numbers{what}, got {value!r}"
        ) from None
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},){what}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr}")
    return arr


def check_real(name: str, value: Any, *, positive: bool = False) -> float:
    """A finite real number (``positive=True``: also ``> 0``) as a Python float."""
    if isinstance(value, bool | np.bool_) or isinstance(value, str | bytes):
        raise InputError(f"{name} must be a real number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(out):
        raise InputError(f"{name} must be finite, got {value!r}")
    if positive and not out > 0:
        raise InputError(f"{name} must be positive, got {value!r}")
    return out
