"""Experiments written as TOML files: ``nashseek run EXPERIMENT.toml``.

A file names a game, a communication graph, a seeking law and how to run it,
and optionally a sweep over any of its values::

    [game]
    factory = "nashseek.games:Cournot"   # "module:callable", called with args
    args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0, 2.5], d = [0.4, 0.5, 0.3, 0.6] }

    [graph]                              # needed by the distributed laws
    kind = "ring"                        # ring, path, star, complete, random_regular, edges

    [law]
    name = "distributed_filter"          # one of nashseek.laws.LAWS
    gains = { k1 = 4.0 }                 # the law's defaults fill in the rest

    [run]
    t1 = 10.0
    x0 = "zeros"                         # or a list of sum(dims) numbers

    [sweep]
    "law.gains.k3" = [50.0, 100.0, 200.0]

The schema (every table and key; anything else is an error):

``[game]``
    ``factory``: ``"module:callable"`` (``"module:Class.method"`` works too),
    any importable callable that returns a nashseek game
    (:class:`~nashseek.AbstractGame`); the built-in games live in
    :mod:`nashseek.games`, e.g. ``"nashseek.games:connectivity_game"``.
    ``args``: a table of keyword arguments for it (default none).
    ``path``: a directory put at the front of ``sys.path`` while the factory
    is imported and called, relative to the TOML file (default: the TOML
    file's own directory), so ``factory = "my_game:make"`` finds ``my_game.py``
    beside the file. The resolved configuration records it, as an absolute
    path, when the module was found there.
``[graph]`` (optional; required by the distributed laws)
    ``kind``: ``"ring"``, ``"path"``, ``"star"``, ``"complete"``,
    ``"random_regular"`` (with ``degree`` and ``seed``, default 0; drawn by
    :func:`networkx.random_regular_graph`) or ``"edges"`` with
    ``edges = [[i, j], ...]`` (0-based player indices; ``kind`` may then be
    left out). The number of players is the game's.
``[law]``
    ``name``: one of :data:`nashseek.laws.LAWS`; ``gains``: a table of gains
    by the paper's names; the law's defaults fill in the others.
``[run]``
    ``t1`` (the horizon, required); ``x0`` (a list of ``sum(dims)`` numbers
    or ``"zeros"``; required unless swept); ``v0`` (likewise, default
    ``"zeros"``); ``samples`` (saved times from 0 to ``t1``, default 201);
    ``solver`` (a name of :data:`nashseek.edge.simulate.SOLVERS`, default
    ``"tsit5"``; a noisy run uses diffrax's SDE solver ShARK and takes no
    ``solver``); ``sample_period`` (sampled-data control); ``tolerance``
    (a run has converged when ``‖x(t1) - x*‖`` and ``‖v(t1)‖`` are below it,
    default ``1e-4``); ``noise = {sigma_x, sigma_v, tau, kind, seed}``
    (:class:`~nashseek.MeasurementNoise` and the seed of its Brownian path;
    defaults 0, 0, 0.01, ``"auto"``, 0); ``saturation = {bound, kind}``
    (:func:`~nashseek.saturation`, ``kind`` default ``"clip"``).
``[sweep]`` (optional)
    Dotted keys of the values above mapped to non-empty lists, e.g.
    ``"law.gains.k3" = [10, 40, 160]`` or ``"run.x0" = [[...], [...]]``. The
    runs are the Cartesian product (:func:`itertools.product`) of the lists
    in the order the keys are written, the last key varying fastest: run
    ``i`` is the ``i``-th tuple. When only gains, ``run.x0`` and ``run.v0``
    vary (and there is no ``sample_period`` or ``saturation``) the sweep runs
    as one :func:`~nashseek.simulate_batch`; otherwise as one
    :func:`~nashseek.simulate` per run. Either way member ``i`` equals
    ``ns.simulate`` of run ``i``'s configuration.

:func:`load` validates a file completely (types, names, the game, law and
graph it builds, and every shape) and raises
:class:`~nashseek.errors.InputError` with one line that names the file and
the dotted key, e.g. ``exp.toml: run.t1: expected a number, got 'ten'``.
:func:`run` simulates; :func:`save` writes ``config.toml`` (the resolved
experiment, every default filled in; loading it again gives the same
experiment), ``summary.json``, one CSV per run and the distance figure, all or
nothing.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import datetime
import hashlib
import importlib
import itertools
import json
import math
import os
import platform
import sys
import time
import tomllib
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

import jax
import networkx as nx
import numpy as np
import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .. import __version__
from .._validation import check_int
from ..core.closed_loop import closed_loop
from ..domain.equilibrium import nash_equilibrium
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..edge.batch import simulate_batch
from ..edge.result import SimulationResult
from ..edge.simulate import SOLVERS, check_noise_options, noise_measurement, simulate
from ..errors import GraphError, InputError, NashseekError, NashseekWarning, NumericalError
from ..laws import LAWS
from ..models.actuator import saturation
from ..models.measurement import MeasurementNoise
from ..plotting import new_axes
from ._files import output_directory

__all__ = [
    "Experiment",
    "ExperimentResult",
    "GameConfig",
    "GraphConfig",
    "LawConfig",
    "NoiseConfig",
    "RunConfig",
    "RunRecord",
    "SaturationConfig",
    "load",
    "loads",
    "run",
    "save",
]

Progress = Callable[[str], None]

#: Keys whose sweep can run as one simulate_batch (gains are "law.gains.NAME").
BATCH_KEYS = ("run.x0", "run.v0")

#: The max_steps of simulate (and simulate_batch), for the check of a noisy run.
_MAX_STEPS = 200_000

GRAPH_KINDS = ("ring", "path", "star", "complete", "random_regular", "edges")

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


def _bad_value(key: str, message: str) -> PydanticCustomError:
    """A validation error on ``key`` (relative to the table being validated)."""
    return PydanticCustomError("config", "{message}", {"message": message, "key": key})


def _numbers(value: Any, what: str) -> Any:
    """A list of finite numbers (as floats) or ``"zeros"``; anything else is an error."""
    if value is None or (isinstance(value, str) and value == "zeros"):
        return value
    if isinstance(value, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
    ):
        return [float(v) for v in value]
    raise PydanticCustomError(
        "config", "{message}", {"message": f"expected {what} or 'zeros', got {_show(value)}"}
    )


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
        module, sep, attr = value.partition(":")
        parts = module.split(".") + attr.split(".")
        if not sep or not all(p.isidentifier() for p in parts):
            raise PydanticCustomError(
                "config",
                "{message}",
                {
                    "message": f"expected 'module:callable', e.g. "
                    f"'nashseek.games:connectivity_game', got {value!r}"
                },
            )
        return value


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
                raise _bad_value(
                    str(k), f"expected a pair [i, j] of 0-based player indices, got {_show(edge)}"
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
                raise _bad_value(
                    "kind",
                    f"required key is missing; give kind = one of "
                    f"{_options(GRAPH_KINDS)}, or edges = [[i, j], ...]",
                )
            data["kind"] = "edges"
        if data["kind"] == "random_regular" and "seed" not in data:
            data["seed"] = 0
        return data

    @model_validator(mode="after")
    def _consistent(self) -> GraphConfig:
        if self.kind == "edges" and self.edges is None:
            raise _bad_value(
                "edges",
                "required key is missing for kind = 'edges' (a list of "
                "[i, j] pairs of 0-based player indices)",
            )
        if self.kind != "edges" and self.edges is not None:
            raise _bad_value("edges", f"only with kind = 'edges', not kind = {self.kind!r}")
        if self.kind == "random_regular" and self.degree is None:
            raise _bad_value("degree", "required key is missing for kind = 'random_regular'")
        if self.kind != "random_regular":
            for key in ("degree", "seed"):
                if getattr(self, key) is not None:
                    raise _bad_value(
                        key, f"only with kind = 'random_regular', not kind = {self.kind!r}"
                    )
        return self


class LawConfig(_Table):
    """``[law]``: a named law and (some of) its gains."""

    name: str
    gains: dict[str, Positive] = Field(default_factory=dict)


class NoiseConfig(_Table):
    """``run.noise``: measurement noise and the seed of its Brownian path."""

    sigma_x: NonNegative = 0.0
    sigma_v: NonNegative = 0.0
    tau: Positive = 0.01
    kind: Literal["auto", "white", "coloured"] = "auto"
    seed: Annotated[int, Field(ge=0)] = 0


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

    @field_validator("x0", "v0", mode="before")
    @classmethod
    def _vector(cls, value: Any) -> Any:
        return _numbers(value, "a list of numbers")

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
            raise PydanticCustomError(
                "config",
                "{message}",
                {"message": f"expected one of {_options(SOLVERS)}, got {value!r}"},
            )
        return value

    @model_validator(mode="after")
    def _consistent(self) -> RunConfig:
        if self.noise is not None and self.solver is not None:
            raise _bad_value(
                "solver",
                "a noisy run uses diffrax's SDE solver ShARK and takes "
                "no solver; remove run.solver",
            )
        if self.noise is not None and self.sample_period is not None:
            raise _bad_value(
                "sample_period",
                "cannot be combined with run.noise: white noise "
                "has no value at a sampling instant",
            )
        return self


class Experiment(_Table):
    """A whole experiment file: ``[game]``, ``[graph]``, ``[law]``, ``[run]``, ``[sweep]``."""

    game: GameConfig
    graph: GraphConfig | None = None
    law: LawConfig
    run: RunConfig
    sweep: dict[str, list[Any]] = Field(default_factory=dict)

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
        return tomli_w.dumps(data)

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for v in self.sweep.values())

    @property
    def batched(self) -> bool:
        """Whether the sweep runs as one :func:`~nashseek.simulate_batch`."""
        return _batchable(self)


# -- error messages ----------------------------------------------------------


class _Bad(Exception):
    """A semantic error on a dotted key (formatted as one line by :func:`_fail`)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key, self.message = key, message


