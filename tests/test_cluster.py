"""N-cluster games: the cluster equilibrium against closed forms computed here, the
per-cluster second-order check, the seeking laws on cluster games (centralized, and
distributed with gradient tracking), their linearisation, and the errors."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nashseek as ns
from nashseek.errors import EquilibriumNotFoundError, GraphError, InputError

# -- closed forms, by hand -----------------------------------------------------


def _blocks(dims):
    off = np.concatenate([[0], np.cumsum(dims)])
    return [np.arange(off[i], off[i + 1]) for i in range(len(dims))]


def _cluster_ne_of_quadratic_costs(Qs, qs, dims, clusters):
    """Costs f_i = ½ xᵀ Q_i x + q_iᵀ x: stack ∇_{x_c} Σ_{j∈c} f_j = 0 over the clusters."""
    blocks = _blocks(dims)
    rows, rhs = [], []
    for members in clusters:
        coords = np.concatenate([blocks[i] for i in members])
        Q = sum(Qs[j] for j in members)
        q = sum(qs[j] for j in members)
        rows.append(Q[coords])
        rhs.append(-q[coords])
    return np.linalg.solve(np.vstack(rows), np.concatenate(rhs))


def _cluster_ne_of_quadratic_game(A, c, dims, clusters):
    """f_i = ½ x_iᵀ A_ii x_i + x_iᵀ (Σ_{j≠i} A_ij x_j + c_i), so ∂f_i/∂x_i = A_i x + c_i and
    ∂f_j/∂x_i = A_jiᵀ x_j: the rows of player i in cluster c are A_i + Σ_{j∈c, j≠i} A_jiᵀ."""
    blocks = _blocks(dims)
    M = np.array(A, dtype=float)
    for members in clusters:
        for i in members:
            for j in members:
                if i != j:
                    M[np.ix_(blocks[i], blocks[j])] += A[np.ix_(blocks[j], blocks[i])].T
    return np.linalg.solve(M, -np.asarray(c)), M


def _quadratic_costs(dims, seed):
    rng = np.random.default_rng(seed)
    n = sum(dims)
    Qs, qs = [], []
    for _ in dims:
        G = rng.normal(size=(n, n)) * 0.3 / np.sqrt(n)
        Qs.append(G @ G.T + 2.0 * np.eye(n))  # each cost strongly convex in all of x
        qs.append(rng.normal(size=n))

    def cost(Q, q):
        Q, q = jnp.asarray(Q), jnp.asarray(q)
        return lambda x: 0.5 * x @ Q @ x + q @ x

    return Qs, qs, [cost(Q, q) for Q, q in zip(Qs, qs, strict=True)]


@pytest.mark.parametrize(
    "dims, clusters, seed",
    [
        ([1, 2, 1, 1], [[0, 2], [1], [3]], 0),
        ([2, 1, 1, 2, 1], [[4, 0], [1, 2, 3]], 1),
        ([1, 1, 1], [[0, 1, 2]], 2),
        ([1, 1, 1], [[0], [1], [2]], 3),  # singletons: the Nash equilibrium
    ],
)
def test_cluster_equilibrium_of_game_costs_matches_closed_form(dims, clusters, seed):
    Qs, qs, costs = _quadratic_costs(dims, seed)
    game = ns.ClusterGame(ns.Game(costs, dims), clusters)
    expected = _cluster_ne_of_quadratic_costs(Qs, qs, dims, clusters)
    assert game.closed_form_equilibrium() is None  # found by the root finder
    np.testing.assert_allclose(ns.nash_equilibrium(game), expected, atol=1e-8, rtol=0)


@settings(max_examples=10)
@given(seed=st.integers(0, 2**16), coupling=st.floats(0.0, 2.0))
def test_cluster_equilibrium_of_quadratic_games_matches_closed_form(seed, coupling):
    dims, clusters = [1, 2, 1, 1, 1], [[0, 3], [1], [2, 4]]
    inner = ns.games.random_quadratic_game(dims, seed=seed, coupling=coupling, monotonicity=3.0)
    A, c = np.asarray(inner.A), np.asarray(inner.c)
    expected, M = _cluster_ne_of_quadratic_game(A, c, dims, clusters)
    game = ns.ClusterGame(inner, clusters)
    np.testing.assert_allclose(ns.nash_equilibrium(game), expected, atol=1e-8, rtol=0)
    np.testing.assert_allclose(np.asarray(game.as_quadratic().A), M, atol=1e-12)
    assert game.is_affine()


def test_cournot_firms_matches_its_closed_form():
    a, b = 20.0, 1.0
    c = np.array([1.0, 2.0, 1.5, 2.5, 1.2, 3.0])
    d = np.array([0.3, 0.5, 0.4, 0.6, 0.35, 0.45])
    plants = (2, 3, 1)
    game = ns.games.cournot_firms(plants, a=a, b=b, c=c, d=d)
    # each firm: c_p + 2 d_p q_p - a + b Q + b Q_f = 0 for its plants p, solved by hand
    firm = np.repeat(np.arange(len(plants)), plants)
    w = 1 / (2 * d)
    W = np.bincount(firm, w)
    C = np.bincount(firm, c * w)
    S1, S2 = np.sum(W / (1 + b * W)), np.sum(C / (1 + b * W))
    Q = (a * S1 - S2) / (1 + b * S1)
    Qf = ((a - b * Q) * W - C) / (1 + b * W)
    expected = (a - c - b * Q - b * Qf[firm]) * w
    np.testing.assert_allclose(ns.nash_equilibrium(game), expected, atol=1e-10, rtol=0)
    assert game.clusters == ((0, 1), (2, 3, 4), (5,))
    # a firm of one plant is a Cournot firm; firms of several plants produce less per plant
    plain = ns.nash_equilibrium(ns.games.Cournot(a, b, c, d))
    assert np.sum(expected) < np.sum(plain)


def test_cluster_helpers_and_costs():
    Qs, qs, costs = _quadratic_costs([1, 2, 1], 5)
    game = ns.ClusterGame(ns.Game(costs, [1, 2, 1]), [[2, 0], [1]])
    assert game.n_clusters == 2 and game.cluster_of(0) == 0 and game.cluster_of(1) == 1
    assert list(game.cluster_index) == [0, 1, 0]
    assert game.members(0) == (2, 0)
    assert list(game.cluster_coordinates(0)) == [3, 0]
    assert [name for name, _ in game.decision_makers()] == ["cluster 0", "cluster 1"]
    x = np.random.default_rng(0).normal(size=4)
    f = [0.5 * x @ Q @ x + q @ x for Q, q in zip(Qs, qs, strict=True)]
    np.testing.assert_allclose([float(g(jnp.asarray(x))) for g in game.costs], f)
    np.testing.assert_allclose(
        [float(F(jnp.asarray(x))) for F in game.cluster_costs], [f[0] + f[2], f[1]]
    )
    # block i of P is ∂F_c/∂x_i: (Q_0 + Q_2) x + q_0 + q_2 on player 0's coordinate
    grad = [(Qs[0] + Qs[2]) @ x + qs[0] + qs[2], Qs[1] @ x + qs[1]]
    expected = np.array([grad[0][0], grad[1][1], grad[1][2], grad[0][3]])
    np.testing.assert_allclose(game.pseudo_gradient(x), expected, atol=1e-12)
    np.testing.assert_allclose(
        game.player_gradients(np.broadcast_to(x, (3, 4))), expected, atol=1e-12
    )
    assert "clusters=[(2, 0), (1,)]" in repr(game)


# -- the second-order check, per cluster ------------------------------------------


def test_passes_per_player_but_fails_per_cluster():
    # own curvatures 1 > 0, but F_0 = ½ x0² + ½ x1² + 3 x0 x1 has a saddle in (x0, x1)
    inner = ns.QuadraticGame([[1.0, 1.5, 0.0], [1.5, 1.0, 0.0], [0.0, 0.0, 2.0]], [1.0, -1.0, 0.5])
    ns.nash_equilibrium(inner)  # the Nash game is fine
    with pytest.raises(EquilibriumNotFoundError, match="cluster 0's cost has a saddle"):
        ns.nash_equilibrium(ns.ClusterGame(inner, [[0, 1], [2]]))


def test_fails_per_player_but_passes_per_cluster():
    # player 0 maximises in x0 alone, but its cluster's total is convex in (x0, x1)
    costs = [
        lambda x: -0.5 * x[0] ** 2 + x[0],
        lambda x: 2.0 * x[0] ** 2 + 0.5 * x[1] ** 2 - x[1] + 0.5 * x[0] * x[1],
    ]
    inner = ns.Game(costs, [1, 1])
    with pytest.raises(EquilibriumNotFoundError, match="player 0's cost has a maximum"):
        ns.nash_equilibrium(inner)
    # F = 1.5 x0² + ½ x1² + ½ x0 x1 + x0 - x1: [[3, ½], [½, 1]] x = [-1, 1]
    expected = np.linalg.solve([[3.0, 0.5], [0.5, 1.0]], [-1.0, 1.0])
    got = ns.nash_equilibrium(ns.ClusterGame(inner, [[0, 1]]))
    np.testing.assert_allclose(got, expected, atol=1e-10)


def test_singular_cluster_game_is_refused():
    inner = ns.QuadraticGame([[1.0, 0.5], [0.5, 1.0]], [1.0, 1.0])  # F's Hessian [[1,1],[1,1]]
    with pytest.raises(EquilibriumNotFoundError, match="no unique equilibrium.*singular"):
        ns.nash_equilibrium(ns.ClusterGame(inner, [[0, 1]]))


def test_weak_cluster_condition_warns():
    # cluster 0's Hessian [[1, 1], [1, 1]] is only semidefinite; player 2 makes the root unique
    A = [[1.0, 0.5, 1.0], [0.5, 1.0, -1.0], [0.0, 1.0, 1.0]]
    game = ns.ClusterGame(ns.QuadraticGame(A, [1.0, 0.0, -1.0]), [[0, 1], [2]])
    with pytest.warns(ns.errors.NashseekWarning, match="only weakly for cluster 0:"):
        x = ns.nash_equilibrium(game)
    M = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, -1.0], [0.0, 1.0, 1.0]])
    np.testing.assert_allclose(x, np.linalg.solve(M, [-1.0, 0.0, 1.0]), atol=1e-12)


class _CostsOnly(ns.AbstractGame):
    """A game of one's own that gives its costs (and its own gradients)."""

    w: jax.Array
    dims: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, w):
        self.w = jnp.asarray(w)
        self.dims = (1, 1, 1)

    @property
    def costs(self):
        return tuple(
            (lambda x, i=i: self.w[i] * (x[i] - i) ** 2 + 0.1 * x[0] * x[1] * x[2])
            for i in range(3)
        )

    def player_gradients(self, points):
        return jnp.stack([jax.grad(self.costs[i])(points[i])[i] for i in range(3)])


