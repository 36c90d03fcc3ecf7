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

from ..errors import InputError

__all__ = [
    "AbstractTopology",
    "GraphOperator",
    "AnchorPattern",
    "ConsensusFactors",
    "check_owner",
    "laplacian_over_edges",
    "incoming_sum",
]


def check_owner(owner: Any, n_players: int) -> np.ndarray:
    """``owner`` as a 1-D integer array of players in ``[0, n_players)``."""
    arr = np.asarray(owner)
    if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
        raise InputError(
            f"owner must be a non-empty 1-D array of player indices (game.owner), got {owner!r}"
        )
    if arr.min() < 0 or arr.max() >= n_players:
        raise InputError(
            f"owner must name players in [0, {n_players}) (the graph has {n_players}), got "
            f"entries from {int(arr.min())} to {int(arr.max())}"
        )
    return arr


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


class AnchorPattern(eqx.Module):
    """Where the anchoring weights ``a_{i, owner(c)}`` of an edge list sit, for one owner map.

    Entry ``(i, c)`` of the ``(N, n)`` anchor matrix is the weight of the edge
    from ``owner(c)`` to ``i``: so the matrix has one entry per pair of an edge
    and a coordinate its sender owns, ``rows[p], cols[p]`` taking the weight of
    edge ``edges[p]``. Built once per loop (:meth:`build`, NumPy), it turns the
    anchor weights into one scatter of ``O(|E| d)`` weights, with no dense
    ``N × N`` adjacency; the values are still read from the operator's
    ``weights``, so changing or batching them changes the anchors consistently.
    """

    rows: jax.Array
    cols: jax.Array
    edges: jax.Array
    #: ``owner[c]``, the player who controls coordinate ``c``
    owner: tuple[int, ...] = eqx.field(static=True)

    @classmethod
    def build(cls, senders: Any, receivers: Any, owner: Any) -> AnchorPattern:
        """The pattern of the edge list ``(senders, receivers)`` for coordinates owned by
        ``owner`` (concrete arrays)."""
        senders = np.asarray(senders, dtype=np.int64)
        owner = np.asarray(owner, dtype=np.int64)
        n_players = int(max(owner.max(initial=-1), senders.max(initial=-1))) + 1
        order = np.argsort(owner, kind="stable")  # the coordinates, player by player
        count = np.bincount(owner, minlength=n_players)
        start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        per_edge = count[senders]  # the number of coordinates each edge's sender owns
        edges = np.repeat(np.arange(senders.size), per_edge)
        within = np.arange(edges.size) - np.repeat(np.cumsum(per_edge) - per_edge, per_edge)
        cols = order[np.repeat(start[senders], per_edge) + within]
        return cls(
            rows=jnp.asarray(np.asarray(receivers)[edges], dtype=jnp.int32),
            cols=jnp.asarray(cols, dtype=jnp.int32),
            edges=jnp.asarray(edges, dtype=jnp.int32),
            owner=tuple(int(o) for o in owner),
        )

    def weights(self, graph: GraphOperator) -> jax.Array:
        """``a_{i, owner(c)}`` of ``graph`` (shape ``(N, n)``)."""
        A = jnp.zeros((graph.n_players, len(self.owner)), dtype=graph.weights.dtype)
        return A.at[self.rows, self.cols].add(graph.weights[self.edges])


def incoming_sum(graph: Any, per_edge: jax.Array) -> jax.Array:
    """``Σ_e w_e per_edge[e]`` summed at each receiver: what every player hears from its
    neighbours, weighted (``per_edge[e]`` is what ``receivers[e]`` holds of ``senders[e]``).

    ``graph`` has ``receivers``, ``weights`` and ``n_players``.
    """
    shape = (-1,) + (1,) * (per_edge.ndim - 1)
    return jax.ops.segment_sum(
        graph.weights.reshape(shape) * per_edge, graph.receivers, num_segments=graph.n_players
    )


def laplacian_over_edges(graph: Any, Z: jax.Array, rows: jax.Array) -> jax.Array:
    """``D Z - Σ_e w_e rows[sender_e]`` summed at each receiver: ``L @ Z`` where ``rows`` is
    ``Z``; a view that hears other rows (an MPI rank's halo) passes those rows instead.

    ``graph`` has ``senders``, ``receivers``, ``weights``, ``degree`` and ``n_players``.
    """
    shape = (-1,) + (1,) * (Z.ndim - 1)
    return graph.degree.reshape(shape) * Z - incoming_sum(graph, rows[graph.senders])


