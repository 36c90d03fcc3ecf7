"""Running an experiment's plan: here or on a Dask cluster, as one batch or run by run."""

from __future__ import annotations

import os
import time
import uuid
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ...domain.equilibrium import nash_equilibrium
from ...edge.batch import simulate_batch
from ...edge.simulate import simulate
from ...errors import InputError, NashseekError, NashseekWarning, NumericalError
from .build import Context, build_point
from .plan import Plan, describe_run, plan_for
from .records import ExperimentResult, RunRecord, communication, result_communication
from .schema import Experiment
from .trust import Trust

__all__ = ["run"]

Progress = Callable[[str], None]


def run(
    experiment: Experiment,
    *,
    progress: Progress | None = None,
    scheduler: Any = None,
    scheduler_timeout: float = 10.0,
) -> ExperimentResult:
    """Run every point of ``experiment`` and collect the results.

    The runs are those :func:`~nashseek.experiments.config.load` built and checked
    (an :class:`Experiment` made otherwise, or changed since, is checked and built
    here first, its factories' paths relative to the current directory).
    ``progress`` is called with a line of text after each step. A run whose
    solver fails is recorded with its message as ``status``; bad
    configuration raises :class:`~nashseek.errors.InputError` before anything
    runs. The sweep runs as one :func:`~nashseek.simulate_batch` where it can
    (:attr:`Experiment.batched`), else one :func:`~nashseek.simulate` per run.

    ``scheduler`` sends the sweep to a Dask cluster in chunks (see
    :mod:`nashseek.runtime.dask`): ``"local"`` (a
    :class:`distributed.LocalCluster` on this machine, shut down at the end), a
    scheduler's address such as ``"tcp://host:8786"`` (connected within
    ``scheduler_timeout`` seconds) or a :class:`distributed.Client`. The
    results equal the in-process ones and come back in sweep order; a chunk
    that fails twice is recorded as failed runs and the others are kept.
    """
    if not isinstance(experiment, Experiment):
        raise InputError(
            f"experiment must be a config.Experiment, got {type(experiment).__name__}"
        )
    say = progress or (lambda msg: None)
    plan = plan_for(experiment)
    notes = list(plan.notes)
    start = time.perf_counter()
    stars = _equilibria(plan, notes)
    cfg = plan.experiment.run
    ts = np.linspace(0.0, cfg.t1, cfg.samples)
    runtime = None
    if scheduler is not None:
        from ...runtime import dask as cluster  # imports dask.distributed: only when asked for

        with cluster.connect(scheduler, timeout=scheduler_timeout) as client:
            start = time.perf_counter()
            records, runtime = _run_on_cluster(plan, ts, stars, say, client, cluster)
        chunks = len(runtime["chunks"])
        notes.append(
            f"ran on the Dask cluster at {runtime['scheduler']} in {chunks} "
            f"chunk{'s' if chunks > 1 else ''} ({'batches' if plan.batched else 'one run each'})"
        )
    else:
        records = _run_here(plan, ts, stars, say)
    wall = time.perf_counter() - start
    for record, point in zip(records, plan.points, strict=True):
        record.gains = _gains_run(record, point)
    varies_game = len(stars) > 1
    x_star = None if varies_game else next(iter(stars.values()))
    if varies_game:
        notes.append("the game varies with the sweep: see each run's nash_equilibrium")
    mode = "batch" if plan.batched else "sequential"
    return ExperimentResult(
        plan.experiment, records, x_star, wall, mode, notes, varies_game, runtime
    )


def _gains_run(record: RunRecord, point: Any) -> dict[str, float]:
    """The gains the run ran with: its result's (the loop's, where ``"auto"`` chose some),
    else its law's (a run without a result here: failed, or run on a Dask worker)."""
    given = {k: float(v) for k, v in point.law.gains().items()}
    ran = getattr(record.result, "gains", None) or {}
    return {k: float(np.ravel(ran[k])[0]) if k in ran and np.size(ran[k]) == 1 else v
            for k, v in given.items()}  # fmt: skip


def _rest_key(point: Any) -> tuple[int, int, bytes]:
    """What a run's rest point depends on: its game, its shared constraints and where it
    starts (a game of several equilibria, arms elbow up or down, is at the one whose basin
    the run starts in)."""
    return id(point.game), id(point.constraints), np.asarray(point.x0, dtype=float).tobytes()


