"""Shared affine constraints ``A x ≤ b`` and the variational generalized Nash equilibrium.

A game with *shared* constraints restricts the whole action profile: the players may
only choose ``x`` (the stacked action vector, shape ``(n,)``) with ``A x ≤ b``. Player
``i`` then minimises ``f_i(x_i, x_{-i})`` over ``{x_i : A_i x_i ≤ b - Σ_{j≠i} A_j x_j}``
(``A_i`` the columns of ``A`` that player ``i`` controls, :meth:`LinearConstraints.player_block`),
a *generalized* Nash equilibrium problem. Among its solutions the *variational* one has one
multiplier vector ``λ ∈ R^m`` shared by every player (each constraint has one price):

.. math::

    P(x) + A^T λ = 0, \\quad λ ≥ 0, \\quad A x ≤ b, \\quad λ^T (b - A x) = 0,

where ``P`` is the pseudo-gradient. When ``P`` is strongly monotone it is unique
(Facchinei and Kanzow, *Generalized Nash equilibrium problems*, 4OR 2007).
:func:`generalized_nash_equilibrium` solves these KKT conditions and certifies them.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._validation import as_real_array, check_int, check_real, is_traced
from ..errors import EquilibriumNotFoundError, InfeasibleConstraintsError, InputError
from .equilibrium import nash_equilibrium
from .game import AbstractGame
from .values import require_gradients

__all__ = [
    "LinearConstraints",
    "GNE",
    "ConstrainedProblem",
    "generalized_nash_equilibrium",
    "rest_multipliers",
    "slack_rows",
]

# compiled once per game structure: the game's numbers are traced arguments
_pseudo_gradient = eqx.filter_jit(lambda game, x: game.pseudo_gradient(x))
_jacobian = eqx.filter_jit(lambda game, x: game.jacobian(x))

#: ``φ(a, b) = √(a² + b²) - a - b`` is zero exactly when ``a ≥ 0, b ≥ 0, a b = 0``
_KINK = 1.0 / np.sqrt(2.0) - 1.0  # the element of its generalized gradient used at (0, 0)


class LinearConstraints(eqx.Module):
    """Shared affine constraints ``A x ≤ b`` on the stacked action vector ``x``.

    Parameters
    ----------
    A
        ``(m, n)`` matrix of finite reals, one row per constraint and one column per
        coordinate of the action vector (``n = game.n``).
    b
        ``(m,)`` right-hand side.

    Notes
    -----
    ``A`` and ``b`` are float64 JAX arrays (leaves), so constraints of the same shape can be
    batched.

    Examples
    --------
    >>> import nashseek as ns
    >>> con = ns.LinearConstraints([[1.0, 1.0]], [1.0])  # x_1 + x_2 ≤ 1
    >>> con
    LinearConstraints(m=1, n=2)
    >>> float(con.violation([1.0, 0.5]))
    0.5
    """

    A: Float[Array, "m n"]
    b: Float[Array, " m"]

    def __init__(self, A: Any, b: Any):
        if is_traced(A) or is_traced(b):  # inside jit/vmap: structure only
            self.A, self.b = jnp.asarray(A), jnp.asarray(b)
            return
        what = "a 2-D array of real numbers, one row per constraint"
        A = as_real_array("constraints: A", A, what=what)
        if A.ndim != 2:
            raise InputError(
                "constraints: A must be a 2-D array (one row per constraint, one column per "
                f"action coordinate), got shape {A.shape}"
            )
        if A.shape[0] == 0 or A.shape[1] == 0:
            raise InputError(
                f"constraints: A must have at least one row and one column, got shape {A.shape}"
            )
        b = as_real_array("constraints: b", b, what="a 1-D array of real numbers")
        if b.shape != (A.shape[0],):
            raise InputError(
                f"constraints: b must have one entry per row of A ({A.shape[0]}), "
                f"got shape {b.shape}"
            )
        zero = np.flatnonzero(~np.any(A != 0, axis=1))
        if zero.size:
            raise InputError(
                f"constraints: row(s) {zero.tolist()} of A are zero: such a row constrains "
                "nothing (b >= 0) or leaves nothing feasible (b < 0); remove it"
            )
        self.A, self.b = jnp.asarray(A), jnp.asarray(b)

    @property
    def n_constraints(self) -> int:
        """``m``, the number of rows of ``A``."""
        return int(self.A.shape[0])

    @property
    def n(self) -> int:
        """The length of the action vector, ``A``'s column count."""
        return int(self.A.shape[1])

    def residual(self, x: Float[ArrayLike, " n"]) -> Float[Array, " m"]:
        """``A x - b`` (pure JAX, traceable): positive entries are violated constraints."""
        return self.A @ jnp.asarray(x) - self.b

    def violation(self, x: Any) -> float:
        """``max(0, max_k (A x - b)_k)``: how far ``x`` is outside the constraints."""
        x = np.asarray(as_real_array("x", x, what="an action vector"), dtype=np.float64)
        if x.shape != (self.n,):
            raise InputError(f"x must have shape ({self.n},) like A's columns, got {x.shape}")
        return float(max(0.0, np.max(np.asarray(self.A) @ x - np.asarray(self.b))))

    def check_feasible(self) -> None:
        """Raise :class:`~nashseek.errors.InfeasibleConstraintsError` unless some ``x`` has
        ``A x <= b`` (a linear program)."""
        _check_feasible(np.asarray(self.A, dtype=np.float64), np.asarray(self.b, dtype=np.float64))

    def check_game(self, game: AbstractGame) -> None:
        """Raise :class:`~nashseek.errors.InputError` unless ``A`` has one column per
        coordinate of ``game``'s action vector."""
        if not isinstance(game, AbstractGame):
            raise InputError(f"game must be a nashseek game, got {type(game).__name__}")
        if self.n != game.n:
            raise InputError(
                f"constraints: A has {self.n} columns but the game has {game.n} action "
                f"coordinates (dims {game.dims}); give A one column per coordinate"
            )

    def player_block(self, game: AbstractGame, i: int) -> Float[np.ndarray, "m d"]:
        """``A_i``: the columns of ``A`` on player ``i``'s own coordinates (``game.block(i)``),
        shape ``(m, dims[i])``, so that ``A x = Σ_i A_i x_i``."""
        self.check_game(game)
        i = check_int("i", i, minimum=0, maximum=game.n_players - 1)
        return np.asarray(self.A)[:, game.block(i)]

    def shares(self, n_players: int) -> Float[np.ndarray, "N m"]:
        """The equal split of the right-hand side: row ``i`` is ``b_i = b / N``.

        Player ``i``'s share of the constraints is ``A_i x_i ≤ b_i``; the shares add up to
        ``Σ_i b_i = b``, so profiles that keep every share keep ``A x ≤ b``.
        """
        n_players = check_int("n_players", n_players, minimum=1)
        return np.tile(np.asarray(self.b) / n_players, (n_players, 1))

    def __repr__(self) -> str:
        return f"LinearConstraints(m={self.n_constraints}, n={self.n})"

    __hash__ = object.__hash__


