"""An MPI runtime for sampled-data control: the players split over MPI ranks.

Each rank runs the closed loop's own period map, :meth:`~nashseek.ClosedLoop.sampled_step`,
on its view of the loop (:mod:`nashseek.runtime.partition`): its players' gradients, its
rows of the consensus, its neighbours' last broadcast rows. Between periods it sends, to
each neighbouring rank only, the rows ``z_j`` and actions ``x_j`` of its players that have
a neighbour there (a distributed law), or its players' actions to every other rank (a
centralized law, which needs every action: an allgather of point-to-point messages). So
any law whose parts have a sampled-data form runs here, a law of the user's own included.

:func:`run` is what every rank calls with a ``load`` function that builds its
:class:`MPIJob` (the caller validates: on every rank, before any message). One reduce
then makes every rank go on, or every rank stop with the message of the lowest rank that
found a problem. Every exchange is non-blocking and polled until a deadline: a rank that
fails or stops answering makes the ranks waiting on it print one line naming it and the
period, and abort the job (``MPI_Abort``); the job never hangs.

``mpi4py`` is imported only by :func:`run`.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..core.closed_loop import ClosedLoop
from ..core.sampled import count_periods
from ..core.state import State, within_bound
from ..domain.graph import Graph
from ..errors import InputError, NashseekError
from .partition import (
    RankCommunication,
    RankLayout,
    keep_own,
    own_part,
    partition,
    rank_loop,
    row_shapes,
)

__all__ = ["MPIJob", "MPIResult", "RankOutcome", "run", "partition", "FAULT_ENV", "STARTUP_S"]

#: Test hook: ``NASHSEEK_MPI_FAULT="RANK:PERIOD"`` makes rank RANK stop answering
#: (sleep) at the start of period PERIOD; ``"RANK:PERIOD:exit"`` makes its
#: process die there instead. Read only by :func:`_fault`.
FAULT_ENV = "NASHSEEK_MPI_FAULT"

_TAG_PERIOD, _TAG_RESULT = 17, 18

#: The first exchange also waits for every rank to have started (imported JAX,
#: loaded the file, compiled its period map), which takes seconds and differs
#: between ranks: it is allowed this much on top of the timeout.
STARTUP_S = 60.0


@dataclass(frozen=True, eq=False)
class MPIJob:
    """One sampled-data run of a closed loop, to be split over the ranks.

    ``loop`` and ``state0`` are the whole loop's (as :func:`~nashseek.simulate` builds
    them); ``graph`` the communication graph of a distributed law (None: centralized).
    """

    loop: ClosedLoop
    state0: State
    graph: Graph | None
    ts: np.ndarray
    period: float
    t1: float
    timeout: float = 30.0
    divergence_bound: float = 1e8
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.consensus:  # a layout a rank can split (before any message is sent)
            row_shapes(self.loop)

    @property
    def n_periods(self) -> int:
        return count_periods(0.0, self.t1, self.period)

    @property
    def consensus(self) -> bool:
        """Whether the ranks exchange rows with their neighbours (a distributed law)."""
        return self.graph is not None and self.loop.law.requires_graph


@dataclass(frozen=True)
class MPIResult:
    """What rank 0 collects: the whole trajectory at ``ts`` and how the run went."""

    x: np.ndarray
    v: np.ndarray
    diverged_at: float | None
    runtime: dict[str, Any]


@dataclass(frozen=True)
class RankOutcome:
    """What :func:`run` returns on a rank: its exit status, the message to print (on the
    lowest rank that found a problem) and, on rank 0, the result."""

    rank: int
    status: int
    error: str | None = None
    result: MPIResult | None = None


class _Timeout(Exception):
    pass


def _wait(pending: list[tuple[Any, int, str]], deadline: float, what: str) -> None:
    """Poll the requests until all complete; past the deadline raise :class:`_Timeout`."""
    spins = 0
    while pending:
        pending = [p for p in pending if not p[0].Test()]
        if not pending:
            return
        if time.monotonic() > deadline:
            silent = sorted({q for _, q, kind in pending if kind == "recv"})
            slow = sorted({q for _, q, kind in pending if kind == "send"})
            if silent:
                who = "rank" + ("s " if len(silent) > 1 else " ") + ", ".join(map(str, silent))
                raise _Timeout(f"no data from {who} for {what}")
            who = "rank" + ("s " if len(slow) > 1 else " ") + ", ".join(map(str, slow))
            raise _Timeout(f"{who} did not take the data of {what}")
        spins += 1
        if spins > 50:
            time.sleep(0.0002)  # do not spin the cores that the other ranks need


def _fault(rank: int) -> tuple[int, str] | None:
    """The period at which this rank is to fail, and how (test hook), or None."""
    who, _, rest = os.environ.get(FAULT_ENV, "").partition(":")
    when, _, how = rest.partition(":")
    if who.strip().isdigit() and when.strip().isdigit() and int(who) == rank:
        return int(when), how.strip() or "hang"
    return None


def run(
    load: Callable[[int], MPIJob],
    *,
    timeout: float,
    on_start: Callable[[MPIJob], None] | None = None,
    mpi: Any = None,
) -> RankOutcome:
    """Run the job that ``load(size)`` builds on this rank (see the module docstring).

    ``timeout`` bounds the agreement after loading (the job's own timeout bounds the
    periods); ``on_start(job)`` is called on rank 0 once every rank has loaded. Failures
    during the run abort the whole job with one line per rank that noticed; bad input
    returns status 2 with the message on the lowest rank that found it.

    ``mpi`` is the MPI module to run on: ``mpi4py.MPI`` (imported here) by default. Any
    object with the same names works (``COMM_WORLD``, the datatypes ``INT32_T``,
    ``INT64_T``, ``DOUBLE``, the operations ``MIN``, ``SUM`` and ``UNWEIGHTED``), and the
    communicator's non-blocking calls this module makes (``Iallreduce``, ``Ireduce``,
    ``Isend``, ``Irecv``, ``Create_dist_graph_adjacent``, ``Abort``): the test suite runs
    several ranks as threads of one process on such a stand-in.
    """
    MPI = mpi if mpi is not None else _mpi4py()
    if MPI is None:  # pragma: no cover - declared in the distributed extra
        return RankOutcome(0, 2, "--runtime mpi needs mpi4py: pip install 'nashseek[distributed]'")
    world = MPI.COMM_WORLD
    rank, size = world.Get_rank(), world.Get_size()
    start = time.perf_counter()
    job: MPIJob | None = None
    problem = None
    try:
        job = load(size)  # on every rank, before any message
    except NashseekError as err:
        problem = str(err)
    first = np.array([size if job is not None else rank], dtype=np.int32)
    lowest = np.zeros(1, dtype=np.int32)
    req = world.Iallreduce([first, MPI.INT32_T], [lowest, MPI.INT32_T], op=MPI.MIN)
    try:
        _wait([(req, 0, "recv")], time.monotonic() + timeout + STARTUP_S, "loading")
    except _Timeout:
        _abort(world, rank, "not every rank finished loading the experiment file")
    if job is None or int(lowest[0]) < size:
        return RankOutcome(rank, 2, problem if job is None and int(lowest[0]) == rank else None)
    period_k = [-1]  # the period this rank is in (-1: starting)
    if rank == 0 and on_start is not None:
        on_start(replace(job, info={**job.info, "ranks": size}))
    this: _Rank | None = None
    try:
        this = _Rank(job, MPI, world, rank, size)
        result = this.run(start, period_k)
    except _Timeout as err:
        _abort(world, rank, f"{err} within --mpi-timeout {job.timeout:g} s (a rank failed or "
               f"stopped answering{_slow_hint(this, job)})")  # fmt: skip
    except Exception as err:  # a failure on this rank: name it, and stop every rank
        k = period_k[0]
        when = "while starting" if k < 0 else f"at period {k} (t = {k * job.period:.6g})"
        _abort(world, rank, f"failed {when}: {type(err).__name__}: {err}")
    return RankOutcome(rank, 0, None, result)


def _mpi4py() -> Any:
    """``mpi4py.MPI``, or None where mpi4py is not installed."""
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - declared in the distributed extra
        return None
    return MPI


def _slow_hint(this: _Rank | None, job: MPIJob) -> str:
    """What to say of a timeout that healthy ranks could have caused: a period that takes
    longer to compute than the timeout (measured on this rank, compilation excluded)."""
    slowest = 0.0 if this is None else this.slowest
    if slowest <= 0.0:
        return "; or a period takes longer to compute than the timeout: raise --mpi-timeout"
    return (f"; or, if every rank is alive, a period takes longer to compute than the timeout: "
            f"this rank's slowest took {slowest:.3g} s; raise --mpi-timeout above it")  # fmt: skip


def _abort(world: Any, rank: int, message: str) -> None:
    print(f"nashseek: error: rank {rank}: {message}; aborting the job", file=sys.stderr,
          flush=True)  # fmt: skip
    world.Abort(1)


# -- one rank ----------------------------------------------------------------------------


def _heard(loop, s, halo, heard, heard_at):
    """The rank's loop and state with what arrived put in: the halo's rows and actions, or
    (with a network part) the halo's messages of this period."""
    if isinstance(loop.network, RankCommunication):
        return eqx.tree_at(lambda lp: lp.network.halo, loop, halo), s
    if halo is not None:
        loop = eqx.tree_at(lambda lp: lp.graph.halo, loop, halo)
    return loop, s._replace(x=s.x.at[heard_at].set(heard))


