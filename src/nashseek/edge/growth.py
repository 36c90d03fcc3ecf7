"""Runs that drift away from their rest point are reported, never silent.

A run can end without any error and still be wrong: a delay or a sample period beyond what
the loop tolerates makes the players oscillate around the equilibrium with a growing
amplitude, and the solver follows that faithfully. :func:`check_growth` looks at the last
half of a recorded run. Where the loop has a rest point (the law's rest actions, for a game
with gradients), the largest distance to it grows from each quarter of that half to the
next by at least :data:`GROWTH`, and the run ends farther from it than it ever was in its
first half (a transient that moves out and comes back is not growth), it warns with a
:class:`~nashseek.errors.NashseekWarning` that names the analysis that checks the likely
cause, and returns what
``result.stats["growing"]`` records. Games given by values (no rest point known) and loops
that are periodic in time (extremum seeking, whose dither never rests) are exempt. A run
that starts at the rest point and is stopped while its first excursion still grows can be
reported too: run it longer to tell.

The check costs nothing on a run that settles: the distance to the rest point is only
computed where the motion over the last half does not slow down (its largest step between
saved times in the last quarter is at least nine tenths of that in the first quarter).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from ..core.closed_loop import ClosedLoop
from ..errors import NashseekWarning

__all__ = ["check_growth", "check_batch_growth", "growth_of", "GROWTH", "WINDOWS"]

#: The last half of a run is cut into this many windows of saved times.
WINDOWS = 4
#: A run is growing when its largest distance to the rest point grows by at least this
#: factor from each window to the next (a stationary noise seldom does so three times).
GROWTH = 1.1
#: Distances below this (relative to ``1 + |x*|``) are rounding, never growth.
FLOOR = 1e-10


def _windows(values: np.ndarray) -> list[np.ndarray]:
    """The last half of ``values`` (along the first axis), in :data:`WINDOWS` parts."""
    half = values[len(values) // 2 :]
    return np.array_split(half, WINDOWS)


def _settles(x: np.ndarray) -> bool:
    """Whether the motion over the last half slows down: its largest step between saved
    times in the last window is below nine tenths of that in the first (no rest point
    needed). A distance that grows by :data:`GROWTH` per window moves faster as it grows
    (a growing oscillation, an exponential drift) or as fast (a steady drift)."""
    steps = np.linalg.norm(np.diff(x[len(x) // 2 :], axis=0), axis=-1)
    parts = np.array_split(steps, WINDOWS)
    first, last = float(np.max(parts[0])), float(np.max(parts[-1]))
    return last < 0.9 * first or last == 0.0


def _rest_point(loop: ClosedLoop) -> np.ndarray | None:
    """The loop's rest actions, or None where it has none (or none is found)."""
    try:
        x_star = loop.rest_actions()
        loop.rest_state(x_star)  # (a loop periodic in time has none: InputError)
    except Exception:  # no rest point found (a user's part may raise anything): no check
        return None
    return np.asarray(x_star)


def _growth(t: np.ndarray, x: np.ndarray, x_star: np.ndarray) -> dict[str, Any] | None:
    """What ``stats["growing"]`` records of one run growing away from ``x_star``, or None."""
    distance = np.linalg.norm(x - x_star, axis=-1)
    peaks = [float(np.max(w)) for w in _windows(distance)]
    floor = FLOOR * (1.0 + float(np.linalg.norm(x_star)))
    grows = all(b >= GROWTH * a for a, b in zip(peaks[:-1], peaks[1:], strict=True))
    if peaks[-1] <= floor or not grows:
        return None
    if peaks[-1] <= float(np.max(distance[: len(distance) // 2])):
        return None  # (farther than ever before: a transient that moves out and back is not)
    return {"since": float(_windows(t)[0][0]), "peaks": peaks}


def growth_of(loop: ClosedLoop, t: np.ndarray, xs: np.ndarray | None) -> list[Any]:
    """Per run of ``xs`` (``(T, n)``, or ``(B, T, n)`` for a batch of one loop's structure,
    whose members share its rest point), what ``stats["growing"]`` records, or None."""
    if xs is None:
        return [None]
    runs = xs[None] if xs.ndim == 2 else xs
    out: list[Any] = [None] * len(runs)
    if runs.ndim != 3 or len(t) < 4 * WINDOWS or not loop.game.has_gradients:
        return out
    moving = [k for k, x in enumerate(runs) if np.all(np.isfinite(x)) and not _settles(x)]
    if not moving:
        return out
    x_star = _rest_point(loop)
    if x_star is None:
        return out
    for k in moving:
        out[k] = _growth(t, runs[k], x_star)
    return out


def check_growth(
    loop: ClosedLoop, t: np.ndarray, x: np.ndarray | None, cause: str
) -> dict[str, Any] | None:
    """Warn, and return what ``stats["growing"]`` records, if the distance of the recorded
    ``x`` (at the times ``t``) to the loop's rest point grows over the last half of the
    run; None otherwise. ``cause`` names the analysis that checks the likely cause (e.g.
    ``"ns.analysis.max_delay"``)."""
    (found,) = growth_of(loop, t, x)
    if found is None:
        return None
    peaks, since = found["peaks"], found["since"]
    warnings.warn(
        f"the distance to the rest point x* grew over the last half of the run, from "
        f"{peaks[0]:.3g} (largest after t = {since:.4g}) to {peaks[-1]:.3g} (largest before "
        f"t = {float(t[-1]):.4g}): the loop looks unstable with these options, though the "
        f"solver followed it; check them with {cause}",
        NashseekWarning,
        stacklevel=5,  # (the caller of simulate)
    )
    return {**found, "check": cause}


def check_batch_growth(
    loop: ClosedLoop, t: np.ndarray, xs: np.ndarray | None, cause: str
) -> dict[int, Any]:
    """:func:`check_growth` for the members of a batch: one warning that names the members
    whose distance grows, and what ``stats["growing"]`` records of each, by member."""
    found = {k: {**g, "check": cause} for k, g in enumerate(growth_of(loop, t, xs)) if g}
    if found:
        shown = sorted(found)[:10]
        warnings.warn(
            f"{len(found)} batch member(s) grew away from the rest point x* over the last "
            f"half of the run (e.g. members {shown}): the loop looks unstable with their "
            f"gains or options, though the solver followed it; check them with {cause}",
            NashseekWarning,
            stacklevel=6,  # (the caller of simulate_batch)
        )
    return found
