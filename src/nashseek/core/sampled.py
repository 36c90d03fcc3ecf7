"""Sampled-data control: each controller runs in discrete time with period ``Ts``.

At every sample ``t_k = t0 + k Ts`` each player reads its sampled position
(and its neighbours' last broadcast estimates), computes its input from its
estimator states and holds it until ``t_{k+1}``; its estimator states advance
by the exact zero-order-hold solution of their linear dynamics, and the plant
by the exact double-integrator step (:meth:`~nashseek.ClosedLoop.sampled_step`).
There is no ODE solver: the run is a scan of one-period maps, exact between
samples, and states between samples come from the same map over part of a
period. :func:`~nashseek.solve` runs this path when given ``sample_period``; it ends,
as the continuous path does, in :func:`~nashseek.core.solution.assemble`.
"""

from __future__ import annotations

from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._validation import check_choice
from ..errors import InputError
from .loop import AbstractLoop
from .solution import HELD_SIGNALS, Solution, assemble, outcome
from .state import State

__all__ = [
    "solve_sampled",
    "period_map",
    "count_periods",
    "period_spectral_radius",
    "stable_period",
]


def period_map(loop: AbstractLoop, t: Any, s: State, dt: Any) -> State:
    """One sample-and-hold period, with the held input dropped (state to state)."""
    return loop.sampled_step(t, s, dt)._replace(hold={})


@eqx.filter_jit
def _period_jacobian(loop, at, dt):
    # the network part's counters (integers) are not states of the linear map
    floats, ints = eqx.partition(at, eqx.is_inexact_array)
    flat, unravel = ravel_pytree(floats)

    def step(y):
        moved = period_map(loop, 0.0, eqx.combine(unravel(y), ints), dt)
        return ravel_pytree(eqx.filter(moved, eqx.is_inexact_array))[0]

    return jax.jacfwd(step)(flat)


