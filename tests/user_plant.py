"""A plant of a user's own, written outside the package against its public abstract class:
a damped double integrator ``x' = v``, ``v' = -c v + u`` with the damping ``c`` a leaf.

With ``u`` held over ``dt`` it is linear with a constant input, so its zero-order hold is
exact: with ``e = e^{-c dt}`` and ``g = (1 - e)/c``,

    v(dt) = e v + g u,    x(dt) = x + g v + (dt - g)/c u.

``tests/test_plants.py`` runs it through ``simulate`` (continuous and sampled) and the
spectrum against a Jacobian written by hand.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

import nashseek as ns


class DampedDoubleIntegrator(ns.AbstractPlant):
    """``x' = v``, ``v' = -c v + u`` per coordinate; the law feeds back its velocity estimate."""

    c: Any

    def __init__(self, c: Any):
        self.c = jnp.asarray(c, dtype=float)

    def __call__(self, t, x, v, u):
        return v, -self.c * v + u

    def step(self, x, v, u, dt):
        e = jnp.exp(-self.c * dt)
        g = (1.0 - e) / self.c
        return x + g * v + (dt - g) / self.c * u, e * v + g * u


class DampedNoStep(ns.AbstractPlant):
    """The same plant without the sampled-data ability (no ``step``)."""

    c: Any

    def __init__(self, c: Any):
        self.c = jnp.asarray(c, dtype=float)

    def __call__(self, t, x, v, u):
        return v, -self.c * v + u
