"""Batches: many simulations of one law structure in one compiled call.

:func:`simulate_batch` prepares one run (:func:`~nashseek.edge.prepare.prepare`, the same
checks and defaults as :func:`~nashseek.simulate`) and solves its members in chunks of a
fixed size, so that memory stays bounded and every chunk reuses one compiled program:
each chunk is :func:`~nashseek.solve` vmapped over the members (``stepping="independent"``)
or ``solve`` of one :class:`~nashseek.core.batched.BatchedLoop` (``stepping="shared"``).
The result is a :class:`~nashseek.SimulationResult` with a leading member axis. A member
that fails is reported by its index; it never comes back as numbers.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.flatten_util import ravel_pytree
from tqdm import tqdm

from .._validation import as_real_array, check_choice, check_int, check_mapping, renamed
from ..core.batched import BatchedLoop
from ..core.imex import IMEX
from ..core.options import Save
from ..core.solution import Outcome
from ..core.solve import solve
from ..domain.game import AbstractGame
from ..domain.values import cost_failures_named
from ..errors import InputError, NashseekWarning
from ..laws._law import SeekingLaw
from .growth import check_batch_growth
from .prepare import DEFAULTS, MAX_SEED, Run, check_frozen_velocities, check_models_at, prepare
from .result import BatchResult, SimulationResult
from .simulate import likely_cause, nonfinite_rhs, pack, with_communication

__all__ = ["BatchResult", "simulate_batch"]

#: Trajectory memory per chunk when ``chunk_size`` is not given.
CHUNK_BYTES = 256 * 2**20


class _BatchLength:
    """The batch size ``B``, and which argument set it (named in a mismatch)."""

    def __init__(self) -> None:
        self.size: int | None = None
        self.source = ""

    def add(self, name: str, length: int, what: str) -> None:
        if length == 0:
            raise InputError(f"{name} has no {what}: the batch is empty (B = 0)")
        if self.size is not None and length != self.size:
            raise InputError(
                f"{name} has {length} {what} but {self.source}: every batched argument needs "
                "the same length B"
            )
        if self.size is None:
            self.size, self.source = length, f"{name} has {length}"

    def require(self) -> int:
        """``B``; at least one argument must set it."""
        if self.size is None:
            raise InputError(
                "nothing to batch: give x0s of shape (B, n) or gains as arrays of shape (B,)"
            )
        return self.size


def _batched_gains(law: SeekingLaw, gains: Any, length: _BatchLength) -> dict[str, np.ndarray]:
    gains = check_mapping("gains", gains, what="gain arrays")
    known = law.gains()
    unknown = set(gains) - set(known)
    if unknown:
        raise InputError(
            f"gains names unknown gain(s) {sorted(unknown)} for the {law.name} law; its gains "
            f"are {sorted(known)}"
        )
    out = {}
    for name, value in gains.items():
        arr = as_real_array(f"gains[{name!r}]", value, what="an array of positive gains")
        if arr.ndim > 1:
            raise InputError(f"gains[{name!r}] must be a number or a 1-D array, got {arr.shape}")
        if not np.all(arr > 0):
            raise InputError(f"gains[{name!r}] must be positive")
        if arr.ndim == 1:
            length.add(f"gains[{name!r}]", arr.size, "entries")
        out[name] = arr
    return out


def _batched_seeds(seeds: Any, length: _BatchLength) -> np.ndarray | None:
    """Seeds as int64 (the same key alone and in a batch: no float or uint32 on the way)."""
    if seeds is None:
        return None
    arr = np.asarray(seeds, dtype=object) if not isinstance(seeds, np.ndarray) else seeds
    flat = np.ravel(arr)
    ok = arr.ndim <= 1 and all(
        isinstance(s, int | np.integer) and not isinstance(s, bool | np.bool_) for s in flat
    )
    if not ok or any(not 0 <= int(s) <= MAX_SEED for s in flat):
        raise InputError(
            "seeds must be integers in [0, 2**63 - 1], one per member (shape (B,)) or one "
            f"shared, got {seeds!r}"
        )
    out = np.asarray([int(s) for s in flat], dtype=np.int64).reshape(arr.shape)
    if out.ndim == 1:
        length.add("seeds", out.size, "entries")
    return out


def _member(base, gain_values):
    """The chunk's loop with one member's gains."""
    return eqx.tree_at(lambda lp: lp.law, base, base.law.with_gains(**gain_values))


@eqx.filter_jit
def _run_chunk(base, gains, X0, V0, seeds, init, ts, numbers, static):
    """One chunk: ``solve`` vmapped over gain sets, initial states and seeds
    (compiled once per law structure, chunk size and number of saved times)."""
    options, sampled = static

    def one(gain_values, x0, v0, seed):
        loop = _member(base, gain_values)
        key = None if seed is None else jax.random.key(seed)
        if key is not None:  # the same seed as the noise's: ns.simulate's key= seeds both
            loop = eqx.tree_at(lambda lp: lp.network, loop, loop.network.with_key(key))
        return solve(loop, loop.initial_state(x0, v0, init), ts, **_options(options, numbers,
                     sampled), key=key)  # fmt: skip

    return jax.vmap(one)(gains, X0, V0, seeds)


@eqx.filter_jit
def _run_chunk_shared(base, gains, X0, V0, init, ts, numbers, static):
    """One chunk as one :class:`~nashseek.core.batched.BatchedLoop` of all its members,
    solved by :func:`~nashseek.solve` with the steps they share (``stepping="shared"``)."""
    options, sampled = static
    loop = BatchedLoop.from_vmapped(lambda g: _member(base, g), gains)
    return solve(loop, loop.initial_state(X0, V0, init), ts, **_options(options, numbers,
                 sampled))  # fmt: skip


def _options(options: tuple, numbers: dict[str, Any], sampled: tuple | None) -> dict[str, Any]:
    """The solve options of a chunk: the static ones, the numbers as traced leaves, and a
    sample period with its horizon as concrete numbers (they set how many periods run)."""
    out = dict(options)
    if sampled is not None:
        t0, t1, period = sampled
        return {**out, "t0": t0, "t1": t1, "sample_period": period}
    return {**out, **numbers}


def _static_options(run: Run) -> tuple:
    """The hashable (static) solve options of a run."""
    opts = run.solve_options()
    for name in ("t0", "t1", "rtol", "atol", "divergence_bound", "dt", "key", "sample_period"):
        opts.pop(name, None)
    return tuple(sorted(opts.items(), key=lambda kv: kv[0]))


@renamed(strategy="law")
@cost_failures_named()
def simulate_batch(
    game: AbstractGame,
    law: SeekingLaw,
    x0s: Any,
    t1: float,
    *,
    gains: Mapping[str, Any] | None = None,
    graph: Any = None,
    v0s: Any = None,
    ts: Any = None,
    init: dict[str, Any] | None = None,
    t0: float = 0.0,
    n_points: int = 101,
    solver: Any = None,
    rtol: float = DEFAULTS["rtol"],
    atol: float = DEFAULTS["atol"],
    max_steps: int = DEFAULTS["max_steps"],
    divergence_bound: float = DEFAULTS["divergence_bound"],
    coordinates: str = DEFAULTS["coordinates"],
    save: Save | str = "trajectories",
    chunk_size: int | None = None,
    progress: bool | None = None,
    measurement: Any = None,
    actuator: Any = None,
    noise: Any = None,
    seeds: Any = None,
    dt: float | None = None,
    sample_period: float | None = None,
    stepping: str = "independent",
    plants: Any = None,
    trigger: Any = None,
    delay: int | None = None,
    loss: float | None = None,
    quantum: float | None = None,
    network: Any = None,
) -> SimulationResult:
    """Simulate many initial conditions and gain sets in one compiled call.

    The batch size ``B`` is the length of every batched argument: ``x0s`` of
    shape ``(B, n)`` (or ``(n,)``, shared), ``v0s`` likewise, each entry of
    ``gains`` an array of shape ``(B,)`` (or a number, shared) and ``seeds``.
    Members run in chunks of ``chunk_size``; each chunk is one vmapped
    :func:`~nashseek.solve`, and every chunk (the last one padded) reuses the
    same compiled program.

    Parameters
    ----------
    game, law, graph, t1, ts, t0, n_points, init
        As for :func:`nashseek.simulate` (``init`` is shared by the members).
    solver, rtol, atol, max_steps, divergence_bound, coordinates
        As for :func:`nashseek.simulate` (a batch does not run the IMEX solver).
    measurement, actuator, sample_period, plants
        As for :func:`nashseek.simulate`, shared by the members.
    trigger, delay, loss, quantum, network
        Communication, as for :func:`nashseek.simulate`, shared by the members (a
        distributed law in sampled-data control). With ``loss``, each member loses its
        own messages: those of ``ns.simulate(..., key=seeds[b])``.
    x0s, v0s
        Initial actions and velocities, ``(B, n)`` or ``(n,)``.
    gains
        Gains to vary by name (the paper's names), e.g. ``{"k1": np.geomspace(1, 10, B)}``;
        the law's other gains are shared.
    save
        What to keep, as for :func:`nashseek.simulate` (an :class:`~nashseek.Save` or a
        short name): by default ``"trajectories"`` (``x``, ``v`` and the signals at
        every saved time, no estimator states); ``"final"`` keeps only the final
        states, for batches too large to hold.
    chunk_size
        Members per compiled call; by default as many as fit in about 256 MB of
        trajectories.
    progress
        Show a progress bar over chunks (default: when there is more than one).
    noise, dt
        Measurement noise and the constant step of the noisy runs, as for
        :func:`nashseek.simulate`.
    stepping
        ``"independent"`` (default): every member is its own vmapped
        :func:`~nashseek.solve`, with its own steps. ``"shared"``: each chunk
        is one :class:`~nashseek.core.batched.BatchedLoop` of all its members,
        solved by ``solve`` with the same steps, chosen so that the worst member
        meets ``rtol`` and ``atol``: fewer, wider operations per step, so faster
        where members need similar steps (see ``docs/performance.md``), and every
        member takes as many steps as the hardest one. It steps on every switch of a
        :class:`~nashseek.GraphSchedule`, as ``simulate`` does. A member that
        diverges is frozen and reported; the others go on. Not for noisy runs.
    seeds
        Seeds of the members' random draws (their Brownian paths with ``noise``, their
        lost messages with ``loss``), integers in ``[0, 2**63 - 1]`` of shape ``(B,)``
        (or one, shared); by default ``0, 1, ..., B-1``, so that every member sees its
        own noise and losses. Member ``b`` equals ``ns.simulate(..., key=seeds[b])``.

    Returns
    -------
    SimulationResult
        Every array with a leading member axis ``B`` (``result[b]`` is member ``b``).
        A sampled run of a distributed law has ``broadcasts`` of shape ``(B, N)``,
        ``broadcast_times`` per member and ``stats["broadcasts"]``,
        ``stats["messages"]`` and ``stats["delivered"]`` of shape ``(B,)``.
        Failed members are listed by index (:attr:`~nashseek.SimulationResult.failed`)
        with a :class:`~nashseek.errors.NashseekWarning`; their numbers are NaN.
    """
    if not isinstance(law, SeekingLaw):
        raise InputError(
            "law must be a seeking law such as ns.observer_based(k1=..., k2=..., k3=...), "
            f"got {type(law).__name__}"
        )
    n = game.n if isinstance(game, AbstractGame) else None
    length = _BatchLength()
    batched = _batched_gains(law, gains, length)
    seeds_arr = _batched_seeds(seeds, length)
    X0, V0 = _initial_states(x0s, v0s, n, length)
    size = length.require()
    stepping = check_choice("stepping", stepping, ("independent", "shared"))
    run = prepare(
        game, law, X0[0], t1, graph=graph, v0=V0[0], ts=ts, init=init, t0=t0,
        n_points=n_points, solver=solver, rtol=rtol, atol=atol, max_steps=max_steps,
        divergence_bound=divergence_bound, coordinates=coordinates, measurement=measurement,
        actuator=actuator, save=save, sample_period=sample_period, noise=noise,
        key=0, dt=dt, members=size, auto_imex=False, plants=plants, trigger=trigger,
        delay=delay, loss=loss, quantum=quantum, network=network,
    )  # fmt: skip
    _check_batch_options(run, seeds, stepping, progress, X0, V0)
    chunk_size = _chunk_size(run, size, chunk_size)
    all_gains = {
        k: np.broadcast_to(batched.get(k, v), (size,)).astype(float)
        for k, v in run.loop.law.gains().items()  # (the loop's: gains "auto" chose)
    }
    seeds_all = _member_seeds(run, seeds_arr, size)
    sol, wall, chunks = _solve_chunks(
        run, all_gains, X0, V0, seeds_all, chunk_size, stepping, progress
    )
    stats = {
        **run.stats((sol.num_steps, sol.num_accepted_steps, sol.num_rejected_steps), wall),
        "stepping": stepping,
        "chunk_size": chunk_size,
        "chunks": chunks,
        **({} if seeds_all is None else {"seeds": seeds_all.tolist()}),
    }
    for name in ("num_steps", "num_accepted_steps", "num_rejected_steps"):
        stats.pop(name)  # (per member, in the result)
    stats.update(_why_failed(run, sol, all_gains))
    result = _failed_as_nan(pack(sol, run, graph, stats), all_gains, X0)
    return _reported(with_communication(result, run, sol, graph), run, delay)


def _reported(result: SimulationResult, run: Run, delay: Any) -> SimulationResult:
    """The result, its failed members and those that grow away from the rest point warned
    of (:func:`~nashseek.edge.growth.check_batch_growth`, recorded in ``stats["growing"]``)."""
    _warn_failed(result, run.t1)
    growing = check_batch_growth(run.loop, result.t, result.x, likely_cause(run, delay))
    if growing:
        result.stats["growing"] = growing
    return result


def _warn_failed(result: SimulationResult, t1: float) -> None:
    """A warning naming the first failed members, if any failed."""
    if result.ok.all():
        return
    shown = dict(list(result.failures().items())[:5])
    warnings.warn(
        f"{int((~result.ok).sum())} of {len(result)} batch members did not reach t1 = {t1:g}"
        f" (their numbers are NaN); e.g. {shown}. See SimulationResult.failures().",
        NashseekWarning,
        stacklevel=4,
    )


def _check_batch_options(
    run: Run, seeds: Any, stepping: str, progress: Any, X0: np.ndarray, V0: np.ndarray
) -> None:
    """What a batch cannot run, refused before anything is compiled."""
    check_frozen_velocities(run.loop, X0, V0, "v0s")  # (prepare saw member 0 alone)
    for member in range(1, np.shape(X0)[0]):
        check_models_at(run.loop, np.asarray(X0)[member])
    if isinstance(run.solver, IMEX):
        raise InputError(
            "solver='imex' runs single simulations (ns.simulate) of large networks; "
            "simulate_batch does not run it: use an explicit or implicit diffrax solver"
        )
    if seeds is not None and not _random(run):
        raise InputError(
            "seeds are the members' Brownian paths and lost messages: they need noise= or "
            "loss= (a batch without either has nothing to seed)"
        )
    if stepping == "shared" and run.noisy:
        raise InputError(
            "stepping='shared' runs deterministic batches; a noisy batch steps each member "
            "on its own Brownian path: use stepping='independent'"
        )
    if stepping == "shared" and run.loop.network.communicates:
        raise InputError(
            "stepping='shared' is for continuous-time steps; a batch with communication "
            "(trigger, delay, loss, quantum, network) runs sampled periods, which every "
            "member takes anyway: use stepping='independent'"
        )
    if progress is not None and not isinstance(progress, bool):
        raise InputError(f"progress must be True, False or None, got {progress!r}")


def _random(run: Run) -> bool:
    """Whether the members' runs draw random numbers (noise, or a lossy network)."""
    return run.noisy or run.loop.network.random


