"""simulate_batch against single runs, and the Cournot game against its closed form.

The runs are saved at :data:`N` times, and a law's single runs (and batches of one
stepping and size) differ only in numbers (gains, x0, t1, tolerances): each of those
structures is one compiled program, shared by the tests. The batches several tests read
are cached (``_observer_batch``, ``_shared``).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import nashseek as ns
from nashseek.errors import InputError, NashseekWarning

PAPER = _cases.game("paper")
RING = _cases.graph("ring", 5)
X0S = np.random.default_rng(3).uniform(-2.0, 2.0, (7, 10))
N = _cases.N_POINTS  # saved times (201: the single runs are _cases.run's programs too)
K1S = np.linspace(2.0, 5.0, 7)
TIGHT = dict(rtol=1e-11, atol=1e-13)


@functools.cache
def _observer_batch():
    """The observer law from the 7 initial actions, over [0, 5]."""
    return ns.simulate_batch(PAPER, _cases.make_law("observer"), X0S, 5.0, n_points=N)


@functools.cache
def _shared(kind):
    """A batch over k1 and x0 with shared steps, tight tolerances, over [0, 4]."""
    law = _cases.make_law(kind)
    graph = RING if law.requires_graph else None
    return ns.simulate_batch(PAPER, law, X0S, 4.0, gains={"k1": K1S}, stepping="shared",
                             graph=graph, n_points=N, **TIGHT)  # fmt: skip


@pytest.mark.slow
def test_batch_over_initial_conditions_matches_single_runs():
    law = _cases.make_law("observer")
    batch = _observer_batch()
    assert batch.x.shape == (7, N, 10) and batch.ok.all()
    for b in range(7):
        one = ns.simulate(PAPER, law, X0S[b], 5.0, n_points=N)
        np.testing.assert_allclose(batch.x[b], one.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.v[b], one.v, rtol=0, atol=1e-9)
        assert batch.num_steps[b] == one.stats["num_steps"]


@pytest.mark.slow
def test_batch_over_gains_and_initial_conditions_at_once():
    law = _cases.make_law("distributed_filter")
    k3s = np.linspace(100.0, 400.0, 7)
    batch = ns.simulate_batch(PAPER, law, X0S, 3.0, gains={"k3": k3s}, graph=RING, n_points=N)
    np.testing.assert_array_equal(batch.gains["k3"], k3s)
    np.testing.assert_array_equal(batch.gains["k1"], 4.0)
    for b in (0, 3, 6):
        one = ns.simulate(PAPER, law.with_gains(k3=k3s[b]), X0S[b], 3.0, graph=RING, n_points=N)
        np.testing.assert_allclose(batch.x[b], one.x, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_chunks_give_the_same_results():
    law = _cases.make_law("observer")
    whole = _observer_batch()  # (one chunk of 7)
    # 13 members (X0S and its first 6 again) in chunks of 7, the last one padded: each
    # chunk is the program of the whole batch of 7
    x0s = np.concatenate([X0S, X0S[:6]])
    chunked = ns.simulate_batch(PAPER, law, x0s, 5.0, n_points=N, chunk_size=7, progress=False)
    assert chunked.stats["chunks"] == 2 and chunked.stats["chunk_size"] == 7
    assert whole.stats["chunks"] == 1 and len(chunked) == 13
    np.testing.assert_array_equal(chunked.x[:7], whole.x)
    np.testing.assert_array_equal(chunked.x[7:], whole.x[:6])
    final = ns.simulate_batch(PAPER, law, X0S, 5.0, n_points=N, save="final")
    assert final.x is None
    # the state saved at t1 against the trajectory interpolated at ts[-1] = t1
    np.testing.assert_allclose(final.final_x, whole.x[:, -1], rtol=0, atol=1e-14)


#: the consensus gain of the distributed filter per member: k3 = 5 is unstable on the ring
#: (diverges at t = 3.6), 200 is the default (the batches of 7 share the programs above)
K3S_ONE_UNSTABLE = np.array([200.0, 5.0, 200.0, 200.0, 200.0, 200.0, 200.0])
STABLE = [0, 2, 3, 4, 5, 6]


@pytest.mark.slow
def test_failed_member_is_reported_by_index():
    law = _cases.make_law("distributed_filter")
    with pytest.warns(NashseekWarning, match="1 of 7 batch members"):
        batch = ns.simulate_batch(
            PAPER, law, X0S[0], 40.0, gains={"k3": K3S_ONE_UNSTABLE}, graph=RING, n_points=N,
            divergence_bound=1e3,
        )  # fmt: skip
    assert list(batch.failed) == [1]
    assert batch.outcome[1] == ns.Outcome.DIVERGED
    assert "diverged" in batch.failures()[1]
    assert np.all(np.isnan(batch.x[1])) and np.all(np.isnan(batch.final_x[1]))
    x_star = _cases.x_star("paper")
    assert np.all(batch.final_distance_to(x_star)[STABLE] < 1e-6)


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", ["observer", "distributed_filter"])
def test_shared_steps_match_single_runs(kind):
    law = _cases.make_law(kind)
    graph = RING if law.requires_graph else None
    kw = dict(graph=graph, n_points=N, **TIGHT)
    shared = _shared(kind)
    assert shared.ok.all() and shared.stats["stepping"] == "shared"
    assert len(set(shared.num_steps)) == 1  # one step sequence for the whole chunk
    for b in range(7):
        one = ns.simulate(PAPER, law.with_gains(k1=K1S[b]), X0S[b], 4.0, **kw)
        np.testing.assert_allclose(shared.x[b], one.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(shared.final_v[b], one.final_v, rtol=0, atol=1e-9)
        assert shared.num_steps[b] >= one.stats["num_steps"]  # the hardest member sets them


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_shared_steps_on_a_switching_schedule_match_single_runs():
    # the batch is one loop solved by ns.solve, so it steps on every switch as simulate does
    # (slow: the shared steps on a fixed graph are test_shared_steps_match_single_runs, and
    # ns.solve's steps on the switches test_switching's)
    law = _cases.make_law("distributed_filter")
    schedule = ns.GraphSchedule.periodic([RING, ns.Graph.path(5)], dwell=0.37)
    k1s = np.linspace(3.0, 5.0, 3)
    kw = dict(graph=schedule, n_points=N)
    shared = ns.simulate_batch(PAPER, law, X0S[0], 6.0, gains={"k1": k1s}, stepping="shared", **kw)
    assert shared.ok.all()
    for b, k1 in enumerate(k1s):
        one = ns.simulate(PAPER, law.with_gains(k1=k1), X0S[0], 6.0, **kw)
        np.testing.assert_allclose(shared.x[b], one.x, rtol=0, atol=1e-9)
        # stepping on the switches, the batch needs about the steps of its hardest member
        assert shared.num_steps[b] <= 1.1 * one.stats["num_steps"]


@pytest.mark.slow
def test_shared_steps_freeze_a_diverging_member_and_go_on():
    law = _cases.make_law("distributed_filter")
    kw = dict(gains={"k3": K3S_ONE_UNSTABLE}, graph=RING, n_points=N, divergence_bound=1e3)
    with pytest.warns(NashseekWarning, match="1 of 7 batch members"):
        shared = ns.simulate_batch(PAPER, law, X0S[0], 40.0, stepping="shared", **TIGHT, **kw)
    assert list(shared.failed) == [1] and shared.outcome[1] == ns.Outcome.DIVERGED
    assert 0 < shared.t_final[1] <= 40.0
    x_star = _cases.x_star("paper")
    assert np.all(shared.final_distance_to(x_star)[STABLE] < 1e-6)
    with pytest.raises(InputError, match="stepping='shared' runs deterministic"):
        ns.simulate_batch(PAPER, law, X0S[:2], 1.0, graph=RING, stepping="shared",
                          noise=ns.MeasurementNoise(sigma_x=0.01))  # fmt: skip
    with pytest.raises(InputError, match="stepping"):
        ns.simulate_batch(PAPER, law, X0S[:2], 1.0, graph=RING, stepping="together")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"x0s": np.zeros((3, 10)), "gains": {"k1": [1.0, 2.0]}}, "same length B"),
        ({"x0s": np.zeros(10), "gains": {"k9": [1.0]}}, "unknown gain"),
        ({"x0s": np.zeros(10)}, "nothing to batch"),
        ({"x0s": np.zeros((3, 9))}, "x0s"),
        ({"x0s": np.zeros(10), "gains": {"k1": [1.0, -2.0]}}, "positive"),
        ({"x0s": np.zeros((2, 10)), "save": "everything"}, "save"),
    ],
)
def test_bad_batches(kwargs, match):
    with pytest.raises(InputError, match=match):
        ns.simulate_batch(PAPER, _cases.make_law("observer"), t1=1.0, **kwargs)


# ---------------------------------------------------------------------------
# the Cournot game
# ---------------------------------------------------------------------------
def cournot_costs(a, b, c, d):
    """The same market as a list of costs, typed out."""

    def cost(i):
        return lambda q: c[i] * q[i] + d[i] * q[i] ** 2 - q[i] * (a - b * jnp.sum(q))

    return [cost(i) for i in range(len(c))]


@pytest.mark.slow
def test_cournot_matches_the_list_of_costs_and_its_closed_form(rng):
    game = ns.games.Cournot.random(6, seed=2)
    a, b = float(game.a), float(game.b)
    c, d = np.asarray(game.c), np.asarray(game.d)
    explicit = ns.Game(cournot_costs(a, b, c, d), dims=[1] * 6)
    for _ in range(3):
        Z = rng.normal(size=(6, 6))
        np.testing.assert_allclose(game.player_gradients(Z), explicit.player_gradients(Z),
                                   atol=1e-12)  # fmt: skip
    x = rng.normal(size=6)
    np.testing.assert_allclose(game.jacobian(x), explicit.jacobian(x), atol=1e-12)
    # closed form against a dense linear solve of H q = a - c
    H = b * np.ones((6, 6)) + np.diag(b + 2 * d)
    np.testing.assert_allclose(ns.nash_equilibrium(game), np.linalg.solve(H, a - c), atol=1e-12)
    np.testing.assert_allclose(ns.nash_equilibrium(explicit), np.linalg.solve(H, a - c),
                               atol=1e-9)  # fmt: skip


def test_cournot_benchmark_market_and_validation():
    game = ns.games.Cournot.random(100, seed=0)
    assert float(game.b) == pytest.approx(0.08) and game.n == 100
    assert np.all((1 <= np.asarray(game.c)) & (np.asarray(game.c) <= 3))
    with pytest.raises(InputError, match="d must be positive"):
        ns.games.Cournot(20.0, 1.0, [1.0, 2.0], [0.5, 0.0])
    with pytest.raises(InputError, match="b"):
        ns.games.Cournot(20.0, -1.0, [1.0], [0.5])


def test_shared_steps_in_error_coordinates_integrate_the_same_dynamics():
    law = _cases.make_law("observer")
    state = _shared("observer")  # (state coordinates)
    kw = dict(gains={"k1": K1S}, n_points=N, stepping="shared", save="final", **TIGHT)
    errors = ns.simulate_batch(PAPER, law, X0S, 4.0, coordinates="errors", **kw)
    np.testing.assert_allclose(errors.final_x, state.final_x, rtol=0, atol=1e-9)
    assert errors.x is None and state.x.shape == (7, N, 10)
