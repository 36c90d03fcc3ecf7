"""N-cluster games: coalitions of players that minimise the sum of their members' costs.

A :class:`ClusterGame` wraps a game of ``N`` players with costs ``f_i(x)`` and a
partition of the players into clusters (coalitions). Cluster ``c`` chooses the
actions ``x_c`` of all its members to minimise its total cost

.. math:: F_c(x) = \\sum_{i \\in c} f_i(x),

and the clusters play a Nash game against each other: ``x*`` is a cluster
(Nash) equilibrium when no cluster can lower its ``F_c`` by changing ``x_c``
alone. Its first-order condition is ``∂F_{c(i)}/∂x_i(x*) = 0`` for every player
``i``, where ``c(i)`` is player ``i``'s cluster (Ye, Hu and Lewis, Automatica
2018; Ye, Hu, Lewis and Xie, IEEE TAC 2019, cited by the paper (Ye, Yin and
Yin) as future work).

The cluster game is itself an :class:`~nashseek.AbstractGame`: its
"pseudo-gradient" has block ``i`` equal to ``∂F_{c(i)}/∂x_i``, so every seeking
law runs on it unchanged, and player ``i`` descends the partial of its
cluster's total cost with respect to its own action. Its
:meth:`~ClusterGame.decision_makers` are the clusters, so
:func:`~nashseek.nash_equilibrium` checks the second-order condition on the
Hessian of each ``F_c`` with respect to the whole cluster block ``x_c``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._validation import is_traced
from ..errors import EquilibriumNotFoundError, InputError
from .game import AbstractGame, Game, QuadraticGame

__all__ = ["ClusterGame", "check_clusters"]


def check_clusters(clusters: Any, n_players: int) -> tuple[tuple[int, ...], ...]:
    """Validate ``clusters``: a partition of the players ``0..n_players-1``.

    Each cluster is a non-empty sequence of player indices; every player is in
    exactly one cluster. Returns the clusters as tuples of Python ints, in the
    order given.
    """
    expected = (
        f"a partition of the {n_players} players: a sequence of non-empty sequences of "
        f"player indices in [0, {n_players}), each player in exactly one"
    )
    if isinstance(clusters, str | bytes) or not isinstance(clusters, Sequence | np.ndarray):
        raise InputError(f"clusters must be {expected}, got {type(clusters).__name__}")
    if len(clusters) == 0:
        raise InputError(f"clusters must be {expected}, got an empty sequence")
    out: list[tuple[int, ...]] = []
    seen: dict[int, int] = {}
    for c, members in enumerate(clusters):
        if isinstance(members, str | bytes) or not isinstance(members, Sequence | np.ndarray):
            raise InputError(
                f"clusters[{c}] must be a sequence of player indices, got "
                f"{type(members).__name__} ({expected})"
            )
        if len(members) == 0:
            raise InputError(f"clusters[{c}] is empty: clusters must be {expected}")
        row = []
        for i in members:
            if isinstance(i, bool | np.bool_) or not isinstance(i, int | np.integer):
                raise InputError(
                    f"clusters[{c}] must hold integer player indices, got {i!r} "
                    f"({type(i).__name__})"
                )
            if not 0 <= int(i) < n_players:
                raise InputError(
                    f"clusters[{c}] names player {int(i)}, but the game has players "
                    f"0 to {n_players - 1}: clusters must be {expected}"
                )
            if int(i) in seen:
                raise InputError(
                    f"player {int(i)} is in clusters[{seen[int(i)]}] and clusters[{c}]: "
                    f"clusters must be {expected}"
                )
            seen[int(i)] = c
            row.append(int(i))
        out.append(tuple(row))
    missing = sorted(set(range(n_players)) - set(seen))
    if missing:
        raise InputError(f"clusters leaves out player(s) {missing}: clusters must be {expected}")
    return tuple(out)


def _quadratic_cost(game: QuadraticGame, i: int, x: jax.Array) -> jax.Array:
    """Player ``i``'s cost of a quadratic game (see :attr:`QuadraticGame.costs`), in
    ``jax.numpy`` only, so that it can be traced with the game's numbers."""
    b = game.block(i)
    xi, Aii = x[b], game.A[b, b]
    return 0.5 * xi @ Aii @ xi + xi @ (game.A[b] @ x - Aii @ xi + game.c[b])


