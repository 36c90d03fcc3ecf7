"""Sampled-data control: each controller runs in discrete time with period ``Ts``.

At every sample ``t_k = t0 + k Ts`` each player reads its sampled position
(and its neighbours' last broadcast estimates), computes its input from its
estimator states and holds it until ``t_{k+1}``; its estimator states advance
by the exact zero-order-hold solution of their linear dynamics, and the plant
by the exact double-integrator step (:meth:`~nashseek.ClosedLoop.sampled_step`).
There is no ODE solver: the run is a scan of one-period maps, exact between
samples, and states between samples come from the same map over part of a
period.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_choice
from .closed_loop import ClosedLoop
from .solve import Outcome, Solution
from .state import State

__all__ = ["solve_sampled", "period_map"]


def period_map(loop: ClosedLoop, t: Any, s: State, dt: Any) -> State:
    """One sample-and-hold period, with the held input dropped (state to state)."""
    return loop.sampled_step(t, s, dt)._replace(hold={})


@eqx.filter_jit
def _run(loop, state0, ts, t0, t1, period, n_periods, bound, save):
    # each saved time's last sample k_j; the state is advanced period by period and only
    # what is saved at t_j is kept (memory: the saved outputs, never every period)
    k = jnp.clip(jnp.floor((ts - t0) / period + 1e-9).astype(jnp.int32), 0, n_periods)
    tau = ts - (t0 + k * period)
    never = jnp.int32(n_periods + 1)

    def fine(s):
        leaves = jax.tree_util.tree_leaves(s)
        return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a) & (jnp.abs(a) <= bound))
                                  for a in leaves]))  # fmt: skip

    def advance(carry, target):
        def period_step(c):
            k_now, s, first_bad = c
            first_bad = jnp.where((first_bad == never) & ~fine(s), k_now, first_bad)
            return k_now + 1, period_map(loop, t0 + k_now * period, s, period), first_bad

        return jax.lax.while_loop(lambda c: c[0] < target, period_step, carry)

    def saved(carry, inputs):
        kj, tj = inputs
        carry = advance(carry, kj)
        s, t_k = carry[1], t0 + kj * period
        moved = loop.sampled_step(t_k, s, tj)
        held = loop.signals(t_k, s)  # u, u_applied, w_hat: what the period holds
        now = loop.signals(t_k + tj, moved._replace(hold={}))  # y, consensus error at t
        out = {
            "x": moved.x,
            "v": moved.v,
            "signals": {**now, **{key: held[key] for key in ("u", "u_applied", "w_hat")}},
        }
        if save == "all":
            out["states"] = {**moved.gradient, **moved.velocity}
        return carry, out

    carry, outs = jax.lax.scan(saved, (jnp.int32(0), state0, never), (k, tau))
    _, last, first_bad = advance(carry, jnp.int32(n_periods))
    first_bad = jnp.where((first_bad == never) & ~fine(last), n_periods, first_bad)
    diverged = first_bad != never
    t_final = jnp.where(diverged, t0 + first_bad * period, t1)
    held = outs["signals"]
    estimates = dict(outs.get("states", {}))
    estimates.update({k_: v for k_, v in held.items() if k_ not in ("u", "u_applied", "w_hat")})
    final = loop.sampled_step(t0 + n_periods * period, last, t1 - (t0 + n_periods * period))
    return Solution(
        ts=ts,
        x=outs["x"],
        v=outs["v"],
        estimates=estimates,
        u=held["u"],
        u_applied=held["u_applied"],
        w_hat=held["w_hat"],
        result=jnp.where(diverged, Outcome.DIVERGED, Outcome.SUCCESS).astype(jnp.int32),
        t_final=t_final,
        final_state=final._replace(hold={}),
        num_steps=jnp.asarray(n_periods),
        num_accepted_steps=jnp.asarray(n_periods),
        num_rejected_steps=jnp.asarray(0),
        solver_result=None,
    )


def solve_sampled(
    loop: ClosedLoop,
    state0: State,
    ts: Any,
    *,
    sample_period: float,
    t0: float = 0.0,
    t1: float | None = None,
    divergence_bound: float = 1e8,
    save: str = "all",
) -> Solution:
    """Sampled-data control from ``state0`` (see the module docstring).

    ``num_steps`` of the :class:`~nashseek.Solution` counts the periods. A
    state that leaves ``divergence_bound`` or becomes non-finite at a sample
    gives :attr:`~nashseek.Outcome.DIVERGED` with that sample's time.
    ``save="signals"`` keeps ``x``, ``v`` and the signals only, as in
    :func:`~nashseek.solve`.
    """
    ts = np.asarray(ts, dtype=np.float64)
    t1 = float(ts[-1]) if t1 is None else float(t1)
    n_periods = int(np.floor((t1 - t0) / sample_period + 1e-9))
    state0 = state0._replace(hold={})
    return _run(
        loop,
        state0,
        ts,
        np.float64(t0),
        np.float64(t1),
        np.float64(sample_period),
        n_periods,
        np.float64(divergence_bound),
        check_choice("save", save, ("all", "signals")),
    )
