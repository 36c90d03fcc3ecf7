"""Mixed-order players (``plants=``): first-order players ``x_i' = u_i`` beside double
integrators, against closed-loop matrices written by hand in this file.

The game is quadratic with one coordinate per player, ``P(x) = A x + c``; players 0 and 2
are double integrators and player 1 a single integrator, whose law keeps the gradient term
alone (``u_1 = -k1 ∂f_1/∂x_1(ξ_1)``, ref. [Y]). Each hand matrix is the linear closed loop
in deviations from the rest point, on the reduced state ``(x, v of the second-order
players, the estimators)`` in an order of its own; the eigenvalues do not depend on it.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.sparse.csgraph import connected_components

import nashseek as ns
import user_plant
from nashseek.core.closed_loop import closed_loop
from nashseek.core.sampled import period_spectral_radius
from nashseek.errors import InputError

A = np.array([[2.0, 0.5, 0.0], [0.3, 1.5, 0.4], [0.0, 0.2, 1.8]])
C = np.array([1.0, -1.0, 0.5])
X_STAR = np.linalg.solve(A, -C)  # the Nash equilibrium, P(x*) = 0
MIXED = ["double", "single", "double"]
X0 = [0.5, 0.0, -0.5]


@pytest.fixture(scope="module")
def game():
    return ns.QuadraticGame(A, C, dims=[1, 1, 1])


@pytest.fixture(scope="module")
def path():
    return ns.Graph.path(3)


# -- the hand-written closed loops ------------------------------------------------------


def _indices(kinds, names):
    """Reduced-state indices: ``x``, ``v`` of the second-order players, per-player states."""
    idx, k = {}, 0
    for i in range(len(kinds)):
        idx["x", i] = k
        k += 1
    for i, kind in enumerate(kinds):
        if kind != "single":
            idx["v", i] = k
            k += 1
    for name in names:
        for i in range(len(kinds)):
            idx[name, i] = k
            k += 1
    return idx, k


def _plant_rows(M, idx, kinds, U, damping):
    """``x_i' = v_i``, ``v_i' = u_i`` (less ``c v_i`` if damped), or ``x_i' = u_i``."""
    for i, kind in enumerate(kinds):
        if kind == "single":
            M[idx["x", i]] = U[i]
            continue
        M[idx["x", i], idx["v", i]] = 1.0
        M[idx["v", i]] = U[i]
        if kind == "damped":
            M[idx["v", i], idx["v", i]] -= damping


def observer_matrix(kinds, k1, k2, k3, damping=0.0):
    """(d2)-(d3): ``u_i = -k1 ((A x)_i + w_i v̄_i)``, ``x̄_i' = -k2 (x̄_i - x_i) + v̄_i``,
    ``v̄_i' = -k3 (x̄_i - x_i) + u_i``; ``w_i = 0`` for a first-order player."""
    N = len(kinds)
    idx, D = _indices(kinds, ("xbar", "vbar"))
    M, U = np.zeros((D, D)), np.zeros((N, D))
    for i in range(N):
        for j in range(N):
            U[i, idx["x", j]] -= k1 * A[i, j]
        if kinds[i] != "single":
            U[i, idx["vbar", i]] -= k1
    _plant_rows(M, idx, kinds, U, damping)
    for i in range(N):
        xb, vb, x = idx["xbar", i], idx["vbar", i], idx["x", i]
        M[xb, xb], M[xb, x], M[xb, vb] = -k2, k2, 1.0
        M[vb] = U[i]
        M[vb, xb] -= k3
        M[vb, x] += k3
    return M


def distributed_filter_matrix(kinds, adjacency, k1, k2, k3):
    """(Y1)-(Y3): ``u_i = -k1 (Σ_c A_ic z_ic + w_i y_i)``, ``y_i = -x̂_i + k2 x_i``,
    ``x̂_i' = -k2 x̂_i + k2² x_i``, ``z_ic' = -k3 (Σ_j a_ij (z_ic - z_jc) + a_ic (z_ic - x_c))``."""
    N = len(kinds)
    idx, D0 = _indices(kinds, ("xhat",))
    z = {(i, c): D0 + i * N + c for i in range(N) for c in range(N)}
    D = D0 + N * N
    M, U = np.zeros((D, D)), np.zeros((N, D))
    for i in range(N):
        for c in range(N):
            U[i, z[i, c]] -= k1 * A[i, c]
        if kinds[i] != "single":
            U[i, idx["xhat", i]] += k1
            U[i, idx["x", i]] -= k1 * k2
    _plant_rows(M, idx, kinds, U, 0.0)
    for i in range(N):
        M[idx["xhat", i], idx["xhat", i]] = -k2
        M[idx["xhat", i], idx["x", i]] = k2**2
        for c in range(N):
            for j in range(N):
                M[z[i, c], z[i, c]] -= k3 * adjacency[i, j]
                M[z[i, c], z[j, c]] += k3 * adjacency[i, j]
            M[z[i, c], z[i, c]] -= k3 * adjacency[i, c]
            M[z[i, c], idx["x", c]] += k3 * adjacency[i, c]
    return M


