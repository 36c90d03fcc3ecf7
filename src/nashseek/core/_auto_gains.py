"""Gains chosen when the loop is built, and the check of gains given as numbers.

A part may leave gains to be chosen (:meth:`~nashseek.laws.AbstractPart.auto_gains`: the
multipliers of :func:`~nashseek.with_constraints`, whose ``dual_gain`` and
``consensus_gain`` default to ``"auto"``). Their best value depends on the game, the graph
and the rest point, which only the loop knows, so :func:`~nashseek.closed_loop` chooses
them (:func:`choose_auto_gains`): the values in each gain's range that minimise the
spectral abscissa ``α`` of the loop's Jacobian at its rest point, the fastest local rate.
The search is a grid in log space (13 values for one gain, 7 × 5 for two), then a bounded
local polish from the best point (scipy's ``minimize_scalar`` or Nelder-Mead in log
space). Values within ``TIE`` of the best count as equal, and of those the one nearest to
1 is kept, so that a flat landscape (``α`` set by the inner law's own modes) does not pick
an extreme gain. One Jacobian program serves every trial (the gains are leaves).

Gains given as numbers are kept. :func:`slow_or_unstable` says, for :func:`~nashseek.simulate`
to warn, when they make the loop unstable at its rest point, or more than
:data:`SLOWER` times slower than the loop of the part's baseline (for the multipliers: the
same law without constraints, at its Nash equilibrium).
"""

from __future__ import annotations

import collections
import warnings
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jax.flatten_util import ravel_pytree

from ..errors import InputError, NashseekError, NashseekWarning
from ..models.network import PerfectNetwork
from .jacobian import abscissa_at

__all__ = ["DENSE_LIMIT", "SLOWER", "TIE", "choose_auto_gains", "slow_or_unstable"]

#: The largest state (entries) for which gains are chosen: a dense Jacobian per trial.
DENSE_LIMIT = 1500
#: Abscissae within this (relative, plus 1e-9) of the best count as equal.
TIE = 1e-3
#: A loop slower than this many times its baseline's rate is reported.
SLOWER = 5.0


def _continuous(loop: Any) -> Any:
    """The loop in continuous time: a communication part's held copies and buffers are no
    dynamics of the gains (they rest where the messages leave them), so it is left out."""
    if not loop.network.communicates:
        return loop
    return eqx.tree_at(lambda lp: lp.network, loop, PerfectNetwork())


def _abscissa(loop: Any, x_rest: np.ndarray) -> float:
    loop = _continuous(loop)
    try:
        return abscissa_at(loop, loop.equilibrium_state(x_rest))
    except (FloatingPointError, np.linalg.LinAlgError):  # pragma: no cover (defensive)
        return float(np.inf)


#: The gains chosen for the loops built last (a loop built again, by ``simulate`` and then
#: by the analysis, is not searched again): by the loop's structure and numbers.
_CHOSEN: collections.OrderedDict[Any, dict[str, float]] = collections.OrderedDict()
_REMEMBERED = 64


def _memo_key(loop: Any) -> Any:
    """The loop's structure and the bytes of its numbers, or None where they do not hash."""
    leaves, structure = jax.tree_util.tree_flatten(loop)
    try:
        hash(structure)
    except TypeError:  # pragma: no cover (a static field that does not hash)
        return None
    numbers = tuple((np.shape(x), str(np.asarray(x).dtype), np.asarray(x).tobytes())
                    for x in leaves)  # fmt: skip
    return structure, numbers


def choose_auto_gains(loop: Any) -> Any:
    """``loop`` with the gains its parts leave to ``"auto"`` chosen (see the module)."""
    part = loop.law.gradient_info
    wanted = part.auto_gains()
    if not wanted:
        return loop
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(loop)):
        raise InputError(
            f"{', '.join(wanted)} = 'auto' is chosen when the loop is built from concrete "
            "numbers, not under jit or vmap: give each a number to build the loop there"
        )
    key = _memo_key(loop)
    if key is not None and key in _CHOSEN:
        _CHOSEN.move_to_end(key)
        return _with(loop, _CHOSEN[key])
    chosen = _choose(loop, wanted)
    if key is not None:
        _CHOSEN[key] = {name: float(chosen.law.gains()[name]) for name in wanted}
        while len(_CHOSEN) > _REMEMBERED:
            _CHOSEN.popitem(last=False)
    return chosen


def _choose(loop: Any, wanted: dict[str, tuple[float, float]]) -> Any:
    names = list(wanted)
    size = int(ravel_pytree(loop.initial_state(np.zeros(loop.game.n)))[0].size)
    start = {name: float(loop.law.gains()[name]) for name in names}
    if size > DENSE_LIMIT:
        warnings.warn(
            f"{', '.join(names)} = 'auto' chooses gains from dense Jacobians of at most "
            f"{DENSE_LIMIT} states and this loop has {size}: it runs with "
            f"{', '.join(f'{k} = {v:g}' for k, v in start.items())}; give numbers to choose",
            NashseekWarning,
            stacklevel=4,
        )
        return _with(loop, start)
    try:
        x_rest = loop.rest_actions()
    except NashseekError as err:  # (a game not monotone where the GNE's search starts)
        warnings.warn(
            f"{', '.join(names)} = 'auto' chooses gains at the loop's rest point, which was "
            f"not found ({err}): it runs with "
            f"{', '.join(f'{k} = {v:g}' for k, v in start.items())}; give numbers to choose",
            NashseekWarning,
            stacklevel=4,
        )
        return _with(loop, start)

    def alpha(logs: np.ndarray) -> float:
        values = {name: float(10.0**v) for name, v in zip(names, logs, strict=True)}
        return _abscissa(_with(loop, values), x_rest)

    bounds = np.log10(np.array([wanted[name] for name in names], dtype=float))
    best = _search(alpha, bounds)
    chosen = _with(loop, {name: float(10.0**v) for name, v in zip(names, best, strict=True)})
    rate = _abscissa(chosen, x_rest)
    if not rate < 0:
        ranges = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in wanted.items())
        warnings.warn(
            f"no {ranges} makes the loop stable at its rest point (the best spectral "
            f"abscissa is {rate:.3g}){_baseline_note(chosen)}: change the law's own gains "
            "(ns.analysis.tune searches them with the dual gain)",
            NashseekWarning,
            stacklevel=4,
        )
    return chosen


