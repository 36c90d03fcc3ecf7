"""The filter-based laws: (eq1)-(eq3) and their distributed form (Y1)-(Y3).

Player ``i`` passes its measured position through a first-order high-pass
filter (eqs. eq2-eq3):

.. math::

    \\dot{\\hat x}_i = -k_2 \\hat x_i + k_2^2 x_i, \\qquad y_i = -\\hat x_i + k_2 x_i,

so that ``Y_i(s) = k2 s/(s + k2) X_i(s) - x̂_i(0)/(s + k2)`` (the paper's
remark after eq. eq3): ``y_i`` is a filtered derivative of ``x_i`` and is fed
back in place of the velocity (eq. eq1). With ``x̂_i(0) = 0`` the output
starts at ``y_i(0) = k2 x_i(0)``.

This file also holds the exact gain conditions of Theorems 2 and 4 and the
descriptions (:class:`~nashseek.laws.LawSpec`) of both laws.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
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
    "HighPassFilter",
    "filter_based",
    "distributed_filter_based",
    "Theorem2",
    "Theorem4",
    "FILTER",
    "DISTRIBUTED_FILTER",
]


class HighPassFilter(AbstractStructuredVelocityEstimate, AbstractSampledVelocityEstimate):
    """The high-pass filter of eqs. (eq2)-(eq3); ``ŵ = y``.

    State: ``xhat`` (``x̂``). Recorded signal: ``y``.
    """

    k2: jax.Array

    state_names: ClassVar[tuple[str, ...]] = ("xhat",)
    signal_names: ClassVar[tuple[str, ...]] = ("y",)

    def __init__(self, k2: Any):
        self.k2 = check_gain("k2", k2)

    def gains(self):
        return {"k2": self.k2}

    def with_gains(self, gains):
        return replace_gain(self, "k2", "k2", gains)

    def init(self, x0, v0):
        return {"xhat": jnp.zeros_like(x0)}

    def equilibrium(self, x_star):
        # y = -xhat + k2 x* = 0 at rest
        return {"xhat": self.k2 * x_star}

    def output(self, t, state, x, v):
        return -state["xhat"] + self.k2 * x

    def signals(self, t, state, x, v):
        return {"y": self.output(t, state, x, v)}

    def to_errors(self, state, x, v):
        # ȳ = y - v, the paper's coordinate in the proof of Theorem 2
        return {"xhat": -state["xhat"] + self.k2 * x - v}

    def from_errors(self, errors, x, v):
        return {"xhat": self.k2 * x - v - errors["xhat"]}

    def rhs(self, t, state, x, v, u):
        return {"xhat": -self.k2 * state["xhat"] + self.k2**2 * x}

    def sampled_step(self, state, x, v, u, dt):
        # x̂' = -k2 x̂ + k2² x with x held: x̂(dt) = e^{-k2 dt} x̂ + (1 - e^{-k2 dt}) k2 x
        decay = jnp.exp(-self.k2 * dt)
        return {"xhat": decay * state["xhat"] + (1.0 - decay) * self.k2 * x}

    def characteristic_polynomials(self, k1, mus, n):
        # s³ + k2 s² + k1 (k2 + μ) s + k1 k2 μ per eigenvalue μ of H
        k2 = float(self.k2)
        return [np.stack([np.ones_like(mus), np.full_like(mus, k2), k1 * (k2 + mus),
                          k1 * k2 * mus], axis=1)]  # fmt: skip


def filter_based(*, k1: Any, k2: Any) -> SeekingLaw:
    """The filter-based law (eq1)-(eq3) of the paper.

    .. math::

        u_i = -k_1 \\frac{\\partial f_i}{\\partial x_i}(x) - k_1 y_i

    with ``y_i`` the high-pass filter output (see :class:`HighPassFilter`).
    Theorem 2 gives sufficient conditions: a lower bound on ``k1`` and
    ``k2 > k1``.

    Parameters
    ----------
    k1
        Gradient and damping gain.
    k2
        Filter gain (cut-off frequency).
    """
    return SeekingLaw(k1, FullInformation(), HighPassFilter(k2), spec=FILTER)


def distributed_filter_based(
    *, k1: Any, k2: Any, k3: Any, self_estimate: SelfEstimate = "consensus"
) -> SeekingLaw:
    """The distributed filter-based law (Y1)-(Y3) of the paper.

    .. math::

        u_i = -k_1 \\frac{\\partial f_i}{\\partial x_i}(z_i) - k_1 y_i

    with ``y_i`` from the high-pass filter (Y2)-(Y3) and ``z_i`` from the
    leader-following consensus (Y2) with gain ``k3`` (see
    :class:`~nashseek.laws.ConsensusEstimate`). Theorem 4 gives sufficient
    conditions on ``k1``, ``k2`` and ``k3``.

    Parameters
    ----------
    k1, k2
        As in :func:`filter_based`.
    k3
        Consensus gain.
    self_estimate
        ``"consensus"`` (default, the paper's ``a_ii = 0``) or ``"measured"``.
    """
    return SeekingLaw(
        k1,
        ConsensusEstimate(k3, label="k3", self_estimate=self_estimate),
        HighPassFilter(k2),
        spec=DISTRIBUTED_FILTER,
    )


class Theorem2(Theorem):
    """Theorem 2 (filter law, eq1-eq3).

    ``k1 > h + ε c/2`` with ``ε > c/(2m)``, and ``k2 > k1``: iff
    ``k1 > h + c²/(4m)`` and ``k2 > k1``.
    """

    name = "Theorem 2"
    bounded_gains = ("k1", "k2")

    def bounds(self, K, lam, gains):
        fail = self.not_monotone(K)
        if fail is not None:
            return fail
        return {"k1": K.h + K.coupling**2 / (4 * K.m), "k2": gains["k1"]}, []

    def certify(self, K, lam, *, margin, free):
        m, h, c = K.m, K.h, K.coupling
        k1 = margin * (h + c**2 / (4 * m))
        # ε in (c/(2m), 2(k1 - h)/c)
        eps = {"epsilon": math.sqrt(c / (2 * m) * 2 * (k1 - h) / c)}
        return {"k1": k1, "k2": margin * k1}, eps


def _theorem4_k3_bound(K, lam: float, k1: float, k2: float) -> float:
    m, h, L, N, c = K.m, K.h, K.l_max, K.n_players, K.coupling
    A = np.array([[m, -c / 2], [-c / 2, k1 - h]])
    mu = min(float(np.linalg.eigvalsh(A)[0]), k2 - k1)
    return (2 * k1 * L + math.sqrt(N) + N * L) ** 2 / (4 * mu * lam)


class Theorem4(Theorem):
    """Theorem 4 (distributed filter law, Y1-Y3). No free constants.

    ``k1 > c²/(4m) + h``, ``k2 > k1`` and
    ``k3 > (2 k1 L + √N + N L)² / (4 min{λ_min(A), k2 - k1} λ)`` with
    ``A = [[m, -c/2], [-c/2, k1 - h]]``.
    """

    name = "Theorem 4"
    bounded_gains = ("k1", "k2", "k3")

    def bounds(self, K, lam, gains):
        fail = self.not_monotone(K)
        if fail is not None:
            return fail
        k1, k2 = gains["k1"], gains["k2"]
        reasons = self.disconnected(lam)
        if reasons is not None:
            return {"k1": math.inf, "k3": math.inf, "k2": k1}, reasons
        k1_bound = K.h + K.coupling**2 / (4 * K.m)
        if k1 > k1_bound and k2 > k1:
            k3_bound = _theorem4_k3_bound(K, lam, k1, k2)
        else:
            k3_bound = math.inf
        return {"k1": k1_bound, "k2": k1, "k3": k3_bound}, []

    def certify(self, K, lam, *, margin, free):
        k1 = margin * (K.h + K.coupling**2 / (4 * K.m))
        k2 = margin * k1
        return {"k1": k1, "k2": k2, "k3": margin * _theorem4_k3_bound(K, lam, k1, k2)}, {}


FILTER = register(
    LawSpec(
        name="filter",
        title="filter-based law (eq1)-(eq3)",
        equations="(eq1)-(eq3)",
        build=filter_based,
        # filter cut-off 10·k1, so that y tracks v (Theorem 2 asks k2 > k1)
        default_gains={"k1": 4.0, "k2": 40.0},
        requires_graph=False,
        theorem=Theorem2(),
        map_axes=("k1", "k2"),
    )
)

DISTRIBUTED_FILTER = register(
    LawSpec(
        name="distributed_filter",
        title="distributed filter-based law (Y1)-(Y3)",
        equations="(Y1)-(Y3)",
        build=distributed_filter_based,
        default_gains={"k1": 4.0, "k2": 40.0, "k3": 200.0},
        requires_graph=True,
        theorem=Theorem4(),
        map_axes=("k1", "k3"),
        map_ranges=((0.1, 1e5), (1.0, 1e14)),
        # the analysis map spans (k1, k3) with k2 = 10 k1, the defaults' ratio,
        # because Theorem 4 needs k2 > k1
        map_ties={"k2": ("k1", 10.0)},
    )
)
