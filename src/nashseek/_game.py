"""Games: costs, pseudo-gradient and its Jacobian.

A game of ``N`` players is given by costs ``f_i(x)``, where ``x`` is the flat
action vector of length ``n = sum(dims)`` and player ``i`` owns the block
``x[offsets[i]:offsets[i+1]]``. The seeking laws need two things from a game:

- the pseudo-gradient ``P(x) = [∂f_1/∂x_1, ..., ∂f_N/∂x_N]`` and its Jacobian
  ``H(x)`` (the paper's notation, Section II);
- *player gradients*: ``∂f_i/∂x_i`` evaluated at a point of player ``i``'s
  own choosing, for the distributed laws where player ``i`` evaluates its
  gradient at its estimate ``z_i`` of ``x`` (eq. dd2).

Both are pure JAX functions, so they can be jitted, vmapped and differentiated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import cached_property
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError

__all__ = ["Game", "QuadraticGame"]

Cost = Callable[[jax.Array], jax.Array]


def _check_dims(dims: Any, n_players: int | None) -> tuple[int, ...]:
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


class _GameBase:
    """What every game offers: layout of the action vector and gradients.

    Subclasses implement :meth:`player_gradients`.
    """

    dims: tuple[int, ...]

    def _init_layout(self, dims: tuple[int, ...]) -> None:
        self.dims = dims
        self.n_players = len(dims)
        self.n = int(sum(dims))
        self.offsets = np.concatenate([[0], np.cumsum(dims)]).astype(int)
        owner = np.repeat(np.arange(self.n_players), dims)
        owner.flags.writeable = False
        self.owner = owner  # owner[c] = the player who controls coordinate c

    # -- layout helpers --------------------------------------------------
    def block(self, i: int) -> slice:
        """The slice of the action vector that player ``i`` controls."""
        if not 0 <= i < self.n_players:
            raise InputError(f"player index must be in [0, {self.n_players}), got {i}")
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def split(self, x: Any) -> list[np.ndarray]:
        """Split a flat action vector (or a trajectory ``(..., n)``) into player blocks."""
        x = np.asarray(x)
        return [x[..., self.block(i)] for i in range(self.n_players)]

    def coordinate_labels(self, symbol: str = "x") -> list[str]:
        """Labels ``x1..xn`` in the order of the flat action vector."""
        return [f"{symbol}{c + 1}" for c in range(self.n)]

    def check_action(self, name: str, x: Any) -> np.ndarray:
        """Validate a flat action vector against this game's layout."""
        from ._validation import as_vector

        return as_vector(
            name,
            x,
            self.n,
            what=f" (sum(dims) = {self.n} for dims {self.dims})",
        )

    # -- gradients -------------------------------------------------------
    def player_gradients(self, points: jax.Array) -> jax.Array:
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
        raise NotImplementedError

    def pseudo_gradient(self, x: jax.Array) -> jax.Array:
        """``P(x) = [∂f_1/∂x_1(x), ..., ∂f_N/∂x_N(x)]``, shape ``(n,)``."""
        x = jnp.asarray(x)
        return self.player_gradients(jnp.broadcast_to(x, (self.n_players, self.n)))

    def jacobian(self, x: jax.Array) -> jax.Array:
        """``H(x) = ∂P/∂x`` (shape ``(n, n)``), by forward-mode autodiff."""
        return jax.jacfwd(self.pseudo_gradient)(jnp.asarray(x, dtype=jnp.float64))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_players={self.n_players}, dims={self.dims})"


