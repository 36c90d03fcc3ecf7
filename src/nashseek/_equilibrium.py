"""The Nash equilibrium as the root of the pseudo-gradient.

Under Assumption 2 of the paper (strong monotonicity of ``P``), the Nash
equilibrium is the unique solution of ``P(x) = 0``.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import numpy as np
import scipy.optimize

from ._game import AbstractGame, QuadraticGame
from .errors import EquilibriumNotFoundError, InputError

__all__ = ["nash_equilibrium"]

# compiled once per game structure: the game's numbers are traced arguments
_pseudo_gradient = eqx.filter_jit(lambda game, x: game.pseudo_gradient(x))
_jacobian = eqx.filter_jit(lambda game, x: game.jacobian(x))


def nash_equilibrium(
    game: AbstractGame,
    x0: Any = None,
    *,
    tol: float = 1e-10,
    max_iter: int = 200,
) -> np.ndarray:
    """Solve ``P(x) = 0`` for the Nash equilibrium ``x*``.

    For a :class:`~nashseek.QuadraticGame` this is a direct linear solve.
    Otherwise it runs a damped Newton iteration with exact Jacobians ``H(x)``
    and a backtracking line search on ``½‖P(x)‖²``; if that stalls it falls
    back to MINPACK's hybrid method (``scipy.optimize.root``, ``"hybr"``) and
    then Levenberg-Marquardt (``"lm"``).

    Parameters
    ----------
    game
        The game.
    x0
        Starting point, shape ``(n,)``; zeros by default.
    tol
        Required ``‖P(x*)‖∞``.
    max_iter
        Newton iterations before falling back.

    Raises
    ------
    EquilibriumNotFoundError
        If no method reaches ``‖P(x)‖∞ <= tol``.
    """
    if not isinstance(game, AbstractGame):
        raise InputError(f"game must be a nashseek game, got {type(game).__name__}")
    if x0 is not None:
        game.check_action("x0", x0)
    if isinstance(game, QuadraticGame):
        return game.nash_equilibrium()
    x = np.zeros(game.n) if x0 is None else game.check_action("x0", x0)

    def p(z):
        return np.asarray(_pseudo_gradient(game, z))

    def h(z):
        return np.asarray(_jacobian(game, z))

    best = x
    best_res = np.inf
    for _ in range(max_iter):
        r = p(x)
        res = float(np.max(np.abs(r)))
        if not np.isfinite(res):
            break
        if res < best_res:
            best, best_res = x, res
        if res <= tol:
            return x
        try:
            step = np.linalg.solve(h(x), -r)
        except np.linalg.LinAlgError:
            break
        merit = 0.5 * float(r @ r)
        alpha = 1.0
        while alpha > 1e-10:
            trial = x + alpha * step
            rt = p(trial)
            if np.all(np.isfinite(rt)) and 0.5 * float(rt @ rt) <= (1 - 1e-4 * alpha) * merit:
                break
            alpha *= 0.5
        else:
            break
        x = trial

    attempts = [f"damped Newton: best ‖P‖∞ = {best_res:.3g}"]
    for method in ("hybr", "lm"):
        sol = scipy.optimize.root(p, best, jac=h, method=method, tol=tol * 1e-2)
        res = float(np.max(np.abs(p(sol.x)))) if np.all(np.isfinite(sol.x)) else np.inf
        if res <= tol:
            return np.asarray(sol.x)
        attempts.append(f"{method}: ‖P‖∞ = {res:.3g}")
    raise EquilibriumNotFoundError(
        "nash_equilibrium did not converge to ‖P(x)‖∞ <= "
        f"{tol:g} ({'; '.join(attempts)}). The game may not satisfy Assumption 2 "
        "(strong monotonicity) of the paper; try another x0."
    )
