"""Euler-Lagrange players (``ns.EulerLagrange``, ``ns.TwoLinkArm``, ``ns.Pendulum``) and the
two velocity-free ways to seek with them (``ns.computed_torque``, ``ns.passivity_based``).

Independent truth: the textbook arm written out below in NumPy and integrated by SciPy; the
arm's energy; the skew symmetry of ``Ṁ - 2C``; the double-integrator loop, which the exact
computed torque linearises to; and a linear loop written by hand with ``M(q*)`` for the
passivity-based law.
"""

from __future__ import annotations

import csv

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
from hypothesis import given, settings
from hypothesis import strategies as st

import nashseek as ns
from nashseek.core.closed_loop import closed_loop
from nashseek.errors import InputError

N_ARMS = 5
#: five arms of different masses and lengths
ARMS = [
    ns.TwoLinkArm(m1=1.0 + 0.2 * k, m2=0.8 + 0.1 * k, l1=1.0, l2=0.8 + 0.05 * k)
    for k in range(N_ARMS)
]


def _textbook(m1, m2, l1, l2, g):
    """M, C, G of the planar two-link arm (thin rods, centres of mass at mid-link), by hand."""
    lc1, lc2, i1, i2 = l1 / 2, l2 / 2, m1 * l1**2 / 12, m2 * l2**2 / 12

    def mass(q):
        c2 = np.cos(q[1])
        d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
        d12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
        return np.array([[d11, d12], [d12, m2 * lc2**2 + i2]])

    def coriolis_times_qd(q, qd):
        h = -m2 * l1 * lc2 * np.sin(q[1])
        return np.array([2 * h * qd[0] * qd[1] + h * qd[1] ** 2, -h * qd[0] ** 2])

    def gravity(q):
        g2 = m2 * lc2 * g * np.cos(q[0] + q[1])
        return np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + g2, g2])

    return mass, coriolis_times_qd, gravity


@pytest.fixture(scope="module")
def game():
    """A quadratic game on the five arms' joint angles (two per player)."""
    rng = np.random.default_rng(0)
    b = rng.normal(size=(2 * N_ARMS, 2 * N_ARMS))
    a = 2 * np.eye(2 * N_ARMS) + 0.045 * (b + b.T)
    return ns.QuadraticGame(a, 0.5 * rng.normal(size=2 * N_ARMS), dims=[2] * N_ARMS)


def test_the_open_loop_arm_follows_the_textbook_equations():
    # a torque signal, the arm's own field integrated by diffrax, against SciPy on the
    # equations written out above: to 1e-9
    arm = ns.TwoLinkArm(m1=1.3, m2=0.7, l1=0.9, l2=0.6, g=9.81)
    mass, cq, grav = _textbook(1.3, 0.7, 0.9, 0.6, 9.81)

    def torque(t):
        return np.array([np.sin(2 * t) + 8.0, 0.5 * np.cos(3 * t) + 2.0])

    def rhs(t, y):
        q, qd = y[:2], y[2:]
        return np.concatenate([qd, np.linalg.solve(mass(q), torque(t) - cq(q, qd) - grav(q))])

    y0 = np.array([0.3, -0.4, 0.5, -0.2])
    ts = np.linspace(0.0, 3.0, 7)
    ref = scipy.integrate.solve_ivp(rhs, (0, 3), y0, t_eval=ts, rtol=1e-12, atol=1e-12,
                                    method="DOP853")  # fmt: skip

    def field(t, y, args):
        tau = jnp.stack([jnp.sin(2 * t) + 8.0, 0.5 * jnp.cos(3 * t) + 2.0])
        dq, dqd = arm(t, y[:2], y[2:], tau)
        return jnp.concatenate([dq, dqd])

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), diffrax.Dopri8(), 0.0, 3.0, 1e-3, jnp.asarray(y0),
        saveat=diffrax.SaveAt(ts=ts), max_steps=100_000,
        stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-12),
    )  # fmt: skip
    np.testing.assert_allclose(np.asarray(sol.ys), ref.y.T, atol=1e-9)
    # and the inverse dynamics is the textbook torque
    q, qd, qdd = y0[:2], y0[2:], np.array([0.7, -1.1])
    np.testing.assert_allclose(
        arm.inverse_dynamics(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)),
        mass(q) @ qdd + cq(q, qd) + grav(q), rtol=1e-13,
    )  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(
    q=st.lists(st.floats(-3.2, 3.2), min_size=2, max_size=2),
    qd=st.lists(st.floats(-5, 5), min_size=2, max_size=2),
    m=st.lists(st.floats(0.1, 5), min_size=2, max_size=2),
    ell=st.lists(st.floats(0.1, 2), min_size=2, max_size=2),
)
def test_mdot_minus_two_c_is_skew_symmetric(q, qd, m, ell):
    arm = ns.TwoLinkArm(m1=m[0], m2=m[1], l1=ell[0], l2=ell[1])
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    mdot = jax.jvp(arm.mass, (q,), (qd,))[1]
    n = np.asarray(mdot - 2 * arm.coriolis(q, qd))
    np.testing.assert_allclose(n, -n.T, atol=1e-12 * (1 + np.max(np.abs(n))))
    np.testing.assert_array_less(0.0, np.linalg.eigvalsh(np.asarray(arm.mass(q))))


