"""The MPI runtime (``mpiexec -n R nashseek run EXP.toml --runtime mpi``) and own gradients.

The fast tests check :meth:`AbstractGame.own_gradient`, the partition and the
checks made before any message. The runs themselves go through the runtime's own code
(:func:`nashseek.experiments.mpi.run`) with R ranks as threads of this process, on the
in-memory MPI of ``_threaded_mpi``, and are compared with the single-process run to
1e-12. A few tests launch ``mpiexec`` (marked slow): where the process boundary is what
they test (exit codes, one line on stderr, a rank that dies or hangs, the command line).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import _threaded_mpi
import nashseek as ns
from nashseek.analysis import max_sample_period
from nashseek.errors import InputError
from nashseek.experiments import config, mpi
from nashseek.experiments.config import records
from nashseek.laws import LAWS

X0 = [-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5]
TS = 0.005
LAWS_TESTED = ("distributed_filter", "distributed_observer", "observer")


def experiment_text(law: str, *, sample_period: float | None = TS, sweep: str = "") -> str:
    period = "" if sample_period is None else f"sample_period = {sample_period}\n"
    return (
        '[game]\nfactory = "nashseek.games:connectivity_game"\n'
        '[graph]\nkind = "ring"\n'
        f'[law]\nname = "{law}"\n'
        f"[run]\nt1 = 1.0\nx0 = {X0}\nsamples = 101\n{period}{sweep}"
    )


def mpiexec() -> str:
    found = shutil.which("mpiexec") or Path(sys.executable).parent / "mpiexec"
    if not Path(found).exists():
        pytest.skip("no mpiexec")
    return os.fspath(found)


#: The launches compile with the suite's persistent compilation cache (conftest.py sets its
#: directory in the environment, which mpiexec's processes inherit), from any compile time.
CACHE = {"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}


def launch(ranks: int, path: Path, *extra: str, env=None, timeout: float = 600.0):
    """``mpiexec -n RANKS python -m nashseek.cli run NAME --runtime mpi ...`` in its directory.

    The timeout only catches a hung job: R ranks that each compile the loop share two
    cores, and a loaded machine has taken over a minute for five.
    """
    cmd = [mpiexec(), "-n", str(ranks), sys.executable, "-m", "nashseek.cli", "run", path.name]
    return subprocess.run(
        [*cmd, "--runtime", "mpi", "--dpi", "10", *extra],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **CACHE, **(env or {})},
        cwd=path.parent,
    )


def threaded(ranks: int, path: Path, out: Path, **options):
    """The MPI run of ``path`` on ``ranks`` threads (``nashseek.experiments.mpi.run`` on
    each, as every rank of ``mpiexec`` calls it): ``(status, message, done)`` by rank."""
    results, _ = _threaded_mpi.run_ranks(
        ranks, lambda MPI, rank: mpi.run(path, out=out, timeout=60.0, dpi=10, mpi=MPI, **options)
    )
    return results


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


# -- own gradients --------------------------------------------------------------------


class Fallback(ns.AbstractGame):
    """A game with only player_gradients: own_gradient is the generic fallback."""

    inner: ns.AbstractGame
    dims: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, inner):
        self.inner = inner
        self.dims = inner.dims

    def player_gradients(self, points):
        return self.inner.player_gradients(points)


GAMES = {
    "Game": lambda: ns.games.connectivity_game(),
    "indexed Game": lambda: ns.Game.from_indexed_cost(
        lambda i, x: (x[2 * i] - i) ** 2 + x[2 * i + 1] ** 2 + 0.3 * x[2 * i] * jnp.sum(x), [2] * 4
    ),
    "QuadraticGame": lambda: ns.games.random_quadratic_game([1, 2, 3], seed=2),
    "Cournot": lambda: ns.games.Cournot.random(6, seed=1),
    "fallback": lambda: Fallback(ns.games.connectivity_game_quadratic()),
}


@pytest.mark.fast_cases(2)
@pytest.mark.parametrize("name", GAMES)
def test_own_gradient_is_the_own_entries_of_player_gradients(name):
    game = GAMES[name]()
    points = np.random.default_rng(0).normal(size=(game.n_players, game.n))
    reference = np.asarray(game.player_gradients(points))
    for i in range(game.n_players):
        own = np.asarray(game.own_gradient(i, points[i]))
        assert own.shape == (game.dims[i],)
        np.testing.assert_allclose(own, reference[game.block(i)], rtol=1e-13, atol=1e-13)
    some = [game.n_players - 1, 0]
    many = np.asarray(game.own_gradients(some, points[some]))
    expected = np.concatenate([reference[game.block(i)] for i in some])
    np.testing.assert_allclose(many, expected, rtol=1e-13, atol=1e-13)


def test_own_gradient_of_a_game_evaluates_only_that_players_cost():
    calls: list[int] = []

    def cost(i):
        def f(x):
            calls.append(i)
            return (x[i] - i) ** 2 + 0.5 * x[i] * jnp.sum(x)

        return f

    game = ns.Game([cost(i) for i in range(3)])
    calls.clear()  # the constructor checks every cost
    point = jnp.array([0.3, -1.0, 2.0])
    g = game.own_gradient(1, point)
    assert set(calls) == {1}
    assert float(g[0]) == pytest.approx(2 * (-1.0 - 1) + 0.5 * (0.3 - 1.0 + 2.0) + 0.5 * -1.0)
    calls.clear()
    game.own_gradients([2, 0], jnp.stack([point, point]))
    assert set(calls) == {0, 2}


# -- the partition and the checks before any message ----------------------------------


def test_partition_covers_every_player_once_and_keeps_neighbours_together():
    ring = ns.Graph.ring(12)
    for ranks in range(1, 13):
        parts = mpi.partition(ring, 12, ranks)
        assert sorted(i for p in parts for i in p) == list(range(12))
        assert all(parts) and max(map(len, parts)) - min(map(len, parts)) <= 1
        where = {i: q for q, p in enumerate(parts) for i in p}
        cut = sum(where[i] != where[j] for i, j in ring.edges)
        assert cut == (0 if ranks == 1 else ranks)  # contiguous arcs of the ring
    assert mpi.partition(None, 5, 2) == [[0, 1, 2], [3, 4]]  # no graph: contiguous
    with pytest.raises(InputError):
        mpi.partition(ring, 12, 13)


def test_the_mpi_runtime_checks_its_input_before_any_message(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text(experiment_text("distributed_filter", sample_period=None))
    with pytest.raises(InputError, match=r"exp.toml: run.sample_period: required"):
        mpi.load_job(str(path), 2)
    path.write_text(experiment_text("distributed_filter"))
    with pytest.raises(InputError, match="at most one rank per player"):
        mpi.load_job(str(path), 6)
    job, _ = mpi.load_job(str(path), 5)
    assert job.n_periods == 200 and job.consensus
    path.write_text(experiment_text("observer", sweep='[sweep]\n"law.gains.k1" = [2.0, 4.0]\n'))
    with pytest.raises(InputError, match="not a sweep"):
        mpi.load_job(str(path), 2)


def test_mpi4py_and_dask_are_imported_only_when_asked_for():
    code = (
        "import sys, nashseek.cli\n"
        "from nashseek.experiments import mpi\nfrom nashseek.runtime import dask\n"
        "assert 'mpi4py' not in sys.modules and 'distributed' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


@pytest.mark.slow
def test_the_default_gains_are_stable_at_the_tested_sample_period():
    game = ns.games.connectivity_game()
    for law in LAWS_TESTED:  # bounds 0.012, 0.0086 and 0.11
        spec = LAWS[law]
        graph = ns.Graph.ring(5) if spec.requires_graph else None
        bound = max_sample_period(game, spec(**spec.default_gains), graph)
        assert TS < 0.6 * bound.period, law


# -- runs ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def single(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Each law's experiment file and its single-process ``nashseek run`` output."""
    root = tmp_path_factory.mktemp("mpi")
    done = {}
    for law in LAWS_TESTED:
        path = root / f"{law}.toml"
        path.write_text(experiment_text(law))
        result = config.run(config.load(path))
        assert result.runs[0].ok
        out = root / f"single-{law}"
        config.save(result, out, dpi=10)
        done[law] = (path, out)
    return done