def test_a_game_of_ones_own_with_costs():
    game = ns.ClusterGame(_CostsOnly(jnp.array([1.0, 2.0, 3.0])), [[0, 2], [1]])
    x = np.array([0.3, -0.2, 0.5])
    # ∂(f_0 + f_2)/∂x_0 = 2 x0 + 0.2 x1 x2; ∂f_1/∂x_1 = 4 (x1 - 1) + 0.1 x0 x2;
    # ∂(f_0 + f_2)/∂x_2 = 6 (x2 - 2) + 0.2 x0 x1
    expected = [2 * x[0] + 0.2 * x[1] * x[2], 4 * (x[1] - 1) + 0.1 * x[0] * x[2],
                6 * (x[2] - 2) + 0.2 * x[0] * x[1]]  # fmt: skip
    np.testing.assert_allclose(game.pseudo_gradient(x), expected, atol=1e-12)
    assert not game.is_affine()
    assert game.closed_form_equilibrium() is None
    P = np.asarray(game.pseudo_gradient(ns.nash_equilibrium(game)))
    assert np.max(np.abs(P)) < 1e-10


# -- seeking on a cluster game ------------------------------------------------------


@pytest.fixture(scope="module")
def firms():
    game = ns.games.cournot_firms((2, 1, 2), seed=3)
    return game, ns.nash_equilibrium(game)