class ConstrainedProblem(NamedTuple):
    """A game and its shared constraints, as the constrained built-in examples return them:
    unpack it (``game, constraints = problem``) or pass it on as
    ``generalized_nash_equilibrium(*problem)``."""

    game: AbstractGame
    constraints: LinearConstraints


@dataclasses.dataclass(frozen=True, repr=False)
class GNE:
    """The variational generalized Nash equilibrium found by
    :func:`generalized_nash_equilibrium`.

    Attributes
    ----------
    x
        The equilibrium action profile, shape ``(n,)``.
    multipliers
        The shared multipliers ``λ``, shape ``(m,)``, ``λ ≥ 0``.
    active
        Which constraints are active (``λ_k > 0`` or ``(A x - b)_k`` about zero, each row in
        its own scale), shape ``(m,)``.
    kkt
        The KKT residuals at the solution: ``"stationarity"`` ``‖P + Aᵀλ‖∞``, ``"primal"``
        ``max(A x - b)₊``, ``"dual"`` ``max(-λ)₊`` and ``"complementarity"`` ``|λᵀ(b - A x)|``,
        of the rows scaled to a largest entry of 1 (so that they do not depend on how each
        row was written).
    iterations
        Iterations of the method that solved it.
    method
        ``"semismooth-newton"`` or ``"extragradient"`` (the fallback).
    """

    x: np.ndarray
    multipliers: np.ndarray
    active: np.ndarray
    kkt: dict[str, float]
    iterations: int
    method: str

    def __repr__(self) -> str:
        worst = max(self.kkt.values())
        return (
            f"GNE(n={self.x.size}, m={self.multipliers.size}, "
            f"active={np.flatnonzero(self.active).tolist()}, iterations={self.iterations}, "
            f"method={self.method!r}, kkt={worst:.1e})"
        )


