"""The default sampled-data form of a part (nashseek.laws._held).

Every part runs in sampled data: one without an exact step of its own advances its own
rows with everything from outside held at the sample. The checks here are against
independent truth: the closed-form zero-order-hold steps of the paper's parts (which
hold the neighbours' rows exactly as the default must), a fine-step SciPy integration of
a nonlinear part with the neighbours held by hand, the matrix exponential of a linear
field, and continuous-time runs of the laws that had no sampled form before.
"""

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import _cases
import nashseek as ns
from nashseek.errors import InputError
from nashseek.laws import (
    COORDINATOR,
    AbstractAffineGradientInformation,
    AbstractAffineVelocityEstimate,
    AbstractGradientInformation,
    AbstractVelocityEstimate,
    ConsensusEstimate,
    HighPassFilter,
    MeasuredSelfConsensus,
    Observer,
)
from nashseek.laws._held import affine_step, field_rate, runge_kutta_step

PAPER = _cases.game("paper")
RING = _cases.graph("ring", 5)
OPERATOR = ns.closed_loop(PAPER, _cases.make_law("distributed_observer"), RING).graph.at(0.0)
PERIODS = (1e-3, 0.05, 0.5)


# -- the paper's parts without their exact steps --------------------------------------


class _GradientOnly(AbstractGradientInformation):
    """A built-in gradient part's field and nothing of its sampled step."""

    inner: AbstractGradientInformation
    requires_graph: ClassVar[bool] = True

    @property
    def state_names(self):  # type: ignore[override]
        return self.inner.state_names

    def init(self, x0, game):
        return self.inner.init(x0, game)

    def equilibrium(self, x_star, game):
        return self.inner.equilibrium(x_star, game)

    def gradient(self, t, state, x, game):
        return self.inner.gradient(t, state, x, game)

    def rhs(self, t, state, x, game, graph):
        return self.inner.rhs(t, state, x, game, graph)


class _AffineGradient(_GradientOnly, AbstractAffineGradientInformation):
    """The same, declared affine in its own states."""


class _VelocityOnly(AbstractVelocityEstimate):
    inner: AbstractVelocityEstimate

    @property
    def state_names(self):  # type: ignore[override]
        return self.inner.state_names

    def init(self, x0, v0):
        return self.inner.init(x0, v0)

    def equilibrium(self, x_star):
        return self.inner.equilibrium(x_star)

    def output(self, t, state, x, v):
        return self.inner.output(t, state, x, v)

    def rhs(self, t, state, x, v, u):
        return self.inner.rhs(t, state, x, v, u)


class _AffineVelocity(_VelocityOnly, AbstractAffineVelocityEstimate):
    pass


def _random_rows(seed, shape):
    return jnp.asarray(np.random.default_rng(seed).normal(size=shape))


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("inner", [ConsensusEstimate(200.0), MeasuredSelfConsensus(200.0)])
@pytest.mark.parametrize("dt", PERIODS)
def test_the_default_step_of_an_affine_consensus_equals_its_exact_step(inner, dt):
    # the exact step holds every neighbour's row at the sample: so must the default
    state = {"z": _random_rows(0, (5, PAPER.n))}
    x = _random_rows(1, (PAPER.n,))
    exact = inner.sampled_step(state, x, PAPER, OPERATOR, dt)["z"]
    affine = _AffineGradient(inner).held_step(0.0, state, x, PAPER, OPERATOR, dt)["z"]
    np.testing.assert_allclose(affine, exact, rtol=1e-12, atol=1e-12)
    stepped = _GradientOnly(inner).held_step(0.0, state, x, PAPER, OPERATOR, dt)["z"]
    np.testing.assert_allclose(stepped, exact, rtol=0, atol=1e-6)


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("inner", [Observer(10.0, 20.0), HighPassFilter(40.0)])
@pytest.mark.parametrize("dt", PERIODS)
def test_the_default_step_of_an_affine_estimate_equals_its_exact_step(inner, dt):
    x, v, u = (_random_rows(k, (PAPER.n,)) for k in (2, 3, 4))
    state = {name: _random_rows(5 + k, (PAPER.n,)) for k, name in enumerate(inner.state_names)}
    exact = inner.sampled_step(state, x, v, u, dt)
    for part, tol in ((_AffineVelocity(inner), 1e-12), (_VelocityOnly(inner), 1e-6)):
        moved = part.held_step(0.0, state, x, v, u, dt)
        for name in inner.state_names:
            np.testing.assert_allclose(moved[name], exact[name], rtol=tol, atol=tol)


