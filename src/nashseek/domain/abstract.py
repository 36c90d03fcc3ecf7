"""The abstract game: the layout of the action vector, gradients, and what a game answers
about itself (its Jacobian, whether it is affine, its cost values).

:class:`AbstractGame` is what every game implements (:mod:`nashseek.domain.game` has the
built-in ones, :mod:`nashseek.domain.values` the game given by values, and
:mod:`nashseek.domain.cluster` the cluster game); code outside the games asks a game
through these methods and never dispatches on its class.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._validation import as_vector
from ..errors import InputError

__all__ = ["AbstractGame", "Cost", "check_dims", "check_costs"]

Cost = Callable[..., jax.Array]


def check_dims(dims: Any, n_players: int | None) -> tuple[int, ...]:
    """Validate ``dims`` (one positive action size per player)."""
    if dims is None:
        if n_players is None:
            raise InputError("dims must be given: one action size per player")
        return (1,) * n_players
    if isinstance(dims, int | np.integer):
        raise InputError(
            f"dims must be a sequence with one action size per player, got the integer {dims}"
        )
    try:
        out = tuple(dims)
    except TypeError:
        raise InputError(f"dims must be a sequence of positive integers, got {dims!r}") from None
    if len(out) == 0:
        raise InputError("dims must list at least one player")
    for i, d in enumerate(out):
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or d < 1:
            raise InputError(f"dims[{i}] must be a positive integer, got {d!r}")
    out = tuple(int(d) for d in out)
    if n_players is not None and len(out) != n_players:
        raise InputError(
            f"dims has {len(out)} entries but there are {n_players} costs: "
            "give one action size per player"
        )
    return out


def check_costs(costs: Any, *, hint: str = "") -> tuple[Callable[..., Any], ...]:
    """Validate a sequence of cost callables, one per player (``hint`` follows the message
    for a single callable)."""
    if callable(costs):
        raise InputError(f"costs must be a sequence of callables, one per player{hint}")
    try:
        costs = tuple(costs)
    except TypeError:
        raise InputError(
            f"costs must be a sequence of callables, got {type(costs).__name__}"
        ) from None
    if not costs:
        raise InputError("costs must contain at least one callable")
    for i, f in enumerate(costs):
        if not callable(f):
            raise InputError(
                f"the cost of player {i} given as costs[{i}] must be callable, got "
                f"{type(f).__name__}"
            )
    return costs


@eqx.filter_jit
def _pseudo_gradients(game: AbstractGame, points: jax.Array) -> jax.Array:
    """``P`` at each row of ``points``, as one compiled call (evaluated op by op, the
    vmapped gradients compile dozens of small programs the first time)."""
    return jax.vmap(game.pseudo_gradient)(points)


class AbstractGame(eqx.Module):
    """What every game offers: the layout of the action vector and gradients.

    Subclass it to write a game of your own: declare ``dims`` as a static
    field (``dims: tuple[int, ...] = eqx.field(static=True)``), hold the
    game's numbers as array fields, and implement :meth:`player_gradients`.
    Everything else (pseudo-gradient, Jacobian, layout helpers) follows.
    """

    dims: eqx.AbstractVar[tuple[int, ...]]

    #: whether the game knows its gradients (False for a game given by cost values only,
    #: :class:`~nashseek.domain.values.ValueGame`: only model-free laws run on it)
    has_gradients: ClassVar[bool] = True

    @abc.abstractmethod
    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        """Each player's own partial gradient at a point of its own.

        Parameters
        ----------
        points
            Array of shape ``(N, n)``; row ``i`` is the action profile at which
            player ``i`` evaluates its gradient (``z_i`` in eq. dd2).

        Returns
        -------
        Array of shape ``(n,)`` whose block ``i`` is ``∂f_i/∂x_i(points[i])``.
        """

    # -- layout ------------------------------------------------------------
    @property
    def n_players(self) -> int:
        return len(self.dims)

    @property
    def n(self) -> int:
        """Length of the flat action vector, ``sum(dims)``."""
        return int(sum(self.dims))

    @property
    def offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.dims)]).astype(int)

    @property
    def owner(self) -> Int[np.ndarray, " n"]:
        """``owner[c]``: the player who controls coordinate ``c`` (read-only)."""
        owner = np.repeat(np.arange(self.n_players), self.dims)
        owner.flags.writeable = False
        return owner

    def block(self, i: int) -> slice:
        """The slice of the action vector that player ``i`` controls."""
        if not 0 <= i < self.n_players:
            raise InputError(f"player index must be in [0, {self.n_players}), got {i}")
        off = self.offsets
        return slice(int(off[i]), int(off[i + 1]))

    def split(self, x: Any) -> list[np.ndarray]:
        """Split a flat action vector (or a trajectory ``(..., n)``) into player blocks."""
        x = np.asarray(x)
        return [x[..., self.block(i)] for i in range(self.n_players)]

    def coordinate_labels(self, symbol: str = "x") -> list[str]:
        """Labels ``x1..xn`` in the order of the flat action vector."""
        return [f"{symbol}{c + 1}" for c in range(self.n)]

    def check_action(self, name: str, x: Any) -> Float[np.ndarray, " n"]:
        """Validate a flat action vector against this game's layout."""
        return as_vector(name, x, self.n, what=f" (sum(dims) = {self.n} for dims {self.dims})")

    # -- gradients ---------------------------------------------------------
    def pseudo_gradient(self, x: Float[ArrayLike, " n"]) -> Float[Array, " n"]:
        """``P(x) = [∂f_1/∂x_1(x), ..., ∂f_N/∂x_N(x)]``, shape ``(n,)``."""
        x = jnp.asarray(x)
        return self.player_gradients(jnp.broadcast_to(x, (self.n_players, self.n)))

    def own_gradient(self, i: int, point: Float[ArrayLike, " n"]) -> Float[Array, " d"]:
        """Player ``i``'s own partial gradient ``∂f_i/∂x_i`` at ``point``, shape ``(dims[i],)``.

        What a runtime that holds only some of the players needs (the MPI
        runtime of :mod:`nashseek.experiments.mpi`). The default is a generic
        fallback: it evaluates :meth:`player_gradients` with every row equal to
        ``point``, i.e. *every* player's gradient, and keeps block ``i``.
        :class:`Game`, :class:`QuadraticGame` and :class:`~nashseek.games.Cournot`
        override it to evaluate player ``i`` alone; a game of your own can too.
        """
        b = self.block(int(i))
        point = jnp.asarray(point)
        return self.player_gradients(jnp.broadcast_to(point, (self.n_players, self.n)))[b]

    def own_gradients(
        self, players: Sequence[int], points: Float[ArrayLike, "m n"]
    ) -> Float[Array, " k"]:
        """:meth:`own_gradient` of several players, player ``players[k]`` at ``points[k]``.

        Returns the blocks one after the other (length ``sum(dims[i] for i in
        players)``). By default one :meth:`own_gradient` per player; the built-in
        games vectorise it.
        """
        points = jnp.asarray(points)
        parts = [self.own_gradient(int(i), points[k]) for k, i in enumerate(players)]
        return jnp.concatenate(parts) if parts else jnp.zeros(0, dtype=points.dtype)

    def jacobian(self, x: Float[ArrayLike, " n"]) -> Float[Array, "n n"]:
        """``H(x) = ∂P/∂x`` (shape ``(n, n)``), by forward-mode autodiff."""
        return jax.jacfwd(self.pseudo_gradient)(jnp.asarray(x, dtype=jnp.float64))

    def is_affine(self, *, seed: int = 0, n_checks: int = 3) -> bool:
        """Whether the pseudo-gradient is affine, ``P(x) = H x + P(0)``.

        Checked by the derivative of ``H`` (the costs' third derivatives)
        vanishing at ``n_checks`` random points, which for polynomial costs
        means degree at most two. Games that know they are affine say so
        without the check.
        """
        rng = np.random.default_rng(seed)
        for _ in range(n_checks):
            x = rng.normal(size=self.n) * 3.0
            if np.max(np.abs(np.asarray(_jacobian_derivative(self, x))), initial=0.0) > 1e-12:
                return False
        return True

    def affine_form(
        self, *, seed: int = 0, n_checks: int = 3
    ) -> tuple[Float[np.ndarray, "n n"], Float[np.ndarray, " n"], str] | None:
        """``(H, P(0), how)`` where the pseudo-gradient is affine, ``P(x) = H x + P(0)``,
        else None; ``how`` says how that is known. By default :meth:`is_affine` checks it at
        random points; a game that knows its matrix returns it."""
        if not self.is_affine(seed=seed, n_checks=n_checks):
            return None
        zero = np.zeros(self.n)
        H = np.asarray(self.jacobian(zero))
        c = np.asarray(self.pseudo_gradient(zero))
        return H, c, "exact: H(x) is constant (its derivative vanishes at random points)"

    def cost_values(self, x: Float[ArrayLike, " n"], t: Any = None) -> Float[Array, " N"]:
        """``[f_1(x), ..., f_N(x)]``: every player's cost at the action profile ``x``, what
        a model-free law measures at time ``t`` (where known: a game given by values names
        it when a cost fails there; the others ignore it). By default through the game's
        ``costs`` (one callable ``f_i(x)`` per player); a game given by values, a quadratic
        game and a cluster game answer in their own way."""
        costs = getattr(self, "costs", None)
        if costs is None:
            raise InputError(
                f"a model-free law needs the values of the players' costs, but "
                f"{type(self).__name__} has no 'costs'; give the game a 'costs' property (one "
                "callable f_i(x) per player), override cost_values, or build it with "
                "ns.Game.from_values"
            )
        x = jnp.asarray(x)
        return jnp.stack([jnp.asarray(f(x), dtype=x.dtype).reshape(()) for f in costs])

    @property
    def has_cost_functions(self) -> bool:
        """Whether the game's costs are functions that may fail at a point (a :class:`Game`
        and what is built on one): :func:`~nashseek.domain.equilibrium.check_equilibrium`
        then checks that each cost is finite there. False for a game whose costs follow
        from its gradient (:class:`QuadraticGame`) or that has none."""
        return False

    def decision_makers(self) -> tuple[tuple[str, np.ndarray], ...]:
        """Who decides which coordinates: ``(name, coordinates)`` per decision-maker.

        :func:`~nashseek.domain.equilibrium.check_equilibrium` checks the second-order
        condition on each one's Hessian block. Every player decides its own block by
        default; a :class:`~nashseek.ClusterGame` names its clusters.
        """
        idx = np.arange(self.n)
        return tuple((f"player {i}", idx[self.block(i)]) for i in range(self.n_players))

    def closed_form_equilibrium(self) -> Float[np.ndarray, " n"] | None:
        """The Nash equilibrium in closed form, if the game knows it (else None).

        :func:`nashseek.nash_equilibrium` uses it instead of a root finder (and
        still checks it).
        """
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_players={self.n_players}, dims={self.dims})"

    # Hash by identity, so that ``jax.jit(game.pseudo_gradient)`` works: JAX
    # hashes the function it compiles, and a game's array leaves are not
    # hashable. The jitted method then treats the game's numbers as constants;
    # ``eqx.filter_jit`` (or passing the game as an argument) traces them.
    __hash__ = object.__hash__


@eqx.filter_jit
def _jacobian_derivative(game: AbstractGame, x: Any) -> jax.Array:
    return jax.jacfwd(game.jacobian)(x)
