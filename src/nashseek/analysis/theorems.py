"""The paper's sufficient gain conditions (Theorems 1-4), decided exactly.

Each theorem of the paper states gain conditions that involve free constants
``ε``. A gain set *satisfies* a theorem when admissible ``ε`` exist. Rather
than sampling ``ε``, the inequalities are worked out in closed form. With
``N`` players, ``L = max_i l_i``, ``c = h √N L + 1`` and
``λ = λ_min(L_G ⊗ I + A_0)`` (``L_G`` the graph Laplacian):

**Theorem 1** (observer law, d2-d3). ``k1 > ε2 (2 ε1 h + c) / (ε1 (2 ε2 - 1))``
with ``0 < ε1 < 2m/c``, ``ε2 > 1/2``. The right side is
``ε2/(2ε2 - 1) · (2h + c/ε1)``, decreasing in both ``ε``; its infimum over the
admissible set is ``h + c²/(4m)``, not attained. So the theorem holds iff
``k1 > h + c²/(4m)`` (and ``m > 0``); ``k2, k3 > 0`` are free.

**Theorem 2** (filter law, eq1-eq3). ``k1 > h + ε c/2`` with ``ε > c/(2m)``
and ``k2 > k1``: iff ``k1 > h + c²/(4m)`` and ``k2 > k1``.

**Theorem 3** (distributed observer law, dd2-dd3, with Lemma 1). With
``a = k1 - h - (√N + L)/2`` and ``b = k4 λ - √N/2 - k1² L/2``, the
``ε3``-condition on ``k1`` holds for some ``ε3 > 1/2`` iff ``ε1 > c/(2a)``
(needs ``a > 0``), the ``k4``-condition iff ``ε2 > N L/(2b)`` (needs
``b > 0``), and the constraint ``c ε1/2 + N L ε2/2 < m`` then admits such
``ε1, ε2`` iff ``c²/(4a) + N² L²/(4b) < m``. Binding bounds:
``k1 > h + (√N + L)/2 + c²/(4m)`` and, for that ``k1``,
``k4 > (√N/2 + k1² L/2 + N² L²/(4 (m - c²/(4a)))) / λ``.

**Theorem 4** (distributed filter law, Y1-Y3). No free constants:
``k1 > c²/(4m) + h``, ``k2 > k1`` and
``k3 > (2 k1 L + √N + N L)² / (4 min{λ_min(A), k2 - k1} λ)`` with
``A = [[m, -c/2], [-c/2, k1 - h]]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._game import _GameBase
from .._graph import Graph
from ..errors import GraphError, InputError
from ..laws import LAWS, SeekingLaw
from .constants import GameConstants, game_constants

__all__ = [
    "TheoremCheck",
    "TheoremGains",
    "theorem_conditions",
    "theorem_gains",
    "THEOREMS",
    "leader_follower_lambda",
]

#: Which theorem covers which law kind.
THEOREMS = {
    "observer": "Theorem 1",
    "filter": "Theorem 2",
    "distributed_observer": "Theorem 3",
    "distributed_filter": "Theorem 4",
}

_DISTRIBUTED = ("distributed_observer", "distributed_filter")


@dataclass(frozen=True)
class TheoremCheck:
    """Whether a gain set satisfies the paper's theorem for its law.

    Attributes
    ----------
    theorem : str
        ``"Theorem 1"`` ... ``"Theorem 4"``.
    kind : str
        The law kind.
    satisfied : bool
        Whether admissible free constants ``ε`` exist for these gains.
    bounds : dict
        Binding strict lower bound per gain (``inf`` when no value of that
        gain can help, given the other gains).
    gains : dict
        The gains that were checked.
    constants : GameConstants
        ``m``, ``h``, ``l_i`` used.
    lam : float or None
        ``λ_min(L ⊗ I + A_0)`` for distributed laws.
    reasons : list of str
        Why the theorem is not satisfied (empty when it is).
    """

    theorem: str
    kind: str
    satisfied: bool
    bounds: dict[str, float]
    gains: dict[str, float]
    constants: GameConstants
    lam: float | None = None
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "theorem": self.theorem,
            "kind": self.kind,
            "satisfied": self.satisfied,
            "bounds": {k: _json_float(v) for k, v in self.bounds.items()},
            "gains": self.gains,
            "lambda_min": self.lam,
            "reasons": self.reasons,
        }


@dataclass(frozen=True)
class TheoremGains:
    """One admissible gain set for a theorem, with the ``ε`` that certify it."""

    theorem: str
    kind: str
    gains: dict[str, float]
    epsilons: dict[str, float]
    bounds: dict[str, float]

    def strategy(self) -> SeekingLaw:
        return LAWS[self.kind](**self.gains)


def _json_float(v: float) -> float | str:
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")


def _kind_of(strategy: Any) -> str:
    if isinstance(strategy, SeekingLaw):
        kind = strategy.kind
    elif isinstance(strategy, str):
        kind = strategy
    else:
        raise InputError(
            f"strategy must be a seeking law or a law kind, got {type(strategy).__name__}"
        )
    if kind not in THEOREMS:
        raise InputError(
            f"no theorem of the paper covers the law kind {kind!r}; the theorems cover "
            f"{sorted(THEOREMS)} (Theorems 1-4)"
        )
    return kind


def leader_follower_lambda(graph: Graph, game: _GameBase) -> float:
    """``λ_min(L ⊗ I + A_0)`` for the game's action layout (zero if disconnected).

    Uses a sparse symmetric eigen-solver when the matrix is large.
    """
    M = graph.leader_follower_matrix(game.dims, sparse=True)
    if M.shape[0] <= 2000:
        return float(np.linalg.eigvalsh(M.toarray())[0])
    import scipy.sparse.linalg

    return float(scipy.sparse.linalg.eigsh(M, k=1, sigma=0, which="LM")[0][0])


def _constants(constants: Any, game: _GameBase, box: Any) -> GameConstants:
    if constants is None:
        return game_constants(game, box=box)
    if not isinstance(constants, GameConstants):
        raise InputError(
            "constants must be a GameConstants from ns.analysis.game_constants, got "
            f"{type(constants).__name__}"
        )
    return constants


def _graph_lambda(graph: Graph | None, game: _GameBase, kind: str) -> float:
    if graph is None:
        raise GraphError(f"the {kind} law is distributed: pass its communication graph")
    if not isinstance(graph, Graph):
        raise GraphError(f"graph must be a nashseek Graph, got {type(graph).__name__}")
    if graph.n_players != game.n_players:
        raise GraphError(f"graph has {graph.n_players} players but the game has {game.n_players}")
    return leader_follower_lambda(graph, game)


def _bounds(kind: str, K: GameConstants, lam: float | None, g: dict[str, float]):
    """Binding lower bounds for each gain, and the reasons for failure."""
    m, h, L, N, c = K.m, K.h, K.l_max, K.n_players, K.coupling
    rN = math.sqrt(N)
    inf = math.inf
    if m <= 0:
        names = {"observer": ["k1"], "filter": ["k1", "k2"]}.get(kind)
        if names is None:
            names = ["k1", "k4"] if kind == "distributed_observer" else ["k1", "k2", "k3"]
        return {k: inf for k in names}, [
            f"Assumption 2 fails: the game is not strongly monotone (m = {m:.4g} <= 0), "
            "so no gains satisfy the theorem"
        ]
    base = h + c**2 / (4 * m)
    k1 = g["k1"]
    if kind == "observer":
        return {"k1": base}, []
    if kind == "filter":
        return {"k1": base, "k2": k1}, []
    if lam is None or lam <= 1e-12:
        bounds = {"k1": inf, ("k4" if kind == "distributed_observer" else "k3"): inf}
        if kind == "distributed_filter":
            bounds["k2"] = k1
        return bounds, [
            "the graph is disconnected: λ_min(L ⊗ I + A_0) = 0, so Theorems 3-4 "
            "(undirected, connected graphs) do not apply"
        ]
    if kind == "distributed_observer":
        k1_bound = h + (rN + L) / 2 + c**2 / (4 * m)
        a = k1 - h - (rN + L) / 2
        if k1 > k1_bound:
            slack = m - c**2 / (4 * a)
            k4_bound = (rN / 2 + k1**2 * L / 2 + (N * L) ** 2 / (4 * slack)) / lam
        else:
            k4_bound = inf
        return {"k1": k1_bound, "k4": k4_bound}, []
    # distributed_filter
    k2 = g["k2"]
    k1_bound = base
    if k1 > k1_bound and k2 > k1:
        A = np.array([[m, -c / 2], [-c / 2, k1 - h]])
        mu = min(float(np.linalg.eigvalsh(A)[0]), k2 - k1)
        k3_bound = (2 * k1 * L + rN + N * L) ** 2 / (4 * mu * lam)
    else:
        k3_bound = inf
    return {"k1": k1_bound, "k2": k1, "k3": k3_bound}, []


def theorem_conditions(
    game: _GameBase,
    strategy: SeekingLaw,
    graph: Graph | None = None,
    *,
    constants: GameConstants | None = None,
    box: Any = None,
) -> TheoremCheck:
    """Check a law's gains against the paper's theorem for that law.

    Theorem 1 (observer, d2-d3), Theorem 2 (filter, eq1-eq3), Theorem 3 with
    Lemma 1 (distributed observer, dd2-dd3), Theorem 4 (distributed filter,
    Y1-Y3). See the module docstring for how each is decided exactly.

    Parameters
    ----------
    game
        The game.
    strategy
        The seeking law whose gains are checked.
    graph
        Communication graph (distributed laws).
    constants
        Precomputed :func:`game_constants`; computed if not given.
    box
        Passed to :func:`game_constants` for non-affine games.

    Returns
    -------
    TheoremCheck
        ``satisfied`` is True iff every gain exceeds its binding bound; when
        the assumptions fail (``m <= 0``, disconnected graph) or the law is a
        variant the theorem does not cover (``self_estimate="measured"``) it is
        False and ``reasons`` says why.
    """
    kind = _kind_of(strategy)
    if not isinstance(strategy, SeekingLaw):
        raise InputError("strategy must be a seeking law with gains, e.g. ns.observer_based(...)")
    K = _constants(constants, game, box)
    lam = _graph_lambda(graph, game, kind) if kind in _DISTRIBUTED else None
    gains = strategy.gains()
    bounds, reasons = _bounds(kind, K, lam, gains)
    reasons = list(reasons)
    if getattr(strategy.gradient_info, "self_estimate", "consensus") != "consensus":
        reasons.append(
            f"{THEOREMS[kind]} covers the consensus law (dd3) with a_ii = 0 "
            "(self_estimate='consensus'); the self_estimate='measured' variant is not covered"
        )
    if not reasons:
        for name, bound in bounds.items():
            if not gains[name] > bound:
                reasons.append(f"{name} = {gains[name]:.6g} is not above its bound {bound:.6g}")
    return TheoremCheck(
        theorem=THEOREMS[kind],
        kind=kind,
        satisfied=not reasons,
        bounds=bounds,
        gains=gains,
        constants=K,
        lam=lam,
        reasons=reasons,
    )


def theorem_gains(
    game: _GameBase,
    kind: str,
    graph: Graph | None = None,
    *,
    margin: float = 1.1,
    observer_gains: tuple[float, float] = (10.0, 20.0),
    constants: GameConstants | None = None,
    box: Any = None,
) -> TheoremGains:
    """One gain set that satisfies the theorem for ``kind``, with its ``ε``.

    Each gain is ``margin`` times its binding bound (taken in the order the
    paper's tuning rules fix them: ``k1``, then ``k2``, then the consensus
    gain), and the returned ``ε`` satisfy the paper's inequalities as
    printed:

    - Theorem 1: ``ε1 < 2m/c``, ``ε2 > 1/2``,
      ``k1 > ε2 (2 ε1 h + c)/(ε1 (2 ε2 - 1))``;
    - Theorem 2: ``ε > c/(2m)``, ``k1 > h + ε c/2``, ``k2 > k1``;
    - Theorem 3 / Lemma 1: ``c ε1/2 + N L ε2/2 < m``, ``ε3 > 1/2`` and the
      bounds on ``k1`` and ``k4``;
    - Theorem 4: no ``ε``.

    ``observer_gains`` are ``(k2, k3)`` for the observer laws, which the
    theorems leave free.

    Raises
    ------
    InputError
        If the game is not strongly monotone or ``margin <= 1``.
    GraphError
        If a distributed law's graph is missing or disconnected.
    """
    kind = _kind_of(kind)
    if not margin > 1:
        raise InputError(f"margin must be greater than 1, got {margin!r}")
    K = _constants(constants, game, box)
    if K.m <= 0:
        raise InputError(
            f"the game is not strongly monotone (m = {K.m:.4g} <= 0): Assumption 2 fails and "
            f"{THEOREMS[kind]} certifies no gains"
        )
    lam = None
    if kind in _DISTRIBUTED:
        lam = _graph_lambda(graph, game, kind)
        if lam <= 1e-12:
            raise GraphError(
                "graph is disconnected: λ_min(L ⊗ I + A_0) = 0, so "
                f"{THEOREMS[kind]} certifies no gains"
            )
    m, h, L, N, c = K.m, K.h, K.l_max, K.n_players, K.coupling
    rN = math.sqrt(N)
    k2o, k3o = observer_gains
    eps: dict[str, float] = {}
    if kind in ("observer", "filter"):
        k1 = margin * (h + c**2 / (4 * m))
        if kind == "observer":
            # ε1 in (c/(2(k1-h)), 2m/c): take the geometric mean
            e1 = math.sqrt(c / (2 * (k1 - h)) * (2 * m / c))
            r = k1 / (2 * h + c / e1)  # > 1
            eps = {"epsilon1": e1, "epsilon2": 2 * r / (2 * r - 1)}
            gains = {"k1": k1, "k2": k2o, "k3": k3o}
        else:
            # ε in (c/(2m), 2(k1-h)/c)
            eps = {"epsilon": math.sqrt(c / (2 * m) * 2 * (k1 - h) / c)}
            gains = {"k1": k1, "k2": margin * k1}
    elif kind == "distributed_observer":
        k1 = margin * (h + (rN + L) / 2 + c**2 / (4 * m))
        a = k1 - h - (rN + L) / 2
        s1 = c**2 / (4 * a)
        R = m - s1  # > 0
        e1 = 2 * (s1 + R / 3) / c
        e2 = 2 * R / (3 * N * L) if L > 0 else 1.0
        k4 = margin * (rN / 2 + N * L / (2 * e2) + k1**2 * L / 2) / lam
        r = k1 / (h + c / (2 * e1) + (rN + L) / 2)  # > 1
        eps = {"epsilon1": e1, "epsilon2": e2, "epsilon3": r / (r - 1)}
        gains = {"k1": k1, "k2": k2o, "k3": k3o, "k4": k4}
    else:
        k1 = margin * (h + c**2 / (4 * m))
        k2 = margin * k1
        A = np.array([[m, -c / 2], [-c / 2, k1 - h]])
        mu = min(float(np.linalg.eigvalsh(A)[0]), k2 - k1)
        k3 = margin * (2 * k1 * L + rN + N * L) ** 2 / (4 * mu * lam)
        gains = {"k1": k1, "k2": k2, "k3": k3}
    law = LAWS[kind](**gains)
    bounds, _ = _bounds(kind, K, lam, law.gains())
    return TheoremGains(
        theorem=THEOREMS[kind], kind=kind, gains=law.gains(), epsilons=eps, bounds=bounds
    )
