"""An MPI runtime for sampled-data control: players split over MPI ranks.

::

    mpiexec -n R nashseek run EXPERIMENT.toml --runtime mpi [--out DIR] [--mpi-timeout S]

The experiment must be sampled-data (``[run] sample_period = Ts``) and a
single run (no ``[sweep]``). Every rank loads and validates the whole file
before any message is sent; then one reduce makes every rank go on, or every
rank stop with exit status 2 and one line (from the lowest rank that found
the problem: rank 0 when all read the same file).

**Partition.** The players are split over the ``R`` ranks (``1 <= R <= N``)
by :func:`partition`: for a distributed law, recursive bisection of the
communication graph, each cut started from breadth-first order and refined by
Kernighan-Lin (:func:`networkx.algorithms.community.kernighan_lin_bisection`),
so that graph neighbours stay on one rank; for a centralized law (every
player needs every action) a contiguous split of the player indices.

**What a rank holds.** Only its own players: their plant states ``x_i, v_i``,
their estimator states (the observer's ``x̄_i, v̄_i`` or the filter's ``x̂_i``
on their own coordinates, the consensus estimate rows ``z_i``), and their own
gradients, evaluated with :meth:`~nashseek.AbstractGame.own_gradient` (no
other player's cost is evaluated).

**One period** ``[t_k, t_k + Ts)``, exactly as
:meth:`~nashseek.ClosedLoop.sampled_step` in one process: every player samples
``x_i``, computes ``u_i = -k1 (∂f_i/∂x_i(ξ_i) + ŵ_i)`` and holds it; the plant
moves by the exact double-integrator step, the estimators by their exact
zero-order hold. For the distributed laws the consensus step of player ``i``
reads its graph neighbours' last broadcast estimate rows ``z_j`` and their
actions ``x_j`` (the anchor term ``a_ij (z_ij - x_j)``), so before each
period every rank sends, to each *neighbouring rank* only, the rows ``z_j``
and actions ``x_j`` of its players that have a neighbour there (one message
per neighbouring rank; the rank-level neighbourhood is an MPI distributed
graph topology, :meth:`mpi4py.MPI.Comm.Create_dist_graph_adjacent`). The
centralized laws (observer, filter, velocity feedback) evaluate
``∂f_i/∂x_i(x)`` at the whole action profile, so each period is an allgather
of ``x`` (every rank sends its players' actions to every other rank), made of
point-to-point messages rather than ``MPI_Allgather``: a collective that never
completes cannot say which rank stopped answering, and these messages can.

**Faults.** Every exchange is non-blocking (``Isend``/``Irecv``) and polled
until a deadline (``--mpi-timeout``, 30 s by default; the first period also
allows :data:`STARTUP_S` for the ranks to start): a rank that fails or stops
answering makes the ranks waiting on it print one line naming it and the
period, and abort the job (``MPI_Abort``); the job never hangs. A Python
error on a rank is reported likewise, with the rank and the period. A rank
whose process dies is noticed by ``mpiexec`` itself, which by default kills
the others at once; launched as ``mpiexec -disable-auto-cleanup`` (MPICH),
the survivors name the dead rank and its period within the timeout.

**Output.** Rank 0 collects the trajectories (once, at the end) and writes
what ``nashseek run`` writes (:func:`~nashseek.experiments.config.save`),
with ``summary.json`` gaining a ``runtime`` block: ``{"kind": "mpi", "ranks",
"messages", "bytes", "wall_s", "partition", ...}``, the messages and bytes
counted on each rank and summed by one reduce. The numbers equal the
single-process ``nashseek run`` of the same experiment (to rounding, 1e-12),
for every ``R``.

``mpi4py`` is imported only by :func:`main`.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np

from .. import __version__
from .._validation import check_output_dir
from ..domain.equilibrium import nash_equilibrium
from ..domain.graph import Graph
from ..errors import InputError, NashseekError
from ..laws import ConsensusEstimate, FullInformation, HighPassFilter, MeasuredVelocity, Observer
from ..models.actuator import IdealActuator
from . import config

__all__ = ["main", "partition", "FAULT_ENV"]

#: Test hook: ``NASHSEEK_MPI_FAULT="RANK:PERIOD"`` makes rank RANK stop answering
#: (sleep) at the start of period PERIOD; ``"RANK:PERIOD:exit"`` makes its
#: process die there instead. Read only by :func:`_fault`.
FAULT_ENV = "NASHSEEK_MPI_FAULT"

#: The divergence bound of :func:`nashseek.simulate` (its default).
_BOUND = 1e8

_TAG_PERIOD, _TAG_RESULT = 17, 18

#: The first exchange also waits for every rank to have started (imported JAX,
#: loaded the file, compiled its period map), which takes seconds and differs
#: between ranks: it is allowed this much on top of ``--mpi-timeout``.
STARTUP_S = 60.0


# -- the partition -------------------------------------------------------------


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


# -- loading (every rank, before any message) ------------------------------------


@dataclass
class _Job:
    source: str
    experiment: config.Experiment
    point: Any  # config._Point
    ts: np.ndarray
    period: float
    n_periods: int
    parts: list[list[int]]
    consensus: bool
    out: Path
    timeout: float
    dpi: int
    notes: list[str]


def _load(args: argparse.Namespace, size: int) -> _Job:
    """Every check: the file, sample_period, no sweep, the law's parts, 1 <= R <= N."""
    source = os.fspath(args.experiment)
    experiment = config.load(source)
    if experiment.sweep:
        raise InputError(
            f"{source}: sweep: --runtime mpi runs one experiment, not a sweep; remove "
            "[sweep] (a sweep runs on a cluster with --scheduler)"
        )
    cfg = experiment.run
    if cfg.sample_period is None:
        raise InputError(
            f"{source}: run.sample_period: required with --runtime mpi (it runs sampled-data "
            "control, one exchange per period); add e.g. sample_period = 0.005 to [run]"
        )
    out = args.out
    if out is None:
        out = check_output_dir("--out", f"nashseek-run-{Path(source).stem}")
    plan = config.plan_for(experiment, source)  # what load built and checked
    point = plan.points[0]
    game, law = point.game, point.law
    gi, ve = law.gradient_info, law.velocity_estimate
    if not isinstance(gi, ConsensusEstimate | FullInformation) or not isinstance(
        ve, Observer | HighPassFilter | MeasuredVelocity
    ):
        raise InputError(  # pragma: no cover - the TOML laws are all of these
            f"{source}: law.name: --runtime mpi runs the named laws only, not "
            f"{type(gi).__name__} with {type(ve).__name__}"
        )
    n = game.n_players
    if size > n:
        raise InputError(
            f"{source}: --runtime mpi with {size} ranks, but the game has {n} players: run at "
            f"most one rank per player (mpiexec -n {n} or fewer)"
        )
    consensus = isinstance(gi, ConsensusEstimate)
    parts = partition(point.graph if consensus else None, n, size)
    period = float(cfg.sample_period)
    n_periods = int(np.floor(cfg.t1 / period + 1e-9))
    if n_periods < 1:
        raise InputError(
            f"{source}: run.sample_period: {period:g} is longer than t1 = {cfg.t1:g}: "
            "there is no period to run"
        )
    ts = np.linspace(0.0, cfg.t1, cfg.samples)
    return _Job(
        source,
        plan.experiment,
        point,
        ts,
        period,
        n_periods,
        parts,
        consensus,
        Path(out),
        float(args.mpi_timeout),
        int(getattr(args, "dpi", 200)),
        list(plan.notes),
    )


