"""The plants: how each player moves under the input it receives.

The paper's players are double integrators ``x_i' = v_i``, ``v_i' = u_i`` (eq. d1,
:class:`DoubleIntegrator`). Players of mixed order (ref. [Y], Yin and Ye, "Distributed Nash
equilibrium computation for mixed-order multi-player games") add first-order players
``x_i' = u_i`` (:class:`SingleIntegrator`: a software agent, a price, a velocity-controlled
robot), whose law feeds back no velocity estimate: ``u_i = -k1 ∂f_i/∂x_i(ξ_i)``.

A plant of one's own subclasses :class:`AbstractPlant`. :func:`player_plants` turns the
``plants=`` argument of every entry point (None, one plant, or one name or plant per
player) into the loop's one plant: a single plant where all players share one, else a
:class:`PlayerPlants` that applies each plant to its players' coordinates.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..domain._runge_kutta import runge_kutta_step
from ..errors import InputError

__all__ = [
    "AbstractPlant",
    "DoubleIntegrator",
    "SingleIntegrator",
    "PlayerPlants",
    "PlayerStack",
    "PLANT_KINDS",
    "player_plants",
    "is_double_integrator",
]


class AbstractPlant(eqx.Module):
    """The dynamics of the players a plant serves, on the arrays of their coordinates.

    Implement:

    - ``__call__(t, x, v, u) -> (dx, dv)``: the derivatives of the position ``x`` and the
      velocity slot ``v`` under the applied input ``u``, for the arrays of the coordinates
      the plant serves (vectorised: one entry per coordinate, the same shapes out as in);
    - ``step(x, v, u, dt) -> (x, v)`` (an ability): the exact state after ``dt`` with ``u``
      held (zero-order hold). A plant without it runs in sampled data too (``sample_period=``,
      :func:`~nashseek.analysis.max_sample_period`), by the default form of
      :meth:`held_step`: the classical Runge-Kutta method in substeps of at most
      ``sampled_substep`` (1 ms) and 5% of its field's time constant;
    - ``inverse_dynamics(x, w, a)`` (an ability): the input under which the plant at
      position ``x`` and velocity ``w`` has the acceleration ``a``, which the computed-torque
      input map needs (:func:`~nashseek.computed_torque`); the integrators have it;
    - ``check_at(x, where)``: refuse a model that is not valid at the positions ``x`` (a
      mass matrix that is not symmetric positive definite), called when a run is prepared;
    - the class variable ``per_player``: True where the plant acts on each player's
      coordinates as one vector (a robot arm's joints, :class:`~nashseek.EulerLagrange`):
      each player is then given the plant alone, on its own coordinates. False (the
      integrators) where it acts on each coordinate alike, so players share it;
    - the class variable ``feeds_velocity``: whether the law feeds back its velocity
      estimate ``ŵ_i`` for these players (True for a second-order plant; False for a
      first-order one, whose command is ``u_i = -k1 ∂f_i/∂x_i(ξ_i)``);
    - ``frozen_velocity(x, v)``: a boolean NumPy mask, shaped like ``v``, of the entries of
      ``v`` that are no state of the plant. A first-order plant has no velocity: its ``v``
      stays 0 with ``dv = 0``, and all its entries are frozen; the analysis removes them.
      By default every entry is frozen exactly when ``feeds_velocity`` is False.

    Gains of a plant are array leaves (fields), as for a law's parts; ``kind`` names the
    plant in results (the class name by default).
    """

    feeds_velocity: ClassVar[bool] = True
    kind: ClassVar[str] = ""
    per_player: ClassVar[bool] = False
    #: the longest substep of the default sampled-data form (:meth:`held_step`), seconds
    sampled_substep: ClassVar[float] = 1e-3

    @abc.abstractmethod
    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array) -> Any:
        """``(x', v')`` of the coordinates the plant serves."""

    def step(self, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any) -> Any:
        """Exact ``(x, v)`` after ``dt`` with ``u`` held (zero-order hold), if the plant has it."""
        raise NotImplementedError(f"the plant {self.label} has no exact sampled-data step")

    @property
    def has_step(self) -> bool:
        """Whether the plant implements :meth:`step` (its exact sampled-data step)."""
        return type(self).step is not AbstractPlant.step

    def held_step(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any) -> Any:
        """``(x, v)`` after ``dt`` with ``u`` held from ``t``: the exact :meth:`step` where the
        plant has one, else the Runge-Kutta method of order 4 in equal substeps (at most
        ``sampled_substep`` and 5% of the field's time constant at the sample)."""
        if self.has_step:
            return self.step(x, v, u, dt)

        def field(tau: Any, s: dict[str, jax.Array]) -> dict[str, jax.Array]:
            dx, dv = self(tau, s["x"], s["v"], u)
            return {"x": dx, "v": dv}

        out = runge_kutta_step(field, t, {"x": x, "v": v}, dt, self.sampled_substep)
        return out["x"], out["v"]

    def inverse_dynamics(self, x: jax.Array, w: jax.Array, a: jax.Array) -> jax.Array:
        """The input under which the plant at ``x`` moving at ``w`` accelerates at ``a``."""
        raise NotImplementedError(f"the plant {self.label} has no inverse dynamics")

    @property
    def has_inverse_dynamics(self) -> bool:
        """Whether the plant implements :meth:`inverse_dynamics`."""
        return type(self).inverse_dynamics is not AbstractPlant.inverse_dynamics

    def check_at(self, x: np.ndarray, where: str = "plants") -> None:
        """Raise :class:`~nashseek.errors.InputError` (naming ``where``) unless the plant's
        model is valid at the positions ``x`` of its coordinates; nothing to check by
        default."""

    def frozen_velocity(self, x: Any, v: Any) -> np.ndarray:
        """Which entries of ``v`` are no state of the plant."""
        return np.full(np.shape(v), not self.feeds_velocity, dtype=bool)

    def velocity_weight(self, n: int) -> np.ndarray | None:
        """The ``(n,)`` weight of the velocity estimate in the law's command, ``u = -k1 (∂_i
        f_i + w ŵ)``: None where it is 1 everywhere (the law runs as written)."""
        return None if self.feeds_velocity else np.zeros(n)

    @property
    def label(self) -> str:
        """The plant's name in results and messages."""
        return self.kind or type(self).__name__

    def player_kinds(self, n_players: int) -> tuple[str, ...]:
        """The plant's name for each player."""
        return (self.label,) * n_players


class DoubleIntegrator(AbstractPlant):
    """The players' dynamics of eq. (d1): ``x' = v``, ``v' = u``.

    ``u`` is the input the plant receives (after the actuator model).
    """

    kind: ClassVar[str] = "double"

    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array):
        """``(x', v')``."""
        return v, u

    def step(self, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        """Exact state after ``dt`` with ``u`` held constant (zero-order hold)."""
        return x + dt * v + 0.5 * dt**2 * u, v + dt * u

    def inverse_dynamics(self, x: jax.Array, w: jax.Array, a: jax.Array) -> jax.Array:
        """The input is the acceleration."""
        return a

    def frozen_velocity(self, x: Any, v: Any) -> np.ndarray:
        """Which entries of ``v`` are no state of the plant (none: every player has a velocity)."""
        return np.zeros(np.shape(v), dtype=bool)


class SingleIntegrator(AbstractPlant):
    """A first-order player: ``x' = u``; its velocity slot stays 0 (``v' = 0``).

    The law feeds back no velocity estimate for it (``u = -k1 ∂f_i/∂x_i(ξ_i)``, ref. [Y]),
    and every entry of its ``v`` is frozen (no state).
    """

    feeds_velocity: ClassVar[bool] = False
    kind: ClassVar[str] = "single"

    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array):
        """``(x', v') = (u, 0)``."""
        return u, jnp.zeros_like(v)

    def step(self, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        """Exact state after ``dt`` with ``u`` held: ``x + dt u``, ``v`` unchanged."""
        return x + dt * u, v

    def inverse_dynamics(self, x: jax.Array, w: jax.Array, a: jax.Array) -> jax.Array:
        """The command passes through (a first-order player's command is its velocity)."""
        return a


#: The plants that ``plants=`` names by string.
PLANT_KINDS: dict[str, type[AbstractPlant]] = {
    "double": DoubleIntegrator,
    "single": SingleIntegrator,
}


class PlayerPlants(AbstractPlant):
    """One plant per group of players, each applied to its players' coordinates.

    Built by :func:`player_plants` where the players do not all share one plant. Each
    group's coordinates are static indices: the plant is applied to the gathered slices and
    the results scattered back (jit- and vmap-friendly).
    """

    plants: tuple[AbstractPlant, ...]
    coordinates: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    kinds: tuple[str, ...] = eqx.field(static=True)
    size: int = eqx.field(static=True)

    def _apply(self, fn: Any, x: Any, v: Any, *rest: Any) -> tuple[Any, Any]:
        outs = (jnp.zeros_like(x), jnp.zeros_like(v))
        for plant, coords in zip(self.plants, self.coordinates, strict=True):
            i = np.asarray(coords, dtype=int)
            a, b = fn(plant, x[..., i], v[..., i], *(r[..., i] for r in rest))
            outs = (outs[0].at[..., i].set(a), outs[1].at[..., i].set(b))
        return outs

    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array):
        """``(x', v')``, each group's from its own plant."""
        return self._apply(lambda p, xi, vi, ui: p(t, xi, vi, ui), x, v, u)

    def step(self, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        """Each group's exact step (every plant must have one: see :attr:`has_step`)."""
        return self._apply(lambda p, xi, vi, ui: p.step(xi, vi, ui, dt), x, v, u)

    def held_step(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        """Each group's own sampled-data step (exact, or its default form)."""
        return self._apply(lambda p, xi, vi, ui: p.held_step(t, xi, vi, ui, dt), x, v, u)

    def inverse_dynamics(self, x: jax.Array, w: jax.Array, a: jax.Array) -> jax.Array:
        """Each group's input from its own inverse dynamics."""
        return self._apply(lambda p, xi, wi, ai: (p.inverse_dynamics(xi, wi, ai), ai), x, w, a)[0]

    @property
    def has_step(self) -> bool:
        return all(p.has_step for p in self.plants)

    @property
    def has_inverse_dynamics(self) -> bool:
        return all(p.has_inverse_dynamics for p in self.plants)

    def check_at(self, x: np.ndarray, where: str = "plants") -> None:
        x = np.asarray(x)
        for plant, coords in zip(self.plants, self.coordinates, strict=True):
            plant.check_at(x[..., np.asarray(coords, dtype=int)], where)

    @property
    def label(self) -> str:
        return "mixed (" + ", ".join(self.kinds) + ")"

    def frozen_velocity(self, x: Any, v: Any) -> np.ndarray:
        mask = np.zeros(np.shape(v), dtype=bool)
        x, v = np.asarray(x), np.asarray(v)
        for plant, coords in zip(self.plants, self.coordinates, strict=True):
            i = np.asarray(coords, dtype=int)
            mask[..., i] = np.asarray(plant.frozen_velocity(x[..., i], v[..., i]), dtype=bool)
        return mask

    def velocity_weight(self, n: int) -> np.ndarray | None:
        w = np.ones(n)
        for plant, coords in zip(self.plants, self.coordinates, strict=True):
            part = plant.velocity_weight(len(coords))
            if part is not None:
                w[np.asarray(coords, dtype=int)] = part
        return None if np.all(w == 1.0) else w

    def player_kinds(self, n_players: int) -> tuple[str, ...]:
        return self.kinds


def _plant_of(index: int, entry: Any) -> AbstractPlant:
    if isinstance(entry, str):
        cls = PLANT_KINDS.get(entry.lower())
        if cls is None:
            raise InputError(
                f"plants[{index}] = {entry!r} is not a known plant; the known names are "
                f"{sorted(PLANT_KINDS)}, or give an ns.AbstractPlant instance"
            )
        return cls()
    if isinstance(entry, AbstractPlant) and not isinstance(entry, PlayerPlants):
        return entry
    raise InputError(
        f"plants[{index}] must be a plant name ({', '.join(sorted(PLANT_KINDS))}) or an "
        f"ns.AbstractPlant instance, got {type(entry).__name__}"
    )


def _group_key(plant: AbstractPlant, dof: int) -> Any:
    """Players share a plant object where it has no numbers of its own (by its type),
    else where they were given the same instance. Per-player plants (robot arms) of one
    structure (class, functions, shapes) and as many coordinates are stacked into one
    :class:`PlayerStack`, whatever their numbers: each player keeps its own."""
    if plant.per_player:
        leaves, structure = jax.tree_util.tree_flatten(plant)
        return ("stack", structure, tuple(np.shape(a) for a in leaves), dof)
    return type(plant) if not jax.tree_util.tree_leaves(plant) else id(plant)


class PlayerStack(AbstractPlant):
    """Per-player plants of one structure, one per player of ``players``, their numbers
    stacked on a leading axis: applied to every player's ``dof`` coordinates at once
    (``jax.vmap`` over the players: one trace for a team of any size). Built by
    :func:`player_plants`."""

    plant: AbstractPlant
    players: tuple[int, ...] = eqx.field(static=True)
    dof: int = eqx.field(static=True)

    @classmethod
    def of(cls, plants: Sequence[AbstractPlant], players: Sequence[int], dof: int) -> PlayerStack:
        stacked = jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(b) for b in a]),
                                         *plants)  # fmt: skip
        return cls(plant=stacked, players=tuple(players), dof=int(dof))

    def one(self, k: int) -> AbstractPlant:
        """The plant of the ``k``-th player of the stack."""
        return jax.tree_util.tree_map(lambda a: a[k], self.plant)

    def _map(self, fn: Any, *arrays: Any) -> Any:
        p, d = len(self.players), self.dof
        shaped = [jnp.reshape(a, jnp.shape(a)[:-1] + (p, d)) for a in arrays]
        axes = (0,) + (-2,) * len(arrays)
        out = jax.vmap(fn, in_axes=axes, out_axes=-2)(self.plant, *shaped)
        return jax.tree_util.tree_map(lambda o: jnp.reshape(o, o.shape[:-2] + (p * d,)), out)

    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array):
        return self._map(lambda pl, xi, vi, ui: pl(t, xi, vi, ui), x, v, u)

    def step(self, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        return self._map(lambda pl, xi, vi, ui: pl.step(xi, vi, ui, dt), x, v, u)

    def held_step(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array, dt: Any):
        return self._map(lambda pl, xi, vi, ui: pl.held_step(t, xi, vi, ui, dt), x, v, u)

    def inverse_dynamics(self, x: jax.Array, w: jax.Array, a: jax.Array) -> jax.Array:
        return self._map(lambda pl, xi, wi, ai: pl.inverse_dynamics(xi, wi, ai), x, w, a)

    @property
    def has_step(self) -> bool:
        return self.plant.has_step

    @property
    def has_inverse_dynamics(self) -> bool:
        return self.plant.has_inverse_dynamics

    def check_at(self, x: np.ndarray, where: str = "plants") -> None:
        x, d = np.asarray(x), self.dof
        for k, player in enumerate(self.players):
            self.one(k).check_at(x[..., k * d : (k + 1) * d], f"{where}[{player}]")

    def frozen_velocity(self, x: Any, v: Any) -> np.ndarray:
        return np.asarray(self.one(0).frozen_velocity(x, v), dtype=bool)

    def velocity_weight(self, n: int) -> np.ndarray | None:
        return self.plant.velocity_weight(n)

    @property
    def label(self) -> str:
        return self.plant.label


def player_plants(plants: Any, n_players: int, owner: Any) -> AbstractPlant:
    """The loop's plant from the ``plants=`` argument of an entry point (the one check).

    ``plants`` is None (every player a :class:`DoubleIntegrator`), one
    :class:`AbstractPlant` or plant name for every player, or a list or tuple of one name
    (``"double"``, ``"single"``) or plant per player. Where all players share one plant it
    is returned itself (so all double integrators run exactly the paper's loop); else a
    :class:`PlayerPlants`. ``owner[c]`` is the player of coordinate ``c``.
    """
    if plants is None:
        return DoubleIntegrator()
    if isinstance(plants, PlayerPlants):
        if plants.size != np.size(owner) or len(plants.kinds) != n_players:
            raise InputError(
                f"plants was built for {len(plants.kinds)} players and {plants.size} "
                f"coordinates, but the game has {n_players} players and {np.size(owner)}"
            )
        return plants
    if isinstance(plants, AbstractPlant) and plants.per_player and n_players > 1:
        plants = [plants] * n_players  # (each player's arm on its own coordinates)
    elif isinstance(plants, str | AbstractPlant):
        return _plant_of(0, plants) if isinstance(plants, str) else plants
    if not isinstance(plants, Sequence):
        raise InputError(
            "plants must be None, an ns.AbstractPlant, or a list of one plant name "
            f"({', '.join(sorted(PLANT_KINDS))}) or plant per player, got "
            f"{type(plants).__name__}"
        )
    if len(plants) != n_players:
        raise InputError(
            f"plants has {len(plants)} entries but the game has {n_players} players: give "
            "one plant (or name) per player"
        )
    each = [_plant_of(i, p) for i, p in enumerate(plants)]
    owner = np.asarray(owner)
    groups: dict[Any, list[int]] = {}
    for i, plant in enumerate(each):
        groups.setdefault(_group_key(plant, int(np.sum(owner == i))), []).append(i)
    if len(groups) == 1 and not each[0].per_player:
        return each[0]
    members: list[AbstractPlant] = []
    for key, ps in groups.items():
        if each[ps[0]].per_player:
            members.append(PlayerStack.of([each[i] for i in ps], ps, key[-1]))
        else:
            members.append(each[ps[0]])
    coords = tuple(tuple(np.flatnonzero(np.isin(owner, ps)).tolist()) for ps in groups.values())
    return PlayerPlants(
        plants=tuple(members),
        coordinates=coords,
        kinds=tuple(p.label for p in each),
        size=int(owner.size),
    )


def is_double_integrator(plant: AbstractPlant) -> bool:
    """Whether ``plant`` is the paper's (every player a :class:`DoubleIntegrator`)."""
    return type(plant) is DoubleIntegrator
