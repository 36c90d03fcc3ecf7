"""Measurement models: what a seeking law sees of the plant's ``x`` and ``v``.

The closed loop passes the plant's true state through a measurement model and
gives the law only what comes out. The exact measurement is the default. A
model with its own dynamics (for example a coloured-noise state) keeps them
in ``State.measurement``.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax

__all__ = ["AbstractMeasurement", "ExactMeasurement"]


class AbstractMeasurement(eqx.Module):
    """What the law sees of ``(x, v)``.

    Implement :meth:`__call__`; a model with a state also implements
    :meth:`init` and :meth:`rhs`.
    """

    def init(self, x0: jax.Array, v0: jax.Array) -> dict[str, jax.Array]:
        """The model's own initial state (none by default)."""
        return {}

    @abc.abstractmethod
    def __call__(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """The measured ``(x, v)`` at time ``t``."""

    def rhs(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Time derivative of the model's state."""
        return {}


class ExactMeasurement(AbstractMeasurement):
    """The identity: the law sees the true ``x`` and ``v``."""

    def __call__(self, t, state, x, v):
        return x, v
