"""The largest stable communication delay of sampled-data control.

With ``ns.simulate(..., sample_period=Ts, delay=d)`` each player's broadcast reaches
its neighbours ``d`` periods late. One period is then a map of the *augmented* state:
the closed loop's state, what each player last sent, the ``d`` broadcasts in flight and
what each receiver holds. :func:`delayed_spectral_radius` builds exactly that map, as the
loop's own network part (:class:`~nashseek.Communication`) computes it, and takes its
Jacobian at the Nash equilibrium: the loop is exponentially stable iff its spectral radius
is below one. :func:`max_delay` takes the same map for every delay from three Jacobians
of one period, computed once (:mod:`nashseek.analysis._delay_map`: ``s_{k+1} = A s_k +
M s_{k-d}``), so that a scan over a hundred delays compiles one program. For games with
an affine pseudo-gradient the map is affine, so this is exact; otherwise it holds for the
linearisation at the equilibrium (locally).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np

from .._validation import check_int, check_real
from ..core.closed_loop import ClosedLoop
from ..core.sampled import period_spectral_radius
from ..domain.equilibrium import nash_equilibrium
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError, NumericalError
from ..laws import SeekingLaw
from ..models.network import Communication
from ._delay_map import DelayMap
from ._loop import analysis_loop
from .constants import as_quadratic

__all__ = ["DelayBound", "max_delay", "delayed_spectral_radius"]


@dataclass(frozen=True)
class DelayBound:
    """The largest stable delay and how it was found.

    Attributes
    ----------
    delay : int
        ``d*``: every delay ``0..d*`` periods is stable (``ρ < 1``); ``d* + 1`` is not
        (or ``d* = longest`` with a note).
    exact : bool
        True for an affine pseudo-gradient; False for the linearisation at ``x*``.
    sample_period : float
    spectral_radius : ndarray
        ``ρ`` of the augmented period map for the delays ``0, 1, ...`` scanned.
    note : str
    """

    delay: int
    exact: bool
    sample_period: float
    spectral_radius: np.ndarray
    note: str

    def __repr__(self) -> str:  # (the scan's radii summarised, not dumped)
        kind = "exact" if self.exact else "linearised"
        return (
            f"DelayBound(delay={self.delay}, {kind}, sample_period={self.sample_period:.6g}, "
            f"{len(self.spectral_radius)} delays scanned, note={self.note!r})"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "delay": self.delay,
            "exact": self.exact,
            "sample_period": self.sample_period,
            "spectral_radius": self.spectral_radius.tolist(),
            "note": self.note,
        }


def delayed_spectral_radius(
    game: AbstractGame | ClosedLoop, law: SeekingLaw | None = None, graph: Graph | None = None,
    delay: int = 0, sample_period: float = 0.0, x_star: Any = None, *, plants: Any = None,
    measurement: Any = None, actuator: Any = None,
) -> float:  # fmt: skip
    """``ρ`` of one period of sampled-data control with messages ``delay`` periods late,
    at the Nash equilibrium (every player broadcasting at every sample). The loop is
    :func:`max_delay`'s, with the delay as its network part."""
    loop = analysis_loop(
        game, law, graph, plants=plants, measurement=measurement, actuator=actuator,
        network=Communication(delay=delay),
    )  # fmt: skip
    x_star = nash_equilibrium(loop.game) if x_star is None else x_star
    rest = loop.equilibrium_state(x_star)
    if delay > 0:  # in the steady regime every message in flight was sent
        queue = dict(rest.network["queue"])
        queue["sent"] = queue["sent"] | True
        rest = rest._replace(network={**rest.network, "queue": queue, "k": rest.network["k"] + 1})
    return period_spectral_radius(loop, rest, sample_period)


def max_delay(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    sample_period: float,
    x_star: Any = None,
    longest: int = 100,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> DelayBound:
    """The largest delay, in sample periods, for which sampled-data control stays stable.

    Delays are scanned from 0 upwards; the answer is the last of the stable delays
    before the first unstable one. Exact for affine games (the delayed sampled system
    is one augmented linear map), linearised otherwise; :attr:`DelayBound.note` says
    which.

    Parameters
    ----------
    game, law, graph
        As for :func:`nashseek.simulate`: a distributed law on a fixed graph; or a
        prebuilt :class:`~nashseek.ClosedLoop` alone in place of the game (its network
        part, if any, is replaced by the delay studied).
    sample_period
        The sample period ``Ts`` (a delay of ``d`` periods is ``d Ts`` seconds).
    x_star
        The Nash equilibrium (computed if not given).
    longest
        The longest delay scanned.
    plants, measurement, actuator
        The loop's parts, as for :func:`nashseek.simulate` (what each does to the
        linearisation: :mod:`nashseek.analysis._loop`).

    Returns
    -------
    DelayBound
        The delay, the spectral radii scanned and how exact they are.
    """
    period = check_real("sample_period", sample_period, positive=True)
    longest = check_int("longest", longest, minimum=0)
    base = analysis_loop(
        game, law, graph, plants=plants, measurement=measurement, actuator=actuator
    )
    if not base.law.requires_graph:
        raise InputError(
            f"law: max_delay is for the distributed laws, whose players hear their "
            f"neighbours; the {base.law.kind} law is centralized"
        )
    if not isinstance(game, ClosedLoop) and not isinstance(graph, Graph):
        raise InputError(f"graph must be one fixed ns.Graph, got {type(graph).__name__}")
    game = base.game
    x_star = nash_equilibrium(game) if x_star is None else game.check_action("x_star", x_star)
    exact = as_quadratic(game) is not None
    how = "exact: the pseudo-gradient is affine" if exact else (
        "at the linearisation about the Nash equilibrium (local)")  # fmt: skip
    # the period map's blocks once, then every delay from them (_delay_map)
    delayed = DelayMap.build(base, base.equilibrium_state(jnp.asarray(x_star)), period)
    rho: list[float] = []
    for d in range(longest + 1):
        rho.append(delayed.spectral_radius(d))
        if rho[-1] >= 1:
            break
    if rho[0] >= 1:
        raise NumericalError(
            f"sampled-data control is unstable already without delay at sample_period = "
            f"{period:g} (spectral radius {rho[0]:.6g}); shorten the period (see "
            "max_sample_period)"
        )
    radii = np.asarray(rho)
    if radii[-1] < 1:
        return DelayBound(longest, exact, period, radii,
                          f"stable for every delay scanned up to {longest}; {how}")  # fmt: skip
    return DelayBound(len(rho) - 2, exact, period, radii,
                      f"delay {len(rho) - 1} is the first unstable one; {how}")  # fmt: skip
