"""The checks of :func:`~nashseek.core.closed_loop.closed_loop`: its arguments, each named
in the message."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import is_traced
from ..domain.game import AbstractGame
from ..domain.values import require_gradients
from ..errors import GraphError, InputError
from ..laws._law import SeekingLaw
from ..laws.input_map import AbstractModelInputMap
from ..models.plant import AbstractPlant, player_plants
from ..models.schedule import GraphSchedule


def _check_init(name: str, value: Any, expected: tuple[int, ...]) -> jax.Array:
    if is_traced(value):
        if tuple(value.shape) != expected:
            raise InputError(f"init[{name!r}] must have shape {expected}, got {value.shape}")
        return value
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            f"init[{name!r}] must be an array of real numbers of shape {expected}, got {value!r}"
        ) from None
    if arr.shape != expected:
        raise InputError(f"init[{name!r}] must have shape {expected}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"init[{name!r}] must be finite")
    return jnp.asarray(arr)


def _model(name: str, value: Any, base: type, default: type) -> Any:
    """A signal model: ``default()`` when None, else an instance of ``base``."""
    if value is None:
        return default()
    if not isinstance(value, base):
        raise InputError(
            f"{name} must be an instance of a subclass of ns.{base.__name__}, got "
            f"{type(value).__name__}"
        )
    return value


def _check_schedule(schedule: GraphSchedule, n_players: int, horizon: Any) -> None:
    if schedule.n_players != n_players:
        raise GraphError(
            f"the schedule's graphs have {schedule.n_players} players but the game has "
            f"{n_players}: they must match"
        )
    if not schedule.union_connected:
        raise GraphError(
            "no graph of the schedule is connected and neither is their union: the players' "
            "estimates can never agree (the distributed laws need the union to be connected)"
        )
    if horizon is None:
        raise InputError(
            "horizon must be given with a GraphSchedule: it places the switches up to the "
            "final time (ns.simulate passes t1)"
        )


def _check_game_and_law(game: Any, law: Any) -> None:
    """A nashseek game and a seeking law, and a game with gradients where the law reads
    them (a game given by values only runs the model-free laws alone)."""
    if not isinstance(game, AbstractGame):
        raise InputError(
            "game must be a nashseek game (ns.Game, ns.QuadraticGame or a subclass of "
            f"ns.AbstractGame), got {type(game).__name__}"
        )
    if not isinstance(law, SeekingLaw):
        raise InputError(
            "law must be a seeking law such as ns.observer_based(k1=..., k2=..., k3=...) (the "
            f"argument was named strategy before 0.3), got {type(law).__name__}"
        )
    if law.gradient_info.uses_gradients:
        require_gradients(game, f"the {law.kind} law ({type(law.gradient_info).__name__})")


def _input_map_for(law: SeekingLaw, plant: AbstractPlant, game: AbstractGame) -> SeekingLaw:
    """``law`` with its input map's model resolved to one loop plant (given as ``plants=``
    is), after the map's own check that it can serve ``plant``."""
    input_map = law.input_map
    if isinstance(input_map, AbstractModelInputMap) and input_map.model is not None:
        model = input_map.model
        if not isinstance(model, AbstractPlant) or model.per_player:
            try:
                model = player_plants(model, game.n_players, game.owner)
            except InputError as err:
                raise InputError(f"{input_map.label} model: {err}") from None
        input_map = input_map.resolved(model)
        law = eqx.tree_at(lambda lw: lw.input_map, law, input_map)
    input_map.check(plant)
    return law
