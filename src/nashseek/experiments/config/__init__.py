"""Experiments written as TOML files: ``nashseek run EXPERIMENT.toml``.

A file names a game, a communication graph, a seeking law and how to run it,
and optionally a sweep over any of its values::

    [game]
    factory = "nashseek.games:Cournot"   # "module:callable", called with args
    args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0, 2.5], d = [0.4, 0.5, 0.3, 0.6] }

    [graph]                              # needed by the distributed laws
    kind = "ring"                        # ring, path, star, complete, random_regular, edges

    [law]
    name = "distributed_filter"          # one of nashseek.laws.LAWS, or
    # factory = "my_law:make"            # "module:callable" returning a SeekingLaw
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
    ``path``: the directory the factory's module is loaded from, relative to
    the TOML file (default: the TOML file's own directory), so
    ``factory = "my_game:make"`` loads ``my_game.py`` beside the file (from its
    file, under a name of its own: :mod:`.trust`). The resolved configuration
    records it, as an absolute path, when the module was found there.
    **A factory is code**: only nashseek's and those under the file's directory
    run, unless ``[trust]`` or the caller (``--trust-factory``) trusts more.
``[graph]`` (needed exactly when the law is distributed: ``law.requires_graph``)
    ``kind``: ``"ring"``, ``"path"``, ``"star"``, ``"complete"``,
    ``"random_regular"`` (with ``degree`` and ``seed``, default 0; drawn by
    :func:`networkx.random_regular_graph`) or ``"edges"`` with
    ``edges = [[i, j], ...]`` (0-based player indices; ``kind`` may then be
    left out). The number of players is the game's.
``[law]``
    ``name``: one of :data:`nashseek.laws.LAWS`, or ``factory``: a
    ``"module:callable"`` that returns a :class:`~nashseek.SeekingLaw` (a law
    composed from parts, e.g. one of your own that subclasses
    :class:`~nashseek.laws.AbstractVelocityEstimate`), with ``args`` and ``path``
    exactly as for ``[game]``; exactly one of ``name`` and ``factory``.
    ``gains``: a table of gains by the law's names (the paper's, for a named
    law); the law's defaults (or what the factory set) fill in the others, and
    a factory's law takes them through :meth:`~nashseek.SeekingLaw.with_gains`.
    The resolved configuration records every gain.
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
    (:func:`~nashseek.saturation`, ``kind`` default ``"clip"``);
    ``trigger = {c0, c1, rate, period}`` (:class:`~nashseek.EventTrigger`; ``{}``
    its defaults), ``delay`` (an integer >= 0 of sample periods), ``loss`` (in
    ``[0, 1)``) and ``quantum`` (> 0): the communication of a distributed law
    (:func:`~nashseek.simulate`'s ``trigger=``, ``delay=``, ``loss=``, ``quantum=``),
    in sampled-data control (not with ``noise``).
``[sweep]`` (optional)
    Dotted keys of the values above mapped to non-empty lists, e.g.
    ``"law.gains.k3" = [10, 40, 160]``, ``"law.args.order" = [1, 2]`` or
    ``"run.x0" = [[...], [...]]``. The runs are the Cartesian product
    (:func:`itertools.product`) of the lists in the order the keys are written,
    the last key varying fastest: run ``i`` is the ``i``-th tuple. When only
    gains, ``run.x0`` and ``run.v0`` vary the sweep runs as one
    :func:`~nashseek.simulate_batch` (sampled data, saturation and communication
    included); otherwise
    as one :func:`~nashseek.simulate` per run. Either way member ``i`` equals
    ``ns.simulate`` of run ``i``'s configuration. A key cannot be swept with the
    table that holds it, nor inside a table the file does not have; at most
    :data:`~.plan.MAX_RUNS` runs unless ``load(max_runs=)`` allows more.
``[trust]`` (optional)
    ``factories``: installed modules (with their submodules) whose callables
    may be factories; ``paths``: directories outside the file's that ``path``
    may name (relative to the file); ``any = true``: anything (:mod:`.trust`).

:func:`load` validates a file completely (types, names, the game, law and
graph it builds, and every shape) and raises
:class:`~nashseek.errors.InputError` with one line that names the file and
the dotted key, e.g. ``exp.toml: run.t1: expected a number, got 'ten'``; the
experiment it returns carries the runs it built, so :func:`run` simulates them
without building them again. :func:`save` writes ``config.toml`` (the resolved
experiment, every default filled in; loading it again gives the same
experiment), ``summary.json``, one CSV per run and the distance figure, all or
nothing.

The stages live in the modules of this package: :mod:`.schema` (the tables),
:mod:`.messages` (the one-line errors), :mod:`.build` (one run's objects),
:mod:`.plan` (reading a file and its sweep, built and checked), :mod:`.runner`
(here or on Dask, as a batch or run by run), :mod:`.trust` (which factories may
run, and how their modules load), :mod:`.records` (the results, a
:class:`~nashseek.experiments.report.Report`) and :mod:`.output` (the files).
"""

from .build import Point as _Point  # noqa: F401  (the MPI runtime's name for a run)
from .output import save
from .plan import Plan, load, loads, plan_for, prepare
from .records import ExperimentResult, RunRecord
from .runner import Progress, run
from .schema import (
    BATCH_KEYS,
    GRAPH_KINDS,
    Experiment,
    GameConfig,
    GraphConfig,
    LawConfig,
    NoiseConfig,
    RunConfig,
    SaturationConfig,
    TrustConfig,
)

#: What the MPI runtime (and older code) calls :func:`prepare`.
_prepare = prepare

__all__ = [
    "BATCH_KEYS",
    "GRAPH_KINDS",
    "Experiment",
    "ExperimentResult",
    "GameConfig",
    "GraphConfig",
    "LawConfig",
    "NoiseConfig",
    "Plan",
    "Progress",
    "RunConfig",
    "RunRecord",
    "SaturationConfig",
    "TrustConfig",
    "load",
    "loads",
    "plan_for",
    "prepare",
    "run",
    "save",
]