def _options(names) -> str:
    return ", ".join(repr(n) for n in names)


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _join(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            part = str(part)
            shown = part if part.isidentifier() else json.dumps(part)
            out += f".{shown}" if out else shown
    return out or "(the file)"


def _submodel(annotation: Any) -> type[BaseModel] | None:
    """The table model a field holds (through ``X | None``), if it holds one."""
    for arg in (annotation, *get_args(annotation)):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _is_mapping(annotation: Any) -> bool:
    return get_origin(annotation) is dict


def _model_at(loc) -> type[BaseModel] | None:
    model: type[BaseModel] | None = Experiment
    for part in loc:
        if model is None or not isinstance(part, str) or part not in model.model_fields:
            return None
        model = _submodel(model.model_fields[part].annotation)
    return model


_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "list_type": "a list",
    "tuple_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "finite_number": "a finite number",
}


def _plain(error: Mapping[str, Any]) -> tuple[str, str]:
    """``(dotted key, plain message)`` of one pydantic error."""
    loc = list(error["loc"])
    ctx = error.get("ctx") or {}
    if "key" in ctx:  # a custom error on a key below the table that raised it
        loc += [int(p) if p.isdigit() else p for p in ctx["key"].split(".")]
    kind, value = error["type"], error.get("input")
    key = _join(loc)
    if kind == "config":
        return key, ctx["message"]
    if kind == "missing":
        model = _model_at(loc[:-1])
        held = model.model_fields.get(str(loc[-1])) if model is not None else None
        what = "table" if held is not None and _submodel(held.annotation) else "key"
        return key, f"required {what} is missing"
    if kind == "extra_forbidden":
        model = _model_at(loc[:-1])
        if model is None:
            return key, "unknown key"
        where = _join(loc[:-1]) if loc[:-1] else "the file"
        return key, f"unknown key ({where} takes {', '.join(model.model_fields)})"
    if kind in _EXPECTED:
        return key, f"expected {_EXPECTED[kind]}, got {_show(value)}"
    if kind == "literal_error":
        return key, f"expected one of {ctx['expected']}, got {_show(value)}"
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    if kind in bounds:
        limit = next(iter(ctx.values()))
        noun = "an integer" if isinstance(limit, int) else "a number"
        return key, f"expected {noun} {bounds[kind]} {limit:g}, got {_show(value)}"
    if kind in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        want = f"exactly {lo}" if lo == hi and lo is not None else None
        if want is None:
            want = f"at least {lo}" if kind == "too_short" else f"at most {hi}"
        return key, f"expected {want} item(s), got {_show(value)}"
    return key, str(error.get("msg", "invalid value"))


