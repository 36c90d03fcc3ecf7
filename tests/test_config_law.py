"""``[law] factory = "module:callable"``: a law of the user's own, and a plan built once.

The law under test is written here, into the test's directory, as a user would
write it beside the TOML file: a velocity estimate subclassing
``nashseek.laws.AbstractVelocityEstimate`` from scratch (a "dirty derivative"
``q' = a (x - q)``, ``ŵ = a (x - q)``: the paper's high-pass filter in another
state coordinate, ``x̂ = a q``, with its gain named ``a``).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import itertools
import json
import pickle
import sys
import tomllib

import numpy as np
import pytest

import nashseek as ns
from nashseek import cli
from nashseek.experiments import config
from nashseek.experiments.config.trust import loaded_module

LAW_MODULE = """
from typing import ClassVar

import jax.numpy as jnp

import nashseek as ns
from nashseek.laws import AbstractVelocityEstimate, ConsensusEstimate, FullInformation

CALLS = []


class DirtyDerivative(AbstractVelocityEstimate):
    a: object
    state_names: ClassVar[tuple] = ("q",)

    def __init__(self, a):
        self.a = jnp.asarray(a, dtype=float)

    def gains(self):
        return {"a": self.a}

    def with_gains(self, gains):
        return DirtyDerivative(gains["a"]) if "a" in gains else self

    def init(self, x0, v0):
        return {"q": jnp.zeros_like(x0)}

    def equilibrium(self, x_star):
        return {"q": x_star}

    def output(self, t, state, x, v):
        return self.a * (x - state["q"])

    def rhs(self, t, state, x, v, u):
        return {"q": self.a * (x - state["q"])}


def make(k1=4.0, a=40.0, distributed=False, k3=200.0):
    CALLS.append((k1, a, distributed))
    info = ConsensusEstimate(k3, label="k3") if distributed else FullInformation()
    return ns.SeekingLaw(k1, info, DirtyDerivative(a), name="dirty_derivative")


def not_a_law():
    return {"k1": 1.0}


def broken():
    raise RuntimeError("no law today")
