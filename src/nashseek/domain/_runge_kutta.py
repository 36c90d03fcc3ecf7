"""The classical Runge-Kutta method of order 4 in equal substeps, for a field on named
states: the default sampled-data form of a part (:mod:`nashseek.laws._held`) and of a
plant without an exact step (:meth:`nashseek.AbstractPlant.held_step`) both use it.

Each substep is at most a given length and at most :data:`STEP_FRACTION` of the field's time
constant ``1/ρ`` at the start of the period (:func:`field_rate`): a local error of about
``0.05⁵/120 ≈ 3e-9`` relative to the state's change per substep. Pure JAX: it runs under
``jit`` and ``vmap`` and has forward derivatives.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

__all__ = ["STEP_FRACTION", "RATE_ITERATIONS", "field_rate", "runge_kutta_step"]

States = Any  # a pytree of arrays (a dict of named states)


#: the Runge-Kutta substep is at most this fraction of the field's time constant ``1/ρ``:
#: a local error of about ``0.05⁵ / 120 ≈ 3e-9`` relative per substep
STEP_FRACTION = 0.05
#: power iterations of the estimate of the field's rate ``ρ`` (spectral radius of its Jacobian)
RATE_ITERATIONS = 12


def field_rate(field: Callable[[Any, States], States], t: Any, s: States) -> jax.Array:
    """An estimate of ``ρ``, the largest eigenvalue magnitude of the Jacobian of ``field`` at
    ``(t, s)``: power iterations with Jacobian-vector products (cheap: no matrix)."""
    flat, unravel = ravel_pytree(s)
    if flat.size == 0:
        return jnp.zeros((), dtype=jnp.float64)

    def jv(y: jax.Array) -> jax.Array:
        return ravel_pytree(jax.jvp(lambda q: field(t, q), (s,), (unravel(y),))[1])[0]

    # a fixed start with every sign pattern's weight (deterministic, no key needed)
    y = jnp.cos(jnp.arange(flat.size, dtype=flat.dtype) * 2.399963)
    y = y / jnp.linalg.norm(y)

    def power(_: Any, carry: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        y, best = carry
        w = jv(y)
        norm = jnp.linalg.norm(w)
        return jnp.where(norm > 0, w / jnp.where(norm > 0, norm, 1.0), y), jnp.maximum(best, norm)

    _, rho = jax.lax.fori_loop(0, RATE_ITERATIONS, power, (y, jnp.zeros((), flat.dtype)))
    return jax.lax.stop_gradient(jnp.where(jnp.isfinite(rho), rho, 0.0))


def runge_kutta_step(
    field: Callable[[Any, States], States], t: Any, s: States, dt: Any, substep: float
) -> States:
    """``s`` advanced by ``dt`` under ``s' = field(t, s)``: the classical Runge-Kutta method
    in equal substeps, each at most ``substep`` and at most :data:`STEP_FRACTION` of the
    field's time constant at the start (:func:`field_rate`); ``dt`` may be traced, and 0
    returns ``s``."""
    dt = jnp.asarray(dt, dtype=jnp.float64)
    longest = jnp.minimum(substep, STEP_FRACTION / jnp.maximum(field_rate(field, t, s), 1e-300))
    n = jnp.maximum(jnp.ceil(dt / longest), 1.0)
    h = dt / n

    def add(a: States, b: States, c: Any) -> States:
        return jax.tree_util.tree_map(lambda p, q: p + c * q, a, b)

    def one(i: Any, y: States) -> States:
        tau = t + i * h
        k1 = field(tau, y)
        k2 = field(tau + 0.5 * h, add(y, k1, 0.5 * h))
        k3 = field(tau + 0.5 * h, add(y, k2, 0.5 * h))
        k4 = field(tau + h, add(y, k3, h))
        slope = jax.tree_util.tree_map(
            lambda a, b, c, d: (a + 2 * b + 2 * c + d) / 6, k1, k2, k3, k4
        )
        return add(y, slope, h)

    return jax.lax.fori_loop(0, n.astype(jnp.int64), one, s)
