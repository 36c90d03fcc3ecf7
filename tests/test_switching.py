"""Switching communication graphs: the schedule, joint connectivity and the dynamics."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import _reference as ref
import nashseek as ns
from nashseek.errors import GraphError, InputError

PAPER = _cases.game("paper")
# two graphs on 5 players, neither connected, whose union is the ring 0-1-2-3-4-0
HALF_A = ns.Graph.from_edges(5, [(0, 1), (2, 3), (4, 0)])
HALF_B = ns.Graph.from_edges(5, [(1, 2), (3, 4)])
LONELY = ns.Graph.from_edges(5, [(0, 1)])


def test_periodic_schedule_respects_its_dwell():
    s = ns.GraphSchedule.periodic([HALF_A, HALF_B, _cases.graph("ring", 5)], dwell=0.3)
    for t in np.linspace(0.0, 3.0, 61):
        k = int(np.floor(t / 0.3 + 1e-12))
        assert s.graph_at(t) == [HALF_A, HALF_B, _cases.graph("ring", 5)][k % 3], t
    times, modes = s.switches(1.0)
    np.testing.assert_allclose(times, [0.3, 0.6, 0.9])
    assert modes.tolist() == [0, 1, 2, 0]


def test_random_schedule_dwell_times_and_seed():
    graphs = [HALF_A, HALF_B, LONELY]
    s = ns.GraphSchedule.random(graphs, 0.2, 0.5, seed=3)
    times, modes = s.switches(50.0)
    dwell = np.diff(np.concatenate([[0.0], times]))
    assert np.all((dwell >= 0.2) & (dwell <= 0.5)) and times.size > 90
    assert np.all(np.diff(modes) != 0)  # every switch changes the graph
    again, _ = ns.GraphSchedule.random(graphs, 0.2, 0.5, seed=3).switches(50.0)
    other, _ = ns.GraphSchedule.random(graphs, 0.2, 0.5, seed=4).switches(50.0)
    np.testing.assert_array_equal(times, again)
    assert times.size != other.size or not np.allclose(times, other)


def test_joint_connectivity():
    s = ns.GraphSchedule.periodic([HALF_A, HALF_B], dwell=1.0)
    assert s.each_connected == [False, False] and s.union_connected
    assert s.is_jointly_connected(2.0)  # every window of one period sees both graphs
    assert not s.is_jointly_connected(0.5)  # a short window sees one half only
    never = ns.GraphSchedule.periodic([HALF_B, LONELY], dwell=1.0)  # player 0-1 and 1-2-...
    assert not never.union_connected or not never.is_jointly_connected(5.0)
    apart = ns.GraphSchedule.periodic([LONELY, ns.Graph.from_edges(5, [(2, 3)])], dwell=1.0)
    assert not apart.union_connected and not apart.is_jointly_connected(10.0)


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", _cases.DISTRIBUTED)
def test_vector_field_uses_the_graph_active_at_t(kind, rng):
    graphs = [HALF_A, HALF_B, _cases.graph("weighted", 5)]
    schedule = ns.GraphSchedule.periodic(graphs, dwell=0.7)
    law = _cases.make_law(kind)
    loop = ns.closed_loop(PAPER, law, schedule, horizon=10.0)
    s = loop.initial_state(rng.normal(size=10), v0=rng.normal(size=10))
    s = s._replace(gradient={"z": jnp.asarray(rng.normal(size=(5, 10)))})
    base = ns.closed_loop(PAPER, law, _cases.graph("weighted", 5))
    for t in (0.0, 0.69, 0.7, 1.5, 2.2, 9.9):
        # the same loop on the one graph active at t (the halves are disconnected, so
        # their operators are swapped in directly): the a_ij switch with the edges
        fixed = eqx.tree_at(lambda lp: lp.graph, base, schedule.graph_at(t).operator())
        np.testing.assert_allclose(loop(t, s).gradient["z"], fixed(t, s).gradient["z"], atol=1e-12)


@pytest.mark.slow  # three runs at rtol 1e-10; in the fast tier the field's switching is
# test_vector_field_uses_the_graph_active_at_t and a switching run is
# test_jointly_connected_schedule_still_seeks_the_equilibrium
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_switching_run_equals_piecewise_fixed_runs():
    """The solver steps on each switch: the run equals fixed-graph runs chained
    from switch to switch."""
    # the ring and the pentagram: other links, the same number of them, so the fixed-graph
    # runs of both share one program (the edges are numbers; their count is structure)
    pentagram = ns.Graph.from_edges(5, [(0, 2), (2, 4), (4, 1), (1, 3), (3, 0)])
    graphs = [_cases.graph("ring", 5), pentagram]
    assert not set(graphs[0].edges) & set(pentagram.edges)
    law = _cases.make_law("distributed_filter")
    switched = ns.simulate(PAPER, law, ref.PAPER_X0, 3.0, graph=ns.GraphSchedule.periodic(
        graphs, dwell=1.0), ts=[1.0, 2.0, 3.0], rtol=1e-10, atol=1e-12)  # fmt: skip
    state = {"x0": ref.PAPER_X0, "v0": None, "init": None}
    for k in range(3):
        part = ns.simulate(PAPER, law, state["x0"], 1.0, graph=graphs[k % 2], v0=state["v0"],
                           init=state["init"], ts=[1.0], rtol=1e-10, atol=1e-12)  # fmt: skip
        np.testing.assert_allclose(switched.x[k], part.x[-1], atol=1e-8)
        if k == 1:  # (the pentagram's second of the run is not the ring's: the check can fail)
            ring = ns.simulate(PAPER, law, state["x0"], 1.0, graph=graphs[0], v0=state["v0"],
                               init=state["init"], ts=[1.0], rtol=1e-10, atol=1e-12)  # fmt: skip
            assert np.max(np.abs(ring.x[-1] - part.x[-1])) > 1e-4
        state = {"x0": part.x[-1], "v0": part.v[-1],
                 "init": {"z": part.z[-1], "xhat": part.xhat[-1]}}  # fmt: skip


def test_jointly_connected_schedule_still_seeks_the_equilibrium():
    law = _cases.make_law("distributed_filter")
    res = ns.simulate(PAPER, law, ref.PAPER_X0, 30.0, n_points=4, save="plant",
                      graph=ns.GraphSchedule.periodic([HALF_A, HALF_B], dwell=0.05))  # fmt: skip
    assert res.distance_to(_cases.x_star("paper"))[-1] < 1e-4


def test_a_schedule_of_too_many_switches_is_refused_before_it_is_drawn():
    # 1e-7..2e-7 s dwell times to t = 10 were 6.7e7 switches, 30 s of drawing
    fast = ns.GraphSchedule.random([HALF_A, HALF_B], 1e-7, 2e-7, seed=0)
    with pytest.raises(InputError, match=r"horizon: 10 s at dwell times from 1e-07 s is up to"):
        fast.switches(10.0)
    with pytest.raises(InputError, match="more than 10,000,000"):
        ns.GraphSchedule.periodic([HALF_A, HALF_B], 1e-7).switches(10.0)
    times, _ = ns.GraphSchedule.periodic([HALF_A, HALF_B], 1e-5).switches(10.0)
    assert times.size == 999_999  # (a million switches still come)


def test_bad_schedules():
    with pytest.raises(GraphError, match="same number of players"):
        ns.GraphSchedule.periodic([HALF_A, ns.Graph.ring(4)], dwell=1.0)
    with pytest.raises(InputError, match="dwell"):
        ns.GraphSchedule.periodic([HALF_A], dwell=0.0)
    with pytest.raises(InputError, match="max_dwell"):
        ns.GraphSchedule.random([HALF_A, HALF_B], 1.0, 0.5, seed=0)
    apart = ns.GraphSchedule.periodic([LONELY, ns.Graph.from_edges(5, [(2, 3)])], dwell=1.0)
    with pytest.raises(GraphError, match="union"):
        ns.simulate(PAPER, _cases.make_law("distributed_filter"), ref.PAPER_X0, 1.0, graph=apart)
    with pytest.raises(InputError, match="horizon"):
        ns.closed_loop(PAPER, _cases.make_law("distributed_filter"),
                       ns.GraphSchedule.periodic([HALF_A, HALF_B], 1.0))  # fmt: skip