@eqx.filter_jit
def _decide(loop, s, t):
    """Which of the rank's players broadcast at the sample ``t``, and what (the network
    part's own rule, as the period map applies it)."""
    xm, _ = loop.measure(t, s)
    view = loop.graph
    message, _ = loop.network.part.broadcast(
        t, xm, s.gradient, s.network, view.pattern.owner, view.n_players
    )
    return message


@eqx.filter_jit
def _period(loop, s, start, halo, heard, heard_at, t, dt, bound, coords):
    """One period of this rank: the neighbours' rows and actions put in, the loop's own
    period map, every other coordinate held; and whether the rank's part is healthy."""
    loop, s = _heard(loop, s, halo, heard, heard_at)
    moved = loop.sampled_step(t, s, dt)._replace(hold={})
    moved = keep_own(moved, start, coords, loop.game.n)
    return moved, within_bound(own_part(moved, coords), bound)


@eqx.filter_jit
def _between(loop, s, halo, heard, heard_at, t, tau, coords):
    """The rank's plant at ``t + tau`` within the period (what is saved there)."""
    loop, s = _heard(loop, s, halo, heard, heard_at)
    moved = loop.sampled_step(t, s, tau)
    mine = np.asarray(coords, dtype=int)
    return moved.x[mine], moved.v[mine]


