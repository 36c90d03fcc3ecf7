"""Shared fixtures. The reference mathematics is in ``_reference.py`` and the
cached games, graphs and simulations in ``_cases.py``."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

import _cases  # noqa: E402
import _reference as ref  # noqa: E402
import nashseek as ns  # noqa: E402, F401  (enables float64 before any test runs)

settings.register_profile(
    "nashseek",
    max_examples=15,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,  # reproducible runs; the suite must not flake
    database=None,
)
settings.register_profile(
    "hunt",  # a longer random search, for the fuzz suite: --hypothesis-profile=hunt
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=False,
    database=None,
)
settings.load_profile("nashseek")


@pytest.fixture(scope="session")
def paper_game():
    return _cases.game("paper")


@pytest.fixture(scope="session")
def paper_x_star():
    return ref.paper_ne()


@pytest.fixture(scope="session")
def ring5():
    return _cases.graph("ring", 5)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# random games and graphs shared by the analysis tests


@pytest.fixture(scope="module")
def g3():
    return ns.games.random_quadratic_game([1, 1, 1], seed=1)


@pytest.fixture(scope="module")
def g4():
    return ns.games.random_quadratic_game([1, 1, 1, 1], seed=3)


@pytest.fixture(scope="module")
def graph4():
    return ns.Graph.random_connected(4, 0.5, seed=1)