@pytest.mark.parametrize(
    "law",
    [
        ns.observer_based(k1=4.0, k2=10.0, k3=20.0),
        # (the observer law's run checks the same in the fast tier)
        pytest.param(ns.filter_based(k1=4.0, k2=40.0), marks=pytest.mark.slow),
    ],
    ids=["observer", "filter"],
)
def test_centralized_laws_converge_to_the_cluster_equilibrium(firms, law):
    game, x_star = firms
    result = ns.simulate(game, law, np.zeros(game.n), 25.0, n_points=11, save="plant")
    assert np.max(np.abs(result.x[-1] - x_star)) < 1e-6
    # not to the plants' Nash equilibrium: the firms restrain their plants
    nash = ns.nash_equilibrium(game.game)
    assert np.max(np.abs(result.x[-1] - nash)) > 0.1


@pytest.fixture(scope="module")
def small_cluster_game():
    inner = ns.games.random_quadratic_game([1, 1, 1, 1, 1], seed=1)
    game = ns.ClusterGame(inner, [[0, 1], [2], [3, 4]])
    return game, ns.nash_equilibrium(game)


OBSERVER_LAW = ns.distributed_cluster_observer_based(k1=4, k2=10, k3=20, k4=200, k5=50)
FILTER_LAW = ns.distributed_cluster_filter_based(k1=4, k2=40, k3=200, k4=50)


