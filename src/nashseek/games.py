"""Example games.

- :func:`connectivity_game`: the paper's Section V example, the connectivity
  control game of five mobile sensors with actions in the plane.
- :func:`random_quadratic_game`: strongly monotone random quadratic games,
  for tests and benchmarks.
- :class:`Cournot`: a Cournot oligopoly with a closed-form equilibrium, for
  large networks (the scale benchmark).
- :func:`cournot_firms`: an N-cluster game, a Cournot market whose firms each
  own several plants (a :class:`~nashseek.ClusterGame`).
- :func:`cournot_capacity` and :func:`sensor_network_disk`: games with shared constraints
  ``A x ≤ b``; they return a :class:`ConstrainedProblem` ``(game, constraints)`` for
  :func:`~nashseek.generalized_nash_equilibrium` (listed in :data:`CONSTRAINED`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._validation import as_real_array, as_vector, check_int, check_real
from .domain.cluster import ClusterGame
from .domain.constraints import ConstrainedProblem, LinearConstraints
from .domain.game import AbstractGame, Game, QuadraticGame, check_dims
from .errors import InputError

__all__ = [
    "connectivity_game",
    "connectivity_game_quadratic",
    "Cournot",
    "cournot_firms",
    "random_quadratic_game",
    "cournot_capacity",
    "sensor_network_disk",
    "mixed_order_market",
    "arm_formation",
    "MIXED_ORDER_PLANTS",
    "ConstrainedProblem",
    "PAPER_X0",
    "BUILTIN",
    "CONSTRAINED",
]

#: The initial actions of the paper's example (Section V).
PAPER_X0 = (-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5)

# f_i(x) = a_i1 x_i1² + b_i1 x_i1 + a_i2 x_i2² + b_i2 x_i2 + c_i + ‖x_i - x_{p(i)}‖²
_CONNECTIVITY = [
    # (a1, b1, a2, b2, const, partner) with 0-based players
    (1.0, 1.0, 2.0, 1.0, 1.0, 2),
    (3.0, 2.0, 3.0, 3.0, 2.0, 2),
    (5.0, 2.0, 5.0, 2.0, 3.0, 0),
    (6.0, 4.0, 6.0, 4.0, 4.0, 1),
    (8.0, 6.0, 8.0, 6.0, 5.0, 3),
]


def _connectivity_cost(i: int, partner: int):
    """f_i of the connectivity game; ``p`` holds the coefficient table (leaves)."""

    def f(x, p):
        xi, xp = x[2 * i : 2 * i + 2], x[2 * partner : 2 * partner + 2]
        return (
            jnp.sum(p["a"][i] * xi**2 + p["b"][i] * xi) + p["const"][i] + jnp.sum((xi - xp) ** 2)
        )

    return f


# built once, so that every connectivity_game() has the same static structure
_CONNECTIVITY_COSTS = tuple(
    _connectivity_cost(i, int(row[5])) for i, row in enumerate(_CONNECTIVITY)
)


def connectivity_game() -> Game:
    """The paper's numerical example: 5 mobile sensors, actions in R².

    Player ``i`` (1-based, as in the paper) has cost

    .. math::

        f_i(x) = a_{i1} x_{i1}^2 + b_{i1} x_{i1} + a_{i2} x_{i2}^2 + b_{i2} x_{i2}
                 + c_i + \\|x_i - x_{p(i)}\\|^2

    with partners ``p = (3, 3, 1, 2, 4)`` and coefficients from Section V of
    the paper. The flat action vector is ``[x_11, x_12, x_21, ..., x_52]``.
    The coefficients are the game's ``params`` (leaves) and the cost
    functions are built once, so every call returns a game that shares one
    compiled simulation. Its pseudo-gradient is affine, which
    :mod:`nashseek.analysis` detects, so the constants and rates it reports
    for this game are exact; the same game written as ``P(x) = A x + c`` is
    :func:`connectivity_game_quadratic`.
    """
    table = np.array(_CONNECTIVITY)
    params = {"a": table[:, [0, 2]], "b": table[:, [1, 3]], "const": table[:, 4]}
    return Game(_CONNECTIVITY_COSTS, dims=[2] * 5, params=params)


def connectivity_game_quadratic() -> QuadraticGame:
    """The same game as :func:`connectivity_game`, written as ``P(x) = A x + c``.

    Worked out by hand from the costs: ``∂f_i/∂x_ik = 2 a_ik x_ik + b_ik
    + 2 (x_ik - x_{p(i)k})``.
    """
    n = 10
    A = np.zeros((n, n))
    c = np.zeros(n)
    for i, (a1, b1, a2, b2, _const, p) in enumerate(_CONNECTIVITY):
        for k, (a, b) in enumerate(((a1, b1), (a2, b2))):
            r = 2 * i + k
            A[r, r] = 2 * a + 2
            A[r, 2 * p + k] = -2
            c[r] = b
    return QuadraticGame(A, c, dims=[2] * 5)


def random_quadratic_game(
    dims: Sequence[int],
    *,
    seed: int,
    monotonicity: float = 1.0,
    coupling: float = 1.0,
) -> QuadraticGame:
    """A random strongly monotone quadratic game ``P(x) = A x + c``.

    ``A = S + K + m I`` where ``S`` is random symmetric positive semidefinite,
    ``K`` random skew-symmetric (scaled by ``coupling``) and ``m =
    monotonicity``, so ``λ_min((A + Aᵀ)/2) >= m``. Each player's diagonal
    block stays symmetric, so the game has genuine costs.
    """
    dims = check_dims(dims, None)
    seed = check_int("seed", seed, minimum=0)
    monotonicity = check_real("monotonicity", monotonicity, positive=True)
    coupling = check_real("coupling", coupling, minimum=0.0)
    rng = np.random.default_rng(seed)
    n = sum(dims)
    G = rng.normal(size=(n, n)) / np.sqrt(n)
    S = G @ G.T
    K = rng.normal(size=(n, n)) * coupling / np.sqrt(n)
    K = K - K.T
    offsets = np.concatenate([[0], np.cumsum(dims)])
    for i in range(len(dims)):  # keep A_ii symmetric: remove skew part inside blocks
        b = slice(offsets[i], offsets[i + 1])
        K[b, b] = 0.0
    A = S + K + monotonicity * np.eye(n)
    c = rng.normal(size=n)
    return QuadraticGame(A, c, dims=dims)


class Cournot(AbstractGame):
    """A Cournot oligopoly: ``N`` firms choose quantities ``q_i`` (scalar actions).

    Inverse demand ``p(Q) = a - b Q`` with ``Q = Σ_j q_j``; firm ``i`` pays
    ``c_i q_i + d_i q_i²`` to produce, so its cost (to be minimised) is

    .. math:: f_i(q) = c_i q_i + d_i q_i^2 - q_i (a - b Q),

    with ``∂f_i/∂q_i = c_i + 2 d_i q_i - a + b Q + b q_i`` and
    ``H = b 1 1ᵀ + diag(b + 2 d)``, strongly monotone for ``b, d_i > 0``. The
    equilibrium is closed-form (Sherman-Morrison): ``q_i = (a - c_i - b Q)/(b + 2 d_i)``
    with ``Q = S_1/(1 + b S_0)``, ``S_0 = Σ 1/(b + 2 d_i)``,
    ``S_1 = Σ (a - c_i)/(b + 2 d_i)``.

    The player gradients are one vectorised expression (a row sum and a
    diagonal), never one traced function per player, so ``N`` in the
    thousands is fine. ``a``, ``b``, ``c`` and ``d`` are leaves.

    Parameters
    ----------
    a, b
        Demand intercept and slope (``b > 0``).
    c, d
        Per-firm linear and quadratic cost coefficients, shape ``(N,)`` (``d > 0``).
    """

    a: Float[Array, ""]
    b: Float[Array, ""]
    c: Float[Array, " N"]
    d: Float[Array, " N"]
    dims: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, a: Any, b: Any, c: Any, d: Any):
        self.a = jnp.asarray(check_real("a", a))
        self.b = jnp.asarray(check_real("b", b, positive=True))
        c = as_real_array("c", c, what="a vector of cost coefficients")
        if c.ndim != 1 or c.size == 0:
            raise InputError(f"c must be a non-empty vector, one entry per firm, got {c.shape}")
        d = as_vector("d", d, c.size, what=" (one per firm, like c)")
        if not np.all(d > 0):
            raise InputError("d must be positive: each firm's cost must be strictly convex")
        self.c, self.d = jnp.asarray(c), jnp.asarray(d)
        self.dims = (1,) * c.size

    @classmethod
    def random(cls, n_players: int, *, seed: int, a: float = 20.0) -> Cournot:
        """The benchmark market: ``b = 8/N``, ``c_i ~ U(1, 3)``, ``d_i ~ U(0.3, 0.6)``."""
        n_players = check_int("n_players", n_players, minimum=1)
        rng = np.random.default_rng(check_int("seed", seed, minimum=0))
        c = rng.uniform(1.0, 3.0, n_players)
        d = rng.uniform(0.3, 0.6, n_players)
        return cls(a, 8.0 / n_players, c, d)

    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        own = jnp.diagonal(points)  # z_ii: player i's point for its own quantity
        return self.c + 2 * self.d * own - self.a + self.b * jnp.sum(points, axis=1) + self.b * own

    def pseudo_gradient(self, x: Float[ArrayLike, " n"]) -> Float[Array, " n"]:
        x = jnp.asarray(x)
        return self.c + (2 * self.d + self.b) * x - self.a + self.b * jnp.sum(x)

    def own_gradient(self, i: int, point: Float[ArrayLike, " n"]) -> Float[Array, " 1"]:
        """Firm ``i``'s ``∂f_i/∂q_i`` at ``point`` (its own cost only), shape ``(1,)``."""
        return self.own_gradients([int(i)], jnp.asarray(point)[None, :])

    def own_gradients(
        self, players: Sequence[int], points: Float[ArrayLike, "m n"]
    ) -> Float[Array, " m"]:
        points = jnp.asarray(points)
        idx = np.asarray(players, dtype=int)
        for i in idx:
            self.block(int(i))  # a clear error for a bad index
        own = points[np.arange(idx.size), idx]  # firm players[k]'s own quantity in its point
        c, d = self.c[idx], self.d[idx]
        return c + 2 * d * own - self.a + self.b * jnp.sum(points, axis=1) + self.b * own

    def jacobian(self, x: Float[ArrayLike, " n"] | None = None) -> Float[Array, "n n"]:
        """``H = b 1 1ᵀ + diag(b + 2 d)`` (constant)."""
        return self.b * jnp.ones((self.n, self.n)) + jnp.diag(self.b + 2 * self.d)

    def closed_form_equilibrium(self) -> Float[np.ndarray, " n"]:
        a, b = float(self.a), float(self.b)
        c, d = np.asarray(self.c), np.asarray(self.d)
        w = 1.0 / (b + 2 * d)
        Q = np.sum((a - c) * w) / (1.0 + b * np.sum(w))
        return (a - c - b * Q) * w


