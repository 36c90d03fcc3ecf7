"""The full-state baseline: feed back the measured velocity.

``u_i = -k1 (∂f_i/∂x_i(x) + v_i)``. This is the law that the paper's
velocity-free designs replace; it is the natural point of comparison, above all
when the velocity measurement is noisy.
"""

from __future__ import annotations

from typing import Any, ClassVar

from ._base import SeekingLaw, VelocityEstimate
from .gradient import FullInformation

__all__ = ["MeasuredVelocity", "velocity_feedback"]


class MeasuredVelocity(VelocityEstimate):
    """``ŵ = v``: the velocity is measured exactly. No state."""

    uses_velocity: ClassVar[bool] = True

    def output(self, state, x, v):
        return v


def velocity_feedback(*, k1: Any) -> SeekingLaw:
    """Baseline ``u = -k1 (P(x) + v)`` with the velocity measured.

    Not velocity-free: it is the reference the paper's laws are compared to.
    """
    return SeekingLaw(
        k1, FullInformation(), MeasuredVelocity(), kind="velocity_feedback", equations=""
    )
