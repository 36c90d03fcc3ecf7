"""A law of the user's own runs everywhere a built-in one does.

``user_law.py`` (a file outside ``src/``) writes a velocity estimate against the public
abstract class; here it runs on the paper's example through ``simulate``,
``simulate_batch`` with both steppings on a switching schedule, ``sample_period=``, a TOML
file that names it by ``factory``, and the MPI runtime (its ranks as threads here, and once
under ``mpiexec -n 2 ... --runtime mpi``): every path agrees with ``simulate`` to 1e-9, and
MPI with the single process to 1e-12.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import _cases
import _threaded_mpi
import nashseek as ns
import user_law
from nashseek.experiments import config, mpi

PAPER = _cases.game("paper")
RING = _cases.graph("ring", 5)
X0 = np.asarray(ns.games.PAPER_X0)
SCHEDULE = ns.GraphSchedule.periodic([RING, ns.Graph.complete(5)], dwell=0.3)


#: The continuous runs, t1 = 30 here and 1 in the sampled-data test, share one program.
CONTINUOUS = dict(graph=RING, n_points=101, save="all")


def test_the_users_estimate_is_its_transfer_function_and_the_law_converges():
    law = user_law.make()
    res = ns.simulate(PAPER, law, X0, 30.0, **CONTINUOUS)
    assert set(res.states) == {"z", "q1", "q2"} and res.q2.shape == (101, 10)
    assert res.distance_to(ns.nash_equilibrium(PAPER))[-1] < 1e-6
    assert ns.analysis.spectral_abscissa(PAPER, law, RING) < 0  # the analysis runs it too
    # the part's exact period against e^{F dt} of its matrix, with x held (scipy, not JAX)
    ve = law.velocity_estimate
    wc, zeta, dt = float(ve.wc), float(ve.zeta), 0.01
    F = np.array([[0.0, 1.0], [-(wc**2), -2 * zeta * wc]])
    rng = np.random.default_rng(0)
    q, x = rng.normal(size=(2, 10)), rng.normal(size=10)
    got = ve.sampled_step({"q1": q[0], "q2": q[1]}, x, None, None, dt)
    E = scipy.linalg.expm(F * dt)
    want = E @ q + np.linalg.solve(F, E - np.eye(2)) @ np.stack([np.zeros(10), wc**2 * x])
    np.testing.assert_allclose(np.stack([got["q1"], got["q2"]]), want, rtol=1e-12, atol=1e-12)
    # its field is F q + (0, ω_c² x), whose transfer function from x to ŵ = q2 is the
    # dirty derivative ω_c² s / (s² + 2ζω_c s + ω_c²)
    d = ve.rhs(0.0, {"q1": q[0], "q2": q[1]}, x, None, None)
    np.testing.assert_allclose(np.stack([d["q1"], d["q2"]]), F @ q + [0.0 * x, wc**2 * x],
                               rtol=1e-13, atol=1e-12)  # fmt: skip
    for w in (1.0, wc, 10 * wc):
        s_ = 1j * w
        response = np.linalg.solve(s_ * np.eye(2) - F, [0.0, wc**2])[1]
        assert response == pytest.approx(wc**2 * s_ / (s_**2 + 2 * zeta * wc * s_ + wc**2))


@pytest.mark.slow
@pytest.mark.parametrize("stepping", ["independent", "shared"])
@pytest.mark.covered_elsewhere  # (measured without coverage: docs/development.md)
def test_a_batch_on_a_switching_schedule_equals_simulate(stepping):
    law = user_law.make()
    k1s = np.array([3.0, 4.0, 5.0])
    kw = dict(graph=SCHEDULE, n_points=11)
    batch = ns.simulate_batch(PAPER, law, X0, 4.0, gains={"k1": k1s}, stepping=stepping, **kw)
    assert batch.ok.all()
    for b, k1 in enumerate(k1s):
        one = ns.simulate(PAPER, law.with_gains(k1=k1), X0, 4.0, **kw)
        np.testing.assert_allclose(batch.x[b], one.x, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def toml(tmp_path_factory) -> tuple[Path, config.ExperimentResult]:
    """A TOML file that names the user's law by its factory (sampled data), its
    single-process run, and that run's files (in ``single`` beside the file)."""
    tmp_path = tmp_path_factory.mktemp("user-law")
    shutil.copy(Path(user_law.__file__), tmp_path / "user_law.py")
    path = tmp_path / "exp.toml"
    path.write_text(
        '[game]\nfactory = "nashseek.games:connectivity_game"\n'
        '[graph]\nkind = "ring"\n'
        '[law]\nfactory = "user_law:make"\n'
        f"[run]\nt1 = 1.0\nx0 = {X0.tolist()}\nsamples = 101\nsample_period = 0.005\n"
    )
    result = config.run(config.load(path))
    config.save(result, tmp_path / "single", dpi=10)
    return path, result


