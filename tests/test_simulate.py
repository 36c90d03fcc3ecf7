"""Accuracy of ns.simulate against an independent high-accuracy integration.

The right-hand sides are written by hand in NumPy from the paper's equations
(d2)-(d3), (eq1)-(eq3), (dd2)-(dd3) and (Y1)-(Y3) with a_ii = 0 (the package's
``nashseek.experiments.reference.ReferenceLaw``)
and integrated with scipy's DOP853 at rtol = atol = 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

import _cases
import _reference as ref
import nashseek as ns
from _cases import N_POINTS, T1
from nashseek.experiments.paper import DEFAULT_GAINS
from nashseek.experiments.reference import ReferenceLaw

PAPER_LAWS = ("observer", "filter", "distributed_observer", "distributed_filter")


def reference_solution(hand, y0, ts):
    sol = scipy.integrate.solve_ivp(
        hand.rhs, (0.0, ts[-1]), y0, t_eval=ts, method="DOP853", rtol=1e-12, atol=1e-12
    )
    assert sol.success, sol.message
    return [hand.unpack(sol.y[:, i]) for i in range(len(ts))]


def stack(states, name):
    return np.stack([s[name] for s in states])


@pytest.fixture(scope="module")
def ring_adjacency():
    # the ring 1-2-3-4-5-1, typed out rather than taken from nashseek
    A = np.zeros((5, 5))
    for i in range(5):
        A[i, (i + 1) % 5] = A[(i + 1) % 5, i] = 1.0
    assert np.array_equal(A, ns.Graph.ring(5).adjacency)
    return A


def test_default_gains_are_the_shared_test_gains():
    # the cached runs of _cases use the paper example's defaults
    assert set(DEFAULT_GAINS) == set(PAPER_LAWS)
    for kind in PAPER_LAWS:
        assert DEFAULT_GAINS[kind] == _cases.GAINS[kind]


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", PAPER_LAWS)
def test_simulate_matches_high_accuracy_reference(kind, ring_adjacency):
    # the session's cached run (_cases.run: the same gains, x0 = PAPER_X0, T1, N_POINTS, on
    # ns.Graph.ring(5), whose adjacency the fixture checks against the ring typed out)
    res = _cases.run("paper", kind, _cases.default_graph(kind))
    law = res.law
    assert {k: float(v) for k, v in law.gains().items()} == DEFAULT_GAINS[kind]
    np.testing.assert_array_equal(res.x[0], ref.PAPER_X0)
    hand = ReferenceLaw(law, ref.paper_player_gradients, ref.PAPER_OWNER, ring_adjacency)
    want = reference_solution(hand, hand.initial(ref.PAPER_X0), res.t)
    # the documented accuracy of the default tolerances (rtol 1e-8, atol 1e-10)
    np.testing.assert_allclose(res.x, stack(want, "x"), atol=1e-6, rtol=0)
    np.testing.assert_allclose(res.v, stack(want, "v"), atol=1e-5, rtol=0)
    # estimator states too (z is up to ~1, x̂ up to k2 |x| ~ 40: relative 1e-7)
    assert set(hand.states) == set(res.estimates) - {"y", "consensus_error"}
    for name in hand.states:
        got = getattr(res, name)
        np.testing.assert_allclose(got, stack(want, name), atol=1e-5, rtol=1e-7, err_msg=name)


@pytest.mark.slow
def test_nonquadratic_game_matches_reference_with_nonzero_v0():
    g = _cases.game("logcosh")
    rng = np.random.default_rng(3)
    v0 = rng.normal(size=10)
    xbar0 = rng.normal(size=10)
    ts = np.sort(rng.uniform(0.0, T1, N_POINTS))  # uneven and not starting at t0
    res = ns.simulate(
        g, _cases.make_law("observer"), ref.PAPER_X0, T1, v0=v0, ts=ts, init={"xbar": xbar0}
    )
    np.testing.assert_array_equal(res.t, ts)
    hand = ReferenceLaw(_cases.make_law("observer"), ref.logcosh_player_gradients, ref.PAPER_OWNER)
    sol = scipy.integrate.solve_ivp(
        hand.rhs,
        (0.0, T1),
        hand.initial(ref.PAPER_X0, v=v0, xbar=xbar0),
        t_eval=ts,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    want = np.stack([hand.unpack(sol.y[:, i])["x"] for i in range(len(ts))])
    np.testing.assert_allclose(res.x, want, atol=1e-6, rtol=0)


def test_default_recording_grid_and_stats():
    res = _cases.run("paper", "observer")
    np.testing.assert_allclose(res.t, np.linspace(0.0, T1, N_POINTS), rtol=0, atol=0)
    np.testing.assert_array_equal(res.x[0], ref.PAPER_X0)
    np.testing.assert_array_equal(res.v[0], 0.0)
    s = res.stats
    assert s["solver"] == "Tsit5" and s["rtol"] == 1e-8 and s["atol"] == 1e-10
    assert s["num_steps"] >= s["num_accepted_steps"] > 0
    assert s["num_steps"] == s["num_accepted_steps"] + s["num_rejected_steps"]
    assert s["wall_time_s"] >= 0


def test_changing_gains_changes_the_run(paper_game):
    # gains are traced leaves: a different k1 reuses the compiled solve and matters
    base = _cases.run("paper", "observer")
    other = ns.simulate(
        paper_game, _cases.make_law("observer", k1=2.0), ref.PAPER_X0, T1, n_points=N_POINTS
    )
    assert np.max(np.abs(other.x[20] - base.x[20])) > 1e-2
    hand = ReferenceLaw(
        _cases.make_law("observer", k1=2.0), ref.paper_player_gradients, ref.PAPER_OWNER
    )
    want = reference_solution(hand, hand.initial(ref.PAPER_X0), other.t[:41])
    np.testing.assert_allclose(other.x[:41], stack(want, "x"), atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    "kind",
    # (the distributed law's run is slow-marked: the filter law's run checks the same
    # change of coordinates in the fast tier)
    ["filter", pytest.param("distributed_observer", marks=pytest.mark.slow)],
)
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_error_coordinates_integrate_the_same_dynamics(kind, paper_game, ring_adjacency):
    # coordinates="errors" integrates T F(T^-1 e) and maps back; both must match the
    # independent DOP853 reference (the dynamics are the same, only the coordinates differ)
    gains = DEFAULT_GAINS[kind]
    law = _cases.CONSTRUCTORS[kind](**gains)
    graph = ns.Graph.from_adjacency(ring_adjacency) if kind.startswith("distributed") else None
    res = ns.simulate(
        paper_game, law, ref.PAPER_X0, T1, graph=graph, n_points=N_POINTS, coordinates="errors"
    )
    assert res.stats["coordinates"] == "errors"
    hand = ReferenceLaw(law, ref.paper_player_gradients, ref.PAPER_OWNER, ring_adjacency)
    ref_states = reference_solution(hand, hand.initial(ref.PAPER_X0), res.t)
    np.testing.assert_allclose(res.x, stack(ref_states, "x"), atol=1e-6)
    name = "xhat" if kind == "filter" else "z"
    np.testing.assert_allclose(res.estimates[name], stack(ref_states, name), atol=1e-5)


def test_unknown_coordinates_are_rejected(paper_game):
    with pytest.raises(ns.errors.InputError, match="coordinates"):
        ns.simulate(paper_game, ns.velocity_feedback(k1=1.0), ref.PAPER_X0, 1.0, coordinates="x")


def test_wall_time_includes_the_computation():
    """The reported wall time waits for the result (JAX dispatches asynchronously)."""
    import time

    import jax

    slept = {"done": False}

    def nap():
        if not slept["done"]:
            slept["done"] = True
            time.sleep(0.3)

    def f0(x):
        jax.debug.callback(nap)
        return (x[0] - 1.0) ** 2

    game = ns.Game([f0, lambda x: (x[1] + x[0]) ** 2], dims=[1, 1])
    law = ns.observer_based(k1=1.0, k2=2.0, k3=3.0)
    ns.simulate(game, law, [0.0, 0.0], 1.0, n_points=11)  # compile
    slept["done"] = False
    res = ns.simulate(game, law, [0.0, 0.0], 1.0, n_points=11)
    assert slept["done"]
    assert res.stats["wall_time_s"] >= 0.3
