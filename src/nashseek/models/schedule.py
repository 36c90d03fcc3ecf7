"""Switching communication graphs: which graph is active when.

The paper proves its distributed laws on one fixed, connected graph and names
switching topologies as future work. A :class:`GraphSchedule` says which of a
list of graphs is active at each time, periodically or with random dwell
times, and whether the graphs are *jointly* connected: whether every window of
a given length sees a connected union, even if no single graph is connected.

The distributed laws accept a schedule wherever they accept a graph. On the
JAX side it becomes a :class:`SwitchingOperator` (an
:class:`~nashseek.AbstractTopology`): one edge list for the union of the
graphs, a weight vector per graph (so the anchor terms ``a_ij`` switch with
the edges), and the switching instants, which the solver steps on.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import equinox as eqx
import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np

from .._validation import check_int, check_real
from ..domain.graph import Graph
from ..domain.topology import AbstractTopology, AnchorPattern, GraphOperator, check_owner
from ..errors import GraphError, InputError

__all__ = ["GraphSchedule", "SwitchingOperator"]


#: Switches drawn at a time by :meth:`GraphSchedule.random` (fixed: the draws, and so the
#: switches, are the same whatever the horizon).
_BLOCK = 4096
#: The most switches a schedule builds for one horizon (a few seconds of drawing, and more
#: than any solver steps through: each switch costs it two steps at least).
MAX_SWITCHES = 10_000_000


def _bounded(horizon: float, shortest_dwell: float) -> None:
    most = horizon / shortest_dwell
    if most > MAX_SWITCHES:
        raise InputError(
            f"horizon: {horizon:g} s at dwell times from {shortest_dwell:g} s is up to "
            f"{most:.3g} switches, more than {MAX_SWITCHES:,}; lengthen the dwell times or "
            "shorten the horizon"
        )


class SwitchingOperator(AbstractTopology):
    """The graph in force at ``t`` among several on one union edge list.

    ``weights[m]`` are graph ``m``'s weights on the union edges (zero where it
    lacks the edge); ``modes[k]`` is the graph active after ``switch_times[k-1]``
    (``modes[0]`` from the start).
    """

    senders: jax.Array
    receivers: jax.Array
    weights: jax.Array  # (M, E)
    switch_times: jax.Array  # (K,)
    modes: jax.Array  # (K + 1,)
    n_players: int = eqx.field(static=True)
    #: where the anchoring weights sit on the union edges (every graph's, with its weights)
    anchor: AnchorPattern | None = None

    def at(self, t: Any) -> GraphOperator:
        k = jnp.searchsorted(self.switch_times, t, side="right")
        return GraphOperator(
            senders=self.senders,
            receivers=self.receivers,
            weights=self.weights[self.modes[k]],
            n_players=self.n_players,
            anchor=self.anchor,
        )

    def jump_times(self) -> jax.Array | None:
        return self.switch_times if self.switch_times.size else None


def _check_graphs(graphs: Any) -> tuple[Graph, ...]:
    if isinstance(graphs, Graph) or not isinstance(graphs, Sequence) or len(graphs) == 0:
        raise GraphError(f"graphs must be a non-empty list of nashseek Graphs, got {graphs!r}")
    for i, g in enumerate(graphs):
        if not isinstance(g, Graph):
            raise GraphError(f"graphs[{i}] must be a nashseek Graph, got {type(g).__name__}")
    sizes = {g.n_players for g in graphs}
    if len(sizes) != 1:
        raise GraphError(f"graphs must all have the same number of players, got {sorted(sizes)}")
    return tuple(graphs)


class GraphSchedule:
    """A communication graph that switches among ``graphs`` over time.

    Build it with :meth:`periodic` or :meth:`random`. Graph ``modes[k]`` is
    active on ``[t_k, t_{k+1})`` with ``t_0 = 0`` and ``t_k`` the switching
    instants.
    """

    def __init__(self, graphs: Sequence[Graph], *, name: str, dwell_fn, horizon_hint: float):
        self.graphs = _check_graphs(graphs)
        self.name = name
        self._dwell_fn = dwell_fn  # (horizon) -> (switch_times, modes)
        self._hint = horizon_hint

    # -- constructors ------------------------------------------------------
    @classmethod
    def periodic(cls, graphs: Sequence[Graph], dwell: float) -> GraphSchedule:
        """``graphs[k % m]`` is active on ``[k·dwell, (k+1)·dwell)``."""
        graphs = _check_graphs(graphs)
        dwell = check_real("dwell", dwell, positive=True)
        m = len(graphs)

        def switches(horizon: float):
            _bounded(horizon, dwell)
            count = int(np.floor(horizon / dwell))
            times = dwell * np.arange(1, count + 1)
            times = times[times < horizon]
            return times, np.arange(times.size + 1) % m

        return cls(graphs, name=f"periodic(m={m}, dwell={dwell:g})", dwell_fn=switches,
                   horizon_hint=m * dwell)  # fmt: skip

    @classmethod
    def random(
        cls, graphs: Sequence[Graph], min_dwell: float, max_dwell: float, *, seed: int
    ) -> GraphSchedule:
        """Dwell times uniform in ``[min_dwell, max_dwell]``; at each switch the next
        graph is drawn uniformly from the others (so every switch changes the
        graph). Deterministic for a given ``seed``, and the same switches whatever the
        horizon asked for (the draws come in fixed blocks from two streams of the seed,
        vectorised: millions of switches take a fraction of a second)."""
        graphs = _check_graphs(graphs)
        lo = check_real("min_dwell", min_dwell, positive=True)
        hi = check_real("max_dwell", max_dwell, positive=True)
        if hi < lo:
            raise InputError(f"max_dwell must be >= min_dwell = {lo:g}, got {hi:g}")
        seed = check_int("seed", seed, minimum=0)
        m = len(graphs)

        def switches(horizon: float):
            _bounded(horizon, lo)
            dwells, steps = (
                np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)
            )
            first = int(steps.integers(m))
            times: list[np.ndarray] = []
            moves: list[np.ndarray] = []
            end = 0.0
            while end < horizon:
                block = end + np.cumsum(dwells.uniform(lo, hi, _BLOCK))
                times.append(block)
                moves.append(steps.integers(1, m, _BLOCK) if m > 1 else np.zeros(_BLOCK, int))
                end = float(block[-1])
            t = np.concatenate(times)
            keep = t < horizon
            modes = (first + np.concatenate([[0], np.cumsum(np.concatenate(moves)[keep])])) % m
            return t[keep], modes

        return cls(graphs, name=f"random(m={m}, dwell in [{lo:g}, {hi:g}], seed={seed})",
                   dwell_fn=switches, horizon_hint=10 * hi * m)  # fmt: skip

    # -- queries -------------------------------------------------------------
    @property
    def n_players(self) -> int:
        return self.graphs[0].n_players

    def switches(self, horizon: float) -> tuple[np.ndarray, np.ndarray]:
        """``(switch_times, modes)`` up to ``horizon``: ``modes[k]`` follows switch ``k``."""
        horizon = check_real("horizon", horizon, positive=True)
        return self._dwell_fn(horizon)

    def graph_at(self, t: float, *, horizon: float | None = None) -> Graph:
        """The graph active at time ``t``."""
        t = check_real("t", t, minimum=0.0)
        times, modes = self.switches(max(t, 0.0) + 1.0 if horizon is None else horizon)
        return self.graphs[int(modes[np.searchsorted(times, t, side="right")])]

    @property
    def each_connected(self) -> list[bool]:
        """Whether each graph is connected on its own."""
        return [g.is_connected for g in self.graphs]

    @property
    def union_connected(self) -> bool:
        """Whether the union of all the graphs is connected."""
        return Graph(sum(g.adjacency for g in self.graphs)).is_connected

    def is_jointly_connected(self, window: float, *, horizon: float | None = None) -> bool:
        """Whether every window ``[t, t + window)`` in ``[0, horizon]`` sees a connected union.

        The union over a window only changes when the window's start crosses a
        switching instant, so the windows that start at ``0`` and at each
        switch are the ones to check. ``horizon`` defaults to a stretch long
        enough to repeat the schedule (one period for a periodic schedule).
        """
        window = check_real("window", window, positive=True)
        horizon = (self._hint + window) if horizon is None else check_real(
            "horizon", horizon, positive=True)  # fmt: skip
        times, modes = self.switches(horizon + window)
        starts = np.concatenate([[0.0], times])
        for t in starts[starts + window <= horizon + 1e-12]:
            first = np.searchsorted(times, t, side="right")
            last = np.searchsorted(times, t + window, side="left")
            active = set(modes[first : last + 1].tolist())
            union = sum(self.graphs[m].adjacency for m in active)
            if not nx.is_connected(nx.from_numpy_array(union)):
                return False
        return True

    def operator(self, horizon: float, *, owner: Any = None) -> SwitchingOperator:
        """The JAX side up to ``horizon`` (see :class:`SwitchingOperator`); with ``owner``
        (``game.owner``) it carries where the anchoring weights sit, as
        :meth:`Graph.operator <nashseek.Graph.operator>` does."""
        times, modes = self.switches(horizon)
        union = cast(np.ndarray, sum(g.adjacency for g in self.graphs))  # (graphs: not empty)
        recv, send = np.nonzero(union)
        weights = np.stack([g.adjacency[recv, send] for g in self.graphs])
        anchor = None
        if owner is not None:
            anchor = AnchorPattern.build(send, recv, check_owner(owner, self.n_players))
        return SwitchingOperator(
            senders=jnp.asarray(send, dtype=jnp.int32),
            receivers=jnp.asarray(recv, dtype=jnp.int32),
            weights=jnp.asarray(weights),
            switch_times=jnp.asarray(times, dtype=jnp.float64),
            modes=jnp.asarray(modes, dtype=jnp.int32),
            n_players=self.n_players,
            anchor=anchor,
        )

    def __repr__(self) -> str:
        return f"GraphSchedule({self.name}, n_players={self.n_players})"
