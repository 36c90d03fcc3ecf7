"""Games: costs, pseudo-gradient and its Jacobian.

A game of ``N`` players is given by costs ``f_i(x)``, where ``x`` is the flat
action vector of length ``n = sum(dims)`` and player ``i`` owns the block
``x[offsets[i]:offsets[i+1]]``. The seeking laws need two things from a game:

- the pseudo-gradient ``P(x) = [∂f_1/∂x_1, ..., ∂f_N/∂x_N]`` and its Jacobian
  ``H(x)`` (the paper's notation, Section II);
- *player gradients*: ``∂f_i/∂x_i`` evaluated at a point of player ``i``'s
  own choosing, for the distributed laws where player ``i`` evaluates its
  gradient at its estimate ``z_i`` of ``x`` (eq. dd2).

Games are :class:`equinox.Module` pytrees. Their numbers (a quadratic game's
``A`` and ``c``, a game's ``params``, any array a user's subclass holds) are
leaves, so a new game of the same structure reuses the compiled simulation
and games can be batched with ``vmap``; only the structure (``dims``, which
functions) is static.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._validation import as_matrix, as_vector, is_traced
from ..errors import EquilibriumNotFoundError, InputError
from .abstract import AbstractGame, Cost, _pseudo_gradients, check_costs, check_dims
from .values import ValueGame

__all__ = ["AbstractGame", "Game", "IndexedGame", "QuadraticGame", "check_dims", "check_costs"]


class Game(AbstractGame):
    """A game given by one cost function per player.

    Parameters
    ----------
    costs
        ``N`` callables ``f_i(x) -> scalar`` (or ``f_i(x, params)`` when
        ``params`` is given); ``x`` is the flat action vector of length
        ``sum(dims)``. Write them with ``jax.numpy`` so that they can be
        differentiated and compiled.
    dims
        Action size of each player. ``None`` means every player has a scalar
        action (the paper's setting).
    params
        Optional pytree of arrays passed to every cost as its second argument.
        The numbers in it are leaves: a game with new ``params`` reuses the
        compiled simulation, and games can be batched over them.

    Examples
    --------
    >>> import jax.numpy as jnp
    >>> import nashseek as ns
    >>> game = ns.Game([lambda x: (x[0] - 1) ** 2 + x[0] * x[1],
    ...                 lambda x: (x[1] + 1) ** 2], dims=[1, 1])
    >>> [round(float(p), 6) for p in game.pseudo_gradient(jnp.array([0.0, 0.0]))]
    [-2.0, 2.0]
    """

    dims: tuple[int, ...] = eqx.field(static=True)
    params: Any
    cost_functions: tuple[Cost, ...] = eqx.field(static=True)

    #: the one cost ``cost(i, x)`` of an :class:`IndexedGame`; None for a list of costs
    indexed_cost: ClassVar[Cost | None] = None

    def __init__(
        self,
        costs: Sequence[Cost],
        dims: Sequence[int] | None = None,
        *,
        params: Any = None,
    ):
        costs = check_costs(
            costs, hint="; for a single cost indexed by player use Game.from_indexed_cost"
        )
        self.dims = check_dims(dims, len(costs))
        self.params = _as_params(params)
        self.cost_functions = costs
        for i in range(len(costs)):
            self._check_scalar(f"costs[{i}]", i)
        self._check_own_dependence("costs[{i}]")

    @classmethod
    def from_indexed_cost(
        cls, cost: Cost, dims: Sequence[int], *, params: Any = None
    ) -> IndexedGame:
        """Build a game from one cost ``cost(i, x)`` (or ``cost(i, x, params)``): an
        :class:`IndexedGame`.

        The cost is traced once and vectorised over players with ``vmap``,
        rather than traced once per player, which is what large games need.
        ``i`` arrives as a traced integer, so index arrays with it
        (``weights[i]``) instead of branching on it in Python.
        """
        return IndexedGame(cost, dims, params=params)

    @classmethod
    def from_values(
        cls, costs: Sequence[Callable[..., Any]], dims: Sequence[int] | None = None, **kwargs: Any
    ) -> Any:
        """A game known only by the values of its costs: a
        :class:`~nashseek.domain.values.ValueGame`.

        Each cost is any Python callable from a NumPy action vector to a float (a
        simulator, a lookup, a measurement), evaluated through :func:`jax.pure_callback`
        and checked once at a test point (``test_point=``). Only model-free laws
        (:func:`~nashseek.extremum_seeking`) run on it: there is no gradient.
        """
        return ValueGame(costs, dims, **kwargs)

    @property
    def has_cost_functions(self) -> bool:
        return True

    # -- costs -------------------------------------------------------------
    def cost(self, i: Any, x: jax.Array) -> jax.Array:
        """``f_i(x)`` for player ``i``."""
        f = self.cost_functions[i]
        return f(x) if self.params is None else f(x, self.params)

    @property
    def costs(self) -> tuple[Callable[[jax.Array], jax.Array], ...]:
        """One callable ``f_i(x)`` per player (with ``params`` bound)."""
        return tuple((lambda x, _i=i: self.cost(_i, x)) for i in range(self.n_players))

    def _check_scalar(self, name: str, i: int) -> None:
        probe = jax.ShapeDtypeStruct((self.n,), jnp.float64)
        try:
            out = jax.eval_shape(lambda x: self.cost(i, x), probe)
        except Exception as err:  # user code: report what failed and where
            raise InputError(
                f"{name} could not be evaluated on an action vector of shape ({self.n},) "
                f"(dims {self.dims}): {type(err).__name__}: {err}. Costs must be written "
                "with jax.numpy and take the flat action vector x"
                + (" and params." if self.params is not None else ".")
            ) from err
        shape = getattr(out, "shape", None)
        if shape != ():
            raise InputError(
                f"{name} must return a scalar, but it returned shape {shape}; "
                "sum or index the output so that each cost is a single number"
            )

    def _check_own_dependence(self, name: str) -> None:
        """Refuse a player whose cost never reads its own action.

        Such a cost has a zero partial gradient everywhere (a typical cause is
        an index past the end of ``x``, which JAX clamps), so every action is a
        best response and the game has no Nash equilibrium to seek. Checked at
        three seeded random points.
        """
        points = np.random.default_rng(0).normal(size=(3, self.n)) * np.array(
            [[1.0], [3.0], [0.3]]
        )
        try:
            P = np.asarray(_pseudo_gradients(self, jnp.asarray(points)))
        except Exception as err:  # user code: report what failed and where
            raise InputError(
                f"the costs' gradients could not be evaluated (dims {self.dims}): "
                f"{type(err).__name__}: {err}"
            ) from err
        for i in range(self.n_players):
            block = P[:, self.block(i)]
            if np.all(block == 0):
                raise InputError(
                    f"{name.format(i=i)} does not depend on player {i}'s own action "
                    f"x[{self.block(i).start}:{self.block(i).stop}]: its partial gradient is "
                    "zero at every point tried. Check the indices into x (JAX clamps an index "
                    f"past the end of an array of length {self.n})"
                )

    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        points = jnp.asarray(points)
        parts = [
            jax.grad(lambda x, i=i: self.cost(i, x))(points[i])[self.block(i)]
            for i in range(self.n_players)
        ]
        return jnp.concatenate(parts)

    def own_gradient(self, i: int, point: Float[ArrayLike, " n"]) -> Float[Array, " d"]:
        """``∂f_i/∂x_i`` at ``point``: the gradient of cost ``i`` alone, with respect
        to its own block (no other player's cost is evaluated)."""
        i = int(i)
        b = self.block(i)
        point = jnp.asarray(point)
        return jax.grad(lambda xi: self.cost(i, point.at[b].set(xi)))(point[b])


class IndexedGame(Game):
    """A game given by one cost ``cost(i, x)`` for every player ``i`` (or
    ``cost(i, x, params)``): build it with :meth:`Game.from_indexed_cost`.

    The cost is traced once and vectorised over players with ``vmap`` (the player
    gradients are one ``vmap`` of its gradient), which is what large games need.
    ``i`` arrives as a traced integer, so index arrays with it (``weights[i]``)
    instead of branching on it in Python.
    """

    indexed_cost: Cost = eqx.field(static=True)  # type: ignore[misc]

    def __init__(self, cost: Cost, dims: Sequence[int], *, params: Any = None):
        if not callable(cost):
            raise InputError(f"cost must be callable, got {type(cost).__name__}")
        self.dims = check_dims(dims, None)
        self.params = _as_params(params)
        self.cost_functions = ()
        self.indexed_cost = cost
        self._check_scalar("cost(i, x)", 0)
        self._check_own_dependence("cost(i, x) for player i = {i}")

    def cost(self, i: Any, x: jax.Array) -> jax.Array:
        """``f_i(x)`` for player ``i`` (an int or a traced int)."""
        args = (jnp.asarray(i), x) if self.params is None else (jnp.asarray(i), x, self.params)
        return self.indexed_cost(*args)

    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        points = jnp.asarray(points)
        players = jnp.arange(self.n_players)
        full = jax.vmap(jax.grad(self.cost, argnums=1))(players, points)  # (N, n)
        return full[jnp.asarray(self.owner), jnp.arange(self.n)]

    def own_gradients(
        self, players: Sequence[int], points: Float[ArrayLike, "m n"]
    ) -> Float[Array, " k"]:
        points = jnp.asarray(points)
        if len(set(self.dims)) != 1 or len(players) == 0:
            return super().own_gradients(players, points)
        d = self.dims[0]  # one cost traced once, vmapped over the players

        def one(i, point):
            start = i * d
            own = jax.lax.dynamic_slice(point, (start,), (d,))
            return jax.grad(
                lambda xi: self.cost(i, jax.lax.dynamic_update_slice(point, xi, (start,)))
            )(own)

        idx = jnp.asarray(np.asarray(players, dtype=np.int32))
        return jax.vmap(one)(idx, points).reshape(-1)


def _as_params(params: Any) -> Any:
    """Arrays of a ``params`` pytree as float64 JAX arrays (ints kept as ints)."""
    if params is None:
        return None

    def leaf(a):
        if is_traced(a) or isinstance(a, jax.Array):
            return a
        arr = np.asarray(a)
        if arr.dtype.kind in "biu":
            return jnp.asarray(arr)
        try:
            return jnp.asarray(arr, dtype=jnp.float64)
        except (TypeError, ValueError):
            raise InputError(f"params must hold numbers or arrays, got {a!r}") from None

    return jax.tree_util.tree_map(leaf, params)


class QuadraticGame(AbstractGame):
    """A game whose pseudo-gradient is affine: ``P(x) = A x + c``.

    The Nash equilibrium is the solution of ``A x* = -c``, the closed loops
    of all laws are linear, and the analysis functions use exact values.
    ``A`` and ``c`` are leaves: games of the same shape share one compiled
    simulation and can be batched.

    Parameters
    ----------
    A
        ``(n, n)`` matrix. Its diagonal block ``A_ii`` is the Hessian of
        ``f_i`` with respect to ``x_i``.
    c
        ``(n,)`` vector.
    dims
        Action size of each player; ``None`` means ``n`` scalar players.
    """

    A: Float[Array, "n n"]
    c: Float[Array, " n"]
    dims: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, A: Any, c: Any, dims: Sequence[int] | None = None):
        if is_traced(A) or is_traced(c):  # inside jit/vmap: structure only
            n = A.shape[-1]
            self.dims = check_dims(dims, n if dims is None else None)
            self.A, self.c = jnp.asarray(A), jnp.asarray(c)
            return
        A = as_matrix("A", A)
        n = A.shape[0]
        dims_t = check_dims(dims, n if dims is None else None)
        if sum(dims_t) != n:
            raise InputError(
                f"dims {dims_t} add up to {sum(dims_t)} but A is {n}x{n}: "
                "sum(dims) must equal the size of A"
            )
        c = as_vector("c", c, n, what=f" (A is {n}x{n})")
        self.A = jnp.asarray(A)
        self.c = jnp.asarray(c)
        self.dims = dims_t

    @property
    def costs(self) -> tuple[Cost, ...]:
        """Costs whose pseudo-gradient is ``A x + c``.

        ``f_i(x) = ½ x_iᵀ A_ii x_i + x_iᵀ (Σ_{j≠i} A_ij x_j + c_i)``; this needs
        every diagonal block ``A_ii`` to be symmetric.
        """
        A = np.asarray(self.A)
        out = []
        for i in range(self.n_players):
            b = self.block(i)
            Aii = A[b, b]
            if not np.allclose(Aii, Aii.T):
                raise InputError(
                    f"A's diagonal block for player {i} is not symmetric, so no cost "
                    "function has this pseudo-gradient; the game is defined by P only"
                )

            def f(x, b=b):
                xi = x[b]
                Aii_j = self.A[b, b]
                return 0.5 * xi @ Aii_j @ xi + xi @ (self.A[b] @ x - Aii_j @ xi + self.c[b])

            out.append(f)
        return tuple(out)

    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        points = jnp.asarray(points)
        own_points = points[jnp.asarray(self.owner)]  # (n, n): row c is owner(c)'s point
        return jnp.einsum("cj,cj->c", self.A, own_points) + self.c

    def pseudo_gradient(self, x: Float[ArrayLike, " n"]) -> Float[Array, " n"]:
        return self.A @ jnp.asarray(x) + self.c

    def own_gradient(self, i: int, point: Float[ArrayLike, " n"]) -> Float[Array, " d"]:
        """``A[block_i] @ point + c[block_i]``: player ``i``'s rows only."""
        b = self.block(int(i))
        return self.A[b] @ jnp.asarray(point) + self.c[b]

    def own_gradients(
        self, players: Sequence[int], points: Float[ArrayLike, "m n"]
    ) -> Float[Array, " k"]:
        points = jnp.asarray(points)
        blocks = [np.arange(self.n)[self.block(int(i))] for i in players]
        rows = np.concatenate(blocks) if blocks else np.zeros(0, dtype=int)
        which = np.repeat(np.arange(len(players)), [self.dims[int(i)] for i in players])
        return jnp.einsum("cj,cj->c", self.A[rows], points[which]) + self.c[rows]

    def jacobian(self, x: Float[ArrayLike, " n"] | None = None) -> Float[Array, "n n"]:
        """``H = A`` (constant)."""
        return self.A

    def is_affine(self, *, seed: int = 0, n_checks: int = 3) -> bool:
        return True

    def affine_form(
        self, *, seed: int = 0, n_checks: int = 3
    ) -> tuple[Float[np.ndarray, "n n"], Float[np.ndarray, " n"], str]:
        return np.asarray(self.A), np.asarray(self.c), "exact: P(x) = A x + c"

    def cost_values(self, x: Float[ArrayLike, " n"], t: Any = None) -> Float[Array, " N"]:
        """The costs of :attr:`costs`, written so that they trace (the check that each
        diagonal block of ``A`` is symmetric runs where ``A`` is concrete)."""
        if not is_traced(self.A):
            self.costs  # noqa: B018 (raises where no cost has this pseudo-gradient)
        x = jnp.asarray(x)
        out = []
        for i in range(self.n_players):
            b = self.block(i)
            xi, Aii = x[b], self.A[b, b]
            out.append(0.5 * xi @ Aii @ xi + xi @ (self.A[b] @ x - Aii @ xi + self.c[b]))
        return jnp.stack(out)

    def closed_form_equilibrium(self) -> Float[np.ndarray, " n"]:
        return self.nash_equilibrium()

    def nash_equilibrium(self) -> Float[np.ndarray, " n"]:
        """``x* = -A⁻¹ c`` by a direct linear solve."""
        A, c = np.asarray(self.A), np.asarray(self.c)
        cond = np.linalg.cond(A)
        if not np.isfinite(cond) or cond > 1e13:
            raise EquilibriumNotFoundError(
                f"A is singular or nearly so (condition number {cond:.3g}); the game "
                "has no unique Nash equilibrium"
            )
        return np.linalg.solve(A, -c)
