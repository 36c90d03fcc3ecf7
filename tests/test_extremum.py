"""Games given by values, and velocity-free extremum seeking.

The truths these tests check against are independent of the code under test: the JAX
game's own values and the closed-form ``x* = -A⁻¹ c``, the averaging prediction worked out
on paper (the dithered profile stays ``a · mean_t ‖(sin ω_c t)_c‖`` from ``x*``; the
averaged loop's eigenvalues are the roots of ``s³ + (k1 + ω_l) s² + k1 ω_l s +
k1 ω_l k_g β μ`` per eigenvalue ``μ`` of ``A``, with ``s² + k2 s + k3`` for the observer
error and ``-ω_h`` for the washouts).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import nashseek as ns
from nashseek.domain.values import cost_values
from nashseek.errors import InputError
from nashseek.games import PAPER_X0, connectivity_game
from nashseek.laws import CostNoise

A2 = np.array([[2.0, 0.5], [0.3, 3.0]])
C2 = np.array([1.0, -1.0])


def numpy_costs(A, c, dims):
    """The costs of QuadraticGame(A, c, dims) written again in NumPy, one per player."""
    off = np.concatenate([[0], np.cumsum(dims)])

    def make(i):
        b = slice(off[i], off[i + 1])

        def f(x):
            xi, Aii = x[b], A[b, b]
            return float(0.5 * xi @ Aii @ xi + xi @ (A[b] @ x - Aii @ xi + c[b]))

        return f

    return [make(i) for i in range(len(dims))]


def three_player_game():
    """Players of sizes 2, 1, 1, strongly monotone, with non-symmetric coupling."""
    A = np.array(
        [[3.0, 0.4, 0.5, -0.3], [0.4, 2.5, 0.2, 0.4], [-0.6, 0.3, 2.0, 0.5], [0.2, -0.5, 0.4, 3.5]]
    )
    return ns.QuadraticGame(A, np.array([1.0, -0.5, 0.3, 0.8]), dims=[2, 1, 1])


def ripple_free_prediction(a, frequencies, t0, t1):
    """``a · mean_t ‖sin(ω t)‖`` on a fine grid (the dither's own distance)."""
    t = np.linspace(t0, t1, 400_001)
    return a * np.linalg.norm(np.sin(np.outer(t, frequencies)), axis=1).mean()


#: The saved times of the long runs (the averaged-rate, amplitude and value-game tests): one
#: count, so the runs of one game share a program (t1 and the times' values are numbers).
N_TIMES = 4001


def tail_mean(result, x_star, signal="x", fraction=0.1):
    traj = result.x if signal == "x" else getattr(result, signal)
    keep = result.t >= result.t[-1] * (1 - fraction)
    return float(np.linalg.norm(traj[keep] - x_star, axis=1).mean())


# -- games given by values --------------------------------------------------------------
def test_from_values_gives_the_jax_games_values():
    rng = np.random.default_rng(3)
    three = three_player_game()
    for A, c, dims in ((A2, C2, [1, 1]), (np.asarray(three.A), np.asarray(three.c), [2, 1, 1])):
        jax_game = ns.QuadraticGame(A, c, dims=dims)
        value_game = ns.Game.from_values(numpy_costs(A, c, dims), dims)
        assert isinstance(value_game, ns.ValueGame)
        assert not value_game.has_gradients and jax_game.has_gradients
        points = rng.normal(size=(3, sum(dims)))
        for x in points:
            expected = np.array([float(f(jnp.asarray(x))) for f in jax_game.costs])
            np.testing.assert_allclose(value_game.cost_values(x), expected, rtol=1e-13)
            np.testing.assert_allclose(cost_values(jax_game, x), expected, rtol=1e-13)
            each = [float(f(x)) for f in value_game.costs]
            np.testing.assert_allclose(each, expected, rtol=1e-13)
        # compiled and vectorised, as a simulation calls it
        batched = jax.jit(jax.vmap(value_game.cost_values))(points)
        reference = jax.vmap(cost_values, in_axes=(None, 0))(jax_game, points)
        np.testing.assert_allclose(batched, reference, rtol=1e-13)


def test_a_cost_that_does_not_give_one_finite_number_is_named():
    good = [lambda x: 1.0, lambda x: 2.0]
    with pytest.raises(InputError, match=r"cost of player 2 .*returned shape \(3,\)"):
        ns.Game.from_values([*good, lambda x: np.ones(3)])
    with pytest.raises(InputError, match=r"cost of player 2 .*returned nan"):
        ns.Game.from_values([*good, lambda x: float("nan")])
    with pytest.raises(InputError, match=r"cost of player 1 .*returned inf"):
        ns.Game.from_values([good[0], lambda x: np.inf])
    with pytest.raises(InputError, match=r"cost of player 2 .*raised ZeroDivisionError") as err:
        ns.Game.from_values([*good, lambda x: 1 / 0])
    assert isinstance(err.value.__cause__, ZeroDivisionError)
    with pytest.raises(InputError, match=r"player 0 .*must be callable"):
        ns.Game.from_values([3.0])
    with pytest.raises(InputError, match="test_point"):
        ns.Game.from_values(good, test_point=[0.0])
    # a cost defined only on part of the space can be tried where it is defined
    game = ns.Game.from_values([lambda x: float(np.log(x[0])), lambda x: float(x[1] ** 2)],
                               test_point=[1.0, 0.0])  # fmt: skip
    assert game.n_players == 2


def _refusals(game):
    law = ns.observer_based(k1=4, k2=10, k3=20)
    ring = ns.Graph.ring(3)
    dist = ns.distributed_filter_based(k1=4, k2=40, k3=200)
    return {
        "simulate": lambda: ns.simulate(game, law, np.zeros(3), 1.0),
        "filter": lambda: ns.simulate(game, ns.filter_based(k1=4, k2=40), np.zeros(3), 1.0),
        "baseline": lambda: ns.simulate(game, ns.velocity_feedback(k1=4), np.zeros(3), 1.0),
        "distributed": lambda: ns.simulate(game, dist, np.zeros(3), 1.0, graph=ring),
        "batch": lambda: ns.simulate_batch(game, law, np.zeros((2, 3)), 1.0),
        "nash_equilibrium": lambda: ns.nash_equilibrium(game),
        "game_constants": lambda: ns.analysis.game_constants(game),
        "linearize": lambda: ns.analysis.linearize(game, law),
        "spectral_abscissa": lambda: ns.analysis.spectral_abscissa(game, law),
        "theorem_conditions": lambda: ns.analysis.theorem_conditions(game, law),
        "tune": lambda: ns.analysis.tune(game, "observer"),
        "max_sample_period": lambda: ns.analysis.max_sample_period(game, law),
        "averaged": lambda: ns.analysis.averaged_extremum_seeking(game, ns.extremum_seeking()),
    }


@pytest.mark.parametrize("entry", sorted(_refusals(None)))
def test_gradient_laws_and_analysis_refuse_a_value_game(entry):
    A = np.array([[2.0, 0.5, 0.0], [0.3, 3.0, 0.2], [0.0, 0.4, 2.5]])
    game = ns.Game.from_values(numpy_costs(A, np.ones(3), [1, 1, 1]), [1, 1, 1])
    with pytest.raises(InputError) as err:
        _refusals(game)[entry]()
    message = str(err.value)
    assert "values" in message and "no gradient" in message
    assert "ns.extremum_seeking" in message


# -- the law's arguments ------------------------------------------------------------------
def test_bad_arguments_are_named():
    with pytest.raises(InputError, match=r"frequencies\[2\] = 40 repeats frequencies\[0\]"):
        ns.extremum_seeking(frequencies=[40.0, 45.0, 40.0])
    with pytest.raises(InputError, match=r"frequencies\[1\] must be a positive"):
        ns.extremum_seeking(frequencies=[40.0, -45.0])
    for name in ("a", "kg", "omega_l", "omega_h", "k1", "k2", "k3"):
        for bad in (0.0, -1.0, np.nan):
            with pytest.raises(InputError, match=rf"^{name} must be a positive"):
                ns.extremum_seeking(**{name: bad})
    with pytest.raises(InputError, match="damping"):
        ns.extremum_seeking(damping="measured")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="k3"):
        ns.extremum_seeking(damping="filter", k3=20.0)
    with pytest.raises(InputError, match="sigma"):
        CostNoise(-0.1, 2)
    game = ns.QuadraticGame(A2, C2)
    with pytest.raises(InputError, match="frequencies has 3 entries but the game has 2"):
        ns.simulate(game, ns.extremum_seeking(frequencies=[40, 45, 50]), [0.0, 0.0], 1.0)
    with pytest.raises(InputError, match="averaged_extremum_seeking"):
        ns.analysis.linearize(game, ns.extremum_seeking())
    with pytest.raises(InputError, match="extremum-seeking law"):
        ns.analysis.averaged_extremum_seeking(game, ns.observer_based(k1=4, k2=10, k3=20))