def _member_seeds(run: Run, seeds: np.ndarray | None, size: int) -> np.ndarray | None:
    """Every member's seed (int64): as given, or ``0, 1, ..., B-1``; None without noise
    or losses."""
    if not _random(run):
        return None
    if seeds is None:
        return np.arange(size, dtype=np.int64)
    return np.broadcast_to(seeds, (size,))


def _initial_states(x0s: Any, v0s: Any, n: int | None, length: _BatchLength):
    """``X0`` and ``V0`` of shape ``(B, n)`` once ``B`` is known (broadcast later)."""
    what = f"initial actions of shape (B, {n}) or ({n},)"
    x0s = as_real_array("x0s", x0s, what=what)
    v0s = np.zeros(x0s.shape[-1:]) if v0s is None else as_real_array(
        "v0s", v0s, what="initial velocities")  # fmt: skip
    for name, arr in (("x0s", x0s), ("v0s", v0s)):
        if (n is not None and arr.shape[-1:] != (n,)) or arr.ndim not in (1, 2):
            raise InputError(f"{name} must have shape (B, {n}) or ({n},), got {arr.shape}")
        if arr.ndim == 2:
            length.add(name, arr.shape[0], "rows")
    size = length.size or 1
    return np.broadcast_to(x0s, (size, x0s.shape[-1])), np.broadcast_to(v0s, (size, v0s.shape[-1]))


