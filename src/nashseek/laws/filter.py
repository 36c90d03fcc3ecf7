"""The filter-based laws: (eq1)-(eq3) and their distributed form (Y1)-(Y3).

Player ``i`` passes its measured position through a first-order high-pass
filter (eqs. eq2-eq3):

.. math::

    \\dot{\\hat x}_i = -k_2 \\hat x_i + k_2^2 x_i, \\qquad y_i = -\\hat x_i + k_2 x_i,

so that ``Y_i(s) = k2 s/(s + k2) X_i(s) - x̂_i(0)/(s + k2)`` (the paper's
remark after eq. eq3): ``y_i`` is a filtered derivative of ``x_i`` and is fed
back in place of the velocity (eq. eq1). With ``x̂_i(0) = 0`` the output
starts at ``y_i(0) = k2 x_i(0)``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from .._validation import check_gain
from ._base import SeekingLaw, VelocityEstimate, replace_gain
from .gradient import ConsensusEstimate, FullInformation, SelfEstimate

__all__ = ["HighPassFilter", "filter_based", "distributed_filter_based"]


class HighPassFilter(VelocityEstimate):
    """The high-pass filter of eqs. (eq2)-(eq3); ``ŵ = y``.

    State: ``xhat`` (``x̂``). Recorded signal: ``y``.
    """

    k2: jax.Array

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

    def output(self, state, x, v):
        return -state["xhat"] + self.k2 * x

    def signals(self, state, x, v):
        return {"y": self.output(state, x, v)}

    def to_errors(self, state, x, v):
        # ȳ = y - v, the paper's coordinate in the proof of Theorem 2
        return {"xhat": -state["xhat"] + self.k2 * x - v}

    def from_errors(self, errors, x, v):
        return {"xhat": self.k2 * x - v - errors["xhat"]}

    def rhs(self, state, x, v, u):
        return {"xhat": -self.k2 * state["xhat"] + self.k2**2 * x}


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
    return SeekingLaw(
        k1, FullInformation(), HighPassFilter(k2), kind="filter", equations="(eq1)-(eq3)"
    )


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
        kind="distributed_filter",
        equations="(Y1)-(Y3)",
    )
