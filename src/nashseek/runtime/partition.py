"""A rank's view of a closed loop: its own players, their neighbours, nothing else.

The MPI runtime splits the players over ranks (:func:`partition`). Each rank runs the *same*
:class:`~nashseek.ClosedLoop` period map (:meth:`~nashseek.ClosedLoop.sampled_step`) on a
view of the loop that holds only what the rank knows:

- :class:`LocalGame`: the game as its own players see it. Their own partial gradients,
  :meth:`~nashseek.AbstractGame.own_gradients`, are the only costs it evaluates; its
  ``n_players`` are the rank's players, so the consensus rows ``z_i`` a part keeps are
  theirs alone.
- :class:`HaloGraph`: the communication graph with the rank's players as receivers and
  its players plus the *halo* (their neighbours on other ranks) as senders; the
  neighbours' last broadcast rows are a leaf, replaced each period.

A rank's state is laid out as the whole loop's: every action coordinate is there, its own
ones true, a neighbour's the value it last broadcast, the others held at their start
(:class:`RankLayout` masks them after each period); only the gradient part's rows are the
rank's own. Every number of the period is then computed by the parts themselves, with the
same arithmetic as in one process: nothing of a law is copied here.

What a part must be to run this way, read from what it declares: its velocity estimate acts
per action coordinate (its state leaves of shape ``(n,)``, like ``x``), and every state of a
distributed gradient part has one row per player
(:meth:`~nashseek.laws.AbstractGradientInformation.row_owners`, the default layout). The
states it broadcasts (:meth:`~nashseek.laws.AbstractGradientInformation.broadcasts`, by
default all) are the rows a rank sends its neighbouring ranks, one buffer per peer; the
others stay on the rank. The paper's parts and a user's part with any number of such states
run; the multiplier copies (rows on a tree's edges) and shared multipliers (a coordinator's
rows) are refused with the layout they declare.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np

from ..core.closed_loop import ClosedLoop
from ..core.state import State
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..domain.topology import AbstractTopology, AnchorPattern, incoming_sum, laplacian_over_edges
from ..errors import InputError
from ..laws import COORDINATOR
from ..laws._held import broadcast_rows
from ..models.network import AbstractNetwork, Communication

__all__ = [
    "partition", "LocalGame", "HaloGraph", "RankCommunication", "RankLayout", "rank_loop",
    "row_shapes",
]  # fmt: skip


# -- the partition ---------------------------------------------------------------------------


def partition(graph: Graph | None, n_players: int, ranks: int) -> list[list[int]]:
    """Split players ``0..N-1`` into ``ranks`` non-empty groups, graph neighbours together.

    With a graph: recursive bisection, each cut started from the
    breadth-first order of the part (so that it is contiguous along the
    graph) and refined by Kernighan-Lin, which keeps the sizes and never
    cuts more edges than it started with; sizes differ by at most one.
    Without one: the contiguous split of the indices. Deterministic (the
    same on every rank). Groups are sorted, and ordered by their first player.
    """
    if not 1 <= ranks <= n_players:
        raise InputError(f"ranks must be in [1, {n_players}] (one player per rank at most)")
    if graph is None or graph.n_players != n_players:
        return [part.tolist() for part in np.array_split(np.arange(n_players), ranks)]
    g = graph.to_networkx()
    parts = _bisect(g, list(range(n_players)), ranks)
    return sorted((sorted(p) for p in parts), key=lambda p: p[0])


def _bfs_order(g: nx.Graph, nodes: list[int]) -> list[int]:
    sub = g.subgraph(nodes)
    order: list[int] = []
    seen: set[int] = set()
    for start in sorted(nodes):
        if start not in seen:
            comp = [start] + [v for _, v in nx.bfs_edges(sub, start, sort_neighbors=sorted)]
            order += comp
            seen.update(comp)
    return order


def _bisect(g: nx.Graph, nodes: list[int], k: int) -> list[list[int]]:
    if k == 1:
        return [nodes]
    k1 = k // 2
    n1 = round(len(nodes) * k1 / k)
    order = _bfs_order(g, nodes)
    left, right = set(order[:n1]), set(order[n1:])
    sub = g.subgraph(nodes)
    if sub.number_of_edges() and left and right:
        a, b = nx.algorithms.community.kernighan_lin_bisection(
            sub, partition=(left, right), seed=0
        )
        left, right = (a, b) if len(a) == n1 else (b, a)  # KL keeps the sizes, not the order
    return _bisect(g, sorted(left), k1) + _bisect(g, sorted(right), k - k1)


# -- the views -------------------------------------------------------------------------------


class LocalGame(AbstractGame):
    """The game as the players ``own`` see it: their own partial gradients only.

    Actions are the whole profile (``n`` coordinates); :meth:`player_gradients` takes one
    point per own player and returns the profile-shaped vector with their blocks filled
    (zero elsewhere). ``owner[c]`` is the row of coordinate ``c``'s owner among ``own``
    (-1 for another rank's).
    """

    game: AbstractGame
    own: tuple[int, ...] = eqx.field(static=True)
    dims: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, game: AbstractGame, own: Sequence[int]):
        self.game = game
        self.own = tuple(int(i) for i in own)
        self.dims = tuple(game.dims)

    @property
    def n_players(self) -> int:
        return len(self.own)

    @property
    def coords(self) -> np.ndarray:
        """The coordinates the own players control, in their order."""
        return np.concatenate([np.arange(self.n)[self.game.block(i)] for i in self.own])

    @property
    def owner(self) -> np.ndarray:
        row = {i: k for k, i in enumerate(self.own)}
        out = np.array([row.get(int(i), -1) for i in self.game.owner])
        out.flags.writeable = False
        return out

    def player_gradients(self, points):
        grads = self.game.own_gradients(self.own, jnp.asarray(points))
        return jnp.zeros(self.n, dtype=grads.dtype).at[self.coords].set(grads)

    def pseudo_gradient(self, x):
        x = jnp.asarray(x)
        return self.player_gradients(jnp.broadcast_to(x, (self.n_players, self.n)))

    def is_affine(self, *, seed: int = 0, n_checks: int = 3) -> bool:
        return bool(self.game.is_affine(seed=seed, n_checks=n_checks))


class HaloGraph(AbstractTopology):
    """The graph as a rank's players hear it: receivers are its rows, senders its rows
    and then the halo's (``halo``: the neighbours' last broadcast rows, by state name, a
    leaf).

    Its edges are the whole graph's edges into the rank's players, in the same order, so
    every sum over neighbours adds the same terms in the same order as in one process.
    """

    senders: jax.Array
    receivers: jax.Array
    weights: jax.Array
    anchor: jax.Array  # a_{i, owner(c)} for the rank's players i, shape (m, n)
    halo: dict[str, jax.Array]  # the halo players' broadcast rows by state, (h, ...) each
    n_players: int = eqx.field(static=True)
    # for a network part: where the anchors sit (senders indexed as above; coordinates of
    # players the rank does not hear are owned by a sender with no edge), and the edges'
    # indices among the whole graph's n_edges
    pattern: AnchorPattern | None = None
    edge_ids: jax.Array | None = None
    n_edges: int = eqx.field(static=True, default=0)

    def at(self, t: Any) -> HaloGraph:  # type: ignore[override]  # a rank's view, not a GraphOperator
        return self

    @property
    def degree(self) -> jax.Array:
        return jax.ops.segment_sum(self.weights, self.receivers, num_segments=self.n_players)

    def _heard(self, Z: jax.Array, name: str | None) -> jax.Array:
        """The rank's rows ``Z`` and then the halo's rows of the state ``name`` (the only
        one broadcast, where ``name`` is None)."""
        if name is None:
            if len(self.halo) != 1:
                raise InputError(
                    "HaloGraph.laplacian_apply: a part that broadcasts several states must "
                    "call neighbour_sum(Z, name) to say which heard rows it reads"
                )
            (halo,) = self.halo.values()
        else:
            halo = self.halo[name]
        return jnp.concatenate([Z, halo.reshape((-1,) + Z.shape[1:])])

    def laplacian_apply(self, Z: jax.Array) -> jax.Array:
        return laplacian_over_edges(self, Z, self._heard(Z, None))

    def neighbour_sum(self, Z: jax.Array, name: str | None = None) -> jax.Array:
        return incoming_sum(self, self._heard(Z, name)[self.senders])

    def heard_actions(self, owner: Any, x: jax.Array) -> jax.Array:
        # the rank's x holds its neighbours' last broadcast actions
        return jnp.broadcast_to(x, (self.n_players, x.shape[0]))

    def anchor_weights(self, owner: Any) -> jax.Array:
        # built for the rank's players and the game's owners (the owner map a LocalGame
        # hands in is the local one; the anchors are the whole game's)
        return self.anchor

    def anchor_apply(self, owner: Any, D: jax.Array) -> jax.Array:
        return self.anchor * D


# -- a rank's layout -----------------------------------------------------------------------


@dataclass(frozen=True)
class RankLayout:
    """Which players, coordinates and rows a rank holds, and what it exchanges.

    ``send_rows[q]`` / ``send_coords[q]``: the rows (of the rank's own) and action
    coordinates it sends to peer ``q``; ``recv_players[q]``: whose rows and actions it
    receives from ``q``, in the order they arrive.
    """

    own: list[int]
    coords: np.ndarray
    peers: list[int]
    send_players: dict[int, list[int]]
    recv_players: dict[int, list[int]]
    weights: list[int]
    rows: bool  # whether the exchange carries the gradient part's rows (a distributed law)
    #: numbers per player of the broadcast rows (all states together; 0: none exchanged)
    row_size: int = 0

    @classmethod
    def build(
        cls,
        game: AbstractGame,
        graph: Graph | None,
        parts: list[list[int]],
        rank: int,
        row_size: int = 0,
    ):
        own = parts[rank]
        owner_rank = np.empty(game.n_players, dtype=int)
        for q, part in enumerate(parts):
            owner_rank[part] = q
        coords = np.concatenate([np.arange(game.n)[game.block(i)] for i in own])
        if graph is None:  # centralized: every player needs every action (an allgather)
            peers = [q for q in range(len(parts)) if q != rank]
            send = {q: list(own) for q in peers}
            recv = {q: list(parts[q]) for q in peers}
            weights = [len(own) * len(parts[q]) for q in peers]
            return cls(own, coords, peers, send, recv, weights, False)
        A = graph.adjacency
        sends: dict[int, set[int]] = {}
        recvs: dict[int, set[int]] = {}
        for i in own:
            for j in map(int, np.flatnonzero(A[i])):
                q = int(owner_rank[j])
                if q != rank:
                    sends.setdefault(q, set()).add(i)
                    recvs.setdefault(q, set()).add(j)
        peers = sorted(sends)
        weights = [int(np.count_nonzero(A[np.ix_(own, parts[q])])) for q in peers]
        return cls(own, coords, peers, {q: sorted(sends[q]) for q in peers},
                   {q: sorted(recvs[q]) for q in peers}, weights, True, row_size)  # fmt: skip

    @property
    def halo(self) -> list[int]:
        """The neighbours on other ranks, in the order their rows arrive."""
        return [j for q in self.peers for j in self.recv_players[q]]

    def sizes(self, game: AbstractGame, which: str) -> list[int]:
        """Numbers sent to (``"send"``) or received from (``"recv"``) each peer."""
        players = self.send_players if which == "send" else self.recv_players
        row = self.row_size if self.rows else 0
        return [sum(row + game.dims[i] for i in players[q]) for q in self.peers]

    def halo_graph(
        self, graph: Graph, game: AbstractGame, rows: dict[str, tuple[int, ...]]
    ) -> HaloGraph:
        """The rank's :class:`HaloGraph` (edges in the whole graph's order); ``rows`` the
        shape of one player's row of each broadcast state."""
        A = graph.adjacency
        own = np.asarray(self.own)
        index = {i: k for k, i in enumerate(self.own)}
        index.update({j: len(self.own) + k for k, j in enumerate(self.halo)})
        recv_e, send_e = np.nonzero(A[own])  # row-major, as Graph.operator orders them
        pairs = zip(*np.nonzero(A), strict=True)
        everywhere = {(int(r), int(c)): e for e, (r, c) in enumerate(pairs)}
        senders = np.asarray([index[int(j)] for j in send_e], dtype=np.int64)
        nobody = len(self.own) + len(self.halo)  # the owner of coordinates not heard of
        owners = np.asarray([index.get(int(o), nobody) for o in game.owner])
        return HaloGraph(
            senders=jnp.asarray(senders, dtype=jnp.int32),
            receivers=jnp.asarray(recv_e, dtype=jnp.int32),
            weights=jnp.asarray(A[own[recv_e], send_e]),
            anchor=jnp.asarray(A[own][:, np.asarray(game.owner)]),
            halo={k: jnp.zeros((len(self.halo), *shape)) for k, shape in rows.items()},
            n_players=len(self.own),
            pattern=AnchorPattern.build(senders, recv_e, owners),
            edge_ids=jnp.asarray(
                [everywhere[(int(own[r]), int(j))] for r, j in zip(recv_e, send_e, strict=True)],
                dtype=jnp.int32,
            ),
            n_edges=len(everywhere),
        )


