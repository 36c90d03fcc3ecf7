"""The Nash equilibrium as a root of the pseudo-gradient, certified.

Under Assumption 2 of the paper (strong monotonicity of ``P``), the Nash
equilibrium is the unique solution of ``P(x) = 0``. A root of ``P`` is only a
candidate, though: every player's own cost must also be *minimal* in its own
action there. :func:`nash_equilibrium` therefore checks, at the point it
returns,

- that ``P``, ``H`` and the costs are finite;
- that the point is a root and not only a place where ``P`` is small because
  it is flat: the Newton step ``H⁻¹ P`` must be small too;
- the second-order condition: each player's own Hessian block ``H_ii`` is
  positive definite (semidefinite passes with a warning). The blocks are those of
  the game's :meth:`~nashseek.AbstractGame.decision_makers`: for a
  :class:`~nashseek.ClusterGame`, the Hessian of each cluster's total cost with
  respect to all its members' actions.
"""

from __future__ import annotations

import warnings
from typing import Any

import equinox as eqx
import numpy as np
from jaxtyping import Float

from .._validation import check_int, check_real
from ..errors import EquilibriumNotFoundError, InputError, NashseekWarning
from .abstract import AbstractGame
from .values import require_gradients

__all__ = ["nash_equilibrium", "check_equilibrium"]

# compiled once per game structure: the game's numbers are traced arguments
_pseudo_gradient = eqx.filter_jit(lambda game, x: game.pseudo_gradient(x))
_jacobian = eqx.filter_jit(lambda game, x: game.jacobian(x))
_costs = eqx.filter_jit(lambda game, x: [f(x) for f in game.costs])


def nash_equilibrium(
    game: AbstractGame,
    x0: Any = None,
    *,
    tol: float = 1e-10,
    max_iter: int = 200,
    xtol: float = 1e-8,
) -> Float[np.ndarray, " n"]:
    """Solve ``P(x) = 0`` for the Nash equilibrium ``x*`` and certify it.

    A game that knows its equilibrium in closed form (a
    :class:`~nashseek.QuadraticGame`: a linear solve; :class:`~nashseek.games.Cournot`)
    gives it directly. Otherwise this runs a damped Newton iteration with exact Jacobians ``H(x)``
    and a backtracking line search on ``½‖P(x)‖²``; if that stalls it falls
    back to MINPACK's hybrid method (``scipy.optimize.root``, ``"hybr"``) and
    then Levenberg-Marquardt (``"lm"``). The point returned is then checked
    (:func:`check_equilibrium`).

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
    xtol
        Required Newton step ``‖H⁻¹ P‖∞ <= xtol (1 + ‖x‖∞)``: a point where
        ``P`` is small only because it is flat is not a root.

    Raises
    ------
    EquilibriumNotFoundError
        If no method reaches a root, or the root is not a Nash equilibrium
        (a player's cost has a maximum or a saddle in its own action there,
        or a cost is not finite there).
    """
    if not isinstance(game, AbstractGame):
        raise InputError(f"game must be a nashseek game, got {type(game).__name__}")
    require_gradients(game, "nash_equilibrium")
    x = np.zeros(game.n) if x0 is None else game.check_action("x0", x0)
    tol = check_real("tol", tol, positive=True)
    xtol = check_real("xtol", xtol, positive=True)
    max_iter = check_int("max_iter", max_iter, minimum=1)
    x_star = game.closed_form_equilibrium()
    if x_star is None:
        x_star = _find_root(game, x, tol, max_iter, xtol)
    check_equilibrium(game, x_star)
    return x_star