def _fail(source: str, key: str, message: str, context: str = "") -> InputError:
    return InputError(f"{source}: {key}{context}: {message}")


# -- loading -----------------------------------------------------------------


def load(path: str | os.PathLike) -> Experiment:
    """Read, validate and resolve an experiment file.

    Everything is checked here, before anything runs: the TOML syntax, the
    schema, the factory (imported and called), the law and its gains, the
    graph (built for the game's players) and every shape, for every point of
    the sweep. Returns the resolved :class:`Experiment` (every default filled
    in); a bad file raises :class:`~nashseek.errors.InputError` with one line
    naming the file and the dotted key.
    """
    source = os.fspath(path)
    file = Path(source)
    try:
        text = file.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{source}: is a directory, not an experiment file") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{source}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise InputError(f"{source}: cannot read ({err.strerror})") from None
    return loads(text, source=source, base_dir=file.resolve().parent)


def loads(
    text: str, *, source: str = "<string>", base_dir: str | os.PathLike | None = None
) -> Experiment:
    """:func:`load` of TOML text; ``base_dir`` stands for the file's directory (cwd)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{source}: invalid TOML: {err}") from None
    return _validate(data, source, Path.cwd() if base_dir is None else Path(base_dir))


def _validate(data: dict[str, Any], source: str, base_dir: Path) -> Experiment:
    try:
        experiment = Experiment.model_validate(data)
    except ValidationError as err:
        raise _fail(source, *_plain(err.errors()[0])) from None
    return _prepare(experiment, source, base_dir).experiment


# -- the plan: every run's objects, built and checked ---------------------------


@dataclass
class _Point:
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


@dataclass
class _Plan:
    experiment: Experiment  # resolved
    points: list[_Point]
    batched: bool
    notes: list[str]


def _sweep_points(experiment: Experiment) -> Iterator[dict[str, Any]]:
    keys = list(experiment.sweep)
    for values in itertools.product(*experiment.sweep.values()):
        yield dict(zip(keys, values, strict=True))


def _batchable(experiment: Experiment) -> bool:
    if not experiment.sweep or experiment.run.sample_period is not None:
        return False
    if experiment.run.saturation is not None:
        return False  # simulate_batch has no actuator model
    return all(k in BATCH_KEYS or k.startswith("law.gains.") for k in experiment.sweep)


def _check_sweep_key(key: str, values: list[Any], experiment: Experiment) -> None:
    where = f"sweep.{json.dumps(key)}"
    if not values:
        raise _Bad(where, "expected a non-empty list of values, got []")
    parts = key.split(".")
    if not all(parts):
        raise _Bad(where, "expected a dotted key such as 'law.gains.k1' or 'run.x0'")
    model: type[BaseModel] = Experiment
    for depth, part in enumerate(parts):
        prefix = ".".join(parts[:depth])
        names = [n for n in model.model_fields if not (model is Experiment and n == "sweep")]
        if part not in names:
            owner = prefix or "the file"
            raise _Bad(where, f"{owner} has no key {part!r} (it has {', '.join(names)})")
        annotation = model.model_fields[part].annotation
        sub = _submodel(annotation)
        rest = parts[depth + 1 :]
        if sub is not None:
            model = sub
            continue
        if not rest:
            return
        if _is_mapping(annotation) and (model, part) == (LawConfig, "gains"):
            gain_names: set[str] = set()
            for name in experiment.sweep.get("law.name", [experiment.law.name]):
                if isinstance(name, str) and name in LAWS:
                    gain_names |= set(LAWS[name].gain_names)
            if len(rest) > 1 or rest[0] not in gain_names:
                have = ", ".join(sorted(gain_names)) or "none"
                raise _Bad(
                    where,
                    f"the {experiment.law.name} law has no gain {rest[0]!r}; its gains are {have}",
                )
            return
        if _is_mapping(annotation):
            return  # game.args: passed to the factory as they are
        raise _Bad(where, f"{prefix}.{part} is a value, not a table".lstrip("."))
    return


def _set(data: dict[str, Any], key: str, value: Any) -> None:
    *tables, last = key.split(".")
    for part in tables:
        data = data.setdefault(part, {})
        if not isinstance(data, dict):  # pragma: no cover - the key check forbids this
            raise _Bad(key, "not a table")
    data[last] = copy.deepcopy(value)


def _describe_run(params: dict[str, Any], index: int) -> str:
    shown = ", ".join(f"{k} = {_show(v)}" for k, v in params.items())
    return f"run {index}: {shown}" if shown else f"run {index}"


def _describe_point(params: dict[str, Any], index: int) -> str:
    return f" (sweep {_describe_run(params, index)})"


def _prepare(experiment: Experiment, source: str, base_dir: Path) -> _Plan:
    """Check every run of ``experiment`` and build its objects (nothing is simulated)."""
    try:
        for key, values in experiment.sweep.items():
            _check_sweep_key(key, values, experiment)
    except _Bad as bad:
        raise _fail(source, bad.key, bad.message) from None
    base = experiment.to_dict()
    base.pop("sweep", None)
    cache: dict[str, Any] = {}
    points, found = [], set()
    swept = [k.split(".") for k in experiment.sweep]
    for index, params in enumerate(_sweep_points(experiment)):
        data = copy.deepcopy(base)
        for key, value in params.items():
            _set(data, key, value)
        context = _describe_point(params, index) if experiment.sweep else ""

        def in_sweep(loc, context=context, index=index) -> str:
            # name the run where the sweep is to blame: a swept key, or a later run
            loc = [str(p) for p in loc if p != ""]
            near = any(loc[: len(s)] == s or s[: len(loc)] == loc for s in swept)
            return context if near or index > 0 else ""

        try:
            config = Experiment.model_validate(data)
        except ValidationError as err:
            first = err.errors()[0]
            key, message = _plain(first)
            loc = list(first["loc"]) + (first.get("ctx") or {}).get("key", "").split(".")
            raise _fail(source, key, message, in_sweep(loc)) from None
        try:
            point, where = _build(config, params, base_dir, cache)
        except _Bad as bad:
            raise _fail(source, bad.key, bad.message, in_sweep(bad.key.split("."))) from None
        found |= where
        points.append(point)

    # the resolved experiment: defaults filled in, the factory's directory recorded
    resolved = experiment.to_dict()
    if "law.name" not in experiment.sweep:
        spec = LAWS[experiment.law.name]
        resolved["law"]["gains"] = spec.gains(experiment.law.gains, name="law.gains")
    if len(found) == 1 and "game.path" not in experiment.sweep:
        resolved["game"]["path"] = found.pop()
    resolved_experiment = Experiment.model_validate(resolved)
    notes = []
    if points[0].graph is not None and not LAWS[points[0].config.law.name].requires_graph:
        notes.append(
            f"the {points[0].config.law.name} law is not distributed: the graph is not used"
        )
    return _Plan(resolved_experiment, points, _batchable(experiment), notes)


@contextlib.contextmanager
def _on_sys_path(directory: Path) -> Iterator[None]:
    entry = str(directory)
    sys.path.insert(0, entry)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(entry)


def _found_in(module_name: str, directory: Path) -> bool:
    """Whether the top-level package of ``module_name`` was imported from ``directory``."""
    top = sys.modules.get(module_name.split(".")[0])
    origin = getattr(top, "__file__", None)
    if origin is None:
        return False
    origin = Path(origin).resolve()
    here = directory.resolve()
    return origin.parent == here or (origin.name == "__init__.py" and origin.parent.parent == here)


def _build_game(config: GameConfig, base_dir: Path) -> tuple[AbstractGame, str | None]:
    """The game from its factory, and the directory its module came from (if it was used)."""
    module_name, _, attr = config.factory.partition(":")
    directory = base_dir if config.path is None else base_dir / config.path
    with _on_sys_path(directory):
        try:
            obj: Any = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            raise _Bad(
                "game.factory",
                f"cannot import {config.factory!r}: {err} (searched "
                f"{os.fspath(directory)!r} and the installed packages)",
            ) from None
        except Exception as err:
            raise _Bad(
                "game.factory",
                f"importing module {module_name!r} failed: {type(err).__name__}: {err}",
            ) from None
        for part in attr.split("."):
            if not hasattr(obj, part):
                raise _Bad(
                    "game.factory",
                    f"{getattr(obj, '__name__', attr)!r} has no attribute "
                    f"{part!r} (from {config.factory!r})",
                )
            obj = getattr(obj, part)
        if not callable(obj):
            raise _Bad(
                "game.factory",
                f"{config.factory!r} is not callable (it is a "
                f"{type(obj).__name__}); name a function or class that returns a game",
            )
        try:
            game = obj(**config.args)
        except (TypeError, ValueError) as err:
            raise _Bad("game.args", f"{config.factory}(**args) failed: {err}") from None
        except Exception as err:
            raise _Bad(
                "game.factory", f"{config.factory}(**args) raised {type(err).__name__}: {err}"
            ) from None
    if not isinstance(game, AbstractGame):
        raise _Bad(
            "game.factory",
            f"{config.factory} returned a {type(game).__name__}, not a "
            "nashseek game (an ns.AbstractGame such as ns.Game)",
        )
    used = os.fspath(directory.resolve()) if _found_in(module_name, directory) else None
    return game, used


def _build_graph(config: GraphConfig, n_players: int) -> Graph:
    try:
        if config.kind == "edges":
            assert config.edges is not None  # (GraphConfig requires them with kind "edges")
            try:
                return Graph.from_edges(n_players, config.edges, name="edges")
            except GraphError as err:
                raise _Bad("graph.edges", f"{err} (the game has {n_players} players)") from None
        if config.kind == "random_regular":
            d, seed = config.degree, config.seed
            try:
                g = nx.random_regular_graph(d, n_players, seed=seed)
            except nx.NetworkXError as err:
                raise _Bad(
                    "graph.degree", f"no {d}-regular graph on {n_players} players: {err}"
                ) from None
            return Graph.from_networkx(g).renamed(f"random_regular({n_players}, {d}, seed={seed})")
        return getattr(Graph, config.kind)(n_players)
    except GraphError as err:
        raise _Bad("graph.kind", f"{err} (the game has {n_players} players)") from None


def _vector(name: str, value: Any, game: AbstractGame) -> np.ndarray:
    n = game.n
    if isinstance(value, str):  # "zeros" (the schema allows no other string)
        return np.zeros(n)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise _Bad(
            name,
            f"expected {n} numbers (sum(dims) = {n} for the game's dims "
            f"{list(game.dims)}), got {arr.size}",
        )
    return arr


def _cached(cache: dict[str, Any], key: Any, build: Callable[[], Any]) -> Any:
    text = json.dumps(key, sort_keys=True, default=repr)
    if text not in cache:
        cache[text] = build()
    return cache[text]


def _build(config: Experiment, params: dict[str, Any], base_dir: Path, cache):
    """One run's objects, every check done; and the directory the factory came from."""
    game, used = _cached(
        cache, ["game", config.game.model_dump()], lambda: _build_game(config.game, base_dir)
    )
    spec = LAWS.get(config.law.name)
    if spec is None:
        raise _Bad("law.name", f"expected one of {_options(LAWS)}, got {config.law.name!r}")
    unknown = sorted(set(config.law.gains) - set(spec.gain_names))
    if unknown:
        raise _Bad(
            f"law.gains.{unknown[0]}",
            f"the {spec.name} law has no gain {unknown[0]!r}; "
            f"its gains are {', '.join(spec.gain_names)}",
        )
    try:
        law = spec(**spec.gains(config.law.gains, name="law.gains"))
    except InputError as err:
        raise _Bad("law.gains", str(err)) from None
    graph = None
    if config.graph is not None:
        graph_config = config.graph
        graph = _cached(
            cache,
            ["graph", graph_config.model_dump(), game.n_players],
            lambda: _build_graph(graph_config, game.n_players),
        )
    if spec.requires_graph:
        if graph is None:
            raise _Bad(
                "graph",
                f"the {spec.name} law is distributed and needs a communication "
                'graph: add a [graph] table, e.g. kind = "ring"',
            )
        try:
            graph.check_for_distributed_law(game.n_players)
        except GraphError as err:
            raise _Bad("graph", str(err)) from None
    run_cfg = config.run
    if run_cfg.x0 is None:
        raise _Bad("run.x0", f"required key is missing (a list of {game.n} numbers or 'zeros')")
    x0 = _vector("run.x0", run_cfg.x0, game)
    v0 = _vector("run.v0", run_cfg.v0, game)
    noise = actuator = None
    if run_cfg.noise is not None:
        cfg = run_cfg.noise
        try:
            noise = MeasurementNoise(cfg.sigma_x, cfg.sigma_v, tau=cfg.tau, kind=cfg.kind)
        except InputError as err:
            raise _Bad("run.noise", str(err)) from None
    if run_cfg.saturation is not None:
        actuator = saturation(run_cfg.saturation.bound, run_cfg.saturation.kind)
    try:  # assemble the closed loop as simulate will, without solving anything
        loop = closed_loop(
            game,
            law,
            graph,
            measurement=noise_measurement(noise, None),
            actuator=actuator,
            horizon=run_cfg.t1,
        )
        s0 = loop.initial_state(x0, v0)
        if run_cfg.noise is not None:  # (then noise is its model)
            check_noise_options(loop, s0, run_cfg.noise.seed, None, 0.0, run_cfg.t1, _MAX_STEPS)
    except GraphError as err:
        raise _Bad("graph", str(err)) from None
    except InputError as err:
        text = str(err)
        raise _Bad("run.noise" if noise is not None and "nois" in text else "run", text) from None
    point = _Point(params, config, game, law, graph, x0, v0, noise, actuator)
    return point, {used} if used else set()