def cournot_firms(
    plants: Sequence[int] = (2, 3, 2),
    *,
    a: float = 20.0,
    b: float = 1.0,
    c: Any = None,
    d: Any = None,
    seed: int = 0,
) -> ClusterGame:
    """A Cournot market whose firms each own several plants: an N-cluster game.

    Firm ``f`` owns ``plants[f]`` plants (the players, numbered firm by firm); plant
    ``p`` produces ``q_p`` at cost ``c_p q_p + d_p q_p²`` and sells at the price
    ``a - b Q``, ``Q = Σ q``. Its own cost is ``f_p(q) = c_p q_p + d_p q_p² - q_p (a - b Q)``
    (the plants' Nash game is :class:`Cournot`), and firm ``f`` minimises the total
    ``F_f = Σ_{p∈f} f_p``, its negative profit, over its plants' outputs. The firm's
    stationarity ``c_p + 2 d_p q_p - a + b Q + b Q_f = 0`` (``Q_f`` its total output)
    gives the cluster equilibrium in closed form: with ``W_f = Σ_{p∈f} 1/(2 d_p)``,
    ``C_f = Σ_{p∈f} c_p/(2 d_p)``, ``S_1 = Σ_f W_f/(1 + b W_f)`` and
    ``S_2 = Σ_f C_f/(1 + b W_f)``,

    .. math::

        Q = \\frac{a S_1 - S_2}{1 + b S_1}, \\quad
        Q_f = \\frac{(a - b Q) W_f - C_f}{1 + b W_f}, \\quad
        q_p = \\frac{a - c_p - b Q - b Q_f}{2 d_p}.

    The game is quadratic, so :func:`~nashseek.nash_equilibrium` solves it exactly
    (a linear solve, :meth:`~nashseek.ClusterGame.closed_form_equilibrium`).

    Parameters
    ----------
    plants
        The number of plants of each firm.
    a, b
        Demand intercept and slope (``b > 0``).
    c, d
        The plants' linear and quadratic cost coefficients (one per plant, ``d > 0``);
        by default drawn from ``U(1, 3)`` and ``U(0.3, 0.6)`` with ``seed``.
    seed
        Seed of the default ``c`` and ``d``.
    """
    if isinstance(plants, int | str) or not isinstance(plants, Sequence | np.ndarray):
        raise InputError(
            f"plants must be a sequence of plant counts, one per firm, got {plants!r}"
        )
    counts = [check_int(f"plants[{f}]", k, minimum=1) for f, k in enumerate(plants)]
    if not counts:
        raise InputError("plants must list at least one firm")
    n = sum(counts)
    rng = np.random.default_rng(check_int("seed", seed, minimum=0))
    c_default, d_default = rng.uniform(1.0, 3.0, n), rng.uniform(0.3, 0.6, n)
    c = c_default if c is None else as_vector("c", c, n, what=f" (one per plant, {n} plants)")
    d = d_default if d is None else as_vector("d", d, n, what=f" (one per plant, {n} plants)")
    if not np.all(d > 0):
        raise InputError("d must be positive: each plant's cost must be strictly convex")
    a = check_real("a", a)
    b = check_real("b", b, positive=True)
    A = b * np.ones((n, n)) + np.diag(b + 2 * d)
    firms = np.split(np.arange(n), np.cumsum(counts)[:-1])
    return ClusterGame(QuadraticGame(A, c - a), [f.tolist() for f in firms])


