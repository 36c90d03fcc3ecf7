"""Gain tuning: minimise the spectral abscissa (fastest local convergence)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_int, check_mapping, check_range, renamed
from .._validation import deprecated_method as _deprecated_method
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError
from ..laws import SeekingLaw, law_spec, with_input_map
from ._loop import gains_loop
from .linear import abscissa_function

__all__ = ["TuneResult", "tune", "DEFAULT_BOUNDS"]

#: Default search box per gain name (log-uniform search).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "k1": (0.1, 100.0),
    "k2": (0.1, 500.0),
    "k3": (0.1, 1000.0),
    "k4": (0.1, 2000.0),
}


@dataclass(frozen=True)
class TuneResult:
    """Tuned gains and the convergence rate they achieve.

    ``rate = -abscissa`` is the asymptotic exponential rate of convergence
    of the linearised closed loop.
    """

    kind: str
    gains: dict[str, float]
    abscissa: float
    start_gains: dict[str, float]
    start_abscissa: float
    bounds: dict[str, tuple[float, float]]
    n_evaluations: int
    seed: int
    #: the law whose gains were tuned, where it is no named law (a composition of one's own,
    #: such as ``ns.with_constraints(...)``): :meth:`law` rebuilds it with the tuned gains
    base: SeekingLaw | None = None

    @property
    def rate(self) -> float:
        return -self.abscissa

    @property
    def start_rate(self) -> float:
        return -self.start_abscissa

    def law(self) -> SeekingLaw:
        """The tuned law."""
        if self.base is not None:
            return self.base.with_gains(**self.gains)
        return law_spec(self.kind)(**self.gains)

    def strategy(self) -> SeekingLaw:
        """Deprecated: :meth:`law`."""
        _deprecated_method("Tuning.strategy()", "law()")
        return self.law()

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "gains": self.gains,
            "abscissa": self.abscissa,
            "rate": self.rate,
            "start_gains": self.start_gains,
            "start_abscissa": self.start_abscissa,
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "n_evaluations": self.n_evaluations,
            "seed": self.seed,
        }


#: A gain without a box in :data:`DEFAULT_BOUNDS` (a constrained law's ``k_dual``, a gain of
#: a law of one's own) is searched this factor either side of its starting value.
DEFAULT_SPAN = 100.0


def _gain_box(
    bounds: Any, names: list[str], kind: str, start: Mapping[str, float]
) -> list[tuple[float, float]]:
    """The checked ``(low, high)`` of each gain in ``names`` (defaults for those not given)."""
    bounds = check_mapping("bounds", bounds, what="(low, high) ranges")
    unknown = set(bounds) - set(names)
    if unknown:
        raise InputError(f"bounds names unknown gain(s) {sorted(unknown)}; {kind} has {names}")

    def default(n: str) -> tuple[float, float]:
        return DEFAULT_BOUNDS.get(n, (start[n] / DEFAULT_SPAN, start[n] * DEFAULT_SPAN))

    return [check_range(f"bounds[{n!r}]", bounds.get(n, default(n))) for n in names]


def _start(
    law: Any, start: Mapping[str, float] | None
) -> tuple[Any, str, dict[str, float], SeekingLaw | None]:
    """``(build, kind, starting gains, base)``: ``build(**gains)`` makes the law with other
    gains, and ``base`` is the law of one's own composition, or a named law with an input map
    (None for a named law as it is).
    A named law (or its name) starts at its ``nashseek reproduce`` gains; a law of one's own
    composition (``ns.with_constraints(...)``) at its own gains."""
    if isinstance(law, SeekingLaw) and getattr(law, "spec", None) is None:
        gains = {k: float(v) for k, v in law.gains().items()}
        given = check_mapping("start", start, what="gains")
        unknown = set(given) - set(gains)
        if unknown:
            raise InputError(
                f"start names unknown gain(s) {sorted(unknown)}; the {law.kind} law's gains "
                f"are {sorted(gains)}"
            )
        law.with_gains(**given)  # (checks each value)
        start_g = {**gains, **{k: float(v) for k, v in given.items()}}
        return law.with_gains, law.kind, start_g, law
    spec = law_spec(law, name="law")
    if isinstance(law, SeekingLaw) and not law.input_map.is_direct:
        # a named law on robot players (ns.computed_torque(...)): its input map is kept
        def build(**gains: Any) -> SeekingLaw:
            return with_input_map(spec(**gains), law.input_map)

        return build, spec.name, spec.gains(start, name="start"), law
    return spec, spec.name, spec.gains(start, name="start"), None


def _chosen_by_auto(
    game: Any, base: SeekingLaw | None, graph: Any, parts: dict, start: Any
) -> dict[str, float]:
    """The gains that ``base`` leaves to ``"auto"`` (and ``start`` does not give), where the
    loop chooses them: where the search starts."""
    auto = {} if base is None else base.gradient_info.auto_gains()
    if not auto:
        return {}
    chosen = gains_loop(game, base, graph, **parts, name="tune").law.gains()
    return {k: float(chosen[k]) for k in auto if k not in dict(start or {})}


@renamed(kind="law")
def tune(
    game: AbstractGame,
    law: Any,
    graph: Graph | None = None,
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    seed: int = 0,
    maxiter: int = 40,
    popsize: int = 10,
    polish: int | None = None,
    x_star: Any = None,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> TuneResult:
    """Find gains that minimise the spectral abscissa within bounds.

    A seeded differential evolution (``scipy.optimize.differential_evolution``)
    in log-gain space, started from a population that includes ``start``,
    followed by a Nelder-Mead polish; the result is never worse than
    ``start``. Deterministic for a given ``seed``.

    Parameters
    ----------
    game
        The game.
    law
        A named law (``"observer"``, ``"filter"``, ``"distributed_observer"``,
        ``"distributed_filter"``, ``"velocity_feedback"``), its spec or the law itself
        (its old name ``kind=`` works for one more release).
    graph
        Communication graph (distributed laws).
    bounds
        ``{gain: (low, high)}`` with ``0 < low < high``; defaults to
        :data:`DEFAULT_BOUNDS` for any gain not given.
    start
        Starting gains (default: the ``nashseek reproduce`` defaults), clipped
        into the bounds.
    seed, maxiter, popsize
        The random seed and the budget of the differential evolution.
    polish
        The most iterations of the Nelder-Mead polish that follows it (default ``400`` per
        gain; ``0`` keeps the differential evolution's best).
    x_star
        The Nash equilibrium, if known.
    plants, measurement, actuator
        The loop's parts, as for :func:`nashseek.simulate` (what each does to the
        linearisation: :mod:`nashseek.analysis._loop`); not a prebuilt ``ClosedLoop``,
        whose law's gains are fixed (``tune`` varies them).
    """
    build, kind, start_g, base = _start(law, start)
    parts = dict(plants=plants, measurement=measurement, actuator=actuator)
    start_g.update(_chosen_by_auto(game, base, graph, parts, start))
    names = sorted(start_g)
    box = _gain_box(bounds, names, kind, start_g)
    seed = check_int("seed", seed, minimum=0)
    maxiter = check_int("maxiter", maxiter, minimum=1)
    popsize = check_int("popsize", popsize, minimum=1)
    polish = 400 * len(names) if polish is None else check_int("polish", polish, minimum=0)
    law = build(**start_g)
    loop = gains_loop(game, law, graph, **parts, name="tune")
    # (the loop's rest point: the Nash equilibrium, or the GNE of a constrained law)
    x_star = loop.rest_actions() if x_star is None else game.check_action("x_star", x_star)
    alpha = abscissa_function(loop, x_star)
    log_box = [(np.log(lo), np.log(hi)) for lo, hi in box]
    start_vec = np.clip(np.log([start_g[n] for n in names]), *np.array(log_box).T)

    count = 0

    def objective(logk: np.ndarray) -> float:
        nonlocal count
        count += 1
        value = alpha(dict(zip(names, np.exp(logk).tolist(), strict=True)))
        return value if np.isfinite(value) else 1e6

    start_value = objective(start_vec)
    import scipy.optimize  # (on first use: its import costs 0.35 s)

    de = scipy.optimize.differential_evolution(
        objective,
        log_box,
        seed=seed,
        maxiter=maxiter,
        popsize=popsize,
        x0=start_vec,
        polish=False,
        tol=1e-8,
        init="sobol" if len(names) > 1 else "latinhypercube",
    )
    best_x, best_f = de.x, de.fun
    if polish > 0:
        nm = scipy.optimize.minimize(
            objective,
            best_x,
            method="Nelder-Mead",
            bounds=log_box,
            options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": polish},
        )
        if nm.fun < best_f:
            best_x, best_f = nm.x, nm.fun
    if start_value <= best_f:
        best_x, best_f = start_vec, start_value
    gains = dict(zip(names, np.exp(best_x).tolist(), strict=True))
    return TuneResult(
        kind=kind,
        gains=gains,
        abscissa=float(best_f),
        start_gains={n: float(np.exp(v)) for n, v in zip(names, start_vec, strict=True)},
        start_abscissa=float(start_value),
        bounds=dict(zip(names, box, strict=True)),
        n_evaluations=count,
        seed=seed,
        base=base,
    )
