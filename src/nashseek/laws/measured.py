"""The full-state baseline: feed back the measured velocity.

``u_i = -k1 (∂f_i/∂x_i(x) + v_i)``. This is the law that the paper's
velocity-free designs replace; it is the natural point of comparison, above all
when the velocity measurement is noisy. No theorem of the paper covers it.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ._base import AbstractStructuredVelocityEstimate
from ._law import SeekingLaw
from ._spec import LawSpec, register
from .gradient import FullInformation

__all__ = ["MeasuredVelocity", "velocity_feedback", "VELOCITY_FEEDBACK"]


class MeasuredVelocity(AbstractStructuredVelocityEstimate):
    """``ŵ = v``: the law reads the (measured) velocity. No state."""

    uses_velocity: ClassVar[bool] = True

    def output(self, t, state, x, v):
        return v

    def characteristic_polynomials(self, k1, mus, n):
        # s² + k1 s + k1 μ per eigenvalue μ of H
        return [np.stack([np.ones_like(mus), np.full_like(mus, k1), k1 * mus], axis=1)]


def velocity_feedback(*, k1: Any) -> SeekingLaw:
    """Baseline ``u = -k1 (P(x) + v)`` with the velocity measured.

    Not velocity-free: it is the reference the paper's laws are compared to.
    """
    return SeekingLaw(k1, FullInformation(), MeasuredVelocity(), spec=VELOCITY_FEEDBACK)


VELOCITY_FEEDBACK = register(
    LawSpec(
        name="velocity_feedback",
        title="velocity feedback (measured v)",
        equations="",
        build=velocity_feedback,
        default_gains={"k1": 4.0},
        requires_graph=False,
        theorem=None,
        map_axes=("k1", "k1"),
        velocity_free=False,
    )
)
