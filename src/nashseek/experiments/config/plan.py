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
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from ...errors import InputError
from ...laws import LAWS
from .build import Context, Point, build_point, factory_law
from .messages import Bad, fail, is_mapping, plain, show, submodel
from .schema import Experiment, LawConfig, RunConfig
from .trust import Trust

__all__ = [
    "MAX_RUNS",
    "MAX_TRAJECTORY_BYTES",
    "Plan",
    "describe_run",
    "load",
    "loads",
    "plan_for",
    "prepare",
    "sweep_points",
]

#: Swept keys that change which law is built (so its gains are not known beforehand).
_LAW_KEYS = ("law.name", "law.factory", "law.path", "law.args")

#: Most runs of a sweep, unless the caller allows more (``--max-runs``): each run is
#: built and checked before anything runs (a few ms each) and its trajectory kept.
MAX_RUNS = 10_000

#: Most memory the trajectories of all runs may take (``x`` and ``v`` at every saved
#: time, float64): 8 GiB.
MAX_TRAJECTORY_BYTES = 8 * 2**30

#: What is called with the number of runs before they are built (to say it first).
Announce = Callable[[int], None]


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
    #: what the factories were trusted to run (the caller's and the file's ``[trust]``)
    trust: Trust = field(default_factory=Trust)

    @property
    def law_kind(self) -> str:
        """The law's name (``SeekingLaw.kind``); several joined by ``", "`` if the sweep
        changes it."""
        return ", ".join(dict.fromkeys(p.law.kind for p in self.points))


# -- reading -----------------------------------------------------------------


def load(
    path: str | os.PathLike,
    *,
    trust: Iterable[str] = (),
    max_runs: int = MAX_RUNS,
    announce: Announce | None = None,
) -> Experiment:
    """Read, validate and resolve an experiment file.

    Everything is checked here, before anything runs: the TOML syntax, the
    schema, the factories (imported and called), the law and its gains, the
    graph (built for the game's players) and every shape, for every point of
    the sweep. Returns the resolved :class:`Experiment` (every default filled
    in), which carries what was built for :func:`run`; a bad file raises
    :class:`~nashseek.errors.InputError` with one line naming the file and the
    dotted key.

    The factories are code: only nashseek's and those under the file's directory run,
    unless ``trust`` (module names, directories, or ``"*"``: see
    :mod:`~nashseek.experiments.config.trust`) or the file's ``[trust]`` table allows
    more. A sweep of more than ``max_runs`` runs is refused before any is built;
    ``announce(n_runs)`` is called before they are. A UTF-8 byte order mark is skipped.
    """
    source = os.fspath(path)
    file = Path(source)
    try:
        text = file.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{source}: is a directory, not an experiment file") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{source}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise InputError(f"{source}: cannot read ({err.strerror})") from None
    return loads(text, source=source, base_dir=file.resolve().parent, trust=trust,
                 max_runs=max_runs, announce=announce)  # fmt: skip


def loads(
    text: str,
    *,
    source: str = "<string>",
    base_dir: str | os.PathLike | None = None,
    trust: Iterable[str] = (),
    max_runs: int = MAX_RUNS,
    announce: Announce | None = None,
) -> Experiment:
    """:func:`load` of TOML text; ``base_dir`` stands for the file's directory (cwd)."""
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{source}: invalid TOML: {err}") from None
    try:
        experiment = Experiment.model_validate(data)
    except ValidationError as err:
        raise fail(source, *plain(err.errors()[0], Experiment)) from None
    directory = Path.cwd() if base_dir is None else Path(base_dir)
    names = list(trust)
    plan = prepare(experiment, source, directory, trust=names, max_runs=max_runs,
                   announce=announce)  # fmt: skip
    return plan.experiment


def plan_for(experiment: Experiment, source: str = "experiment") -> Plan:
    """The plan :func:`load` built for ``experiment``, or a new one (from the current
    directory, trusting what its ``[trust]`` does) when it has none or was changed since."""
    plan = experiment._plan
    if isinstance(plan, Plan) and plan.snapshot == experiment.to_dict():
        return plan
    return prepare(experiment, source, Path.cwd(), max_runs=max(MAX_RUNS, experiment.n_runs))


# -- the sweep ------------------------------------------------------------------


