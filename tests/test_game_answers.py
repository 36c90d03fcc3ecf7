"""Games answer their own costs: what a model-free law measures, whether the pseudo-gradient
is affine, and whether each cost can fail at a point, each checked against the formulas
worked out here in NumPy, and no code outside the games dispatching on a game's class."""

from __future__ import annotations

import re
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import nashseek as ns
from nashseek.analysis import as_quadratic
from nashseek.domain.values import cost_values
from nashseek.errors import InputError

RNG = np.random.default_rng(7)
A = RNG.normal(size=(4, 4)) + 4 * np.eye(4)
A[0:2, 0:2] = A[0:2, 0:2] + A[0:2, 0:2].T  # player 0's diagonal block symmetric (dims 2, 1, 1)
C = RNG.normal(size=4)
DIMS = (2, 1, 1)
X = RNG.normal(size=4)
BLOCKS = (slice(0, 2), slice(2, 3), slice(3, 4))


def _quadratic_cost_by_hand(A, c, x, b):
    xi, Aii = x[b], A[b, b]
    others = A[b] @ x - Aii @ xi  # the sum over j != i of A_ij x_j
    return 0.5 * xi @ Aii @ xi + xi @ (others + c[b])


def _quadratic_costs_by_hand(A, c, x):
    return np.array([_quadratic_cost_by_hand(A, c, x, b) for b in BLOCKS])


def _coupled_game():
    return ns.Game(
        [
            lambda x: jnp.sum(x[0:2] ** 2) + x[0] * x[2] + jnp.cos(x[3]),
            lambda x: 2.0 * x[2] ** 2 - x[1] * x[2],
            lambda x: x[3] ** 4 + x[3] * x[0],
        ],
        dims=DIMS,
    )


def _costs_by_hand(x):
    return np.array([
        x[0] ** 2 + x[1] ** 2 + x[0] * x[2] + np.cos(x[3]),
        2.0 * x[2] ** 2 - x[1] * x[2],
        x[3] ** 4 + x[3] * x[0],
    ])  # fmt: skip


def test_a_game_of_costs_answers_each_players_cost():
    np.testing.assert_allclose(_coupled_game().cost_values(X), _costs_by_hand(X), rtol=1e-14)
    np.testing.assert_allclose(cost_values(_coupled_game(), X), _costs_by_hand(X), rtol=1e-14)


def test_a_quadratic_game_answers_the_costs_of_its_pseudo_gradient():
    q = ns.QuadraticGame(A, C, dims=DIMS)
    np.testing.assert_allclose(q.cost_values(X), _quadratic_costs_by_hand(A, C, X), rtol=1e-13)
    # and each value's own derivative is the pseudo-gradient A x + c
    import jax

    for i, b in enumerate(BLOCKS):
        own = jax.grad(lambda x, i=i: q.cost_values(x)[i])(jnp.asarray(X))[b]
        np.testing.assert_allclose(own, (A @ X + C)[b], rtol=1e-12)


def test_a_quadratic_game_without_costs_says_so():
    bad = A.copy()
    bad[0, 1] += 1.0  # player 0's block no longer symmetric
    with pytest.raises(InputError, match="diagonal block for player 0 is not symmetric"):
        ns.QuadraticGame(bad, C, dims=DIMS).cost_values(X)


def test_a_cluster_game_answers_each_players_cluster_total():
    game = ns.ClusterGame(_coupled_game(), [[0, 2], [1]])
    f = _costs_by_hand(X)
    np.testing.assert_allclose(game.cost_values(X), [f[0] + f[2], f[1], f[0] + f[2]], rtol=1e-14)


def test_a_value_game_answers_its_callables():
    costs = [lambda x: float(x[0] ** 2 + x[1]), lambda x: float(np.sin(x[2])), lambda x: 3.0]
    game = ns.Game.from_values(costs, dims=DIMS)
    np.testing.assert_allclose(game.cost_values(X), [X[0] ** 2 + X[1], np.sin(X[2]), 3.0])


class _GradientsOnly(ns.AbstractGame):
    A: jnp.ndarray
    dims: tuple[int, ...] = eqx.field(static=True)

    def player_gradients(self, points):
        own = points[jnp.asarray(self.owner)]
        return jnp.einsum("cj,cj->c", self.A, own)


def test_a_game_without_costs_names_what_to_give():
    game = _GradientsOnly(jnp.asarray(A), DIMS)
    with pytest.raises(InputError, match="has no 'costs'.*override cost_values"):
        game.cost_values(X)
    assert not game.has_cost_functions


def test_affine_forms_are_the_hand_written_matrix():
    q = ns.QuadraticGame(A, C, dims=DIMS)
    H, c, how = q.affine_form()
    np.testing.assert_array_equal(H, A)
    assert how == "exact: P(x) = A x + c"
    # a game of costs with the same quadratic costs: found affine at random points
    costs = [
        (lambda x, b=b: _quadratic_cost_by_hand(jnp.asarray(A), jnp.asarray(C), x, b))
        for b in BLOCKS
    ]
    H2, c2, how2 = ns.Game(costs, dims=DIMS).affine_form()
    np.testing.assert_allclose(H2, A, atol=1e-12)
    np.testing.assert_allclose(c2, C, atol=1e-12)
    assert "random points" in how2
    np.testing.assert_allclose(as_quadratic(ns.Game(costs, dims=DIMS)).A, A, atol=1e-12)
    # the coupled game has a cos and a quartic: not affine
    assert _coupled_game().affine_form() is None and as_quadratic(_coupled_game()) is None


def test_which_games_check_that_each_cost_is_finite():
    assert _coupled_game().has_cost_functions
    assert ns.ClusterGame(_coupled_game(), [[0, 1], [2]]).has_cost_functions
    assert not ns.QuadraticGame(A, C, dims=DIMS).has_cost_functions


SRC = Path(__file__).resolve().parents[1] / "src" / "nashseek"
#: the games themselves, and the one part that needs a cluster game (it names it in its error)
GAMES = {"domain/abstract.py", "domain/game.py", "domain/values.py", "domain/cluster.py"}
NEEDS_A_CLUSTER_GAME = {"laws/cluster.py"}
CONCRETE = r"\b(Game|IndexedGame|QuadraticGame|ValueGame|ClusterGame)\b"


def test_no_code_outside_the_games_dispatches_on_a_games_class():
    offenders = []
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC).as_posix()
        if rel in GAMES:
            continue
        for k, line in enumerate(path.read_text().splitlines(), 1):
            for call in re.findall(r"isinstance\([^)]*\)", line):
                if re.search(CONCRETE, call) and rel not in NEEDS_A_CLUSTER_GAME:
                    offenders.append(f"{rel}:{k}: {call}")
    assert offenders == [], "ask the game instead (AbstractGame's methods): " + str(offenders)
