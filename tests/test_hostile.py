"""Hostile input: every bad argument gets a clear error before work starts, and
the library never returns a silently wrong number."""

from __future__ import annotations

import json
import warnings

import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest

import _cases
import nashseek as ns
from nashseek import cli
from nashseek.errors import (
    EquilibriumNotFoundError,
    GraphError,
    InputError,
    NashseekWarning,
    PrecisionError,
    SimulationError,
)

PAPER = _cases.game("paper")
RING = _cases.graph("ring", 5)


# ---------------------------------------------------------------------------
# 1. equilibria: the right answer or the right error
# ---------------------------------------------------------------------------
def test_concave_quadratic_game_has_no_equilibrium():
    with pytest.raises(EquilibriumNotFoundError, match="player 0's cost has a maximum"):
        ns.nash_equilibrium(ns.QuadraticGame(-np.eye(2), [1.0, 2.0]))


def test_concave_game_of_costs():
    game = ns.Game([lambda x: -((x[0] - 1) ** 2), lambda x: -(x[1] ** 2) + x[0] * x[1]], [1, 1])
    with pytest.raises(EquilibriumNotFoundError, match="maximum"):
        ns.nash_equilibrium(game)


def test_double_well_local_maximum_is_refused_and_the_minimum_found():
    well = ns.Game([lambda x: x[0] ** 4 / 4 - x[0] ** 2 / 2], dims=[1])
    with pytest.raises(EquilibriumNotFoundError, match="maximum") as info:
        ns.nash_equilibrium(well)  # P(0) = 0, but f'' = -1 there
    assert "x0" in str(info.value)
    np.testing.assert_allclose(ns.nash_equilibrium(well, x0=[2.0]), [1.0], atol=1e-10)
    np.testing.assert_allclose(ns.nash_equilibrium(well, x0=[-2.0]), [-1.0], atol=1e-10)


def test_pseudo_gradient_with_no_root():
    # P = eˣ > 0 has no root, though it is below tol for x < -23
    with pytest.raises(EquilibriumNotFoundError, match="no root"):
        ns.nash_equilibrium(ns.Game([lambda x: jnp.exp(x[0])], dims=[1]))


def test_saddle_in_own_action():
    game = ns.Game([lambda x: x[0] ** 2 - x[1] ** 2 + 0.1 * x[0]], dims=[2])
    with pytest.raises(EquilibriumNotFoundError, match="saddle"):
        ns.nash_equilibrium(game)


def test_cost_not_finite_at_the_root():
    game = ns.Game([lambda x: (x[0] - 1) ** 2 + 0.0 * jnp.log(x[0] - 1.0)], dims=[1])
    with pytest.raises(EquilibriumNotFoundError, match="not finite"):
        ns.nash_equilibrium(game)


def test_semidefinite_second_order_condition_warns():
    game = ns.Game([lambda x: x[0] ** 4], dims=[1])  # minimum at 0 with f'' = 0
    with pytest.warns(NashseekWarning, match="only weakly"):
        x = ns.nash_equilibrium(game, x0=[1.0])
    assert abs(x[0]) < 1e-7  # a degenerate root: the Newton step, not P, limits it
    # started at the root itself, where P = 0 exactly and H = 0: still a root, not "flat"
    with pytest.warns(NashseekWarning, match="only weakly"):
        assert ns.nash_equilibrium(game)[0] == 0.0


def test_strongly_monotone_games_pass_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(ns.nash_equilibrium(PAPER), _cases.x_star("paper"), atol=1e-12)


# ---------------------------------------------------------------------------
# 2. nothing silently reinterpreted or ignored
# ---------------------------------------------------------------------------
def test_vector_gain_is_refused_not_applied_per_coordinate():
    law = ns.observer_based(k1=np.full(10, 4.0), k2=10.0, k3=20.0)
    with pytest.raises(InputError, match="gain k1 must be a single number"):
        ns.simulate(PAPER, law, _cases.x0("paper"), 1.0)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: ns.Graph.from_edges(3, [(0, 1.9)]), "integer player indices"),
        (lambda: ns.Graph.from_adjacency(np.array([[0, 1j], [1j, 0]])), "complex"),
        (lambda: ns.Graph.from_networkx(nx.path_graph(3), weight="cost"), "weight='cost'"),
        (lambda: ns.Graph.from_edges(3, None), "edges"),
        (lambda: ns.Graph.ring(-3), "n_players"),
        (lambda: ns.Graph.ring(2), "n_players must be an integer >= 3"),
        (lambda: ns.Graph.from_adjacency([["a"]]), "adjacency"),
    ],
)
def test_bad_graphs(build, match):
    with pytest.raises(GraphError, match=match):
        build()


