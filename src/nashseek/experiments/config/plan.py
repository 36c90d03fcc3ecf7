"""Reading an experiment file, and its plan: every run of its sweep, built and checked.

:func:`load` and :func:`loads` read and validate a file and build its plan
(:func:`prepare`) once; the resolved :class:`~.schema.Experiment` they return
carries it, and :func:`plan_for` hands it to whatever runs the experiment (it
builds a plan only for an experiment that has none, or has changed since).
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from ...errors import InputError
from ...laws import LAWS
from .build import Cache, Point, build_point, factory_law
from .messages import Bad, fail, is_mapping, plain, show, submodel
from .schema import Experiment, LawConfig

__all__ = ["Plan", "describe_run", "load", "loads", "plan_for", "prepare", "sweep_points"]

#: Swept keys that change which law is built (so its gains are not known beforehand).
_LAW_KEYS = ("law.name", "law.factory", "law.path", "law.args")


@dataclass
class Plan:
    """What runs: the resolved experiment and one built :class:`~.build.Point` per run."""

    experiment: Experiment  # resolved
    points: list[Point]
    batched: bool
    notes: list[str]
    #: the directory the factories' ``path`` is relative to (the experiment file's)
    base_dir: Path = field(default_factory=Path.cwd)
    #: ``experiment.to_dict()`` when the plan was built: a changed experiment is built again
    snapshot: dict[str, Any] = field(default_factory=dict)

    @property
    def law_kind(self) -> str:
        """The law's name (``SeekingLaw.kind``); several joined by ``", "`` if the sweep
        changes it."""
        return ", ".join(dict.fromkeys(p.law.kind for p in self.points))


# -- reading -----------------------------------------------------------------


def load(path: str | os.PathLike) -> Experiment:
    """Read, validate and resolve an experiment file.

    Everything is checked here, before anything runs: the TOML syntax, the
    schema, the factories (imported and called), the law and its gains, the
    graph (built for the game's players) and every shape, for every point of
    the sweep. Returns the resolved :class:`Experiment` (every default filled
    in), which carries what was built for :func:`run`; a bad file raises
    :class:`~nashseek.errors.InputError` with one line naming the file and the
    dotted key.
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
    try:
        experiment = Experiment.model_validate(data)
    except ValidationError as err:
        raise fail(source, *plain(err.errors()[0], Experiment)) from None
    directory = Path.cwd() if base_dir is None else Path(base_dir)
    return prepare(experiment, source, directory).experiment


def plan_for(experiment: Experiment, source: str = "experiment") -> Plan:
    """The plan :func:`load` built for ``experiment``, or a new one (from the current
    directory) when it has none or was changed since."""
    plan = experiment._plan
    if isinstance(plan, Plan) and plan.snapshot == experiment.to_dict():
        return plan
    return prepare(experiment, source, Path.cwd())


# -- the sweep ------------------------------------------------------------------


def sweep_points(experiment: Experiment) -> Iterator[dict[str, Any]]:
    """The swept values of each run, in product order (the last key fastest)."""
    keys = list(experiment.sweep)
    for values in itertools.product(*experiment.sweep.values()):
        yield dict(zip(keys, values, strict=True))


def _swept_law(experiment: Experiment) -> bool:
    return any(k == s or k.startswith(s + ".") for k in experiment.sweep for s in _LAW_KEYS)


def _gain_names(experiment: Experiment, base_dir: Path, cache: Cache):
    """The law's name and every gain name a swept gain may take; None for the names
    where they are known only run by run (the sweep changes the factory's law)."""
    law = experiment.law
    if law.factory is None:
        names: set[str] = set()
        for name in experiment.sweep.get("law.name", [law.name]):
            if isinstance(name, str) and name in LAWS:
                names |= set(LAWS[name].gain_names)
        return law.name, names
    if _swept_law(experiment):
        return law.factory, None  # the law itself changes: each run checks its own gains
    built = factory_law(law, base_dir, cache)[0]
    return built.kind, set(built.gains())


def _check_sweep_key(key: str, values: list[Any], experiment: Experiment, gains) -> None:
    where = f"sweep.{json.dumps(key)}"
    if not values:
        raise Bad(where, "expected a non-empty list of values, got []")
    parts = key.split(".")
    if not all(parts):
        raise Bad(where, "expected a dotted key such as 'law.gains.k1' or 'run.x0'")
    model: type[BaseModel] = Experiment
    for depth, part in enumerate(parts):
        prefix = ".".join(parts[:depth])
        names = [n for n in model.model_fields if not (model is Experiment and n == "sweep")]
        if part not in names:
            owner = prefix or "the file"
            raise Bad(where, f"{owner} has no key {part!r} (it has {', '.join(names)})")
        annotation = model.model_fields[part].annotation
        sub = submodel(annotation)
        rest = parts[depth + 1 :]
        if sub is not None:
            model = sub
            continue
        if not rest:
            return
        if is_mapping(annotation) and (model, part) == (LawConfig, "gains"):
            kind, gain_names = gains()
            if gain_names is not None and (len(rest) > 1 or rest[0] not in gain_names):
                have = ", ".join(sorted(gain_names)) or "none"
                raise Bad(where, f"the {kind} law has no gain {rest[0]!r}; its gains are {have}")
            return
        if is_mapping(annotation):
            return  # game.args, law.args: passed to the factory as they are
        raise Bad(where, f"{prefix}.{part} is a value, not a table".lstrip("."))


def _set(data: dict[str, Any], key: str, value: Any) -> None:
    *tables, last = key.split(".")
    for part in tables:
        data = data.setdefault(part, {})
        if not isinstance(data, dict):  # pragma: no cover - the key check forbids this
            raise Bad(key, "not a table")
    data[last] = copy.deepcopy(value)


def describe_run(params: dict[str, Any], index: int) -> str:
    """``run 3: law.gains.k3 = 50.0, ...``"""
    shown = ", ".join(f"{k} = {show(v)}" for k, v in params.items())
    return f"run {index}: {shown}" if shown else f"run {index}"


# -- the plan ---------------------------------------------------------------------


def _point(experiment, base, params, index, source, base_dir, cache):
    """Run ``index`` of the sweep, built; its errors name the run where the sweep is to blame."""
    data = copy.deepcopy(base)
    for key, value in params.items():
        _set(data, key, value)
    context = f" (sweep {describe_run(params, index)})" if experiment.sweep else ""
    swept = [k.split(".") for k in experiment.sweep]

    def in_sweep(loc) -> str:
        # name the run where the sweep is to blame: a swept key, or a later run
        loc = [str(p) for p in loc if p != ""]
        near = any(loc[: len(s)] == s or s[: len(loc)] == loc for s in swept)
        return context if near or index > 0 else ""

    try:
        config = Experiment.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        key, message = plain(first, Experiment)
        loc = list(first["loc"]) + (first.get("ctx") or {}).get("key", "").split(".")
        raise fail(source, key, message, in_sweep(loc)) from None
    try:
        return build_point(config, params, base_dir, cache)
    except Bad as bad:
        raise fail(source, bad.key, bad.message, in_sweep(bad.key.split("."))) from None


def _resolved(experiment: Experiment, found, base_dir: Path, cache: Cache) -> Experiment:
    """The experiment with every default filled in and the factories' directories recorded."""
    resolved = experiment.to_dict()
    law = experiment.law
    if law.name is not None and "law.name" not in experiment.sweep:
        resolved["law"]["gains"] = LAWS[law.name].gains(law.gains, name="law.gains")
    elif law.factory is not None and not _swept_law(experiment):
        resolved["law"]["gains"] = {**factory_law(law, base_dir, cache)[0].gains(), **law.gains}
    for table in ("game", "law"):
        where = {f[table] for f in found} - {None}
        if len(where) == 1 and f"{table}.path" not in experiment.sweep:
            resolved[table]["path"] = where.pop()
    return Experiment.model_validate(resolved)


def prepare(experiment: Experiment, source: str, base_dir: Path) -> Plan:
    """Check every run of ``experiment`` and build its objects (nothing is simulated).

    Returns the :class:`Plan`; its resolved experiment carries it (see :func:`plan_for`).
    """
    cache: Cache = {}
    try:
        for key, values in experiment.sweep.items():
            _check_sweep_key(
                key, values, experiment, lambda: _gain_names(experiment, base_dir, cache)
            )
    except Bad as bad:
        raise fail(source, bad.key, bad.message) from None
    base = experiment.to_dict()
    base.pop("sweep", None)
    points, found = [], []
    for index, params in enumerate(sweep_points(experiment)):
        point, where = _point(experiment, base, params, index, source, base_dir, cache)
        points.append(point)
        found.append(where)
    try:
        resolved = _resolved(experiment, found, base_dir, cache)
    except Bad as bad:  # pragma: no cover - the first run built the same law
        raise fail(source, bad.key, bad.message) from None
    notes = []
    first = points[0]
    if first.graph is not None and not first.law.requires_graph:
        notes.append(f"the {first.law.kind} law is not distributed: the graph is not used")
    plan = Plan(resolved, points, experiment.batched, notes, base_dir, resolved.to_dict())
    resolved._plan = plan
    return plan