class RankCommunication(AbstractNetwork):
    """A :class:`~nashseek.Communication` part as a rank runs it: its own players decide and
    send (:meth:`~nashseek.Communication.broadcast`), the halo's messages of this period
    are a leaf (``halo``: ``sent`` flags, ``x`` and rows, replaced each period with what
    arrived), and the links into its players deliver them
    (:meth:`~nashseek.Communication.deliver`, with the whole graph's loss draws)."""

    part: Communication
    halo: dict[str, jax.Array]
    mine: jax.Array  # which action coordinates are the rank's own

    def __init__(self, part: Communication, halo_rows: dict[str, jax.Array], mine: Any):
        self.part = part
        h = next(iter(halo_rows.values())).shape[0] if halo_rows else 0
        self.halo = {"sent": jnp.zeros(h, dtype=bool), "x": jnp.zeros(len(mine)), **halo_rows}
        self.mine = jnp.asarray(mine, dtype=bool)
        self.communicates = True

    def init(self, x0, rows, graph):
        everyone = {k: jnp.concatenate([v, self.halo[k]]) for k, v in rows.items()}
        return self.part.init(x0, rows, graph, everyone)

    def merged(self, message: dict[str, jax.Array]) -> dict[str, jax.Array]:
        """This period's messages of every sender of the rank's view (own, then halo)."""
        return {
            "sent": jnp.concatenate([message["sent"], self.halo["sent"]]),
            "x": jnp.where(self.mine, message["x"], self.halo["x"]),
            **{k: jnp.concatenate([v, self.halo[k]]) for k, v in message.items()
               if k not in ("sent", "x")},
        }  # fmt: skip

    def exchange(self, t, x, rows, state, graph):
        message, state = self.part.broadcast(
            t, x, rows, state, graph.pattern.owner, graph.n_players
        )
        return self.part.deliver(self.merged(message), state, graph, graph.edge_ids, graph.n_edges)

    def record(self, state):
        return self.part.record(state)

    def counts(self, state):
        return self.part.counts(state)


