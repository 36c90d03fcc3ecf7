"""Input maps: what the plant receives for the law's acceleration command.

Every law commands an acceleration, ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)``, and its velocity
estimate (the observer of eq. d3) integrates that command, after the actuator model. A
double integrator takes it as it is. A robot arm (:class:`~nashseek.EulerLagrange`,
``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ``) takes a torque: the law's input map is the stage
between the two, which turns the command into the plant's input from the measured position
``q`` and the law's own velocity estimate ``ŵ`` (never the velocity, which is not measured).
The loop (:class:`~nashseek.core.closed_loop.ClosedLoop`) applies it after the actuator;
the law's estimators keep seeing the acceleration command.

- :class:`DirectInput` (every law's default): the plant receives the command.
- :class:`ComputedTorque` (:func:`~nashseek.computed_torque`): certainty-equivalent
  computed torque, ``τ_i = M_i(q_i) u_i + C_i(q_i, ŵ_i) ŵ_i + G_i(q_i)``, from the plant's
  own model or from a controller's model that differs from it (``model=``). With the exact
  model and ``ŵ = q̇`` the arm moves as a double integrator, ``q̈ = u``; at the equilibrium
  (``q̇ = ŵ = 0``) the linearisation is the double-integrator loop's, whatever the law.
- :class:`GravityCompensation` (:func:`~nashseek.passivity_based`): ``τ_i = G_i(q_i) + u_i``,
  no model inversion. With the high-pass-filter law (:func:`~nashseek.filter_based`, whose
  ``ŵ`` is a dirty derivative of ``q``) it is the position-only PD-plus-gravity law of robot
  control (Kelly, 1993; Berghuis and Nijmeijer, 1993) with the players' pseudo-gradient in
  place of the position error: ``τ_i = G_i(q_i) - k1 ∂_i f_i(ξ_i) - k1 ϑ_i``.

A map of one's own (a motor model, a transmission) subclasses :class:`AbstractInputMap` and
is attached with :func:`~nashseek.laws.with_input_map` (:mod:`nashseek.laws.torque`); it
then runs in every path a law runs in.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError

__all__ = [
    "AbstractInputMap",
    "DirectInput",
    "AbstractModelInputMap",
    "ComputedTorque",
    "GravityCompensation",
]


class AbstractInputMap(eqx.Module):
    """The stage between a law and the plant (see the module docstring).

    Implement ``__call__(t, x, w_hat, u, plant) -> input``: the plant's input, shaped like
    ``u``, from the measured positions ``x``, the law's velocity estimate ``w_hat`` and the
    applied acceleration command ``u`` (all ``(n,)``: every coordinate of the game), given
    the loop's ``plant`` (an :class:`~nashseek.AbstractPlant`). Override :meth:`check` to
    refuse a plant the map cannot serve, and :meth:`check_at` to check a model at the
    initial positions.
    """

    #: True only for :class:`DirectInput`: the loop then passes the command on unchanged
    is_direct: ClassVar[bool] = False

    @abc.abstractmethod
    def __call__(self, t: Any, x: jax.Array, w_hat: jax.Array, u: jax.Array, plant: Any) -> Any:
        """The plant's input."""

    def check(self, plant: Any) -> None:
        """Raise :class:`~nashseek.errors.InputError` unless the map can serve ``plant``
        (called when the loop is built)."""

    def check_at(self, x: np.ndarray) -> None:
        """Raise :class:`~nashseek.errors.InputError` unless the map's model is valid at the
        initial positions ``x`` (called when a run is prepared)."""

    @property
    def label(self) -> str:
        """The map's name in reprs and messages."""
        return type(self).__name__


class DirectInput(AbstractInputMap):
    """The plant receives the law's command as it is (every law's default)."""

    is_direct: ClassVar[bool] = True

    def __call__(self, t, x, w_hat, u, plant):
        return u


class AbstractModelInputMap(AbstractInputMap):
    """An input map that uses a model of the plant: the plant's own (``model=None``), or a
    controller's model given as ``plants=`` is (one plant, or one per player), which the loop
    resolves when it is built (:meth:`resolved`)."""

    model: Any = None

    def resolved(self, model: Any) -> AbstractModelInputMap:
        """This map with its model resolved to one loop plant (done by the loop)."""
        return eqx.tree_at(lambda m: m.model, self, model, is_leaf=lambda node: node is None)

    def _model(self, plant: Any) -> Any:
        return plant if self.model is None else self.model

    def check(self, plant: Any) -> None:
        model = self._model(plant)
        if not model.has_inverse_dynamics:
            whose = "plant" if self.model is None else "controller's model"
            raise InputError(
                f"{self.label}: the {whose} {model.label} has no inverse dynamics; implement "
                "inverse_dynamics(x, w, a) on it (the input under which it accelerates at a)"
            )

    def check_at(self, x: np.ndarray) -> None:
        if self.model is not None:
            self.model.check_at(x, "model")


class ComputedTorque(AbstractModelInputMap):
    """``τ = M(q) u + C(q, ŵ) ŵ + G(q)``: the model's inverse dynamics at the measured
    position and the law's velocity estimate (certainty equivalence)."""

    def __call__(self, t, x, w_hat, u, plant):
        return self._model(plant).inverse_dynamics(x, w_hat, u)


class GravityCompensation(AbstractModelInputMap):
    """``τ = G(q) + u``: the model's holding input (its inverse dynamics at rest) added to
    the command, without inverting the mass matrix."""

    def __call__(self, t, x, w_hat, u, plant):
        zero = jnp.zeros_like(u)
        return self._model(plant).inverse_dynamics(x, zero, zero) + u
