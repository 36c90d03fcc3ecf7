"""One preparation step and one vocabulary at every entry point (simulate, simulate_batch,
solve): the batch takes every option simulate takes and returns the same result type.

Every run here is of the paper's game under the distributed filter on the ring, with
:data:`N` saved times: the tests are about the entry points, not the law, and each
distinct structure (save, progress meter, noise, sampling, batch) is one compiled
program, so runs that only differ in numbers (gains, x0, t1, tolerances, the sample
period) share theirs. The runs several tests read are cached below (``_batch``,
``_single``, ``_sampled``).
"""

from __future__ import annotations

import functools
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
LAW = _cases.make_law("distributed_filter")
N = 5  # saved times of every run (but the one that saves none)
K1S = np.array([3.0, 4.0, 5.0])
#: the parts of every loop here (so that simulate's and solve's loops are one structure)
PARTS = dict(graph=RING, actuator=ns.saturation(3.0), measurement=ns.ExactMeasurement())
#: every option of simulate at once, for the batch (which saves the estimator states too)
#: and its members (which keep x, v and the signals: ``Save(states=False)``)
OPTIONS = dict(n_points=N, init={"xhat": X0S[0]}, **PARTS)
#: sampled-data runs: 1000 periods of 2 ms over [0, 2] (the periods' count is a shape)
SAMPLED = dict(n_points=N, sample_period=0.002, **PARTS)


