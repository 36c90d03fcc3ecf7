"""The benchmark's scipy baseline is the same mathematics, and `nashseek bench --quick` runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import _cases
import nashseek as ns
from nashseek import cli
from nashseek.experiments import bench


@pytest.mark.parametrize("kind", _cases.ALL_LAWS)
def test_baseline_field_is_the_same_vector_field(kind, rng):
    game = ns.games.connectivity_game_quadratic()
    graph = _cases.graph("weighted", 5) if kind in _cases.DISTRIBUTED else None
    law = _cases.make_law(kind)
    rhs, initial = bench.baseline_field(
        kind, law.gains(), np.asarray(game.A), np.asarray(game.c),
        None if graph is None else graph.adjacency, game.dims,
    )  # fmt: skip
    loop = ns.closed_loop(game, law, graph)
    for _ in range(2):
        s = loop.initial_state(rng.normal(size=10), v0=rng.normal(size=10))
        s = s._replace(
            gradient={k: rng.normal(size=np.shape(a)) for k, a in s.gradient.items()},
            velocity={k: rng.normal(size=np.shape(a)) for k, a in s.velocity.items()},
        )
        names = ["xbar", "vbar"] if "vbar" in s.velocity else list(s.velocity)
        flat = np.concatenate(
            [s.x, s.v] + [s.velocity[k] for k in names] + [np.ravel(s.gradient.get("z", []))]
        )
        f = loop(0.0, s)
        want = np.concatenate(
            [f.x, f.v] + [f.velocity[k] for k in names] + [np.ravel(f.gradient.get("z", []))]
        )
        np.testing.assert_allclose(rhs(0.0, flat), want, rtol=1e-12, atol=1e-12)
    assert initial(np.ones(10))[:10].tolist() == [1.0] * 10


def test_cournot_scale_problem_is_the_benchmark_market():
    game, graph, law = bench._scale_problem(20)
    assert game.n == 20 and set(graph.degrees) == {6.0}
    assert law.gains() == {"k1": 1.0, "k2": 6.0, "k3": 80.0}


def test_quick_mode_shortens_only_the_quick_runs():
    # the full benchmark keeps its horizon and saved times (paper and batch: t1 = 30, 301)
    t1, ts = bench._paper_times(False)
    assert t1 == 30.0 and np.array_equal(ts, np.linspace(0.0, 30.0, 301))
    t1, ts = bench._paper_times(True)
    assert t1 == 3.0 and np.array_equal(ts, np.linspace(0.0, 3.0, 31))
    assert bench.SCALE_SIZES == (10, 30, 100, 300, 1000) and bench.QUICK_SIZES == (10, 20)


@pytest.mark.slow
def test_bench_quick_writes_its_report(tmp_path, capsys):
    assert cli.main(["bench", "--quick", "--out", str(tmp_path / "b")]) == 0
    report = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert set(report) >= {"machine", "paper", "batch", "scale"}
    assert set(report["paper"]["laws"]) == set(ns.experiments.paper.LAW_NAMES)
    for row in report["paper"]["laws"].values():
        assert row["speedup"] > 1 and row["max_abs_difference"] < 1e-6
    assert report["batch"]["failed"] == 0
    # quick: the paper runs and the batch to the same short horizon, at the same saved times
    assert report["paper"]["t1"] == bench.QUICK_PAPER_T1 and report["paper"]["saved_times"] == 31
    assert report["batch"]["runs"] == 50 and report["batch"]["baseline_timed_runs"] == 2
    assert set(report["scale"]["sizes"]) == {"10", "20"}
    for row in report["scale"]["sizes"].values():
        assert row["nashseek"]["relative_error"] < 1e-6
    # the stiff 20-player network (the fewest players the automatic choice gives IMEX) runs
    # the structured IMEX solver, the 10-player one Tsit5
    assert report["scale"]["sizes"]["20"]["nashseek"]["solver"] == "IMEX"
    assert report["scale"]["sizes"]["10"]["nashseek"]["solver"] == "Tsit5"
    # the analysis says both are stable, and the runs converged at that rate or faster
    for row in report["scale"]["sizes"].values():
        assert row["spectral_abscissa"] < 0
    assert (tmp_path / "b" / "scaling.png").stat().st_size > 0
    assert "speedup" in capsys.readouterr().out


@pytest.mark.slow  # a spawned process imports JAX and compiles its run (about 25 s)
def test_a_full_size_runs_in_its_own_process():
    # the full bench runs each scale size in a fresh process (wall time with compilation,
    # peak memory of that run alone); --quick runs them here
    from nashseek.experiments import bench

    out = bench._in_child(bench._scale_child, 10, 1.0, 120.0)
    assert out["solver"] == "Tsit5" and out["wall_s"] > 0
    assert out["peak_memory_mb"] > 50  # a process that imported JAX


def test_the_reference_is_composed_from_the_parts_types_and_names_a_part_it_lacks():
    from nashseek.experiments.reference import ReferenceLaw, affine_player_gradients
    from nashseek.laws import ConsensusEstimate, FullInformation, HighPassFilter

    game = ns.games.connectivity_game_quadratic()
    grads = affine_player_gradients(game.A, game.c, game.owner)
    # the same equations for a custom composition of known parts as for the named law
    custom = ns.SeekingLaw(4.0, ConsensusEstimate(200.0, label="k3"), HighPassFilter(40.0))
    named = _cases.make_law("distributed_filter")
    adjacency = _cases.graph("ring", 5).adjacency
    a = ReferenceLaw(custom, grads, game.owner, adjacency)
    b = ReferenceLaw(named, grads, game.owner, adjacency)
    y = np.random.default_rng(0).normal(size=a.initial(np.zeros(10)).size)
    np.testing.assert_array_equal(a.rhs(0.0, y), b.rhs(0.0, y))
    assert a.states == ("xhat", "z")
    rhs, _ = bench.baseline_field(custom, {}, game.A, game.c, adjacency, game.dims)
    np.testing.assert_array_equal(rhs(0.0, y), a.rhs(0.0, y))

    class Mine(FullInformation):
        pass

    law = ns.SeekingLaw(1.0, Mine(), HighPassFilter(2.0))
    with pytest.raises(ns.errors.InputError, match="gradient-information part Mine"):
        ReferenceLaw(law, grads, game.owner)
    with pytest.raises(ns.errors.InputError, match="adjacency is needed"):
        ReferenceLaw(named, grads, game.owner)
    with pytest.raises(ns.errors.InputError, match="unknown state"):
        a.initial(np.zeros(10), xbar=np.zeros(10))
