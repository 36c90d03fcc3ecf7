"""`[constraints]`: shared constraints in an experiment file (schema, errors, the run)."""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import InputError
from nashseek.experiments import config

GAINS = "{ k1 = 2.0, k2 = 4.0, k3 = 4.0 }"

PROBLEM = f"""
[game]
factory = "nashseek.games:cournot_capacity"

[law]
name = "observer"
gains = {GAINS}

[run]
t1 = 60.0
x0 = "zeros"
samples = 5
"""

MATRIX = f"""
[game]
factory = "nashseek.games:random_quadratic_game"
args = {{ dims = [1, 1, 1], seed = 1 }}

[law]
name = "observer"
gains = {GAINS}

[run]
t1 = 60.0
x0 = "zeros"
samples = 5

[constraints]
A = [[1.0, 1.0, 1.0]]
b = [-0.5]
dual_gain = 0.5
"""


def test_a_constrained_problem_from_the_game_factory_runs_to_its_gne():
    experiment = config.loads(PROBLEM)
    result = config.run(experiment)
    game, constraints = ns.games.cournot_capacity()
    gne = ns.generalized_nash_equilibrium(game, constraints)
    np.testing.assert_allclose(result.x_star, gne.x, atol=1e-10)
    (record,) = result.runs
    assert np.max(np.abs(record.x[-1] - gne.x)) < 1e-4
    assert any("generalized Nash" in note for note in result.notes)
    # the same run through the Python API
    law = ns.with_constraints(ns.observer_based(k1=2.0, k2=4.0, k3=4.0), constraints)
    direct = ns.simulate(game, law, np.zeros(game.n), 60.0, n_points=5)
    np.testing.assert_allclose(record.x, direct.x, rtol=1e-9, atol=1e-12)


def test_constraints_given_as_a_matrix_and_their_gains_swept():
    # (with this observer the loop is stable for k_dual below about 1.5: the analysis says so)
    text = MATRIX + '\n[sweep]\n"constraints.dual_gain" = [0.25, 0.5]\n'
    result = config.run(config.loads(text))
    game = ns.games.random_quadratic_game([1, 1, 1], seed=1)
    constraints = ns.LinearConstraints([[1.0, 1.0, 1.0]], [-0.5])
    gne = ns.generalized_nash_equilibrium(game, constraints)
    assert gne.active.all()  # (the unconstrained equilibrium breaks the constraint)
    np.testing.assert_allclose(result.x_star, gne.x, atol=1e-10)
    assert [r.params["constraints.dual_gain"] for r in result.runs] == [0.25, 0.5]
    for record in result.runs:
        assert np.max(np.abs(record.x[-1] - gne.x)) < 1e-3


def test_constraints_factory_and_the_toml_round_trip():
    text = (
        PROBLEM.replace(
            'factory = "nashseek.games:cournot_capacity"',
            'factory = "nashseek.games:Cournot.random"\nargs = { n_players = 4, seed = 0 }',
        )
        + '\n[constraints]\nfactory = "nashseek.games:cournot_capacity"\ndual_gain = 2.0\n'
    )
    experiment = config.loads(text)
    assert "[constraints]" in experiment.to_toml()
    assert config.loads(experiment.to_toml()) == experiment
    (record,) = config.run(experiment).runs
    assert record.params == {} and record.x_error < 1e-3


@pytest.mark.parametrize(
    ("table", "key", "fragment"),
    [
        ("A = [[1.0, 1.0, 1.0]]", "constraints.b", "required with A"),
        ("b = [1.0]", "constraints.A", "required with b"),
        (
            'A = [[1.0, 1.0, 1.0]]\nb = [1.0]\nfactory = "nashseek.games:cournot_capacity"',
            "constraints.factory",
            "either A and b or a factory",
        ),
        ("A = [[1.0, 1.0]]\nb = [1.0]", "constraints.A", "2 columns but the game has 3"),
        ("A = [[1.0, 1.0, 1.0]]\nb = [1.0, 2.0]", "constraints.A", "one entry per row"),
        ("dual_gain = -1.0", "constraints.dual_gain", "> 0"),
        ("dual_gain = 1.0", "constraints:", "give A and b"),
        ('factory = "nashseek.games:connectivity_game"', "constraints.factory", "not an"),
    ],
)
def test_bad_constraint_tables_name_their_key(table, key, fragment):
    head = MATRIX.split("[constraints]")[0]
    with pytest.raises(InputError) as err:
        config.loads(head + "[constraints]\n" + table + "\n")
    assert key in str(err.value) and fragment in str(err.value)


def test_infeasible_constraints_are_refused_when_the_file_is_loaded():
    # x1 + x2 + x3 <= -1 and -(x1 + x2 + x3) <= -1 (that is, >= 1): no action satisfies both
    head = MATRIX.split("[constraints]")[0]
    table = "A = [[1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]]\nb = [-1.0, -1.0]"
    with pytest.raises(InputError, match=r"constraints: .*no x satisfies A x ≤ b"):
        config.loads(head + "[constraints]\n" + table + "\n")


def test_a_table_that_would_replace_the_game_factorys_constraints_is_refused():
    table = "\n[constraints]\nA = [[1.0, 1.0, 1.0, 1.0]]\nb = [1.0]\n"
    with pytest.raises(InputError, match=r"constraints: the game factory returns constraints"):
        config.loads(PROBLEM + table)
    # the table's gains alone apply to the game's own constraints
    experiment = config.loads(PROBLEM + "\n[constraints]\ndual_gain = 0.5\n")
    (point,) = config.plan_for(experiment, "<text>").points
    assert float(point.law.gains()["k_dual"]) == 0.5


USER_CONSTRAINTS = '''
import nashseek as ns


def budget(total=-0.5):
    """x_0 + x_1 + x_2 <= total."""
    return ns.LinearConstraints([[1.0, 1.0, 1.0]], [total])
'''


def test_a_users_constraints_factory_is_recorded_so_the_run_starts_again_elsewhere(tmp_path):
    # the resolved config.toml names the factory's directory and the trust it ran with, so
    # that the output directory's copy runs again from anywhere
    (tmp_path / "user_constraints.py").write_text(USER_CONSTRAINTS)
    text = MATRIX.replace(
        "A = [[1.0, 1.0, 1.0]]\nb = [-0.5]",
        'factory = "user_constraints:budget"\nargs = { total = -0.5 }',
    )
    (tmp_path / "exp.toml").write_text(text)
    result = config.run(config.load(tmp_path / "exp.toml"))
    (record,) = result.runs
    out = tmp_path / "elsewhere" / "out"
    config.save(result, out, dpi=10)
    written = (out / "config.toml").read_text()
    assert 'factory = "user_constraints:budget"' in written
    assert f'path = "{tmp_path}"' in written
    (again,) = config.run(config.load(out / "config.toml")).runs
    np.testing.assert_array_equal(again.x, record.x)
    # and it is the same run as the table's A and b
    (table,) = config.run(config.loads(MATRIX)).runs
    np.testing.assert_allclose(record.x, table.x, rtol=0, atol=1e-12)
