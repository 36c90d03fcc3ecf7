"""The paper's sufficient gain conditions (Theorems 1-4), decided exactly.

Each theorem of the paper states gain conditions that involve free constants
``ε``. A gain set *satisfies* a theorem when admissible ``ε`` exist. Rather
than sampling ``ε``, the inequalities are worked out in closed form, once per
theorem, beside the law it certifies (:class:`~nashseek.laws.Theorem`
subclasses in ``nashseek/laws/observer.py`` and ``nashseek/laws/filter.py``).
With ``N`` players, ``L = max_i l_i``, ``c = h √N L + 1`` and
``λ = λ_min(L_G ⊗ I + A_0)`` (``L_G`` the graph Laplacian):

- **Theorem 1** (observer law, d2-d3): iff ``k1 > h + c²/(4m)`` (and ``m > 0``).
- **Theorem 2** (filter law, eq1-eq3): iff ``k1 > h + c²/(4m)`` and ``k2 > k1``.
- **Theorem 3** (distributed observer law, dd2-dd3, with Lemma 1):
  ``k1 > h + (√N + L)/2 + c²/(4m)`` and, for that ``k1``,
  ``k4 > (√N/2 + k1² L/2 + N² L²/(4 (m - c²/(4a)))) / λ`` with
  ``a = k1 - h - (√N + L)/2``.
- **Theorem 4** (distributed filter law, Y1-Y3): ``k1 > c²/(4m) + h``,
  ``k2 > k1`` and ``k3 > (2 k1 L + √N + N L)² / (4 min{λ_min(A), k2 - k1} λ)``
  with ``A = [[m, -c/2], [-c/2, k1 - h]]``.

This module only dispatches: it computes the game's constants and the graph's
``λ``, and asks the law's theorem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse.linalg

from .._validation import check_real, renamed
from .._validation import deprecated_method as _deprecated_method
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import GraphError, InputError, PrecisionError
from ..laws import LAWS, LawSpec, SeekingLaw, Theorem, law_spec
from .constants import GameConstants, game_constants

__all__ = [
    "TheoremCheck",
    "TheoremGains",
    "theorem_conditions",
    "theorem_gains",
    "THEOREMS",
    "leader_follower_lambda",
    "graph_lambda",
]

#: Which theorem covers which law (a view of each law's :class:`~nashseek.laws.LawSpec`).
THEOREMS = {name: spec.theorem.name for name, spec in LAWS.items() if spec.theorem is not None}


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

    def law(self) -> SeekingLaw:
        """The law with these gains."""
        return LAWS[self.kind](**self.gains)

    def strategy(self) -> SeekingLaw:
        """Deprecated: :meth:`law`."""
        _deprecated_method("TheoremGains.strategy()", "law()")
        return self.law()


def _json_float(v: float) -> float | str:
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")


def _theorem_of(law: Any) -> tuple[LawSpec, Theorem]:
    if not isinstance(law, SeekingLaw | LawSpec | str):
        raise InputError(f"law must be a seeking law or a law kind, got {type(law).__name__}")
    if isinstance(law, SeekingLaw) and law.spec is None:
        raise InputError(
            f"no theorem of the paper covers the custom law {law.kind!r}; the theorems "
            f"cover {sorted(THEOREMS)} (Theorems 1-4)"
        )
    if isinstance(law, str) and law not in LAWS:
        raise InputError(
            f"no theorem of the paper covers the law kind {law!r}; the theorems cover "
            f"{sorted(THEOREMS)} (Theorems 1-4)"
        )
    spec = law_spec(law, name="law")
    if spec.theorem is None:
        raise InputError(
            f"no theorem of the paper covers the law kind {spec.name!r}; the theorems cover "
            f"{sorted(THEOREMS)} (Theorems 1-4)"
        )
    return spec, spec.theorem


def _check_pair(name: str, value: Any) -> tuple[float, float]:
    if (
        isinstance(value, str | bytes | Mapping)
        or not isinstance(value, Sequence | np.ndarray)
        or (len(value) != 2)
    ):
        raise InputError(f"{name} must be a pair (k2, k3) of positive numbers, got {value!r}")
    return (
        check_real(f"{name}[0]", value[0], positive=True),
        check_real(f"{name}[1]", value[1], positive=True),
    )


def leader_follower_lambda(graph: Graph, game: AbstractGame) -> float:
    """``λ_min(L ⊗ I + A_0)`` for the game's action layout (zero if disconnected).

    Uses a sparse symmetric eigen-solver when the matrix is large.
    """
    M = graph.leader_follower_matrix(game.dims, sparse=True)
    if M.shape[0] <= 2000:
        return float(np.linalg.eigvalsh(M.toarray())[0])
    return float(scipy.sparse.linalg.eigsh(M, k=1, sigma=0, which="LM")[0][0])


def _constants(constants: Any, game: AbstractGame, box: Any) -> GameConstants:
    if constants is None:
        return game_constants(game, box=box)
    if not isinstance(constants, GameConstants):
        raise InputError(
            "constants must be a GameConstants from ns.analysis.game_constants, got "
            f"{type(constants).__name__}"
        )
    return constants


def graph_lambda(graph: Graph | None, game: AbstractGame, kind: str) -> float:
    """Check a distributed law's graph and return its ``λ_min(L ⊗ I + A_0)``."""
    if graph is None:
        raise GraphError(f"the {kind} law is distributed: pass its communication graph")
    if not isinstance(graph, Graph):
        raise GraphError(f"graph must be a nashseek Graph, got {type(graph).__name__}")
    if graph.n_players != game.n_players:
        raise GraphError(f"graph has {graph.n_players} players but the game has {game.n_players}")
    return leader_follower_lambda(graph, game)


