"""The delayed period map from three Jacobians, for every delay at once.

With every player broadcasting at every sample and messages ``d`` periods late, what a
receiver holds at sample ``k`` is what was sent at ``k - d``: ``h_k = C s_{k-d}``, where
``C`` reads, from the loop's state ``s``, the broadcast rows along each link and the
actions each anchor term hears. One period is ``s_{k+1} = F(s_k, h_k)``; linearised at the
rest point, ``s_{k+1} = A s_k + B h_k``. So

    s_{k+1} = A s_k + M s_{k-d},        M = B C,

whose spectral radius is that of the block companion matrix of ``z^{d+1} I - z^d A - M``
(size ``S (d + 1)`` for ``S`` states; ``S + d r`` where ``M`` has rank ``r``, which
:class:`DelayMap` uses). ``A``, ``B`` and ``C`` are taken once, with the loop's own parts
(:meth:`~nashseek.ClosedLoop.sampled_step` on a network part that hands the period fixed
heard rows), so a scan over delays compiles nothing new per delay; each radius is a dense
eigen-solve of the companion matrix. :func:`~nashseek.analysis.delayed_spectral_radius`
builds the same map the slow way (the full :class:`~nashseek.Communication` part and its
queue of messages), which the tests compare with this one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..core.closed_loop import ClosedLoop
from ..core.sampled import period_map
from ..core.state import State
from ..laws._held import broadcast_rows
from ..models.network import AbstractNetwork, HeardGraph, anchor_pattern

__all__ = ["DelayMap"]


class _HeldMessages(AbstractNetwork):
    """A network part that hands the period fixed heard rows and actions."""

    rows: dict[str, jax.Array]
    actions: jax.Array

    def init(self, x0, rows, graph):
        return {}

    def exchange(self, t, x, rows, state, graph):
        return HeardGraph(graph, self.rows, self.actions), state


def _sent(loop: ClosedLoop, s: State, graph: Any) -> tuple[dict[str, jax.Array], jax.Array]:
    """What the links carry of the state ``s``: each edge's sender's broadcast rows, and
    the measured action of each anchor entry's coordinate (``C s``)."""
    pattern = anchor_pattern(graph)
    rows = broadcast_rows(loop.law.gradient_info, s.gradient)
    xm, _ = loop.measure(0.0, s)
    return {name: r[graph.senders] for name, r in rows.items()}, xm[pattern.cols]


@eqx.filter_jit
def _blocks(loop: ClosedLoop, rest: State, dt: Any):
    floats, ints = eqx.partition(rest, eqx.is_inexact_array)
    flat, unravel = ravel_pytree(floats)
    assert loop.graph is not None  # (max_delay takes distributed laws only)
    graph = loop.graph.at(0.0)
    heard, unravel_heard = ravel_pytree(_sent(loop, rest, graph))

    def period(y, h):
        rows, actions = unravel_heard(h)
        held = eqx.tree_at(lambda lp: lp.network, loop, _HeldMessages(rows, actions))
        moved = period_map(held, 0.0, eqx.combine(unravel(y), ints), dt)
        return ravel_pytree(eqx.filter(moved, eqx.is_inexact_array))[0]

    def links(y):
        return ravel_pytree(_sent(loop, eqx.combine(unravel(y), ints), graph))[0]

    A, B = jax.jacfwd(period, argnums=(0, 1))(flat, heard)
    return A, B, jax.jacfwd(links)(flat)


@dataclass(frozen=True)
class DelayMap:
    """``s_{k+1} = A s_k + U V^T s_{k-d}`` at a rest point, over the loop's free states:
    ``M = B C = U V^T`` of rank ``r`` (what the links carry is a few numbers per link, so
    ``r`` is far below the number of states). The delay line then holds ``g = V^T s``,
    ``r`` numbers per period instead of ``S``: the companion matrix has ``S + d r`` rows
    and the same nonzero eigenvalues as the one of ``S (d + 1)``."""

    A: np.ndarray
    U: np.ndarray
    V: np.ndarray

    @classmethod
    def build(cls, loop: ClosedLoop, rest: State, period: float) -> DelayMap:
        """The blocks of ``loop`` (a distributed law on a fixed graph, its network part
        perfect) at ``rest``, for the sample period ``period``."""
        A, B, C = (np.asarray(b) for b in _blocks(loop, rest, jnp.float64(period)))
        frozen = [
            np.ravel(mask)
            for leaf, mask in zip(
                jax.tree_util.tree_leaves(rest), jax.tree_util.tree_leaves(loop.frozen(rest)),
                strict=True,
            )
            if eqx.is_inexact_array(leaf)
        ]  # fmt: skip
        if frozen and np.concatenate(frozen).any():  # (entries that are no states)
            free = ~np.concatenate(frozen).astype(bool)
            A, B, C = A[np.ix_(free, free)], B[free], C[:, free]
        M = B @ C
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(M))):
            return cls(A, M, np.eye(M.shape[0]))  # (spectral_radius gives inf)
        u, sigma, vt = np.linalg.svd(M)
        rank = int(np.sum(sigma > sigma[:1].max(initial=0.0) * M.shape[0] * np.finfo(float).eps))
        return cls(A, u[:, :rank] * sigma[:rank], vt[:rank].T)

    def spectral_radius(self, delay: int) -> float:
        """``ρ`` of the map with messages ``delay`` periods late."""
        A, U, V = self.A, self.U, self.V
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(U))):
            return np.inf
        if delay == 0:
            return float(np.max(np.abs(np.linalg.eigvals(A + U @ V.T))))
        S, r = A.shape[0], U.shape[1]
        size = S + delay * r
        # the state (s_k, g_{k-1}, ..., g_{k-d}), g = V^T s
        T = np.zeros((size, size))
        T[:S, :S] = A
        T[:S, size - r :] = U
        T[S : S + r, :S] = V.T
        T[S + r :, S : size - r] = np.eye((delay - 1) * r)
        return float(np.max(np.abs(np.linalg.eigvals(T))))
