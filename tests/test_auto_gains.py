"""The constrained laws' ``dual_gain="auto"`` (their default): chosen when the loop is built,
as the fastest local rate that an independent scan of the spectral abscissa finds, and
reaching the GNE where the default ``dual_gain = 1`` was slow; gains given as numbers are
kept, and ``simulate`` warns when they are unstable or far slower than the law without
constraints."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import InputError, NashseekWarning

OBSERVER = dict(k1=2.0, k2=10.0, k3=20.0)
#: The observer law on the capacity market in TOML (its game factory gives the constraints).
EXPERIMENT = """
[game]
factory = "nashseek.games:cournot_capacity"

[law]
name = "observer"
gains = { k1 = 2.0, k2 = 10.0, k3 = 20.0 }

[run]
t1 = 2.0
x0 = "zeros"
samples = 5
"""


def two_active(seed: int) -> tuple[ns.QuadraticGame, ns.LinearConstraints]:
    """A random strongly monotone 5-player game and two shared constraints active at its
    GNE, built backwards: multipliers ``λ* = (0.5, 0.8)``, the point ``x_g`` where
    ``P(x_g) + Aᵀλ* = 0``, and ``b = A x_g``."""
    game = ns.games.random_quadratic_game([1] * 5, seed=seed)
    rng = np.random.default_rng(100 + seed)
    A = rng.uniform(0.2, 1.0, size=(2, 5)) * rng.choice([-1.0, 1.0], size=(2, 5))
    M, c = np.asarray(game.A), np.asarray(game.c)
    x_g = np.linalg.solve(M, -c - A.T @ np.array([0.5, 0.8]))
    return game, ns.LinearConstraints(A, A @ x_g)


def test_auto_is_the_default_and_gains_given_as_numbers_are_kept():
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(ns.observer_based(**OBSERVER), cons)
    assert law.gradient_info.auto_gains() == {"k_dual": (1e-2, 1e2)}
    fixed = ns.with_constraints(ns.observer_based(**OBSERVER), cons, dual_gain=3.0)
    assert fixed.gradient_info.auto_gains() == {}
    assert ns.closed_loop(game, fixed).law.gains()["k_dual"] == 3.0
    # a number given later takes the gain out of the search
    assert law.with_gains(k_dual=2.0).gradient_info.auto_gains() == {}
    copies = ns.with_constraints(ns.distributed_filter_based(k1=4, k2=40, k3=200), cons)
    assert set(copies.gradient_info.auto_gains()) == {"k_dual", "k_agree"}
    half = ns.with_constraints(
        ns.distributed_filter_based(k1=4, k2=40, k3=200), cons, consensus_gain=2.0
    )
    assert set(half.gradient_info.auto_gains()) == {"k_dual"}


def test_auto_chooses_the_fastest_rate_of_an_independent_scan():
    game, cons = ns.games.cournot_capacity()
    auto = ns.with_constraints(ns.observer_based(**OBSERVER), cons)
    chosen = ns.closed_loop(game, auto).law.gains()["k_dual"]
    assert 1e-2 <= chosen <= 1e2
    scan = np.geomspace(1e-2, 1e2, 41)
    rates = [
        ns.analysis.spectral_abscissa(
            game, ns.with_constraints(ns.observer_based(**OBSERVER), cons, dual_gain=k)
        )
        for k in scan
    ]
    best = ns.analysis.spectral_abscissa(game, auto)
    assert best <= min(rates) + 1e-3 * abs(min(rates))
    assert best < ns.analysis.spectral_abscissa(
        game, ns.with_constraints(ns.observer_based(**OBSERVER), cons, dual_gain=1.0)
    )


@pytest.mark.slow
def test_the_default_constrained_observer_law_reaches_the_gne_by_t_80():
    # (the target of the defaults: seeds 0 to 9, two active constraints each. On seeds
    # 1 and 3 the observer law with these gains is unstable without constraints, and no
    # dual gain can mend that: the loop says so instead)
    reached, unstable = [], []
    for seed in range(10):
        game, cons = two_active(seed)
        gne = ns.generalized_nash_equilibrium(game, cons)
        assert np.all(gne.multipliers > 1e-3)  # (both active)
        law = ns.with_constraints(ns.observer_based(**OBSERVER), cons)
        if ns.analysis.spectral_abscissa(game, ns.observer_based(**OBSERVER)) >= 0:
            with pytest.warns(NashseekWarning, match="no k_dual in"):
                ns.closed_loop(game, law)
            # no dual gain at all helps: a scan over nine decades stays unstable
            for k in np.geomspace(1e-4, 1e5, 7):
                fixed = ns.with_constraints(ns.observer_based(**OBSERVER), cons, dual_gain=k)
                assert ns.analysis.spectral_abscissa(game, fixed) > 0
            unstable.append(seed)
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("error", NashseekWarning)
            run = ns.simulate(game, law, np.zeros(5), 80.0, n_points=5)
        assert np.max(np.abs(run.final_x - gne.x)) < 1e-4, seed
        reached.append(seed)
    assert unstable == [1, 3] and len(reached) == 8


def test_a_copies_law_chooses_both_gains_and_runs_on_its_graph():
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(ns.distributed_filter_based(k1=4, k2=40, k3=200), cons)
    graph = ns.Graph.ring(4)
    gains = ns.closed_loop(game, law, graph).law.gains()
    given = ns.with_constraints(
        ns.distributed_filter_based(k1=4, k2=40, k3=200), cons,
        dual_gain=gains["k_dual"], consensus_gain=gains["k_agree"],
    )  # fmt: skip
    assert ns.analysis.spectral_abscissa(game, law, graph) == pytest.approx(
        ns.analysis.spectral_abscissa(game, given, graph), abs=1e-12
    )
    assert ns.analysis.spectral_abscissa(game, law, graph) < ns.analysis.spectral_abscissa(
        game,
        ns.with_constraints(
            ns.distributed_filter_based(k1=4, k2=40, k3=200), cons, dual_gain=1.0,
            consensus_gain=1.0,
        ),
        graph,
    )  # fmt: skip


def test_a_batch_and_simulate_run_the_same_chosen_gains():
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(ns.observer_based(**OBSERVER), cons)
    x0s = np.array([np.zeros(4), np.full(4, 0.5)])
    batch = ns.simulate_batch(game, law, x0s, 2.0, n_points=5)
    for i, x0 in enumerate(x0s):
        one = ns.simulate(game, law, x0, 2.0, n_points=5)
        np.testing.assert_allclose(batch.x[i], one.x, rtol=0, atol=1e-8)


def test_numbers_that_are_unstable_or_slow_are_warned_of():
    game, cons = ns.games.cournot_capacity()
    x0 = np.zeros(4)
    slow = ns.with_constraints(ns.observer_based(**OBSERVER), cons, dual_gain=0.01)
    with pytest.warns(NashseekWarning, match="times slower than the law without constraints"):
        ns.simulate(game, slow, x0, 1.0, n_points=3)
    unstable = ns.with_constraints(ns.observer_based(k1=2.0, k2=4.0, k3=3.0), cons, dual_gain=80.0)
    assert ns.analysis.spectral_abscissa(game, unstable) > 0  # (independently)
    with pytest.warns(NashseekWarning, match="unstable at its rest point"):
        ns.simulate(game, unstable, x0, 1.0, n_points=3)
    with warnings.catch_warnings():  # the default warns of nothing here
        warnings.simplefilter("error", NashseekWarning)
        ns.simulate(game, ns.with_constraints(ns.observer_based(**OBSERVER), cons), x0, 1.0,
                    n_points=3)  # fmt: skip


def test_auto_under_jit_is_refused_with_what_to_do():
    import jax

    game, cons = ns.games.cournot_capacity()

    def build(k1):
        law = ns.with_constraints(ns.observer_based(k1=k1, k2=10.0, k3=20.0), cons)
        return ns.closed_loop(game, law).law.gains()["k_dual"]

    with pytest.raises(InputError, match="'auto' is chosen when the loop is built"):
        jax.jit(build)(2.0)


def test_toml_takes_auto_or_a_number_and_refuses_anything_else():
    from nashseek.experiments import config

    text = EXPERIMENT + "\n[constraints]\n"
    assert config.loads(text).constraints.dual_gain == "auto"  # (the default)
    assert config.loads(text + "dual_gain = 3.0\n").constraints.dual_gain == 3.0
    assert config.loads(text + 'consensus_gain = "auto"\n').constraints.consensus_gain == "auto"
    with pytest.raises(InputError, match="dual_gain"):
        config.loads(text + 'dual_gain = "fast"\n')


def test_a_toml_run_records_the_gains_auto_chose():
    from nashseek.experiments import config

    text = EXPERIMENT
    (record,) = config.run(config.loads(text)).runs
    game, cons = ns.games.cournot_capacity()
    law = ns.with_constraints(ns.observer_based(**OBSERVER), cons)
    chosen = ns.closed_loop(game, law).law.gains()["k_dual"]
    assert record.gains["k_dual"] == pytest.approx(chosen, rel=1e-12) and chosen != 1.0


def test_auto_without_a_rest_point_keeps_the_start_and_says_why():
    # not monotone: the GNE (where auto would choose) is refused
    game = ns.QuadraticGame(np.array([[1.0, 3.0], [3.0, 1.0]]), np.zeros(2), dims=[1, 1])
    cons = ns.LinearConstraints([[1.0, 1.0]], [1.0])
    law = ns.with_constraints(ns.observer_based(**OBSERVER), cons)
    with pytest.warns(NashseekWarning, match="rest point, which was not found .*k_dual = 1"):
        loop = ns.closed_loop(game, law)
    assert loop.law.gains()["k_dual"] == 1.0
