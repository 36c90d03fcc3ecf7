"""Communication: how the distributed laws' broadcasts reach the neighbours.

In sampled-data control (``ns.simulate(..., sample_period=)``) each player of a
distributed law (eqs. dd2-dd3, Y1-Y3) sends its neighbours its position ``x_i`` and
its estimate ``z_i`` at every sample. A network part says what the neighbours hold
instead; the closed loop asks it at every sample (:meth:`AbstractNetwork.exchange`)
and the consensus reads what it returns, through the same topology methods it uses
on a perfect network. Nothing else of the loop changes.

- :class:`PerfectNetwork` (the default): every player hears every neighbour's current
  values at every sample. No state.
- :class:`Communication`: broadcasts decided by a trigger (:class:`Periodic`, or the
  periodic event-triggered rule :class:`EventTrigger`), messages that arrive
  ``delay`` periods late, that are lost on each link with probability ``loss``, and
  values rounded to multiples of ``quantum``. Seeded and deterministic.

A player always uses its *own* current position and estimate (it has them); only what
it hears of its neighbours is old, late, lost or rounded.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import as_key, check_int, check_real
from ..domain.topology import AbstractTopology, AnchorPattern, GraphOperator, incoming_sum
from ..errors import InputError

__all__ = [
    "AbstractNetwork",
    "PerfectNetwork",
    "Communication",
    "AbstractTrigger",
    "Periodic",
    "EventTrigger",
    "HeardGraph",
]


# -- triggers ----------------------------------------------------------------------------


class AbstractTrigger(eqx.Module):
    """When a player broadcasts. Implement :meth:`fires`.

    Triggers are checked at the samples ``t_k = t0 + k h`` only (periodic
    event-triggered control), so two broadcasts of one player are at least ``h``
    apart: no Zeno behaviour. ``period`` is ``h`` (None: the run's
    ``sample_period``, or the default of :func:`~nashseek.simulate`).
    """

    period: float | None = eqx.field(static=True, default=None, kw_only=True)

    @abc.abstractmethod
    def fires(self, t: Any, gap: jax.Array) -> jax.Array:
        """Which players broadcast at the check ``t``: a boolean array ``(N,)``.

        ``gap[i] = ‖(x_i, z_i) - (x̂_i, ẑ_i)‖∞``, how far player ``i``'s current
        position and estimate are from what it last broadcast.
        """

    def _check_period(self) -> None:
        if self.period is not None:
            check_real("trigger.period", self.period, positive=True)


class Periodic(AbstractTrigger):
    """Every player broadcasts at every check: plain sampled-data communication."""

    def __init__(self, *, period: float | None = None):
        self.period = period
        self._check_period()

    def fires(self, t, gap):
        return jnp.ones(gap.shape, dtype=bool)


class EventTrigger(AbstractTrigger):
    """Broadcast when ``‖(x_i, z_i) - (x̂_i, ẑ_i)‖∞ >= c0 + c1 e^{-rate t}``.

    ``(x̂_i, ẑ_i)`` is what player ``i`` last broadcast. ``c0`` sets the floor of
    the final error (zero: exact convergence); ``c1`` the threshold at the start, in
    the units of the positions; ``rate`` how fast it shrinks, chosen below the
    slowest rate of the closed loop so that the threshold never binds the
    convergence (see docs/communication.md). Every player broadcasts at the first
    check. Checks are every ``period`` (default: the run's sample period, itself by
    default half of :func:`~nashseek.analysis.max_sample_period`).

    A law whose players evaluate their gradient at their own *measured* action
    (``self_estimate="measured"``) needs far fewer broadcasts under a trigger than the
    paper's (dd2), where a player's own action comes back to it through the network
    (docs/communication.md measures both).
    """

    c0: jax.Array
    c1: jax.Array
    rate: jax.Array

    def __init__(
        self,
        c0: float = 0.0,
        c1: float = 0.05,
        rate: float = 0.4,
        *,
        period: float | None = None,
    ):
        self.c0 = jnp.asarray(check_real("trigger c0", c0, minimum=0.0))
        self.c1 = jnp.asarray(check_real("trigger c1", c1, minimum=0.0))
        self.rate = jnp.asarray(check_real("trigger rate", rate, minimum=0.0))
        if float(self.c0) == 0.0 and float(self.c1) == 0.0:
            raise InputError(
                "trigger: c0 and c1 are both zero, so every change triggers a broadcast at "
                "every check; use ns.Periodic() for that, or give c0 > 0 or c1 > 0"
            )
        self.period = period
        self._check_period()

    def threshold(self, t: Any) -> jax.Array:
        """``c0 + c1 e^{-rate t}``."""
        return self.c0 + self.c1 * jnp.exp(-self.rate * t)

    def fires(self, t, gap):
        return gap >= self.threshold(t)


# -- networks ----------------------------------------------------------------------------


class AbstractNetwork(eqx.Module):
    """What each player holds of its neighbours' broadcasts in sampled-data control.

    Implement :meth:`init` and :meth:`exchange`; override :meth:`record` to have
    ``solve`` keep one array per period (the broadcasts), and :meth:`counts` for the
    communication a result reports.
    """

    #: whether the part changes what is heard (False: the loop runs as without it)
    communicates: bool = eqx.field(static=True, default=True, kw_only=True)

    @abc.abstractmethod
    def init(self, x0: jax.Array, rows: dict[str, jax.Array], graph: Any) -> dict[str, Any]:
        """The network's state at the start, from the initial positions and the
        gradient part's rows (``z``, one per player)."""

    @abc.abstractmethod
    def exchange(
        self, t: Any, x: jax.Array, rows: dict[str, jax.Array], state: dict[str, Any], graph: Any
    ) -> tuple[Any, dict[str, Any]]:
        """One sample: the topology the consensus reads (the graph, or a view of what is
        heard, :class:`HeardGraph`) and the network's next state.

        ``x`` are the measured positions, ``rows`` the gradient part's current rows and
        ``graph`` the operator in force at ``t``.
        """

    def record(self, state: dict[str, Any]) -> jax.Array | None:
        """What ``solve`` keeps per period (None: nothing)."""
        return None

    def counts(self, state: dict[str, Any]) -> dict[str, Any]:
        """Communication totals of a final state: ``broadcasts`` (per player) and
        ``delivered`` (point-to-point messages that arrived); empty if not counted."""
        return {}

    @property
    def random(self) -> bool:
        """Whether the part draws random numbers (so that a seed matters)."""
        return False

    def with_key(self, key: jax.Array) -> AbstractNetwork:
        """The part with its random draws seeded by ``key`` (a ``jax.random`` key, perhaps
        traced: each member of a batch gets its own). A part that draws nothing returns
        itself."""
        return self


