"""The paper's sufficient conditions (Theorems 1-4), checked against the paper.

The library decides each theorem in closed form. Here the inequalities are
written out exactly as the paper prints them (with their free constants ε),
and the library's verdict is checked against them:

- the binding bounds it reports are those of a derivation done here;
- just above a bound (``bound·(1 + 1e-6)``) the theorem holds, and admissible
  ε are found by a search over ε plugged into the verbatim inequalities;
- just below (``bound·(1 - 1e-6)``) it does not, and the same search finds no ε;
- the ε that :func:`theorem_gains` returns satisfy the verbatim inequalities.

The constants m, h, l_i and λ_min(L ⊗ I + A_0) are computed in this file
from A, the Laplacian and the adjacency matrix with NumPy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import _reference as ref
import nashseek as ns

DELTA = 1e-6  # relative distance to a bound for the "just above/below" gain sets


# -- independent constants ----------------------------------------------------
def paper_jacobian() -> np.ndarray:
    """H of the paper's game (Section V), written out by hand in _reference."""
    return ref.paper_H()


def leader_follower(adjacency: np.ndarray, dims) -> np.ndarray:
    """The paper's L ⊗ I + A_0, built by hand with loops in _reference."""
    return ref.leader_follower_by_hand(adjacency, list(dims))


@dataclass
class Case:
    name: str
    game: object
    graph: object
    m: float
    h: float
    l: np.ndarray
    N: int
    lam: float
    K: object  # the library's GameConstants, passed to avoid recomputation

    @property
    def L(self):
        return float(np.max(self.l))

    @property
    def c(self):
        return self.h * math.sqrt(self.N) * self.L + 1


def _make_case(name: str) -> Case:
    if name == "paper":
        game, graph, H = ns.games.connectivity_game(), ns.Graph.ring(5), paper_jacobian()
    elif name == "rand4":
        game = ns.games.random_quadratic_game([1, 1, 1, 1], seed=5)
        graph = ns.Graph.random_connected(4, 0.6, seed=2)
        H = np.asarray(game.A)
    elif name == "rand_vec":
        game = ns.games.random_quadratic_game([2, 1, 2], seed=9, coupling=2.0)
        graph = ns.Graph.path(3)
        H = np.asarray(game.A)
    else:  # pragma: no cover
        raise KeyError(name)
    dims = game.dims
    offsets = np.concatenate([[0], np.cumsum(dims)])
    m = np.linalg.eigvalsh((H + H.T) / 2).min()
    h = np.linalg.svd(H, compute_uv=False).max()
    l = np.array(
        [
            np.linalg.svd(H[offsets[i] : offsets[i + 1]], compute_uv=False).max()
            for i in range(len(dims))
        ]
    )
    lam = np.linalg.eigvalsh(leader_follower(graph.adjacency, dims)).min()
    K = ns.analysis.game_constants(game)
    return Case(name, game, graph, float(m), float(h), l, len(dims), float(lam), K)


_CASES: dict[str, Case] = {}


@pytest.fixture(scope="module", params=["paper", "rand4", "rand_vec"])
def case(request) -> Case:
    if request.param not in _CASES:
        _CASES[request.param] = _make_case(request.param)
    return _CASES[request.param]


# -- the paper's inequalities, verbatim (vectorised over ε) -------------------
# Notation: L = max_i l_i. Each function is one theorem's hypothesis as printed.
def theorem1(C: Case, k1, eps1, eps2):
    """Theorem 1: k1 > ε2(2ε1h + h√N L + 1)/(ε1(2ε2-1)), ε1 < 2m/(h√N L + 1), ε2 > 1/2."""
    m, h, N, L = C.m, C.h, C.N, C.L
    return (
        (k1 > eps2 * (2 * eps1 * h + h * np.sqrt(N) * L + 1) / (eps1 * (2 * eps2 - 1)))
        & (eps1 > 0)
        & (eps1 < 2 * m / (h * np.sqrt(N) * L + 1))
        & (eps2 > 0.5)
    )


def theorem2(C: Case, k1, k2, eps):
    """Theorem 2: k1 > h + ε(h√N L + 1)/2, k2 > k1, ε > (h√N L + 1)/(2m)."""
    m, h, N, L = C.m, C.h, C.N, C.L
    return (
        (k1 > h + eps * (h * np.sqrt(N) * L + 1) / 2)
        & (k2 > k1)
        & (eps > (h * np.sqrt(N) * L + 1) / (2 * m))
    )