def test_the_unforced_arm_keeps_its_energy():
    arm = ns.TwoLinkArm(m1=1.1, m2=0.9, l1=1.0, l2=0.7)

    def field(t, y, args):
        dq, dqd = arm(t, y[:2], y[2:], jnp.zeros(2))
        return jnp.concatenate([dq, dqd])

    def energy(y):
        q, qd = y[:2], y[2:]
        return 0.5 * qd @ arm.mass(q) @ qd + arm.potential(q)

    y0 = jnp.array([0.2, 1.0, -0.5, 1.5])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), diffrax.Tsit5(), 0.0, 5.0, 1e-3, y0,
        saveat=diffrax.SaveAt(ts=jnp.linspace(0, 5, 11)), max_steps=100_000,
        stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-10),
    )  # fmt: skip
    e = np.array([float(energy(y)) for y in sol.ys])
    assert np.ptp(e) < 1e-7 * abs(e[0]) + 1e-8, e
    # gravity is the potential's gradient
    q = jnp.array([0.4, -0.9])
    np.testing.assert_allclose(jax.grad(arm.potential)(q), arm.gravity(q), rtol=1e-12)
    pend = ns.Pendulum(m=0.5, l=0.8)
    np.testing.assert_allclose(jax.grad(pend.potential)(q[:1]), pend.gravity(q[:1]), rtol=1e-12)


def test_the_exact_computed_torque_linearises_to_the_double_integrator_loop(game):
    graph = ns.Graph.ring(N_ARMS)
    for law in (ns.distributed_filter_based(k1=4, k2=40, k3=200),
                ns.distributed_observer_based(k1=4, k2=10, k3=20, k4=200),
                ns.observer_based(k1=4, k2=10, k3=20)):  # fmt: skip
        ideal = ns.analysis.spectral_abscissa(game, law, graph)
        arms = ns.analysis.spectral_abscissa(game, ns.computed_torque(law), graph, plants=ARMS)
        assert abs(arms - ideal) < 1e-9, (law.kind, arms, ideal)


