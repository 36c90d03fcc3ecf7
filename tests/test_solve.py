"""The pure core ``ns.solve``: batching, no retracing, fidelity and the seams."""

from __future__ import annotations

import functools

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import _cases
import _reference as ref
import nashseek as ns
from nashseek.experiments.reference import ReferenceLaw


def stack(trees):
    """Stack pytrees of the same structure along a new leading axis."""
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *trees)


GAME3 = ns.games.random_quadratic_game([1, 2, 1], seed=7)
PATH3 = ns.Graph.path(3)
TS = np.linspace(0.0, 2.0, 21)


def simulate3(law, x0, game=GAME3, graph=PATH3):
    return ns.simulate(game, law, x0, 2.0, ts=TS, graph=graph if law.requires_graph else None)


# ---------------------------------------------------------------------------
# vmap over gains, initial conditions and games matches a loop of ns.simulate
# ---------------------------------------------------------------------------
#: The observer law of the three observer vmap tests below. Each vmaps ns.solve over a
#: stack of N_BATCH whole closed loops and N_BATCH initial states (in_axes 0, 0, None), so
#: the three (gains, initial conditions, games) run one compiled batched program, and
#: their looped references (simulate3 with this law) share one more.
OBSERVER = ns.observer_based(k1=2.0, k2=5.0, k3=6.0)
N_BATCH = 16
_solve_stacked = eqx.filter_jit(jax.vmap(ns.solve, in_axes=(0, 0, None)))


def _vmapped(loops, x0s):
    """ns.solve vmapped over the members ``(loops[b], x0s[b])``."""
    assert len(loops) == len(x0s) == N_BATCH
    s0s = [lp.initial_state(x0) for lp, x0 in zip(loops, x0s, strict=True)]
    return _solve_stacked(stack(loops), stack(s0s), TS)


def _gain_batch(law, loop, x0, **ranges):
    rng = np.random.default_rng(0)
    draws = {k: rng.uniform(lo, hi, 16) for k, (lo, hi) in ranges.items()}
    laws = [law.with_gains(**{k: v[b] for k, v in draws.items()}) for b in range(16)]
    s0 = loop.initial_state(x0)

    def run(one_law):
        return ns.solve(eqx.tree_at(lambda lp: lp.law, loop, one_law), s0, TS)

    return laws, jax.vmap(run)(stack(laws))


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_vmap_over_16_gain_sets_matches_simulate_loop():
    x0 = np.linspace(-1.0, 1.0, GAME3.n)
    rng = np.random.default_rng(0)
    draws = {k: rng.uniform(lo, hi, N_BATCH) for k, (lo, hi) in
             {"k1": (0.5, 2.0), "k2": (2.0, 8.0), "k3": (3.0, 9.0)}.items()}  # fmt: skip
    laws = [OBSERVER.with_gains(**{k: v[b] for k, v in draws.items()}) for b in range(N_BATCH)]
    sols = _vmapped([ns.closed_loop(GAME3, one) for one in laws], [x0] * N_BATCH)
    assert sols.x.shape == (16, TS.size, GAME3.n)
    assert np.all(np.asarray(sols.result) == ns.Outcome.SUCCESS)
    for b, one in enumerate(laws):
        res = simulate3(one, x0)
        assert int(sols.num_steps[b]) == res.stats["num_steps"]
        np.testing.assert_allclose(sols.x[b], res.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sols.estimates["xbar"][b], res.xbar, rtol=0, atol=1e-12)


