"""Example games.

- :func:`connectivity_game`: the paper's Section V example, the connectivity
  control game of five mobile sensors with actions in the plane.
- :func:`random_quadratic_game`: strongly monotone random quadratic games,
  for tests and benchmarks.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ._game import Game, QuadraticGame, check_dims
from ._validation import check_int, check_real

__all__ = [
    "connectivity_game",
    "connectivity_game_quadratic",
    "random_quadratic_game",
    "PAPER_X0",
]

#: The initial actions of the paper's example (Section V).
PAPER_X0 = (-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5)

# f_i(x) = a_i1 x_i1² + b_i1 x_i1 + a_i2 x_i2² + b_i2 x_i2 + c_i + ‖x_i - x_{p(i)}‖²
_CONNECTIVITY = [
    # (a1, b1, a2, b2, const, partner) with 0-based players
    (1.0, 1.0, 2.0, 1.0, 1.0, 2),
    (3.0, 2.0, 3.0, 3.0, 2.0, 2),
    (5.0, 2.0, 5.0, 2.0, 3.0, 0),
    (6.0, 4.0, 6.0, 4.0, 4.0, 1),
    (8.0, 6.0, 8.0, 6.0, 5.0, 3),
]


def _connectivity_cost(i: int, partner: int):
    """f_i of the connectivity game; ``p`` holds the coefficient table (leaves)."""

    def f(x, p):
        xi, xp = x[2 * i : 2 * i + 2], x[2 * partner : 2 * partner + 2]
        return (
            jnp.sum(p["a"][i] * xi**2 + p["b"][i] * xi) + p["const"][i] + jnp.sum((xi - xp) ** 2)
        )

    return f


# built once, so that every connectivity_game() has the same static structure
_CONNECTIVITY_COSTS = tuple(
    _connectivity_cost(i, int(row[5])) for i, row in enumerate(_CONNECTIVITY)
)


def connectivity_game() -> Game:
    """The paper's numerical example: 5 mobile sensors, actions in R².

    Player ``i`` (1-based, as in the paper) has cost

    .. math::

        f_i(x) = a_{i1} x_{i1}^2 + b_{i1} x_{i1} + a_{i2} x_{i2}^2 + b_{i2} x_{i2}
                 + c_i + \\|x_i - x_{p(i)}\\|^2

    with partners ``p = (3, 3, 1, 2, 4)`` and coefficients from Section V of
    the paper. The flat action vector is ``[x_11, x_12, x_21, ..., x_52]``.
    The coefficients are the game's ``params`` (leaves) and the cost
    functions are built once, so every call returns a game that shares one
    compiled simulation. Its pseudo-gradient is affine, which
    :mod:`nashseek.analysis` detects, so the constants and rates it reports
    for this game are exact; the same game written as ``P(x) = A x + c`` is
    :func:`connectivity_game_quadratic`.
    """
    table = np.array(_CONNECTIVITY)
    params = {"a": table[:, [0, 2]], "b": table[:, [1, 3]], "const": table[:, 4]}
    return Game(_CONNECTIVITY_COSTS, dims=[2] * 5, params=params)


def connectivity_game_quadratic() -> QuadraticGame:
    """The same game as :func:`connectivity_game`, written as ``P(x) = A x + c``.

    Worked out by hand from the costs: ``∂f_i/∂x_ik = 2 a_ik x_ik + b_ik
    + 2 (x_ik - x_{p(i)k})``.
    """
    n = 10
    A = np.zeros((n, n))
    c = np.zeros(n)
    for i, (a1, b1, a2, b2, _const, p) in enumerate(_CONNECTIVITY):
        for k, (a, b) in enumerate(((a1, b1), (a2, b2))):
            r = 2 * i + k
            A[r, r] = 2 * a + 2
            A[r, 2 * p + k] = -2
            c[r] = b
    return QuadraticGame(A, c, dims=[2] * 5)


def random_quadratic_game(
    dims: Sequence[int],
    *,
    seed: int,
    monotonicity: float = 1.0,
    coupling: float = 1.0,
) -> QuadraticGame:
    """A random strongly monotone quadratic game ``P(x) = A x + c``.

    ``A = S + K + m I`` where ``S`` is random symmetric positive semidefinite,
    ``K`` random skew-symmetric (scaled by ``coupling``) and ``m =
    monotonicity``, so ``λ_min((A + Aᵀ)/2) >= m``. Each player's diagonal
    block stays symmetric, so the game has genuine costs.
    """
    dims = check_dims(dims, None)
    seed = check_int("seed", seed, minimum=0)
    monotonicity = check_real("monotonicity", monotonicity, positive=True)
    coupling = check_real("coupling", coupling, minimum=0.0)
    rng = np.random.default_rng(seed)
    n = sum(dims)
    G = rng.normal(size=(n, n)) / np.sqrt(n)
    S = G @ G.T
    K = rng.normal(size=(n, n)) * coupling / np.sqrt(n)
    K = K - K.T
    offsets = np.concatenate([[0], np.cumsum(dims)])
    for i in range(len(dims)):  # keep A_ii symmetric: remove skew part inside blocks
        b = slice(offsets[i], offsets[i + 1])
        K[b, b] = 0.0
    A = S + K + monotonicity * np.eye(n)
    c = rng.normal(size=n)
    return QuadraticGame(A, c, dims=dims)