# -- running -----------------------------------------------------------------


@dataclass
class RunRecord:
    """One run of an experiment: its swept values and what came out."""

    index: int
    params: dict[str, Any]
    t: np.ndarray
    x: np.ndarray | None
    v: np.ndarray | None
    status: str
    x_star: np.ndarray | None
    tolerance: float
    result: SimulationResult | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def x_error(self) -> float | None:
        if not self.ok or self.x_star is None:
            return None
        assert self.x is not None  # (a run that is ok has its trajectory)
        return float(np.linalg.norm(self.x[-1] - self.x_star))

    @property
    def v_norm(self) -> float | None:
        if not self.ok:
            return None
        assert self.v is not None  # (a run that is ok has its trajectory)
        return float(np.linalg.norm(self.v[-1]))

    @property
    def converged(self) -> bool:
        err, vn = self.x_error, self.v_norm
        return err is not None and vn is not None and err < self.tolerance and vn < self.tolerance

    def distance(self) -> np.ndarray | None:
        """``‖x(t) - x*‖`` at every saved time (None without ``x*`` or data)."""
        if not self.ok or self.x_star is None:
            return None
        assert self.x is not None  # (a run that is ok has its trajectory)
        return np.linalg.norm(self.x - self.x_star, axis=1)


@dataclass
class ExperimentResult:
    """What :func:`run` returns: the resolved experiment and one record per run."""

    experiment: Experiment
    runs: list[RunRecord]
    x_star: np.ndarray | None
    wall_s: float
    mode: str
    notes: list[str] = field(default_factory=list)
    varies_game: bool = False
    #: how it ran, where not in this process (a Dask cluster, MPI ranks): summary's "runtime"
    runtime: dict[str, Any] | None = None
    #: when the result was made (UTC, ISO 8601)
    created: str = field(
        default_factory=lambda: datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    )

    def provenance(self) -> dict[str, str]:
        """What made this result: the versions, the time and the hash of ``config.toml``
        (the resolved experiment, so the same experiment hashes the same)."""
        return {
            "nashseek": __version__,
            "jax": jax.__version__,
            "python": platform.python_version(),
            "created": self.created,
            "config_sha256": hashlib.sha256(self.experiment.to_toml().encode()).hexdigest(),
        }

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``."""
        runs = []
        for r in self.runs:
            entry = {
                "index": r.index,
                "params": _jsonable(r.params),
                "final_x": r.x[-1].tolist() if r.ok and r.x is not None else None,
                "final_v": r.v[-1].tolist() if r.ok and r.v is not None else None,
                "x_error": r.x_error,
                "v_norm": r.v_norm,
                "converged": r.converged,
                "status": r.status,
                "csv": _csv_name(r.index, len(self.runs)) if r.ok else None,
            }
            if self.varies_game:
                entry["nash_equilibrium"] = None if r.x_star is None else r.x_star.tolist()
            runs.append(entry)
        out = {
            "experiment": self.experiment.to_dict(mode="json"),
            "nash_equilibrium": None if self.x_star is None else self.x_star.tolist(),
            "runs": runs,
            "mode": self.mode,
            "notes": list(self.notes),
            "wall_s": self.wall_s,
        }
        if self.runtime is not None:
            out["runtime"] = _jsonable(self.runtime)
        out["provenance"] = self.provenance()
        return out

    def table(self) -> str:
        """A plain-text table of the runs."""
        keys = list(self.experiment.sweep)
        head = f"{'run':>4}  {'|x-x*|':>10}  {'|v|':>10}  {'converged':<9}  " + "  ".join(keys)
        lines = [head.rstrip(), "-" * len(head.rstrip())]
        for r in self.runs:
            err = "-" if r.x_error is None else f"{r.x_error:.2e}"
            vn = "-" if r.v_norm is None else f"{r.v_norm:.2e}"
            vals = "  ".join(f"{_short(r.params[k]):<{len(k)}}" for k in keys)
            status = "" if r.ok else f"  [{r.status}]"
            lines.append(
                f"{r.index:>4}  {err:>10}  {vn:>10}  {r.converged!s:<9}  {vals}{status}".rstrip()
            )
        if self.x_star is not None:
            lines += ["", "x* = " + np.array2string(self.x_star, precision=6)]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=float))


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 24 else text[:21] + "..."


def _csv_name(index: int, n_runs: int) -> str:
    return f"run-{index:0{max(3, len(str(n_runs - 1)))}d}.csv"


def run(
    experiment: Experiment,
    *,
    progress: Progress | None = None,
    scheduler: Any = None,
    scheduler_timeout: float = 10.0,
) -> ExperimentResult:
    """Run every point of ``experiment`` (validated again first) and collect the results.

    ``progress`` is called with a line of text after each step. A run whose
    solver fails is recorded with its message as ``status``; bad
    configuration raises :class:`~nashseek.errors.InputError` before anything
    runs. The sweep runs as one :func:`~nashseek.simulate_batch` where it can
    (:attr:`Experiment.batched`), else one :func:`~nashseek.simulate` per run.

    ``scheduler`` sends the sweep to a Dask cluster in chunks (see
    :mod:`nashseek.runtime.dask`): ``"local"`` (a
    :class:`distributed.LocalCluster` on this machine, shut down at the end), a
    scheduler's address such as ``"tcp://host:8786"`` (connected within
    ``scheduler_timeout`` seconds) or a :class:`distributed.Client`. The
    results equal the in-process ones and come back in sweep order; a chunk
    that fails twice is recorded as failed runs and the others are kept.
    """
    if not isinstance(experiment, Experiment):
        raise InputError(
            f"experiment must be a config.Experiment, got {type(experiment).__name__}"
        )
    say = progress or (lambda msg: None)
    plan = _prepare(experiment, "experiment", Path.cwd())
    notes = list(plan.notes)
    start = time.perf_counter()
    stars: dict[int, np.ndarray | None] = {}
    for point in plan.points:
        if id(point.game) not in stars:
            try:
                stars[id(point.game)] = nash_equilibrium(point.game)
            except NashseekError as err:
                stars[id(point.game)] = None
                notes.append(
                    f"no Nash equilibrium: {err}; x_error is null and no run counts as converged"
                )
    cfg = plan.experiment.run
    ts = np.linspace(0.0, cfg.t1, cfg.samples)
    runtime = None
    if scheduler is not None:
        from ..runtime import dask as cluster  # imports dask.distributed: only when asked for

        with cluster.connect(scheduler, timeout=scheduler_timeout) as client:
            start = time.perf_counter()
            records, runtime = _run_on_cluster(plan, ts, stars, say, client, cluster)
        chunks = len(runtime["chunks"])
        notes.append(
            f"ran on the Dask cluster at {runtime['scheduler']} in {chunks} "
            f"chunk{'s' if chunks > 1 else ''} ({'batches' if plan.batched else 'one run each'})"
        )
    else:
        records = _run_here(plan, ts, stars, say)
    wall = time.perf_counter() - start
    varies_game = len(stars) > 1
    x_star = None if varies_game else next(iter(stars.values()))
    if varies_game:
        notes.append("the game varies with the sweep: see each run's nash_equilibrium")
    mode = "batch" if plan.batched else "sequential"
    return ExperimentResult(
        plan.experiment, records, x_star, wall, mode, notes, varies_game, runtime
    )


def _run_here(plan: _Plan, ts, stars, say: Progress) -> list[RunRecord]:
    """The plan's runs in this process: one batch, or one by one."""
    return (_run_batch if plan.batched else _run_each)(plan, ts, stars, say)


