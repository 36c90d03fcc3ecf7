"""Hostile input, second round, on the experiment engine, its outputs and the command line.

Each case failed before its fix: a factory that ran whatever it named, an output that
replaced a user's file, a partial directory left by a signal, a misleading message or a
raw exception. The item of issue 18 is named in each test's first comment.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import nashseek as ns
from nashseek import cli
from nashseek.errors import InputError
from nashseek.experiments import _interrupt as _interrupt_module
from nashseek.experiments import config, paper
from nashseek.experiments._files import MARKER, WRITE_DELAY_ENV, output_directory
from nashseek.experiments.config import runner
from nashseek.experiments.config.trust import loaded_module
from nashseek.experiments.report import MIN_DPI, Report, save_report

ROOT = Path(__file__).resolve().parents[1]

RUN = """
[law]
name = "observer"

[run]
t1 = 0.5
x0 = "zeros"
samples = 11
"""


def experiment(game: str = 'factory = "nashseek.games:connectivity_game"', extra: str = ""):
    return f"[game]\n{game}\n{RUN}{extra}"


def write(directory: Path, text: str, name: str = "exp.toml") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / name
    path.write_text(text)
    return path


def run_cli(*argv: object) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([*map(str, argv)])
    return rc, out.getvalue(), err.getvalue()


def one_line(stderr: str, *expected: str) -> None:
    assert stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    for text in expected:
        assert text in stderr, stderr


#: A game module as a user writes it beside the experiment: it counts its calls in a file.
GAME_MODULE = """
import os
import nashseek as ns

PLAYERS = {players}
CALLS = []


def make(**kwargs):
    CALLS.append(os.getpid())
    with open(os.path.join(os.path.dirname(__file__), "calls.txt"), "a") as fh:
        fh.write("call\\n")
    return ns.games.Cournot(20.0, 2.0, [1.0] * PLAYERS, [0.5] * PLAYERS)


def leaves():
    import sys
    sys.exit(0)


def wanders():
    os.chdir(os.path.dirname(os.path.dirname(__file__)) + "/elsewhere")
    return make()
