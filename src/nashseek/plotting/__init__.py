"""Figures of trajectories, errors, graphs and stability maps; planar animations.

This is the view layer: it reads results, graphs and maps, and nothing below
it imports it. Every function returns ``(fig, ax)`` and never calls
``plt.show()``; when no ``ax`` is given it creates a standalone
:class:`matplotlib.figure.Figure` (no pyplot global state), which can be saved
with ``fig.savefig(...)`` and displays in notebooks.

The players in their plane (:func:`plot_plane`, :func:`animate`) live in
:mod:`nashseek.plotting.plane`; every name is here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import networkx as nx
import numpy as np
from jaxtyping import ArrayLike, Float
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import NullFormatter

from ..analysis.maps import StabilityMap
from ..domain.graph import Graph
from ..edge.result import SimulationResult
from ..errors import InputError
from ..laws import LAWS
from ._axes import new_axes, new_grid
from ._axes import player_colors as _player_colors
from .arms import animate_arms, plot_arms
from .plane import animate, plot_plane

__all__ = [
    "plot_trajectories",
    "plot_positions",
    "plot_velocities",
    "plot_distance",
    "plot_distances",
    "plot_graph",
    "plot_stability_map",
    "plot_sweep",
    "plot_plane",
    "animate",
    "plot_arms",
    "animate_arms",
    "new_axes",
    "new_grid",
    "LAW_TITLES",
]

LAW_TITLES = {name: spec.title for name, spec in LAWS.items()}

_LINESTYLES = ["-", "--", ":", "-."]


def _label(symbol: str, player: int, coord: int, dim: int) -> str:
    if dim == 1:
        return f"${symbol}_{{{player + 1}}}$"
    return f"${symbol}_{{{player + 1}{coord + 1}}}$"


def plot_trajectories(
    result: SimulationResult,
    which: str = "x",
    ax: Axes | None = None,
    *,
    reference: Any = None,
    title: str | None = None,
    legend: bool | None = None,
) -> tuple[Figure, Axes]:
    """Plot every coordinate of ``x`` (actions) or ``v`` (velocities) over time.

    Colours identify players; line styles identify a player's coordinates
    (``x_{ik}`` is coordinate ``k`` of player ``i``, 1-based as in the paper).
    ``reference`` (e.g. the Nash equilibrium) is drawn as thin dotted lines.
    """
    if not isinstance(result, SimulationResult):
        raise InputError(f"result must be a SimulationResult, got {type(result).__name__}")
    if which not in ("x", "v"):
        raise InputError(f"which must be 'x' or 'v', got {which!r}")
    game = result.game
    if reference is not None:
        reference = game.check_action("x_star" if which == "x" else "reference", reference)
    if result.is_batch:
        raise InputError("result holds a batch; plot one member, result[b]")
    data = result.trajectory(which, what="plot_trajectories")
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
        title = result.law.title
    if title:
        ax.set_title(title)
    if legend is None:
        legend = game.n <= 20
    if legend:
        ax.legend(ncol=2 if game.n > 5 else 1, fontsize="small", loc="best", frameon=False)
    return fig, ax


def plot_positions(
    result: SimulationResult,
    ax: Axes | None = None,
    *,
    x_star: Float[ArrayLike, " n"] | None = None,
    title: str | None = None,
) -> tuple[Figure, Axes]:
    """Plot the actions over time, with ``x_star`` as reference lines; ``(fig, ax)``."""
    return plot_trajectories(result, "x", ax=ax, reference=x_star, title=title)


def plot_velocities(
    result: SimulationResult, ax: Axes | None = None, *, title: str | None = None
) -> tuple[Figure, Axes]:
    """Plot the velocities over time; ``(fig, ax)``."""
    return plot_trajectories(result, "v", ax=ax, reference=None, title=title)


def plot_distance(
    results: Mapping[str, SimulationResult] | SimulationResult,
    x_star: Any,
    ax: Axes | None = None,
    *,
    title: str | None = None,
    label: str | None = None,
) -> tuple[Figure, Axes]:
    """Semi-log plot of ``‖x(t) - x*‖`` for one run, or several keyed by label."""
    if isinstance(results, SimulationResult):
        results = {label or results.law.name: results}
    curves = {name: (res.t, res.distance_to(x_star)) for name, res in results.items()}
    return plot_distances(curves, ax, title=title)


def plot_distances(
    curves: Mapping[str, tuple[Any, Any]],
    ax: Axes | None = None,
    *,
    styles: Mapping[str, Mapping[str, Any]] | None = None,
    title: str | None = None,
    ylim: tuple[float, float] | None = None,
    legend: Mapping[str, Any] | None = None,
) -> tuple[Figure, Axes]:
    """Semi-log plot of several distances ``‖x(t) - x*‖`` (of runs, laws, gain sets).

    ``curves`` maps a label to ``(t, distance)``; ``styles`` maps a label to
    options of its line (``ls``, ``color``, ``lw``: default ``lw = 1.5``). A
    distance of exactly 0, which a log axis cannot show, is drawn at the smallest
    positive float. ``ylim`` fixes the range of the distances shown. The legend
    (up to 12 curves; none beyond) is small and frameless unless ``legend`` says
    otherwise (options of :meth:`~matplotlib.axes.Axes.legend`). Returns ``(fig, ax)``.
    """
    fig, ax = new_axes(ax)
    for label, (t, d) in curves.items():
        style = {"lw": 1.5, **(styles or {}).get(label, {})}
        ax.semilogy(t, np.maximum(np.asarray(d), np.finfo(float).tiny), label=label, **style)
    ax.set_xlabel("time $t$")
    ax.set_ylabel(r"$\|x(t) - x^*\|$")
    ax.grid(True, which="both", alpha=0.3)
    if ylim is not None:
        ax.set_ylim(*ylim)
    if title:
        ax.set_title(title)
    if curves and len(curves) <= 12:
        ax.legend(**{"fontsize": "small", "frameon": False, **(legend or {})})
    return fig, ax


def plot_graph(
    graph: Graph, ax: Axes | None = None, *, layout: str = "circular", title: str | None = None
) -> tuple[Figure, Axes]:
    """Draw a communication graph with players numbered from 1 (as in the paper)."""
    fig, ax = new_axes(ax, figsize=(3.6, 3.6))
    g = graph.to_networkx()
    if layout == "circular":
        pos = nx.circular_layout(g)
    elif layout == "spring":
        pos = nx.spring_layout(g, seed=0)
    else:
        raise InputError(f"layout must be 'circular' or 'spring', got {layout!r}")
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


def _gain_label(name: str) -> str:
    return f"${name[0]}_{{{name[1:]}}}$"


def plot_stability_map(
    smap: StabilityMap, ax: Axes | None = None, *, title: str | None = None
) -> tuple[Figure, Axes]:
    """Heat map of a :class:`~nashseek.analysis.StabilityMap`.

    The spectral abscissa ``α`` (blue stable, red unstable), the boundary
    ``α = 0``, the theorem-certified region hatched, and any marked ``points``.
    Returns ``(fig, ax)``.
    """
    spec = LAWS.get(smap.kind)
    fig, ax = new_axes(ax, figsize=(6.0, 4.6))
    A = np.clip(smap.abscissa, -1e6, 1e6)
    lo, hi = float(np.min(A)), float(np.max(A))
    norm = TwoSlopeNorm(vcenter=0.0, vmin=min(lo, -1e-9), vmax=max(hi, 1e-9))
    X, Y = np.meshgrid(smap.x_values, smap.y_values)
    mesh = ax.pcolormesh(X, Y, A, cmap="RdBu_r", norm=norm, shading="nearest")
    cbar = fig.colorbar(mesh, ax=ax)
    cbar.set_label(r"spectral abscissa $\alpha$ (negative: stable)")
    handles: list[Artist] = []
    if lo < 0 < hi:
        ax.contour(X, Y, A, levels=[0.0], colors="k", linewidths=1.5)
        handles.append(Line2D([], [], color="k", lw=1.5, label=r"$\alpha = 0$"))
    if smap.certified is not None and smap.certified.any():
        C = smap.certified.astype(float)
        ax.contourf(X, Y, C, levels=[0.5, 1.5], colors="none", hatches=["///"])
        ax.contour(X, Y, C, levels=[0.5], colors="0.15", linewidths=1.0, linestyles="--")
        theorem = spec.theorem.name if spec is not None and spec.theorem else "theorem"
        handles.append(
            Patch(facecolor="none", edgecolor="0.15", hatch="///", label=f"certified by {theorem}")
        )
    markers = {"default": "o", "tuned": "*", "certified": "s"}
    for label, g in smap.points.items():
        if smap.x_name in g and smap.y_name in g:
            marker = markers.get(label, "D")
            ax.plot(
                g[smap.x_name],
                g[smap.y_name],
                marker,
                color="gold",
                mec="k",
                ms=11 if label == "tuned" else 8,
                label=label,
                ls="none",
            )
            handles.append(
                Line2D([], [], marker=marker, color="gold", mec="k", ls="none", label=label)
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(_gain_label(smap.x_name))
    ax.set_ylabel(_gain_label(smap.y_name))
    fixed = ", ".join(
        f"{k}={smap.tied[k][1]:g}·{smap.tied[k][0]}" if k in smap.tied else f"{k}={v:g}"
        for k, v in smap.gains.items()
        if k not in (smap.x_name, smap.y_name)
    )
    default_title = spec.title if spec is not None else smap.kind
    ax.set_title(
        title or default_title + (f"\n(other gains: {fixed})" if fixed else ""),
        fontsize="medium",
    )
    if handles:
        ax.legend(handles=handles, loc="lower right", fontsize="small", framealpha=0.85)
    return fig, ax


def plot_sweep(
    x: Any,
    curves: Mapping[str, Any],
    ax: Axes | None = None,
    *,
    spread: Mapping[str, tuple[Any, Any]] | None = None,
    xlabel: str = "",
    ylabel: str = "",
    title: str | None = None,
    logx: bool = True,
    logy: bool = True,
    marker: str = "o",
    levels: Mapping[str, float] | None = None,
) -> tuple[Figure, Axes]:
    """One curve per label over a swept parameter, with an optional shaded spread.

    ``curves`` maps a label (a law's name is shown as its title) to values at
    ``x``; ``spread`` maps a label to ``(low, high)`` arrays, drawn as a band;
    ``levels`` maps a label to a value drawn as a dotted horizontal line in its
    curve's colour (e.g. the value without the swept effect). Values that are
    not finite (a run that did not converge) are left out.
    """
    fig, ax = new_axes(ax)
    x = np.asarray(x, dtype=float)
    for label, values in curves.items():
        y = np.asarray(values, dtype=float)
        ok = np.isfinite(y)
        (line,) = ax.plot(x[ok], y[ok], marker=marker, ms=4, lw=1.5,
                          label=LAW_TITLES.get(label, label))  # fmt: skip
        if spread and label in spread:
            lo, hi = (np.asarray(a, dtype=float) for a in spread[label])
            band = ok & np.isfinite(lo) & np.isfinite(hi)
            ax.fill_between(x[band], lo[band], hi[band], color=line.get_color(), alpha=0.2, lw=0)
        if levels and label in levels and np.isfinite(levels[label]):
            ax.axhline(levels[label], color=line.get_color(), ls=":", lw=1)
    for on, axis, scale in ((logx, ax.xaxis, ax.set_xscale), (logy, ax.yaxis, ax.set_yscale)):
        if on:
            scale("log")
            axis.set_minor_formatter(NullFormatter())  # no crowded labels on short ranges
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize="small", frameon=False)
    return fig, ax
