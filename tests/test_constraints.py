"""Shared constraints ``A x ≤ b`` and the variational GNE, against independent solutions:
active-set enumeration for quadratic games, a constrained minimisation of the potential
for a non-quadratic potential game."""

from __future__ import annotations

import doctest
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

import nashseek as ns
from nashseek import cli
from nashseek.domain import constraints as constraints_module
from nashseek.errors import EquilibriumNotFoundError, InfeasibleConstraintsError, InputError

DIMS = (1, 2, 1)  # one structure for the quadratic cases: one compilation


def enumerated_gne(H, c, A, b):
    """The variational GNE of ``P(x) = H x + c`` under ``A x ≤ b``, by trying every active
    set ``S``: the linear KKT system with ``A_S x = b_S``, kept if ``λ_S ≥ 0`` and
    ``A x ≤ b``. Returns ``(x, λ, S)``."""
    n, m = H.shape[0], A.shape[0]
    found = []
    for k in range(min(m, n) + 1):
        for S in itertools.combinations(range(m), k):
            S = list(S)
            K = np.block([[H, A[S].T], [A[S], np.zeros((k, k))]])
            try:
                sol = np.linalg.solve(K, np.concatenate([-c, b[S]]))
            except np.linalg.LinAlgError:
                continue
            x, lam_S = sol[:n], sol[n:]
            if np.all(lam_S >= -1e-12) and np.all(A @ x <= b + 1e-12):
                lam = np.zeros(m)
                lam[S] = lam_S
                found.append((x, lam, S))
    assert found, "no active set solves the KKT system"
    x, lam, S = found[0]
    for other in found[1:]:  # the variational GNE is unique: the others agree with it
        np.testing.assert_allclose(other[0], x, atol=1e-9)
    return x, lam, S


def designed_problem(seed, n_active, m=3):
    """A random strongly monotone quadratic game and ``m`` random constraints whose GNE
    is a random ``x̄`` with exactly the constraints ``0..n_active-1`` active."""
    rng = np.random.default_rng(seed)
    H = np.asarray(ns.games.random_quadratic_game(DIMS, seed=seed).A)
    n = H.shape[0]
    x_bar = rng.normal(size=n)
    A = rng.normal(size=(m, n))
    lam = np.where(np.arange(m) < n_active, rng.uniform(0.5, 2.0, m), 0.0)
    slack = np.where(np.arange(m) < n_active, 0.0, rng.uniform(0.5, 1.5, m))
    c = -H @ x_bar - A.T @ lam
    game = ns.QuadraticGame(H, c, dims=DIMS)
    return game, ns.LinearConstraints(A, A @ x_bar + slack), x_bar, lam


@pytest.mark.parametrize("n_active", [0, 1, 2])
def test_gne_matches_active_set_enumeration(n_active):
    game, con, x_bar, lam_bar = designed_problem(10 + n_active, n_active)
    gne = ns.generalized_nash_equilibrium(game, con)
    A, b = np.asarray(con.A), np.asarray(con.b)
    x, lam, S = enumerated_gne(np.asarray(game.A), np.asarray(game.c), A, b)
    assert S == list(range(n_active))
    np.testing.assert_allclose(gne.x, x, atol=1e-8)
    np.testing.assert_allclose(gne.multipliers, lam, atol=1e-8)
    np.testing.assert_allclose(gne.x, x_bar, atol=1e-8)
    np.testing.assert_allclose(gne.multipliers, lam_bar, atol=1e-8)
    assert np.flatnonzero(gne.active).tolist() == S
    assert max(gne.kkt.values()) < 1e-10 and gne.method == "semismooth-newton"
    if n_active == 0:  # no constraint binds: the Nash equilibrium itself
        np.testing.assert_allclose(gne.x, ns.nash_equilibrium(game), atol=1e-12)
        assert gne.iterations == 0


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    m=st.integers(1, 4),
    spread=st.floats(0.05, 2.0),
)
def test_gne_matches_enumeration_on_random_problems(seed, m, spread):
    rng = np.random.default_rng(seed)
    game = ns.games.random_quadratic_game(DIMS, seed=seed, coupling=rng.uniform(0, 2))
    A = rng.normal(size=(m, game.n))
    b = A @ rng.normal(size=game.n) + spread * rng.uniform(size=m)  # feasible by construction
    gne = ns.generalized_nash_equilibrium(game, ns.LinearConstraints(A, b))
    x, lam, S = enumerated_gne(np.asarray(game.A), np.asarray(game.c), A, b)
    np.testing.assert_allclose(gne.x, x, atol=1e-8)
    np.testing.assert_allclose(gne.multipliers, lam, atol=1e-8)
    assert set(S) <= set(np.flatnonzero(gne.active))