@pytest.mark.slow
@pytest.mark.parametrize(
    "graph, law",
    [
        (ns.Graph.ring(5), OBSERVER_LAW),
        (ns.Graph.path(5), OBSERVER_LAW),
        (ns.Graph.path(5), FILTER_LAW),
    ],
    ids=["observer-ring", "observer-path", "filter-path"],
)
def test_distributed_cluster_laws_converge(small_cluster_game, graph, law):
    game, x_star = small_cluster_game
    alpha = ns.analysis.spectral_abscissa(game, law, graph)
    assert alpha < -0.2
    result = ns.simulate(game, law, np.ones(5), 30.0, graph=graph, n_points=31, save="plant")
    err = np.max(np.abs(result.x - x_star), axis=1)
    assert err[-1] < 1e-3 * err[0]
    # the error decays at the linearisation's rate: between t = 15 and 30, e^{α 15} up to a
    # polynomial factor
    rate = np.log(err[-1] / err[15]) / 15.0
    assert abs(rate - alpha) < 0.25 * abs(alpha)


def test_cluster_consensus_with_singletons_is_the_papers_distributed_law(small_cluster_game):
    inner = small_cluster_game[0].game
    singles = ns.ClusterGame(inner, [[i] for i in range(5)])
    graph = ns.Graph.ring(5)
    cluster_law = ns.distributed_cluster_observer_based(k1=4, k2=10, k3=20, k4=200, k5=50)
    paper_law = ns.distributed_observer_based(k1=4, k2=10, k3=20, k4=200)
    lin = ns.analysis.linearize(singles, cluster_law, graph)
    assert lin.at.gradient["zeta"].shape == (0,)  # no cluster to track within
    a = np.sort_complex(ns.analysis.eigenvalues(singles, cluster_law, graph))
    b = np.sort_complex(ns.analysis.eigenvalues(inner, paper_law, graph))
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_tracking_at_rest_gives_each_cluster_its_gradient(small_cluster_game):
    game, x_star = small_cluster_game
    law = ns.distributed_cluster_observer_based(k1=4, k2=10, k3=20, k4=200, k5=50)
    loop = ns.closed_loop(game, law, ns.Graph.path(5))
    rest = loop.equilibrium_state(x_star)
    part = loop.law.gradient_info
    assert part.trees == (((1, 0),), (), ((4, 3),))
    # the field vanishes at rest, and away from x* the gradient each player gets at rest
    # of the estimators is block i of its cluster's gradient
    field = loop(0.0, rest)
    for leaf in (field.x, field.v, field.gradient["z"], field.gradient["zeta"]):
        assert np.max(np.abs(np.asarray(leaf))) < 1e-12
    x = x_star + np.linspace(-1.0, 1.0, 5)
    state = part.equilibrium(jnp.asarray(x), game)
    np.testing.assert_allclose(
        part.gradient(0.0, state, jnp.asarray(x), game), game.pseudo_gradient(x), atol=1e-12
    )


