"""The building blocks of a seeking law and how they compose.

Every law of the paper has the shape

.. math:: u_i = -k_1 \\left( \\frac{\\partial f_i}{\\partial x_i}(\\xi_i) + \\hat w_i \\right)

and is made of two swappable parts, each owning its state and dynamics:

- :class:`AbstractGradientInformation` decides *where* player ``i``
  evaluates its partial gradient: at the true ``x`` (centralized, eqs. d2,
  eq1) or at its consensus estimate ``z_i`` (distributed, eqs. dd2-dd3,
  Y1-Y2).
- :class:`AbstractVelocityEstimate` produces ``ŵ_i``: the measured velocity
  (the full-state baseline), the observer ``v̄_i`` (eq. d3) or the high-pass
  filter output ``y_i`` (eqs. eq2-eq3).

What a part can do beyond that is said by the abstract classes it subclasses
(checked with ``isinstance``): :class:`AbstractLinearGradientInformation` (a
stiff linear part, which the IMEX solver treats implicitly),
:class:`AbstractStructuredVelocityEstimate` (characteristic polynomials, the
structured spectrum of a centralized law), and
:class:`AbstractSampledGradientInformation` /
:class:`AbstractSampledVelocityEstimate` (an exact sampled-data step of its own) and
:class:`AbstractAffineGradientInformation` / :class:`AbstractAffineVelocityEstimate` (a
field affine in the part's own states, so that the default sampled-data form is exact).
Every part runs in sampled data: without an exact step of its own it gets the default
form of :mod:`nashseek.laws._held` (its own rows advance with the outside inputs held).

Both are abstract :class:`equinox.Module` classes: a new part subclasses one
and implements its abstract methods. Gains are array leaves (a change of gain
does not recompile, and gains can be vmapped); the state of each part is a
dict of named arrays. Every method receives the time ``t`` and the *measured*
signals (what the measurement model lets the law see), never the plant's
true state.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_gain
from ._deprecated import AdoptsOldParts, adopt_old_api
from ._held import check_row_owners, held_step

__all__ = [
    "AbstractPart",
    "AbstractGradientInformation",
    "AbstractLinearGradientInformation",
    "AbstractSampledGradientInformation",
    "AbstractVelocityEstimate",
    "AbstractStructuredVelocityEstimate",
    "AbstractSampledVelocityEstimate",
    "AbstractAffineGradientInformation",
    "AbstractAffineVelocityEstimate",
    "Gains",
]

Gains = dict[str, Any]

#: the abilities of each kind of part (filled below, once they are defined)
_GRADIENT_ABILITIES: list[tuple[type, str, dict[str, Any]]] = []
_VELOCITY_ABILITIES: list[tuple[type, str, dict[str, Any]]] = []


class AbstractPart(eqx.Module):
    """What every law part offers: its gains and the names of its states.

    Concrete parts declare ``state_names`` (the keys of the dict their
    ``init`` returns) and ``signal_names`` (derived signals they record), and
    override :meth:`gains` and :meth:`with_gains` if they have gains.
    """

    state_names: ClassVar[tuple[str, ...]] = ()
    signal_names: ClassVar[tuple[str, ...]] = ()
    #: the longest Runge-Kutta substep of the default sampled-data form (seconds; see
    #: :mod:`nashseek.laws._held`): a subclass sets its own
    sampled_substep: ClassVar[float] = 1e-3

    def gains(self) -> Gains:
        """This part's gains, keyed by the paper's names."""
        return {}

    def with_gains(self, gains: Gains) -> AbstractPart:
        """A copy with the gains named in ``gains`` (paper names) replaced."""
        return self

    def auto_gains(self) -> dict[str, tuple[float, float]]:
        """The gains this part leaves to be chosen when its loop is built, by name, each
        with the range searched (none by default). :func:`~nashseek.closed_loop` sets each
        to the value in its range that minimises the spectral abscissa at the loop's rest
        point (:mod:`nashseek.core._auto_gains`), through :meth:`with_gains`, which must
        then no longer list it. Until then :meth:`gains` reads the value the search starts
        from."""
        return {}


class AbstractGradientInformation(AbstractPart):
    """Where each player evaluates its own partial gradient.

    Implement :meth:`gradient`; stateful parts also implement :meth:`init`,
    :meth:`equilibrium`, :meth:`rhs` and the error coordinates.
    """

    #: whether the part needs a communication graph
    requires_graph: ClassVar[bool] = False
    #: whether ``ξ_i = x`` exactly, so that the linearised closed loop is a
    #: polynomial in ``H`` (see :meth:`SeekingLaw.structured_spectrum`)
    uses_true_actions: ClassVar[bool] = False
    #: whether a player's estimate of its own action follows its measured action
    #: (False for the consensus of eq. dd3, where ``a_ii = 0``: it then needs a
    #: neighbour, and so at least two players)
    anchors_own_estimate: ClassVar[bool] = True
    #: whether the part reads the game's gradients (False: a model-free part, values only)
    uses_gradients: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        adopt_old_api(cls, _GRADIENT_ABILITIES)

    def init(self, x0: jax.Array, game: Any) -> dict[str, jax.Array]:
        """The default (zero) initial state."""
        return {}

    def equilibrium(self, x_star: jax.Array, game: Any) -> dict[str, jax.Array]:
        """The part's state when the closed loop rests at ``x*``."""
        return {}

    @abc.abstractmethod
    def gradient(self, t: Any, state: dict[str, jax.Array], x: jax.Array, game: Any) -> jax.Array:
        """``[∂f_i/∂x_i(ξ_i)]_i``, shape ``(n,)``, from the measured actions ``x``."""

    def reads_measurement_affinely(self, game: Any) -> bool:
        """Whether :meth:`gradient` and :meth:`rhs` are affine in the measured ``x``
        (so that white measurement noise is defined). By default: where the
        game's pseudo-gradient is affine."""
        return bool(game.is_affine())

    def rhs(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, game: Any, graph: Any
    ) -> dict[str, jax.Array]:
        """Time derivative of the part's state; ``graph`` is the operator at ``t``."""
        return {}

    def signals(self, t: Any, state: dict[str, jax.Array], x: jax.Array) -> dict[str, jax.Array]:
        """Named derived signals worth recording (e.g. the consensus error)."""
        return {}

    def row_owners(self, game: Any) -> dict[str, np.ndarray]:
        """Which player holds each row (first axis) of each state, by state name: an
        integer array per state, of player indices or
        :data:`~nashseek.laws.COORDINATOR` for rows that no player holds.

        The default is the common case, one row per player (``z_i`` of the consensus).
        A part whose states are laid out otherwise overrides it (the multiplier copies'
        tree edges belong to their child player). The default sampled-data form holds
        every other owner's rows at the sample (:meth:`held_step`).
        """
        return {name: np.arange(game.n_players) for name in self.state_names}

    def broadcasts(self) -> tuple[str, ...]:
        """The states whose rows (one per player) each player sends its neighbours at a
        sample; a network part (:class:`~nashseek.Communication`) carries these, and the
        part reads them through ``graph.neighbour_sum(Z, name)``. By default every state.
        A state left out is read by the neighbours as it is at the sample (a perfect link):
        the multiplier copies' tree integrators and the cluster tracking's are such."""
        return tuple(self.state_names)

    def held_step(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, game: Any, graph: Any, dt: Any
    ) -> dict[str, jax.Array]:
        """The state ``dt`` after a sample at ``t`` of sampled-data control (zero-order hold).

        Every input from outside a player (the sampled actions ``x``, what it holds of
        its neighbours, read through ``graph``) is held at its value at the sample. A
        part with an exact step (:class:`AbstractSampledGradientInformation`) takes it;
        any other part gets the default form of :mod:`nashseek.laws._held`: a part that
        reads its neighbours (``requires_graph``) advances each player's own rows
        (:meth:`row_owners`) with the others held; the step is exact for an
        :class:`AbstractAffineGradientInformation`, else Runge-Kutta substeps of at most
        ``sampled_substep``.
        """
        if isinstance(self, AbstractSampledGradientInformation):
            return self.sampled_step(state, x, game, graph, dt)
        if not self.state_names:
            return {}
        owners = None
        if self.requires_graph:
            owners = check_row_owners(
                type(self).__name__, self.row_owners(game), state, game.n_players
            )
        return held_step(
            lambda tau, s: self.rhs(tau, s, x, game, graph),
            t,
            state,
            dt,
            owners=owners,
            affine=isinstance(self, AbstractAffineGradientInformation),
            substep=self.sampled_substep,
        )

    def sampled_step(
        self, state: dict[str, jax.Array], x: jax.Array, game: Any, graph: Any, dt: Any
    ) -> dict[str, jax.Array]:
        """The state after ``dt`` of sampled-data control from a sample at ``t = 0``
        (:meth:`held_step`, which the loop calls with the sample's time). A part with an
        exact, time-invariant step subclasses :class:`AbstractSampledGradientInformation`
        and implements this method."""
        return self.held_step(0.0, state, x, game, graph, dt)

    def rest_actions(self, game: Any) -> Any:
        """The actions at which the closed loop rests, or None: the Nash equilibrium.

        A part that moves the rest point (the shared constraints of
        :func:`~nashseek.with_constraints` rest at the generalized Nash equilibrium)
        returns it, computed with NumPy outside ``jit``; the analysis linearises there.
        """
        return None

    def baseline(self) -> AbstractGradientInformation | None:
        """The part whose loop this one is expected to be about as fast as, or None: the
        multipliers of :func:`~nashseek.with_constraints` name the part they wrap.
        :func:`~nashseek.simulate` warns when numbers given as gains make the loop more
        than five times slower than the baseline's (:mod:`nashseek.core._auto_gains`)."""
        return None

    def frozen(self, state: dict[str, Any], x: Any, game: Any) -> dict[str, np.ndarray]:
        """Which entries of the part's state at the rest point ``(state, x)`` do not move
        under small perturbations, by name (boolean arrays; absent names: none).

        A multiplier at rest on ``λ = 0`` of an inactive constraint stays there while the
        constraint is slack, so it is no coordinate of the local dynamics. The analysis
        removes frozen entries before computing eigenvalues (see
        :meth:`~nashseek.ClosedLoop.frozen`); the rest of the spectrum is exact.
        """
        return {}

    def to_errors(self, state: dict[str, jax.Array], x: jax.Array) -> dict[str, jax.Array]:
        """Linear map to estimation-error coordinates (zero at rest), e.g. ``z - 1 ⊗ x``.

        Used by the analysis to linearise in the paper's error coordinates.
        """
        return dict(state)

    def from_errors(self, errors: dict[str, jax.Array], x: jax.Array) -> dict[str, jax.Array]:
        """Inverse of :meth:`to_errors`."""
        return dict(errors)