"""


def game_module(directory: Path, name: str = "user_game", players: int = 2) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.py"
    path.write_text(GAME_MODULE.format(players=players))
    return path


def calls(directory: Path) -> int:
    file = directory / "calls.txt"
    return len(file.read_text().splitlines()) if file.exists() else 0


# -- S1: an experiment file is code -----------------------------------------------------


def test_a_standard_library_factory_is_refused_without_the_opt_in_and_runs_with_it(tmp_path):
    # S1: factory = "os:system" ran a shell command during validation
    made = tmp_path / "made-by-the-factory"
    game = f'factory = "os:makedirs"\nargs = {{ name = "{made.as_posix()}" }}'
    path = write(tmp_path / "exp", experiment(game))
    rc, stdout, stderr = run_cli("run", path, "--out", tmp_path / "out")
    assert rc == 2 and stdout == "" and not made.exists()
    one_line(stderr, "game.factory: 'os' is a module of the Python standard library",
             "--trust-factory os", '[trust] factories = ["os"]')  # fmt: skip
    # trusted on the command line, it runs (and returns no game)
    rc, _, stderr = run_cli("run", path, "--out", tmp_path / "out", "--trust-factory", "os")
    assert rc == 2 and made.is_dir()
    one_line(stderr, "game.factory: os:makedirs returned a NoneType, not a nashseek game")
    # trusted by the file's own [trust] table, likewise
    made.rmdir()
    write(tmp_path / "exp", experiment(game, '\n[trust]\nfactories = ["os"]\n'))
    with pytest.raises(InputError, match="returned a NoneType"):
        config.load(path)
    assert made.is_dir()


def test_an_installed_package_and_a_path_outside_the_files_directory_need_trust(tmp_path):
    # S1: other installed packages ran, and game.path accepted ../.. and absolute paths
    path = write(tmp_path / "exp", experiment('factory = "numpy:zeros"\nargs = { shape = 2 }'))
    with pytest.raises(InputError, match="'numpy' is an installed module.*--trust-factory numpy"):
        config.load(path)
    game_module(tmp_path / "shared")
    for where in ("../shared", (tmp_path / "shared").as_posix()):
        write(tmp_path / "exp", experiment(f'factory = "user_game:make"\npath = "{where}"'))
        with pytest.raises(InputError, match=r"game\.path: .*shared' is outside the experi"):
            config.load(path)
    trusted = experiment('factory = "user_game:make"\npath = "../shared"',
                         '\n[trust]\npaths = ["../shared"]\n')  # fmt: skip
    write(tmp_path / "exp", trusted)
    loaded = config.load(path)
    assert loaded.game.path == os.fspath((tmp_path / "shared").resolve())
    assert calls(tmp_path / "shared") == 1
    # the resolved config.toml records the trust it ran with: it runs again from elsewhere
    again = write(tmp_path / "rerun", loaded.to_toml(), "config.toml")
    assert config.load(again) == loaded
    assert not (tmp_path / "exp" / "calls.txt").exists()


def test_a_module_under_the_experiments_directory_runs(tmp_path):
    # S1: the default trust is nashseek's factories and the file's own directory
    game_module(tmp_path / "exp")
    game_module(tmp_path / "exp" / "models", "deeper", players=3)
    path = write(tmp_path / "exp", experiment('factory = "user_game:make"'))
    assert config.load(path).game.path == os.fspath((tmp_path / "exp").resolve())
    write(tmp_path / "exp", experiment('factory = "deeper:make"\npath = "models"'))
    plan = config.plan_for(config.load(path))
    assert plan.points[0].game.n_players == 3


def test_a_same_named_module_in_another_directory_is_loaded_from_its_own_file(tmp_path):
    # W2: the second experiment silently ran the first one's module
    for where, players in (("first", 2), ("second", 3)):
        game_module(tmp_path / where, players=players)
        write(tmp_path / where, experiment('factory = "user_game:make"'))
    first = config.plan_for(config.load(tmp_path / "first" / "exp.toml"))
    second = config.plan_for(config.load(tmp_path / "second" / "exp.toml"))
    assert first.points[0].game.n_players == 2 and second.points[0].game.n_players == 3
    assert "user_game" not in sys.modules  # no bare name that a later import would reuse
    a, b = (loaded_module(tmp_path / w / "user_game.py") for w in ("first", "second"))
    assert a is not None and b is not None and a is not b
    assert (a.PLAYERS, b.PLAYERS) == (2, 3)
    # an edited module is loaded again, not served from the earlier load
    time.sleep(0.01)
    game_module(tmp_path / "first", players=4)
    again = config.plan_for(config.load(tmp_path / "first" / "exp.toml"))
    assert again.points[0].game.n_players == 4


def test_a_factory_that_exits_is_an_error_naming_it(tmp_path):
    # M7: sys.exit(0) in a factory made nashseek run exit 0 with nothing written
    game_module(tmp_path / "exp")
    path = write(tmp_path / "exp", experiment('factory = "user_game:leaves"'))
    rc, stdout, stderr = run_cli("run", path, "--out", tmp_path / "out")
    assert rc == 2 and stdout == "" and not (tmp_path / "out").exists()
    one_line(stderr, "game.factory: user_game:leaves(**args) called sys.exit(0)")


def test_a_factory_that_changes_directory_does_not_move_the_output(tmp_path, monkeypatch):
    # M13: the CLI printed, and wrote to, a path relative to the factory's new directory
    game_module(tmp_path / "exp")
    (tmp_path / "elsewhere").mkdir()
    write(tmp_path / "exp", experiment('factory = "user_game:wanders"'))
    monkeypatch.chdir(tmp_path)
    rc, stdout, _ = run_cli("run", "exp/exp.toml", "--out", "results", "--dpi", MIN_DPI)
    assert rc == 0 and Path.cwd() == tmp_path
    assert (tmp_path / "results" / "summary.json").is_file()
    assert not (tmp_path / "elsewhere" / "results").exists()
    assert "wrote 5 files to results" in stdout


def test_a_factory_is_called_once_per_run_and_once_per_worker_process(tmp_path):
    # M8: the factory was called twice per run (2R times under MPI; each rank once now)
    game_module(tmp_path / "exp")
    sweep = '\n[sweep]\n"law.gains.k1" = [1.0, 2.0, 3.0]\n'
    path = write(tmp_path / "exp", experiment('factory = "user_game:make"', sweep))
    rc, _, _ = run_cli("run", path, "--out", tmp_path / "out", "--dpi", MIN_DPI)
    assert rc == 0 and calls(tmp_path / "exp") == 1
    # S1 (Dask): a worker process builds a run's game once, whatever its number of chunks
    exp = config.load(path)
    plan = config.plan_for(exp)
    assert calls(tmp_path / "exp") == 2
    where = (os.fspath(plan.base_dir), plan.trust, "one-run")
    for i, p in enumerate(plan.points):
        rows = runner._run_on_worker(exp.to_dict(), [(i, p.params, p.config.to_dict())], where,
                                     False)  # fmt: skip
        assert rows[0][4] == "ok"
    assert calls(tmp_path / "exp") == 3
    runner._run_on_worker(exp.to_dict(), [(0, {}, plan.points[0].config.to_dict())],
                          (*where[:2], "another-run"), False)  # fmt: skip
    assert calls(tmp_path / "exp") == 4


# -- D1-D4: outputs that never lose a user's file ---------------------------------------


class _Tiny(Report):
    def __init__(self, n: int):
        self.n = n

    def data(self):
        return {**{f"run-{i:03d}.csv": "t\n0\n" for i in range(self.n)}, "summary.json": {}}

    def figures(self):
        return {}

    def table(self):
        return ""


def test_a_foreign_non_empty_out_is_refused_unless_forced(tmp_path):
    # D1: --out into an existing directory replaced the user's summary.json
    out = tmp_path / "mine"
    out.mkdir()
    (out / "summary.json").write_text("my notes")
    with pytest.raises(InputError, match=r"is not empty \(summary.json\).*--force"):
        save_report(_Tiny(1), out)
    assert (out / "summary.json").read_text() == "my notes"
    path = write(tmp_path / "exp", experiment())
    rc, stdout, stderr = run_cli("run", path, "--out", out)
    assert rc == 2 and stdout == ""  # before any work
    one_line(stderr, "--out", "is not an earlier nashseek output", "--force")
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    rc, _, _ = run_cli("run", path, "--out", out, "--force", "--dpi", MIN_DPI)
    assert rc == 0 and (out / MARKER).is_file()
    assert json.loads((out / "summary.json").read_text())["runs"][0]["status"] == "ok"


def test_an_earlier_output_is_replaced_and_its_stale_files_removed(tmp_path):
    # D1: the run-NNN.csv files of an earlier, larger sweep stayed beside the new ones
    out = tmp_path / "out"
    save_report(_Tiny(3), out)
    (out / "my-notes.txt").write_text("kept")
    save_report(_Tiny(1), out)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [MARKER, "my-notes.txt", "run-000.csv", "summary.json"]
    )
    assert json.loads((out / MARKER).read_text())["files"] == ["run-000.csv", "summary.json"]


def test_the_experiment_file_is_never_overwritten(tmp_path, monkeypatch):
    # D2: nashseek run config.toml --out . replaced the user's file (its comments lost)
    text = "# my comments\n" + experiment()
    path = write(tmp_path, text, "config.toml")
    monkeypatch.chdir(tmp_path)
    for extra in ([], ["--force"]):
        rc, stdout, stderr = run_cli("run", "config.toml", "--out", ".", *extra)
        assert rc == 2 and stdout == ""
        one_line(stderr, "holds the experiment file 'config.toml'", "write the output elsewhere")
    assert path.read_text() == text and sorted(os.listdir(tmp_path)) == ["config.toml"]
    # nor when rerunning an earlier output's config.toml into that output
    assert run_cli("run", "config.toml", "--out", "first", "--dpi", MIN_DPI)[0] == 0
    rc, _, stderr = run_cli("run", "first/config.toml", "--out", "first")
    assert rc == 2 and "holds the experiment file" in stderr


def test_every_target_is_checked_before_the_first_rename(tmp_path):
    # D4: a directory at out/summary.json gave IsADirectoryError with half the set replaced
    out = tmp_path / "out"
    save_report(_Tiny(2), out)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    (out / "summary.json").unlink()
    (out / "summary.json").mkdir()
    del before["summary.json"]
    with pytest.raises(InputError, match=r"summary.json' is a directory.*nothing was written"):
        save_report(_Tiny(1), out)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no partial directory


def test_an_error_while_writing_leaves_no_partial_directory(tmp_path):
    # D3: the temporary directory is removed whatever ends the block
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), output_directory(out, []) as tmp:
        (tmp / "a.txt").write_text("x")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_while_writing_leaves_nothing_partial(tmp_path, signum, status):
    # D3, R8: SIGTERM left .NAME.partial-* directories; Ctrl-C printed a long traceback
    # one run (the program of this file's runs, in the suite's shared compilation cache):
    # its five files, with the delay after each, leave seconds to signal it mid-write
    path = write(tmp_path / "exp", experiment())
    out = tmp_path / "results"
    save_report(_Tiny(1), out)  # an earlier output: the partial directory is made inside it
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    env = {**os.environ, WRITE_DELAY_ENV: "2", "PYTHONPATH": os.fspath(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "nashseek", "run", os.fspath(path), "--out", os.fspath(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not any(p.name.startswith(".results.partial-") for p in out.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.5)  # some files written into it
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == status, stderr
    assert stderr.strip().splitlines() == ["nashseek: interrupted"], stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp", "results"]


STUCK = """
import os