def test_weight_attribute_is_used_when_present():
    g = nx.path_graph(3)
    nx.set_edge_attributes(g, {(0, 1): 2.5, (1, 2): 0.5}, "cost")
    np.testing.assert_array_equal(
        ns.Graph.from_networkx(g, weight="cost").adjacency,
        [[0, 2.5, 0], [2.5, 0, 0.5], [0, 0.5, 0]],
    )


def test_cost_that_never_reads_its_own_action():
    # x[5] with n = 2: JAX clamps the index to x[1], so f_0 ignores x[0]
    with pytest.raises(InputError, match="does not depend on player 0's own action"):
        ns.Game([lambda x: x[5] ** 2, lambda x: (x[1] - 1) ** 2], dims=[1, 1])
    with pytest.raises(InputError, match="player i = 1"):
        ns.Game.from_indexed_cost(lambda i, x: (x[0] - i) ** 2, dims=[1, 1])


@pytest.fixture(scope="module")
def short_example():
    """The paper's example over a very short horizon, t1 = 0.001 < dt = 0.01: two saved
    times (shared: it compiles four laws; test_numpy_scalars_are_numbers runs the
    observer's program again)."""
    return ns.experiments.paper.run(t1=0.001)


def test_a_horizon_below_dt_saves_its_two_ends():
    # (the fast check of the short horizon: the times the example records)
    np.testing.assert_array_equal(ns.experiments.paper.saved_times(0.001), [0.0, 0.001])


@pytest.mark.slow  # the example's four laws compile four programs; see the test above
def test_short_horizon_is_recorded_as_given(short_example):
    example = short_example
    for run in example.summary()["runs"].values():
        assert run["t1"] == 0.001


# ---------------------------------------------------------------------------
# 3. no raw internal exceptions: each names its argument
# ---------------------------------------------------------------------------
LAW = _cases.make_law("observer")
X0 = _cases.x0("paper")

NAMED = [
    ("ts", lambda: ns.simulate(PAPER, LAW, X0, 1.0, ts=["a"])),
    ("init", lambda: ns.simulate(PAPER, LAW, X0, 1.0, init=[1, 2, 3])),
    ("divergence_bound", lambda: ns.simulate(PAPER, LAW, X0, 1.0, divergence_bound="x")),
    ("max_iter", lambda: ns.nash_equilibrium(PAPER, max_iter="a")),
    ("tol", lambda: ns.nash_equilibrium(PAPER, tol=float("nan"))),
    ("A", lambda: ns.QuadraticGame([], [])),
    ("A", lambda: ns.QuadraticGame([["1", "2"], ["3", "4"]], [0, 0])),
    ("c", lambda: ns.QuadraticGame(np.eye(2), ["a", "b"])),
    ("x_range", lambda: ns.analysis.stability_map(PAPER, "filter", x_range=(1,))),
    ("bounds['k1']", lambda: ns.analysis.tune(PAPER, "filter", bounds={"k1": 5})),
    ("n_samples", lambda: ns.analysis.game_constants(PAPER, n_samples=-1)),
    ("margin", lambda: ns.analysis.theorem_gains(PAPER, "observer", margin="big")),
    ("method", lambda: ns.analysis.eigenvalues(PAPER, LAW, method="qr")),
    ("x0", lambda: ns.simulate(PAPER, LAW, np.full(10, 1j), 1.0)),
    ("t1", lambda: ns.simulate(PAPER, LAW, X0, "soon")),
    ("rtol", lambda: ns.simulate(PAPER, LAW, X0, 1.0, rtol=-1.0)),
    ("n_points", lambda: ns.simulate(PAPER, LAW, X0, 1.0, n_points=2.5)),
    ("coordinates", lambda: ns.simulate(PAPER, LAW, X0, 1.0, coordinates="polar")),
]


@pytest.mark.parametrize("name, call", NAMED, ids=[n for n, _ in NAMED])
def test_bad_argument_is_named(name, call):
    with pytest.raises(InputError) as info:
        call()
    assert name in str(info.value)


@pytest.mark.slow
def test_numpy_scalars_are_numbers():
    # two saved times of x and v (save="plant", as paper.run saves): the program of the
    # observer's run in short_example (t1 and rtol are numbers, not structure), so in the
    # full suite this run compiles nothing of its own
    res = ns.simulate(PAPER, LAW, X0, np.float32(1.0), n_points=np.int64(2),
                      rtol=np.float32(1e-8), save="plant")  # fmt: skip
    assert res.x.shape == (2, 10)
    smap = ns.analysis.stability_map(PAPER, "filter", n=np.int64(3))
    assert smap.abscissa.shape == (3, 3)


# ---------------------------------------------------------------------------
# 4. the right diagnosis
# ---------------------------------------------------------------------------
def _nan_beyond_one(x):
    # a cost whose gradient is NaN once x_0 passes 1 (the equilibrium is at 2)
    return (x[0] - 2.0) ** 2 + jnp.where(x[0] < 1.0, 0.0, jnp.nan) * x[0]


