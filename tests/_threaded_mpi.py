"""MPI ranks as threads of the test process: a stand-in for ``mpi4py.MPI``.

:func:`nashseek.runtime.mpi.run` takes the MPI module it runs on (``mpi=``). The stand-in
here gives each of ``R`` threads its own rank of one in-memory world, with the calls that
module makes, and the semantics it relies on:

- ``Isend`` copies the buffer at once (the send completes); ``Irecv`` completes when a
  message from that source with that tag has arrived, in the order they were sent, and
  fills the front of its buffer (a shorter message leaves the rest as it was, as MPI
  does); a longer message than the buffer is an error, as MPI's truncation is.
- ``Iallreduce`` and ``Ireduce`` complete when every rank has posted its part (the root
  of a reduce, and every rank of an allreduce, then holds the result); a non-root's
  reduce completes at once.
- ``Create_dist_graph_adjacent`` gives a communicator of its own (messages on it never
  meet those of the world), checked to be called with symmetric neighbour lists.
- ``Abort`` raises :class:`Aborted` in the calling rank (a real job would end there).

So what the runtime does between its ranks (the partition, what each rank packs,
sends, receives and unpacks, the collectives and the result gathered on rank 0) runs
exactly as under ``mpiexec``, in one process: what only a real launch can show (separate
processes, ``MPI_Abort`` ending the job, exit codes, the command line) is left to the few
tests that launch ``mpiexec``.
"""

from __future__ import annotations

import collections
import threading
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["Aborted", "ThreadedWorld", "run_ranks"]


class Aborted(RuntimeError):
    """``MPI_Abort`` called on a rank (the message names the rank and the code)."""


class _Request:
    def __init__(self, test: Callable[[], bool]):
        self._test = test
        self._done = False

    def Test(self) -> bool:  # noqa: N802  (mpi4py's name)
        if not self._done:
            self._done = self._test()
        return self._done


def _array(buf: Any) -> np.ndarray:
    """The NumPy array of an mpi4py buffer specification ``[array, datatype]``."""
    return buf[0] if isinstance(buf, list | tuple) else buf


class ThreadedWorld:
    """The shared state of ``size`` ranks: mailboxes and collectives, under one lock."""

    MIN, SUM = "min", "sum"
    INT32_T, INT64_T, DOUBLE = np.int32, np.int64, np.float64
    UNWEIGHTED = object()

    def __init__(self, size: int):
        self.size = size
        self.lock = threading.Lock()
        self.mail: dict[tuple, collections.deque] = collections.defaultdict(collections.deque)
        self.collectives: dict[tuple, dict[int, np.ndarray]] = collections.defaultdict(dict)
        self.topologies: dict[int, dict[int, tuple[list[int], list[int]]]] = {}
        self.messages = 0  # point-to-point messages sent, all communicators

    def module(self, rank: int) -> _Module:
        """What rank ``rank`` imports as ``MPI``."""
        return _Module(self, rank)


class _Module:
    def __init__(self, world: ThreadedWorld, rank: int):
        self.COMM_WORLD = _Comm(world, rank, comm_id=0)
        for name in ("MIN", "SUM", "INT32_T", "INT64_T", "DOUBLE", "UNWEIGHTED"):
            setattr(self, name, getattr(world, name))


