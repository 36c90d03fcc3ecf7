"""Fuzzing the public boundary with Hypothesis.

For every public function and CLI flag, bad and edge-case arguments are
generated one at a time, the others valid. The invariants:

- only ``nashseek.errors`` exceptions escape;
- an :class:`~nashseek.errors.InputError` names the argument at fault;
- nothing bad is accepted silently.

The default profile (tests/conftest.py) runs 15 derandomized examples per case,
about a thousand in all; ``pytest tests/test_fuzz.py --hypothesis-profile=hunt``
searches with 200 random ones each.
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import _cases
import nashseek as ns
from nashseek import cli
from nashseek.errors import InputError, NashseekError

PAPER = _cases.game("paper")
LAW = _cases.make_law("observer")
X0 = _cases.x0("paper")
RING = _cases.graph("ring", 5)

# -- strategies of bad values -------------------------------------------------
junk = st.one_of(
    st.none(),
    st.text(max_size=4),
    st.booleans(),
    st.complex_numbers(allow_nan=False, allow_infinity=False).filter(lambda z: z.imag != 0),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.just(object()),
)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
#: junk for arguments whose default is None (so None itself is valid)
junk_not_none = junk.filter(lambda v: v is not None)


def bad_positive():
    return st.one_of(junk, non_finite, st.floats(max_value=0.0, allow_nan=False), st.lists(
        st.floats(0.1, 1.0), min_size=2, max_size=3))  # fmt: skip


def bad_gain():
    """Bad gains for a law's constructor (arrays of gains are valid there: a batch)."""
    return st.one_of(junk, non_finite, st.floats(max_value=0.0, allow_nan=False))


def bad_real():
    return st.one_of(junk, non_finite)


def bad_int(minimum):
    return st.one_of(
        junk,
        st.integers(max_value=minimum - 1),
        st.floats(allow_nan=True),
    )


def bad_vector(n):
    return st.one_of(
        junk,
        st.lists(st.floats(-1, 1), max_size=n + 2).filter(lambda v: len(v) != n),
        st.lists(st.floats(-1, 1), min_size=n, max_size=n).map(lambda v: [math.nan] + v[1:]),
        st.lists(st.text(max_size=2), min_size=n, max_size=n),
        st.just([[0.0] * n]),
        st.just(np.full(n, 1j)),
    )


def bad_choice(choices):
    return st.one_of(junk, st.text(max_size=6).filter(lambda s: s not in choices), st.integers())


def bad_range():
    return st.one_of(
        junk_not_none,
        st.tuples(st.floats(0.1, 10)),
        st.tuples(st.floats(1.0, 10), st.floats(0.01, 0.9)),  # high < low
        st.tuples(st.floats(max_value=0.0, allow_nan=False), st.floats(1.0, 10)),
        st.tuples(non_finite, st.floats(1.0, 10)),
    )


def bad_mapping():
    return st.one_of(
        st.text(max_size=3), st.integers(), st.lists(st.integers(), max_size=2), st.booleans()
    )


