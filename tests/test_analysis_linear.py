"""Linearisation and spectrum of the closed loop (``ns.analysis.linear``).

Independent references used here:

- a central finite-difference Jacobian of the closed-loop vector field;
- the closed-loop matrix of each law built by hand from the paper's equations
  (d2)-(d3), (eq1)-(eq3), (dd2)-(dd3), (Y1)-(Y3) for a quadratic game
  ``P(x) = A x + c``, whose eigenvalues NumPy computes;
- the decay (or growth) rate of simulated trajectories.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from scipy.optimize import linear_sum_assignment

import _reference as ref
import nashseek as ns


# -- helpers --------------------------------------------------------------------
def assert_same_spectrum(a, b, rtol):
    """Eigenvalue multisets agree after an optimal one-to-one matching."""
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    scale = max(1.0, float(np.abs(a).max()))
    worst = float(cost[r, c].max())
    assert worst <= rtol * scale, f"eigenvalues differ by {worst:.3g} (scale {scale:.3g})"


def hand_matrix(game: ns.QuadraticGame, law: ns.SeekingLaw, graph=None) -> np.ndarray:
    """The closed-loop matrix in state coordinates, from the paper's equations.

    State order (x, v, estimator states); eigenvalues do not depend on it.
    With P(x) = A x + c the loop is affine, so this is its exact Jacobian.
    """
    A = np.asarray(game.A)
    n, N = game.n, game.n_players
    g = law.gains()
    k1 = g["k1"]
    I, Z = np.eye(n), np.zeros((n, n))
    kind = law.kind
    owner = np.repeat(np.arange(N), game.dims)
    if kind.startswith("distributed"):
        kc = g["k4"] if kind == "distributed_observer" else g["k3"]
        Adj = np.asarray(graph.adjacency)
        nz = N * n
        # ∂f_i/∂x_i(z_i) = A[block i, :] z_i + c_i  (dd2), (Y1)
        Grad = np.zeros((n, nz))
        for r in range(n):
            i = owner[r]
            Grad[r, i * n : (i + 1) * n] = A[r, :]
        # (dd3) / (Y2): ż_ij = -k (Σ_k a_ik (z_ij - z_kj) + a_ij (z_ij - x_j))
        Zz = np.zeros((nz, nz))
        Zx = np.zeros((nz, n))
        for i in range(N):
            for j in range(n):
                row = i * n + j
                for k in range(N):
                    Zz[row, row] -= kc * Adj[i, k]
                    Zz[row, k * n + j] += kc * Adj[i, k]
                Zz[row, row] -= kc * Adj[i, owner[j]]
                Zx[row, j] += kc * Adj[i, owner[j]]
        grad_x, grad_z = np.zeros((n, n)), Grad
    else:
        grad_x, grad_z, nz = A, np.zeros((n, 0)), 0
        Zz, Zx = np.zeros((0, 0)), np.zeros((0, n))
    Ozn = np.zeros((nz, n))
    if kind in ("observer", "distributed_observer"):
        k2, k3 = g["k2"], g["k3"]
        # u = -k1 (grad + v̄);  x̄' = -k2 (x̄ - x) + v̄;  v̄' = -k3 (x̄ - x) + u
        #           x            v   z              x̄        v̄
        rows = [
            [Z, I, np.zeros((n, nz)), Z, Z],
            [-k1 * grad_x, Z, -k1 * grad_z, Z, -k1 * I],
            [Zx, Ozn, Zz, Ozn, Ozn],
            [k2 * I, Z, np.zeros((n, nz)), -k2 * I, I],
            [k3 * I - k1 * grad_x, Z, -k1 * grad_z, -k3 * I, -k1 * I],
        ]
    elif kind in ("filter", "distributed_filter"):
        k2 = g["k2"]
        # y = -x̂ + k2 x;  u = -k1 (grad + y);  x̂' = -k2 x̂ + k2² x
        rows = [
            [Z, I, np.zeros((n, nz)), Z],
            [-k1 * (grad_x + k2 * I), Z, -k1 * grad_z, k1 * I],
            [Zx, Ozn, Zz, Ozn],
            [k2**2 * I, Z, np.zeros((n, nz)), -k2 * I],
        ]
    elif kind == "velocity_feedback":
        rows = [[Z, I], [-k1 * A, -k1 * I]]
    else:  # pragma: no cover
        raise AssertionError(kind)
    return np.block(rows)


def fd_jacobian(game, law, graph=None, x_star=None, step=1e-4) -> np.ndarray:
    """Central differences of the closed-loop field at its rest point."""
    loop = ns.closed_loop(game, law, graph)
    x_star = ns.nash_equilibrium(game) if x_star is None else x_star
    flat, unravel = ravel_pytree(loop.equilibrium_state(x_star))
    f = jax.jit(lambda s: ravel_pytree(loop(0.0, unravel(s)))[0])
    flat = np.asarray(flat)
    D = flat.size
    J = np.empty((D, D))
    for j in range(D):
        e = np.zeros(D)
        e[j] = step
        J[:, j] = (np.asarray(f(flat + e)) - np.asarray(f(flat - e))) / (2 * step)
    return J


# -- fixtures: few distinct structures (each costs a JIT compile) ---------------
@pytest.fixture(scope="module")
def g3():
    return ns.games.random_quadratic_game([1, 1, 1], seed=1)


@pytest.fixture(scope="module")
def gvec():
    return ns.games.random_quadratic_game([2, 1], seed=2)


@pytest.fixture(scope="module")
def paper():
    game = ns.games.connectivity_game()
    return game, ns.Graph.ring(5), ns.nash_equilibrium(game)


@pytest.fixture(scope="module")
def paper_quadratic():
    # the paper's game as P(x) = A x + c, A written out from the costs by hand
    return ns.QuadraticGame(ref.paper_H(), np.zeros(10), dims=[2] * 5)


CENTRAL = {
    "velocity_feedback": lambda: ns.velocity_feedback(k1=2.5),
    "observer": lambda: ns.observer_based(k1=3.0, k2=8.0, k3=15.0),
    "filter": lambda: ns.filter_based(k1=3.0, k2=20.0),
}
DISTRIBUTED = {
    "distributed_observer": lambda: ns.distributed_observer_based(
        k1=2.0, k2=7.0, k3=11.0, k4=40.0
    ),
    "distributed_filter": lambda: ns.distributed_filter_based(k1=2.0, k2=8.0, k3=30.0),
}


# -- the Jacobian ---------------------------------------------------------------
# The loops of quadratic games are affine, so central differences are exact
# up to rounding: |F| ~ gain·|s| ~ 1e2 and step 1e-4 give errors ~1e-16·1e2/1e-4
# ~ 1e-10. 1e-7 absolute is far below any entry that could be wrong (gains ~1).
FD_ATOL = 1e-7


@pytest.mark.parametrize("kind", list(CENTRAL) + list(DISTRIBUTED))
def test_matrix_is_the_jacobian_of_the_field(kind, g3, gvec, g4, graph4):
    if kind in CENTRAL:
        law, graph = CENTRAL[kind](), None
        games = [g3, gvec] if kind == "filter" else [g3]
    else:
        law, graph, games = DISTRIBUTED[kind](), graph4, [g4]
    for game in games:
        lin = ns.analysis.linearize(game, law, graph)
        J = lin.matrix()
        assert J.shape == (lin.size, lin.size)
        assert len(lin.labels) == lin.size
        np.testing.assert_allclose(J, fd_jacobian(game, law, graph), rtol=0, atol=FD_ATOL)
        # and its spectrum is that of the matrix written from the paper's equations
        # (1e-8: eigenvalues of matrices with entries <~1e3, well separated)
        assert_same_spectrum(
            np.linalg.eigvals(J), np.linalg.eigvals(hand_matrix(game, law, graph)), rtol=1e-8
        )


def test_jacobian_of_nonquadratic_game_matches_finite_differences():
    import jax.numpy as jnp

    def f1(x):
        return x[0] ** 2 + 0.8 * x[0] * x[1] + 1.5 * jnp.log(jnp.cosh(x[0] - 0.3))

    def f2(x):
        return x[1] ** 2 - 0.3 * x[0] * x[1] + (x[1] + 0.2) ** 4 / 4

    game = ns.Game([f1, f2])
    x_star = ns.nash_equilibrium(game)
    law = ns.observer_based(k1=3.0, k2=8.0, k3=15.0)
    J = ns.analysis.linearize(game, law, at=x_star).matrix()
    # nonlinear field: central differences have truncation error
    # O(step² |F'''|) ~ 1e-8 with step 1e-4 and third derivatives ~ k1·6
    np.testing.assert_allclose(J, fd_jacobian(game, law, x_star=x_star), rtol=0, atol=1e-6)
    # at x*, the x-block of v' is -k1 H(x*), H by hand (see the costs)
    x1, x2 = x_star
    H = np.array([[2 + 1.5 / np.cosh(x1 - 0.3) ** 2, 0.8], [-0.3, 2 + 3 * (x2 + 0.2) ** 2]])
    np.testing.assert_allclose(J[2:4, 0:2], -3.0 * H, rtol=1e-12)


@pytest.mark.parametrize("kind", list(CENTRAL) + list(DISTRIBUTED))
def test_error_coordinates_are_similar(kind, g3, g4, graph4):
    if kind in CENTRAL:
        game, law, graph = g3, CENTRAL[kind](), None
    else:
        game, law, graph = g4, DISTRIBUTED[kind](), graph4
    lin = ns.analysis.linearize(game, law, graph)
    Js, Je = lin.matrix(), lin.matrix(coordinates="errors")
    assert not np.allclose(Js, Je) or kind == "velocity_feedback"  # really a change
    # similar matrices: same eigenvalues (1e-8: dense eig of small well-conditioned
    # matrices, ~1e-13 observed; far below any real spectral change)
    assert_same_spectrum(np.linalg.eigvals(Js), np.linalg.eigvals(Je), rtol=1e-8)
    # and matvec is J @ dv in the error coordinates
    dv = np.random.default_rng(0).normal(size=lin.size)
    np.testing.assert_allclose(lin.matvec(dv), Je @ dv, rtol=1e-12, atol=1e-12)


# -- eigenvalues ----------------------------------------------------------------
@pytest.mark.parametrize("kind", list(CENTRAL))
def test_structured_spectrum_equals_dense(kind, g3, gvec):
    law = CENTRAL[kind]()
    for game in (g3, gvec):
        structured = ns.analysis.eigenvalues(game, law, method="structured")
        dense = ns.analysis.eigenvalues(game, law, method="dense")
        auto = ns.analysis.eigenvalues(game, law)
        hand = np.linalg.eigvals(hand_matrix(game, law))
        assert structured.size == ns.analysis.linearize(game, law).size
        assert_same_spectrum(structured, dense, rtol=1e-8)
        assert_same_spectrum(structured, hand, rtol=1e-8)
        np.testing.assert_array_equal(auto, structured)  # auto picks structured


def test_observer_spectrum_contains_observer_poles(g3, gvec):
    k2, k3 = 8.0, 15.0  # s² + 8 s + 15 = (s + 3)(s + 5)
    law = ns.observer_based(k1=3.0, k2=k2, k3=k3)
    poles = np.roots([1.0, k2, k3])
    np.testing.assert_allclose(np.sort(poles.real), [-5.0, -3.0], rtol=1e-14)
    for game in (g3, gvec):
        ev = ns.analysis.eigenvalues(game, law, method="structured")
        for p in poles:  # each pole once per action coordinate (the error dynamics)
            assert np.sum(np.abs(ev - p) < 1e-9) >= game.n
        # remaining 2n eigenvalues: roots of s² + k1 s + k1 μ over μ ∈ eig(A)
        plant = np.concatenate(
            [np.roots([1.0, 3.0, 3.0 * mu]) for mu in np.linalg.eigvals(game.A)]
        )
        assert_same_spectrum(ev, np.concatenate([plant, np.repeat(poles, game.n)]), 1e-10)


@pytest.mark.parametrize("kind", list(DISTRIBUTED))
def test_distributed_dense_and_arnoldi(kind, g4, graph4):
    law = DISTRIBUTED[kind]()
    dense = ns.analysis.eigenvalues(g4, law, graph4, method="dense")
    hand = np.linalg.eigvals(hand_matrix(g4, law, graph4))
    assert_same_spectrum(dense, hand, rtol=1e-8)
    arnoldi = ns.analysis.eigenvalues(g4, law, graph4, method="arnoldi", k=4)
    assert arnoldi.size == 4
    # ARPACK's default tolerance is machine precision; 1e-8 relative to the
    # spectral radius allows for its Ritz-value error on a non-normal matrix.
    scale = np.abs(hand).max()
    assert abs(arnoldi.real.max() - hand.real.max()) <= 1e-8 * scale
    with pytest.raises(ns.errors.InputError, match="structured"):
        ns.analysis.eigenvalues(g4, law, graph4, method="structured")


def test_arnoldi_on_paper_game(paper, paper_quadratic):
    game, ring, x_star = paper
    law = ns.distributed_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=200.0)
    hand = np.linalg.eigvals(hand_matrix(paper_quadratic, law, ring))
    a = ns.analysis.eigenvalues(game, law, ring, method="arnoldi", at=x_star)
    d = ns.analysis.eigenvalues(game, law, ring, method="dense", at=x_star)
    assert d.size == hand.size == 90
    assert_same_spectrum(d, hand, rtol=1e-8)
    assert abs(a.real.max() - hand.real.max()) <= 1e-8 * np.abs(hand).max()


def test_bad_method_and_coordinates(g3):
    law = CENTRAL["observer"]()
    with pytest.raises(ns.errors.InputError, match="method"):
        ns.analysis.eigenvalues(g3, law, method="qr")
    with pytest.raises(ns.errors.InputError, match="coordinates"):
        ns.analysis.linearize(g3, law).matrix(coordinates="polar")


# -- stability and rates ----------------------------------------------------------
@pytest.mark.parametrize("kind", list(CENTRAL) + list(DISTRIBUTED))
def test_is_stable_and_rate_are_consistent(kind, g3, g4, graph4):
    if kind in CENTRAL:
        game, law, graph = g3, CENTRAL[kind](), None
    else:
        game, law, graph = g4, DISTRIBUTED[kind](), graph4
    alpha = ns.analysis.spectral_abscissa(game, law, graph)
    hand = np.linalg.eigvals(hand_matrix(game, law, graph)).real.max()
    np.testing.assert_allclose(alpha, hand, rtol=1e-8)
    assert ns.analysis.is_stable(game, law, graph) == (alpha < 0)
    assert ns.analysis.convergence_rate(game, law, graph) == -alpha


def fitted_log_slope(t, e, window, growing=False):
    """Least-squares slope of log of the envelope of e(t) over a time window.

    e oscillates (complex modes), so the envelope is the running maximum from
    the right (decay) or from the left (growth); it has the same exponential
    rate as e.
    """
    env = np.maximum.accumulate(e) if growing else np.maximum.accumulate(e[::-1])[::-1]
    sel = (t >= window[0]) & (t <= window[1])
    return float(np.polyfit(t[sel], np.log(env[sel]), 1)[0])


# Same t1 for both paper-game runs so that they share one compiled solve.
PAPER_T1 = 14.0


@pytest.fixture(scope="module")
def decay_cases(g3, gvec, g4, graph4, paper):
    pg, ring, _ = paper
    return {
        "observer": (g3, ns.observer_based(k1=3.0, k2=8.0, k3=15.0), None),
        "filter": (gvec, ns.filter_based(k1=3.0, k2=20.0), None),
        "distributed_observer": (
            pg,
            ns.distributed_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=200.0),
            ring,
        ),
        "distributed_filter": (g4, ns.distributed_filter_based(k1=2.0, k2=8.0, k3=30.0), graph4),
    }


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize(
    "kind",
    # (two laws in the fast tier, a centralized one and a distributed one whose program the
    # unstable-gain test shares; every law's matrix is checked against the field's Jacobian
    # in test_matrix_is_the_jacobian_of_the_field)
    [
        "observer",
        pytest.param("filter", marks=pytest.mark.slow),
        "distributed_observer",
        pytest.param("distributed_filter", marks=pytest.mark.slow),
    ],
)
def test_spectral_abscissa_predicts_simulated_decay(kind, decay_cases):
    game, law, graph = decay_cases[kind]
    x_star = ns.nash_equilibrium(game)
    alpha = ns.analysis.spectral_abscissa(game, law, graph, at=x_star)
    assert -3.0 < alpha < -0.2  # moderate rates: not stiff, not too slow
    # run for about 20 time constants; the paper game uses PAPER_T1 (20.2/|α|)
    t1 = PAPER_T1 if game is decay_cases["distributed_observer"][0] else 20.0 / -alpha
    x0 = x_star + np.random.default_rng(0).normal(size=game.n)
    # (x alone is read: save="plant" compiles a smaller program; the same as below)
    res = ns.simulate(game, law, x0, t1, graph=graph, n_points=2001, save="plant")
    e = res.distance_to(x_star)
    assert e[-1] < 1e-6 * e[0]
    slope = fitted_log_slope(res.t, e, (0.3 * t1, 0.9 * t1))
    # The late window spans ~12 time constants, where ‖x - x*‖ falls from ~5e-3
    # to 1e-9 - 3e-8 (still above the solver tolerances, atol 1e-10). The dominant mode's share
    # still grows there against modes with Re λ within ~10% of α, which biases
    # the slope by a few percent (observed 0.1-5%); 10% is the stated tolerance.
    assert slope == pytest.approx(alpha, rel=0.10)


def test_unstable_consensus_gain_is_detected_and_grows(paper, paper_quadratic):
    game, ring, x_star = paper
    # on this ring, consensus gains below ~50 are unstable (experiments/paper.py)
    law = ns.distributed_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=5.0)
    alpha = ns.analysis.spectral_abscissa(game, law, ring, at=x_star)
    hand = np.linalg.eigvals(hand_matrix(paper_quadratic, law, ring)).real.max()
    np.testing.assert_allclose(alpha, hand, rtol=1e-8)
    assert alpha > 0
    assert not ns.analysis.is_stable(game, law, ring, at=x_star)
    assert ns.analysis.convergence_rate(game, law, ring, at=x_star) < 0
    # and the default-gain neighbour (k4 = 200) is stable: the verdict depends on k4
    assert ns.analysis.is_stable(game, law.with_gains(k4=200.0), ring, at=x_star)

    x0 = x_star + np.random.default_rng(0).normal(size=game.n)
    try:
        res = ns.simulate(game, law, x0, PAPER_T1, graph=ring, n_points=2001, save="plant")
    except ns.errors.SimulationDivergedError:  # diverging is growing too
        return
    e = res.distance_to(x_star)
    assert e[-1] > 1e3 * e[0]
    growth = fitted_log_slope(res.t, e, (0.4 * PAPER_T1, PAPER_T1), growing=True)
    # same reasoning as the decay test: the window spans ~7 e-folds of the
    # unstable mode (α ≈ 0.83); the next mode has Re λ ≈ 0.62, only 0.74 α, so
    # its share fades slowly and biases the slope (~1% observed); 15% tolerance
    assert growth == pytest.approx(alpha, rel=0.15)
    assert math.isfinite(growth)


@pytest.mark.parametrize("kind", list(CENTRAL) + list(DISTRIBUTED))
def test_labels_follow_the_flat_state(kind, g4, graph4):
    """Label k names the entry that sits at index k of the flat state."""
    law = CENTRAL[kind]() if kind in CENTRAL else DISTRIBUTED[kind]()
    lin = ns.analysis.linearize(g4, law, graph4 if kind in DISTRIBUTED else None)
    # give every entry a distinct value, then read each label's value by name
    leaves, treedef = jax.tree_util.tree_flatten(lin.at)
    counter = iter(range(1, 10**6))
    valued = jax.tree_util.tree_unflatten(
        treedef, [np.vectorize(lambda _: float(next(counter)))(np.asarray(a)) for a in leaves]
    )
    by_name = {"x": valued.x, "v": valued.v, **valued.gradient, **valued.velocity}
    flat = np.asarray(ravel_pytree(valued)[0])
    assert len(lin.labels) == flat.size
    for k, label in enumerate(lin.labels):
        name, idx = label[:-1].split("[")
        index = tuple(int(i) for i in idx.split(","))
        assert by_name[name][index] == flat[k], label
