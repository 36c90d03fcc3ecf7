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
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, NashseekWarning
from . import config as _config

__all__ = ["connect", "run_chunks", "FAULT_ENV"]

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


def _chunks(n_runs: int, batched: bool, n_threads: int) -> list[list[int]]:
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


def run_chunks(plan, ts: np.ndarray, stars: dict, say, client) -> tuple[list, dict[str, Any]]:
    """Run ``plan`` on ``client``'s cluster: the records in sweep order and a runtime block."""
    import distributed

    points = plan.points
    n_threads = sum(client.nthreads().values()) or 1
    chunks = _chunks(len(points), plan.batched, n_threads)
    resolved = plan.experiment.to_dict()
    base_dir = os.fspath(Path.cwd())
    fault = _fault()
    futures, where = [], {}
    for k, members in enumerate(chunks):
        items = [(i, points[i].params, points[i].config.to_dict()) for i in members]
        inject = (fault[1] or True) if fault is not None and fault[0] in members else None
        fut = client.submit(
            _run_chunk, resolved, items, base_dir, plan.batched, inject, retries=1, pure=False
        )
        futures.append(fut)
        where[fut.key] = k
    cfg = plan.experiment.run
    records: list[Any] = [None] * len(points)
    failed_chunks = []
    for done, fut in enumerate(distributed.as_completed(futures), start=1):
        k = where[fut.key]
        members = chunks[k]
        try:
            rows = fut.result()
        except Exception as err:
            message = f"{type(err).__name__}: {err}".strip()
            failed_chunks.append(
                {"chunk": k, "runs": members, "params": [points[i].params for i in members]}
            )
            for i in members:
                p = points[i]
                records[i] = _config.RunRecord(
                    i,
                    p.params,
                    ts,
                    None,
                    None,
                    f"chunk {k} failed on the cluster after a retry: {message}",
                    stars[id(p.game)],
                    cfg.tolerance,
                )
            shown = "; ".join(_params(points[i].params, i) for i in members)
            say(f"chunk {done}/{len(chunks)} failed after a retry ({shown}): {message}")
            continue
        for i, t, x, v, status in rows:
            p = points[i]
            records[i] = _config.RunRecord(
                i, p.params, t, x, v, status, stars[id(p.game)], cfg.tolerance
            )
        bad = sum(1 for i in members if not records[i].ok)
        runs = f"run {members[0]}" if len(members) == 1 else f"runs {members[0]}-{members[-1]}"
        say(
            f"chunk {done}/{len(chunks)} ({runs}{f', {bad} failed' if bad else ''}) done "
            f"on the cluster"
        )
    runtime = {
        "kind": "dask",
        "scheduler": client.scheduler.address,
        "workers": len(client.nthreads()),
        "threads": n_threads,
        "chunks": [list(c) for c in chunks],
        "failed_chunks": failed_chunks,
    }
    return records, runtime


def _params(params: dict[str, Any], index: int) -> str:
    shown = ", ".join(f"{k} = {_config._show(v)}" for k, v in params.items())
    return f"run {index}: {shown}" if shown else f"run {index}"


def _run_chunk(resolved, items, base_dir, batched, fault):
    """On a worker: build the chunk's runs and simulate them (one batch, or one by one)."""
    if fault is not None:
        if isinstance(fault, str):
            with open(fault, "a") as fh:
                fh.write(f"attempt at {time.time()}\n")
        raise RuntimeError(f"fault injected by {FAULT_ENV} into runs {[i for i, _, _ in items]}")
    experiment = _config.Experiment.model_validate(resolved)
    base = Path(base_dir)
    cache: dict[str, Any] = {}
    points = []
    for _, params, cfg in items:
        point, _ = _config._build(_config.Experiment.model_validate(cfg), params, base, cache)
        points.append(point)
    plan = _config._Plan(experiment, points, batched, [])
    stars = {id(p.game): None for p in points}
    ts = np.linspace(0.0, experiment.run.t1, experiment.run.samples)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NashseekWarning)
        if batched:
            records = _config._run_batch(plan, ts, stars, lambda msg: None)
        else:
            records = _config._run_each(plan, ts, stars, lambda msg: None)
    return [
        (index, r.t, r.x, r.v, r.status) for (index, _, _), r in zip(items, records, strict=True)
    ]