# -- the public functions, each with valid arguments and bad ones per argument --
TARGETS = {
    "simulate": (
        lambda **kw: ns.simulate(
            **{"game": PAPER, "strategy": LAW, "x0": X0, "t1": 1.0, "n_points": 3, **kw}
        ),  # fmt: skip
        {
            "x0": bad_vector(10),
            "v0": bad_vector(10).filter(lambda v: v is not None),
            "t1": bad_real(),
            "t0": bad_real(),
            "ts": st.one_of(
                junk_not_none,
                st.just([]),
                st.just([0.5, 0.2]),  # decreasing
                st.just([0.0, 2.0]),  # beyond t1 = 1
                st.just([[0.0, 0.5]]),
                st.lists(st.text(max_size=2), min_size=1, max_size=3),
                st.just([0.0, math.nan]),
            ),
            "n_points": bad_int(2),
            "rtol": bad_positive(),
            "atol": bad_positive(),
            "max_steps": bad_int(1),
            "divergence_bound": bad_positive(),
            "coordinates": bad_choice(("state", "errors")),
            "init": st.one_of(bad_mapping(), st.just({"nope": 1.0}), st.just({"xbar": [1.0]})),
            "solver": bad_choice(sorted(ns.edge.simulate.SOLVERS)).filter(lambda v: v is not None),
            "progress": st.one_of(st.text(max_size=2), st.integers(2, 5)),
            "graph": st.one_of(st.text(max_size=2), st.integers(), st.just(nx.path_graph(5))),
            "measurement": junk_not_none,
            "actuator": junk_not_none,
        },
    ),
    "nash_equilibrium": (
        lambda **kw: ns.nash_equilibrium(**{"game": PAPER, **kw}),
        {
            "x0": bad_vector(10).filter(lambda v: v is not None),
            "tol": bad_positive(),
            "max_iter": bad_int(1),
            "xtol": bad_positive(),
        },
    ),
    "Graph.from_edges": (
        lambda **kw: ns.Graph.from_edges(**{"n_players": 3, "edges": [(0, 1)], **kw}),
        {
            "n_players": bad_int(1),
            "edges": st.one_of(
                junk, st.just([(0, 1.5)]), st.just([(0, 3)]), st.just([(1, 1)]), st.just([(0,)])
            ),
        },
    ),
    "Graph.from_adjacency": (
        lambda **kw: ns.Graph.from_adjacency(**kw),
        {
            "adjacency": st.one_of(
                junk,
                st.just([[0, 1], [2, 0]]),
                st.just([[0, -1], [-1, 0]]),
                st.just([[1, 0], [0, 0]]),
                st.just([[0, np.nan], [np.nan, 0]]),
                st.just(np.zeros((0, 0))),
            )
        },
    ),
    "Graph.ring": (lambda **kw: ns.Graph.ring(**kw), {"n_players": bad_int(3)}),
    "Graph.random_connected": (
        lambda **kw: ns.Graph.random_connected(**{"n_players": 4, "p": 0.5, "seed": 0, **kw}),
        {
            "n_players": bad_int(1),
            "p": st.one_of(bad_positive(), st.floats(1.01, 9)),
            "seed": bad_int(0),
        },  # fmt: skip
    ),
    "QuadraticGame": (
        lambda **kw: ns.QuadraticGame(**{"A": np.eye(2), "c": [0.0, 1.0], **kw}),
        {
            "A": st.one_of(
                junk, st.just([[1.0, 2.0]]), st.just([[np.inf, 0], [0, 1]]), st.just([])
            ),  # fmt: skip
            "c": bad_vector(2),
            "dims": st.one_of(st.just([1]), st.just([0, 2]), st.just(2), st.just(["a", "b"])),
        },
    ),
    "Game": (
        lambda **kw: ns.Game(**{"costs": [lambda x: (x[0] - 1) ** 2], "dims": [1], **kw}),
        {
            "costs": st.one_of(junk, st.just([]), st.just([1.0]), st.just([lambda x: x])),
            "dims": st.one_of(st.just([2, 1]), st.just([0]), st.just(1), st.just(["a"])),
        },
    ),
    "stability_map": (
        lambda **kw: ns.analysis.stability_map(**{"game": PAPER, "kind": "filter", "n": 2, **kw}),
        {
            "kind": bad_choice(sorted(ns.laws.LAWS)),
            "x_range": bad_range(),
            "y_range": bad_range(),
            "n": bad_int(2),
            "x": st.one_of(
                st.text(max_size=3).filter(lambda s: s not in ("k1", "k2")), st.integers()
            ),  # fmt: skip
            "gains": st.one_of(bad_mapping(), st.just({"k9": 1.0}), st.just({"k1": -1.0})),
            "tied": st.one_of(bad_mapping(), st.just({"k2": ("k1", -1.0)})),
        },
    ),
    "tune": (
        lambda **kw: ns.analysis.tune(
            **{"game": PAPER, "kind": "filter", "maxiter": 1, "popsize": 1, **kw}
        ),  # fmt: skip
        {
            "bounds": st.one_of(bad_mapping(), st.just({"k1": 5}), st.just({"k1": (5, 1)})),
            "seed": bad_int(0),
            "maxiter": bad_int(1),
            "popsize": bad_int(1),
            "start": st.one_of(bad_mapping(), st.just({"k7": 1.0})),
        },
    ),
    "game_constants": (
        lambda **kw: ns.analysis.game_constants(**{"game": PAPER, **kw}),
        {
            "n_samples": bad_int(1),
            "n_refine": bad_int(0),
            "seed": bad_int(0),
            "box": st.one_of(junk_not_none, st.just((1.0, -1.0)), st.just((0.0, math.nan))),
        },
    ),
    "theorem_gains": (
        lambda **kw: ns.analysis.theorem_gains(**{"game": PAPER, "kind": "observer", **kw}),
        {
            "margin": st.one_of(bad_real(), st.floats(-5, 1.0)),
            "observer_gains": st.one_of(junk, st.just((1.0,)), st.just((1.0, -2.0))),
        },
    ),
    "eigenvalues": (
        lambda **kw: ns.analysis.eigenvalues(**{"game": PAPER, "strategy": LAW, **kw}),
        {
            "method": bad_choice(("auto", "structured", "dense", "arnoldi")),
            "dense_limit": bad_int(1),
            "k": bad_int(1),
        },
    ),
    "random_quadratic_game": (
        lambda **kw: ns.games.random_quadratic_game(**{"dims": [1, 1], "seed": 0, **kw}),
        {
            "dims": st.one_of(st.just([]), st.just([0]), st.just(3), st.just(["x"])),
            "seed": bad_int(0),
            "monotonicity": bad_positive(),
            "coupling": st.one_of(bad_real(), st.floats(max_value=-0.1)),
        },
    ),
    "simulate_batch": (
        lambda **kw: ns.simulate_batch(
            **{
                "game": PAPER,
                "strategy": LAW,
                "x0s": np.zeros((2, 10)),
                "t1": 0.5,
                "n_points": 3,
                "progress": False,
                **kw,
            }
        ),  # fmt: skip
        {
            "x0s": st.one_of(
                junk,
                st.just(np.zeros((2, 9))),
                st.just(np.zeros((2, 3, 10))),
                st.just(np.full((2, 10), np.nan)),
                st.just(np.zeros((0, 10))),
            ),  # fmt: skip
            "t1": bad_real(),
            "gains": st.one_of(
                bad_mapping(),
                st.just({"k9": [1.0, 2.0]}),
                st.just({"k1": [1.0, -2.0]}),
                st.just({"k1": [1.0, 2.0, 3.0]}),
                st.just({"k1": [[1.0]]}),
            ),  # fmt: skip
            "chunk_size": bad_int(1).filter(lambda v: v is not None),
            # the one save vocabulary (None is the default)
            "save": bad_choice(ns.core.options.SAVE_NAMES).filter(lambda v: v is not None),
            "stepping": bad_choice(("independent", "shared")),
            "rtol": bad_positive(),
            "seeds": st.one_of(st.text(min_size=1, max_size=2), st.just([-1, 2])),
        },
    ),
    "closed_loop": (
        lambda **kw: ns.closed_loop(**{"game": PAPER, "strategy": LAW, **kw}),
        {
            "game": junk,
            "strategy": junk,
            "measurement": junk_not_none,
            "graph": st.one_of(st.text(max_size=2), st.integers(), st.just(nx.path_graph(5))),
            "actuator": st.one_of(junk_not_none, st.just(ns.saturation(np.ones(10)))),
        },
    ),
    "observer_based": (
        lambda **kw: ns.observer_based(**{"k1": 4.0, "k2": 10.0, "k3": 20.0, **kw}),
        {"k1": bad_gain(), "k2": bad_gain(), "k3": bad_gain()},
    ),
    "distributed_filter_based": (
        lambda **kw: ns.distributed_filter_based(**{"k1": 4.0, "k2": 40.0, "k3": 200.0, **kw}),
        {"k1": bad_gain(), "k2": bad_gain(), "k3": bad_gain()},
    ),
    "with_gains": (
        lambda **kw: LAW.with_gains(**kw),
        {"k1": bad_gain(), "k9": st.floats(0.1, 2.0)},
    ),
    "Graph.from_networkx": (
        lambda **kw: ns.Graph.from_networkx(**{"graph": nx.cycle_graph(4), **kw}),
        {
            "graph": st.one_of(junk, st.just(nx.DiGraph([(0, 1)])), st.just(nx.Graph())),
            "weight": st.one_of(st.integers(), st.just("cost"), st.just([1])),
        },
    ),
    "Graph.path": (lambda **kw: ns.Graph.path(**kw), {"n_players": bad_int(2)}),
    "Graph.star": (lambda **kw: ns.Graph.star(**kw), {"n_players": bad_int(2)}),
    "Graph.complete": (lambda **kw: ns.Graph.complete(**kw), {"n_players": bad_int(2)}),
    "saturation": (
        lambda **kw: ns.saturation(**{"bound": 1.0, **kw}),
        {"bound": bad_gain(), "kind": bad_choice(("clip", "tanh"))},
    ),
    "MeasurementNoise": (
        lambda **kw: ns.MeasurementNoise(**{"sigma_x": 0.1, **kw}),
        {
            "sigma_x": st.one_of(junk, non_finite, st.floats(max_value=-1e-3)),
            "sigma_v": st.one_of(junk, non_finite, st.floats(max_value=-1e-3)),
            "tau": bad_positive(),
            "kind": bad_choice(("auto", "white", "coloured")),
        },
    ),
    "GraphSchedule.periodic": (
        lambda **kw: ns.GraphSchedule.periodic(**{"graphs": [RING, RING], "dwell": 0.1, **kw}),
        {
            "graphs": st.one_of(
                junk, st.just([]), st.just([RING, ns.Graph.ring(4)]), st.just([RING, "ring"])
            ),  # fmt: skip
            "dwell": bad_positive(),
        },
    ),
    "GraphSchedule.random": (
        lambda **kw: ns.GraphSchedule.random(
            **{"graphs": [RING, RING], "min_dwell": 0.1, "max_dwell": 0.2, "seed": 0, **kw}
        ),  # fmt: skip
        {
            "min_dwell": bad_positive(),
            "max_dwell": st.one_of(bad_positive(), st.floats(0.001, 0.09)),  # below min_dwell
            "seed": bad_int(0),
        },
    ),
    "Cournot.random": (
        lambda **kw: ns.games.Cournot.random(**{"n_players": 4, "seed": 0, **kw}),
        {"n_players": bad_int(1), "seed": bad_int(0), "a": bad_real()},
    ),
    "max_sample_period": (
        lambda **kw: ns.analysis.max_sample_period(**{"game": PAPER, "strategy": LAW, **kw}),
        {
            "shortest": bad_positive(),
            "longest": st.one_of(bad_positive(), st.floats(1e-6, 1e-5)),  # below shortest
            "rtol": bad_positive(),
            "at": bad_vector(10).filter(lambda v: v is not None),
        },
    ),
    "is_stable": (
        lambda **kw: ns.analysis.is_stable(**{"game": PAPER, "strategy": LAW, **kw}),
        {"tol": st.one_of(bad_real(), st.floats(max_value=-1e-3)), "graph": junk_not_none},
    ),
    "linearize": (
        lambda **kw: ns.analysis.linearize(**{"game": PAPER, "strategy": LAW, **kw}),
        {"at": bad_vector(10).filter(lambda v: v is not None), "strategy": junk},
    ),
}

