"""Communication graphs and the stacked matrix L ⊗ I + A_0 of the paper."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.sparse

import _cases
import _reference as ref
import nashseek as ns


def test_standard_topologies_edges():
    assert ns.Graph.ring(5).edges == [(0, 1), (0, 4), (1, 2), (2, 3), (3, 4)]
    assert ns.Graph.path(4).edges == [(0, 1), (1, 2), (2, 3)]
    assert ns.Graph.star(4).edges == [(0, 1), (0, 2), (0, 3)]
    assert ns.Graph.complete(4).edges == [(i, j) for i in range(4) for j in range(i + 1, 4)]
    for g in (ns.Graph.ring(5), ns.Graph.path(5), ns.Graph.star(5), ns.Graph.complete(5)):
        assert g.n_players == 5 and g.is_connected


def test_random_connected_is_connected_and_deterministic():
    for seed in range(5):
        g = ns.Graph.random_connected(6, 0.3, seed=seed)
        assert nx.is_connected(nx.from_numpy_array(g.adjacency))
        assert g == ns.Graph.random_connected(6, 0.3, seed=seed)


def test_laplacian_by_hand():
    g = _cases.graph("weighted", 4)
    A = g.adjacency
    L = np.diag(A.sum(axis=1)) - A
    np.testing.assert_array_equal(g.laplacian, L)
    np.testing.assert_allclose(g.laplacian @ np.ones(4), 0, atol=1e-15)
    np.testing.assert_array_equal(g.degrees, A.sum(axis=1))


@pytest.mark.parametrize(
    "graph,expected",
    [
        (ns.Graph.ring(6), 2 - 2 * np.cos(2 * np.pi / 6)),  # cycle: 2 - 2 cos(2π/N)
        (ns.Graph.path(6), 2 - 2 * np.cos(np.pi / 6)),  # path: 2 - 2 cos(π/N)
        (ns.Graph.complete(6), 6.0),  # complete: N
        (ns.Graph.star(6), 1.0),  # star: 1
        (ns.Graph.from_edges(4, [(0, 1), (2, 3)]), 0.0),  # disconnected
    ],
)
def test_algebraic_connectivity(graph, expected):
    assert graph.algebraic_connectivity == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    "graph,dims",
    [
        (ns.Graph.ring(5), [2] * 5),
        (ns.Graph.path(3), [1, 3, 2]),
        (ns.Graph.star(4), None),
        (_cases.graph("weighted", 4), [1, 2, 1, 1]),
        (ns.Graph.from_edges(4, [(0, 1), (2, 3)]), [2, 1, 1, 2]),
    ],
)
def test_leader_follower_matrix_by_hand(graph, dims):
    dims_l = [1] * graph.n_players if dims is None else dims
    by_loops = ref.leader_follower_by_hand(graph.adjacency, dims_l)
    # and by the paper's formula with numpy's kron: anchor (i, c) = a_{i, owner(c)}
    n = sum(dims_l)
    owner = np.repeat(np.arange(graph.n_players), dims_l)
    anchor = np.concatenate([graph.adjacency[i, owner] for i in range(graph.n_players)])
    L = np.diag(graph.adjacency.sum(1)) - graph.adjacency
    by_kron = np.kron(L, np.eye(n)) + np.diag(anchor)
    np.testing.assert_allclose(by_loops, by_kron, atol=0)
    M = graph.leader_follower_matrix(dims)
    np.testing.assert_allclose(M, by_kron, atol=1e-15)
    Ms = graph.leader_follower_matrix(dims, sparse=True)
    assert scipy.sparse.issparse(Ms)
    np.testing.assert_allclose(Ms.toarray(), by_kron, atol=1e-15)
    np.testing.assert_allclose(M, M.T, atol=0)


@pytest.mark.parametrize("name", ["ring", "path", "complete", "star", "random", "weighted"])
@pytest.mark.parametrize("dims", [None, [2, 1, 3, 1, 2]])
def test_leader_follower_matrix_positive_definite_when_connected(name, dims):
    g = _cases.graph(name, 5)
    lam = np.linalg.eigvalsh(g.leader_follower_matrix(dims))
    assert lam.min() > 1e-3


def test_leader_follower_matrix_singular_when_disconnected():
    g = ns.Graph.from_edges(5, [(0, 1), (1, 2), (3, 4)])
    dims = [1, 2, 1, 1, 1]
    M = g.leader_follower_matrix(dims)
    assert np.linalg.eigvalsh(M).min() == pytest.approx(0.0, abs=1e-12)
    # explicit null vector: players 0-2 all estimate coordinate 4 (owned by player 3,
    # in the other component) by the same constant, and nobody anchors it
    n = sum(dims)
    z = np.zeros((5, n))
    z[[0, 1, 2], 4] = 1.0
    np.testing.assert_allclose(M @ z.reshape(-1), 0.0, atol=1e-15)


def test_leader_follower_matrix_single_player_is_zero():
    # with a_11 = 0 there is nothing to anchor the estimate to
    g = ns.Graph.from_edges(1, [])
    assert g.is_connected
    np.testing.assert_array_equal(g.leader_follower_matrix([3]), np.zeros((3, 3)))


def test_leader_follower_matrix_dims_mismatch():
    with pytest.raises(ns.errors.InputError, match="dims"):
        ns.Graph.ring(4).leader_follower_matrix([1, 1])


def test_operator_applies_the_laplacian(rng):
    g = _cases.graph("weighted", 4)
    op = g.operator()
    Z = rng.normal(size=(4, 5))
    np.testing.assert_allclose(op.laplacian_apply(Z), g.laplacian @ Z, atol=1e-13)
    np.testing.assert_allclose(op.adjacency, g.adjacency)


def test_from_networkx_and_weights():
    h = nx.Graph()
    h.add_weighted_edges_from([(0, 1, 2.5), (1, 2, 0.5)])
    g = ns.Graph.from_networkx(h, weight="weight")
    assert g.adjacency[0, 1] == 2.5 and g.adjacency[2, 1] == 0.5
    assert ns.Graph.from_networkx(h).adjacency[0, 1] == 1.0
    # nodes are taken in sorted order
    h2 = nx.Graph([("b", "c"), ("a", "b")])
    assert ns.Graph.from_networkx(h2).edges == [(0, 1), (1, 2)]
    assert ns.Graph.from_networkx(nx.path_graph(4)) == ns.Graph.path(4)


def test_from_adjacency_sparse_and_equality():
    A = nx.to_numpy_array(nx.cycle_graph(5))
    g = ns.Graph.from_adjacency(scipy.sparse.csr_matrix(A))
    assert g == ns.Graph.ring(5)
    assert hash(g) == hash(ns.Graph.ring(5))
    assert g != ns.Graph.path(5)
    assert "n_players=5" in repr(g)


def test_disconnected_graph_is_a_valid_object():
    g = ns.Graph.from_edges(4, [(0, 1), (2, 3)])
    assert not g.is_connected


# -- construction errors name the argument ---------------------------------
@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: ns.Graph.from_adjacency([[0, 1], [0, 0]]), "symmetric"),
        (lambda: ns.Graph.from_adjacency(np.ones((3, 2))), "square"),
        (lambda: ns.Graph.from_adjacency([[1, 1], [1, 0]]), "self-loop"),
        (lambda: ns.Graph.from_adjacency([[0, -1], [-1, 0]]), "non-negative"),
        (lambda: ns.Graph.from_adjacency([[0, np.nan], [np.nan, 0]]), "finite"),
        (lambda: ns.Graph.from_edges(3, [(0, 0)]), "self-loop"),
        (lambda: ns.Graph.from_edges(3, [(0, 3)]), r"edges\[0\]"),
        (lambda: ns.Graph.from_edges(3, [(0, 1), (1,)]), r"edges\[1\]"),
        (lambda: ns.Graph.from_edges(0, []), "n_players"),
        (lambda: ns.Graph.from_edges(True, []), "n_players"),
        (lambda: ns.Graph.from_networkx(nx.DiGraph([(0, 1), (1, 2)])), "directed"),
        (lambda: ns.Graph.from_networkx(nx.MultiGraph([(0, 1), (0, 1)])), "multigraph"),
        (lambda: ns.Graph.from_networkx(nx.Graph([(0, 0), (0, 1)])), "self-loop"),
        (lambda: ns.Graph.from_networkx([[0, 1], [1, 0]]), "graph must be a networkx"),
    ],
)
def test_graph_construction_errors(build, match):
    with pytest.raises(ns.errors.GraphError, match=match):
        build()


def test_random_connected_bad_p():
    with pytest.raises(ns.errors.InputError, match="p must"):
        ns.Graph.random_connected(5, 0.0, seed=1)
