"""Gain tuning (``ns.analysis.tune``): minimise the spectral abscissa within bounds.

Small budgets (``maxiter=10, popsize=5``) keep this fast; the checks are the
properties promised by the docstring: never worse than the start (here
strictly better), deterministic for a seed, inside the bounds, and the tuned
gains really converge in simulation.
"""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns

BUDGET = {"maxiter": 10, "popsize": 5}


OBS_BOUNDS = {"k1": (0.5, 20.0), "k2": (0.5, 50.0), "k3": (0.5, 200.0)}
# k3's start (200, the reproduce default) lies outside this box: it is clipped
DFIL_BOUNDS = {"k1": (0.5, 10.0), "k2": (0.5, 50.0), "k3": (1.0, 100.0)}


@pytest.fixture(scope="module")
def tuned_observer(g3):
    return ns.analysis.tune(g3, "observer", seed=0, bounds=OBS_BOUNDS, **BUDGET)


@pytest.fixture(scope="module")
def tuned_dfilter(g4, graph4):
    return ns.analysis.tune(g4, "distributed_filter", graph4, seed=0, bounds=DFIL_BOUNDS, **BUDGET)


def _within(gains, bounds):
    # gains are exp(log-gain); allow the rounding of exp∘log (~1e-15 relative)
    return all(lo * (1 - 1e-12) <= gains[k] <= hi * (1 + 1e-12) for k, (lo, hi) in bounds.items())


def _alpha(game, law, graph):
    """Spectral abscissa by a path other than the tuner's: dense eigenvalues of
    the state-coordinate Jacobian (the tuner uses the structured spectrum for
    centralized laws and error coordinates for distributed ones)."""
    J = ns.analysis.linearize(game, law, graph).matrix()
    return float(np.linalg.eigvals(J).real.max())


@pytest.mark.parametrize("which", ["observer", "distributed_filter"])
def test_tune_improves_and_respects_bounds(which, tuned_observer, tuned_dfilter, g3, g4, graph4):
    if which == "observer":
        res, game, graph, bounds = tuned_observer, g3, None, OBS_BOUNDS
        start = {"k1": 4.0, "k2": 10.0, "k3": 20.0}
    else:
        res, game, graph, bounds = tuned_dfilter, g4, graph4, DFIL_BOUNDS
        start = {"k1": 4.0, "k2": 40.0, "k3": 100.0}  # k3 = 200 clipped to 100
    assert res.kind == which and res.seed == 0
    assert set(res.gains) == set(bounds)
    assert res.bounds == {k: tuple(map(float, v)) for k, v in bounds.items()}
    assert _within(res.gains, bounds)
    assert _within(res.start_gains, bounds)
    np.testing.assert_allclose([res.start_gains[k] for k in start], list(start.values()), 1e-12)
    assert res.abscissa < res.start_abscissa
    assert res.rate == -res.abscissa and res.start_rate == -res.start_abscissa
    assert res.n_evaluations > 10
    # the reported abscissas are those of the gains: checked by another path.
    # Minimising α makes eigenvalues coalesce (a defective triple here), whose
    # eigenvalues are only accurate to ~eps^(1/3) ~ 1e-5 relative; rtol 1e-4.
    law = res.strategy()
    assert law.kind == which and law.gains() == pytest.approx(res.gains, rel=1e-15)
    np.testing.assert_allclose(_alpha(game, law, graph), res.abscissa, rtol=1e-4)
    start_law = law.with_gains(**res.start_gains)
    np.testing.assert_allclose(_alpha(game, start_law, graph), res.start_abscissa, rtol=1e-4)
    d = res.to_dict()
    assert d["rate"] == res.rate and d["gains"] == res.gains


def test_tune_is_reproducible(g3, tuned_observer):
    again = ns.analysis.tune(g3, "observer", seed=0, bounds=OBS_BOUNDS, **BUDGET)
    assert again.gains == tuned_observer.gains
    assert again.abscissa == tuned_observer.abscissa
    assert again.n_evaluations == tuned_observer.n_evaluations


def test_tune_default_bounds_and_start(g3):
    res = ns.analysis.tune(g3, "velocity_feedback", seed=1, maxiter=5, popsize=5)
    assert _within(res.gains, {"k1": (0.1, 100.0)})
    assert res.start_gains == pytest.approx({"k1": 4.0})
    # velocity feedback: eigenvalues are the roots of s² + k1 s + k1 μ (μ ∈ eig A);
    # check the tuned rate against them directly
    k1 = res.gains["k1"]
    roots = np.concatenate([np.roots([1.0, k1, k1 * mu]) for mu in np.linalg.eigvals(g3.A)])
    np.testing.assert_allclose(res.abscissa, roots.real.max(), rtol=1e-9)
    assert res.abscissa <= res.start_abscissa


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("which", ["observer", "distributed_filter"])
def test_tuned_gains_converge_in_simulation(which, tuned_observer, tuned_dfilter, g3, g4, graph4):
    res, game, graph = (
        (tuned_observer, g3, None) if which == "observer" else (tuned_dfilter, g4, graph4)
    )
    x_star = ns.nash_equilibrium(game)
    x0 = x_star + np.random.default_rng(0).normal(size=game.n)
    t1 = 20.0 / res.rate  # 20 time constants of the tuned rate
    sim = ns.simulate(game, res.strategy(), x0, t1, graph=graph, n_points=501)
    e = sim.distance_to(x_star)
    # e^-20 ≈ 2e-9, times the polynomial factor t^k of the coalesced
    # eigenvalues the tuner produces (k ≤ 2: up to ~4e2); 1e-5 leaves margin
    # and still fails if the rate were even half the promised one (e^-10 ≈ 5e-5).
    assert e[-1] < 1e-5 * e[0]
    assert np.linalg.norm(sim.final_v) < 1e-4


def test_tune_bad_input(g3):
    with pytest.raises(ns.errors.InputError, match="bogus"):
        ns.analysis.tune(g3, "bogus")
    with pytest.raises(ns.errors.InputError, match="k9"):
        ns.analysis.tune(g3, "observer", bounds={"k9": (1.0, 2.0)})
    with pytest.raises(ns.errors.InputError, match="k9"):
        ns.analysis.tune(g3, "observer", start={"k9": 1.0})
    with pytest.raises(ns.errors.InputError, match="k1"):
        ns.analysis.tune(g3, "observer", start={"k1": -1.0}, maxiter=1, popsize=2)
    with pytest.raises(ns.errors.InputError, match="k1"):
        ns.analysis.tune(g3, "observer", bounds={"k1": (2.0, 1.0)})
    with pytest.raises(ns.errors.InputError, match="k1"):
        ns.analysis.tune(g3, "observer", bounds={"k1": (0.0, 1.0)})


def test_the_polish_has_a_budget(g3, tuned_observer):
    # the Nelder-Mead polish after the search: none (polish=0), a few iterations, or the
    # default (400 per gain); more polish never gives a worse rate, and costs evaluations
    none = ns.analysis.tune(g3, "observer", seed=0, bounds=OBS_BOUNDS, polish=0, **BUDGET)
    few = ns.analysis.tune(g3, "observer", seed=0, bounds=OBS_BOUNDS, polish=5, **BUDGET)
    assert none.n_evaluations < few.n_evaluations < tuned_observer.n_evaluations
    assert tuned_observer.abscissa <= few.abscissa <= none.abscissa <= none.start_abscissa
    with pytest.raises(ns.errors.InputError, match="polish"):
        ns.analysis.tune(g3, "observer", polish=-1, **BUDGET)