def generalized_nash_equilibrium(
    game: AbstractGame,
    constraints: LinearConstraints,
    x0: Any = None,
    *,
    tol: float = 1e-10,
    max_iter: int = 100,
) -> GNE:
    """The variational generalized Nash equilibrium of ``game`` under ``A x ≤ b``.

    Solves the KKT conditions ``P(x) + Aᵀλ = 0``, ``λ ≥ 0``, ``A x ≤ b``,
    ``λᵀ(b - A x) = 0`` with one multiplier ``λ_k`` per shared constraint. The method is a
    semismooth Newton iteration on the Fischer-Burmeister reformulation
    ``Φ(x, λ) = [P(x) + Aᵀλ, φ(λ_k, b_k - (A x)_k)] = 0``, ``φ(a, c) = √(a² + c²) - a - c``,
    with exact Jacobians ``H(x)`` and a backtracking line search on ``½‖Φ‖²`` (a gradient
    step of the merit where the Newton step does not descend). It starts from the
    unconstrained Nash equilibrium with ``λ = 0``, or, where that violates constraints, from
    its least-squares correction onto the violated constraints. If Newton fails it falls back
    to a projected extragradient iteration on ``(x, λ)`` (at most ``500 max_iter`` steps).

    Before solving it checks that some ``x`` satisfies the constraints (a linear program) and
    that the game is strongly monotone (the symmetric part of ``H(x)`` positive definite) at
    the starting point; afterwards, at the solution (the check is exact for an affine game).
    The solution is certified: each KKT residual must be at most ``tol`` times its scale,
    ``1 + ‖b‖∞ + ‖A‖∞ ‖λ‖∞`` (complementarity: that scale times ``1 + ‖λ‖∞``).

    Parameters
    ----------
    game
        A game with gradients, strongly monotone.
    constraints
        The shared constraints; ``A`` has one column per coordinate of ``game``.
    x0
        Starting point, shape ``(n,)``; by default the unconstrained Nash equilibrium.
    tol
        The relative tolerance of the KKT residuals.
    max_iter
        Newton iterations before falling back.

    Returns
    -------
    GNE
        ``x``, the multipliers, the active constraints and the KKT residuals.

    Raises
    ------
    InfeasibleConstraintsError
        If no ``x`` satisfies ``A x ≤ b`` (an :class:`~nashseek.errors.InputError`).
    InputError
        For a game without gradients, a game that is not strongly monotone, or constraints
        whose column count is not ``game.n``.
    EquilibriumNotFoundError
        If neither method reaches the KKT conditions.

    Examples
    --------
    >>> import nashseek as ns
    >>> game, constraints = ns.games.cournot_capacity()
    >>> gne = ns.generalized_nash_equilibrium(game, constraints)
    >>> gne.active.tolist(), gne.method
    ([True, True], 'semismooth-newton')
    >>> max(gne.kkt.values()) < 1e-12  # measured: all four residuals 0.0 (in 1 iteration)
    True
    """
    if not isinstance(constraints, LinearConstraints):
        raise InputError(
            f"constraints must be an ns.LinearConstraints, got {type(constraints).__name__}"
        )
    constraints.check_game(game)
    require_gradients(game, "generalized_nash_equilibrium")
    tol = check_real("tol", tol, positive=True)
    max_iter = check_int("max_iter", max_iter, minimum=1)
    probe = np.zeros(game.n) if x0 is None else game.check_action("x0", x0)
    A, b = np.asarray(constraints.A), np.asarray(constraints.b)
    # each row scaled to unit length: the solve, its certificate and the active set then
    # do not depend on how a row was written (a row times 1e-200 is the same constraint)
    row = np.max(np.abs(A), axis=1)
    A, b = A / row[:, None], b / row
    _check_feasible(A, b)
    affine = bool(game.is_affine())
    if affine or x0 is not None:  # (H is one matrix for an affine game: checked anywhere)
        _check_monotone(game, probe, "x0" if x0 is not None else "x = 0")
    x, lam = _start(game, A, b, probe if x0 is not None else None)
    if not affine:  # where the solve starts, not at x = 0, which may be far from it
        _check_monotone(game, x, "the starting point")
    z, iterations, failure = _newton(game, A, b, x, lam, tol, max_iter)
    method = "semismooth-newton"
    if failure:
        z, iterations, eg_failure = _extragradient(game, A, b, x, lam, tol, 500 * max_iter)
        method = "extragradient"
        if eg_failure:
            raise EquilibriumNotFoundError(
                "generalized_nash_equilibrium did not reach the KKT conditions: semismooth "
                f"Newton {failure}; the projected extragradient fallback {eg_failure}"
            )
    x, lam = z[: game.n], np.maximum(z[game.n :], 0.0)  # rounding: λ = -1e-17 is 0
    if not affine:
        _check_monotone(game, x, "the solution")
    kkt, ok = _kkt(game, A, b, x, lam, tol)
    if not ok:  # the methods stop only once _kkt passes: a safeguard
        raise EquilibriumNotFoundError(f"the KKT conditions fail at the solution: {kkt}")
    slack_tol = max(1e-8, 100 * tol) * (1.0 + np.abs(b))  # (per row, in its own scale)
    active = (lam > slack_tol) | (np.abs(A @ x - b) <= slack_tol)
    return GNE(x, lam / row, active, kkt, iterations, method)  # (λ of the rows as given)