def test_linearisation_against_hand_written_jacobian():
    # two scalar players in one cluster, P_c(x) = M x + c with M from the costs by hand
    A = np.array([[2.0, 0.5], [-0.3, 1.5]])
    inner = ns.QuadraticGame(A, [1.0, -1.0])
    game = ns.ClusterGame(inner, [[0, 1]])
    M = A + np.array([[0.0, A[1, 0]], [A[0, 1], 0.0]])  # ∂f_1/∂x_0 = A_10 x_1, and back
    k1, k2, k3 = 3.0, 7.0, 11.0
    law = ns.observer_based(k1=k1, k2=k2, k3=k3)
    # state order (x, v, xbar, vbar): x' = v, v' = -k1 (M x + c) - k1 vbar = u,
    # xbar' = -k2 (xbar - x) + vbar, vbar' = -k3 (xbar - x) + u
    Z, eye = np.zeros((2, 2)), np.eye(2)
    u = [-k1 * M, Z, Z, -k1 * eye]
    J = np.block([
        [Z, eye, Z, Z],
        u,
        [k2 * eye, Z, -k2 * eye, eye],
        [u[0] + k3 * eye, u[1], u[2] - k3 * eye, u[3]],
    ])  # fmt: skip
    lin = ns.analysis.linearize(game, law)
    order = ["x", "v", "xbar", "vbar"]
    labels = lin.labels
    idx = [labels.index(f"{name}[{k}]") for name in order for k in range(2)]
    got = lin.matrix(coordinates="state")[np.ix_(idx, idx)]
    np.testing.assert_allclose(got, J, atol=1e-12)
    alpha = ns.analysis.spectral_abscissa(game, law)
    assert alpha == pytest.approx(np.max(np.linalg.eigvals(J).real), abs=1e-9)


# -- errors ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "clusters, match",
    [
        ([[0, 1]], r"leaves out player\(s\) \[2\]"),
        ([[0, 1], [1, 2]], "player 1 is in clusters\\[0\\] and clusters\\[1\\]"),
        ([[0, 1], [3], [2]], "names player 3"),
        ([[0, 1, 2], []], "clusters\\[1\\] is empty"),
        ([[0, 1.0], [2]], "integer player indices"),
        ([[0, True], [2]], "integer player indices"),
        ([[0, 1], 2], "clusters\\[1\\] must be a sequence"),
        ("012", "clusters must be a partition"),
        (3, "clusters must be a partition"),
        ([], "empty sequence"),
    ],
)
def test_clusters_that_are_not_a_partition(clusters, match):
    inner = ns.QuadraticGame(np.eye(3) * 2, np.ones(3))
    with pytest.raises(InputError, match=match) as err:
        ns.ClusterGame(inner, clusters)
    assert "clusters" in str(err.value)


