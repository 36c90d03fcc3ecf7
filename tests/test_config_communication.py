"""`[run] trigger`, `delay`, `loss`, `quantum`: the communication of a distributed law
in an experiment file (its schema, its errors, its sweeps and its summary).

The runs are of BASE (the paper's game, one compiled program per structure: trigger or
not, delay, quantum, the number of periods and of saved times); the sweeps over the loss
and its seed run the default trigger at its default period, the program of the triggered
run of ``test_a_triggered_run_writes_its_broadcasts``.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import json

import numpy as np
import pytest

import nashseek as ns
from nashseek import cli
from nashseek.experiments import config
from nashseek.experiments.config.schema import TriggerConfig
from nashseek.laws import LAWS

BASE = """
[game]
factory = "nashseek.games:connectivity_game"

[graph]
kind = "ring"

[law]
name = "distributed_observer"

[run]
t1 = 2.0
x0 = [-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5]
samples = 21
"""


def experiment(extra: str = "", sweep: str = "", base: str = BASE) -> str:
    text = base + extra + "\n"
    return text + ("[sweep]\n" + sweep + "\n" if sweep else "")


def direct(**options):
    """ns.simulate of BASE with ``options``."""
    x0 = np.array([-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5])
    law = LAWS["distributed_observer"].default()
    game = ns.games.connectivity_game()
    return ns.simulate(game, law, x0, 2.0, graph=ns.Graph.ring(5), n_points=21, **options)


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["run", *map(str, argv)])
    return rc, out.getvalue(), err.getvalue()


def test_an_empty_trigger_table_is_the_defaults_of_ns_event_trigger():
    defaults = inspect.signature(ns.EventTrigger.__init__).parameters
    table = TriggerConfig.model_validate({})
    for name in ("c0", "c1", "rate", "period"):
        assert getattr(table, name) == defaults[name].default


@pytest.mark.slow
def test_a_triggered_run_writes_its_broadcasts(tmp_path):
    (tmp_path / "exp.toml").write_text(experiment("trigger = {}"))
    rc, stdout, stderr = run_cli(tmp_path / "exp.toml", "--out", tmp_path / "out")
    assert rc == 0, stdout + stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    (entry,) = summary["runs"]
    assert entry["status"] == "ok"
    comm = entry["communication"]
    one = direct(trigger=ns.EventTrigger())
    assert comm["broadcasts"] == one.stats["broadcasts"] == sum(comm["per_player"]) > 0
    assert comm["per_player"] == one.broadcasts.tolist()
    assert comm["messages"] == one.stats["messages"] == comm["delivered"]  # nothing lost
    assert comm["check_period"] == pytest.approx(one.stats["check_period"])
    n_checks = round(2.0 / comm["check_period"]) + 1
    assert comm["broadcasts"] < 5 * n_checks  # fewer than periodic sampling
    np.testing.assert_allclose(entry["final_x"], one.final_x, rtol=0, atol=1e-12)
    # the resolved file has the trigger's defaults, and reads back as the same experiment
    resolved = config.load(tmp_path / "out" / "config.toml")
    assert resolved.run.trigger == TriggerConfig(c0=0.0, c1=0.05, rate=0.4)
    assert resolved == config.load(tmp_path / "exp.toml")


def test_delay_loss_and_quantum_reach_simulate():
    text = experiment("trigger = { c1 = 0.02, period = 0.004 }\ndelay = 2\nloss = 0.3\n"
                      "quantum = 0.001")  # fmt: skip
    result = config.run(config.loads(text))
    (record,) = result.runs
    assert record.ok
    comm = result.summary()["runs"][0]["communication"]
    one = direct(trigger=ns.EventTrigger(c1=0.02, period=0.004), delay=2, loss=0.3, quantum=0.001)
    np.testing.assert_allclose(record.x[-1], one.final_x, rtol=0, atol=1e-12)
    assert comm["broadcasts"] == one.stats["broadcasts"]
    assert comm["delivered"] == one.stats["delivered"] < comm["messages"]  # some were lost
    assert comm["check_period"] == pytest.approx(0.004)


def test_periodic_sampling_reports_its_broadcasts_too():
    result = config.run(config.loads(experiment("sample_period = 0.005")))
    comm = result.summary()["runs"][0]["communication"]
    assert comm["per_player"] == [400] * 5  # every player at every sample of [0, 2)
    assert comm["delivered"] == comm["messages"] == 2 * comm["broadcasts"]  # two listeners


#: a sample period with the default trigger's 466 checks over [0, 2]
PERIOD_466 = 0.00429


CENTRAL = BASE.replace('[graph]\nkind = "ring"\n', "").replace("distributed_observer", "observer")


@pytest.mark.parametrize(
    ("extra", "base", "key", "words"),
    [
        ("trigger = { c2 = 1.0 }", BASE, "run.trigger.c2", "unknown key"),
        ("trigger = { c1 = -0.1 }", BASE, "run.trigger.c1", ">= 0"),
        ("trigger = { c1 = 0.0 }", BASE, "run.trigger", "both zero"),
        ("trigger = { period = 0.0 }", BASE, "run.trigger.period", "> 0"),
        ("trigger = 0.05", BASE, "run.trigger", "table"),
        ("trigger = { period = 0.001 }\nsample_period = 0.002", BASE, "run.sample_period",
         "differ"),
        ("delay = -1", BASE, "run.delay", ">= 0"),
        ("delay = 1.5", BASE, "run.delay", "integer"),
        ("loss = 1.0", BASE, "run.loss", "< 1"),
        ("loss = -0.1", BASE, "run.loss", ">= 0"),
        ("quantum = 0.0", BASE, "run.quantum", "> 0"),
        ("loss_seed = 3\nsample_period = 0.005", BASE, "run.loss_seed", "give run.loss"),
        ("loss = 0.1\nloss_seed = -1", BASE, "run.loss_seed", ">= 0"),
        ("delay = 1\nnoise = { sigma_x = 0.01 }", BASE, "run.delay", "run.noise"),
        ("trigger = {}", CENTRAL, "run.trigger", "centralized"),
        ("loss = 0.1", CENTRAL, "run.loss", "centralized"),
    ],
)  # fmt: skip
def test_a_bad_value_names_the_file_and_its_key(extra, base, key, words):
    with pytest.raises(ns.errors.InputError) as err:
        config.loads(experiment(extra, base=base), source="exp.toml")
    message = str(err.value)
    assert message.startswith(f"exp.toml: {key}: "), message
    assert words in message and "\n" not in message


@pytest.mark.slow
def test_a_sweep_over_the_loss_runs_each_value():
    text = experiment("trigger = {}", sweep='"run.loss" = [0.0, 0.5]')
    experiment_ = config.loads(text)
    assert not experiment_.batched
    result = config.run(experiment_)
    assert result.mode == "sequential"
    first, second = (r["communication"] for r in result.summary()["runs"])
    assert [r.params for r in result.runs] == [{"run.loss": 0.0}, {"run.loss": 0.5}]
    assert first["delivered"] == first["messages"]
    assert second["delivered"] < 0.6 * second["messages"]
    one = direct(trigger=ns.EventTrigger(), loss=0.5)
    np.testing.assert_allclose(result.runs[1].x[-1], one.final_x, rtol=0, atol=1e-12)


def test_the_loss_seed_picks_which_messages_are_lost():
    text = experiment("trigger = {}\nloss = 0.5", sweep='"run.loss_seed" = [0, 7]')
    result = config.run(config.loads(text))
    zero, seven = result.runs
    for record, seed in ((zero, 0), (seven, 7)):
        one = direct(trigger=ns.EventTrigger(), loss=0.5, key=seed)
        np.testing.assert_allclose(record.x[-1], one.final_x, rtol=0, atol=1e-12)
    assert not np.allclose(zero.x[-1], seven.x[-1], rtol=0, atol=1e-12)


def test_a_sweep_of_trigger_keys_and_tables_is_checked_and_never_batched():
    swept = config.loads(experiment("trigger = {}", sweep='"run.trigger.c1" = [0.01, 0.1]'))
    assert not swept.batched  # (the trigger is part of the loop's structure)
    assert [p.trigger.c1 for p in config.plan_for(swept).points] == pytest.approx([0.01, 0.1])
    tables = config.loads(experiment(sweep='"run.trigger" = [{}, { c1 = 0.1 }]'))
    assert [p.config.run.trigger.c1 for p in config.plan_for(tables).points] == [0.05, 0.1]
    with pytest.raises(ns.errors.InputError, match=r"run\.trigger.*add one"):
        config.loads(experiment(sweep='"run.trigger.c1" = [0.01]'), source="exp.toml")
    with pytest.raises(ns.errors.InputError, match=r"run\.delay \(sweep run 1"):
        config.loads(experiment(sweep='"run.delay" = [0, -2]'), source="exp.toml")


@pytest.mark.slow
def test_a_gain_and_initial_state_sweep_with_communication_is_one_batch():
    """Members of a lossy, triggered batch equal ns.simulate of their runs, seed and all."""
    x0 = "[0.4, 0.0, -0.2, 0.1, 0.3, 0.0, 0.0, -0.5, -1.0, -1.0]"
    sweep = f'"law.gains.k4" = [10.0, 40.0]\n"run.x0" = [{x0}, "zeros"]'
    # a period a little above the default trigger's (0.004287 s): as many checks over
    # [0, 2], 466, so that the single runs are the program of the triggered runs above
    extra = f"sample_period = {PERIOD_466}\nloss = 0.3\nloss_seed = 4\ntrigger = {{}}"
    experiment_ = config.loads(experiment(extra, sweep=sweep))
    assert experiment_.batched
    result = config.run(experiment_)
    assert result.mode == "batch"
    law = LAWS["distributed_observer"].default()
    summary = result.summary()["runs"]
    for record, entry in zip(result.runs, summary, strict=True):
        k4 = record.params["law.gains.k4"]
        start = record.params["run.x0"]
        x0_run = np.zeros(10) if isinstance(start, str) else np.asarray(start)
        one = ns.simulate(
            ns.games.connectivity_game(), law.with_gains(k4=k4), x0_run, 2.0,
            graph=ns.Graph.ring(5), n_points=21, sample_period=PERIOD_466, loss=0.3, key=4,
            trigger=ns.EventTrigger(),
        )  # fmt: skip
        np.testing.assert_allclose(record.x[-1], one.final_x, rtol=0, atol=1e-12)
        sent = entry["communication"]
        assert sent["broadcasts"] == one.stats["broadcasts"]
        assert sent["per_player"] == one.broadcasts.tolist()
        assert sent["delivered"] == one.stats["delivered"] < sent["messages"]