def _fault(rank: int) -> tuple[int, str] | None:
    """The period at which this rank is to fail, and how (test hook), or None."""
    who, _, rest = os.environ.get(FAULT_ENV, "").partition(":")
    when, _, how = rest.partition(":")
    if who.strip().isdigit() and when.strip().isdigit() and int(who) == rank:
        return int(when), how.strip() or "hang"
    return None


# -- one rank ----------------------------------------------------------------------


class _Rank:
    """Rank ``r``'s players, its exchange pattern and its compiled period map."""

    def __init__(self, job: _Job, rank: int):
        point = job.point
        game, law = point.game, point.law
        self.job, self.rank = job, rank
        parts = job.parts
        self.own = own = parts[rank]
        owner_rank = np.empty(game.n_players, dtype=int)
        for q, part in enumerate(parts):
            owner_rank[part] = q
        n = game.n
        blocks = [np.arange(n)[game.block(i)] for i in range(game.n_players)]
        self.coords = np.concatenate([blocks[i] for i in own])
        gi, ve = law.gradient_info, law.velocity_estimate
        if job.consensus:
            A = point.graph.adjacency
            # the players of each neighbouring rank that a player here listens to, and back
            send: dict[int, list[int]] = {}
            recv: dict[int, list[int]] = {}
            for i in own:
                for j in map(int, np.flatnonzero(A[i])):
                    q = int(owner_rank[j])
                    if q != rank:
                        send.setdefault(q, []).append(i)
                        recv.setdefault(q, []).append(int(j))
            self.peers = sorted(send)
            self.send_players = {q: sorted(set(send[q])) for q in self.peers}
            self.recv_players = {q: sorted(set(recv[q])) for q in self.peers}
            self.weights = [int(np.count_nonzero(A[np.ix_(own, parts[q])])) for q in self.peers]
            self.cross_edges = sum(self.weights)
            halo = [j for q in self.peers for j in self.recv_players[q]]
        else:
            self.peers = [q for q in range(len(parts)) if q != rank]
            self.send_players = {q: list(own) for q in self.peers}
            self.recv_players = {q: list(parts[q]) for q in self.peers}
            self.weights = [len(own) * len(parts[q]) for q in self.peers]
            self.cross_edges = 0
            halo = [j for q in self.peers for j in parts[q]]
        row = {i: k for k, i in enumerate(own)}
        row.update({j: len(own) + k for k, j in enumerate(halo)})
        local = {int(c): k for k, c in enumerate(self.coords)}

        # the flat layouts: what goes to / comes from each peer
        zsize = n if job.consensus else 0
        self.send_sizes = [
            sum(zsize + game.dims[i] for i in self.send_players[q]) for q in self.peers
        ]
        self.recv_sizes = [
            sum(zsize + game.dims[j] for j in self.recv_players[q]) for q in self.peers
        ]
        m = len(own)
        # to each peer: the rows of z of the players it listens to, then their actions
        send_rows = [np.array([row[i] for i in self.send_players[q]]) for q in self.peers]
        send_x = [
            np.array([local[int(c)] for i in self.send_players[q] for c in blocks[i]])
            for q in self.peers
        ]
        z_take, x_take, x_coords = [], [], []  # into the flat received buffer
        offset = 0
        for q in self.peers:
            ps = self.recv_players[q]
            if job.consensus:
                z_take.append(offset + np.arange(len(ps) * n))
                offset += len(ps) * n
            for j in ps:
                x_take.append(offset + np.arange(game.dims[j]))
                x_coords.append(blocks[j])
                offset += game.dims[j]
        empty = np.zeros(0, int)
        z_take_a = np.concatenate(z_take) if z_take else empty
        x_take_a = np.concatenate(x_take) if x_take else empty
        x_coords_a = np.concatenate(x_coords) if x_coords else empty
        self.recv_total = offset
        h = len(halo)

        # the numbers of the period map: arguments of the compiled function, not constants
        parts_of_law = {
            "game": game,
            "velocity": ve,
            "actuator": IdealActuator() if point.actuator is None else point.actuator,
            "k1": law.k1,
        }
        idx = {
            "coords": self.coords,
            "x_coords": x_coords_a,
            "x_take": x_take_a,
            "z_take": z_take_a,
            "send_rows": tuple(send_rows),
            "send_x": tuple(send_x),
        }
        if job.consensus:
            A = point.graph.adjacency
            own_arr = np.asarray(own)
            recv_e, send_e = np.nonzero(A[own_arr])  # row-major, as Graph.operator orders them
            weights = A[own_arr[recv_e], send_e]
            idx |= {
                "senders": np.array([row[int(j)] for j in send_e], dtype=int),
                "receivers": recv_e,
            }
            parts_of_law |= {
                "gain": gi.gain,
                "weights": jnp.asarray(weights),
                "anchor": jnp.asarray(A[own_arr][:, np.asarray(game.owner)]),  # a_{i,owner(c)}
                "own_mask": jnp.asarray(np.asarray(game.owner)[None, :] == own_arr[:, None]),
            }
        self.args = (
            parts_of_law,
            jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.int32), idx),
        )
        self.step = eqx.filter_jit(
            functools.partial(
                _period,
                own=tuple(int(i) for i in own),
                n=n,
                h=h,
                dt=job.period,
                consensus=job.consensus,
                measured_self=job.consensus and gi.self_estimate == "measured",
            )
        )
        self.pack = eqx.filter_jit(functools.partial(_pack, consensus=job.consensus))
        x0 = jnp.asarray(point.x0[self.coords])
        v0 = jnp.asarray(point.v0[self.coords])
        self.state = (
            x0,
            v0,
            {"z": jnp.zeros((m, n))} if job.consensus else {},
            ve.init(x0, v0),
        )


