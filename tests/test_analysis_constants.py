"""The constants m, h, l_i of Assumptions 2-3 (``ns.analysis.game_constants``).

Every expected value is computed here from the definitions with NumPy (or by
hand), never taken from the library:

- m = λ_min((H + Hᵀ)/2), inf over x (Assumption 2 for C¹ pseudo-gradients),
- h = sup_x ‖H(x)‖₂ (Assumption 3),
- l_i = sup_x ‖H_i(x)‖₂, H_i = player i's block row of H (remark after
  Assumption 3; NOTES.md for vector actions).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import _reference as ref
import nashseek as ns

# Paper, Section V: f_i = a1 x_i1² + b1 x_i1 + a2 x_i2² + b2 x_i2 + c_i + ‖x_i - x_p(i)‖²,
# partners p = (3, 3, 1, 2, 4) (1-based). Coefficients copied from the paper.
PAPER_COEFFS = [
    # a1, a2, partner (0-based)
    (1.0, 2.0, 2),
    (3.0, 3.0, 2),
    (5.0, 5.0, 0),
    (6.0, 6.0, 1),
    (8.0, 8.0, 3),
]


def paper_jacobian() -> np.ndarray:
    """H of the paper's game (Section V), written out by hand in _reference."""
    return ref.paper_H()


def constants_of(H: np.ndarray, dims) -> tuple[float, float, np.ndarray]:
    """m, h, l_i of a constant Jacobian, straight from the definitions."""
    m = np.linalg.eigvalsh((H + H.T) / 2).min()
    h = np.linalg.svd(H, compute_uv=False).max()
    offsets = np.concatenate([[0], np.cumsum(dims)])
    l = np.array(
        [
            np.linalg.svd(H[offsets[i] : offsets[i + 1], :], compute_uv=False).max()
            for i in range(len(dims))
        ]
    )
    return float(m), float(h), l


# Tolerance for exact (affine) games: both sides are dense LAPACK results on
# the same matrix, so they agree to rounding (~1e-15 relative); 1e-10 leaves
# room for a different but exact algorithm and still catches any wrong formula.
EXACT_RTOL = 1e-10


@pytest.mark.parametrize(
    ("dims", "seed", "coupling"),
    [((1, 1, 1), 0, 1.0), ((2, 1, 3), 7, 2.0), ((1,) * 6, 11, 0.5), ((3, 2), 4, 3.0)],
)
def test_random_quadratic_game_constants_match_numpy(dims, seed, coupling):
    game = ns.games.random_quadratic_game(dims, seed=seed, coupling=coupling)
    K = ns.analysis.game_constants(game)
    m, h, l = constants_of(np.asarray(game.A), dims)
    assert K.exact is True
    assert K.n_players == len(dims)
    np.testing.assert_allclose(K.m, m, rtol=EXACT_RTOL)
    np.testing.assert_allclose(K.h, h, rtol=EXACT_RTOL)
    np.testing.assert_allclose(K.l, l, rtol=EXACT_RTOL)
    np.testing.assert_allclose(K.l_max, l.max(), rtol=EXACT_RTOL)
    # c = h √N max l_i + 1, the term of Theorems 1-4
    np.testing.assert_allclose(K.coupling, h * math.sqrt(len(dims)) * l.max() + 1, rtol=1e-10)
    # random_quadratic_game promises λ_min((A + Aᵀ)/2) >= monotonicity (= 1)
    assert K.m >= 1.0 - 1e-12
    assert K.is_monotone


def test_hand_built_quadratic_game_closed_form():
    # A = [[2, 1], [-1, 3]] (two scalar players), by hand:
    #   (A + Aᵀ)/2 = diag(2, 3)  -> m = 2
    #   AᵀA = [[5, -1], [-1, 10]] -> h² = (15 + √29)/2
    #   rows: l_1 = ‖(2, 1)‖ = √5, l_2 = ‖(-1, 3)‖ = √10
    game = ns.QuadraticGame([[2.0, 1.0], [-1.0, 3.0]], [1.0, -1.0])
    K = ns.analysis.game_constants(game)
    assert K.exact
    assert isinstance(K.method, str) and "exact" in K.method
    np.testing.assert_allclose(K.m, 2.0, rtol=1e-14)
    np.testing.assert_allclose(K.h, math.sqrt((15 + math.sqrt(29)) / 2), rtol=1e-14)
    np.testing.assert_allclose(K.l, [math.sqrt(5), math.sqrt(10)], rtol=1e-14)
    d = K.to_dict()
    assert d["N"] == 2 and d["exact"] is True
    np.testing.assert_allclose(d["c"], K.h * math.sqrt(2) * math.sqrt(10) + 1, rtol=1e-14)