def test_the_passivity_based_law_linearises_to_the_hand_written_loop_with_m_at_x_star(game):
    # q' = v, M* v' = -k1 (H q + y) with y = k2 q - xhat, xhat' = -k2 xhat + k2² q
    k1, k2 = 4.0, 40.0
    law = ns.passivity_based(ns.filter_based(k1=k1, k2=k2))
    x_star = ns.nash_equilibrium(game)
    n = game.n
    m_star = np.zeros((n, n))
    for k, arm in enumerate(ARMS):
        b = slice(2 * k, 2 * k + 2)
        m_star[b, b] = np.asarray(arm.mass(jnp.asarray(x_star[b])))
    h, minv, i, z = np.asarray(game.A), np.linalg.inv(m_star), np.eye(n), np.zeros((n, n))
    a = np.block([
        [z, i, z],
        [-k1 * minv @ (h + k2 * i), z, k1 * minv],
        [k2**2 * i, z, -k2 * i],
    ])  # fmt: skip
    by_hand = np.max(np.linalg.eigvals(a).real)
    got = ns.analysis.spectral_abscissa(game, law, plants=ARMS)
    assert abs(got - by_hand) < 1e-9, (got, by_hand)
    assert got < 0


def test_each_player_runs_its_own_model_given_as_callables():
    # five arms as callables of q that differ only by a number each closes over: the loop
    # must not merge them (plants without array leaves were grouped by type)
    masses = [1.0, 2.0, 4.0]
    arms = [ns.EulerLagrange(lambda q, m=m: m * jnp.eye(1), gravity=lambda q, m=m: m * q)
            for m in masses]  # fmt: skip
    game = ns.QuadraticGame(np.eye(3), np.ones(3), dims=[1, 1, 1])
    loop = closed_loop(game, ns.filter_based(k1=1.0, k2=2.0), plants=arms)
    x, v, tau = jnp.array([0.1, 0.2, 0.3]), jnp.zeros(3), jnp.array([1.0, 1.0, 1.0])
    _, acc = loop.plant(0.0, x, v, tau)
    np.testing.assert_allclose(
        acc, [(1 - m * q) / m for m, q in zip(masses, x.tolist(), strict=True)]
    )
    # one instance given for every player is each player's own too
    one = closed_loop(game, ns.filter_based(k1=1.0, k2=2.0), plants=arms[1]).plant
    np.testing.assert_allclose(one(0.0, x, v, tau)[1], (1 - 2 * x) / 2)


def test_arms_of_one_structure_run_stacked_each_with_its_own_numbers(game):
    # five TwoLinkArms of different numbers: one stack (one trace), each player's own arm
    plant = closed_loop(game, ns.filter_based(k1=4, k2=40), plants=ARMS).plant
    (stack,) = plant.plants
    assert isinstance(stack, ns.models.plant.PlayerStack) and stack.players == (0, 1, 2, 3, 4)
    rng = np.random.default_rng(5)
    x, v, tau = (jnp.asarray(rng.normal(size=(3, game.n))) for _ in range(3))  # (a batch of 3)
    _, acc = plant(0.0, x, v, tau)
    for k, arm in enumerate(ARMS):
        b = slice(2 * k, 2 * k + 2)
        np.testing.assert_allclose(acc[:, b], arm(0.0, x[:, b], v[:, b], tau[:, b])[1],
                                   rtol=1e-12)  # fmt: skip
        np.testing.assert_allclose(plant.inverse_dynamics(x, v, tau)[:, b],
                                   arm.inverse_dynamics(x[:, b], v[:, b], tau[:, b]),
                                   rtol=1e-12)  # fmt: skip


