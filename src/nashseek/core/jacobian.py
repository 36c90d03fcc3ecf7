"""The Jacobian of a closed loop's field at a rest point, and its spectrum.

The analysis (:mod:`nashseek.analysis.linear`) is built on these, and so is what the core
decides from the local rate itself (:mod:`nashseek.core._auto_gains`: gains chosen when the
loop is built).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Complex, Float

from .state import State

__all__ = [
    "abscissa_at",
    "block_eigenvalues",
    "flat_field",
    "free_entries",
    "rest_jacobian",
    "rest_jvp",
]


def flat_field(loop: Any, at: State, errors: bool):
    """The vector field as a function of the flat state, and the flat rest point."""
    point = loop.to_errors(at) if errors else at
    flat, unravel = ravel_pytree(point)
    field = loop.error_field if errors else loop

    def f(s_flat):
        return ravel_pytree(field(0.0, unravel(s_flat)))[0]

    return f, flat


@eqx.filter_jit
def rest_jacobian(loop: Any, at: State, errors: bool) -> jax.Array:
    """``∂F/∂s`` at ``at`` (in error coordinates where ``errors``), compiled once per
    structure: the gains and the game's numbers are leaves."""
    f, flat = flat_field(loop, at, errors)
    return jax.jacfwd(f)(flat)


@eqx.filter_jit
def rest_jvp(loop: Any, at: State, dv: jax.Array, errors: bool) -> jax.Array:
    """``J dv`` at ``at``, one evaluation of the field (no matrix)."""
    f, flat = flat_field(loop, at, errors)
    return jax.jvp(f, (flat,), (dv,))[1]


def block_eigenvalues(J: Float[np.ndarray, "d d"]) -> Complex[np.ndarray, " d"]:
    """Eigenvalues of ``J`` via its block-triangular structure.

    The strongly connected components of the sparsity graph of ``J`` are the
    diagonal blocks of a permuted block-triangular form, so the spectrum is
    the union of the blocks' spectra. This keeps exactly decoupled parts
    (such as the observer errors) from mixing rounding errors with the rest.
    """
    from scipy.sparse.csgraph import connected_components

    ncomp, labels = connected_components(J != 0, directed=True, connection="strong")
    if ncomp == 1:
        return np.linalg.eigvals(J)
    parts = []
    for c in range(ncomp):
        idx = np.flatnonzero(labels == c)
        parts.append(np.linalg.eigvals(J[np.ix_(idx, idx)]))
    return np.concatenate(parts)


def free_entries(loop: Any, rest: State) -> np.ndarray | None:
    """The flat mask of the coordinates of the local dynamics at ``rest`` (None: all)."""
    frozen = np.concatenate(
        [np.ravel(m) for m in jax.tree_util.tree_leaves(loop.frozen(rest))] or [np.zeros(0)]
    ).astype(bool)
    return None if not frozen.any() else ~frozen


_UNSET: Any = object()


def abscissa_at(loop: Any, rest: State, free: Any = _UNSET) -> float:
    """``max Re λ`` of the Jacobian at ``rest`` (error coordinates, frozen entries left out);
    ``inf`` where the Jacobian is not finite. ``free``: the mask of :func:`free_entries`,
    where the caller has it already (a sweep over gains at one rest point)."""
    J = np.asarray(rest_jacobian(loop, rest, True))
    if free is _UNSET:
        free = free_entries(loop, rest)
    if free is not None:
        J = J[np.ix_(free, free)]
    if not np.all(np.isfinite(J)):
        return float(np.inf)
    return float(np.max(block_eigenvalues(J).real)) if J.size else float(-np.inf)
