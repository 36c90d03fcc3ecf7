"""The plant: each player is a double integrator ``x_i' = v_i``, ``v_i' = u_i`` (eq. d1)."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import numpy as np

__all__ = ["DoubleIntegrator"]


class DoubleIntegrator(eqx.Module):
    """The players' dynamics of eq. (d1): ``x' = v``, ``v' = u``.

    ``u`` is the input the plant receives (after the actuator model).
    """

    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array):
        """``(x', v')``."""
        return v, u

    def step(self, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        """Exact state after ``dt`` with ``u`` held constant (zero-order hold)."""
        return x + dt * v + 0.5 * dt**2 * u, v + dt * u

    def frozen_velocity(self, x: Any, v: Any) -> np.ndarray:
        """Which entries of ``v`` are no state of the plant (none: every player has a velocity)."""
        return np.zeros(np.shape(v), dtype=bool)
