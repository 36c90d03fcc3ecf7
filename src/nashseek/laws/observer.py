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
(proof of Theorem 1). The observer integrates the input the plant actually
receives (after the actuator model), so this error system stays exact under
saturation.

This file also holds the exact gain conditions of Theorem 1 and of Theorem 3
with Lemma 1, and the descriptions (:class:`~nashseek.laws.LawSpec`) of both
laws.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np

from .._validation import check_gain
from ._base import (
    AbstractSampledVelocityEstimate,
    AbstractStructuredVelocityEstimate,
    replace_gain,
)
from ._law import SeekingLaw
from ._spec import LawSpec, Theorem, register
from .gradient import ConsensusEstimate, FullInformation, SelfEstimate

__all__ = [
    "Observer",
    "observer_based",
    "distributed_observer_based",
    "Theorem1",
    "Theorem3",
    "OBSERVER",
    "DISTRIBUTED_OBSERVER",
]


class Observer(AbstractStructuredVelocityEstimate, AbstractSampledVelocityEstimate):
    """The velocity observer of eq. (d3); ``ŵ = v̄``.

    State: ``xbar`` (``x̄``) and ``vbar`` (``v̄``), one per action coordinate.
    """

    k2: jax.Array
    k3: jax.Array

    state_names: ClassVar[tuple[str, ...]] = ("xbar", "vbar")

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

    def output(self, t, state, x, v):
        return state["vbar"]

    def to_errors(self, state, x, v):
        return {"xbar": state["xbar"] - x, "vbar": state["vbar"] - v}  # (x̃, ṽ)

    def from_errors(self, errors, x, v):
        return {"xbar": errors["xbar"] + x, "vbar": errors["vbar"] + v}

    def rhs(self, t, state, x, v, u):
        innovation = state["xbar"] - x
        return {
            "xbar": -self.k2 * innovation + state["vbar"],
            "vbar": -self.k3 * innovation + u,
        }

    def sampled_step(self, state, x, v, u, dt):
        # [x̄, v̄]' = F [x̄, v̄] + g with F = [[-k2, 1], [-k3, 0]] and g = [k2 x, k3 x + u]
        # held: [x̄, v̄](dt) = e^{F dt} [x̄, v̄] + F⁻¹ (e^{F dt} - I) g, in closed form
        # (F has the eigenvalues of s² + k2 s + k3; F⁻¹ = [[0, -1/k3], [1, -k2/k3]])
        k2, k3 = self.k2, self.k3
        F = jnp.array([[-k2, 1.0], [-k3, 0.0]])
        E = jax.scipy.linalg.expm(F * dt)
        Finv = jnp.array([[0.0, -1.0 / k3], [1.0, -k2 / k3]])
        G = Finv @ (E - jnp.eye(2))
        xb, vb = state["xbar"], state["vbar"]
        g1, g2 = k2 * x, k3 * x + u
        return {
            "xbar": E[0, 0] * xb + E[0, 1] * vb + G[0, 0] * g1 + G[0, 1] * g2,
            "vbar": E[1, 0] * xb + E[1, 1] * vb + G[1, 0] * g1 + G[1, 1] * g2,
        }

    def characteristic_polynomials(self, k1, mus, n):
        # plant with v̄ = v: s² + k1 s + k1 μ per eigenvalue μ of H; the observer
        # error (x̃, ṽ) decouples with s² + k2 s + k3, once per coordinate
        plant = np.stack([np.ones_like(mus), np.full_like(mus, k1), k1 * mus], axis=1)
        error = np.tile([1.0, float(self.k2), float(self.k3)], (n, 1))
        return [plant, error]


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
    return SeekingLaw(k1, FullInformation(), Observer(k2, k3), spec=OBSERVER)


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
        spec=DISTRIBUTED_OBSERVER,
    )


class Theorem1(Theorem):
    """Theorem 1 (observer law, d2-d3).

    ``k1 > ε2 (2 ε1 h + c) / (ε1 (2 ε2 - 1))`` with ``0 < ε1 < 2m/c`` and
    ``ε2 > 1/2``. The right side is ``ε2/(2ε2 - 1) · (2h + c/ε1)``, decreasing
    in both ``ε``; its infimum over the admissible set is ``h + c²/(4m)``, not
    attained. So the theorem holds iff ``k1 > h + c²/(4m)`` (and ``m > 0``);
    ``k2, k3 > 0`` are free.
    """

    name = "Theorem 1"
    bounded_gains = ("k1",)
    free_gains = ("k2", "k3")

    def bounds(self, K, lam, gains):
        fail = self.not_monotone(K)
        if fail is not None:
            return fail
        return {"k1": K.h + K.coupling**2 / (4 * K.m)}, []

    def certify(self, K, lam, *, margin, free):
        m, h, c = K.m, K.h, K.coupling
        k1 = margin * (h + c**2 / (4 * m))
        # ε1 in (c/(2(k1 - h)), 2m/c): take the geometric mean
        e1 = math.sqrt(c / (2 * (k1 - h)) * (2 * m / c))
        r = k1 / (2 * h + c / e1)  # > 1
        eps = {"epsilon1": e1, "epsilon2": 2 * r / (2 * r - 1)}
        return {"k1": k1, "k2": free["k2"], "k3": free["k3"]}, eps