def test_vector_action_block_rows():
    # Player 0 owns coordinates 0-1, player 1 owns coordinate 2. l_0 is the
    # spectral norm of the 2x3 block row, not of the diagonal block.
    A = np.array([[4.0, 1.0, 2.0], [1.0, 5.0, 0.0], [-2.0, 0.0, 3.0]])
    game = ns.QuadraticGame(A, np.zeros(3), dims=[2, 1])
    K = ns.analysis.game_constants(game)
    np.testing.assert_allclose(K.l[0], np.linalg.norm(A[:2, :], 2), rtol=1e-13)
    np.testing.assert_allclose(K.l[1], math.hypot(2.0, 3.0), rtol=1e-13)
    assert K.n_players == 2


def test_paper_game_is_detected_as_exact():
    game = ns.games.connectivity_game()  # a general Game whose P happens to be affine
    assert not isinstance(game, ns.QuadraticGame)
    K = ns.analysis.game_constants(game)
    assert K.exact is True
    assert "exact" in K.method
    m, h, l = constants_of(paper_jacobian(), [2] * 5)
    np.testing.assert_allclose(K.m, m, rtol=EXACT_RTOL)
    np.testing.assert_allclose(K.h, h, rtol=EXACT_RTOL)
    np.testing.assert_allclose(K.l, l, rtol=EXACT_RTOL)
    # l_i by hand: block row i has [[2a1+2, 0], [0, 2a2+2]] and -2 I, so its
    # singular values are sqrt((2a+2)² + 4).
    l_hand = [math.sqrt((2 * max(a1, a2) + 2) ** 2 + 4) for a1, a2, _ in PAPER_COEFFS]
    np.testing.assert_allclose(K.l, l_hand, rtol=1e-13)
    assert K.n_players == 5


# -- non-quadratic game: estimates over a box ---------------------------------
# f1 = x1² + a x1 x2 + b log cosh(x1), f2 = x2² + d x1 x2 + x2⁴/4, so
# P = (2 x1 + a x2 + b tanh x1, 2 x2 + d x1 + x2³) and, by hand,
# H(x) = [[2 + b sech²(x1), a], [d, 2 + 3 x2²]].
A_, B_, D_ = 0.8, 1.5, -0.3
LO, HI = np.array([-1.0, -0.5]), np.array([1.5, 1.0])


def _nonquadratic_game() -> ns.Game:
    def f1(x):
        return x[0] ** 2 + A_ * x[0] * x[1] + B_ * jnp.log(jnp.cosh(x[0]))

    def f2(x):
        return x[1] ** 2 + D_ * x[0] * x[1] + x[1] ** 4 / 4

    return ns.Game([f1, f2])


@pytest.fixture(scope="module")
def nonquadratic():
    return _nonquadratic_game()


def _hand_H(x1, x2):
    """H on arrays of points (shape (..., 2, 2)), from the formula above."""
    H = np.empty(np.broadcast(x1, x2).shape + (2, 2))
    H[..., 0, 0] = 2 + B_ / np.cosh(x1) ** 2
    H[..., 0, 1] = A_
    H[..., 1, 0] = D_
    H[..., 1, 1] = 2 + 3 * x2**2
    return H


def test_hand_jacobian_matches_game(nonquadratic):
    # guards the brute-force reference below: the hand H is the game's H
    for x in ([0.3, -0.2], [1.2, 0.9]):
        np.testing.assert_allclose(
            np.asarray(nonquadratic.jacobian(np.array(x))), _hand_H(*x), rtol=1e-13
        )