def _chunk_size(run: Run, size: int, chunk_size: Any) -> int:
    # bytes per member inside a compiled chunk: the saved signals (x, v, u, u_applied,
    # w_hat and the consensus error) at every saved time, plus the solver's working copies
    # of the whole state (estimate matrices included: about a dozen stages and buffers)
    n = run.loop.game.n
    state_size = int(ravel_pytree(run.state0)[0].size)
    kept = state_size if run.save.states else 5 * n + 1
    per_member = 8 * (run.ts.size * kept + 12 * state_size)
    if chunk_size is None:
        chunk_size = int(max(1, min(size, CHUNK_BYTES // max(per_member, 1))))
    return min(check_int("chunk_size", chunk_size, minimum=1), size)


def _solve_chunks(run, all_gains, X0, V0, seeds_all, chunk_size, stepping, progress):
    """Every chunk's vmapped solution, concatenated: ``(solution, wall time, chunks)``."""
    size = X0.shape[0]
    ts = run.ts if run.save.trajectories else np.asarray([run.t1])
    numbers = {k: np.float64(v) for k, v in (("t0", run.t0), ("t1", run.t1), ("rtol", run.rtol),
               ("atol", run.atol), ("divergence_bound", run.divergence_bound))}  # fmt: skip
    if run.dt is not None:
        numbers["dt"] = np.float64(run.dt)
    sampled = None if run.sample_period is None else (run.t0, run.t1, run.sample_period)
    static = (_static_options(run), sampled)
    chunks = range(0, size, chunk_size)
    show = len(chunks) > 1 if progress is None else progress
    parts = []
    start = time.perf_counter()
    for lo in tqdm(chunks, disable=not show, desc="batch", unit="chunk"):
        idx = np.minimum(np.arange(lo, lo + chunk_size), size - 1)  # pad the last chunk
        chunk_gains = {k: v[idx] for k, v in all_gains.items()}
        if stepping == "shared":
            out = _run_chunk_shared(
                run.loop, chunk_gains, X0[idx], V0[idx], run.init, ts, numbers, static
            )
        else:
            seeds = None if seeds_all is None else seeds_all[idx]
            out = _run_chunk(
                run.loop, chunk_gains, X0[idx], V0[idx], seeds, run.init, ts, numbers, static
            )
        take = min(chunk_size, size - lo)
        parts.append(jax.tree_util.tree_map(lambda a, take=take: np.asarray(a)[:take], out))
    wall = time.perf_counter() - start
    sol = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)
    return sol, wall, len(chunks)


#: Failed members whose right-hand side is probed for non-finite values (the first ones).
PROBED_FAILURES = 5


def _why_failed(run: Run, sol: Any, gains: dict[str, np.ndarray]) -> dict[str, Any]:
    """For members that ran out of steps or failed: where the field is not finite (a NaN
    gradient names its player, as :func:`~nashseek.simulate` does) rather than stiffness."""
    outcome = np.asarray(sol.result)
    stuck = np.flatnonzero((outcome == Outcome.MAX_STEPS) | (outcome == Outcome.FAILED))
    reasons = {}
    for b in stuck[:PROBED_FAILURES]:
        loop = _member(run.loop, {k: v[b] for k, v in gains.items()})
        state = jax.tree_util.tree_map(lambda a, b=b: a[b], sol.final_state)
        bad = nonfinite_rhs(loop, float(sol.t_final[b]), state)
        if bad is not None:
            reasons[int(b)] = f"the right-hand side is not finite there: {bad}"
    return {"failure_reasons": reasons} if reasons else {}


def _failed_as_nan(result: SimulationResult, gains: dict, X0: np.ndarray) -> SimulationResult:
    """Failed members' numbers as NaN (they never come back as numbers), and the members'
    gains and initial actions."""
    bad = ~np.asarray(result.ok)

    def nan(a):
        if a is None:
            return None
        a = np.array(a, dtype=float)
        a[bad] = np.nan
        return a

    arrays = ("x", "v", "u", "u_applied", "w_hat", "final_x", "final_v")
    return replace(
        result,
        **{name: nan(getattr(result, name)) for name in arrays},
        estimates={k: nan(a) for k, a in result.estimates.items()},
        gains={k: np.array(v) for k, v in gains.items()},
        x0=np.array(X0),
    )