def theorem3(C: Case, k1, k4, eps1, eps2, eps3):
    """Theorem 3 (= Lemma 1's conditions):
    k1 > 2ε3/(2ε3-1) (h + (h√N L + 1)/(2ε1) + (√N + L)/2),
    k4 > √N/(2λ) + N L/(2ε2λ) + k1² L/(2λ),
    (h√N L + 1)ε1/2 + N L ε2/2 < m, ε3 > 1/2, ε1, ε2, ε3 > 0."""
    m, h, N, L, lam = C.m, C.h, C.N, C.L, C.lam
    rN = np.sqrt(N)
    return (
        (k1 > 2 * eps3 / (2 * eps3 - 1) * (h + (h * rN * L + 1) / (2 * eps1) + (rN + L) / 2))
        & (k4 > rN / (2 * lam) + N * L / (2 * eps2 * lam) + k1**2 * L / (2 * lam))
        & ((h * rN * L + 1) * eps1 / 2 + N * L * eps2 / 2 < m)
        & (eps3 > 0.5)
        & (eps1 > 0)
        & (eps2 > 0)
    )


def theorem4(C: Case, k1, k2, k3):
    """Theorem 4: k1 > (h√N L + 1)²/(4m) + h, k2 > k1,
    k3 > (2 k1 L + √N + N L)²/(4 min{λ_min(A), k2 - k1} λ),
    A = [[m, -(h√N L + 1)/2], [-(h√N L + 1)/2, k1 - h]]."""
    m, h, N, L, lam = C.m, C.h, C.N, C.L, C.lam
    rN = math.sqrt(N)
    if not (k1 > (h * rN * L + 1) ** 2 / (4 * m) + h and k2 > k1):
        return False
    A = np.array([[m, -(h * rN * L + 1) / 2], [-(h * rN * L + 1) / 2, k1 - h]])
    mu = min(np.linalg.eigvalsh(A).min(), k2 - k1)
    return bool(k3 > (2 * k1 * L + rN + N * L) ** 2 / (4 * mu * lam))


# -- ε searches ---------------------------------------------------------------
# A uniform grid cannot resolve the admissible ε sets next to a bound (their
# width is ~DELTA relative), so each grid is a wide log grid plus points that
# approach the threshold of ONE inequality, solved for that ε by hand, from the
# admissible side (relative distances 1e-15 ... 1e6). Every candidate is then
# judged only by the verbatim inequalities above.
def _approach(t: float, n: int = 150, below: bool = False) -> np.ndarray:
    r = np.geomspace(1e-15, 1e6 if not below else 1 - 1e-9, n)
    return t * (1 - r) if below else t * (1 + r)


def _wide(n: int = 60) -> np.ndarray:
    return np.geomspace(1e-10, 1e8, n)


def _first(mask: np.ndarray, *grids):
    idx = np.argwhere(mask)
    if idx.size == 0:
        return None
    return tuple(float(g[i]) for g, i in zip(grids, idx[0], strict=True))


def search_theorem1(C: Case, k1: float):
    e1 = np.concatenate([_approach(2 * C.m / C.c, 400, below=True), _wide()])  # ε1 < 2m/c
    e2 = 0.5 + np.geomspace(1e-10, 1e14, 400)  # ε2 > 1/2
    E1, E2 = np.meshgrid(e1, e2, indexing="ij")
    return _first(theorem1(C, k1, E1, E2), e1, e2)


def search_theorem2(C: Case, k1: float, k2: float):
    eps = np.concatenate([_approach(C.c / (2 * C.m), 4000), _wide()])  # ε > c/(2m)
    return _first(theorem2(C, k1, k2, eps), eps)


def search_theorem3(C: Case, k1: float, k4: float):
    rN = math.sqrt(C.N)
    # k1-inequality with ε3 -> ∞ solved for ε1: ε1 > c / (2a)
    a = k1 - C.h - (rN + C.L) / 2
    # k4-inequality solved for ε2: ε2 > N L / (2b)
    b = k4 * C.lam - rN / 2 - k1**2 * C.L / 2
    e1 = np.concatenate([_approach(C.c / (2 * a)) if a > 0 else [], _wide()])
    e2 = np.concatenate([_approach(C.N * C.L / (2 * b)) if b > 0 else [], _wide()])
    e3 = 0.5 + np.geomspace(1e-8, 1e17, 60)
    E1, E2, E3 = np.meshgrid(e1, e2, e3, indexing="ij")
    return _first(theorem3(C, k1, k4, E1, E2, E3), e1, e2, e3)


