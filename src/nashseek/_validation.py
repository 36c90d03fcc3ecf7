"""The checkers used at the public boundary of nashseek.

Every public function validates its arguments with these, once, before any
work starts; nothing below the boundary re-validates. Each turns bad input
into :class:`~nashseek.errors.InputError` with a message that names the
argument and says what was expected. NumPy scalars (``np.int64(5)``,
``np.float32(1e-8)``) are accepted wherever Python numbers are, and traced JAX
values pass through so that constructors can be used under ``jit`` and
``vmap``.
"""

from __future__ import annotations

import functools
import inspect
import math
import os
import tempfile
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import equinox as eqx
import jax
import numpy as np

from .errors import InputError

__all__ = [
    "is_traced",
    "check_gain",
    "check_int",
    "check_real",
    "check_range",
    "check_choice",
    "check_mapping",
    "as_vector",
    "as_matrix",
    "as_real_array",
    "check_times",
    "check_output_dir",
    "renamed",
    "deprecated_method",
    "check_scalar_leaves",
    "ChoosesVariant",
]


def is_traced(value: Any) -> bool:
    """Whether ``value`` is an abstract JAX value (inside jit/vmap/grad)."""
    return isinstance(value, jax.core.Tracer)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool | np.bool_) or (
        isinstance(value, np.ndarray) and value.dtype == bool
    )


def check_int(
    name: str, value: Any, *, minimum: int | None = None, maximum: int | None = None
) -> int:
    """An integer (Python or NumPy, not bool) in ``[minimum, maximum]``, as a Python int."""
    if minimum is not None and maximum is not None:
        expected = f"an integer from {minimum} to {maximum}"
    elif minimum is not None:
        expected = f"an integer >= {minimum}"
    elif maximum is not None:
        expected = f"an integer <= {maximum}"
    else:
        expected = "an integer"
    if _is_bool(value) or not isinstance(value, int | np.integer):
        raise InputError(f"{name} must be {expected}, got {_show(value)}")
    out = int(value)
    if (minimum is not None and out < minimum) or (maximum is not None and out > maximum):
        raise InputError(f"{name} must be {expected}, got {out}")
    return out


def check_real(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
) -> float:
    """A finite real number (Python, NumPy or 0-d array) as a Python float.

    ``positive``: also ``> 0``; ``minimum``/``maximum``: inclusive bounds.
    """
    what = "a positive finite number" if positive else "a finite real number"
    if _is_bool(value) or isinstance(value, str | bytes | complex | np.complexfloating):
        raise InputError(f"{name} must be {what}, got {_show(value)}")
    if isinstance(value, jax.Array) and not is_traced(value):
        value = np.asarray(value)
    if isinstance(value, np.ndarray):
        if value.ndim != 0 or value.dtype.kind not in "iuf":
            raise InputError(f"{name} must be {what}, got {_show(value)}")
        value = value.item()
    if not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{name} must be {what}, got {_show(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise InputError(f"{name} must be finite, got {_show(value)}") from None
    if not math.isfinite(out):
        raise InputError(f"{name} must be finite, got {out}")
    if positive and not out > 0:
        raise InputError(f"{name} must be positive, got {out:g}")
    if minimum is not None and out < minimum:
        raise InputError(f"{name} must be >= {minimum:g}, got {out:g}")
    if maximum is not None and out > maximum:
        raise InputError(f"{name} must be <= {maximum:g}, got {out:g}")
    return out


def check_range(name: str, value: Any, *, positive: bool = True) -> tuple[float, float]:
    """A pair ``(low, high)`` of finite numbers with ``low < high`` (and ``low > 0``)."""
    expected = "0 < low < high" if positive else "low < high"
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
        raise InputError(f"{name} must be a pair (low, high) with {expected}, got {_show(value)}")
    if len(value) != 2:
        raise InputError(
            f"{name} must be a pair (low, high) with {expected}, got {len(value)} value(s): "
            f"{_show(value)}"
        )
    lo = check_real(f"{name}[0]", value[0])
    hi = check_real(f"{name}[1]", value[1])
    if not (lo < hi) or (positive and not lo > 0):
        raise InputError(f"{name} must satisfy {expected}, got {(lo, hi)}")
    return lo, hi


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """One of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        options = ", ".join(repr(c) for c in choices)
        raise InputError(f"{name} must be one of {options}, got {_show(value)}")
    return value


def check_mapping(name: str, value: Any, *, what: str = "values") -> dict:
    """A mapping (None gives an empty dict)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InputError(
            f"{name} must be a dict of {what} by name, got {type(value).__name__}: {_show(value)}"
        )
    return dict(value)


def check_gain(name: str, value: Any) -> Any:
    """A positive, finite real gain (or an array of them, to build a batch).

    Traced values are returned unchanged: their values are not known yet.
    Returns the value as a float64 JAX array. A simulation or an analysis
    needs scalar gains; :func:`nashseek.closed_loop` checks that.
    """
    if is_traced(value):
        return value
    if _is_bool(value) or isinstance(value, str | bytes):
        raise InputError(f"{name} must be a positive finite number, got {_show(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a positive finite number, got {_show(value)}") from None
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{name} must be a positive finite number, got {_show(value)}")
    arr = arr.astype(np.float64)
    if arr.size == 0 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        shown = arr.item() if arr.ndim == 0 else arr
        raise InputError(f"{name} must be a positive finite number, got {shown!r}")
    return jax.numpy.asarray(arr)


def as_real_array(name: str, value: Any, *, what: str = "an array of real numbers") -> np.ndarray:
    """A finite float64 NumPy array; strings, complex numbers and ragged input are refused."""
    if isinstance(value, str | bytes) or value is None:
        raise InputError(f"{name} must be {what}, got {_show(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {what}, got {_show(value)}") from None
    if arr.dtype.kind == "c":
        raise InputError(f"{name} must be real, got complex values: {_show(value)}")
    if arr.dtype.kind not in "iuf" or _is_bool(arr):
        raise InputError(f"{name} must be {what}, got {_show(value)}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {_show(arr)}")
    return arr


def as_vector(name: str, value: Any, size: int, *, what: str = "") -> np.ndarray:
    """Convert ``value`` to a finite float64 vector of length ``size``.

    A traced value (inside ``jit``/``vmap``) is only checked for its shape.
    """
    if is_traced(value):
        if tuple(value.shape) != (size,):
            raise InputError(f"{name} must have shape ({size},){what}, got shape {value.shape}")
        return value
    arr = as_real_array(name, value, what=f"an array of {size} real numbers{what}")
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},){what}, got shape {arr.shape}")
    return arr


