"""Nothing silent: a run whose distance to the rest point grows over the last half of its
horizon is reported (a warning that names the analysis to check, and ``stats["growing"]``),
where the analysis independently says that the loop is unstable; runs that settle, short
transients, noise and extremum seeking are not."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import NashseekWarning
from nashseek.experiments import paper
from nashseek.games import PAPER_X0, connectivity_game

GAME = connectivity_game()
RING = ns.Graph.ring(5)
X0 = np.asarray(PAPER_X0)
LAWS = paper.default_laws()


def _quiet(*args, **kwargs):
    """``ns.simulate`` that fails on any NashseekWarning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", NashseekWarning)
        return ns.simulate(*args, **kwargs)


def test_unstable_gains_are_reported_where_the_spectrum_says_so():
    law = LAWS["distributed_observer"].with_gains(k4=20.0)  # (below about 50: unstable)
    assert ns.analysis.spectral_abscissa(GAME, law, RING) > 0.1
    with pytest.warns(NashseekWarning, match="grew over the last half.*ns.analysis.is_stable"):
        res = ns.simulate(GAME, law, X0, 10.0, graph=RING)
    peaks = res.stats["growing"]["peaks"]
    assert len(peaks) == 4 and all(b > a for a, b in zip(peaks[:-1], peaks[1:], strict=True))
    assert res.stats["growing"]["since"] == pytest.approx(5.0, abs=0.02)


@pytest.mark.slow  # (max_delay's answer, and a sampled run with a delay)
def test_a_delay_beyond_max_delay_is_reported_and_names_max_delay():
    law = LAWS["distributed_observer"]
    trigger = ns.EventTrigger(c0=0.0, c1=0.05, rate=0.4)
    with pytest.warns(NashseekWarning, match=r"ns.analysis.max_delay \(this run delays .* 1 "):
        res = ns.simulate(GAME, law, X0, 30.0, graph=RING, trigger=trigger, delay=1,
                          loss=0.1, quantum=1e-4, key=0)  # fmt: skip
    # the analysis, independently: no delay is tolerated at this check period
    period = res.stats["check_period"]
    assert ns.analysis.max_delay(GAME, law, RING, sample_period=period, longest=2).delay == 0
    # and without the delay the same run settles, without a word
    calm = _quiet(GAME, law, X0, 30.0, graph=RING, trigger=trigger, loss=0.1, quantum=1e-4,
                  key=0)  # fmt: skip
    assert "growing" not in calm.stats
    assert np.linalg.norm(calm.final_x - ns.nash_equilibrium(GAME)) < 1e-3


@pytest.mark.fast_cases(2)
@pytest.mark.parametrize("name", paper.LAW_NAMES)
def test_runs_that_settle_and_short_transients_say_nothing(name):
    graph = RING if LAWS[name].requires_graph else None
    for t1 in (10.0, 0.3):  # (0.3: the filter laws first move away from x*, then come back)
        res = _quiet(GAME, LAWS[name], X0, t1, graph=graph)
        assert "growing" not in res.stats


@pytest.mark.slow  # (two runs; the fast test below checks the exemption on a path)
def test_noise_and_extremum_seeking_say_nothing():
    # neither settles (the check looks for their rest point), and neither grows
    noise = ns.MeasurementNoise(sigma_x=0.05)
    noisy = _quiet(GAME, LAWS["observer"], X0, 10.0, noise=noise, n_points=201)
    assert "growing" not in noisy.stats
    dithered = _quiet(GAME, ns.extremum_seeking(), X0, 10.0, n_points=201)  # (periodic)
    assert "growing" not in dithered.stats


def test_a_growing_path_is_growth_except_for_a_loop_without_a_rest_point():
    from nashseek.edge.growth import growth_of

    t = np.linspace(0.0, 10.0, 201)
    x_star = ns.nash_equilibrium(GAME)
    wobble = np.outer(np.exp(0.3 * t) * np.sin(3.0 * t), np.ones(GAME.n))
    path = x_star + 0.1 * wobble  # (a growing oscillation about x*)
    (found,) = growth_of(ns.closed_loop(GAME, LAWS["observer"]), t, path)
    assert found is not None and found["since"] == pytest.approx(5.0)
    assert growth_of(ns.closed_loop(GAME, ns.extremum_seeking()), t, path) == [None]
    assert growth_of(ns.closed_loop(GAME, LAWS["observer"]), t, x_star + 0 * path) == [None]


def test_a_batch_names_the_members_that_grow_where_the_spectrum_says_so():
    gains = [20.0, 200.0, 25.0]
    unstable = {
        k for k, g in enumerate(gains)
        if ns.analysis.spectral_abscissa(GAME, LAWS["distributed_observer"].with_gains(k4=g),
                                         RING) > 0
    }  # fmt: skip
    assert unstable == {0, 2}
    with pytest.warns(NashseekWarning, match=r"2 batch member\(s\) grew .* members \[0, 2\]"):
        batch = ns.simulate_batch(GAME, LAWS["distributed_observer"], X0, 10.0, graph=RING,
                                  gains={"k4": gains})  # fmt: skip
    assert set(batch.stats["growing"]) == unstable
