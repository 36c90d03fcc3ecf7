"""The observer-based laws: (d2)-(d3) and their distributed form (dd2)-(dd3).

Player ``i`` runs a full-order observer of its own double integrator from the
measured position alone (eq. d3):

.. math::

    \\dot{\\bar x}_i = -k_2 (\\bar x_i - x_i) + \\bar v_i, \\qquad
    \\dot{\\bar v}_i = -k_3 (\\bar x_i - x_i) + u_i,

and feeds back ``v̄_i`` in place of the velocity (eq. d2):
``u_i = -k1 ∂f_i/∂x_i(x) - k1 v̄_i``. The observation error
``(x̃, ṽ) = (x̄ - x, v̄ - v)`` obeys the linear system
``x̃' = -k2 x̃ + ṽ``, ``ṽ' = -k3 x̃``, which is Hurwitz for all ``k2, k3 > 0``
(proof of Theorem 1).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from .._validation import check_gain
from ._base import SeekingLaw, VelocityEstimate, replace_gain
from .gradient import ConsensusEstimate, FullInformation, SelfEstimate

__all__ = ["Observer", "observer_based", "distributed_observer_based"]


class Observer(VelocityEstimate):
    """The velocity observer of eq. (d3); ``ŵ = v̄``.

    State: ``xbar`` (``x̄``) and ``vbar`` (``v̄``), one per action coordinate.
    """

    k2: jax.Array
    k3: jax.Array

    def __init__(self, k2: Any, k3: Any):
        self.k2 = check_gain("k2", k2)
        self.k3 = check_gain("k3", k3)

    def gains(self):
        return {"k2": self.k2, "k3": self.k3}

    def with_gains(self, gains):
        return replace_gain(replace_gain(self, "k2", "k2", gains), "k3", "k3", gains)

    def init(self, x0, v0):
        return {"xbar": jnp.zeros_like(x0), "vbar": jnp.zeros_like(x0)}

    def equilibrium(self, x_star):
        return {"xbar": x_star, "vbar": jnp.zeros_like(x_star)}

    def output(self, state, x, v):
        return state["vbar"]

    def to_errors(self, state, x, v):
        return {"xbar": state["xbar"] - x, "vbar": state["vbar"] - v}  # (x̃, ṽ)

    def from_errors(self, errors, x, v):
        return {"xbar": errors["xbar"] + x, "vbar": errors["vbar"] + v}

    def rhs(self, state, x, v, u):
        innovation = state["xbar"] - x
        return {
            "xbar": -self.k2 * innovation + state["vbar"],
            "vbar": -self.k3 * innovation + u,
        }


def observer_based(*, k1: Any, k2: Any, k3: Any) -> SeekingLaw:
    """The observer-based law (d2)-(d3) of the paper.

    .. math::

        u_i = -k_1 \\frac{\\partial f_i}{\\partial x_i}(x) - k_1 \\bar v_i

    with ``v̄_i`` from the observer (d3) (see :class:`Observer`). Theorem 1
    gives sufficient conditions on ``k1``; ``k2, k3`` only need to be positive.

    Parameters
    ----------
    k1
        Gradient and damping gain.
    k2, k3
        Observer gains.
    """
    return SeekingLaw(
        k1, FullInformation(), Observer(k2, k3), kind="observer", equations="(d2)-(d3)"
    )


def distributed_observer_based(
    *, k1: Any, k2: Any, k3: Any, k4: Any, self_estimate: SelfEstimate = "consensus"
) -> SeekingLaw:
    """The distributed observer-based law (dd2)-(dd3) of the paper.

    .. math::

        u_i = -k_1 \\frac{\\partial f_i}{\\partial x_i}(z_i) - k_1 \\bar v_i

    where ``v̄_i`` comes from the observer (d3) and ``z_i`` from the
    leader-following consensus (dd3) with gain ``k4`` (see
    :class:`~nashseek.laws.ConsensusEstimate`). Theorem 3 (with Lemma 1)
    gives sufficient conditions on ``k1`` and ``k4``.

    Parameters
    ----------
    k1, k2, k3
        As in :func:`observer_based`.
    k4
        Consensus gain.
    self_estimate
        ``"consensus"`` (default, the paper's ``a_ii = 0``) or ``"measured"``
        (player ``i`` uses its own ``x_i`` in place of ``z_ii``).
    """
    return SeekingLaw(
        k1,
        ConsensusEstimate(k4, label="k4", self_estimate=self_estimate),
        Observer(k2, k3),
        kind="distributed_observer",
        equations="(dd2)-(dd3)",
    )
