"""Undirected communication graphs.

The paper (Section IV) uses an undirected graph with adjacency ``A = [a_ij]``,
``a_ii = 0``, Laplacian ``L = D - A``, and the stacked leader-following matrix
``L ⊗ I + A_0``, where ``A_0`` is diagonal with entries
``a_11, a_12, ..., a_1N, a_21, ..., a_NN``. With vector actions the library
repeats each ``a_ij`` once per coordinate of player ``j``.

:class:`Graph` validates and stores the adjacency (NumPy, at the edges of the
library). :meth:`Graph.operator` gives the sparse, JAX-side form the
vector fields use (:class:`~nashseek.GraphOperator`): an edge list,
so the cost of a consensus step is ``O(|E| · n)`` rather than ``O(N² · n)``.
Drawing a graph is :func:`nashseek.plotting.plot_graph`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import jax.numpy as jnp
import networkx as nx
import numpy as np
import scipy.sparse
from jaxtyping import Float

from .._validation import as_matrix, check_int, check_real
from ..errors import GraphError, InputError
from .topology import GraphOperator, check_owner

__all__ = ["Graph"]


def _check_players(n_players: Any, *, minimum: int = 1, what: str = "a graph") -> int:
    try:
        return check_int("n_players", n_players, minimum=minimum)
    except InputError as err:
        raise GraphError(f"{err} for {what}") from None


class Graph:
    """An undirected, weighted communication graph on players ``0..N-1``.

    Build it with :meth:`from_edges`, :meth:`from_adjacency` or
    :meth:`from_networkx`. Directed graphs and self-loops are rejected; a
    disconnected graph is a valid object (``is_connected`` tells), but the
    distributed laws refuse it.
    """

    def __init__(self, adjacency: Any, *, name: str | None = None):
        if scipy.sparse.issparse(adjacency):
            adjacency = adjacency.toarray()
        try:
            A = as_matrix("adjacency", adjacency)
        except InputError as err:
            raise GraphError(str(err)) from None
        if np.any(A < 0):
            raise GraphError("adjacency entries must be non-negative (they are link weights)")
        if name is not None and not isinstance(name, str):
            raise GraphError(f"name must be a string or None, got {name!r}")
        if not np.allclose(A, A.T, rtol=0, atol=1e-12):
            i, j = np.argwhere(~np.isclose(A, A.T, rtol=0, atol=1e-12))[0]
            raise GraphError(
                "adjacency must be symmetric: the paper's laws need an undirected graph, "
                f"but a[{i},{j}] = {A[i, j]:g} while a[{j},{i}] = {A[j, i]:g}"
            )
        if np.any(np.diag(A) != 0):
            i = int(np.flatnonzero(np.diag(A))[0])
            raise GraphError(
                f"adjacency has a self-loop at player {i}: the paper requires a_ii = 0"
            )
        A.flags.writeable = False
        self._A = A
        self.name = name

    # -- constructors ----------------------------------------------------
    @classmethod
    def from_edges(
        cls, n_players: int, edges: Iterable[Sequence[int]], *, name: str | None = None
    ) -> Graph:
        """Graph with unit weights on the given undirected edges (0-based)."""
        n_players = _check_players(n_players)
        if isinstance(edges, str | bytes | Mapping) or not isinstance(edges, Iterable):
            raise GraphError(
                f"edges must be a list of (i, j) pairs of player indices, got {edges!r}"
            )
        A = np.zeros((n_players, n_players))
        for k, edge in enumerate(edges):
            try:
                pair = tuple(edge)
            except TypeError:
                pair = ()
            if len(pair) != 2 or not all(
                isinstance(e, int | np.integer) and not isinstance(e, bool | np.bool_)
                for e in pair
            ):
                raise GraphError(
                    f"edges[{k}] must be a pair of integer player indices, got {edge!r}"
                )
            i, j = (int(e) for e in pair)
            for p in (i, j):
                if not 0 <= p < n_players:
                    raise GraphError(
                        f"edges[{k}] = {tuple(edge)} names player {p}, but players are "
                        f"0..{n_players - 1}"
                    )
            if i == j:
                raise GraphError(
                    f"edges[{k}] = ({i}, {j}) is a self-loop: the paper requires a_ii = 0"
                )
            A[i, j] = A[j, i] = 1.0
        return cls(A, name=name)

    @classmethod
    def from_adjacency(cls, adjacency: Any, *, name: str | None = None) -> Graph:
        """Graph from a symmetric, non-negative adjacency matrix with zero diagonal."""
        return cls(adjacency, name=name)

    @classmethod
    def from_networkx(cls, graph: nx.Graph, *, weight: str | None = None) -> Graph:
        """Graph from a :class:`networkx.Graph`; nodes are taken in sorted order.

        ``weight`` names an edge attribute to use as a_ij (unit weights if None).
        """
        if not isinstance(graph, nx.Graph):
            raise GraphError(f"graph must be a networkx graph, got {type(graph).__name__}")
        if graph.is_directed():
            raise GraphError(
                "graph is directed: the paper's distributed laws need an undirected graph"
            )
        if graph.is_multigraph():
            raise GraphError("graph is a multigraph: give a simple undirected graph")
        if graph.number_of_nodes() == 0:
            raise GraphError("graph has no nodes: give at least one player")
        if weight is not None:
            if not isinstance(weight, str):
                raise GraphError(f"weight must be an edge attribute name or None, got {weight!r}")
            missing = [(u, v) for u, v, d in graph.edges(data=True) if weight not in d]
            if missing:
                raise GraphError(
                    f"weight={weight!r} names an edge attribute that {len(missing)} edge(s) lack, "
                    f"e.g. {missing[0]}; give every edge the attribute, or weight=None for unit "
                    "weights"
                )
        try:
            nodes = sorted(graph.nodes)
        except TypeError:
            nodes = list(graph.nodes)
        try:
            A = nx.to_numpy_array(graph, nodelist=nodes, weight=weight)
        except (TypeError, ValueError) as err:
            raise GraphError(f"the edge attribute {weight!r} must be a number: {err}") from None
        return cls(A, name=graph.name or None)

    # convenient standard topologies (networkx generators underneath)
    @classmethod
    def ring(cls, n_players: int) -> Graph:
        """The cycle ``0-1-...-(N-1)-0`` (``N >= 3``)."""
        n_players = _check_players(n_players, minimum=3, what="a ring")
        return cls.from_networkx(nx.cycle_graph(n_players)).renamed(f"ring({n_players})")

    @classmethod
    def path(cls, n_players: int) -> Graph:
        """The path ``0-1-...-(N-1)``."""
        n_players = _check_players(n_players)
        return cls.from_networkx(nx.path_graph(n_players)).renamed(f"path({n_players})")

    @classmethod
    def complete(cls, n_players: int) -> Graph:
        """Every player talks to every other."""
        n_players = _check_players(n_players)
        return cls.from_networkx(nx.complete_graph(n_players)).renamed(f"complete({n_players})")

    @classmethod
    def star(cls, n_players: int) -> Graph:
        """Player 0 talks to everyone else."""
        n_players = _check_players(n_players)
        return cls.from_networkx(nx.star_graph(n_players - 1)).renamed(f"star({n_players})")

    @classmethod
    def random_connected(cls, n_players: int, p: float, *, seed: int) -> Graph:
        """An Erdős-Rényi graph G(N, p), redrawn (deterministically) until connected."""
        n_players = _check_players(n_players)
        p = check_real("p", p, positive=True, maximum=1.0)
        seed = check_int("seed", seed, minimum=0)
        rng = np.random.default_rng(seed)
        for _ in range(1000):
            g = nx.gnp_random_graph(n_players, p, seed=int(rng.integers(2**31)))
            if nx.is_connected(g):
                return cls.from_networkx(g).renamed(f"gnp({n_players}, {p}, seed={seed})")
        raise GraphError(f"no connected G({n_players}, {p}) found in 1000 draws; raise p")

    def renamed(self, name: str) -> Graph:
        return Graph(self._A, name=name)

    # -- properties ------------------------------------------------------
    @property
    def adjacency(self) -> Float[np.ndarray, "N N"]:
        """The (read-only) adjacency matrix ``A``."""
        return self._A

    @property
    def n_players(self) -> int:
        return self._A.shape[0]

    @property
    def edges(self) -> list[tuple[int, int]]:
        """Undirected edges ``(i, j)`` with ``i < j``, sorted."""
        i, j = np.nonzero(np.triu(self._A))
        return [(int(a), int(b)) for a, b in zip(i, j, strict=True)]

    @property
    def degrees(self) -> Float[np.ndarray, " N"]:
        return self._A.sum(axis=1)

    @property
    def laplacian(self) -> Float[np.ndarray, "N N"]:
        """``L = D - A``."""
        return np.diag(self.degrees) - self._A

    @property
    def is_connected(self) -> bool:
        return self.n_players == 1 or bool(nx.is_connected(self.to_networkx()))

    @property
    def algebraic_connectivity(self) -> float:
        """Second-smallest eigenvalue of ``L`` (zero iff disconnected)."""
        if self.n_players == 1:
            return 0.0
        return float(np.linalg.eigvalsh(self.laplacian)[1])

    def leader_follower_matrix(self, dims: Any = None, *, sparse: bool = False):
        """The paper's ``L ⊗ I + A_0`` for the stacked estimates ``z``.

        ``z`` is ordered ``z_11, ..., z_1n, z_21, ...``: player-major, then
        coordinate. ``dims`` gives the action sizes (all 1 if None); the
        anchoring weight of coordinate ``c`` at player ``i`` is
        ``a_{i, owner(c)}``.
        """
        N = self.n_players
        dims = (1,) * N if dims is None else tuple(dims)
        if len(dims) != N:
            raise InputError(f"dims has {len(dims)} entries but the graph has {N} players")
        n = int(sum(dims))
        owner = np.repeat(np.arange(N), dims)
        anchor = self._A[:, owner].reshape(-1)  # a_{i, owner(c)}, player-major
        L = scipy.sparse.csr_matrix(self.laplacian)
        M = scipy.sparse.kron(L, scipy.sparse.identity(n), format="csr")
        M = (M + scipy.sparse.diags(anchor)).tocsr()
        return M if sparse else M.toarray()

    def to_networkx(self) -> nx.Graph:
        g = nx.from_numpy_array(self._A)
        g.name = self.name or ""
        return g

    def operator(self, *, owner: Any = None) -> GraphOperator:
        """The JAX-side edge-list form (see :class:`GraphOperator`).

        With ``owner`` (``game.owner``: the player of each action coordinate) it
        also carries where the anchoring weights ``a_{i, owner(c)}`` sit
        (:class:`~nashseek.domain.topology.AnchorPattern`), computed once here
        rather than at every evaluation of the consensus.
        """
        recv, send = np.nonzero(self._A)
        op = GraphOperator(
            senders=jnp.asarray(send, dtype=jnp.int32),
            receivers=jnp.asarray(recv, dtype=jnp.int32),
            weights=jnp.asarray(self._A[recv, send]),
            n_players=self.n_players,
        )
        if owner is None:
            return op
        return op.with_anchor(check_owner(owner, self.n_players))

    def check_for_distributed_law(self, n_players: int) -> None:
        """Raise :class:`GraphError` unless the graph fits a distributed law."""
        if self.n_players != n_players:
            raise GraphError(
                f"graph has {self.n_players} players but the game has {n_players}: they must match"
            )
        if not self.is_connected:
            comps = [sorted(c) for c in nx.connected_components(self.to_networkx())]
            raise GraphError(
                "graph is disconnected (components "
                f"{comps}); the distributed laws need a connected graph so that "
                "L ⊗ I + A_0 is positive definite"
            )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Graph) and np.array_equal(self._A, other._A)

    def __hash__(self) -> int:
        return hash(self._A.tobytes())

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"Graph({label}n_players={self.n_players}, edges={self.edges})"