def test_bad_models_are_named_when_the_run_is_prepared(game):
    law = ns.computed_torque(ns.filter_based(k1=4, k2=40))
    x0 = np.zeros(game.n)
    flat = ns.EulerLagrange(lambda q: jnp.array([[1.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(InputError, match=r"plants\[2\]: .* not positive definite"):
        ns.simulate(game, law, x0, 1.0, plants=[*ARMS[:2], flat, *ARMS[3:]])
    skew = ns.EulerLagrange(lambda q: jnp.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(InputError, match=r"plants\[0\]: .* not symmetric"):
        ns.simulate(game, law, x0, 1.0, plants=[skew, *ARMS[1:]])
    with pytest.raises(InputError, match=r"plants\[4\]: .*mass\(q\) has shape \(1, 1\).*2 coord"):
        ns.simulate(game, law, x0, 1.0, plants=[*ARMS[:4], ns.Pendulum()])
    with pytest.raises(InputError, match="plants has 4 entries but the game has 5 players"):
        ns.simulate(game, law, x0, 1.0, plants=ARMS[:4])
    wrong = ns.computed_torque(ns.filter_based(k1=4, k2=40), model=[ns.Pendulum()] * N_ARMS)
    with pytest.raises(InputError, match=r"model\[0\]: .*mass\(q\) has shape \(1, 1\)"):
        ns.simulate(game, wrong, x0, 1.0, plants=ARMS)
    with pytest.raises(InputError, match="model: plants has 2 entries"):
        ns.simulate(game, ns.computed_torque(law, model=ARMS[:2]), x0, 1.0, plants=ARMS)
    with pytest.raises(InputError, match="mass must be a callable"):
        ns.EulerLagrange(3.0)
    with pytest.raises(InputError, match="m1"):
        ns.TwoLinkArm(m1=-1.0)
    with pytest.raises(InputError, match="input_map must be"):
        ns.laws.with_input_map(law, "torque")


class _NoInverse(ns.AbstractPlant):
    def __call__(self, t, x, v, u):
        return v, u


def test_a_plant_without_inverse_dynamics_is_refused_by_computed_torque(game):
    law = ns.computed_torque(ns.filter_based(k1=4, k2=40))
    with pytest.raises(InputError, match="ComputedTorque: the plant _NoInverse has no inverse"):
        closed_loop(game, law, plants=_NoInverse())
    # the integrators have it: computed torque on double integrators is the plain law
    plain = ns.analysis.spectral_abscissa(game, ns.filter_based(k1=4, k2=40))
    assert abs(ns.analysis.spectral_abscissa(game, law) - plain) < 1e-12


@pytest.fixture(scope="module")
def seeking_runs(game):
    """Both ways, on the ring, from unmeasured velocities that are not zero."""
    graph = ns.Graph.ring(N_ARMS)
    base = ns.distributed_filter_based(k1=4, k2=40, k3=200)
    rng = np.random.default_rng(3)
    x0, v0 = 0.3 + 0.1 * rng.normal(size=game.n), 0.5 * rng.normal(size=game.n)
    laws = {"computed_torque": ns.computed_torque(base), "passivity": ns.passivity_based(base)}
    return {
        name: ns.simulate(game, law, x0, 30.0, graph=graph, plants=ARMS, v0=v0, n_points=31)
        for name, law in laws.items()
    }


@pytest.mark.slow
def test_both_ways_reach_the_nash_equilibrium_from_moving_arms(game, seeking_runs):
    x_star = ns.nash_equilibrium(game)
    for name, res in seeking_runs.items():
        assert np.max(np.abs(res.final_x - x_star)) < 1e-4, name
        assert np.max(np.abs(res.final_v)) < 1e-4, name
        assert res.stats["plants"] == ["two_link_arm"] * N_ARMS
        # at rest the torque holds the arms against gravity: tau = G(q*)
        hold = np.concatenate([arm.gravity(jnp.asarray(x_star[2 * k : 2 * k + 2]))
                               for k, arm in enumerate(ARMS)])  # fmt: skip
        np.testing.assert_allclose(res.plant_input[-1], hold, atol=1e-3, err_msg=name)


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (the fast robot tests run every line)
def test_sampled_at_one_millisecond_the_arms_stay_near_continuous_time(game, seeking_runs):
    # over the transient (the first 5 s, where the runs move most; 5000 periods each)
    graph = ns.Graph.ring(N_ARMS)
    base = ns.distributed_filter_based(k1=4, k2=40, k3=200)
    rng = np.random.default_rng(3)
    x0, v0 = 0.3 + 0.1 * rng.normal(size=game.n), 0.5 * rng.normal(size=game.n)
    for name, law in (("computed_torque", ns.computed_torque(base)),
                      ("passivity", ns.passivity_based(base))):  # fmt: skip
        res = ns.simulate(game, law, x0, 5.0, graph=graph, plants=ARMS, v0=v0, n_points=6,
                          sample_period=1e-3)  # fmt: skip
        continuous = seeking_runs[name]
        np.testing.assert_allclose(continuous.t[:6], res.t)
        gap = np.max(np.abs(res.x - continuous.x[:6]))
        assert gap < 5e-2, (name, gap)


def test_the_arm_formation_has_an_elbow_up_and_an_elbow_down_equilibrium():
    game = ns.games.arm_formation(3, lengths=(1.0, 0.8), reach=(0.4, 1.1))
    arm = ns.TwoLinkArm(l1=1.0, l2=0.8)
    found = []
    for start in ([0.3, 1.2], [1.5, -1.2]):
        x_star = ns.nash_equilibrium(game, x0=np.tile(start, 3))
        tips = np.asarray(arm.end_effector(jnp.asarray(x_star.reshape(3, 2))))
        np.testing.assert_allclose(tips, np.tile([0.4, 1.1], (3, 1)), atol=1e-9)
        found.append(np.sign(x_star[1]))
    assert found == [1.0, -1.0]  # (q2 > 0 and q2 < 0: the two elbows)
    with pytest.raises(InputError, match="out of the arms' reach"):
        ns.games.arm_formation(reach=(3.0, 0.0))
    # a run from near the elbow-up start reaches that equilibrium
    law = ns.passivity_based(ns.filter_based(k1=4, k2=40))
    x0 = np.tile([0.3, 1.2], 3)
    res = ns.simulate(game, law, x0, 40.0, plants=[arm] * 3, v0=np.full(6, 0.2), n_points=5)
    np.testing.assert_allclose(res.final_x, ns.nash_equilibrium(game, x0=x0), atol=1e-4)


ARMS_TOML = """
[game]
factory = "nashseek.games:arm_formation"
args = {{ n_arms = 4 }}

[graph]
kind = "ring"

[law]
name = "distributed_filter"
gains = {{ k1 = 4.0, k2 = 40.0, k3 = 200.0 }}
input_map = "{input_map}"

[run]
t1 = {t1}
x0 = [0.3, 1.2, 0.3, 1.2, 0.35, 1.3, 0.3, 1.3]
v0 = [0.2, 0.0, 0.0, -0.2, 0.1, 0.0, 0.0, 0.1]
samples = 7
sample_period = 0.01

[plants]
kinds = [{{ kind = "two_link_arm", l2 = 0.8 }}, {{ kind = "two_link_arm", m1 = 1.5, l2 = 0.8 }},
         {{ kind = "two_link_arm", l2 = 0.8, m2 = 0.7 }}, "two_link_arm"]
"""


def _toml_arms():
    return [ns.TwoLinkArm(l2=0.8), ns.TwoLinkArm(m1=1.5, l2=0.8),
            ns.TwoLinkArm(l2=0.8, m2=0.7), ns.TwoLinkArm()]  # fmt: skip


@pytest.mark.slow  # (TOML plants: tests/test_config_plants.py runs them before a commit)
def test_arms_are_named_in_toml_with_their_numbers_and_input_map():
    from nashseek.experiments import config

    text = ARMS_TOML.format(input_map="passivity_based", t1=1.0)
    got = config.run(config.loads(text, source="exp.toml")).runs[0]
    # the same run written in Python: the TOML names build these arms and this law
    law = ns.passivity_based(ns.distributed_filter_based(k1=4, k2=40, k3=200))
    x0 = [0.3, 1.2, 0.3, 1.2, 0.35, 1.3, 0.3, 1.3]
    v0 = [0.2, 0.0, 0.0, -0.2, 0.1, 0.0, 0.0, 0.1]
    game = ns.games.arm_formation(4)
    ref = ns.simulate(game, law, x0, 1.0, graph=ns.Graph.ring(4), plants=_toml_arms(), v0=v0,
                      n_points=7, sample_period=0.01)  # fmt: skip
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.x_star, ns.nash_equilibrium(game, x0=x0), atol=1e-12)
    for entry, match in (
        ('{ kind = "two_link_arm", m1 = -1.0 }', r"plants.kinds\[3\]: .*m1"),
        ('{ kind = "pendulum", m1 = 2.0 }', r"plants.kinds\[3\]: pendulum: .*m1"),
        ('{ kind = "crane" }', "expected plant names among"),
    ):
        with pytest.raises(InputError, match=match):
            config.loads(text.replace('"two_link_arm"]', entry + "]"), source="exp.toml")
    with pytest.raises(InputError, match="law.input_map"):
        config.loads(text.replace('"passivity_based"', '"torque"'), source="exp.toml")


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (the fast robot tests run every line)
def test_arms_under_mpi_equal_the_same_sampled_run_in_one_process(tmp_path):
    # the MPI runtime's own code, with its two ranks as threads (tests/_threaded_mpi.py)
    import _threaded_mpi
    from nashseek.experiments import config, mpi

    path = tmp_path / "exp.toml"
    # (the TOML test's run: the single process reuses its program)
    path.write_text(ARMS_TOML.format(input_map="passivity_based", t1=1.0))
    config.save(config.run(config.load(path)), tmp_path / "single", dpi=10)
    results, _ = _threaded_mpi.run_ranks(
        2, lambda MPI, rank: mpi.run(path, out=tmp_path / "mpi", timeout=60.0, dpi=10, mpi=MPI)
    )
    assert [status for status, _, _ in results.values()] == [0, 0]

    def rows(out):
        with open(tmp_path / out / "run-000.csv", newline="") as fh:
            return np.array(list(csv.reader(fh))[1:], dtype=float)

    np.testing.assert_allclose(rows("mpi"), rows("single"), rtol=0, atol=1e-10)


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (the fast robot tests run every line)
def test_both_ways_reach_the_variational_gne_under_a_shared_joint_constraint(game):
    # the five shoulders' mean angle kept 0.1 below its value at the Nash equilibrium: a
    # shared budget, affine in the joint angles (the only kind that is meaningful here)
    x_star = ns.nash_equilibrium(game)
    a = np.zeros((1, game.n))
    a[0, 0::2] = 1.0 / N_ARMS
    bound = float((a @ x_star)[0]) - 0.1
    constraints = ns.LinearConstraints(a, [bound])
    gne = ns.generalized_nash_equilibrium(game, constraints)
    assert bool(np.all(gne.active))  # (the one constraint binds)
    graph = ns.Graph.ring(N_ARMS)
    rng = np.random.default_rng(3)
    x0, v0 = 0.3 + 0.1 * rng.normal(size=game.n), 0.5 * rng.normal(size=game.n)
    base = ns.distributed_filter_based(k1=4, k2=40, k3=200)
    for way in (ns.computed_torque, ns.passivity_based):
        law = ns.with_constraints(way(base), constraints, dual_gain=20.0, consensus_gain=1.0)
        assert ns.analysis.spectral_abscissa(game, law, graph, plants=ARMS) < -0.4
        res = ns.simulate(game, law, x0, 40.0, graph=graph, plants=ARMS, v0=v0, n_points=5)
        assert np.max(np.abs(res.final_x - gne.x)) < 1e-4, way.__name__
        assert float((a @ res.final_x)[0]) - bound < 1e-4, way.__name__


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (the fast robot tests run every line)
def test_computed_torque_with_a_twenty_percent_model_error_still_converges(game):
    # the controller's arms 20% heavier than the real ones, moving in a horizontal plane
    # (g = 0): the rest point is still the Nash equilibrium, at the rate the analysis gives
    # for that model. (With gravity, a wrong model's G leaves M̂ u = G - Ĝ at rest, so
    # u != 0 there and the arms settle off x*: the laws have no integral action.)
    flat = [ns.TwoLinkArm(m1=float(a.m1), m2=float(a.m2), l1=1.0, l2=float(a.l2), g=0.0)
            for a in ARMS]  # fmt: skip
    heavy = [ns.TwoLinkArm(m1=1.2 * float(a.m1), m2=1.2 * float(a.m2), l1=1.0,
                           l2=float(a.l2), g=0.0) for a in ARMS]  # fmt: skip
    graph = ns.Graph.ring(N_ARMS)
    law = ns.computed_torque(ns.distributed_filter_based(k1=4, k2=40, k3=200), model=heavy)
    rate = ns.analysis.spectral_abscissa(game, law, graph, plants=flat)
    exact = ns.analysis.spectral_abscissa(game, ns.computed_torque(law), graph, plants=flat)
    assert rate < 0 and abs(rate - exact) > 1e-6  # (stable, and not the exact model's loop)
    rng = np.random.default_rng(3)
    x0, v0 = 0.3 + 0.1 * rng.normal(size=game.n), 0.5 * rng.normal(size=game.n)
    res = ns.simulate(game, law, x0, 30.0, graph=graph, plants=flat, v0=v0, n_points=5)
    assert np.max(np.abs(res.final_x - ns.nash_equilibrium(game))) < 1e-4


def test_the_arms_are_drawn_where_their_kinematics_puts_them(tmp_path):
    from nashseek.plotting import animate_arms, plot_arms
    from nashseek.plotting import arms as arm_plots

    game = ns.games.arm_formation(2)
    arms = [ns.TwoLinkArm(l2=0.8, base=(0.0, 0.0)), ns.TwoLinkArm(l2=0.8, base=(1.5, 0.0))]
    x0 = np.array([0.3, 1.2, 0.5, 0.9])
    law = ns.passivity_based(ns.filter_based(k1=4, k2=40))
    res = ns.simulate(game, law, x0, 1.0, plants=arms, n_points=5)
    pts = arm_plots.arm_points(res, arms)
    q = np.asarray(res.x)
    for k, base in enumerate((0.0, 1.5)):  # shoulder, elbow and tip, by hand
        a, b = q[:, 2 * k], q[:, 2 * k] + q[:, 2 * k + 1]
        elbow = np.stack([base + np.cos(a), np.sin(a)], axis=1)
        tip = elbow + 0.8 * np.stack([np.cos(b), np.sin(b)], axis=1)
        np.testing.assert_allclose(pts[:, k, 0], np.tile([base, 0.0], (5, 1)))
        np.testing.assert_allclose(pts[:, k, 1], elbow, atol=1e-12)
        np.testing.assert_allclose(pts[:, k, 2], tip, atol=1e-12)
    fig, _ = plot_arms(res, arms, snapshots=3)
    fig.savefig(tmp_path / "arms.png", dpi=30)
    assert animate_arms(res, arms, tmp_path / "arms.gif", frames=3, dpi=20).stat().st_size > 0
    with pytest.raises(InputError, match="arms must be a list of 2 ns.TwoLinkArm"):
        plot_arms(res, arms[:1])
    with pytest.raises(InputError, match="path must end in .gif or .mp4"):
        animate_arms(res, arms, tmp_path / "arms.txt")


@pytest.mark.slow
@pytest.mark.covered_elsewhere  # (the fast robot tests run every line)
def test_the_analysis_batches_and_communication_take_arms(game):
    graph = ns.Graph.ring(N_ARMS)
    law = ns.passivity_based(ns.distributed_filter_based(k1=4, k2=40, k3=200))
    x_star = ns.nash_equilibrium(game)
    # the period map of the sampled arms (the default sampled form, linearised at q*)
    bound = ns.analysis.max_sample_period(game, law, graph, plants=ARMS, longest=0.5)
    assert 0 < bound.period < 0.5
    # a batch equals its members run one by one
    rng = np.random.default_rng(7)
    x0s = x_star + 0.1 * rng.normal(size=(2, game.n))
    batch = ns.simulate_batch(game, law, x0s, 5.0, graph=graph, plants=ARMS, n_points=3)
    for b in range(2):
        one = ns.simulate(game, law, x0s[b], 5.0, graph=graph, plants=ARMS, n_points=3)
        np.testing.assert_allclose(batch.x[b], one.x, atol=1e-8)
    # triggered broadcasts: fewer messages than every period, and the arms still settle
    run = ns.simulate(game, law, x0s[0], 20.0, graph=graph, plants=ARMS, n_points=3,
                      sample_period=0.01, trigger=ns.EventTrigger(c0=1e-6, c1=0.05))  # fmt: skip
    assert run.stats["broadcasts"] < 0.9 * N_ARMS * round(20.0 / 0.01)  # (every period)
    assert run.distance_to(x_star)[-1] < 1e-3
    # switching between the ring and the complete graph: the arms settle as on the ring
    schedule = ns.GraphSchedule.periodic([graph, ns.Graph.complete(N_ARMS)], 0.5)
    switching = ns.simulate(game, law, x0s[0], 20.0, graph=schedule, plants=ARMS, n_points=3)
    assert switching.distance_to(x_star)[-1] < 1e-3


def test_tune_keeps_a_named_laws_input_map():
    # (a small game of pendulums: the tuned law is still the passivity-based one)
    game = ns.QuadraticGame(2 * np.eye(2) + 0.3, [0.5, -0.2], dims=[1, 1])
    law = ns.passivity_based(ns.filter_based(k1=4, k2=40))
    pendulums = [ns.Pendulum(m=1.0), ns.Pendulum(m=2.0)]
    tuned = ns.analysis.tune(game, law, plants=pendulums, maxiter=1, popsize=2, polish=0)
    assert tuned.abscissa <= tuned.start_abscissa + 1e-12
    assert isinstance(tuned.law().input_map, ns.laws.GravityCompensation)
    rate = ns.analysis.spectral_abscissa(game, tuned.law(), plants=pendulums)
    assert abs(rate - tuned.abscissa) < 1e-9


USER_ARMS = '''
import jax.numpy as jnp
import nashseek as ns


def links(masses=(1.0, 2.0, 3.0, 4.0)):
    """One-joint arms of one's own, from callables: M = m, G = m g cos q / 2."""
    return [ns.EulerLagrange(lambda q, m=m: m * jnp.eye(1),
                             gravity=lambda q, m=m: 0.5 * m * 9.81 * jnp.cos(q),
                             name="link") for m in masses]
'''

USER_ARMS_TOML = """
[game]
factory = "nashseek.games:mixed_order_market"

[law]
name = "filter"
gains = { k1 = 4.0, k2 = 40.0 }
input_map = "computed_torque"

[run]
t1 = 2.0
x0 = [0.5, 0.2, -0.3, 0.1]
samples = 5

[plants]
factory = "user_arms:links"
"""


def test_a_users_own_arms_come_through_the_toml_plant_factory(tmp_path):
    import importlib.util

    from nashseek.experiments import config

    (tmp_path / "user_arms.py").write_text(USER_ARMS)
    (tmp_path / "exp.toml").write_text(USER_ARMS_TOML)
    (record,) = config.run(config.load(tmp_path / "exp.toml")).runs
    spec = importlib.util.spec_from_file_location("user_arms_here", tmp_path / "user_arms.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    law = ns.computed_torque(ns.filter_based(k1=4.0, k2=40.0))
    direct = ns.simulate(ns.games.mixed_order_market(), law, [0.5, 0.2, -0.3, 0.1], 2.0,
                         n_points=5, plants=module.links())  # fmt: skip
    np.testing.assert_allclose(record.x, direct.x, rtol=1e-9, atol=1e-12)
    assert record.result is None or record.result.stats["plants"] == ["link"] * 4