@pytest.mark.slow
def test_sampled_data_and_the_toml_factory_equal_simulate(toml):
    law = user_law.make()
    sampled = ns.simulate(PAPER, law, X0, 1.0, graph=RING, n_points=101, sample_period=0.005)
    batch = ns.simulate_batch(PAPER, law, np.stack([X0, X0]), 1.0, graph=RING, n_points=101,
                              sample_period=0.005)  # fmt: skip
    np.testing.assert_allclose(batch.x[1], sampled.x, rtol=0, atol=1e-9)
    _, result = toml
    (record,) = result.runs
    assert record.ok and result.experiment.law.factory == "user_law:make"
    np.testing.assert_allclose(record.x, sampled.x, rtol=0, atol=1e-9)
    # the sampled loop tends to the continuous one as the period shrinks
    continuous = ns.simulate(PAPER, law, X0, 1.0, **CONTINUOUS)
    fine = ns.simulate(PAPER, law, X0, 1.0, graph=RING, n_points=101, sample_period=0.0005)
    coarse_gap = np.max(np.abs(sampled.x - continuous.x))
    assert np.max(np.abs(fine.x - continuous.x)) < 0.2 * coarse_gap


def _mpiexec() -> str:
    found = shutil.which("mpiexec") or Path(sys.executable).parent / "mpiexec"
    if not Path(found).exists():
        pytest.skip("no mpiexec")
    return os.fspath(found)


def _csv(path: Path) -> np.ndarray:
    with open(path, newline="") as fh:
        return np.array(list(csv.reader(fh))[1:], dtype=float)


@pytest.mark.slow
def test_the_users_law_runs_on_the_mpi_runtime_and_equals_the_single_process(toml, tmp_path):
    # the MPI runtime's own code, with its two ranks as threads (tests/_threaded_mpi.py)
    path, _ = toml
    results, _ = _threaded_mpi.run_ranks(
        2, lambda MPI, rank: mpi.run(path, out=tmp_path / "mpi", timeout=60.0, dpi=10, mpi=MPI)
    )
    assert [status for status, _, _ in results.values()] == [0, 0]
    assert results[0][2].result.experiment.law.factory == "user_law:make"
    np.testing.assert_allclose(
        _csv(tmp_path / "mpi" / "run-000.csv"), _csv(path.parent / "single" / "run-000.csv"),
        rtol=0, atol=1e-12,
    )  # fmt: skip


@pytest.mark.slow  # the process boundary: each mpiexec process imports the user's module
def test_the_users_law_runs_under_mpi_and_equals_the_single_process(toml, tmp_path):
    path, _ = toml
    cmd = [_mpiexec(), "-n", "2", sys.executable, "-m", "nashseek.cli", "run", path.name,
           "--runtime", "mpi", "--dpi", "10", "--out", os.fspath(tmp_path / "mpi")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=path.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "the dirty_derivative law" in proc.stdout
    np.testing.assert_allclose(
        _csv(tmp_path / "mpi" / "run-000.csv"), _csv(path.parent / "single" / "run-000.csv"),
        rtol=0, atol=1e-12,
    )  # fmt: skip
