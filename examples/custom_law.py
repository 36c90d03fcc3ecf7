"""A law of your own for ``nashseek run``: the paper's observer, placed by its poles.

``examples/custom-law.toml`` names it as ``factory = "custom_law:make"``: the
directory of a TOML file is put at the front of ``sys.path`` while its factories
are imported, so a module beside the file is found without installing it.

The velocity estimate below is written from scratch by subclassing
``nashseek.laws.AbstractVelocityEstimate``: player ``i`` runs the observer of
eq. (d3),

    x̄_i' = -(p1 + p2) (x̄_i - x_i) + v̄_i,    v̄_i' = -p1 p2 (x̄_i - x_i) + u_i,

whose estimation error decays with the poles ``-p1`` and ``-p2`` (the paper's
``k2 = p1 + p2``, ``k3 = p1 p2``), and ``ŵ_i = v̄_i`` stands in for the velocity.
Its gains are named ``p1`` and ``p2``: ``[law] gains`` and ``[sweep]`` use those
names, and the law is ``ns.SeekingLaw(k1, ..., PoleObserver(p1, p2))``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax.numpy as jnp

import nashseek as ns
from nashseek.laws import AbstractVelocityEstimate, ConsensusEstimate, FullInformation


class PoleObserver(AbstractVelocityEstimate):
    """The observer (d3) with its error poles at ``-p1`` and ``-p2``; ``ŵ = v̄``."""

    p1: Any
    p2: Any

    state_names: ClassVar[tuple[str, ...]] = ("xbar", "vbar")

    def __init__(self, p1: Any, p2: Any):
        self.p1 = jnp.asarray(p1, dtype=float)
        self.p2 = jnp.asarray(p2, dtype=float)

    def gains(self):
        return {"p1": self.p1, "p2": self.p2}

    def with_gains(self, gains):
        return PoleObserver(gains.get("p1", self.p1), gains.get("p2", self.p2))

    def init(self, x0, v0):
        return {"xbar": jnp.zeros_like(x0), "vbar": jnp.zeros_like(x0)}

    def equilibrium(self, x_star):
        return {"xbar": x_star, "vbar": jnp.zeros_like(x_star)}

    def output(self, t, state, x, v):
        return state["vbar"]

    def rhs(self, t, state, x, v, u):
        innovation = state["xbar"] - x
        return {
            "xbar": -(self.p1 + self.p2) * innovation + state["vbar"],
            "vbar": -self.p1 * self.p2 * innovation + u,
        }

    def to_errors(self, state, x, v):
        return {"xbar": state["xbar"] - x, "vbar": state["vbar"] - v}

    def from_errors(self, errors, x, v):
        return {"xbar": errors["xbar"] + x, "vbar": errors["vbar"] + v}


def make(
    k1: float = 4.0, p1: float = 2.8, p2: float = 7.2, distributed: bool = False, k4: float = 200.0
) -> ns.SeekingLaw:
    """``u = -k1 (∂f_i/∂x_i(ξ_i) + v̄_i)`` with the pole-placed observer; ``ξ = x``, or
    with ``distributed = true`` each player's consensus estimate (gain ``k4``)."""
    info = ConsensusEstimate(k4, label="k4") if distributed else FullInformation()
    return ns.SeekingLaw(k1, info, PoleObserver(p1, p2), name="pole_observer")
