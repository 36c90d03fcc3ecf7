"""Nash equilibria: linear solves for quadratic games, P(x*) = 0 otherwise."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import _reference as ref
import nashseek as ns


def test_paper_equilibrium_is_the_linear_solve(paper_game, paper_x_star):
    x = ns.nash_equilibrium(paper_game)
    # nash_equilibrium stops at ‖P‖∞ <= 1e-10; H is well conditioned (cond < 10),
    # so the solution error is below ~1e-9.
    assert np.linalg.cond(ref.paper_H()) < 10
    np.testing.assert_allclose(x, paper_x_star, atol=1e-9)
    assert np.max(np.abs(ref.paper_P(x))) <= 1e-9


def test_paper_equilibrium_matches_published_values(paper_game):
    x = ns.nash_equilibrium(paper_game)
    # the paper prints 3 decimals (truncating some entries), so 1e-3 is the resolution
    np.testing.assert_allclose(x, ref.PAPER_NE_PUBLISHED, atol=1e-3)
    # ... and the rounding is visible: the exact value is not the printed one
    assert np.max(np.abs(x - ref.PAPER_NE_PUBLISHED)) > 1e-5


def test_paper_equilibrium_exact_fractions(paper_x_star):
    # coordinates 1 of players 1 and 3 form a closed 2x2 system (p(1) = 3, p(3) = 1):
    #   4 x11 - 2 x31 = -1,  -2 x11 + 12 x31 = -2   =>  x11 = -4/11, x31 = -5/22
    assert paper_x_star[0] == pytest.approx(-4 / 11, abs=1e-15)
    assert paper_x_star[4] == pytest.approx(-5 / 22, abs=1e-15)


def test_quadratic_game_equilibrium_is_linear_solve():
    q = ns.games.random_quadratic_game([2, 1, 3, 1], seed=11)
    np.testing.assert_allclose(
        ns.nash_equilibrium(q), np.linalg.solve(q.A, -q.c), rtol=1e-12, atol=1e-12
    )
    qp = ns.games.connectivity_game_quadratic()
    np.testing.assert_allclose(ns.nash_equilibrium(qp), ref.paper_ne(), atol=1e-13)


def test_logcosh_game_equilibrium():
    g = _cases.game("logcosh")
    x = ns.nash_equilibrium(g)
    assert np.max(np.abs(ref.logcosh_P(x))) <= 1e-9  # code's tol 1e-10 plus rounding
    np.testing.assert_allclose(x, _cases.logcosh_ne(), atol=1e-9)
    # genuinely different from the quadratic game's equilibrium
    assert np.linalg.norm(x - ref.paper_ne()) > 1e-2


D4 = np.array([1.0, -1.0, 0.5, 2.0, -0.5, 0.0, 1.5, -2.0, 0.25, -1.25])


def quartic_cost(i):
    base = ref.paper_cost_jax(i)
    d = jnp.asarray(D4[2 * i : 2 * i + 2])
    return lambda x: base(x) + 0.25 * jnp.sum((x[2 * i : 2 * i + 2] - d) ** 4)


def quartic_P(x):
    # hand: ∂/∂x_ik of ¼ (x_ik - d_ik)^4 is (x_ik - d_ik)^3
    return ref.paper_P(x) + (x - D4) ** 3


@pytest.mark.parametrize("x0", [None, np.full(10, 3.0), np.linspace(-5, 5, 10)])
def test_quartic_game_equilibrium(x0):
    g = ns.Game([quartic_cost(i) for i in range(5)], dims=[2] * 5)
    x = ns.nash_equilibrium(g, x0)
    assert np.max(np.abs(quartic_P(x))) <= 1e-9
    assert np.linalg.norm(x - ref.paper_ne()) > 1e-1  # the quartic term matters


def test_tolerance_is_honoured():
    g = _cases.game("logcosh")
    x = ns.nash_equilibrium(g, tol=1e-13)
    assert np.max(np.abs(ref.logcosh_P(x))) <= 1e-12


def test_game_without_equilibrium_raises():
    # P(x) = tanh(x) + 2 >= 1 has no root
    g = ns.Game([lambda x: jnp.logaddexp(x[0], -x[0]) + 2.0 * x[0]], dims=[1])
    with pytest.raises(ns.errors.EquilibriumNotFoundError, match="did not converge"):
        ns.nash_equilibrium(g)


def test_singular_quadratic_game_raises():
    q = ns.QuadraticGame([[1.0, 1.0], [1.0, 1.0]], [1.0, 0.0])
    with pytest.raises(ns.errors.EquilibriumNotFoundError, match="singular"):
        ns.nash_equilibrium(q)


def test_equilibrium_input_errors(paper_game):
    with pytest.raises(ns.errors.InputError, match="game"):
        ns.nash_equilibrium("not a game")
    with pytest.raises(ns.errors.InputError, match="x0"):
        ns.nash_equilibrium(_cases.game("logcosh"), np.zeros(3))
