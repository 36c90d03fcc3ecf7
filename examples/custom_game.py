"""A game of your own for ``nashseek run``: three players, quadratic-plus-quartic costs.

``examples/custom-game.toml`` names it as ``factory = "custom_game:make"``: the
directory of a TOML file is put at the front of ``sys.path`` while its factory
is imported, so a module beside the file is found without installing it.

Player ``i`` pays

    f_i(x) = a_i (x_i - r_i)^2 / 2 + q_i x_i^4 / 4 + s x_i (sum of the others' x_j),

so its partial gradient ``a_i (x_i - r_i) + q_i x_i^3 + s sum_{j != i} x_j`` is
nonlinear, and the game is strongly monotone when ``min a_i > 2 |s|``. The cost
functions are built once, at import, and the numbers are the game's ``params``
(leaves), so every ``make(...)`` shares one compiled simulation.
"""

from __future__ import annotations

import jax.numpy as jnp

import nashseek as ns

N_PLAYERS = 3


def _cost(i: int):
    def f(x, p):
        others = jnp.sum(x) - x[i]
        return (
            0.5 * p["a"][i] * (x[i] - p["r"][i]) ** 2
            + 0.25 * p["q"][i] * x[i] ** 4
            + p["s"] * x[i] * others
        )

    return f


_COSTS = tuple(_cost(i) for i in range(N_PLAYERS))


def make(
    a=(2.0, 3.0, 4.0), r=(1.0, -1.0, 0.5), q=(1.0, 0.5, 2.0), coupling: float = 0.5
) -> ns.Game:
    """The three-player game; ``a``, ``r``, ``q`` have one entry per player."""
    params = {"a": a, "r": r, "q": q}
    for name, value in params.items():
        if len(value) != N_PLAYERS:
            raise ValueError(f"{name} must have {N_PLAYERS} entries, got {len(value)}")
    params = {k: jnp.asarray(v, dtype=float) for k, v in params.items()}
    params["s"] = jnp.asarray(float(coupling))
    return ns.Game(_COSTS, dims=[1] * N_PLAYERS, params=params)
