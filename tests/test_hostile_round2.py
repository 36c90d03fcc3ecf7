"""Hostile input, second round: each case failed (a hang, a wrap, a raw exception or a
misleading message) before its fix."""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import nashseek as ns
import nashseek.plotting  # noqa: F401
from nashseek.errors import InputError, NashseekWarning, SimulationError

PAPER = _cases.game("paper")
RING = _cases.graph("ring", 5)
X0 = np.asarray(ns.games.PAPER_X0)


def test_a_random_schedule_with_millions_of_switches_is_drawn_at_once():
    # H3: the switches were drawn in a Python loop (47 s for 6.7e6)
    schedule = ns.GraphSchedule.random([RING, ns.Graph.path(5)], 1e-6, 2e-6, seed=1)
    start = time.perf_counter()
    times, modes = schedule.switches(10.0)
    assert time.perf_counter() - start < 10.0 and times.size > 6e6
    assert np.all(np.diff(modes[:1000]) != 0)  # every switch changes the graph
    # the same switches whatever the horizon asked for
    short = schedule.switches(0.01)
    np.testing.assert_array_equal(short[0], times[: short[0].size])


def test_a_schedule_with_more_switches_than_max_steps_is_refused_before_running():
    # H4: it ran past 300 s
    schedule = ns.GraphSchedule.periodic([RING, ns.Graph.path(5)], dwell=1e-4)
    law = _cases.make_law("distributed_filter")
    start = time.perf_counter()
    with pytest.raises(InputError, match="switches 99999 times before t1"):
        ns.simulate(PAPER, law, X0, 10.0, graph=schedule, max_steps=1000)
    assert time.perf_counter() - start < 30.0


@pytest.mark.slow  # a batch and its per-member diagnosis; the single run's diagnosis of a
# NaN gradient is test_hostile.py::test_non_finite_gradient_mid_run_is_named (fast tier)
def test_a_batch_member_with_a_nan_gradient_names_the_player():
    # M2: it was reported as "max_steps at t = 0", which points at stiffness
    def cost(i, x):
        return jnp.where(i == 1, jnp.sqrt(x[1] + 5.0) + x[1] ** 2, (x[i] - 1.0) ** 2)

    game = ns.Game.from_indexed_cost(cost, [1, 1])
    law = _cases.make_law("observer")
    with pytest.warns(NashseekWarning, match="1 of 2 batch members"):
        batch = ns.simulate_batch(game, law, np.array([[0.0, 1.0], [0.0, -10.0]]), 1.0)
    assert list(batch.failed) == [1]
    (why,) = batch.failures().values()
    assert "player(s) [1]" in why and "not finite" in why


def test_max_sample_period_refuses_a_schedule_and_a_relative_accuracy_above_one():
    law = _cases.make_law("distributed_filter")
    schedule = ns.GraphSchedule.periodic([RING, ns.Graph.path(5)], dwell=1.0)
    # M3: it asked for a horizon argument that it does not have
    with pytest.raises(InputError, match="analyses the period map of one fixed graph"):
        ns.analysis.max_sample_period(PAPER, law, schedule)
    # M12: rtol = 2.0 was accepted
    with pytest.raises(InputError, match=r"rtol must be a relative accuracy in \(0, 1\)"):
        ns.analysis.max_sample_period(PAPER, law, RING, rtol=2.0)


def test_a_tiny_correlation_time_is_named_as_the_cause():
    # M5: a tiny tau was blamed on dt or max_steps
    law = _cases.make_law("observer")
    noise = ns.MeasurementNoise(sigma_x=0.01, tau=1e-7, kind="coloured")
    with pytest.raises(InputError, match="correlation time tau = 1e-07"):
        ns.simulate(PAPER, law, X0, 10.0, noise=noise)


def test_a_horizon_far_beyond_max_steps_is_named_as_the_cause():
    # M6: t1 = 1e308 was blamed on "large gains"
    law = _cases.make_law("observer")
    with pytest.raises(SimulationError, match="the horizon t1 - t0 = 1e\\+12 needs about"):
        ns.simulate(PAPER, law, X0, 1e12, max_steps=500, n_points=3)


def test_seeds_without_noise_are_refused():
    # M11: they were silently ignored
    law = _cases.make_law("observer")
    with pytest.raises(InputError, match="seeds are the members' Brownian paths"):
        ns.simulate_batch(PAPER, law, np.stack([X0, X0]), 1.0, seeds=[1, 2])


@pytest.mark.slow
def test_plots_of_unsaved_or_batched_trajectories_say_what_to_do():
    game, law = _cases.game("paper"), _cases.make_law("observer")
    x0 = _cases.x0("paper")
    final = ns.simulate(game, law, x0, 0.5, save="final")
    with pytest.raises(InputError, match="plot_trajectories needs trajectories"):
        ns.plotting.plot_trajectories(final)
    with pytest.raises(InputError, match="velocity_norm needs trajectories"):
        final.velocity_norm()
    batch = ns.simulate_batch(game, law, np.stack([x0, x0 + 0.1]), 0.5, n_points=5)
    with pytest.raises(InputError, match="holds a batch; plot one member"):
        ns.plotting.plot_trajectories(batch, "v")
    np.testing.assert_array_equal(batch[1].trajectory("v"), batch.v[1])


def test_analyze_quick_must_be_a_bool():
    from nashseek.experiments import analyze

    with pytest.raises(InputError, match="quick must be True or False"):
        analyze.run(quick="yes")