def _run_on_cluster(plan: _Plan, ts, stars, say: Progress, client, cluster) -> tuple[list, dict]:
    """The sweep's chunks on ``client``'s Dask cluster: the records in sweep order and
    the runtime block (see :mod:`nashseek.runtime.dask`)."""
    points = plan.points
    members = cluster.chunks(len(points), plan.batched, cluster.threads(client))
    resolved = plan.experiment.to_dict()
    base_dir = os.fspath(Path.cwd())
    cfg = plan.experiment.run
    records: list[Any] = [None] * len(points)
    failed_chunks: list[dict[str, Any]] = []

    def args_of(runs: list[int]) -> tuple[Any, ...]:
        items = [(i, points[i].params, points[i].config.to_dict()) for i in runs]
        return resolved, items, base_dir, plan.batched

    def on_done(k: int, done: int, rows: Any, error: str | None) -> None:
        runs = members[k]
        if error is not None:
            failed_chunks.append(
                {"chunk": k, "runs": runs, "params": [points[i].params for i in runs]}
            )
            for i in runs:
                p = points[i]
                status = f"chunk {k} failed on the cluster after a retry: {error}"
                records[i] = RunRecord(
                    i, p.params, ts, None, None, status, stars[id(p.game)], cfg.tolerance
                )
            shown = "; ".join(_describe_run(points[i].params, i) for i in runs)
            say(f"chunk {done}/{len(members)} failed after a retry ({shown}): {error}")
            return
        for i, t, x, v, status in rows:
            p = points[i]
            records[i] = RunRecord(i, p.params, t, x, v, status, stars[id(p.game)], cfg.tolerance)
        bad = sum(1 for i in runs if not records[i].ok)
        which = f"run {runs[0]}" if len(runs) == 1 else f"runs {runs[0]}-{runs[-1]}"
        say(
            f"chunk {done}/{len(members)} ({which}{f', {bad} failed' if bad else ''}) done "
            "on the cluster"
        )

    runtime = cluster.run_chunks(client, _run_on_worker, members, args_of, on_done)
    runtime["failed_chunks"] = failed_chunks
    return records, runtime


