"""The closed-loop state: the plant's ``(x, v)`` and every part's own state, by name."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["State", "zeros_like_dict", "within_bound"]


class State(NamedTuple):
    """The closed-loop state.

    ``x`` and ``v`` are the plant (eq. d1); ``gradient`` and ``velocity``
    the law parts' own states by name; ``measurement`` the measurement
    model's state (empty for the exact measurement); ``hold`` an input held
    between samples (empty in continuous time); ``network`` the communication
    part's memory between samples (what each player last broadcast and heard;
    empty on a perfect network, and held constant in continuous time).
    """

    x: jax.Array
    v: jax.Array
    gradient: dict[str, jax.Array] = {}
    velocity: dict[str, jax.Array] = {}
    measurement: dict[str, jax.Array] = {}
    hold: dict[str, jax.Array] = {}
    network: dict[str, Any] = {}


def zeros_like_dict(d: dict[str, Any]) -> dict[str, Any]:
    """A dict of zeros with the same keys and shapes (derivative of a held value)."""
    return jax.tree_util.tree_map(jnp.zeros_like, d)


def within_bound(tree: Any, bound: Any) -> jax.Array:
    """Whether every entry of ``tree`` is finite and at most ``bound`` in magnitude.

    The one test of a healthy state: the divergence event of :func:`~nashseek.solve`,
    the samples of sampled-data control, the members of a batch and the MPI ranks all
    use it. A scalar boolean array (True for an empty tree).
    """
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return jnp.asarray(True)
    return jnp.all(
        jnp.stack([jnp.all(jnp.isfinite(leaf) & (jnp.abs(leaf) <= bound)) for leaf in leaves])
    )
