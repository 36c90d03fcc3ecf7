"""Bad input raises an InputError (or GraphError) whose message names the argument;
a diverging run raises SimulationDivergedError with the time it happened."""

from __future__ import annotations

import re

import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest
import scipy.optimize

import _cases
import nashseek as ns
from _cases import T1

InputError = ns.errors.InputError
GraphError = ns.errors.GraphError

GAIN_NAMES = _cases.GAIN_NAMES
BAD_GAINS = [0, 0.0, -1.0, -np.inf, np.nan, np.inf, True, False, None, "fast", [], 1j]


# ---------------------------------------------------------------------------
# gains
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("bad", BAD_GAINS, ids=repr)
@pytest.mark.parametrize("kind,name", [(k, n) for k, names in GAIN_NAMES.items() for n in names])
def test_bad_gain_is_rejected_by_name(kind, name, bad):
    gains = {k: 2.0 for k in GAIN_NAMES[kind]}
    gains[name] = bad
    with pytest.raises(InputError, match=rf"\b{name} must be a positive finite number"):
        _cases.CONSTRUCTORS[kind](**gains)


def test_numpy_bool_gain_is_rejected():
    with pytest.raises(InputError, match="k1"):
        ns.velocity_feedback(k1=np.True_)


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_missing_gain_is_a_type_error(kind):
    # keyword-only constructors: forgetting a gain is a plain TypeError naming it
    gains = {k: 2.0 for k in GAIN_NAMES[kind][:-1]}
    with pytest.raises(TypeError, match=GAIN_NAMES[kind][-1]):
        _cases.CONSTRUCTORS[kind](**gains)


# ---------------------------------------------------------------------------
# games
# ---------------------------------------------------------------------------
def scalar_cost(x):
    return jnp.sum(x**2)


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: ns.Game([scalar_cost] * 3, dims=[1, 1]), "dims has 2 entries but there are 3"),
        (lambda: ns.Game([scalar_cost] * 2, dims=[1, 0]), r"dims\[1\] must be a positive int"),
        (lambda: ns.Game([scalar_cost] * 2, dims=[1, -2]), r"dims\[1\] must be a positive int"),
        (lambda: ns.Game([scalar_cost] * 2, dims=[1, 1.5]), r"dims\[1\] must be a positive int"),
        (lambda: ns.Game([scalar_cost] * 2, dims=[1, True]), r"dims\[1\] must be a positive int"),
        (lambda: ns.Game([scalar_cost] * 2, dims=[1, "2"]), r"dims\[1\] must be a positive int"),
        (lambda: ns.Game([scalar_cost] * 2, dims=2), "dims must be a sequence"),
        (lambda: ns.Game([scalar_cost] * 2, dims=[]), "dims"),
        (lambda: ns.Game(scalar_cost, dims=[1]), "costs must be a sequence"),
        (lambda: ns.Game([], dims=[]), "costs"),
        (lambda: ns.Game([scalar_cost, 3.0], dims=[1, 1]), r"costs\[1\] must be callable"),
        (
            lambda: ns.Game([scalar_cost, lambda x: 2 * x], dims=[1, 2]),
            r"costs\[1\] must return a scalar",
        ),
        (
            lambda: ns.Game([scalar_cost, lambda x: x[:1]], dims=[1, 1]),
            r"costs\[1\] must return a scalar",
        ),
        (
            lambda: ns.Game([lambda x: x[0] @ x[1]], dims=[1]),
            r"costs\[0\] could not be evaluated",
        ),
        (
            lambda: ns.Game.from_indexed_cost(lambda i, x: x * i, dims=[1, 1]),
            r"cost\(i, x\) must return a scalar",
        ),
        (lambda: ns.Game.from_indexed_cost(3, dims=[1]), "cost must be callable"),
        (lambda: ns.Game.from_indexed_cost(lambda i, x: x[0], dims=[0]), r"dims\[0\]"),
        (lambda: ns.QuadraticGame(np.ones((2, 3)), [0, 0]), "A must be a square"),
        (lambda: ns.QuadraticGame(np.eye(2), [0, 0, 0]), r"c must have shape \(2,\)"),
        (lambda: ns.QuadraticGame(np.eye(3), [0, 0, 0], dims=[1, 1]), "dims"),
        (lambda: ns.QuadraticGame([[1, np.nan], [0, 1]], [0, 0]), "A must be finite"),
        (lambda: ns.games.random_quadratic_game([1, 1], seed=0, monotonicity=0), "monotonicity"),
    ],
)
def test_game_errors_name_the_argument(build, match):
    with pytest.raises(InputError, match=match):
        build()


def test_player_index_error(paper_game):
    with pytest.raises(InputError, match="player index"):
        paper_game.block(5)


# ---------------------------------------------------------------------------
# simulate: shapes, times, init, options
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def obs():
    return _cases.make_law("observer")