class GraphOperator(AbstractTopology):
    """Edge-list form of a graph for use inside JAX vector fields.

    ``receivers[e]`` hears ``senders[e]`` with weight ``weights[e]``; each
    undirected edge appears once in each direction. Degrees and the
    anchoring weights are derived from the edge list, so changing
    ``weights`` changes everything consistently. ``anchor`` (built by
    ``Graph.operator(owner=...)``, as :func:`~nashseek.closed_loop` does) is
    where the anchoring weights of the game's coordinates sit, computed once.
    """

    senders: jax.Array
    receivers: jax.Array
    weights: jax.Array
    n_players: int = eqx.field(static=True)
    anchor: AnchorPattern | None = None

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
        return laplacian_over_edges(self, Z, Z)

    def neighbour_sum(self, Z: jax.Array, name: str | None = None) -> jax.Array:
        """``Σ_j a_ij Z_j``: the neighbours' rows, weighted (shape of ``Z``). ``name`` is
        the part's state the rows are (a view of what is heard reads that state's)."""
        return incoming_sum(self, Z[self.senders])

    def heard_actions(self, owner: np.ndarray, x: jax.Array) -> jax.Array:
        """``(N, n)``: entry ``(i, c)`` is what player ``i`` holds of ``x_c``; on a perfect
        network every player holds the current ``x``."""
        return jnp.broadcast_to(x, (self.n_players, x.shape[0]))

    def anchor_weights(self, owner: np.ndarray) -> jax.Array:
        """``a_{i, owner(c)}``: player ``i``'s anchoring weight on coordinate ``c``.

        Shape ``(N, n)``; ``owner[c]`` is the player who controls coordinate ``c``.
        From the :attr:`anchor` pattern where it was built for this ``owner``
        (one scatter of the edge weights), else from the dense adjacency.
        """
        if self.anchor is not None and self.anchor.owner == tuple(int(o) for o in owner):
            return self.anchor.weights(self)
        return self.adjacency[:, jnp.asarray(owner)]

    def anchor_apply(self, owner: np.ndarray, D: jax.Array) -> jax.Array:
        """``a_{i, owner(c)} D[i, c]`` for ``D`` of shape ``(N, n)``: the anchor term of the
        consensus. From the :attr:`anchor` pattern (where it was built for ``owner``) only
        the ``O(|E| d)`` anchored entries are multiplied, and the others are zero."""
        pattern = self.anchor
        if pattern is None or pattern.owner != tuple(int(o) for o in owner):
            return self.anchor_weights(owner) * D
        products = self.weights[pattern.edges] * D[pattern.rows, pattern.cols]
        return jnp.zeros_like(D).at[pattern.rows, pattern.cols].add(products)

    def with_anchor(self, owner: Any) -> GraphOperator:
        """This operator with the :class:`AnchorPattern` of ``owner`` (concrete edges)."""
        return eqx.tree_at(
            lambda op: op.anchor,
            self,
            AnchorPattern.build(self.senders, self.receivers, owner),
            is_leaf=lambda v: v is None,
        )


