"""Batches: many simulations of one law structure in one compiled call.

:func:`simulate_batch` vmaps the pure core :func:`~nashseek.solve` over
initial conditions and gains (any combination), in chunks of a fixed size so
that memory stays bounded and every chunk reuses one compiled program. A
member that fails is reported by its index; it never comes back as numbers.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Float, Int
from tqdm import tqdm

from .._validation import (
    as_real_array,
    check_choice,
    check_int,
    check_mapping,
    check_times,
)
from ..core.batched import BatchedLoop
from ..core.closed_loop import closed_loop
from ..core.imex import IMEX
from ..core.solve import Outcome, solve
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError, NashseekWarning
from ..laws._base import SeekingLaw
from ..models.measurement import MeasurementNoise
from ..models.schedule import GraphSchedule
from .simulate import check_noise_options, check_solver_options, noise_measurement, noise_stats

__all__ = ["BatchResult", "simulate_batch"]

#: Trajectory memory per chunk when ``chunk_size`` is not given.
CHUNK_BYTES = 256 * 2**20


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The results of :func:`simulate_batch`, member ``b`` along the first axis.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Saved times.
    x, v : ndarray, shape (B, T, n), or None
        Trajectories (``save="trajectories"``); NaN for failed members.
    final_x, final_v : ndarray, shape (B, n)
        States at ``t1``; NaN for failed members.
    outcome : ndarray of int, shape (B,)
        :class:`~nashseek.Outcome` code per member.
    t_final : ndarray, shape (B,)
        Time each member reached.
    num_steps : ndarray of int, shape (B,)
        Solver steps per member.
    x0s : ndarray, shape (B, n)
        Initial actions.
    gains : dict of ndarray, shape (B,)
        Every gain of the law, per member.
    stats : dict
        Wall time, chunking, solver.
    """

    t: Float[np.ndarray, " T"]
    x: Float[np.ndarray, "B T n"] | None
    v: Float[np.ndarray, "B T n"] | None
    final_x: Float[np.ndarray, "B n"]
    final_v: Float[np.ndarray, "B n"]
    outcome: Int[np.ndarray, " B"]
    t_final: Float[np.ndarray, " B"]
    num_steps: Int[np.ndarray, " B"]
    x0s: Float[np.ndarray, "B n"]
    gains: dict[str, Float[np.ndarray, " B"]]
    strategy: SeekingLaw
    game: AbstractGame
    stats: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.outcome)

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of the members that reached ``t1``."""
        return self.outcome == Outcome.SUCCESS

    @property
    def failed(self) -> np.ndarray:
        """Indices of the members that did not reach ``t1``."""
        return np.flatnonzero(~self.ok)

    def failures(self) -> dict[int, str]:
        """``{index: what happened}`` for every failed member."""
        return {
            int(b): f"{Outcome(int(self.outcome[b])).name.lower()} at t = {self.t_final[b]:.6g}"
            for b in self.failed
        }

    def distance_to(self, x_star: Any) -> Float[np.ndarray, "B T"]:
        """``‖x(t) - x*‖`` per member and time, shape ``(B, T)`` (needs trajectories)."""
        if self.x is None:
            raise InputError("distance_to needs trajectories: run with save='trajectories'")
        x_star = self.game.check_action("x_star", x_star)
        return np.linalg.norm(self.x - x_star, axis=-1)

    def final_distance_to(self, x_star: Any) -> Float[np.ndarray, " B"]:
        """``‖x(t1) - x*‖`` per member, shape ``(B,)``."""
        x_star = self.game.check_action("x_star", x_star)
        return np.linalg.norm(self.final_x - x_star, axis=-1)

    def __repr__(self) -> str:
        return (
            f"BatchResult({self.strategy!r}, B={len(self)}, T={len(self.t)}, "
            f"failed={len(self.failed)})"
        )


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


def _batched_gains(law: SeekingLaw, gains: Any, length: _BatchLength) -> dict[str, np.ndarray]:
    gains = check_mapping("gains", gains, what="gain arrays")
    known = law.gains()
    unknown = set(gains) - set(known)
    if unknown:
        raise InputError(
            f"gains names unknown gain(s) {sorted(unknown)} for the {law.kind} law; its gains "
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


def _member(base, gain_values):
    """The chunk's loop with one member's gains."""
    return eqx.tree_at(lambda lp: lp.law, base, base.law.with_gains(**gain_values))


@eqx.filter_jit
def _run_chunk(base, gains, X0, V0, seeds, ts, numbers, solver, max_steps, coordinates, save):
    """One chunk: ``solve`` vmapped over gain sets, initial states and seeds
    (compiled once per law structure, chunk size and number of saved times)."""

    def one(gain_values, x0, v0, seed):
        loop = _member(base, gain_values)
        sol = solve(
            loop,
            loop.initial_state(x0, v0),
            ts,
            t0=numbers["t0"],
            t1=numbers["t1"],
            solver=solver,
            rtol=numbers["rtol"],
            atol=numbers["atol"],
            max_steps=max_steps,
            divergence_bound=numbers["bound"],
            coordinates=coordinates,
            key=None if seed is None else jax.random.key(seed),
            dt0=numbers.get("dt"),
            save="signals",  # a batch keeps x and v at most, never the estimate matrices
        )
        keep = (sol.x, sol.v) if save == "trajectories" else (None, None)
        final = sol.final_state
        return keep, final.x, final.v, sol.result, sol.t_final, sol.num_steps

    return jax.vmap(one)(gains, X0, V0, seeds)


@eqx.filter_jit
def _run_chunk_shared(base, gains, X0, V0, ts, numbers, solver, max_steps, coordinates, save):
    """One chunk as one :class:`~nashseek.core.batched.BatchedLoop` of all its members,
    solved by :func:`~nashseek.solve` with the steps they share (``stepping="shared"``):
    the outputs of :func:`_run_chunk`."""
    loop = BatchedLoop.from_vmapped(lambda g: _member(base, g), gains)
    sol = solve(
        loop,
        loop.initial_state(X0, V0),
        ts,
        t0=numbers["t0"],
        t1=numbers["t1"],
        solver=solver,
        rtol=numbers["rtol"],
        atol=numbers["atol"],
        max_steps=max_steps,
        divergence_bound=numbers["bound"],
        coordinates=coordinates,
        save="signals",
    )
    keep = (sol.x, sol.v) if save == "trajectories" else (None, None)
    final = sol.final_state
    return keep, final.x, final.v, sol.result, sol.t_final, sol.num_steps


def simulate_batch(
    game: AbstractGame,
    strategy: SeekingLaw,
    x0s: Any,
    t1: float,
    *,
    gains: Mapping[str, Any] | None = None,
    graph: Graph | GraphSchedule | None = None,
    v0s: Any = None,
    ts: Any = None,
    t0: float = 0.0,
    n_points: int = 101,
    solver: Any = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = 200_000,
    divergence_bound: float = 1e8,
    coordinates: str = "state",
    save: str = "trajectories",
    chunk_size: int | None = None,
    progress: bool | None = None,
    noise: MeasurementNoise | None = None,
    seeds: Any = None,
    dt: float | None = None,
    stepping: str = "independent",
) -> BatchResult:
    """Simulate many initial conditions and gain sets in one compiled call.

    The batch size ``B`` is the length of every batched argument: ``x0s`` of
    shape ``(B, n)`` (or ``(n,)``, shared), ``v0s`` likewise, and each entry
    of ``gains`` an array of shape ``(B,)`` (or a number, shared). Members run
    in chunks of ``chunk_size``; each chunk is one vmapped :func:`~nashseek.solve`,
    and every chunk (the last one padded) reuses the same compiled program.

    Parameters
    ----------
    game, strategy, graph, t1, ts, t0, n_points
        As for :func:`nashseek.simulate`.
    solver, rtol, atol, max_steps, divergence_bound, coordinates
        As for :func:`nashseek.simulate`.
    x0s, v0s
        Initial actions and velocities, ``(B, n)`` or ``(n,)``.
    gains
        Gains to vary by name (the paper's names), e.g. ``{"k1": np.geomspace(1, 10, B)}``;
        the law's other gains are shared.
    save
        ``"trajectories"`` keeps ``x`` and ``v`` at every saved time; ``"final"``
        keeps only the final states, for batches too large to hold.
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
        is one ODE of all its members with the same steps, chosen so that the
        worst member meets ``rtol`` and ``atol``; fewer, wider operations per
        step, so faster where members need similar steps (about 1.9× on the
        paper's example, see ``docs/performance.md``), and every member takes
        as many steps as the hardest one. A member that diverges is frozen and
        reported; the others go on. Not for noisy runs.
    seeds
        Seeds of the members' Brownian paths, non-negative integers of shape
        ``(B,)`` (or one, shared); by default ``0, 1, ..., B-1``, so that every
        member sees its own noise. Member ``b`` equals
        ``ns.simulate(..., noise=noise, key=seeds[b])``.

    Returns
    -------
    BatchResult
        Failed members are listed by index (:attr:`BatchResult.failed`) with a
        :class:`~nashseek.errors.NashseekWarning`; their numbers are NaN.
    """
    t0, t1, ts_np = check_times(t0, t1, ts, n_points)
    base = closed_loop(
        game, strategy, graph, measurement=noise_measurement(noise, None), horizon=t1
    )
    n = game.n
    length = _BatchLength()
    batched = _batched_gains(strategy, gains, length)
    noisy = base.brownian_dim() > 0
    if seeds is not None:
        seeds = as_real_array("seeds", seeds, what="non-negative integer seeds of shape (B,)")
        if seeds.ndim > 1 or np.any(seeds < 0) or np.any(seeds != np.round(seeds)):
            raise InputError(
                f"seeds must be non-negative integers of shape (B,) or one integer, got {seeds!r}"
            )
        if seeds.ndim == 1:
            length.add("seeds", seeds.size, "entries")
    x0s = as_real_array("x0s", x0s, what=f"initial actions of shape (B, {n}) or ({n},)")
    v0s = np.zeros(n) if v0s is None else as_real_array("v0s", v0s, what="initial velocities")
    for name, arr in (("x0s", x0s), ("v0s", v0s)):
        if arr.shape[-1:] != (n,) or arr.ndim not in (1, 2):
            raise InputError(f"{name} must have shape (B, {n}) or ({n},), got {arr.shape}")
        if arr.ndim == 2:
            length.add(name, arr.shape[0], "rows")
    if length.size is None:
        raise InputError(
            "nothing to batch: give x0s of shape (B, n) or gains as arrays of shape (B,)"
        )
    size = length.size
    solver_obj, rtol, atol, max_steps, divergence_bound, coordinates = check_solver_options(
        solver, rtol, atol, max_steps, divergence_bound, coordinates, stochastic=noisy
    )
    if isinstance(solver_obj, IMEX):
        raise InputError(
            "solver='imex' runs single simulations (ns.simulate) of large networks; "
            "simulate_batch does not run it: use an explicit or implicit diffrax solver"
        )
    s0 = base.initial_state(np.broadcast_to(x0s, (size, n))[0])
    _, dt = check_noise_options(base, s0, 0, dt, t0, t1, max_steps)
    save = check_choice("save", save, ("trajectories", "final"))
    stepping = check_choice("stepping", stepping, ("independent", "shared"))
    if stepping == "shared" and noisy:
        raise InputError(
            "stepping='shared' runs deterministic batches; a noisy batch steps each member "
            "on its own Brownian path: use stepping='independent'"
        )
    # bytes per member inside a compiled chunk: the saved signals (x, v, u, u_applied,
    # w_hat and the consensus error) at every saved time, plus the solver's working copies
    # of the whole state (estimate matrices included: about a dozen stages and buffers)
    state_size = int(ravel_pytree(s0)[0].size)
    per_member = 8 * (ts_np.size * (5 * n + 1) + 12 * state_size)
    if chunk_size is None:
        chunk_size = int(max(1, min(size, CHUNK_BYTES // max(per_member, 1))))
    chunk_size = min(check_int("chunk_size", chunk_size, minimum=1), size)
    if progress is not None and not isinstance(progress, bool):
        raise InputError(f"progress must be True, False or None, got {progress!r}")

    # every member's full gain set, x0 and v0
    all_gains = {
        k: np.broadcast_to(batched.get(k, v), (size,)).astype(float)
        for k, v in strategy.gains().items()
    }
    X0 = np.broadcast_to(x0s, (size, n))
    V0 = np.broadcast_to(v0s, (size, n))
    if not noisy:
        seeds_all = None
    elif seeds is None:
        seeds_all = np.arange(size, dtype=np.uint32)
    else:
        seeds_all = np.broadcast_to(seeds, (size,)).astype(np.uint32)

    numbers = {k: np.float64(v) for k, v in (("t0", t0), ("t1", t1), ("rtol", rtol),
               ("atol", atol), ("bound", divergence_bound))}  # fmt: skip
    if dt is not None:
        numbers["dt"] = np.float64(dt)
    static = (solver_obj, max_steps, coordinates, save)
    chunks = range(0, size, chunk_size)
    show = len(chunks) > 1 if progress is None else progress
    parts = []
    start = time.perf_counter()
    for lo in tqdm(chunks, disable=not show, desc="batch", unit="chunk"):
        idx = np.minimum(np.arange(lo, lo + chunk_size), size - 1)  # pad the last chunk
        chunk_gains = {k: v[idx] for k, v in all_gains.items()}
        if stepping == "shared":
            out = _run_chunk_shared(base, chunk_gains, X0[idx], V0[idx], ts_np, numbers, *static)
        else:
            seeds_chunk = None if seeds_all is None else seeds_all[idx]
            out = _run_chunk(
                base, chunk_gains, X0[idx], V0[idx], seeds_chunk, ts_np, numbers, *static
            )
        out = jax.tree_util.tree_map(np.asarray, out)
        take = slice(0, min(chunk_size, size - lo))
        parts.append(jax.tree_util.tree_map(lambda a, take=take: a[take], out))
    wall = time.perf_counter() - start
    (xs, vs), fx, fv, outcome, t_final, steps = jax.tree_util.tree_map(
        lambda *a: np.concatenate(a), *parts
    )
    outcome = outcome.astype(int)
    bad = outcome != Outcome.SUCCESS
    fx, fv = np.where(bad[:, None], np.nan, fx), np.where(bad[:, None], np.nan, fv)
    if xs is not None:
        xs = np.where(bad[:, None, None], np.nan, xs)
        vs = np.where(bad[:, None, None], np.nan, vs)
    result = BatchResult(
        t=ts_np,
        x=xs,
        v=vs,
        final_x=fx,
        final_v=fv,
        outcome=outcome,
        t_final=t_final,
        num_steps=steps.astype(int),
        x0s=np.array(X0),
        gains={k: np.array(v) for k, v in all_gains.items()},
        strategy=strategy,
        game=game,
        stats={
            "solver": type(solver_obj).__name__,
            "stepping": stepping,
            "chunk_size": chunk_size,
            "chunks": len(chunks),
            "wall_time_s": wall,
            **noise_stats(base, dt),
            **({} if seeds_all is None else {"seeds": seeds_all.tolist()}),
        },
    )
    if bad.any():
        shown = dict(list(result.failures().items())[:5])
        warnings.warn(
            f"{int(bad.sum())} of {size} batch members did not reach t1 = {t1:g} (their "
            f"numbers are NaN); e.g. {shown}. See BatchResult.failures().",
            NashseekWarning,
            stacklevel=2,
        )
    return result