# -- bounds derived here --------------------------------------------------------
# Theorem 1: the right side ε2/(2ε2-1)·(2h + c/ε1) decreases in both ε, its
# infimum over ε1 -> 2m/c, ε2 -> ∞ is h + c²/(4m). Theorem 2: inf over ε of
# h + εc/2 is the same. Theorem 3: with ε3 -> ∞, the k1 and k4 inequalities
# read ε1 > c/(2a), ε2 > NL/(2b); the constraint then needs c²/(4a) + N²L²/(4b) < m.
def bound_12(C: Case) -> float:
    return C.h + C.c**2 / (4 * C.m)


def bound_3_k1(C: Case) -> float:
    return C.h + (math.sqrt(C.N) + C.L) / 2 + C.c**2 / (4 * C.m)


def bound_3_k4(C: Case, k1: float) -> float:
    rN = math.sqrt(C.N)
    a = k1 - C.h - (rN + C.L) / 2
    slack = C.m - C.c**2 / (4 * a)
    return (rN / 2 + k1**2 * C.L / 2 + (C.N * C.L) ** 2 / (4 * slack)) / C.lam


def bound_4_k3(C: Case, k1: float, k2: float) -> float:
    rN = math.sqrt(C.N)
    A = np.array([[C.m, -C.c / 2], [-C.c / 2, k1 - C.h]])
    mu = min(np.linalg.eigvalsh(A).min(), k2 - k1)
    return (2 * k1 * C.L + rN + C.N * C.L) ** 2 / (4 * mu * C.lam)


# The library computes the same closed forms with a different operation order;
# they agree to rounding, ~1e-12 relative even for the paper's k4 ~ 5e10
# (which involves m - c²/(4a), a difference of numbers ~3.5 that loses ~3
# digits near the k1 bound). 1e-9 catches any formula error.
BOUND_RTOL = 1e-9


def check(C: Case, law):
    graph = C.graph if law.requires_graph else None
    return ns.analysis.theorem_conditions(C.game, law, graph, constants=C.K)


# -- constants and λ ----------------------------------------------------------
def test_library_constants_and_lambda_match(case):
    np.testing.assert_allclose(case.K.m, case.m, rtol=1e-10)
    np.testing.assert_allclose(case.K.h, case.h, rtol=1e-10)
    np.testing.assert_allclose(case.K.l, case.l, rtol=1e-10)
    law = ns.distributed_filter_based(k1=1.0, k2=2.0, k3=3.0)
    # default path: constants computed inside theorem_conditions
    res = ns.analysis.theorem_conditions(case.game, law, case.graph)
    np.testing.assert_allclose(res.lam, case.lam, rtol=1e-10)
    np.testing.assert_allclose(res.constants.m, case.m, rtol=1e-10)
    assert res.theorem == "Theorem 4" and res.kind == "distributed_filter"


def test_lambda_is_positive_for_connected_graph(case):
    # λ_min(L ⊗ I + A_0) > 0 for a connected undirected graph (paper, Lemma 1)
    assert case.lam > 1e-6


# -- Theorem 1 ------------------------------------------------------------------
@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem1_flips_at_its_bound(case, sign):
    B = bound_12(case)
    k1 = B * (1 + sign * DELTA)
    res = check(case, ns.observer_based(k1=k1, k2=3.0, k3=5.0))
    np.testing.assert_allclose(res.bounds["k1"], B, rtol=BOUND_RTOL)
    assert set(res.bounds) == {"k1"}
    assert res.theorem == "Theorem 1"
    eps = search_theorem1(case, k1)
    if sign > 0:
        assert res.satisfied and res.reasons == []
        assert eps is not None, "no admissible ε found just above the bound"
        assert theorem1(case, k1, *eps)  # scalar re-check of the witness
    else:
        assert not res.satisfied
        assert any("k1" in r for r in res.reasons)
        assert eps is None


def test_theorem1_leaves_observer_gains_free(case):
    # Theorem 1 constrains k1 only: any k2, k3 > 0 do
    k1 = bound_12(case) * 1.01
    for k2, k3 in [(1e-3, 1e4), (1e4, 1e-3), (1.0, 1.0)]:
        assert check(case, ns.observer_based(k1=k1, k2=k2, k3=k3)).satisfied