# ---------------------------------------------------------------------------
# a non-quadratic game: a potential game, so the GNE minimises the potential on A x ≤ b
# ---------------------------------------------------------------------------
TARGETS = np.array([2.0, 1.5, 1.0])
COUPLING = np.array([[0.0, 0.2, -0.1], [0.2, 0.0, 0.3], [-0.1, 0.3, 0.0]])


def _cosh_cost(i):
    def f(x):
        return jnp.cosh(x[i] - TARGETS[i]) + x[i] * (jnp.asarray(COUPLING[i]) @ x)

    return f


def potential(x):
    return float(np.sum(np.cosh(x - TARGETS)) + 0.5 * x @ COUPLING @ x)


def test_non_quadratic_gne_minimises_the_potential():
    game = ns.Game([_cosh_cost(i) for i in range(3)])
    A = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
    b = np.array([2.0, 0.3, 5.0])
    gne = ns.generalized_nash_equilibrium(game, ns.LinearConstraints(A, b))
    assert gne.method == "semismooth-newton" and not game.is_affine()
    assert np.flatnonzero(gne.active).tolist() == [0, 1]
    # independent: SLSQP on the potential, then the equalities of its active set by MINPACK
    opt = scipy.optimize.minimize(
        potential,
        np.zeros(3),
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda x: b - A @ x, "jac": lambda x: -A}],
        options={"ftol": 1e-15, "maxiter": 500},
    )
    np.testing.assert_allclose(gne.x, opt.x, atol=1e-6)
    S = np.flatnonzero(b - A @ opt.x < 1e-6)

    def equations(z):
        x, lam = z[:3], z[3:]
        P = np.sinh(x - TARGETS) + COUPLING @ x
        return np.concatenate([P + A[S].T @ lam, A[S] @ x - b[S]])

    root = scipy.optimize.root(equations, np.concatenate([opt.x, np.ones(S.size)]), tol=1e-12)
    assert np.max(np.abs(equations(root.x))) < 1e-13
    np.testing.assert_allclose(gne.x, root.x[:3], atol=1e-10)
    np.testing.assert_allclose(gne.multipliers[S], root.x[3:], atol=1e-10)
    assert max(gne.kkt.values()) < 1e-12


def test_extragradient_fallback_and_its_failure():
    game, con, x_bar, lam_bar = designed_problem(3, 1, m=2)
    far = np.full(game.n, 5.0)
    gne = ns.generalized_nash_equilibrium(game, con, far, max_iter=1, tol=1e-8)
    assert gne.method == "extragradient" and gne.iterations > 0
    np.testing.assert_allclose(gne.x, x_bar, atol=1e-6)
    assert "method='extragradient'" in repr(gne)
    with pytest.raises(EquilibriumNotFoundError) as err:
        ns.generalized_nash_equilibrium(game, con, far, max_iter=1, tol=1e-15)
    message = str(err.value)
    assert "semismooth Newton did not converge in 1 iterations" in message
    assert "extragradient fallback did not converge in 500 steps" in message
    assert "stationarity" in message


# ---------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------
SQUARE = ns.QuadraticGame(np.eye(2) * 2.0, [-1.0, 1.0])


