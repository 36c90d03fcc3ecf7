"""Robot arms drawn as links: the planar two-link arms of a run, still or moving.

:func:`plot_arms` draws each arm (shoulder, elbow, tip) at a few saved times, fainter the
earlier, with the tips' paths; :func:`animate_arms` writes a GIF (or MP4) of the arms moving.
Each player is one :class:`~nashseek.TwoLinkArm` (its forward kinematics, ``elbow`` and
``end_effector``, places the links; its ``base`` places the shoulder).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import check_int
from ..edge.result import SimulationResult
from ..errors import InputError
from ..models.robots import TwoLinkArm
from ._axes import new_axes, player_colors
from .plane import _frame_indices, _movie_writer, _save_movie

__all__ = ["plot_arms", "animate_arms", "arm_points"]


def arm_points(result: SimulationResult, arms: Any) -> np.ndarray:
    """The ``(T, N, 3, 2)`` shoulder, elbow and tip of each arm at each saved time."""
    if not isinstance(result, SimulationResult):
        raise InputError(f"result must be a SimulationResult, got {type(result).__name__}")
    arms = list(arms) if isinstance(arms, list | tuple) else None
    n_players = result.game.n_players
    if arms is None or len(arms) != n_players or not all(isinstance(a, TwoLinkArm) for a in arms):
        raise InputError(
            f"arms must be a list of {n_players} ns.TwoLinkArm, one per player (the run's "
            "plants), to place the links"
        )
    x = np.asarray(result.x, dtype=float)
    if x.shape[-1] != 2 * n_players:
        raise InputError(
            f"every player must have two joints (q1, q2) to be drawn as an arm; the game has "
            f"{x.shape[-1]} coordinates for {n_players} players"
        )
    out = np.empty((x.shape[0], n_players, 3, 2))
    for k, arm in enumerate(arms):
        q = x[:, 2 * k : 2 * k + 2]
        out[:, k, 0] = np.asarray(arm.base)
        out[:, k, 1] = np.asarray(arm.elbow(q))
        out[:, k, 2] = np.asarray(arm.end_effector(q))
    return out


def _limits(ax: Any, pts: np.ndarray) -> None:
    flat = pts.reshape(-1, 2)
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    pad = 0.08 * max(float(np.max(hi - lo)), 1e-9)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x (m)", ylabel="y (m)")


def plot_arms(
    result: SimulationResult,
    arms: Any,
    *,
    snapshots: int = 4,
    ax: Any = None,
    title: str | None = None,
) -> tuple[Any, Any]:
    """The arms at ``snapshots`` evenly spaced saved times (the last drawn solid, the earlier
    fainter), each tip's path, and the shoulders. Returns ``(fig, ax)``."""
    snapshots = check_int("snapshots", snapshots, minimum=1)
    pts = arm_points(result, arms)
    fig, ax = new_axes(ax, figsize=(6.4, 4.8))
    colors = player_colors(pts.shape[1])
    idx = np.round(np.linspace(0, len(pts) - 1, snapshots)).astype(int)
    for j, s in enumerate(idx):
        alpha = min(1.0, 0.2 + 0.8 * (j + 1) / len(idx))
        for k, c in enumerate(colors):
            ax.plot(pts[s, k, :, 0], pts[s, k, :, 1], "-o", color=c, alpha=alpha, lw=2.5,
                    ms=4, label=f"player {k}" if j == len(idx) - 1 else None)  # fmt: skip
    for k, c in enumerate(colors):
        ax.plot(pts[:, k, 2, 0], pts[:, k, 2, 1], ":", color=c, lw=1.0)
        ax.plot(*pts[0, k, 0], "ks", ms=6)
    times = ", ".join(f"{float(result.t[s]):g}" for s in idx)
    ax.set_title(title or f"The arms at t = {times} (fainter: earlier)")
    _limits(ax, pts)
    ax.legend(fontsize="small", loc="best")
    return fig, ax


def animate_arms(
    result: SimulationResult,
    arms: Any,
    path: str | os.PathLike,
    *,
    fps: int = 20,
    frames: int | None = None,
    dpi: int = 100,
    progress: bool = False,
) -> Path:
    """Write an animation of the arms moving, drawn as links, with each tip's trail.

    ``frames`` (default ``min(len(result.t), 120)``) are sampled evenly from the saved times;
    ``path`` ending in ``.gif`` is written with Pillow, ``.mp4`` needs ffmpeg; the file
    appears only when complete. Returns the path written.
    """
    pts = arm_points(result, arms)
    fps = check_int("fps", fps, minimum=1)
    dpi = check_int("dpi", dpi, minimum=1)
    if not isinstance(progress, bool | np.bool_):
        raise InputError(f"progress must be True or False, got {progress!r}")
    idx = _frame_indices(len(result.t), frames)
    target, writer = _movie_writer(path, fps)

    from matplotlib import animation

    fig, ax = new_axes(None, figsize=(6.4, 4.8))
    colors = player_colors(pts.shape[1])
    _limits(ax, pts)
    links = [ax.plot([], [], "-o", color=c, lw=2.5, ms=5)[0] for c in colors]
    trails = [ax.plot([], [], ":", color=c, lw=1.0)[0] for c in colors]
    for k in range(pts.shape[1]):
        ax.plot(*pts[0, k, 0], "ks", ms=6)
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize="small")
    t = np.asarray(result.t, dtype=float)

    def draw(j: int):
        s = idx[j]
        for k, (link, trail) in enumerate(zip(links, trails, strict=True)):
            link.set_data(pts[s, k, :, 0], pts[s, k, :, 1])
            trail.set_data(pts[: s + 1, k, 2, 0], pts[: s + 1, k, 2, 1])
        clock.set_text(f"t = {t[s]:.2f}")
        return [*links, *trails, clock]

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), repeat=False,
                                   cache_frame_data=False)  # fmt: skip
    _save_movie(anim, target, writer, dpi, len(idx), progress)
    return target