class Game(_GameBase):
    """A game given by one cost function per player.

    Parameters
    ----------
    costs
        ``N`` callables ``f_i(x) -> scalar``; ``x`` is the flat action vector of
        length ``sum(dims)``. Write them with ``jax.numpy`` so that they can be
        differentiated and compiled.
    dims
        Action size of each player. ``None`` means every player has a scalar
        action (the paper's setting).

    Examples
    --------
    >>> import jax.numpy as jnp
    >>> import nashseek as ns
    >>> game = ns.Game([lambda x: (x[0] - 1) ** 2 + x[0] * x[1],
    ...                 lambda x: (x[1] + 1) ** 2], dims=[1, 1])
    >>> [round(float(p), 6) for p in game.pseudo_gradient(jnp.array([0.0, 0.0]))]
    [-2.0, 2.0]
    """

    def __init__(self, costs: Sequence[Cost], dims: Sequence[int] | None = None):
        if callable(costs):
            raise InputError(
                "costs must be a sequence of callables, one per player; "
                "for a single cost indexed by player use Game.from_indexed_cost"
            )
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
                raise InputError(f"costs[{i}] must be callable, got {type(f).__name__}")
        self._init_layout(_check_dims(dims, len(costs)))
        self.costs = costs
        self._indexed: Callable[[jax.Array, jax.Array], jax.Array] | None = None
        for i, f in enumerate(costs):
            self._check_scalar(f"costs[{i}]", f)

    @classmethod
    def from_indexed_cost(
        cls, cost: Callable[[jax.Array, jax.Array], jax.Array], dims: Sequence[int]
    ) -> Game:
        """Build a game from one cost ``cost(i, x)`` indexed by the player.

        The cost is traced once and vectorised over players with ``vmap``,
        rather than traced once per player, which is what large games need.
        ``i`` arrives as a traced integer, so index arrays with it
        (``weights[i]``) instead of branching on it in Python.
        """
        if not callable(cost):
            raise InputError(f"cost must be callable, got {type(cost).__name__}")
        dims_t = _check_dims(dims, None)
        game = cls.__new__(cls)
        game._init_layout(dims_t)
        game._indexed = cost
        game.costs = tuple(
            (lambda x, _i=i: cost(jnp.asarray(_i), x)) for i in range(game.n_players)
        )
        game._check_scalar("cost(i, x)", game.costs[0])
        return game

    def _check_scalar(self, name: str, f: Cost) -> None:
        probe = jax.ShapeDtypeStruct((self.n,), jnp.float64)
        try:
            out = jax.eval_shape(f, probe)
        except Exception as err:  # user code: report what failed and where
            raise InputError(
                f"{name} could not be evaluated on an action vector of shape ({self.n},) "
                f"(dims {self.dims}): {type(err).__name__}: {err}. Costs must be written "
                "with jax.numpy and take the flat action vector x."
            ) from err
        shape = getattr(out, "shape", None)
        if shape != ():
            raise InputError(
                f"{name} must return a scalar, but it returned shape {shape}; "
                "sum or index the output so that each cost is a single number"
            )

    def player_gradients(self, points: jax.Array) -> jax.Array:
        points = jnp.asarray(points)
        if self._indexed is not None:
            cost = self._indexed
            players = jnp.arange(self.n_players)
            full = jax.vmap(jax.grad(cost, argnums=1))(players, points)  # (N, n)
            return full[jnp.asarray(self.owner), jnp.arange(self.n)]
        parts = [jax.grad(f)(points[i])[self.block(i)] for i, f in enumerate(self.costs)]
        return jnp.concatenate(parts)


class QuadraticGame(_GameBase):
    """A game whose pseudo-gradient is affine: ``P(x) = A x + c``.

    The Nash equilibrium is the solution of ``A x* = -c``, the closed loops
    of all laws are linear, and the analysis functions use exact values.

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

    def __init__(self, A: Any, c: Any, dims: Sequence[int] | None = None):
        A = np.array(A, dtype=np.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise InputError(f"A must be a square matrix, got shape {A.shape}")
        n = A.shape[0]
        if not np.all(np.isfinite(A)):
            raise InputError("A must be finite")
        dims_t = _check_dims(dims, n if dims is None else None)
        if sum(dims_t) != n:
            raise InputError(
                f"dims {dims_t} add up to {sum(dims_t)} but A is {n}x{n}: "
                "sum(dims) must equal the size of A"
            )
        from ._validation import as_vector

        c = as_vector("c", c, n, what=f" (A is {n}x{n})")
        A.flags.writeable = False
        c.flags.writeable = False
        self.A = A
        self.c = c
        self._init_layout(dims_t)

    @cached_property
    def costs(self) -> tuple[Cost, ...]:
        """Costs whose pseudo-gradient is ``A x + c``.

        ``f_i(x) = ½ x_iᵀ A_ii x_i + x_iᵀ (Σ_{j≠i} A_ij x_j + c_i)``; this needs
        every diagonal block ``A_ii`` to be symmetric.
        """
        out = []
        for i in range(self.n_players):
            b = self.block(i)
            Aii = self.A[b, b]
            if not np.allclose(Aii, Aii.T):
                raise InputError(
                    f"A's diagonal block for player {i} is not symmetric, so no cost "
                    "function has this pseudo-gradient; the game is defined by P only"
                )
            rows = jnp.asarray(self.A[b])
            Aii_j = jnp.asarray(Aii)
            ci = jnp.asarray(self.c[b])

            def f(x, b=b, rows=rows, Aii_j=Aii_j, ci=ci):
                xi = x[b]
                return 0.5 * xi @ Aii_j @ xi + xi @ (rows @ x - Aii_j @ xi + ci)

            out.append(f)
        return tuple(out)

    def player_gradients(self, points: jax.Array) -> jax.Array:
        points = jnp.asarray(points)
        own_points = points[jnp.asarray(self.owner)]  # (n, n): row c is owner(c)'s point
        return jnp.einsum("cj,cj->c", jnp.asarray(self.A), own_points) + jnp.asarray(self.c)

    def pseudo_gradient(self, x: jax.Array) -> jax.Array:
        return jnp.asarray(self.A) @ jnp.asarray(x) + jnp.asarray(self.c)

    def jacobian(self, x: jax.Array | None = None) -> jax.Array:
        """``H = A`` (constant)."""
        return jnp.asarray(self.A)

    def nash_equilibrium(self) -> np.ndarray:
        """``x* = -A⁻¹ c`` by a direct linear solve."""
        from .errors import EquilibriumNotFoundError

        cond = np.linalg.cond(self.A)
        if not np.isfinite(cond) or cond > 1e13:
            raise EquilibriumNotFoundError(
                f"A is singular or nearly so (condition number {cond:.3g}); the game "
                "has no unique Nash equilibrium"
            )
        return np.linalg.solve(self.A, -self.c)