def period_spectral_radius(loop: AbstractLoop, at: State, dt: float) -> float:
    """``ρ`` of the Jacobian of one sample-and-hold period of ``dt`` at ``at`` (over every
    real state, the network part's memory included)."""
    M = np.asarray(_period_jacobian(loop, at, jnp.asarray(dt, dtype=jnp.float64)))
    frozen = [
        np.ravel(mask)
        for leaf, mask in zip(
            jax.tree_util.tree_leaves(at), jax.tree_util.tree_leaves(loop.frozen(at)), strict=True
        )
        if eqx.is_inexact_array(leaf)
    ]
    if frozen and np.concatenate(frozen).any():  # (entries that are no states: see frozen)
        free = ~np.concatenate(frozen).astype(bool)
        M = M[np.ix_(free, free)]
    if not np.all(np.isfinite(M)):
        return np.inf
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def stable_period(
    loop: AbstractLoop,
    at: State,
    *,
    shortest: float = 1e-4,
    longest: float = 10.0,
    rtol: float = 1e-6,
    points: int = 60,
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """The scan of ``ρ`` over a geometric grid of periods from ``shortest`` towards
    ``longest``, up to its first unstable period, and the bisected first crossing of
    ``ρ = 1`` (None where every period is stable; see
    :func:`~nashseek.analysis.max_sample_period`, which explains the result)."""
    grid = np.geomspace(shortest, longest, points)
    # shortest first, up to the first unstable period: the bound needs no more, and the
    # longest periods cost the most where a part's step integrates in substeps
    rho_list: list[float] = []
    for T in grid:
        rho_list.append(period_spectral_radius(loop, at, T))
        if rho_list[-1] >= 1:
            break
    rho, grid = np.array(rho_list), grid[: len(rho_list)]
    if rho[-1] < 1:
        return grid, rho, None
    if len(rho) == 1:
        return grid, rho, 0.0
    lo, hi = grid[-2], grid[-1]
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if period_spectral_radius(loop, at, mid) < 1:
            lo = mid
        else:
            hi = mid
    return grid, rho, float(lo)


def count_periods(t0: float, t1: float, sample_period: float) -> int:
    """The number of whole periods in ``[t0, t1]`` (a period that ends within 1e-9
    periods of ``t1`` counts)."""
    return int(np.floor((t1 - t0) / sample_period + 1e-9))


@eqx.filter_jit
def _run(loop, state0, ts, t0, t1, period, n_periods, bound, save):
    # each saved time's last sample k_j; the state is advanced period by period and only
    # what is saved at t_j is kept (memory: the saved outputs, never every period), but
    # for the loop's own record of each period (the broadcasts of a network part)
    k = jnp.clip(jnp.floor((ts - t0) / period + 1e-9).astype(jnp.int64), 0, n_periods)
    tau = ts - (t0 + k * period)
    never = jnp.asarray(n_periods, dtype=jnp.int64) + 1
    record0 = loop.record(state0)
    book0 = (
        None
        if record0 is None
        else jnp.zeros((n_periods + 1,) + jnp.shape(record0), dtype=jnp.asarray(record0).dtype)
    )

    def keep(book, k_now, s):
        return None if book is None else book.at[k_now].set(loop.record(s))

    def advance(carry, target):
        def period_step(c):
            k_now, s, first_bad, book = c
            healthy = loop.alive(s, bound)
            first_bad = jnp.where((first_bad == never) & ~healthy, k_now, first_bad)
            s = period_map(loop, t0 + k_now * period, s, period)
            return k_now + 1, s, first_bad, keep(book, k_now, s)

        return jax.lax.while_loop(lambda c: c[0] < target, period_step, carry)

    def saved(carry, inputs):
        kj, tj = inputs
        carry = advance(carry, kj)
        s, t_k = carry[1], t0 + kj * period
        moved = loop.sampled_step(t_k, s, tj)
        out = {"x": moved.x, "v": moved.v, "signals": {}}
        if save != "plant":
            held = loop.signals(t_k, s)  # u, u_applied, w_hat: what the period holds
            now = loop.signals(t_k + tj, moved._replace(hold={}))  # y, consensus error at t
            out["signals"] = {**now, **{key: held[key] for key in HELD_SIGNALS}}
        if save == "all":
            out["states"] = {**moved.gradient, **moved.velocity}
        return carry, out

    first_bad0 = jnp.full(jnp.shape(loop.alive(state0, bound)), never)
    carry, outs = jax.lax.scan(saved, (jnp.int64(0), state0, first_bad0, book0), (k, tau))
    _, last, first_bad, book = advance(carry, jnp.int64(n_periods))
    first_bad = jnp.where((first_bad == never) & ~loop.alive(last, bound), n_periods, first_bad)
    healthy = first_bad == never
    rest = t1 - (t0 + n_periods * period)
    final = loop.sampled_step(t0 + n_periods * period, last, rest)
    # a sample at t1 itself acts on nothing: it sends nothing and counts no broadcast
    acts = rest > 1e-9 * period
    final = final._replace(
        network=jax.tree_util.tree_map(
            lambda a, b: jnp.where(acts, a, b), final.network, last.network
        )
    )
    return assemble(
        loop,
        ts,
        outs,
        final._replace(hold={}),
        outcome(diffrax.RESULTS.successful, healthy),
        jnp.where(healthy, t1, t0 + first_bad * period),
        (jnp.asarray(n_periods), jnp.asarray(n_periods), jnp.asarray(0)),
        None,
        None if book is None else book.at[n_periods].set(jnp.where(acts, loop.record(final), 0)),
    )


def solve_sampled(
    loop: AbstractLoop,
    state0: State,
    ts: Any,
    *,
    sample_period: float,
    t0: float = 0.0,
    t1: float | None = None,
    divergence_bound: float = 1e8,
    save: str = "all",
    max_periods: int | None = None,
) -> Solution:
    """Sampled-data control from ``state0`` (see the module docstring).

    ``num_steps`` of the :class:`~nashseek.Solution` counts the periods. A
    state that leaves ``divergence_bound`` or becomes non-finite at a sample
    gives :attr:`~nashseek.Outcome.DIVERGED` with that sample's time.
    ``save="signals"`` keeps ``x``, ``v`` and the signals only, as in
    :func:`~nashseek.solve`. More than ``max_periods`` periods raise
    :class:`~nashseek.errors.InputError` before anything runs.
    """
    # t0, t1 and the period set how many periods run: concrete numbers; the saved times
    # may be traced (a batch passes them to its compiled chunks)
    ts = jnp.asarray(ts, dtype=jnp.float64)
    t0 = float(t0)
    t1 = float(ts[-1]) if t1 is None else float(t1)
    sample_period = float(sample_period)
    n_periods = count_periods(t0, t1, sample_period)
    if max_periods is not None and n_periods > max_periods:
        raise InputError(
            f"sample_period = {sample_period:g} over [{t0:g}, {t1:g}] runs {n_periods} periods, "
            f"more than max_steps = {max_periods}: lengthen the period or raise max_steps"
        )
    state0 = state0._replace(hold={})
    # the number of periods is a leaf (one program for every period and horizon), unless
    # the loop keeps a record of each period, whose book it shapes
    books = eqx.filter_eval_shape(loop.record, state0) is not None
    return _run(
        loop,
        state0,
        ts,
        np.float64(t0),
        np.float64(t1),
        np.float64(sample_period),
        n_periods if books else np.int64(n_periods),
        np.float64(divergence_bound),
        check_choice("save", save, ("all", "signals", "plant")),
    )
