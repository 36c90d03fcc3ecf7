"""Every law reaches the Nash equilibrium: x -> x*, v -> 0 (the goal (def) of the paper).

Games: the paper's example, a non-quadratic variant of it, two random strongly
monotone quadratic games (scalar and unequal vector actions). Graphs: ring,
path, complete, star and a random connected graph. The equilibria x* come from
independent linear solves / a hand-written Newton iteration (``_cases.x_star``).

Each case is checked on a trajectory of its closed loop. Where the suite simulates the
case anyway (:data:`SIMULATED`: the cached ``_cases.run`` that other test files read too,
and one case of each other game), that is nashseek's own run. Every other case compiles
a program of its own only here, so it is checked in two halves that together fail on
the same defects: nashseek's closed loop *is* the hand-written one (its vector field at
random states and its initial state equal the reference's, to rounding:
:func:`_check_loop_is_the_reference`), and the hand-written closed loop converges (its
trajectory computed without nashseek: exactly by the matrix exponential for a quadratic
game, by SciPy's DOP853 for the non-quadratic one). The integration itself is the same
program for every case and is checked, against the exact solution, on the simulated ones.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import _cases
import nashseek as ns
from nashseek.experiments.reference import ReferenceLaw

CASES = []
for _game in ("paper", "logcosh", "quad4", "quad132"):
    CASES += [(_game, k, None, None) for k in _cases.CENTRALIZED]
    _graphs = {
        "paper": _cases.GRAPH_NAMES,
        "logcosh": ("ring",),
        "quad4": ("ring", "random"),
        "quad132": ("ring",),
    }[_game]
    CASES += [(_game, k, gr, None) for k in _cases.DISTRIBUTED for gr in _graphs]
CASES += [(g, k, "ring", "measured") for g in ("paper", "quad132") for k in _cases.DISTRIBUTED]

QUADRATIC = ("paper", "quad4", "quad132")

#: The cases checked on nashseek's own run (``_cases.run``, cached for the session). The
#: paper's game under every law and graph is also read by test_estimators (the
#: distributed laws on every graph), test_simulate, test_solve and test_noise (the
#: default graphs), and quad132 under the observer by test_result, so in the suite these
#: runs cost this file nothing; one case of each other game runs end to end here as well
#: (the non-quadratic game and the scalar-action game, each under a distributed law).
SIMULATED = {c for c in CASES if c[0] == "paper" and c[3] is None} | {
    ("quad132", "observer", None, None),
    ("logcosh", "distributed_observer", "ring", None),
    ("quad4", "distributed_filter", "ring", None),
}


def case_id(case):
    return "-".join(str(c) for c in case if c is not None)


def hand_law(game_name, kind, graph_name, self_estimate):
    g = _cases.game(game_name)
    graph = None if graph_name is None else _cases.graph(graph_name, g.n_players)
    return ReferenceLaw(
        _cases.make_law(kind, self_estimate),
        _cases.player_gradients(game_name),
        _cases.ref_owner(g.dims),
        None if graph is None else graph.adjacency,
    )


def _loop(game_name, kind, graph_name, self_estimate):
    g = _cases.game(game_name)
    graph = None if graph_name is None else _cases.graph(graph_name, g.n_players)
    return ns.closed_loop(g, _cases.make_law(kind, self_estimate), graph)


@functools.cache  # (a failure is not cached: it raises again in the next test)
def _check_loop_is_the_reference(case):
    """nashseek's closed loop of ``case`` equals the hand-written one: the same initial
    state (x0, zero estimator states) and the same vector field at three random states,
    every component, to rounding (relative 1e-12)."""
    loop, hand = _loop(*case), hand_law(*case)
    x0 = _cases.x0(case[0])
    s0 = loop.initial_state(x0)
    mine = {"x": s0.x, "v": s0.v, **s0.velocity, **s0.gradient}
    assert sorted(mine) == sorted(hand.names), case
    want = hand.unpack(hand.initial(x0))
    for name in hand.names:
        np.testing.assert_array_equal(np.asarray(mine[name]), want[name], err_msg=name)
    rng = np.random.default_rng(0)
    for _ in range(3):
        d = {k: rng.normal(size=hand.shape(k)) for k in hand.names}
        s = loop.initial_state(d["x"], d["v"])._replace(
            velocity={k: jnp.asarray(d[k]) for k in s0.velocity},
            gradient={k: jnp.asarray(d[k]) for k in s0.gradient},
        )
        out = loop(0.0, s)  # eager: its small ops are compiled once for every case
        got = {"x": out.x, "v": out.v, **out.velocity, **out.gradient}
        expected = hand.rhs_dict(d)
        for name in hand.names:
            scale = max(1.0, float(np.max(np.abs(expected[name]))))
            np.testing.assert_allclose(
                np.asarray(got[name]), expected[name], rtol=0, atol=1e-12 * scale,
                err_msg=f"{case_id(case)}: d{name}/dt",
            )  # fmt: skip


def _exact_path(case, ts):
    """The hand-written affine closed loop of a quadratic game, s' = M s + f0, at the
    equally spaced times ``ts``: s(t) = s_eq + expm(M t)(s(0) - s_eq)."""
    hand = hand_law(*case)
    M, f0 = hand.matrix()
    s_eq = np.linalg.solve(M, -f0)
    step = scipy.linalg.expm(M * (ts[1] - ts[0]))
    s = hand.initial(_cases.x0(case[0])) - s_eq
    out = []
    for _ in ts:
        out.append(s + s_eq)
        s = step @ s
    return np.array(out)


def _reference_path(case):
    """``(t, x, v)`` of the hand-written closed loop (no nashseek), at the times of a
    ``_cases.run``: exact for a quadratic game, else DOP853 at rtol 1e-9 (the bounds below
    are 2e-3)."""
    hand = hand_law(*case)
    ts = np.linspace(0.0, _cases.T1, _cases.N_POINTS)
    if case[0] in QUADRATIC:
        ys = _exact_path(case, ts)
    else:
        sol = scipy.integrate.solve_ivp(
            hand.rhs, (0.0, _cases.T1), hand.initial(_cases.x0(case[0])), method="DOP853",
            t_eval=ts, rtol=1e-9, atol=1e-11,
        )  # fmt: skip
        assert sol.success, sol.message
        ys = sol.y.T
    parts = [hand.unpack(y) for y in ys]
    return ts, np.array([p["x"] for p in parts]), np.array([p["v"] for p in parts])


def _path(case):
    """``(t, x, v, ‖x - x*‖)``: nashseek's run of a SIMULATED case, else (after checking
    that nashseek's loop is the hand-written one) the hand-written loop's own trajectory."""
    x_star = _cases.x_star(case[0])
    if case in SIMULATED:
        res = _cases.run(*case)
        return res.t, res.x, res.v, res.distance_to(x_star)
    _check_loop_is_the_reference(case)
    t, x, v = _reference_path(case)
    return t, x, v, np.linalg.norm(x - x_star, axis=1)


@pytest.mark.fast_cases(2)
@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_law_converges_to_nash_equilibrium(case):
    game_name = case[0]
    t, x, v, distance = _path(case)
    x_star = _cases.x_star(game_name)
    d0 = np.linalg.norm(x[0] - x_star)
    assert d0 > 0.5  # a real transient to recover from
    # The slowest closed-loop modes decay at rate >= ~0.9 for these gains (see the
    # eigenvalue test below), so at t1 = 10 the worst case observed is ~1e-4 in x and
    # ~1e-3 in v. The bounds leave a 10x margin and are ~1000x below the start.
    assert np.linalg.norm(x[-1] - x_star) < 2e-3
    assert np.linalg.norm(v[-1]) < 1e-2
    # and it settles: the last fifth of the run stays close
    tail = distance[-len(t) // 5 :]
    assert tail.max() < 5e-2 * d0


@pytest.mark.fast_cases(4)
@pytest.mark.parametrize("case", [c for c in CASES if c[0] in QUADRATIC], ids=case_id)
def test_quadratic_closed_loop_matches_matrix_exponential(case):
    """For a quadratic game every closed loop is affine, s' = M s + f0, with M built
    from the hand-written equations: s(t) = s_eq + expm(M t)(s(0) - s_eq).

    A SIMULATED case's run must follow it; every other case's loop must be it (the
    field and initial state, in test_law_converges_to_nash_equilibrium)."""
    game_name = case[0]
    hand = hand_law(*case)
    M, f0 = hand.matrix()
    eig = np.linalg.eigvals(M)
    assert eig.real.max() < -0.4  # Hurwitz: the gains are stabilising, independently
    s_eq = np.linalg.solve(M, -f0)
    np.testing.assert_allclose(hand.unpack(s_eq)["x"], _cases.x_star(game_name), atol=1e-10)
    if case not in SIMULATED:
        _check_loop_is_the_reference(case)
        return
    res = _cases.run(*case)
    xs = [hand.unpack(s)["x"] for s in _exact_path(case, res.t)]
    # default tolerances (rtol 1e-8, atol 1e-10) keep the global error in x well
    # below 1e-6 (test_simulate checks the same bound against DOP853)
    np.testing.assert_allclose(res.x, np.array(xs), atol=1e-6, rtol=0)