NAN_GAME = ns.Game([_nan_beyond_one, lambda x: (x[1] - x[0]) ** 2], dims=[1, 1])


@pytest.mark.parametrize(
    # (the implicit solver's run is slow-marked; the explicit one's diagnosis is the same code)
    "solver",
    [None, pytest.param("kvaerno5", marks=pytest.mark.slow)],
)
def test_non_finite_gradient_mid_run_is_named(solver):
    law = ns.observer_based(k1=2.0, k2=5.0, k3=6.0)
    with pytest.raises(SimulationError) as info:
        ns.simulate(NAN_GAME, law, [0.0, 0.0], 10.0, solver=solver, max_steps=20_000)
    msg = str(info.value)
    assert "right-hand side became non-finite" in msg and "player(s) [0]" in msg
    assert "kvaerno5" not in msg  # not blamed on stiffness
    assert 0.1 < info.value.time < 10.0


@pytest.mark.slow
def test_max_steps_hint_depends_on_the_solver():
    # the hint reads the solver only, so a small game serves (two small programs, instead
    # of the paper's under the distributed filter law); the explicit run is test_errors'
    game = ns.QuadraticGame(np.eye(2), [1.0, -1.0])
    law = ns.velocity_feedback(k1=4.0)
    for solver, hint in ((None, "solver='kvaerno5'"), ("kvaerno5", "raise max_steps")):
        with pytest.raises(SimulationError, match="max_steps") as info:
            ns.simulate(game, law, [1.0, 1.0], 10.0, solver=solver, max_steps=3)
        assert hint in str(info.value)
        if solver == "kvaerno5":
            assert "try solver='kvaerno5'" not in str(info.value)


#: A small non-quadratic game (two scalar players, each cost strictly convex in its own
#: action: f_0'' = 2 + sech² x_0, f_1'' = 2 + 6 x_1²): its constants over a box compile
#: programs of two coordinates, not the ten of the paper-sized log-cosh game.
SMALL_NONQUADRATIC = ns.Game(
    [
        lambda x: x[0] ** 2 + jnp.log(jnp.cosh(x[0])) + 0.5 * x[0] * x[1],
        lambda x: x[1] ** 2 + 0.5 * x[1] ** 4 - 0.5 * x[0] * x[1] + x[1],
    ],
    dims=[1, 1],
)


def test_stability_map_of_a_non_quadratic_game_takes_a_box():
    game = SMALL_NONQUADRATIC
    assert not game.is_affine()
    smap = ns.analysis.stability_map(game, "observer", n=2, box=(-1.0, 1.0))
    assert smap.certified is not None


# ---------------------------------------------------------------------------
# 5. precision limits are errors, not numbers
# ---------------------------------------------------------------------------
def test_huge_gains_centralized_are_computed_right():
    # the observer's error roots s² + k2 s + k3 = 0 with k2 = k3 = 1e300 are
    # about -1e300 and -1; the plant's are near -μ for k1 = 1e17
    alpha = ns.analysis.spectral_abscissa(PAPER, ns.observer_based(k1=1e17, k2=1e300, k3=1e300))
    assert alpha == pytest.approx(-1.0, rel=1e-12)
    mu_min = np.min(np.linalg.eigvals(np.asarray(PAPER.jacobian(np.zeros(10)))).real)
    alpha = ns.analysis.spectral_abscissa(PAPER, ns.velocity_feedback(k1=1e17))
    assert alpha == pytest.approx(-mu_min, rel=1e-9)


@pytest.mark.parametrize("k2", [1e8, 1e50, 1e100, 1e300])
def test_huge_filter_gain_gives_the_right_abscissa(k2):
    # s³ + k2 s² + k1 (k2 + μ) s + k1 k2 μ per eigenvalue μ of H: one root near -k2 and
    # two near the roots of s² + k1 s + k1 μ; companion eigenvalues alone lose the small
    # ones (0.0 was reported at k2 = 1e100). The truth: eigenvalues of the same cubic's
    # companion matrix in mpmath, with enough digits to resolve the small roots beside k2.
    import mpmath

    k1 = 1.0
    mus = np.linalg.eigvals(np.asarray(PAPER.jacobian(np.zeros(10))))
    truth = -np.inf
    with mpmath.workdps(int(2 * np.log10(k2)) + 40):
        for mu in mus:
            a = [mpmath.mpf(k2), k1 * (k2 + mpmath.mpc(mu)), k1 * k2 * mpmath.mpc(mu)]
            companion = mpmath.matrix([[-a[0], -a[1], -a[2]], [1, 0, 0], [0, 1, 0]])
            truth = max(truth, max(float(mpmath.re(r)) for r in mpmath.eig(companion)[0]))
    alpha = ns.analysis.spectral_abscissa(PAPER, ns.filter_based(k1=k1, k2=k2))
    assert alpha == pytest.approx(truth, rel=1e-9)
    assert ns.analysis.is_stable(PAPER, ns.filter_based(k1=k1, k2=k2))