def traffic_per_period(partition, edges, dims, consensus: bool, row=None) -> tuple[int, int]:
    """Messages and bytes per period by docs/distributed.md's formulas (``row``: the numbers
    of a player's broadcast rows, ``n`` for the paper's ``z_i``)."""
    rank = {i: r for r, part in enumerate(partition) for i in part}
    n, ranks = sum(dims), len(partition)
    if not consensus:  # the allgather of x: every rank's coordinates to every other rank
        return ranks * (ranks - 1), 8 * (ranks - 1) * n
    senders: dict[tuple[int, int], set[int]] = {}  # (r, q) -> S_rq
    for i, j in edges:
        if rank[i] != rank[j]:
            senders.setdefault((rank[i], rank[j]), set()).add(i)
            senders.setdefault((rank[j], rank[i]), set()).add(j)
    row = n if row is None else row
    size = sum(8 * (row + dims[i]) for players in senders.values() for i in players)
    return len(senders), size


def assert_equals_single(out: Path, reference: Path, experiment: dict | None = None) -> dict:
    """The MPI run's CSV and final actions equal the single-process run's to 1e-12, and it
    describes the same experiment (given: ``experiment``, whose game is another factory of
    the same game); returns its summary."""
    head, want = read_csv(reference / "run-000.csv")
    head2, got = read_csv(out / "run-000.csv")
    assert head == head2
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    ref = json.loads((reference / "summary.json").read_text())
    np.testing.assert_allclose(summary["runs"][0]["final_x"], ref["runs"][0]["final_x"],
                               rtol=0, atol=1e-12)  # fmt: skip
    if experiment is None:
        assert summary["experiment"] == ref["experiment"]
    else:
        assert summary["experiment"] == experiment
        drop = {"game", "trust"}  # the rest (graph, law, run, sweep) is the reference's
        assert {k: v for k, v in summary["experiment"].items() if k not in drop} == {
            k: v for k, v in ref["experiment"].items() if k not in drop
        }
    assert (out / "config.toml").exists()
    return summary


