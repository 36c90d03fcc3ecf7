"""The structured IMEX solver: its factored solve, its order, and its agreement
with the plain path on the distributed laws."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest
import scipy.linalg

import nashseek as ns
from nashseek.errors import InputError


def _dense_column_matrices(graph, owner, sigma):
    A = graph.adjacency
    L = np.diag(A.sum(axis=1)) - A
    return [np.eye(len(A)) + sigma * (L + np.diag(A[:, j])) for j in owner]


@pytest.mark.parametrize(
    "graph, owner",
    [
        (ns.Graph.from_networkx(nx.random_regular_graph(3, 12, seed=1)), np.arange(12)),
        # vector actions, a weighted irregular graph (degrees 1 to 3)
        (
            ns.Graph.from_adjacency(
                np.array(
                    [
                        [0, 2.0, 0, 0, 0.5],
                        [2.0, 0, 1.5, 0, 0],
                        [0, 1.5, 0, 1.0, 0],
                        [0, 0, 1.0, 0, 3.0],
                        [0.5, 0, 0, 3.0, 0],
                    ]
                )
            ),
            np.array([0, 0, 1, 2, 2, 2, 3, 4]),
        ),
        (ns.Graph.star(6), np.arange(6)),
    ],
)
@pytest.mark.parametrize("sigma", [1e-3, 0.7, 250.0, 1e6, 1e10])
def test_consensus_factors_solve_each_column_exactly(graph, owner, sigma):
    # large σ (long steps, theorem-sized gains) too: the solution is then of size 1/σ, and a
    # solve that cancelled O(1) terms would lose log10 σ digits
    factors = ns.ConsensusFactors.build(graph.operator(), owner)
    R = np.random.default_rng(3).normal(size=(graph.n_players, owner.size))
    W = np.asarray(factors.solve(sigma, jnp.asarray(R)))
    for c, M in enumerate(_dense_column_matrices(graph, owner, sigma)):
        exact = np.linalg.solve(M, R[:, c])
        assert np.linalg.norm(W[:, c] - exact) <= 1e-12 * np.linalg.norm(exact)
        assert np.linalg.norm(M @ W[:, c] - R[:, c]) <= 1e-12 * np.linalg.norm(R[:, c])


class _Linear(ns.AbstractLinearSplit):
    """y' = (J + E) y with J stiff (implicit) and E mild (explicit)."""

    J: jax.Array

    def mv(self, y):
        return self.J @ y

    def solve(self, s, r, factored=None):
        return jnp.linalg.solve(jnp.eye(self.J.shape[0]) - s * self.J, r)


def _linear_problem(stiffness):
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    J = -Q @ np.diag(np.geomspace(1.0, stiffness, 6)) @ Q.T
    E = 0.5 * rng.normal(size=(6, 6))
    return jnp.asarray(J), jnp.asarray(E), jnp.asarray(rng.normal(size=6))


@pytest.mark.parametrize("order", [3, 4, 5])
def test_imex_converges_at_its_order_to_the_matrix_exponential(order):
    # mild stiffness, so that the steps are in the asymptotic range of every order
    J, E, y0 = _linear_problem(4.0)
    exact = scipy.linalg.expm(np.asarray(J + E) * 1.0) @ np.asarray(y0)
    errors = []
    for dt in (0.1, 0.05, 0.025):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(lambda t, y, args: (J + E) @ y),
            ns.IMEX(split=_Linear(J), method_order=order),
            0.0, 1.0, dt, y0, stepsize_controller=diffrax.ConstantStepSize(),
        )  # fmt: skip
        errors.append(np.abs(np.asarray(sol.ys[-1]) - exact).max())
    observed = np.log2(errors[1] / errors[2])
    assert order - 0.2 < observed < order + 0.5, (errors, observed)


def test_imex_takes_long_steps_on_a_stiff_linear_part():
    # the structure of the consensus: mild states a' = E a drive stiff ones,
    # b' = -Λ (b - C a), and the whole stiff equation (the drive included) is J
    rng = np.random.default_rng(1)
    E = jnp.asarray(0.5 * rng.normal(size=(3, 3)) - np.eye(3))
    lam = jnp.asarray(np.geomspace(1e3, 1e7, 4))
    C = jnp.asarray(rng.normal(size=(4, 3)))
    J = jnp.block([[jnp.zeros((3, 3)), jnp.zeros((3, 4))], [lam[:, None] * C, -jnp.diag(lam)]])
    full = J + jnp.block([[E, jnp.zeros((3, 4))], [jnp.zeros((4, 7))]])
    y0 = jnp.asarray(rng.normal(size=7))
    exact = scipy.linalg.expm(np.asarray(full) * 5.0) @ np.asarray(y0)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: full @ y),
        ns.IMEX(split=_Linear(J)),
        0.0, 5.0, None, y0,
        stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-10),
        max_steps=100_000,
    )  # fmt: skip
    np.testing.assert_allclose(np.asarray(sol.ys[-1]), exact, rtol=1e-6, atol=1e-9)
    # an explicit solver would need about 1e7 * 5 / 3.5 = 1.4e7 steps; the IMEX steps
    # are limited by accuracy (the stage order of the ESDIRK part), not stability
    assert int(sol.stats["num_steps"]) < 20_000


