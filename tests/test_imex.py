"""The structured IMEX solver: its factored solve, its order, and its agreement
with the plain path on the distributed laws."""

import functools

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
from nashseek.laws import AbstractLinearGradientInformation
from nashseek.laws.filter import HighPassFilter
from nashseek.laws.gradient import ConsensusEstimate, FullInformation

#: One compiled consensus solve per graph shape: σ and the right-hand side are traced, so
#: the five σ of a graph share it (run eagerly, each graph cost ~85 small compiles).
_consensus_solve = eqx.filter_jit(lambda factors, sigma, R: factors.solve(sigma, R))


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
    W = np.asarray(_consensus_solve(factors, jnp.asarray(sigma), jnp.asarray(R)))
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
    # one term object and a traced dt: the three step sizes run one compiled program
    term = diffrax.ODETerm(lambda t, y, args: (J + E) @ y)
    errors = []
    for dt in (0.1, 0.05, 0.025):
        sol = diffrax.diffeqsolve(
            term, ns.IMEX(split=_Linear(J), method_order=order),
            0.0, 1.0, jnp.asarray(dt), y0, stepsize_controller=diffrax.ConstantStepSize(),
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


@functools.cache
def _case(name):
    """The (game, graph) of a case, built once: the tests of one case share their objects."""
    return CASES[name]()


class GenericRest(ConsensusEstimate):
    """The consensus with the generic explicit rest ``rhs - J`` (computed) instead of its
    own shortcut: its field (``rhs``) is the consensus's, only the IMEX split differs."""

    explicit_rhs = AbstractLinearGradientInformation.explicit_rhs


LAWS = {
    "filter": ns.distributed_filter_based(k1=1.0, k2=6.0, k3=60.0),
    "observer": ns.distributed_observer_based(k1=1.0, k2=4.0, k3=4.0, k4=60.0),
    "filter-measured": ns.distributed_filter_based(
        k1=1.0, k2=6.0, k3=60.0, self_estimate="measured"
    ),
    # the filter law's gains and field, with the generic explicit rest
    "generic": ns.SeekingLaw(
        1.0, GenericRest(60.0, label="k3"), HighPassFilter(6.0), name="generic"
    ),
}

#: The end-to-end agreement runs: tolerances tight enough for 1e-9 agreement over the
#: horizon. ``test_solve_with_a_prebuilt_split_jits_and_vmaps_over_gains`` runs its
#: Tsit5 reference with the same options on the "cournot" case, so it shares the
#: compiled program of the filter law's plain run here.
AGREE = dict(rtol=1e-11, atol=1e-13, max_steps=500_000)
AGREE_POINTS = 41


@eqx.filter_jit
def _split_parts(loop, split, s, sigma):
    """The split's pieces at the state ``s``, in one compiled program per loop."""
    w = split.solve(sigma, s)
    return {
        "explicit": split.explicit(None, 0.0, s),
        "linear": split.mv(s),
        "full": loop(0.0, s),
        "w": w,
        "back": jax.tree_util.tree_map(lambda a, b: a - sigma * b, w, split.mv(w)),
        "w_factored": split.solve(sigma, s, split.factor(sigma)),
    }


@pytest.mark.fast_cases(2)
@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("law_id", sorted(LAWS))
def test_split_is_exact_and_its_solve_inverts_it(case, law_id):
    """For every law and case (the generic explicit rest included): explicit + linear is
    the loop's field at a random state, and the factored solve inverts ``I - σ J``.

    The end-to-end agreement below runs the IMEX integration itself on some of these
    combinations; this check covers the split of each of them (what differs between
    laws and games in an IMEX run) at the cost of a field evaluation."""
    game, graph = _case(case)
    loop = ns.closed_loop(game, LAWS[law_id], graph)
    assert loop.imex_obstacle("state") is None, (case, law_id)
    split = loop.linear_split()
    assert split is not None, (case, law_id)
    rng = np.random.default_rng(0)
    s = loop.initial_state(rng.normal(size=game.n), rng.normal(size=game.n))
    s = s._replace(
        gradient={"z": jnp.asarray(rng.normal(size=(game.n_players, game.n)))},
        velocity=jax.tree_util.tree_map(
            lambda a: jnp.asarray(rng.normal(size=np.shape(a))), s.velocity
        ),
    )
    parts = _split_parts(loop, split, s, jnp.asarray(0.3))
    leaves = {k: jax.tree_util.tree_leaves(v) for k, v in parts.items()}
    for a, b, c in zip(leaves["explicit"], leaves["linear"], leaves["full"], strict=True):
        np.testing.assert_allclose(
            np.asarray(a + b), np.asarray(c), rtol=1e-12, atol=1e-12, err_msg=f"{case}-{law_id}"
        )
    for a, b in zip(leaves["back"], jax.tree_util.tree_leaves(s), strict=True):
        np.testing.assert_allclose(
            np.asarray(a), np.asarray(b), rtol=1e-11, atol=1e-11, err_msg=f"{case}-{law_id}"
        )
    for a, b in zip(leaves["w_factored"], leaves["w"], strict=True):
        np.testing.assert_allclose(
            np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12, err_msg=f"{case}-{law_id}"
        )


@pytest.mark.slow
@pytest.mark.parametrize(
    "case, law_id",
    [
        ("cournot", "filter"),
        # the IMEX integration is law-agnostic given the split (checked for every law and
        # case above): a second end-to-end run, another law on vector actions, is in the
        # full suite only
        pytest.param("vector", "observer", marks=pytest.mark.slow),
    ],
    ids=["filter-cournot", "observer-vector"],
)
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_imex_agrees_with_the_plain_path_on_small_networks(case, law_id):
    game, graph = _case(case)
    law = LAWS[law_id]
    x0 = np.linspace(-1.0, 1.0, game.n)
    kw = dict(graph=graph, n_points=AGREE_POINTS, **AGREE)
    plain = ns.simulate(game, law, x0, 8.0, solver="tsit5", **kw)
    imex = ns.simulate(game, law, x0, 8.0, solver="imex", **kw)
    assert imex.stats["solver"] == "IMEX"
    np.testing.assert_allclose(imex.x, plain.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(imex.v, plain.v, rtol=0, atol=1e-9)
    z_imex, z_plain = imex.estimates["z"], plain.estimates["z"]
    np.testing.assert_allclose(z_imex, z_plain, rtol=0, atol=1e-9)


def _scale(N):
    game = ns.games.Cournot.random(N, seed=0)
    graph = ns.Graph.from_networkx(nx.random_regular_graph(6, N, seed=0))
    return game, graph, ns.distributed_filter_based(k1=1.0, k2=6.0, k3=4.0 * N)


def _auto_choice(N, t1=100.0):
    game, graph, law = _scale(N)
    return ns.choose_solver(ns.closed_loop(game, law, graph), 0.0, t1, "state")


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_auto_picks_imex_for_the_scale_problem_and_matches_a_tight_reference():
    # the automatic choice on the 100-player scale problem (NumPy only, no run)
    solver, reason = _auto_choice(100)
    assert isinstance(solver, ns.IMEX) and "stiff" in reason
    # the runs on a 40-player network of the same family (6-regular, k3 = 4 N): the
    # choice is the same there, and each IMEX step costs ~1/15 of a 100-player one
    N = 40
    game, graph, law = _scale(N)
    solver, reason = _auto_choice(N)
    assert isinstance(solver, ns.IMEX) and "stiff" in reason
    # both IMEX runs (solver=None picks it, and solver="imex") save the same 7 signal
    # times, so they share one compiled program; t1 and the tolerances are leaves
    kw = dict(graph=graph, n_points=7, save="signals")
    # the full horizon, at a loose tolerance, reaches the closed-form equilibrium
    res = ns.simulate(game, law, np.zeros(N), 100.0, rtol=1e-6, atol=1e-8, **kw)
    assert res.stats["solver"] == "IMEX"
    x_star = game.closed_form_equilibrium()
    assert np.linalg.norm(res.final_x - x_star) / np.linalg.norm(x_star) < 1e-6
    # and the start of the run agrees with a tight-tolerance explicit integration
    ref = ns.simulate(game, law, np.zeros(N), 1.5, solver="tsit5", rtol=1e-11, atol=1e-13, **kw)
    ours = ns.simulate(game, law, np.zeros(N), 1.5, solver="imex", **kw)
    assert ours.stats["solver"] == "IMEX"
    np.testing.assert_allclose(ours.x, ref.x, rtol=0, atol=1e-8 * np.abs(ref.x).max())
    np.testing.assert_allclose(
        ours.estimates["consensus_error"], ref.estimates["consensus_error"], rtol=1e-6, atol=1e-9
    )


def test_auto_keeps_the_explicit_solver_where_it_is_cheap():
    # (and picks IMEX on the 100-player scale problem: the run is in the slow test above)
    solver, reason = _auto_choice(100)
    assert isinstance(solver, ns.IMEX) and "stiff" in reason
    solver, reason = _auto_choice(10)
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
    with pytest.raises(InputError, match=r"\(it runs on a switching schedule\)"):
        ns.simulate(game, law, np.zeros(8), 1.0, graph=schedule, solver="imex")
    # a constrained law on a fixed graph: no switching schedule is blamed
    box = ns.LinearConstraints(np.ones((1, 8)), [4.0])
    with pytest.raises(InputError, match=r"has none here \(its gradient part declares no"):
        ns.simulate(game, ns.with_constraints(law, box), np.zeros(8), 1.0, graph=graph,
                    solver="imex")  # fmt: skip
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


@pytest.mark.slow
def test_solve_with_a_prebuilt_split_jits_and_vmaps_over_gains():
    # the "cournot" case of the agreement test, whose Tsit5 program the reference shares
    game, graph = _case("cournot")
    loop = ns.closed_loop(game, ns.distributed_filter_based(k1=1.0, k2=6.0, k3=40.0), graph)
    s0 = loop.initial_state(np.zeros(game.n))
    ts = np.linspace(0.0, 2.0, AGREE_POINTS)
    with pytest.raises(InputError, match="build its split first"):
        jax.jit(lambda lp, s: ns.solve(lp, s, ts, solver=ns.IMEX()).x)(loop, s0)
    solver = ns.IMEX(split=loop.linear_split())
    other = ns.closed_loop(game, loop.law, ns.Graph.ring(game.n_players))
    with pytest.raises(InputError, match="factored for another graph"):
        ns.solve(other, s0, ts, solver=solver)

    def path(k3):
        member = eqx.tree_at(lambda lp: lp.law.gradient_info.gain, loop, k3)
        return ns.solve(member, s0, ts, solver=solver, rtol=1e-10, atol=1e-12).x

    k3s = jnp.array([20.0, 40.0, 80.0])
    batched = jax.vmap(path)(k3s)
    for k3, rows in zip(k3s, batched, strict=True):
        law = ns.distributed_filter_based(k1=1.0, k2=6.0, k3=float(k3))
        one = ns.simulate(game, law, np.zeros(game.n), 2.0, graph=graph, ts=ts, solver="tsit5",
                          **AGREE)  # fmt: skip
        np.testing.assert_allclose(np.asarray(rows), one.x, rtol=0, atol=1e-8, err_msg=f"k3={k3}")


def test_a_part_that_only_factors_its_dynamics_gets_the_generic_explicit_rest():
    """The generic explicit rest (``rhs - J``, computed) gives an exact split:
    ``test_split_is_exact_and_its_solve_inverts_it[generic-*]`` checks it on both cases
    (explicit + linear = the field, and the solve); here, that it is the same explicit
    part as the consensus's own shortcut, and that a part without the ability has none."""
    game, graph = _case("cournot")
    generic = ns.closed_loop(game, LAWS["generic"], graph).linear_split()
    own = ns.closed_loop(game, LAWS["filter"], graph).linear_split()
    rng = np.random.default_rng(1)
    s = own.loop.initial_state(rng.normal(size=game.n), rng.normal(size=game.n))
    s = s._replace(gradient={"z": jnp.asarray(rng.normal(size=(game.n_players, game.n)))})
    sigma = jnp.asarray(0.3)
    mine, theirs = (
        _split_parts(generic.loop, generic, s, sigma),
        _split_parts(own.loop, own, s, sigma),
    )
    for key in ("explicit", "linear", "full", "w"):
        for a, b in zip(*(jax.tree_util.tree_leaves(p[key]) for p in (mine, theirs)), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12,
                                       err_msg=key)  # fmt: skip
    # a part without the ability has none of its methods, and no split
    assert not isinstance(FullInformation(), AbstractLinearGradientInformation)
    assert not hasattr(FullInformation(), "linear_rhs")
    full = ns.SeekingLaw(1.0, FullInformation(), HighPassFilter(6.0), name="centralized")
    assert ns.closed_loop(game, full, graph).linear_split() is None
