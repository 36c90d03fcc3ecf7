"""The tables of an experiment file, as strict pydantic models (anything else is an error).

The models check types, ranges and the keys that go together; what needs the
game, the law or the graph built (names, gains, shapes) is checked when the
runs are built (:mod:`.plan`).
"""

from __future__ import annotations

import inspect
import math
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    field_validator,
    model_validator,
)

from ...edge.simulate import SOLVERS
from ...laws import LAWS
from ...models.network import EventTrigger
from ...models.plant import PLANT_KINDS
from .messages import bad_value, custom, options, show

__all__ = [
    "BATCH_KEYS",
    "ConstraintsConfig",
    "GRAPH_KINDS",
    "MAX_SAMPLES",
    "Experiment",
    "GameConfig",
    "GraphConfig",
    "LawConfig",
    "NoiseConfig",
    "PlantsConfig",
    "RunConfig",
    "COMMUNICATION_KEYS",
    "SaturationConfig",
    "TriggerConfig",
    "TrustConfig",
]

#: Keys whose sweep can run as one simulate_batch (gains are "law.gains.NAME").
BATCH_KEYS = ("run.x0", "run.v0")

GRAPH_KINDS = ("ring", "path", "star", "complete", "random_regular", "edges")

#: The keys of ``[run]`` that make a run communicate (ns.simulate's trigger=, delay=, ...).
COMMUNICATION_KEYS = ("trigger", "delay", "loss", "quantum")

#: Most saved times of a run (``run.samples``): each is a row of its CSV file.
MAX_SAMPLES = 10_000_000

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Probability = Annotated[float, Field(ge=0, lt=1)]


def _numbers(value: Any, what: str) -> Any:
    """A list of finite numbers (as floats) or ``"zeros"``; anything else is an error."""
    if value is None or (isinstance(value, str) and value == "zeros"):
        return value
    if isinstance(value, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    ):
        return [float(v) for v in value]
    raise custom(f"expected {what} or 'zeros', got {show(value)}")


def _factory_name(value: str, example: str) -> str:
    """``"module:callable"`` (``"module:Class.method"`` too), every part an identifier."""
    module, sep, attr = value.partition(":")
    parts = module.split(".") + attr.split(".")
    if not sep or not all(p.isidentifier() for p in parts):
        raise custom(f"expected 'module:callable', e.g. {example!r}, got {value!r}")
    return value


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class GameConfig(_Table):
    """``[game]``: the factory that builds the game and its keyword arguments."""

    factory: str
    args: dict[str, Any] = Field(default_factory=dict)
    path: str | None = None

    @field_validator("factory")
    @classmethod
    def _module_colon_callable(cls, value: str) -> str:
        return _factory_name(value, "nashseek.games:connectivity_game")


