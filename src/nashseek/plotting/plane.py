"""The players' actions as points in the plane (the paper's mobile sensors): a figure
of their paths (:func:`plot_plane`) and an animation (:func:`animate`)."""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import ArrayLike, Float
from matplotlib.axes import Axes
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .._validation import check_int
from ..domain.graph import Graph
from ..edge.result import SimulationResult
from ..errors import InputError
from ._axes import new_axes
from ._axes import player_colors as _player_colors

__all__ = ["animate", "plot_plane"]

_LINKS = ("start", "final")
_LINK_COLOR = "0.6"


def _plane_data(result: Any, x_star: Any, graph: Any, what: str):
    """Validate a planar result; its positions ``(T, N, 2)``, ``x*`` ``(N, 2)`` and edges."""
    if not isinstance(result, SimulationResult):
        raise InputError(f"result must be a SimulationResult, got {type(result).__name__}")
    game = result.game
    dims = tuple(int(d) for d in game.dims)
    if any(d != 2 for d in dims):
        raise InputError(
            f"result: {what} needs every player to have a 2-D action; this game has dims {dims}"
        )
    N = game.n_players
    if result.is_batch:
        raise InputError(f"result holds a batch; {what} draws one member, result[b]")
    x = result.trajectory("x", what=what)
    pos = np.stack([x[:, game.block(i)] for i in range(N)], axis=1)
    star = None
    if x_star is not None:
        x_star = game.check_action("x_star", x_star)
        star = np.stack([x_star[game.block(i)] for i in range(N)])
    if graph is None:  # a GraphSchedule has no single edge set: draw no links
        graph = result.graph if isinstance(result.graph, Graph) else None
    elif not isinstance(graph, Graph):
        raise InputError(
            f"graph must be a nashseek Graph or None, got {type(graph).__name__} "
            "(a GraphSchedule has no single set of links: pass one of its graphs)"
        )
    if graph is not None and graph.n_players != N:
        raise InputError(f"graph has {graph.n_players} players but the game has {N}")
    edges = [] if graph is None else graph.edges
    return pos, star, edges


def _link_lines(segments: np.ndarray, **kwargs: Any):
    """Thin grey lines: the communication links."""
    from matplotlib.collections import LineCollection

    return LineCollection(segments, colors=_LINK_COLOR, linewidths=0.8, zorder=1, **kwargs)  # type: ignore[arg-type]


def _segments(points: np.ndarray, edges) -> np.ndarray:
    """Line segments ``(|E|, 2, 2)`` between the players' ``points`` ``(N, 2)``."""
    if not edges:
        return np.zeros((0, 2, 2))
    i, j = np.asarray(edges).T
    return np.stack([points[i], points[j]], axis=1)


def _plane_legend(ax, colors, *, star: bool, links: bool, end: str = "end") -> None:
    """Players 1..N by colour, then the marker styles in neutral grey."""
    handles = [Line2D([], [], color=c, lw=2, label=str(i + 1)) for i, c in enumerate(colors)]
    if len(colors) > 10:  # a long list of numbers says nothing: show the first and last
        handles = [handles[0], handles[-1]]
    key = "0.3"
    handles += [
        Line2D([], [], marker="o", mfc="none", mec=key, ls="none", label="start"),
        Line2D([], [], marker="o", color=key, ls="none", label=end),
    ]
    if star:
        handles.append(
            Line2D([], [], marker="*", color=key, mec="k", ms=10, ls="none", label="$x^*$")
        )
    if links:
        handles.append(Line2D([], [], color=_LINK_COLOR, lw=0.8, label="link"))
    ax.legend(handles=handles, title="player", fontsize="small", title_fontsize="small",
              loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)  # fmt: skip


def _plane_axes(ax, adjustable: str = "datalim") -> None:
    ax.set_aspect("equal", adjustable=adjustable)
    ax.set_xlabel("first coordinate $x_{i1}$")
    ax.set_ylabel("second coordinate $x_{i2}$")
    ax.grid(True, alpha=0.3)