def as_matrix(name: str, value: Any, *, square: bool = True) -> np.ndarray:
    """A finite, non-empty float64 matrix (square by default)."""
    arr = as_real_array(name, value, what="a matrix of real numbers")
    if arr.ndim != 2 or (square and arr.shape[0] != arr.shape[1]):
        expected = "a square matrix" if square else "a matrix"
        raise InputError(f"{name} must be {expected}, got shape {arr.shape}")
    if arr.size == 0:
        raise InputError(f"{name} must not be empty, got shape {arr.shape}")
    return arr


def check_times(t0: Any, t1: Any, ts: Any, n_points: Any) -> tuple[float, float, np.ndarray]:
    """``t0 < t1`` and the saved times: ``ts`` in ``[t0, t1]``, or ``n_points`` of them."""
    t0 = check_real("t0", t0)
    t1 = check_real("t1", t1)
    if not t1 > t0:
        raise InputError(f"t1 must be greater than t0 = {t0:g}, got t1 = {t1:g}")
    if ts is None:
        n_points = check_int("n_points", n_points, minimum=2)
        return t0, t1, np.linspace(t0, t1, n_points)
    ts = as_real_array("ts", ts, what="a 1-D array of times")
    if ts.ndim != 1 or ts.size == 0:
        raise InputError(f"ts must be a non-empty 1-D array of times, got shape {ts.shape}")
    if np.any(np.diff(ts) < 0):
        raise InputError("ts must be non-decreasing")
    if ts[0] < t0 or ts[-1] > t1:
        raise InputError(
            f"ts must lie in [t0, t1] = [{t0:g}, {t1:g}], got [{ts[0]:g}, {ts[-1]:g}]"
        )
    return t0, t1, ts


def check_output_dir(name: str, value: Any) -> Path:
    """A directory to write into: absent (it will be created) or a writable directory."""
    if not isinstance(value, str | os.PathLike) or not os.fspath(value):
        raise InputError(f"{name} must be a directory path, got {_show(value)}")
    path = Path(value)
    shown = repr(os.fspath(path))
    if path.exists() and not path.is_dir():
        raise InputError(f"{name} {shown} exists and is not a directory")
    parent = path if path.exists() else _existing_parent(path)
    if not parent.is_dir():
        raise InputError(
            f"{name} {shown} lies under {os.fspath(parent)!r}, which is not a directory"
        )
    try:  # the only sure test of writability is to write
        os.rmdir(tempfile.mkdtemp(prefix=".nashseek-probe-", dir=parent))
    except OSError as err:
        raise InputError(f"{name} {shown} is not writable ({err.strerror})") from None
    return path


