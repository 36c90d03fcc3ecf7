"""`nashseek run EXPERIMENT.toml`: the schema, its one-line errors, the runs and the files."""

from __future__ import annotations

import contextlib
import csv
import datetime
import hashlib
import io
import json
import platform
import tomllib
from pathlib import Path

import jax
import numpy as np
import pytest

import nashseek as ns
from nashseek import cli
from nashseek.experiments import config
from nashseek.laws import LAWS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
#: The tests that read the examples' runs (the ``examples`` fixture runs every example through
#: the command line: about half of this file's time). In the fast tier every example file is
#: validated (test_every_example_file_is_valid) and the command line runs a batched sweep of
#: the cournot-sweep structure (test_a_failed_run_is_recorded_and_the_others_kept) and a
#: sequential one (test_a_sequential_sweep_runs_in_product_order), writing their files.
RUNS_THE_EXAMPLES = pytest.mark.slow
RUN_KEYS = {"index", "params", "final_x", "final_v", "x_error", "v_norm", "converged", "status"}


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["run", *map(str, argv)])
    return rc, out.getvalue(), err.getvalue()


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def examples(tmp_path_factory) -> dict[str, tuple[int, Path, str]]:
    """Every example in examples/, run once through the command line."""
    done = {}
    for path in EXAMPLES:
        out = tmp_path_factory.mktemp("examples") / path.stem
        rc, stdout, stderr = run_cli(path, "--out", out)
        assert stderr == ""
        done[path.stem] = (rc, out, stdout)
    return done


def test_the_examples_exist():
    assert {p.stem for p in EXAMPLES} >= {"paper", "cournot-sweep", "custom-game", "custom-law"}


@RUNS_THE_EXAMPLES
@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_runs_and_writes_its_files(examples, path):
    rc, out, stdout = examples[path.stem]
    assert rc == 0, stdout
    summary = json.loads((out / "summary.json").read_text())
    assert {"experiment", "nash_equilibrium", "runs", "wall_s"} <= set(summary)
    experiment = config.load(path)
    assert summary["experiment"] == experiment.to_dict(mode="json")
    assert isinstance(summary["wall_s"], float) and summary["wall_s"] > 0
    provenance = summary["provenance"]
    assert provenance["nashseek"] == ns.__version__ and provenance["jax"] == jax.__version__
    assert provenance["python"] == platform.python_version()
    created = datetime.datetime.fromisoformat(provenance["created"])
    assert created.tzinfo is not None
    assert abs((datetime.datetime.now(datetime.UTC) - created).total_seconds()) < 3600
    written = (out / "config.toml").read_bytes()
    assert provenance["config_sha256"] == hashlib.sha256(written).hexdigest()
    x_star = summary["nash_equilibrium"]
    assert isinstance(x_star, list) and all(isinstance(v, float) for v in x_star)
    assert len(summary["runs"]) == experiment.n_runs
    for i, entry in enumerate(summary["runs"]):
        assert RUN_KEYS <= set(entry)
        assert entry["index"] == i and entry["status"] == "ok"
        assert set(entry["params"]) == set(experiment.sweep)
        assert len(entry["final_x"]) == len(entry["final_v"]) == len(x_star)
        err = np.linalg.norm(np.subtract(entry["final_x"], x_star))
        assert entry["x_error"] == pytest.approx(err, rel=1e-12)
        assert entry["v_norm"] == pytest.approx(np.linalg.norm(entry["final_v"]), rel=1e-12)
        assert isinstance(entry["converged"], bool)
        header, data = read_csv(out / f"run-{i:03d}.csv")
        n = len(x_star)
        assert header == ["t"] + [f"x{c}" for c in range(1, n + 1)] + [
            f"v{c}" for c in range(1, n + 1)
        ]
        assert data.shape == (experiment.run.samples, 1 + 2 * n)
        assert data[0, 0] == 0.0 and data[-1, 0] == experiment.run.t1
        np.testing.assert_array_equal(data[-1, 1 : n + 1], entry["final_x"])
    for ext in ("png", "pdf"):
        assert (out / f"distance.{ext}").stat().st_size > 1000
    assert not list(out.parent.glob(".*partial*"))


