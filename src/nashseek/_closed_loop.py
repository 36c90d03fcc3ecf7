"""The closed loop: plant ``x' = v, v' = u`` (eq. d1) driven by a seeking law.

:class:`ClosedLoop` is the one place where a law's parts meet the plant. It is
a pure JAX vector field of the named :class:`~nashseek.laws.State`, shared by
:func:`~nashseek.simulate` and the analysis (linearisation) code.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._game import _GameBase
from ._graph import Graph, GraphOperator
from .errors import GraphError, InputError
from .laws._base import SeekingLaw, State

__all__ = ["ClosedLoop", "closed_loop"]


class ClosedLoop(eqx.Module):
    """Vector field of a game, a seeking law and (for distributed laws) a graph."""

    law: SeekingLaw
    graph: GraphOperator | None
    game: _GameBase = eqx.field(static=True)

    def control(self, s: State) -> jax.Array:
        """``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` (eqs. d2, eq1, dd2, Y1)."""
        grad = self.law.gradient_info.gradient(s.gradient, s.x, self.game)
        w_hat = self.law.velocity_estimate.output(s.velocity, s.x, s.v)
        return -self.law.k1 * (grad + w_hat)

    def __call__(self, t: Any, s: State, args: Any = None) -> State:
        u = self.control(s)
        return State(
            x=s.v,
            v=u,
            gradient=self.law.gradient_info.rhs(s.gradient, s.x, self.game, self.graph),
            velocity=self.law.velocity_estimate.rhs(s.velocity, s.x, s.v, u),
        )

    def signals(self, s: State) -> dict[str, jax.Array]:
        """Derived signals recorded alongside the state: ``u``, ``w_hat``, ..."""
        out = {
            "u": self.control(s),
            "w_hat": self.law.velocity_estimate.output(s.velocity, s.x, s.v),
        }
        out.update(self.law.velocity_estimate.signals(s.velocity, s.x, s.v))
        return out

    # -- error coordinates (for analysis) ----------------------------------
    def to_errors(self, s: State) -> State:
        """``(x, v, estimator errors)``: the linear change of coordinates used in
        the paper's proofs (``x̃ = x̄ - x``, ``ṽ = v̄ - v``, ``ȳ = y - v``,
        ``z - 1 ⊗ x``). Being linear, it maps states and their derivatives alike."""
        return State(
            x=s.x,
            v=s.v,
            gradient=self.law.gradient_info.to_errors(s.gradient, s.x),
            velocity=self.law.velocity_estimate.to_errors(s.velocity, s.x, s.v),
        )

    def from_errors(self, e: State) -> State:
        """Inverse of :meth:`to_errors`."""
        return State(
            x=e.x,
            v=e.v,
            gradient=self.law.gradient_info.from_errors(e.gradient, e.x),
            velocity=self.law.velocity_estimate.from_errors(e.velocity, e.x, e.v),
        )

    def error_field(self, t: Any, e: State, args: Any = None) -> State:
        """The vector field in error coordinates: ``T F(T⁻¹ e)``."""
        return self.to_errors(self(t, self.from_errors(e), args))

    # -- states ----------------------------------------------------------
    def initial_state(self, x0: Any, v0: Any = None, init: dict | None = None) -> State:
        """The initial state: ``x0``, ``v0`` (zero by default) and zeros elsewhere.

        ``init`` overrides the initial value of any estimator state by name
        (``"xbar"``, ``"vbar"``, ``"xhat"``, ``"z"``).
        """
        game = self.game
        x0 = jnp.asarray(game.check_action("x0", x0))
        v0 = jnp.zeros_like(x0) if v0 is None else jnp.asarray(game.check_action("v0", v0))
        grad_state = self.law.gradient_info.init(x0, game)
        vel_state = self.law.velocity_estimate.init(x0, v0)
        init = dict(init or {})
        for part in (grad_state, vel_state):
            for name in list(part):
                if name in init:
                    value = np.asarray(init.pop(name), dtype=np.float64)
                    expected = tuple(part[name].shape)
                    if value.shape != expected:
                        raise InputError(
                            f"init[{name!r}] must have shape {expected}, got {value.shape}"
                        )
                    if not np.all(np.isfinite(value)):
                        raise InputError(f"init[{name!r}] must be finite")
                    part[name] = jnp.asarray(value)
        if init:
            names = sorted(set(grad_state) | set(vel_state))
            raise InputError(
                f"init has unknown state name(s) {sorted(init)}; the {self.law.kind} law's "
                f"estimator states are {names or 'none'}"
            )
        return State(x=x0, v=v0, gradient=grad_state, velocity=vel_state)

    def equilibrium_state(self, x_star: Any) -> State:
        """The rest point: ``x = x*``, ``v = 0`` and estimators at their rest values."""
        x_star = jnp.asarray(x_star, dtype=jnp.float64)
        return State(
            x=x_star,
            v=jnp.zeros_like(x_star),
            gradient=self.law.gradient_info.equilibrium(x_star, self.game),
            velocity=self.law.velocity_estimate.equilibrium(x_star),
        )


def closed_loop(game: _GameBase, strategy: SeekingLaw, graph: Graph | None = None) -> ClosedLoop:
    """Validate ``(game, strategy, graph)`` and assemble their :class:`ClosedLoop`."""
    if not isinstance(game, _GameBase):
        raise InputError(f"game must be a nashseek game, got {type(game).__name__}")
    if not isinstance(strategy, SeekingLaw):
        raise InputError(
            "strategy must be a seeking law such as ns.observer_based(k1=..., k2=..., k3=...), "
            f"got {type(strategy).__name__}"
        )
    op = None
    if strategy.requires_graph:
        if graph is None:
            raise GraphError(
                f"the {strategy.kind} law is distributed and needs a communication graph: "
                "pass graph=ns.Graph.from_edges(...)"
            )
        if not isinstance(graph, Graph):
            raise GraphError(f"graph must be a nashseek Graph, got {type(graph).__name__}")
        graph.check_for_distributed_law(game.n_players)
        if (
            game.n_players == 1
            and getattr(strategy.gradient_info, "self_estimate", None) == "consensus"
        ):
            # with a_ii = 0, L ⊗ I + A_0 = 0 for one player: z never tracks x
            raise GraphError(
                f"the {strategy.kind} law with self_estimate='consensus' needs at least two "
                "players: with a single player a_11 = 0, so L ⊗ I + A_0 = 0 and the "
                "estimate z never follows x; use self_estimate='measured'"
            )
        op = graph.operator()
    elif graph is not None and not isinstance(graph, Graph):
        raise GraphError(f"graph must be a nashseek Graph, got {type(graph).__name__}")
    return ClosedLoop(law=strategy, graph=op, game=game)
