"""The ``nashseek`` command line.

``nashseek reproduce [--out DIR] [--animate]`` runs the paper's numerical example
with all four laws and writes figures, CSV data and ``summary.json`` (and GIF
animations of the sensors with ``--animate``); ``analyze`` checks
the theorems, ``bench`` times the solver, ``study NAME`` runs a robustness
study and ``run EXPERIMENT.toml`` runs an experiment file.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from tqdm import tqdm

from . import __version__
from ._validation import check_int, check_output_dir, check_real
from .domain.graph import Graph
from .errors import InputError, NashseekError
from .experiments import _cache, _interrupt, analyze, bench, config, paper, studies
from .experiments._files import check_out_dir
from .experiments.config import plan as config_plan
from .experiments.report import MAX_DPI, MIN_DPI, DrawingAhead

GRAPHS = ("ring", "path", "complete", "star")


def _flag(parse, what: str):
    """An argparse type: a bad value becomes one line that names the flag."""

    def wrapped(text: str):
        try:
            return parse(text)
        except (InputError, ValueError) as err:
            if isinstance(err, InputError):  # "value must be ..., got ..."
                raise argparse.ArgumentTypeError(str(err).removeprefix("value ")) from None
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None

    wrapped.__name__ = what
    return wrapped


def _positive(text: str) -> float:
    value = check_real("value", float(text), positive=True)
    return value


def _at_least(minimum: int, maximum: int | None = None):
    return lambda text: check_int("value", int(text), minimum=minimum, maximum=maximum)


def _real_between(minimum: float, maximum: float):
    return lambda text: check_real("value", float(text), minimum=minimum, maximum=maximum)


#: Largest --map-points: 200 x 200 gain pairs per map, 64 times the default 25 x 25.
MAX_MAP_POINTS = 200
#: Longest --t1 of reproduce: it saves a point every 0.01 (paper.MAX_SAVED_TIMES).
MAX_REPRODUCE_T1 = paper.MAX_SAVED_TIMES * paper.DEFAULT_DT
#: Shortest --mpi-timeout: below it, a healthy rank's scheduling jitter could exceed it.
MIN_MPI_TIMEOUT = 1.0

POSITIVE = _flag(_positive, "a positive number")
HORIZON = _flag(lambda text: check_real("value", float(text), positive=True,
                                        maximum=MAX_REPRODUCE_T1),
                f"a positive number up to {MAX_REPRODUCE_T1:g}")  # fmt: skip
DPI = _flag(_at_least(MIN_DPI, MAX_DPI), f"an integer from {MIN_DPI} to {MAX_DPI}")
SEED = _flag(_at_least(0), "an integer >= 0")
MAP_POINTS = _flag(_at_least(2, MAX_MAP_POINTS), f"an integer from 2 to {MAX_MAP_POINTS}")
MAX_RUNS = _flag(_at_least(1), "an integer >= 1")
MPI_TIMEOUT = _flag(_real_between(MIN_MPI_TIMEOUT, math.inf), f"a number >= {MIN_MPI_TIMEOUT:g}")


def OUT_DIR(text: str):  # noqa: N802  (an argparse type)
    try:
        return check_output_dir("directory", text)
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line naming the flag (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_known_args(self, args=None, namespace=None):
        # argparse drops a value of "--" ("--t1=--" would silently mean no --t1)
        for arg in sys.argv[1:] if args is None else args:
            if isinstance(arg, str) and arg.startswith("--") and arg.endswith("=--"):
                self.error(f"argument {arg[:-3]}: expected a value, got '--'")
        return super().parse_known_args(args, namespace)


@contextlib.contextmanager
def _progress(total: int | None, desc: str):
    """A progress bar (on stderr, when it is a terminal) whose callback prints a line on
    stdout and advances the bar."""
    bar_options = {"unit": "step", "file": sys.stderr, "leave": False, "disable": None}
    with tqdm(total=total, desc=desc, **bar_options) as bar:

        def say(msg: str) -> None:
            bar.write(f"  {msg}", file=sys.stdout)
            sys.stdout.flush()
            bar.update(1)

        yield say


def _graph(name: str):
    return getattr(Graph, name)(5)


def _out(args: argparse.Namespace, default: str, keep: Sequence[str] = ()) -> Path:
    """The absolute output directory, checked before any work (it must be new, empty or
    an earlier nashseek output unless --force; never the experiment file's directory):
    a factory that changes the working directory cannot move it."""
    return check_out_dir(args.out if args.out is not None else default, force=args.force,
                         keep=keep)  # fmt: skip


def _cmd_reproduce(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    out = _out(args, "nashseek-reproduce")
    graph = paper.default_graph() if args.graph is None else _graph(args.graph)
    print(f"nashseek {__version__}: the paper's example (Section V), graph {graph.name}")

    with _progress(len(paper.LAW_NAMES), "reproduce") as say:

        def report(name, res):
            say(
                f"{name:<22} done in {res.stats['wall_time_s']:.1f} s "
                f"({res.stats['num_steps']} {res.stats['solver']} steps)"
            )

        ahead = DrawingAhead(args.dpi)  # (each law's figures drawn while the next is solved)
        example = paper.run(graph=graph, t1=args.t1, on_result=report, threads=2, ahead=ahead)
    if args.animate:
        print("  writing the animations (one GIF per law)", flush=True)
    written = paper.save(example, out, dpi=args.dpi, animate=args.animate, force=args.force,
                         ahead=ahead)  # fmt: skip
    print()
    print(example.table())
    print()
    print(f"wrote {len(written)} files to {args.out} in {time.perf_counter() - start:.1f} s")
    bad = [
        name
        for name, run in example.summary()["runs"].items()
        if not (run["x_error"] < 1e-4 and run["v_norm"] < 1e-4)
    ]
    if bad:
        print(f"warning: not converged to 1e-4 by t1 = {args.t1:g}: {', '.join(bad)}")
        return 1
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    out = _out(args, "nashseek-analyze")
    graph = None if args.graph is None else _graph(args.graph)
    print(f"nashseek {__version__}: analysis of the paper's example (Theorems 1-4)")
    with _progress(4 * len(paper.LAW_NAMES), "analyze") as say:
        report = analyze.run(
            graph=graph, t1=args.t1, map_points=args.map_points, seed=args.seed,
            on_progress=say, quick=args.quick,
        )  # fmt: skip
    written = analyze.save(report, out, dpi=args.dpi, force=args.force)
    print()
    print(report.table())
    print()
    print(f"wrote {len(written)} files to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    out = _out(args, "nashseek-bench")
    mode = "quick" if args.quick else "full"
    print(f"nashseek {__version__}: benchmarks against scipy solve_ivp ({mode})")
    with _progress(None, "bench") as say:
        report = bench.run(quick=args.quick, on_progress=say)
    written = bench.save(report, out, force=args.force)
    print()
    print(report.table())
    print()
    print(f"wrote {len(written)} files to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    out = _out(args, f"nashseek-{args.name}")
    study = studies.STUDIES[args.name]
    mode = " (quick)" if args.quick else ""
    print(f"nashseek {__version__}: study {study.name}, {study.title}, on {study.subject}"
          f"{mode}")  # fmt: skip
    with _progress(len(study.laws), study.name) as say:
        report = studies.run(args.name, quick=args.quick, progress=say)
    written = studies.save(report, out, dpi=args.dpi, force=args.force)
    print()
    print(report.table())
    print()
    shown = args.out if args.out is not None else f"nashseek-{args.name}"
    print(f"wrote {len(written)} files to {shown} in {time.perf_counter() - start:.1f} s")
    return 0


def _cmd_run_mpi(args: argparse.Namespace) -> int:
    """``nashseek run EXP.toml --runtime mpi`` on this rank (rank 0 prints the report)."""
    from .experiments import mpi  # imports the MPI runtime (and mpi4py when it runs)

    start = time.perf_counter()
    source = args.experiment
    shown = args.out if args.out is not None else f"nashseek-run-{Path(source).stem}"
    out = Path(os.path.abspath(shown))  # checked by every rank as it loads (one message)

    def header(job) -> None:
        ranks = int(job.info.get("ranks", 0)) or None
        how = (
            "neighbourhood exchange of estimates and actions"
            if job.consensus
            else "centralized: an allgather of x per period"
        )
        plural = "" if ranks is None else f"{ranks} rank{'s' if ranks > 1 else ''}, "
        print(f"nashseek {__version__}: {source}, the {job.loop.law.name} law, 1 run (MPI: "
              f"{plural}{job.n_periods} periods, {how})", flush=True)  # fmt: skip

    status, message, done = mpi.run(
        source, out=out, timeout=args.mpi_timeout, dpi=args.dpi, on_start=header,
        trust=args.trust_factory, force=args.force,
    )  # fmt: skip
    if message is not None:
        print(f"nashseek: error: {message}", file=sys.stderr, flush=True)
    if done is None:
        return status
    runtime = done.result.runtime or {}
    print()
    print(done.result.table())
    print()
    ranks = runtime["ranks"]
    print(f"{runtime['messages']} messages ({runtime['bytes']} bytes) between {ranks} "
          f"rank{'s' if ranks > 1 else ''} in {runtime['wall_s']:.2f} s "
          f"({runtime['periods']} periods)")  # fmt: skip
    print(f"wrote {len(done.written)} files to {shown} in {time.perf_counter() - start:.1f} s")
    if done.diverged:
        print("warning: 1 of 1 runs failed: [0]")
        return 1
    return 0


#: From how many runs ``nashseek run`` says how many it checks before it checks them.
ANNOUNCE_RUNS = 100


def _cmd_run(args: argparse.Namespace) -> int:
    if args.runtime == "mpi":
        if args.scheduler is not None:
            raise InputError("--scheduler and --runtime mpi exclude each other: choose one")
        return _cmd_run_mpi(args)
    start = time.perf_counter()
    shown = args.out if args.out is not None else f"nashseek-run-{Path(args.experiment).stem}"
    out = _out(args, os.fspath(shown), keep=[args.experiment])

    def announce(n_runs: int) -> None:
        if n_runs >= ANNOUNCE_RUNS:
            print(f"nashseek {__version__}: {args.experiment}: checking {n_runs} runs",
                  flush=True)  # fmt: skip

    # every check, before anything runs or is written
    experiment = config.load(args.experiment, trust=args.trust_factory,
                             max_runs=args.max_runs, announce=announce)  # fmt: skip
    runs = experiment.n_runs
    how = "one batch" if experiment.batched else "one by one"
    with contextlib.ExitStack() as stack:
        client = None
        if args.scheduler is not None:  # connect first: a bad address is one line, exit 2
            from .runtime import dask as cluster  # imports dask.distributed

            client = stack.enter_context(
                cluster.connect(args.scheduler, timeout=args.scheduler_timeout)
            )
            how = f"{how}, in chunks on the Dask cluster at {client.scheduler.address}"
        print(f"nashseek {__version__}: {args.experiment}, the {experiment.law_kind} law, "
              f"{runs} run{'s' if runs > 1 else ''} ({how})")  # fmt: skip
        with _progress(None if client is not None else runs, "run") as say:
            result = config.run(experiment, progress=say, scheduler=client)
    written = config.save(result, out, dpi=args.dpi, force=args.force, keep=[args.experiment])
    print()
    print(result.table())
    print()
    print(f"wrote {len(written)} files to {shown} in {time.perf_counter() - start:.1f} s")
    failed = [r.index for r in result.runs if not r.ok]
    if failed:
        print(f"warning: {len(failed)} of {runs} runs failed: {failed}")
        return 1
    return 0


def _cmd_games(args: argparse.Namespace) -> int:
    import inspect

    from . import games

    print('Built-in games (use them in a TOML experiment as factory = "nashseek.games:NAME"):')
    print()
    for title, table in (("", games.BUILTIN), (_CONSTRAINED_NOTE, games.CONSTRAINED)):
        if title:
            print(f"\n{title}\n")
        for name, factory in table.items():
            summary = (inspect.getdoc(factory) or "").split("\n\n")[0].replace("\n", " ")
            sig = inspect.signature(factory)
            plain = sig.replace(
                parameters=[p.replace(annotation=p.empty) for p in sig.parameters.values()],
                return_annotation=sig.empty,
            )
            print(f"  {name}{plain}")
            print(f"      {summary.replace('``', '').replace(':func:', '')}")
    return 0


_CONSTRAINED_NOTE = (
    "Games with shared constraints A x <= b (each returns (game, constraints), for "
    "ns.generalized_nash_equilibrium(game, constraints)):"
)


def _add_out(p: argparse.ArgumentParser, default: str | None, shown: str = "%(default)s") -> None:
    """``--out`` and ``--force``: every command writes one output directory."""
    p.add_argument("--out", type=OUT_DIR, default=default,
                   help=f"output directory (default: {shown}); it must be new, empty or an "
                   "earlier nashseek output (marked by its .nashseek-output file), whose files "
                   "the new ones replace")  # fmt: skip
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out that is not an earlier nashseek output "
                   "(files of the same name are replaced)")  # fmt: skip


def _add_common(p: argparse.ArgumentParser, out_default: str, horizon=None) -> None:
    """Options shared by the commands that run the paper's example."""
    _add_out(p, out_default)
    p.add_argument("--t1", type=horizon or POSITIVE, default=10.0,
                   help="simulation horizon (default: %(default)s)")  # fmt: skip
    p.add_argument(
        "--graph",
        choices=GRAPHS,
        default=None,
        help="5-player communication graph for the distributed laws (default: ring)",
    )
    _add_dpi(p)


def _add_dpi(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--dpi", type=DPI, default=200,
        help=f"PNG resolution, {MIN_DPI} to {MAX_DPI} (default: %(default)s)",
    )  # fmt: skip


def _add_reproduce(sub) -> None:
    rep = sub.add_parser(  # subparsers inherit the one-line errors of _Parser
        "reproduce",
        help="run the paper's numerical example with all four laws",
        description="Run the paper's 5-player example with the observer, filter, "
        "distributed observer and distributed filter laws; write figures (PNG, PDF: "
        "actions, velocities and the sensors' paths in the plane per law, the graph, the "
        "distance to the Nash equilibrium), one CSV per law and summary.json.",
    )
    _add_common(rep, "nashseek-reproduce", HORIZON)
    rep.add_argument(
        "--animate",
        action="store_true",
        help="also write LAW.gif per law: the sensors moving in the plane with their links "
        "(up to 120 frames, at most 100 dpi; adds some seconds per law)",
    )
    rep.set_defaults(func=_cmd_reproduce)


def _add_analyze(sub) -> None:
    ana = sub.add_parser(
        "analyze",
        help="check the paper's theorems, exact stability and tuned gains on its example",
        description="For each law on the paper's example: theorem-certified minimum gains, "
        "whether the reproduce defaults satisfy the theorem, the spectral abscissa of the "
        "defaults, tuned gains and their rate, stability maps, and simulated convergence "
        "of default, tuned and certified gains. Writes analysis.json and figures.",
    )
    _add_common(ana, "nashseek-analyze")
    ana.add_argument(
        "--map-points",
        type=MAP_POINTS,
        default=25,
        help="grid points per axis of the stability maps (default: %(default)s)",
    )
    ana.add_argument("--seed", type=SEED, default=0, help="tuning seed (default: %(default)s)")
    ana.add_argument("--quick", action="store_true",
                     help="a smaller tuning search (a smoke run; tuned gains may be further "
                     "from the best)")  # fmt: skip
    ana.set_defaults(func=_cmd_analyze)


def _add_bench(sub) -> None:
    ben = sub.add_parser(
        "bench",
        help="time nashseek against a scipy solve_ivp baseline (paper, batch, scale)",
        description="Benchmarks: the paper's four laws, a batch of runs, and the distributed "
        "filter law on Cournot markets of growing size, each against a vectorised scipy "
        "solve_ivp implementation of the same equations. Writes bench.json and a scaling plot.",
    )
    _add_out(ben, "nashseek-bench")
    ben.add_argument("--quick", action="store_true", help="small sizes (well under a minute)")
    ben.set_defaults(func=_cmd_bench)


def _add_study(sub) -> None:
    stu = sub.add_parser(
        "study",
        help="robustness studies (of the paper's example; robots: of five arms): "
        + ", ".join(studies.STUDIES),
        description="Run one robustness study (on the paper's example and its default graph, "
        "robots on a team of five two-link arms): "
        + "; ".join(f"{s.name}: {s.title}" for s in studies.STUDIES.values())
        + ". Writes figures (PNG, PDF) and study.json, and prints a table.",
    )
    stu.add_argument("name", choices=tuple(studies.STUDIES), metavar="NAME",
                     help="the study: " + ", ".join(studies.STUDIES))  # fmt: skip
    _add_out(stu, None, "nashseek-NAME")
    stu.add_argument("--quick", action="store_true",
                     help="fewer points, seeds and a shorter horizon")  # fmt: skip
    _add_dpi(stu)
    stu.set_defaults(func=_cmd_study)


def _add_games(sub) -> None:
    gam = sub.add_parser(
        "games",
        help="list the built-in games",
        description="List the built-in games of nashseek.games with their arguments.",
    )
    gam.set_defaults(func=_cmd_games)


_RUN_DESCRIPTION = (
    "Run the experiment described by a TOML file: [game] factory and args, [graph], [law] "
    "name and gains, [run] t1, x0 and options, and an optional [sweep] over dotted keys (see "
    "nashseek.experiments.config). The file is validated completely first; a bad file gets "
    "one line naming the key. Writes config.toml (every default filled in), summary.json, "
    "one CSV per run and distance.png/.pdf. Exit status 1 if a run failed, 2 on a bad file, "
    "130 or 143 when interrupted (SIGINT, SIGTERM; nothing is left half-written). "
    "AN EXPERIMENT FILE IS CODE: its factories (game.factory, law.factory) are imported and "
    "called while it is validated, as is any module under game.path or law.path. Only "
    "nashseek's own factories and modules under the file's own directory run by default; "
    "anything else (an installed module, the standard library, a path outside the file's "
    "directory) must be trusted with --trust-factory or the file's [trust] table. Run only "
    "files whose factories you would run as Python."
)


def _add_run(sub) -> None:
    run = sub.add_parser(
        "run",
        help="run an experiment written as a TOML file (game, graph, law, run, sweep)",
        description=_RUN_DESCRIPTION,
    )
    run.add_argument("experiment", metavar="EXPERIMENT.toml", help="the experiment file")
    _add_out(run, None, "nashseek-run-STEM of the file")
    _add_dpi(run)
    run.add_argument(
        "--trust-factory", action="append", default=[], metavar="NAME",
        help="also let the file's factories run code from NAME: an installed module and its "
        "submodules (e.g. mypackage, or os), a directory outside the file's (a value with a "
        "'/', relative to the current directory), or '*' for anything; repeatable",
    )  # fmt: skip
    run.add_argument("--max-runs", type=MAX_RUNS, default=config_plan.MAX_RUNS, metavar="N",
                     help="refuse a sweep of more than N runs before building any "
                     "(default: %(default)s)")  # fmt: skip
    run.add_argument(
        "--scheduler",
        default=None,
        metavar="local|ADDRESS",
        help="run the sweep in chunks on a Dask cluster: 'local' starts one on this machine "
        "(2 worker processes), an address such as tcp://host:8786 joins a running scheduler. "
        "Each worker process calls the factories once per run (the workers need the "
        "factories' modules at the same paths)",
    )
    run.add_argument(
        "--scheduler-timeout",
        type=POSITIVE,
        default=10.0,
        metavar="SECONDS",
        help="how long to try to reach the scheduler (default: %(default)s)",
    )
    run.add_argument(
        "--runtime",
        choices=("process", "mpi"),
        default="process",
        help="'mpi': run a sampled-data experiment with its players split over the MPI ranks "
        "(mpiexec -n R nashseek run EXP.toml --runtime mpi; needs run.sample_period). Every "
        "rank loads the file and calls its factories once",
    )
    run.add_argument(
        "--mpi-timeout",
        type=MPI_TIMEOUT,
        default=30.0,
        metavar="SECONDS",
        help="with --runtime mpi: abort the job when a rank stays silent this long, naming "
        "it and the period (default: %(default)s; at least 1). It must exceed the time one "
        "period takes to compute, or healthy ranks time out waiting for each other. A rank "
        "whose process dies is noticed by mpiexec first, which by default ends the others "
        "at once and silently; launch with mpiexec -disable-auto-cleanup for the survivors "
        "to name it",
    )
    run.set_defaults(func=_cmd_run)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="nashseek",
        description="Velocity-free Nash equilibrium seeking for second-order players.",
    )
    parser.add_argument("--version", action="version", version=f"nashseek {__version__}")
    parser.add_argument(
        "--no-cache", action="store_true",
        help="compile every program anew, and keep none (by default compiled programs are "
        f"kept in the user's cache directory, or in ${_cache.CACHE_ENV})",
    )  # fmt: skip
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in (_add_reproduce, _add_analyze, _add_bench, _add_study, _add_games, _add_run):
        add(sub)
    return parser