@pytest.mark.parametrize("path", sorted((ROOT / "examples").rglob("*.toml")), ids=lambda p: p.stem)
def test_every_example_file_is_valid(path):
    # the examples too large to run here (examples/mpi) are at least checked
    experiment = config.load(path)
    assert experiment.run.t1 > 0
    if "mpi" in path.parts:
        assert experiment.run.sample_period is not None  # --runtime mpi needs it


@RUNS_THE_EXAMPLES
@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_config_toml_round_trips(examples, path):
    _, out, _ = examples[path.stem]
    resolved = config.load(out / "config.toml")
    assert resolved == config.load(path)
    assert config.loads(resolved.to_toml(), base_dir=out) == resolved
    # every default is written out
    written = tomllib.loads((out / "config.toml").read_text())
    if resolved.law.name is not None:
        names = LAWS[resolved.law.name].gain_names
    else:  # a factory's law: the gains of the law it built
        names = config.plan_for(resolved).points[0].law.gains()
    assert set(written["law"]["gains"]) == set(names)
    assert {"t1", "v0", "samples", "solver", "tolerance"} <= set(written["run"])


@RUNS_THE_EXAMPLES
def test_the_paper_example_is_the_papers(examples):
    text = tomllib.loads((ROOT / "examples" / "paper.toml").read_text())
    assert text["game"]["factory"] == "nashseek.games:connectivity_game"
    assert text["run"]["x0"] == list(ns.games.PAPER_X0) and text["run"]["t1"] == 10
    assert text["law"]["name"] == "distributed_filter" and "gains" not in text["law"]
    summary = json.loads((examples["paper"][1] / "summary.json").read_text())
    assert summary["runs"][0]["converged"]


@RUNS_THE_EXAMPLES
def test_custom_game_records_where_its_module_is(examples):
    _, out, _ = examples["custom-game"]
    written = tomllib.loads((out / "config.toml").read_text())
    assert Path(written["game"]["path"]) == ROOT / "examples"
    assert "path" not in tomllib.loads((examples["paper"][1] / "config.toml").read_text())["game"]


