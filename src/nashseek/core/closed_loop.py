"""The closed loop: the plant (eq. d1), what the law sees, the law, the actuator.

:class:`ClosedLoop` is the one place where the parts meet. Per evaluation at
time ``t`` and state ``s``:

1. the measurement model gives the measured ``(x_m, v_m)`` of the plant's ``(x, v)``;
2. the law commands ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` from the measured signals
   and its parts' states (with the graph in force at ``t``);
3. the actuator model turns ``u`` into the applied input ``u_a``;
4. the plant moves (``x' = v``, ``v' = u_a``; ``x' = u_a`` for a first-order player,
   whose command has no velocity term), and each part's state evolves (the observer
   integrates ``u_a``).

It is a pure JAX vector field of the named :class:`~nashseek.laws.State`,
an :class:`equinox.Module` whose numbers (gains, game parameters, graph
weights) are leaves; :func:`~nashseek.solve`, :func:`~nashseek.simulate` and
the analysis all use it.
"""

from __future__ import annotations

from typing import Any, cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import renamed
from ..domain.equilibrium import nash_equilibrium
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..domain.topology import AbstractTopology, GraphOperator
from ..errors import GraphError, InputError
from ..laws._base import AbstractLinearGradientInformation
from ..laws._binding import AbstractBindingGradientInformation
from ..laws._held import broadcast_rows
from ..laws._law import SeekingLaw
from ..models.actuator import AbstractActuator, IdealActuator
from ..models.measurement import AbstractMeasurement, ExactMeasurement
from ..models.network import AbstractNetwork, PerfectNetwork
from ..models.plant import AbstractPlant, player_plants
from ..models.schedule import GraphSchedule
from ._auto_gains import choose_auto_gains
from ._loop_checks import _check_game_and_law, _check_init, _check_schedule, _input_map_for, _model
from .imex import AbstractLinearSplit
from .loop import AbstractLoop
from .state import State, zeros_like_dict

__all__ = ["ClosedLoop", "LinearSplit", "closed_loop"]


@eqx.filter_jit
def _traced_once(loop: ClosedLoop, t: Any, s: State) -> State:
    """The field, behind a jit: a solver evaluates it at several stages of a step, and
    each evaluation with the same shapes reuses the one trace (an inner jit is inlined
    by XLA, so the compiled program computes the same)."""
    return loop._field(t, s, None)