def test_nonquadratic_estimates_match_brute_force_grid(nonquadratic):
    K = ns.analysis.game_constants(nonquadratic, box=(LO, HI), seed=3)
    assert K.exact is False
    assert isinstance(K.method, str) and "box" in K.method
    np.testing.assert_array_equal(K.box[0], LO)
    np.testing.assert_array_equal(K.box[1], HI)

    # dense grid of the box (501 x 301 points, step 0.005), including the
    # corners and x = 0 where the extremes lie
    x1, x2 = np.meshgrid(np.linspace(LO[0], HI[0], 501), np.linspace(LO[1], HI[1], 301))
    H = _hand_H(x1, x2)
    m_grid = np.linalg.eigvalsh((H + np.swapaxes(H, -1, -2)) / 2)[..., 0].min()
    h_grid = np.linalg.norm(H, 2, axis=(-2, -1)).max()
    l_grid = [np.linalg.norm(H[..., i, :], axis=-1).max() for i in range(2)]

    # Closed forms: sym H = [[2 + b sech² x1, s], [s, 2 + 3 x2²]] with s = (a+d)/2;
    # λ_min grows with either diagonal entry (Weyl), so the inf is at x1 = 1.5
    # (largest |x1|) and x2 = 0. l_1 = sqrt((2+b)² + a²) at x1 = 0 and
    # l_2 = sqrt(d² + 25) at x2 = 1.
    s = (A_ + D_) / 2
    p = 2 + B_ / math.cosh(1.5) ** 2
    m_exact = (p + 2) / 2 - math.sqrt(((p - 2) / 2) ** 2 + s**2)
    l_exact = [math.hypot(2 + B_, A_), math.hypot(D_, 5.0)]
    np.testing.assert_allclose(m_grid, m_exact, rtol=1e-12)  # grid contains the minimiser
    np.testing.assert_allclose(l_grid, l_exact, rtol=1e-12)

    # The estimator samples 256 points and refines the best with L-BFGS-B
    # (exact gradients) inside the box; the extremes here are at corners,
    # edges or x = 0, which bounded L-BFGS-B reaches to ~1e-8. The grid has a
    # step of 5e-3, so its own error for a smooth interior extremum is
    # O(step²) ~ 3e-5 relative. 1e-4 covers both and still fails for a
    # sampling-only estimate (random points miss the edge maxima of h and l_2,
    # at x2 = 1, by ~1e-2 relative).
    np.testing.assert_allclose(K.m, m_exact, rtol=1e-4)
    np.testing.assert_allclose(K.h, h_grid, rtol=1e-4)
    np.testing.assert_allclose(K.l, l_exact, rtol=1e-4)
    # Documented one-sidedness: estimates of a sup are values attained in
    # the box, so never above the true sup (likewise m never below the inf).
    assert K.m >= m_exact - 1e-12
    assert np.all(K.l <= np.array(l_exact) + 1e-12)


def test_nonaffine_game_without_box_raises(nonquadratic):
    with pytest.raises(ns.errors.InputError, match="box"):
        ns.analysis.game_constants(nonquadratic)


@pytest.mark.parametrize(
    "box", [(1.0,), (1.0, -1.0), (-np.inf, 1.0), "ab", (np.zeros(3), np.ones(3))]
)
def test_bad_box_raises(nonquadratic, box):
    with pytest.raises(ns.errors.InputError, match="box"):
        ns.analysis.game_constants(nonquadratic, box=box)


def test_not_a_game_raises():
    with pytest.raises(ns.errors.InputError, match="game"):
        ns.analysis.game_constants(np.eye(2))


def test_indefinite_game_reports_nonpositive_m():
    # symmetric part diag(1, -1): Assumption 2 fails
    game = ns.QuadraticGame([[1.0, 0.5], [-0.5, -1.0]], [0.0, 0.0])
    K = ns.analysis.game_constants(game)
    np.testing.assert_allclose(K.m, -1.0, rtol=1e-14)
    assert not K.is_monotone


def test_a_box_where_the_game_is_not_finite_is_refused_not_answered_with_nan(nonquadratic):
    # log cosh overflows past |x| ~ 710: m = h = NaN came back (by hand, H(1e200, .) has
    # x2^2 = 1e400 = inf in it)
    with pytest.raises(ns.errors.InputError, match="box: the Jacobian of the pseudo-gradient"):
        ns.analysis.game_constants(nonquadratic, box=(-1e200, 1e200))
    with pytest.raises(ns.errors.InputError, match="box is too wide"):
        ns.analysis.game_constants(nonquadratic, box=(-1e308, 1e308))
