"""Measurement noise: white (an SDE with additive noise) and coloured (an OU state).

The statistics are checked against the stationary covariance of the linear
closed loop, written out by hand and solved as a Lyapunov equation
``A P + P Aᵀ + G Gᵀ = 0`` (an independent truth); the path properties
(zero noise, keys, which signals reach which law) exactly.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import _cases
import _reference as ref
import nashseek as ns
from nashseek.errors import InputError

PAPER = _cases.game("paper")
LAWS = ["velocity_feedback", "observer", "filter", "distributed_observer", "distributed_filter"]

# one player, f(x) = a x²/2 + c x: x* = -c/a
A_COST, C_COST = 1.5, 0.6
SCALAR = ns.QuadraticGame([[A_COST]], [C_COST])
X_STAR = -C_COST / A_COST

#: A nonlinear one-player game, built once so that the tests running it share programs
QUARTIC = ns.Game([lambda x: x[0] ** 4 / 4 + x[0] ** 2 / 2], dims=[1])

#: The saved times of the single SDE runs of the velocity feedback on SCALAR: three in every
#: test that runs one, so that they reuse one compiled program (which depends on the number
#: of saved times, not on t1, dt or the noise intensities)
SHORT_TS = [0.0, 1.0, 2.0]


def _run(law, **kw):
    """A noisy run of the paper's example (t1 = 4, 41 saved times): one SDE program per law,
    shared by every test that runs that law."""
    graph = _cases.graph("ring", 5) if "distributed" in law else None
    return ns.simulate(
        PAPER, _cases.make_law(law), ref.PAPER_X0, 4.0, graph=graph, n_points=41, **kw
    )


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("law", LAWS)
def test_zero_noise_is_the_noiseless_simulation_exactly(law):
    # the noiseless run is the suite's cached one (_cases.run: t1 = T1, N_POINTS saved
    # times), and the zero-noise run has its shapes, so both run the program it compiled
    quiet = _cases.run("paper", law, _cases.default_graph(law))
    graph = _cases.graph("ring", 5) if "distributed" in law else None
    kw = dict(graph=graph, n_points=_cases.N_POINTS, noise=ns.MeasurementNoise(0.0, 0.0), key=7)
    zero = ns.simulate(PAPER, _cases.make_law(law), _cases.x0("paper"), _cases.T1, **kw)
    np.testing.assert_array_equal(zero.x, quiet.x)
    assert zero.stats["noise"] == "none"


def _scalar_run(noise, key):
    """A noisy run of the velocity feedback on SCALAR with SHORT_TS: the single SDE program
    that the baseline, batch-member and strong-order tests run too."""
    law = ns.velocity_feedback(k1=3.0)
    return ns.simulate(SCALAR, law, [0.3], 2.0, noise=noise, key=key, ts=SHORT_TS)


@pytest.mark.slow
def test_same_key_same_path_and_different_keys_differ():
    noise = ns.MeasurementNoise(sigma_x=0.01)
    a, b = _scalar_run(noise, key=3), _scalar_run(noise, key=3)
    c = _scalar_run(noise, key=4)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.max(np.abs(a.x - c.x)) > 1e-4
    key = _scalar_run(noise, key=jax.random.key(3))
    np.testing.assert_array_equal(key.x, a.x)


def test_a_seed_a_typed_key_and_a_legacy_key_give_the_same_path():
    noise = ns.MeasurementNoise(sigma_x=0.01)
    runs = [_scalar_run(noise, key=k) for k in (7, jax.random.key(7), jax.random.PRNGKey(7))]
    for other in runs[1:]:
        np.testing.assert_array_equal(other.x, runs[0].x)
    with pytest.raises(InputError, match="key must be an integer seed >= 0 or a jax.random key"):
        _scalar_run(noise, key=1.5)


#: ``G(t, s) dW`` of a loop, compiled once per loop structure
_diffusion = eqx.filter_jit(lambda loop, s, dw: loop.diffusion(0.0, s, dw))


def _kick(law, noise, game=PAPER):
    """The largest entry of ``G dW`` (every state) for a random ``dW`` (by default on the
    paper's game, ``law`` one of LAWS; or a law object on ``game``)."""
    if isinstance(law, str):
        graph = _cases.graph("ring", 5) if "distributed" in law else None
        law = _cases.make_law(law)
    else:
        graph = None
    loop = ns.closed_loop(game, law, graph, measurement=noise)
    rng = np.random.default_rng(0)
    s = loop.initial_state(rng.normal(size=game.n), rng.normal(size=game.n))
    dw = jnp.asarray(rng.normal(size=loop.brownian_dim()))
    leaves = jax.tree_util.tree_leaves(_diffusion(loop, s, dw))
    return loop, max(float(np.max(np.abs(leaf))) for leaf in leaves if np.size(leaf))


#: the law whose velocity-noise test also runs the SDE end to end: its program is shared
#: with test_a_noisy_run_that_diverges_says_the_step_may_be_too_long
END_TO_END = ("distributed_filter",)


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("law", LAWS[1:])
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_velocity_noise_never_reaches_a_velocity_free_law(law):
    # white noise moves the state only through G dW (the drift is the noiseless field): a
    # velocity-free law's G has no velocity column, while position noise does reach it
    loop, kick = _kick(law, ns.MeasurementNoise(sigma_v=1.0))
    assert loop.noise_kind == "white"
    assert kick == 0.0, law
    assert _kick(law, ns.MeasurementNoise(sigma_x=1.0))[1] > 1e-3, law
    if law in END_TO_END:  # and the paths themselves, through the SDE solver
        small = _run(law, noise=ns.MeasurementNoise(sigma_v=1e-3), key=1)
        large = _run(law, noise=ns.MeasurementNoise(sigma_v=1.0), key=1)
        np.testing.assert_array_equal(small.x, large.x)
        assert small.stats["noise"] == "white"


def test_velocity_noise_reaches_the_baseline():
    assert _kick("velocity_feedback", ns.MeasurementNoise(sigma_v=1.0))[1] > 1e-3
    small, large = (_scalar_run(ns.MeasurementNoise(sigma_v=s), key=1) for s in (1e-3, 1.0))
    assert np.max(np.abs(small.x - large.x)) > 1e-2


def _stationary(A, G):
    return scipy.linalg.solve_continuous_lyapunov(np.asarray(A), -np.outer(G, G))


#: The horizon of the covariance tests. np.cov removes the sample mean, so the deterministic
#: transient from x0 does not bias it; what remains is the covariance's own transient
#: P(t) - P = -e^{At} P e^{Aᵀt}, which decays as exp(-2 r t) with r the slowest rate of the
#: loop (1.5, 1.0 and 1.5 in the three tests below). Computed from A: at t = 4 it is at most
#: 0.21% of the variances (the observer loop; 0.001% and 0.007% for the other two) and 0.003%
#: for the correlation, against a tolerance of 35% (the sampling spread is 9%). The mean
#: check of the first test sees the deterministic transient e^{At}(x0 - x*): 0.16 of its
#: standard error at t = 4, against a bound of 4. (It was 10, then 6.)
LATE_T1 = 4.0
#: The step of the covariance runs. The Brownian paths are the same whatever the step (a
#: VirtualBrownianTree per seed), so the step's own effect shows directly: on these 256
#: paths the sample variances and correlations at dt = 0.02 equal those at the default
#: dt = 0.005 to 0.1% (measured), against the 35% tolerance; a quarter of the steps.
LATE_DT = 0.02
#: The covariance batches run in chunks of this many members; the batch-member test runs
#: one chunk of the same size, so it shares the velocity-feedback batch program.
CHUNK = 64


def _late_samples(law, noise, t1=LATE_T1, seeds=256):
    batch = ns.simulate_batch(SCALAR, law, [0.3], t1, noise=noise, seeds=np.arange(seeds),
                              ts=[0.0, t1 - 2.0, t1], chunk_size=CHUNK, dt=LATE_DT)  # fmt: skip
    assert batch.ok.all()
    return batch


def _check_covariance(samples, P, *, rtol=0.35):
    """Sample covariance of (x, v) at late times against P (256 samples: the
    variance estimate has a relative spread of about sqrt(2/256) = 9%)."""
    emp = np.cov(samples.T)
    np.testing.assert_allclose(np.diag(emp), np.diag(P), rtol=rtol)
    assert abs(emp[0, 1] - P[0, 1]) < rtol * np.sqrt(P[0, 0] * P[1, 1]) + 1e-12


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_white_velocity_noise_matches_the_lyapunov_covariance():
    # u = -k1 (a x + c + v + σ ξ): states (x, v), G = (0, -k1 σ)
    k1, sigma = 3.0, 0.2
    batch = _late_samples(ns.velocity_feedback(k1=k1), ns.MeasurementNoise(sigma_v=sigma))
    assert batch.stats["noise"] == "white"
    A = [[0.0, 1.0], [-k1 * A_COST, -k1]]
    P = _stationary(A, [0.0, -k1 * sigma])
    samples = np.stack([batch.x[:, -1, 0] - X_STAR, batch.v[:, -1, 0]], axis=1)
    assert abs(samples[:, 0].mean()) < 4 * np.sqrt(P[0, 0] / len(samples))
    _check_covariance(samples, P)


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_white_position_noise_through_the_observer_matches_the_lyapunov_covariance():
    # the gradient and the observer both read x + σ ξ (eqs. d2, d3):
    # u = -k1 a (x + n) - k1 c - k1 v̄, x̄' = -k2 (x̄ - x - n) + v̄, v̄' = -k3 (x̄ - x - n) + u
    k1, k2, k3, sigma = 2.0, 3.0, 4.0, 0.05
    law = ns.observer_based(k1=k1, k2=k2, k3=k3)
    batch = _late_samples(law, ns.MeasurementNoise(sigma_x=sigma))
    assert batch.stats["noise"] == "white"
    a = A_COST
    A = [
        [0.0, 1.0, 0.0, 0.0],
        [-k1 * a, 0.0, 0.0, -k1],
        [k2, 0.0, -k2, 1.0],
        [k3 - k1 * a, 0.0, -k3, -k1],
    ]
    P = _stationary(A, sigma * np.array([0.0, -k1 * a, k2, k3 - k1 * a]))
    samples = np.stack([batch.x[:, -1, 0] - X_STAR, batch.v[:, -1, 0]], axis=1)
    _check_covariance(samples, P[:2, :2])


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_coloured_velocity_noise_matches_the_lyapunov_covariance_of_the_augmented_loop():
    # an Ornstein-Uhlenbeck state η: η' = -η/τ + (σ/τ) ξ, u = -k1 (a x + c + v + η)
    k1, sigma, tau = 3.0, 0.2, 0.25
    noise = ns.MeasurementNoise(sigma_v=sigma, tau=tau, kind="coloured")
    batch = _late_samples(ns.velocity_feedback(k1=k1), noise)
    assert batch.stats["noise"] == "coloured" and batch.stats["tau"] == tau
    A = [[0.0, 1.0, 0.0], [-k1 * A_COST, -k1, -k1], [0.0, 0.0, -1.0 / tau]]
    P = _stationary(A, [0.0, 0.0, sigma / tau])
    samples = np.stack([batch.x[:, -1, 0] - X_STAR, batch.v[:, -1, 0]], axis=1)
    _check_covariance(samples, P[:2, :2])


def test_kind_is_white_where_the_loop_reads_the_measurement_affinely():
    quartic = ns.Game([lambda x: x[0] ** 4 / 4 + x[0] * x[1], lambda x: (x[1] - 1.0) ** 2],
                      dims=[1, 1])  # fmt: skip
    noise = ns.MeasurementNoise(sigma_x=0.1)

    def kind(game, law, graph=None, actuator=None):
        return ns.closed_loop(game, law, graph, measurement=noise, actuator=actuator).noise_kind

    assert kind(PAPER, _cases.make_law("observer")) == "white"
    assert kind(quartic, ns.observer_based(k1=1, k2=2, k3=3)) == "coloured"
    path = ns.Graph.from_edges(2, [(0, 1)])
    # at their estimates z the players' gradients never read the measurement
    assert kind(quartic, ns.distributed_observer_based(k1=1, k2=2, k3=3, k4=50), path) == "white"
    assert (
        kind(
            quartic,
            ns.distributed_observer_based(k1=1, k2=2, k3=3, k4=50, self_estimate="measured"),
            path,
        )  # fmt: skip
        == "coloured"
    )
    assert kind(PAPER, _cases.make_law("observer"), actuator=ns.saturation(1.0)) == "coloured"


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_velocity_noise_alone_is_white_on_any_game():
    # the velocity is only read affinely (by the baseline), so its noise is white even
    # where the game's gradient is not affine; position noise there is coloured
    quartic = QUARTIC
    baseline = ns.velocity_feedback(k1=2.0)
    velocity_only = ns.MeasurementNoise(sigma_v=0.05)
    loop = ns.closed_loop(quartic, baseline, None, measurement=velocity_only)
    assert loop.noise_kind == "white"
    both = ns.MeasurementNoise(sigma_x=0.01, sigma_v=0.05)
    assert ns.closed_loop(quartic, baseline, None, measurement=both).noise_kind == "coloured"
    res = ns.simulate(quartic, baseline, [1.0], 20.0, noise=velocity_only, key=3)
    assert res.stats["noise"] == "white"
    late = res.x[res.t > 10.0, 0]
    assert 1e-4 < np.sqrt(np.mean(late**2)) < 0.5  # the noise moves it about x* = 0
    # the observer never reads the velocity: white, and G has no velocity column on the
    # nonlinear game either (its paths are then those of the noiseless drift, as
    # test_velocity_noise_never_reaches_a_velocity_free_law[distributed_filter] runs end to
    # end)
    observer = ns.observer_based(k1=2, k2=3, k3=4)
    loop, kick = _kick(observer, ns.MeasurementNoise(sigma_v=5.0), game=quartic)
    assert loop.noise_kind == "white"
    assert kick == 0.0


@pytest.mark.slow
def test_coloured_noise_runs_on_a_nonlinear_game_and_says_so():
    res = ns.simulate(QUARTIC, ns.observer_based(k1=2, k2=3, k3=4), [1.0], 6.0,
                      noise=ns.MeasurementNoise(sigma_x=0.01, tau=0.05), key=0)  # fmt: skip
    assert res.stats["noise"] == "coloured" and res.stats["tau"] == 0.05
    assert np.all(np.isfinite(res.x)) and abs(res.x[-1, 0]) < 0.1


def test_bad_noise_input_gets_a_clear_error():
    quartic = QUARTIC
    law = ns.observer_based(k1=2, k2=3, k3=4)
    with pytest.raises(InputError, match="kind='white' is not defined here"):
        ns.simulate(quartic, law, [1.0], 1.0, noise=ns.MeasurementNoise(0.1, kind="white"))
    with pytest.raises(InputError, match="sigma_x must be >= 0"):
        ns.MeasurementNoise(sigma_x=-1.0)
    with pytest.raises(InputError, match="sigma_v must be a finite"):
        ns.MeasurementNoise(sigma_v="a")
    with pytest.raises(InputError, match="tau must be a positive"):
        ns.MeasurementNoise(0.1, tau=0.0)
    with pytest.raises(InputError, match="kind must be one of"):
        ns.MeasurementNoise(0.1, kind="pink")
    with pytest.raises(InputError, match="noise must be an ns.MeasurementNoise"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=0.1)
    with pytest.raises(InputError, match="not both"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=ns.MeasurementNoise(0.1),
                    measurement=ns.ExactMeasurement())  # fmt: skip
    with pytest.raises(InputError, match="cannot be combined with sample_period"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=ns.MeasurementNoise(0.1), sample_period=0.01)
    with pytest.raises(InputError, match="key must be an integer >= 0"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=ns.MeasurementNoise(0.1), key=-1)
    with pytest.raises(InputError, match="max_steps"):
        ns.simulate(SCALAR, law, [1.0], 10.0, noise=ns.MeasurementNoise(0.1), dt=1e-3,
                    max_steps=100)  # fmt: skip
    with pytest.raises(InputError, match="seeds"):
        ns.simulate_batch(SCALAR, law, [1.0], 1.0, noise=ns.MeasurementNoise(0.1),
                          seeds=[1.5, 2])  # fmt: skip


@pytest.mark.slow
def test_batch_member_equals_the_single_run_with_its_seed():
    # one chunk of CHUNK members with three saved times: the program of the white
    # velocity-noise covariance batch (the noise intensities are leaves); the single runs
    # share theirs with test_velocity_noise_reaches_the_baseline and the next test
    noise = ns.MeasurementNoise(sigma_x=0.02, sigma_v=0.05)
    law = ns.velocity_feedback(k1=3.0)
    ts = [0.0, 1.0, 3.0]
    seeds = np.arange(100, 100 + CHUNK)
    batch = ns.simulate_batch(SCALAR, law, [0.3], 3.0, noise=noise, seeds=seeds, ts=ts,
                              chunk_size=CHUNK)  # fmt: skip
    for b in (5, 9):
        one = ns.simulate(SCALAR, law, [0.3], 3.0, noise=noise, key=int(seeds[b]), ts=ts)
        np.testing.assert_allclose(batch.x[b], one.x, rtol=0, atol=1e-12, err_msg=f"member {b}")
    assert np.max(np.abs(batch.x[5] - batch.x[9])) > 1e-4  # the seeds give different paths


@pytest.mark.slow
def test_sde_step_converges_strongly_on_one_brownian_path():
    # the same Brownian motion at two steps: the error to a fine reference falls
    # by more than the step ratio (strong order ≥ 1 for additive noise)
    law = ns.velocity_feedback(k1=3.0)
    noise = ns.MeasurementNoise(sigma_v=0.3)
    run = lambda dt: ns.simulate(SCALAR, law, [0.3], 2.0, noise=noise, key=2, dt=dt, ts=SHORT_TS)  # noqa: E731
    # (a reference ten times finer than the finer step: its own error, 3e-8, is 0.6% of e2)
    fine = run(5e-4).x[-1, 0]
    e1, e2 = abs(run(0.02).x[-1, 0] - fine), abs(run(0.005).x[-1, 0] - fine)
    assert e2 < e1 / 4


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_noise_on_a_switching_schedule_steps_on_every_switch():
    # no graph of the schedule is connected; their union is. With a tiny noise the
    # run must follow the noiseless one, which needs every switch stepped on
    g1 = ns.Graph.from_edges(5, [(0, 1), (2, 3)])
    g2 = ns.Graph.from_edges(5, [(1, 2), (3, 4)])
    schedule = ns.GraphSchedule.periodic([g1, g2], 0.05)
    law = _cases.make_law("distributed_filter")
    kw = dict(graph=schedule, n_points=31)
    quiet = ns.simulate(PAPER, law, ref.PAPER_X0, 1.5, **kw)
    noisy = ns.simulate(PAPER, law, ref.PAPER_X0, 1.5, noise=ns.MeasurementNoise(1e-9),
                        key=0, **kw)  # fmt: skip
    steps = int(np.ceil(1.5 / noisy.stats["dt"]))
    assert noisy.stats["num_steps"] >= steps + 20  # every dt, plus extra steps at the switches
    np.testing.assert_allclose(noisy.x, quiet.x, atol=2e-3)


def test_more_bad_noise_options_get_clear_errors():
    law = ns.velocity_feedback(k1=3.0)
    noise = ns.MeasurementNoise(sigma_v=0.1)
    with pytest.raises(InputError, match="dt must be positive"):
        ns.simulate(SCALAR, law, [1.0], 1.0, dt=-1.0)  # checked even without noise
    with pytest.raises(InputError, match="must not exceed t1 - t0"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=noise, dt=2.0)
    with pytest.raises(InputError, match="single key"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=noise, key=jax.random.split(jax.random.key(0)))
    with pytest.raises(InputError, match="SDE solver instance"):
        ns.simulate(SCALAR, law, [1.0], 1.0, noise=noise, solver="tsit5")
    with pytest.raises(InputError, match="closed_loop resolves"):
        noise.noise_kind  # noqa: B018  (an unresolved 'auto' has no kind yet)
    with pytest.raises(InputError, match="x0s has 2 rows but seeds has 3"):
        ns.simulate_batch(SCALAR, law, [[1.0], [2.0]], 1.0, noise=noise, seeds=[0, 1, 2])


@pytest.mark.slow
def test_a_noisy_run_that_diverges_says_the_step_may_be_too_long():
    # through _run (t1 = 4, 41 saved times on the ring), so that it reuses the program
    # compiled for test_velocity_noise_never_reaches_a_velocity_free_law[distributed_filter]
    with pytest.raises(ns.errors.SimulationDivergedError, match="explicit SDE solver"):
        _run("distributed_filter", noise=ns.MeasurementNoise(1e-3), key=0, dt=0.01)


def test_the_base_measurement_model_is_deterministic():
    exact = ns.ExactMeasurement()
    assert exact.brownian_dim(3) == 0 and exact.offsets(jnp.ones(6)) is None
    assert exact.state_diffusion({"a": jnp.ones(2)}, jnp.ones(6))["a"].tolist() == [0.0, 0.0]
    assert exact.noise_kind == "none"


def test_measurement_noise_is_a_leaf_under_jit():
    # a traced intensity passes through (a batch over noise levels)
    made = jax.jit(lambda s: ns.MeasurementNoise(sigma_x=s).sigma_x * 2)(0.25)
    assert float(made) == 0.5
