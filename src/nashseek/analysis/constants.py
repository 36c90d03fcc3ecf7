"""The constants of the paper's assumptions: ``m``, ``h`` and ``l_i``.

- ``m``: strong-monotonicity constant of ``P`` (Assumption 2),
  ``(x - y)ᵀ(P(x) - P(y)) >= m ‖x - y‖²``. For ``C¹`` pseudo-gradients this is
  ``inf_x λ_min((H(x) + H(x)ᵀ)/2)``.
- ``h``: ``sup_x ‖H(x)‖`` in the spectral norm (Assumption 3).
- ``l_i``: the Lipschitz constant of ``x ↦ ∂f_i/∂x_i``, i.e.
  ``sup_x ‖H_i(x)‖`` where ``H_i`` is player ``i``'s block row of ``H``
  (the remark after Assumption 3).

For a :class:`~nashseek.QuadraticGame` (or a game whose pseudo-gradient is
affine) these are exact. For other games they are *estimates* over a box:
the extremes of the three functions over random samples, refined by bounded
local optimisation (L-BFGS-B with exact JAX gradients). Estimates of a
supremum can only be too small, and of an infimum too large; the result says
so through ``exact`` and ``method``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_int
from ..domain.game import AbstractGame, QuadraticGame
from ..domain.values import require_gradients
from ..errors import InputError

__all__ = ["GameConstants", "game_constants", "as_quadratic"]


@dataclass(frozen=True)
class GameConstants:
    """The constants of Assumptions 2-3 of the paper for one game.

    Attributes
    ----------
    m : float
        Strong-monotonicity constant (Assumption 2). ``m <= 0`` means the
        assumption fails.
    h : float
        Bound on ``‖H(x)‖`` (Assumption 3).
    l : ndarray, shape (N,)
        Lipschitz constants ``l_i`` of the players' partial gradients.
    n_players : int
        ``N``, the number of players (the ``N`` of ``h √N max l_i + 1``).
    exact : bool
        True when computed exactly (affine ``P``), False for box estimates.
    method : str
        How the values were obtained.
    box : tuple of arrays or None
        The ``(lower, upper)`` box used for estimates.
    """

    m: float
    h: float
    l: np.ndarray
    n_players: int
    exact: bool
    method: str
    box: tuple[np.ndarray, np.ndarray] | None = field(default=None)

    @property
    def l_max(self) -> float:
        """``max_i l_i``."""
        return float(np.max(self.l))

    @property
    def coupling(self) -> float:
        """``c = h √N max_i l_i + 1``, the term that recurs in Theorems 1-4."""
        return self.h * math.sqrt(self.n_players) * self.l_max + 1.0

    @property
    def is_monotone(self) -> bool:
        """Whether Assumption 2 holds (``m > 0``)."""
        return self.m > 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "m": self.m,
            "h": self.h,
            "l": [float(v) for v in self.l],
            "N": self.n_players,
            "c": self.coupling,
            "exact": self.exact,
            "method": self.method,
        }


def _from_matrix(H: np.ndarray, game: AbstractGame) -> tuple[float, float, np.ndarray]:
    m = float(np.linalg.eigvalsh((H + H.T) / 2)[0])
    h = float(np.linalg.norm(H, 2))
    l = np.array([np.linalg.norm(H[game.block(i)], 2) for i in range(game.n_players)])
    return m, h, l


def as_quadratic(game: AbstractGame, *, seed: int = 0, n_checks: int = 3) -> QuadraticGame | None:
    """The game as ``P(x) = H x + P(0)`` if its Jacobian is constant, else None.

    Constancy is checked by the derivative of ``H`` (third derivatives of
    the costs) vanishing at ``n_checks`` random points, which for polynomial
    costs means degree at most two.
    """
    require_gradients(game, "as_quadratic")
    form = game.affine_form(seed=seed, n_checks=n_checks)
    if form is None:
        return None
    H, c, _ = form
    return QuadraticGame(H, c, dims=game.dims)


def _check_box(box: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        lo, hi = box
    except (TypeError, ValueError):
        raise InputError(
            f"box must be a pair (lower, upper) of scalars or arrays of length {n}, got {box!r}"
        ) from None
    try:
        lo = np.broadcast_to(np.asarray(lo, dtype=float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(hi, dtype=float), (n,)).copy()
    except (TypeError, ValueError):
        raise InputError(
            "box must be a pair (lower, upper) of numbers or numeric arrays of length "
            f"{n}, got {box!r}"
        ) from None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise InputError("box must have finite bounds with lower < upper in every coordinate")
    with np.errstate(over="ignore"):
        if not np.all(np.isfinite(hi - lo)):
            raise InputError("box is too wide: upper - lower overflows a float")
    return lo, hi


def _check_finite(values: np.ndarray, samples: np.ndarray) -> None:
    """Refuse a box on which the Jacobian is not finite (m = h = NaN otherwise)."""
    broken = ~np.all(np.isfinite(values), axis=1)
    if broken.any():
        raise InputError(
            f"box: the Jacobian of the pseudo-gradient is not finite at {int(broken.sum())} of "
            f"the {len(values)} points sampled in the box (e.g. x = "
            f"{np.array2string(samples[broken][0], precision=3, threshold=6)}); m, h and l_i "
            "are estimated on a box where the costs are smooth and finite: take a smaller one"
        )


def game_constants(
    game: AbstractGame,
    *,
    box: Any = None,
    n_samples: int = 256,
    n_refine: int = 3,
    seed: int = 0,
) -> GameConstants:
    """Compute or estimate ``m``, ``h`` and ``l_i`` (Assumptions 2-3).

    Parameters
    ----------
    game
        The game.
    box
        ``(lower, upper)`` bounds (scalars or length-``n`` arrays) over which
        to estimate the constants of a game with non-affine ``P``. Not needed
        when ``P`` is affine (the values are global and exact).
    n_samples
        Number of uniform random samples in the box.
    n_refine
        Number of best samples refined by local optimisation, per constant.
    seed
        Seed of the sampling (results are reproducible).

    Raises
    ------
    InputError
        If ``P`` is not affine and no ``box`` is given.
    """
    if not isinstance(game, AbstractGame):
        raise InputError(f"game must be a nashseek game, got {type(game).__name__}")
    require_gradients(game, "game_constants")
    n_samples = check_int("n_samples", n_samples, minimum=1)
    n_refine = check_int("n_refine", n_refine, minimum=0)
    seed = check_int("seed", seed, minimum=0)
    checked_box = None if box is None else _check_box(box, game.n)  # checked even where unused
    form = game.affine_form(seed=seed)
    if form is not None:
        m, h, l = _from_matrix(form[0], game)
        method = form[2]
        return GameConstants(m=m, h=h, l=l, n_players=game.n_players, exact=True, method=method)
    if checked_box is None:
        raise InputError(
            "box is required: this game's pseudo-gradient is not affine, so m, h and l_i "
            "are estimated over a box, e.g. box=(-1.0, 1.0)"
        )
    lo, hi = checked_box
    rng = np.random.default_rng(seed)
    samples = lo + (hi - lo) * rng.random((n_samples, game.n))
    samples = np.vstack([samples, (lo + hi) / 2])

    blocks = [game.block(i) for i in range(game.n_players)]

    def objectives(x):
        H = game.jacobian(x)
        out = [jnp.linalg.eigvalsh((H + H.T) / 2)[0], -jnp.linalg.norm(H, 2)]
        out += [-jnp.linalg.norm(H[b], 2) for b in blocks]
        return jnp.stack(out)  # all to be minimised

    values = np.asarray(jax.jit(jax.vmap(objectives))(samples))  # (S, 2 + N)
    _check_finite(values, samples)
    # one program for every constant: k is an argument, not a static choice
    value_and_grad = jax.jit(jax.value_and_grad(lambda z, k: objectives(z)[k]))

    def fun(z: np.ndarray, k: int) -> tuple[float, np.ndarray]:
        value, grad = value_and_grad(z, k)
        return float(value), np.asarray(grad)

    best = values.min(axis=0)
    for k in range(values.shape[1]):
        for idx in np.argsort(values[:, k])[:n_refine]:
            import scipy.optimize  # (on first use: its import costs 0.35 s)

            res = scipy.optimize.minimize(
                fun,
                samples[idx],
                args=(k,),
                jac=True,
                method="L-BFGS-B",
                bounds=list(zip(lo, hi, strict=True)),
            )
            if np.isfinite(res.fun):
                best[k] = min(best[k], float(res.fun))
    return GameConstants(
        m=float(best[0]),
        h=float(-best[1]),
        l=-best[2:],
        n_players=game.n_players,
        exact=False,
        method=(
            f"estimated over the box: {n_samples} uniform samples (seed {seed}) and the "
            f"centre, best {n_refine} per constant refined by L-BFGS-B; sup-estimates "
            "(h, l_i) can only be low and the inf-estimate (m) only high"
        ),
        box=(lo, hi),
    )
