"""Actuator models: what the plant receives of the law's command ``u``.

The closed loop applies the actuator between the law and the plant, records
both the commanded and the applied input, and gives the applied input to the
velocity estimates that integrate it (the observer of eq. d3).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from .._validation import check_choice, check_gain

__all__ = ["AbstractActuator", "IdealActuator", "Saturation", "saturation"]


class AbstractActuator(eqx.Module):
    """Maps the commanded input to the applied one. Implement :meth:`__call__`."""

    #: whether the map is linear (white measurement noise passes through it)
    is_linear: ClassVar[bool] = False

    @abc.abstractmethod
    def __call__(self, t: Any, u: jax.Array) -> jax.Array:
        """The applied input, same shape as ``u``."""

    def kinks(self, t: Any, u: jax.Array) -> jax.Array | None:
        """Switching functions of ``u`` whose sign changes mark the kinks of the map (where
        its derivative jumps), or None for a smooth map. The solver lands its steps on
        them (:class:`~nashseek.core.kinks.KinkController`)."""
        return None


class IdealActuator(AbstractActuator):
    """The identity: the plant receives exactly the commanded input."""

    is_linear: ClassVar[bool] = True

    def __call__(self, t, u):
        return u


class Saturation(AbstractActuator):
    """Bounded inputs: each entry of ``u`` limited to ``[-bound, bound]``.

    ``kind="clip"`` applies ``clip(u, -ū, ū)``; ``kind="tanh"`` the smooth
    ``ū tanh(u/ū)``, which is close to ``u`` for ``|u| ≪ ū``. Build it with
    :func:`nashseek.saturation`. The bound is a leaf (a new bound does not
    recompile).
    """

    bound: jax.Array
    kind: str = eqx.field(static=True, default="clip")

    def __init__(self, bound: Any, kind: str = "clip"):
        self.bound = check_gain("bound", bound)
        self.kind = check_choice("kind", kind, ("clip", "tanh"))

    def __call__(self, t, u):
        if self.kind == "clip":
            return jnp.clip(u, -self.bound, self.bound)
        return self.bound * jnp.tanh(u / self.bound)

    def kinks(self, t, u):
        # the clip's derivative jumps where an entry crosses ±ū; tanh is smooth
        if self.kind != "clip":
            return None
        return jnp.concatenate([jnp.ravel(u - self.bound), jnp.ravel(u + self.bound)])


def saturation(bound: Any, kind: str = "clip") -> Saturation:
    """An actuator that bounds each input entry by ``bound`` (see :class:`Saturation`).

    Use it as ``ns.simulate(..., actuator=ns.saturation(1.0))``; the result's
    ``u_applied`` is the bounded input, and the observer (d3) integrates it.
    """
    return Saturation(bound, kind)