# -- Theorem 2 ------------------------------------------------------------------
@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem2_k1_flips(case, sign):
    B = bound_12(case)
    k1 = B * (1 + sign * DELTA)
    k2 = 2 * k1
    res = check(case, ns.filter_based(k1=k1, k2=k2))
    np.testing.assert_allclose(res.bounds["k1"], B, rtol=BOUND_RTOL)
    np.testing.assert_allclose(res.bounds["k2"], k1, rtol=1e-15)
    eps = search_theorem2(case, k1, k2)
    assert res.satisfied == (sign > 0)
    assert (eps is not None) == (sign > 0)
    if eps is not None:
        assert theorem2(case, k1, k2, *eps)


@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem2_k2_flips(case, sign):
    k1 = 2 * bound_12(case)
    k2 = k1 * (1 + sign * DELTA)
    res = check(case, ns.filter_based(k1=k1, k2=k2))
    eps = search_theorem2(case, k1, k2)
    assert res.satisfied == (sign > 0)
    assert (eps is not None) == (sign > 0)
    if sign < 0:
        assert any("k2" in r for r in res.reasons)


# -- Theorem 3 (with Lemma 1) ---------------------------------------------------
@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem3_k1_flips(case, sign):
    B1 = bound_3_k1(case)
    k1 = B1 * (1 + sign * DELTA)
    # k4 comfortably above its bound at the admissible k1 (it is finite only there)
    k4 = 10 * bound_3_k4(case, B1 * (1 + DELTA))
    res = check(case, ns.distributed_observer_based(k1=k1, k2=3.0, k3=5.0, k4=k4))
    np.testing.assert_allclose(res.bounds["k1"], B1, rtol=BOUND_RTOL)
    np.testing.assert_allclose(res.lam, case.lam, rtol=1e-10)
    assert res.theorem == "Theorem 3"
    eps = search_theorem3(case, k1, k4)
    if sign > 0:
        assert res.satisfied
        np.testing.assert_allclose(res.bounds["k4"], bound_3_k4(case, k1), rtol=1e-7)
        assert eps is not None, "no admissible ε found just above the k1 bound"
        assert theorem3(case, k1, k4, *eps)
    else:
        assert not res.satisfied
        assert res.bounds["k4"] == math.inf  # no k4 helps below the k1 bound
        assert eps is None


@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem3_k4_flips(case, sign):
    k1 = 2 * bound_3_k1(case)
    B4 = bound_3_k4(case, k1)
    k4 = B4 * (1 + sign * DELTA)
    res = check(case, ns.distributed_observer_based(k1=k1, k2=3.0, k3=5.0, k4=k4))
    np.testing.assert_allclose(res.bounds["k4"], B4, rtol=BOUND_RTOL)
    eps = search_theorem3(case, k1, k4)
    assert res.satisfied == (sign > 0)
    if sign > 0:
        assert eps is not None, "no admissible ε found just above the k4 bound"
        assert theorem3(case, k1, k4, *eps)
    else:
        assert eps is None
        assert any("k4" in r for r in res.reasons)


# -- Theorem 4 ------------------------------------------------------------------
@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem4_k1_flips(case, sign):
    B = bound_12(case)
    k1 = B * (1 + sign * DELTA)
    k2 = 2 * k1
    k3 = 10 * bound_4_k3(case, B * (1 + DELTA), k2)
    res = check(case, ns.distributed_filter_based(k1=k1, k2=k2, k3=k3))
    np.testing.assert_allclose(res.bounds["k1"], B, rtol=BOUND_RTOL)
    assert res.satisfied == (sign > 0) == theorem4(case, k1, k2, k3)


@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem4_k2_flips(case, sign):
    k1 = 2 * bound_12(case)
    k2 = k1 * (1 + sign * DELTA)
    # for k2 just above k1 the k3 bound is huge (min{λ_min(A), k2 - k1} is tiny)
    k3 = 10 * bound_4_k3(case, k1, k1 * (1 + DELTA))
    res = check(case, ns.distributed_filter_based(k1=k1, k2=k2, k3=k3))
    assert res.satisfied == (sign > 0) == theorem4(case, k1, k2, k3)