def sweep_points(experiment: Experiment) -> Iterator[dict[str, Any]]:
    """The swept values of each run, in product order (the last key fastest)."""
    keys = list(experiment.sweep)
    for values in itertools.product(*experiment.sweep.values()):
        yield dict(zip(keys, values, strict=True))


def _swept_law(experiment: Experiment) -> bool:
    return any(k == s or k.startswith(s + ".") for k in experiment.sweep for s in _LAW_KEYS)


def _gain_names(experiment: Experiment, ctx: Context):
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
    built = factory_law(law, ctx)[0]
    return built.kind, set(built.gains())


#: Tables of the file that a sweep cannot vary.
_NOT_SWEPT = ("sweep", "trust")


def _check_sweep_key(key: str, values: list[Any], experiment: Experiment, gains) -> None:
    where = f"sweep.{json.dumps(key)}"
    if not values:
        raise Bad(where, "expected a non-empty list of values, got []")
    parts = key.split(".")
    if not all(parts):
        raise Bad(where, "expected a dotted key such as 'law.gains.k1' or 'run.x0'")
    model: type[BaseModel] = Experiment
    current: Any = experiment  # the file's value of the table the key is in
    for depth, part in enumerate(parts):
        prefix = ".".join(parts[:depth])
        names = [n for n in model.model_fields if not (model is Experiment and n in _NOT_SWEPT)]
        if part not in names:
            owner = prefix or "the file"
            raise Bad(where, f"{owner} has no key {part!r} (it has {', '.join(names)})")
        annotation = model.model_fields[part].annotation
        sub = submodel(annotation)
        rest = parts[depth + 1 :]
        if sub is not None:
            current = getattr(current, part)
            if current is None and rest:
                raise Bad(where, _missing_table(".".join(parts[: depth + 1]), rest[0]))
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


def _missing_table(table: str, key: str) -> str:
    """The message for a swept key inside a table that the file does not have."""
    owner, _, name = table.rpartition(".")
    where = f"[{owner}] {name}" if owner else f"[{name}]"
    examples = {"run.noise": "noise = { sigma_x = 0.05 } under [run]",
                "run.saturation": "saturation = { bound = 2.0 } under [run]",
                "run.trigger": "trigger = {} under [run]",
                "graph": '[graph] kind = "ring"'}  # fmt: skip
    example = examples.get(table, f"a [{table}] table")
    return (
        f"the file has no {where} table for the sweep to vary {key!r} in: add one "
        f"(e.g. {example}), or sweep {table!r} itself with whole tables"
    )


def _check_overlaps(sweep: dict[str, list[Any]]) -> None:
    """Refuse a key swept together with a table that holds it (one value would shadow the
    other, and the run be labelled with both)."""
    for outer in sweep:
        for inner in sweep:
            if inner.startswith(outer + "."):
                raise Bad(
                    f"sweep.{json.dumps(inner)}",
                    f"overlaps sweep.{json.dumps(outer)}, which sets the whole {outer} of "
                    f"each run: sweep either {outer!r} or the keys inside it, not both",
                )


def _check_size(experiment: Experiment, max_runs: int) -> int:
    """The number of runs, refused above ``max_runs`` before any is built."""
    n_runs = experiment.n_runs
    if n_runs > max_runs:
        sizes = " x ".join(str(len(v)) for v in experiment.sweep.values())
        raise Bad(
            "sweep",
            f"{n_runs} runs ({sizes}), more than {max_runs}; every run is built and checked "
            "before any runs, and its trajectory kept: sweep fewer values, or allow them "
            f"with --max-runs {n_runs} (config.load(..., max_runs={n_runs}))",
        )
    return n_runs


def _check_memory(points: list[Point], n_runs: int, total: int) -> None:
    """Refuse a sweep whose trajectories would not fit :data:`MAX_TRAJECTORY_BYTES`
    (``total``: the bytes of the runs built so far, projected from the first)."""
    last = points[-1]
    per_run = 16 * last.config.run.samples * last.game.n  # x and v, float64
    projected = total + per_run * (n_runs - len(points))
    if projected > MAX_TRAJECTORY_BYTES:
        raise Bad(
            "run.samples",
            f"the trajectories of {n_runs} run{'s' if n_runs > 1 else ''} of "
            f"{last.config.run.samples} saved times x {2 * last.game.n} states (x and v) "
            f"would take {projected / 2**30:.3g} GiB of memory, more than "
            f"{MAX_TRAJECTORY_BYTES / 2**30:g} GiB: save fewer times or sweep fewer runs",
        )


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


