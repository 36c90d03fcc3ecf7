"""The closed-loop state: the plant's ``(x, v)`` and every part's own state, by name."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["State", "zeros_like_dict"]


class State(NamedTuple):
    """The closed-loop state.

    ``x`` and ``v`` are the plant (eq. d1); ``gradient`` and ``velocity``
    the law parts' own states by name; ``measurement`` the measurement
    model's state (empty for the exact measurement); ``hold`` an input held
    between samples (empty in continuous time).
    """

    x: jax.Array
    v: jax.Array
    gradient: dict[str, jax.Array] = {}
    velocity: dict[str, jax.Array] = {}
    measurement: dict[str, jax.Array] = {}
    hold: dict[str, jax.Array] = {}


def zeros_like_dict(d: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """A dict of zeros with the same keys and shapes (derivative of a held value)."""
    return {k: jnp.zeros_like(v) for k, v in d.items()}