@pytest.mark.parametrize("sign", [+1, -1])
def test_theorem4_k3_flips(case, sign):
    k1 = 2 * bound_12(case)
    k2 = 3 * k1
    B3 = bound_4_k3(case, k1, k2)
    k3 = B3 * (1 + sign * DELTA)
    res = check(case, ns.distributed_filter_based(k1=k1, k2=k2, k3=k3))
    np.testing.assert_allclose(res.bounds["k3"], B3, rtol=BOUND_RTOL)
    np.testing.assert_allclose(res.bounds["k2"], k1, rtol=1e-15)
    assert res.satisfied == (sign > 0) == theorem4(case, k1, k2, k3)


# -- theorem_gains: the returned ε satisfy the printed inequalities ------------
@pytest.mark.parametrize(
    "kind", ["observer", "filter", "distributed_observer", "distributed_filter"]
)
def test_theorem_gains_are_certified_by_their_epsilons(case, kind):
    graph = case.graph if kind.startswith("distributed") else None
    tg = ns.analysis.theorem_gains(case.game, kind, graph, constants=case.K)
    g, e = tg.gains, tg.epsilons
    assert tg.kind == kind
    assert tg.theorem == ns.analysis.THEOREMS[kind]
    if kind == "observer":
        assert set(e) == {"epsilon1", "epsilon2"}
        assert theorem1(case, g["k1"], e["epsilon1"], e["epsilon2"])
        assert (g["k2"], g["k3"]) == (10.0, 20.0)  # observer_gains default
        np.testing.assert_allclose(g["k1"], 1.1 * bound_12(case), rtol=1e-12)
    elif kind == "filter":
        assert set(e) == {"epsilon"}
        assert theorem2(case, g["k1"], g["k2"], e["epsilon"])
    elif kind == "distributed_observer":
        assert set(e) == {"epsilon1", "epsilon2", "epsilon3"}
        assert theorem3(case, g["k1"], g["k4"], e["epsilon1"], e["epsilon2"], e["epsilon3"])
        np.testing.assert_allclose(g["k1"], 1.1 * bound_3_k1(case), rtol=1e-12)
    else:
        assert e == {}
        assert theorem4(case, g["k1"], g["k2"], g["k3"])
    law = tg.strategy()
    assert law.kind == kind
    assert ns.analysis.theorem_conditions(case.game, law, graph, constants=case.K).satisfied


def test_theorem_gains_margin(case):
    tg = ns.analysis.theorem_gains(case.game, "observer", constants=case.K, margin=1.5)
    np.testing.assert_allclose(tg.gains["k1"], 1.5 * bound_12(case), rtol=1e-12)
    tg = ns.analysis.theorem_gains(
        case.game, "observer", constants=case.K, observer_gains=(2.0, 3.0)
    )
    assert (tg.gains["k2"], tg.gains["k3"]) == (2.0, 3.0)
    for margin in (1.0, 0.5):
        with pytest.raises(ns.errors.InputError, match="margin"):
            ns.analysis.theorem_gains(case.game, "observer", constants=case.K, margin=margin)


# -- the paper's example: the reproduce defaults are far from certified -------
def test_paper_defaults_do_not_satisfy_any_theorem():
    C = _CASES.get("paper") or _make_case("paper")
    defaults = {
        "observer": ns.observer_based(k1=4.0, k2=10.0, k3=20.0),
        "filter": ns.filter_based(k1=4.0, k2=40.0),
        "distributed_observer": ns.distributed_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=200.0),
        "distributed_filter": ns.distributed_filter_based(k1=4.0, k2=40.0, k3=200.0),
    }
    for kind, law in defaults.items():
        res = check(C, law)
        assert not res.satisfied, kind
        assert res.reasons and all(isinstance(r, str) for r in res.reasons)
        d = res.to_dict()
        assert d["satisfied"] is False and d["theorem"] == ns.analysis.THEOREMS[kind]
    # the search confirms it for the centralized theorems
    assert search_theorem1(C, 4.0) is None
    assert search_theorem2(C, 4.0, 40.0) is None
    assert search_theorem3(C, 4.0, 200.0) is None
    assert not theorem4(C, 4.0, 40.0, 200.0)


# -- bad input ------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_game():
    return ns.games.random_quadratic_game([1, 1, 1, 1], seed=5)


