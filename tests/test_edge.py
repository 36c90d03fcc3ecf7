"""One preparation step and one vocabulary at every entry point (simulate, simulate_batch,
solve): the batch takes every option simulate takes and returns the same result type."""

from __future__ import annotations

import warnings

import diffrax
import jax
import numpy as np
import pytest

import _cases
import nashseek as ns
from nashseek.core.batched import BatchedLoop
from nashseek.errors import InputError

PAPER = _cases.game("paper")
RING = _cases.graph("ring", 5)
X0S = np.random.default_rng(11).uniform(-1.5, 1.5, (3, 10))


def test_a_batch_takes_every_option_of_simulate_and_each_member_equals_simulate():
    law = _cases.make_law("distributed_observer")
    options = dict(
        graph=RING, n_points=9, actuator=ns.saturation(3.0), init={"xbar": X0S[0]},
        measurement=ns.ExactMeasurement(),
    )  # fmt: skip
    k1s = np.array([3.0, 4.0, 5.0])
    batch = ns.simulate_batch(PAPER, law, X0S, 3.0, gains={"k1": k1s}, **options)
    assert isinstance(batch, ns.SimulationResult) and batch.is_batch and len(batch) == 3
    for b in range(3):
        one = ns.simulate(PAPER, law.with_gains(k1=k1s[b]), X0S[b], 3.0, **options)
        member = batch[b]
        assert not member.is_batch and member.gains["k1"] == k1s[b]
        np.testing.assert_allclose(member.x, one.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(member.u_applied, one.u_applied, rtol=0, atol=1e-9)
        assert np.max(np.abs(member.u_applied)) <= 3.0 + 1e-12  # the saturation applied
        np.testing.assert_allclose(batch.final_x[b], one.final_x, rtol=0, atol=1e-9)


def test_a_sampled_batch_equals_sampled_simulations():
    law = _cases.make_law("distributed_filter")
    kw = dict(graph=RING, n_points=7, sample_period=0.004)
    for stepping in ("independent", "shared"):
        batch = ns.simulate_batch(PAPER, law, X0S, 2.0, stepping=stepping, **kw)
        assert batch.stats["solver"].startswith("sampled-data")
        for b in range(3):
            one = ns.simulate(PAPER, law, X0S[b], 2.0, **kw)
            np.testing.assert_array_equal(batch.x[b], one.x)  # the same exact periods


def test_save_is_one_specification_everywhere():
    law = _cases.make_law("observer")
    assert ns.Save.of("final") == ns.Save(states=False, trajectories=False)
    assert ns.Save.of("all") == ns.Save(states=True) and ns.Save.of(None) == ns.Save()
    one = ns.simulate(PAPER, law, X0S[0], 1.0, n_points=5, save=ns.Save(states=False))
    assert one.stats["save"] == "signals" and "xbar" not in one.estimates
    batch = ns.simulate_batch(PAPER, law, X0S, 1.0, n_points=5, save=ns.Save(states=True))
    assert batch.xbar.shape == (3, 5, 10) and batch.states["vbar"].shape == (3, 5, 10)
    final = ns.simulate(PAPER, law, X0S[0], 1.0, n_points=5, save="final")
    assert final.x is None and final.final_x.shape == (10,)
    np.testing.assert_allclose(final.final_x, one.final_x, rtol=0, atol=1e-12)
    loop = ns.closed_loop(PAPER, law)
    sol = ns.solve(loop, loop.initial_state(X0S[0]), np.linspace(0, 1, 5), save=ns.Save(False))
    assert "xbar" not in sol.estimates
    for bad in ("everything", 3, ns.Save):
        with pytest.raises(InputError, match="save"):
            ns.simulate(PAPER, law, X0S[0], 1.0, save=bad)
    with pytest.raises(InputError, match="states"):
        ns.Save(states="yes")
    with pytest.raises(InputError, match="the core saves at every time"):
        ns.solve(loop, loop.initial_state(X0S[0]), np.linspace(0, 1, 5), save="final")


def test_progress_is_one_type_everywhere():
    law = _cases.make_law("filter")
    meter = diffrax.TextProgressMeter(minimum_increase=0.5)
    res = ns.simulate(PAPER, law, X0S[0], 0.5, n_points=3, progress=meter)
    assert res.ok
    loop = ns.closed_loop(PAPER, law)
    ns.solve(loop, loop.initial_state(X0S[0]), np.array([0.0, 0.5]), progress=False)
    for call in (
        lambda: ns.simulate(PAPER, law, X0S[0], 0.5, progress="yes"),
        lambda: ns.solve(loop, loop.initial_state(X0S[0]), np.array([0.5]), progress=3),
    ):
        with pytest.raises(InputError, match="progress must be True, False or a diffrax"):
            call()


def test_old_keyword_names_work_for_one_release_with_a_deprecation_warning():
    law = _cases.make_law("filter")
    with pytest.warns(DeprecationWarning, match=r"simulate\(strategy=...\) is deprecated"):
        old = ns.simulate(PAPER, strategy=law, x0=X0S[0], t1=0.5, n_points=3)
    new = ns.simulate(PAPER, law, X0S[0], 0.5, n_points=3)
    np.testing.assert_array_equal(old.x, new.x)
    with pytest.raises(InputError, match="give law= only"):
        ns.simulate(PAPER, law, X0S[0], 0.5, strategy=law)
    loop = ns.closed_loop(PAPER, law)
    s0, ts = loop.initial_state(X0S[0]), np.array([0.0, 0.5])
    with pytest.warns(DeprecationWarning, match=r"solve\(dt0=...\)"):
        a = ns.solve(loop, s0, ts, dt0=1e-3, controller=diffrax.ConstantStepSize())
    b = ns.solve(loop, s0, ts, dt=1e-3, controller=diffrax.ConstantStepSize())
    np.testing.assert_array_equal(a.x, b.x)
    with pytest.warns(DeprecationWarning, match=r"solve\(progress_meter=...\)"):
        ns.solve(loop, s0, ts, progress_meter=diffrax.NoProgressMeter())
    with pytest.warns(DeprecationWarning, match="SimulationResult.strategy"):
        assert new.strategy is law
    with pytest.warns(DeprecationWarning, match="nashseek.laws.State moved"):
        assert ns.laws.State is ns.State
    assert ns.BatchResult is ns.SimulationResult


def test_seeds_are_int64_end_to_end_alone_and_in_a_batch():
    # a seed of 2**32 + 5 used to wrap to 5 in a batch (through float64 and uint32)
    law = _cases.make_law("observer")
    noise = ns.MeasurementNoise(sigma_x=0.05)
    seeds = [2**32 + 5, 5, 2**62]
    batch = ns.simulate_batch(PAPER, law, X0S[0], 0.3, n_points=4, noise=noise, seeds=seeds,
                              dt=1e-3)  # fmt: skip
    assert batch.stats["seeds"] == seeds
    for b, seed in enumerate(seeds):
        one = ns.simulate(PAPER, law, X0S[0], 0.3, n_points=4, noise=noise, key=seed, dt=1e-3)
        np.testing.assert_allclose(batch.x[b], one.x, rtol=0, atol=1e-12)
    assert not np.allclose(batch.x[0], batch.x[1])  # 2**32 + 5 is not 5
    for bad in ([2**63], [-1], [1.5], [[1, 2]]):
        with pytest.raises(InputError, match="seeds must be integers in"):
            ns.simulate_batch(PAPER, law, X0S[0], 0.3, noise=noise, seeds=bad)
    with pytest.raises(InputError, match="at most 2\\*\\*63 - 1"):
        ns.simulate(PAPER, law, X0S[0], 0.3, noise=noise, key=2**64)


def test_sample_periods_that_run_no_period_or_too_many_are_refused_before_running():
    law = _cases.make_law("observer")
    with pytest.raises(InputError, match="longer than the horizon"):
        ns.simulate(PAPER, law, X0S[0], 1.0, sample_period=2.0)
    with pytest.raises(InputError, match="more than max_steps = 200000"):
        ns.simulate(PAPER, law, X0S[0], 30.0, sample_period=2e-9)
    with pytest.raises(InputError, match="more than max_steps"):
        ns.simulate(PAPER, law, X0S[0], 1e308, sample_period=1e-3)
    # the cap is max_steps, as for the solver's steps
    res = ns.simulate(PAPER, law, X0S[0], 1.0, sample_period=1e-3, max_steps=1000, n_points=3)
    assert res.stats["num_steps"] == 1000


def test_results_name_every_state_and_signal_of_any_part():
    law = _cases.make_law("distributed_filter")
    res = ns.simulate(PAPER, law, X0S[0], 0.5, graph=RING, n_points=3, save="all")
    assert set(res.states) == {"xhat", "z"}
    np.testing.assert_array_equal(res.z, res.states["z"])
    np.testing.assert_array_equal(res.y, res.estimates["y"])
    assert res.consensus_error().shape == (3,)
    with pytest.raises(AttributeError, match="has no estimator state 'vbar'"):
        _ = res.vbar
    lean = ns.simulate(PAPER, law, X0S[0], 0.5, graph=RING, n_points=3, save="signals")
    with pytest.raises(AttributeError, match="'z' was not saved"):
        _ = lean.z


def test_a_batched_loop_through_solve_equals_vmap_of_solve():
    law = _cases.make_law("filter")
    loops = [ns.closed_loop(PAPER, law.with_gains(k1=k)) for k in (3.0, 4.0)]
    batched = BatchedLoop.stack(loops)
    assert batched.size == 2
    ts = np.linspace(0.0, 2.0, 5)
    tight = dict(rtol=1e-11, atol=1e-13)  # the members share steps: equal to the tolerance
    sol = ns.solve(batched, batched.initial_state(X0S[:2]), ts, **tight)
    assert sol.x.shape == (2, 5, 10) and list(sol.result) == [0, 0]
    for b, loop in enumerate(loops):
        one = ns.solve(loop, loop.initial_state(X0S[b]), ts, **tight)
        np.testing.assert_allclose(sol.x[b], one.x, rtol=0, atol=1e-9)
    sampled = ns.solve(batched, batched.initial_state(X0S[:2]), ts, sample_period=0.01)
    for b, loop in enumerate(loops):
        one = ns.solve(loop, loop.initial_state(X0S[b]), ts, sample_period=0.01)
        np.testing.assert_array_equal(sampled.x[b], one.x)
    with pytest.raises(InputError, match="a batch with shared steps does not run it"):
        ns.solve(batched, batched.initial_state(X0S[:2]), ts, solver=ns.IMEX())


def test_the_batch_default_solver_stays_explicit_and_imex_is_refused():
    law = _cases.make_law("distributed_filter")
    with pytest.raises(InputError, match="simulate_batch does not run it"):
        ns.simulate_batch(PAPER, law, X0S, 0.5, graph=RING, solver="imex")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the new names warn nothing
        batch = ns.simulate_batch(PAPER, law, X0S, 0.5, graph=RING, n_points=3)
    assert batch.stats["solver"] == "Tsit5"
    assert jax.tree_util.tree_leaves(batch.gains)  # every gain, per member
