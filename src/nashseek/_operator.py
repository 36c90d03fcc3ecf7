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

__all__ = ["AbstractTopology", "GraphOperator", "ConsensusFactors"]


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


class ConsensusFactors(eqx.Module):
    """The shifted consensus solve of a fixed graph, factored once.

    Coordinate ``c`` of the leader-following consensus (eq. dd3) evolves with
    the matrix ``L + D_c``, where ``D_c = diag(a_{i, owner(c)})`` anchors the
    neighbours of the coordinate's owner. :meth:`solve` solves
    ``(I + σ (L + D_c)) w_c = r_c`` for every coordinate at once, for any
    ``σ >= 0``, without forming any of these matrices:

    - ``I + σ L = Q diag(1 + σ λ) Qᵀ`` from the eigendecomposition of ``L``,
      computed once;
    - ``D_c`` has rank ``deg(owner(c))``, so the Woodbury identity corrects
      the shared solve with one small ``K × K`` system per coordinate.

    A solve costs two dense ``N × N`` by ``N × n`` products and ``O(K² N n)``
    more. Build it with :meth:`build` (NumPy, at the edge of the library).

    Attributes
    ----------
    graph
        The graph the factors belong to (its Laplacian and anchor weights).
    eigvals, eigvecs
        ``L = Q diag(λ) Qᵀ``.
    anchor
        ``a_{i, owner(c)}``, shape ``(N, n)``.
    support, support_weights
        For coordinate ``c``, the players anchored to it and their weights,
        padded to the largest degree ``K`` with weight zero: shape ``(n, K)``.
    """

    graph: GraphOperator
    eigvals: jax.Array
    eigvecs: jax.Array
    anchor: jax.Array
    support: jax.Array
    support_weights: jax.Array

    @classmethod
    def build(cls, graph: GraphOperator, owner: np.ndarray) -> ConsensusFactors:
        """Factor ``graph`` (concrete, not traced) for coordinates owned by ``owner``."""
        A = np.asarray(graph.adjacency, dtype=np.float64)
        lam, Q = np.linalg.eigh(np.diag(A.sum(axis=1)) - A)
        columns = A[:, np.asarray(owner)]  # (N, n): column c anchors D_c
        K = max(1, int((columns != 0).sum(axis=0).max()))
        support = np.zeros((columns.shape[1], K), dtype=np.int32)
        weights = np.zeros((columns.shape[1], K))
        for c in range(columns.shape[1]):
            (rows,) = np.nonzero(columns[:, c])
            support[c, : rows.size] = rows
            weights[c, : rows.size] = columns[rows, c]
        return cls(
            graph=graph,
            eigvals=jnp.asarray(lam),
            eigvecs=jnp.asarray(Q),
            anchor=jnp.asarray(columns),
            support=jnp.asarray(support),
            support_weights=jnp.asarray(weights),
        )

    def factor(self, sigma: Any) -> tuple[jax.Array, jax.Array, jax.Array]:
        """What every solve with the same ``σ`` shares: ``(I + σL)⁻¹`` (dense), its
        rows at each coordinate's support, and the small Woodbury systems, inverted."""
        d = 1.0 / (1.0 + sigma * self.eigvals)
        inverse = (self.eigvecs * d) @ self.eigvecs.T  # (I + σL)⁻¹ = Q diag(d) Qᵀ
        rows = inverse[self.support]  # (n, K, N)
        # with E_c the support's unit vectors and B = diag(√(σ a)):
        # G = Eᵀ (I + σL)⁻¹ E, the capacitance I + B G B, and B (I + B G B)⁻¹ B
        at = jnp.broadcast_to(self.support[:, None, :], rows.shape[:2] + self.support.shape[1:])
        G = jnp.take_along_axis(rows, at, axis=2)
        b = jnp.sqrt(sigma * self.support_weights)
        K = self.support.shape[1]
        C = jnp.eye(K) + b[:, :, None] * G * b[:, None, :]
        return inverse, rows, b[:, :, None] * jnp.linalg.inv(C) * b[:, None, :]

    def solve(self, sigma: Any, R: jax.Array, factored: Any = None) -> jax.Array:
        """``w_c = (I + σ (L + D_c))⁻¹ r_c`` for each column ``c`` of ``R`` (shape ``(N, n)``).

        ``factored`` is :meth:`factor` of the same ``σ``, to share between solves.
        """
        inverse, rows, capacitance = self.factor(sigma) if factored is None else factored
        # t = Eᵀ (I + σL)⁻¹ r (a contraction with the stored rows, not a product),
        # then w = (I + σL)⁻¹ (r - E B (I + B G B)⁻¹ B t): one dense product
        t = (rows * R.T[:, None, :]).sum(axis=-1)
        y = jnp.einsum("cpq,cq->cp", capacitance, t)
        columns = jnp.broadcast_to(jnp.arange(R.shape[1])[:, None], self.support.shape)
        return inverse @ (R - jnp.zeros_like(R).at[self.support, columns].add(y))