@RUNS_THE_EXAMPLES
def test_the_custom_law_is_the_papers_observer_placed_by_its_poles(examples):
    _, out, _ = examples["custom-law"]
    spec = tomllib.loads((ROOT / "examples" / "custom-law.toml").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["law"] == "pole_observer" and summary["mode"] == "batch"
    game = ns.games.Cournot(**spec["game"]["args"])
    k1, p1 = spec["law"]["args"]["k1"], spec["law"]["gains"]["p1"]
    for i, p2 in enumerate(spec["sweep"]["law.gains.p2"]):
        # the observer (d3) with its error poles at -p1 and -p2: k2 = p1 + p2, k3 = p1 p2
        law = ns.observer_based(k1=k1, k2=p1 + p2, k3=p1 * p2)
        one = ns.simulate(game, law, spec["run"]["x0"], spec["run"]["t1"], n_points=161)
        _, data = read_csv(out / f"run-{i:03d}.csv")
        np.testing.assert_allclose(data[:, 1 : 1 + game.n], one.x, rtol=0, atol=1e-6)
        assert summary["runs"][i]["converged"]
    written = tomllib.loads((out / "config.toml").read_text())
    assert Path(written["law"]["path"]) == ROOT / "examples"
    assert written["law"]["gains"] == {"k1": k1, "p1": p1, "p2": 7.2}  # make's default p2


@RUNS_THE_EXAMPLES
def test_a_batched_sweep_equals_the_runs_one_by_one(examples):
    _, out, _ = examples["cournot-sweep"]
    spec = tomllib.loads((ROOT / "examples" / "cournot-sweep.toml").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "batch"
    game = ns.games.Cournot(**spec["game"]["args"])
    ((key, values),) = spec["sweep"].items()
    assert key.startswith("law.gains.")
    for i, value in enumerate(values):
        gains = {**spec["law"]["gains"], key.removeprefix("law.gains."): value}
        law = LAWS[spec["law"]["name"]].default(**gains)
        one = ns.simulate(
            game,
            law,
            np.zeros(game.n),
            spec["run"]["t1"],
            graph=ns.Graph.ring(game.n),
            n_points=spec["run"]["samples"],
        )
        entry = summary["runs"][i]
        assert entry["params"] == {key: value}
        np.testing.assert_allclose(entry["final_x"], one.final_x, rtol=0, atol=1e-12)
        _, data = read_csv(out / f"run-{i:03d}.csv")
        np.testing.assert_allclose(data[:, 1 : 1 + game.n], one.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(data[:, 1 + game.n :], one.v, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_a_failed_run_is_recorded_and_the_others_kept(tmp_path):
    # the structure of examples/cournot-sweep.toml, so the compiled batch is reused; k3 =
    # 0.01 grows at the rate 0.16 (spectral abscissa) and diverges near t = 90, within t1
    text = (ROOT / "examples" / "cournot-sweep.toml").read_text()
    text = text.replace("t1 = 8.0", "t1 = 150.0").replace("[50.0,", "[0.01,")
    (tmp_path / "unstable.toml").write_text(text)
    out = tmp_path / "out"
    rc, stdout, _ = run_cli(tmp_path / "unstable.toml", "--out", out, "--dpi", "10")
    assert rc == 1 and "1 of 3 runs failed: [0]" in stdout
    summary = json.loads((out / "summary.json").read_text())
    first, *rest = summary["runs"]
    assert "diverged" in first["status"] and first["final_x"] is None
    assert first["x_error"] is None and first["converged"] is False
    assert not (out / "run-000.csv").exists()
    assert all(r["status"] == "ok" and r["converged"] for r in rest)
    assert (out / "run-001.csv").exists() and (out / "distance.png").exists()


SEQUENTIAL = """
[game]
factory = "nashseek.games:Cournot"
args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0], d = [0.4, 0.5, 0.3] }

[law]
name = "observer"

[run]
t1 = 2.0
samples = 21
saturation = { bound = 3.0, kind = "tanh" }

[sweep]
"run.x0" = [[0.0, 0.0, 0.0], [1.0, -1.0, 0.5]]
"run.saturation.bound" = [1.0, 5.0]
"""


def test_a_sequential_sweep_runs_in_product_order(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "seq.toml").write_text(SEQUENTIAL)
    rc, stdout, _ = run_cli("seq.toml", "--dpi", "10")  # default output directory
    assert rc == 0, stdout
    out = tmp_path / "nashseek-run-seq"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "sequential"
    x0s = [[0.0, 0.0, 0.0], [1.0, -1.0, 0.5]]
    expected = [(x0, bound) for x0 in x0s for bound in (1.0, 5.0)]  # the last key fastest
    game = ns.games.Cournot(20.0, 2.0, [1.0, 1.5, 2.0], [0.4, 0.5, 0.3])
    for i, (x0, bound) in enumerate(expected):
        entry = summary["runs"][i]
        assert entry["params"] == {"run.x0": x0, "run.saturation.bound": bound}
        one = ns.simulate(
            game,
            LAWS["observer"].default(),
            x0,
            2.0,
            n_points=21,
            actuator=ns.saturation(bound, "tanh"),
        )
        np.testing.assert_allclose(entry["final_x"], one.final_x, rtol=0, atol=1e-12)
        header, data = read_csv(out / f"run-{i:03d}.csv")
        assert header == list(one.columns())
        np.testing.assert_allclose(
            data, np.column_stack(list(one.columns().values())), rtol=0, atol=1e-12
        )
    resolved = config.load(out / "config.toml")
    assert resolved == config.load(tmp_path / "seq.toml")
    assert resolved.run.x0 is None  # swept, so not in [run]


BASE = """
[game]
factory = "nashseek.games:Cournot"
args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0, 2.5, 3.0], d = [0.4, 0.5, 0.3, 0.6, 0.5] }

[graph]
kind = "ring"

[law]
name = "distributed_filter"

[run]
t1 = 1.0
x0 = "zeros"
samples = 11
"""


def edit(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


BAD = {
    "unknown key": (edit("t1 = 1.0", "t1 = 1.0\nt2 = 3.0"), "run.t2: unknown key"),
    "unknown table": (BASE + "\n[runs]\nt1 = 2\n", "runs: unknown key"),
    "wrong type": (edit("t1 = 1.0", 't1 = "ten"'), "run.t1: expected a number, got 'ten'"),
    "negative": (edit("t1 = 1.0", "t1 = -1.0"), "run.t1: expected a number > 0"),
    "table expected": (
        'law = "observer"\n' + edit('[law]\nname = "distributed_filter"', ""),
        "law: expected a table, got 'observer'",
    ),
    "missing t1": (edit("t1 = 1.0\n", ""), "run.t1: required key is missing"),
    "unknown law": (edit('name = "distributed_filter"', 'name = "gradient_play"'), "law.name"),
    "unknown gain": (
        edit('name = "distributed_filter"', 'name = "distributed_filter"\ngains = { k9 = 1.0 }'),
        "law.gains.k9",
    ),
    "bad gain": (
        edit('name = "distributed_filter"', 'name = "distributed_filter"\ngains = { k1 = 0 }'),
        "law.gains.k1: expected a number > 0",
    ),
    "no graph": (edit('[graph]\nkind = "ring"\n', ""), "graph: the distributed_filter law"),
    "graph too small": (edit('kind = "ring"', "edges = [[0, 1], [1, 7]]"), "graph.edges"),
    "graph kind": (edit('kind = "ring"', 'kind = "hexagon"'), "graph.kind: expected one of"),
    "graph not a pair": (
        edit('kind = "ring"', "edges = [[0, 1], [0, 1, 2]]"),
        "graph.edges[1]: expected a pair [i, j]",
    ),
    "no regular graph": (
        edit('kind = "ring"', 'kind = "random_regular"\ndegree = 3'),
        "graph.degree",
    ),
    "disconnected": (
        edit('kind = "ring"', "edges = [[0, 1], [2, 3], [3, 4]]"),
        "graph: graph is disconnected",
    ),
    "x0 length": (edit('x0 = "zeros"', "x0 = [1.0, 2.0, 3.0]"), "run.x0: expected 5 numbers"),
    "x0 type": (edit('x0 = "zeros"', 'x0 = "ones"'), "run.x0: expected a list of numbers"),
    "solver": (edit("samples = 11", 'samples = 11\nsolver = "euler"'), "run.solver"),
    "noise and solver": (
        edit("samples = 11", 'samples = 11\nsolver = "tsit5"\nnoise = { sigma_x = 0.1 }'),
        "run.solver",
    ),
    "noise key": (
        edit("samples = 11", "samples = 11\nnoise = { sigma = 0.1 }"),
        "run.noise.sigma: unknown key",
    ),
    "no module": (edit('"nashseek.games:Cournot"', '"nosuchmodule:f"'), "game.factory"),
    "bad factory": (edit('"nashseek.games:Cournot"', '"Cournot"'), "game.factory"),
    "no attribute": (
        edit('"nashseek.games:Cournot"', '"nashseek.games:Bertrand"'),
        "game.factory",
    ),
    "not callable": (
        edit('"nashseek.games:Cournot"', '"nashseek.games:PAPER_X0"'),
        "game.factory: 'nashseek.games:PAPER_X0' is not callable",
    ),
    "not a game": (  # (builtins is trusted by the file: a factory runs as code)
        edit('"nashseek.games:Cournot"', '"builtins:dict"')
        + '\n[trust]\nfactories = ["builtins"]\n',
        "game.factory: builtins:dict returned a dict, not a nashseek game",
    ),
    "bad args": (edit("a = 20.0,", "e = 1.0, a = 20.0,"), "game.args"),
    "syntax": (edit("t1 = 1.0", "t1 = = 1.0"), "invalid TOML"),
    "sweep key": (BASE + '\n[sweep]\n"law.gains.k9" = [1.0, 2.0]\n', 'sweep."law.gains.k9"'),
    "sweep table": (BASE + '\n[sweep]\n"run.speed" = [1.0, 2.0]\n', 'sweep."run.speed"'),
    "sweep empty": (BASE + '\n[sweep]\n"law.gains.k3" = []\n', 'sweep."law.gains.k3"'),
    "sweep not a list": (BASE + '\n[sweep]\n"law.gains.k3" = 5.0\n', 'sweep."law.gains.k3"'),
    "sweep value": (
        BASE + '\n[sweep]\n"law.gains.k3" = [50.0, -1.0]\n',
        "law.gains.k3 (sweep run 1: law.gains.k3 = -1.0): expected a number > 0",
    ),
    "sweep shape": (
        BASE + '\n[sweep]\n"run.x0" = [[0, 0, 0, 0, 0], [1, 2]]\n',
        "run.x0 (sweep run 1",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_file_is_one_line_and_writes_nothing(tmp_path, case):
    text, expected = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    rc, stdout, stderr = run_cli(path, "--out", out)
    assert rc == 2
    assert stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert stderr.startswith(f"nashseek: error: {path}: "), stderr
    assert expected in stderr, stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
    assert stdout == ""


def test_syntax_errors_give_the_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BAD["syntax"][0])
    with pytest.raises(ns.errors.InputError, match=r"line \d+"):
        config.load(path)


def test_a_missing_file(tmp_path):
    out = tmp_path / "out"
    rc, _, stderr = run_cli(tmp_path / "nope.toml", "--out", out)
    assert rc == 2 and stderr.strip().endswith("nope.toml: no such file")
    assert not out.exists()


def test_the_schema_rejects_unknown_keys_everywhere():
    for table in ("game", "law", "run", "graph"):
        assert config.Experiment.model_fields[table].annotation is not None
    for model in (
        config.Experiment,
        config.GameConfig,
        config.GraphConfig,
        config.LawConfig,
        config.RunConfig,
        config.NoiseConfig,
        config.SaturationConfig,
    ):
        assert model.model_config["extra"] == "forbid"


def test_the_defaults_fill_in_and_round_trip():
    exp = config.loads(BASE)
    assert exp.law.gains == dict(LAWS["distributed_filter"].default_gains)
    assert exp.run.samples == 11 and exp.run.v0 == "zeros" and exp.run.solver == "tsit5"
    assert not exp.batched and exp.n_runs == 1
    assert config.loads(exp.to_toml()) == exp
    swept = config.loads(
        BASE + '\n[sweep]\n"law.gains.k3" = [50.0, 100.0]\n"run.x0" = '
        "[[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n"
    )
    assert swept.batched and swept.n_runs == 4
    assert swept.law.gains["k3"] == 200.0  # the base value; the sweep overrides it
    assert config.loads(swept.to_toml()) == swept


def test_a_noisy_run_needs_no_solver():
    exp = config.loads(edit("samples = 11", "samples = 11\nnoise = { sigma_x = 0.01, seed = 3 }"))
    assert exp.run.solver is None and exp.run.noise.seed == 3 and exp.run.noise.tau == 0.01
    assert config.loads(exp.to_toml()) == exp
