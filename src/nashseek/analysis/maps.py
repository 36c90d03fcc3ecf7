"""Stability maps: the spectral abscissa over a grid of two gains."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._equilibrium import nash_equilibrium
from .._game import _GameBase
from .._graph import Graph
from ..errors import InputError
from ..laws import LAWS, gains_for
from .constants import GameConstants, game_constants
from .linear import abscissa_function
from .theorems import THEOREMS, _bounds, _graph_lambda

__all__ = ["StabilityMap", "stability_map", "DEFAULT_AXES"]

#: The two gains a map spans by default, per law kind.
DEFAULT_AXES = {
    "observer": ("k1", "k2"),
    "filter": ("k1", "k2"),
    "distributed_observer": ("k1", "k4"),
    "distributed_filter": ("k1", "k3"),
    "velocity_feedback": ("k1", "k1"),
}


@dataclass(frozen=True)
class StabilityMap:
    """Spectral abscissa ``α`` on a log-spaced grid of two gains.

    ``abscissa[j, i]`` is ``α`` at ``(x_values[i], y_values[j])``, with every
    other gain at ``gains``. ``certified[j, i]`` says whether those gains
    satisfy the paper's theorem for the law (None for laws no theorem covers).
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

    def plot(self, ax=None, *, title: str | None = None):
        """Heat map of ``α`` (blue stable, red unstable), the boundary ``α = 0``,
        the theorem-certified region hatched, and any marked ``points``.

        Returns ``(fig, ax)``.
        """
        from matplotlib.colors import TwoSlopeNorm
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        from ..plotting import LAW_TITLES, new_axes

        fig, ax = new_axes(ax, figsize=(6.0, 4.6))
        A = np.clip(self.abscissa, -1e6, 1e6)
        lo, hi = float(np.min(A)), float(np.max(A))
        norm = TwoSlopeNorm(vcenter=0.0, vmin=min(lo, -1e-9), vmax=max(hi, 1e-9))
        X, Y = np.meshgrid(self.x_values, self.y_values)
        mesh = ax.pcolormesh(X, Y, A, cmap="RdBu_r", norm=norm, shading="nearest")
        cbar = fig.colorbar(mesh, ax=ax)
        cbar.set_label(r"spectral abscissa $\alpha$ (negative: stable)")
        handles = []
        if lo < 0 < hi:
            ax.contour(X, Y, A, levels=[0.0], colors="k", linewidths=1.5)
            handles.append(Line2D([], [], color="k", lw=1.5, label=r"$\alpha = 0$"))
        if self.certified is not None and self.certified.any():
            ax.contourf(
                X,
                Y,
                self.certified.astype(float),
                levels=[0.5, 1.5],
                colors="none",
                hatches=["///"],
            )
            ax.contour(
                X,
                Y,
                self.certified.astype(float),
                levels=[0.5],
                colors="0.15",
                linewidths=1.0,
                linestyles="--",
            )
            handles.append(
                Patch(
                    facecolor="none",
                    edgecolor="0.15",
                    hatch="///",
                    label=f"certified by {THEOREMS.get(self.kind, 'theorem')}",
                )
            )
        markers = {"default": "o", "tuned": "*", "certified": "s"}
        for label, g in self.points.items():
            if self.x_name in g and self.y_name in g:
                ax.plot(
                    g[self.x_name],
                    g[self.y_name],
                    markers.get(label, "D"),
                    color="gold",
                    mec="k",
                    ms=11 if label == "tuned" else 8,
                    label=label,
                    ls="none",
                )
                handles.append(
                    Line2D(
                        [],
                        [],
                        marker=markers.get(label, "D"),
                        color="gold",
                        mec="k",
                        ls="none",
                        label=label,
                    )
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"${self.x_name[0]}_{{{self.x_name[1:]}}}$")
        ax.set_ylabel(f"${self.y_name[0]}_{{{self.y_name[1:]}}}$")
        fixed = ", ".join(
            f"{k}={self.tied[k][1]:g}·{self.tied[k][0]}" if k in self.tied else f"{k}={v:g}"
            for k, v in self.gains.items()
            if k not in (self.x_name, self.y_name)
        )
        ax.set_title(
            title
            or f"{LAW_TITLES.get(self.kind, self.kind)}"
            + (f"\n(other gains: {fixed})" if fixed else ""),
            fontsize="medium",
        )
        if handles:
            ax.legend(handles=handles, loc="lower right", fontsize="small", framealpha=0.85)
        return fig, ax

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


def stability_map(
    game: _GameBase,
    kind: str,
    graph: Graph | None = None,
    *,
    x: str | None = None,
    y: str | None = None,
    x_range: tuple[float, float] = (0.1, 1e5),
    y_range: tuple[float, float] | None = None,
    n: int = 41,
    gains: Mapping[str, float] | None = None,
    constants: GameConstants | None = None,
    x_star: Any = None,
    points: Mapping[str, Mapping[str, float]] | None = None,
    tied: Mapping[str, tuple[str, float]] | None = None,
) -> StabilityMap:
    """Compute the spectral abscissa over a log grid of two gains.

    Parameters
    ----------
    game, kind, graph
        The game, law kind and (distributed laws) graph.
    x, y
        The two gains to vary (default :data:`DEFAULT_AXES`).
    x_range, y_range
        Ranges ``(low, high)``, log-spaced with ``n`` points each.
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
    """
    base = gains_for(kind, gains, name="gains")
    dx, dy = DEFAULT_AXES[kind]
    x = x or dx
    y = y or dy
    for name in (x, y):
        if name not in base:
            raise InputError(f"{kind} has no gain {name!r}; its gains are {sorted(base)}")
    if x == y:
        raise InputError("x and y must name two different gains")
    tied = dict(tied or {})
    for name, (other, factor) in tied.items():
        if name not in base or other not in (x, y) or name in (x, y) or not factor > 0:
            raise InputError(
                f"tied[{name!r}] must be (one of the mapped gains {x!r}, {y!r}, a positive "
                f"factor) for a gain of {kind} that is not mapped, got {(other, factor)!r}"
            )
    if y_range is None:
        y_range = (1.0, 1e14) if kind.startswith("distributed") else (0.1, 1e5)
    for name, rng in (("x_range", x_range), ("y_range", y_range)):
        if not (0 < rng[0] < rng[1]):
            raise InputError(f"{name} must satisfy 0 < low < high, got {rng}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise InputError(f"n must be an integer >= 2, got {n!r}")
    xs = np.geomspace(*x_range, n)
    ys = np.geomspace(*y_range, n)
    law = LAWS[kind](**base)
    x_star = nash_equilibrium(game) if x_star is None else game.check_action("x_star", x_star)
    alpha = abscissa_function(game, law, graph, x_star)
    A = np.empty((n, n))
    certified = None
    if kind in THEOREMS:
        K = constants if constants is not None else game_constants(game)
        lam = _graph_lambda(graph, game, kind) if kind.startswith("distributed") else None
        certified = np.zeros((n, n), dtype=bool)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            g = {**base, x: float(xv), y: float(yv)}
            g.update({name: factor * g[other] for name, (other, factor) in tied.items()})
            A[j, i] = alpha(g)
            if certified is not None:
                bounds, reasons = _bounds(kind, K, lam, g)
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
