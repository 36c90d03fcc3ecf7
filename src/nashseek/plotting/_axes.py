"""Standalone figures (no pyplot state) and the players' colours."""

from __future__ import annotations

from matplotlib.figure import Figure

__all__ = ["new_axes", "new_grid", "player_colors"]


def new_axes(ax=None, *, figsize=(6.4, 4.0)):
    """Return ``(fig, ax)``: ``ax``'s figure, or a new standalone figure."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def new_grid(n_panels: int, *, ncols: int = 2, panel_size=(5.2, 3.8)):
    """Return ``(fig, axes)``: a standalone figure of ``n_panels`` axes in rows of
    ``ncols`` (fewer when there are fewer panels); axes left over are switched off."""
    ncols = max(1, min(ncols, n_panels))
    nrows = (n_panels + ncols - 1) // ncols
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[n_panels:]:
        ax.set_axis_off()
    return fig, list(axes[:n_panels])


def player_colors(n_players: int):
    """One colour per player: ``tab10`` up to ten players, ``viridis`` beyond."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n_players <= 10 else "viridis"]
    if n_players <= 10:
        return [cmap(i) for i in range(n_players)]
    return [cmap(i / max(n_players - 1, 1)) for i in range(n_players)]