def _run_on_worker(resolved, items, base_dir, batched):
    """On a Dask worker: rebuild a chunk's runs from their resolved configuration and
    simulate them (one batch, or one by one); their trajectories, for the client."""
    experiment = Experiment.model_validate(resolved)
    base = Path(base_dir)
    cache: dict[str, Any] = {}
    points = []
    for _, params, cfg in items:
        point, _ = _build(Experiment.model_validate(cfg), params, base, cache)
        points.append(point)
    plan = _Plan(experiment, points, batched, [])
    stars = {id(p.game): None for p in points}
    ts = np.linspace(0.0, experiment.run.t1, experiment.run.samples)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NashseekWarning)
        records = _run_here(plan, ts, stars, lambda msg: None)
    return [
        (index, r.t, r.x, r.v, r.status) for (index, _, _), r in zip(items, records, strict=True)
    ]


def _simulate_options(point: _Point) -> dict[str, Any]:
    cfg = point.config.run
    return {
        "graph": point.graph,
        "v0": point.v0,
        "n_points": cfg.samples,
        "solver": cfg.solver,
        "sample_period": cfg.sample_period,
        "noise": point.noise,
        "key": 0 if cfg.noise is None else cfg.noise.seed,
        "actuator": point.actuator,
    }


def _run_each(plan: _Plan, ts, stars, say: Progress) -> list[RunRecord]:
    records = []
    n = len(plan.points)
    for i, point in enumerate(plan.points):
        cfg = point.config.run
        x_star = stars[id(point.game)]
        tick = time.perf_counter()
        try:
            res = simulate(point.game, point.law, point.x0, cfg.t1, **_simulate_options(point))
        except NumericalError as err:  # the solver failed: record it, run the rest
            records.append(
                RunRecord(i, point.params, ts, None, None, str(err), x_star, cfg.tolerance)
            )
            say(f"run {i + 1}/{n} failed: {err}")
            continue
        record = RunRecord(i, point.params, res.t, res.x, res.v, "ok", x_star, cfg.tolerance, res)
        records.append(record)
        gap = "-" if record.x_error is None else f"{record.x_error:.2e}"
        say(f"run {i + 1}/{n}: |x(t1) - x*| = {gap} in {time.perf_counter() - tick:.1f} s")
    return records