@pytest.mark.slow  # (the fast tier vmaps gains of the observer law, and a distributed law's
# graph weights, below)
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_vmap_over_gains_of_a_distributed_law():
    """Batched and looped runs are two compiled programs whose last bits differ;
    the adaptive step controller amplifies that. Measured on this problem: a
    2e-16 relative change of x0 alone moves x by up to 5e-11 and the step count
    by one, so the two agree to the integration's own sensitivity, not to 1e-12
    (the observer-law test above, whose step sequence is stable, does)."""
    law = ns.distributed_filter_based(k1=1.0, k2=5.0, k3=20.0)
    x0 = np.linspace(-1.0, 1.0, GAME3.n)
    laws, sols = _gain_batch(law, ns.closed_loop(GAME3, law, PATH3), x0, k1=(0.5, 2.0),
                             k3=(10.0, 40.0))  # fmt: skip
    for b, one in enumerate(laws):
        res = simulate3(one, x0)
        assert abs(int(sols.num_steps[b]) - res.stats["num_steps"]) <= 3
        np.testing.assert_allclose(sols.x[b], res.x, rtol=0, atol=1e-9)
        # z moves fast: different step sequences interpolate it differently, to
        # the integration's own accuracy
        np.testing.assert_allclose(sols.estimates["z"][b], res.z, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_vmap_over_16_initial_conditions_matches_simulate_loop():
    law = OBSERVER
    loop = ns.closed_loop(GAME3, law)
    x0s = np.random.default_rng(1).uniform(-2.0, 2.0, (16, GAME3.n))
    # (the initial states built in a vmap too, as a batch over x0 would build them)
    s0s = jax.vmap(loop.initial_state)(jnp.asarray(x0s))
    for b in range(16):
        s0 = loop.initial_state(x0s[b])
        for got, want in zip(jax.tree_util.tree_leaves(s0s), jax.tree_util.tree_leaves(s0),
                             strict=True):  # fmt: skip
            np.testing.assert_array_equal(got[b], want)
    sols = _vmapped([loop] * N_BATCH, list(x0s))
    for b in range(16):
        res = simulate3(law, x0s[b])
        np.testing.assert_allclose(sols.x[b], res.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sols.v[b], res.v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sols.estimates["vbar"][b], res.vbar, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_vmap_over_16_quadratic_games_matches_simulate_loop():
    games = [ns.games.random_quadratic_game([1, 2, 1], seed=s) for s in range(N_BATCH)]
    law = OBSERVER
    x0 = np.array([0.5, -0.5, 1.0, -1.0])
    sols = _vmapped([ns.closed_loop(g, law) for g in games], [x0] * N_BATCH)
    for b, g in enumerate(games):
        res = simulate3(law, x0, game=g)
        np.testing.assert_allclose(sols.x[b], res.x, rtol=0, atol=1e-12, err_msg=f"game {b}")
        np.testing.assert_allclose(sols.estimates["xbar"][b], res.xbar, rtol=0, atol=1e-11)
        np.testing.assert_allclose(sols.estimates["vbar"][b], res.vbar, rtol=0, atol=1e-11)


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_vmap_over_graph_weights_on_a_fixed_edge_set():
    law = ns.distributed_observer_based(k1=1.0, k2=4.0, k3=4.0, k4=30.0)
    x0 = np.array([1.0, -1.0, 0.5, 0.0])
    graphs = [
        ns.Graph.from_adjacency(np.array([[0, w, 0], [w, 0, 2 - w], [0, 2 - w, 0]]))
        for w in (0.5, 1.0, 1.5)
    ]
    loops = [ns.closed_loop(GAME3, law, g) for g in graphs]
    loop = loops[0]
    s0 = loop.initial_state(x0)

    def run(weights):
        graph = eqx.tree_at(lambda gr: gr.weights, loop.graph, weights)
        return ns.solve(eqx.tree_at(lambda lp: lp.graph, loop, graph), s0, TS)

    sols = jax.vmap(run)(stack([lp.graph.weights for lp in loops]))
    for b, g in enumerate(graphs):
        np.testing.assert_allclose(sols.x[b], simulate3(law, x0, graph=g).x, atol=1e-12)


def test_solve_is_jittable_with_t1_as_an_argument():
    law = OBSERVER
    loop = ns.closed_loop(GAME3, law)
    s0 = loop.initial_state(np.ones(GAME3.n))

    @jax.jit
    def path_x(t1):
        ts = jnp.linspace(0.0, t1, TS.size)
        return ns.solve(loop, s0, ts, t1=t1).x

    for t1 in (1.0, 2.0):
        # TS.size saved times: the references run simulate3's program
        res = ns.simulate(GAME3, law, np.ones(GAME3.n), t1, ts=np.linspace(0.0, t1, TS.size))
        np.testing.assert_allclose(path_x(t1), res.x, atol=1e-12, err_msg=f"t1={t1}")


# ---------------------------------------------------------------------------
# no retrace when t1, x0, gains or the game's parameters change
# ---------------------------------------------------------------------------
def test_no_retrace_when_numbers_change():
    traces = {"n": 0}

    def f0(x, p):
        traces["n"] += 1  # a Python side effect: runs once per trace only
        return p["a"][0] * (x[0] - p["b"][0]) ** 2 + p["c"] * x[0] * x[1]

    def f1(x, p):
        return p["a"][1] * (x[1] - p["b"][1]) ** 2 - p["c"] * x[0] * x[1]

    def game(a, b, c):
        params = {"a": np.array(a), "b": np.array(b), "c": np.array(c)}
        return ns.Game([f0, f1], dims=[1, 1], params=params)

    law = ns.filter_based(k1=2.0, k2=10.0)
    g_a = game([1.0, 2.0], [0.5, -0.5], 0.3)
    g_b = game([1.5, 0.7], [0.1, 0.2], -0.2)  # built (and shape-checked) before counting
    first = ns.simulate(g_a, law, [1.0, -1.0], 3.0, n_points=7)
    after_first = traces["n"]
    assert after_first > 0
    runs = [
        ns.simulate(g_a, law, [1.0, -1.0], 5.0, n_points=7),  # new t1
        ns.simulate(g_a, law, [0.2, 0.7], 3.0, n_points=7),  # new x0
        ns.simulate(g_a, law.with_gains(k1=3.0, k2=8.0), [1.0, -1.0], 3.0, n_points=7),
        ns.simulate(g_b, law, [1.0, -1.0], 3.0, n_points=7),  # new game parameters
    ]
    assert traces["n"] == after_first, "a change of number retraced the simulation"
    for res in runs:  # the runs really used the new numbers
        assert not np.allclose(res.x, first.x)
    # the new parameters were used: the last game's equilibrium is where it ends
    x_star = np.linalg.solve([[3.0, -0.2], [0.2, 1.4]], [3.0 * 0.1, 1.4 * 0.2])
    long = ns.simulate(g_b, law, [1.0, -1.0], 30.0, n_points=7)
    np.testing.assert_allclose(long.x[-1], x_star, atol=1e-6)


def test_quadratic_games_of_one_shape_share_a_program():
    law = ns.observer_based(k1=2.0, k2=5.0, k3=6.0)
    loop_a = ns.closed_loop(ns.games.random_quadratic_game([1, 1], seed=0), law)
    loop_b = ns.closed_loop(ns.games.random_quadratic_game([1, 1], seed=1), law)
    # same structure: the static parts (and so the compiled program) are equal
    assert jax.tree_util.tree_structure(loop_a) == jax.tree_util.tree_structure(loop_b)


# ---------------------------------------------------------------------------
# fidelity: ns.simulate equals a plain diffrax integration of the equations
# ---------------------------------------------------------------------------
def plain_reference(kind):
    """The paper's laws on its example, typed out (the package's NumPy reference, with
    the hand-written gradients of tests/_reference.py) in jax.numpy."""
    adjacency = _cases.graph("ring", 5).adjacency
    return ReferenceLaw(
        _cases.make_law(kind), ref.paper_player_gradients_jax, ref.PAPER_OWNER, adjacency,
        xp=jnp,
    )  # fmt: skip


@functools.cache
def _plain_problem(kind):
    """The typed-out equations of ``kind`` as one diffrax term and its initial state, built
    once per law: the step-for-step and the adaptive reference share one compiled program."""
    hand = plain_reference(kind)
    y0 = {name: jnp.zeros(hand.shape(name)) for name in hand.names}
    y0["x"] = jnp.asarray(ref.PAPER_X0)
    return diffrax.ODETerm(lambda t, y, args: hand.rhs_dict(y)), y0


def _controller(dt=None):
    """simulate's default step control (PID, rtol 1e-8, atol 1e-10), or with ``dt`` the same
    controller pinned to that step (dtmin = dtmax = dt: every step, the first included, is
    dt). The bounds are arrays, so the two are one compiled program (0 and inf bound nothing)."""
    lo, hi = (0.0, np.inf) if dt is None else (dt, dt)
    return diffrax.PIDController(
        rtol=1e-8, atol=1e-10, dtmin=jnp.asarray(lo), dtmax=jnp.asarray(hi)
    )


def _plain_solve(kind, ts, controller):
    term, y0 = _plain_problem(kind)
    return diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        jnp.asarray(0.0),
        jnp.asarray(ts[-1]),
        None,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=200_000,
    ).ys


#: The laws whose comparisons with the plain equations run in the fast tier; the other
#: three run in the full suite (in the fast tier test_convergence checks their runs on
#: the paper's example against the exact matrix-exponential solution, to 1e-6)
FAST_LAWS = ("observer", "distributed_filter")
LAW_PARAMS = [
    k if k in FAST_LAWS else pytest.param(k, marks=pytest.mark.slow) for k in _cases.ALL_LAWS
]


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", LAW_PARAMS)
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_every_law_reproduces_the_plain_equations_step_for_step(kind):
    """On the same fixed steps, ns.solve equals a plain diffrax run of the typed-out
    equations to rounding: the parts, seams and state layout add nothing."""
    graph = _cases.graph("ring", 5) if kind in _cases.DISTRIBUTED else None
    loop = ns.closed_loop(_cases.game("paper"), _cases.make_law(kind), graph)
    ts = jnp.linspace(0.0, 2.0, _cases.N_POINTS)
    pinned = _controller(dt=1e-3)
    sol = ns.solve(loop, loop.initial_state(ref.PAPER_X0), ts, controller=pinned)
    # fixed steps: 2000 of dt (and a last one of rounding size); a step the error control
    # rejects is retried at the same dt (dtmin), identically in the plain run
    assert int(sol.num_accepted_steps) in (2000, 2001)
    want = _plain_solve(kind, ts, pinned)
    np.testing.assert_allclose(sol.x, want["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.v, want["v"], rtol=0, atol=1e-12)
    for name in plain_reference(kind).states:
        np.testing.assert_allclose(sol.estimates[name], want[name], rtol=0, atol=1e-12)
    # the default models are exact: applied input = commanded input
    _cases.assert_equal_to_rounding(sol.u_applied, sol.u)


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", LAW_PARAMS)
def test_every_law_reproduces_the_plain_equations_adaptively(kind):
    """With adaptive steps the two programs' last-bit differences move the step
    sequence (measured: a 2e-16 change of x0 moves x by up to 2e-11 on this
    example), so the adaptive runs agree to 1e-10, far inside rtol = 1e-8."""
    res = _cases.run("paper", kind, _cases.default_graph(kind))
    ts = jnp.linspace(0.0, _cases.T1, _cases.N_POINTS)
    want = _plain_solve(kind, ts, _controller())
    np.testing.assert_allclose(res.x, want["x"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.v, want["v"], rtol=0, atol=1e-8)  # |v| reaches 5


# ---------------------------------------------------------------------------
# seams: an actuator and a measurement model written here plug in unchanged
# ---------------------------------------------------------------------------
class Clip(ns.AbstractActuator):
    """A test-file actuator: clip every entry to [-bound, bound]."""

    bound: float = 0.5

    def __call__(self, t, u):
        return jnp.clip(u, -self.bound, self.bound)


@pytest.fixture(scope="module")
def clipped():
    game = _cases.game("paper")
    law = _cases.make_law("observer")
    return ns.simulate(game, law, ref.PAPER_X0, 4.0, n_points=4001, actuator=Clip())


def test_clip_actuator_plugs_in_and_bounds_the_applied_input(clipped):
    assert np.max(np.abs(clipped.u_applied)) <= 0.5
    assert np.max(np.abs(clipped.u)) > 2.0  # the command itself saturates
    np.testing.assert_allclose(clipped.u_applied, np.clip(clipped.u, -0.5, 0.5), atol=1e-12)
    # the plant receives the applied input: v(t) is its integral
    dv = scipy.integrate.cumulative_trapezoid(clipped.u_applied, clipped.t, axis=0, initial=0)
    np.testing.assert_allclose(clipped.v, dv, atol=2e-5)


def test_observer_integrates_the_applied_input(clipped):
    # with v̄' = -k3 x̃ + u_applied, the error (x̃, ṽ) obeys the input-free linear
    # system [[-k2, 1], [-k3, 0]] whatever the plant receives (proof of Theorem 1)
    k2, k3 = _cases.GAINS["observer"]["k2"], _cases.GAINS["observer"]["k3"]
    M = np.array([[-k2, 1.0], [-k3, 0.0]])
    e0 = np.stack([-ref.PAPER_X0, np.zeros(10)])  # x̄(0) = v̄(0) = 0, v(0) = 0
    for k in (500, 2000, 4000):
        want = scipy.linalg.expm(M * clipped.t[k]) @ e0
        got = np.stack([clipped.xbar[k] - clipped.x[k], clipped.vbar[k] - clipped.v[k]])
        np.testing.assert_allclose(got, want, atol=1e-8)


class Offset(ns.AbstractMeasurement):
    """A test-file measurement model: a constant bias on the measured position."""

    bias: jax.Array

    def __call__(self, t, state, x, v):
        return x + self.bias, v


def test_measurement_model_is_what_the_law_sees():
    # a bias b on the measured x moves the rest point of u = -k1 (P(x + b) + ŵ)
    # to x + b = x*, i.e. x -> x* - b
    game = _cases.game("quad4")
    bias = np.array([0.1, -0.2, 0.3, 0.05])
    res = ns.simulate(
        game, _cases.make_law("filter"), _cases.x0("quad4"), 20.0, n_points=5,
        measurement=Offset(jnp.asarray(bias)),
    )  # fmt: skip
    np.testing.assert_allclose(res.x[-1], _cases.x_star("quad4") - bias, atol=1e-7)


def test_bad_models_are_rejected_by_name():
    game, law = _cases.game("quad4"), _cases.make_law("observer")
    with pytest.raises(ns.errors.InputError, match="actuator"):
        ns.simulate(game, law, np.zeros(4), 1.0, actuator=lambda t, u: u)
    with pytest.raises(ns.errors.InputError, match="measurement"):
        ns.simulate(game, law, np.zeros(4), 1.0, measurement="noisy")
    with pytest.raises(TypeError, match="abstract"):
        ns.AbstractActuator()


# ---------------------------------------------------------------------------
# the Solution pytree
# ---------------------------------------------------------------------------
def test_solution_reports_divergence_without_raising():
    # on the ring the linearisation is unstable for k4 = 5 (Re λ ≈ +0.8)
    law = _cases.make_law("distributed_observer", k4=5.0)
    loop = ns.closed_loop(_cases.game("paper"), law, _cases.graph("ring", 5))
    # N_POINTS saved times: the program of _cases.run("paper", "distributed_observer", "ring")
    ts = jnp.linspace(0, 50.0, _cases.N_POINTS)
    sol = ns.solve(loop, loop.initial_state(ref.PAPER_X0), ts, divergence_bound=1e3)
    assert int(sol.result) == ns.Outcome.DIVERGED
    assert 0 < float(sol.t_final) < 50.0
    # the state it stopped at is the one that left the bound
    leaves = jax.tree_util.tree_leaves(sol.final_state)
    assert max(float(np.max(np.abs(leaf))) for leaf in leaves) > 1e3


def test_solution_final_state_and_steps():
    law = _cases.make_law("observer")
    loop = ns.closed_loop(_cases.game("paper"), law)
    # N_POINTS saved times: the program of _cases.run("paper", "observer")
    ts = jnp.linspace(0.0, 3.0, _cases.N_POINTS)
    sol = ns.solve(loop, loop.initial_state(ref.PAPER_X0), ts)
    assert int(sol.result) == ns.Outcome.SUCCESS
    assert float(sol.t_final) == 3.0
    np.testing.assert_allclose(sol.final_state.x, sol.x[-1], atol=1e-14)
    assert int(sol.num_steps) == int(sol.num_accepted_steps) + int(sol.num_rejected_steps)
