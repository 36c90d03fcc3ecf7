"""Sweeps on a Dask cluster: ``nashseek run SWEEP.toml --scheduler local|ADDRESS``.

The sweep is validated here, on the client, exactly as in-process; then it is
cut into *chunks*, each sent to the cluster as one task:

- a sweep that runs as one :func:`~nashseek.simulate_batch` in-process
  (:attr:`~nashseek.experiments.config.Experiment.batched`) is cut into
  contiguous chunks, one per worker thread, and each chunk is one compiled
  batch on its worker;
- any other sweep is one chunk per run (one :func:`~nashseek.simulate` each).

A worker rebuilds its runs from their resolved configuration (so it needs
nashseek, and a user's ``game.path`` directory, on its own machine) and
returns their trajectories; the client puts them back in sweep order. Each
member equals the in-process run (to rounding, 1e-12). A chunk whose task
fails is retried once (``retries=1``); if it fails again its runs are
recorded as failed, with the error, and reported by their swept values; the
other chunks' runs are kept. Progress is reported as chunks finish
(:func:`distributed.as_completed`).

``scheduler="local"`` starts a :class:`distributed.LocalCluster` on this
machine (worker processes, 2 workers of 1 thread by default) and shuts it
down afterwards; any other string is the address of a running scheduler
(``tcp://host:8786``); a :class:`distributed.Client` is used as it is.
``distributed`` is imported only here, when a scheduler is asked for.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["connect", "chunks", "run_chunks", "threads", "FAULT_ENV"]

#: Test hook: ``NASHSEEK_DASK_FAULT="INDEX"`` (or ``"INDEX:LOGFILE"``) makes the
#: chunk that holds sweep run INDEX raise on the worker, at every attempt
#: (each attempt appends a line to LOGFILE). Read on the client only.
FAULT_ENV = "NASHSEEK_DASK_FAULT"

#: Workers of the ``"local"`` cluster: processes, ``n_workers`` of ``threads_per_worker``.
LOCAL_CLUSTER = {"n_workers": 2, "threads_per_worker": 1}


@contextlib.contextmanager
def connect(scheduler: Any, *, timeout: float = 10.0) -> Iterator[Any]:
    """A :class:`distributed.Client` for ``scheduler``, closed (with its cluster) at exit.

    ``"local"`` starts a :class:`distributed.LocalCluster`; a string is a
    scheduler's address; a ``Client`` is yielded as it is (and left open). A
    bad or unreachable address raises :class:`~nashseek.errors.InputError`
    (one line) after at most ``timeout`` seconds.
    """
    try:
        import distributed
    except ImportError:  # pragma: no cover - declared in the distributed extra
        raise InputError(
            "--scheduler needs dask.distributed: pip install 'nashseek[distributed]'"
        ) from None
    if isinstance(scheduler, distributed.Client):
        yield scheduler
        return
    if not isinstance(scheduler, str) or not scheduler:
        raise InputError(
            "scheduler must be 'local', a scheduler address such as 'tcp://host:8786', or a "
            f"distributed.Client, got {scheduler!r}"
        )
    with contextlib.ExitStack() as stack:
        if scheduler == "local":
            cluster = distributed.LocalCluster(
                processes=True, dashboard_address=None, **LOCAL_CLUSTER
            )
            stack.callback(cluster.close)
            client = distributed.Client(cluster, timeout=timeout)
        else:
            try:
                client = distributed.Client(scheduler, timeout=timeout)
            except (OSError, ValueError, TypeError) as err:
                text = str(err).rstrip(".")
                raise InputError(
                    f"--scheduler {scheduler}: cannot connect to a Dask scheduler ({text}); "
                    "start one with `dask scheduler` or use --scheduler local"
                ) from None
        stack.callback(client.close)
        yield client


def threads(client: Any) -> int:
    """The worker threads of ``client``'s cluster (at least 1)."""
    return sum(client.nthreads().values()) or 1


def chunks(n_runs: int, batched: bool, n_threads: int) -> list[list[int]]:
    """The runs of a sweep cut into chunks: one per run, or (``batched``: each chunk
    one compiled batch) contiguous chunks, one per worker thread."""
    if not batched:
        return [[i] for i in range(n_runs)]
    n = max(1, min(n_runs, n_threads))
    return [part.tolist() for part in np.array_split(np.arange(n_runs), n) if part.size]


def _fault() -> tuple[int, str | None] | None:
    spec = os.environ.get(FAULT_ENV)
    if not spec:
        return None
    index, _, log = spec.partition(":")
    return int(index), (log or None)


def run_chunks(
    client: Any,
    worker: Callable[..., Any],
    members: list[list[int]],
    args_of: Callable[[list[int]], tuple[Any, ...]],
    on_done: Callable[[int, int, Any, str | None], None],
) -> dict[str, Any]:
    """``worker(*args_of(members[k]))`` for every chunk ``k``, one task each, retried once.

    ``worker`` must be importable on the workers (a module-level function).
    As each chunk finishes, ``on_done(k, done, value, error)`` is called on the
    client with its value, or with ``None`` and the error's message if it failed
    twice; the other chunks go on. Returns the cluster's part of the runtime block.
    """
    import distributed

    fault = _fault()
    futures, where = [], {}
    for k, runs in enumerate(members):
        inject = (fault[1] or True) if fault is not None and fault[0] in runs else None
        fut = client.submit(
            _guarded, worker, args_of(runs), runs, inject, retries=1, pure=False
        )  # fmt: skip
        futures.append(fut)
        where[fut.key] = k
    for done, fut in enumerate(distributed.as_completed(futures), start=1):
        k = where[fut.key]
        try:
            value = fut.result()
        except Exception as err:
            on_done(k, done, None, f"{type(err).__name__}: {err}".strip())
        else:
            on_done(k, done, value, None)
    return {
        "kind": "dask",
        "scheduler": client.scheduler.address,
        "workers": len(client.nthreads()),
        "threads": threads(client),
        "chunks": [list(c) for c in members],
    }


def _guarded(worker, args, runs, fault):
    """On a worker: ``worker(*args)``, or the injected fault of :data:`FAULT_ENV`."""
    if fault is not None:
        if isinstance(fault, str):
            with open(fault, "a") as fh:
                fh.write(f"attempt at {time.time()}\n")
        raise RuntimeError(f"fault injected by {FAULT_ENV} into runs {list(runs)}")
    return worker(*args)