def test_games_a_cluster_game_cannot_wrap():
    with pytest.raises(InputError, match="game must be a nashseek game"):
        ns.ClusterGame(np.eye(2), [[0, 1]])
    with pytest.raises(InputError, match="Cournot has none"):
        ns.ClusterGame(ns.games.Cournot(10.0, 1.0, [1.0, 2.0], [0.5, 0.5]), [[0, 1]])
    with pytest.raises(InputError, match="not symmetric"):
        ns.ClusterGame(ns.QuadraticGame([[2.0, 1.0], [0.0, 2.0]], [0.0, 0.0], [2]), [[0]])
    measured = ns.Game.from_values([lambda x: float(x[0] ** 2), lambda x: float(x[1] ** 2)])
    with pytest.raises(InputError, match="ValueGame gives only their values"):
        ns.ClusterGame(measured, [[0, 1]])
    game = ns.ClusterGame(ns.QuadraticGame(np.eye(2), np.ones(2)), [[0, 1]])
    with pytest.raises(InputError, match="already a ClusterGame"):
        ns.ClusterGame(game, [[0, 1]])
    with pytest.raises(InputError, match="cluster index must be in"):
        game.members(1)
    squares = ns.Game([lambda x: x[0] ** 2, lambda x: x[1] ** 2])
    with pytest.raises(InputError, match="as_quadratic needs"):
        ns.ClusterGame(squares, [[0, 1]]).as_quadratic()


def test_cournot_firms_input_errors():
    with pytest.raises(InputError, match="plants must be a sequence"):
        ns.games.cournot_firms(3)
    with pytest.raises(InputError, match="at least one firm"):
        ns.games.cournot_firms([])
    with pytest.raises(InputError, match=r"plants\[1\] must be an integer >= 1"):
        ns.games.cournot_firms([2, 0])
    with pytest.raises(InputError, match="d must be positive"):
        ns.games.cournot_firms([1, 1], d=[0.5, -0.1])
    with pytest.raises(InputError, match="c must"):
        ns.games.cournot_firms([1, 1], c=[1.0, 2.0, 3.0])


def test_disconnected_cluster_subgraph_is_refused(small_cluster_game):
    game, _ = small_cluster_game
    law = ns.distributed_cluster_filter_based(k1=4, k2=40, k3=200, k4=50)
    # the star's leaves 3 and 4 hear each other only through the hub 0, outside their cluster
    with pytest.raises(GraphError, match=r"cluster 2 \(players \[3, 4\]\) is not connected"):
        ns.closed_loop(game, law, ns.Graph.star(5))


def test_cluster_law_needs_a_cluster_game_and_a_fixed_graph(small_cluster_game):
    game, _ = small_cluster_game
    law = ns.distributed_cluster_filter_based(k1=4, k2=40, k3=200, k4=50)
    with pytest.raises(InputError, match="game must be a ns.ClusterGame"):
        ns.closed_loop(game.game, law, ns.Graph.ring(5))
    schedule = ns.GraphSchedule.periodic([ns.Graph.ring(5), ns.Graph.path(5)], 1.0)
    with pytest.raises(GraphError, match="one fixed ns.Graph.*no form for a switching schedule"):
        ns.closed_loop(game, law, schedule, horizon=2.0)
    with pytest.raises(InputError, match="not bound to a graph"):
        law.gradient_info.init(jnp.zeros(5), game)
    with pytest.raises(InputError, match="tracking_label"):
        ns.laws.ClusterConsensus(1.0, 1.0, label="k3", tracking_label="k3")
    assert law.gains() == {"k1": 4.0, "k2": 40.0, "k3": 200.0, "k4": 50.0}
    faster = law.with_gains(k4=80.0, k3=100.0)
    assert faster.gains() == {"k1": 4.0, "k2": 40.0, "k3": 100.0, "k4": 80.0}