CASES = [(name, arg) for name, (_, args) in TARGETS.items() for arg in args]


@pytest.mark.parametrize("target, arg", CASES, ids=[f"{t}-{a}" for t, a in CASES])
@given(data=st.data())
def test_bad_argument_gives_a_named_nashseek_error(target, arg, data):
    call, strategies = TARGETS[target]
    value = data.draw(strategies[arg], label=arg)
    try:
        call(**{arg: value})
    except NashseekError as err:
        if isinstance(err, InputError):
            assert arg in str(err), f"{target}({arg}={value!r}): message does not name it: {err}"
    else:
        pytest.fail(f"{target} accepted {arg}={value!r}")


# -- the command line ---------------------------------------------------------
FLAGS = {
    # (argparse itself reads "--t1=--" as no value at all, so "--" is left out)
    "--t1": st.one_of(
        st.sampled_from(["-1", "0", "nan", "inf", "x", "1e999"]),
        st.text(alphabet="abc-", min_size=1, max_size=3).filter(lambda s: s != "--"),
    ),  # fmt: skip
    "--dpi": st.one_of(
        st.integers(max_value=cli.MIN_DPI - 1).map(str),  # (matplotlib cannot save below)
        st.integers(min_value=cli.MAX_DPI + 1).map(str),
        st.sampled_from(["1.5", "x", ""]),
    ),
    "--graph": st.text(max_size=5).filter(lambda s: s not in cli.GRAPHS),
    "--out": st.sampled_from([__file__, "/proc/nashseek-test/x", ""]),
    "--seed": st.one_of(st.integers(max_value=-1).map(str), st.sampled_from(["x", "1.5"])),
    "--map-points": st.one_of(
        st.integers(max_value=1).map(str),
        st.integers(min_value=cli.MAX_MAP_POINTS + 1).map(str),
        st.sampled_from(["x", "2.5"]),
    ),
    "--scheduler-timeout": st.sampled_from(["0", "-1", "nan", "x"]),
    "--mpi-timeout": st.sampled_from(["0", "-1", "inf", "x", "0.5"]),
    "--max-runs": st.one_of(st.integers(max_value=0).map(str), st.sampled_from(["x", "1.5"])),
    "--runtime": st.text(max_size=5).filter(lambda s: s not in ("process", "mpi")),
}
EXAMPLE = str(Path(__file__).resolve().parents[1] / "examples" / "paper.toml")
#: each command, the arguments it needs, and the flags fuzzed on it
COMMANDS = {
    "reproduce": ([], ["--t1", "--dpi", "--graph", "--out"]),
    "analyze": ([], ["--t1", "--dpi", "--graph", "--out", "--seed", "--map-points"]),
    "bench": ([], ["--out"]),
    "study": (["sampling"], ["--out", "--dpi"]),
    "run": (
        [EXAMPLE],
        ["--out", "--dpi", "--scheduler-timeout", "--mpi-timeout", "--runtime", "--max-runs"],
    ),
}
CLI_CASES = [(command, flag) for command, (_, flags) in COMMANDS.items() for flag in flags]