#: each law at a partition into ranks; one player per rank (R = 5) for a consensus law,
#: a rank that holds several players and neighbours on another rank (R = 2) for every
#: law, and the trivial partition (R = 1) once: each rank compiles its own period map, so
#: the grid of every law at every R is not run
MPI_CASES = [
    ("distributed_filter", 1),
    ("distributed_filter", 5),
    ("distributed_observer", 2),
    ("observer", 2),
]


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize(("law", "ranks"), MPI_CASES)
def test_mpi_equals_the_single_process_run(single, law, ranks, tmp_path):
    path, reference = single[law]
    out = tmp_path / "out"
    outcomes = threaded(ranks, path, out)
    assert [status for status, _, _ in outcomes.values()] == [0] * ranks
    assert outcomes[0][2] is not None and all(outcomes[r][2] is None for r in range(1, ranks))
    summary = assert_equals_single(out, reference)
    runtime = summary["runtime"]
    assert runtime["kind"] == "mpi" and runtime["ranks"] == ranks
    assert sorted(i for p in runtime["partition"] for i in p) == list(range(5))
    assert len(runtime["partition"]) == ranks
    assert (runtime["messages"] > 0 and runtime["bytes"] > 0) == (ranks > 1)
    assert runtime["wall_s"] > 0
    consensus = law != "observer"
    per_period, size = traffic_per_period(
        runtime["partition"], ns.Graph.ring(5).edges, [2] * 5, consensus
    )
    periods = 200 if consensus else 201  # the centralized laws exchange at the last sample too
    assert (runtime["messages"], runtime["bytes"]) == (periods * per_period, periods * size)
    if consensus:  # one message per neighbouring rank and period
        assert runtime["exchange"] == "neighbourhood"
    else:  # centralized: an allgather of x, every rank to every other
        assert runtime["exchange"] == "allgather"
        assert "allgather" in " ".join(summary["notes"])


