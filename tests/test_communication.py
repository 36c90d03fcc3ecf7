"""Communication in sampled-data control: triggers, delays, losses and quantisation.

The reference below is written from the rule as documented (docs/communication.md), in
NumPy, for the distributed observer law (dd2)-(dd3) on scalar players: the observer
advances by the matrix exponential of its augmented system, the consensus entry by
entry, the plant exactly. Only the loss draws (the documented ``uniform(fold_in(key, k),
(E,))``) are taken from JAX, as data.

The runs compared with the reference are :data:`PERIODS` samples long (the number of
periods and of saved times are shapes of the compiled program: runs of one structure that
only differ in numbers share theirs), and so are the other runs of :func:`_simulate`.
"""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import nashseek as ns
from nashseek.analysis.delay import delayed_spectral_radius
from nashseek.errors import InputError

A = np.array([[2.0, 0.5, 0.0], [0.3, 2.0, 0.4], [0.0, 0.5, 2.0]])
C = np.array([1.0, -1.0, 0.5])
GAINS = {"k1": 1.0, "k2": 3.0, "k3": 2.0, "k4": 10.0}
X0 = np.array([1.0, -0.5, 0.8])
H = 0.01
EDGES = [(0, 1), (1, 2)]
PERIODS = 300


def _game():
    return ns.QuadraticGame(A, C)


def _graph():
    return ns.Graph.from_edges(3, EDGES)


def _law():
    return ns.distributed_observer_based(**GAINS)