@pytest.mark.slow
def test_a_law_of_parts_without_exact_steps_runs_as_the_paper_law_in_sampled_data():
    law = _cases.make_law("distributed_observer")
    plain = ns.SeekingLaw(
        law.k1, _AffineGradient(law.gradient_info), _AffineVelocity(law.velocity_estimate)
    )
    x0 = _cases.x0("paper")
    kw = dict(graph=RING, sample_period=0.01, n_points=11)
    paper = ns.simulate(PAPER, law, x0, 2.0, **kw)
    mine = ns.simulate(PAPER, plain, x0, 2.0, **kw)
    np.testing.assert_allclose(mine.x, paper.x, rtol=0, atol=1e-10)


# -- a nonlinear part against a fine-step reference -----------------------------------


class _Saturated(AbstractGradientInformation):
    """A saturated consensus: z_i' = -k Σ_j a_ij tanh(z_i - z_j) - k tanh(z_i - x)."""

    gain: Any
    requires_graph: ClassVar[bool] = True
    state_names: ClassVar[tuple[str, ...]] = ("z",)

    def init(self, x0, game):
        return {"z": jnp.tile(x0, (game.n_players, 1))}

    def gradient(self, t, state, x, game):
        return game.player_gradients(state["z"])

    def rhs(self, t, state, x, game, graph):
        z = state["z"]
        pull = jnp.sum(graph.adjacency[:, :, None] * jnp.tanh(z[:, None, :] - z[None, :, :]), 1)
        return {"z": -self.gain * (pull + jnp.tanh(z - x[None, :]))}


def _saturated_reference(z0, x, A, k, dt):
    """Each player's row by SciPy with every other row held at z0 (no nashseek code)."""
    out = np.empty_like(z0)
    for i in range(z0.shape[0]):

        def f(_, zi, i=i):
            pull = A[i] @ np.tanh(zi[None, :] - z0)
            return -k * (pull + np.tanh(zi - x))

        sol = scipy.integrate.solve_ivp(f, (0, dt), z0[i], rtol=1e-12, atol=1e-13)
        out[i] = sol.y[:, -1]
    return out


@pytest.mark.parametrize("dt", [0.01, 0.3])
def test_a_nonlinear_part_holds_its_neighbours_and_matches_a_fine_step_reference(dt):
    graph = ns.Graph.path(4)
    game = ns.games.random_quadratic_game([1, 2, 1, 1], seed=3)
    operator = ns.closed_loop(game, _cases.make_law("distributed_observer"), graph).graph.at(0.0)
    z0 = np.random.default_rng(7).normal(size=(4, game.n))
    x = np.random.default_rng(8).normal(size=game.n)
    part = _Saturated(3.0)
    moved = part.held_step(0.0, {"z": jnp.asarray(z0)}, jnp.asarray(x), game, operator, dt)
    want = _saturated_reference(z0, x, np.asarray(graph.adjacency), 3.0, dt)
    np.testing.assert_allclose(moved["z"], want, rtol=0, atol=1e-8)