@functools.cache
def _batch():
    """The batch over k1 and x0 with every option, run with DeprecationWarning as an error
    (the current names warn nothing)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        return ns.simulate_batch(
            PAPER, LAW, X0S, 3.0, gains={"k1": K1S}, save=ns.Save(states=True), **OPTIONS
        )


@functools.cache
def _single(b):
    """Member ``b`` of :func:`_batch`, run alone by simulate, keeping no estimator states."""
    law = LAW.with_gains(k1=K1S[b])
    return ns.simulate(PAPER, law, X0S[b], 3.0, save=ns.Save(states=False), **OPTIONS)


@functools.cache
def _sampled(stepping):
    """The sampled-data batch over k1 and x0 with ``stepping``."""
    return ns.simulate_batch(PAPER, LAW, X0S, 2.0, gains={"k1": K1S}, stepping=stepping,
                             **SAMPLED)  # fmt: skip


def _loop(b=0):
    """The loop of :func:`_single` ``(b)`` (solve's runs of it share its program)."""
    return ns.closed_loop(PAPER, LAW.with_gains(k1=K1S[b]), **PARTS)


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_a_batch_takes_every_option_of_simulate_and_each_member_equals_simulate():
    batch = _batch()
    assert isinstance(batch, ns.SimulationResult) and batch.is_batch and len(batch) == 3
    for b in range(3):
        one = _single(b)
        member = batch[b]
        assert not member.is_batch and member.gains["k1"] == K1S[b]
        np.testing.assert_allclose(member.x, one.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(member.u_applied, one.u_applied, rtol=0, atol=1e-9)
        assert np.max(np.abs(member.u_applied)) <= 3.0 + 1e-12  # the saturation applied
        assert np.max(np.abs(member.u)) > 3.0  # (and had something to clip)
        np.testing.assert_allclose(batch.final_x[b], one.final_x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(member.xhat[0], X0S[0], rtol=0, atol=0)  # init= applied


@pytest.mark.slow
def test_a_sampled_batch_equals_sampled_simulations():
    for stepping in ("independent", "shared"):
        batch = _sampled(stepping)
        assert batch.stats["solver"].startswith("sampled-data")
        for b in range(3):
            one = ns.simulate(PAPER, LAW.with_gains(k1=K1S[b]), X0S[b], 2.0, **SAMPLED)
            _cases.assert_equal_to_rounding(batch.x[b], one.x, err_msg=stepping)  # exact periods


@pytest.mark.slow
def test_save_is_one_specification_everywhere():
    assert ns.Save.of("final") == ns.Save(states=False, trajectories=False)
    assert ns.Save.of("all") == ns.Save(states=True) and ns.Save.of(None) == ns.Save()
    one = _single(0)  # save=ns.Save(states=False)
    assert one.stats["save"] == "signals" and "xhat" not in one.estimates
    batch = _batch()  # save=ns.Save(states=True)
    assert batch.xhat.shape == (3, N, 10) and batch.states["z"].shape == (3, N, 5, 10)
    law = LAW.with_gains(k1=K1S[0])
    final = ns.simulate(PAPER, law, X0S[0], 3.0, save="final", **OPTIONS)
    assert final.x is None and final.final_x.shape == (10,)
    np.testing.assert_allclose(final.final_x, one.final_x, rtol=0, atol=1e-12)
    loop = _loop()
    sol = ns.solve(loop, loop.initial_state(X0S[0]), np.linspace(0, 1, N), save=ns.Save(False))
    assert "xhat" not in sol.estimates and "z" not in sol.estimates
    for bad in ("everything", 3, ns.Save):
        with pytest.raises(InputError, match="save"):
            ns.simulate(PAPER, LAW, X0S[0], 1.0, save=bad, **PARTS)
    with pytest.raises(InputError, match="states"):
        ns.Save(states="yes")
    with pytest.raises(InputError, match="the core saves at every time"):
        ns.solve(loop, loop.initial_state(X0S[0]), np.linspace(0, 1, N), save="final")


@pytest.mark.slow
def test_progress_is_one_type_everywhere():
    meter = diffrax.TextProgressMeter(minimum_increase=0.5)
    res = ns.simulate(PAPER, LAW, X0S[0], 0.5, n_points=N, progress=meter, **PARTS)
    assert res.ok
    loop = _loop()
    ts = np.linspace(0.0, 0.5, N)
    ns.solve(loop, loop.initial_state(X0S[0]), ts, progress=False, save=ns.Save(False))
    for call in (
        lambda: ns.simulate(PAPER, LAW, X0S[0], 0.5, progress="yes", **PARTS),
        lambda: ns.solve(loop, loop.initial_state(X0S[0]), np.array([0.5]), progress=3),
    ):
        with pytest.raises(InputError, match="progress must be True, False or a diffrax"):
            call()


@pytest.mark.slow
def test_old_keyword_names_work_for_one_release_with_a_deprecation_warning():
    law = LAW
    kw = dict(save="signals", **OPTIONS)  # (the program of _single)
    with pytest.warns(DeprecationWarning, match=r"simulate\(strategy=...\) is deprecated"):
        old = ns.simulate(PAPER, strategy=law, x0=X0S[0], t1=0.5, **kw)
    new = ns.simulate(PAPER, law, X0S[0], 0.5, **kw)
    np.testing.assert_array_equal(old.x, new.x)
    with pytest.raises(InputError, match="give law= only"):
        ns.simulate(PAPER, law, X0S[0], 0.5, strategy=law, **PARTS)
    loop = _loop()
    s0, ts = loop.initial_state(X0S[0]), np.linspace(0.0, 0.5, N)
    with pytest.warns(DeprecationWarning, match=r"solve\(dt0=...\)"):
        a = ns.solve(loop, s0, ts, dt0=1e-3, controller=diffrax.ConstantStepSize())
    b = ns.solve(loop, s0, ts, dt=1e-3, controller=diffrax.ConstantStepSize())
    np.testing.assert_array_equal(a.x, b.x)
    with pytest.warns(DeprecationWarning, match=r"solve\(progress_meter=...\)"):
        ns.solve(loop, s0, ts, progress_meter=diffrax.NoProgressMeter(), save=ns.Save(False))
    with pytest.warns(DeprecationWarning, match="SimulationResult.strategy"):
        assert new.strategy is law
    with pytest.warns(DeprecationWarning, match="nashseek.laws.State moved"):
        assert ns.laws.State is ns.State
    assert ns.BatchResult is ns.SimulationResult


SEEDS = [2**32 + 5, 5, 2**62]  # a seed of 2**32 + 5 used to wrap to 5 in a batch


@pytest.mark.slow
def test_seeds_are_int64_end_to_end_alone_and_in_a_batch():
    # the seed of a member becomes its key (jax.random.key) as simulate's key= does, for
    # the noise and the lost messages alike: the losses of sampled-data runs show it here
    # (compiled in a fraction of the time of an SDE; the noise: the slow test below)
    kw = dict(loss=0.3, **SAMPLED)
    batch = ns.simulate_batch(PAPER, LAW, X0S[0], 2.0, seeds=SEEDS, **kw)
    assert batch.stats["seeds"] == SEEDS
    for b, seed in enumerate(SEEDS):
        one = ns.simulate(PAPER, LAW, X0S[0], 2.0, key=seed, **kw)
        _cases.assert_equal_to_rounding(batch.x[b], one.x, err_msg=str(seed))
        assert batch.stats["delivered"][b] == one.stats["delivered"]
    assert not np.allclose(batch.x[0], batch.x[1])  # 2**32 + 5 is not 5
    assert batch.stats["delivered"][0] != batch.stats["delivered"][1]
    for bad in ([2**63], [-1], [1.5], [[1, 2]]):
        with pytest.raises(InputError, match="seeds must be integers in"):
            ns.simulate_batch(PAPER, LAW, X0S[0], 2.0, seeds=bad, **kw)
    with pytest.raises(InputError, match="at most 2\\*\\*63 - 1"):
        ns.simulate(PAPER, LAW, X0S[0], 2.0, key=2**64, **kw)


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_noise_seeds_are_int64_end_to_end_alone_and_in_a_batch():
    noise = ns.MeasurementNoise(sigma_x=0.05)
    kw = dict(graph=RING, n_points=N, noise=noise, dt=1e-3)
    batch = ns.simulate_batch(PAPER, LAW, X0S[0], 0.3, seeds=SEEDS, **kw)
    assert batch.stats["seeds"] == SEEDS
    for b, seed in enumerate(SEEDS):
        one = ns.simulate(PAPER, LAW, X0S[0], 0.3, key=seed, **kw)
        np.testing.assert_allclose(batch.x[b], one.x, rtol=0, atol=1e-12)
    assert not np.allclose(batch.x[0], batch.x[1])  # 2**32 + 5 is not 5
    for bad in ([2**63], [-1], [1.5], [[1, 2]]):
        with pytest.raises(InputError, match="seeds must be integers in"):
            ns.simulate_batch(PAPER, LAW, X0S[0], 0.3, graph=RING, noise=noise, seeds=bad)
    with pytest.raises(InputError, match="at most 2\\*\\*63 - 1"):
        ns.simulate(PAPER, LAW, X0S[0], 0.3, graph=RING, noise=noise, key=2**64)


def test_sample_periods_that_run_no_period_or_too_many_are_refused_before_running():
    law = LAW
    with pytest.raises(InputError, match="longer than the horizon"):
        ns.simulate(PAPER, law, X0S[0], 1.0, sample_period=2.0, **PARTS)
    with pytest.raises(InputError, match="more than max_steps = 200000"):
        ns.simulate(PAPER, law, X0S[0], 30.0, sample_period=2e-9, **PARTS)
    with pytest.raises(InputError, match="more than max_steps"):
        ns.simulate(PAPER, law, X0S[0], 1e308, sample_period=1e-3, **PARTS)
    # the cap is max_steps, as for the solver's steps: 1000 periods run with max_steps=1000
    res = ns.simulate(
        PAPER, law, X0S[0], 1.0, max_steps=1000, **{**SAMPLED, "sample_period": 1e-3}
    )
    assert res.stats["num_steps"] == 1000
    with pytest.raises(InputError, match="more than max_steps = 999"):
        ns.simulate(PAPER, law, X0S[0], 1.0, max_steps=999, **{**SAMPLED, "sample_period": 1e-3})


@pytest.mark.slow
def test_results_name_every_state_and_signal_of_any_part():
    res = _batch()[0]  # save=Save(states=True)
    assert set(res.states) == {"xhat", "z"}
    np.testing.assert_array_equal(res.z, res.states["z"])
    np.testing.assert_array_equal(res.y, res.estimates["y"])
    assert res.consensus_error().shape == (N,)
    with pytest.raises(AttributeError, match="has no estimator state 'vbar'"):
        _ = res.vbar
    lean = _single(0)  # save=Save(states=False)
    with pytest.raises(AttributeError, match="'z' was not saved"):
        _ = lean.z


def test_a_batched_loop_stacks_its_members_and_refuses_imex():
    loops = [_loop(b) for b in range(3)]
    batched = BatchedLoop.stack(loops)
    assert batched.size == 3
    state = batched.initial_state(X0S)
    np.testing.assert_array_equal(state.x, X0S)  # a leading member axis
    first = batched.first
    assert float(first.law.gains()["k1"]) == K1S[0] and first.graph is not None
    with pytest.raises(InputError, match="a batch with shared steps does not run it"):
        ns.solve(batched, state, np.linspace(0.0, 2.0, N), solver=ns.IMEX())


@pytest.mark.slow
def test_a_batched_loop_through_solve_equals_vmap_of_solve():
    # (simulate_batch(stepping="shared") solves a BatchedLoop by solve: the shared batches
    # of test_a_sampled_batch_equals_sampled_simulations and test_batch check it coarsely)
    loops = [_loop(b) for b in range(3)]
    batched = BatchedLoop.stack(loops)
    assert batched.size == 3
    ts = np.linspace(0.0, 2.0, N)
    tight = dict(rtol=1e-11, atol=1e-13)  # the members share steps: equal to the tolerance
    sol = ns.solve(batched, batched.initial_state(X0S), ts, **tight)
    assert sol.x.shape == (3, N, 10) and list(sol.result) == [0, 0, 0]
    for b, loop in enumerate(loops):
        one = ns.solve(loop, loop.initial_state(X0S[b]), ts, save=ns.Save(False), **tight)
        np.testing.assert_allclose(sol.x[b], one.x, rtol=0, atol=1e-9)
    sampled = ns.solve(batched, batched.initial_state(X0S), ts, sample_period=0.002)
    for b, loop in enumerate(loops):
        one = ns.solve(loop, loop.initial_state(X0S[b]), ts, sample_period=0.002)
        np.testing.assert_array_equal(sampled.x[b], one.x)
    with pytest.raises(InputError, match="a batch with shared steps does not run it"):
        ns.solve(batched, batched.initial_state(X0S), ts, solver=ns.IMEX())


def test_the_batch_default_solver_stays_explicit_and_imex_is_refused():
    with pytest.raises(InputError, match="simulate_batch does not run it"):
        ns.simulate_batch(PAPER, LAW, X0S, 0.5, solver="imex", **PARTS)
    batch = _batch()  # (run with DeprecationWarning as an error)
    assert batch.stats["solver"] == "Tsit5"
    assert jax.tree_util.tree_leaves(batch.gains)  # every gain, per member
    assert batch.gains["k1"].tolist() == K1S.tolist()