class AbstractVelocityEstimate(AbstractPart):
    """The signal ``ŵ`` that stands in for the velocity in the control law.

    Implement :meth:`output`; stateful estimates also implement :meth:`init`,
    :meth:`equilibrium`, :meth:`rhs` and the error coordinates. An estimate whose
    linearised loop is a polynomial in ``H`` subclasses
    :class:`AbstractStructuredVelocityEstimate`.
    """

    #: whether the estimate uses the (unmeasurable) true velocity
    uses_velocity: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        adopt_old_api(cls, _VELOCITY_ABILITIES)

    def init(self, x0: jax.Array, v0: jax.Array) -> dict[str, jax.Array]:
        return {}

    def equilibrium(self, x_star: jax.Array) -> dict[str, jax.Array]:
        return {}

    @abc.abstractmethod
    def output(self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array) -> jax.Array:
        """``ŵ``, shape ``(n,)``, from the measured ``x`` (and ``v``)."""

    def signals(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Named derived signals worth recording (e.g. the filter output ``y``)."""
        return {}

    def rhs(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array, u: jax.Array
    ) -> dict[str, jax.Array]:
        """Time derivative of the state; ``u`` is the input the plant receives."""
        return {}

    def to_errors(
        self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Linear map to estimation-error coordinates (zero at rest), e.g. ``v̄ - v``."""
        return dict(state)

    def from_errors(
        self, errors: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Inverse of :meth:`to_errors`."""
        return dict(errors)

    def held_step(
        self,
        t: Any,
        state: dict[str, jax.Array],
        x: jax.Array,
        v: jax.Array,
        u: jax.Array,
        dt: Any,
    ) -> dict[str, jax.Array]:
        """The state ``dt`` after a sample at ``t``, with ``x``, ``v`` and the applied ``u``
        held (zero-order hold). A part with an exact step
        (:class:`AbstractSampledVelocityEstimate`) takes it; any other part gets the
        default form of :mod:`nashseek.laws._held` (all its states together: an estimate
        reads no neighbour), exact for an :class:`AbstractAffineVelocityEstimate`."""
        if isinstance(self, AbstractSampledVelocityEstimate):
            return self.sampled_step(state, x, v, u, dt)
        return held_step(
            lambda tau, s: self.rhs(tau, s, x, v, u),
            t,
            state,
            dt,
            owners=None,
            affine=isinstance(self, AbstractAffineVelocityEstimate),
            substep=self.sampled_substep,
        )

    def sampled_step(
        self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array, u: jax.Array, dt: Any
    ) -> dict[str, jax.Array]:
        """The state after ``dt`` with ``x``, ``v`` and the applied ``u`` held, from a sample
        at ``t = 0`` (:meth:`held_step`). A part with an exact, time-invariant step
        subclasses :class:`AbstractSampledVelocityEstimate` and implements this method."""
        return self.held_step(0.0, state, x, v, u, dt)


# ---------------------------------------------------------------------------
# abilities: what a part can do beyond the base interface (checked with isinstance)
# ---------------------------------------------------------------------------
class AbstractLinearGradientInformation(AdoptsOldParts, AbstractGradientInformation):
    """A gradient part whose state follows linear, possibly stiff, dynamics on a fixed graph.

    The structured :class:`~nashseek.IMEX` solver treats this part implicitly
    (:meth:`~nashseek.ClosedLoop.linear_split`) and ``solver="auto"`` weighs its
    :meth:`stiffness`. Implement :meth:`linear_factors`, :meth:`linear_rhs`,
    :meth:`linear_solve` and :meth:`stiffness`; override :meth:`linear_factor`
    and :meth:`explicit_rhs` where that is cheaper. The consensus of eq. (dd3)
    (:class:`~nashseek.laws.ConsensusEstimate`) is one.
    """

    @abc.abstractmethod
    def linear_factors(self, game: Any, graph: Any) -> Any:
        """Factors of the part's stiff linear dynamics on a fixed ``graph``, or None.

        What :meth:`linear_solve` needs, computed once with NumPy (outside
        ``jit``); None where the part has no linear part on this ``graph``.
        """

    @abc.abstractmethod
    def linear_rhs(
        self, factors: Any, state: dict[str, jax.Array], x: jax.Array, game: Any
    ) -> dict[str, jax.Array]:
        """The stiff linear part ``J`` of :meth:`rhs` applied to ``(state, x)``."""

    @abc.abstractmethod
    def linear_solve(
        self,
        factors: Any,
        sigma: Any,
        state: dict[str, jax.Array],
        x: jax.Array,
        game: Any,
        factored: Any = None,
    ) -> dict[str, jax.Array]:
        """The part's state ``w`` with ``w - σ J(w, x) = state``, for the given ``x``.

        ``factored`` is :meth:`linear_factor` of the same ``σ``, or None.
        """

    @abc.abstractmethod
    def stiffness(self, game: Any, graph: Any) -> float | None:
        """An upper bound on the fastest rate of the linear part on the fixed ``graph``
        (the spectral radius of ``J``), from concrete numbers with NumPy; None where
        it is not known. :func:`~nashseek.choose_solver` weighs it."""

    def explicit_rhs(
        self,
        factors: Any,
        t: Any,
        state: dict[str, jax.Array],
        x_measured: jax.Array,
        x: jax.Array,
        game: Any,
        graph: Any,
    ) -> dict[str, jax.Array]:
        """:meth:`rhs` less its stiff linear part: ``rhs(x_measured) - J(state, x)``.

        ``graph`` is the graph the factors were built from (the IMEX solver runs
        only on it). Override where the difference is cheaper to compute directly.
        """
        full = self.rhs(t, state, x_measured, game, graph)
        linear = self.linear_rhs(factors, state, x, game)
        return jax.tree_util.tree_map(jnp.subtract, full, linear)

    def linear_factor(self, factors: Any, sigma: Any) -> Any:
        """What solves with the same ``σ`` share (see :meth:`linear_solve`); None by default."""
        return None


class AbstractSampledGradientInformation(AdoptsOldParts, AbstractGradientInformation):
    """A stateful gradient part with an exact sampled-data step (zero-order hold) of its
    own: implement :meth:`sampled_step`. (A part without it runs in sampled data too, by
    the default form of :meth:`AbstractGradientInformation.held_step`.)"""

    @abc.abstractmethod
    def sampled_step(
        self, state: dict[str, jax.Array], x: jax.Array, game: Any, graph: Any, dt: Any
    ) -> dict[str, jax.Array]:
        """The state after ``dt`` with every outside input held at the sample (see
        :meth:`AbstractGradientInformation.sampled_step`)."""


class AbstractStructuredVelocityEstimate(AdoptsOldParts, AbstractVelocityEstimate):
    """A velocity estimate whose loop with full information decouples along ``H``'s
    eigenvectors: implement :meth:`characteristic_polynomials`. The analysis then
    computes a centralized law's spectrum from polynomial roots
    (:meth:`SeekingLaw.structured_spectrum`)."""

    @abc.abstractmethod
    def characteristic_polynomials(
        self, k1: float, mus: np.ndarray, n: int
    ) -> list[np.ndarray] | None:
        """Polynomials whose roots are the closed loop's eigenvalues.

        With full information (``ξ = x``) and ``H = H(x*)`` with eigenvalues
        ``mus``, the linearised loop of ``u = -k1 (P(x) + ŵ)`` decouples along
        the eigenvectors of ``H``. Return a list of coefficient arrays of
        shape ``(M, d + 1)`` (highest degree first); the spectrum is the union
        of the roots of every row. ``n`` is the number of action coordinates.
        """


class AbstractSampledVelocityEstimate(AdoptsOldParts, AbstractVelocityEstimate):
    """A stateful velocity estimate with an exact sampled-data step (zero-order hold) of
    its own: implement :meth:`sampled_step` (else the default form of
    :meth:`AbstractVelocityEstimate.held_step` runs)."""

    @abc.abstractmethod
    def sampled_step(
        self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array, u: jax.Array, dt: Any
    ) -> dict[str, jax.Array]:
        """The state after ``dt`` with ``x``, ``v`` and the applied ``u`` held (exact ZOH)."""


class AbstractAffineGradientInformation(AbstractGradientInformation):
    """A stateful gradient part whose :meth:`rhs` is affine in its own states and does not
    depend on ``t``, with the actions and the neighbours' rows held. Nothing to implement:
    the default sampled-data form (:meth:`held_step`) is then the exact zero-order-hold
    step, from a matrix exponential of the held field's Jacobian (its cost is cubic in
    the size of the state: a large part writes its own step instead,
    :class:`AbstractSampledGradientInformation`)."""


class AbstractAffineVelocityEstimate(AbstractVelocityEstimate):
    """A stateful velocity estimate whose :meth:`rhs` is affine in its own states and does
    not depend on ``t``, with ``x``, ``v`` and ``u`` held: its default sampled-data form is
    exact (see :class:`AbstractAffineGradientInformation`)."""


#: (ability, the method of the old API that marks it, defaults a part of the old API lacks)
_GRADIENT_ABILITIES.extend([
    (AbstractLinearGradientInformation, "linear_factors", {
        "explicit_rhs": AbstractLinearGradientInformation.explicit_rhs,
        "linear_factor": AbstractLinearGradientInformation.linear_factor,
        "stiffness": lambda self, game, graph: None}),  # (unknown: explicit steps)
    (AbstractSampledGradientInformation, "sampled_step", {}),
])  # fmt: skip
_VELOCITY_ABILITIES.extend([
    (AbstractStructuredVelocityEstimate, "characteristic_polynomials", {}),
    (AbstractSampledVelocityEstimate, "sampled_step", {}),
])  # fmt: skip


def replace_gain(part: eqx.Module, field: str, name: str, gains: Gains) -> eqx.Module:
    """Return ``part`` with ``part.<field>`` set to ``gains[name]`` if given."""
    if name not in gains:
        return part
    return eqx.tree_at(lambda p: getattr(p, field), part, check_gain(name, gains[name]))