class Theorem3(Theorem):
    """Theorem 3 with Lemma 1 (distributed observer law, dd2-dd3).

    With ``a = k1 - h - (√N + L)/2`` and ``b = k4 λ - √N/2 - k1² L/2``, the
    ``ε3``-condition on ``k1`` holds for some ``ε3 > 1/2`` iff ``ε1 > c/(2a)``
    (needs ``a > 0``), the ``k4``-condition iff ``ε2 > N L/(2b)`` (needs
    ``b > 0``), and the constraint ``c ε1/2 + N L ε2/2 < m`` then admits such
    ``ε1, ε2`` iff ``c²/(4a) + N² L²/(4b) < m``. Binding bounds:
    ``k1 > h + (√N + L)/2 + c²/(4m)`` and, for that ``k1``,
    ``k4 > (√N/2 + k1² L/2 + N² L²/(4 (m - c²/(4a)))) / λ``.
    """

    name = "Theorem 3"
    bounded_gains = ("k1", "k4")
    free_gains = ("k2", "k3")

    def bounds(self, K, lam, gains):
        fail = self.not_monotone(K)
        if fail is not None:
            return fail
        reasons = self.disconnected(lam)
        if reasons is not None:
            return {"k1": math.inf, "k4": math.inf}, reasons
        m, h, L, N, c = K.m, K.h, K.l_max, K.n_players, K.coupling
        rN = math.sqrt(N)
        k1 = gains["k1"]
        k1_bound = h + (rN + L) / 2 + c**2 / (4 * m)
        if k1 > k1_bound:
            slack = m - c**2 / (4 * (k1 - h - (rN + L) / 2))
            k4_bound = (rN / 2 + k1**2 * L / 2 + (N * L) ** 2 / (4 * slack)) / lam
        else:
            k4_bound = math.inf
        return {"k1": k1_bound, "k4": k4_bound}, []

    def certify(self, K, lam, *, margin, free):
        m, h, L, N, c = K.m, K.h, K.l_max, K.n_players, K.coupling
        rN = math.sqrt(N)
        k1 = margin * (h + (rN + L) / 2 + c**2 / (4 * m))
        a = k1 - h - (rN + L) / 2
        s1 = c**2 / (4 * a)
        R = m - s1  # > 0
        e1 = 2 * (s1 + R / 3) / c
        e2 = 2 * R / (3 * N * L) if L > 0 else 1.0
        k4 = margin * (rN / 2 + N * L / (2 * e2) + k1**2 * L / 2) / lam
        r = k1 / (h + c / (2 * e1) + (rN + L) / 2)  # > 1
        eps = {"epsilon1": e1, "epsilon2": e2, "epsilon3": r / (r - 1)}
        return {"k1": k1, "k2": free["k2"], "k3": free["k3"], "k4": k4}, eps


OBSERVER = register(
    LawSpec(
        name="observer",
        title="observer-based law (d2)-(d3)",
        equations="(d2)-(d3)",
        build=observer_based,
        # slowest plant modes at rate k1/2 = 2; observer poles (roots of
        # s² + k2 s + k3) at -2.8 and -7.2
        default_gains={"k1": 4.0, "k2": 10.0, "k3": 20.0},
        requires_graph=False,
        theorem=Theorem1(),
        map_axes=("k1", "k2"),
    )
)

DISTRIBUTED_OBSERVER = register(
    LawSpec(
        name="distributed_observer",
        title="distributed observer-based law (dd2)-(dd3)",
        equations="(dd2)-(dd3)",
        build=distributed_observer_based,
        # consensus fast enough that z settles before x (on the paper's ring,
        # below about 50 the loop is unstable)
        default_gains={"k1": 4.0, "k2": 10.0, "k3": 20.0, "k4": 200.0},
        requires_graph=True,
        theorem=Theorem3(),
        map_axes=("k1", "k4"),
        map_ranges=((0.1, 1e5), (1.0, 1e14)),
    )
)
