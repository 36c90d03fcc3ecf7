"""Communication in batches: ``ns.simulate_batch`` with a trigger, delay, loss and
quantum, each member against the NumPy reference of ``test_communication`` (the rule as
documented) and against ``ns.simulate`` with the member's seed.

The batches are of three members, :data:`PERIODS` samples saved at each (as in
``test_communication``), and the lossy ones share one structure (trigger, two periods of
delay: the single runs are the program of test_communication's trigger+delay reference
run, which the suite's shared compilation cache then holds): one compiled batch and one
compiled single run serve the tests."""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import InputError
from test_communication import EDGES, GAINS, X0, H, Reference, _game, _graph, _law

PERIODS = 300
TS = H * np.arange(PERIODS + 1)
TRIGGER = (0.0, 0.02, 0.3)
DELAY = 2
X0S = np.stack([X0, -X0, 0.5 * X0])
SEEDS = np.array([7, 3, 11])


def _reference(x0, **options):
    """The reference run from ``x0``: trajectory and broadcast flags."""
    return Reference(*TRIGGER, periodic=False, **options).run(PERIODS, x0)


def _batch(x0s=X0S, **kw):
    return ns.simulate_batch(
        _game(), _law(), x0s, TS[-1], graph=_graph(), ts=TS, sample_period=H, **kw
    )


@pytest.fixture(scope="module")
def lossy():
    """Three members from three initial actions, each with its own lost messages."""
    return _batch(trigger=ns.EventTrigger(*TRIGGER), loss=0.3, delay=DELAY, seeds=SEEDS)


def test_each_member_of_a_lossy_triggered_batch_equals_the_numpy_reference(lossy):
    degree = np.count_nonzero(_graph().adjacency, axis=0)
    assert lossy.broadcasts.shape == (3, 3) and len(lossy.broadcast_times) == 3
    for b in range(3):
        x_ref, fires = _reference(X0S[b], loss=0.3, delay=DELAY, key=int(SEEDS[b]))
        np.testing.assert_allclose(lossy.x[b], x_ref, rtol=0, atol=1e-10)
        assert lossy.broadcasts[b].tolist() == fires.sum(axis=0).tolist()
        for i in range(3):
            np.testing.assert_allclose(
                lossy.broadcast_times[b][i], H * np.flatnonzero(fires[:, i]), rtol=0, atol=1e-12
            )
        assert lossy.stats["broadcasts"][b] == fires.sum()
        assert lossy.stats["messages"][b] == int(fires.sum(axis=0) @ degree)
    assert lossy.stats["broadcasts"].max() < 3 * PERIODS  # the trigger saved some
    assert (lossy.stats["delivered"] < lossy.stats["messages"]).all()  # and some were lost


@pytest.mark.slow
def test_a_member_equals_simulate_with_its_seed(lossy):
    for b in (0, 2):
        alone = ns.simulate(
            _game(), _law(), X0S[b], TS[-1], graph=_graph(), ts=TS, sample_period=H,
            trigger=ns.EventTrigger(*TRIGGER), loss=0.3, delay=DELAY, key=int(SEEDS[b]),
        )  # fmt: skip
        member = lossy[b]
        np.testing.assert_allclose(member.x, alone.x, rtol=0, atol=1e-12)
        assert member.broadcasts.tolist() == alone.broadcasts.tolist()
        for i in range(3):
            assert np.array_equal(member.broadcast_times[i], alone.broadcast_times[i])
        for name in ("broadcasts", "messages", "delivered"):
            assert member.stats[name] == alone.stats[name], name
        assert member.stats["check_period"] == alone.stats["check_period"] == H


def test_the_default_seeds_give_each_member_its_own_losses():
    comm = dict(trigger=ns.EventTrigger(*TRIGGER), delay=DELAY, loss=0.4)  # (lossy's structure)
    same = _batch(x0s=X0, gains={"k4": np.full(3, GAINS["k4"])}, **comm)
    assert same.stats["seeds"] == [0, 1, 2]
    assert len({int(d) for d in same.stats["delivered"]}) > 1  # not the same messages
    assert len({tuple(b) for b in same.broadcasts.tolist()}) > 1  # (nor the same broadcasts)
    first = ns.simulate(
        _game(), _law(), X0, TS[-1], graph=_graph(), ts=TS, sample_period=H, **comm
    )  # (key=0, simulate's default)
    np.testing.assert_allclose(same.x[0], first.x, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_a_periodic_batch_reports_its_broadcasts():
    res = _batch(gains={"k4": [10.0, 20.0, 30.0]}, x0s=X0)
    assert res.broadcasts.tolist() == [[PERIODS] * 3] * 3
    assert res.stats["messages"].tolist() == [PERIODS * 2 * len(EDGES)] * 3
    np.testing.assert_allclose(res[1].broadcast_times[2], H * np.arange(PERIODS))
    cont = ns.simulate_batch(_game(), _law(), X0S, 0.2, graph=_graph(), n_points=5)
    assert cont.broadcasts is None and "messages" not in cont.stats


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"seeds": [1, 2, 3]}, "need noise= or loss="),
        ({"seeds": [1, 2, 3], "trigger": ns.EventTrigger()}, "need noise= or loss="),
        ({"trigger": ns.EventTrigger(), "stepping": "shared"}, "stepping='shared'"),
        ({"loss": 1.0}, r"loss must be a probability in \[0, 1\)"),
        ({"network": ns.Communication(), "delay": 1}, "either network= or delay="),
    ],
)
def test_bad_batch_communication_options_are_refused(kw, match):
    with pytest.raises(InputError, match=match):
        _batch(**kw)


def test_a_batch_trigger_on_a_centralized_law_is_refused():
    law = ns.observer_based(k1=1, k2=3, k3=2)
    with pytest.raises(InputError, match="centralized"):
        ns.simulate_batch(_game(), law, X0S, 1.0, trigger=ns.EventTrigger(), sample_period=H)
