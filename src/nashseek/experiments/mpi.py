"""A TOML experiment on the MPI runtime: ``nashseek run EXP.toml --runtime mpi``.

::

    mpiexec -n R nashseek run EXPERIMENT.toml --runtime mpi [--out DIR] [--mpi-timeout S]

The experiment must be sampled-data (``[run] sample_period = Ts``, or a trigger, delay, loss
or quantum, which sample at their check period) and a single run (no
``[sweep]``); its law may be any law whose parts have a sampled-data form, a law of the
user's own (``[law] factory``) included. Every rank loads and validates the whole file
(:func:`load_job`) before any message is sent; :func:`nashseek.runtime.mpi.run` then runs
the partitioned loop (see :mod:`nashseek.runtime.mpi`), and rank 0 writes what
``nashseek run`` writes (:func:`~nashseek.experiments.config.save`), with ``summary.json``
gaining a ``runtime`` block: ``{"kind": "mpi", "ranks", "messages", "bytes", "wall_s",
"partition", ...}``. The numbers equal the single-process ``nashseek run`` of the same
experiment (to rounding, 1e-12), for every ``R``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..domain.equilibrium import nash_equilibrium
from ..edge.prepare import prepare
from ..errors import InputError, NashseekError
from ..runtime.mpi import FAULT_ENV, MPIJob, check_ranks, partition
from ..runtime.mpi import run as run_ranks
from . import config
from ._files import check_out_dir

__all__ = ["load_job", "run", "MPIRun", "partition", "FAULT_ENV"]


@dataclass(frozen=True, eq=False)
class MPIRun:
    """What rank 0 has after a run: the experiment's result and the files written."""

    result: config.ExperimentResult
    written: list[Path]
    diverged: bool


def load_job(
    source: str, size: int, *, timeout: float = 30.0, trust: Sequence[str] = ()
) -> tuple[MPIJob, Any]:
    """Every check of an MPI run of the experiment file ``source`` on ``size`` ranks: the
    file (its factories trusted as ``config.load(trust=)`` says), ``sample_period``, no
    sweep, at most one rank per player. Returns the job and the plan it came from."""
    experiment = config.load(source, trust=trust)
    if experiment.sweep:
        raise InputError(
            f"{source}: sweep: --runtime mpi runs one experiment, not a sweep; remove "
            "[sweep] (a sweep runs on a cluster with --scheduler)"
        )
    cfg = experiment.run
    plan = config.plan_for(experiment, source)  # what load built and checked
    point = plan.points[0]
    # the same options as the run in one process (Point.simulate_options: the seed of the
    # message losses included)
    prepared = prepare(point.game, point.law, point.x0, cfg.t1, **point.simulate_options())
    if prepared.sample_period is None:
        raise InputError(
            f"{source}: run.sample_period: required with --runtime mpi (it runs sampled-data "
            "control, one exchange per period); add e.g. sample_period = 0.005 to [run], or "
            "a trigger, delay, loss or quantum (which sample at their check period)"
        )
    job = MPIJob(
        loop=prepared.loop,
        state0=prepared.state0,
        graph=point.graph if point.law.requires_graph else None,
        ts=prepared.ts,
        period=float(prepared.sample_period),
        t1=float(cfg.t1),
        timeout=float(timeout),
        divergence_bound=prepared.divergence_bound,
    )
    check_ranks(job, size, source)
    return job, plan


def run(
    source: str | os.PathLike,
    *,
    out: Path,
    timeout: float,
    dpi: int,
    on_start: Any = None,
    trust: Sequence[str] = (),
    force: bool = False,
    mpi: Any = None,
) -> tuple[int, str | None, MPIRun | None]:
    """Run the experiment file on this MPI rank: ``(status, message, what rank 0 wrote)``.

    ``on_start(job)`` is called on rank 0 once every rank has loaded the file (each rank
    calls the file's factories once). The message is the one line to print (bad input, on
    the lowest rank that found it). ``trust`` is ``config.load``'s, ``force``
    ``config.save``'s (which never writes into the directory of the file itself), ``mpi``
    the MPI module (:func:`nashseek.runtime.mpi.run`; ``mpi4py.MPI`` by default).
    """
    source = os.fspath(source)
    loaded: dict[str, Any] = {}

    def load(size: int) -> MPIJob:
        check_out_dir(out, force=force, keep=[source])  # before any work (rank 0 writes)
        job, plan = load_job(source, size, timeout=timeout, trust=trust)
        loaded.update(job=job, plan=plan)
        return job

    def started(job: MPIJob) -> None:
        if on_start is not None:
            on_start(job)

    outcome = run_ranks(load, timeout=timeout, on_start=started, mpi=mpi)
    if outcome.status != 0 or outcome.result is None:
        return outcome.status, outcome.error, None
    saved = _save(loaded["plan"], loaded["job"], outcome.result, out, dpi, force=force,
                  keep=[source])  # fmt: skip
    return 0, None, saved


def _save(plan: Any, job: MPIJob, mpi: Any, out: Path, dpi: int, **save_options: Any) -> MPIRun:
    """Rank 0: the run's record, the experiment's result and its files."""
    experiment = plan.experiment
    cfg = experiment.run
    notes = list(plan.notes)
    try:
        x_star = nash_equilibrium(job.loop.game)
    except NashseekError as err:
        x_star = None
        notes.append(f"no Nash equilibrium: {err}; x_error is null and no run counts as converged")
    if mpi.diverged_at is not None:
        status = (
            f"the sampled-data run diverged at the sample t = {mpi.diverged_at:.6g}: the state "
            f"became non-finite or exceeded divergence_bound = {job.divergence_bound:g}. The "
            f"sample period {job.period:g} may be too long for these gains (see "
            "nashseek.analysis.max_sample_period)."
        )
        record = config.RunRecord(0, {}, job.ts, None, None, status, x_star, cfg.tolerance)
    else:
        record = config.RunRecord(0, {}, job.ts, mpi.x, mpi.v, "ok", x_star, cfg.tolerance)
    ranks = mpi.runtime["ranks"]
    plural = f"{ranks} rank{'s' if ranks > 1 else ''}"
    if job.consensus:
        notes.append(
            f"MPI runtime, {plural}: each period every rank sent its boundary players' "
            "estimate rows z_j and actions x_j to its neighbouring ranks only"
        )
    else:
        notes.append(
            f"MPI runtime, {plural}: the {experiment.law_kind} law is centralized (every "
            "player needs every action), so each period is an allgather of x: every rank "
            "sent its players' actions to every other rank"
        )
    record.gains = {k: float(v) for k, v in plan.points[0].law.gains().items()}
    record.communication = _communication(job, mpi.runtime)
    result = config.ExperimentResult(
        experiment, [record], x_star, mpi.runtime["wall_s"], "mpi", notes, False, mpi.runtime
    )
    written = config.save(result, out, dpi=dpi, **save_options)
    return MPIRun(result, written, mpi.diverged_at is not None)


def _communication(job: MPIJob, runtime: dict[str, Any]) -> dict[str, Any] | None:
    """The ``communication`` block of ``summary.json``, as one process writes it, from the
    ranks' counts: every player's broadcasts reach each neighbour that hears it."""
    per_player = runtime.get("per_player")
    if per_player is None or job.graph is None:
        return None
    hearers = np.count_nonzero(job.graph.adjacency, axis=0)
    return {
        "broadcasts": int(runtime["broadcasts"]),
        "per_player": list(per_player),
        "messages": int(np.dot(per_player, hearers)),
        "delivered": int(runtime["delivered"]),
        "check_period": float(job.period),
    }