def cournot_capacity(
    n_firms: int = 4,
    *,
    capacity: float = 6.0,
    joint: float | None = 2.6,
    seed: int = 0,
) -> ConstrainedProblem:
    """A Cournot market whose firms share a production capacity: ``Σ q_i ≤ capacity``.

    The game is :meth:`Cournot.random` (``n_firms``, ``seed``); the constraints are the
    shared capacity and, unless ``joint`` is None, a cap ``q_0 + q_1 ≤ joint`` on the first
    two firms' joint output (say, one pipeline that they share). With the defaults the
    unconstrained equilibrium produces ``Q = 6.70`` in all and ``3.01`` by the first two
    firms, so both constraints are active at the variational GNE (multipliers 1.84 and 0.195,
    the shadow prices of capacity and pipeline).

    Parameters
    ----------
    n_firms
        The number of firms (at least 2 with ``joint``).
    capacity
        The shared capacity ``C`` of ``Σ q_i ≤ C``.
    joint
        The cap on ``q_0 + q_1``, or None for the capacity alone.
    seed
        The seed of :meth:`Cournot.random`'s cost coefficients.

    Returns
    -------
    ConstrainedProblem
        ``(game, constraints)``.
    """
    n_firms = check_int("n_firms", n_firms, minimum=1 if joint is None else 2)
    capacity = check_real("capacity", capacity)
    game = Cournot.random(n_firms, seed=seed)
    rows, rhs = [np.ones(n_firms)], [capacity]
    if joint is not None:
        rows.append(np.r_[1.0, 1.0, np.zeros(n_firms - 2)])
        rhs.append(check_real("joint", joint))
    return ConstrainedProblem(game, LinearConstraints(np.array(rows), np.array(rhs)))


