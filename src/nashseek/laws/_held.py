"""The default sampled-data form of a part: its own states over one period, inputs held.

Sampled-data control (``simulate(..., sample_period=)``) holds, over each period
``[t_k, t_k + Ts)``, everything a player reads from outside: its sampled position, the
input it applied and what it holds of its neighbours (their last estimates, on a
perfect network their values at the sample). A part with an exact zero-order-hold step
(an ``AbstractSampled...`` ability) gives it; every other part gets this module's:

- **what is its own**: the rows of the part's states that a player owns, as the part
  declares them (:meth:`~nashseek.laws.AbstractGradientInformation.row_owners`; by
  default one row per player). A part that reads its neighbours (``requires_graph``)
  advances each player's own rows with every other player's rows held at the sample;
  a part that reads no neighbour advances all its states together.
- **how they advance**: a part that declares its field affine and time-invariant in its
  own states (the abilities :class:`~nashseek.laws.AbstractAffineGradientInformation`
  and :class:`~nashseek.laws.AbstractAffineVelocityEstimate`) takes the exact step
  ``s(dt) = s + dt φ₁(J dt) F(s)``, ``φ₁(z) = (eᶻ - 1)/z``, with the Jacobian ``J`` of the
  held field; it equals a closed-form zero-order-hold step to rounding. Any other part
  is integrated by the classical Runge-Kutta method of order 4 in equal substeps no
  longer than ``sampled_substep`` (1 ms by default, a class attribute of the part) and
  than 5% of the field's time constant ``1/ρ`` (``ρ``: the spectral radius of the held
  field's Jacobian at the sample, estimated by power iterations), with time running over
  the period (a dither moves on while the position is held). Each substep then has a
  local error of about ``0.05⁵/120 ≈ 3e-9`` relative to the state's change, so a period
  of ``n`` substeps is accurate to about ``n · 3e-9``; the number of substeps grows with
  the period (``max_sample_period`` scans periods up to 10 s).

Both are pure JAX: the step traces once, runs under ``jit`` and ``vmap``, and has the
forward derivatives that the period map's Jacobian (``max_sample_period``) needs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..domain._runge_kutta import field_rate, runge_kutta_step
from ..errors import InputError

__all__ = [
    "broadcast_rows",
    "held_step",
    "affine_step",
    "runge_kutta_step",
    "field_rate",
    "check_row_owners",
    "COORDINATOR",
]

#: the owner of a row that no player holds (a coordinator's state, e.g. shared multipliers)
COORDINATOR = -1

States = dict[str, jax.Array]


def affine_step(field: Callable[[States], States], s: States, dt: Any) -> States:
    """The exact step of a time-invariant affine ``s' = field(s)``: ``s + dt φ₁(J dt) F(s)``,
    from the matrix exponential of ``[[J, F(s)], [0, 0]] dt`` (cost: cubic in the size)."""
    flat, unravel = ravel_pytree(s)
    if flat.size == 0:
        return s

    def flat_field(y: jax.Array) -> jax.Array:
        return ravel_pytree(field(unravel(y)))[0]

    slope, jac = flat_field(flat), jax.jacfwd(flat_field)(flat)
    d = flat.size
    aug = jnp.zeros((d + 1, d + 1), dtype=flat.dtype)
    aug = aug.at[:d, :d].set(jac).at[:d, d].set(slope)
    moved = jax.scipy.linalg.expm(aug * dt)[:d, d]
    return unravel(flat + moved)


def _owner_masks(owners: dict[str, np.ndarray], s: States) -> tuple[np.ndarray, dict]:
    """The distinct owners and, per state, a boolean ``(owners, rows, 1, ...)`` mask."""
    groups = np.unique(np.concatenate([np.asarray(o) for o in owners.values()]))
    masks = {}
    for name, arr in s.items():
        own = np.asarray(owners[name])[None, :] == groups[:, None]
        if jnp.ndim(arr) == 0:  # (a scalar state is one row)
            masks[name] = own[:, 0]
        else:
            masks[name] = own.reshape(own.shape + (1,) * (jnp.ndim(arr) - 1))
    return groups, masks


def held_field(
    rhs: Callable[[Any, States], States], s0: States, owners: dict[str, np.ndarray] | None
) -> Callable[[Any, States], States]:
    """The field of a part's own states over a period: with ``owners``, each owner's rows
    move under ``rhs`` of a state in which every other owner's rows stay at ``s0``."""
    if owners is None:
        return rhs
    groups, masks = _owner_masks(owners, s0)
    if len(groups) == 1:  # (one owner holds every row: nothing is held)
        return rhs

    def field(t: Any, s: States) -> States:
        def of(mask: dict[str, jax.Array]) -> States:
            mixed = {k: jnp.where(mask[k], s[k], s0[k]) for k in s}
            d = rhs(t, mixed)
            return {k: jnp.where(mask[k], d[k], 0.0) for k in d}

        # one evaluation per owner (vmapped: one trace), each keeping that owner's rows
        per_owner = jax.vmap(of)({k: jnp.asarray(m) for k, m in masks.items()})
        return jax.tree_util.tree_map(lambda a: a.sum(0), per_owner)

    return field


def held_step(
    rhs: Callable[[Any, States], States],
    t: Any,
    s: States,
    dt: Any,
    *,
    owners: dict[str, np.ndarray] | None,
    affine: bool,
    substep: float,
) -> States:
    """A part's own states ``dt`` after a sample at ``t``, its outside inputs held (see the
    module docstring). ``rhs(t, s)`` is the part's field with those inputs held."""
    if not s:
        return s
    field = held_field(rhs, s, owners)
    if affine:
        return affine_step(lambda y: field(t, y), s, dt)
    return runge_kutta_step(field, t, s, dt, substep)


def check_row_owners(
    part_name: str, owners: dict[str, Any], state: dict[str, Any], n_players: int
) -> dict[str, np.ndarray]:
    """``owners`` checked against the part's state: one owner per row (first axis) of each
    state, each a player index or ``COORDINATOR``."""
    out = {}
    for name, arr in state.items():
        if name not in owners:
            raise InputError(
                f"{part_name}.row_owners() names no owner for its state {name!r}: give one "
                "player index (or nashseek.laws.COORDINATOR) per row of each state"
            )
        o = np.asarray(owners[name])
        rows = np.shape(arr)[0] if np.ndim(arr) else 1
        if o.ndim != 1 or o.shape[0] != rows or not np.issubdtype(o.dtype, np.integer):
            raise InputError(
                f"{part_name}.row_owners()[{name!r}] must be {rows} integer player indices "
                f"(one per row of the state, shape {np.shape(arr)}), got shape {o.shape}"
            )
        if np.any((o < COORDINATOR) | (o >= n_players)):
            raise InputError(
                f"{part_name}.row_owners()[{name!r}] holds {sorted(set(o.tolist()))}: each "
                f"owner is a player index in [0, {n_players}) or nashseek.laws.COORDINATOR (-1)"
            )
        out[name] = o
    return out


def broadcast_rows(part: Any, state: States) -> States:
    """The rows of ``part``'s ``state`` that its players send their neighbours (its
    ``broadcasts()``), checked against the state's names."""
    names = part.broadcasts()
    unknown = sorted(set(names) - set(state))
    if unknown:
        raise InputError(
            f"{type(part).__name__}.broadcasts() names {unknown}, which are not its states "
            f"({sorted(state)})"
        )
    return {name: state[name] for name in names}