def _existing_parent(path: Path) -> Path:
    for parent in path.absolute().parents:
        if parent.exists():
            return parent
    return Path("/")  # pragma: no cover - the root always exists


F = TypeVar("F", bound=Callable[..., Any])


def renamed(**old_to_new: str) -> Callable[[F], F]:
    """Accept the old keyword names ``old_to_new`` for one release, with a
    :class:`DeprecationWarning`; giving both the old and the new name is an error."""

    def decorate(fn: F) -> F:
        positional = list(inspect.signature(fn).parameters)

        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            used: list[tuple[str, str]] = []
            for old, new in old_to_new.items():
                if old in kwargs:
                    if new in kwargs or new in positional[: len(args)]:
                        raise InputError(
                            f"give {new}= only ({old}= is its old name, deprecated), not both"
                        )
                    warnings.warn(
                        f"{fn.__name__}({old}=...) is deprecated: use {new}= (the old name "
                        "will be removed in nashseek 0.4)",
                        DeprecationWarning,
                        stacklevel=2,
                    )
                    kwargs[new] = kwargs.pop(old)
                    used.append((old, new))
            try:
                return fn(*args, **kwargs)
            except InputError as err:
                # a message about the new name names the old one the caller wrote too
                named = [(o, n) for o, n in used if n in str(err) and o not in str(err)]
                if not named:
                    raise
                given = ", ".join(f"given as {o}=, the old name of {n}=" for o, n in named)
                raise InputError(f"{err} ({given})") from None

        return wrapper  # type: ignore[return-value]

    return decorate


def check_scalar_leaves(name: str, module: Any) -> None:
    """Refuse a model with a numeric leaf that is not a single number (one loop runs one
    value of each; a batch of values is a ``vmap`` over :func:`~nashseek.solve`)."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(module)
    for path, leaf in leaves:
        shape = np.shape(leaf)
        if shape != ():
            where = jax.tree_util.keystr(path).lstrip(".") or "its value"
            raise InputError(
                f"{name}: {where} of {type(module).__name__} must be a single number for a "
                f"simulation or an analysis, got an array of shape {shape}; it is never applied "
                "per coordinate. To run several values, vmap over ns.solve"
            )


class ChoosesVariant(type(eqx.Module)):  # type: ignore[misc]
    """Metaclass of a user-facing class whose variants are subclasses.

    A class that defines ``_variant`` in its own body (a classmethod taking the
    constructor's arguments and returning ``(variant, args, kwargs)``) builds, when
    called, the variant its arguments name: ``Saturation(1.0, kind="tanh")`` is
    ``TanhSaturation(1.0)``. The variant may be the class itself. Subclasses (which do
    not define ``_variant`` themselves) are built as usual.
    """

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        choose = cls.__dict__.get("_variant")
        if choose is None:
            return super().__call__(*args, **kwargs)
        variant, args, kwargs = choose.__get__(None, cls)(*args, **kwargs)
        if variant is cls:
            return super().__call__(*args, **kwargs)
        return variant(*args, **kwargs)


def deprecated_method(old: str, new: str) -> None:
    """Warn that the method ``old`` is deprecated in favour of ``new`` (for one release)."""
    warnings.warn(
        f"{old} is deprecated: use {new} (the old name will be removed in nashseek 0.4)",
        DeprecationWarning,
        stacklevel=3,
    )


#: The largest integer seed of a ``jax.random`` key.
MAX_SEED = 2**63 - 1


def as_key(name: str, key: Any) -> jax.Array:
    """A ``jax.random`` key from a seed (an integer in ``[0, 2**63 - 1]``) or a key."""
    if isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise InputError(f"{name} must be a single key, got keys of shape {key.shape}")
        return key
    if isinstance(key, jax.Array | np.ndarray) and key.dtype == np.uint32 and key.shape == (2,):
        return jax.random.wrap_key_data(jax.numpy.asarray(key))  # a legacy jax.random.PRNGKey
    if isinstance(key, int | np.integer) and not isinstance(key, bool):
        seed = check_int(name, key, minimum=0)
        if seed > MAX_SEED:
            raise InputError(f"{name} must be an integer seed at most 2**63 - 1, got {seed}")
        return jax.random.key(seed)
    raise InputError(
        f"{name} must be an integer seed >= 0 or a jax.random key (seeds up to 2**63 - 1: "
        f"jax.random.key(seed), or the legacy jax.random.PRNGKey(seed)), got {key!r}"
    )