class _Comm:
    def __init__(self, world: ThreadedWorld, rank: int, comm_id: int):
        self.world, self.rank, self.comm_id = world, rank, comm_id
        self._collective = 0  # collectives posted on this communicator by this rank
        self._created = 0  # communicators created from this one by this rank

    def Get_rank(self) -> int:  # noqa: N802
        return self.rank

    def Get_size(self) -> int:  # noqa: N802
        return self.world.size

    # -- point to point ---------------------------------------------------------------
    def Isend(self, buf, dest: int, tag: int) -> _Request:  # noqa: N802
        data = np.array(_array(buf), copy=True)
        with self.world.lock:
            self.world.mail[self.comm_id, self.rank, dest, tag].append(data)
            self.world.messages += 1
        return _Request(lambda: True)

    def Irecv(self, buf, source: int, tag: int) -> _Request:  # noqa: N802
        target = _array(buf)
        box = (self.comm_id, source, self.rank, tag)

        def arrived() -> bool:
            with self.world.lock:
                if not self.world.mail[box]:
                    return False
                data = self.world.mail[box].popleft()
            if data.size > target.size:
                raise RuntimeError(
                    f"message truncated: {data.size} items into a buffer of {target.size}"
                )
            target.reshape(-1)[: data.size] = data.reshape(-1)
            return True

        return _Request(arrived)

    # -- collectives ------------------------------------------------------------------
    def _post(self, send) -> tuple:
        key = (self.comm_id, self._collective)
        self._collective += 1
        with self.world.lock:
            self.world.collectives[key][self.rank] = np.array(_array(send), copy=True)
        return key

    def _reduced(self, key: tuple, op: str) -> np.ndarray | None:
        with self.world.lock:
            parts = self.world.collectives[key]
            if len(parts) < self.world.size:
                return None
            stacked = np.stack([parts[q] for q in range(self.world.size)])
        return stacked.min(axis=0) if op == "min" else stacked.sum(axis=0)

    def Iallreduce(self, send, recv, op) -> _Request:  # noqa: N802
        key, target = self._post(send), _array(recv)

        def done() -> bool:
            value = self._reduced(key, op)
            if value is None:
                return False
            target[...] = value
            return True

        return _Request(done)

    def Ireduce(self, send, recv, op, root: int = 0) -> _Request:  # noqa: N802
        key, target = self._post(send), _array(recv)
        if self.rank != root:
            return _Request(lambda: True)

        def done() -> bool:
            value = self._reduced(key, op)
            if value is None:
                return False
            target[...] = value
            return True

        return _Request(done)

    # -- topology and the end -----------------------------------------------------------
    def Create_dist_graph_adjacent(  # noqa: N802
        self, sources, destinations, sourceweights=None, destweights=None, reorder=False
    ) -> _Comm:
        self._created += 1
        comm_id = 1000 * self.comm_id + self._created
        sources, destinations = [int(q) for q in sources], [int(q) for q in destinations]
        with self.world.lock:
            self.world.topologies.setdefault(comm_id, {})[self.rank] = (sources, destinations)
        return _Comm(self.world, self.rank, comm_id)

    def Free(self) -> None:  # noqa: N802
        pass

    def Abort(self, code: int = 1) -> None:  # noqa: N802
        raise Aborted(f"rank {self.rank} called MPI_Abort({code})")


def run_ranks(size: int, target: Callable[[Any, int], Any], *, timeout: float = 600.0):
    """Run ``target(mpi, rank)`` on ``size`` threads, rank ``r`` with its own ``mpi``
    module of one :class:`ThreadedWorld`; returns ``(results by rank, world)``.

    An exception on any rank is raised here (with every rank's traceback in the message),
    after all threads have ended or ``timeout`` has passed.
    """
    world = ThreadedWorld(size)
    results: dict[int, Any] = {}
    errors: dict[int, str] = {}

    def one(rank: int) -> None:
        try:
            results[rank] = target(world.module(rank), rank)
        except BaseException:  # noqa: BLE001  (reported below, with the rank)
            errors[rank] = traceback.format_exc()

    threads = [threading.Thread(target=one, args=(r,), name=f"rank-{r}") for r in range(size)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout)
    alive = [t.name for t in threads if t.is_alive()]
    if alive:
        raise TimeoutError(f"ranks still running after {timeout} s: {alive}")
    if errors:
        raise RuntimeError("\n".join(f"rank {r}:\n{tb}" for r, tb in sorted(errors.items())))
    for topo in world.topologies.values():  # neighbour lists are symmetric
        for rank, (sources, destinations) in topo.items():
            assert sources == destinations, (rank, sources, destinations)
            for q in sources:
                assert rank in topo[q][0], f"rank {rank} lists {q}, which does not list it"
    return results, world
