"""What a solve returns, and how every path (ODE, SDE, sampled data, batches) assembles it.

:class:`Solution` is the one result type of the pure core; :func:`outcome` is the one mapping
of how an integration ended to an :class:`Outcome` code, and :func:`assemble` the one place
that turns what a path saved into a :class:`Solution`. :func:`~nashseek.solve` (continuous
time, through diffrax) and its sampled-data path both end in :func:`assemble`.
"""

from __future__ import annotations

import enum
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .state import State

__all__ = ["Outcome", "Solution", "outcome", "assemble", "HELD_SIGNALS"]

#: The signals every loop records: the commanded and applied input and the velocity
#: estimate fed back. The rest of what ``signals`` returns are the parts' own signals.
HELD_SIGNALS = ("u", "u_applied", "w_hat")


class Outcome(enum.IntEnum):
    """How a solve ended (the value of :attr:`Solution.result`)."""

    #: reached ``t1``
    SUCCESS = 0
    #: the state became non-finite or exceeded the divergence bound
    DIVERGED = 1
    #: the solver used all ``max_steps`` steps
    MAX_STEPS = 2
    #: another solver failure (e.g. an implicit solver's Newton iteration)
    FAILED = 3


class Solution(eqx.Module):
    """The result of :func:`~nashseek.solve`: JAX arrays only (batched under ``vmap``).

    Attributes
    ----------
    ts : (T,)
        The saved times.
    x, v : (T, n)
        Actions and velocities at ``ts``.
    estimates : dict of arrays
        The law's estimator states by name (``xbar``, ``vbar``, ``xhat``, ``z``
        of shape ``(T, N, n)``) and its parts' recorded signals (``y``,
        ``consensus_error``): every name a part declares.
    u, u_applied : (T, n), or None
        The commanded input and the input the plant received (None where the signals
        were not saved, ``save="plant"``).
    w_hat : (T, n), or None
        The velocity estimate the law fed back.
    result : int array
        An :class:`Outcome` code. Saved values after a failure are not finite.
    t_final : scalar
        The time the solve reached (``t1`` on success).
    final_state : State
        The state at ``t_final``.
    num_steps, num_accepted_steps, num_rejected_steps : int arrays
        Solver statistics (sampled data: the periods).
    solver_result : diffrax.RESULTS
        diffrax's own result, for its message.
    records : array or None
        Sampled data: what the loop keeps of each period (:meth:`~nashseek.ClosedLoop.record`;
        the players who broadcast at each sample, row ``k`` for the sample ``t0 + k Ts``),
        or None.

    A batch of loops solved together (:class:`~nashseek.core.batched.BatchedLoop`) gives
    every field a leading member axis, as ``jax.vmap`` of :func:`~nashseek.solve` does.
    """

    ts: Float[Array, " T"]
    x: Float[Array, "T n"]
    v: Float[Array, "T n"]
    estimates: dict[str, Float[Array, "T ..."]]
    u: Float[Array, "T n"] | None
    u_applied: Float[Array, "T n"] | None
    w_hat: Float[Array, "T n"] | None
    result: Int[Array, ""]
    t_final: Float[Array, ""]
    final_state: State
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]
    solver_result: Any
    records: Any = None


def outcome(result: Any, alive: Any) -> Int[Array, ...]:
    """The :class:`Outcome` code of an integration that ended with diffrax's ``result``
    and whose final state is ``alive`` (finite and within the divergence bound; one flag
    per member of a batch)."""
    code = jnp.where(
        result == diffrax.RESULTS.successful,
        Outcome.SUCCESS,
        jnp.where(
            result == diffrax.RESULTS.event_occurred,
            Outcome.DIVERGED,
            jnp.where(
                result == diffrax.RESULTS.max_steps_reached, Outcome.MAX_STEPS, Outcome.FAILED
            ),
        ),
    )
    return jnp.where(alive, code, Outcome.DIVERGED).astype(jnp.int32)


def assemble(
    loop: Any,
    ts: Any,
    saved: dict[str, Any],
    final_state: State,
    code: Any,
    t_final: Any,
    steps: tuple[Any, Any, Any],
    solver_result: Any,
    records: Any = None,
) -> Solution:
    """The :class:`Solution` of what a path saved at ``ts``.

    ``saved`` holds ``x``, ``v``, ``signals`` (what :meth:`~nashseek.ClosedLoop.signals`
    returns) and, where the estimator states were kept, ``states``, each with the saved
    times first; the loop puts its members first (:meth:`~nashseek.ClosedLoop.members_first`).
    ``steps`` are the numbers of steps, accepted steps and rejected steps.
    """
    saved = loop.members_first(saved)
    signals = saved["signals"]
    estimates = dict(saved.get("states", {}))
    estimates.update({k: v for k, v in signals.items() if k not in HELD_SIGNALS})
    num, accepted, rejected = (loop.per_member(jnp.asarray(s)) for s in steps)
    if solver_result is not None:
        solver_result = jax.tree_util.tree_map(loop.per_member, solver_result)
    return Solution(
        ts=ts,
        x=saved["x"],
        v=saved["v"],
        estimates=estimates,
        u=signals.get("u"),
        u_applied=signals.get("u_applied"),
        w_hat=signals.get("w_hat"),
        result=code,
        t_final=t_final,
        final_state=final_state,
        num_steps=num,
        num_accepted_steps=accepted,
        num_rejected_steps=rejected,
        solver_result=solver_result,
        records=records,
    )


def record(loop: Any, t: Any, state: State, save: str) -> dict[str, Any]:
    """What is kept at a saved time: the plant, the signals (not with ``save="plant"``)
    and (``save="all"``) the estimator states; never more than asked, so large networks
    need not hold their estimate matrices."""
    signals = {} if save == "plant" else loop.signals(t, state)
    out = {"x": state.x, "v": state.v, "signals": signals}
    if save == "all":
        out["states"] = {**state.gradient, **state.velocity}
    return out