def _point(experiment, base, params, index, source, ctx):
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
        return build_point(config, params, ctx)
    except Bad as bad:
        raise fail(source, bad.key, bad.message, in_sweep(bad.key.split("."))) from None


def _resolved(experiment: Experiment, found, ctx: Context) -> Experiment:
    """The experiment with every default filled in, the factories' directories recorded
    and the trust it ran with (so that it runs again from anywhere)."""
    resolved = experiment.to_dict()
    law = experiment.law
    if law.name is not None and "law.name" not in experiment.sweep:
        resolved["law"]["gains"] = LAWS[law.name].gains(law.gains, name="law.gains")
    elif law.factory is not None and not _swept_law(experiment):
        resolved["law"]["gains"] = {**factory_law(law, ctx)[0].gains(), **law.gains}
    for table in ("game", "law", "plants", "constraints"):
        where = {f.get(table) for f in found} - {None}
        if len(where) == 1 and f"{table}.path" not in experiment.sweep:
            resolved[table]["path"] = where.pop()
    used = {d for f in found for d in f.values() if d is not None}
    resolved.pop("trust", None)
    if (trust := ctx.trust.table(used)) is not None:
        resolved["trust"] = trust
    return Experiment.model_validate(resolved)


def _trust_of(experiment: Experiment, names: Iterable[str], base_dir: Path) -> Trust:
    """The caller's trust (``--trust-factory`` values) and the file's ``[trust]`` table."""
    trust = Trust.of(names)  # (the caller's directories: relative to the current one)
    table = experiment.trust
    if table is None:
        return trust
    paths = tuple((base_dir / p).resolve() for p in table.paths)
    return trust | Trust(frozenset(table.factories), paths, table.any)


def _base(experiment: Experiment) -> dict[str, Any]:
    """What every run starts from: the experiment without its sweep (and without the
    default solver where the sweep gives a run noise, which takes none)."""
    base = experiment.to_dict()
    base.pop("sweep", None)
    noisy = any(k == "run.noise" or k.startswith("run.noise.") for k in experiment.sweep)
    default = RunConfig.model_validate({"t1": 1.0}).solver
    if noisy and experiment.run.noise is None and base["run"].get("solver") == default:
        del base["run"]["solver"]
    return base


def prepare(
    experiment: Experiment,
    source: str,
    base_dir: Path,
    *,
    trust: Iterable[str] = (),
    max_runs: int = MAX_RUNS,
    announce: Announce | None = None,
) -> Plan:
    """Check every run of ``experiment`` and build its objects (nothing is simulated).

    ``trust``, ``max_runs`` and ``announce`` are :func:`load`'s. Returns the
    :class:`Plan`; its resolved experiment carries it (see :func:`plan_for`).
    """
    base_dir = Path(base_dir).resolve()
    ctx = Context(base_dir, _trust_of(experiment, trust, base_dir))
    try:
        _check_overlaps(experiment.sweep)
        for key, values in experiment.sweep.items():
            _check_sweep_key(key, values, experiment, lambda: _gain_names(experiment, ctx))
        n_runs = _check_size(experiment, max_runs)
    except Bad as bad:
        raise fail(source, bad.key, bad.message) from None
    if announce is not None:
        announce(n_runs)
    base = _base(experiment)
    points, found, total = [], [], 0
    for index, params in enumerate(sweep_points(experiment)):
        point, where = _point(experiment, base, params, index, source, ctx)
        points.append(point)
        found.append(where)
        total += 16 * point.config.run.samples * point.game.n
        try:
            _check_memory(points, n_runs, total)
        except Bad as bad:
            raise fail(source, bad.key, bad.message) from None
    try:
        resolved = _resolved(experiment, found, ctx)
    except Bad as bad:  # pragma: no cover - the first run built the same law
        raise fail(source, bad.key, bad.message) from None
    notes = []
    first = points[0]
    if first.graph is not None and not first.law.requires_graph:
        notes.append(f"the {first.law.kind} law is not distributed: the graph is not used")
    plan = Plan(resolved, points, experiment.batched, notes, base_dir, resolved.to_dict(),
                ctx.trust)  # fmt: skip
    resolved._plan = plan
    return plan