def _period(p, idx, t, x, v, gstate, vstate, halo, *, own, n, h, dt, consensus, measured_self):
    """One period of this rank's players: :meth:`~nashseek.ClosedLoop.sampled_step`, per player.

    ``halo`` holds what the neighbouring ranks sent: their boundary players'
    estimate rows and actions (distributed laws) or all their actions
    (centralized laws). Returns the next state, the held input, whether the
    next state is within the divergence bound, and what to send next.
    """
    m = len(own)
    ve = p["velocity"]
    known = jnp.zeros(n, dtype=x.dtype).at[idx["coords"]].set(x)
    known = known.at[idx["x_coords"]].set(halo[idx["x_take"]])  # the actions heard of
    if consensus:
        z = gstate["z"]
        points = jnp.where(p["own_mask"], known[None, :], z) if measured_self else z
    else:
        points = jnp.broadcast_to(known, (m, n))  # centralized: every action
    grad = p["game"].own_gradients(own, points)  # ∂f_i/∂x_i(ξ_i), this rank's players only
    u = -p["k1"] * (grad + ve.output(t, vstate, x, v))
    ua = p["actuator"](t, u)
    x1, v1 = _plant_step(x, v, ua, dt)
    vstate1 = ve.sampled_step(vstate, x, v, ua, dt)
    gstate1 = {}
    if consensus:
        # ConsensusEstimate.sampled_step, for this rank's rows of z: the neighbours'
        # last broadcast rows z_j and actions x_j held over the period
        weights, anchor, gain = p["weights"], p["anchor"], p["gain"]
        z_all = jnp.concatenate([z, halo[idx["z_take"]].reshape(h, n)])
        incoming = jax.ops.segment_sum(
            weights[:, None] * z_all[idx["senders"]], idx["receivers"], num_segments=m
        )
        degree = jax.ops.segment_sum(weights, idx["receivers"], num_segments=m)[:, None]
        neighbours = degree * z - (degree * z - incoming)  # Σ_j a_ij z_j, as L is applied
        rate = gain * (degree + anchor)
        drive = gain * (neighbours + anchor * known[None, :])
        decay = jnp.exp(-rate * dt)
        safe = jnp.where(rate > 0, rate, 1.0)
        gstate1 = {"z": jnp.where(rate > 0, decay * z + (1.0 - decay) * drive / safe, z)}
    leaves = jax.tree_util.tree_leaves((x1, v1, gstate1, vstate1))
    ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(a) & (jnp.abs(a) <= _BOUND)) for a in leaves]))
    return x1, v1, gstate1, vstate1, ua, ok, _pack(idx, x1, gstate1, consensus=consensus)