def row_shapes(loop: ClosedLoop) -> dict[str, tuple[int, ...]]:
    """The shape of one player's row of each state the loop's gradient part broadcasts,
    after checking that its layout is one a rank can split: every state one row per
    player (:meth:`~nashseek.laws.AbstractGradientInformation.row_owners`)."""
    game, gradient = loop.game, loop.law.gradient_info
    state = loop.initial_state(np.zeros(game.n)).gradient
    owners = gradient.row_owners(game)
    for name in state:
        held = np.asarray(owners.get(name, ()))
        if held.shape != (game.n_players,) or np.any(held != np.arange(game.n_players)):
            raise InputError(
                f"law: --runtime mpi splits a distributed law's states by player, one row "
                f"each; the {type(gradient).__name__} part's state {name!r} declares rows "
                f"owned by {_owners_text(held)} (its row_owners), which a rank cannot hold "
                "alone: run it in one process (sample_period=, trigger=, ...)"
            )
    sent = broadcast_rows(gradient, state)
    return {k: tuple(np.shape(v)[1:]) for k, v in sent.items()}


def _owners_text(rows: np.ndarray) -> str:
    if rows.ndim == 1 and rows.size and np.all(rows == COORDINATOR):
        return "no player (a coordinator's)"
    shown = ", ".join(map(str, rows.ravel()[:8].tolist())) + (", ..." if rows.size > 8 else "")
    return f"players [{shown}] ({rows.size} rows)"


