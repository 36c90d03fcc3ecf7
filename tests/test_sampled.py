"""Sampled-data control: exact zero-order hold, first-order agreement with the
continuous loop, and the longest stable sample period.

A sampled run's program depends on its law, its number of periods and of saved times, not
on the period or the horizon: the runs of the paper game here are :data:`PERIODS` periods
long, saved at three times, so that each law's runs (below and above its longest stable
period, the first-order study, the held input, the saves) share one program.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import _cases
import _reference as ref
import nashseek as ns
from nashseek.errors import InputError, SimulationDivergedError

QUAD = _cases.game("quad4")  # 4 scalar players, P = A x + c
A, C = np.asarray(QUAD.A), np.asarray(QUAD.c)
#: the periods of every sampled run of the paper game: 100 s and more at 0.8 times the
#: longest stable period of each law (0.0086 s to 0.11 s)
PERIODS = 15_000


def _graph(kind):
    return _cases.graph("ring", 5) if kind in _cases.DISTRIBUTED else None


@functools.cache
def _bound(kind):
    """max_sample_period of the paper game under the law of ``kind``."""
    return ns.analysis.max_sample_period(_cases.game("paper"), _cases.make_law(kind), _graph(kind))


def _sampled(kind, period, save="auto", ts=None, **kw):
    """PERIODS periods of ``period`` from the paper's x0, saved at ``ts`` (default: three
    times over the horizon)."""
    t1 = PERIODS * period
    ts = np.linspace(0.0, t1, 3) if ts is None else ts
    law = _cases.make_law(kind)
    return ns.simulate(_cases.game("paper"), law, ref.PAPER_X0, t1, graph=_graph(kind), ts=ts,
                       sample_period=period, save=save, **kw)  # fmt: skip


@functools.cache
def _below(kind, save="auto"):
    """The run at 0.8 times the longest stable period."""
    return _sampled(kind, 0.8 * _bound(kind).period, save=save)


#: one sampled-data period (eager op by op it compiles each operation; one program here)
_sampled_step = eqx.filter_jit(lambda loop, s, dt: loop.sampled_step(0.0, s, dt))


def held_period_by_expm(kind, gains, w0, dt, adjacency=None):
    """One period of sampled-data control of the typed-out equations, by the matrix
    exponential of the continuous dynamics with the samples held (no nashseek).

    State w = (x, v, estimator states); the held values (sampled x, input u,
    neighbours' z) enter as constants of an augmented linear system.
    """
    n = 4
    x, v = w0["x"], w0["v"]
    k1 = gains["k1"]
    if kind == "observer":
        xb, vb = w0["xbar"], w0["vbar"]
        u = -k1 * (A @ x + C + vb)
        # d/dt (x, v, x̄, v̄) = M (x, v, x̄, v̄) + B (x_k, u, 1)
        k2, k3 = gains["k2"], gains["k3"]
        I, Z = np.eye(n), np.zeros((n, n))
        M = np.block([[Z, I, Z, Z], [Z, Z, Z, Z], [Z, Z, -k2 * I, I], [Z, Z, -k3 * I, Z]])
        drive = np.concatenate([np.zeros(n), u, k2 * x, k3 * x + u])
        y0 = np.concatenate([x, v, xb, vb])
    else:  # distributed filter, z held for the neighbours
        k2, kc = gains["k2"], gains["k3"]
        xh, Zs = w0["xhat"], w0["z"]
        u = -k1 * (np.einsum("rj,rj->r", A, Zs) + C + (-xh + k2 * x))
        Adj = np.asarray(adjacency)
        deg = Adj.sum(1)
        rate = kc * (deg[:, None] + Adj)  # own decay of z_ic (scalar players: owner(c) = c)
        b = kc * (Adj @ Zs + Adj * x[None, :])
        I, Zn = np.eye(n), np.zeros((n, n))
        M = np.block(
            [[Zn, I, Zn, np.zeros((n, n * n))], [Zn, Zn, Zn, np.zeros((n, n * n))],
             [Zn, Zn, -k2 * I, np.zeros((n, n * n))],
             [np.zeros((n * n, 3 * n)), -np.diag(rate.ravel())]]
        )  # fmt: skip
        drive = np.concatenate([np.zeros(n), u, k2**2 * x, b.ravel()])
        y0 = np.concatenate([x, v, xh, Zs.ravel()])
    D = y0.size
    aug = np.zeros((D + 1, D + 1))
    aug[:D, :D] = M
    aug[:D, D] = drive
    return (scipy.linalg.expm(aug * dt) @ np.concatenate([y0, [1.0]]))[:D]


@pytest.mark.parametrize("kind", ["observer", "distributed_filter"])
def test_one_period_is_the_exact_zero_order_hold(kind, rng):
    graph = _cases.graph("weighted", 4) if kind == "distributed_filter" else None
    gains = {"observer": {"k1": 1.3, "k2": 4.0, "k3": 5.0},
             "distributed_filter": {"k1": 1.3, "k2": 4.0, "k3": 7.0}}[kind]  # fmt: skip
    law = _cases.CONSTRUCTORS[kind](**gains)
    loop = ns.closed_loop(QUAD, law, graph)
    s = loop.initial_state(rng.normal(size=4), v0=rng.normal(size=4))
    s = s._replace(
        gradient={k: jnp.asarray(rng.normal(size=np.shape(a))) for k, a in s.gradient.items()},
        velocity={k: jnp.asarray(rng.normal(size=np.shape(a))) for k, a in s.velocity.items()},
    )
    w0 = {"x": np.asarray(s.x), "v": np.asarray(s.v), **{k: np.asarray(a) for k, a in
          {**s.gradient, **s.velocity}.items()}}  # fmt: skip
    for dt in (0.01, 0.3):
        got = _sampled_step(loop, s, jnp.float64(dt))
        flat = np.concatenate([got.x, got.v] + ([got.velocity["xbar"], got.velocity["vbar"]]
                              if kind == "observer" else [got.velocity["xhat"],
                              np.ravel(got.gradient["z"])]))  # fmt: skip
        want = held_period_by_expm(kind, gains, w0, dt, None if graph is None else graph.adjacency)
        np.testing.assert_allclose(flat, want, rtol=1e-11, atol=1e-11)


@pytest.mark.slow
def test_short_periods_approach_the_continuous_loop_at_first_order():
    # on [0, 1.25] (the horizons PERIODS * Ts run on, saving nothing later)
    law = _cases.make_law("observer")
    game = _cases.game("paper")
    ts = [0.0, 0.6, 1.25]
    cont = ns.simulate(game, law, ref.PAPER_X0, 1.25, ts=ts, rtol=1e-11, atol=1e-13)
    errors = [
        np.max(np.abs(_sampled("observer", Ts, ts=ts).x - cont.x)) for Ts in (0.004, 0.002, 0.001)
    ]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((1.8 < ratios) & (ratios < 2.2)), ratios  # error ∝ Ts


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_max_sample_period_agrees_with_simulation(kind):
    bound = _bound(kind)
    assert bound.exact and 1e-3 < bound.period < 10.0
    x_star = _cases.x_star("paper")
    below = _below(kind)
    assert below.stats["num_steps"] == PERIODS and PERIODS * 0.8 * bound.period >= 100.0
    assert below.distance_to(x_star)[-1] < 1e-6
    with pytest.raises(SimulationDivergedError, match="sample period"):
        _sampled(kind, 1.25 * bound.period, divergence_bound=1e6)


def test_sampled_run_records_the_held_input():
    period = 0.8 * _bound("filter").period  # (a stable run of PERIODS periods)
    res = _sampled("filter", period, ts=[0.0, 0.5 * period, 0.9 * period])
    np.testing.assert_allclose(res.u[1], res.u[0])  # one period: the same held input
    np.testing.assert_allclose(res.u[2], res.u[0])
    # the plant moved exactly under the held input: x(t) = x0 + t v0 + t²/2 u0
    t = 0.9 * period
    np.testing.assert_allclose(res.x[2], ref.PAPER_X0 + 0.5 * t**2 * res.u[0], atol=1e-14)
    assert res.stats["sample_period"] == period and "zero-order hold" in res.stats["solver"]


def test_bad_sample_period():
    with pytest.raises(InputError, match="sample_period"):
        ns.simulate(_cases.game("paper"), _cases.make_law("observer"), ref.PAPER_X0, 1.0,
                    sample_period=-0.1)  # fmt: skip


def test_save_signals_keeps_the_trajectory_and_drops_the_estimates():
    full = _below("distributed_filter", save="all")  # (the program of the run "auto" saves)
    lean = _below("distributed_filter", save="signals")
    assert full.stats["save"] == "all" and lean.stats["save"] == "signals"
    np.testing.assert_array_equal(lean.x, full.x)
    np.testing.assert_array_equal(lean.v, full.v)
    assert full.z.shape == (3, 5, 10)
    with pytest.raises(AttributeError, match="was not saved"):
        lean.z  # noqa: B018  (the property raises)
    np.testing.assert_allclose(  # the same numbers, compiled in another program
        lean.estimates["consensus_error"], full.estimates["consensus_error"], rtol=1e-14
    )
