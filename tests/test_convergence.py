"""Every law reaches the Nash equilibrium: x -> x*, v -> 0 (the goal (def) of the paper).

Games: the paper's example, a non-quadratic variant of it, two random strongly
monotone quadratic games (scalar and unequal vector actions). Graphs: ring,
path, complete, star and a random connected graph. The equilibria x* come from
independent linear solves / a hand-written Newton iteration (``_cases.x_star``).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import _cases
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


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_law_converges_to_nash_equilibrium(case):
    game_name = case[0]
    res = _cases.run(*case)
    x_star = _cases.x_star(game_name)
    d0 = np.linalg.norm(res.x[0] - x_star)
    assert d0 > 0.5  # a real transient to recover from
    # The slowest closed-loop modes decay at rate >= ~0.9 for these gains (see the
    # eigenvalue test below), so at t1 = 10 the worst case observed is ~1e-4 in x and
    # ~1e-3 in v. The bounds leave a 10x margin and are ~1000x below the start.
    assert np.linalg.norm(res.x[-1] - x_star) < 2e-3
    assert np.linalg.norm(res.v[-1]) < 1e-2
    # and it settles: the last fifth of the run stays close
    tail = res.distance_to(x_star)[-len(res.t) // 5 :]
    assert tail.max() < 5e-2 * d0


@pytest.mark.parametrize("case", [c for c in CASES if c[0] in QUADRATIC], ids=case_id)
def test_quadratic_closed_loop_matches_matrix_exponential(case):
    """For a quadratic game every closed loop is affine, s' = M s + f0, with M built
    from the hand-written equations: s(t) = s_eq + expm(M t)(s(0) - s_eq)."""
    game_name = case[0]
    hand = hand_law(*case)
    M, f0 = hand.matrix()
    eig = np.linalg.eigvals(M)
    assert eig.real.max() < -0.4  # Hurwitz: the gains are stabilising, independently
    s_eq = np.linalg.solve(M, -f0)
    np.testing.assert_allclose(hand.unpack(s_eq)["x"], _cases.x_star(game_name), atol=1e-10)
    res = _cases.run(*case)
    dt = res.t[1] - res.t[0]
    step = scipy.linalg.expm(M * dt)
    s = hand.initial(_cases.x0(game_name)) - s_eq
    xs = []
    for _ in res.t:
        xs.append(hand.unpack(s + s_eq)["x"])
        s = step @ s
    # default tolerances (rtol 1e-8, atol 1e-10) keep the global error in x well
    # below 1e-6 (test_simulate checks the same bound against DOP853)
    np.testing.assert_allclose(res.x, np.array(xs), atol=1e-6, rtol=0)