def test_quadratic_shortcut_agrees_with_differentiating_the_costs():
    inner = ns.games.random_quadratic_game([1, 2, 1, 1], seed=4)
    clusters = [[0, 2], [1, 3]]
    fast = ns.ClusterGame(inner, clusters)
    slow = ns.ClusterGame(ns.Game(list(inner.costs), inner.dims), clusters)
    rng = np.random.default_rng(0)
    points, x = rng.normal(size=(4, 5)), rng.normal(size=5)
    # one program per game for both methods (and the costs' Jacobian with the slow one's)
    run = eqx.filter_jit(
        lambda game, p, x: (game.player_gradients(p), game.cluster_partials(p), game.jacobian(x))
    )
    ours, theirs = run(fast, points, x), run(slow, points, x)
    for name, a, b in zip(("player_gradients", "cluster_partials"), ours, theirs, strict=False):
        np.testing.assert_allclose(a, b, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(fast.jacobian(), theirs[2], atol=1e-12)
    np.testing.assert_allclose(ours[2], theirs[2], atol=1e-12)
    with pytest.raises(InputError, match="x must be given"):
        slow.jacobian()


def test_docstring_examples():
    import doctest

    failures, _ = doctest.testmod(ns.domain.cluster, verbose=False)
    assert failures == 0


def test_distributed_linearisation_against_hand_written_field():
    # two scalar players in one cluster, linked; the equations of ClusterConsensus and the
    # observer written out by hand for this case, in numpy
    A, c = np.array([[2.0, 0.5], [-0.3, 1.5]]), np.array([1.0, -1.0])
    game = ns.ClusterGame(ns.QuadraticGame(A, c), [[0, 1]])
    k1, k2, k3, k4, k5 = 3.0, 7.0, 11.0, 13.0, 5.0
    law = ns.distributed_cluster_observer_based(k1=k1, k2=k2, k3=k3, k4=k4, k5=k5)
    graph = ns.Graph.path(2)

    def field(s):
        x, v, z, zeta, xbar, vbar = s[0:2], s[2:4], s[4:8].reshape(2, 2), s[8:10], s[10:12], s[12:]
        # ∇f_0 = [A00 z0 + A01 z1 + c0, A01 z0], ∇f_1 = [A10 z1, A11 z1 + A10 z0 + c1]
        g0 = np.array([A[0, 0] * z[0, 0] + A[0, 1] * z[0, 1] + c[0], A[0, 1] * z[0, 0]])
        g1 = np.array([A[1, 0] * z[1, 1], A[1, 1] * z[1, 1] + A[1, 0] * z[1, 0] + c[1]])
        y0, y1 = 2 * g0 + zeta, 2 * g1 - zeta  # the tree edge: child 1, parent 0
        u = -k1 * (np.array([y0[0], y1[1]]) + vbar)
        dz = -k4 * np.array([
            [z[0, 0] - z[1, 0], (z[0, 1] - z[1, 1]) + (z[0, 1] - x[1])],
            [(z[1, 0] - z[0, 0]) + (z[1, 0] - x[0]), z[1, 1] - z[0, 1]],
        ])  # fmt: skip
        dzeta = k5 * (y1 - y0)
        dxbar = -k2 * (xbar - x) + vbar
        dvbar = -k3 * (xbar - x) + u
        return np.concatenate([v, u, dz.ravel(), dzeta, dxbar, dvbar])

    size = 14
    J = np.column_stack([field(e) - field(np.zeros(size)) for e in np.eye(size)])
    lin = ns.analysis.linearize(game, law, graph)
    names = ["x[0]", "x[1]", "v[0]", "v[1]", "z[0,0]", "z[0,1]", "z[1,0]", "z[1,1]"]
    names += ["zeta[0]", "zeta[1]", "xbar[0]", "xbar[1]", "vbar[0]", "vbar[1]"]
    idx = [lin.labels.index(name) for name in names]
    np.testing.assert_allclose(lin.matrix()[np.ix_(idx, idx)], J, atol=1e-12)
    # and the rest point is the cluster equilibrium, where the field vanishes
    x_star = ns.nash_equilibrium(game)
    rest = np.concatenate([x_star, np.zeros(2), np.tile(x_star, 2)])
    zeta_star = np.asarray(lin.at.gradient["zeta"])
    rest = np.concatenate([rest, zeta_star, x_star, np.zeros(2)])
    np.testing.assert_allclose(field(rest), 0.0, atol=1e-12)
    alpha = ns.analysis.spectral_abscissa(game, law, graph)
    assert alpha == pytest.approx(np.max(np.linalg.eigvals(J).real), abs=1e-9)
    assert alpha < 0