X0 = np.zeros(10)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"x0": np.zeros(9)}, r"x0 must have shape \(10,\)"),
        ({"x0": np.zeros((5, 2))}, r"x0 must have shape \(10,\)"),
        ({"x0": np.full(10, np.nan)}, "x0 must be finite"),
        ({"x0": "origin"}, "x0"),
        ({"v0": np.zeros(3)}, r"v0 must have shape \(10,\)"),
        ({"t1": 0.0}, "t1 must be greater than t0"),
        ({"t1": -1.0}, "t1"),
        ({"t1": np.nan}, "t1 must be finite"),
        ({"t0": "zero"}, "t0"),
        ({"ts": [0.0, 1.0, T1 + 1.0]}, r"ts must lie in \[t0, t1\]"),
        ({"ts": [-0.5, 1.0]}, r"ts must lie in \[t0, t1\]"),
        ({"ts": [0.0, 2.0, 1.0]}, "ts must be non-decreasing"),
        ({"ts": [[0.0, 1.0]]}, "ts must be a non-empty 1-D"),
        ({"ts": []}, "ts must be a non-empty 1-D"),
        ({"ts": [0.0, np.nan]}, "ts must be finite"),
        ({"n_points": 1}, "n_points"),
        ({"n_points": 10.0}, "n_points"),
        ({"n_points": True}, "n_points"),
        ({"init": {"z": np.zeros((5, 10))}}, "init has unknown state name"),
        ({"init": {"xbar": np.zeros(9)}}, r"init\['xbar'\] must have shape \(10,\)"),
        ({"init": {"vbar": np.full(10, np.inf)}}, r"init\['vbar'\] must be finite"),
        ({"solver": "euler-maruyama"}, "solver"),
        ({"solver": 3}, "solver must be"),
        ({"rtol": 0.0}, "rtol"),
        ({"atol": -1e-9}, "atol"),
        ({"max_steps": 0}, "max_steps"),
        ({"max_steps": 10.5}, "max_steps"),
        ({"divergence_bound": -1.0}, "divergence_bound"),
    ],
)
def test_simulate_errors_name_the_argument(paper_game, obs, kwargs, match):
    args = {"x0": X0, "t1": T1, **kwargs}
    x0 = args.pop("x0")
    t1 = args.pop("t1")
    with pytest.raises(InputError, match=match):
        ns.simulate(paper_game, obs, x0, t1, **args)


def test_init_error_lists_the_laws_states(paper_game):
    with pytest.raises(InputError, match="none"):
        ns.simulate(paper_game, ns.velocity_feedback(k1=1), X0, T1, init={"xbar": X0})
    with pytest.raises(InputError, match="xhat") as info:
        ns.simulate(paper_game, _cases.make_law("filter"), X0, T1, init={"xbar": X0})
    assert "xbar" in str(info.value)


def test_init_z_shape(paper_game, ring5):
    law = _cases.make_law("distributed_filter")
    with pytest.raises(InputError, match=r"init\['z'\] must have shape \(5, 10\)"):
        ns.simulate(paper_game, law, X0, T1, graph=ring5, init={"z": np.zeros(10)})


def test_simulate_rejects_non_game_and_non_law(paper_game, obs):
    with pytest.raises(InputError, match="game"):
        ns.simulate(object(), obs, X0, T1)
    with pytest.raises(InputError, match="strategy"):
        ns.simulate(paper_game, "observer", X0, T1)


def test_distance_to_checks_shape():
    res = _cases.run("paper", "observer")
    with pytest.raises(InputError, match="x_star"):
        res.distance_to(np.zeros(3))


# ---------------------------------------------------------------------------
# graphs for the distributed laws
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", _cases.DISTRIBUTED)
def test_distributed_law_graph_errors(paper_game, kind):
    law = _cases.make_law(kind)
    with pytest.raises(GraphError, match="needs a communication graph"):
        ns.simulate(paper_game, law, X0, T1)
    disconnected = ns.Graph.from_edges(5, [(0, 1), (1, 2), (3, 4)])
    with pytest.raises(GraphError, match="disconnected"):
        ns.simulate(paper_game, law, X0, T1, graph=disconnected)
    with pytest.raises(GraphError, match="graph has 4 players but the game has 5"):
        ns.simulate(paper_game, law, X0, T1, graph=ns.Graph.ring(4))
    # a networkx graph (directed or not) is not a nashseek Graph
    with pytest.raises(GraphError, match="graph must be a nashseek Graph"):
        ns.simulate(paper_game, law, X0, T1, graph=nx.cycle_graph(5, create_using=nx.DiGraph))
    with pytest.raises(GraphError, match="graph must be a nashseek Graph"):
        ns.simulate(paper_game, law, X0, T1, graph=np.ones((5, 5)))