def test_default_frequencies_meet_the_averaging_conditions():
    for n in (1, 2, 4, 10, 25):
        w = ns.laws.extremum.default_frequencies(n)
        assert len(set(w)) == n and w.max() < 2 * w.min()  # one octave
        sums = w[:, None] + w[None, :]
        diffs = np.abs(w[:, None] - w[None, :])
        for wc in w:
            assert not np.any(np.isclose(sums, wc)) and not np.any(np.isclose(diffs, wc))
            assert not np.any(np.isclose(2 * w, wc))


def test_cost_noise_has_the_rms_it_is_given():
    noise = CostNoise(0.3, 2, seed=4)
    t = np.linspace(0.0, 1000.0, 100_001)
    values = np.asarray(jax.vmap(noise)(t))
    np.testing.assert_allclose(np.sqrt(np.mean(values**2, axis=0)), 0.3, rtol=0.05)
    same = np.asarray(jax.vmap(CostNoise(0.3, 2, seed=4))(t[:100]))
    other = np.asarray(jax.vmap(CostNoise(0.3, 2, seed=5))(t[:100]))
    assert np.array_equal(values[:100], same) and not np.allclose(values[:100], other)


# -- convergence -----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("which", ["two players", "vector actions"])
def test_default_gains_end_within_the_target_at_the_averaged_rate(which):
    game = ns.QuadraticGame(A2, C2) if which == "two players" else three_player_game()
    A, c = np.asarray(game.A), np.asarray(game.c)
    x_star = np.linalg.solve(A, -c)
    law = ns.extremum_seeking()
    r = ns.simulate(game, law, x_star + 1.0, 300.0, n_points=N_TIMES)
    assert tail_mean(r, x_star, "dithered") < 3e-2
    assert tail_mean(r, x_star) < 3e-2
    if which == "vector actions":
        return  # (its slowest averaged modes are a complex pair: no clean exponential)
    # the dither-free distance decays at the averaged loop's rate (a real eigenvalue here)
    # until it nears the ripple floor
    rate = ns.analysis.averaged_extremum_seeking(game, law).rate
    d = np.linalg.norm(r.x - x_star, axis=1)
    keep = (r.t >= 10.0) & (d > 30 * tail_mean(r, x_star))
    assert keep.sum() > 20
    slope = np.polyfit(r.t[keep], np.log(d[keep]), 1)[0]
    assert -slope == pytest.approx(rate, rel=0.1)


