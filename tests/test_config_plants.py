"""`[plants] kinds`: mixed-order players in an experiment file (schema, errors, the run)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import _threaded_mpi
import nashseek as ns
from nashseek.experiments import config, mpi

BASE = """
[game]
factory = "nashseek.games:mixed_order_market"

[law]
name = "observer"
gains = {{ k1 = 1.0, k2 = 2.0, k3 = 3.0 }}

[run]
t1 = 3.0
x0 = [0.0, 0.0, 0.0, 0.0]
samples = 7
{run}
{plants}
"""

PLANTS = '[plants]\nkinds = ["double", "single", "double", "single"]'


@pytest.mark.slow
def test_plants_run_as_simulate_runs_them():
    experiment = config.loads(BASE.format(run="", plants=PLANTS))
    assert experiment.plants is not None and experiment.plants.kinds == list(
        ns.games.MIXED_ORDER_PLANTS
    )
    assert "[plants]" in experiment.to_toml()
    (record,) = config.run(experiment).runs
    game = ns.games.mixed_order_market()
    law = ns.observer_based(k1=1.0, k2=2.0, k3=3.0)
    direct = ns.simulate(
        game, law, np.zeros(4), 3.0, n_points=7, plants=ns.games.MIXED_ORDER_PLANTS
    )
    np.testing.assert_allclose(record.x, direct.x, rtol=1e-9, atol=1e-12)
    assert np.all(record.v[:, [1, 3]] == 0.0)
    # a sweep of initial actions runs as one simulate_batch, with the same plants
    swept = config.loads(
        BASE.format(run="", plants=PLANTS) + '[sweep]\n"run.x0" = [[0.0, 0.0, 0.0, 0.0], '
        "[1.0, 1.0, 1.0, 1.0]]\n"
    )
    assert swept.batched
    first, _ = config.run(swept).runs
    np.testing.assert_allclose(first.x, direct.x, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(
    ("run", "plants", "match"),
    [
        ("", '[plants]\nkinds = ["double", "single"]',
         r"plants\.kinds.*plants has 2 entries but the game has 4 players"),
        ("", '[plants]\nkinds = ["double", "triple", "double", "single"]',
         r"plants\.kinds.*expected plant names among 'double', 'single', 'two_link_arm', "
         r"'pendulum', or a table .* got 'triple'"),
        ("", "[plants]\nkinds = 3", r"plants\.kinds"),
        ("", '[plants]\nkind = ["double"]', r"plants"),
        ("v0 = [0.0, 1.0, 0.0, 0.0]", PLANTS, r"v0: the plants of player\(s\) \[1\] have no"),
    ],
)  # fmt: skip
def test_bad_plants_are_one_line_naming_the_key(run, plants, match):
    with pytest.raises(ns.errors.InputError, match=match):
        config.loads(BASE.format(run=run, plants=plants), source="exp.toml")


MPI = """
[game]
factory = "nashseek.games:mixed_order_market"

[graph]
kind = "ring"

[law]
name = "distributed_observer"
gains = { k1 = 1.0, k2 = 2.0, k3 = 3.0, k4 = 10.0 }

[run]
t1 = 1.0
x0 = [0.5, 0.0, -0.5, 1.0]
samples = 11
sample_period = 0.01

[plants]
kinds = ["double", "single", "double", "single"]
"""


@pytest.mark.slow
def test_mixed_plants_run_under_mpi_as_in_one_process(tmp_path):
    # the MPI runtime's own code, with its two ranks as threads (tests/_threaded_mpi.py)
    path = tmp_path / "exp.toml"
    path.write_text(MPI)
    config.save(config.run(config.load(path)), tmp_path / "single", dpi=10)
    results, _ = _threaded_mpi.run_ranks(
        2, lambda MPI, rank: mpi.run(path, out=tmp_path / "mpi", timeout=60.0, dpi=10, mpi=MPI)
    )
    assert [status for status, _, _ in results.values()] == [0, 0]

    def rows(out):
        with open(tmp_path / out / "run-000.csv", newline="") as fh:
            return np.array(list(csv.reader(fh))[1:], dtype=float)

    single, ranks = rows("single"), rows("mpi")
    np.testing.assert_allclose(ranks, single, rtol=0, atol=1e-12)
    assert np.all(single[:, [6, 8]] == 0.0)  # (t, x1..x4, v1..v4): v of players 1 and 3


USER_PLANTS = '''
import jax.numpy as jnp
import nashseek as ns


class Damped(ns.AbstractPlant):
    """x' = v, v' = -c v + u."""

    c: object

    def __init__(self, c):
        self.c = jnp.asarray(c, dtype=float)

    def __call__(self, t, x, v, u):
        return v, -self.c * v + u


def mixed(c=0.5):
    return [Damped(c), "single", "double", Damped(2 * c)]


def three():
    return [Damped(1.0), "single", "double"]


def a_number():
    return 3
'''

FACTORY = '[plants]\nfactory = "user_plants:{name}"\n{args}'


def _factory_file(tmp_path, name, args="args = { c = 0.5 }"):
    (tmp_path / "user_plants.py").write_text(USER_PLANTS)
    path = tmp_path / "exp.toml"
    path.write_text(BASE.format(run="", plants=FACTORY.format(name=name, args=args)))
    return path


def test_a_plant_factory_runs_as_simulate_runs_its_plants(tmp_path):
    import importlib.util

    path = _factory_file(tmp_path, "mixed")
    experiment = config.load(path)
    result = config.run(experiment)
    (record,) = result.runs
    spec = importlib.util.spec_from_file_location("user_plants_here", tmp_path / "user_plants.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    direct = ns.simulate(
        ns.games.mixed_order_market(), ns.observer_based(k1=1.0, k2=2.0, k3=3.0),
        np.zeros(4), 3.0, n_points=7, plants=module.mixed(0.5),
    )  # fmt: skip
    np.testing.assert_allclose(record.x, direct.x, rtol=1e-9, atol=1e-12)
    assert np.all(record.v[:, 1] == 0.0)  # (the first-order player)
    # the resolved file records the factory, its directory and the trust it ran with, so it
    # runs again from its output directory, elsewhere
    out = tmp_path / "out"
    config.save(result, out, dpi=10)
    text = (out / "config.toml").read_text()
    assert 'factory = "user_plants:mixed"' in text and f'path = "{tmp_path}"' in text
    (again,) = config.run(config.load(out / "config.toml")).runs
    np.testing.assert_array_equal(again.x, record.x)


@pytest.mark.parametrize(
    ("name", "args", "match"),
    [
        ("a_number", "", r"plants\.factory: user_plants:a_number returned a int, not a plant"),
        ("three", "", r"plants\.factory.*plants has 3 entries but the game has 4 players"),
        ("mixed", "args = { d = 1.0 }", r"plants\.args: user_plants:mixed\(\*\*args\) failed"),
    ],
)
def test_bad_plant_factories_are_one_line_naming_the_key(tmp_path, name, args, match):
    with pytest.raises(ns.errors.InputError, match=match):
        config.load(_factory_file(tmp_path, name, args))


def test_plants_take_kinds_or_a_factory_not_both():
    both = '[plants]\nkinds = ["double", "single", "double", "single"]\nfactory = "m:f"'
    with pytest.raises(ns.errors.InputError, match=r"plants\.factory.*either kinds or a factory"):
        config.loads(BASE.format(run="", plants=both), source="exp.toml")
    with pytest.raises(ns.errors.InputError, match=r"plants\.kinds.*or factory = 'module"):
        config.loads(BASE.format(run="", plants="[plants]\nargs = {}"), source="exp.toml")
