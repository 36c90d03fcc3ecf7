"""Hypothesis property tests (small example counts: profile in conftest.py)."""

from __future__ import annotations

import jax
import networkx as nx
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import _reference as ref
import nashseek as ns

dims_st = st.lists(st.integers(1, 3), min_size=1, max_size=4)


@pytest.mark.slow
@given(
    dims=dims_st,
    seed=st.integers(0, 2**16),
    monotonicity=st.floats(0.1, 3.0),
    coupling=st.floats(0.0, 2.0),
    data=st.data(),
)
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_quadratic_game_costs_autodiff_to_Ax_plus_c(dims, seed, monotonicity, coupling, data):
    q = ns.games.random_quadratic_game(
        dims, seed=seed, monotonicity=monotonicity, coupling=coupling
    )
    n = sum(dims)
    x = np.array(data.draw(st.lists(st.floats(-5, 5), min_size=n, max_size=n)))
    # strongly monotone with the requested constant (Assumption 2)
    assert np.linalg.eigvalsh((q.A + q.A.T) / 2).min() >= monotonicity - 1e-9
    # P from differentiating each player's cost in its own block equals A x + c
    auto = np.concatenate(
        [np.asarray(jax.jit(jax.grad(f))(x))[q.block(i)] for i, f in enumerate(q.costs)]
    )
    expected = q.A @ x + q.c
    scale = 1 + np.abs(q.A).sum(axis=1) * np.abs(x).max() + np.abs(q.c)
    np.testing.assert_allclose(auto, expected, atol=1e-12 * scale.max())
    # per-player evaluation points: row r uses its owner's point
    Z = np.array(
        data.draw(st.lists(st.floats(-5, 5), min_size=len(dims) * n, max_size=len(dims) * n))
    ).reshape(len(dims), n)
    by_hand = ref.affine_player_gradients(q.A, q.c, q.owner)(Z)
    np.testing.assert_allclose(q.player_gradients(Z), by_hand, atol=1e-12 * scale.max() * 10)
    # and the equilibrium solves A x* = -c
    xs = ns.nash_equilibrium(q)
    np.testing.assert_allclose(q.A @ xs, -q.c, atol=1e-10 * (1 + np.abs(q.c).max()))


@st.composite
def weighted_graphs(draw, min_players=2, max_players=6):
    N = draw(st.integers(min_players, max_players))
    A = np.zeros((N, N))
    for i in range(N):
        for j in range(i + 1, N):
            if draw(st.booleans()):
                A[i, j] = A[j, i] = draw(st.sampled_from([0.5, 1.0, 2.0]))
    dims = draw(st.lists(st.integers(1, 3), min_size=N, max_size=N))
    return A, dims


@given(weighted_graphs())
def test_leader_follower_matrix_pd_iff_connected(graph_and_dims):
    A, dims = graph_and_dims
    g = ns.Graph.from_adjacency(A)
    M = g.leader_follower_matrix(dims)
    np.testing.assert_allclose(M, ref.leader_follower_by_hand(A, dims), atol=0)
    lam_min = np.linalg.eigvalsh(M).min()
    connected = nx.is_connected(nx.from_numpy_array(A))
    assert g.is_connected == connected
    if connected:
        # weights >= 0.5 and N <= 6: λ_min is bounded well away from 0
        assert lam_min > 1e-3
    else:
        assert abs(lam_min) < 1e-10
    assert lam_min > -1e-10  # always positive semidefinite


@given(
    n=st.integers(1, 7),
    pairs=st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), max_size=15),
)
def test_from_edges_round_trips(n, pairs):
    edges = [(i, j) for i, j in pairs if i < n and j < n and i != j]
    g = ns.Graph.from_edges(n, edges)
    expected = sorted({(min(i, j), max(i, j)) for i, j in edges})
    assert g.edges == expected
    assert ns.Graph.from_edges(n, g.edges) == g
    assert ns.Graph.from_networkx(g.to_networkx()) == g
    np.testing.assert_array_equal(g.adjacency, g.adjacency.T)
    assert g.adjacency.sum() == 2 * len(expected)


@given(
    k1=st.floats(1e-6, 1e6),
    k2=st.floats(1e-6, 1e6),
    k3=st.floats(1e-6, 1e6),
    k4=st.floats(1e-6, 1e6),
)
def test_positive_gains_round_trip(k1, k2, k3, k4):
    law = ns.distributed_observer_based(k1=k1, k2=k2, k3=k3, k4=k4)
    assert law.gains() == {"k1": k1, "k2": k2, "k3": k3, "k4": k4}
    assert law.with_gains(k2=k4).gains()["k2"] == k4
