"""``ns.analysis.tune`` takes a law of one's own composition, the constrained laws first:
their gains and the dual gain are tuned at the variational GNE, and what it reports is what
the analysis and a simulation independently find."""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import InputError
from nashseek.games import cournot_capacity

GAME, CONS = cournot_capacity()
#: (the dual gain given as a number: it is where the search starts, and kept as given)
LAW = ns.with_constraints(ns.observer_based(k1=2, k2=10, k3=20), CONS, dual_gain=1.0)
BUDGET = dict(maxiter=8, popsize=6, polish=100)


@pytest.fixture(scope="module")
def tuned():
    return ns.analysis.tune(GAME, LAW, **BUDGET)


def test_a_constrained_law_is_tuned_with_its_dual_gain(tuned):
    assert set(tuned.gains) == {"k1", "k2", "k3", "k_dual"}
    assert tuned.start_gains == pytest.approx(LAW.gains())
    assert tuned.bounds["k_dual"] == (0.01, 100.0)  # (two decades either side of 1)
    assert tuned.abscissa < tuned.start_abscissa - 1.0  # (-0.219 at the start)
    # what it reports is what the analysis finds for the law it returns, at the GNE
    law = tuned.law()
    assert law.kind == LAW.kind and law.gains() == pytest.approx(tuned.gains)
    assert ns.analysis.spectral_abscissa(GAME, law) == pytest.approx(tuned.abscissa, abs=1e-9)
    assert tuned.start_abscissa == pytest.approx(ns.analysis.spectral_abscissa(GAME, LAW))


def test_the_tuned_constrained_law_reaches_the_gne_faster(tuned):
    gne = ns.generalized_nash_equilibrium(GAME, CONS).x
    x0 = np.zeros(GAME.n)

    def gap(law):
        return np.linalg.norm(ns.simulate(GAME, law, x0, 8.0, n_points=81).final_x - gne)

    fast, slow = gap(tuned.law()), gap(LAW)
    assert fast < 1e-4 and fast < 1e-2 * slow


def test_a_dual_gain_left_to_auto_starts_where_the_loop_chooses_it():
    auto = ns.with_constraints(ns.observer_based(k1=2, k2=10, k3=20), CONS)
    chosen = ns.closed_loop(GAME, auto).law.gains()["k_dual"]
    result = ns.analysis.tune(GAME, auto, maxiter=1, popsize=2, polish=0)
    assert result.start_gains["k_dual"] == pytest.approx(chosen)
    assert result.bounds["k_dual"] == pytest.approx((chosen / 100, chosen * 100))
    assert result.start_abscissa == pytest.approx(ns.analysis.spectral_abscissa(GAME, auto))


def test_bad_starts_and_bounds_of_a_composed_law_are_named():
    with pytest.raises(InputError, match=r"start names unknown gain\(s\) \['k9'\]"):
        ns.analysis.tune(GAME, LAW, start={"k9": 1.0}, **BUDGET)
    with pytest.raises(InputError, match="k_dual"):
        ns.analysis.tune(GAME, LAW, start={"k_dual": -1.0}, **BUDGET)
    with pytest.raises(InputError, match=r"bounds\['k_dual'\]"):
        ns.analysis.tune(GAME, LAW, bounds={"k_dual": (2.0, 1.0)}, **BUDGET)