class ConsensusFactors(eqx.Module):
    """The shifted consensus solve of a fixed graph, factored once.

    Coordinate ``c`` of the leader-following consensus (eq. dd3) evolves with
    the matrix ``L + D_c``, where ``D_c = diag(a_{i, owner(c)})`` anchors the
    neighbours of the coordinate's owner. :meth:`solve` solves
    ``(I + σ (L + D_c)) w_c = r_c`` for every coordinate at once, for any
    ``σ >= 0``, without forming any of these matrices:

    - the shared part is ``M = I + σ (L + δ P)``, with ``P = 1 1ᵀ / N`` the
      projection on the consensus direction and ``δ`` the mean anchoring
      weight per player: ``M = Q diag(1 + σ μ) Qᵀ`` from one eigendecomposition
      of ``L + δ P``, computed once. (``L`` alone would do in exact
      arithmetic, but its zero eigenvalue makes ``(I + σL)⁻¹`` of size one
      along ``1`` while the solution is of size ``1/σ``: the correction below
      would then cancel ``O(1)`` terms, losing ``log10 σ`` digits.)
    - ``σ (D_c - δ P)`` has rank ``deg(owner(c)) + 1``, so the Woodbury
      identity corrects the shared solve with one small system per coordinate.

    A solve costs one dense ``N × N`` by ``N × n`` product and ``O(K N n)``
    more, given :meth:`factor` of its ``σ`` (one more dense product). Build
    it with :meth:`build` (NumPy, at the edge of the library).

    Attributes
    ----------
    graph
        The graph the factors belong to (its Laplacian and anchor weights).
    eigvals, eigvecs
        ``L + δ P = Q diag(μ) Qᵀ``.
    shift
        ``δ``.
    anchor
        ``a_{i, owner(c)}``, shape ``(N, n)``.
    support, support_weights
        For coordinate ``c``, the players anchored to it and their weights,
        padded to the largest degree ``K`` with weight zero: shape ``(n, K)``.
    """

    graph: GraphOperator
    eigvals: jax.Array
    eigvecs: jax.Array
    shift: jax.Array
    anchor: jax.Array
    support: jax.Array
    support_weights: jax.Array

    @classmethod
    def build(cls, graph: GraphOperator, owner: np.ndarray) -> ConsensusFactors:
        """Factor ``graph`` (concrete, not traced) for coordinates owned by ``owner``."""
        A = np.asarray(graph.adjacency, dtype=np.float64)
        N = A.shape[0]
        columns = A[:, np.asarray(owner)]  # (N, n): column c anchors D_c
        shift = float(columns.sum(axis=0).mean()) / N
        lam, Q = np.linalg.eigh(np.diag(A.sum(axis=1)) - A + shift / N)  # L + δ 1 1ᵀ / N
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
            shift=jnp.asarray(shift),
            anchor=jnp.asarray(columns),
            support=jnp.asarray(support),
            support_weights=jnp.asarray(weights),
        )

    def factor(self, sigma: Any) -> tuple[jax.Array, ...]:
        """What every solve with the same ``σ`` shares: ``M⁻¹`` (dense), its rows at
        each coordinate's support, ``M⁻¹ u`` with ``u = 1/√N``, and the small
        Woodbury systems, inverted."""
        N = self.eigvals.shape[0]
        d = 1.0 / (1.0 + sigma * self.eigvals)
        inverse = (self.eigvecs * d) @ self.eigvecs.T  # M⁻¹ = Q diag(d) Qᵀ
        rows = inverse[self.support]  # (n, K, N)
        along = inverse.sum(axis=1) / jnp.sqrt(N)  # M⁻¹ u
        # U_c = [E_c, u] (E_c: the support's unit vectors), and σ (D_c - δ P) =
        # U_c B J B U_cᵀ with B = diag(√(σ a), √(σ δ)), J = diag(1, ..., 1, -1); then
        # (M + U B J B Uᵀ)⁻¹ = M⁻¹ - M⁻¹ U B (J + B Uᵀ M⁻¹ U B)⁻¹ B Uᵀ M⁻¹
        at = jnp.broadcast_to(self.support[:, None, :], rows.shape[:2] + self.support.shape[1:])
        G_ee = jnp.take_along_axis(rows, at, axis=2)  # Eᵀ M⁻¹ E
        G_eu = along[self.support]  # Eᵀ M⁻¹ u
        G_uu = jnp.broadcast_to(along.sum() / jnp.sqrt(N), G_eu.shape[:1])  # uᵀ M⁻¹ u
        G = jnp.concatenate(
            [
                jnp.concatenate([G_ee, G_eu[:, :, None]], axis=2),
                jnp.concatenate([G_eu, G_uu[:, None]], axis=1)[:, None, :],
            ],
            axis=1,
        )
        K = self.support.shape[1]
        b = jnp.sqrt(sigma * jnp.concatenate(
            [self.support_weights, jnp.broadcast_to(self.shift, G_uu.shape)[:, None]], axis=1
        ))  # fmt: skip
        J = jnp.concatenate([jnp.ones(K), -jnp.ones(1)])
        C = jnp.diag(J) + b[:, :, None] * G * b[:, None, :]
        return inverse, rows, along, b[:, :, None] * jnp.linalg.inv(C) * b[:, None, :]

    def solve(self, sigma: Any, R: jax.Array, factored: Any = None) -> jax.Array:
        """``w_c = (I + σ (L + D_c))⁻¹ r_c`` for each column ``c`` of ``R`` (shape ``(N, n)``).

        ``factored`` is :meth:`factor` of the same ``σ``, to share between solves.
        """
        inverse, rows, along, capacitance = self.factor(sigma) if factored is None else factored
        N = R.shape[0]
        # t = Uᵀ M⁻¹ r (for E a contraction with the stored rows, not a product), then
        # w = M⁻¹ (r - U y) with y = B (J + B G B)⁻¹ B t: one dense product
        t = jnp.concatenate([(rows * R.T[:, None, :]).sum(axis=-1), (along @ R)[:, None]], axis=1)
        y = jnp.einsum("cpq,cq->cp", capacitance, t)
        K = self.support.shape[1]
        columns = jnp.broadcast_to(jnp.arange(R.shape[1])[:, None], self.support.shape)
        correction = jnp.zeros_like(R).at[self.support, columns].add(y[:, :K])
        correction = correction + y[None, :, K] / jnp.sqrt(N)
        return inverse @ (R - correction)
