"""Analysis of the paper's example: theorem bounds versus actual stability.

For each of the four laws on the paper's game and the default graph:

1. the theorem-certified minimum gains (Theorems 1-4, decided exactly);
2. whether the ``nashseek reproduce`` defaults satisfy the theorem;
3. the spectral abscissa of the defaults (their true local rate);
4. gains tuned for the fastest local convergence, and their rate;
5. a stability map over two gains with the certified region;
6. simulated ``‖x - x*‖`` for the defaults, the tuned and a certified gain set.

Certified gains are large (``k1 ≈ 4·10⁴`` and consensus gains up to
``10¹³`` on this example), so their simulations are stiff: the solver is
chosen from the linearisation (:func:`nashseek.analysis.stiffness`), and the
implicit ``Kvaerno5`` runs at ``rtol = 1e-5, atol = 1e-7``, because with
eigenvalues near ``10¹³`` rounding in its Newton iterations stops tighter
tolerances from being met.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import check_int, check_real
from ..analysis import (
    StabilityMap,
    game_constants,
    spectral_abscissa,
    stability_map,
    stiffness,
    theorem_conditions,
    theorem_gains,
    tune,
)
from ..analysis.theorems import leader_follower_lambda
from ..domain.equilibrium import nash_equilibrium
from ..domain.graph import Graph
from ..edge.result import SimulationResult
from ..edge.simulate import simulate
from ..errors import InputError
from ..games import PAPER_X0, connectivity_game
from ..laws import LAWS
from ..plotting import new_grid, plot_distances, plot_stability_map
from . import paper
from .report import Report, save_report

__all__ = [
    "LawAnalysis",
    "AnalysisReport",
    "run",
    "save",
    "STIFF_TOLERANCES",
    "QUICK_TUNING",
    "QUICK_CERTIFIED_RUNS",
    "QUICK_SAVED_TIMES",
]

#: Tolerances used with the implicit solver for stiff (certified) gain sets.
STIFF_TOLERANCES = {"rtol": 1e-5, "atol": 1e-7}
#: The tuning budget of ``run(quick=True)`` (``nashseek analyze --quick``): a short search
#: and polish (the full run's polish alone evaluates the filter law's spectrum ~1500 times).
QUICK_TUNING = {"maxiter": 3, "popsize": 4, "polish": 20}
#: The saved times of each simulation of ``run(quick=True)`` (the full run's: 401). Its explicit
#: runs also take :func:`~nashseek.simulate`'s default ``max_steps`` (the full run's and the
#: stiff runs': 400 000), so that each is the program of a plain ``simulate(game, law, x0, t1,
#: graph=graph, n_points=201)`` of its law, one that a test session compiles once for all.
QUICK_SAVED_TIMES = 201
#: The laws whose certified gains ``run(quick=True)`` simulates: the stiffest one (consensus
#: gains near 1e13). Each certified run compiles an implicit solver (about 15 s); the other
#: laws' certified runs are reported with the solver they would use, and "skipped".
QUICK_CERTIFIED_RUNS = ("distributed_filter",)


@dataclass(frozen=True)
class LawAnalysis:
    """Everything the analysis found for one law."""

    kind: str
    theorem: str
    default_gains: dict[str, float]
    default_satisfies: bool
    default_reasons: list[str]
    default_abscissa: float
    certified_gains: dict[str, float]
    certified_bounds: dict[str, float]
    epsilons: dict[str, float]
    certified_abscissa: float
    tuned_gains: dict[str, float]
    tuned_abscissa: float
    solvers: dict[str, str]
    simulations: dict[str, SimulationResult]
    stability_map: StabilityMap
    #: why a gain set in ``solvers`` has no simulation (``run(quick=True)``), by label
    skipped: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class AnalysisReport(Report):
    """The analysis of all four laws on the paper's example (a
    :class:`~nashseek.experiments.report.Report`: see :func:`save` for its files)."""

    x_star: np.ndarray
    graph: Graph
    constants: dict[str, Any]
    laws: dict[str, LawAnalysis]
    t1: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "game": "connectivity game of the paper (Section V), 5 players in R^2",
            "graph_edges": [list(e) for e in self.graph.edges],
            "nash_equilibrium": self.x_star.tolist(),
            "constants": self.constants,
            "t1": self.t1,
            "laws": {k: _law_dict(v, self.x_star) for k, v in self.laws.items()},
        }

    def data(self) -> dict[str, Any]:
        """``analysis.json``: :meth:`to_dict`."""
        return {"analysis.json": self.to_dict()}

    def figures(self) -> dict[str, Any]:
        """``stability_map_<law>`` per law and ``convergence`` (every law's distances)."""
        figs = {}
        for kind, la in self.laws.items():
            figs[f"stability_map_{kind}"], _ = plot_stability_map(la.stability_map)
        figs["convergence"] = _convergence(self)
        return figs

    def table(self) -> str:
        c = self.constants
        lines = [
            f"game constants (exact): m = {c['m']:.4g}, h = {c['h']:.4g}, "
            f"max l_i = {max(c['l']):.4g}, N = {c['N']}, c = h*sqrt(N)*max l_i + 1 = "
            f"{c['c']:.4g}, lambda_min(L x I + A0) = {c['lambda_min']:.4g}",
            "",
        ]
        head = (
            f"{'law':<21} {'theorem':<9} {'certified minimum gains':<30} "
            f"{'defaults ok?':<12} {'rate(def)':>9} {'rate(tuned)':>11} {'rate(cert)':>10}  "
            "tuned gains"
        )
        lines += [head, "-" * len(head)]
        for name, la in self.laws.items():
            mins = ", ".join(f"{k}>{v:.3g}" for k, v in la.certified_bounds.items())
            tuned = ", ".join(f"{k}={v:.3g}" for k, v in la.tuned_gains.items())
            lines.append(
                f"{name:<21} {la.theorem:<9} {mins:<30} "
                f"{'yes' if la.default_satisfies else 'no':<12} "
                f"{-la.default_abscissa:>9.3f} {-la.tuned_abscissa:>11.3f} "
                f"{-la.certified_abscissa:>10.3f}  {tuned}"
            )
        lines.append("")
        lines.append(
            "rate = -spectral abscissa of the closed loop at the Nash equilibrium "
            "(exact: the game is quadratic)"
        )
        for name, la in self.laws.items():
            if "certified" in la.skipped:
                lines.append(
                    f"  {name}: certified run skipped ({la.skipped['certified']}); it would use "
                    f"{la.solvers['certified']}"
                )
            else:
                lines.append(f"  {name}: certified run used {la.solvers['certified']}")
        return "\n".join(lines)


def _law_dict(la: LawAnalysis, x_star: np.ndarray) -> dict[str, Any]:
    def fin(v):
        return v if np.isfinite(v) else "inf"

    return {
        "theorem": la.theorem,
        "certified_minimum_gains": {k: fin(v) for k, v in la.certified_bounds.items()},
        "defaults": {
            "gains": la.default_gains,
            "satisfies_theorem": la.default_satisfies,
            "why_not": la.default_reasons,
            "spectral_abscissa": la.default_abscissa,
            "rate": -la.default_abscissa,
        },
        "certified": {
            "gains": la.certified_gains,
            "epsilons": la.epsilons,
            "spectral_abscissa": la.certified_abscissa,
            "rate": -la.certified_abscissa,
        },
        "tuned": {
            "gains": la.tuned_gains,
            "spectral_abscissa": la.tuned_abscissa,
            "rate": -la.tuned_abscissa,
        },
        "simulations": {
            label: {
                "solver": la.solvers[label],
                "final_x_error": float(res.distance_to(x_star)[-1]),
                "solver_steps": res.stats["num_steps"],
            }
            for label, res in la.simulations.items()
        }
        | {
            label: {"solver": la.solvers[label], "skipped": why}
            for label, why in la.skipped.items()
        },
    }


def _solver_for(game, law, graph, t1) -> tuple[dict[str, Any], str]:
    """The options of :func:`simulate` for one gain set, and the label that says why."""
    st = stiffness(game, law, graph, t1=t1)
    options: dict[str, Any] = {"solver": st.solver}
    label = st.reason
    if st.solver != "tsit5":
        options.update(STIFF_TOLERANCES)
        label += f" at rtol={STIFF_TOLERANCES['rtol']:g}, atol={STIFF_TOLERANCES['atol']:g}"
    return options, label


def _simulate_gains(game, law, graph, x0, t1, ts, quick=False) -> tuple[SimulationResult, str]:
    options, label = _solver_for(game, law, graph, t1)
    if not (quick and options["solver"] == "tsit5"):  # (quick: see QUICK_SAVED_TIMES)
        options["max_steps"] = 400_000
    res = simulate(game, law, x0, t1, graph=graph, ts=ts, **options)
    return res, label


def _analyse_law(
    kind, game, graph, K, x_star, x0, t1, ts, map_points, seed, budget, say, *, quick=False
) -> LawAnalysis:
    """Everything :func:`run` finds for one law."""
    spec = LAWS[kind]
    distributed = spec.requires_graph
    G = graph if distributed else None
    default = spec(**paper.DEFAULT_GAINS[kind])
    say(f"{kind}: theorem check and certified gains")
    check = theorem_conditions(game, default, G, constants=K)
    cert = theorem_gains(game, kind, G, constants=K)
    cert_law = cert.law()
    a_default = spectral_abscissa(game, default, G)
    a_cert = spectral_abscissa(game, cert_law, G)
    say(f"{kind}: tuning (seed {seed})")
    tuned = tune(game, kind, G, seed=seed, x_star=x_star, **budget)
    say(f"{kind}: stability map ({map_points}x{map_points})")
    smap = stability_map(
        game,
        kind,
        G,
        n=map_points,
        constants=K,
        x_star=x_star,
        x_range=(0.1, 1e6),
        y_range=(1.0, 1e14) if distributed else (0.1, 1e6),
        tied=dict(spec.map_ties) or None,
        points={"default": default.gains(), "tuned": tuned.gains, "certified": cert.gains},
    )
    say(f"{kind}: simulating default, tuned and certified gains")
    sims, solvers, skipped = {}, {}, {}
    for label, law in (
        ("default", default),
        ("tuned", tuned.law()),
        ("certified", cert_law),
    ):
        if label == "certified" and quick and kind not in QUICK_CERTIFIED_RUNS:
            solvers[label] = _solver_for(game, law, G, t1)[1]
            skipped[label] = f"--quick simulates the certified gains of {QUICK_CERTIFIED_RUNS}"
            continue
        sims[label], solvers[label] = _simulate_gains(game, law, G, x0, t1, ts, quick)
    assert spec.theorem is not None  # (each of the paper's four laws has one)
    return LawAnalysis(
        kind=kind,
        theorem=spec.theorem.name,
        default_gains=default.gains(),
        default_satisfies=check.satisfied,
        default_reasons=check.reasons,
        default_abscissa=a_default,
        certified_gains=cert.gains,
        certified_bounds=cert.bounds,
        epsilons=cert.epsilons,
        certified_abscissa=a_cert,
        tuned_gains=tuned.gains,
        tuned_abscissa=tuned.abscissa,
        solvers=solvers,
        simulations=sims,
        stability_map=smap,
        skipped=skipped,
    )


def run(
    *,
    graph: Graph | None = None,
    t1: float = paper.DEFAULT_T1,
    map_points: int = 25,
    seed: int = 0,
    kinds: tuple[str, ...] = paper.LAW_NAMES,
    on_progress: Callable[[str], None] | None = None,
    quick: bool = False,
) -> AnalysisReport:
    """Analyse the four laws on the paper's example (see the module docstring).

    ``quick`` tunes with a smaller search (:data:`QUICK_TUNING` instead of
    :func:`~nashseek.analysis.tune`'s defaults), simulates the certified gains of
    :data:`QUICK_CERTIFIED_RUNS` only (the others are reported with their solver and
    ``"skipped"``) and saves :data:`QUICK_SAVED_TIMES` times of each run: a smoke run whose
    tuned gains are still never worse than the defaults, but may be further from the best.
    """
    t1 = check_real("t1", t1, positive=True)
    if not isinstance(quick, bool):
        raise InputError(f"quick must be True or False, got {quick!r}")
    budget = QUICK_TUNING if quick else {}
    map_points = check_int("map_points", map_points, minimum=2)
    seed = check_int("seed", seed, minimum=0)
    unknown = [k for k in kinds if k not in paper.LAW_NAMES]
    if unknown:
        raise InputError(f"kinds must be among {paper.LAW_NAMES}, got {unknown}")
    say = on_progress or (lambda msg: None)
    game = connectivity_game()
    graph = paper.default_graph() if graph is None else graph
    x_star = nash_equilibrium(game)
    x0 = np.asarray(PAPER_X0)
    K = game_constants(game)
    lam = leader_follower_lambda(graph, game)
    ts = np.linspace(0.0, t1, QUICK_SAVED_TIMES if quick else 401)
    laws: dict[str, LawAnalysis] = {}
    for kind in kinds:
        laws[kind] = _analyse_law(
            kind, game, graph, K, x_star, x0, t1, ts, map_points, seed, budget, say, quick=quick
        )
    constants = {**K.to_dict(), "lambda_min": lam}
    return AnalysisReport(x_star=x_star, graph=graph, constants=constants, laws=laws, t1=t1)


def save(
    report: AnalysisReport, out_dir: str | os.PathLike, *, dpi: int = 200, force: bool = False
) -> list[Path]:
    """Write ``analysis.json``, the stability maps and the convergence figure (all
    together or not at all: :func:`~nashseek.experiments.report.save_report`)."""
    if not isinstance(report, AnalysisReport):
        raise InputError(f"report must be an AnalysisReport, got {type(report).__name__}")
    return save_report(report, out_dir, dpi=dpi, force=force)


#: The line style of each simulated gain set in the convergence figure.
_STYLES = {"default": "-", "tuned": "--", "certified": ":"}


def _convergence(report: AnalysisReport):
    """One panel per law: ``‖x(t) - x*‖`` for its default, tuned and certified gains."""
    fig, axes = new_grid(len(report.laws), ncols=2, panel_size=(5.2, 3.8))
    for ax, (kind, la) in zip(axes, report.laws.items(), strict=True):
        curves, styles = {}, {}
        for label, res in la.simulations.items():
            gains = ", ".join(f"{k}={v:.3g}" for k, v in res.law.gains().items())
            name = f"{label}: {gains}"
            curves[name] = (res.t, res.distance_to(report.x_star))
            styles[name] = {"ls": _STYLES[label], "lw": 1.6}
        plot_distances(curves, ax, styles=styles, title=LAWS[kind].title, ylim=(1e-12, 10),
                       legend={"fontsize": "x-small", "loc": "upper right"})  # fmt: skip
    return fig