@pytest.mark.parametrize("command, flag", CLI_CASES, ids=[f"{c}{f}" for c, f in CLI_CASES])
@given(data=st.data())
def test_bad_flag_is_one_line_and_exit_2(command, flag, data):
    value = data.draw(FLAGS[flag], label=flag)

    def fail(*args, **kwargs):
        raise AssertionError("computation started before the arguments were checked")

    with pytest.MonkeyPatch.context() as mp:
        for module in (ns.experiments.paper, ns.experiments.analyze, ns.experiments.bench,
                       ns.experiments.studies, ns.experiments.config):  # fmt: skip
            mp.setattr(module, "run", fail)
        stderr = io.StringIO()
        with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(stderr):
            cli.main([command, *COMMANDS[command][0], f"{flag}={value}"])
    assert info.value.code == 2
    err = stderr.getvalue().strip()
    assert len(err.splitlines()) == 1, err
    assert flag in err and "Traceback" not in err


# -- valid but extreme numbers: a finite answer or a nashseek error -----------
log_gain = st.floats(-6.0, 300.0).map(lambda e: 10.0**e)


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", sorted(ns.laws.LAWS))
@given(data=st.data())
def test_extreme_gains_give_a_finite_abscissa_or_an_error(kind, data):
    spec = ns.laws.LAWS[kind]
    gains = {name: data.draw(log_gain, label=name) for name in spec.gain_names}
    law = spec(**gains)
    graph = RING if spec.requires_graph else None
    try:
        alpha = ns.analysis.spectral_abscissa(PAPER, law, graph)
    except NashseekError:
        return
    assert math.isfinite(alpha)
    if spec.theorem is not None:
        check = ns.analysis.theorem_conditions(PAPER, law, graph)
        assert all(not math.isnan(b) for b in check.bounds.values())


