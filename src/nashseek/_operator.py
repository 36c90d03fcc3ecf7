"""The JAX side of a communication graph, as the distributed laws read it.

:class:`~nashseek.Graph` (NumPy and networkx) validates a graph at the edge of
the library; :meth:`~nashseek.Graph.operator` turns it into a
:class:`GraphOperator`: an edge list whose weights are array leaves. A
consensus step is then a segment sum over edges, ``O(|E| · n)`` rather than
``O(N² · n)``, and the weights of a fixed edge set can be changed or batched
with ``vmap`` without recompiling.

The closed loop reads the graph through :class:`AbstractTopology`, which
gives the operator in force at time ``t``: a fixed graph returns itself, and
a switching schedule can return the graph active at ``t`` and name the
switching instants the solver must step on (:meth:`~AbstractTopology.jump_times`).
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["AbstractTopology", "GraphOperator"]


class AbstractTopology(eqx.Module):
    """The communication graph as a function of time.

    Implement :meth:`at`; override :meth:`jump_times` if the graph switches.
    """

    n_players: eqx.AbstractVar[int]

    @abc.abstractmethod
    def at(self, t: Any) -> GraphOperator:
        """The graph in force at time ``t``."""

    def jump_times(self) -> jax.Array | None:
        """Times at which the graph switches (solver steps land on them), or None."""
        return None


class GraphOperator(AbstractTopology):
    """Edge-list form of a graph for use inside JAX vector fields.

    ``receivers[e]`` hears ``senders[e]`` with weight ``weights[e]``; each
    undirected edge appears once in each direction. Degrees and the dense
    anchoring weights are derived from the edge list, so changing
    ``weights`` changes everything consistently.
    """

    senders: jax.Array
    receivers: jax.Array
    weights: jax.Array
    n_players: int = eqx.field(static=True)

    def at(self, t: Any) -> GraphOperator:
        return self

    @property
    def degree(self) -> jax.Array:
        """``d_i = Σ_j a_ij``, shape ``(N,)``."""
        return jax.ops.segment_sum(self.weights, self.receivers, num_segments=self.n_players)

    @property
    def adjacency(self) -> jax.Array:
        """The dense adjacency ``A`` (shape ``(N, N)``)."""
        A = jnp.zeros((self.n_players, self.n_players), dtype=self.weights.dtype)
        return A.at[self.receivers, self.senders].add(self.weights)

    def laplacian_apply(self, Z: jax.Array) -> jax.Array:
        """``L @ Z`` for ``Z`` of shape ``(N, ...)``, by a segment sum over edges."""
        shape = (-1,) + (1,) * (Z.ndim - 1)
        incoming = jax.ops.segment_sum(
            self.weights.reshape(shape) * Z[self.senders],
            self.receivers,
            num_segments=self.n_players,
        )
        return self.degree.reshape(shape) * Z - incoming

    def anchor_weights(self, owner: np.ndarray) -> jax.Array:
        """``a_{i, owner(c)}``: player ``i``'s anchoring weight on coordinate ``c``.

        Shape ``(N, n)``; ``owner[c]`` is the player who controls coordinate ``c``.
        """
        return self.adjacency[:, jnp.asarray(owner)]
