"""Communication over a switching graph (``ns.GraphSchedule``): a message travels only on a
link of the graph in force at the sample, and a receiver keeps what it last heard over a
link while the link is down. Against the NumPy reference of ``test_communication``, given
the schedule's adjacency at each sample.

Every run is :data:`PERIODS` samples saved at each (the number of periods and of saved
times are shapes of the compiled program; the runs of one structure share theirs)."""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import InputError
from test_communication import X0, H, Reference, _game, _graph, _law

PERIODS = 300
TS = H * np.arange(PERIODS + 1)
DWELL = 0.255  # (between samples: no switch falls on a sample time)
SECOND = ns.Graph.from_edges(3, [(0, 2), (1, 2)])
SCHEDULE = ns.GraphSchedule.periodic([_graph(), SECOND], DWELL)


def _graph_at(t):
    return [_graph(), SECOND][int(np.floor(t / DWELL)) % 2].adjacency


_graph_at.union = _graph().adjacency + SECOND.adjacency


def _reference(trigger=None, **options):
    periodic = trigger is None
    ref = Reference(*(trigger or (0.0, 0.0, 0.0)), periodic=periodic, graph_at=_graph_at,
                    **options)  # fmt: skip
    xs, fires = ref.run(PERIODS)
    return xs, fires, ref.delivered


def _simulate(**kw):
    return ns.simulate(_game(), _law(), X0, TS[-1], graph=SCHEDULE, ts=TS, sample_period=H, **kw)


def _hearers():
    """(samples, N): the neighbours of each player in the graph at each sample."""
    return np.stack([np.count_nonzero(_graph_at(k * H), axis=0) for k in range(PERIODS)])


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize(
    "options",
    [
        {"trigger": (0.0, 0.02, 0.3)},
        {"trigger": (0.0, 0.02, 0.3), "loss": 0.3, "delay": 2, "key": 5},
        {"delay": 1, "quantum": 1e-3},
    ],
    ids=["trigger", "trigger+loss+delay", "periodic+delay+quantum"],
)
def test_a_run_on_a_schedule_equals_the_numpy_reference(options):
    options = dict(options)
    trig = options.pop("trigger", None)
    x_ref, fires, delivered = _reference(trig, **options)
    kw = dict(options)
    if trig is not None:
        kw["trigger"] = ns.EventTrigger(*trig)
    res = _simulate(**kw)
    np.testing.assert_allclose(res.x, x_ref, rtol=0, atol=1e-10)
    assert res.broadcasts.tolist() == fires.sum(axis=0).tolist()
    for i in range(3):
        np.testing.assert_allclose(
            res.broadcast_times[i], H * np.flatnonzero(fires[:, i]), rtol=0, atol=1e-12
        )
    assert res.stats["messages"] == int((fires * _hearers()).sum())
    # (a message arrives if its link is up when it arrives: with a delay, on the link then)
    assert res.stats["delivered"] == delivered
    if options.get("loss") or options.get("delay"):
        assert delivered < res.stats["messages"]


@pytest.mark.slow
def test_perfect_links_on_a_schedule_equal_the_plain_sampled_run_bit_for_bit():
    # (slow: perfect links on a fixed graph are test_communication's, and the messages on a
    # schedule are checked against the reference above, periodic sampling included)
    plain = _simulate()
    same = _simulate(network=ns.Communication())
    assert np.array_equal(same.x, plain.x) and np.array_equal(same.v, plain.v)
    messages = int(_hearers().sum())  # every player at every sample, to its neighbours then
    assert plain.broadcasts.tolist() == same.broadcasts.tolist() == [PERIODS] * 3
    assert plain.stats["messages"] == same.stats["messages"] == messages
    assert same.stats["delivered"] == messages


def test_a_trigger_on_a_schedule_checks_every_5_ms_by_default():
    # PERIODS checks of 5 ms saved at each, on the schedule switching twice as fast (as many
    # switches over the half horizon: their count is a shape too): the program of the
    # triggered reference run
    t1 = PERIODS * 0.005
    ts = np.linspace(0.0, t1, PERIODS + 1)
    faster = ns.GraphSchedule.periodic([_graph(), SECOND], DWELL / 2)
    res = ns.simulate(_game(), _law(), X0, t1, graph=faster, ts=ts, trigger=ns.EventTrigger())
    assert res.stats["check_period"] == 0.005 and res.stats["num_steps"] == PERIODS
    assert "switches" in res.stats["period_source"]


@pytest.mark.slow
def test_a_schedule_with_communication_in_a_batch_equals_its_single_runs():
    x0s = np.stack([X0, -X0])
    kw = dict(graph=SCHEDULE, ts=TS, sample_period=H, trigger=ns.EventTrigger(0.0, 0.02, 0.3))
    batch = ns.simulate_batch(_game(), _law(), x0s, TS[-1], **kw)
    for b in range(2):
        alone = ns.simulate(_game(), _law(), x0s[b], TS[-1], **kw)
        np.testing.assert_allclose(batch.x[b], alone.x, rtol=0, atol=1e-12)
        assert batch[b].stats["messages"] == alone.stats["messages"]


def test_communication_on_a_centralized_law_is_still_refused_on_a_schedule():
    law = ns.observer_based(k1=1, k2=3, k3=2)
    with pytest.raises(InputError, match="centralized"):
        ns.simulate(_game(), law, X0, 1.0, graph=SCHEDULE, trigger=ns.EventTrigger())