def sensor_network_disk(
    radius: float = 0.2, *, centre: Sequence[float] = (0.0, 0.0), sides: int = 4
) -> ConstrainedProblem:
    """The paper's connectivity game with the team's centroid kept inside a disk.

    The disk of ``radius`` around ``centre`` is linearised by the regular polygon of
    ``sides`` sides inscribed in it, one half-plane per side:
    ``n_kᵀ (x̄ - centre) ≤ radius cos(π/sides)`` with the outward normals
    ``n_k = (cos 2πk/sides, sin 2πk/sides)`` and the centroid ``x̄ = (1/5) Σ_i x_i``
    (row ``k`` of ``A`` is ``n_kᵀ/5`` on every sensor's block). The unconstrained
    equilibrium's centroid is ``(-0.319, -0.317)``; with the defaults (a square of
    half-width 0.141) the GNE sits in its corner ``(-0.141, -0.141)``: the two sides facing
    the equilibrium, ``k = 2, 3``, are active.

    Parameters
    ----------
    radius
        The disk's radius (positive).
    centre
        The disk's centre in the plane.
    sides
        The number of sides of the polygon (at least 3).

    Returns
    -------
    ConstrainedProblem
        ``(connectivity_game(), constraints)``.
    """
    radius = check_real("radius", radius, positive=True)
    point = as_vector("centre", centre, 2, what=" (a point in the plane)")
    sides = check_int("sides", sides, minimum=3)
    angles = 2 * np.pi * np.arange(sides) / sides
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    game = connectivity_game()
    A = np.tile(normals, (1, game.n_players)) / game.n_players
    b = radius * np.cos(np.pi / sides) + normals @ point
    return ConstrainedProblem(game, LinearConstraints(A, b))