class ClosedLoop(AbstractLoop):
    """Vector field of a game, a seeking law, a graph and the signal models.

    Build it with :func:`closed_loop`, which validates the combination.
    """

    game: AbstractGame
    law: SeekingLaw
    graph: AbstractTopology | None
    measurement: AbstractMeasurement
    actuator: AbstractActuator
    plant: AbstractPlant
    network: AbstractNetwork = PerfectNetwork()

    # -- the vector field ------------------------------------------------
    def measure(self, t: Any, s: State) -> tuple[jax.Array, jax.Array]:
        """The measured ``(x, v)`` that the law sees."""
        return self.measurement(t, s.measurement, s.x, s.v)

    def _command(self, t: Any, s: State, xm: jax.Array, vm: jax.Array) -> jax.Array:
        """The law's command from the measured signals, with the plant's velocity weight."""
        w = self.plant.velocity_weight(self.game.n)  # (None: second order everywhere)
        return self.law.command(t, s.gradient, s.velocity, xm, vm, self.game, velocity_weight=w)

    def _plant_input(self, t: Any, s: State, xm: jax.Array, vm: jax.Array, u: jax.Array):
        """What the plant receives for the applied command ``u``: the law's input map of the
        measured position and its velocity estimate (``u`` itself by default)."""
        input_map = self.law.input_map
        if input_map.is_direct:
            return u
        w_hat = self.law.velocity_estimate.output(t, s.velocity, xm, vm)
        return input_map(t, xm, w_hat, u, self.plant)

    def control(self, t: Any, s: State) -> jax.Array:
        """The commanded input ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` (eqs. d2, eq1, dd2, Y1)."""
        xm, vm = self.measure(t, s)
        return self._command(t, s, xm, vm)

    def __call__(self, t: Any, s: State, args: Any = None) -> State:
        return _traced_once(self, t, s)

    def _field(
        self,
        t: Any,
        s: State,
        offset: tuple[jax.Array, jax.Array] | None,
        factors: Any = None,
    ) -> State:
        """The vector field with ``offset = (δx, δv)`` added to the measurement;
        with ``factors``, less the stiff linear part (see :class:`LinearSplit`)."""
        graph = None if self.graph is None else self.graph.at(t)
        xm, vm = self.measure(t, s)
        if offset is not None:
            xm, vm = xm + offset[0], vm + offset[1]
        u = self._command(t, s, xm, vm)
        u_applied = self.actuator(t, u)
        dx, dv = self.plant(t, s.x, s.v, self._plant_input(t, s, xm, vm, u_applied))
        part = self.law.gradient_info
        if factors is None:
            gradient = part.rhs(t, s.gradient, xm, self.game, graph)
        else:  # (a LinearSplit's loop: the part is linear)
            linear = cast(AbstractLinearGradientInformation, part)
            gradient = linear.explicit_rhs(factors, t, s.gradient, xm, s.x, self.game, graph)
        return State(
            x=dx,
            v=dv,
            gradient=gradient,
            velocity=self.law.velocity_estimate.rhs(t, s.velocity, xm, vm, u_applied),
            measurement=self.measurement.rhs(t, s.measurement, s.x, s.v),
            hold=zeros_like_dict(s.hold),
            network=zeros_like_dict(s.network),
        )

    # -- measurement noise -------------------------------------------------
    @property
    def noise_kind(self) -> str:
        """``"none"``, ``"white"`` or ``"coloured"``: how the measurement is noisy."""
        return self.measurement.noise_kind

    def brownian_dim(self) -> int:
        """Entries of the Brownian motion driving the loop (0: an ODE)."""
        return self.measurement.brownian_dim(self.game.n)

    def diffusion(self, t: Any, s: State, dw: jax.Array) -> State:
        """``G(t, s) dW``: how a Brownian increment moves the state.

        White offsets of the measurement act through the exact derivative of
        the vector field with respect to the measured signals (the loop reads
        them affinely, so this is the whole effect); a coloured-noise model's
        own state takes its kick directly. The noise is additive: ``G`` does
        not depend on ``s``.
        """
        zero = jax.tree_util.tree_map(jnp.zeros_like, s)
        offsets = self.measurement.offsets(dw)
        if offsets is None:
            out = zero
        else:
            null = (jnp.zeros_like(s.x), jnp.zeros_like(s.v))
            out = jax.jvp(lambda o: self._field(t, s, o), (null,), (offsets,))[1]
        return out._replace(
            measurement=self.measurement.state_diffusion(s.measurement, dw),
            hold=zero.hold,
            network=zero.network,
        )

    def reads_measurement_affinely(self) -> bool:
        """Whether the field is affine in the measured ``(x, v)``: the gradient
        part reads it affinely and the actuator is linear (the velocity
        estimates are linear filters)."""
        linear = self.actuator.is_linear and self.law.input_map.is_direct
        return linear and self.law.gradient_info.reads_measurement_affinely(self.game)

    def signals(self, t: Any, s: State) -> dict[str, jax.Array]:
        """Derived signals recorded alongside the state.

        ``u`` (commanded), ``u_applied`` (after the actuator), ``w_hat`` (the
        velocity estimate fed back) and each part's own signals (the filter
        output ``y``, the consensus error ``max_i ‖z_i - x‖``).
        """
        xm, vm = self.measure(t, s)
        u = self._command(t, s, xm, vm)
        ve = self.law.velocity_estimate
        u_applied = self.actuator(t, u)
        torque = {} if self.law.input_map.is_direct else {
            "plant_input": self._plant_input(t, s, xm, vm, u_applied)}  # fmt: skip
        return {
            "u": u,
            "u_applied": u_applied,
            **torque,
            "w_hat": ve.output(t, s.velocity, xm, vm),
            **ve.signals(t, s.velocity, xm, vm),
            **self.law.gradient_info.signals(t, s.gradient, s.x),
        }

    def sampled_step(self, t: Any, s: State, dt: Any) -> State:
        """Sampled-data control: the state ``dt`` after a sample taken at ``t``.

        At the sample each player measures its position, computes
        ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` from its estimator states and holds the
        applied input; then every part advances its own states with its outside
        inputs held (the sampled positions, the held input, the neighbours' last
        estimates): by its exact zero-order-hold step, or by the default form of
        :meth:`~nashseek.laws.AbstractGradientInformation.held_step`; and the plant
        by its exact step. ``hold["u"]`` is the
        commanded input, held.
        """
        graph = None if self.graph is None else self.graph.at(t)
        xm, vm = self.measure(t, s)
        # the network part says what each player holds of its neighbours at this sample
        graph, network = self.network.exchange(
            t, xm, broadcast_rows(self.law.gradient_info, s.gradient), s.network, graph
        )
        u = self._command(t, s, xm, vm)
        u_applied = self.actuator(t, u)
        x, v = self.plant.held_step(t, s.x, s.v, self._plant_input(t, s, xm, vm, u_applied), dt)
        return State(
            x=x,
            v=v,
            gradient=self.law.gradient_info.held_step(t, s.gradient, xm, self.game, graph, dt),
            velocity=self.law.velocity_estimate.held_step(t, s.velocity, xm, vm, u_applied, dt),
            measurement=s.measurement,
            hold={"u": u},
            network=network,
        )

    def record(self, s: State) -> jax.Array | None:
        """What the sampled path keeps per period: the network part's record (the
        players who broadcast at the sample), or None."""
        return self.network.record(s.network)

    def jump_times(self) -> jax.Array | None:
        """Times at which the right-hand side jumps (the solver steps on them)."""
        return None if self.graph is None else self.graph.jump_times()

    def kinks(self, t: Any, s: State) -> jax.Array | None:
        """The actuator's switching functions of the commanded input (None: smooth)."""
        return self.actuator.kinks(t, self.control(t, s))

    # -- the stiff linear part (for the structured IMEX solver) -------------
    def linear_split(self) -> LinearSplit | None:
        """The law's stiff linear part with its factored solve, or None.

        Available where the gradient part has one (an
        :class:`~nashseek.laws.AbstractLinearGradientInformation`) on a fixed
        graph: the consensus of the distributed laws. Computed with NumPy (call
        it outside ``jit``).
        """
        part = self.law.gradient_info
        if not isinstance(self.graph, GraphOperator) or not isinstance(
            part, AbstractLinearGradientInformation
        ):
            return None
        factors = part.linear_factors(self.game, self.graph)
        return None if factors is None else LinearSplit(self, factors)

    def imex_obstacle(self, coordinates: str) -> str | None:
        """Why the :class:`~nashseek.IMEX` solver cannot run this loop, or None (shared by
        :func:`~nashseek.solve` and the automatic choice of :func:`~nashseek.simulate`)."""
        if coordinates != "state":
            return "solver='imex' integrates in state coordinates: use coordinates='state'"
        if self.brownian_dim() > 0:
            return (
                "solver='imex' is for deterministic runs; a noisy run needs an SDE solver "
                "(default ShARK)"
            )
        if not isinstance(self.graph, GraphOperator) or not _has_split(self):
            fixed = self.graph is None or isinstance(self.graph, GraphOperator)
            why = (
                "its gradient part declares no linear_factors" if fixed
                else "it runs on a switching schedule"
            )  # fmt: skip
            return (
                f"solver='imex' needs a law with a stiff linear part on a fixed graph (the "
                f"consensus of the distributed laws); the {self.law.kind} law has none here "
                f"({why}): use solver='tsit5' or an implicit solver such as 'kvaerno5'"
            )
        return None

    # -- error coordinates (for analysis) ----------------------------------
    def to_errors(self, s: State) -> State:
        """``(x, v, estimator errors)``: the linear change of coordinates used in
        the paper's proofs (``x̃ = x̄ - x``, ``ṽ = v̄ - v``, ``ȳ = y - v``,
        ``z - 1 ⊗ x``). Being linear, it maps states and their derivatives alike."""
        return s._replace(
            gradient=self.law.gradient_info.to_errors(s.gradient, s.x),
            velocity=self.law.velocity_estimate.to_errors(s.velocity, s.x, s.v),
        )

    def from_errors(self, e: State) -> State:
        """Inverse of :meth:`to_errors`."""
        return e._replace(
            gradient=self.law.gradient_info.from_errors(e.gradient, e.x),
            velocity=self.law.velocity_estimate.from_errors(e.velocity, e.x, e.v),
        )

    # -- states ----------------------------------------------------------
    def initial_state(self, x0: Any, v0: Any = None, init: dict | None = None) -> State:
        """The initial state: ``x0``, ``v0`` (zero by default) and zeros elsewhere.

        ``init`` overrides the initial value of any estimator state by name
        (``"xbar"``, ``"vbar"``, ``"xhat"``, ``"z"``). ``x0`` and ``v0`` may be
        traced (inside ``vmap``), so that a batch of initial states can be
        built in one call.
        """
        game = self.game
        x0 = jnp.asarray(game.check_action("x0", x0), dtype=jnp.float64)
        v0 = (
            jnp.zeros_like(x0)
            if v0 is None
            else jnp.asarray(game.check_action("v0", v0), dtype=jnp.float64)
        )
        grad_state = self.law.gradient_info.init(x0, game)
        vel_state = self.law.velocity_estimate.init(x0, v0)
        if init is not None and not isinstance(init, dict):
            raise InputError(
                "init must be a dict of estimator states by name, e.g. {'z': ...}, got "
                f"{type(init).__name__}"
            )
        init = dict(init or {})
        for part in (grad_state, vel_state):
            for name in list(part):
                if name in init:
                    part[name] = _check_init(name, init.pop(name), tuple(part[name].shape))
        if init:
            names = sorted(set(grad_state) | set(vel_state))
            raise InputError(
                f"init has unknown state name(s) {sorted(init)}; the {self.law.kind} law's "
                f"estimator states are {names or 'none'}"
            )
        return State(
            x=x0,
            v=v0,
            gradient=grad_state,
            velocity=vel_state,
            measurement=self.measurement.init(x0, v0),
            hold={},
            network=self.network.init(
                x0, broadcast_rows(self.law.gradient_info, grad_state), self.graph
            ),
        )

    def rest_actions(self) -> np.ndarray:
        """The actions at the loop's rest point: what the gradient part says
        (:meth:`~nashseek.laws.AbstractGradientInformation.rest_actions`, e.g. the
        generalized Nash equilibrium of a constrained law), else the Nash equilibrium."""
        x = self.law.gradient_info.rest_actions(self.game)
        return nash_equilibrium(self.game) if x is None else np.asarray(x, dtype=float)

    def rest_state(self, x_star: Any = None) -> State:
        """The rest point: at ``x_star`` (checked) or, when None, at :meth:`rest_actions`."""
        if x_star is None:
            x_star = self.rest_actions()
        else:
            x_star = self.game.check_action("x_star", x_star)
        return self.equilibrium_state(x_star)

    def frozen(self, rest: State) -> State:
        """Boolean masks, shaped like ``rest``, of the entries that are no coordinate of the
        local dynamics at the rest point: a velocity the plant does not have, a multiplier
        resting on ``λ = 0`` of a slack constraint. They do not move under small
        perturbations, so the analysis removes them (their rows of the Jacobian vanish and
        the remaining spectrum is exact)."""
        masks = jax.tree_util.tree_map(lambda a: np.zeros(np.shape(a), dtype=bool), rest)
        part = self.law.gradient_info.frozen(rest.gradient, rest.x, self.game)
        gradient = {
            name: np.asarray(part[name], dtype=bool).reshape(np.shape(value))
            if name in part
            else masks.gradient[name]
            for name, value in rest.gradient.items()
        }
        v = np.asarray(self.plant.frozen_velocity(rest.x, rest.v), dtype=bool)
        return masks._replace(v=v.reshape(np.shape(rest.v)), gradient=gradient)

    def equilibrium_state(self, x_star: Any) -> State:
        """The rest point: ``x = x*``, ``v = 0`` and estimators at their rest values."""
        x_star = jnp.asarray(x_star, dtype=jnp.float64)
        v = jnp.zeros_like(x_star)
        gradient = self.law.gradient_info.equilibrium(x_star, self.game)
        return State(
            x=x_star,
            v=v,
            gradient=gradient,
            velocity=self.law.velocity_estimate.equilibrium(x_star),
            measurement=self.measurement.init(x_star, v),
            hold={},
            network=self.network.init(
                x_star, broadcast_rows(self.law.gradient_info, gradient), self.graph
            ),
        )