def _run_batch(plan: _Plan, ts, stars, say: Progress) -> list[RunRecord]:
    first = plan.points[0]
    cfg = plan.experiment.run
    swept = list(plan.experiment.sweep)
    names = [k.removeprefix("law.gains.") for k in swept if k.startswith("law.gains.")]
    gains = {g: np.array([float(p.law.gains()[g]) for p in plan.points]) for g in names}
    x0s = np.stack([p.x0 for p in plan.points]) if "run.x0" in swept else first.x0
    v0s = np.stack([p.v0 for p in plan.points]) if "run.v0" in swept else first.v0
    seeds = None if cfg.noise is None else np.full(len(plan.points), cfg.noise.seed)
    tick = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NashseekWarning)  # failures are recorded per run
        batch = simulate_batch(
            first.game,
            first.law,
            x0s,
            cfg.t1,
            gains=gains,
            graph=first.graph,
            v0s=v0s,
            n_points=cfg.samples,
            solver=cfg.solver,
            noise=first.noise,
            seeds=seeds,
            progress=False,
        )
    assert batch.x is not None and batch.v is not None  # (save="trajectories", the default)
    failures = batch.failures()
    x_star = stars[id(first.game)]
    records = []
    for i, point in enumerate(plan.points):
        if i in failures:
            records.append(
                RunRecord(
                    i,
                    point.params,
                    batch.t,
                    None,
                    None,
                    f"the solver failed: {failures[i]}",
                    x_star,
                    cfg.tolerance,
                )
            )
        else:
            records.append(
                RunRecord(
                    i, point.params, batch.t, batch.x[i], batch.v[i], "ok", x_star, cfg.tolerance
                )
            )
    say(
        f"batch of {len(records)} runs ({len(failures)} failed) in "
        f"{time.perf_counter() - tick:.1f} s"
    )
    return records


