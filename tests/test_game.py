"""Pseudo-gradient P, Jacobian H and player gradients against hand derivations."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import _reference as ref
import nashseek as ns

# Autodiff of polynomials/tanh in float64 is exact up to rounding: 1e-12 leaves
# room for summation-order differences only.
TOL = 1e-12


def evaluated(game, points, Z):
    """P and H at each of ``points`` and the player gradients at ``Z``, as NumPy arrays,
    from one compiled program per game (eager autodiff compiles op by op, and a program
    for each of the three would compile three times)."""

    @jax.jit
    def run(X, Z):
        return (
            jax.vmap(game.pseudo_gradient)(X),
            jax.vmap(game.jacobian)(X),
            (game.player_gradients(Z)),
        )

    return tuple(np.asarray(a) for a in run(jnp.asarray(np.stack(points)), jnp.asarray(Z)))


def random_points(rng, n, count=5, scale=2.0):
    return [rng.uniform(-scale, scale, n) for _ in range(count)]


# ---------------------------------------------------------------------------
# the paper's example
# ---------------------------------------------------------------------------
def test_paper_game_layout(paper_game):
    assert paper_game.n_players == 5
    assert paper_game.dims == (2, 2, 2, 2, 2)
    assert paper_game.n == 10
    np.testing.assert_array_equal(paper_game.owner, ref.PAPER_OWNER)
    assert paper_game.block(3) == slice(6, 8)
    assert paper_game.coordinate_labels() == [f"x{c}" for c in range(1, 11)]
    parts = paper_game.split(np.arange(10.0))
    np.testing.assert_array_equal(parts[4], [8.0, 9.0])


def test_paper_costs_match_the_tex(paper_game, rng):
    # the library's costs equal the paper's f_i typed independently (constants included)
    for x in random_points(rng, 10):
        for i in range(5):
            expected = ref.paper_cost_jax(i)(jnp.asarray(x))
            assert float(paper_game.costs[i](jnp.asarray(x))) == pytest.approx(
                float(expected), rel=1e-13
            )


def test_paper_pseudo_gradient_and_jacobian_by_hand(paper_game, rng):
    points = random_points(rng, 10)
    Ps, Hs, _ = evaluated(paper_game, points, np.zeros((5, 10)))
    for x, P, H in zip(points, Ps, Hs, strict=True):
        np.testing.assert_allclose(P, ref.paper_P(x), atol=TOL)
        np.testing.assert_allclose(H, ref.paper_H(), atol=TOL)
    # the unjitted method gives the same
    x = points[-1]
    np.testing.assert_allclose(paper_game.pseudo_gradient(x), ref.paper_P(x), atol=TOL)


def test_paper_player_gradients_at_distinct_points(paper_game, rng):
    # row i is the profile at which player i evaluates ∂f_i/∂x_i (eq. dd2)
    Z = rng.normal(size=(5, 10))
    np.testing.assert_allclose(
        paper_game.player_gradients(Z), ref.paper_player_gradients(Z), atol=TOL
    )
    # it must not be the same as evaluating everything at one profile
    assert not np.allclose(ref.paper_player_gradients(Z), ref.paper_P(Z[0]))


def test_connectivity_game_quadratic_matches_hand_derivation(rng):
    q = ns.games.connectivity_game_quadratic()
    np.testing.assert_array_equal(q.A, ref.paper_H())
    np.testing.assert_array_equal(q.c, ref.paper_c())
    x = rng.normal(size=10)
    np.testing.assert_allclose(q.pseudo_gradient(x), ref.paper_P(x), atol=TOL)


# ---------------------------------------------------------------------------
# a non-quadratic game: H depends on x
# ---------------------------------------------------------------------------
def test_logcosh_game_gradient_and_jacobian(rng):
    points = random_points(rng, 10, count=4)
    Z = rng.normal(size=(5, 10))
    Ps, Hs, PG = evaluated(_cases.game("logcosh"), points, Z)
    for x, P, H in zip(points, Ps, Hs, strict=True):
        np.testing.assert_allclose(P, ref.logcosh_P(x), atol=TOL)
        np.testing.assert_allclose(H, ref.logcosh_H(x), atol=TOL)
    np.testing.assert_allclose(PG, ref.logcosh_player_gradients(Z), atol=TOL)


# ---------------------------------------------------------------------------
# a random quadratic game written as explicit jax costs, unequal dims
#   f_i = ½ x_iᵀ Q_i x_i + x_iᵀ (B_i x + c_i)
# by hand:  ∂f_i/∂x_i = Q_i x_i + B_i x + B_i[:, i]ᵀ x_i + c_i
#           row block i of H = B_i + (Q_i + B_i[:, i]ᵀ) in the columns of block i
# ---------------------------------------------------------------------------
class ExplicitQuadratic:
    def __init__(self, dims, seed):
        rng = np.random.default_rng(seed)
        self.dims = list(dims)
        self.n = sum(dims)
        self.offsets = np.concatenate([[0], np.cumsum(dims)])
        self.Q, self.B, self.c = [], [], []
        for i, d in enumerate(dims):
            G = rng.normal(size=(d, d))
            Q = G + G.T + 2 * d * np.eye(d)
            self.B.append(rng.normal(size=(d, self.n)))
            self.c.append(rng.normal(size=d))
            # shift Q so that player i's own Hessian Q + B_ii + B_iiᵀ is positive
            # definite: its root of P is then a Nash equilibrium (own minimum)
            Bii = self.B[-1][:, self.offsets[i] : self.offsets[i + 1]]
            own = np.linalg.eigvalsh(Q + Bii + Bii.T)[0]
            self.Q.append(Q + max(0.0, 1.0 - own) * np.eye(d))

    def blk(self, i):
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def cost(self, i):
        Q, B, c, b = (
            jnp.asarray(self.Q[i]),
            jnp.asarray(self.B[i]),
            jnp.asarray(self.c[i]),
            self.blk(i),
        )

        def f(x):
            xi = x[b]
            return 0.5 * xi @ Q @ xi + xi @ (B @ x + c)

        return f

    def game(self):
        return ns.Game([self.cost(i) for i in range(len(self.dims))], dims=self.dims)

    def grad_i(self, i, x):
        b = self.blk(i)
        xi = x[b]
        return self.Q[i] @ xi + self.B[i] @ x + self.B[i][:, b].T @ xi + self.c[i]

    def P(self, x):
        return np.concatenate([self.grad_i(i, x) for i in range(len(self.dims))])

    def player_gradients(self, Z):
        return np.concatenate([self.grad_i(i, Z[i]) for i in range(len(self.dims))])

    def H(self):
        rows = []
        for i in range(len(self.dims)):
            b = self.blk(i)
            row = self.B[i].copy()
            row[:, b] += self.Q[i] + self.B[i][:, b].T
            rows.append(row)
        return np.vstack(rows)


@pytest.fixture(scope="module")
def explicit132():
    return ExplicitQuadratic([1, 3, 2], seed=7)


@pytest.fixture(scope="module")
def explicit132_game(explicit132):
    """Its ns.Game, built once for the file (a Game built twice is a new program)."""
    return explicit132.game()


def test_explicit_quadratic_pseudo_gradient_and_jacobian(explicit132, explicit132_game, rng):
    g = explicit132_game
    assert g.dims == (1, 3, 2) and g.n == 6
    np.testing.assert_array_equal(g.owner, [0, 1, 1, 1, 2, 2])
    points = random_points(rng, 6)
    Z = rng.normal(size=(3, 6))
    Ps, Hs, PG = evaluated(g, points, Z)
    for x, P, H in zip(points, Ps, Hs, strict=True):
        np.testing.assert_allclose(P, explicit132.P(x), atol=TOL)
        np.testing.assert_allclose(H, explicit132.H(), atol=TOL)
    np.testing.assert_allclose(PG, explicit132.player_gradients(Z), atol=TOL)


def test_explicit_quadratic_equilibrium_is_linear_solve(explicit132, explicit132_game):
    g = explicit132_game
    c = explicit132.P(np.zeros(6))
    expected = np.linalg.solve(explicit132.H(), -c)
    np.testing.assert_allclose(ns.nash_equilibrium(g), expected, atol=1e-10)


# ---------------------------------------------------------------------------
# Game.from_indexed_cost agrees with the list form
# ---------------------------------------------------------------------------
def paper_indexed_cost():
    a = jnp.asarray(ref.PAPER_A)
    b = jnp.asarray(ref.PAPER_B)
    const = jnp.asarray(ref.PAPER_CONST)
    partner = jnp.asarray(ref.PAPER_PARTNER)

    def cost(i, x):
        X = x.reshape(5, 2)
        xi, xp = X[i], X[partner[i]]
        return jnp.sum(a[i] * xi**2 + b[i] * xi) + const[i] + jnp.sum((xi - xp) ** 2)

    return cost


def test_from_indexed_cost_matches_list_form_paper(paper_game, rng):
    indexed = ns.Game.from_indexed_cost(paper_indexed_cost(), dims=[2] * 5)
    assert indexed.dims == paper_game.dims
    points = random_points(rng, 10, count=3)
    Z = rng.normal(size=(5, 10))
    Ps, Hs, PG = evaluated(indexed, points, Z)

    @jax.jit
    def costs(X):  # every player's cost at every point, both games, in one program
        return [jnp.stack([jax.vmap(f)(X) for f in g.costs]) for g in (indexed, paper_game)]

    by_index, listed = (np.asarray(c) for c in costs(jnp.asarray(np.stack(points))))
    for k, (x, P, H) in enumerate(zip(points, Ps, Hs, strict=True)):
        np.testing.assert_allclose(P, ref.paper_P(x), atol=TOL)
        np.testing.assert_allclose(H, ref.paper_H(), atol=TOL)
        for i in range(5):
            assert by_index[i, k] == pytest.approx(listed[i, k], rel=1e-13)
    np.testing.assert_allclose(PG, ref.paper_player_gradients(Z), atol=TOL)


def test_from_indexed_cost_unequal_dims(explicit132, explicit132_game, rng):
    fs = [explicit132.cost(i) for i in range(3)]

    def cost(i, x):
        return jnp.stack([f(x) for f in fs])[i]

    indexed = ns.Game.from_indexed_cost(cost, dims=[1, 3, 2])
    Z = rng.normal(size=(3, 6))
    x = rng.normal(size=6)
    (P_i,), (H_i,), PG_i = evaluated(indexed, [x], Z)
    (P_l,), _, PG_l = evaluated(explicit132_game, [x], Z)
    np.testing.assert_allclose(PG_i, PG_l, atol=TOL)
    np.testing.assert_allclose(PG_i, explicit132.player_gradients(Z), atol=TOL)
    np.testing.assert_allclose(P_i, P_l, atol=TOL)
    np.testing.assert_allclose(H_i, explicit132.H(), atol=TOL)


def test_gradients_are_jittable(paper_game, rng):
    x = rng.normal(size=10)
    np.testing.assert_allclose(jax.jit(paper_game.pseudo_gradient)(x), ref.paper_P(x), atol=TOL)


# ---------------------------------------------------------------------------
# QuadraticGame
# ---------------------------------------------------------------------------
def test_quadratic_game_costs_have_pseudo_gradient_Ax_plus_c(rng):
    q = ns.games.random_quadratic_game([2, 1, 3], seed=4)
    x = rng.normal(size=6)
    expected = q.A @ x + q.c
    np.testing.assert_allclose(q.pseudo_gradient(x), expected, atol=TOL)
    np.testing.assert_allclose(q.jacobian(x), q.A, atol=0)
    # the costs' own partial gradients, by autodiff, give the same P
    auto = np.concatenate(
        [np.asarray(jax.jit(jax.grad(f))(x))[q.block(i)] for i, f in enumerate(q.costs)]
    )
    np.testing.assert_allclose(auto, expected, atol=1e-12)
    Z = rng.normal(size=(3, 6))
    by_hand = np.array([q.A[r] @ Z[q.owner[r]] + q.c[r] for r in range(6)])
    np.testing.assert_allclose(q.player_gradients(Z), by_hand, atol=TOL)


def test_quadratic_game_costs_need_symmetric_diagonal_blocks():
    A = np.array([[2.0, 1.0], [0.0, 2.0]])  # one player with dims [2]: A_11 not symmetric
    q = ns.QuadraticGame(A, [0.0, 0.0], dims=[2])
    with pytest.raises(ns.errors.InputError, match="symmetric"):
        _ = q.costs


@pytest.mark.parametrize("dims,seed", [([1, 1, 1], 0), ([3, 1, 2], 5), ([2, 2], 9)])
def test_random_quadratic_game_is_strongly_monotone(dims, seed):
    q = ns.games.random_quadratic_game(dims, seed=seed, monotonicity=0.7)
    m = np.linalg.eigvalsh((q.A + q.A.T) / 2).min()
    assert m >= 0.7 - 1e-12
    for i in range(len(dims)):
        b = q.block(i)
        np.testing.assert_allclose(q.A[b, b], q.A[b, b].T, atol=1e-14)
    again = ns.games.random_quadratic_game(dims, seed=seed, monotonicity=0.7)
    np.testing.assert_array_equal(again.A, q.A)
    np.testing.assert_array_equal(again.c, q.c)


def test_public_games_are_exported():
    for name in ("connectivity_game", "connectivity_game_quadratic", "random_quadratic_game"):
        assert name in ns.games.__all__
    namespace: dict = {}
    exec("from nashseek.games import *", namespace)  # noqa: S102
    assert "connectivity_game_quadratic" in namespace


def test_games_are_pytrees_with_numbers_as_leaves():
    q = ns.games.random_quadratic_game([1, 2], seed=0)
    leaves = jax.tree_util.tree_leaves(q)
    assert len(leaves) == 2 and leaves[0].shape == (3, 3)  # A and c, nothing else
    g = ns.games.connectivity_game()
    assert {a.shape for a in jax.tree_util.tree_leaves(g)} == {(5, 2), (5,)}
    # two calls build games with equal structure: one compiled program serves both
    assert jax.tree_util.tree_structure(g) == jax.tree_util.tree_structure(
        ns.games.connectivity_game()
    )


@pytest.mark.slow
def test_user_subclass_of_abstract_game():
    class Spring(ns.AbstractGame):
        """f_i = ½ w_i x_i² - x_i (x_{i+1 mod N} / 4 + 1), with weights as leaves."""

        w: jax.Array
        dims: tuple[int, ...] = eqx.field(static=True)

        def __init__(self, w):
            self.w = jnp.asarray(w)
            self.dims = (1,) * len(w)

        def player_gradients(self, points):
            n = self.n
            own = points[jnp.arange(n), jnp.arange(n)]
            right = points[jnp.arange(n), (jnp.arange(n) + 1) % n]
            return self.w * own - right / 4 - 1.0

    game = Spring([2.0, 3.0, 4.0])
    P = np.array([[2.0, -0.25, 0.0], [0.0, 3.0, -0.25], [-0.25, 0.0, 4.0]])
    np.testing.assert_allclose(game.jacobian(np.zeros(3)), P, atol=1e-14)
    np.testing.assert_allclose(ns.nash_equilibrium(game), np.linalg.solve(P, np.ones(3)))
    res = ns.simulate(game, ns.observer_based(k1=2.0, k2=5.0, k3=6.0), np.zeros(3), 20.0)
    np.testing.assert_allclose(res.x[-1], np.linalg.solve(P, np.ones(3)), atol=1e-7)
    with pytest.raises(TypeError, match="abstract"):
        ns.AbstractGame()
