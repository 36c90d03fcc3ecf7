"""Steps that land on the kinks of a non-smooth loop (a clipping actuator).

A saturated input ``clip(u, -ū, ū)`` is continuous, but its derivative jumps where an
entry of ``u`` crosses ``±ū``. An adaptive Runge-Kutta step across such a kink loses its
order, and its embedded error estimate does not see the whole loss: on the paper's example
with ``ns.saturation(2.0)`` the error at ``rtol = 1e-8`` was about 1e-5, a thousand times
what was asked. The kinks are where the *switching functions* of the loop (the actuator's
:meth:`~nashseek.AbstractActuator.kinks`, ``u - ū`` and ``u + ū`` for a clip) change sign,
which the solver can see at the ends of each step: :class:`KinkController` rejects a step
over which one changes sign away from its end, and retries it up to just past the kink
(the secant estimate of where it lies). The next step then starts at the kink, where the
method has its full order again.

:func:`~nashseek.solve` wraps its default controller in one for every loop with kinks, and
runs it at :data:`KINK_TOLERANCE` times the requested tolerances: with both, the error on
the paper's example is below the requested ``rtol`` (``docs/performance.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import diffrax
import equinox as eqx
import jax.numpy as jnp

__all__ = ["KinkController", "KINK_TOLERANCE", "KINK_FRACTION"]

#: The default controller of a loop with kinks runs at this times the requested rtol, atol.
KINK_TOLERANCE = 1e-2
#: A kink within this fraction of a step's length from its end is accepted there.
KINK_FRACTION = 1e-3


class KinkController(diffrax.AbstractAdaptiveStepSizeController):
    """An adaptive controller whose steps end just past every kink of the field.

    ``surface(t, y)`` returns the switching functions at ``(t, y)``, a flat array; a kink
    lies where an entry changes sign. Otherwise the wrapped ``controller`` decides.
    """

    controller: diffrax.AbstractAdaptiveStepSizeController
    surface: Callable[[Any, Any], Any] = eqx.field(static=True)
    fraction: float = eqx.field(static=True, default=KINK_FRACTION)

    @property  # type: ignore[misc]  # the wrapped controller's, not a field of its own
    def rtol(self) -> Any:  # type: ignore[override]
        return self.controller.rtol

    @property  # type: ignore[misc]  # the wrapped controller's, not a field of its own
    def atol(self) -> Any:  # type: ignore[override]
        return self.controller.atol

    @property  # type: ignore[misc]  # the wrapped controller's, not a field of its own
    def norm(self) -> Any:  # type: ignore[override]
        return self.controller.norm

    def wrap(self, direction: Any) -> KinkController:
        return eqx.tree_at(lambda c: c.controller, self, self.controller.wrap(direction))

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        return self.controller.init(terms, t0, t1, y0, dt0, args, func, error_order)

    def adapt_step_size(self, t0, t1, y0, y1_candidate, args, y_error, error_order, state):
        keep, next_t0, next_t1, made_jump, state, result = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, y_error, error_order, state
        )
        g0, g1 = self.surface(t0, y0), self.surface(t1, y1_candidate)
        crossed = g0 * g1 < 0
        where = jnp.where(crossed, g0 / jnp.where(crossed, g0 - g1, 1.0), 1.0)  # secant
        first = jnp.min(where, initial=1.0)
        h = t1 - t0
        # a kink well inside the step: not within `fraction` of either end (a kink just
        # after the start is where the last retry landed short of it), and the step not
        # already at rounding
        near_end = (first >= 1.0 - self.fraction) | (first <= self.fraction)
        inside = ~near_end & (h > 1e-13 * (1.0 + jnp.abs(t1)))
        retry = keep & inside
        # retried up to half a fraction past the estimate (an absolute margin: the steps
        # never shrink towards a kink they keep falling short of)
        return (
            keep & ~inside,
            jnp.where(retry, t0, next_t0),
            jnp.where(retry, t0 + h * (first + self.fraction / 2), next_t1),
            made_jump,
            state,
            result,
        )