class _Rank:
    """Rank ``r``'s view of the loop, its exchange pattern and its period loop."""

    def __init__(self, job: MPIJob, MPI: Any, world: Any, rank: int, size: int):
        self.job, self.MPI, self.world, self.rank, self.size = job, MPI, world, rank, size
        game = job.loop.game
        self.parts = partition(job.graph if job.consensus else None, game.n_players, size)
        graph = job.graph if job.consensus else None
        # the broadcast states, by name, and the shape of one player's row of each (the
        # layout the gradient part declares; checked there)
        self.shapes = row_shapes(job.loop) if graph is not None else {}
        self.widths = {k: int(np.prod(shape)) for k, shape in self.shapes.items()}
        self.layout = layout = RankLayout.build(
            game, graph, self.parts, rank, sum(self.widths.values())
        )
        self.loop = rank_loop(job.loop, layout, graph, self.shapes)
        self.state = self.loop.initial_state(job.state0.x, job.state0.v)
        self.halo = self.loop.graph.halo if layout.rows else None  # type: ignore[union-attr]
        n = game.n
        blocks = [np.arange(n)[game.block(i)] for i in range(game.n_players)]
        self.rows = {i: k for k, i in enumerate(layout.own)}
        # the coordinates heard of, in the order they arrive (after each peer's rows)
        self.heard_at = np.concatenate(
            [blocks[j] for q in layout.peers for j in layout.recv_players[q]] or [[]]
        ).astype(np.int32)
        self.blocks = blocks
        self.send_sizes = layout.sizes(game, "send")
        self.recv_sizes = layout.sizes(game, "recv")
        self.slowest = 0.0  # seconds of the slowest period computed (after the first)
        # a network part: only what is triggered is sent (flags, then the broadcasts)
        self.net = isinstance(self.loop.network, RankCommunication)
        if self.net:
            self.halo = self.loop.network.halo  # type: ignore[attr-defined]
            flags = [len(layout.recv_players[q]) for q in layout.peers]
            self.recv_sizes = [f + size for f, size in zip(flags, self.recv_sizes, strict=True)]

    def pack(self, s: State) -> list[np.ndarray]:
        """What goes to each peer: the rows of the players it listens to, then their
        actions (a distributed law), or this rank's actions (a centralized law)."""
        layout, x = self.layout, np.asarray(s.x)
        out = []
        for q in layout.peers:
            players = layout.send_players[q]
            pieces = [self.own_rows(s.gradient, players)] if layout.rows else []
            pieces += [x[self.blocks[i]] for i in players]
            out.append(np.concatenate(pieces) if pieces else np.zeros(0))
        return out

    def own_rows(self, states: dict[str, Any], players: list[int]) -> np.ndarray:
        """The broadcast rows of the rank's ``players``, player by player (each player's
        rows of every broadcast state, in the order of the states)."""
        arrays = {k: np.asarray(states[k]) for k in self.shapes}
        return np.concatenate(
            [arrays[k][self.rows[i]].ravel() for i in players for k in self.shapes] or [[]]
        )

    def halo_rows(self, flat: np.ndarray) -> dict[str, Any]:
        """The halo's rows by state from their numbers, player by player (as
        :meth:`own_rows` packs them)."""
        per_player = flat.reshape(-1, self.layout.row_size)
        out, at = {}, 0
        for k, shape in self.shapes.items():
            w = self.widths[k]
            out[k] = jnp.asarray(per_player[:, at : at + w].reshape((-1, *shape)))
            at += w
        return out

    def unpack(self, buffers: list[np.ndarray]) -> tuple[Any, np.ndarray]:
        """The halo rows and the actions heard of, from what each peer sent."""
        layout = self.layout
        rows, actions = [], []
        for q, buf in zip(layout.peers, buffers, strict=True):
            k = len(layout.recv_players[q]) * layout.row_size if layout.rows else 0
            rows.append(buf[:k])
            actions.append(buf[k:])
        halo = self.halo_rows(np.concatenate(rows)) if layout.rows and rows else self.halo
        heard = np.concatenate(actions) if actions else np.zeros(0)
        return halo, heard

    def pack_fired(self, message: dict[str, Any]) -> list[np.ndarray]:
        """What goes to each peer with a network part: nothing where none of the players
        it listens to broadcast; else one flag per such player, then the row and action of
        each that did."""
        sent, x = np.asarray(message["sent"]), np.asarray(message["x"])
        out = []
        for q in self.layout.peers:
            players = self.layout.send_players[q]
            flags = np.array([sent[self.rows[i]] for i in players], dtype=float)
            pieces = [flags] + [np.concatenate([self.own_rows(message, [i]), x[self.blocks[i]]])
                                for i in players if sent[self.rows[i]]]  # fmt: skip
            out.append(np.concatenate(pieces) if flags.any() else np.zeros(0))
        return out

    def unpack_fired(self, buffers: list[np.ndarray]) -> dict[str, Any]:
        """The halo's messages of this period (a buffer still NaN at 0: nothing came)."""
        n, layout = self.job.loop.game.n, self.layout
        h, w = len(layout.halo), layout.row_size
        sent, x, rows = np.zeros(h, dtype=bool), np.zeros(n), np.zeros((h, w))
        at = 0
        for q, buf in zip(layout.peers, buffers, strict=True):
            players = layout.recv_players[q]
            if not np.isnan(buf[0]):
                pos = len(players)
                for k, j in enumerate(players):
                    if buf[k] > 0.5:
                        sent[at + k] = True
                        rows[at + k] = buf[pos : pos + w]
                        block = self.blocks[j]
                        x[block] = buf[pos + w : pos + w + block.size]
                        pos += w + block.size
            at += len(players)
        return {"sent": jnp.asarray(sent), "x": jnp.asarray(x), **self.halo_rows(rows.ravel())}

    def exchange_fired(self, topo: Any, s: State, k: int, counts: list[int]) -> dict[str, Any]:
        """Send this period's broadcasts of the rank's players to the peers that hear them,
        and receive theirs (non-blocking, polled)."""
        MPI, layout = self.MPI, self.layout
        message = _decide(self.loop, s, np.float64(k * self.job.period))
        buffers = [np.full(size, np.nan) for size in self.recv_sizes]
        pending = [
            (topo.Irecv([buf, MPI.DOUBLE], source=q, tag=_TAG_PERIOD), q, "recv")
            for q, buf in zip(layout.peers, buffers, strict=True)
        ]
        for q, out in zip(layout.peers, self.pack_fired(message), strict=True):
            pending.append((topo.Isend([out, MPI.DOUBLE], dest=q, tag=_TAG_PERIOD), q, "send"))
            counts[0 if out.size else 2] += 1
            counts[1] += out.nbytes
        allowed = self.job.timeout + (STARTUP_S if k == 0 else 0.0)
        _wait(pending, time.monotonic() + allowed, f"period {k} (t = {k * self.job.period:.6g})")
        return self.unpack_fired(buffers)

    def exchange(self, topo: Any, s: State, k: int, counts: list[int]) -> tuple[Any, np.ndarray]:
        """Send this rank's part to its peers and receive theirs (non-blocking, polled)."""
        MPI, layout = self.MPI, self.layout
        buffers = [np.empty(size) for size in self.recv_sizes]
        pending = [
            (topo.Irecv([buf, MPI.DOUBLE], source=q, tag=_TAG_PERIOD), q, "recv")
            for q, buf in zip(layout.peers, buffers, strict=True)
        ]
        for q, out in zip(layout.peers, self.pack(s), strict=True):
            pending.append((topo.Isend([out, MPI.DOUBLE], dest=q, tag=_TAG_PERIOD), q, "send"))
            counts[0] += 1
            counts[1] += out.nbytes
        allowed = self.job.timeout + (STARTUP_S if k == 0 else 0.0)  # period 0: every rank starts
        _wait(pending, time.monotonic() + allowed, f"period {k} (t = {k * self.job.period:.6g})")
        return self.unpack(buffers)

    def run(self, start: float, period_k: list[int]) -> MPIResult | None:
        job, MPI, layout = self.job, self.MPI, self.layout
        weights = layout.weights or MPI.UNWEIGHTED
        topo = self.world.Create_dist_graph_adjacent(
            layout.peers, layout.peers, sourceweights=weights, destweights=weights,
            reorder=False,
        )  # fmt: skip
        ts, period, n_periods = job.ts, job.period, job.n_periods
        kj = np.clip(np.floor(ts / period + 1e-9).astype(np.int64), 0, n_periods)
        tau = ts - kj * period
        X = np.empty((ts.size, layout.coords.size))
        V = np.empty_like(X)
        coords = tuple(int(c) for c in layout.coords)  # static: it shapes the program
        bound = np.float64(job.divergence_bound)
        s, start_state = self.state, self.state
        halo, heard = self.halo, np.asarray(s.x)[self.heard_at]
        first_bad = 0 if not bool(within_bound(own_part(s, coords), bound)) else n_periods + 1
        fault = _fault(self.rank)
        counts = [0, 0, 0, 0, 0]  # messages, bytes, empty messages, broadcasts, delivered
        clocks = [0.0, 0.0]  # seconds exchanging, computing
        setup_s = time.perf_counter() - start
        tick = time.perf_counter()
        j = 0
        # the rest of the horizon after the last whole period: a sample there acts (sends,
        # counts its broadcasts and deliveries), as in one process; a sample at t1 does not
        rest = np.float64(job.t1 - n_periods * period)
        acts = bool(rest > 1e-9 * period)
        for k in range(n_periods + 1):
            period_k[0] = k
            last = k == n_periods
            if fault is not None and k == fault[0]:  # the test hook
                if fault[1] == "exit":
                    os._exit(3)  # the process dies
                time.sleep(10 * job.timeout + 3600)  # this rank stops answering
            clock = time.perf_counter()
            # the last sample: only u, unless a network part sends there (within the horizon)
            if layout.peers and not (last and job.consensus and not (acts and self.net)):
                if self.net:
                    halo = self.exchange_fired(topo, s, k, counts)
                else:
                    halo, heard = self.exchange(topo, s, k, counts)
            clocks[0] += time.perf_counter() - clock
            clock = time.perf_counter()
            t = np.float64(k * period)  # an array: one compiled program for every t
            while j < ts.size and kj[j] == k:
                X[j], V[j] = _between(self.loop, s, halo, heard, self.heard_at, t,
                                      np.float64(tau[j]), coords)  # fmt: skip
                j += 1
            if last:
                if acts and self.net:  # what the last sample sends and delivers
                    s, _ = _period(self.loop, s, start_state, halo, heard, self.heard_at, t,
                                   rest, bound, coords)  # fmt: skip
                break
            s, ok = _period(self.loop, s, start_state, halo, heard, self.heard_at, t,
                            np.float64(period), bound, coords)  # fmt: skip
            if first_bad > n_periods and not bool(ok):
                first_bad = k + 1
            spent = time.perf_counter() - clock
            clocks[1] += spent
            if k > 0:  # (the first compiles)
                self.slowest = max(self.slowest, spent)
        period_k[0] = n_periods
        self.own_broadcasts = np.zeros(0)
        if self.net:
            self.own_broadcasts = np.asarray(s.network["broadcasts"], dtype=float)
            counts[3] = int(self.own_broadcasts.sum())
            counts[4] = int(s.network["delivered"])
        return self._collect(topo, X, V, first_bad, counts, clocks, time.perf_counter() - tick,
                             setup_s)  # fmt: skip

    def _collect(self, topo, X, V, first_bad, counts, clocks, wall, setup_s):
        """Every rank's trajectories to rank 0, and one reduce of the counters."""
        job, MPI, world, size = self.job, self.MPI, self.world, self.size
        deadline = time.monotonic() + job.timeout
        # the trajectories, the first bad period and (a network part) each player's
        # broadcasts
        mine = np.concatenate([X.ravel(), V.ravel(), [float(first_bad)], self.own_broadcasts])
        coords = [np.concatenate([self.blocks[i] for i in p]) for p in self.parts]
        extra = [1 + (len(p) if self.net else 0) for p in self.parts]
        if self.rank == 0:
            bufs = {q: np.empty(2 * job.ts.size * coords[q].size + extra[q])
                    for q in range(1, size)}  # fmt: skip
            pending = [(world.Irecv([bufs[q], MPI.DOUBLE], source=q, tag=_TAG_RESULT), q, "recv")
                       for q in bufs]  # fmt: skip
            _wait(pending, deadline, "the results")
        else:
            req = world.Isend([mine, MPI.DOUBLE], dest=0, tag=_TAG_RESULT)
            _wait([(req, 0, "send")], deadline, "the results")
        totals = np.array([*counts, round(1e6 * clocks[0]), round(1e6 * clocks[1])], np.int64)
        total = np.zeros(totals.size, dtype=np.int64)
        req = world.Ireduce([totals, MPI.INT64_T], [total, MPI.INT64_T], op=MPI.SUM, root=0)
        try:
            _wait([(req, 0, "recv")], deadline, "the count of messages")
        except _Timeout:
            raise _Timeout("the final reduce of the message counts did not complete") from None
        topo.Free()
        if self.rank != 0:
            return None
        n = job.loop.game.n
        T = job.ts.size
        x_all, v_all = np.empty((T, n)), np.empty((T, n))
        worst = first_bad
        per_player = np.zeros(job.loop.game.n_players, dtype=np.int64)
        for q in range(size):
            data, w = (mine if q == 0 else bufs[q]), coords[q].size
            x_all[:, coords[q]] = data[: T * w].reshape(T, w)
            v_all[:, coords[q]] = data[T * w : 2 * T * w].reshape(T, w)
            worst = min(worst, int(data[2 * T * w]))
            if self.net:
                per_player[self.parts[q]] = np.rint(data[2 * T * w + 1 :]).astype(np.int64)
        runtime = self._runtime(total, wall, setup_s)
        if self.net:
            runtime["per_player"] = per_player.tolist()
        return MPIResult(
            x_all, v_all, None if worst > job.n_periods else worst * job.period, runtime
        )

    def _runtime(self, total: np.ndarray, wall: float, setup_s: float) -> dict[str, Any]:
        job, size = self.job, self.size
        return {
            "kind": "mpi",
            "ranks": size,
            "messages": int(total[0]),
            "bytes": int(total[1]),
            "wall_s": wall,
            "setup_s": setup_s,
            "partition": [list(map(int, p)) for p in self.parts],
            "exchange": "neighbourhood" if job.consensus else "allgather",
            "periods": job.n_periods,
            "exchanges": (job.n_periods if job.consensus else job.n_periods + 1)
            if size > 1
            else 0,
            "cross_edges": _cross_edges(job, self.parts),
            "timeout_s": job.timeout,
            # mean over the ranks of the time spent exchanging (posting and waiting) and
            # computing (the compiled period map and its result)
            "exchange_s_per_rank": float(total[5]) / 1e6 / size,
            "compute_s_per_rank": float(total[6]) / 1e6 / size,
            **(
                {
                    # messages with no broadcast in them (they keep the ranks in step)
                    "empty_messages": int(total[2]),
                    "broadcasts": int(total[3]),
                    "delivered": int(total[4]),
                }
                if self.net
                else {}
            ),
        }


def _cross_edges(job: MPIJob, parts: list[list[int]]) -> int:
    if job.graph is None or not job.consensus:
        return 0
    where = {i: q for q, p in enumerate(parts) for i in p}
    return sum(1 for i, j in job.graph.edges if where[i] != where[j])


def check_ranks(job: MPIJob, size: int, source: str) -> None:
    """Refuse more ranks than players (one player per rank at most)."""
    n = job.loop.game.n_players
    if size > n:
        raise InputError(
            f"{source}: --runtime mpi with {size} ranks, but the game has {n} players: run at "
            f"most one rank per player (mpiexec -n {n} or fewer)"
        )