def _baseline_note(loop: Any) -> str:
    baseline = loop.law.gradient_info.baseline()
    if baseline is None:
        return ""
    plain = eqx.tree_at(lambda lp: lp.law.gradient_info, _continuous(loop), baseline)
    rate = _abscissa(plain, plain.rest_actions())
    return f"; the law without constraints has {rate:.3g} at its Nash equilibrium"


def _with(loop: Any, values: dict[str, float]) -> Any:
    return eqx.tree_at(lambda lp: lp.law, loop, loop.law.with_gains(**values))


def _search(alpha: Any, bounds: np.ndarray) -> np.ndarray:
    """The log-gains in ``bounds`` (rows ``[lo, hi]``) that minimise ``alpha``."""
    import scipy.optimize  # (on first use)

    axes = [np.linspace(lo, hi, 13 if len(bounds) == 1 else (7, 5)[k])
            for k, (lo, hi) in enumerate(bounds)]  # fmt: skip
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    values = np.array([alpha(p) for p in grid])
    best = grid[_nearest_to_one(grid, values)]
    value = alpha(best)
    if not np.isfinite(value):
        return best
    if len(bounds) == 1:
        step = axes[0][1] - axes[0][0]
        lo, hi = max(bounds[0, 0], best[0] - step), min(bounds[0, 1], best[0] + step)
        res = scipy.optimize.minimize_scalar(
            lambda v: alpha(np.array([v])), bounds=(lo, hi), method="bounded",
            options={"xatol": 1e-2, "maxiter": 20},
        )  # fmt: skip
        polished, found = np.array([res.x]), float(res.fun)
    else:
        res = scipy.optimize.minimize(
            lambda p: alpha(np.clip(p, bounds[:, 0], bounds[:, 1])), best, method="Nelder-Mead",
            options={"xatol": 1e-2, "fatol": 1e-6, "maxfev": 40},
        )  # fmt: skip
        polished, found = np.clip(res.x, bounds[:, 0], bounds[:, 1]), float(res.fun)
    return polished if found < value - (TIE * abs(value) + 1e-9) else best


def _nearest_to_one(grid: np.ndarray, values: np.ndarray) -> int:
    """The index of the best value, ties (within :data:`TIE`) going to gains nearest 1."""
    finite = np.isfinite(values)
    if not finite.any():
        return int(np.argmin(np.abs(grid).sum(axis=1)))
    low = np.min(values[finite])
    ties = np.flatnonzero(finite & (values <= low + TIE * abs(low) + 1e-9))
    return int(ties[np.argmin(np.abs(grid[ties]).sum(axis=1))])


def slow_or_unstable(loop: Any) -> str | None:
    """Why the part's gains given as numbers deserve a warning, or None: the loop is
    unstable at its rest point, or more than :data:`SLOWER` times slower than its part's
    baseline (:meth:`~nashseek.laws.AbstractGradientInformation.baseline`). For a loop
    whose gains ``"auto"`` chose, :func:`choose_auto_gains` has said what there is to say:
    call this with the loop of gains given as numbers only."""
    part = loop.law.gradient_info
    baseline = part.baseline()
    if baseline is None or part.auto_gains():
        return None
    key = _memo_key(loop)
    if key is not None and key in _REASONS:
        return _REASONS[key]
    reason = _slow_or_unstable(loop, baseline)
    if key is not None:
        _REASONS[key] = reason
        while len(_REASONS) > _REMEMBERED:
            _REASONS.popitem(last=False)
    return reason


#: What :func:`slow_or_unstable` found for the loops it saw last (a loop run again is not
#: analysed again).
_REASONS: collections.OrderedDict[Any, str | None] = collections.OrderedDict()


def _slow_or_unstable(loop: Any, baseline: Any) -> str | None:
    try:
        rate = _abscissa(loop, loop.rest_actions())
        plain = eqx.tree_at(lambda lp: lp.law.gradient_info, _continuous(loop), baseline)
        reference = _abscissa(plain, plain.rest_actions())
    except NashseekError:
        return None  # (the run reports what fails on its own)
    gains = ", ".join(f"{k} = {v:g}" for k, v in loop.law.gains().items())
    if rate >= 0:
        return (
            f"the gains ({gains}) make the loop unstable at its rest point (spectral abscissa "
            f"{rate:.3g}): leave the constrained law's dual_gain and consensus_gain to "
            "'auto', or check them with ns.analysis.spectral_abscissa"
        )
    if reference < 0 and rate > reference / SLOWER:
        return (
            f"the gains ({gains}) converge {reference / rate:.0f} times slower than the law "
            f"without constraints (spectral abscissa {rate:.3g} against {reference:.3g}): "
            "leave dual_gain and consensus_gain to 'auto', or tune them with ns.analysis.tune"
        )
    return None
