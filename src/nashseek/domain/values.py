"""Games known only by the values of their costs.

A player in the field often measures the value of its own cost (a signal strength, a
price, the output of a simulator) without any formula for its gradient. A
:class:`ValueGame` holds one plain Python callable per player, ``f_i(x) -> float`` on a
NumPy action vector, and evaluates them through :func:`jax.pure_callback`, so that they
run inside a compiled simulation. Build it with :meth:`nashseek.Game.from_values`.

Such a game has no gradient: :attr:`ValueGame.has_gradients` is False, and everything
that needs ``∂f_i/∂x_i`` (the gradient-based laws, :func:`~nashseek.nash_equilibrium`,
the analysis) refuses it at its boundary with :func:`require_gradients`. The model-free
law :func:`~nashseek.extremum_seeking` runs on it, and on any game with ``costs``,
through :func:`cost_values`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, ClassVar, NamedTuple, NoReturn

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import InputError, SimulationError
from .abstract import AbstractGame, check_costs, check_dims

__all__ = ["ValueGame", "cost_values", "require_gradients", "MODEL_FREE_LAWS"]

#: What runs on a game given by values only (named in every refusal).
MODEL_FREE_LAWS = "ns.extremum_seeking(...)"


def require_gradients(game: Any, what: str) -> None:
    """Raise :class:`~nashseek.errors.InputError` if ``game`` has no gradients.

    ``what`` names the caller, e.g. ``"nash_equilibrium"`` or ``"the observer law"``.
    """
    if getattr(game, "has_gradients", True):
        return
    raise InputError(
        f"{what} needs the players' gradients ∂f_i/∂x_i, but this game is given by the "
        "values of its costs only (ns.Game.from_values): no gradient is known and none can "
        "be differentiated through a Python callable. Run a model-free law on it, which "
        f"uses only measured cost values: {MODEL_FREE_LAWS}"
    )


def cost_values(game: AbstractGame, x: Any, t: Any = None) -> Float[Array, " N"]:
    """``[f_1(x), ..., f_N(x)]``: every player's cost at the action profile ``x``
    (:meth:`AbstractGame.cost_values <nashseek.AbstractGame.cost_values>`).

    A :class:`ValueGame` evaluates all of them in one host callback; any other game
    through its ``costs`` (:class:`~nashseek.Game`, :class:`~nashseek.QuadraticGame`). In a
    :class:`~nashseek.ClusterGame` each player measures what it minimises, its cluster's
    total ``F_{c(i)}(x)``. ``t``, where known, is the time of the measurement.
    """
    return game.cost_values(x, t)


def _evaluate(
    costs: tuple[Callable[..., Any], ...], x: np.ndarray, t: np.ndarray, first: int = 0
) -> np.ndarray:
    """The host side of the callback: each cost on its own copy of the point, each value
    checked (:func:`_value_or_failure`); ``first`` is the index of ``costs[0]``."""
    x = np.asarray(x, dtype=np.float64)
    flat = x.reshape(-1, x.shape[-1])  # (a batch, from vmap with vmap_method="expand_dims")
    when = np.broadcast_to(np.asarray(t, dtype=np.float64), x.shape[:-1]).reshape(-1)
    out = np.empty((flat.shape[0], len(costs)))
    for k, p in enumerate(flat):
        for j, f in enumerate(costs):
            out[k, j] = _value_or_failure(first + j, f, p, float(when[k]))
    return out.reshape(*x.shape[:-1], len(costs))


class CostFailure(NamedTuple):
    """What a cost did wrong during a run: whose, where, when, and the exception it raised."""

    player: int
    point: np.ndarray
    t: float
    what: str
    cause: BaseException | None

    def message(self) -> str:
        when = "" if np.isnan(self.t) else f"t = {self.t:.6g}, "
        point = np.array2string(self.point, precision=4)
        return (
            f"the cost of player {self.player} (costs[{self.player}]) {self.what} at "
            f"{when}x = {point}: the run stopped there; each cost must return one finite "
            "number wherever the run takes the players"
        )


#: The failures the host callbacks saw, latest last (read by :func:`cost_failures_named`).
_FAILURES: list[CostFailure] = []
_FAILURES_LOCK = threading.Lock()


class _CostFailed(Exception):
    """Raised inside the host callback, to stop the compiled computation at once."""


def _problem(out: Any) -> tuple[str | None, float]:
    """What is wrong with a cost's output (None if nothing), and its value."""
    shape = np.shape(out)
    if shape != ():
        return f"returned shape {shape}, not one number", np.nan
    try:
        value = float(out)
    except (TypeError, ValueError):
        return f"returned a {type(out).__name__}, not a number", np.nan
    if not np.isfinite(value):
        return f"returned {value}", value
    return None, value


def _value_or_failure(i: int, f: Callable[..., Any], p: np.ndarray, t: float) -> float:
    try:
        out = f(p.copy())
    except Exception as err:  # user code: record whose cost failed, and keep the cause
        _fail(CostFailure(i, p.copy(), t, f"raised {type(err).__name__}: {err}", err))
    what, value = _problem(out)
    if what is not None:
        _fail(CostFailure(i, p.copy(), t, what, None))
    return value


def _fail(failure: CostFailure) -> NoReturn:
    with _FAILURES_LOCK:
        _FAILURES.append(failure)
    raise _CostFailed(failure.message()) from failure.cause