def _check_feasible(A: np.ndarray, b: np.ndarray) -> None:
    """Raise :class:`InfeasibleConstraintsError` unless some ``x`` has ``A x ≤ b``."""
    n = A.shape[1]
    import scipy.optimize  # (on first use: its import costs 0.35 s)

    lp = scipy.optimize.linprog(
        np.zeros(n), A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs"
    )
    if lp.status == 2:
        raise InfeasibleConstraintsError(
            f"constraints: no x satisfies A x ≤ b (the {A.shape[0]} constraints on {n} "
            "coordinates are infeasible, by a linear program): there is no generalized Nash "
            "equilibrium. Loosen b or remove contradicting rows of A"
        )


def _check_monotone(game: AbstractGame, x: np.ndarray, where: str) -> None:
    """Raise unless the symmetric part of ``H(x)`` is positive definite."""
    H = np.asarray(_jacobian(game, jnp.asarray(x, dtype=jnp.float64)))
    if not np.all(np.isfinite(H)):
        raise InputError(f"the game's Jacobian H is not finite at {where}")
    low = float(np.linalg.eigvalsh((H + H.T) / 2)[0])
    if low <= 1e-9 * max(1.0, float(np.linalg.norm(H, 2))):
        raise InputError(
            "generalized_nash_equilibrium needs a strongly monotone game, but the smallest "
            f"eigenvalue of (H + Hᵀ)/2 at {where} is {low:.4g} (not positive): the variational "
            "GNE is then not guaranteed to exist or be unique, and the method needs strong "
            "monotonicity (Assumption 2 of the paper)"
        )


