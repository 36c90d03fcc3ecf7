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

from .._validation import ChoosesVariant, check_choice, check_gain, check_scalar_leaves
from ..errors import InputError

__all__ = [
    "AbstractActuator",
    "IdealActuator",
    "Saturation",
    "ClipSaturation",
    "TanhSaturation",
    "saturation",
    "SATURATION_KINDS",
]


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

    def check(self) -> None:
        """Raise :class:`~nashseek.errors.InputError` unless this model can run in one
        closed loop (called by :func:`~nashseek.closed_loop`).

        By default every numeric leaf (a bound, a gain) must be a single number: a
        model's numbers are never applied per coordinate, and a batch of them is a
        ``vmap`` over :func:`~nashseek.solve`. Override to check more.
        """
        check_scalar_leaves("actuator", self)


class IdealActuator(AbstractActuator):
    """The identity: the plant receives exactly the commanded input."""

    is_linear: ClassVar[bool] = True

    def __call__(self, t, u):
        return u


class Saturation(AbstractActuator, metaclass=ChoosesVariant):
    """Bounded inputs: each entry of ``u`` limited to ``[-bound, bound]``.

    The variants are subclasses: :class:`ClipSaturation` applies
    ``clip(u, -ū, ū)``, :class:`TanhSaturation` the smooth ``ū tanh(u/ū)``, which
    is close to ``u`` for ``|u| ≪ ū``. ``Saturation(bound, kind="clip" | "tanh")``
    (or :func:`nashseek.saturation`) builds the one ``kind`` names. The bound is a
    leaf (a new bound does not recompile).
    """

    bound: jax.Array

    #: the variant's name (``"clip"`` or ``"tanh"``)
    kind: ClassVar[str]

    @classmethod
    def _variant(cls, bound: Any, kind: str = "clip") -> tuple[type, tuple, dict]:
        return SATURATION_KINDS[check_choice("kind", kind, tuple(SATURATION_KINDS))], (bound,), {}

    def __init__(self, bound: Any, kind: str | None = None):
        # (``Saturation(bound, kind)`` builds the subclass ``kind`` names before this)
        if kind is not None and kind != self.kind:
            raise InputError(
                f"{type(self).__name__} has kind={self.kind!r}, got kind={kind!r}; "
                "ns.Saturation(bound, kind=...) builds the kind it names"
            )
        self.bound = check_gain("bound", bound)


class ClipSaturation(Saturation):
    """``clip(u, -bound, bound)`` (see :class:`Saturation`)."""

    kind: ClassVar[str] = "clip"

    def __call__(self, t, u):
        return jnp.clip(u, -self.bound, self.bound)

    def kinks(self, t, u):
        # the clip's derivative jumps where an entry crosses ±ū (tanh is smooth)
        return jnp.concatenate([jnp.ravel(u - self.bound), jnp.ravel(u + self.bound)])


class TanhSaturation(Saturation):
    """``bound · tanh(u / bound)`` (see :class:`Saturation`)."""

    kind: ClassVar[str] = "tanh"

    def __call__(self, t, u):
        return self.bound * jnp.tanh(u / self.bound)


#: The saturation variants by ``kind``.
SATURATION_KINDS: dict[str, type[Saturation]] = {"clip": ClipSaturation, "tanh": TanhSaturation}


def saturation(bound: Any, kind: str = "clip") -> Saturation:
    """An actuator that bounds each input entry by ``bound`` (see :class:`Saturation`).

    Use it as ``ns.simulate(..., actuator=ns.saturation(1.0))``; the result's
    ``u_applied`` is the bounded input, and the observer (d3) integrates it.
    """
    return SATURATION_KINDS[check_choice("kind", kind, tuple(SATURATION_KINDS))](bound)
