"""The closed-loop vector field against the paper's equations written by hand."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import _reference as ref
import nashseek as ns
from nashseek import State
from nashseek.experiments.reference import ReferenceLaw


def to_state(d):
    grad = {"z": jnp.asarray(d["z"])} if "z" in d else {}
    vel = {k: jnp.asarray(d[k]) for k in ("xbar", "vbar", "xhat") if k in d}
    return State(x=jnp.asarray(d["x"]), v=jnp.asarray(d["v"]), gradient=grad, velocity=vel)


def from_state(s):
    out = {"x": np.asarray(s.x), "v": np.asarray(s.v)}
    out.update({k: np.asarray(v) for k, v in s.gradient.items()})
    out.update({k: np.asarray(v) for k, v in s.velocity.items()})
    return out


def hand_law(game_name, kind, graph=None, self_estimate="consensus", gains=None):
    g = _cases.game(game_name)
    law = _cases.make_law(kind, None if graph is None else self_estimate, **(gains or {}))
    return ReferenceLaw(
        law,
        _cases.player_gradients(game_name),
        _cases.ref_owner(g.dims),
        None if graph is None else graph.adjacency,
    )


CASES = [
    (game, kind, graph, se)
    for game in ("paper", "logcosh", "quad132")
    for kind in _cases.ALL_LAWS
    for graph, se in (
        [("weighted", "consensus"), ("random", "measured")]
        if kind in _cases.DISTRIBUTED
        else [(None, "consensus")]
    )
]


@pytest.mark.fast_cases(4)
@pytest.mark.parametrize("game_name,kind,graph_name,self_estimate", CASES)
def test_vector_field_matches_paper_equations(game_name, kind, graph_name, self_estimate, rng):
    g = _cases.game(game_name)
    graph = None if graph_name is None else _cases.graph(graph_name, g.n_players)
    # distinct, non-round gains so that a swapped gain would show
    gains = {"k1": 1.7, "k2": 2.9, "k3": 4.1, "k4": 6.3}
    gains = {k: gains[k] for k in _cases.GAINS[kind]}
    se = {} if kind not in _cases.DISTRIBUTED else {"self_estimate": self_estimate}
    law = _cases.CONSTRUCTORS[kind](**gains, **se)
    loop = ns.closed_loop(g, law, graph)
    hand = hand_law(game_name, kind, graph, self_estimate, gains)
    for _ in range(2):
        d = {k: rng.normal(size=hand.shape(k)) for k in hand.names}
        got = from_state(loop(0.0, to_state(d)))
        want = hand.rhs_dict(d)
        assert set(got) == set(want)
        for k in want:
            np.testing.assert_allclose(got[k], want[k], rtol=1e-12, atol=1e-12, err_msg=k)
        # the control u = -k1 (∂f_i/∂x_i(ξ_i) + ŵ_i) is the v-derivative
        np.testing.assert_allclose(
            loop.control(0.0, to_state(d)), want["v"], rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
@pytest.mark.parametrize("game_name", ["paper", "logcosh"])
def test_equilibrium_state_is_a_rest_point(game_name, kind):
    g = _cases.game(game_name)
    graph = _cases.graph("ring", 5) if kind in _cases.DISTRIBUTED else None
    loop = ns.closed_loop(g, _cases.make_law(kind), graph)
    xs = _cases.x_star(game_name)
    s = loop.equilibrium_state(xs)
    np.testing.assert_allclose(s.x, xs)
    np.testing.assert_array_equal(s.v, 0.0)
    for name, value in from_state(loop(0.0, s)).items():
        # |P(x*)| ~ 1e-13 (hand Newton); rhs entries scale with gains up to k2^2 = 1600
        np.testing.assert_allclose(value, 0.0, atol=1e-9, err_msg=name)
    # the hand-written field also rests there
    hand = hand_law(game_name, kind, _cases.graph("ring", 5) if graph else None)
    np.testing.assert_allclose(hand.rhs(0.0, hand.pack(from_state(s))), 0.0, atol=1e-9)


def test_initial_state_defaults_and_overrides(paper_game, ring5):
    loop = ns.closed_loop(paper_game, _cases.make_law("distributed_observer"), ring5)
    s = loop.initial_state(ref.PAPER_X0)
    np.testing.assert_array_equal(s.x, ref.PAPER_X0)
    np.testing.assert_array_equal(s.v, np.zeros(10))
    assert s.gradient["z"].shape == (5, 10)
    for arr in (s.gradient["z"], s.velocity["xbar"], s.velocity["vbar"]):
        np.testing.assert_array_equal(arr, 0.0)
    z0 = np.arange(50.0).reshape(5, 10)
    s = loop.initial_state(ref.PAPER_X0, v0=np.ones(10), init={"z": z0, "vbar": np.ones(10)})
    np.testing.assert_array_equal(s.gradient["z"], z0)
    np.testing.assert_array_equal(s.velocity["vbar"], 1.0)
    np.testing.assert_array_equal(s.v, 1.0)


def test_filter_initial_output_is_k2_x0(paper_game):
    # x̂(0) = 0, so y(0) = -x̂(0) + k2 x(0) = k2 x(0) (NOTES.md)
    loop = ns.closed_loop(paper_game, _cases.make_law("filter"))
    sig = loop.signals(0.0, loop.initial_state(ref.PAPER_X0))
    np.testing.assert_allclose(sig["y"], 40.0 * ref.PAPER_X0)
    np.testing.assert_allclose(sig["w_hat"], 40.0 * ref.PAPER_X0)


def test_single_player_distributed_law_needs_measured_self_estimate():
    """With one player, a_11 = 0 makes L ⊗ I + A_0 = 0: z would never track x."""
    g = ns.Game([lambda x: (x[0] - 1.0) ** 2], dims=[1])
    lonely = ns.Graph.from_edges(1, [])
    with pytest.raises(ns.errors.GraphError, match="self_estimate"):
        ns.closed_loop(g, _cases.make_law("distributed_observer"), lonely)
    ns.closed_loop(g, _cases.make_law("distributed_observer", "measured"), lonely)
