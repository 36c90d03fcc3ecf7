"""Variants are subclasses, abilities are abstract classes checked with isinstance.

Each user-facing constructor that takes a ``kind`` (or ``self_estimate``) builds
the subclass it names; each optional ability of a law part is a class, and a part
written against the 0.2 API (an override on the plain base) still works, with a
DeprecationWarning.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import _cases
import _reference as ref
import nashseek as ns
from nashseek.errors import GraphError, InputError, NumericalError
from nashseek.laws import (
    AbstractGradientInformation,
    AbstractLinearGradientInformation,
    AbstractSampledGradientInformation,
    AbstractSampledVelocityEstimate,
    AbstractStructuredVelocityEstimate,
    AbstractVelocityEstimate,
    ConsensusEstimate,
    FullInformation,
    HighPassFilter,
    MeasuredSelfConsensus,
    MeasuredVelocity,
    Observer,
)

PAPER = _cases.game("paper")
QUARTIC = ns.Game([lambda x: x[0] ** 4 / 4 + x[0] ** 2 / 2], dims=[1])


# ---------------------------------------------------------------------------
# saturation
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kind, cls, want",
    [("clip", ns.ClipSaturation, np.clip), ("tanh", ns.TanhSaturation, None)],
)
def test_saturation_kind_builds_its_subclass(kind, cls, want):
    u = jnp.array([-3.0, -0.2, 0.0, 0.4, 2.5])
    for made in (ns.Saturation(0.5, kind=kind), ns.saturation(0.5, kind), cls(0.5)):
        assert type(made) is cls and isinstance(made, ns.Saturation) and made.kind == kind
        expected = np.clip(u, -0.5, 0.5) if want is not None else 0.5 * np.tanh(u / 0.5)
        np.testing.assert_allclose(made(0.0, u), expected, rtol=0, atol=1e-15)
    assert type(ns.Saturation(1.0)) is ns.ClipSaturation  # the default kind
    with pytest.raises(InputError, match="kind must be one of 'clip', 'tanh'"):
        ns.Saturation(1.0, kind="soft")
    assert type(cls(1.0, kind=kind)) is cls
    other = "tanh" if kind == "clip" else "clip"
    with pytest.raises(InputError, match=f"{cls.__name__} has kind='{kind}', got kind='{other}'"):
        cls(1.0, kind=other)


def test_the_actuator_checks_itself_for_one_loop():
    with pytest.raises(InputError, match="actuator: bound of ClipSaturation must be a single"):
        ns.closed_loop(PAPER, _cases.make_law("observer"), actuator=ns.saturation(np.ones(10)))

    class Gain(ns.AbstractActuator):
        gain: jax.Array
        is_linear = True

        def __call__(self, t, u):
            return self.gain * u

    with pytest.raises(InputError, match="actuator: gain of Gain must be a single number"):
        ns.closed_loop(PAPER, _cases.make_law("observer"), actuator=Gain(jnp.ones(10)))
    assert ns.closed_loop(PAPER, _cases.make_law("observer"), actuator=Gain(2.0)).actuator.gain

    class Picky(Gain):
        def check(self):
            raise InputError("actuator: picky")

    with pytest.raises(InputError, match="picky"):
        ns.closed_loop(PAPER, _cases.make_law("observer"), actuator=Picky(2.0))


# ---------------------------------------------------------------------------
# measurement noise
# ---------------------------------------------------------------------------
def test_noise_kind_builds_its_subclass():
    auto = ns.MeasurementNoise(0.1, 0.2, tau=0.05)
    white = ns.MeasurementNoise(0.1, 0.2, tau=0.05, kind="white")
    coloured = ns.MeasurementNoise(0.1, 0.2, tau=0.05, kind="coloured")
    assert type(auto) is ns.MeasurementNoise and auto.kind == "auto"
    assert type(white) is ns.WhiteNoise and white.kind == white.noise_kind == "white"
    assert type(coloured) is ns.ColouredNoise
    assert coloured.kind == coloured.noise_kind == "coloured"
    assert all(isinstance(m, ns.MeasurementNoise) for m in (white, coloured))
    assert type(ns.WhiteNoise(0.1)) is ns.WhiteNoise
    for m in (white, coloured):
        assert (float(m.sigma_x), float(m.sigma_v), float(m.tau)) == (0.1, 0.2, 0.05)
    assert type(white.with_kind("coloured")) is ns.ColouredNoise
    assert type(coloured.with_kind("auto")) is ns.MeasurementNoise
    assert type(ns.WhiteNoise(0.1, kind="white")) is ns.WhiteNoise
    with pytest.raises(InputError, match="WhiteNoise has kind='white', got kind='coloured'"):
        ns.WhiteNoise(0.1, kind="coloured")


def test_each_noise_class_enters_its_own_way():
    x, v, dw = jnp.array([1.0, 2.0]), jnp.array([3.0, 4.0]), jnp.array([1.0, 2.0, 3.0, 4.0])
    white = ns.WhiteNoise(0.5, 0.25)
    assert white.init(x, v) == {} and white(0.0, {}, x, v) == (x, v)
    dx, dv = white.offsets(dw)
    np.testing.assert_array_equal(dx, [0.5, 1.0])
    np.testing.assert_array_equal(dv, [0.75, 1.0])
    assert white.state_diffusion({}, dw) == {} and white.rhs(0.0, {}, x, v) == {}
    coloured = ns.ColouredNoise(0.5, 0.25, tau=0.1)
    state = coloured.init(x, v)
    assert sorted(state) == ["noise_v", "noise_x"] and coloured.offsets(dw) is None
    state = {"noise_x": jnp.array([0.1, 0.2]), "noise_v": jnp.array([0.3, 0.4])}
    mx, mv = coloured(0.0, state, x, v)
    np.testing.assert_allclose(mx, [1.1, 2.2])
    np.testing.assert_allclose(mv, [3.3, 4.4])
    np.testing.assert_allclose(coloured.rhs(0.0, state, x, v)["noise_x"], [-1.0, -2.0])
    kick = coloured.state_diffusion(state, dw)
    np.testing.assert_allclose(kick["noise_x"], [5.0, 10.0])
    np.testing.assert_allclose(kick["noise_v"], [7.5, 10.0])
    with pytest.raises(InputError, match="is a request, not a model"):
        ns.MeasurementNoise(0.1)(0.0, {}, x, v)


def test_closed_loop_runs_what_the_measurement_resolves_to():
    law = _cases.make_law("observer")
    auto = ns.MeasurementNoise(0.1)
    assert type(auto.resolve(PAPER, law, ns.IdealActuator())) is ns.WhiteNoise
    assert type(auto.resolve(QUARTIC, law, ns.IdealActuator())) is ns.ColouredNoise
    assert type(auto.resolve(PAPER, law, ns.saturation(1.0))) is ns.ColouredNoise
    coloured = ns.ColouredNoise(0.1)
    assert coloured.resolve(QUARTIC, law, ns.saturation(1.0)) is coloured
    with pytest.raises(InputError, match="kind='white' is not defined here"):
        ns.WhiteNoise(0.1).resolve(QUARTIC, law, ns.IdealActuator())
    exact = ns.ExactMeasurement()
    assert exact.resolve(PAPER, law, ns.IdealActuator()) is exact

    class Delegating(ns.ExactMeasurement):
        def resolve(self, game, law, actuator):
            return ns.ColouredNoise(0.01, tau=0.2)

    loop = ns.closed_loop(PAPER, law, measurement=Delegating())
    assert type(loop.measurement) is ns.ColouredNoise and loop.noise_kind == "coloured"


# ---------------------------------------------------------------------------
# the consensus's self estimate
# ---------------------------------------------------------------------------
def test_self_estimate_builds_its_subclass():
    plain = ConsensusEstimate(2.0, label="k4")
    measured = ConsensusEstimate(2.0, label="k4", self_estimate="measured")
    assert type(plain) is ConsensusEstimate and plain.self_estimate == "consensus"
    assert type(measured) is MeasuredSelfConsensus and measured.self_estimate == "measured"
    assert isinstance(measured, ConsensusEstimate) and measured.gains() == {"k4": 2.0}
    assert not plain.anchors_own_estimate and measured.anchors_own_estimate
    assert FullInformation.anchors_own_estimate
    law = ns.distributed_observer_based(k1=1, k2=2, k3=3, k4=4, self_estimate="measured")
    assert type(law.gradient_info) is MeasuredSelfConsensus
    assert type(ns.distributed_filter_based(k1=1, k2=2, k3=3).gradient_info) is ConsensusEstimate
    assert type(MeasuredSelfConsensus(1.0, label="k3", self_estimate="measured")) is (
        MeasuredSelfConsensus
    )
    with pytest.raises(InputError, match="MeasuredSelfConsensus has self_estimate='measured'"):
        MeasuredSelfConsensus(1.0, self_estimate="consensus")
    with pytest.raises(InputError, match="self_estimate must be 'consensus' or 'measured'"):
        ConsensusEstimate(1.0, self_estimate="own")


def test_measured_self_replaces_each_players_own_block_only():
    game = ns.QuadraticGame(np.eye(5), np.zeros(5), dims=[2, 3])
    z = jnp.arange(10.0).reshape(2, 5)
    x = -jnp.arange(1.0, 6.0)
    np.testing.assert_array_equal(ConsensusEstimate(1.0).points(z, x, game), z)
    want = np.array([[-1.0, -2.0, 2.0, 3.0, 4.0], [5.0, 6.0, -3.0, -4.0, -5.0]])
    np.testing.assert_array_equal(MeasuredSelfConsensus(1.0).points(z, x, game), want)
    assert ConsensusEstimate(1.0).reads_measurement_affinely(QUARTIC)
    assert not MeasuredSelfConsensus(1.0).reads_measurement_affinely(QUARTIC)
    assert MeasuredSelfConsensus(1.0).reads_measurement_affinely(game)


def test_the_single_player_check_asks_the_part():
    one = ns.Graph.from_adjacency(np.zeros((1, 1)))
    with pytest.raises(GraphError, match="never anchors a player's estimate"):
        ns.closed_loop(QUARTIC, ns.distributed_filter_based(k1=1, k2=2, k3=3), one)

    class Anchored(ConsensusEstimate):
        anchors_own_estimate = True  # (claims to; the check believes the part)

    law = ns.SeekingLaw(1.0, Anchored(3.0, label="k3"), HighPassFilter(2.0), name="anchored")
    assert ns.closed_loop(QUARTIC, law, one).graph.n_players == 1
    measured = ns.distributed_filter_based(k1=1, k2=2, k3=3, self_estimate="measured")
    assert ns.closed_loop(QUARTIC, measured, one).graph.n_players == 1


# ---------------------------------------------------------------------------
# the indexed game
# ---------------------------------------------------------------------------
def test_from_indexed_cost_builds_an_indexed_game(rng):
    weights = jnp.array([1.0, 2.0, 3.0])

    def cost(i, x):
        return weights[i] * (x[i] - 1.0) ** 2 + 0.1 * x[i] * jnp.sum(x)

    indexed = ns.Game.from_indexed_cost(cost, dims=[1, 1, 1])
    listed = ns.Game([lambda x, i=i: cost(i, x) for i in range(3)], dims=[1, 1, 1])
    assert type(indexed) is ns.IndexedGame and isinstance(indexed, ns.Game)
    assert indexed.indexed_cost is cost and listed.indexed_cost is None
    assert type(ns.IndexedGame(cost, [1, 1, 1])) is ns.IndexedGame
    Z = jnp.asarray(rng.normal(size=(3, 3)))

    # each game's methods compiled as one program (eagerly, autodiff of the indexed cost
    # dispatches, and compiles, each of its many small operations apart)
    @jax.jit
    def evaluate(game, Z):
        return game.player_gradients(Z), game.own_gradients([2, 0], Z[:2]), game.cost(1, Z[0])

    (pg_i, own_i, cost_i), (pg_l, own_l, cost_l) = evaluate(indexed, Z), evaluate(listed, Z)
    np.testing.assert_allclose(pg_i, pg_l, rtol=0, atol=1e-15)
    np.testing.assert_allclose(own_i, own_l, atol=1e-15)
    # (two programs: XLA may order the sum differently, to the last bit on some releases)
    np.testing.assert_allclose(float(cost_i), float(cost_l), rtol=1e-15)
    with pytest.raises(InputError, match="cost must be callable"):
        ns.IndexedGame(3, [1])


# ---------------------------------------------------------------------------
# abilities
# ---------------------------------------------------------------------------
def test_the_built_in_parts_declare_their_abilities():
    consensus = ConsensusEstimate(1.0)
    assert isinstance(consensus, AbstractLinearGradientInformation)
    assert isinstance(consensus, AbstractSampledGradientInformation)
    assert not isinstance(FullInformation(), AbstractLinearGradientInformation)
    for part in (Observer(1.0, 2.0), HighPassFilter(1.0)):
        assert isinstance(part, AbstractStructuredVelocityEstimate)
        assert isinstance(part, AbstractSampledVelocityEstimate)
    assert isinstance(MeasuredVelocity(), AbstractStructuredVelocityEstimate)
    assert not isinstance(MeasuredVelocity(), AbstractSampledVelocityEstimate)  # stateless
    with pytest.raises(TypeError):
        type("Incomplete", (AbstractLinearGradientInformation,), {
            "gradient": lambda self, t, s, x, g: x})()  # fmt: skip


def test_the_consensus_says_how_stiff_it_is():
    graph = ns.Graph.from_adjacency(np.array([[0, 1.0, 2.0], [1.0, 0, 0], [2.0, 0, 0]]))
    part = ConsensusEstimate(5.0)
    # k (2 d_max + a_max) = 5 (2·3 + 2)
    assert part.stiffness(None, graph.operator()) == 40.0


class _Unstiff(ConsensusEstimate):
    def stiffness(self, game, graph):
        return None


class _Stiff(ConsensusEstimate):
    def stiffness(self, game, graph):
        return 1e9


def test_choose_solver_asks_the_part_for_its_stiffness():
    game = ns.games.Cournot.random(20, seed=0)
    graph = ns.Graph.ring(20)
    for part, want in ((_Stiff(0.1, label="k3"), ns.IMEX), (_Unstiff(1e6, label="k3"), None)):
        law = ns.SeekingLaw(1.0, part, HighPassFilter(6.0), name="custom")
        chosen, why = ns.choose_solver(ns.closed_loop(game, law, graph), 0.0, 10.0, "state")
        if want is None:
            assert not isinstance(chosen, ns.IMEX) and "gives no stiffness" in why
        else:
            assert isinstance(chosen, want) and "IMEX" in why
    plain = ns.SeekingLaw(1.0, ConsensusEstimate(0.1, label="k3"), HighPassFilter(6.0))
    chosen, why = ns.choose_solver(ns.closed_loop(game, plain, graph), 0.0, 10.0, "state")
    assert not isinstance(chosen, ns.IMEX) and "explicit steps" in why


class _Hold(AbstractVelocityEstimate):
    """ŵ = 0 with a state that never moves and no sampled-data form of its own."""

    state_names = ("held",)

    def init(self, x0, v0):
        return {"held": jnp.zeros_like(x0)}

    def output(self, t, state, x, v):
        return jnp.zeros_like(x)

    def rhs(self, t, state, x, v, u):
        return {"held": jnp.zeros_like(x)}


def test_sampled_data_control_runs_a_stateful_part_without_a_sampled_form():
    # (this was refused before the default sampled-data form: nashseek.laws._held)
    law = ns.SeekingLaw(2.0, FullInformation(), _Hold(), name="hold")
    sampled = ns.simulate(QUARTIC, law, [1.0], 1.0, sample_period=0.1, n_points=3)
    assert sampled.x.shape == (3, 1) and np.all(np.isfinite(sampled.x))
    # u = -2 P(x) held over each period: the plant's exact step, period by period
    x, v = 1.0, 0.0
    for _ in range(10):
        u = -2.0 * (x**3 + x)
        x, v = x + 0.1 * v + 0.005 * u, v + 0.1 * u
    np.testing.assert_allclose(sampled.x[-1, 0], x, rtol=1e-12)
    # the analysis runs it too, and finds what is true: with ŵ = 0 nothing damps the loop
    with pytest.raises(NumericalError, match="continuous closed loop is not stable"):
        ns.analysis.max_sample_period(QUARTIC, law)


# ---------------------------------------------------------------------------
# the 0.2 form of the abilities: adopted, with a DeprecationWarning
# ---------------------------------------------------------------------------
def _define_old_consensus():
    class OldConsensus(AbstractGradientInformation):
        """The consensus written against the 0.2 API (overrides on the plain base)."""

        inner: ConsensusEstimate
        requires_graph = True
        state_names = ("z",)
        anchors_own_estimate = False

        def init(self, x0, game):
            return self.inner.init(x0, game)

        def gradient(self, t, state, x, game):
            return self.inner.gradient(t, state, x, game)

        def rhs(self, t, state, x, game, graph):
            return self.inner.rhs(t, state, x, game, graph)

        def linear_factors(self, game, graph):
            return self.inner.linear_factors(game, graph)

        def linear_rhs(self, factors, state, x, game):
            return self.inner.linear_rhs(factors, state, x, game)

        def linear_solve(self, factors, sigma, state, x, game, factored=None):
            return self.inner.linear_solve(factors, sigma, state, x, game, factored)

        def sampled_step(self, state, x, game, graph, dt):
            return self.inner.sampled_step(state, x, game, graph, dt)

    return OldConsensus


def test_an_old_linear_and_sampled_gradient_part_is_adopted_with_a_warning():
    with pytest.warns(DeprecationWarning, match="subclass nashseek.laws.Abstract") as caught:
        OldConsensus = _define_old_consensus()
    messages = sorted(str(w.message).split(":")[0] for w in caught)
    assert messages == [
        "OldConsensus overrides linear_factors on a plain AbstractGradientInformation",
        "OldConsensus overrides sampled_step on a plain AbstractGradientInformation",
    ]
    assert all(w.filename == __file__ for w in caught)  # points at the class statement
    part = OldConsensus(ConsensusEstimate(200.0, label="k3"))
    assert isinstance(part, AbstractLinearGradientInformation)
    assert isinstance(part, AbstractSampledGradientInformation)
    assert part.linear_factor(None, 0.5) is None and part.stiffness(None, None) is None

    class Derived(OldConsensus):  # inherits the adoption, no second warning
        pass

    assert isinstance(Derived(ConsensusEstimate(1.0)), AbstractLinearGradientInformation)


@pytest.mark.slow  # four compiled runs, two of them IMEX; the fast test above checks the
# adoption that routes the part to the IMEX split and to sampled-data control (isinstance)
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_the_adopted_old_part_runs_like_the_built_in_one():
    """The adopted 0.2 consensus runs as before: under the IMEX solver (its linear split)
    and under sampled-data control (its ``sampled_step``), equal to the built-in part's.

    The IMEX runs use the 3rd-order method (its program compiles in about half the time
    of the default 5th-order one; both call the part's linear split the same way) at the
    default tolerances: the two runs take the same steps, so they agree to rounding
    (1e-14). Runs that took other steps differ far more than the 1e-10 asserted (measured:
    2e-9 between this method and the 4th-order one, or Tsit5).
    """
    with pytest.warns(DeprecationWarning):
        OldConsensus = _define_old_consensus()
    graph = _cases.graph("ring", 5)
    old = ns.SeekingLaw(4.0, OldConsensus(ConsensusEstimate(200.0, label="k3")),
                        HighPassFilter(40.0), name="old")  # fmt: skip
    new = _cases.make_law("distributed_filter")
    kw = dict(graph=graph, n_points=5, solver=ns.IMEX(method_order=3))
    imex_old = ns.simulate(PAPER, old, ref.PAPER_X0, 1.0, **kw)
    imex_new = ns.simulate(PAPER, new, ref.PAPER_X0, 1.0, **kw)
    assert imex_old.stats["solver"] == imex_new.stats["solver"] == "IMEX"
    # (the old part computes its explicit rest generically, rhs - J s: rounding apart)
    np.testing.assert_allclose(imex_old.x, imex_new.x, rtol=0, atol=1e-10)
    held_old = ns.simulate(PAPER, old, ref.PAPER_X0, 1.0, graph=graph, sample_period=0.01)
    held_new = ns.simulate(PAPER, new, ref.PAPER_X0, 1.0, graph=graph, sample_period=0.01)
    np.testing.assert_allclose(held_old.x, held_new.x, rtol=0, atol=1e-13)


def test_an_old_structured_velocity_estimate_is_adopted_with_a_warning():
    with pytest.warns(DeprecationWarning, match="characteristic_polynomials on a plain"):

        class OldMeasured(AbstractVelocityEstimate):
            uses_velocity = True

            def output(self, t, state, x, v):
                return v

            def characteristic_polynomials(self, k1, mus, n):
                return MeasuredVelocity().characteristic_polynomials(k1, mus, n)

    assert isinstance(OldMeasured(), AbstractStructuredVelocityEstimate)
    old = ns.SeekingLaw(3.0, FullInformation(), OldMeasured(), name="old")
    assert old.has_structured_spectrum
    mus = np.array([1.0, 2.5])
    np.testing.assert_allclose(
        old.structured_spectrum(mus), ns.velocity_feedback(k1=3.0).structured_spectrum(mus)
    )


def test_a_part_of_the_new_form_defines_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")

        class Structured(AbstractStructuredVelocityEstimate):
            def output(self, t, state, x, v):
                return v

            def characteristic_polynomials(self, k1, mus, n):
                return MeasuredVelocity().characteristic_polynomials(k1, mus, n)

        class Plain(AbstractVelocityEstimate):
            def output(self, t, state, x, v):
                return v

    law = ns.SeekingLaw(3.0, FullInformation(), Structured(), name="new")
    assert law.has_structured_spectrum
    assert not ns.SeekingLaw(3.0, FullInformation(), Plain(), name="plain").has_structured_spectrum


# ---------------------------------------------------------------------------
# the anchoring weights, built once per loop
# ---------------------------------------------------------------------------
def test_the_anchor_pattern_gives_the_dense_anchor_weights_exactly(rng):
    A = np.array([[0, 1.5, 0, 0.2], [1.5, 0, 2.0, 0], [0, 2.0, 0, 0.7], [0.2, 0, 0.7, 0]])
    graph = ns.Graph.from_adjacency(A)
    for owner in (np.arange(4), np.array([0, 0, 1, 2, 2, 2, 3]), np.array([3, 1, 0, 2, 1])):
        op = graph.operator(owner=owner)
        assert op.anchor is not None and op.anchor.owner == tuple(owner)
        got = np.asarray(op.anchor_weights(owner))
        np.testing.assert_array_equal(got, A[:, owner])
        D = jnp.asarray(rng.normal(size=(4, owner.size)))
        np.testing.assert_array_equal(op.anchor_apply(owner, D), A[:, owner] * np.asarray(D))
        np.testing.assert_array_equal(
            graph.operator().anchor_apply(owner, D), A[:, owner] * np.asarray(D)
        )
        # new weights on the same edges: the anchors follow them
        w = jnp.asarray(rng.uniform(0.5, 2.0, op.weights.shape))
        edges = dict(senders=op.senders, receivers=op.receivers, n_players=op.n_players)
        moved = ns.GraphOperator(weights=w, anchor=op.anchor, **edges)
        plain = ns.GraphOperator(weights=w, **edges)
        np.testing.assert_array_equal(moved.anchor_weights(owner), plain.anchor_weights(owner))
    # another owner map than the pattern's: the dense path
    np.testing.assert_array_equal(op.anchor_weights(np.arange(4)), A)


def test_the_loop_builds_the_anchor_pattern_and_never_the_dense_adjacency():
    game = ns.QuadraticGame(np.eye(12) * 3.0, np.ones(12), dims=[3] * 4)
    loop = ns.closed_loop(game, _cases.make_law("distributed_filter"), ns.Graph.ring(4))
    assert loop.graph.anchor.owner == tuple(game.owner)
    s = loop.initial_state(np.ones(12))
    jaxpr = jax.make_jaxpr(lambda s: loop(0.0, s))(s)
    shapes = {tuple(v.aval.shape) for eqn in jaxpr.eqns for v in eqn.outvars}
    assert (4, 12) in shapes and (4, 4) not in shapes  # z, and no N × N adjacency
    schedule = ns.GraphSchedule.periodic([ns.Graph.path(4), ns.Graph.ring(4)], 0.5)
    switching = ns.closed_loop(game, loop.law, schedule, horizon=2.0).graph
    assert switching.anchor.owner == tuple(game.owner)
    for t in (0.2, 0.7):
        np.testing.assert_array_equal(
            switching.at(t).anchor_weights(game.owner),
            schedule.graph_at(t).adjacency[:, game.owner],
        )


def test_bad_owner_maps_are_refused():
    graph = ns.Graph.ring(3)
    with pytest.raises(InputError, match=r"owner must name players in \[0, 3\)"):
        graph.operator(owner=[0, 1, 3])
    with pytest.raises(InputError, match="owner must be a non-empty 1-D array"):
        graph.operator(owner=[[0, 1]])
    with pytest.raises(InputError, match="owner must be a non-empty 1-D array"):
        ns.GraphSchedule.periodic([graph], 1.0).operator(2.0, owner=[0.5, 1.0])