class Reference:
    """The triggered, delayed, lossy, quantised sampled loop, written out in NumPy."""

    def __init__(self, c0=0.0, c1=0.0, rate=0.0, periodic=True, delay=0, loss=0.0,
                 quantum=None, key=0, graph_at=None):  # fmt: skip
        self.c0, self.c1, self.rate, self.periodic = c0, c1, rate, periodic
        self.delay, self.loss, self.quantum = delay, loss, quantum
        self.key = jax.random.key(key)
        adj = np.zeros((3, 3))
        for i, j in EDGES:
            adj[i, j] = adj[j, i] = 1.0
        # graph_at(t): the adjacency in force at the sample t (default: the path, always);
        # its links are among the union's, given as graph_at.union
        self.graph_at = graph_at or (lambda t: adj)
        self.adj = adj if graph_at is None else graph_at.union
        recv, send = np.nonzero(self.adj)  # the links, receiver-major
        self.recv, self.send = recv, send

    @functools.cached_property
    def observer_map(self):
        """One period of the observer of a player under a held drive ``g``: the exponential
        of the augmented system ``[[F, g], [0, 0]]`` (``F = [[-k2, 1], [-k3, 0]]``) maps
        ``(x̄, v̄, 1)`` to ``(e^{FH} (x̄, v̄) + Φ g, 1)`` with ``Φ = ∫_0^H e^{Fs} ds``; both
        blocks from one exponential, ``expm([[F, I], [0, 0]] H)``, which does not depend on
        the sample (the drive does)."""
        k2, k3 = GAINS["k2"], GAINS["k3"]
        aug = np.zeros((4, 4))
        aug[:2, :2] = [[-k2, 1.0], [-k3, 0.0]]
        aug[:2, 2:] = np.eye(2)
        E = scipy.linalg.expm(aug * H)
        return E[:2, :2], E[:2, 2:]

    def q(self, a):
        return a if self.quantum is None else self.quantum * np.round(a / self.quantum)

    def start(self, x0):
        z0 = np.zeros((3, 3))
        last = (self.q(x0.copy()), self.q(z0.copy()))
        return {
            "x": x0.copy(), "v": np.zeros(3), "xb": np.zeros(3), "vb": np.zeros(3),
            "z": z0, "last_x": last[0], "last_z": last[1],
            "queue": [(np.zeros(3, bool), last[0].copy(), last[1].copy())] * self.delay,
            # what receiver recv[e] holds of sender send[e]: its action and its row
            "heard_x": last[0][self.send].copy(), "heard_z": last[1][self.send].copy(),
            "k": 0,
        }  # fmt: skip

    def step(self, s, t):
        s = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in s.items()}
        k1, k2, k3, k4 = GAINS["k1"], GAINS["k2"], GAINS["k3"], GAINS["k4"]
        x = s["x"]
        gap = np.maximum(np.abs(x - s["last_x"]), np.abs(s["z"] - s["last_z"]).max(axis=1))
        if self.periodic:
            fire = np.ones(3, bool)
        else:
            fire = gap >= self.c0 + self.c1 * np.exp(-self.rate * t)
        if s["k"] == 0:
            fire[:] = True
        s["last_x"] = np.where(fire, self.q(x), s["last_x"])
        s["last_z"] = np.where(fire[:, None], self.q(s["z"]), s["last_z"])
        message = (fire.copy(), s["last_x"].copy(), s["last_z"].copy())
        if self.delay:
            arriving, s["queue"] = s["queue"][0], s["queue"][1:] + [message]
        else:
            arriving = message
        n_links = len(self.recv)
        draw = np.asarray(jax.random.uniform(jax.random.fold_in(self.key, s["k"]), (n_links,)))
        adj = self.graph_at(t)
        for e, j in enumerate(self.send):
            if arriving[0][j] and adj[self.recv[e], j] > 0 and draw[e] >= self.loss:
                s["delivered"] = s.get("delivered", 0) + 1
                s["heard_x"][e] = arriving[1][j]
                s["heard_z"][e] = arriving[2][j]
        # the law at the sample: u_i = -k1 (∂_i f_i(z_i) + v̄_i)
        grad = np.array([A[i] @ s["z"][i] + C[i] for i in range(3)])
        u = -k1 * (grad + s["vb"])
        # consensus, entry by entry: rate k4 (d_i + a_ic), drive k4 (Σ_j a_ij ẑ_jc + a_ic x̂_c)
        z_new = s["z"].copy()
        for i in range(3):
            for c in range(3):
                into = [e for e in range(len(self.recv)) if self.recv[e] == i]
                held = sum(adj[i, self.send[e]] * s["heard_z"][e][c] for e in into)
                anchor = sum(adj[i, c] * s["heard_x"][e] for e in into if self.send[e] == c)
                r = k4 * (adj[i].sum() + adj[i, c])
                b = k4 * (held + anchor)
                z_new[i, c] = np.exp(-r * H) * s["z"][i, c] + (1 - np.exp(-r * H)) * b / r
        # the observer, held input: the exponential of [[F, g], [0, 0]] (observer_map)
        xb, vb = s["xb"].copy(), s["vb"].copy()
        decay, drive = self.observer_map
        for i in range(3):
            g = np.array([k2 * x[i], k3 * x[i] + u[i]])
            out = decay @ np.array([s["xb"][i], s["vb"][i]]) + drive @ g
            xb[i], vb[i] = out[0], out[1]
        s["x"], s["v"] = x + H * s["v"] + 0.5 * H**2 * u, s["v"] + H * u
        s["xb"], s["vb"], s["z"] = xb, vb, z_new
        s["k"] += 1
        return s, fire

    def run(self, periods, x0=X0):
        """The trajectory and the broadcast flags of ``periods`` samples from ``x0``; the
        messages that arrived are left in ``self.delivered``."""
        s = self.start(x0)
        xs, fires = [s["x"].copy()], []
        for k in range(periods):
            s, fire = self.step(s, k * H)
            xs.append(s["x"].copy())
            fires.append(fire)
        self.delivered = s.get("delivered", 0)
        return np.array(xs), np.array(fires)


def _simulate(law=None, period=H, **kw):
    """:data:`PERIODS` samples of ``period`` from X0 (the law of GAINS by default), saved at
    every sample."""
    ts = period * np.arange(PERIODS + 1)
    law = _law() if law is None else law
    return ns.simulate(_game(), law, X0, ts[-1], graph=_graph(), ts=ts, sample_period=period,
                       **kw)  # fmt: skip


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize(
    "options",
    [
        {"trigger": (0.0, 0.02, 0.3)},
        {"trigger": (0.001, 0.05, 0.5), "delay": 2},
        {"trigger": (0.0, 0.02, 0.3), "loss": 0.3, "key": 7},
        {"delay": 1, "loss": 0.2, "quantum": 1e-3, "key": 3},
    ],
    ids=["trigger", "trigger+delay", "trigger+loss", "periodic+delay+loss+quantum"],
)
def test_triggered_run_equals_the_numpy_reference(options):
    periods = PERIODS
    options = dict(options)
    trig = options.pop("trigger", None)
    ref = Reference(*(trig or (0.0, 0.0, 0.0)), periodic=trig is None, **options).run(periods)
    kw = dict(options)
    if trig is not None:
        kw["trigger"] = ns.EventTrigger(*trig)
    res = _simulate(**kw)
    times = [np.flatnonzero(ref[1][:, i]) * H for i in range(3)]
    for i in range(3):
        np.testing.assert_allclose(res.broadcast_times[i], times[i], rtol=0, atol=1e-12)
    assert res.broadcasts.tolist() == ref[1].sum(axis=0).tolist()
    np.testing.assert_allclose(res.x, ref[0], rtol=0, atol=1e-10)
    if trig is not None:
        assert res.stats["broadcasts"] < 3 * periods  # the trigger saved some
    degree = np.array([1, 2, 1])
    assert res.stats["messages"] == int(res.broadcasts @ degree)


