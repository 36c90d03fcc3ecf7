"""Gradient information: where player ``i`` evaluates ``∂f_i/∂x_i``.

- :class:`FullInformation`: at the true action profile ``x`` (eqs. d2, eq1).
- :class:`ConsensusEstimate`: at player ``i``'s estimate ``z_i`` of ``x``,
  produced by the leader-following consensus of eq. (dd3) / (Y2).
- :class:`MeasuredSelfConsensus`: the same consensus, with player ``i``'s own
  measured action in place of its estimate of it.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import ChoosesVariant, check_gain
from ..domain.topology import ConsensusFactors, GraphOperator
from ..errors import InputError
from ._base import (
    AbstractGradientInformation,
    AbstractLinearGradientInformation,
    AbstractSampledGradientInformation,
    replace_gain,
)

__all__ = ["FullInformation", "ConsensusEstimate", "MeasuredSelfConsensus", "SelfEstimate"]


class FullInformation(AbstractGradientInformation):
    """Every player knows the whole action profile: ``ξ_i = x``.

    This is the centralized setting of Section III of the paper, eqs. (d2)
    and (eq1). No state.
    """

    uses_true_actions: ClassVar[bool] = True

    def gradient(self, t, state, x, game):
        return game.pseudo_gradient(x)


SelfEstimate = Literal["consensus", "measured"]


class ConsensusEstimate(
    AbstractLinearGradientInformation, AbstractSampledGradientInformation, metaclass=ChoosesVariant
):
    """Leader-following consensus estimates ``z_i`` of the action profile.

    Player ``i`` keeps ``z_i ∈ R^n``, its estimate of ``x``, and evaluates its
    gradient at ``ξ_i = z_i`` (eqs. dd2, Y1). The estimates follow eq. (dd3):

    .. math::

        \\dot z_{ij} = -k \\Big( \\sum_{k} a_{ik} (z_{ij} - z_{kj})
                         + a_{ij} (z_{ij} - x_j) \\Big),

    i.e. ``ż = -k (L ⊗ I + A_0)(z - 1 ⊗ x)``, where ``k`` is the paper's
    ``k4`` (observer law) or ``k3`` (filter law). With vector actions the
    anchoring weight for coordinate ``c`` is ``a_{i, owner(c)}``.

    Parameters
    ----------
    gain
        The consensus gain ``k`` (positive).
    label
        The paper's name for the gain (``"k4"`` or ``"k3"``), used in
        :meth:`~nashseek.laws.SeekingLaw.gains`.
    self_estimate
        ``"consensus"`` (default, exactly eq. dd3 with ``a_ii = 0``): player
        ``i``'s estimate of its *own* action, ``z_ii``, is not anchored to
        ``x_i`` and only follows its neighbours. ``"measured"`` builds the
        variant :class:`MeasuredSelfConsensus` instead.
    """

    gain: jax.Array
    label: str = eqx.field(static=True, default="k")

    requires_graph: ClassVar[bool] = True
    anchors_own_estimate: ClassVar[bool] = False
    state_names: ClassVar[tuple[str, ...]] = ("z",)
    signal_names: ClassVar[tuple[str, ...]] = ("consensus_error",)
    #: which estimate of its own action player ``i`` evaluates its gradient at (read-only)
    self_estimate: ClassVar[str] = "consensus"

    @classmethod
    def _variant(
        cls, gain: Any, *, label: str = "k", self_estimate: SelfEstimate = "consensus"
    ) -> tuple[type, tuple, dict]:
        variants: dict[str, type] = {
            "consensus": ConsensusEstimate,
            "measured": MeasuredSelfConsensus,
        }
        if self_estimate not in variants:
            raise InputError(
                f"self_estimate must be 'consensus' or 'measured', got {self_estimate!r}"
            )
        return variants[self_estimate], (gain,), {"label": label}

    def __init__(self, gain: Any, *, label: str = "k", self_estimate: str | None = None):
        if self_estimate is not None and self_estimate != self.self_estimate:
            raise InputError(
                f"{type(self).__name__} has self_estimate={self.self_estimate!r}, got "
                f"self_estimate={self_estimate!r}; build ns.laws.ConsensusEstimate(..., "
                "self_estimate=...) to choose the variant"
            )
        if not isinstance(label, str) or not label:
            raise InputError(f"label must be a non-empty string, got {label!r}")
        self.gain = check_gain(label, gain)
        self.label = label

    def gains(self):
        return {self.label: self.gain}

    def with_gains(self, gains):
        return replace_gain(self, "gain", self.label, gains)

    def init(self, x0, game):
        return {"z": jnp.zeros((game.n_players, game.n), dtype=x0.dtype)}

    def equilibrium(self, x_star, game):
        return {"z": jnp.broadcast_to(x_star, (game.n_players, game.n))}

    def points(self, z: jax.Array, x: jax.Array, game) -> jax.Array:
        """The profiles ``ξ_i`` (rows) at which players evaluate gradients: ``z_i``."""
        return z

    def gradient(self, t, state, x, game):
        return game.player_gradients(self.points(state["z"], x, game))

    def reads_measurement_affinely(self, game):
        # the measured x enters only the linear anchor term of eq. (dd3)
        return True

    def signals(self, t, state, x):
        # max_i ‖z_i - x‖: how far the worst-informed player's estimate is
        return {"consensus_error": jnp.max(jnp.linalg.norm(state["z"] - x[None, :], axis=1))}

    def sampled_step(self, state, x, game, graph, dt):
        # player i's own estimate z_ic decays at rate r_ic = k (d_i + a_{i,owner(c)})
        # towards its held inputs, the neighbours' last broadcast estimates and
        # actions: b_ic = k (Σ_j a_ij z_jc + a_{i,owner(c)} x_c), so exactly
        # z_ic(dt) = e^{-r dt} z_ic + (1 - e^{-r dt}) b_ic / r  (z stays where r = 0).
        # The neighbours' rows and actions are what player i holds of them: their current
        # values on a perfect network, the last that arrived through a network part
        # (ns.Communication); its own z_i is always its current one
        z = state["z"]
        anchor = graph.anchor_weights(game.owner)
        rate = self.gain * (graph.degree[:, None] + anchor)
        neighbours = graph.neighbour_sum(z, "z")  # Σ_j a_ij z_j, as player i holds them
        drive = self.gain * (neighbours + anchor * graph.heard_actions(game.owner, x))
        decay = jnp.exp(-rate * dt)
        safe = jnp.where(rate > 0, rate, 1.0)
        return {"z": jnp.where(rate > 0, decay * z + (1.0 - decay) * drive / safe, z)}

    def stiffness(self, game, graph):
        # ρ = k λ_max(L ⊗ I + A_0) <= k (2 d_max + a_max), the fastest consensus mode
        weights = np.asarray(graph.weights)
        degree = np.asarray(graph.degree)
        return float(self.gain) * (2.0 * float(degree.max()) + float(weights.max(initial=0.0)))

    def linear_factors(self, game, graph):
        # the whole consensus (dd3) is linear in (z, x): factor it once per fixed graph
        if not isinstance(graph, GraphOperator):
            return None
        return ConsensusFactors.build(graph, np.asarray(game.owner))

    def linear_rhs(self, factors, state, x, game):
        z = state["z"]
        return {
            "z": -self.gain
            * (factors.graph.laplacian_apply(z) + factors.anchor * (z - x[None, :]))
        }

    def explicit_rhs(self, factors, t, state, x_measured, x, game, graph):
        # the loop runs on the factored graph, so the Laplacian terms cancel: what is
        # left is the anchor's reading of the measured rather than the true actions
        return {"z": self.gain * factors.anchor * (x_measured - x)[None, :]}

    def linear_factor(self, factors, sigma):
        return factors.factor(sigma * self.gain)

    def linear_solve(self, factors, sigma, state, x, game, factored=None):
        # w - σ J(w, x) = r reads (I + σk (L + D_c)) w_c = r_c + σk a_{:, owner(c)} x_c
        k = sigma * self.gain
        return {"z": factors.solve(k, state["z"] + k * factors.anchor * x[None, :], factored)}

    def to_errors(self, state, x):
        return {"z": state["z"] - x[None, :]}  # z - 1 ⊗ x

    def from_errors(self, errors, x):
        return {"z": errors["z"] + x[None, :]}

    def rhs(self, t, state, x, game, graph):
        z = state["z"]
        anchored = graph.anchor_apply(game.owner, z - x[None, :])  # a_{i, owner(c)} (z_ic - x_c)
        return {"z": -self.gain * (graph.laplacian_apply(z) + anchored)}


class MeasuredSelfConsensus(ConsensusEstimate):
    """The consensus of eq. (dd3), with player ``i``'s own measured ``x_i`` in place of
    ``z_ii`` where it evaluates its gradient (a common variant; the consensus dynamics
    are unchanged). ``ConsensusEstimate(..., self_estimate="measured")`` builds it.
    """

    anchors_own_estimate: ClassVar[bool] = True
    self_estimate: ClassVar[str] = "measured"

    def points(self, z, x, game):
        """``ξ_i``: ``z_i`` with player ``i``'s own block replaced by its measured ``x_i``."""
        own = jnp.asarray(game.owner)[None, :] == jnp.arange(game.n_players)[:, None]
        return jnp.where(own, x[None, :], z)

    def reads_measurement_affinely(self, game):
        # the measured x_i enters player i's gradient: affine only for an affine game
        return bool(game.is_affine())