def test_law_without_theorem_is_rejected(small_game):
    with pytest.raises(ns.errors.InputError, match="no theorem.*velocity_feedback"):
        ns.analysis.theorem_conditions(small_game, ns.velocity_feedback(k1=1.0))


def test_unknown_kind_is_rejected(small_game):
    with pytest.raises(ns.errors.InputError, match="bogus"):
        ns.analysis.theorem_gains(small_game, "bogus")
    with pytest.raises(ns.errors.InputError, match="seeking law"):
        ns.analysis.theorem_conditions(small_game, 3.0)
    with pytest.raises(ns.errors.InputError, match="gains"):
        ns.analysis.theorem_conditions(small_game, "observer")  # a kind has no gains
    law = ns.observer_based(k1=1.0, k2=1.0, k3=1.0)
    with pytest.raises(ns.errors.InputError, match="constants"):
        ns.analysis.theorem_conditions(small_game, law, constants=3.0)
    with pytest.raises(ns.errors.InputError, match="constants"):
        ns.analysis.theorem_gains(small_game, "observer", constants={"m": 1.0})


def test_distributed_law_needs_a_matching_graph(small_game):
    law = ns.distributed_observer_based(k1=1.0, k2=1.0, k3=1.0, k4=1.0)
    with pytest.raises(ns.errors.GraphError, match="graph"):
        ns.analysis.theorem_conditions(small_game, law)
    with pytest.raises(ns.errors.GraphError, match="players"):
        ns.analysis.theorem_conditions(small_game, law, ns.Graph.ring(5))
    with pytest.raises(ns.errors.GraphError, match="graph"):
        ns.analysis.theorem_gains(small_game, "distributed_filter")


def test_disconnected_graph(small_game):
    graph = ns.Graph.from_edges(4, [(0, 1), (2, 3)])
    lam = np.linalg.eigvalsh(leader_follower(graph.adjacency, [1] * 4)).min()
    assert abs(lam) < 1e-12  # the reason: L ⊗ I + A_0 is singular
    for law in (
        ns.distributed_observer_based(k1=1e9, k2=1.0, k3=1.0, k4=1e30),
        ns.distributed_filter_based(k1=1e9, k2=2e9, k3=1e30),
    ):
        res = ns.analysis.theorem_conditions(small_game, law, graph)
        assert not res.satisfied
        assert any("disconnected" in r for r in res.reasons)
    for kind in ("distributed_observer", "distributed_filter"):
        with pytest.raises(ns.errors.GraphError, match="disconnected"):
            ns.analysis.theorem_gains(small_game, kind, graph)


def test_non_monotone_game():
    # (A + Aᵀ)/2 = diag(1, -1): m = -1, Assumption 2 fails
    game = ns.QuadraticGame([[1.0, 0.5], [-0.5, -1.0]], [1.0, 0.0])
    graph = ns.Graph.path(2)
    laws = [
        ns.observer_based(k1=1e9, k2=1.0, k3=1.0),
        ns.filter_based(k1=1e9, k2=2e9),
        ns.distributed_observer_based(k1=1e9, k2=1.0, k3=1.0, k4=1e30),
        ns.distributed_filter_based(k1=1e9, k2=2e9, k3=1e30),
    ]
    for law in laws:
        res = ns.analysis.theorem_conditions(game, law, graph if law.requires_graph else None)
        assert not res.satisfied
        assert any("Assumption 2" in r and "monotone" in r for r in res.reasons)
        assert all(b == math.inf for b in res.bounds.values())
    for kind in ns.analysis.THEOREMS:
        g = graph if kind.startswith("distributed") else None
        with pytest.raises(ns.errors.InputError, match="monotone"):
            ns.analysis.theorem_gains(game, kind, g)


def test_measured_self_estimate_variant_is_not_covered():
    # Theorems 3-4 are proved for (dd3) with a_ii = 0 only; gains far above every bound
    # must still not be reported as certified for the self_estimate="measured" variant
    game = ns.games.connectivity_game()
    graph = ns.Graph.ring(5)
    cert = ns.analysis.theorem_gains(game, "distributed_filter", graph)
    law = ns.distributed_filter_based(**cert.gains, self_estimate="measured")
    check = ns.analysis.theorem_conditions(game, law, graph)
    assert not check.satisfied
    assert any("measured" in r for r in check.reasons)
    assert ns.analysis.theorem_conditions(game, cert.strategy(), graph).satisfied
