"""A game given by values stops at its first bad value: a cost that raises, returns a
non-finite number or an array ends the run at once, and the error names the player, the
time and the point, chained to what the cost raised."""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import SimulationError

LAW = ns.extremum_seeking()


class Costs:
    """Two players' costs (the game of the docs' example) that fail where ``bad(x)``, and
    count what they are asked after their first failure."""

    def __init__(self, bad, failure):
        self.bad, self.failure, self.after = bad, failure, 0
        self.failed = False

    def f0(self, x):
        if self.failed:
            self.after += 1
        if self.bad(x):
            self.failed = True
            return self.failure(x)
        return float((x[0] - 1) ** 2 + x[0] * x[1])

    def f1(self, x):
        return float((x[1] + 1) ** 2 - x[0] * x[1])

    def game(self):
        return ns.Game.from_values([self.f0, self.f1], dims=(1, 1), test_point=[0.0, 0.0])


def _raise(x):
    raise ValueError("the simulator crashed")


def test_a_cost_that_raises_stops_the_run_and_names_player_time_and_point():
    costs = Costs(lambda x: x[0] > 0.3, _raise)
    with pytest.raises(SimulationError) as info:
        ns.simulate(costs.game(), LAW, np.zeros(2), 50.0)
    message = str(info.value)
    assert message.startswith(
        "the cost of player 0 (costs[0]) raised ValueError: the simulator crashed at t = "
    )
    t = float(message.split("t = ")[1].split(",")[0])
    x = np.array(message.split("x = [")[1].split("]")[0].split(), dtype=float)
    assert 0.0 < t < 50.0 and x[0] >= 0.3  # (4 decimals of the point where it failed)
    assert isinstance(info.value.__cause__, ValueError)  # chained to the cost's own error
    assert costs.after == 0  # at once: the cost was asked nothing more


@pytest.mark.parametrize(
    "failure, what",
    [
        (lambda x: float("nan"), "returned nan"),
        (lambda x: np.ones(2), r"returned shape \(2,\), not one number"),
    ],
)
def test_a_bad_value_stops_the_run_at_once(failure, what):
    costs = Costs(lambda x: x[1] < -0.2, failure)
    with pytest.raises(SimulationError, match=rf"player 0 \(costs\[0\]\) {what} at t = "):
        ns.simulate(costs.game(), LAW, np.zeros(2), 50.0)
    assert costs.after == 0


def test_a_batch_stops_at_its_first_bad_value_too():
    costs = Costs(lambda x: x[0] > 0.3, _raise)
    with pytest.raises(SimulationError, match="player 0 .* raised ValueError") as info:
        ns.simulate_batch(costs.game(), LAW, np.zeros((2, 2)), 50.0)
    assert isinstance(info.value.__cause__, ValueError)


def test_a_cost_that_fails_at_the_start_names_the_point_without_a_time():
    costs = Costs(lambda x: x[0] > 0.9, _raise)
    with pytest.raises(SimulationError, match=r"raised ValueError: .* at x = \[1\. 0\.\]:"):
        ns.simulate(costs.game(), LAW, np.array([1.0, 0.0]), 5.0)


FACTORY = """
import nashseek as ns


def game():
    def f0(x):
        if x[0] > 0.3:
            raise ValueError("the simulator crashed")
        return float((x[0] - 1) ** 2 + x[0] * x[1])

    return ns.Game.from_values(
        [f0, lambda x: float((x[1] + 1) ** 2 - x[0] * x[1])], dims=(1, 1), test_point=[0, 0]
    )


def law():
    return ns.extremum_seeking()
"""

EXPERIMENT = """
[game]
factory = "failing:game"
[law]
factory = "failing:law"
[run]
t1 = 50.0
samples = 11
[sweep]
"run.x0" = [[0.0, 0.0], [-0.5, 0.0]]
"""


def test_nashseek_run_records_the_batch_that_a_cost_stopped_as_failed(tmp_path):
    import contextlib
    import io
    import json

    from nashseek import cli

    (tmp_path / "failing.py").write_text(FACTORY)
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(io.StringIO()):
        rc = cli.main(["run", str(tmp_path / "exp.toml"), "--out", str(tmp_path / "out")])
    assert rc == 1 and "2 of 2 runs failed" in printed.getvalue()
    runs = json.loads((tmp_path / "out" / "summary.json").read_text())["runs"]
    for run in runs:  # one compiled batch: both members stopped with it
        assert "the cost of player 0 (costs[0]) raised ValueError" in run["status"]
        assert run["final_x"] is None