def test_perfect_links_equal_the_plain_sampled_run_bit_for_bit():
    plain = _simulate()
    for kw in (
        {"delay": 0, "loss": 0.0},
        {"trigger": ns.Periodic()},
        {"network": ns.Communication()},
    ):
        same = _simulate(**kw)
        assert np.array_equal(same.x, plain.x) and np.array_equal(same.v, plain.v)
        for name in plain.estimates:
            assert np.array_equal(same.estimates[name], plain.estimates[name])
        assert same.broadcasts.tolist() == plain.broadcasts.tolist() == [PERIODS] * 3
        assert same.stats["messages"] == plain.stats["messages"] == PERIODS * 4


def test_the_same_seed_loses_the_same_messages():
    a = _simulate(loss=0.4, key=5)
    b = _simulate(loss=0.4, key=5)
    c = _simulate(loss=0.4, key=6)
    assert np.array_equal(a.x, b.x) and a.stats["delivered"] == b.stats["delivered"]
    assert not np.array_equal(a.x, c.x)
    assert a.stats["delivered"] < a.stats["messages"]


def _augmented_map(delay):
    """The periodic, delayed reference as a matrix on its own state (affine: columns)."""
    ref = Reference(periodic=True, delay=delay)
    s0 = ref.start(np.zeros(3))
    s0["k"] = 1
    s0["queue"] = [(np.ones(3, bool), q[1], q[2]) for q in s0["queue"]]
    names = ["x", "v", "xb", "vb", "z", "last_x", "last_z", "heard_x", "heard_z"]

    def flat(s):
        parts = [np.ravel(s[n]) for n in names]
        parts += [np.concatenate([q[1], np.ravel(q[2])]) for q in s["queue"]]
        return np.concatenate(parts)

    def unflat(y):
        s, at = dict(s0), 0
        for n in names:
            size = np.size(s0[n])
            s[n] = y[at : at + size].reshape(np.shape(s0[n]))
            at += size
        queue = []
        for _ in range(delay):
            queue.append((np.ones(3, bool), y[at : at + 3], y[at + 3 : at + 12].reshape(3, 3)))
            at += 12
        s["queue"] = queue
        return s

    y0 = flat(s0)
    x_star = np.linalg.solve(A, -C)
    offset = flat(ref.step(unflat(np.zeros_like(y0)), 1.0)[0])
    columns = [flat(ref.step(unflat(np.eye(y0.size)[j]), 1.0)[0]) - offset for j in range(y0.size)]
    del x_star
    return np.array(columns).T


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_delayed_spectral_radius_is_that_of_the_augmented_map(delay):
    M = _augmented_map(delay)
    expected = np.max(np.abs(np.linalg.eigvals(M)))
    got = delayed_spectral_radius(_game(), _law(), _graph(), delay, H)
    assert got == pytest.approx(expected, rel=1e-9)


#: stiffer gains and a longer period, so that a few periods of delay matter (the bound is
#: 2: the scan computes the delays 0 to 3, those of the test above but 2)
STIFF = ns.distributed_observer_based(k1=4.0, k2=24.0, k3=32.0, k4=20.0)
STIFF_PERIOD = 0.06


def test_max_delay_is_the_last_delay_before_the_first_unstable_one():
    game, graph = _game(), _graph()
    bound = ns.analysis.max_delay(game, STIFF, graph, sample_period=STIFF_PERIOD)
    assert bound.exact and bound.delay >= 2 and bound.sample_period == STIFF_PERIOD
    assert bound.spectral_radius.shape == (bound.delay + 2,)
    assert np.all(bound.spectral_radius[: bound.delay + 1] < 1)
    assert bound.spectral_radius[-1] >= 1
    for d, rho in enumerate(bound.spectral_radius):  # the scan is of the augmented maps
        got = delayed_spectral_radius(game, STIFF, graph, d, STIFF_PERIOD)
        assert rho == pytest.approx(got, rel=1e-12), d