def _equilibria(plan: Plan, notes: list[str]) -> dict[tuple[int, int, bytes], np.ndarray | None]:
    """The rest point of each game of the plan: its Nash equilibrium, or the variational
    GNE of a constrained law (by :func:`_rest_key`); None where none is found."""
    stars: dict[tuple[int, int, bytes], np.ndarray | None] = {}
    for point in plan.points:
        key = _rest_key(point)
        if key not in stars:
            try:
                rest = point.law.gradient_info.rest_actions(point.game)
                stars[key] = (nash_equilibrium(point.game, x0=point.x0) if rest is None
                              else np.asarray(rest))  # fmt: skip
            except NashseekError as err:
                stars[key] = None
                notes.append(
                    f"no Nash equilibrium: {err}; x_error is null and no run counts as converged"
                )
    if any(p.constraints is not None for p in plan.points):
        notes.append(
            "the law seeks under shared constraints: x* is the variational generalized Nash "
            "equilibrium (ns.generalized_nash_equilibrium)"
        )
    return stars


def _run_here(plan: Plan, ts, stars, say: Progress) -> list[RunRecord]:
    """The plan's runs in this process: one batch, or one by one."""
    return (_run_batch if plan.batched else _run_each)(plan, ts, stars, say)


def _run_on_cluster(plan: Plan, ts, stars, say: Progress, client, cluster) -> tuple[list, dict]:
    """The sweep's chunks on ``client``'s Dask cluster: the records in sweep order and
    the runtime block (see :mod:`nashseek.runtime.dask`)."""
    points = plan.points
    members = cluster.chunks(len(points), plan.batched, cluster.threads(client))
    resolved = plan.experiment.to_dict()
    # where the factories are relative to, what they may run, and this run's token: a
    # worker builds each distinct game and law once per run, not once per chunk
    where = (os.fspath(plan.base_dir), plan.trust, uuid.uuid4().hex)
    cfg = plan.experiment.run
    records: list[Any] = [None] * len(points)
    failed_chunks: list[dict[str, Any]] = []

    def args_of(runs: list[int]) -> tuple[Any, ...]:
        items = [(i, points[i].params, points[i].config.to_dict()) for i in runs]
        return resolved, items, where, plan.batched

    def on_done(k: int, done: int, rows: Any, error: str | None) -> None:
        runs = members[k]
        if error is not None:
            failed_chunks.append(
                {"chunk": k, "runs": runs, "params": [points[i].params for i in runs]}
            )
            for i in runs:
                p = points[i]
                status = f"chunk {k} failed on the cluster after a retry: {error}"
                records[i] = RunRecord(
                    i, p.params, ts, None, None, status, stars[_rest_key(p)], cfg.tolerance
                )
            shown = "; ".join(describe_run(points[i].params, i) for i in runs)
            say(f"chunk {done}/{len(members)} failed after a retry ({shown}): {error}")
            return
        for i, t, x, v, status, *sent in rows:
            p = points[i]
            records[i] = RunRecord(
                i, p.params, t, x, v, status, stars[_rest_key(p)], cfg.tolerance,
                communication=sent[0] if sent else None,
            )  # fmt: skip
        bad = sum(1 for i in runs if not records[i].ok)
        which = f"run {runs[0]}" if len(runs) == 1 else f"runs {runs[0]}-{runs[-1]}"
        say(
            f"chunk {done}/{len(members)} ({which}{f', {bad} failed' if bad else ''}) done "
            "on the cluster"
        )

    runtime = cluster.run_chunks(client, _run_on_worker, members, args_of, on_done)
    runtime["failed_chunks"] = failed_chunks
    return records, runtime


#: On a worker: the building context of the latest runs (by token), so that the chunks of
#: one run that a worker process gets call each distinct factory configuration once.
_WORKER_CONTEXTS: dict[str, Context] = {}
_WORKER_RUNS_KEPT = 4


def _worker_context(base_dir: str, trust: Trust, token: str) -> Context:
    ctx = _WORKER_CONTEXTS.get(token)
    if ctx is None:
        while len(_WORKER_CONTEXTS) >= _WORKER_RUNS_KEPT:
            del _WORKER_CONTEXTS[next(iter(_WORKER_CONTEXTS))]
        ctx = _WORKER_CONTEXTS[token] = Context(Path(base_dir), trust)
    return ctx


