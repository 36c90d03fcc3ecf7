"""Many members of one loop structure as one loop, with shared steps.

:class:`BatchedLoop` holds ``B`` closed loops of one structure (their numbers stacked along
a leading member axis) and is itself a loop that :func:`~nashseek.solve` integrates: one
ODE of every member's state, stepped together. The solve then has, once, what a single
solve has: the switching times it steps on, progress, the error coordinates, the outcome
codes, the sampled-data path. Three things are the batch's own:

- the step-size controller measures the worst member (the largest of the members' RMS
  error norms), so every member meets the tolerances;
- a member whose state stops being finite or leaves the divergence bound is *frozen* (its
  derivative set to zero), so that it cannot stall the others, and is reported as
  diverged at the first saved time at which it was seen out of bounds;
- the solve stops early only when every member has diverged.

It is faster than :func:`jax.vmap` of ``solve`` where members need similar steps (fewer,
wider operations per step), and every member then takes as many steps as the hardest one.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from .closed_loop import ClosedLoop
from .loop import AbstractLoop
from .state import State, within_bound

__all__ = ["BatchedLoop"]


class BatchedLoop(AbstractLoop):
    """``B`` closed loops of one structure, integrated as one loop with shared steps.

    Build it with :meth:`stack` from one loop per member (or with :func:`jax.vmap` of a
    function returning a loop, via :meth:`from_vmapped`). States have a leading member
    axis: ``jax.vmap(loop.initial_state)`` of the members' initial actions, or
    :meth:`initial_state`.
    """

    members: Any  # the array leaves of every member's ClosedLoop, member axis first
    structure: Any = eqx.field(static=True)  # what the members share (static fields)

    @classmethod
    def from_vmapped(cls, build: Any, *args: Any) -> BatchedLoop:
        """The batch of ``build(*member_args)`` for each member: ``args`` carry a leading
        member axis (as for :func:`jax.vmap`)."""
        first = build(*jax.tree_util.tree_map(lambda a: a[0], args))
        _, structure = eqx.partition(first, eqx.is_array)
        members = jax.vmap(lambda *a: eqx.partition(build(*a), eqx.is_array)[0])(*args)
        return cls(members=members, structure=structure)

    @classmethod
    def stack(cls, loops: list[ClosedLoop]) -> BatchedLoop:
        """The batch of ``loops``, which must share one structure (only numbers differ)."""
        parts = [eqx.partition(loop, eqx.is_array) for loop in loops]
        structure = parts[0][1]
        members = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[p[0] for p in parts])
        return cls(members=members, structure=structure)

    # -- members ---------------------------------------------------------------
    def member(self, dynamic: Any) -> ClosedLoop:
        """One member's loop from its numbers (inside the member ``vmap``)."""
        return eqx.combine(dynamic, self.structure)

    @property
    def size(self) -> int:
        """The number of members ``B``."""
        return int(jax.tree_util.tree_leaves(self.members)[0].shape[0])

    @property
    def first(self) -> ClosedLoop:
        """Member 0 (for what the members share: the game's layout, the switching times)."""
        return self.member(jax.tree_util.tree_map(lambda a: a[0], self.members))

    def _each(self, method: str, *args: Any, batched: tuple[bool, ...]) -> Any:
        """``getattr(member, method)(*args)`` for every member; ``batched`` says which
        arguments carry the member axis."""

        def one(dynamic, *a):
            return getattr(self.member(dynamic), method)(*a)

        axes = (0,) + tuple(0 if b else None for b in batched)
        return jax.vmap(one, in_axes=axes)(self.members, *args)

    def initial_state(self, x0s: Any, v0s: Any = None, init: dict | None = None) -> State:
        """Every member's initial state (``x0s`` of shape ``(B, n)``; ``v0s`` likewise or None;
        ``init`` shared)."""
        if v0s is None:
            v0s = jnp.zeros_like(jnp.asarray(x0s, dtype=jnp.float64))

        def one(dynamic, x0, v0):
            return self.member(dynamic).initial_state(x0, v0, init)

        return jax.vmap(one)(self.members, x0s, v0s)

    # -- the loop --------------------------------------------------------------
    def __call__(self, t: Any, s: State, args: Any = None) -> State:
        derivative = self._each("__call__", t, s, None, batched=(False, True, False))
        if args is None:
            return derivative
        alive = self.alive(s, args)  # frozen members do not move
        return jax.tree_util.tree_map(
            lambda d: jnp.where(alive.reshape((-1,) + (1,) * (d.ndim - 1)), d, 0.0), derivative
        )

    def error_field(self, t: Any, e: State, args: Any = None) -> State:
        derivative = self._each("error_field", t, e, None, batched=(False, True, False))
        if args is None:
            return derivative
        alive = self.alive(self.from_errors(e), args)
        return jax.tree_util.tree_map(
            lambda d: jnp.where(alive.reshape((-1,) + (1,) * (d.ndim - 1)), d, 0.0), derivative
        )

    def signals(self, t: Any, s: State) -> dict[str, jax.Array]:
        return self._each("signals", t, s, batched=(False, True))

    def sampled_step(self, t: Any, s: State, dt: Any) -> State:
        return self._each("sampled_step", t, s, dt, batched=(False, True, False))

    def to_errors(self, s: State) -> State:
        return self._each("to_errors", s, batched=(True,))

    def from_errors(self, e: State) -> State:
        return self._each("from_errors", e, batched=(True,))

    def jump_times(self) -> jax.Array | None:
        return self.first.jump_times()

    def kinks(self, t: Any, s: State) -> jax.Array | None:
        if self.first.kinks(t, jax.tree_util.tree_map(lambda a: a[0], s)) is None:
            return None
        return jnp.ravel(self._each("kinks", t, s, batched=(False, True)))

    def brownian_dim(self) -> int:
        return self.first.brownian_dim()

    def imex_obstacle(self, coordinates: str) -> str | None:
        return (
            "solver='imex' runs single simulations (ns.simulate) of large networks; a batch "
            "with shared steps does not run it: use an explicit or implicit diffrax solver"
        )

    # -- how the members are laid out ------------------------------------------
    def alive(self, s: Any, bound: Any) -> jax.Array:
        return jax.vmap(within_bound, in_axes=(0, None))(s, bound)

    def ravel(self, s: State) -> tuple[jax.Array, Any]:
        one = jax.tree_util.tree_map(lambda a: a[0], s)
        unravel_one = ravel_pytree(one)[1]
        flat = jax.vmap(lambda m: ravel_pytree(m)[0])(s)
        return flat, jax.vmap(unravel_one)

    def error_norm(self) -> Any:
        return _worst_member_rms

    def members_first(self, tree: Any) -> Any:
        return jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), tree)

    def per_member(self, value: jax.Array) -> jax.Array:
        return jnp.broadcast_to(value, (self.size,))

    def reached(self, t_end: Any, saved_alive: Any, ts: Any) -> Any:
        # saved_alive: (T, B); a member first seen dead at saved time j stopped by then
        dead = ~saved_alive.astype(bool)
        first = jnp.argmax(dead, axis=0)
        return jnp.where(dead.any(axis=0), jnp.minimum(ts[first], t_end), t_end)


def _worst_member_rms(scaled: jax.Array) -> jax.Array:
    """The largest of the members' RMS norms of the scaled error (non-finite entries, of
    frozen members, left out)."""
    finite = jnp.where(jnp.isfinite(scaled), scaled, 0.0)
    return jnp.max(jnp.sqrt(jnp.mean(finite**2, axis=-1)))