@pytest.mark.slow
def test_max_delay_is_confirmed_by_simulation_on_both_sides():
    # (the analysis alone: the test above; this one simulates the two delays)
    game, graph = _game(), _graph()
    law, period = STIFF, STIFF_PERIOD
    bound = ns.analysis.max_delay(game, law, graph, sample_period=period)
    assert bound.exact and bound.delay >= 2
    assert bound.spectral_radius[bound.delay] < 1 <= bound.spectral_radius[-1]
    x_star = np.linalg.solve(A, -C)
    t1 = 2000 * period  # (rho = 0.996 and 1.0009 at the two delays)
    ts = np.linspace(0.0, t1, 3)
    for delay, grows in ((bound.delay, False), (bound.delay + 1, True)):
        res = ns.simulate(game, law, X0, t1, graph=graph, ts=ts, sample_period=period,
                          delay=delay)  # fmt: skip
        middle, end = np.linalg.norm(res.x[1:] - x_star, axis=1)
        assert bool(end > middle) is grows, (delay, middle, end)


@pytest.mark.slow
def test_quantisation_leaves_a_bounded_error_floor_that_vanishes_with_the_quantum():
    # (the quantised messages themselves: the reference run periodic+delay+loss+quantum)
    # gains and a period that converge within PERIODS samples (rho = 0.94 per period)
    x_star = np.linalg.solve(A, -C)
    fast = dict(law=ns.distributed_observer_based(k1=8.0, k2=6.0, k3=32.0, k4=80.0), period=0.04)
    plain = _simulate(**fast)
    fine = _simulate(**fast, quantum=1e-10)
    np.testing.assert_allclose(fine.x, plain.x, atol=1e-7)
    coarse = _simulate(**fast, quantum=1e-2)
    floor = np.linalg.norm(coarse.x[-PERIODS // 10 :] - x_star, axis=1).mean()
    assert np.linalg.norm(plain.final_x - x_star) < 1e-2 * floor and floor < 0.5


def test_periodic_sampled_runs_report_their_broadcasts():
    res = _simulate()
    assert res.broadcasts.tolist() == [PERIODS] * 3
    np.testing.assert_allclose(res.broadcast_times[1], H * np.arange(PERIODS))
    cont = ns.simulate(_game(), _law(), X0, 0.5, graph=_graph())
    assert cont.broadcasts is None and "messages" not in cont.stats


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"delay": -1}, "delay must be"),
        ({"delay": 1.5}, "delay must be"),
        ({"loss": 1.0}, r"loss must be a probability in \[0, 1\)"),
        ({"loss": -0.1}, "loss must be"),
        ({"quantum": 0.0}, "quantum must be positive"),
        ({"quantum": -1e-3}, "quantum must be positive"),
        ({"trigger": "event"}, "trigger must be a trigger"),
        ({"trigger": ns.EventTrigger(period=0.02)}, "sample_period = 0.01 and trigger.period"),
        ({"network": ns.Communication(), "delay": 1}, "either network= or delay="),
        ({"network": object()}, "network must be an instance"),
    ],
)
def test_bad_communication_options_are_refused(kw, match):
    with pytest.raises(InputError, match=match):
        _simulate(**kw)


def test_a_trigger_on_a_centralized_law_is_refused():
    law = ns.observer_based(k1=1, k2=3, k3=2)
    with pytest.raises(InputError, match="centralized"):
        ns.simulate(_game(), law, X0, 1.0, trigger=ns.EventTrigger(), sample_period=H)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"c0": 0.0, "c1": 0.0}, "both zero"),
        ({"c1": -1.0}, "c1 must be >= 0"),
        ({"rate": float("nan")}, "rate must be finite"),
        ({"period": 0.0}, "trigger.period must be positive"),
    ],
)
def test_bad_trigger_parameters_are_refused(kw, match):
    with pytest.raises(InputError, match=match):
        ns.EventTrigger(**kw)


def test_the_default_check_period_is_half_the_largest_stable_sample_period():
    game, law, graph = _game(), _law(), _graph()
    bound = ns.analysis.max_sample_period(game, law, graph, rtol=1e-6).period
    # a horizon of PERIODS + 1/2 checks, saved at PERIODS + 1 times: the program of the
    # triggered runs above (the default period is the bisection's to rtol = 1e-3: 300
    # whole periods either way)
    t1 = (PERIODS + 0.5) * bound / 2
    ts = np.linspace(0.0, t1, PERIODS + 1)
    res = ns.simulate(game, law, X0, t1, graph=graph, ts=ts, trigger=ns.EventTrigger())
    assert res.stats["check_period"] == pytest.approx(bound / 2, rel=2e-3)
    assert res.stats["num_steps"] == PERIODS
    assert "half of max_sample_period" in res.stats["period_source"]
    # the period named first is the one used (it read as if max_sample_period were it)
    assert res.stats["period_source"].startswith(f"{res.stats['check_period']:.6g} s, half")


