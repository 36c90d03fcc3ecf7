"""One run's objects, built from its configuration with every check done.

The game and (optionally) the law come from factories, ``"module:callable"``, which
run as code: nashseek's own, a module under the experiment file's directory
(``path``, relative to it, by default that directory itself) or what the caller or the
file trusts (:mod:`.trust`); the graph from its kind; the closed loop is assembled as
:func:`~nashseek.simulate` will, without solving anything. Every error is a
:class:`~.messages.Bad` on its dotted key.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from ...domain.constraints import ConstrainedProblem, LinearConstraints
from ...domain.game import AbstractGame
from ...domain.graph import Graph
from ...edge.prepare import prepare
from ...errors import GraphError, InfeasibleConstraintsError, InputError
from ...laws import LAWS, SeekingLaw, with_constraints
from ...laws.torque import computed_torque, passivity_based
from ...models.actuator import saturation
from ...models.measurement import MeasurementNoise
from ...models.network import EventTrigger
from ...models.plant import PLANT_KINDS, AbstractPlant
from .messages import Bad, options
from .schema import (
    COMMUNICATION_KEYS,
    ConstraintsConfig,
    Experiment,
    GameConfig,
    GraphConfig,
    LawConfig,
    PlantsConfig,
    RunConfig,
)
from .trust import Factory, Trust, call_factory

__all__ = ["Context", "Point", "build_point", "factory_law"]

Cache = dict[str, Any]


@dataclass
class Point:
    """One run of the sweep: its configuration and the objects it needs."""

    params: dict[str, Any]
    config: Experiment
    game: AbstractGame
    law: Any
    graph: Graph | None
    x0: np.ndarray
    v0: np.ndarray
    noise: MeasurementNoise | None
    actuator: Any
    #: the ``ns.EventTrigger`` of ``run.trigger`` (None where there is none)
    trigger: EventTrigger | None = None
    #: the players' plants, from ``[plants]``: names (``kinds``) or what its factory returned
    #: (None: double integrators)
    plants: Any = None
    #: the shared constraints of ``[constraints]`` (or of the game factory's problem)
    constraints: LinearConstraints | None = None

    def communication(self) -> dict[str, Any]:
        """The keyword arguments of :func:`~nashseek.simulate` that make the run
        communicate (``trigger``, ``delay``, ``loss``, ``quantum``; those given)."""
        cfg = self.config.run
        given = {"trigger": self.trigger, "delay": cfg.delay, "loss": cfg.loss,
                 "quantum": cfg.quantum}  # fmt: skip
        return {k: v for k, v in given.items() if v is not None}

    def simulate_options(self) -> dict[str, Any]:
        """Every keyword argument of :func:`~nashseek.simulate` that the experiment sets
        for this run (but the game, the law, ``x0`` and ``t1``): the one list of the run
        options, which the checks, the runs in one process and the MPI runtime all use."""
        cfg = self.config.run
        return {
            "graph": self.graph,
            "v0": self.v0,
            "n_points": cfg.samples,
            "solver": cfg.solver,
            "sample_period": cfg.sample_period,
            "noise": self.noise,
            "key": cfg.key,
            "actuator": self.actuator,
            "plants": self.plants,
            **self.communication(),
        }


# -- factories -----------------------------------------------------------------


@dataclass
class Context:
    """What building a run needs beyond its configuration: the directory the factories'
    ``path`` is relative to (the experiment file's), the trust of :mod:`.trust`, and the
    cache of what was built (a factory is called once per distinct configuration)."""

    base_dir: Path
    trust: Trust = field(default_factory=Trust)
    cache: Cache = field(default_factory=dict)


def _build_game(
    config: GameConfig, ctx: Context
) -> tuple[AbstractGame, LinearConstraints | None, str | None]:
    """The game from its factory, the constraints where the factory returns a
    ``ConstrainedProblem`` (``ns.games.cournot_capacity``), and the directory its module
    came from (if it was used)."""
    call = Factory("game", config.factory, config.args, config.path)
    game, used = call_factory(call, ctx.base_dir, ctx.trust, "a game")
    constraints = None
    if isinstance(game, ConstrainedProblem):
        game, constraints = game
    if not isinstance(game, AbstractGame):
        raise Bad(
            "game.factory",
            f"{config.factory} returned a {type(game).__name__}, not a "
            "nashseek game (an ns.AbstractGame such as ns.Game, or an "
            "ns.games.ConstrainedProblem)",
        )
    return game, constraints, used


def _build_constraints(
    config: ConstraintsConfig | None, given: LinearConstraints | None, ctx: Context
) -> tuple[LinearConstraints | None, str | None]:
    """The shared constraints of ``[constraints]``, else those the game factory gave;
    checked feasible (a file whose constraints no action satisfies is refused); and the
    directory a ``[constraints] factory``'s module came from."""
    made, used = _table_constraints(config, given, ctx)
    if made is not None:
        try:
            made.check_feasible()
        except InfeasibleConstraintsError as err:
            where = "constraints" if config is not None else "game.factory"
            raise Bad(where, str(err)) from None
    return made, used


def _table_constraints(
    config: ConstraintsConfig | None, given: LinearConstraints | None, ctx: Context
) -> tuple[LinearConstraints | None, str | None]:
    if config is None:
        return given, None
    if given is not None and (config.factory is not None or config.A is not None):
        raise Bad(
            "constraints",
            "the game factory returns constraints of its own, and [constraints] gives "
            f"{'a factory' if config.factory is not None else 'A and b'} too: one would "
            "replace the other unseen. Keep only the table's gains (they apply to the "
            "game's constraints), or use a game factory without constraints",
        )
    if config.factory is not None:
        call = Factory("constraints", config.factory, config.args, config.path)
        made, used = call_factory(call, ctx.base_dir, ctx.trust, "constraints")
        made = made.constraints if isinstance(made, ConstrainedProblem) else made
        if not isinstance(made, LinearConstraints):
            raise Bad(
                "constraints.factory",
                f"{config.factory} returned a {type(made).__name__}, not an "
                "ns.LinearConstraints (or an ns.games.ConstrainedProblem)",
            )
        return made, used
    if config.A is None:
        if given is None:
            raise Bad(
                "constraints",
                "give A and b (A x <= b), or a factory = 'module:callable'; the game "
                "factory returns no constraints of its own",
            )
        return given, None
    try:
        return LinearConstraints(config.A, config.b), None
    except InputError as err:
        raise Bad("constraints.A", str(err)) from None


def _build_plants(config: PlantsConfig | None, ctx: Context) -> tuple[Any, str | None]:
    """The players' plants of ``[plants]`` (its names, or what its factory returns), and
    the directory the factory's module came from; None for double integrators."""
    if config is None:
        return None, None
    if config.factory is None:
        return [_plant_entry(k, entry) for k, entry in enumerate(config.kinds or ())], None
    call = Factory("plants", config.factory, config.args, config.path)
    made, used = call_factory(call, ctx.base_dir, ctx.trust, "plants")
    entries = made if isinstance(made, list | tuple) else [made]
    if not entries or not all(isinstance(e, AbstractPlant | str) for e in entries):
        raise Bad(
            "plants.factory",
            f"{config.factory} returned a {type(made).__name__}, not a plant: an "
            "ns.AbstractPlant (for every player) or a list of one plant or name per player",
        )
    return (list(made) if isinstance(made, list | tuple) else made), used


def _plant_entry(index: int, entry: str | dict[str, Any]) -> Any:
    """One entry of ``[plants] kinds``: a name, or a table of a name and the plant's numbers."""
    if isinstance(entry, str):
        return entry
    numbers = {k: v for k, v in entry.items() if k != "kind"}
    try:
        return PLANT_KINDS[entry["kind"]](**numbers)
    except TypeError as err:
        raise Bad(f"plants.kinds[{index}]", f"{entry['kind']}: {err}") from None
    except InputError as err:
        raise Bad(f"plants.kinds[{index}]", str(err)) from None


def _constrained(law: SeekingLaw, constraints: LinearConstraints | None, config: Experiment):
    """``law`` seeking under ``constraints`` (the gains of ``[constraints]``), or ``law``."""
    if constraints is None:
        return law
    table = config.constraints or ConstraintsConfig()
    try:
        return with_constraints(
            law, constraints, dual_gain=table.dual_gain, consensus_gain=table.consensus_gain,
            copies=table.copies,
        )  # fmt: skip
    except InputError as err:
        raise Bad("constraints", str(err)) from None


def factory_law(config: LawConfig, ctx: Context) -> tuple[SeekingLaw, str | None]:
    """The law from its factory (before ``gains``; built once per cache), and the directory
    its module came from."""
    key = ["law", config.model_dump(exclude={"gains"})]
    return cached(ctx.cache, key, lambda: _factory_law(config, ctx))


def _factory_law(config: LawConfig, ctx: Context) -> tuple[SeekingLaw, str | None]:
    assert config.factory is not None  # (LawConfig has a factory where it has no name)
    call = Factory("law", config.factory, config.args or {}, config.path)
    law, used = call_factory(call, ctx.base_dir, ctx.trust, "a law")
    if not isinstance(law, SeekingLaw):
        raise Bad(
            "law.factory",
            f"{config.factory} returned a {type(law).__name__}, not a nashseek law (an "
            "ns.SeekingLaw: k1 with a gradient-information part and a velocity-estimate part, "
            "e.g. ns.SeekingLaw(k1, ns.laws.FullInformation(), MyEstimate(...)))",
        )
    for gain, value in law.gains().items():
        if not isinstance(value, float):
            raise Bad(
                "law.factory",
                f"{config.factory} returned a law whose gain {gain!r} is not one number "
                f"({type(value).__name__}); an experiment's gains are numbers",
            )
    return law, used


def _unknown_gain(law: str, names: list[str], given: dict[str, Any]) -> None:
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise Bad(
            f"law.gains.{unknown[0]}",
            f"the {law} law has no gain {unknown[0]!r}; its gains are {', '.join(names)}",
        )


def _build_law(config: LawConfig, ctx: Context) -> tuple[SeekingLaw, str | None]:
    """The law with its gains, and the directory its factory's module came from."""
    if config.factory is not None:
        law, used = factory_law(config, ctx)
        _unknown_gain(law.kind, sorted(law.gains()), config.gains)
        try:
            return (law.with_gains(**config.gains) if config.gains else law), used
        except InputError as err:
            raise Bad("law.gains", str(err)) from None
    spec = LAWS.get(config.name or "")
    if spec is None:
        raise Bad("law.name", f"expected one of {options(LAWS)}, got {config.name!r}")
    _unknown_gain(spec.name, list(spec.gain_names), config.gains)
    try:
        return spec(**spec.gains(config.gains, name="law.gains")), None
    except InputError as err:
        raise Bad("law.gains", str(err)) from None


def _with_input_map(law: SeekingLaw, name: str) -> SeekingLaw:
    """``law`` with the input map ``[law] input_map`` names (``"direct"``: as it is)."""
    if name == "direct":
        return law
    return computed_torque(law) if name == "computed_torque" else passivity_based(law)


def _build_graph(config: GraphConfig, n_players: int) -> Graph:
    try:
        if config.kind == "edges":
            assert config.edges is not None  # (GraphConfig requires them with kind "edges")
            try:
                return Graph.from_edges(n_players, config.edges, name="edges")
            except GraphError as err:
                raise Bad("graph.edges", f"{err} (the game has {n_players} players)") from None
        if config.kind == "random_regular":
            d, seed = config.degree, config.seed
            try:
                g = nx.random_regular_graph(d, n_players, seed=seed)
            except nx.NetworkXError as err:
                raise Bad(
                    "graph.degree", f"no {d}-regular graph on {n_players} players: {err}"
                ) from None
            return Graph.from_networkx(g).renamed(f"random_regular({n_players}, {d}, seed={seed})")
        return getattr(Graph, config.kind)(n_players)
    except GraphError as err:
        raise Bad("graph.kind", f"{err} (the game has {n_players} players)") from None


def _vector(name: str, value: Any, game: AbstractGame) -> np.ndarray:
    n = game.n
    if isinstance(value, str):  # "zeros" (the schema allows no other string)
        return np.zeros(n)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise Bad(
            name,
            f"expected {n} numbers (sum(dims) = {n} for the game's dims "
            f"{list(game.dims)}), got {arr.size}",
        )
    return arr


def cached(cache: Cache, key: Any, build: Callable[[], Any]) -> Any:
    """``build()``, once per ``key`` (compared as JSON) in ``cache``."""
    text = json.dumps(key, sort_keys=True, default=repr)
    if text not in cache:
        cache[text] = build()
    return cache[text]


def _graph_for(config: Experiment, game: AbstractGame, law: SeekingLaw, cache: Cache):
    """The graph of ``config`` on the game's players, checked for the law if it needs one."""
    graph = None
    if config.graph is not None:
        graph_config = config.graph
        graph = cached(
            cache,
            ["graph", graph_config.model_dump(), game.n_players],
            lambda: _build_graph(graph_config, game.n_players),
        )
    if law.requires_graph:
        if graph is None:
            raise Bad(
                "graph",
                f"the {law.kind} law is distributed and needs a communication "
                'graph: add a [graph] table, e.g. kind = "ring"',
            )
        try:
            graph.check_for_distributed_law(game.n_players)
        except GraphError as err:
            raise Bad("graph", str(err)) from None
    return graph


def _signal_models(run_cfg: RunConfig) -> tuple[MeasurementNoise | None, Any]:
    """The measurement noise and the actuator of ``[run]`` (None where there is none)."""
    noise = actuator = None
    if run_cfg.noise is not None:
        cfg = run_cfg.noise
        try:
            noise = MeasurementNoise(cfg.sigma_x, cfg.sigma_v, tau=cfg.tau, kind=cfg.kind)
        except InputError as err:
            raise Bad("run.noise", str(err)) from None
    if run_cfg.saturation is not None:
        actuator = saturation(run_cfg.saturation.bound, run_cfg.saturation.kind)
    return noise, actuator


def _trigger(run_cfg: RunConfig) -> EventTrigger | None:
    """The ``ns.EventTrigger`` of ``run.trigger`` (None where there is none)."""
    cfg = run_cfg.trigger
    if cfg is None:
        return None
    try:
        return EventTrigger(cfg.c0, cfg.c1, cfg.rate, period=cfg.period)
    except InputError as err:
        raise Bad("run.trigger", str(err)) from None


def _check_loop(point: Point) -> None:
    """Prepare the run as simulate will (:func:`~nashseek.edge.prepare.prepare`: every check
    and default in one place), without solving anything."""
    run_cfg = point.config.run
    try:
        prepare(point.game, point.law, point.x0, run_cfg.t1, **point.simulate_options())
    except GraphError as err:
        raise Bad("graph", str(err)) from None
    except InputError as err:
        raise Bad(_run_key(str(err), point), str(err)) from None


def _run_key(text: str, point: Point) -> str:
    """The dotted key a message of :func:`prepare` is about (it names its argument)."""
    for name in ("sample_period", "solver", "samples", *COMMUNICATION_KEYS):
        if text.startswith(name):
            return f"run.{name}"
    if text.startswith("plants"):
        table = point.config.plants
        return "plants.factory" if table is not None and table.factory else "plants.kinds"
    if text.startswith("constraints"):
        return "constraints.A"
    if point.noise is not None and "nois" in text:
        return "run.noise"
    return "run"


def build_point(
    config: Experiment, params: dict[str, Any], ctx: Context
) -> tuple[Point, dict[str, str | None]]:
    """One run's objects, every check done; and the directories the game's and the law's
    factories came from (by table; None where not from ``base_dir`` or ``path``)."""
    game, given, game_dir = cached(
        ctx.cache, ["game", config.game.model_dump()], lambda: _build_game(config.game, ctx)
    )
    constraints, constraints_dir = cached(
        ctx.cache,
        ["constraints", config.game.model_dump(), _dump(config.constraints)],
        lambda: _build_constraints(config.constraints, given, ctx),
    )
    law, law_dir = _build_law(config.law, ctx)
    law = _constrained(_with_input_map(law, config.law.input_map), constraints, config)
    graph = _graph_for(config, game, law, ctx.cache)
    run_cfg = config.run
    if run_cfg.x0 is None:
        raise Bad("run.x0", f"required key is missing (a list of {game.n} numbers or 'zeros')")
    x0 = _vector("run.x0", run_cfg.x0, game)
    v0 = _vector("run.v0", run_cfg.v0, game)
    noise, actuator = _signal_models(run_cfg)
    plants, plants_dir = cached(
        ctx.cache,
        ["plants", _dump_plants(config.plants)],
        lambda: _build_plants(config.plants, ctx),
    )
    point = Point(params, config, game, law, graph, x0, v0, noise, actuator, _trigger(run_cfg),
                  plants, constraints)  # fmt: skip
    _check_loop(point)
    return point, {"game": game_dir, "law": law_dir, "plants": plants_dir,
                   "constraints": constraints_dir}  # fmt: skip


def _dump_plants(config: PlantsConfig | None) -> Any:
    return None if config is None else config.model_dump()


def _dump(config: ConstraintsConfig | None) -> Any:
    """The constraint-defining keys of ``[constraints]`` (not its gains), for the cache."""
    if config is None:
        return None
    return config.model_dump(include={"A", "b", "factory", "args", "path"})