@pytest.mark.slow
def test_the_papers_example_ends_within_1e_2():
    game = connectivity_game()
    x_star = ns.nash_equilibrium(game)
    r = ns.simulate(game, ns.extremum_seeking(), PAPER_X0, 300.0, n_points=3001)
    assert tail_mean(r, x_star, "dithered") < 1e-2
    assert np.linalg.norm(r.dithered[-1] - x_star) < 1e-2


def test_in_a_cluster_game_each_player_measures_its_clusters_total():
    # the cluster equilibrium, in closed form: each cluster's rows of P replaced by the
    # partials of its total cost (A_ij + A_ji summed over its members' pairs)
    game = three_player_game()
    A, c = np.asarray(game.A), np.asarray(game.c)
    clusters = ns.ClusterGame(ns.QuadraticGame(A, c), [[0, 1], [2, 3]])
    M = A.copy()
    for block in ([0, 1], [2, 3]):
        for i in block:
            for j in block:
                if i != j:
                    M[i, j] = A[i, j] + A[j, i]
    x_star = np.linalg.solve(M, -c)
    assert np.linalg.norm(x_star - np.linalg.solve(A, -c)) > 0.05  # (not the plain one)
    J = cost_values(clusters, np.ones(4))
    totals = [float(sum(f(jnp.ones(4)) for f in ns.QuadraticGame(A, c).costs[k : k + 2]))
              for k in (0, 2)]  # fmt: skip
    np.testing.assert_allclose(J, np.repeat(totals, 2), rtol=1e-13)
    r = ns.simulate(clusters, ns.extremum_seeking(), np.ones(4), 150.0,
                    ts=np.linspace(135.0, 150.0, 301))  # fmt: skip
    assert tail_mean(r, x_star, "dithered", fraction=1.0) < 3e-2