#: The players' plants of :func:`mixed_order_market`: firms 0 and 2 move physical output
#: (double integrators), sellers 1 and 3 set their output in software (first order).
MIXED_ORDER_PLANTS = ("double", "single", "double", "single")


def mixed_order_market() -> QuadraticGame:
    """A four-seller Cournot market of mixed order: players 1 and 3 are first-order.

    Inverse demand ``p(Q) = 10 - Q``; seller ``i`` pays ``c_i q_i + d_i q_i²`` with ``c = (1,
    2, 1.5, 2.5)``, ``d = (0.5, 0.5, 1, 1)``, so ``∂f_i/∂q_i = c_i - 10 + 2 d_i q_i + Q + q_i``
    (``P(q) = A q + c``). Sellers 0 and 2 are double integrators (eq. d1, physical
    output); sellers 1 and 3 are first-order, ``q_i' = u_i`` (software or price agents,
    ref. [Y]): run it with ``plants=ns.games.MIXED_ORDER_PLANTS`` (in a TOML file,
    ``[plants] kinds = ["double", "single", "double", "single"]``).
    """
    c = np.array([1.0, 2.0, 1.5, 2.5])
    d = np.array([0.5, 0.5, 1.0, 1.0])
    A = np.ones((4, 4)) + np.diag(2.0 * d + 1.0)
    return QuadraticGame(A, c - 10.0, dims=[1] * 4)