class PerfectNetwork(AbstractNetwork):
    """Every player hears its neighbours' current values at every sample (no state)."""

    def __init__(self):
        self.communicates = False

    def init(self, x0, rows, graph):
        return {}

    def exchange(self, t, x, rows, state, graph):
        return graph, state


#: The finest quantum: ``a / quantum`` of a value ``a`` of order 1e-16 or more stays finite,
#: and a float64 holds no step finer than ``tiny * 2**53`` apart from subnormals.
SMALLEST_QUANTUM = float(np.finfo(np.float64).tiny) * 2.0**53


class Communication(AbstractNetwork):
    """Triggered broadcasts over links with delay, loss and quantisation.

    At each sample ``k``:

    1. player ``i`` compares its measured position and estimate with what it last
       broadcast; if ``trigger`` fires (always at ``k = 0``) it broadcasts them,
       rounded to multiples of ``quantum``;
    2. the broadcasts of sample ``k - delay`` arrive; each message on each link
       (receiver ``i``, sender ``j``) is lost with probability ``loss``, drawn from
       the seed ``key`` and ``k`` only, so the same seed loses the same messages;
    3. each receiver keeps, per neighbour, the last value that arrived (before the
       first arrival: the neighbour's initial values).

    Parameters
    ----------
    trigger
        An :class:`AbstractTrigger` (default :class:`Periodic`).
    delay
        Messages arrive this many sample periods late (an integer ``>= 0``).
    loss
        The probability in ``[0, 1)`` that a message on a link is lost.
    quantum
        Broadcast values are rounded to multiples of it (None: exact).
    key
        The seed (an integer) or ``jax.random`` key of the losses.
    """

    trigger: AbstractTrigger
    loss: jax.Array
    quantum: jax.Array | None
    key_data: jax.Array
    delay: int = eqx.field(static=True, default=0)

    def __init__(
        self,
        trigger: AbstractTrigger | None = None,
        *,
        delay: int = 0,
        loss: float = 0.0,
        quantum: float | None = None,
        key: Any = 0,
    ):
        trigger = Periodic() if trigger is None else trigger
        if not isinstance(trigger, AbstractTrigger):
            raise InputError(
                "trigger must be a trigger such as ns.EventTrigger(c0=..., c1=..., rate=...) "
                f"or ns.Periodic(), got {type(trigger).__name__}"
            )
        self.trigger = trigger
        self.delay = check_int("delay", delay, minimum=0)
        p = check_real("loss", loss, minimum=0.0)
        if not p < 1.0:
            raise InputError(
                f"loss must be a probability in [0, 1) (1 loses every message), got {p:g}"
            )
        self.loss = jnp.asarray(p)
        if quantum is not None:
            quantum = check_real("quantum", quantum, positive=True)
            if quantum < SMALLEST_QUANTUM:
                raise InputError(
                    f"quantum = {quantum:g} is below {SMALLEST_QUANTUM:.3g}: a value over it "
                    "overflows a float, and no value is that fine; leave quantum unset "
                    "(None) to send exact values"
                )
        self.quantum = None if quantum is None else jnp.asarray(quantum)
        self.key_data = jax.random.key_data(as_key("key", key))
        self.communicates = True

    def _round(self, a: jax.Array) -> jax.Array:
        return a if self.quantum is None else self.quantum * jnp.round(a / self.quantum)

    @property
    def random(self) -> bool:
        """Whether messages can be lost (``loss > 0``)."""
        return bool(self.loss > 0)

    def with_key(self, key):
        return eqx.tree_at(lambda c: c.key_data, self, jax.random.key_data(key))

    def init(self, x0, rows, graph, sender_rows=None):
        """The state at the start. ``sender_rows`` are the rows of every sender of
        ``graph`` (default ``rows``: every player sends; a rank's view adds its halo's)."""
        pattern = anchor_pattern(graph)
        last = {"x": self._round(x0), **{k: self._round(v) for k, v in rows.items()}}
        everyone = {
            k: self._round(v) for k, v in (rows if sender_rows is None else sender_rows).items()
        }
        n_senders = next(iter(everyone.values())).shape[0] if everyone else graph.n_players
        state: dict[str, Any] = {
            "k": jnp.asarray(0, dtype=jnp.int64),
            "sent": jnp.zeros(graph.n_players, dtype=jnp.int32),
            "broadcasts": jnp.zeros(graph.n_players, dtype=jnp.int64),
            "delivered": jnp.asarray(0, dtype=jnp.int64),
            "last": last,
            "heard": {
                "x": last["x"][pattern.cols],
                **{k: v[graph.senders] for k, v in everyone.items()},
            },
        }
        if self.delay > 0:
            message = {"sent": jnp.zeros(n_senders, dtype=bool), "x": last["x"], **everyone}
            state["queue"] = jax.tree_util.tree_map(
                lambda a: jnp.broadcast_to(a, (self.delay,) + a.shape), message
            )
        return state

    def exchange(self, t, x, rows, state, graph):
        pattern = anchor_pattern(graph)
        message, state = self.broadcast(t, x, rows, state, pattern.owner, graph.n_players)
        return self.deliver(message, state, graph)

    def broadcast(
        self,
        t: Any,
        x: jax.Array,
        rows: dict[str, jax.Array],
        state: dict[str, Any],
        owner: Any,
        n_players: int,
    ) -> tuple[dict[str, jax.Array], dict[str, Any]]:
        """The senders' half of a sample: who broadcasts and what (step 1).

        ``owner[c]`` is the row (player) of coordinate ``c``; coordinates of rows at or
        beyond ``n_players`` (other ranks' players) are not this part's. Returns the
        message (``sent`` flags and the last broadcast ``x`` and rows) and the state with
        the senders' memory updated.
        """
        owner = jnp.asarray(owner)
        last = state["last"]
        gap = jax.ops.segment_max(jnp.abs(x - last["x"]), owner, num_segments=n_players)
        for name, r in rows.items():
            row_gap = jnp.abs(r - last[name]).reshape(n_players, -1).max(axis=1)
            gap = jnp.maximum(gap, row_gap)
        fire = self.trigger.fires(t, gap) | (state["k"] == 0)
        mine = (owner >= 0) & (owner < n_players)
        at = jnp.where(mine, owner, 0)
        last = {
            "x": jnp.where(mine & fire[at], self._round(x), last["x"]),
            **{
                name: jnp.where(_rows(fire, r), self._round(r), last[name])
                for name, r in rows.items()
            },
        }
        state = {
            **state,
            "sent": fire.astype(jnp.int32),
            "broadcasts": state["broadcasts"] + fire,
            "last": last,
        }
        return {"sent": fire, **last}, state

    def deliver(
        self,
        message: dict[str, jax.Array],
        state: dict[str, Any],
        graph: Any,
        edge_ids: jax.Array | None = None,
        n_edges: int | None = None,
    ) -> tuple[HeardGraph, dict[str, Any]]:
        """The links' half of a sample: the messages of ``delay`` samples ago arrive, each
        lost with probability ``loss``, and every receiver keeps what arrived (steps 2-4).

        ``message`` has one entry per sender of ``graph`` (its ``senders`` index it);
        ``edge_ids`` are the graph's edges' indices among the ``n_edges`` of the whole
        graph (a rank's view passes its own), for the loss draws.
        """
        pattern = anchor_pattern(graph)
        rows = [name for name in state["heard"] if name != "x"]
        out = dict(state)
        if self.delay > 0:
            queue = state["queue"]
            arriving = jax.tree_util.tree_map(lambda q: q[0], queue)
            out["queue"] = jax.tree_util.tree_map(
                lambda q, m: jnp.concatenate([q[1:], m[None]]), queue, message
            )
        else:
            arriving = message
        n_all = graph.senders.shape[0] if n_edges is None else n_edges
        draw = jax.random.uniform(
            jax.random.fold_in(jax.random.wrap_key_data(self.key_data), state["k"]),
            (n_all,),
            dtype=jnp.float64,
        )
        if edge_ids is not None:
            draw = draw[edge_ids]
        # a message travels on a link of the graph in force (a schedule's union edges
        # carry weight zero where their graph lacks them)
        up = graph.weights != 0
        got = arriving["sent"][graph.senders] & up & (draw >= self.loss)
        heard = state["heard"]
        new_heard = {
            "x": jnp.where(got[pattern.edges], arriving["x"][pattern.cols], heard["x"]),
            **{
                name: jnp.where(
                    _rows(got, heard[name]), arriving[name][graph.senders], heard[name]
                )
                for name in rows
            },
        }
        out.update(k=state["k"] + 1, delivered=state["delivered"] + jnp.sum(got), heard=new_heard)
        return HeardGraph(graph, {n: new_heard[n] for n in rows}, new_heard["x"]), out

    def record(self, state):
        return state["sent"].astype(jnp.int8)

    def counts(self, state):
        return {"broadcasts": state["broadcasts"], "delivered": state["delivered"]}