class GraphConfig(_Table):
    """``[graph]``: a standard topology on the game's players, or an edge list."""

    kind: Literal["ring", "path", "star", "complete", "random_regular", "edges"]
    edges: list[list[int]] | None = None
    degree: Annotated[int, Field(ge=0)] | None = None
    seed: Annotated[int, Field(ge=0)] | None = None

    @field_validator("edges", mode="before")
    @classmethod
    def _pairs(cls, value: Any) -> Any:
        for k, edge in enumerate(value if isinstance(value, list) else []):
            if not (
                isinstance(edge, list)
                and len(edge) == 2
                and all(isinstance(i, int) and not isinstance(i, bool) for i in edge)
            ):
                raise bad_value(
                    str(k), f"expected a pair [i, j] of 0-based player indices, got {show(edge)}"
                )
        return value

    @model_validator(mode="before")
    @classmethod
    def _fill(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        if "kind" not in data:
            if "edges" not in data:
                raise bad_value(
                    "kind",
                    f"required key is missing; give kind = one of "
                    f"{options(GRAPH_KINDS)}, or edges = [[i, j], ...]",
                )
            data["kind"] = "edges"
        if data["kind"] == "random_regular" and "seed" not in data:
            data["seed"] = 0
        return data

    @model_validator(mode="after")
    def _consistent(self) -> GraphConfig:
        if self.kind == "edges" and self.edges is None:
            raise bad_value(
                "edges",
                "required key is missing for kind = 'edges' (a list of "
                "[i, j] pairs of 0-based player indices)",
            )
        if self.kind != "edges" and self.edges is not None:
            raise bad_value("edges", f"only with kind = 'edges', not kind = {self.kind!r}")
        if self.kind == "random_regular" and self.degree is None:
            raise bad_value("degree", "required key is missing for kind = 'random_regular'")
        if self.kind != "random_regular":
            for key in ("degree", "seed"):
                if getattr(self, key) is not None:
                    raise bad_value(
                        key, f"only with kind = 'random_regular', not kind = {self.kind!r}"
                    )
        return self


class LawConfig(_Table):
    """``[law]``: a named law, or the factory that builds one; (some of) its gains; and what
    the plant receives for its command (``input_map``: ``"direct"``, the command itself;
    ``"computed_torque"`` or ``"passivity_based"`` for robot players, docs/robots.md)."""

    name: str | None = None
    factory: str | None = None
    args: dict[str, Any] | None = None
    path: str | None = None
    gains: dict[str, Positive] = Field(default_factory=dict)
    input_map: Literal["direct", "computed_torque", "passivity_based"] = "direct"

    @field_validator("factory")
    @classmethod
    def _module_colon_callable(cls, value: str | None) -> str | None:
        return None if value is None else _factory_name(value, "my_law:make")

    @model_validator(mode="after")
    def _name_or_factory(self) -> LawConfig:
        if self.name is None and self.factory is None:
            raise bad_value(
                "name",
                f"required key is missing; give name = one of {options(LAWS)}, or "
                "factory = 'module:callable' (a function that returns a nashseek.SeekingLaw)",
            )
        if self.name is not None and self.factory is not None:
            raise bad_value(
                "factory",
                f"give either name or factory, not both (name = {self.name!r} is a law of "
                "nashseek.laws.LAWS; a factory builds a law of its own)",
            )
        if self.name is not None:
            for key in ("args", "path"):
                if getattr(self, key) is not None:
                    raise bad_value(
                        key,
                        f"only with factory = 'module:callable', not with name = {self.name!r}",
                    )
        return self


class NoiseConfig(_Table):
    """``run.noise``: measurement noise and the seed of its Brownian path."""

    sigma_x: NonNegative = 0.0
    sigma_v: NonNegative = 0.0
    tau: Positive = 0.01
    kind: Literal["auto", "white", "coloured"] = "auto"
    seed: Annotated[int, Field(ge=0)] = 0


def _trigger_default(name: str) -> Any:
    """The default of ``ns.EventTrigger``'s argument ``name`` (``{}`` means its defaults)."""
    return inspect.signature(EventTrigger.__init__).parameters[name].default


class TriggerConfig(_Table):
    """``run.trigger``: event-triggered broadcasting, an ``ns.EventTrigger`` (``{}``: its
    defaults; ``period`` None: the run's check period)."""

    c0: NonNegative = _trigger_default("c0")
    c1: NonNegative = _trigger_default("c1")
    rate: NonNegative = _trigger_default("rate")
    period: Positive | None = _trigger_default("period")


class SaturationConfig(_Table):
    """``run.saturation``: bounded inputs."""

    bound: Positive
    kind: Literal["clip", "tanh"] = "clip"


class RunConfig(_Table):
    """``[run]``: initial state, horizon, saved times and the simulation options."""

    t1: Positive
    x0: list[float] | Literal["zeros"] | None = None
    v0: list[float] | Literal["zeros"] = "zeros"
    samples: Annotated[int, Field(ge=2)] = 201
    solver: str | None = None
    sample_period: Positive | None = None
    tolerance: Positive = 1e-4
    noise: NoiseConfig | None = None
    saturation: SaturationConfig | None = None
    trigger: TriggerConfig | None = None
    delay: Annotated[int, Field(ge=0)] | None = None
    loss: Probability | None = None
    loss_seed: Annotated[int, Field(ge=0)] | None = None
    quantum: Positive | None = None

    @field_validator("x0", "v0", mode="before")
    @classmethod
    def _vector(cls, value: Any) -> Any:
        return _numbers(value, "a list of numbers")

    @field_validator("samples")
    @classmethod
    def _bounded(cls, value: int) -> int:
        if value > MAX_SAMPLES:
            raise custom(
                f"expected at most {MAX_SAMPLES} saved times (each is a row of the run's CSV "
                f"file and is held in memory), got {value}"
            )
        return value

    @model_validator(mode="before")
    @classmethod
    def _fill(cls, data: Any) -> Any:
        if isinstance(data, dict) and "solver" not in data and "noise" not in data:
            data = {**data, "solver": "tsit5"}
        return data

    @field_validator("solver")
    @classmethod
    def _known_solver(cls, value: str | None) -> str | None:
        if value is not None and value not in SOLVERS:
            raise custom(f"expected one of {options(SOLVERS)}, got {value!r}")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> RunConfig:
        if self.noise is not None and self.solver is not None:
            raise bad_value(
                "solver",
                "a noisy run uses diffrax's SDE solver ShARK and takes "
                "no solver; remove run.solver",
            )
        if self.noise is not None and self.sample_period is not None:
            raise bad_value(
                "sample_period",
                "cannot be combined with run.noise: white noise "
                "has no value at a sampling instant",
            )
        if self.loss_seed is not None and self.loss is None:
            raise bad_value(
                "loss_seed", "seeds the lost messages of run.loss: give run.loss with it"
            )
        if self.noise is not None and (given := self.communication()):
            raise bad_value(
                given[0],
                "cannot be combined with run.noise: communication runs in sampled-data "
                "control, and white noise has no value at a sampling instant",
            )
        return self

    @property
    def key(self) -> int:
        """The seed of the run's randomness: ``noise.seed``, else ``loss_seed``, else 0."""
        if self.noise is not None:
            return self.noise.seed
        return 0 if self.loss_seed is None else self.loss_seed

    def communication(self) -> list[str]:
        """The communication keys this run gives (``trigger``, ``delay``, ...)."""
        return [k for k in COMMUNICATION_KEYS if getattr(self, k) is not None]


class PlantsConfig(_Table):
    """``[plants]``: the players' plants, one name per player (``kinds = ["double",
    "single", ...]``: a double integrator, eq. d1, a first-order player ``x' = u``, or a
    robot arm ``"two_link_arm"``, ``"pendulum"``), or a table with a name and the plant's
    numbers (``{kind = "two_link_arm", m1 = 1.2, l2 = 0.8}``); or a factory that returns a
    plant of one's own (an ``ns.AbstractPlant``, for every player) or a list of one plant or
    name per player."""

    kinds: list[str | dict[str, Any]] | None = None
    factory: str | None = None
    args: dict[str, Any] = Field(default_factory=dict)
    path: str | None = None

    @field_validator("kinds")
    @classmethod
    def _known_kinds(cls, value: list[str] | None) -> list[str] | None:
        for entry in value or ():
            kind = entry.get("kind") if isinstance(entry, dict) else entry
            if kind not in PLANT_KINDS:
                raise custom(
                    f"expected plant names among {options(PLANT_KINDS)}, or a table with one "
                    f"of them as kind and the plant's numbers, got {entry!r}"
                )
        return value

    @field_validator("factory")
    @classmethod
    def _module_colon_callable(cls, value: str | None) -> str | None:
        return None if value is None else _factory_name(value, "my_plants:make")

    @model_validator(mode="after")
    def _kinds_or_factory(self) -> PlantsConfig:
        if self.kinds is None and self.factory is None:
            raise bad_value(
                "kinds",
                "give kinds = [one name per player] or factory = 'module:callable' (a "
                "function that returns an ns.AbstractPlant or a list of one per player)",
            )
        if self.kinds is not None and self.factory is not None:
            raise bad_value("factory", "give either kinds or a factory, not both")
        return self


class ConstraintsConfig(_Table):
    """``[constraints]``: shared affine constraints ``A x ≤ b`` (``A`` and ``b``, or a factory
    that returns an ``ns.LinearConstraints`` or an ``ns.games.ConstrainedProblem``) and the
    gains of the dual dynamics of :func:`~nashseek.with_constraints`. With a game factory that
    returns a ``ConstrainedProblem`` the table may give the gains alone."""

    A: list[list[float]] | None = None
    b: list[float] | None = None
    factory: str | None = None
    args: dict[str, Any] = Field(default_factory=dict)
    path: str | None = None
    #: ``"auto"`` (the default of :func:`~nashseek.with_constraints`) or a number
    dual_gain: Positive | Literal["auto"] = "auto"
    consensus_gain: Positive | Literal["auto"] = "auto"
    copies: bool | None = None

    @field_validator("factory")
    @classmethod
    def _module_colon_callable(cls, value: str | None) -> str | None:
        return None if value is None else _factory_name(value, "nashseek.games:cournot_capacity")

    @model_validator(mode="after")
    def _matrix_or_factory(self) -> ConstraintsConfig:
        if (self.A is None) != (self.b is None):
            missing = "b" if self.b is None else "A"
            raise bad_value(missing, "required with " + ("A" if missing == "b" else "b")
                            + " (A x <= b: A a list of rows, b one number per row)")  # fmt: skip
        if self.A is not None and self.factory is not None:
            raise bad_value("factory", "give either A and b or a factory, not both")
        return self


class TrustConfig(_Table):
    """``[trust]``: the code beyond nashseek's and the file's own directory that its
    factories may run (see :mod:`.trust`); written by the file's author, on purpose."""

    factories: list[str] = Field(default_factory=list)
    paths: list[str] = Field(default_factory=list)
    any: bool = False

    @field_validator("factories")
    @classmethod
    def _module_names(cls, value: list[str]) -> list[str]:
        for k, name in enumerate(value):
            if not all(p.isidentifier() for p in name.split(".")):
                raise bad_value(
                    str(k), f"expected a module name such as 'mypackage', got {name!r}"
                )
        return value

    @field_validator("paths")
    @classmethod
    def _directories(cls, value: list[str]) -> list[str]:
        for k, path in enumerate(value):
            if not path:
                raise bad_value(str(k), "expected a directory, got ''")
        return value


class Experiment(_Table):
    """A whole experiment file: ``[game]``, ``[graph]``, ``[law]``, ``[run]``, ``[sweep]``,
    ``[trust]``.

    What :func:`~nashseek.experiments.config.load` returns also carries the runs it
    built and checked (its plan), which :func:`~nashseek.experiments.config.run`
    reuses; the plan is not part of the experiment's value (two experiments are
    equal when their tables are), of its dumps, or of its pickle.
    """

    game: GameConfig
    graph: GraphConfig | None = None
    law: LawConfig
    run: RunConfig
    plants: PlantsConfig | None = None
    constraints: ConstraintsConfig | None = None
    sweep: dict[str, list[Any]] = Field(default_factory=dict)
    trust: TrustConfig | None = None

    #: the plan built for this experiment (see .plan.plan_for); not part of its value
    _plan: Any = PrivateAttr(default=None)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Experiment):
            return NotImplemented
        return self.__dict__ == other.__dict__

    __hash__ = None  # type: ignore[assignment]  # (its tables hold dicts)

    def __getstate__(self) -> dict[Any, Any]:
        state = super().__getstate__()
        return {**state, "__pydantic_private__": {"_plan": None}}

    def to_dict(self, *, mode: str = "python") -> dict[str, Any]:
        """The experiment as a dict of tables (unset optional tables left out)."""
        return self.model_dump(mode=mode, exclude_none=True)

    def to_toml(self) -> str:
        """The experiment as TOML text (what ``config.toml`` holds; empty tables left out)."""
        data = self.to_dict()
        if not data["game"]["args"]:
            del data["game"]["args"]
        if not data["sweep"]:
            del data["sweep"]
        if "trust" in data:  # only what it trusts
            data["trust"] = {k: v for k, v in data["trust"].items() if v}
        return tomli_w.dumps(data)

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for v in self.sweep.values())

    @property
    def batched(self) -> bool:
        """Whether the sweep runs as one :func:`~nashseek.simulate_batch`."""
        if not self.sweep:
            return False
        return all(k in BATCH_KEYS or k.startswith("law.gains.") for k in self.sweep)

    @property
    def law_kind(self) -> str:
        """The name of the law (:attr:`~nashseek.SeekingLaw.kind`): ``law.name``, or
        the name of the law its factory built (the factory itself until it is built);
        the names joined by ``", "`` where the sweep changes the law."""
        plan = self._plan  # (a .plan.Plan, if one was built for this experiment as it is)
        if plan is not None and plan.snapshot == self.to_dict():
            return plan.law_kind
        return self.law.name if self.law.name is not None else str(self.law.factory)