@pytest.fixture(scope="module")
def triggered(tmp_path_factory) -> tuple[Path, Path]:
    """An experiment with event-triggered broadcasts over lossy links, and its
    single-process output."""
    root = tmp_path_factory.mktemp("mpi-triggered")
    path = root / "triggered.toml"
    path.write_text(
        experiment_text("distributed_observer") + "trigger = { c1 = 0.02, rate = 0.5 }\n"
        "loss = 0.2\n"
    )
    result = config.run(config.load(path))
    assert result.runs[0].ok
    out = root / "single"
    config.save(result, out, dpi=10)
    return path, out


@pytest.mark.slow
@pytest.mark.parametrize("ranks", [1, 3])  # (one player per rank: the R = 5 case above)
def test_mpi_sends_only_what_is_triggered_and_equals_the_single_process(
    triggered, ranks, tmp_path
):
    path, reference = triggered
    out = tmp_path / "out"
    outcomes = threaded(ranks, path, out)
    assert [status for status, _, _ in outcomes.values()] == [0] * ranks
    head, want = read_csv(reference / "run-000.csv")
    head2, got = read_csv(out / "run-000.csv")
    assert head == head2
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    runtime = summary["runtime"]
    ref = json.loads((reference / "summary.json").read_text())["runs"][0]["communication"]
    assert summary["runs"][0]["communication"] == ref
    # the same broadcasts, and the same messages lost (the same seed) in both runtimes
    assert runtime["broadcasts"] == ref["broadcasts"]
    assert runtime["delivered"] == ref["delivered"] < ref["messages"]
    per_period, full = traffic_per_period(
        runtime["partition"], ns.Graph.ring(5).edges, [2] * 5, True
    )
    assert runtime["messages"] + runtime["empty_messages"] == 200 * per_period
    if ranks > 1:  # fewer bytes than every player sending every period
        assert 0 < runtime["bytes"] < 200 * full
    else:
        assert runtime["messages"] == runtime["bytes"] == 0


@pytest.mark.slow
def test_the_loss_seed_and_a_trigger_without_sample_period_run_under_mpi(tmp_path):
    """The MPI runtime takes the run's options from the one list the single process uses:
    ``loss_seed`` picks the lost messages there too, and a trigger without
    ``sample_period`` samples at its check period (both were dropped or refused)."""
    path = tmp_path / "seeded.toml"
    path.write_text(
        experiment_text("distributed_observer", sample_period=None)
        + "trigger = {}\nloss = 0.3\nloss_seed = 7\n"
    )
    result = config.run(config.load(path))
    reference = tmp_path / "single"
    config.save(result, reference, dpi=10)
    outcomes = threaded(2, path, tmp_path / "out")
    assert [status for status, _, _ in outcomes.values()] == [0, 0]
    _, want = read_csv(reference / "run-000.csv")
    _, got = read_csv(tmp_path / "out" / "run-000.csv")
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    ref = json.loads((reference / "summary.json").read_text())["runs"][0]["communication"]
    assert summary["runtime"]["delivered"] == ref["delivered"]
    # the communication block one process writes, from the ranks' counts
    assert summary["runs"][0]["communication"] == ref
    # seed 7 loses other messages than seed 0 (which every MPI run used before)
    seed0 = tmp_path / "seed0.toml"
    seed0.write_text(path.read_text().replace("loss_seed = 7\n", ""))
    other = records.communication(config.run(config.load(seed0)).runs[0])
    assert other is not None and other["delivered"] != ref["delivered"]


def test_the_traffic_formula_gives_the_documented_example():
    # docs/distributed.md: the paper's ring on 3 ranks sends 6 messages, 576 bytes a period
    edges = ns.Graph.ring(5).edges
    assert traffic_per_period([[0, 1], [2, 3], [4]], edges, [2] * 5, True) == (6, 576)
    assert traffic_per_period([[0, 1], [2, 3], [4]], edges, [2] * 5, False) == (6, 160)
    assert traffic_per_period([list(range(5))], edges, [2] * 5, True) == (0, 0)