def test_a_delay_of_the_whole_run_is_refused_before_its_buffer_is_built():
    # delay=10**7 allocated gigabytes of delayed messages before anything was checked
    game, law, graph = _game(), _law(), _graph()
    for delay in (10, 10**7):
        with pytest.raises(InputError, match=f"delay: {delay} periods is at least the run's 10"):
            ns.simulate(game, law, X0, 1.0, graph=graph, sample_period=0.1, delay=delay)


def test_noise_with_a_trigger_is_refused_naming_the_trigger_not_sample_period():
    game, law, graph = _game(), _law(), _graph()
    with pytest.raises(InputError, match=r"noise cannot be combined with trigger=, loss= \(comm"):
        ns.simulate(game, law, X0, 1.0, graph=graph, trigger=ns.EventTrigger(), loss=0.1,
                    noise=ns.MeasurementNoise(0.01))  # fmt: skip


def test_a_quantum_too_fine_for_a_float_is_refused_naming_quantum():
    # quantum=1e-310 (subnormal) overflowed every value, and the divergence was blamed on
    # the sample period
    with pytest.raises(InputError, match=r"quantum = 1e-310 is below 2e-292: a value over it"):
        ns.Communication(ns.Periodic(), quantum=1e-310)
    assert float(ns.Communication(ns.Periodic(), quantum=1e-200).quantum) == 1e-200


def test_a_quantum_above_every_action_is_warned_of():
    # quantum=1e300 rounds every broadcast action to 0: the run went on with no word
    game, law, graph = _game(), _law(), _graph()
    options = dict(graph=graph, sample_period=0.005, n_points=3)
    with pytest.warns(ns.errors.NashseekWarning, match=r"quantum = 1e\+300 is more than twice"):
        ns.simulate(game, law, [1.0, -1.0, 0.5], 0.5, quantum=1e300, **options)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ns.errors.NashseekWarning)
        ns.simulate(game, law, [1.0, -1.0, 0.5], 0.5, quantum=0.1, **options)  # (no word)


def test_a_triggers_check_period_is_named_as_such_not_as_sample_period():
    game, law, graph = _game(), _law(), _graph()
    trigger = ns.EventTrigger(period=1e-3)
    with pytest.raises(
        InputError,
        match=r"^the check period of trigger= \(trigger\.period\) = "
        r"0\.001 over t1 - t0 = 10 runs 10000 periods, more than max_steps = 99",
    ):
        ns.simulate(game, law, X0, 10.0, graph=graph, trigger=trigger, max_steps=99)


@pytest.mark.slow
@pytest.mark.parametrize(
    "case", ["paper-observer", "random-filter", "mixed-plants"], ids=lambda c: c
)
def test_the_delay_map_from_three_jacobians_is_the_augmented_map(case):
    """max_delay's map (the period's Jacobians once, the delay line from them) against
    the loop's own delayed network part (the queue of messages in the state), delay by
    delay."""
    from nashseek.analysis._delay_map import DelayMap
    from nashseek.analysis.delay import delayed_spectral_radius

    plants = None
    if case == "paper-observer":
        game, graph, period = ns.games.connectivity_game(), ns.Graph.ring(5), 0.005
        law = ns.distributed_observer_based(k1=4, k2=10, k3=21, k4=200)
    else:
        game, graph, period = ns.games.random_quadratic_game([1, 1, 1, 1], seed=4), None, 0.01
        graph = ns.Graph.ring(4)
        law = ns.distributed_filter_based(k1=2, k2=20, k3=50)
        plants = list(ns.games.MIXED_ORDER_PLANTS) if case == "mixed-plants" else None
    loop = ns.closed_loop(game, law, graph, plants=plants)
    x_star = ns.nash_equilibrium(game)
    fast = DelayMap.build(loop, loop.equilibrium_state(jnp.asarray(x_star)), period)
    assert fast.U.shape[1] < fast.A.shape[0]  # the links carry fewer numbers than the states
    for d in range(4):
        want = delayed_spectral_radius(game, law, graph, d, period, x_star, plants=plants)
        assert fast.spectral_radius(d) == pytest.approx(want, rel=1e-10, abs=1e-12), d