def test_directed_and_self_loop_graphs_are_refused():
    A = nx.to_numpy_array(nx.cycle_graph(5))
    A[0, 1] = 0.0  # one direction only
    with pytest.raises(GraphError, match="symmetric"):
        ns.Graph.from_adjacency(A)
    with pytest.raises(GraphError, match="directed"):
        ns.Graph.from_networkx(nx.cycle_graph(5, create_using=nx.DiGraph))
    A = nx.to_numpy_array(nx.cycle_graph(5))
    A[2, 2] = 1.0
    with pytest.raises(GraphError, match="self-loop at player 2"):
        ns.Graph.from_adjacency(A)


def test_centralized_law_rejects_non_graph(paper_game, obs):
    with pytest.raises(GraphError, match="graph"):
        ns.simulate(paper_game, obs, X0, T1, graph="ring")


# ---------------------------------------------------------------------------
# divergence
# ---------------------------------------------------------------------------
def assert_divergence_error(err, t1):
    msg = str(err)
    assert isinstance(err.time, float)
    assert np.isfinite(err.time) and 0.0 < err.time < t1
    assert f"t = {err.time:.6g}" in msg  # the message carries the time
    assert re.search(r"gain|solver", msg)


def test_negative_definite_game_diverges():
    """P(x) = -10 x + c: x'' = -k1(-10 x + x' + c) grows like e^{s t}, s² + 4 s - 40 = 0."""
    game = ns.QuadraticGame(-10.0 * np.eye(2), [0.0, 0.0])
    with pytest.raises(ns.errors.SimulationDivergedError) as info:
        ns.simulate(game, ns.velocity_feedback(k1=4.0), [1.0, 1.0], T1, n_points=_cases.N_POINTS)
    err = info.value
    assert_divergence_error(err, T1)
    # independent check of the time: per coordinate x(t) = c1 e^{s1 t} + c2 e^{s2 t},
    # x(0) = 1, v(0) = 0; the run stops at the end of the first step past |state| > 1e8
    s1, s2 = np.roots([1.0, 4.0, -40.0])
    c1, c2 = np.linalg.solve([[1, 1], [s1, s2]], [1.0, 0.0])

    def excess(t):
        x = c1 * np.exp(s1 * t) + c2 * np.exp(s2 * t)
        v = c1 * s1 * np.exp(s1 * t) + c2 * s2 * np.exp(s2 * t)
        return np.log(max(abs(x), abs(v))) - np.log(1e8)

    t_cross = scipy.optimize.brentq(excess, 0.1, T1)
    assert t_cross - 1e-6 <= err.time <= t_cross + 0.1  # within one solver step


def test_tiny_consensus_gain_diverges(paper_game, ring5):
    # on the ring the linearisation is unstable for k4 below about 50 (k4 = 5: Re λ ≈ +0.8)
    law = _cases.make_law("distributed_observer", k4=5.0)
    with pytest.raises(ns.errors.SimulationDivergedError) as info:
        ns.simulate(
            paper_game,
            law,
            _cases.x0("paper"),
            T1,
            graph=ring5,
            n_points=_cases.N_POINTS,
            divergence_bound=1e3,
        )
    assert_divergence_error(info.value, T1)
    assert "divergence_bound = 1000" in str(info.value)


def test_max_steps_is_a_simulation_error():
    game = ns.QuadraticGame(np.eye(2), [1.0, -1.0])
    with pytest.raises(ns.errors.SimulationError, match="max_steps = 3") as info:
        ns.simulate(game, ns.velocity_feedback(k1=4.0), [1.0, 1.0], T1, max_steps=3)
    assert not isinstance(info.value, ns.errors.SimulationDivergedError)
    assert np.isfinite(info.value.time) and 0.0 < info.value.time < T1


@pytest.mark.parametrize("name,value", [("rtol", True), ("rtol", float("inf")), ("atol", -1.0)])
def test_bad_tolerance_is_rejected_by_name(name, value):
    game = ns.games.random_quadratic_game([1, 1], seed=0)
    with pytest.raises(InputError, match=name):
        ns.simulate(game, ns.velocity_feedback(k1=1.0), [0.0, 0.0], 1.0, **{name: value})


def test_nash_equilibrium_checks_x0_for_quadratic_games():
    game = ns.games.random_quadratic_game([1, 1], seed=0)
    with pytest.raises(InputError, match="x0"):
        ns.nash_equilibrium(game, x0=[0.0, 0.0, 0.0])


def test_real_number_checker_checks_positivity():
    from nashseek._validation import check_real

    assert check_real("t1", 2) == 2.0
    for bad in (-1.0, 0.0):
        with pytest.raises(ns.errors.InputError, match="t1 must be positive"):
            check_real("t1", bad, positive=True)
    for bad in (True, "3", float("nan")):
        with pytest.raises(ns.errors.InputError, match="t1"):
            check_real("t1", bad)