def _newton_step(game: AbstractGame, x: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    H = np.asarray(_jacobian(game, x))
    if not np.all(np.isfinite(H)):
        return None
    try:
        step = np.linalg.solve(H, -r)
    except np.linalg.LinAlgError:
        return None
    return step if np.all(np.isfinite(step)) else None


def _is_root(game, x, r, tol, xtol) -> tuple[bool, float]:
    """``‖P‖∞ <= tol`` and a small Newton step; also returns the step's size."""
    if not (np.all(np.isfinite(r)) and np.max(np.abs(r)) <= tol):
        return False, np.inf
    if not np.any(r):  # an exact root, even where H is singular (P = x³ at 0)
        return True, 0.0
    step = _newton_step(game, x, r)
    size = np.inf if step is None else float(np.max(np.abs(step)))
    return size <= xtol * (1.0 + float(np.max(np.abs(x)))), size


def _find_root(game, x, tol, max_iter, xtol) -> np.ndarray:
    def p(z):
        return np.asarray(_pseudo_gradient(game, z))

    def h(z):
        return np.asarray(_jacobian(game, z))

    best, best_res, flat_at = x, np.inf, None
    for _ in range(max_iter):
        r = p(x)
        res = float(np.max(np.abs(r)))
        if not np.isfinite(res):
            break
        if res < best_res:
            best, best_res = x, res
        ok, size = _is_root(game, x, r, tol, xtol)
        if ok:
            return x
        if res <= tol:
            flat_at = (x, size)
        step = _newton_step(game, x, r)
        if step is None:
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
        import scipy.optimize  # (on first use: its import costs 0.35 s)

        sol = scipy.optimize.root(p, best, jac=h, method=method, tol=tol * 1e-2)
        if np.all(np.isfinite(sol.x)):
            r = p(sol.x)
            ok, size = _is_root(game, sol.x, r, tol, xtol)
            if ok:
                return np.asarray(sol.x)
            res = float(np.max(np.abs(r)))
            if res <= tol:
                flat_at = (sol.x, size)
        else:
            res = np.inf
        attempts.append(f"{method}: ‖P‖∞ = {res:.3g}")
    if flat_at is not None:
        where, size = flat_at
        raise EquilibriumNotFoundError(
            f"nash_equilibrium found no root of P: ‖P‖∞ <= tol = {tol:g} only where P is "
            f"flat (at x = {np.array2string(np.asarray(where), precision=4)} the Newton step "
            f"H⁻¹P still has size {size:.3g}), so P may have no root at all. The game may not "
            "satisfy Assumption 2 (strong monotonicity) of the paper."
        )
    raise EquilibriumNotFoundError(
        "nash_equilibrium did not converge to ‖P(x)‖∞ <= "
        f"{tol:g} ({'; '.join(attempts)}). The game may not satisfy Assumption 2 "
        "(strong monotonicity) of the paper; try another x0."
    )


def check_equilibrium(game: AbstractGame, x: Any, *, rtol: float = 1e-9) -> None:
    """Raise unless ``x`` can be a Nash equilibrium of ``game``.

    Checks that ``P(x)``, ``H(x)`` and (for games given by costs) each cost
    are finite, and the second-order condition: each decision-maker's Hessian
    block (symmetrised) is positive definite: ``H_ii`` for player ``i``, or the
    block of a cluster's coordinates (:meth:`~nashseek.AbstractGame.decision_makers`).
    An eigenvalue within
    ``rtol · max(1, ‖H‖)`` of zero makes it only semidefinite: that passes
    with a :class:`~nashseek.errors.NashseekWarning`.
    """
    x = np.asarray(x, dtype=np.float64)
    shown = np.array2string(x, precision=4)
    P = np.asarray(_pseudo_gradient(game, x))
    H = np.asarray(_jacobian(game, x))
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(H))):
        raise EquilibriumNotFoundError(
            f"the pseudo-gradient or its Jacobian is not finite at x = {shown}"
        )
    if game.has_cost_functions:
        values = np.asarray([float(v) for v in _costs(game, x)])
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise EquilibriumNotFoundError(
                f"the cost of player(s) {bad.tolist()} is not finite at x = {shown} "
                f"(values {values[bad].tolist()}): it cannot be a Nash equilibrium"
            )
    scale = rtol * max(1.0, float(np.linalg.norm(H, 2)))
    weak = []
    for who, coords in game.decision_makers():
        block = H[np.ix_(coords, coords)]
        eig = np.linalg.eigvalsh((block + block.T) / 2)
        if eig[0] > scale:
            continue
        if eig[0] >= -scale:
            weak.append(who)
            continue
        if eig[-1] < -scale:
            kind = "a maximum"
        elif eig[-1] <= scale:
            kind = "a maximum in some directions and is flat in the others"
        else:
            kind = "a saddle"
        raise EquilibriumNotFoundError(
            f"x = {shown} is a root of P but not a Nash equilibrium: {who}'s cost has "
            f"{kind} in its own action there (eigenvalues of its Hessian block "
            f"{np.array2string(eig, precision=4)}), so {who} would move away. The game "
            "is not strongly monotone there; try another x0 or check the costs' signs."
        )
    if weak:
        warnings.warn(
            f"at x = {shown} the second-order condition holds only weakly for "
            f"{', '.join(weak)}: their own Hessian block is singular (semidefinite), so the "
            "equilibrium may not be strict",
            NashseekWarning,
            stacklevel=3,
        )