class ClusterGame(AbstractGame):
    """An N-cluster game: the players of ``game`` grouped into coalitions.

    Cluster ``c`` minimises ``F_c(x) = Σ_{i∈c} f_i(x)`` over its members'
    actions ``x_c``. As an :class:`~nashseek.AbstractGame`, block ``i`` of its
    pseudo-gradient is ``∂F_{c(i)}/∂x_i``; the Jacobian ``H`` of that
    pseudo-gradient has, as its diagonal block on cluster ``c``'s coordinates,
    the Hessian of ``F_c`` with respect to ``x_c``.

    Parameters
    ----------
    game
        The players and their costs: a :class:`~nashseek.Game` (or
        :class:`~nashseek.IndexedGame`), a :class:`~nashseek.QuadraticGame`
        (whose costs are ``f_i = ½ x_iᵀ A_ii x_i + x_iᵀ (Σ_{j≠i} A_ij x_j + c_i)``,
        so its diagonal blocks must be symmetric), or any game of your own with a
        ``costs`` attribute (one ``f_i(x)`` per player, in ``jax.numpy``).
    clusters
        A partition of the players: a sequence of non-empty sequences of player
        indices, each player in exactly one, e.g. ``[[0, 1], [2], [3, 4]]``.

    Attributes
    ----------
    costs
        The players' own costs ``f_i`` (those of ``game``): what each player
        evaluates, and what the distributed cluster laws
        (:class:`~nashseek.laws.ClusterConsensus`) let it use.
    cluster_costs
        The clusters' totals ``F_c``.

    Examples
    --------
    >>> import nashseek as ns
    >>> inner = ns.QuadraticGame([[2.0, 0.5, 0.0], [0.5, 2.0, 0.5], [0.0, 0.5, 2.0]],
    ...                          [-1.0, 0.0, 1.0])
    >>> game = ns.ClusterGame(inner, [[0, 1], [2]])
    >>> game.cluster_of(1), game.members(0)
    (0, (0, 1))
    >>> [round(float(v), 6) for v in ns.nash_equilibrium(game)]
    [0.590909, -0.181818, -0.454545]
    """

    game: AbstractGame
    clusters: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    dims: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, game: AbstractGame, clusters: Sequence[Sequence[int]]):
        if not isinstance(game, AbstractGame):
            raise InputError(
                f"game must be a nashseek game (ns.Game, ns.QuadraticGame, ...), got "
                f"{type(game).__name__}"
            )
        if isinstance(game, ClusterGame):
            raise InputError(
                "game is already a ClusterGame: give its inner game (.game) with a coarser "
                "partition instead of nesting clusters"
            )
        if not getattr(game, "has_gradients", True):
            raise InputError(
                f"game must know its gradients: a cluster differentiates its members' costs, "
                f"and {type(game).__name__} gives only their values"
            )
        if not isinstance(game, Game | QuadraticGame) and not hasattr(game, "costs"):
            raise InputError(
                f"game must give each player's cost f_i (a costs attribute), but "
                f"{type(game).__name__} has none: a cluster sums its members' costs. Write the "
                "game as ns.Game(costs, dims) or ns.QuadraticGame(A, c, dims)"
            )
        if isinstance(game, QuadraticGame) and not is_traced(game.A):
            game.costs  # noqa: B018 (refuses non-symmetric diagonal blocks: no costs)
        self.game = game
        self.clusters = check_clusters(clusters, game.n_players)
        self.dims = game.dims

    # -- the clusters ------------------------------------------------------
    @property
    def n_clusters(self) -> int:
        return len(self.clusters)

    @property
    def cluster_index(self) -> Int[np.ndarray, " N"]:
        """``cluster_index[i]``: the cluster of player ``i`` (read-only)."""
        out = np.empty(self.n_players, dtype=int)
        for c, members in enumerate(self.clusters):
            out[list(members)] = c
        out.flags.writeable = False
        return out

    def cluster_of(self, i: int) -> int:
        """The cluster of player ``i``."""
        self.block(int(i))  # a clear error for a bad index
        return int(self.cluster_index[int(i)])

    def members(self, c: int) -> tuple[int, ...]:
        """The players of cluster ``c``, in the order given."""
        if isinstance(c, bool) or not isinstance(c, int | np.integer):
            raise InputError(f"cluster index must be an integer, got {c!r}")
        if not 0 <= int(c) < self.n_clusters:
            raise InputError(f"cluster index must be in [0, {self.n_clusters}), got {c}")
        return self.clusters[int(c)]

    def cluster_coordinates(self, c: int) -> Int[np.ndarray, " k"]:
        """The coordinates of the action vector that cluster ``c`` controls, ``x_c``."""
        idx = np.arange(self.n)
        return np.concatenate([idx[self.block(i)] for i in self.members(c)])

    def decision_makers(self) -> tuple[tuple[str, np.ndarray], ...]:
        """The clusters: the second-order condition is checked on each ``∂²F_c/∂x_c²``."""
        return tuple((f"cluster {c}", self.cluster_coordinates(c)) for c in range(self.n_clusters))

    # -- costs -------------------------------------------------------------
    def cost(self, i: int, x: jax.Array) -> jax.Array:
        """Player ``i``'s own cost ``f_i(x)``."""
        game = self.game
        if isinstance(game, QuadraticGame):
            return _quadratic_cost(game, int(i), x)
        if isinstance(game, Game):
            return game.cost(int(i), x)
        return game.costs[int(i)](x)  # type: ignore[attr-defined]

    def cluster_cost(self, c: int, x: jax.Array) -> jax.Array:
        """Cluster ``c``'s total cost ``F_c(x) = Σ_{i∈c} f_i(x)``."""
        return sum((self.cost(i, x) for i in self.members(c)), jnp.zeros(()))

    @property
    def costs(self) -> tuple[Callable[[jax.Array], jax.Array], ...]:
        """One callable ``f_i(x)`` per player: the players' own costs (not the totals)."""
        return tuple((lambda x, _i=i: self.cost(_i, x)) for i in range(self.n_players))

    @property
    def cluster_costs(self) -> tuple[Callable[[jax.Array], jax.Array], ...]:
        """One callable ``F_c(x)`` per cluster."""
        return tuple((lambda x, _c=c: self.cluster_cost(_c, x)) for c in range(self.n_clusters))

    # -- gradients ---------------------------------------------------------
    def cost_values(self, x: Float[ArrayLike, " n"], t: Any = None) -> Float[Array, " N"]:
        """What each player measures and minimises: its cluster's total ``F_{c(i)}(x)``."""
        totals = jnp.stack([F(jnp.asarray(x)) for F in self.cluster_costs])
        return totals[jnp.asarray(self.cluster_index)]

    @property
    def has_cost_functions(self) -> bool:
        return True

    def _mates(self) -> np.ndarray:
        """``S[r, s] = 1`` where coordinates ``r, s`` belong to two players of one cluster."""
        owner = self.owner
        cluster = self.cluster_index[owner]
        return (cluster[:, None] == cluster[None, :]) & (owner[:, None] != owner[None, :])

    def _quadratic_matrix(self, game: QuadraticGame) -> jax.Array:
        """The cluster pseudo-gradient's ``A`` of a quadratic game: ``A + S ⊙ Aᵀ`` (block
        ``(i, j)`` gains ``A_jiᵀ = ∂(∂f_j/∂x_i)/∂x_j`` for two players of one cluster)."""
        return game.A + jnp.asarray(self._mates(), dtype=game.A.dtype) * game.A.T

    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        """Block ``i``: ``∂F_{c(i)}/∂x_i`` at ``points[i]``."""
        points = jnp.asarray(points)
        if isinstance(self.game, QuadraticGame):
            M = self._quadratic_matrix(self.game)
            own = points[jnp.asarray(self.owner)]  # row r: the point of r's player
            return jnp.einsum("rj,rj->r", M, own) + self.game.c
        parts = []
        for i in range(self.n_players):
            b, c, point = self.block(i), self.cluster_of(i), points[i]
            grad = jax.grad(lambda xi, b=b, c=c, p=point: self.cluster_cost(c, p.at[b].set(xi)))
            parts.append(grad(point[b]))
        return jnp.concatenate(parts)

    def pseudo_gradient(self, x: Float[ArrayLike, " n"]) -> Float[Array, " n"]:
        """``[∂F_{c(i)}/∂x_i(x)]_i``: one gradient of each ``F_c``."""
        x = jnp.asarray(x)
        if isinstance(self.game, QuadraticGame):
            return self._quadratic_matrix(self.game) @ x + self.game.c
        out = jnp.zeros(self.n, dtype=x.dtype)
        for c in range(self.n_clusters):
            coords = self.cluster_coordinates(c)
            out = out.at[coords].set(jax.grad(lambda y, c=c: self.cluster_cost(c, y))(x)[coords])
        return out

    def cluster_partials(self, points: Float[Array, "N n"]) -> Float[Array, "N n"]:
        """Row ``j``: player ``j``'s own cost differentiated with respect to its whole
        cluster's actions, ``∂f_j/∂x_{c(j)}(points[j])``, and zero outside ``x_{c(j)}``.

        What player ``j`` can compute from its own cost alone; their sum over a cluster's
        members is that cluster's gradient (see :class:`~nashseek.laws.ClusterConsensus`).
        """
        points = jnp.asarray(points)
        cluster = self.cluster_index
        inside = cluster[:, None] == cluster[self.owner][None, :]  # (N, n): x_{c(j)} of row j
        if isinstance(self.game, QuadraticGame):
            # ∂f_j/∂x_j = A_j p + c_j on j's own block, ∂f_j/∂x_k = A_jkᵀ p_j elsewhere
            A, c = self.game.A, self.game.c
            own = jnp.asarray(self.owner[None, :] == np.arange(self.n_players)[:, None])
            mixed = jnp.where(own, points, 0.0) @ A
            return jnp.where(own, points @ A.T + c, mixed) * jnp.asarray(inside, dtype=A.dtype)
        rows = []
        for j in range(self.n_players):
            mask = np.zeros(self.n)
            mask[self.cluster_coordinates(self.cluster_of(j))] = 1.0
            rows.append(jax.grad(lambda y, j=j: self.cost(j, y))(points[j]) * mask)
        return jnp.stack(rows)

    # -- structure ---------------------------------------------------------
    def jacobian(self, x: Float[ArrayLike, " n"] | None = None) -> Float[Array, "n n"]:
        """``H``: constant for a quadratic inner game, else by forward-mode autodiff."""
        if isinstance(self.game, QuadraticGame):
            return self._quadratic_matrix(self.game)
        if x is None:
            raise InputError("x must be given: the Jacobian of this cluster game depends on x")
        return super().jacobian(x)

    def is_affine(self, *, seed: int = 0, n_checks: int = 3) -> bool:
        """True for a cluster game of a :class:`~nashseek.QuadraticGame`; otherwise checked
        on the cluster pseudo-gradient (see :meth:`AbstractGame.is_affine`)."""
        if isinstance(self.game, QuadraticGame):
            return True
        return super().is_affine(seed=seed, n_checks=n_checks)

    def as_quadratic(self) -> QuadraticGame:
        """The cluster pseudo-gradient as a :class:`~nashseek.QuadraticGame` ``A x + c``
        (for a cluster game of a quadratic game).

        With ``f_i = ½ x_iᵀ A_ii x_i + x_iᵀ (Σ_{j≠i} A_ij x_j + c_i)``, block ``(i, j)`` of
        the cluster's ``A`` is ``A_ii`` for ``i = j``, ``A_ij + A_jiᵀ`` for two players of
        one cluster and ``A_ij`` across clusters; ``c`` is unchanged.
        """
        if not isinstance(self.game, QuadraticGame):
            raise InputError(
                f"as_quadratic needs a cluster game of a QuadraticGame, not of "
                f"{type(self.game).__name__}"
            )
        game = self.game
        return QuadraticGame(np.asarray(self._quadratic_matrix(game)), game.c, self.dims)

    def closed_form_equilibrium(self) -> Float[np.ndarray, " n"] | None:
        """For a quadratic inner game, the linear solve ``A x* = -c`` of :meth:`as_quadratic`;
        otherwise None (:func:`~nashseek.nash_equilibrium` runs its root finder)."""
        if not isinstance(self.game, QuadraticGame):
            return None
        quad = self.as_quadratic()
        try:
            return quad.nash_equilibrium()
        except EquilibriumNotFoundError as err:
            raise EquilibriumNotFoundError(
                f"the cluster game has no unique equilibrium: {err}"
            ) from None

    def __repr__(self) -> str:
        return f"ClusterGame(n_players={self.n_players}, clusters={list(self.clusters)})"
