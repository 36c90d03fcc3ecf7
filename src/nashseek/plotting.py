"""Figures of trajectories, errors and graphs.

Every function returns ``(fig, ax)`` and never calls ``plt.show()``; when no
``ax`` is given it creates a standalone :class:`matplotlib.figure.Figure`
(no pyplot global state), which can be saved with ``fig.savefig(...)`` and
displays in notebooks.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from ._graph import Graph
    from ._result import SimulationResult

__all__ = ["plot_trajectories", "plot_distance", "plot_graph", "new_axes", "LAW_TITLES"]

#: Human-readable titles for each law kind.
LAW_TITLES = {
    "observer": "observer-based law (d2)-(d3)",
    "filter": "filter-based law (eq1)-(eq3)",
    "distributed_observer": "distributed observer-based law (dd2)-(dd3)",
    "distributed_filter": "distributed filter-based law (Y1)-(Y3)",
    "velocity_feedback": "velocity feedback (measured v)",
}

_LINESTYLES = ["-", "--", ":", "-."]


def new_axes(ax=None, *, figsize=(6.4, 4.0)):
    """Return ``(fig, ax)``: ``ax``'s figure, or a new standalone figure."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def _player_colors(n_players: int):
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n_players <= 10 else "viridis"]
    if n_players <= 10:
        return [cmap(i) for i in range(n_players)]
    return [cmap(i / max(n_players - 1, 1)) for i in range(n_players)]


def _label(symbol: str, player: int, coord: int, dim: int) -> str:
    if dim == 1:
        return f"${symbol}_{{{player + 1}}}$"
    return f"${symbol}_{{{player + 1}{coord + 1}}}$"


def plot_trajectories(
    result: SimulationResult,
    which: str = "x",
    ax=None,
    *,
    reference: Any = None,
    title: str | None = None,
    legend: bool | None = None,
):
    """Plot every coordinate of ``x`` (actions) or ``v`` (velocities) over time.

    Colours identify players; line styles identify a player's coordinates
    (``x_{ik}`` is coordinate ``k`` of player ``i``, 1-based as in the paper).
    ``reference`` (e.g. the Nash equilibrium) is drawn as thin dotted lines.
    """
    if which not in ("x", "v"):
        raise ValueError(f"which must be 'x' or 'v', got {which!r}")
    game = result.game
    data = result.x if which == "x" else result.v
    fig, ax = new_axes(ax)
    colors = _player_colors(game.n_players)
    for i in range(game.n_players):
        b = game.block(i)
        for k, c in enumerate(range(b.start, b.stop)):
            ax.plot(
                result.t,
                data[:, c],
                color=colors[i],
                ls=_LINESTYLES[k % len(_LINESTYLES)],
                lw=1.4,
                label=_label(which, i, k, game.dims[i]),
            )
            if reference is not None:
                ax.axhline(np.asarray(reference)[c], color=colors[i], lw=0.6, ls=":", alpha=0.8)
    ax.set_xlabel("time $t$")
    ax.set_ylabel("actions $x_i(t)$" if which == "x" else "velocities $v_i(t)$")
    ax.set_xlim(result.t[0], result.t[-1])
    ax.grid(True, alpha=0.3)
    if title is None:
        title = LAW_TITLES.get(result.strategy.kind, result.strategy.kind)
    if title:
        ax.set_title(title)
    if legend is None:
        legend = game.n <= 20
    if legend:
        ax.legend(ncol=2 if game.n > 5 else 1, fontsize="small", loc="best", frameon=False)
    return fig, ax


def plot_distance(
    results: Mapping[str, SimulationResult],
    x_star: Any,
    ax=None,
    *,
    title: str | None = None,
):
    """Semi-log plot of ``‖x(t) - x*‖`` for several runs, keyed by label."""
    fig, ax = new_axes(ax)
    for label, res in results.items():
        d = res.distance_to(x_star)
        ax.semilogy(res.t, np.maximum(d, np.finfo(float).tiny), label=label, lw=1.5)
    ax.set_xlabel("time $t$")
    ax.set_ylabel(r"$\|x(t) - x^*\|$")
    ax.grid(True, which="both", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize="small", frameon=False)
    return fig, ax


def plot_graph(graph: Graph, ax=None, *, layout: str = "circular", title: str | None = None):
    """Draw a communication graph with players numbered from 1 (as in the paper)."""
    import networkx as nx

    fig, ax = new_axes(ax, figsize=(3.6, 3.6))
    g = graph.to_networkx()
    if layout == "circular":
        pos = nx.circular_layout(g)
    elif layout == "spring":
        pos = nx.spring_layout(g, seed=0)
    else:
        raise ValueError(f"layout must be 'circular' or 'spring', got {layout!r}")
    colors = _player_colors(graph.n_players)
    nx.draw_networkx_edges(g, pos, ax=ax, width=1.5, edge_color="0.4")
    nx.draw_networkx_nodes(g, pos, ax=ax, node_color=colors, node_size=550, edgecolors="k")
    nx.draw_networkx_labels(
        g, pos, ax=ax, labels={i: str(i + 1) for i in g.nodes}, font_color="white"
    )
    ax.set_aspect("equal")
    ax.margins(0.15)
    ax.set_axis_off()
    ax.set_title(title if title is not None else (graph.name or "communication graph"))
    return fig, ax
