"""Stability maps: the spectral abscissa over a grid of two gains."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import check_int, check_mapping, check_range, check_real, renamed
from ..domain.equilibrium import nash_equilibrium
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError
from ..laws import LAWS, law_spec
from ..models.plant import is_double_integrator
from ._loop import gains_loop, is_plain
from .constants import GameConstants, game_constants
from .linear import abscissa_function
from .theorems import graph_lambda

__all__ = ["StabilityMap", "stability_map", "DEFAULT_AXES"]

#: The two gains a map spans by default, per law (a view of each law's ``map_axes``).
DEFAULT_AXES = {name: spec.map_axes for name, spec in LAWS.items()}


@dataclass(frozen=True)
class StabilityMap:
    """Spectral abscissa ``α`` on a log-spaced grid of two gains.

    ``abscissa[j, i]`` is ``α`` at ``(x_values[i], y_values[j])``, with every
    other gain at ``gains``. ``certified[j, i]`` says whether those gains
    satisfy the paper's theorem for the law (None for laws no theorem covers).
    Draw it with :func:`nashseek.plotting.plot_stability_map`.
    """

    kind: str
    x_name: str
    y_name: str
    x_values: np.ndarray
    y_values: np.ndarray
    abscissa: np.ndarray
    certified: np.ndarray | None
    gains: dict[str, float]
    points: dict[str, dict[str, float]] = field(default_factory=dict)
    tied: dict[str, tuple[str, float]] = field(default_factory=dict)

    @property
    def stable_fraction(self) -> float:
        return float(np.mean(self.abscissa < 0))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "x": self.x_name,
            "y": self.y_name,
            "x_values": self.x_values.tolist(),
            "y_values": self.y_values.tolist(),
            "abscissa": self.abscissa.tolist(),
            "certified": None if self.certified is None else self.certified.tolist(),
            "gains": self.gains,
            "tied": {k: list(v) for k, v in self.tied.items()},
        }


def _check_ties(tied: Any, base: Mapping[str, float], x: str, y: str, kind: str) -> dict:
    """``{gain: (mapped gain, positive factor)}``, each tie checked."""
    tied = check_mapping("tied", tied, what="(gain, factor) ties")
    for name, tie in tied.items():
        try:
            other, factor = tie
            factor = check_real(f"tied[{name!r}] factor", factor, positive=True)
        except (TypeError, ValueError, InputError):
            other, factor = None, None
        if name not in base or other not in (x, y) or name in (x, y) or factor is None:
            raise InputError(
                f"tied[{name!r}] must be (one of the mapped gains {x!r}, {y!r}, a positive "
                f"factor) for a gain of {kind} that is not mapped, got {tie!r}"
            )
        tied[name] = (other, factor)
    return tied


@renamed(kind="law")
def stability_map(
    game: AbstractGame,
    law: Any,
    graph: Graph | None = None,
    *,
    x: str | None = None,
    y: str | None = None,
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
    n: int = 41,
    gains: Mapping[str, float] | None = None,
    constants: GameConstants | None = None,
    x_star: Any = None,
    points: Mapping[str, Mapping[str, float]] | None = None,
    tied: Mapping[str, tuple[str, float]] | None = None,
    box: Any = None,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> StabilityMap:
    """Compute the spectral abscissa over a log grid of two gains.

    Parameters
    ----------
    game, law, graph
        The game, the law (a law's name, its :class:`~nashseek.LawSpec` or the law;
        its old name ``kind=`` works for one more release) and (distributed laws) graph.
    x, y
        The two gains to vary (default: the law's ``map_axes``).
    x_range, y_range
        Ranges ``(low, high)``, log-spaced with ``n`` points each (default: the
        law's ``map_ranges``).
    gains
        Values of the other gains (default: the ``nashseek reproduce`` ones).
    constants
        Game constants for the certified region (computed if not given).
    points
        Labelled gain sets to mark on the plot (e.g. default, tuned).
    tied
        Gains that follow a mapped one, ``{name: (other, factor)}`` meaning
        ``name = factor · other`` at every grid point; e.g.
        ``{"k2": ("k1", 10.0)}`` keeps the filter cut-off at ten times ``k1``
        (Theorems 2 and 4 need ``k2 > k1``).
    box
        ``(lower, upper)`` box over which :func:`game_constants` estimates the
        constants of a game whose pseudo-gradient is not affine (for the
        certified region).
    plants, measurement, actuator
        The loop's parts, as for :func:`nashseek.simulate` (what each does to the
        linearisation: :mod:`nashseek.analysis._loop`). The theorems certify the paper's
        loop only (double integrators, exact measurement, ideal actuator): for another
        loop ``certified`` is None. A prebuilt ``ClosedLoop`` is not taken: its law's
        gains are fixed, and the map varies them.
    """
    spec = law_spec(law, name="law")
    kind = spec.name
    base = spec.gains(gains, name="gains")
    dx, dy = spec.map_axes
    x = dx if x is None else x
    y = dy if y is None else y
    for arg, name in (("x", x), ("y", y)):
        if not isinstance(name, str) or name not in base:
            raise InputError(
                f"{arg} must name a gain of {kind}, one of {sorted(base)}, got {name!r}"
            )
    if x == y:
        raise InputError("x and y must name two different gains")
    tied = _check_ties(tied, base, x, y, kind)
    x_range = spec.map_ranges[0] if x_range is None else x_range
    y_range = spec.map_ranges[1] if y_range is None else y_range
    x_range = check_range("x_range", x_range)
    y_range = check_range("y_range", y_range)
    n = check_int("n", n, minimum=2)
    points = check_mapping("points", points, what="gain sets")
    xs = np.geomspace(*x_range, n)
    ys = np.geomspace(*y_range, n)
    law = spec(**base)
    loop = gains_loop(game, law, graph, plants=plants, measurement=measurement,
                      actuator=actuator, name="stability_map")  # fmt: skip
    x_star = nash_equilibrium(game) if x_star is None else game.check_action("x_star", x_star)
    alpha = abscissa_function(loop, x_star)
    A = np.empty((n, n))
    certified = None
    theorem = spec.theorem
    paper_loop = is_double_integrator(loop.plant) and is_plain(loop)
    if theorem is not None and paper_loop:
        K = constants if constants is not None else game_constants(game, box=box)
        lam = graph_lambda(graph, game, kind) if spec.requires_graph else None
        certified = np.zeros((n, n), dtype=bool)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            g = {**base, x: float(xv), y: float(yv)}
            g.update({name: factor * g[other] for name, (other, factor) in tied.items()})
            A[j, i] = alpha(g)
            if certified is not None:
                assert theorem is not None  # (certified is only made with a theorem)
                bounds, reasons = theorem.bounds(K, lam, g)
                certified[j, i] = not reasons and all(g[k] > b for k, b in bounds.items())
    return StabilityMap(
        kind=kind,
        x_name=x,
        y_name=y,
        x_values=xs,
        y_values=ys,
        abscissa=A,
        certified=certified,
        gains=base,
        points={k: dict(v) for k, v in (points or {}).items()},
        tied=tied,
    )