def test_runge_kutta_substeps_follow_the_rate_and_a_time_varying_field():
    # s' = -ρ s + cos(t): exact solution in closed form; ρ = 500 sets 1e-4 substeps
    rho = 500.0

    def field(t, s):
        return {"s": -rho * s["s"] + jnp.cos(t)}

    s0, t0, dt = {"s": jnp.asarray([1.0])}, 0.3, 2e-3
    np.testing.assert_allclose(field_rate(field, t0, s0), rho, rtol=1e-12)
    got = runge_kutta_step(field, t0, s0, dt, 1e-3)["s"][0]
    # s(t) = e^{-ρ(t-t0)} (s0 - c(t0)) + c(t), c(t) = (ρ cos t + sin t) / (ρ² + 1)

    def c(t):
        return (rho * np.cos(t) + np.sin(t)) / (rho**2 + 1)

    want = np.exp(-rho * dt) * (1.0 - c(t0)) + c(t0 + dt)
    assert abs(got - want) < 20 * 3e-9  # 20 substeps of 1e-4, each within 3e-9 (documented)
    assert runge_kutta_step(field, t0, s0, 0.0, 1e-3)["s"][0] == 1.0


def test_the_affine_step_is_the_matrix_exponential_of_the_augmented_field():
    M = np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.5], [0.0, 0.3, -4.0]])
    c = np.array([0.2, -1.0, 3.0])
    s0 = np.array([1.0, -2.0, 0.5])
    got = affine_step(lambda s: {"s": jnp.asarray(M) @ s["s"] + c}, {"s": jnp.asarray(s0)}, 0.7)
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3] = M, c
    want = (scipy.linalg.expm(aug * 0.7) @ np.append(s0, 1.0))[:3]
    np.testing.assert_allclose(got["s"], want, rtol=1e-13, atol=1e-13)


# -- the declared layout --------------------------------------------------------------


class _BadOwners(_Saturated):
    owners: Any = eqx.field(static=True, default=None)  # (a tuple: static)

    def row_owners(self, game):
        return {"z": np.asarray(self.owners)} if self.owners is not None else {}


@pytest.mark.parametrize(
    ("owners", "match"),
    [
        (None, r"_BadOwners.row_owners\(\) names no owner for its state 'z'"),
        ((0, 1, 2), r"row_owners\(\)\['z'\] must be 4 integer player indices"),
        ((0, 1, 2, 9), r"each owner is a player index in \[0, 4\) or"),
    ],
)
def test_a_wrong_row_layout_is_named(owners, match):
    graph = ns.Graph.path(4)
    game = ns.games.random_quadratic_game([1, 1, 1, 1], seed=3)
    law = ns.SeekingLaw(1.0, _BadOwners(1.0, owners), Observer(10.0, 20.0))
    with pytest.raises(InputError, match=match):
        ns.simulate(game, law, np.zeros(4), 0.1, graph=graph, sample_period=0.01, n_points=2)


def test_the_built_in_parts_declare_who_holds_each_row():
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(_cases.make_law("distributed_filter"), cons)
    loop = ns.closed_loop(game, law, ns.Graph.ring(4))
    part = loop.law.gradient_info
    owners = part.row_owners(game)
    state = loop.initial_state(np.zeros(4)).gradient
    assert set(owners) == set(state) == {"z", "lam", "sigma"}
    for name, arr in state.items():
        assert owners[name].shape == (arr.shape[0],)
    child = np.asarray(part.tree).reshape(-1, 2)[:, 0]
    np.testing.assert_array_equal(owners["sigma"], child)
    shared = ns.closed_loop(game, ns.with_constraints(_cases.make_law("observer"), cons))
    assert np.all(shared.law.gradient_info.row_owners(game)["lam"] == COORDINATOR)


# -- the laws that had no sampled form, against continuous time -----------------------