def rank_loop(
    loop: ClosedLoop, layout: RankLayout, graph: Graph | None,
    rows: dict[str, tuple[int, ...]] | None = None,
) -> ClosedLoop:  # fmt: skip
    """The rank's view of ``loop`` (the whole closed loop): the same law, measurement and
    actuator on its :class:`LocalGame` and :class:`HaloGraph` (and, where the loop has a
    :class:`~nashseek.Communication` part, its :class:`RankCommunication`); ``rows`` the
    broadcast rows' shapes (:func:`row_shapes`)."""
    game = loop.game
    view = None
    if graph is not None and layout.rows:
        view = layout.halo_graph(graph, game, row_shapes(loop) if rows is None else rows)
    network: AbstractNetwork = loop.network
    if network.communicates:
        if not isinstance(network, Communication) or view is None:
            raise InputError(
                f"network: --runtime mpi runs the built-in ns.Communication part on a "
                f"distributed law, got {type(network).__name__}"
            )
        halo = np.asarray(layout.halo, dtype=int)
        start = loop.initial_state(np.zeros(game.n)).gradient
        rows0 = broadcast_rows(loop.law.gradient_info, start)
        mine = np.zeros(game.n, dtype=bool)
        mine[layout.coords] = True
        network = RankCommunication(network, {k: v[halo] for k, v in rows0.items()}, mine)
    return ClosedLoop(
        game=LocalGame(game, layout.own),
        law=loop.law,
        graph=view,
        measurement=loop.measurement,
        actuator=loop.actuator,
        plant=loop.plant,  # (acts on the whole profile, as the rank loop does)
        network=network,
    )


def keep_own(state: State, start: State, coords: np.ndarray, n: int) -> State:
    """``state`` with every coordinate that is not the rank's held at ``start`` (the plant,
    the velocity estimate's and the measurement's per-coordinate leaves; the gradient
    part's rows are the rank's own)."""
    mine = np.zeros(n, dtype=bool)
    mine[np.asarray(coords, dtype=int)] = True
    mask = jnp.asarray(mine)

    def hold(a, b):
        return jnp.where(mask, a, b) if jnp.ndim(a) >= 1 and jnp.shape(a)[-1] == n else a

    return state._replace(
        x=hold(state.x, start.x),
        v=hold(state.v, start.v),
        velocity=jax.tree_util.tree_map(hold, state.velocity, start.velocity),
        measurement=jax.tree_util.tree_map(hold, state.measurement, start.measurement),
    )


def own_part(state: State, coords: Any) -> Any:
    """What the rank is responsible for: its coordinates and its rows (for the health
    test of a period)."""

    coords = np.asarray(coords, dtype=int)

    def take(a):
        return a[..., coords] if jnp.ndim(a) >= 1 else a

    return (
        state.x[coords],
        state.v[coords],
        state.gradient,
        jax.tree_util.tree_map(take, state.velocity),
    )