RECORDING_GAME = """
import os
import threading

import jax

import nashseek as ns


def _record(i, who):
    def write():
        path = os.path.join(os.environ["NASHSEEK_TEST_RECORD"], f"{os.getpid()}.txt")
        with open(path, "a") as fh:
            fh.write(f"{who} {i}\\n")

    return write


def make():
    # who evaluates: the MPI rank of this process (mpiexec), else the thread that built
    # the game (a rank of the threaded runtime builds its own), else "-"
    who = os.environ.get("PMI_RANK") or threading.current_thread().name.removeprefix("rank-")
    who = who if who.isdigit() else "-"
    base = ns.games.connectivity_game()

    def cost(i):
        def f(x):
            jax.debug.callback(_record(i, who))  # each evaluation, by whoever built the game
            return base.cost(i, x)

        return f

    return ns.Game([cost(i) for i in range(base.n_players)], dims=base.dims)
"""


def evaluations(directory: Path) -> dict[tuple[str, int], int]:
    """(rank, player) -> how many times that rank evaluated that player's cost."""
    counts: dict[tuple[str, int], int] = {}
    for path in directory.glob("*.txt"):
        for line in path.read_text().splitlines():
            rank, player = line.split()
            counts[rank, int(player)] = counts.get((rank, int(player)), 0) + 1
    return counts


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, dict[tuple[str, int], int], dict]:
    """An experiment whose game records each cost evaluation, what the checks before the
    first period and the equilibrium of the summary cost (measured in this process), and
    the experiment as its summary records it."""
    tmp_path = tmp_path_factory.mktemp("mpi-recording")
    (tmp_path / "recording_game.py").write_text(RECORDING_GAME)
    path = tmp_path / "exp.toml"
    path.write_text(
        experiment_text("distributed_filter").replace(
            "nashseek.games:connectivity_game", "recording_game:make"
        )
    )
    setup_dir = tmp_path / "setup"
    setup_dir.mkdir()
    os.environ["NASHSEEK_TEST_RECORD"] = os.fspath(setup_dir)
    try:
        with contextlib.chdir(tmp_path):
            experiment = config.load(path)
            plan = config._prepare(experiment, path.name, tmp_path)
            ns.nash_equilibrium(plan.points[0].game)
        jax.effects_barrier()
    finally:
        del os.environ["NASHSEEK_TEST_RECORD"]
    setup = evaluations(setup_dir)
    assert all(setup.get(("-", i), 0) < 100 for i in range(5))
    return path, setup, experiment.to_dict(mode="json")


def assert_own_costs_only(counts, parts, setup) -> None:
    for rank, own in enumerate(parts):
        for i in range(5):
            seen = counts.get((str(rank), i), 0)
            if i in own:  # at every one of the 200 periods
                assert seen >= 200, (rank, i, seen)
            else:  # never in a period: at most what the checks and the equilibrium cost
                assert seen <= setup.get(("-", i), 0), (rank, i, seen)


def test_each_rank_evaluates_only_its_own_players_costs_in_the_periods(
    recording, tmp_path, monkeypatch
):
    path, setup, _ = recording
    record = tmp_path / "record"
    record.mkdir()
    monkeypatch.setenv("NASHSEEK_TEST_RECORD", os.fspath(record))
    monkeypatch.delenv("PMI_RANK", raising=False)
    outcomes = threaded(2, path, tmp_path / "out")
    jax.effects_barrier()
    assert [status for status, _, _ in outcomes.values()] == [0, 0]
    parts = json.loads((tmp_path / "out" / "summary.json").read_text())["runtime"]["partition"]
    assert_own_costs_only(evaluations(record), parts, setup)