@renamed(strategy="law")
def theorem_conditions(
    game: AbstractGame,
    law: SeekingLaw,
    graph: Graph | None = None,
    *,
    constants: GameConstants | None = None,
    box: Any = None,
) -> TheoremCheck:
    """Check a law's gains against the paper's theorem for that law.

    Theorem 1 (observer, d2-d3), Theorem 2 (filter, eq1-eq3), Theorem 3 with
    Lemma 1 (distributed observer, dd2-dd3), Theorem 4 (distributed filter,
    Y1-Y3). See the module docstring for how each is decided exactly.

    The theorems are about double-integrator players (eq. d1): they say nothing about
    mixed-order players (``plants=`` of :func:`~nashseek.simulate`, with first-order
    players); decide those with :func:`~nashseek.analysis.spectral_abscissa` and the same
    ``plants``.

    Parameters
    ----------
    game
        The game.
    law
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
    spec, theorem = _theorem_of(law)
    if not isinstance(law, SeekingLaw):
        raise InputError("law must be a seeking law with gains, e.g. ns.observer_based(...)")
    K = _constants(constants, game, box)
    lam = graph_lambda(graph, game, spec.name) if spec.requires_graph else None
    gains = law.gains()
    # float64 arithmetic: a bound beyond the range of doubles is inf (no gain
    # exceeds it), not an OverflowError
    with np.errstate(over="ignore", invalid="ignore"):
        bounds, reasons = theorem.bounds(K, lam, {k: np.float64(v) for k, v in gains.items()})
    bounds = {k: float(v) for k, v in bounds.items()}
    reasons = list(reasons)
    if getattr(law.gradient_info, "self_estimate", "consensus") != "consensus":
        reasons.append(
            f"{theorem.name} covers the consensus law (dd3) with a_ii = 0 "
            "(self_estimate='consensus'); the self_estimate='measured' variant is not covered"
        )
    if not reasons:
        for name, bound in bounds.items():
            if not gains[name] > bound:
                why = (
                    " (the bound exceeds the range of double precision)"
                    if bound == math.inf
                    else ""
                )
                reasons.append(
                    f"{name} = {gains[name]:.6g} is not above its bound {bound:.6g}{why}"
                )
    return TheoremCheck(
        theorem=theorem.name,
        kind=spec.name,
        satisfied=not reasons,
        bounds=bounds,
        gains=gains,
        constants=K,
        lam=lam,
        reasons=reasons,
    )


@renamed(kind="law")
def theorem_gains(
    game: AbstractGame,
    law: Any,
    graph: Graph | None = None,
    *,
    margin: float = 1.1,
    observer_gains: tuple[float, float] = (10.0, 20.0),
    constants: GameConstants | None = None,
    box: Any = None,
) -> TheoremGains:
    """One gain set that satisfies the theorem for ``law`` (a law's name, its spec, or the
    law; its old name ``kind=`` works for one more release), with its ``ε``.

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
    spec, theorem = _theorem_of(law)
    margin = check_real("margin", margin)
    if not margin > 1:
        raise InputError(f"margin must be greater than 1, got {margin!r}")
    observer_gains = _check_pair("observer_gains", observer_gains)
    K = _constants(constants, game, box)
    if K.m <= 0:
        raise InputError(
            f"the game is not strongly monotone (m = {K.m:.4g} <= 0): Assumption 2 fails and "
            f"{theorem.name} certifies no gains"
        )
    lam = None
    if spec.requires_graph:
        lam = graph_lambda(graph, game, spec.name)
        if lam <= 1e-12:
            raise GraphError(
                "graph is disconnected: λ_min(L ⊗ I + A_0) = 0, so "
                f"{theorem.name} certifies no gains"
            )
    free = dict(zip(theorem.free_gains, observer_gains, strict=False))
    with np.errstate(over="ignore", invalid="ignore"):
        gains, eps = theorem.certify(K, lam, margin=margin, free=free)
    bad = [k for k, v in gains.items() if not np.isfinite(v)]
    if bad:
        raise PrecisionError(
            f"the certified {', '.join(bad)} exceed(s) the range of double precision for this "
            f"game and graph (m = {K.m:.3g}, h = {K.h:.3g}, λ = {lam}); {theorem.name} "
            "certifies no representable gains"
        )
    law = spec(**gains)
    bounds, _ = theorem.bounds(K, lam, law.gains())
    return TheoremGains(
        theorem=theorem.name, kind=spec.name, gains=law.gains(), epsilons=eps, bounds=bounds
    )