class LinearSplit(AbstractLinearSplit):
    """The stiff linear part ``J`` of a loop's field, on named states.

    ``J`` acts on the gradient part's state (and reads ``x``); every other
    component of ``J s`` is zero, so ``(I - σ J) w = r`` leaves every other
    component of ``r`` as it is. The split ``f = (f - J s) + J s`` is exact
    whatever the factors: they decide only how stiff the explicit rest is.
    """

    loop: ClosedLoop
    factors: Any

    def explicit(self, terms: Any, t: Any, s: State, args: Any = None) -> State:
        """``f(t, s) - J s``, the part an IMEX method treats explicitly."""
        return self.loop._field(t, s, None, self.factors)

    def mv(self, s: State) -> State:
        """``J s``."""
        zero = jax.tree_util.tree_map(jnp.zeros_like, s)
        part = cast(AbstractLinearGradientInformation, self.loop.law.gradient_info)
        gradient = part.linear_rhs(self.factors, s.gradient, s.x, self.loop.game)
        return zero._replace(gradient=gradient)

    def factor(self, sigma: Any) -> Any:
        """What every solve with the same ``σ`` shares."""
        part = cast(AbstractLinearGradientInformation, self.loop.law.gradient_info)
        return part.linear_factor(self.factors, sigma)

    def solve(self, sigma: Any, r: State, factored: Any = None) -> State:
        """``w`` with ``(I - σ J) w = r``; ``factored`` is :meth:`factor` of ``σ``, or None."""
        part = cast(AbstractLinearGradientInformation, self.loop.law.gradient_info)
        return r._replace(
            gradient=part.linear_solve(
                self.factors, sigma, r.gradient, r.x, self.loop.game, factored
            )
        )