"""

GAME = """
[game]
factory = "nashseek.games:Cournot"
args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0], d = [0.4, 0.5, 0.3] }
"""

RUN = """
[run]
t1 = 3.0
x0 = [1.0, -0.5, 0.25]
samples = 31
"""


@pytest.fixture(scope="module")
def law_dir(tmp_path_factory):
    """One directory for the whole file with the law module written once. nashseek loads a
    factory's module from its file once (again only when the file changes), so every test
    runs the same ``DirtyDerivative`` class and the runs share their compiled programs (a
    module per test made each test compile its runs again). Each test writes its own
    experiment file and output directory there (:class:`User`)."""
    directory = tmp_path_factory.mktemp("law")
    (directory / "user_law.py").write_text(LAW_MODULE)
    return directory


class User:
    """The law module of :func:`law_dir` as a test sees it: its name, the module as
    nashseek loaded it, and fresh experiment and output paths beside it."""

    name = "user_law"

    def __init__(self, directory, monkeypatch):
        self.dir, self._monkeypatch = directory, monkeypatch
        self.stem = f"exp-{next(_tests)}"

    def imported(self):
        # the module nashseek loaded from its file (under a name of its own), else imported
        loaded = loaded_module(self.dir / f"{self.name}.py")
        if loaded is not None:
            return loaded
        self._monkeypatch.syspath_prepend(str(self.dir))
        return importlib.import_module(self.name)

    def out(self):
        return self.dir / f"{self.stem}-out"


_tests = itertools.count()


@pytest.fixture
def module(law_dir, monkeypatch):
    """The shared law module, with its record of factory calls emptied for this test."""
    user = User(law_dir, monkeypatch)
    loaded = loaded_module(law_dir / f"{user.name}.py")
    if loaded is not None:
        loaded.CALLS.clear()
    yield user
    sys.modules.pop(user.name, None)


def write(user: User, law: str, extra: str = "", game: str = GAME) -> object:
    path = user.dir / f"{user.stem}.toml"
    path.write_text(game + "\n[law]\n" + law + "\n" + RUN + extra)
    return path


def game():
    return ns.games.Cournot(20.0, 2.0, [1.0, 1.5, 2.0], [0.4, 0.5, 0.3])


def simulate(law, graph=None):
    return ns.simulate(game(), law, [1.0, -0.5, 0.25], 3.0, n_points=31, graph=graph)


def run_cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["run", *map(str, argv)])
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.slow
def test_a_law_of_ones_own_runs_and_equals_simulate(module):
    name, imported = module.name, module.imported
    law = f'factory = "{name}:make"\nargs = {{ a = 30.0 }}\ngains = {{ k1 = 3.0 }}'
    path = write(module, law)
    out = module.out()
    rc, stdout, stderr = run_cli(path, "--out", out)
    assert rc == 0 and stderr == "", stdout + stderr
    assert "the dirty_derivative law, 1 run" in stdout
    user = imported()
    law = user.make(a=30.0).with_gains(k1=3.0)
    one = simulate(law)
    header, *rows = (out / "run-000.csv").read_text().splitlines()
    data = np.array([r.split(",") for r in rows], dtype=float)
    np.testing.assert_allclose(data[:, 1:4], one.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data[:, 4:7], one.v, rtol=0, atol=1e-9)
    # and it is the paper's filter law with k2 = a, in another state coordinate
    paper = simulate(ns.filter_based(k1=3.0, k2=30.0))
    np.testing.assert_allclose(one.x, paper.x, rtol=0, atol=1e-5)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["law"] == "dirty_derivative"
    assert summary["runs"][0]["status"] == "ok"
    # the resolved file records the factory, its args, its directory and every gain
    written = tomllib.loads((out / "config.toml").read_text())
    assert written["law"] == {
        "factory": f"{name}:make",
        "args": {"a": 30.0},
        "path": str(module.dir),
        "gains": {"a": 30.0, "k1": 3.0},
        "input_map": "direct",
    }
    assert "name" not in written["law"]
    assert config.load(out / "config.toml") == config.load(path)


def test_gains_go_through_with_gains(module):
    name, imported = module.name, module.imported
    path = write(module, f'factory = "{name}:make"\ngains = {{ a = 12.0, k1 = 2.0 }}')
    exp = config.load(path)
    assert exp.law.gains == {"a": 12.0, "k1": 2.0}
    result = config.run(exp)
    one = simulate(imported().make(k1=2.0, a=12.0))
    np.testing.assert_allclose(result.runs[0].x, one.x, rtol=0, atol=1e-9)


def test_a_sweep_over_the_users_gain_runs_as_one_batch(module):
    name, imported = module.name, module.imported
    path = write(
        module,
        f'factory = "{name}:make"',
        '\n[sweep]\n"law.gains.a" = [10.0, 25.0, 60.0]\n"law.gains.k1" = [2.0, 5.0]\n',
    )
    exp = config.load(path)
    assert exp.batched and exp.n_runs == 6
    result = config.run(exp)
    assert result.mode == "batch"
    user = imported()
    for i, (a, k1) in enumerate(itertools.product([10.0, 25.0, 60.0], [2.0, 5.0])):
        record = result.runs[i]
        assert record.params == {"law.gains.a": a, "law.gains.k1": k1}
        one = simulate(user.make().with_gains(a=a, k1=k1))
        np.testing.assert_allclose(record.x, one.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(record.v, one.v, rtol=0, atol=1e-9)


@pytest.mark.slow  # a sequential sweep of the factory's law (two programs); the fast tier
# runs the factory's law in test_a_law_of_ones_own_runs_and_equals_simulate and sequential
# sweeps in test_load_builds_once_and_run_reuses_it
def test_a_sweep_over_the_factorys_args(module):
    name, imported = module.name, module.imported
    path = write(
        module,
        f'factory = "{name}:make"\nargs = {{ k1 = 3.0 }}',
        '\n[graph]\nkind = "ring"\n[sweep]\n"law.args.distributed" = [false, true]\n',
    )
    exp = config.load(path)
    assert not exp.batched
    result = config.run(exp)
    assert result.mode == "sequential"
    user = imported()
    for i, distributed in enumerate([False, True]):
        law = user.make(k1=3.0, distributed=distributed)
        graph = ns.Graph.ring(3) if distributed else None
        np.testing.assert_allclose(result.runs[i].x, simulate(law, graph).x, rtol=0, atol=1e-9)
    # the first run does not use the graph; the distributed one does
    assert result.notes[0] == "the dirty_derivative law is not distributed: the graph is not used"


def test_a_distributed_law_of_ones_own_needs_a_graph(module):
    name = module.name
    law = f'factory = "{name}:make"\nargs = {{ distributed = true }}'
    with pytest.raises(ns.errors.InputError, match="graph: the dirty_derivative law is distrib"):
        config.load(write(module, law))
    exp = config.load(write(module, law, '\n[graph]\nkind = "ring"\n'))
    assert exp.law.gains == {"a": 40.0, "k1": 4.0, "k3": 200.0}


BAD = {
    "both": (
        'name = "observer"\nfactory = "{m}:make"',
        "law.factory: give either name or factory, not both",
    ),
    "neither": ("gains = { k1 = 2.0 }", "law.name: required key is missing; give name = one of"),
    "not a law": (
        'factory = "{m}:not_a_law"',
        "law.factory: {m}:not_a_law returned a dict, not a nashseek law",
    ),
    "no module": ('factory = "no_such_law_module:make"', "law.factory: cannot import"),
    "no attribute": ('factory = "{m}:nope"', "law.factory: '{m}' has no attribute 'nope'"),
    "not callable": ('factory = "{m}:CALLS"', "law.factory: '{m}:CALLS' is not callable"),
    "raises": ('factory = "{m}:broken"', "law.factory: {m}:broken(**args) raised RuntimeError"),
    "bad args": ('factory = "{m}:make"\nargs = { b = 1.0 }', "law.args: {m}:make(**args) failed"),
    "bad name": ('factory = "make"', "law.factory: expected 'module:callable'"),
    "unknown gain": (
        'factory = "{m}:make"\ngains = { k2 = 1.0 }',
        "law.gains.k2: the dirty_derivative law has no gain 'k2'; its gains are a, k1",
    ),
    "bad gain": (
        'factory = "{m}:make"\ngains = { a = -1.0 }',
        "law.gains.a: expected a number > 0",
    ),
    "args with a name": (
        'name = "observer"\nargs = { a = 1.0 }',
        "law.args: only with factory = 'module:callable', not with name = 'observer'",
    ),
    "sweep of an unknown gain": (
        'factory = "{m}:make"\n[sweep]\n"law.gains.zz" = [1.0]',
        "sweep.\"law.gains.zz\": the dirty_derivative law has no gain 'zz'; its gains are a, k1",
    ),
    "sweep of a bad arg": (
        'factory = "{m}:make"\n[sweep]\n"law.args.b" = [1.0]',
        "law.args (sweep run 0: law.args.b = 1.0): {m}:make(**args) failed",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_law_is_one_line_naming_the_key(module, case):
    name = module.name
    law, expected = (s.replace("{m}", name) for s in BAD[case])
    if "[sweep]" in law:  # the sweep table comes after [run]
        law, sweep = law.split("\n[sweep]")
        path = write(module, law, "\n[sweep]" + sweep + "\n")
    else:
        path = write(module, law)
    out = module.out()
    rc, stdout, stderr = run_cli(path, "--out", out)
    assert rc == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert stderr.startswith(f"nashseek: error: {path}: "), stderr
    assert expected in stderr, stderr
    assert not out.exists()


def test_load_builds_once_and_run_reuses_it(module):
    name, imported = module.name, module.imported
    path = write(module, f'factory = "{name}:make"', '\n[sweep]\n"run.t1" = [1.0, 2.0, 3.0]\n')
    exp = config.load(path)
    user = imported()
    assert len(user.CALLS) == 1  # three runs, one law built (and one game)
    first = config.run(exp)
    assert len(user.CALLS) == 1  # run reused what load built
    assert [r.t[-1] for r in first.runs] == [1.0, 2.0, 3.0]
    # an experiment built otherwise has no plan: run builds it (from its resolved path)
    bare = config.Experiment.model_validate(exp.to_dict())
    assert bare == exp and bare._plan is None
    again = config.run(bare)
    assert len(user.CALLS) == 2
    for a, b in zip(first.runs, again.runs, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
    # a changed experiment is built again, not run with the old plan
    changed = exp.model_copy(update={"sweep": {"run.t1": [0.5]}})
    assert [r.t[-1] for r in config.run(changed).runs] == [0.5]
    assert len(user.CALLS) == 3
    # the plan is not part of the experiment: not in its dumps, nor in its pickle
    assert "_plan" not in json.dumps(exp.to_dict(mode="json"))
    assert pickle.loads(pickle.dumps(exp))._plan is None


@pytest.mark.slow  # the worker's reload compiles the batch again for the new class
def test_a_dask_worker_finds_the_users_module(tmp_path, module, monkeypatch):
    # what a worker does with a chunk, in this process: rebuild the runs from their resolved
    # configuration, with the module neither imported nor on sys.path, from another directory
    # (this reloads the shared module: the tests after this one get a new law class and
    # compile their runs again, so it is the file's last test that runs the law)
    name, imported = module.name, module.imported
    path = write(module, f'factory = "{name}:make"', '\n[sweep]\n"law.gains.a" = [10.0, 20.0]\n')
    exp = config.load(path)
    plan = config.plan_for(exp)
    before = imported()
    sys.modules.pop(before.__name__)  # (a fresh worker has not loaded it)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    items = [(i, p.params, p.config.to_dict()) for i, p in enumerate(plan.points)]
    from nashseek.experiments.config import runner

    where = (str(plan.base_dir), plan.trust, "token")
    rows = runner._run_on_worker(exp.to_dict(), items, where, plan.batched)
    assert imported() is not before  # the worker loaded the module again, from its file
    for (index, _, x, _, status, sent), a in zip(rows, [10.0, 20.0], strict=True):
        assert sent is None  # (a continuous-time run broadcasts nothing)
        assert status == "ok" and rows[index][0] == index
        # the reference runs the module as loaded before (its program is compiled already)
        np.testing.assert_allclose(x, simulate(before.make(a=a)).x, rtol=0, atol=1e-9)