def _pack(idx, x, gstate, *, consensus):
    """What this rank sends: its boundary rows of ``z`` and actions, peer after peer."""
    if not consensus:
        return x  # centralized: all of this rank's actions, to every other rank
    z = gstate["z"]
    pieces = []
    for rows, xs in zip(idx["send_rows"], idx["send_x"], strict=True):
        pieces += [z[rows].ravel(), x[xs]]
    return jnp.concatenate(pieces) if pieces else jnp.zeros(0, dtype=x.dtype)


def _plant_step(x, v, u, dt):
    """:meth:`nashseek.DoubleIntegrator.step` (the same arithmetic)."""
    return x + dt * v + 0.5 * dt**2 * u, v + dt * u


# -- messages -----------------------------------------------------------------------


class _Timeout(Exception):
    def __init__(self, message: str):
        super().__init__(message)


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


# -- the run -------------------------------------------------------------------------


def main(args: argparse.Namespace) -> int:
    """``nashseek run EXP.toml --runtime mpi`` on this rank: the exit status."""
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - declared in the distributed extra
        print(
            "nashseek: error: --runtime mpi needs mpi4py: pip install 'nashseek[distributed]'",
            file=sys.stderr,
        )
        return 2
    world = MPI.COMM_WORLD
    rank, size = world.Get_rank(), world.Get_size()
    start = time.perf_counter()
    job: _Job | None = None
    try:
        job = _load(args, size)  # on every rank, before any message
    except NashseekError as err:
        problem = f"nashseek: error: {err}"
    # then the ranks agree: every one goes on, or every one stops with status 2 (the lowest
    # rank that found a problem reports it: one line when every rank read the same file)
    first = np.array([size if job is not None else rank], dtype=np.int32)
    lowest = np.zeros(1, dtype=np.int32)
    req = world.Iallreduce([first, MPI.INT32_T], [lowest, MPI.INT32_T], op=MPI.MIN)
    try:
        _wait([(req, 0, "recv")], time.monotonic() + args.mpi_timeout + STARTUP_S, "loading")
    except _Timeout:
        print(f"nashseek: error: rank {rank}: not every rank finished loading the experiment "
              "file; aborting the job", file=sys.stderr, flush=True)  # fmt: skip
        world.Abort(1)
    if job is None or int(lowest[0]) < size:
        if job is None and int(lowest[0]) == rank:
            print(problem, file=sys.stderr, flush=True)
        return 2
    period_k = [-1]  # the period this rank is in (-1: starting)

    def fail(message: str) -> None:
        text = f"nashseek: error: rank {rank}: {message}; aborting the job"
        print(text, file=sys.stderr, flush=True)
        world.Abort(1)

    try:
        return _run(job, MPI, world, rank, size, start, period_k)
    except _Timeout as err:
        fail(f"{err} within --mpi-timeout {job.timeout:g} s (a rank failed or stopped answering)")
    except Exception as err:  # a failure on this rank: name it, and stop every rank
        k = period_k[0]
        when = "while starting" if k < 0 else f"at period {k} (t = {k * job.period:.6g})"
        fail(f"failed {when}: {type(err).__name__}: {err}")
    return 1  # pragma: no cover - Abort does not return