def _char_polys(kind, gains, mu):
    """The centralized laws' characteristic polynomials per eigenvalue mu of H, written
    from the paper's equations: the plant with its velocity estimate, and the estimate's
    own error (which decouples)."""
    k1 = gains["k1"]
    plant = [1, k1, k1 * mu]  # x'' = -k1 (mu x + v)
    if kind == "velocity_feedback":
        return [plant]
    if kind == "observer":  # (d3): the error obeys e'' + k2 e' + k3 e = 0
        return [plant, [1, gains["k2"], gains["k3"]]]
    k2 = gains["k2"]  # (eq1)-(eq3): y = k2 (x - x_hat), x_hat' = k2 (x - x_hat)
    return [[1, k2, k1 * (k2 + mu), k1 * k2 * mu]]


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize("kind", ["velocity_feedback", "observer", "filter"])
@given(data=st.data())
def test_extreme_gains_of_a_centralized_law_give_the_true_abscissa_or_an_error(kind, data):
    import mpmath

    spec = ns.laws.LAWS[kind]
    gains = {name: data.draw(log_gain, label=name) for name in spec.gain_names}
    try:
        alpha = ns.analysis.spectral_abscissa(PAPER, spec(**gains))
    except NashseekError:
        return
    mus = np.linalg.eigvals(np.asarray(PAPER.jacobian(np.zeros(PAPER.n))))
    spread = max(abs(math.log10(g)) for g in gains.values())
    truth = -math.inf
    with mpmath.workdps(int(2.5 * spread) + 40):  # enough digits for the smallest roots
        for mu in mus:
            for poly in _char_polys(kind, gains, mpmath.mpc(mu)):
                a = [mpmath.mpmathify(c) for c in poly[1:]]
                m = len(a)
                companion = mpmath.matrix(m, m)
                for j in range(m):
                    companion[0, j] = -a[j]
                for j in range(1, m):
                    companion[j, j - 1] = 1
                roots = mpmath.eig(companion, left=False, right=False)
                truth = max(truth, max(float(mpmath.re(r)) for r in roots))
    assert alpha == pytest.approx(truth, rel=1e-6, abs=1e-9 * max(1.0, abs(truth)))