def _start(
    game: AbstractGame, A: np.ndarray, b: np.ndarray, x0: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """``x0`` (or the unconstrained Nash equilibrium), corrected by least squares onto the
    constraints it violates, and multipliers by least squares of the stationarity."""
    if x0 is None:
        try:
            x0 = nash_equilibrium(game)
        except EquilibriumNotFoundError:
            x0 = np.zeros(game.n)
    x = np.asarray(x0, dtype=np.float64)
    lam = np.zeros(A.shape[0])
    violated = A @ x - b > 0
    if not np.any(violated):
        return x, lam
    Av = A[violated]
    x = x + np.linalg.lstsq(Av, b[violated] - Av @ x, rcond=None)[0]
    P = np.asarray(_pseudo_gradient(game, x))
    lam[violated] = np.maximum(np.linalg.lstsq(Av.T, -P, rcond=None)[0], 0.0)
    return x, lam


def _phi(game, A, b, z):
    """The Fischer-Burmeister residual ``Φ(x, λ)``."""
    n = game.n
    x, lam = z[:n], z[n:]
    s = b - A @ x
    P = np.asarray(_pseudo_gradient(game, x))
    return np.concatenate([P + A.T @ lam, np.hypot(lam, s) - lam - s])


def _phi_jacobian(game, A, b, z):
    """An element of the generalized Jacobian of ``Φ`` (exact ``H`` from JAX)."""
    n = game.n
    x, lam = z[:n], z[n:]
    s = b - A @ x
    r = np.hypot(lam, s)
    kink = r == 0
    r = np.where(kink, 1.0, r)
    da = np.where(kink, _KINK, lam / r - 1.0)
    ds = np.where(kink, _KINK, s / r - 1.0)
    H = np.asarray(_jacobian(game, x))
    return np.block([[H, A.T], [-(ds[:, None] * A), np.diag(da)]])


def _newton(game, A, b, x, lam, tol, max_iter):
    """Semismooth Newton with an Armijo line search on ``½‖Φ‖²``; returns ``(z, iterations,
    failure)`` with ``failure`` an empty string on success, else what failed. Once the KKT
    conditions hold, up to three more steps polish ``z`` while they keep reducing ``Φ``."""
    z = np.concatenate([x, lam])
    n = game.n
    F = _phi(game, A, b, z)
    for it in range(max_iter + 1):
        if not np.all(np.isfinite(F)):
            return z, it, f"met a non-finite residual at iteration {it}"
        if _kkt(game, A, b, z[:n], z[n:], tol)[1]:
            for _ in range(3):
                moved = _newton_move(game, A, b, z, F)
                if moved is None or not np.max(np.abs(moved[1])) < np.max(np.abs(F)):
                    break
                z, F = moved
            return z, it, ""
        if it == max_iter:
            break
        moved = _newton_move(game, A, b, z, F)
        if moved is None:
            return z, it, f"stalled at ‖Φ‖∞ = {np.max(np.abs(F)):.3g} (iteration {it})"
        z, F = moved
    return (
        z,
        max_iter,
        f"did not converge in {max_iter} iterations (‖Φ‖∞ = {np.max(np.abs(F)):.3g})",
    )


def _newton_move(game, A, b, z, F):
    """One damped step: the Newton direction ``J d = -Φ``, or the merit's steepest descent
    ``-JᵀΦ`` where that fails; ``(z, Φ)`` after it, or None if neither descends."""
    J = _phi_jacobian(game, A, b, z)
    theta = 0.5 * float(F @ F)
    try:
        d = np.linalg.solve(J, -F)
    except np.linalg.LinAlgError:
        d = None
    moved = None
    if d is not None and np.all(np.isfinite(d)):
        moved = _line_search(game, A, b, z, d, theta, -2.0 * theta)
    if moved is None:
        d = -J.T @ F
        moved = _line_search(game, A, b, z, d, theta, -float(d @ d))
    return moved


def _line_search(game, A, b, z, d, theta, slope):
    """Backtrack ``z + α d`` until ``½‖Φ‖²`` decreases by Armijo's rule; None if it cannot."""
    alpha = 1.0
    while alpha > 1e-12:
        trial = z + alpha * d
        F = _phi(game, A, b, trial)
        if np.all(np.isfinite(F)) and 0.5 * float(F @ F) <= theta + 1e-4 * alpha * slope:
            return trial, F
        alpha *= 0.5
    return None


def _extragradient(game, A, b, x, lam, tol, max_steps):
    """Korpelevich's extragradient on ``F(x, λ) = (P(x) + Aᵀλ, b - A x)`` over
    ``Rⁿ × R^m_+``, with a step that halves until it is locally ``0.9/L``."""
    n = game.n

    def field(z):
        return np.concatenate([np.asarray(_pseudo_gradient(game, z[:n])) + A.T @ z[n:],
                               b - A @ z[:n]])  # fmt: skip

    def project(z):
        return np.concatenate([z[:n], np.maximum(z[n:], 0.0)])

    H = np.asarray(_jacobian(game, x))
    step = 0.5 / (np.linalg.norm(H, 2) + np.linalg.norm(A, 2))
    z = project(np.concatenate([x, lam]))
    for it in range(max_steps):
        if it % 10 == 0 and _kkt(game, A, b, z[:n], z[n:], tol)[1]:
            return z, it, ""
        Fz = field(z)
        if not np.all(np.isfinite(Fz)):
            return z, it, f"met a non-finite residual at step {it}"
        half = project(z - step * Fz)
        Fh = field(half)
        while np.linalg.norm(Fh - Fz) > 0.9 / step * np.linalg.norm(half - z) and step > 1e-12:
            step /= 2
            half = project(z - step * Fz)
            Fh = field(half)
        z = project(z - step * Fh)
    kkt = _kkt(game, A, b, z[:n], z[n:], tol)[0]
    shown = ", ".join(f"{k} {v:.3g}" for k, v in kkt.items())
    return z, max_steps, f"did not converge in {max_steps} steps (KKT residuals: {shown})"


def _kkt(game, A, b, x, lam, tol) -> tuple[dict[str, float], bool]:
    """The four KKT residuals and whether each is within ``tol`` times its scale."""
    P = np.asarray(_pseudo_gradient(game, x))
    r = A @ x - b
    kkt = {
        "stationarity": float(np.max(np.abs(P + A.T @ lam))),
        "primal": float(max(0.0, np.max(r))),
        "dual": float(max(0.0, -np.min(lam))),
        "complementarity": float(abs(lam @ r)),
    }
    lam_size = float(np.max(np.abs(lam)))
    scale = 1.0 + float(np.max(np.abs(b))) + float(np.max(np.abs(A).sum(axis=1))) * lam_size
    limits = {k: tol * scale for k in kkt}
    limits["complementarity"] *= 1.0 + lam_size
    ok = all(np.isfinite(v) and v <= limits[k] for k, v in kkt.items())
    return kkt, ok


def slack_rows(constraints: LinearConstraints, x: np.ndarray) -> np.ndarray:
    """Which constraints are strictly slack at ``x`` (beyond rounding)."""
    A, b = np.asarray(constraints.A), np.asarray(constraints.b)
    scale = 1.0 + np.abs(b) + np.abs(A) @ np.abs(x)
    return b - A @ x > 1e-9 * scale


def rest_multipliers(game: Any, constraints: LinearConstraints, x: np.ndarray) -> np.ndarray:
    """``λ ≥ 0`` with ``P(x) + Aᵀλ = 0`` at ``x``: least squares over ``λ ≥ 0`` on the
    constraints that are not slack, and ``λ = 0`` on the slack ones (complementarity)."""
    p = np.asarray(game.pseudo_gradient(jnp.asarray(x)), dtype=float)
    tight = ~slack_rows(constraints, x)
    lam = np.zeros(constraints.n_constraints)
    if tight.any():
        import scipy.optimize  # (on first use: its import costs 0.35 s)

        lam[tight], _ = scipy.optimize.nnls(np.asarray(constraints.A)[tight].T, -p)
    return lam