def arm_formation(
    n_arms: int = 5,
    *,
    lengths: Sequence[float] = (1.0, 0.8),
    reach: Sequence[float] = (0.4, 1.1),
    coupling: float = 0.5,
) -> Game:
    """A team of planar two-link arms whose tips hold a formation (robot players).

    Arm ``i`` stands at its base ``b_i`` on the ``x`` axis; its joints ``q_i = (q_i1, q_i2)``
    put its tip at ``p_i(q_i) = b_i + l1 (cos q_i1, sin q_i1) + l2 (cos(q_i1 + q_i2),
    sin(q_i1 + q_i2))`` (forward kinematics, as :meth:`~nashseek.TwoLinkArm.end_effector`).
    Each arm wants its tip at ``b_i + reach`` and level with its neighbours' tips (the bases
    only place the arms in a figure: the costs read the tips' heights and offsets):

        f_i(q) = ½ ‖p_i - b_i - reach‖² + (coupling / 2) Σ_{j = i ± 1} (p_i,y - p_j,y)²

    The tips' targets are reachable, so the equilibrium puts every tip at ``b_i + reach``;
    in joint space each arm reaches it elbow down or elbow up, so the game has several Nash
    equilibria: a run reaches the one of the basin it starts in, which
    :func:`~nashseek.nash_equilibrium` finds from the same start (``x0=``). ``q_i2 = 0``
    (the arm stretched) is a singular configuration. Run it with ``plants=[ns.TwoLinkArm(l1=l1,
    l2=l2) ...]`` (the same lengths) and :func:`~nashseek.computed_torque` or
    :func:`~nashseek.passivity_based` (see docs/robots.md).
    """
    n_arms = check_int("n_arms", n_arms, minimum=1)
    l1, l2 = (float(v) for v in as_vector("lengths", lengths, 2, what=" (l1, l2)"))
    if min(l1, l2) <= 0:
        raise InputError(f"lengths must be positive, got {(l1, l2)}")
    target = np.asarray(as_vector("reach", reach, 2, what=" (a point in the plane)"))
    if not abs(l1 - l2) < np.linalg.norm(target) < l1 + l2:
        raise InputError(
            f"reach = {target.tolist()} is out of the arms' reach: its distance from the base "
            f"must lie strictly between |l1 - l2| = {abs(l1 - l2):g} and l1 + l2 = {l1 + l2:g}"
        )
    coupling = check_real("coupling", coupling)
    if coupling < 0:
        raise InputError(f"coupling must be >= 0, got {coupling:g}")

    def tip(x: Any, i: int) -> Any:
        a, b = x[2 * i], x[2 * i] + x[2 * i + 1]
        return jnp.stack([l1 * jnp.cos(a) + l2 * jnp.cos(b), l1 * jnp.sin(a) + l2 * jnp.sin(b)])

    def cost(i: int):
        def f(x):
            own = tip(x, i)
            value = 0.5 * jnp.sum((own - target) ** 2)
            for j in (i - 1, i + 1):
                if 0 <= j < n_arms:
                    value = value + 0.5 * coupling * (own[1] - tip(x, j)[1]) ** 2
            return value

        return f

    return Game([cost(i) for i in range(n_arms)], dims=[2] * n_arms)


#: The built-in games by name (``nashseek games`` lists them; a TOML experiment names one as
#: ``factory = "nashseek.games:NAME"``).
BUILTIN = {
    f.__qualname__: f
    for f in (
        connectivity_game,
        connectivity_game_quadratic,
        Cournot,
        Cournot.random,
        cournot_firms,
        random_quadratic_game,
        mixed_order_market,
        arm_formation,
    )
}

#: The built-in games with shared constraints by name: each returns a
#: :class:`ConstrainedProblem` ``(game, constraints)`` (``nashseek games`` lists them too)
CONSTRAINED = {f.__qualname__: f for f in (cournot_capacity, sensor_network_disk)}