def _run_on_worker(resolved, items, where, batched):
    """On a Dask worker: rebuild a chunk's runs from their resolved configuration and
    simulate them (one batch, or one by one); their trajectories, for the client.
    ``where``: the directory the factories' paths are relative to, the trust they run
    with and the run's token (each distinct factory call is made once per worker process
    and run)."""
    experiment = Experiment.model_validate(resolved)
    if isinstance(where, str):  # a bare directory (as older clients sent)
        where = (where, Trust(), uuid.uuid4().hex)
    ctx = _worker_context(*where)
    points = []
    for _, params, cfg in items:
        point, _ = build_point(Experiment.model_validate(cfg), params, ctx)
        points.append(point)
    plan = Plan(experiment, points, batched, [], ctx.base_dir)
    stars = {_rest_key(p): None for p in points}
    ts = np.linspace(0.0, experiment.run.t1, experiment.run.samples)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NashseekWarning)
        records = _run_here(plan, ts, stars, lambda msg: None)
    return [
        (index, r.t, r.x, r.v, r.status, communication(r))
        for (index, _, _), r in zip(items, records, strict=True)
    ]


def _run_each(plan: Plan, ts, stars, say: Progress) -> list[RunRecord]:
    records = []
    n = len(plan.points)
    for i, point in enumerate(plan.points):
        cfg = point.config.run
        x_star = stars[_rest_key(point)]
        tick = time.perf_counter()
        try:
            res = simulate(point.game, point.law, point.x0, cfg.t1, **point.simulate_options())
        except NumericalError as err:  # the solver failed: record it, run the rest
            records.append(
                RunRecord(i, point.params, ts, None, None, str(err), x_star, cfg.tolerance)
            )
            say(f"run {i + 1}/{n} failed: {err}")
            continue
        record = RunRecord(i, point.params, res.t, res.x, res.v, "ok", x_star, cfg.tolerance, res)
        records.append(record)
        gap = "-" if record.x_error is None else f"{record.x_error:.2e}"
        say(f"run {i + 1}/{n}: |x(t1) - x*| = {gap} in {time.perf_counter() - tick:.1f} s")
    return records


def _run_batch(plan: Plan, ts, stars, say: Progress) -> list[RunRecord]:
    first = plan.points[0]
    cfg = plan.experiment.run
    swept = list(plan.experiment.sweep)
    names = [k.removeprefix("law.gains.") for k in swept if k.startswith("law.gains.")]
    gains = {g: np.array([float(p.law.gains()[g]) for p in plan.points]) for g in names}
    x0s = np.stack([p.x0 for p in plan.points]) if "run.x0" in swept else first.x0
    v0s = np.stack([p.v0 for p in plan.points]) if "run.v0" in swept else first.v0
    random = cfg.noise is not None or (cfg.loss or 0.0) > 0.0  # (the seed: cfg.key)
    seeds = np.full(len(plan.points), cfg.key) if random else None
    tick = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NashseekWarning)  # failures are recorded per run
        # the run's own options, the batch's per-member ones (v0s, seeds) in place of v0, key
        options = {k: v for k, v in first.simulate_options().items() if k not in ("v0", "key")}
        try:
            batch = simulate_batch(
                first.game, first.law, x0s, cfg.t1, gains=gains, v0s=v0s, seeds=seeds,
                progress=False, **options,
            )  # fmt: skip
        except NumericalError as err:  # the compiled batch stopped (a game's cost failed)
            say(f"batch of {len(plan.points)} runs failed: {err}")
            x_star = stars[_rest_key(first)]
            return [
                RunRecord(i, p.params, ts, None, None, str(err), x_star, cfg.tolerance)
                for i, p in enumerate(plan.points)
            ]
    assert batch.x is not None and batch.v is not None  # (save="trajectories", the default)
    failures = batch.failures()
    x_star = stars[_rest_key(first)]
    records = []
    for i, point in enumerate(plan.points):
        if i in failures:
            status = f"the solver failed: {failures[i]}"
            records.append(
                RunRecord(i, point.params, batch.t, None, None, status, x_star, cfg.tolerance)
            )
        else:
            records.append(
                RunRecord(
                    i,
                    point.params,
                    batch.t,
                    batch.x[i],
                    batch.v[i],
                    "ok",
                    x_star,
                    cfg.tolerance,
                    communication=result_communication(batch[i]),
                )
            )
    say(
        f"batch of {len(records)} runs ({len(failures)} failed) in "
        f"{time.perf_counter() - tick:.1f} s"
    )
    return records
