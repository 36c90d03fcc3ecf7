"""Actuator models: what the plant receives of the law's command ``u``.

The closed loop applies the actuator between the law and the plant, records
both the commanded and the applied input, and gives the applied input to the
velocity estimates that integrate it (the observer of eq. d3).
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax

__all__ = ["AbstractActuator", "IdealActuator"]


class AbstractActuator(eqx.Module):
    """Maps the commanded input to the applied one. Implement :meth:`__call__`."""

    @abc.abstractmethod
    def __call__(self, t: Any, u: jax.Array) -> jax.Array:
        """The applied input, same shape as ``u``."""


class IdealActuator(AbstractActuator):
    """The identity: the plant receives exactly the commanded input."""

    def __call__(self, t, u):
        return u