def take_failure() -> CostFailure | None:
    """The latest failure the host callbacks recorded (and forget them all)."""
    with _FAILURES_LOCK:
        latest = _FAILURES[-1] if _FAILURES else None
        _FAILURES.clear()
    return latest


@contextlib.contextmanager
def cost_failures_named() -> Iterator[None]:
    """Turn a computation stopped by a failing cost of a :class:`ValueGame` into a
    :class:`~nashseek.errors.SimulationError` that names the player, the point and the time,
    chained to the exception the cost raised (if it raised one)."""
    take_failure()  # (a stale one, from a computation that did not end here)
    try:
        yield
    except jax.errors.JaxRuntimeError as err:
        failure = take_failure()
        if failure is None:
            raise
        raise SimulationError(failure.message()) from (failure.cause or err)


class ValueGame(AbstractGame):
    """A game whose costs are only known by their values (see the module notes).

    Build it with :meth:`nashseek.Game.from_values`. Each cost is validated once, at a
    test point; it must return one finite number. The costs are Python callables on a
    NumPy array of shape ``(n,)`` (a copy: a cost may not keep or change it).

    Parameters
    ----------
    costs
        ``N`` callables ``f_i(x) -> float``; ``x`` is the flat action vector.
    dims
        Action size of each player; ``None`` means every player has a scalar action.
    test_point
        Where each cost is tried once at construction; by default a fixed point
        (normal numbers drawn with seed 0, scaled by 0.5). Give one inside the costs'
        domain if they are not defined everywhere.

    Examples
    --------
    >>> import numpy as np
    >>> import nashseek as ns
    >>> game = ns.Game.from_values([lambda x: float((x[0] - 1) ** 2 + x[0] * x[1]),
    ...                             lambda x: float((x[1] + 1) ** 2)], dims=[1, 1])
    >>> [float(v) for v in game.cost_values(np.array([0.0, 0.0]))]
    [1.0, 1.0]
    """

    dims: tuple[int, ...] = eqx.field(static=True)
    cost_functions: tuple[Callable[..., Any], ...] = eqx.field(static=True)

    has_gradients: ClassVar[bool] = False

    def __init__(
        self,
        costs: Sequence[Callable[..., Any]],
        dims: Sequence[int] | None = None,
        *,
        test_point: Any = None,
    ):
        costs = check_costs(costs)
        self.dims = check_dims(dims, len(costs))
        self.cost_functions = costs
        if test_point is None:
            point = 0.5 * np.random.default_rng(0).normal(size=self.n)
        else:
            point = self.check_action("test_point", test_point)
        for i in range(len(costs)):
            _check_value(i, costs[i], point)

    def cost_values(self, x: Any, t: Any = None) -> Float[Array, " N"]:
        """Every player's cost at ``x`` (shape ``(N,)``), in one host callback. A cost that
        raises, or returns anything but one finite number, stops the computation at once;
        :func:`cost_failures_named` then names the player, the point and the time ``t``."""
        x = jnp.asarray(x, dtype=jnp.float64)
        when = jnp.broadcast_to(jnp.asarray(np.nan if t is None else t, jnp.float64), x.shape[:-1])
        shape = jax.ShapeDtypeStruct((*x.shape[:-1], self.n_players), jnp.float64)
        costs = self.cost_functions
        return jax.pure_callback(
            lambda p, s: _evaluate(costs, p, s), shape, x, when, vmap_method="expand_dims"
        )

    @property
    def costs(self) -> tuple[Callable[[jax.Array], jax.Array], ...]:
        """One callable ``f_i(x)`` per player, each a host callback of its own."""
        return tuple((lambda x, _i=i: self._one_cost(_i, x)) for i in range(self.n_players))

    def _one_cost(self, i: int, x: Any) -> jax.Array:
        x = jnp.asarray(x, dtype=jnp.float64)
        f = self.cost_functions[i]
        shape = jax.ShapeDtypeStruct(x.shape[:-1], jnp.float64)
        when = jnp.full(x.shape[:-1], np.nan)
        return jax.pure_callback(
            lambda p, s: _evaluate((f,), p, s, first=i)[..., 0],
            shape, x, when, vmap_method="expand_dims",
        )  # fmt: skip

    def player_gradients(self, points: Float[Array, "N n"]) -> Float[Array, " n"]:
        require_gradients(self, "player_gradients")
        raise AssertionError  # (unreachable: a ValueGame has no gradients)

    def is_affine(self, *, seed: int = 0, n_checks: int = 3) -> bool:
        """False: nothing is known of a value game's structure."""
        return False


def _check_value(i: int, f: Callable[..., Any], point: np.ndarray) -> None:
    """Evaluate player ``i``'s cost once at ``point``; it must give one finite number."""
    where = f"at the test point x = {np.array2string(point, precision=3)}"
    try:
        out = f(point.copy())
    except Exception as err:  # user code: say whose cost failed, and keep the cause
        raise InputError(
            f"cost of player {i} (costs[{i}]) raised {type(err).__name__}: {err} {where}; "
            "pass test_point= inside the costs' domain if they are not defined there"
        ) from err
    what, _ = _problem(out)
    if what is not None:
        raise InputError(
            f"cost of player {i} (costs[{i}]) {what} {where}; each cost must return one "
            "finite number (sum or index an array output)"
        )