def _rows(flags: jax.Array, like: jax.Array) -> jax.Array:
    """``flags`` (one per row) shaped to select whole rows of ``like``."""
    return flags.reshape(flags.shape + (1,) * (like.ndim - 1))


def anchor_pattern(graph: Any) -> AnchorPattern:
    """The :class:`~nashseek.domain.topology.AnchorPattern` of a graph operator or of a
    rank's view (its ``pattern``)."""
    pattern = getattr(graph, "pattern", None) or getattr(graph, "anchor", None)
    if not isinstance(pattern, AnchorPattern):
        raise InputError(
            "network: the graph operator has no anchor pattern; build the loop with "
            "ns.closed_loop (it builds the operator for the game's owners)"
        )
    return pattern


class HeardGraph(AbstractTopology):
    """The graph as the players hear it: per link, the last rows and actions that arrived.

    ``rows[name][e]`` is what receiver ``receivers[e]`` holds of sender ``senders[e]``'s
    row ``name``; ``actions[p]`` what receiver ``anchor.rows[p]`` holds of coordinate
    ``anchor.cols[p]`` (owned by the sender of edge ``anchor.edges[p]``).
    """

    graph: GraphOperator
    rows: dict[str, jax.Array]
    actions: jax.Array
    n_players: int = eqx.field(static=True)

    def __init__(self, graph: GraphOperator, rows: dict[str, jax.Array], actions: jax.Array):
        self.graph = graph
        self.rows = rows
        self.actions = actions
        self.n_players = graph.n_players

    def at(self, t: Any) -> HeardGraph:  # type: ignore[override]  # a view, not a GraphOperator
        return self

    @property
    def degree(self) -> jax.Array:
        return self.graph.degree

    def anchor_weights(self, owner: np.ndarray) -> jax.Array:
        return self.graph.anchor_weights(owner)

    def anchor_apply(self, owner: np.ndarray, D: jax.Array) -> jax.Array:
        return self.graph.anchor_apply(owner, D)

    def neighbour_sum(self, Z: jax.Array, name: str) -> jax.Array:
        """``Σ_j a_ij ẑ_j``: the rows ``name`` heard from the neighbours, weighted."""
        return incoming_sum(self.graph, self.rows[name])

    def heard_actions(self, owner: np.ndarray, x: jax.Array) -> jax.Array:
        """``(N, n)``: entry ``(i, c)`` is what player ``i`` holds of coordinate ``c``
        where ``owner(c)`` is its neighbour (``x_c`` elsewhere, where it has no weight)."""
        pattern = anchor_pattern(self.graph)
        base = jnp.broadcast_to(x, (self.n_players, x.shape[0]))
        return base.at[pattern.rows, pattern.cols].set(self.actions)

    def laplacian_apply(self, Z: jax.Array) -> jax.Array:
        if len(self.rows) != 1:
            raise InputError(
                "HeardGraph.laplacian_apply: a part with several row states must call "
                "neighbour_sum(Z, name) to say which heard rows it reads"
            )
        (heard,) = self.rows.values()
        return _deg(self.graph, Z) * Z - incoming_sum(self.graph, heard)


def _deg(graph: Any, Z: jax.Array) -> jax.Array:
    return graph.degree.reshape((-1,) + (1,) * (Z.ndim - 1))
