"""What :func:`~nashseek.solve` integrates: the interface of a loop.

:class:`~nashseek.ClosedLoop` (one game, law, graph and signal models) implements it, and so
does :class:`~nashseek.core.batched.BatchedLoop` (many members of one loop structure with
shared steps). ``solve`` asks the loop, never its concrete class: the vector field, the
recorded signals, the sampled-data step, the switching times, the health of a state and,
for a batch, how its members are laid out.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.flatten_util import ravel_pytree

from .state import State, within_bound

__all__ = ["AbstractLoop"]


class AbstractLoop(eqx.Module):
    """A vector field on :class:`~nashseek.State` that :func:`~nashseek.solve` can run.

    Implement :meth:`__call__`, :meth:`signals`, :meth:`sampled_step`, :meth:`to_errors`
    and :meth:`from_errors`; the rest has defaults for a single (unbatched) loop.
    """

    @abc.abstractmethod
    def __call__(self, t: Any, s: State, args: Any = None) -> State:
        """The vector field; ``args`` is the divergence bound."""

    @abc.abstractmethod
    def signals(self, t: Any, s: State) -> dict[str, jax.Array]:
        """The recorded signals: ``u``, ``u_applied``, ``w_hat`` and the parts' own."""

    @abc.abstractmethod
    def sampled_step(self, t: Any, s: State, dt: Any) -> State:
        """The state ``dt`` after a sample taken at ``t`` (sampled-data control)."""

    @abc.abstractmethod
    def to_errors(self, s: State) -> State:
        """The linear change to the paper's error coordinates."""

    @abc.abstractmethod
    def from_errors(self, e: State) -> State:
        """Inverse of :meth:`to_errors`."""

    def error_field(self, t: Any, e: State, args: Any = None) -> State:
        """The vector field in error coordinates: ``T F(T⁻¹ e)``."""
        return self.to_errors(self(t, self.from_errors(e), args))

    def jump_times(self) -> jax.Array | None:
        """Times at which the right-hand side jumps (the solver steps on them)."""
        return None

    def record(self, s: State) -> Any:
        """What the sampled path keeps of each period's state (None: nothing)."""
        return None

    def frozen(self, rest: State) -> Any:
        """Boolean masks shaped like ``rest`` of the entries that are no coordinates of the
        local dynamics there (none by default; see :meth:`ClosedLoop.frozen`)."""
        return jax.tree_util.tree_map(lambda a: np.zeros(np.shape(a), dtype=bool), rest)

    def brownian_dim(self) -> int:
        """Entries of the Brownian motion driving the loop (0: an ODE)."""
        return 0

    def kinks(self, t: Any, s: State) -> jax.Array | None:
        """Switching functions whose sign changes mark where the field's derivative jumps
        (a clipping actuator), or None for a smooth field."""
        return None

    def imex_obstacle(self, coordinates: str) -> str | None:
        """Why the :class:`~nashseek.IMEX` solver cannot run this loop, or None."""
        return "solver='imex' runs a single closed loop with a stiff linear part"

    # -- members (one for a single loop) ------------------------------------
    def alive(self, s: Any, bound: Any) -> jax.Array:
        """Whether the state (or, for a batch, each member's) is finite and within
        ``bound``: the one health test of every path."""
        return within_bound(s, bound)

    def ravel(self, s: State) -> tuple[jax.Array, Any]:
        """The state as the array the solver steps, and the inverse map."""
        return ravel_pytree(s)

    def error_norm(self) -> Any:
        """The norm of the step-size controller (None: diffrax's RMS norm)."""
        return None

    def members_first(self, tree: Any) -> Any:
        """Saved values (times first) laid out as :func:`jax.vmap` of ``solve`` would."""
        return tree

    def per_member(self, value: jax.Array) -> jax.Array:
        """A statistic of the whole solve, one per member."""
        return value

    def reached(self, t_end: Any, saved_alive: Any, ts: Any) -> Any:
        """The time each member reached, given the solve's end time and whether each
        member was alive at each saved time (a single loop stops where it diverges)."""
        return t_end