# -- writing -----------------------------------------------------------------


def save(result: ExperimentResult, out_dir: str | os.PathLike, *, dpi: int = 200) -> list[Path]:
    """Write ``config.toml``, ``summary.json``, ``run-NNN.csv`` and the distance figure.

    All files appear together or not at all
    (:func:`~nashseek.experiments._files.output_directory`). Returns the paths.
    """
    if not isinstance(result, ExperimentResult):
        raise InputError(f"result must be an ExperimentResult, got {type(result).__name__}")
    dpi = check_int("dpi", dpi, minimum=1)
    written: list[Path] = []
    with output_directory(out_dir, written) as out:
        path = out / "config.toml"
        path.write_text(result.experiment.to_toml())
        written.append(path)
        for record in result.runs:
            if record.ok:
                path = out / _csv_name(record.index, len(result.runs))
                _write_csv(record, path)
                written.append(path)
        fig = _distance_figure(result)
        if fig is not None:
            for ext in ("png", "pdf"):
                path = out / f"distance.{ext}"
                fig.savefig(path, dpi=dpi)
                written.append(path)
        path = out / "summary.json"
        path.write_text(json.dumps(result.summary(), indent=2) + "\n")
        written.append(path)
    return written


def _write_csv(record: RunRecord, path: Path) -> None:
    """Columns ``t, x1..xn, v1..vn``, as :meth:`SimulationResult.to_csv` writes them."""
    if record.result is not None:
        record.result.to_csv(path)
        return
    assert record.x is not None and record.v is not None  # (only runs that are ok are written)
    n = record.x.shape[1]
    names = ["t"] + [f"x{c + 1}" for c in range(n)] + [f"v{c + 1}" for c in range(n)]
    table = np.column_stack([record.t, record.x, record.v])
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(names)
        writer.writerows(table.tolist())


def _label(record: RunRecord, sweep: dict[str, list[Any]]) -> str:
    if not sweep:
        return f"run {record.index}"
    parts = []
    for key, value in record.params.items():
        short = key.rsplit(".", 1)[-1]
        if isinstance(value, int | float | str) and not isinstance(value, bool):
            parts.append(
                f"{short} = {value:g}" if not isinstance(value, str) else f"{short} = {value}"
            )
        else:
            parts.append(f"{short} #{sweep[key].index(value)}")
    return ", ".join(parts)


def _distance_figure(result: ExperimentResult):
    curves = [(r, d) for r in result.runs if (d := r.distance()) is not None]
    if not curves:
        return None
    fig, ax = new_axes()
    for record, dist in curves:
        ax.semilogy(
            record.t,
            np.where(dist > 0, dist, np.nan),
            label=_label(record, result.experiment.sweep),
        )
    ax.set_xlabel("$t$")
    ax.set_ylabel(r"$\|x(t) - x^*\|$")
    law = result.experiment.law.name
    ax.set_title(f"Distance to the Nash equilibrium ({law} law)")
    ax.grid(True, which="both", alpha=0.3)
    if len(curves) <= 12:
        ax.legend(fontsize="small")
    return fig