def hand_eigenvalues(M):
    """The eigenvalues of ``M``, block by block of its block-triangular form (a first-order
    player's observer repeats the others' error poles behind a coupling, a Jordan block
    that a dense eigen-solve of the whole matrix resolves to only ~1e-8)."""
    count, labels = connected_components(M != 0, directed=True, connection="strong")
    return np.concatenate(
        [np.linalg.eigvals(M[np.ix_(labels == b, labels == b)]) for b in range(count)]
    )


def assert_same_spectrum(computed, M, tol=1e-9):
    expected = hand_eigenvalues(M)
    assert computed.shape == expected.shape
    for a, b in ((computed, expected), (expected, computed)):
        assert max(np.min(np.abs(b - lam)) for lam in a) < tol


# -- (a) the linearisation --------------------------------------------------------------


def test_observer_linearisation_is_the_hand_written_loop(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    M = observer_matrix(MIXED, 2.0, 3.0, 4.0)
    assert_same_spectrum(ns.analysis.eigenvalues(game, law, plants=MIXED), M)
    alpha = ns.analysis.spectral_abscissa(game, law, plants=MIXED)
    assert abs(alpha - hand_eigenvalues(M).real.max()) < 1e-9
    # the mixed loop differs from the all-double one (whose rate is k1/2 = 1)
    assert abs(alpha - ns.analysis.spectral_abscissa(game, law)) > 1e-3
    lin = ns.analysis.linearize(game, law, plants=MIXED)
    assert lin.n_free == lin.size - 1 == M.shape[0]  # v_1 is no state


def test_distributed_filter_linearisation_is_the_hand_written_loop(game, path):
    law = ns.distributed_filter_based(k1=3.0, k2=10.0, k3=20.0)
    M = distributed_filter_matrix(MIXED, np.asarray(path.adjacency), 3.0, 10.0, 20.0)
    assert_same_spectrum(ns.analysis.eigenvalues(game, law, path, plants=MIXED), M)
    alpha = ns.analysis.spectral_abscissa(game, law, path, plants=MIXED)
    assert abs(alpha - hand_eigenvalues(M).real.max()) < 1e-9


def test_structured_spectrum_is_for_double_integrators_only(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    dense = ns.analysis.eigenvalues(game, law, plants=MIXED, method="dense")
    assert_same_spectrum(ns.analysis.eigenvalues(game, law, plants=MIXED), observer_matrix(
        MIXED, 2.0, 3.0, 4.0))  # fmt: skip
    assert dense.size == 11
    with pytest.raises(InputError, match="double integrator"):
        ns.analysis.eigenvalues(game, law, plants=MIXED, method="structured")


# -- (b) convergence to the Nash equilibrium --------------------------------------------

LAWS = {
    "observer": (lambda: ns.observer_based(k1=2.0, k2=3.0, k3=4.0), False),
    "filter": (lambda: ns.filter_based(k1=2.0, k2=5.0), False),
    "distributed_observer": (
        lambda: ns.distributed_observer_based(k1=2.0, k2=3.0, k3=4.0, k4=20.0),
        True,
    ),
    "distributed_filter": (lambda: ns.distributed_filter_based(k1=3.0, k2=10.0, k3=20.0), True),
}


@pytest.mark.parametrize(
    "name",
    # (the observer law's run in the fast tier; every law's mixed-order spectrum is checked
    # against a hand-written matrix in the linearisation tests, and the mixed observer loop
    # converges in test_simulate_batch_takes_plants)
    [n if n == "observer" else pytest.param(n, marks=pytest.mark.slow) for n in sorted(LAWS)],
)
def test_mixed_players_converge_at_the_rate_of_the_abscissa(game, path, name):
    make, distributed = LAWS[name]
    law, graph = make(), path if LAWS[name][1] else None
    alpha = ns.analysis.spectral_abscissa(game, law, graph, plants=MIXED)
    assert alpha < 0
    # (x and v are all it reads: save="plant" compiles a smaller program)
    result = ns.simulate(game, law, X0, 14.0, graph=graph, plants=MIXED, n_points=281,
                         save="plant")  # fmt: skip
    assert result.plants == tuple(MIXED)
    assert np.all(result.v[:, 1] == 0.0)  # the first-order player has no velocity
    d = np.linalg.norm(result.x - X_STAR, axis=1)
    late = result.t >= 4.0
    slope = np.polyfit(result.t[late], np.log(d[late]), 1)[0]
    assert slope == pytest.approx(alpha, rel=0.1)
    assert d[-1] < 5 * d[0] * np.exp(0.9 * alpha * 14.0)


# -- (c) sampled data -------------------------------------------------------------------


def observer_period_map(kinds, k1, k2, k3, Ts):
    """One period of sampled-data control, by hand: at the sample the input
    ``u = -k1 (A x + w v̄)`` and the positions are held; over the period the plant and the
    observer ``x̄' = -k2 (x̄ - x_k) + v̄``, ``v̄' = -k3 (x̄ - x_k) + u_k`` move exactly
    (``expm`` of the continuous matrix augmented with the held ``(x_k, u_k)``)."""
    N = len(kinds)
    idx, D = _indices(kinds, ("xbar", "vbar"))
    F = np.zeros((D + 2 * N, D + 2 * N))  # the state, then the held x_k, then the held u_k
    xk, uk = D, D + N
    for i, kind in enumerate(kinds):
        if kind == "single":
            F[idx["x", i], uk + i] = 1.0
        else:
            F[idx["x", i], idx["v", i]] = 1.0
            F[idx["v", i], uk + i] = 1.0
        xb, vb = idx["xbar", i], idx["vbar", i]
        F[xb, xb], F[xb, xk + i], F[xb, vb] = -k2, k2, 1.0
        F[vb, xb], F[vb, xk + i], F[vb, uk + i] = -k3, k3, 1.0
    hold = np.zeros((D + 2 * N, D))  # the augmented state at the sample, from the state
    hold[:D] = np.eye(D)
    for i in range(N):
        hold[xk + i, idx["x", i]] = 1.0
        for j in range(N):
            hold[uk + i, idx["x", j]] = -k1 * A[i, j]
        if kinds[i] != "single":
            hold[uk + i, idx["vbar", i]] = -k1
    return (scipy.linalg.expm(F * Ts) @ hold)[:D]


def test_sampled_mixed_players_against_the_hand_period_map(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    bound = ns.analysis.max_sample_period(game, law, plants=MIXED)
    rho = [
        np.max(np.abs(np.linalg.eigvals(observer_period_map(MIXED, 2.0, 3.0, 4.0, Ts))))
        for Ts in (0.3, 0.99 * bound.period, bound.period, 1.01 * bound.period)
    ]
    loop = closed_loop(game, law, plants=MIXED)
    assert period_spectral_radius(loop, loop.rest_state(), 0.3) == pytest.approx(rho[0], abs=1e-9)
    assert rho[1] < 1 < rho[3] and rho[2] == pytest.approx(1.0, abs=1e-5)
    result = ns.simulate(game, law, X0, 12.0, plants=MIXED, sample_period=0.3, n_points=41)
    assert np.linalg.norm(result.final_x - X_STAR) < 1e-3
    assert result.stats["plants"] == MIXED


# -- (d) all double integrators: the paper's loop, bit for bit --------------------------


def test_all_double_plants_run_the_paper_loop_exactly(game):
    law = ns.filter_based(k1=2.0, k2=5.0)
    plain = ns.simulate(game, law, X0, 3.0, n_points=31)
    assert plain.plants == ("double",) * 3 and "plants" not in plain.stats
    for plants in (["double"] * 3, ("double", ns.DoubleIntegrator(), "double"),
                   ns.DoubleIntegrator()):  # fmt: skip
        assert type(closed_loop(game, law, plants=plants).plant) is ns.DoubleIntegrator
    again = ns.simulate(game, law, X0, 3.0, n_points=31, plants=["double"] * 3)
    assert np.array_equal(plain.x, again.x) and np.array_equal(plain.v, again.v)
    assert np.array_equal(plain.u, again.u)


@pytest.mark.slow
def test_simulate_batch_takes_plants(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    batch = ns.simulate_batch(game, law, [X0, [0.0, 0.0, 0.0]], 12.0, plants=MIXED, n_points=5)
    assert np.all(batch.v[:, :, 1] == 0.0)
    assert np.linalg.norm(batch.final_x - X_STAR, axis=1).max() < 1e-3
    assert batch.plants == tuple(MIXED)


# -- a plant of a user's own ------------------------------------------------------------


def test_a_users_own_plant_has_the_hand_written_spectrum(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    damped = user_plant.DampedDoubleIntegrator(0.7)
    kinds = ["damped", "single", "damped"]
    plants = [damped, "single", damped]
    M = observer_matrix(kinds, 2.0, 3.0, 4.0, damping=0.7)
    alpha = ns.analysis.spectral_abscissa(game, law, plants=plants)
    assert abs(alpha - hand_eigenvalues(M).real.max()) < 1e-9
    assert_same_spectrum(ns.analysis.eigenvalues(game, law, plants=plants), M)
    # one plant for every player, with its damping as a leaf
    everyone = ns.analysis.spectral_abscissa(game, law, plants=damped)
    M_all = observer_matrix(["damped"] * 3, 2.0, 3.0, 4.0, damping=0.7)
    assert abs(everyone - hand_eigenvalues(M_all).real.max()) < 1e-9


@pytest.mark.slow  # two runs (continuous, sampled) of their own programs; the fast tier runs
# the user's plant through the linearisation above and mixed plants in the other tests
def test_a_users_own_plant_runs_continuous_and_sampled(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    damped = user_plant.DampedDoubleIntegrator(0.7)
    plants = [damped, "single", damped]
    result = ns.simulate(game, law, X0, 12.0, plants=plants, n_points=25)
    assert result.plants == ("DampedDoubleIntegrator", "single", "DampedDoubleIntegrator")
    assert np.linalg.norm(result.final_x - X_STAR) < 1e-3
    sampled = ns.simulate(game, law, X0, 12.0, plants=plants, sample_period=0.2, n_points=13)
    assert np.linalg.norm(sampled.final_x - X_STAR) < 1e-3


# -- (e) bad input ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("plants", "match"),
    [
        (["double", "single"], "plants has 2 entries but the game has 3 players"),
        (["double", "single", "double", "single", "double"], "plants has 5 entries"),
        (
            ["double", "triple", "double"],
            r"plants\[1\] = 'triple' is not a known plant.*"
            r"\['double', 'pendulum', 'single', 'two_link_arm'\]",
        ),  # fmt: skip
        (["double", 2, "double"], r"plants\[1\] must be a plant name"),
        (3, "plants must be None, an ns.AbstractPlant, or a list"),
        ({"a": 1}, "plants must be None"),
        ("quadruple", r"plants\[0\] = 'quadruple' is not a known plant"),
    ],
)
def test_bad_plants_are_refused_naming_plants(game, plants, match):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    for call in (
        lambda: ns.simulate(game, law, X0, 1.0, plants=plants),
        lambda: ns.analysis.spectral_abscissa(game, law, plants=plants),
        lambda: ns.analysis.max_sample_period(game, law, plants=plants),
        lambda: ns.simulate_batch(game, law, [X0], 1.0, plants=plants),
    ):
        with pytest.raises(InputError, match=match):
            call()


def test_other_refusals(game):
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    with pytest.raises(InputError, match=r"v0: the plants of player\(s\) \[1\] have no velocity"):
        ns.simulate(game, law, X0, 1.0, plants=MIXED, v0=[0.0, 1.0, 0.0])
    # a batch checks every member (it checked member 0 alone, and reported v = 1 throughout)
    v0s = [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    with pytest.raises(InputError, match=r"v0s\[1\]: the plants of player\(s\) \[1\] have no"):
        ns.simulate_batch(game, law, [X0, X0], 1.0, plants=MIXED, v0s=v0s, n_points=5)
    built = closed_loop(game, law, plants=MIXED).plant
    two = ns.QuadraticGame(np.eye(2), np.ones(2), dims=[1, 1])
    with pytest.raises(InputError, match="plants was built for 3 players"):
        closed_loop(two, law, plants=built)
    with pytest.raises(TypeError):
        ns.AbstractPlant()  # abstract: __call__ must be implemented


def test_a_plant_without_an_exact_step_runs_in_sampled_data_by_its_default_form(game):
    # the same damped plant with and without its exact zero-order hold (user_plant.py): the
    # default form (Runge-Kutta substeps with u held) gives the exact step's run to 1e-9,
    # and the period map's analysis of both agrees
    law = ns.observer_based(k1=2.0, k2=3.0, k3=4.0)
    exact = [user_plant.DampedDoubleIntegrator(0.5), "single", "double"]
    default = [user_plant.DampedNoStep(0.5), "single", "double"]
    runs = [ns.simulate(game, law, X0, 4.0, plants=p, sample_period=0.1, n_points=41)
            for p in (exact, default)]  # fmt: skip
    np.testing.assert_allclose(runs[1].x, runs[0].x, atol=1e-9)
    np.testing.assert_allclose(runs[1].v, runs[0].v, atol=1e-9)
    assert not user_plant.DampedNoStep(0.5).has_step
    periods = [ns.analysis.max_sample_period(game, law, plants=p, longest=2.0).period
               for p in (exact, default)]  # fmt: skip
    np.testing.assert_allclose(periods[1], periods[0], rtol=1e-6)