def _has_split(loop: ClosedLoop) -> bool:
    """Whether the gradient part has a stiff linear part (the ability class says so)."""
    return isinstance(loop.law.gradient_info, AbstractLinearGradientInformation)


def _bound(law: SeekingLaw, game: AbstractGame, graph: Any) -> SeekingLaw:
    """``law`` with a binding gradient part bound to the loop's concrete game and graph."""
    part = law.gradient_info
    if not isinstance(part, AbstractBindingGradientInformation):
        return law
    return eqx.tree_at(lambda lw: lw.gradient_info, law, part.bind(game, graph))


@renamed(strategy="law")
def closed_loop(
    game: AbstractGame,
    law: SeekingLaw,
    graph: Graph | GraphSchedule | None = None,
    *,
    measurement: AbstractMeasurement | None = None,
    actuator: AbstractActuator | None = None,
    horizon: float | None = None,
    network: AbstractNetwork | None = None,
    plants: Any = None,
) -> ClosedLoop:
    """Validate the parts and assemble their :class:`ClosedLoop`.

    Parameters
    ----------
    game
        The game (any :class:`~nashseek.AbstractGame`).
    law
        The seeking law.
    graph
        The communication graph, or a :class:`~nashseek.GraphSchedule` of graphs
        that switch over time; required by distributed laws.
    measurement
        What the law sees of ``(x, v)`` (an :class:`~nashseek.AbstractMeasurement`);
        exact by default. The loop runs what its :meth:`~nashseek.AbstractMeasurement.resolve`
        returns: a :class:`~nashseek.MeasurementNoise` of ``kind="auto"`` becomes
        :class:`~nashseek.WhiteNoise` where the loop reads the measurement affinely and
        :class:`~nashseek.ColouredNoise` elsewhere.
    actuator
        What the plant receives of the commanded input (an
        :class:`~nashseek.AbstractActuator`); ideal by default. Its
        :meth:`~nashseek.AbstractActuator.check` refuses what one loop cannot run.
    horizon
        The final time, needed to place the switches of a schedule.
    network
        What each player holds of its neighbours' broadcasts in sampled-data control (an
        :class:`~nashseek.AbstractNetwork`, e.g. :class:`~nashseek.Communication`); the
        perfect network by default.
    plants
        The players' plants: None (every player a :class:`~nashseek.DoubleIntegrator`),
        one :class:`~nashseek.AbstractPlant`, or one name (``"double"``, ``"single"``) or
        plant per player (see :func:`~nashseek.models.plant.player_plants`).
    """
    _check_game_and_law(game, law)
    for name, value in law.gains().items():
        shape = np.shape(value)
        if shape != ():
            raise InputError(
                f"gain {name} must be a single number for a simulation or an analysis, got an "
                f"array of shape {shape}; a gain is never applied per coordinate. To run "
                "several gains, vmap over ns.solve (see docs/architecture.md)"
            )
    measurement = _model("measurement", measurement, AbstractMeasurement, ExactMeasurement)
    actuator = _model("actuator", actuator, AbstractActuator, IdealActuator)
    actuator.check()
    measurement = measurement.resolve(game, law, actuator)
    op: AbstractTopology | None = None
    if law.requires_graph:
        if graph is None:
            raise GraphError(
                f"the {law.kind} law is distributed and needs a communication graph: "
                "pass graph=ns.Graph.from_edges(...)"
            )
        if isinstance(graph, GraphSchedule):
            _check_schedule(graph, game.n_players, horizon)
        elif isinstance(graph, Graph):
            graph.check_for_distributed_law(game.n_players)
        else:
            raise GraphError(
                f"graph must be a nashseek Graph or GraphSchedule, got {type(graph).__name__}"
            )
        if game.n_players == 1 and not law.gradient_info.anchors_own_estimate:
            # with a_ii = 0, L ⊗ I + A_0 = 0 for one player: z never tracks x
            raise GraphError(
                f"the {law.kind} law's {type(law.gradient_info).__name__} never "
                "anchors a player's estimate of its own action (self_estimate='consensus'), "
                "so it needs at least two players: with a single player a_11 = 0, so "
                "L ⊗ I + A_0 = 0 and the estimate z never follows x; use "
                "self_estimate='measured'"
            )
        if isinstance(graph, GraphSchedule):
            assert horizon is not None  # (_check_schedule refuses a schedule without one)
            op = graph.operator(horizon, owner=game.owner)
        else:
            op = graph.operator(owner=game.owner)
    elif graph is not None and not isinstance(graph, Graph | GraphSchedule):
        raise GraphError(f"graph must be a nashseek Graph, got {type(graph).__name__}")
    law = _bound(law, game, graph)
    network = _model("network", network, AbstractNetwork, PerfectNetwork)
    if network.communicates and op is None:
        raise GraphError(
            f"network: communication is modelled on the links of a graph, and the {law.kind} "
            "law is centralized"
        )
    plant = player_plants(plants, game.n_players, game.owner)
    loop = ClosedLoop(
        game=game,
        law=_input_map_for(law, plant, game),
        graph=op,
        measurement=measurement,
        actuator=actuator,
        plant=plant,
        network=network,
    )
    return choose_auto_gains(loop)  # (the gains a part leaves to "auto")