def _close_to_continuous(game, law, x0, t1, graph=None, **options):
    kw = dict(graph=graph, n_points=41, **options)
    continuous = ns.simulate(game, law, x0, t1, **kw)
    sampled = ns.simulate(game, law, x0, t1, sample_period=1e-3, **kw)
    gap = float(np.max(np.abs(sampled.x - continuous.x)))
    assert gap < 5e-2, gap


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["observer", "distributed_filter"])
def test_constrained_laws_run_in_sampled_data_as_in_continuous_time(kind):
    game, cons = ns.games.cournot_capacity()
    graph = ns.Graph.ring(4) if kind.startswith("distributed") else None
    law = ns.with_constraints(_cases.make_law(kind), cons)
    _close_to_continuous(game, law, np.zeros(4), 2.0, graph)


@pytest.mark.slow
def test_the_cluster_law_runs_in_sampled_data_as_in_continuous_time():
    game = ns.games.cournot_firms()
    law = ns.distributed_cluster_filter_based(k1=4, k2=40, k3=200, k4=50)
    _close_to_continuous(game, law, np.zeros(game.n), 1.0, ns.Graph.complete(game.n_players))


@pytest.mark.slow
def test_extremum_seeking_runs_in_sampled_data_with_its_dither_moving():
    game = ns.games.random_quadratic_game([1, 1], seed=1)
    _close_to_continuous(game, ns.extremum_seeking(), np.zeros(2), 5.0)


@pytest.mark.slow
def test_max_sample_period_of_a_constrained_law_separates_convergence_from_divergence():
    game, cons = ns.games.cournot_capacity()
    # (dual_gain as docs/constraints.md gives it: its bound is 0.156 s)
    law = ns.with_constraints(_cases.make_law("observer"), cons, dual_gain=1.0)
    bound = ns.analysis.max_sample_period(game, law)
    assert bound.exact and 0.05 < bound.period < 1.0
    gne = ns.generalized_nash_equilibrium(game, cons).x
    errors = {}
    for factor in (0.9, 1.1):
        run = ns.simulate(
            game, law, np.zeros(4), 40.0, n_points=5, sample_period=factor * bound.period
        )
        errors[factor] = np.max(np.abs(run.x - gne), axis=1)
    assert errors[0.9][-1] < 1e-2 * errors[0.9][1]  # shrinks just below the bound
    assert errors[1.1][-1] > 10 * errors[1.1][1]  # grows just above it


def test_a_batch_of_sampled_members_without_exact_steps_equals_simulate():
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(_cases.make_law("observer"), cons)
    x0s = np.array([np.zeros(4), np.full(4, 0.5)])
    batch = ns.simulate_batch(game, law, x0s, 2.0, sample_period=0.01, n_points=5)
    for i, x0 in enumerate(x0s):
        one = ns.simulate(game, law, x0, 2.0, sample_period=0.01, n_points=5)
        np.testing.assert_allclose(batch.x[i], one.x, rtol=0, atol=1e-10)


def test_the_default_step_traces_under_jit_and_vmap_over_periods():
    law = ns.SeekingLaw(4.0, _Saturated(3.0), Observer(10.0, 20.0))
    loop = ns.closed_loop(PAPER, law, RING)
    s0 = loop.initial_state(_cases.x0("paper"))
    step = jax.jit(jax.vmap(lambda dt: loop.sampled_step(0.0, s0, dt).x))
    out = step(jnp.asarray([0.0, 1e-3, 0.02]))
    np.testing.assert_allclose(out[0], s0.x, rtol=0, atol=0)
    assert np.all(np.isfinite(out))


@pytest.mark.slow
def test_a_constrained_law_with_a_trigger_alone_runs_at_the_default_check_period():
    # (this combination raised NotImplementedError before the default sampled form)
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(_cases.make_law("distributed_filter"), cons)
    graph = ns.Graph.ring(4)
    run = ns.simulate(game, law, np.zeros(4), 1.0, graph=graph, trigger=ns.EventTrigger())
    bound = ns.analysis.max_sample_period(game, law, graph).period
    assert run.stats["sample_period"] == pytest.approx(bound / 2, rel=2e-3)  # (its rtol)
    assert 0 < int(np.sum(run.stats["broadcasts"])) and np.all(np.isfinite(run.x))
