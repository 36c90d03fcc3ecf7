"""One loop description for the analysis: ``plants=``, ``measurement=``, ``actuator=`` or a
prebuilt ``ns.closed_loop(...)``, at every function of ``ns.analysis``.

The truths checked: the keyword form and the loop built by hand give the same numbers; a
saturation is the identity at the rest input, so the dense spectrum of the saturated loop
equals the closed-form (structured) spectrum of the paper's law; coloured measurement noise
adds exactly its filter's modes ``-1/tau``; an unknown keyword is an error everywhere.
"""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.analysis import (
    convergence_rate,
    eigenvalues,
    is_stable,
    linearize,
    max_delay,
    max_sample_period,
    spectral_abscissa,
    stability_map,
    stiffness,
    tune,
)
from nashseek.errors import InputError


def assert_same_spectrum(got, want, atol):
    """Equal as multisets: each eigenvalue of ``want`` matched to the nearest unmatched one
    of ``got`` (sorting is not stable for complex numbers equal to rounding)."""
    got, want = list(np.asarray(got)), np.asarray(want)
    assert len(got) == len(want)
    for w in want:
        k = int(np.argmin([abs(g - w) for g in got]))
        assert abs(got.pop(k) - w) < atol, (w, got)


GAME = ns.games.random_quadratic_game([1, 1, 1, 1], seed=3)
RING = ns.Graph.ring(4)
OBSERVER = ns.observer_based(k1=2.0, k2=10.0, k3=20.0)
DISTRIBUTED = ns.distributed_filter_based(k1=2.0, k2=20.0, k3=50.0)
PLANTS = list(ns.games.MIXED_ORDER_PLANTS)
SATURATION = ns.saturation(5.0)
#: (name, call): each function of the analysis, called on a loop description
CALLS = {
    "spectral_abscissa": lambda *a, **kw: spectral_abscissa(*a, **kw),
    "convergence_rate": lambda *a, **kw: convergence_rate(*a, **kw),
    "is_stable": lambda *a, **kw: is_stable(*a, **kw),
    "eigenvalues": lambda *a, **kw: np.sort_complex(eigenvalues(*a, **kw)),
    "stiffness": lambda *a, **kw: stiffness(*a, t1=10.0, **kw).spectral_radius,
    "linearize": lambda *a, **kw: linearize(*a, **kw).reduced_matrix(coordinates="errors"),
    "max_sample_period": lambda *a, **kw: max_sample_period(*a, rtol=1e-3, **kw).period,
}


@pytest.mark.parametrize("name", list(CALLS))
def test_the_keywords_and_a_prebuilt_loop_give_the_same_analysis(name):
    call = CALLS[name]
    options = {"plants": PLANTS, "actuator": SATURATION}
    by_keywords = call(GAME, OBSERVER, **options)
    by_hand = call(ns.closed_loop(GAME, OBSERVER, **options))
    np.testing.assert_allclose(by_keywords, by_hand, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["clip", "tanh"])
def test_a_saturation_is_the_identity_at_the_rest_input(kind):
    # the saturated loop takes the dense path; the paper's loop the closed-form spectrum
    # of eq. (d1), from H's eigenvalues alone: two independent computations
    saturated = eigenvalues(GAME, OBSERVER, actuator=ns.saturation(5.0, kind))
    paper = eigenvalues(GAME, OBSERVER, method="structured")
    assert_same_spectrum(saturated, paper, atol=1e-9)
    with pytest.raises(InputError, match="method='structured' assumes the paper's loop"):
        eigenvalues(GAME, OBSERVER, actuator=ns.saturation(5.0, kind), method="structured")


def test_coloured_measurement_noise_adds_its_filter_modes():
    tau = 0.25
    noise = ns.MeasurementNoise(0.1, 0.1, tau=tau, kind="coloured")
    noisy = eigenvalues(GAME, DISTRIBUTED, RING, measurement=noise)
    plain = eigenvalues(GAME, DISTRIBUTED, RING)
    # the noise states n_x, n_v (n entries each) decay on their own, at -1/tau
    expected = np.concatenate([plain, np.full(2 * GAME.n, -1.0 / tau)])
    assert_same_spectrum(noisy, expected, atol=1e-8)


def test_max_delay_takes_the_loop_options_and_a_prebuilt_loop():
    options = {"sample_period": 0.01, "longest": 2}
    plain = max_delay(GAME, DISTRIBUTED, RING, **options)
    saturated = max_delay(GAME, DISTRIBUTED, RING, actuator=SATURATION, **options)
    prebuilt = max_delay(ns.closed_loop(GAME, DISTRIBUTED, RING, actuator=SATURATION), **options)
    np.testing.assert_allclose(saturated.spectral_radius, plain.spectral_radius, rtol=1e-12)
    np.testing.assert_allclose(prebuilt.spectral_radius, plain.spectral_radius, rtol=1e-12)


def test_tune_and_stability_map_take_the_loop_options():
    found = tune(GAME, "observer", plants=PLANTS, maxiter=2, popsize=3, polish=0)
    law = ns.observer_based(**found.gains)
    assert found.abscissa == pytest.approx(spectral_abscissa(GAME, law, plants=PLANTS), 1e-9)
    grid = stability_map(GAME, "observer", n=2, plants=PLANTS, box=(-1, 1))
    corner = ns.observer_based(**{**grid.gains, grid.x_name: grid.x_values[0],
                                  grid.y_name: grid.y_values[0]})  # fmt: skip
    assert grid.abscissa[0, 0] == pytest.approx(spectral_abscissa(GAME, corner, plants=PLANTS))
    assert grid.certified is None  # the theorems certify double integrators only
    for call in (tune, stability_map):
        with pytest.raises(InputError, match="rather than a prebuilt ClosedLoop"):
            call(ns.closed_loop(GAME, OBSERVER), "observer")


def test_a_prebuilt_loop_stands_alone():
    loop = ns.closed_loop(GAME, OBSERVER)
    with pytest.raises(InputError, match=r"^law, plants: a prebuilt ClosedLoop carries"):
        spectral_abscissa(loop, OBSERVER, plants=PLANTS)
    with pytest.raises(InputError, match="law is required"):
        spectral_abscissa(GAME)


FUNCTIONS = [
    lambda **kw: spectral_abscissa(GAME, OBSERVER, **kw),
    lambda **kw: is_stable(GAME, OBSERVER, **kw),
    lambda **kw: convergence_rate(GAME, OBSERVER, **kw),
    lambda **kw: eigenvalues(GAME, OBSERVER, **kw),
    lambda **kw: stiffness(GAME, OBSERVER, t1=1.0, **kw),
    lambda **kw: linearize(GAME, OBSERVER, **kw),
    lambda **kw: max_sample_period(GAME, OBSERVER, **kw),
    lambda **kw: max_delay(GAME, DISTRIBUTED, RING, sample_period=0.01, **kw),
    lambda **kw: tune(GAME, "observer", **kw),
    lambda **kw: stability_map(GAME, "observer", **kw),
]


@pytest.mark.parametrize("call", FUNCTIONS, ids=lambda f: "")
def test_an_unknown_keyword_is_an_error(call):
    with pytest.raises(TypeError, match="plant"):
        call(plant=PLANTS)  # (a misspelt plants=)