def make():
    # (the C library's system() does not return to Python on a signal)
    os.system("exec sleep 9 >/dev/null 2>&1 </dev/null")
"""


@pytest.mark.slow
def test_a_signal_ends_a_process_stuck_outside_python_within_the_grace_time(tmp_path):
    # R8: a signal while the main thread is in compiled code (a solve) is handled by the
    # watchdog: one line, exit status 143, within GRACE_S seconds
    (tmp_path / "exp").mkdir()
    (tmp_path / "exp" / "stuck.py").write_text(STUCK)
    path = write(tmp_path / "exp", experiment('factory = "stuck:make"'))
    env = {**os.environ, "PYTHONPATH": os.fspath(ROOT / "src")}
    err = tmp_path / "stderr.txt"
    with open(err, "w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "nashseek", "run", os.fspath(path), "--out",
             os.fspath(tmp_path / "out")],
            stdout=subprocess.DEVNULL, stderr=fh, env=env,
        )  # fmt: skip
    deadline = time.monotonic() + 60
    while "sleep 9" not in subprocess.run(["ps", "-eo", "args"], capture_output=True,
                                          text=True).stdout:  # fmt: skip
        assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
        time.sleep(0.1)
    start = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    assert time.monotonic() - start < 7  # the grace time (3 s), not the 9 s of the sleep
    assert proc.returncode == 143
    assert err.read_text().strip().splitlines() == ["nashseek: interrupted"]
    assert not (tmp_path / "out").exists()


# -- the sweep and the file -------------------------------------------------------------


def test_overlapping_sweep_keys_are_refused(tmp_path):
    # W3: "law.gains.k1" with "law.gains": both runs used one value, labelled with the other
    sweep = '\n[sweep]\n"law.gains" = [{ k1 = 1.0 }]\n"law.gains.k1" = [2.0, 3.0]\n'
    path = write(tmp_path, experiment(extra=sweep))
    with pytest.raises(InputError, match=r'sweep."law.gains.k1": overlaps sweep."law.gains"'):
        config.load(path)


def test_a_sweep_over_the_law_records_each_runs_gains(tmp_path):
    # W5: a law.name sweep recorded no gains in config.toml (nor per run)
    sweep = '\n[sweep]\n"law.name" = ["observer", "filter"]\n'
    path = write(tmp_path, experiment(extra=sweep))
    rc, _, _ = run_cli("run", path, "--out", tmp_path / "out", "--dpi", MIN_DPI)
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    expected = [ns.laws.LAWS[n].default_gains for n in ("observer", "filter")]
    assert [r["gains"] for r in summary["runs"]] == [dict(g) for g in expected]
    text = (tmp_path / "out" / "config.toml").read_text()
    assert "# The sweep changes the law; the gains of each run's law:" in text
    assert "observer: k1 = 4, k2 = 10, k3 = 20 (run 0)" in text, text
    assert config.load(tmp_path / "out" / "config.toml").sweep == {
        "law.name": ["observer", "filter"]
    }


def test_a_noise_sweep_without_a_noise_table_names_the_table(tmp_path):
    # M1: it blamed a run.solver that the file does not have
    path = write(tmp_path, experiment(extra='\n[sweep]\n"run.noise.sigma_x" = [0.1, 0.2]\n'))
    with pytest.raises(InputError, match=r"has no \[run\] noise table for the sweep to vary"):
        config.load(path)
    # sweeping whole noise tables works: the default solver gives way to the SDE solver
    write(tmp_path, experiment(extra='\n[sweep]\n"run.noise" = [{ sigma_x = 0.1 }]\n'))
    plan = config.plan_for(config.load(path))
    assert plan.points[0].config.run.solver is None and plan.points[0].noise is not None


def test_a_byte_order_mark_is_skipped(tmp_path):
    # M4: a UTF-8 BOM (Windows editors) was reported as "Invalid statement"
    path = tmp_path / "exp.toml"
    path.write_bytes(b"\xef\xbb\xbf" + experiment().encode())
    assert config.load(path).run.t1 == 0.5


def test_a_big_sweep_is_counted_first_and_capped(tmp_path):
    # H2: a 100^3 sweep printed nothing for 90 s while its memory grew
    values = ", ".join(str(float(k)) for k in range(1, 101))
    sweep = f'\n[sweep]\n"law.gains.k1" = [{values}]\n"law.gains.k2" = [{values}]\n'
    path = write(tmp_path, experiment(extra=sweep + f'"law.gains.k3" = [{values}]\n'))
    start = time.perf_counter()
    rc, stdout, stderr = run_cli("run", path, "--out", tmp_path / "out")
    assert rc == 2 and stdout == "" and time.perf_counter() - start < 5
    one_line(stderr, "sweep: 1000000 runs (100 x 100 x 100), more than 10000",
             "--max-runs 1000000")  # fmt: skip
    # a sweep within the cap says how many runs it checks before it checks them
    heard = []
    write(tmp_path, experiment(extra='\n[sweep]\n"law.gains.k1" = [1.0, 2.0]\n'))
    config.load(path, announce=heard.append)
    assert heard == [2]
    with pytest.raises(InputError, match="2 runs .*more than 1"):
        config.load(path, max_runs=1)
    err = io.StringIO()
    with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(err):
        cli.main(["run", os.fspath(path), "--max-runs", "0"])
    assert info.value.code == 2
    one_line(err.getvalue(), "--max-runs")


def test_the_saved_times_are_bounded_at_validation(tmp_path):
    # R1: samples = 10**12 gave a NumPy MemoryError (once per MPI rank)
    path = write(tmp_path, experiment().replace("samples = 11", "samples = 1000000000000"))
    with pytest.raises(InputError, match="run.samples: expected at most 10000000 saved"):
        config.load(path)
    # what would not fit in memory over a sweep is refused after its first run is built
    text = experiment(extra='\n[sweep]\n"law.gains.k1" = [' + ", ".join(["1.0"] * 100) + "]\n")
    write(tmp_path, text.replace("samples = 11", "samples = 10000000"))
    start = time.perf_counter()
    with pytest.raises(InputError, match=r"run.samples: the trajectories of 100 runs .* GiB"):
        config.load(path)
    assert time.perf_counter() - start < 5


# -- the command line --------------------------------------------------------------------


@pytest.mark.parametrize("t1", ["1e12", "1e308"])
def test_a_huge_reproduce_horizon_is_one_line(t1):
    # R4: reproduce --t1 1e12 or 1e308 gave MemoryError or OverflowError
    err = io.StringIO()
    with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(err):
        cli.main(["reproduce", "--t1", t1])
    assert info.value.code == 2
    one_line(err.getvalue(), "--t1", "must be <= 10000")
    with pytest.raises(InputError, match="t1 = 1e\\+12 would record 1e\\+14 times"):
        paper.run(t1=1e12)


def test_a_dpi_matplotlib_cannot_save_is_refused_first_and_the_lowest_works(tmp_path):
    # R5: --dpi 1..3 was accepted, then matplotlib failed after all the computation
    for dpi in ("1", "3", str(MIN_DPI - 1)):
        err = io.StringIO()
        with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(err):
            cli.main(["run", "x.toml", "--dpi", dpi])
        assert info.value.code == 2
        one_line(err.getvalue(), "--dpi", f"must be an integer from {MIN_DPI} to")
    path = write(tmp_path, experiment())
    rc, _, _ = run_cli("run", path, "--out", tmp_path / "out", "--dpi", MIN_DPI)
    assert rc == 0 and (tmp_path / "out" / "distance.png").stat().st_size > 0


def test_an_mpi_timeout_below_a_second_is_refused():
    # M9: a --mpi-timeout shorter than a period made healthy ranks accuse each other
    err = io.StringIO()
    with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(err):
        cli.main(["run", "x.toml", "--runtime", "mpi", "--mpi-timeout", "0.01"])
    assert info.value.code == 2
    one_line(err.getvalue(), "--mpi-timeout", "must be >= 1")
    from nashseek.runtime import mpi

    assert "raise --mpi-timeout" in mpi._slow_hint(None, None)


@pytest.mark.parametrize("rank", ["0", "1"])
def test_several_copies_under_mpiexec_without_the_mpi_runtime_are_refused(rank, monkeypatch):
    # M10: mpiexec -n 2 nashseek run ... ran everything twice, racing on one --out
    monkeypatch.setenv("PMI_SIZE", "2")
    monkeypatch.setenv("PMI_RANK", rank)
    err = io.StringIO()
    with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(err):
        cli.main(["run", os.fspath(ROOT / "examples" / "paper.toml")])
    assert info.value.code == 2
    if rank == "0":
        one_line(err.getvalue(), "started by mpiexec as 2 processes", "--runtime mpi")
    else:
        assert err.getvalue() == ""  # one line in all, from the first rank


def test_a_list_of_correlation_times_names_tau():
    # R6: MeasurementNoise(tau=[0.1, 0.2]) led to a JAX TypeError
    with pytest.raises(InputError, match="tau must be one positive number"):
        ns.MeasurementNoise(0.1, tau=[0.1, 0.2])
    assert float(ns.MeasurementNoise(0.1, tau=np.float64(0.2)).tau) == 0.2


def test_the_help_says_an_experiment_file_is_code():
    # S1: nothing said that an experiment file runs code
    out = io.StringIO()
    with pytest.raises(SystemExit), contextlib.redirect_stdout(out):
        cli.main(["run", "--help"])
    text = " ".join(out.getvalue().split())
    assert "AN EXPERIMENT FILE IS CODE" in text and "--trust-factory NAME" in text
    assert "--force" in text and "--max-runs N" in text


#: (_interrupt.py imports only the standard library: loaded alone, from its file, the
#: process starts in a fraction of a second rather than importing JAX)
SWALLOWED = """
import importlib.util, signal, sys, time
spec = importlib.util.spec_from_file_location("_interrupt", sys.argv[1])
_interrupt = importlib.util.module_from_spec(spec)
spec.loader.exec_module(_interrupt)

class Dying:
    def __del__(self):  # a signal handled here raises where Python only prints
        _interrupt._handler(signal.SIGINT, None)

start = time.monotonic()
try:
    with _interrupt.handling():
        Dying()
        time.sleep(5)
    print("not interrupted")
except _interrupt.Interrupted as err:
    print("interrupted", err.status, time.monotonic() - start < 2)
"""


def test_a_signal_raised_inside_a_callback_is_not_lost_or_printed():
    # a signal whose handler ran inside a garbage-collection callback printed "Exception
    # ignored in: <function _xla_gc_callback ...>" with a traceback, and was lost
    module = ROOT / "src" / "nashseek" / "experiments" / "_interrupt.py"
    assert module.resolve() == Path(_interrupt_module.__file__).resolve()  # the one nashseek runs
    done = subprocess.run([sys.executable, "-c", SWALLOWED, os.fspath(module)],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.stdout.split() == ["interrupted", "130", "True"], done
    assert done.stderr == ""
