"""The law constructors: gains by the paper's names, with_gains, composition."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import nashseek as ns
from nashseek.laws import FullInformation, HighPassFilter, Observer, SeekingLaw

GAIN_NAMES = _cases.GAIN_NAMES
EQUATIONS = {
    "observer": "(d2)-(d3)",
    "filter": "(eq1)-(eq3)",
    "distributed_observer": "(dd2)-(dd3)",
    "distributed_filter": "(Y1)-(Y3)",
}


def distinct_gains(kind):
    return {k: 1.5 + i for i, k in enumerate(GAIN_NAMES[kind])}


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_gains_use_the_papers_names(kind):
    gains = distinct_gains(kind)
    law = _cases.CONSTRUCTORS[kind](**gains)
    assert law.gains() == gains
    assert all(isinstance(v, float) for v in law.gains().values())
    assert law.kind == kind
    assert law.requires_graph == (kind in _cases.DISTRIBUTED)
    assert law.is_velocity_free == (kind != "velocity_feedback")
    if kind in EQUATIONS:
        assert law.equations == EQUATIONS[kind]
    assert kind in repr(law)


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_with_gains_replaces_only_the_named_gains(kind):
    gains = distinct_gains(kind)
    law = _cases.CONSTRUCTORS[kind](**gains)
    for name in GAIN_NAMES[kind]:
        new = law.with_gains(**{name: 99.0})
        assert new.gains() == {**gains, name: 99.0}
        assert law.gains() == gains  # the original is unchanged
        assert new.kind == law.kind


def test_with_gains_several_at_once_and_consensus_labels():
    law = ns.distributed_observer_based(k1=1, k2=2, k3=3, k4=4)
    new = law.with_gains(k1=10, k4=40)
    assert new.gains() == {"k1": 10.0, "k2": 2.0, "k3": 3.0, "k4": 40.0}
    # in the distributed filter law the consensus gain is k3 and k2 is the filter's
    dfl = ns.distributed_filter_based(k1=1, k2=2, k3=3)
    assert dfl.with_gains(k3=30).gains() == {"k1": 1.0, "k2": 2.0, "k3": 30.0}
    assert float(dfl.with_gains(k3=30).gradient_info.gain) == 30.0
    assert float(dfl.with_gains(k2=20).velocity_estimate.k2) == 20.0


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_with_gains_unknown_name(kind):
    law = _cases.CONSTRUCTORS[kind](**distinct_gains(kind))
    with pytest.raises(ns.errors.InputError, match="k9") as info:
        law.with_gains(k9=1.0)
    # the message lists the law's gains
    for name in GAIN_NAMES[kind]:
        assert name in str(info.value)


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, True])
def test_with_gains_bad_value(kind, bad):
    law = _cases.CONSTRUCTORS[kind](**distinct_gains(kind))
    for name in GAIN_NAMES[kind]:
        with pytest.raises(ns.errors.InputError, match=rf"\b{name} must be"):
            law.with_gains(**{name: bad})


def test_custom_composition_equals_named_law(paper_game, rng):
    custom = SeekingLaw(4.0, FullInformation(), Observer(10.0, 20.0))
    named = ns.observer_based(k1=4, k2=10, k3=20)
    assert custom.gains() == named.gains()
    la, lb = ns.closed_loop(paper_game, custom), ns.closed_loop(paper_game, named)
    s = la.initial_state(rng.normal(size=10), v0=rng.normal(size=10))
    np.testing.assert_array_equal(la(0.0, s).v, lb(0.0, s).v)


def test_custom_composition_checks_parts():
    with pytest.raises(ns.errors.InputError, match="gradient_info"):
        SeekingLaw(1.0, HighPassFilter(2.0), HighPassFilter(2.0))
    with pytest.raises(ns.errors.InputError, match="velocity_estimate"):
        SeekingLaw(1.0, FullInformation(), FullInformation())


def test_self_estimate_option():
    law = ns.distributed_filter_based(k1=1, k2=2, k3=3, self_estimate="measured")
    assert law.gradient_info.self_estimate == "measured"
    with pytest.raises(ns.errors.InputError, match="self_estimate"):
        ns.distributed_observer_based(k1=1, k2=2, k3=3, k4=4, self_estimate="own")


def test_laws_registry():
    assert set(ns.laws.LAWS) == set(_cases.ALL_LAWS)
    for kind, ctor in ns.laws.LAWS.items():
        assert ctor(**distinct_gains(kind)).kind == kind


def test_gains_for_merges_and_rejects_unknown_names():
    from nashseek.laws import DEFAULT_GAINS, gains_for

    assert gains_for("filter", {"k2": 7.0}) == {"k1": DEFAULT_GAINS["filter"]["k1"], "k2": 7.0}
    with pytest.raises(ns.errors.InputError, match=r"start names unknown gain\(s\) \['k9'\]"):
        gains_for("observer", {"k9": 1.0}, name="start")
    with pytest.raises(ns.errors.InputError, match="kind must be one of"):
        gains_for("bogus")


def test_paper_default_laws_reject_unknown_law_names():
    from nashseek.experiments import paper

    with pytest.raises(ns.errors.InputError, match="unknown law"):
        paper.default_laws({"observr": {"k1": 1.0}})
    laws = paper.default_laws({"filter": {"k2": 80.0}})
    assert laws["filter"].gains() == {"k1": 4.0, "k2": 80.0}


# -- one law, unique names -------------------------------------------------
class _NamedGain(ns.laws.AbstractVelocityEstimate):
    """A test part whose gain is called like the consensus gain of a law."""

    k3: object

    def gains(self):
        return {"k3": self.k3}

    def output(self, t, state, x, v):
        return v


class _StateNamedZ(ns.laws.AbstractVelocityEstimate):
    state_names = ("z",)

    def init(self, x0, v0):
        return {"z": x0}

    def output(self, t, state, x, v):
        return state["z"]


def test_parts_with_colliding_gain_names_are_rejected_naming_both():
    with pytest.raises(ns.errors.InputError) as info:
        ns.SeekingLaw(1.0, ns.laws.ConsensusEstimate(2.0, label="k3"), _NamedGain(3.0))
    msg = str(info.value)
    assert "ConsensusEstimate" in msg and "_NamedGain" in msg and "k3" in msg


def test_parts_with_colliding_state_names_are_rejected_naming_both():
    with pytest.raises(ns.errors.InputError) as info:
        ns.SeekingLaw(1.0, ns.laws.ConsensusEstimate(2.0, label="k4"), _StateNamedZ())
    msg = str(info.value)
    assert "ConsensusEstimate" in msg and "_StateNamedZ" in msg and "'z'" in msg


def test_a_part_gain_named_k1_is_rejected():
    with pytest.raises(ns.errors.InputError, match="k1"):
        ns.SeekingLaw(1.0, ns.laws.ConsensusEstimate(2.0, label="k1"), ns.laws.Observer(1, 2))


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_declared_state_names_are_the_states_parts_create(kind):
    law = _cases.make_law(kind)
    game = _cases.game("quad132")
    x0 = jnp.zeros(game.n)
    made = set(law.gradient_info.init(x0, game)) | set(law.velocity_estimate.init(x0, x0))
    assert made == set(law.state_names)


def test_repr_with_batched_gains():
    law = ns.observer_based(k1=np.array([1.0, 2.0, 3.0]), k2=2.0, k3=5.0)
    text = repr(law)
    assert "k1=<batch (3,)>" in text and "k2=2" in text and "observer" in text


def test_every_registered_law_describes_itself_once():
    for name, spec in ns.laws.LAWS.items():
        law = spec.default()
        assert law.spec is spec and law.kind == name
        assert law.requires_graph == spec.requires_graph
        assert law.is_velocity_free == spec.velocity_free
        assert set(spec.default_gains) == set(law.gains())
        assert set(spec.map_axes) <= set(law.gains())
        if spec.theorem is not None:
            assert set(spec.theorem.bounded_gains) <= set(law.gains())