@pytest.mark.slow
def test_a_value_game_runs_the_same_loop_as_its_jax_game():
    value_game = ns.Game.from_values(numpy_costs(A2, C2, [1, 1]), [1, 1])
    law = ns.extremum_seeking()
    # (the JAX game's run is the program of the averaged-rate test's two-player run)
    r_values = ns.simulate(value_game, law, [1.0, 1.0], 1.5, n_points=N_TIMES)
    r_jax = ns.simulate(ns.QuadraticGame(A2, C2), law, [1.0, 1.0], 1.5, n_points=N_TIMES)
    np.testing.assert_allclose(r_values.x, r_jax.x, rtol=0, atol=1e-10)
    assert r_values.stats["num_steps"] == r_jax.stats["num_steps"]


def test_deterministic():
    game = three_player_game()
    law = ns.extremum_seeking(noise=CostNoise(1e-3, 3, seed=2))
    runs = [ns.simulate(game, law, np.ones(4), 5.0, n_points=51) for _ in range(2)]
    assert np.array_equal(runs[0].x, runs[1].x)
    assert np.array_equal(runs[0].dithered, runs[1].dithered)


# -- the averaging analysis ---------------------------------------------------------------
def test_averaged_eigenvalues_are_the_roots_worked_out_on_paper():
    A = np.array([[2.0, 0.0, 0.0], [0.0, 3.5, 0.0], [0.0, 0.0, 6.0]])
    game = ns.QuadraticGame(A + 0.0, np.array([1.0, -1.0, 0.5]))
    k1, k2, k3, kg, wl, wh = 4.0, 10.0, 20.0, 0.1, 2.0, 10.0
    w = np.array([40.0, 47.0, 55.0])
    law = ns.extremum_seeking(k1=k1, k2=k2, k3=k3, kg=kg, omega_l=wl, omega_h=wh, frequencies=w)
    beta = w**2 / (w**2 + wh**2)
    expected = [-wh] * 3
    for mu, b in zip(np.diag(A), beta, strict=True):
        expected += list(np.roots([1.0, k1 + wl, k1 * wl, k1 * wl * kg * b * mu]))
        expected += list(np.roots([1.0, k2, k3]))
    got = ns.analysis.averaged_extremum_seeking(game, law)
    np.testing.assert_allclose(np.sort_complex(got.eigenvalues), np.sort_complex(expected),
                               rtol=1e-9, atol=1e-9)  # fmt: skip
    assert got.exact and got.stable
    assert got.rate == pytest.approx(-max(np.real(expected)))


@pytest.mark.slow
def test_halving_the_amplitude_halves_the_residual_as_predicted():
    game = three_player_game()
    x_star = np.linalg.solve(np.asarray(game.A), -np.asarray(game.c))
    w = 40.0 + 5.0 * np.arange(game.n)  # the default frequencies, written out
    measured, predicted = [], []
    ts = np.linspace(180.0, 200.0, N_TIMES)  # the last 10%, densely
    for a in (0.02, 0.01):
        law = ns.extremum_seeking(a=a)
        r = ns.simulate(game, law, x_star + 0.5, 200.0, ts=ts)
        measured.append(tail_mean(r, x_star, "dithered", fraction=1.0))
        predicted.append(ripple_free_prediction(a, w, 180.0, 200.0))
        analysis = ns.analysis.averaged_extremum_seeking(game, law)
        assert analysis.residual(180.0, 200.0) == pytest.approx(predicted[-1], rel=1e-3)
        # the dither-free position keeps only the ripple, far below the dither
        assert tail_mean(r, x_star, fraction=1.0) < 0.1 * predicted[-1]
    np.testing.assert_allclose(measured, predicted, rtol=0.02)
    assert measured[0] / measured[1] == pytest.approx(2.0, rel=0.02)


def test_docstring_examples():
    import doctest

    import nashseek.domain.values

    failures, tried = doctest.testmod(nashseek.domain.values, verbose=False)
    assert failures == 0 and tried > 0
