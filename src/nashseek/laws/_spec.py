"""One description per law: :class:`LawSpec`, and the interface of a theorem.

A named law of the paper is described once, in its own file, by a
:class:`LawSpec`: its name, equation labels, display title, constructor,
default gains, the paper's theorem that covers it, and the gains a stability
map spans by default. Everything that needs to know about "the observer law"
(the analysis, the plots, the experiments, the command line) reads this
object; nothing keys a table of its own by the law's name.

Theorems are objects too (:class:`Theorem`): the exact gain conditions of
Theorems 1-4 live beside the law they certify, and the analysis dispatches on
their methods.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol

from .._validation import check_real
from ..errors import InputError

__all__ = ["Constants", "Theorem", "LawSpec", "LAWS", "register", "law_spec"]


class Constants(Protocol):
    """What a theorem reads of a game: the constants of Assumptions 2-3.

    :class:`nashseek.analysis.GameConstants` provides them.
    """

    @property
    def m(self) -> float: ...

    @property
    def h(self) -> float: ...

    @property
    def l_max(self) -> float: ...

    @property
    def n_players(self) -> int: ...

    @property
    def coupling(self) -> float: ...


Bounds = dict[str, float]


class Theorem(abc.ABC):
    """A sufficient gain condition of the paper, decided exactly.

    Subclasses implement :meth:`bounds` (the binding strict lower bound on
    each gain, given the others) and :meth:`certify` (one admissible gain set
    with the free constants ``ε`` that prove it).
    """

    #: e.g. ``"Theorem 1"``
    name: str
    #: the gains the theorem bounds (in the order its rules fix them)
    bounded_gains: tuple[str, ...]
    #: gains the theorem leaves free (only positive), e.g. the observer's k2, k3
    free_gains: tuple[str, ...] = ()

    @abc.abstractmethod
    def bounds(
        self, K: Constants, lam: float | None, gains: Mapping[str, float]
    ) -> tuple[Bounds, list[str]]:
        """Binding lower bounds per gain and, if no gains can work, the reasons.

        ``lam`` is ``λ_min(L ⊗ I + A_0)`` for distributed laws, else None.
        """

    @abc.abstractmethod
    def certify(
        self, K: Constants, lam: float | None, *, margin: float, free: Mapping[str, float]
    ) -> tuple[dict[str, float], dict[str, float]]:
        """``(gains, epsilons)``: each bounded gain ``margin`` times its bound.

        Called only when ``K.m > 0`` (and ``lam > 0`` for distributed laws).
        """

    # -- shared pieces ----------------------------------------------------
    def not_monotone(self, K: Constants) -> tuple[Bounds, list[str]] | None:
        """Infinite bounds and the reason when Assumption 2 fails (``m <= 0``)."""
        if K.m > 0:
            return None
        return {k: math.inf for k in self.bounded_gains}, [
            f"Assumption 2 fails: the game is not strongly monotone (m = {K.m:.4g} <= 0), "
            "so no gains satisfy the theorem"
        ]

    def disconnected(self, lam: float | None) -> list[str] | None:
        """The reason when ``λ_min(L ⊗ I + A_0)`` vanishes (disconnected graph)."""
        if lam is not None and lam > 1e-12:
            return None
        return [
            "the graph is disconnected: λ_min(L ⊗ I + A_0) = 0, so Theorems 3-4 "
            "(undirected, connected graphs) do not apply"
        ]

    def __repr__(self) -> str:
        return f"<{self.name}>"


@dataclass(frozen=True, eq=False)
class LawSpec:
    """Everything the library knows about one named law, in one place.

    Attributes
    ----------
    name
        Identifier, e.g. ``"observer"`` (``SeekingLaw.kind``).
    title
        Display title, e.g. ``"observer-based law (d2)-(d3)"``.
    equations
        The paper's equation labels, e.g. ``"(d2)-(d3)"`` (empty if none).
    build
        The constructor, called with the paper's gain names as keywords.
    default_gains
        The ``nashseek reproduce`` defaults for the paper's example.
    requires_graph
        Whether the law is distributed (needs a communication graph).
    theorem
        The paper's theorem that certifies gains, or None.
    map_axes
        The two gains a stability map spans by default.
    map_ranges
        Default ``(x_range, y_range)`` of a stability map.
    map_ties
        Gains tied to a mapped gain in the analysis maps, ``{gain: (other, factor)}``.
    velocity_free
        False for the full-state baseline, which feeds back the measured velocity.
    """

    name: str
    title: str
    equations: str
    build: Callable[..., Any]
    default_gains: Mapping[str, float]
    requires_graph: bool
    theorem: Theorem | None = None
    map_axes: tuple[str, str] = ("k1", "k2")
    map_ranges: tuple[tuple[float, float], tuple[float, float]] = ((0.1, 1e5), (0.1, 1e5))
    map_ties: Mapping[str, tuple[str, float]] = field(default_factory=dict)
    velocity_free: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "default_gains", MappingProxyType(dict(self.default_gains)))
        object.__setattr__(self, "map_ties", MappingProxyType(dict(self.map_ties)))

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(sorted(self.default_gains))

    def __call__(self, **gains: Any) -> Any:
        """Build the law: ``spec(k1=..., ...)`` is ``spec.build(k1=..., ...)``."""
        return self.build(**gains)

    def gains(self, overrides: Mapping[str, Any] | None = None, *, name: str = "gains") -> dict:
        """The default gains updated by ``overrides``; unknown names raise.

        ``name`` is the argument the overrides came from, for the message.
        """
        out = dict(self.default_gains)
        if overrides is not None and not isinstance(overrides, Mapping):
            raise InputError(
                f"{name} must be a mapping of gain names to values, got {type(overrides).__name__}"
            )
        unknown = set(overrides or {}) - set(out)
        if unknown:
            raise InputError(
                f"{name} names unknown gain(s) {sorted(unknown)}; the {self.name} law has "
                f"{sorted(out)}"
            )
        for key, value in (overrides or {}).items():
            out[key] = check_real(f"{name}[{key!r}]", value, positive=True)
        return out

    def default(self, **overrides: Any) -> Any:
        """The law with its default gains, some replaced by ``overrides``."""
        return self.build(**self.gains(overrides))

    def __repr__(self) -> str:
        return f"LawSpec({self.name!r}: {self.title})"


#: Every named law, by name, in the order they were registered.
LAWS: dict[str, LawSpec] = {}


def register(spec: LawSpec) -> LawSpec:
    """Add a law to :data:`LAWS` (called once, in the law's own file)."""
    if spec.name in LAWS:
        raise InputError(f"a law named {spec.name!r} is already registered")
    LAWS[spec.name] = spec
    return spec


def law_spec(kind: Any, *, name: str = "kind") -> LawSpec:
    """The :class:`LawSpec` for a law name, a spec or a law built from one."""
    if isinstance(kind, LawSpec):
        return kind
    spec = getattr(kind, "spec", None)
    if isinstance(spec, LawSpec):
        return spec
    if isinstance(kind, str) and kind in LAWS:
        return LAWS[kind]
    if spec is None and hasattr(kind, "gradient_info"):
        raise InputError(
            f"{name} is a custom composition with no law description; pass one of the named "
            f"laws {sorted(LAWS)}"
        )
    raise InputError(
        f"{name} must be one of {sorted(LAWS)} (a named law or its name, the law's kind), "
        f"got {kind!r}"
    )