def _run(job: _Job, MPI, world, rank: int, size: int, start: float, period_k: list[int]) -> int:
    point = job.point
    experiment = job.experiment
    if rank == 0:
        law = experiment.law_kind
        how = (
            "neighbourhood exchange of estimates and actions"
            if job.consensus
            else "centralized: an allgather of x per period"
        )
        ranks = f"{size} rank{'s' if size > 1 else ''}"
        print(
            f"nashseek {__version__}: {job.source}, the {law} law, 1 run "
            f"(MPI: {ranks}, {job.n_periods} periods, {how})",
            flush=True,
        )
    me = _Rank(job, rank)
    topo = world.Create_dist_graph_adjacent(
        me.peers,
        me.peers,
        sourceweights=me.weights or MPI.UNWEIGHTED,
        destweights=me.weights or MPI.UNWEIGHTED,
        reorder=False,
    )
    sources, destinations, _ = topo.Get_dist_neighbors()
    assert list(sources) == me.peers == list(destinations) and topo.Get_rank() == rank
    x, v, gstate, vstate = me.state
    payload = np.asarray(me.pack(me.args[1], x, gstate))
    halo = np.zeros(me.recv_total)
    t0 = np.asarray(0.0)
    me.step(*me.args, t0, x, v, gstate, vstate, halo)[-1].block_until_ready()  # compile
    setup_s = time.perf_counter() - start

    ts = job.ts
    period, n_periods = job.period, job.n_periods
    kj = np.clip(np.floor(ts / period + 1e-9).astype(int), 0, n_periods)
    tau = ts - kj * period
    X = np.empty((ts.size, me.coords.size))
    V = np.empty_like(X)
    leaves0 = [np.asarray(a) for a in jax.tree_util.tree_leaves((x, v, gstate, vstate))]
    first_bad = n_periods + 1
    if not all(np.all(np.isfinite(a) & (np.abs(a) <= _BOUND)) for a in leaves0):
        first_bad = 0
    fault = _fault(rank)
    messages = sent = 0
    in_exchange = in_compute = 0.0  # seconds this rank spent on each
    send_off = np.concatenate([[0], np.cumsum(me.send_sizes)]).astype(int)
    recv_off = np.concatenate([[0], np.cumsum(me.recv_sizes)]).astype(int)
    timeout = job.timeout
    j = 0
    tick = time.perf_counter()
    for k in range(n_periods + 1):
        period_k[0] = k
        t = k * period
        last = k == n_periods
        if fault is not None and k == fault[0]:  # the test hook
            if fault[1] == "exit":
                os._exit(3)  # the process dies
            time.sleep(10 * timeout + 3600)  # this rank stops answering
        clock = time.perf_counter()
        if me.peers and not (last and job.consensus):  # the last sample: only u is needed
            halo = np.empty(me.recv_total)
            pending = []
            for p, q in enumerate(me.peers):
                buf = halo[recv_off[p] : recv_off[p + 1]]
                req = topo.Irecv([buf, MPI.DOUBLE], source=q, tag=_TAG_PERIOD)
                pending.append((req, q, "recv"))
            for p, q in enumerate(me.peers):
                out = payload if not job.consensus else payload[send_off[p] : send_off[p + 1]]
                req = topo.Isend([out, MPI.DOUBLE], dest=q, tag=_TAG_PERIOD)
                pending.append((req, q, "send"))
                messages += 1
                sent += out.nbytes
            allowed = timeout + (STARTUP_S if k == 0 else 0.0)  # period 0: every rank starts
            _wait(pending, time.monotonic() + allowed, f"period {k} (t = {t:.6g})")
        in_exchange += time.perf_counter() - clock
        clock = time.perf_counter()
        now = np.asarray(t, dtype=np.float64)  # an array: one compiled program for every t
        x1, v1, g1, ve1, ua, ok, payload1 = me.step(*me.args, now, x, v, gstate, vstate, halo)
        if j < ts.size and kj[j] == k:
            xk, vk, uk = np.asarray(x), np.asarray(v), np.asarray(ua)
            with np.errstate(all="ignore"):  # a diverged state is reported, not warned about
                while j < ts.size and kj[j] == k:
                    X[j], V[j] = _plant_step(xk, vk, uk, tau[j])
                    j += 1
        if last:
            break
        payload = np.asarray(payload1)
        in_compute += time.perf_counter() - clock
        if first_bad > n_periods and not bool(ok):
            first_bad = k + 1
        x, v, gstate, vstate = x1, v1, g1, ve1
    period_k[0] = n_periods

    # the end: every rank's trajectories to rank 0, and one reduce of the counters
    deadline = time.monotonic() + timeout
    mine = np.concatenate([X.ravel(), V.ravel(), [float(first_bad)]])
    sizes = [2 * ts.size * _coords(job, q).size + 1 for q in range(size)]
    if rank == 0:
        bufs = {q: np.empty(sizes[q]) for q in range(1, size)}
        pending = [
            (world.Irecv([bufs[q], MPI.DOUBLE], source=q, tag=_TAG_RESULT), q, "recv")
            for q in bufs
        ]
        _wait(pending, deadline, "the results")
    else:
        req = world.Isend([mine, MPI.DOUBLE], dest=0, tag=_TAG_RESULT)
        _wait([(req, 0, "send")], deadline, "the results")
    micro = [round(1e6 * in_exchange), round(1e6 * in_compute)]
    counts = np.array([messages, sent, *micro], dtype=np.int64)
    total = np.zeros(4, dtype=np.int64)
    req = world.Ireduce([counts, MPI.INT64_T], [total, MPI.INT64_T], op=MPI.SUM, root=0)
    try:
        _wait([(req, 0, "recv")], deadline, "the count of messages")
    except _Timeout:
        raise _Timeout("the final reduce of the message counts did not complete") from None
    wall = time.perf_counter() - tick
    topo.Free()
    if rank != 0:
        return 0

    game = point.game
    Xall = np.empty((ts.size, game.n))
    Vall = np.empty_like(Xall)
    worst = first_bad
    for q in range(size):
        cq = _coords(job, q)
        data = mine if q == 0 else bufs[q]
        T, w = ts.size, cq.size
        Xall[:, cq] = data[: T * w].reshape(T, w)
        Vall[:, cq] = data[T * w : 2 * T * w].reshape(T, w)
        worst = min(worst, int(data[-1]))
    cfg = experiment.run
    notes = list(job.notes)
    try:
        x_star = nash_equilibrium(game)
    except NashseekError as err:
        x_star = None
        notes.append(f"no Nash equilibrium: {err}; x_error is null and no run counts as converged")
    if worst <= n_periods:
        t_end = worst * period
        status = (
            f"the sampled-data run diverged at the sample t = {t_end:.6g}: the state became "
            f"non-finite or exceeded divergence_bound = {_BOUND:g}. The sample period "
            f"{period:g} may be too long for these gains (see "
            "nashseek.analysis.max_sample_period)."
        )
        record = config.RunRecord(0, {}, ts, None, None, status, x_star, cfg.tolerance)
    else:
        record = config.RunRecord(0, {}, ts, Xall, Vall, "ok", x_star, cfg.tolerance)
    periods_run = n_periods if job.consensus else n_periods + 1
    if job.consensus:
        notes.append(
            f"MPI runtime, {size} rank{'s' if size > 1 else ''}: each period every rank sent "
            "its boundary players' estimate rows z_j and actions x_j to its neighbouring ranks "
            "only"
        )
    else:
        notes.append(
            f"MPI runtime, {size} rank{'s' if size > 1 else ''}: the {experiment.law_kind} law "
            "is centralized (every player needs every action), so each period is an allgather "
            "of x: every rank sent its players' actions to every other rank"
        )
    runtime = {
        "kind": "mpi",
        "ranks": size,
        "messages": int(total[0]),
        "bytes": int(total[1]),
        "wall_s": wall,
        "setup_s": setup_s,
        "partition": [list(map(int, p)) for p in job.parts],
        "exchange": "neighbourhood" if job.consensus else "allgather",
        "periods": n_periods,
        "exchanges": periods_run if size > 1 else 0,
        "cross_edges": _cross_edges(job),
        "timeout_s": job.timeout,
        # mean over the ranks of the time spent exchanging (posting and waiting) and
        # computing (the compiled period map and its result)
        "exchange_s_per_rank": float(total[2]) / 1e6 / size,
        "compute_s_per_rank": float(total[3]) / 1e6 / size,
    }
    result = config.ExperimentResult(
        experiment, [record], x_star, wall, "mpi", notes, False, runtime
    )
    written = config.save(result, job.out, dpi=job.dpi)
    print()
    print(result.table())
    print()
    traffic = f"{int(total[0])} messages ({int(total[1])} bytes)"
    ranks = f"{size} rank{'s' if size > 1 else ''}"
    print(f"{traffic} between {ranks} in {wall:.2f} s ({job.n_periods} periods)")
    print(f"wrote {len(written)} files to {job.out} in {time.perf_counter() - start:.1f} s")
    if not record.ok:
        print("warning: 1 of 1 runs failed: [0]")
        return 1
    return 0


def _coords(job: _Job, q: int) -> np.ndarray:
    game = job.point.game
    return np.concatenate([np.arange(game.n)[game.block(i)] for i in job.parts[q]])


def _cross_edges(job: _Job) -> int:
    graph = job.point.graph
    if graph is None or not job.consensus:
        return 0
    where = {i: q for q, p in enumerate(job.parts) for i in p}
    return sum(1 for i, j in graph.edges if where[i] != where[j])
