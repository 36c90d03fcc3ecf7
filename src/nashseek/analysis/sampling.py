"""The longest sample period for which sampled-data control stays stable.

With sampled-data control (``ns.simulate(..., sample_period=Ts)``) one period
is a map ``s_k ↦ s_{k+1} = Φ_Ts(s_k)``. At the Nash equilibrium its Jacobian
``M(Ts)`` decides stability: the closed loop is exponentially stable iff the
spectral radius ``ρ(M(Ts)) < 1``. For games with an affine pseudo-gradient the
map is affine, so this is exact; otherwise it holds for the linearisation at
the equilibrium (locally).

:func:`max_sample_period` scans ``Ts`` on a geometric grid from very short
periods (where ``ρ`` is just below 1 when the continuous loop is stable) and
bisects the first crossing of ``ρ = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_real, renamed
from ..core.closed_loop import ClosedLoop
from ..core.sampled import period_spectral_radius, stable_period
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError, NumericalError
from ..laws import SeekingLaw
from ..models.schedule import GraphSchedule
from ._loop import analysis_loop
from .constants import as_quadratic

__all__ = ["SamplePeriodBound", "max_sample_period", "period_spectral_radius"]


@dataclass(frozen=True)
class SamplePeriodBound:
    """The longest stable sample period and how it was found.

    Attributes
    ----------
    period : float
        ``Ts*``: for every ``Ts`` in ``(0, Ts*)`` scanned, ``ρ(M(Ts)) < 1``.
    exact : bool
        True for an affine pseudo-gradient (the map is affine); False when it
        holds for the linearisation at the equilibrium.
    grid : ndarray
        The periods scanned, shortest first, up to the first unstable one (the scan stops
        there); ``spectral_radius`` is ``ρ(M)`` at each.
    spectral_radius : ndarray
    note : str
    """

    period: float
    exact: bool
    grid: np.ndarray
    spectral_radius: np.ndarray
    note: str

    def __repr__(self) -> str:  # (the scan's arrays summarised, not dumped)
        kind = "exact" if self.exact else "linearised"
        return (
            f"SamplePeriodBound(period={self.period:.6g}, {kind}, "
            f"{len(self.grid)} periods scanned, note={self.note!r})"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "period": self.period,
            "exact": self.exact,
            "grid": self.grid.tolist(),
            "spectral_radius": self.spectral_radius.tolist(),
            "note": self.note,
        }


@renamed(strategy="law", at="x_star")
def max_sample_period(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    x_star: Any = None,
    shortest: float = 1e-4,
    longest: float = 10.0,
    rtol: float = 1e-6,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> SamplePeriodBound:
    """The largest ``Ts`` such that sampled-data control is stable for all ``Ts`` below it.

    Parameters
    ----------
    game, law, graph
        As for :func:`nashseek.simulate` (a fixed graph); or a prebuilt
        :class:`~nashseek.ClosedLoop` alone in place of the game.
    x_star
        The equilibrium ``x*`` (computed if not given; its old name ``at=`` works for
        one more release).
    shortest, longest
        The scanned range of periods. If the loop is unstable already at
        ``shortest`` (the continuous loop is unstable), an error is raised; if
        it is stable up to ``longest``, ``period = longest`` with a note.
    rtol
        Relative accuracy of the bisection.
    plants, measurement, actuator
        The loop's parts, as for :func:`nashseek.simulate` (each plant needs an exact
        ``step``; the frozen velocity entries of first-order players are left out of the
        period map). The period map is linearised at the rest point, where a saturation
        is the identity and white noise has no drift (:mod:`nashseek.analysis._loop`).
    """
    shortest = check_real("shortest", shortest, positive=True)
    longest = check_real("longest", longest, positive=True)
    if not longest > shortest:
        raise InputError(f"longest must exceed shortest = {shortest:g}, got {longest:g}")
    rtol = check_real("rtol", rtol, positive=True)
    if not rtol < 1:
        raise InputError(f"rtol must be a relative accuracy in (0, 1), got {rtol:g}")
    if isinstance(graph, GraphSchedule):
        raise InputError(
            "graph: max_sample_period analyses the period map of one fixed graph, and a "
            "GraphSchedule switches between several; analyse each of its graphs "
            "(max_sample_period(..., graph=g) for g in schedule.graphs) or simulate the schedule"
        )
    loop = analysis_loop(
        game, law, graph, plants=plants, measurement=measurement, actuator=actuator
    )
    rest = loop.rest_state(x_star)
    exact = as_quadratic(loop.game) is not None
    grid, rho, period = stable_period(loop, rest, shortest=shortest, longest=longest, rtol=rtol)
    how = "exact: the pseudo-gradient is affine" if exact else (
        "at the linearisation about the Nash equilibrium (local)")  # fmt: skip
    if rho[0] >= 1:
        raise NumericalError(
            f"sampled-data control is unstable even at Ts = {shortest:g} (spectral radius "
            f"{rho[0]:.6g}): the continuous closed loop is not stable with these gains"
        )
    if period is None:
        return SamplePeriodBound(
            longest, exact, grid, rho,
            f"stable for every period scanned up to {longest:g}; {how}",
        )  # fmt: skip
    return SamplePeriodBound(period, exact, grid, rho, f"first crossing of ρ = 1; {how}")
