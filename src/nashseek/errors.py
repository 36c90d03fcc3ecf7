"""Exceptions raised by nashseek.

Every error that comes from bad user input is an :class:`InputError`, which is
also a :class:`ValueError`, so ``except ValueError`` keeps working. Failures of
a numerical method on valid input are :class:`NumericalError` (a
:class:`RuntimeError`).
"""

from __future__ import annotations

__all__ = [
    "NashseekError",
    "InputError",
    "GraphError",
    "InfeasibleConstraintsError",
    "NumericalError",
    "EquilibriumNotFoundError",
    "SimulationError",
    "SimulationDivergedError",
    "PrecisionError",
    "NashseekWarning",
]


class NashseekError(Exception):
    """Base class of every exception raised by nashseek."""


class InputError(NashseekError, ValueError):
    """An argument has the wrong type, shape or value.

    The message always names the argument and what was expected.
    """


class GraphError(InputError):
    """A communication graph does not meet what the law or analysis requires."""


class InfeasibleConstraintsError(InputError):
    """Shared constraints ``A x ≤ b`` that no action profile satisfies."""


class NumericalError(NashseekError, RuntimeError):
    """A numerical method failed on otherwise valid input."""


class EquilibriumNotFoundError(NumericalError):
    """The root finder did not reach ``P(x) = 0`` within tolerance."""


class SimulationError(NumericalError):
    """The ODE solver could not finish the requested simulation."""

    def __init__(self, message: str, *, time: float | None = None):
        super().__init__(message)
        self.time = time


class SimulationDivergedError(SimulationError):
    """The closed-loop state became non-finite or left every reasonable bound.

    ``time`` holds the simulation time at which this was detected.
    """


class PrecisionError(NumericalError):
    """The answer cannot be resolved in double precision (e.g. gains so large
    that rounding swamps the eigenvalues that decide stability)."""


class NashseekWarning(UserWarning):
    """A result holds, but only weakly or with a caveat worth knowing."""