def test_infeasible_constraints_are_refused():
    con = ns.LinearConstraints([[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0])  # x1 ≤ -1, x1 ≥ 1
    with pytest.raises(InfeasibleConstraintsError, match="no x satisfies A x ≤ b") as err:
        ns.generalized_nash_equilibrium(SQUARE, con)
    assert isinstance(err.value, InputError) and "the 2 constraints" in str(err.value)


def test_non_monotone_game_is_refused():
    game = ns.QuadraticGame([[1.0, 0.0], [0.0, -1.0]], [0.0, 0.0])
    con = ns.LinearConstraints([[1.0, 1.0]], [1.0])
    with pytest.raises(InputError, match=r"smallest eigenvalue of \(H \+ Hᵀ\)/2 at x = 0 is -1"):
        ns.generalized_nash_equilibrium(game, con)
    weak = ns.QuadraticGame([[1.0, 2.0], [0.0, 1.0]], [0.0, 0.0])  # symmetric part singular
    with pytest.raises(InputError, match="strongly monotone"):
        ns.generalized_nash_equilibrium(weak, con, [0.0, 0.0])


def test_non_finite_jacobian_at_the_start_is_refused():
    game = ns.Game([lambda x: 0.5 * x[0] ** 2 + jnp.sqrt(x[0] + 1.0), lambda x: x[1] ** 2])
    con = ns.LinearConstraints([[1.0, 1.0]], [1.0])
    with pytest.raises(InputError, match="Jacobian H is not finite at x0"):
        ns.generalized_nash_equilibrium(game, con, [-2.0, 0.0])


def test_value_game_is_refused():
    game = ns.Game.from_values([lambda x: float(x[0] ** 2), lambda x: float(x[1] ** 2)])
    con = ns.LinearConstraints([[1.0, 1.0]], [1.0])
    with pytest.raises(InputError, match="generalized_nash_equilibrium needs the players'"):
        ns.generalized_nash_equilibrium(game, con)


@pytest.mark.parametrize(
    "A,b,fragment",
    [
        ([1.0, 2.0], [1.0], "constraints: A must be a 2-D array"),
        (np.zeros((0, 2)), np.zeros(0), "constraints: A must have at least one row"),
        ([[1.0, np.nan]], [1.0], "constraints: A must be finite"),
        ([["a", "b"]], [1.0], "constraints: A must be a 2-D array of real numbers"),
        ([[1.0, 2.0]], [np.inf], "constraints: b must be finite"),
        (
            [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
            [1.0, 2.0],
            r"constraints: b must have one entry per row of A \(3\), got shape \(2,\)",
        ),
        ([[1.0, 0.0]], [[1.0]], r"one entry per row of A \(1\), got shape \(1, 1\)"),
        (None, [1.0], "constraints: A must be"),
    ],
)
def test_bad_constraints_are_named(A, b, fragment):
    with pytest.raises(InputError, match=fragment):
        ns.LinearConstraints(A, b)


def test_bad_arguments_of_the_solver_are_named():
    con = ns.LinearConstraints(np.ones((1, 4)), [1.0])
    game5 = ns.games.Cournot.random(5, seed=0)
    with pytest.raises(InputError, match="A has 4 columns but the game has 5 action coordinates"):
        ns.generalized_nash_equilibrium(game5, con)
    ok = ns.LinearConstraints([[1.0, 1.0]], [0.0])
    with pytest.raises(InputError, match="constraints must be an ns.LinearConstraints"):
        ns.generalized_nash_equilibrium(SQUARE, (np.ones((1, 2)), [1.0]))
    with pytest.raises(InputError, match="game must be a nashseek game"):
        ns.generalized_nash_equilibrium("game", ok)
    with pytest.raises(InputError, match="tol must be positive"):
        ns.generalized_nash_equilibrium(SQUARE, ok, tol=0.0)
    with pytest.raises(InputError, match="max_iter must be an integer >= 1"):
        ns.generalized_nash_equilibrium(SQUARE, ok, max_iter=0)
    with pytest.raises(InputError, match=r"x0 must have shape \(2,\)"):
        ns.generalized_nash_equilibrium(SQUARE, ok, [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match=r"x must have shape \(2,\)"):
        ok.violation([1.0])
    with pytest.raises(InputError, match=r"i must be an integer from 0 to 1"):
        ok.player_block(SQUARE, 2)


# ---------------------------------------------------------------------------
# the constraints themselves
# ---------------------------------------------------------------------------
def test_linear_constraints_helpers():
    game = ns.QuadraticGame(np.eye(3), np.zeros(3), dims=[2, 1])
    con = ns.LinearConstraints([[1.0, 2.0, 3.0], [0.0, -1.0, 1.0]], [1.0, 0.5])
    assert (con.n_constraints, con.n) == (2, 3) and repr(con) == "LinearConstraints(m=2, n=3)"
    assert con.A.dtype == jnp.float64 and isinstance(con.b, jax.Array)
    x = np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(con.residual(x), [-1.0, -2.5])
    np.testing.assert_allclose(jax.jit(con.residual)(jnp.asarray(x)), [-1.0, -2.5])
    assert con.violation(x) == 0.0 and con.violation([0.0, 0.0, 1.0]) == 2.0
    np.testing.assert_array_equal(con.player_block(game, 0), [[1.0, 2.0], [0.0, -1.0]])
    np.testing.assert_array_equal(con.player_block(game, 1), [[3.0], [1.0]])
    shares = con.shares(game.n_players)
    assert shares.shape == (2, 2)
    np.testing.assert_allclose(shares.sum(axis=0), con.b)
    con.check_game(game)
    # leaves: constraints of one shape batch under vmap
    batch = jax.vmap(lambda b: ns.LinearConstraints(con.A, b).residual(jnp.asarray(x)))
    np.testing.assert_allclose(batch(jnp.stack([con.b, con.b + 1.0])), [[-1.0, -2.5], [-2, -3.5]])


def test_gne_result_type():
    gne = ns.generalized_nash_equilibrium(*ns.games.cournot_capacity())
    assert set(gne.kkt) == {"stationarity", "primal", "dual", "complementarity"}
    assert repr(gne).startswith("GNE(n=4, m=2, active=[0, 1], iterations=")
    with pytest.raises(AttributeError):
        gne.x = None  # frozen
    assert gne.x.shape == (4,) and gne.active.dtype == bool


def test_docstring_examples():
    failures, tried = doctest.testmod(constraints_module, verbose=False)
    assert failures == 0 and tried > 0


# ---------------------------------------------------------------------------
# the built-in examples
# ---------------------------------------------------------------------------
def _independent_kkt(game, con, gne):
    A, b = np.asarray(con.A), np.asarray(con.b)
    P = np.asarray(game.pseudo_gradient(gne.x))
    return max(
        np.max(np.abs(P + A.T @ gne.multipliers)),
        max(0.0, np.max(A @ gne.x - b)),
        abs(gne.multipliers @ (b - A @ gne.x)),
    )


@pytest.mark.parametrize(
    "build,n_active",
    [
        (ns.games.cournot_capacity, 2),
        (lambda: ns.games.cournot_capacity(joint=None), 1),
        (lambda: ns.games.cournot_capacity(6, capacity=100.0, joint=None), 0),
        (ns.games.sensor_network_disk, 2),
        (lambda: ns.games.sensor_network_disk(0.3, sides=6), 1),
    ],
)
def test_builtin_examples(build, n_active):
    problem = build()
    game, con = problem
    assert isinstance(problem, ns.games.ConstrainedProblem)
    gne = ns.generalized_nash_equilibrium(*problem)
    assert int(gne.active.sum()) == n_active
    assert np.all(gne.multipliers[gne.active] > 1e-3)
    assert _independent_kkt(game, con, gne) < 1e-8 and max(gne.kkt.values()) < 1e-8


def test_capacity_is_the_shared_price():
    game, con = ns.games.cournot_capacity(joint=None)
    gne = ns.generalized_nash_equilibrium(game, con)
    assert gne.x.sum() == pytest.approx(6.0, abs=1e-12)
    # the closed form: every firm sees the price a - b Q minus the capacity's price λ
    c, d, b = np.asarray(game.c), np.asarray(game.d), float(game.b)
    q = (float(game.a) - c - b * 6.0 - gne.multipliers[0]) / (b + 2 * d)
    np.testing.assert_allclose(gne.x, q, atol=1e-12)


def test_bad_builtin_arguments():
    with pytest.raises(InputError, match="n_firms must be an integer >= 2"):
        ns.games.cournot_capacity(1)
    with pytest.raises(InputError, match="radius must be positive"):
        ns.games.sensor_network_disk(0.0)
    with pytest.raises(InputError, match="sides must be an integer >= 3"):
        ns.games.sensor_network_disk(sides=2)


def test_games_command_lists_the_constrained_examples(capsys):
    assert cli.main(["games"]) == 0
    out = capsys.readouterr().out
    assert "returns (game, constraints)" in out
    for name in ns.games.CONSTRAINED:
        assert f"  {name}(" in out and name in ns.games.__all__


# -- scale-free numerics --------------------------------------------------------------
# Two players, f_i = (x_i - c_i)^2 / 2: P(x) = x - c, so with x0 + x1 <= s active the GNE is
# by hand x = c - (c0 + c1 - s)/2 (1, 1), lambda = (c0 + c1 - s)/2.
_C = np.array([2.0, 1.0])
_SEPARABLE = ns.QuadraticGame(np.eye(2), -_C, dims=[1, 1])


def test_a_row_written_at_another_scale_is_the_same_constraint():
    by_hand = _C - 0.5 * (_C.sum() - 1.0)
    for scale in (1.0, 1e-200, 1e200, 1e-8):
        cons = ns.LinearConstraints([[scale, scale]], [scale * 1.0])
        gne = ns.generalized_nash_equilibrium(_SEPARABLE, cons)
        np.testing.assert_allclose(gne.x, by_hand, atol=1e-10, err_msg=str(scale))
        # the multiplier of the row as written: A^T lambda is the same force
        np.testing.assert_allclose(scale * gne.multipliers, [0.5 * (_C.sum() - 1.0)], rtol=1e-9)
        assert gne.active.tolist() == [True], scale


def test_a_row_is_active_by_its_own_slack_not_the_largest_b():
    # row 1 is far from binding (b = 5e8); row 2 has slack 4.98, in a scale of its own
    rows = [[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]
    by_hand = _C - 0.5 * (_C.sum() - 1.0)
    cons = ns.LinearConstraints(rows, [1.0, 5e8, by_hand[1] + 4.98])
    gne = ns.generalized_nash_equilibrium(_SEPARABLE, cons)
    np.testing.assert_allclose(gne.x, by_hand, atol=1e-10)
    assert gne.active.tolist() == [True, False, False]  # (row 2 was marked active)


def test_a_zero_row_is_refused_by_name():
    with pytest.raises(InputError, match=r"constraints: row\(s\) \[1\] of A are zero"):
        ns.LinearConstraints([[1.0, 1.0], [0.0, 0.0]], [1.0, 2.0])


def test_the_gne_of_a_game_monotone_near_its_equilibrium_but_not_at_zero():
    # P_i = x_i³ - x_i - 6 + 0.1 x_j: H = diag(3 x_i² - 1) + coupling, not monotone at x = 0
    # but monotone near the equilibrium (x_i near 2); the constraint x_0 + x_1 <= 3 binds
    def cost(i):
        def f(x):
            return x[i] ** 4 / 4 - x[i] ** 2 / 2 - 6 * x[i] + 0.1 * x[i] * x[1 - i]

        return f

    game = ns.Game([cost(0), cost(1)], dims=[1, 1])
    constraints = ns.LinearConstraints([[1.0, 1.0]], [3.0])
    gne = ns.generalized_nash_equilibrium(game, constraints)
    np.testing.assert_allclose(gne.x, [1.5, 1.5], atol=1e-10)  # (symmetric, on the line)
    p = 1.5**3 - 1.5 - 6 + 0.15
    np.testing.assert_allclose(gne.multipliers, [-p], rtol=1e-10)  # (P + λ = 0)
