"""Sweeps on a Dask cluster (``nashseek run SWEEP.toml --scheduler local|ADDRESS``).

One cluster of two workers in this process (threads, ``processes=False``) serves the
failure tests, passed by its address as a user passes a remote scheduler's: what they
test (chunks, retries, the failed chunk named, the rest kept, the command line's exit
status) does not depend on where the workers run. One slow test starts the real thing,
``scheduler="local"``, whose worker is a process that imports JAX and compiles.
"""

from __future__ import annotations

import contextlib
import io
import json
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from nashseek import cli
from nashseek.experiments import config
from nashseek.runtime import dask as cluster

distributed = pytest.importorskip("distributed")

BATCHED = """
[game]
factory = "nashseek.games:Cournot"
args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0, 2.5], d = [0.4, 0.5, 0.3, 0.6] }
[graph]
kind = "ring"
[law]
name = "distributed_filter"
[run]
t1 = 1.0
x0 = "zeros"
samples = 21
[sweep]
"law.gains.k3" = [50.0, 100.0, 200.0]
"run.x0" = [[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 0.5, -1.0]]
"""

# a swept run.samples: one simulate per run, so one chunk per run (a sampled-data gain sweep
# alone runs as one batch since simulate_batch takes sample_period)
SEQUENTIAL = """
[game]
factory = "nashseek.games:connectivity_game"
[graph]
kind = "ring"
[law]
name = "distributed_observer"
[run]
t1 = 0.5
x0 = [-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5]
samples = 11
sample_period = 0.005
[sweep]
"run.t1" = [0.4, 0.5, 0.6]
"""


def experiment(tmp_path: Path, text: str, name: str) -> tuple[Path, config.Experiment]:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path, config.load(path)


def assert_same(a: config.ExperimentResult, b: config.ExperimentResult, skip=()) -> None:
    assert len(a.runs) == len(b.runs)
    for i, (ra, rb) in enumerate(zip(a.runs, b.runs, strict=True)):
        assert ra.index == rb.index == i  # sweep order
        assert ra.params == rb.params
        if i in skip:
            continue
        assert ra.ok and rb.ok
        np.testing.assert_allclose(rb.t, ra.t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rb.x, ra.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rb.v, ra.v, rtol=0, atol=1e-12)


@pytest.fixture(scope="module", autouse=True)
def _fresh_compiler_caches():
    """Start this module with JAX's caches emptied: a worker that ran many files before
    holds thousands of compiled programs, and twice a compile here crashed under that
    load (a segmentation fault, then an abort, inside XLA's compile, never alone)."""
    jax.clear_caches()
    yield


@pytest.fixture(scope="module")
def address():
    """The address of a cluster of two single-threaded workers in this process."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as local:
        yield local.scheduler_address


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["run", *map(str, argv)])
    return rc, out.getvalue(), err.getvalue()


def test_the_local_cluster_is_two_single_threaded_worker_processes():
    assert cluster.LOCAL_CLUSTER == {"n_workers": 2, "threads_per_worker": 1}


@pytest.mark.slow  # a worker process: it imports JAX and compiles its batches
def test_local_cluster_equals_the_in_process_sweep(tmp_path, monkeypatch):
    # the local cluster as configured by LOCAL_CLUSTER (checked above: two processes of one
    # thread), here one process of two threads: the same two chunks, each one compiled
    # batch, run in another process, which imports JAX once rather than twice
    monkeypatch.setattr(cluster, "LOCAL_CLUSTER", {"n_workers": 1, "threads_per_worker": 2})
    _, exp = experiment(tmp_path, BATCHED, "batched")
    assert exp.batched
    here = config.run(exp)
    lines: list[str] = []
    there = config.run(exp, scheduler="local", progress=lines.append)
    assert_same(here, there)
    runtime = there.summary()["runtime"]
    assert runtime["kind"] == "dask" and (runtime["workers"], runtime["threads"]) == (1, 2)
    assert runtime["scheduler"].startswith("tcp://")  # worker processes, not in-process ones
    assert runtime["chunks"] == [[0, 1, 2], [3, 4, 5]]  # one compiled batch per thread
    assert runtime["failed_chunks"] == []
    assert sum("done on the cluster" in line for line in lines) == 2
    assert there.mode == here.mode == "batch"


@pytest.mark.slow
def test_a_failed_chunk_is_retried_reported_and_the_rest_kept(tmp_path, address, monkeypatch):
    # by address, one run per chunk (a sweep of the horizon does not batch); run 1 always fails
    path, exp = experiment(tmp_path, SEQUENTIAL, "faulty")
    assert not exp.batched
    log = tmp_path / "attempts.log"
    monkeypatch.setenv(cluster.FAULT_ENV, f"1:{log}")
    lines: list[str] = []
    there = config.run(exp, scheduler=address, progress=lines.append)
    assert len(log.read_text().splitlines()) == 2  # the first attempt and one retry
    bad = there.runs[1]
    assert not bad.ok and "after a retry" in bad.status and "fault injected" in bad.status
    (failed,) = [line for line in lines if "failed" in line]
    assert "run 1: run.t1 = 0.5" in failed  # named by its parameters
    runtime = there.summary()["runtime"]
    assert runtime["chunks"] == [[0], [1], [2]]
    assert runtime["failed_chunks"] == [{"chunk": 1, "runs": [1], "params": [{"run.t1": 0.5}]}]
    monkeypatch.delenv(cluster.FAULT_ENV)
    here = config.run(exp)
    assert_same(here, there, skip={1})  # the others equal in-process, in order
    # what the sampled distributed law broadcast comes back from the workers too
    sent_here, sent_there = (
        [run.get("communication") for run in r.summary()["runs"]] for r in (here, there)
    )
    assert sent_there[0] is not None and sent_there[0]["broadcasts"] > 0
    assert [sent_there[0], sent_there[2]] == [sent_here[0], sent_here[2]]

    # the command line: exit status 1, the good runs written, the failed one in the table
    monkeypatch.setenv(cluster.FAULT_ENV, "1")
    out = tmp_path / "out"
    rc, stdout, stderr = run_cli(path, "--scheduler", address, "--out", out)
    assert rc == 1, stdout + stderr
    assert "warning: 1 of 3 runs failed: [1]" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert [r["status"] == "ok" for r in summary["runs"]] == [True, False, True]
    assert sorted(p.name for p in out.glob("run-*.csv")) == ["run-000.csv", "run-002.csv"]


def test_a_bad_address_is_one_line_and_exit_2(tmp_path):
    path, _ = experiment(tmp_path, SEQUENTIAL, "unreachable")
    tick = time.perf_counter()
    rc, stdout, stderr = run_cli(
        path, "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "1", "--out",
        tmp_path / "never",
    )  # fmt: skip
    assert rc == 2
    assert time.perf_counter() - tick < 15
    assert stdout == ""
    (line,) = stderr.splitlines()
    assert line.startswith("nashseek: error: --scheduler tcp://127.0.0.1:9: cannot connect")
    assert not (tmp_path / "never").exists()
    rc, _, stderr = run_cli(path, "--scheduler", "nonsense://x:1", "--out", tmp_path / "never")
    assert rc == 2 and len(stderr.splitlines()) == 1 and "unknown address scheme" in stderr


def test_without_a_scheduler_nothing_changes(tmp_path):
    _, exp = experiment(tmp_path, SEQUENTIAL.replace("[0.4, 0.5, 0.6]", "[0.5]"), "plain")
    result = config.run(exp)
    assert result.runtime is None and "runtime" not in result.summary()