def plot_plane(
    result: SimulationResult,
    ax: Axes | None = None,
    *,
    x_star: Float[ArrayLike, " n"] | None = None,
    graph: Graph | None = None,
    title: str | None = None,
    links: str | None = "final",
) -> tuple[Figure, Axes]:
    """The players' actions as points in the plane: the mobile sensors of the paper.

    Every player must have a 2-D action. Each player's path is drawn in its
    colour, from a hollow circle (start) to a filled one (end); ``x_star``
    (the Nash equilibrium), if given, is a star per player. The communication
    links of ``graph`` (default ``result.graph`` when it is a :class:`Graph`;
    a switching schedule has no single set of links, so none are drawn unless
    a graph is passed) are thin grey lines between the players' positions at
    the start or the end (``links="start"``, ``"final"`` or ``None``).
    Returns ``(fig, ax)``.

    Artists carry ids for inspection: ``path-i``, ``start-i``, ``end-i``,
    ``nash-i`` (players from 1) and ``links``.
    """
    pos, star, edges = _plane_data(result, x_star, graph, "plot_plane")
    if links is not None and links not in _LINKS:
        raise InputError(f"links must be 'start', 'final' or None, got {links!r}")
    fig, ax = new_axes(ax, figsize=(6.4, 4.8))
    colors = _player_colors(pos.shape[1])
    for i, c in enumerate(colors):
        p = str(i + 1)
        ax.plot(pos[:, i, 0], pos[:, i, 1], color=c, lw=1.5, zorder=2, gid=f"path-{p}")
        ax.plot(*pos[0, i], "o", mfc="white", mec=c, mew=1.5, ms=7, zorder=3, gid=f"start-{p}")
        ax.plot(*pos[-1, i], "o", color=c, mec="k", mew=0.6, ms=6, zorder=6, gid=f"end-{p}")
        if star is not None:
            ax.plot(*star[i], "*", color=c, mec="k", mew=0.6, ms=13, zorder=5, gid=f"nash-{p}")
    drawn = links is not None and len(edges) > 0
    if drawn:
        at = pos[0] if links == "start" else pos[-1]
        ax.add_collection(_link_lines(_segments(at, edges), gid="links"))
    _plane_axes(ax)
    if title is None:
        title = result.law.title
    if title:
        ax.set_title(title)
    _plane_legend(ax, colors, star=star is not None, links=drawn)
    return fig, ax


def _frame_indices(n_saved: int, frames: Any) -> np.ndarray:
    if frames is None:
        frames = min(n_saved, 120)
    frames = check_int("frames", frames, minimum=1)
    if frames > n_saved:
        raise InputError(
            f"frames must be <= the number of saved times ({n_saved}), got {frames}; "
            "simulate with more recorded times (ts or n_points) for more frames"
        )
    return np.round(np.linspace(0, n_saved - 1, frames)).astype(int)


def _movie_writer(value: Any, fps: int):
    """The target path and a movie writer for its suffix."""
    from matplotlib import animation

    if not isinstance(value, str | os.PathLike) or not os.fspath(value):
        raise InputError(f"path must be a file path ending in .gif or .mp4, got {value!r}")
    path = Path(value)
    suffix = path.suffix.lower()
    writer: animation.AbstractMovieWriter
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise InputError(
                f"path {os.fspath(path)!r}: writing .mp4 needs ffmpeg, which matplotlib cannot "
                "find; install ffmpeg, or write a .gif instead"
            )
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise InputError(
            f"path must end in .gif or .mp4, got {os.fspath(path)!r} (suffix {suffix or 'none'!r})"
        )
    if not path.parent.is_dir():
        raise InputError(f"path {os.fspath(path)!r}: the directory {os.fspath(path.parent)!r} "
                         "does not exist")  # fmt: skip
    return path, writer