def test_root_backward_errors_tell_a_root_from_a_wrong_one():
    from nashseek.laws._roots import backward_errors, polynomial_roots

    row = np.array([1.0, 6.0, 11.0, 6.0])  # (s + 1)(s + 2)(s + 3)
    assert np.max(backward_errors(row, polynomial_roots(row))) < 1e-14
    assert backward_errors(row, np.array([0.0]))[0] == pytest.approx(1.0)  # p(0) = 6: all residual
    huge = np.array([1.0, 1e200, 1e200, 1e200])  # a huge root and two of s² + s + 1
    roots = polynomial_roots(huge)
    assert np.max(backward_errors(huge, roots)) < 1e-12
    small = roots[np.abs(roots) < 10]
    expected = sorted(np.roots([1, 1, 1]), key=np.imag)
    np.testing.assert_allclose(sorted(small, key=np.imag), expected, rtol=1e-12)


@pytest.mark.parametrize(
    "law",
    [
        ns.distributed_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=1e18),
        ns.distributed_filter_based(k1=4.0, k2=40.0, k3=1e16),
    ],
)
def test_huge_consensus_gains_raise_precision_error(law):
    with pytest.raises(PrecisionError, match="double precision"):
        ns.analysis.spectral_abscissa(PAPER, law, RING)
    with pytest.raises(PrecisionError):
        ns.analysis.is_stable(PAPER, law, RING)


def test_moderate_consensus_gain_is_resolved():
    law = ns.distributed_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=1e10)
    # as k4 grows the slow modes approach the centralized law's (rate 2 here); the matrix
    # has entries of 1e10, so its eigenvalues are known to about 1e10 * 1e-16 = 1e-6 (jax
    # 0.10 gives -2 + 2e-7, jax 0.12 -2 + 1.6e-6)
    assert ns.analysis.spectral_abscissa(PAPER, law, RING) == pytest.approx(-2.0, abs=5e-6)


def test_theorem_and_rate_with_overflowing_gains():
    law = ns.distributed_observer_based(k1=1e200, k2=1.0, k3=1.0, k4=1e300)
    check = ns.analysis.theorem_conditions(PAPER, law, RING)
    assert not check.satisfied and "range of double precision" in check.reasons[0]
    law = ns.distributed_filter_based(k1=4.0, k2=1e300, k3=1e10)
    with pytest.raises(PrecisionError, match="overflow"):
        ns.analysis.convergence_rate(PAPER, law, RING)


# ---------------------------------------------------------------------------
# 6. the command line: validated before any work, one line, exit status 2
# ---------------------------------------------------------------------------
@pytest.fixture
def no_work(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("computation started before the arguments were checked")

    monkeypatch.setattr(ns.experiments.paper, "run", fail)
    monkeypatch.setattr(ns.experiments.analyze, "run", fail)


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["reproduce", "--t1", "-1"], "--t1"),
        (["reproduce", "--t1", "nan"], "--t1"),
        (["reproduce", "--dpi", "0"], "--dpi"),
        (["reproduce", "--out", __file__], "--out"),
        (["reproduce", "--out", "/proc/nashseek/x"], "--out"),
        (["analyze", "--seed", "-1"], "--seed"),
        (["analyze", "--map-points", "1"], "--map-points"),
        (["analyze", "--graph", "torus"], "--graph"),
    ],
)
def test_cli_rejects_bad_flags_in_one_line(argv, flag, no_work, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err
    assert "Traceback" not in err


@pytest.mark.slow  # the paper example's four runs and figures; test_report checks
# save_report's all-or-nothing write on a small report in the fast tier
def test_failed_save_leaves_no_half_written_set(tmp_path, monkeypatch, short_example):
    example = short_example
    report = ns.experiments.report
    real_write = report._write

    def write_then_fail(rep, out, dpi, written, ahead=None):
        assert rep is example
        (out / "summary.json").write_text("{}")
        written.append(out / "summary.json")
        raise OSError("disk full")

    monkeypatch.setattr(report, "_write", write_then_fail)
    with pytest.raises(OSError):
        ns.experiments.paper.save(example, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []  # no temporary directory left behind
    monkeypatch.setattr(report, "_write", real_write)
    written = ns.experiments.paper.save(example, tmp_path / "out", dpi=30)
    assert all(p.parent == tmp_path / "out" and p.exists() for p in written)
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["runs"]
