"""A velocity estimate of a user's own, written outside the package against its public
abstract class: a second-order "dirty derivative" of the measured position.

Player ``i`` filters its position through ``W(s) = ω² s / (s² + 2ζω s + ω²)``, a
derivative at frequencies below ``ω`` with a roll-off above it (sharper than the paper's
first-order filter (eq2)-(eq3)). In state form, with ``q1 = ω²/(s² + 2ζωs + ω²) x``:

    q1' = q2,    q2' = -ω² q1 - 2ζω q2 + ω² x,    ŵ = q2,

and at rest ``q1 = x*``, ``q2 = 0``. With ``x`` held over a period the pair is linear with a
constant input, so its zero-order hold is exact: ``e^{F dt}`` and ``F⁻¹ (e^{F dt} - I) g``.

The tests run it (with the paper's consensus, ``make``) through every path of nashseek:
``simulate``, ``simulate_batch`` (both steppings), ``sample_period=``, a TOML file that
names ``make`` by its factory, and ``mpiexec -n 2 ... --runtime mpi``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax.numpy as jnp
import jax.scipy.linalg

import nashseek as ns
from nashseek.laws import AbstractSampledVelocityEstimate, ConsensusEstimate


class DirtyDerivative(AbstractSampledVelocityEstimate):
    """``ŵ = ω² s / (s² + 2ζω s + ω²) x`` per coordinate; states ``q1``, ``q2``."""

    wc: Any
    zeta: Any

    state_names: ClassVar[tuple[str, ...]] = ("q1", "q2")

    def __init__(self, wc: Any, zeta: Any):
        self.wc = jnp.asarray(wc, dtype=float)
        self.zeta = jnp.asarray(zeta, dtype=float)

    def gains(self):
        return {"wc": self.wc, "zeta": self.zeta}

    def with_gains(self, gains):
        return DirtyDerivative(gains.get("wc", self.wc), gains.get("zeta", self.zeta))

    def init(self, x0, v0):
        # the filter starts at rest at the initial position: ŵ(0) = 0
        return {"q1": x0, "q2": jnp.zeros_like(x0)}

    def equilibrium(self, x_star):
        return {"q1": x_star, "q2": jnp.zeros_like(x_star)}

    def output(self, t, state, x, v):
        return state["q2"]

    def rhs(self, t, state, x, v, u):
        w2 = self.wc**2
        return {
            "q1": state["q2"],
            "q2": -w2 * state["q1"] - 2 * self.zeta * self.wc * state["q2"] + w2 * x,
        }

    def sampled_step(self, state, x, v, u, dt):
        w2 = self.wc**2
        F = jnp.array([[0.0, 1.0], [-w2, -2 * self.zeta * self.wc]])
        E = jax.scipy.linalg.expm(F * dt)
        G = jnp.linalg.solve(F, E - jnp.eye(2))  # F⁻¹ (e^{F dt} - I)
        q1, q2, g2 = state["q1"], state["q2"], w2 * x
        return {
            "q1": E[0, 0] * q1 + E[0, 1] * q2 + G[0, 1] * g2,
            "q2": E[1, 0] * q1 + E[1, 1] * q2 + G[1, 1] * g2,
        }

    def to_errors(self, state, x, v):
        return {"q1": state["q1"] - x, "q2": state["q2"] - v}

    def from_errors(self, errors, x, v):
        return {"q1": errors["q1"] + x, "q2": errors["q2"] + v}


def make(k1: float = 4.0, k3: float = 200.0, wc: float = 40.0, zeta: float = 0.8):
    """The distributed law ``u_i = -k1 (∂f_i/∂x_i(z_i) + ŵ_i)`` with the paper's consensus
    (eq. dd3, gain ``k3``) and the dirty derivative as the velocity estimate."""
    return ns.SeekingLaw(
        k1, ConsensusEstimate(k3, label="k3"), DirtyDerivative(wc, zeta), name="dirty_derivative"
    )