def animate(
    result: SimulationResult,
    path: str | os.PathLike,
    *,
    fps: int = 20,
    frames: int | None = None,
    x_star: Any = None,
    graph: Graph | None = None,
    dpi: int = 100,
    progress: bool = False,
    links: bool = True,
) -> Path:
    """Write an animation of the players moving in the plane, with their links.

    Every player must have a 2-D action (as for :func:`plot_plane`). Each
    frame shows the players' current positions, the links of ``graph``
    (default ``result.graph`` when it is a :class:`Graph`) between them, a
    trail of each path that fades with age, the start points, ``x_star`` if
    given, and the time. ``frames`` (default ``min(len(result.t), 120)``) are
    sampled evenly from the saved times; ``fps`` frames play per second.

    ``path`` ending in ``.gif`` is written with Pillow; ``.mp4`` needs ffmpeg.
    The file is written beside ``path`` under a temporary name and moved into
    place when complete, so an error never leaves a half-written file.
    ``progress=True`` shows a progress bar; ``links=False`` draws no links
    (e.g. for a centralised law, which uses no graph). Returns the path written.
    """
    pos, star, edges = _plane_data(result, x_star, graph, "animate")
    fps = check_int("fps", fps, minimum=1)
    dpi = check_int("dpi", dpi, minimum=1)
    for name, flag in (("progress", progress), ("links", links)):
        if not isinstance(flag, bool | np.bool_):
            raise InputError(f"{name} must be True or False, got {flag!r}")
    if not links:
        edges = []
    idx = _frame_indices(len(result.t), frames)
    target, writer = _movie_writer(path, fps)

    from matplotlib import animation
    from matplotlib.collections import LineCollection
    from matplotlib.colors import to_rgba

    T, N, _ = pos.shape
    colors = _player_colors(N)
    fig, ax = new_axes(None, figsize=(6.4, 4.8))
    static = [ax.plot(*pos[0, i], "o", mfc="white", mec=c, mew=1.5, ms=7, zorder=3)[0]
              for i, c in enumerate(colors)]  # fmt: skip
    _fixed_limits(ax, pos, star)
    _plane_axes(ax, adjustable="box")
    title = result.law.title
    if title:
        ax.set_title(title)
    _plane_legend(ax, colors, star=star is not None, links=len(edges) > 0, end="now")

    # what moves: trails, links, players; x* is redrawn too, so that it stays on top
    link_lines = _link_lines(_segments(pos[0], edges))
    trails = LineCollection([], linewidths=1.8, zorder=2, capstyle="butt")
    moving = [ax.add_collection(link_lines), ax.add_collection(trails)]
    heads = [ax.plot(*pos[0, i], "o", color=c, mec="k", mew=0.6, ms=8, zorder=4)[0]
             for i, c in enumerate(colors)]  # fmt: skip
    moving += heads
    if star is not None:
        moving += [ax.plot(*star[i], "*", color=c, mec="k", mew=0.6, ms=13, zorder=5)[0]
                   for i, c in enumerate(colors)]  # fmt: skip
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize="small")
    moving.append(clock)
    trail_len = max(2, T // 4)  # saved samples a trail spans before it has faded out
    rgba = np.array([to_rgba(c) for c in colors])
    t = np.asarray(result.t, dtype=float)
    decimals = _clock_decimals(t[idx])

    _freeze_background(fig, ax, static, moving, dpi)

    def draw(k: int):
        s = idx[k]
        first = max(0, s - trail_len)
        seg = np.stack([pos[first:s], pos[first + 1 : s + 1]], axis=2)  # (L, N, 2, 2)
        age = (s - np.arange(first + 1, s + 1)) / trail_len  # 0 newest .. 1 oldest
        col = np.broadcast_to(rgba, (len(age), N, 4)).copy()
        col[..., 3] = np.clip(0.9 * (1.0 - age), 0.0, 1.0)[:, None]
        # (matplotlib's stubs want sequences; arrays are what it takes and documents)
        trails.set_segments(seg.reshape(-1, 2, 2))  # type: ignore[arg-type]
        trails.set_color(col.reshape(-1, 4))  # type: ignore[arg-type]
        link_lines.set_segments(_segments(pos[s], edges))
        for i, head in enumerate(heads):
            head.set_data([pos[s, i, 0]], [pos[s, i, 1]])
        clock.set_text(f"t = {t[s]:.{decimals}f}")
        return moving

    anim = animation.FuncAnimation(
        fig, draw, frames=len(idx), repeat=False, cache_frame_data=False
    )
    _save_movie(anim, target, writer, dpi, len(idx), progress)
    return target


def _clock_decimals(times: np.ndarray) -> int:
    """Enough decimals that consecutive frames show different times (1 to 9)."""
    gaps = np.diff(times)
    step = float(np.min(gaps[gaps > 0])) if np.any(gaps > 0) else 1.0
    return int(np.clip(np.ceil(-np.log10(step) - 1e-9), 1, 9))


def _fixed_limits(ax, pos: np.ndarray, star: np.ndarray | None) -> None:
    """Fixed limits around everything that will be drawn, so the view does not jump."""
    pts = pos.reshape(-1, 2) if star is None else np.vstack([pos.reshape(-1, 2), star])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.08 * max(float(np.max(hi - lo)), 1e-9)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)


def _freeze_background(fig, ax, static: list, moving: list, dpi: int) -> None:
    """Lay the figure out and render what does not move once, at the movie's dpi.

    Every frame then draws that picture and the moving artists over it (text and
    constrained layout on every frame would cost ten times more).
    """
    fig.set_dpi(dpi)
    for a in moving:
        a.set_visible(False)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    background = np.asarray(canvas.buffer_rgba()).copy()
    FigureCanvasBase(fig)  # a canvas that does not draw on draw_idle, as new_axes gives
    fig.set_layout_engine(None)
    for a in static + [ax.patch, ax.get_legend()]:
        a.set_visible(False)
    ax.set_title("")  # (an empty title is not placed again on every frame)
    ax.set_axis_off()
    for a in moving:
        a.set_visible(True)
    fig.figimage(background, 0, 0, origin="upper", zorder=-1)


def _save_movie(anim, target: Path, writer, dpi: int, n_frames: int, progress: bool) -> None:
    """Write ``anim`` under a temporary name beside ``target``, then move it into place."""
    from tqdm import tqdm

    # the same suffix as the target (the writers go by it); the writer creates the file,
    # so it gets the usual permissions
    tmp = target.with_name(f".{target.stem}.partial-{uuid.uuid4().hex[:12]}{target.suffix}")
    bar = tqdm(total=n_frames, unit="frame", desc=target.name, disable=not progress)
    try:
        anim.save(tmp, writer=writer, dpi=dpi, progress_callback=lambda i, n: bar.update(1))
        os.replace(tmp, target)
    finally:
        bar.close()
        tmp.unlink(missing_ok=True)