def _small_game():
    # two-dimensional actions for two of the five players
    rng = np.random.default_rng(5)
    n = 7
    M = rng.normal(size=(n, n))
    A = M @ M.T / n + 2.0 * np.eye(n)
    return ns.QuadraticGame(A, rng.normal(size=n), dims=(2, 1, 2, 1, 1))


CASES = {
    "cournot": lambda: (
        ns.games.Cournot.random(12, seed=1),
        ns.Graph.from_networkx(nx.random_regular_graph(3, 12, seed=2)),
    ),
    "vector": lambda: (_small_game(), ns.Graph.ring(5)),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize(
    "law",
    [
        ns.distributed_filter_based(k1=1.0, k2=6.0, k3=60.0),
        ns.distributed_observer_based(k1=1.0, k2=4.0, k3=4.0, k4=60.0),
        ns.distributed_filter_based(k1=1.0, k2=6.0, k3=60.0, self_estimate="measured"),
    ],
    ids=["filter", "observer", "filter-measured"],
)
def test_imex_agrees_with_the_plain_path_on_small_networks(case, law):
    game, graph = CASES[case]()
    x0 = np.linspace(-1.0, 1.0, game.n)
    kw = dict(graph=graph, n_points=41, rtol=1e-11, atol=1e-13, max_steps=500_000)
    plain = ns.simulate(game, law, x0, 8.0, solver="tsit5", **kw)
    imex = ns.simulate(game, law, x0, 8.0, solver="imex", **kw)
    assert imex.stats["solver"] == "IMEX"
    np.testing.assert_allclose(imex.x, plain.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(imex.v, plain.v, rtol=0, atol=1e-9)
    z_imex, z_plain = imex.estimates["z"], plain.estimates["z"]
    np.testing.assert_allclose(z_imex, z_plain, rtol=0, atol=1e-9)


def test_split_is_exact_and_its_solve_inverts_it():
    game, graph = CASES["vector"]()
    law = ns.distributed_observer_based(k1=1.0, k2=4.0, k3=4.0, k4=60.0)
    loop = ns.closed_loop(game, law, graph)
    split = loop.linear_split()
    rng = np.random.default_rng(0)
    s = loop.initial_state(rng.normal(size=game.n), rng.normal(size=game.n))
    s = s._replace(gradient={"z": jnp.asarray(rng.normal(size=(5, game.n)))})
    explicit, linear, full = split.explicit(None, 0.0, s), split.mv(s), loop(0.0, s)
    leaves = [jax.tree_util.tree_leaves(t) for t in (explicit, linear, full)]
    for a, b, c in zip(*leaves, strict=True):
        np.testing.assert_allclose(np.asarray(a + b), np.asarray(c), rtol=1e-12, atol=1e-12)
    w = split.solve(0.3, s)
    back = jax.tree_util.tree_map(lambda a, b: a - 0.3 * b, w, split.mv(w))
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(s), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-11, atol=1e-11)


def _scale(N):
    game = ns.games.Cournot.random(N, seed=0)
    graph = ns.Graph.from_networkx(nx.random_regular_graph(6, N, seed=0))
    return game, graph, ns.distributed_filter_based(k1=1.0, k2=6.0, k3=4.0 * N)


def test_auto_picks_imex_for_the_scale_problem_and_matches_a_tight_reference():
    game, graph, law = _scale(100)
    solver, reason = ns.choose_solver(ns.closed_loop(game, law, graph), 0.0, 100.0, "state")
    assert isinstance(solver, ns.IMEX) and "stiff" in reason
    # the full horizon, at a loose tolerance, reaches the closed-form equilibrium
    res = ns.simulate(game, law, np.zeros(100), 100.0, graph=graph, n_points=11, rtol=1e-6,
                      atol=1e-8)  # fmt: skip
    assert res.stats["solver"] == "IMEX"
    x_star = game.closed_form_equilibrium()
    assert np.linalg.norm(res.final_x - x_star) / np.linalg.norm(x_star) < 1e-6
    # and the start of the run agrees with a tight-tolerance explicit integration
    kw = dict(graph=graph, n_points=7, save="signals")
    ref = ns.simulate(game, law, np.zeros(100), 1.5, solver="tsit5", rtol=1e-11, atol=1e-13, **kw)
    ours = ns.simulate(game, law, np.zeros(100), 1.5, solver="imex", **kw)
    np.testing.assert_allclose(ours.x, ref.x, rtol=0, atol=1e-8 * np.abs(ref.x).max())
    np.testing.assert_allclose(
        ours.estimates["consensus_error"], ref.estimates["consensus_error"], rtol=1e-6, atol=1e-9
    )


def test_auto_keeps_the_explicit_solver_where_it_is_cheap():
    game, graph, law = _scale(10)
    solver, reason = ns.choose_solver(ns.closed_loop(game, law, graph), 0.0, 100.0, "state")
    assert isinstance(solver, diffrax.Tsit5) and "players" in reason
    # the paper's example keeps the solver it was checked with
    paper = ns.games.connectivity_game_quadratic()
    loop = ns.closed_loop(
        paper, ns.distributed_filter_based(k1=2.0, k2=5.0, k3=300.0), ns.Graph.ring(5)
    )
    assert isinstance(ns.choose_solver(loop, 0.0, 30.0, "state")[0], diffrax.Tsit5)
    solver, reason = ns.choose_solver(
        ns.closed_loop(paper, ns.observer_based(k1=1, k2=2, k3=3)), 0, 30, "state"
    )
    assert isinstance(solver, diffrax.Tsit5) and "no stiff linear part" in reason


def test_imex_refuses_what_it_cannot_run():
    game, graph, law = _scale(8)
    with pytest.raises(InputError, match="solver='imex' needs a law with a stiff linear part"):
        ns.simulate(game, ns.filter_based(k1=1.0, k2=5.0), np.zeros(8), 1.0, solver="imex")
    schedule = ns.GraphSchedule.periodic([graph, ns.Graph.ring(8)], dwell=0.5)
    with pytest.raises(InputError, match="switching schedule"):
        ns.simulate(game, law, np.zeros(8), 1.0, graph=schedule, solver="imex")
    with pytest.raises(InputError, match="coordinates='state'"):
        ns.simulate(game, law, np.zeros(8), 1.0, graph=graph, solver="imex", coordinates="errors")
    with pytest.raises(InputError, match="deterministic"):
        ns.simulate(game, law, np.zeros(8), 1.0, graph=graph, solver=ns.IMEX(),
                    noise=ns.MeasurementNoise(sigma_x=0.01))  # fmt: skip
    with pytest.raises(InputError, match="simulate_batch does not run it"):
        ns.simulate_batch(game, law, np.zeros((2, 8)), 1.0, graph=graph, solver="imex")
    with pytest.raises(InputError, match="method_order"):
        ns.IMEX(method_order=2)
    with pytest.raises(InputError, match="'auto'"):
        ns.simulate(game, law, np.zeros(8), 1.0, graph=graph, solver="imx")


def test_solve_with_a_prebuilt_split_jits_and_vmaps_over_gains():
    game = ns.games.Cournot.random(8, seed=0)
    graph = ns.Graph.ring(8)
    loop = ns.closed_loop(game, ns.distributed_filter_based(k1=1.0, k2=6.0, k3=40.0), graph)
    s0 = loop.initial_state(np.zeros(8))
    ts = np.linspace(0.0, 2.0, 3)
    with pytest.raises(InputError, match="build its split first"):
        jax.jit(lambda lp, s: ns.solve(lp, s, ts, solver=ns.IMEX()).x)(loop, s0)
    solver = ns.IMEX(split=loop.linear_split())
    other = ns.closed_loop(game, loop.law, ns.Graph.path(8))
    with pytest.raises(InputError, match="factored for another graph"):
        ns.solve(other, s0, ts, solver=solver)

    def final(k3):
        member = eqx.tree_at(lambda lp: lp.law.gradient_info.gain, loop, k3)
        return ns.solve(member, s0, ts, solver=solver, rtol=1e-10, atol=1e-12).x[-1]

    k3s = jnp.array([20.0, 40.0, 80.0])
    batched = jax.vmap(final)(k3s)
    for k3, row in zip(k3s, batched, strict=True):
        law = ns.distributed_filter_based(k1=1.0, k2=6.0, k3=float(k3))
        one = ns.simulate(game, law, np.zeros(8), 2.0, graph=graph, ts=ts, solver="tsit5",
                          rtol=1e-10, atol=1e-12)  # fmt: skip
        np.testing.assert_allclose(np.asarray(row), one.x[-1], rtol=0, atol=1e-8)


def test_a_part_that_only_factors_its_dynamics_gets_the_generic_explicit_rest():
    from nashseek.laws import AbstractLinearGradientInformation
    from nashseek.laws.filter import HighPassFilter
    from nashseek.laws.gradient import ConsensusEstimate, FullInformation

    class GenericRest(ConsensusEstimate):
        explicit_rhs = AbstractLinearGradientInformation.explicit_rhs  # rhs - J, computed

    game, graph = CASES["cournot"]()
    law = ns.SeekingLaw(1.0, GenericRest(60.0, label="k3"), HighPassFilter(6.0), name="generic")
    kw = dict(graph=graph, n_points=5, rtol=1e-10, atol=1e-12)
    x0 = np.linspace(-1.0, 1.0, game.n)
    imex = ns.simulate(game, law, x0, 3.0, solver="imex", **kw)
    plain = ns.simulate(game, law, x0, 3.0, solver="tsit5", **kw)
    np.testing.assert_allclose(imex.x, plain.x, rtol=0, atol=1e-8)
    # a part without the ability has none of its methods, and no split
    assert not isinstance(FullInformation(), AbstractLinearGradientInformation)
    assert not hasattr(FullInformation(), "linear_rhs")
    full = ns.SeekingLaw(1.0, FullInformation(), HighPassFilter(6.0), name="centralized")
    assert ns.closed_loop(game, full, graph).linear_split() is None