#: The environment variables that MPI launchers set in every process they start: the
#: number of processes, and this one's rank (MPICH and Intel MPI, Open MPI, MVAPICH).
MPI_SIZE_ENV = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MV2_COMM_WORLD_SIZE")
MPI_RANK_ENV = ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "MV2_COMM_WORLD_RANK", "PMIX_RANK")


def _launched_by_mpi() -> tuple[int, int] | None:
    """``(size, rank)`` where an MPI launcher started this process as one of several."""
    for name in MPI_SIZE_ENV:
        size = os.environ.get(name, "")
        if size.strip().isdigit() and int(size) > 1:
            ranks = (os.environ.get(r, "") for r in MPI_RANK_ENV)
            rank = next((int(r) for r in ranks if r.strip().isdigit()), 0)
            return int(size), rank
    return None


def _check_launch(args: argparse.Namespace) -> None:
    """Refuse several copies of a command that is not ``run --runtime mpi`` (they would
    race on one --out); the message on the first rank only."""
    launched = _launched_by_mpi()
    if launched is None or getattr(args, "runtime", None) == "mpi":
        return
    size, rank = launched
    if rank == 0:
        what = "run EXPERIMENT.toml --runtime mpi" if args.command == "run" else None
        hint = (
            f"add --runtime mpi (nashseek {what}), or start it once, without mpiexec"
            if what
            else f"nashseek {args.command} runs in one process: start it without mpiexec"
        )
        print(f"nashseek: error: started by mpiexec as {size} processes: each would run the "
              f"whole command and write the same --out; {hint}", file=sys.stderr)  # fmt: skip
    raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_launch(args)
    if not args.no_cache:
        _cache.enable()
    try:
        with _interrupt.handling():
            return args.func(args)
    except NashseekError as err:  # report user-facing failures without a traceback
        print(f"nashseek: error: {err}", file=sys.stderr)
        return 2
    except (_interrupt.Interrupted, KeyboardInterrupt) as err:  # Ctrl-C, SIGTERM: one line
        _interrupt.report()
        status = err.status if isinstance(err, _interrupt.Interrupted) else 130
        if argv is None:  # the program itself: end now, no teardown racing JAX's threads
            sys.stdout.flush()
            os._exit(status)
        return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