def test_a_missing_sample_period_stops_every_rank_before_any_message(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text(experiment_text("distributed_filter", sample_period=None))
    outcomes = threaded(2, path, tmp_path / "never")
    assert [status for status, _, _ in outcomes.values()] == [2, 2]
    assert "exp.toml: run.sample_period: required" in outcomes[0][1]
    assert outcomes[1][1] is None  # one message, from the lowest rank that found it
    assert not (tmp_path / "never").exists()


# -- mpiexec: the process boundary --------------------------------------------------------

#: The experiment of the launches with a failing rank: a consensus law whose two-rank
#: programs test_mpi_equals_the_single_process_run compiled into the persistent cache
#: (shared with the launches), so these launches compile nothing.
FAULTY = "distributed_observer"


@pytest.mark.slow
@pytest.mark.covered_elsewhere(processes=True)
def test_mpiexec_runs_the_command_line_and_each_process_evaluates_only_its_own_costs(
    single, recording, tmp_path
):
    # the one real launch of a run: two processes, each its own JAX, the CLI's report; the
    # game (the paper's, with each cost evaluation recorded by the process that made it)
    # shows that each process evaluates only its own players' costs in the periods
    path, setup, experiment = recording
    record = tmp_path / "record"
    record.mkdir()
    out = tmp_path / "out"
    proc = launch(2, path, "--out", str(out), env={"NASHSEEK_TEST_RECORD": os.fspath(record)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = assert_equals_single(out, single["distributed_filter"][1], experiment)
    assert summary["runtime"]["ranks"] == 2
    assert "messages" in proc.stdout and "between 2 ranks" in proc.stdout
    assert proc.stdout.startswith("nashseek ") and "(MPI: 2 ranks, 200 periods" in proc.stdout
    assert_own_costs_only(evaluations(record), summary["runtime"]["partition"], setup)


@pytest.mark.slow
def test_a_missing_sample_period_is_one_line_and_exit_2_on_every_rank(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text(experiment_text("distributed_filter", sample_period=None))
    proc = launch(2, path, "--out", str(tmp_path / "never"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    assert line.startswith("nashseek: error: exp.toml: run.sample_period: required")
    assert not (tmp_path / "never").exists()


@pytest.mark.slow
def test_a_silent_rank_is_named_and_the_job_ends_within_the_timeout(single, tmp_path):
    path, _ = single[FAULTY]
    tick = time.perf_counter()
    proc = launch(2, path, "--out", str(tmp_path / "never"), "--mpi-timeout", "2",
                  env={mpi.FAULT_ENV: "1:50"}, timeout=300)  # fmt: skip
    elapsed = time.perf_counter() - tick
    assert proc.returncode != 0
    assert elapsed < 240  # a hung job runs into the 300 s limit instead
    assert "rank 0: no data from rank 1 for period 50 (t = 0.25) within --mpi-timeout 2 s" in (
        proc.stderr
    )
    assert not (tmp_path / "never").exists()


@pytest.mark.slow
@pytest.mark.parametrize("cleanup", [True, False], ids=["default", "disable-auto-cleanup"])
def test_a_killed_rank_ends_the_job_within_the_timeout(single, tmp_path, cleanup):
    path, _ = single[FAULTY]
    flags = [] if cleanup else ["-disable-auto-cleanup"]
    cmd = [mpiexec(), *flags, "-n", "2", sys.executable, "-m", "nashseek.cli", "run", path.name,
           "--runtime", "mpi", "--mpi-timeout", "2", "--out", str(tmp_path / "never")]  # fmt: skip
    tick = time.perf_counter()
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, cwd=path.parent,
        env={**os.environ, **CACHE, mpi.FAULT_ENV: "1:50:exit"},
    )  # fmt: skip
    assert proc.returncode != 0 and time.perf_counter() - tick < 240
    assert not (tmp_path / "never").exists()
    if not cleanup:  # the survivor names the dead rank and the period
        assert "rank 0: no data from rank 1 for period 50 (t = 0.25)" in proc.stderr


# -- parts laid out by what they declare ------------------------------------------------


class _TwoRowConsensus(ns.laws.AbstractAffineGradientInformation):
    """The paper's consensus ``z`` and a second per-player state ``s`` that the neighbours
    also read (``s_i`` tracks ``z_i`` and agrees with the neighbours' ``s_j``): two
    broadcast states, no exact sampled step (the default form steps it)."""

    gain: float = 200.0
    agree: float = 5.0
    requires_graph: ClassVar[bool] = True
    state_names: ClassVar[tuple[str, ...]] = ("z", "s")

    def init(self, x0, game):
        zeros = jnp.zeros((game.n_players, game.n), dtype=x0.dtype)
        return {"z": zeros, "s": zeros}

    def equilibrium(self, x_star, game):
        rows = jnp.broadcast_to(x_star, (game.n_players, game.n))
        return {"z": rows, "s": rows}

    def gradient(self, t, state, x, game):
        return game.player_gradients(state["z"])

    def rhs(self, t, state, x, game, graph):
        z, s = state["z"], state["s"]
        degree = graph.degree[:, None]
        anchored = graph.anchor_apply(game.owner, z - x[None, :])
        return {
            "z": -self.gain * (degree * z - graph.neighbour_sum(z, "z") + anchored),
            "s": -(s - z) - self.agree * self.disagreement(s, degree, graph),
        }

    def disagreement(self, s, degree, graph):
        return degree * s - graph.neighbour_sum(s, "s")


class _LocalOnly(_TwoRowConsensus):
    """The same, with ``s`` kept to each player (not broadcast)."""

    def broadcasts(self):
        return ("z",)

    def disagreement(self, s, degree, graph):
        return jnp.zeros_like(s)


def _direct(ranks: int, job) -> dict:
    """``nashseek.runtime.mpi.run`` of ``job`` on ``ranks`` threads: rank 0's result."""
    from nashseek.runtime import mpi as runtime

    results, _ = _threaded_mpi.run_ranks(
        ranks, lambda MPI, rank: runtime.run(lambda size: job, timeout=60.0, mpi=MPI)
    )
    assert [results[r].status for r in range(ranks)] == [0] * ranks
    return results[0].result


@pytest.mark.slow
@pytest.mark.parametrize("part", [_TwoRowConsensus, _LocalOnly], ids=["both-sent", "one-sent"])
def test_a_part_with_several_row_states_runs_split_by_its_declared_layout(part):
    """Every state one row per player (the default ``row_owners``): each rank holds its
    players' rows of both, sends the broadcast ones, and the run equals one process."""
    from nashseek.edge.prepare import prepare
    from nashseek.runtime.mpi import MPIJob

    game, graph = ns.games.connectivity_game(), ns.Graph.ring(5)
    law = ns.SeekingLaw(4.0, part(), ns.laws.Observer(k2=4.0, k3=4.0))
    options = dict(graph=graph, n_points=11, sample_period=TS)
    single = ns.simulate(game, law, X0, 0.25, **options)
    run = prepare(game, law, X0, 0.25, **options)
    job = MPIJob(run.loop, run.state0, graph, run.ts, TS, 0.25)
    got = _direct(3, job)
    np.testing.assert_allclose(got.x, single.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.v, single.v, rtol=0, atol=1e-12)
    # what is exchanged: the broadcast rows of each boundary player, then its action
    width = 10 * len(part().broadcasts())
    per_period = traffic_per_period(got.runtime["partition"], graph.edges, [2] * 5, True, width)
    assert got.runtime["messages"] == 50 * per_period[0]
    assert got.runtime["bytes"] == 50 * per_period[1]


def test_a_layout_a_rank_cannot_split_is_refused_before_any_message():
    from nashseek.edge.prepare import prepare
    from nashseek.runtime.mpi import MPIJob

    game = ns.games.cournot_firms()
    graph = ns.Graph.complete(game.n_players)
    law = ns.distributed_cluster_filter_based(k1=4, k2=40, k3=200, k4=50)
    run = prepare(game, law, np.zeros(game.n), 0.2, graph=graph, sample_period=0.01)
    with pytest.raises(InputError, match=r"state 'zeta' declares rows owned by players \["):
        MPIJob(run.loop, run.state0, graph, run.ts, 0.01, 0.2)
