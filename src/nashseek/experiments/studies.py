"""Robustness studies on the paper's example: noise, switching, saturation, sampling.

Each study runs the five laws (or the ones it concerns) on the paper's game
with their ``nashseek reproduce`` gains and its default graph, and returns a
:class:`StudyReport`: the numbers behind its figures (``study.json``), the
figures themselves and a short table. :data:`STUDIES` names them, in one
place; ``nashseek study NAME`` runs one.

- ``velocity-noise``: steady-state RMS of ``‖x - x*‖`` against the intensity
  of white noise on the measured velocity, for the baseline that reads it and
  the two laws that never do.
- ``position-noise``: the same against noise on the measured positions, for
  all five laws.
- ``switching``: the distributed laws under a periodic schedule of two graphs,
  neither connected, whose union is the ring, against the dwell time.
- ``saturation``: the time to reach ``‖x - x*‖ < 1e-3`` against the input bound.
- ``sampling``: the longest stable sample period per law
  (:func:`~nashseek.analysis.max_sample_period`), and runs at 50% and 95% of it.
- ``communication``: the distributed laws' broadcasts against their accuracy
  (event-triggered and periodic), and their error against delay, loss and
  quantisation (:mod:`.communication_study`).

``quick`` (``nashseek study NAME --quick``, a first look) runs shorter horizons and two
values per sweep, and compiles one program per law: the runs of a study share their
structure (the noise studies run Euler-Maruyama, and every quick run keeps ``x`` and ``v``
alone).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import diffrax
import numpy as np

from .._validation import check_choice
from ..analysis.sampling import max_sample_period
from ..domain.equilibrium import nash_equilibrium
from ..domain.graph import Graph
from ..edge.batch import simulate_batch
from ..edge.simulate import simulate
from ..errors import InputError, SimulationError
from ..games import PAPER_X0, connectivity_game
from ..laws import LAWS
from ..models.actuator import saturation
from ..models.measurement import MeasurementNoise
from ..models.schedule import GraphSchedule
from ..plotting import new_axes, plot_distances, plot_sweep
from . import communication_study, model_free_study, robots_study
from .report import Report, save_report, table_number

__all__ = ["STUDIES", "Study", "StudyReport", "run", "save", "FIVE_LAWS"]


def _paper_order(name: str) -> tuple:
    """Centralized before distributed; in each, the full-state baseline first, then the
    laws in the order of the paper's theorems (Theorems 1-4), laws without one last."""
    spec = LAWS[name]
    theorem = spec.theorem.name if spec.theorem is not None else None
    return (spec.requires_graph, spec.velocity_free, theorem is None, theorem or "", name)


#: Every registered law (the five of the paper, and any law added in its own file), in
#: the paper's order (see :func:`_paper_order`).
FIVE_LAWS = tuple(sorted(LAWS, key=_paper_order))

#: The laws of the velocity-noise study: the centralized ones (the baseline that reads the
#: velocity, and the laws that never do).
VELOCITY_NOISE_LAWS = tuple(name for name in FIVE_LAWS if not LAWS[name].requires_graph)

#: The distributed laws.
DISTRIBUTED = tuple(name for name in FIVE_LAWS if LAWS[name].requires_graph)

Progress = Callable[[str], None]


@dataclass(frozen=True)
class StudyReport(Report):
    """What a study found (a :class:`~nashseek.experiments.report.Report`): ``results``
    are the numbers behind its figures (``study.json``), ``plots`` its figures by file
    stem, ``text`` its table."""

    name: str
    results: dict[str, Any]
    plots: dict[str, Any]
    text: str
    notes: list[str] = field(default_factory=list)

    def data(self) -> dict[str, Any]:
        """``study.json``: the study's name and its results."""
        return {"study.json": {"study": self.name, **self.results}}

    def figures(self) -> dict[str, Any]:
        return dict(self.plots)

    def table(self) -> str:
        return self.text


@dataclass(frozen=True)
class Study:
    """One named study: a title, the laws it runs (one progress step each), the function
    that runs it and what it runs on."""

    name: str
    title: str
    laws: tuple[str, ...]
    compute: Callable[..., StudyReport]
    #: what the study runs on
    subject: str = "the paper's example"


def _example():
    game = connectivity_game()
    return game, nash_equilibrium(game), np.asarray(PAPER_X0, dtype=float), Graph.ring(5)


def _law(name: str):
    return LAWS[name].default()


def _quiet(msg: str) -> None:
    pass


def _table(head: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(row: list[str]) -> str:
        pairs = enumerate(zip(row, widths, strict=True))
        cells = [c.rjust(w) if i else c.ljust(w) for i, (c, w) in pairs]
        return "  ".join(cells)

    return "\n".join([line(head), "-" * len(line(head)), *map(line, rows)])


#: What the quick studies' runs keep: ``x`` and ``v`` alone, all that the studies read
#: (the saved signals are then not computed: a smaller program, faster to build).
QUICK_SAVE = "plant"


# -- noise ---------------------------------------------------------------------
#: The SDE solver of the quick noise studies (the full ones run ``simulate``'s default,
#: ShARK): the strong order is not what a first look at the sweep needs.
QUICK_SDE_SOLVER = diffrax.Euler()


def _noise_study(name, signal, laws, quick, progress) -> StudyReport:
    game, x_star, x0, graph = _example()
    sigmas = np.geomspace(1e-3, 1.0, 2 if quick else 7)
    seeds = 2 if quick else 8
    t1, window = (3.0, 1.0) if quick else (20.0, 10.0)
    ts = np.linspace(t1 - window, t1, 201)
    # quick: Euler-Maruyama (a smaller program, a third of ShARK's work per step), x only
    solver = QUICK_SDE_SOLVER if quick else None
    save = QUICK_SAVE if quick else "trajectories"
    mean, low, high = {}, {}, {}
    kinds = set()
    for law_name in laws:
        law = _law(law_name)
        rms = np.empty((sigmas.size, seeds))
        for k, sigma in enumerate(sigmas):
            intensity: dict[str, Any] = {signal: float(sigma)}
            noise = MeasurementNoise(**intensity)
            batch = simulate_batch(
                game, law, x0, t1, ts=ts, noise=noise, seeds=np.arange(seeds), save=save,
                graph=graph if law.requires_graph else None, progress=False, solver=solver,
            )  # fmt: skip
            kinds.add(batch.stats["noise"])
            dist = np.linalg.norm(batch.x - x_star, axis=2)  # (seeds, T); NaN if failed
            rms[k] = np.sqrt(np.mean(dist**2, axis=1))
        mean[law_name] = rms.mean(axis=1)
        low[law_name], high[law_name] = rms.min(axis=1), rms.max(axis=1)
        first, last = table_number(mean[law_name][0]), table_number(mean[law_name][-1])
        progress(f"{law_name}: RMS {first} .. {last}")
    symbol = "v" if signal == "sigma_v" else "x"
    fig, _ = plot_sweep(
        sigmas, mean, spread={k: (low[k], high[k]) for k in mean},
        xlabel=rf"noise intensity $\sigma_{symbol}$",
        ylabel=rf"steady-state RMS of $\|x - x^*\|$ over $t \in [{t1 - window:g}, {t1:g}]$",
        title=f"Noise on the measured {'velocity' if symbol == 'v' else 'position'}",
    )  # fmt: skip
    rows = [[law_name, *(table_number(v) for v in mean[law_name])] for law_name in laws]
    table = _table(["law", *(f"σ={s:.2g}" for s in sigmas)], rows)
    data = {
        "sigma": sigmas.tolist(),
        "rms_error": {k: v.tolist() for k, v in mean.items()},
        "rms_error_min": {k: v.tolist() for k, v in low.items()},
        "rms_error_max": {k: v.tolist() for k, v in high.items()},
        "seeds": seeds,
        "window": [t1 - window, t1],
        "noise": kinds.pop() if len(kinds) == 1 else sorted(kinds),  # what ran
    }
    return StudyReport(name, data, {name.replace("-", "_"): fig}, table)


def velocity_noise(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """RMS error against white noise on the measured velocity: the baseline reads it,
    the observer and filter laws never do."""
    return _noise_study("velocity-noise", "sigma_v", VELOCITY_NOISE_LAWS, quick, progress)


def position_noise(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """RMS error against white noise on the measured positions, for all five laws."""
    return _noise_study("position-noise", "sigma_x", FIVE_LAWS, quick, progress)


# -- switching -------------------------------------------------------------------
def switching_graphs() -> list[Graph]:
    """Two graphs on the paper's five players, neither connected, whose union is the
    ring 1-2-3-4-5-1."""
    return [Graph.from_edges(5, [(0, 1), (2, 3)]), Graph.from_edges(5, [(1, 2), (3, 4), (4, 0)])]


def _padded_schedule(dwell: float, size: int) -> GraphSchedule:
    """:func:`switching_graphs` periodic at ``dwell``, its switch times padded past the
    horizon to ``size`` (the quick study's: the solver never reaches the extra ones, so the
    runs are those of the periodic schedule, and every dwell time runs one program)."""
    base = GraphSchedule.periodic(switching_graphs(), dwell)

    def switches(horizon: float):
        times, modes = base.switches(horizon)
        extra = max(size - times.size, 0)
        times = np.concatenate([times, horizon + 1.0 + np.arange(extra)])
        return times, np.concatenate([modes, np.full(extra, modes[-1])])

    return GraphSchedule(base.graphs, name=base.name, dwell_fn=switches,
                         horizon_hint=len(base.graphs) * dwell)  # fmt: skip


def switching(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """The distributed laws when the graph switches between two disconnected halves
    of the ring, against the dwell time on each."""
    game, x_star, x0, _ = _example()
    dwells = np.array([0.01, 1.0]) if quick else np.geomspace(0.01, 3.0, 6)
    t1 = 4.0 if quick else 30.0
    ts = np.linspace(0.0, t1, 601)
    laws = DISTRIBUTED
    save = QUICK_SAVE if quick else "signals"
    final = {k: np.full(dwells.size, np.nan) for k in laws}
    outcome: dict[str, list[str]] = {k: [] for k in laws}
    traces = {}
    for law_name in laws:
        law = _law(law_name)
        for k, dwell in enumerate(dwells):
            if quick:  # (the shortest dwell switches most: every run pads to its count)
                schedule = _padded_schedule(float(dwell), int(t1 / dwells.min()) + 1)
            else:
                schedule = GraphSchedule.periodic(switching_graphs(), float(dwell))
            try:
                res = simulate(game, law, x0, t1, graph=schedule, ts=ts, save=save)
            except SimulationError as err:
                outcome[law_name].append(f"diverged at t = {err.time:.3g}")
                continue
            d = res.distance_to(x_star)
            final[law_name][k] = d[-1]
            outcome[law_name].append("converged" if d[-1] < 1e-3 else "not converged")
            traces[(law_name, float(dwell))] = d
        progress(f"{law_name}: final errors {', '.join(table_number(v) for v in final[law_name])}")
    shown = [dwells[0], dwells[len(dwells) // 2], dwells[-1]]
    curves, styles = {}, {}
    for (law_name, dwell), d in traces.items():
        if dwell in shown:
            label = f"{LAWS[law_name].title}, dwell {dwell:.2g}"
            curves[label] = (ts, d)
            styles[label] = {"ls": ("-", "--", ":", "-.")[laws.index(law_name) % 4], "lw": 1.3}
    fig_t, _ = plot_distances(
        curves, new_axes(figsize=(6.4, 4.4))[1], styles=styles, legend={"fontsize": "x-small"},
        title="Switching between two disconnected halves of the ring",
    )  # fmt: skip
    fig_s, _ = plot_sweep(dwells, final, xlabel="dwell time on each graph",
                          ylabel=rf"$\|x(t_1) - x^*\|$ at $t_1 = {t1:g}$",
                          title="Final error against the dwell time")  # fmt: skip
    rows = [[law_name, *(table_number(v) for v in final[law_name])] for law_name in laws]
    table = _table(["law", *(f"dwell={d:.2g}" for d in dwells)], rows)
    data = {
        "dwell": dwells.tolist(),
        "t1": t1,
        "graphs": [[list(e) for e in g.edges] for g in switching_graphs()],
        "each_connected": [bool(c) for c in
                           GraphSchedule.periodic(switching_graphs(), 1.0).each_connected],
        "final_error": {k: v.tolist() for k, v in final.items()},
        "outcome": outcome,
    }  # fmt: skip
    return StudyReport("switching", data, {"switching_distance": fig_t, "switching_final": fig_s},
                       table)  # fmt: skip


# -- saturation --------------------------------------------------------------------
def _first_below(t: np.ndarray, d: np.ndarray, level: float) -> float:
    """The first time after which ``d`` stays below ``level`` (inf if it never does)."""
    above = np.flatnonzero(d >= level)
    if above.size == 0:
        return float(t[0])
    if above[-1] == d.size - 1:
        return float("inf")
    return float(t[above[-1] + 1])


#: The input bound of the quick saturation study's unbounded runs: far above any input the
#: laws command on the paper's example (at most about 10 there).
QUICK_NEVER_REACHED = 1e12


def saturation_study(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """Time to reach ``‖x - x*‖ < 1e-3`` against the input bound ``ū`` (clip)."""
    game, x_star, x0, graph = _example()
    bounds = np.array([2.0, 5.0]) if quick else np.geomspace(0.05, 5.0, 9)
    t1 = 20.0 if quick else 200.0
    ts = np.linspace(0.0, t1, 801 if quick else 4001)
    level = 1e-3
    reach = {k: np.full(bounds.size, np.inf) for k in FIVE_LAWS}
    outcome: dict[str, list[str]] = {k: [] for k in FIVE_LAWS}
    free = {}
    # quick: the unbounded law runs as the clipped one with a bound it never reaches (the
    # same equations; one compiled program per law instead of two)
    unbounded = saturation(QUICK_NEVER_REACHED) if quick else None
    save = QUICK_SAVE if quick else "signals"
    for law_name in FIVE_LAWS:
        law = _law(law_name)
        g = graph if law.requires_graph else None
        res = simulate(game, law, x0, t1, graph=g, ts=ts, save=save, actuator=unbounded)
        free[law_name] = _first_below(ts, res.distance_to(x_star), level)
        for k, bound in enumerate(bounds):
            try:
                res = simulate(game, law, x0, t1, graph=g, ts=ts, save=save,
                               actuator=saturation(float(bound)))  # fmt: skip
            except SimulationError as err:
                outcome[law_name].append(f"diverged at t = {err.time:.3g}")
                continue
            reach[law_name][k] = _first_below(ts, res.distance_to(x_star), level)
            outcome[law_name].append("reached" if np.isfinite(reach[law_name][k]) else
                                     f"not within {level:g} by t1")  # fmt: skip
        progress(f"{law_name}: {table_number(reach[law_name][0])} s at ū={bounds[0]:g}, "
                 f"{table_number(free[law_name])} s unbounded")  # fmt: skip
    fig, _ = plot_sweep(bounds, reach, xlabel=r"input bound $\bar u$ (clip)",
                         ylabel=r"time to reach $\|x - x^*\| < 10^{-3}$",
                         title="Bounded inputs", logy=True, levels=free)  # fmt: skip
    rows = [[k, *(table_number(v) for v in reach[k]), table_number(free[k])] for k in FIVE_LAWS]
    table = _table(["law", *(f"ū={b:.2g}" for b in bounds), "unbounded"], rows)
    as_json = lambda a: [None if not np.isfinite(v) else float(v) for v in a]  # noqa: E731
    data = {
        "bound": bounds.tolist(),
        "level": level,
        "t1": t1,
        "time_to_reach": {k: as_json(v) for k, v in reach.items()},
        "time_to_reach_unbounded": {k: free[k] for k in FIVE_LAWS},
        "outcome": outcome,
        "note": "null: not within 1e-3 by t1, or diverged (see outcome)",
    }
    return StudyReport("saturation", data, {"saturation": fig}, table)


# -- sampling ------------------------------------------------------------------------
def sampling(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """The longest stable sample period per law, and runs at 50% and 95% of it."""
    game, x_star, x0, graph = _example()
    t1 = 8.0 if quick else 30.0
    ts = np.linspace(0.0, t1, 801 if quick else 1501)
    save = QUICK_SAVE if quick else "auto"
    periods: dict[str, float] = {}
    finals: dict[str, dict[str, float]] = {}
    exact = True
    curves, styles = {}, {}
    for k, law_name in enumerate(FIVE_LAWS):
        law = _law(law_name)
        g = graph if law.requires_graph else None
        bound = max_sample_period(game, law, g, rtol=1e-4 if quick else 1e-6)
        periods[law_name] = bound.period
        exact = exact and bool(bound.exact)
        finals[law_name] = {}
        for frac, style in ((0.5, "-"), (0.95, "--")):
            res = simulate(game, law, x0, t1, graph=g, ts=ts, sample_period=frac * bound.period,
                           save=save)  # fmt: skip
            d = res.distance_to(x_star)
            finals[law_name][str(frac)] = float(d[-1])
            label = f"{LAWS[law_name].title}, {frac:.0%}"
            curves[label] = (ts, d)
            styles[label] = {"ls": style, "lw": 1.2, "color": f"C{k}"}
        progress(f"{law_name}: Ts* = {bound.period:.4g}")
    fig, _ = plot_distances(
        curves, new_axes(figsize=(6.4, 4.4))[1], styles=styles,
        title=r"Sampled-data control at 50% (solid) and 95% (dashed) of $T_s^*$",
        legend={"fontsize": "x-small", "ncol": 2},
    )  # fmt: skip
    rows = [[k, f"{periods[k]:.4g}", *(table_number(finals[k][q]) for q in ("0.5", "0.95"))]
            for k in FIVE_LAWS]  # fmt: skip
    table = _table(["law", "Ts*", f"|x-x*| at t={t1:g}, 50%", "95%"], rows)
    data = {"max_sample_period": periods, "t1": t1, "final_error": finals,
            "exact": exact}  # fmt: skip
    return StudyReport("sampling", data, {"sampling": fig}, table)


# -- communication -------------------------------------------------------------------
def communication(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """Broadcasts against accuracy, and the error against delay, loss and quantisation,
    for the distributed laws (see :mod:`.communication_study`)."""
    data, plots, text = communication_study.compute(quick=quick, progress=progress)
    return StudyReport("communication", data, plots, text)


# -- model-free ---------------------------------------------------------------------
def model_free(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """Extremum seeking from measured costs against the model-based laws, the residual
    against the dither amplitude and against noise (see :mod:`.model_free_study`)."""
    data, plots, text = model_free_study.compute(quick=quick, progress=progress)
    return StudyReport("model-free", data, plots, text)


# -- robots ---------------------------------------------------------------------------
def robots(*, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """Five two-link arms: computed torque and passivity-based seeking against the
    double-integrator idealisation, with model error and position noise (see
    :mod:`.robots_study`)."""
    data, plots, text = robots_study.compute(quick=quick, progress=progress)
    return StudyReport("robots", data, plots, text)


#: Every study by its command-line name.
STUDIES: dict[str, Study] = {
    s.name: s
    for s in (
        Study(
            "velocity-noise", "noise on the measured velocity", VELOCITY_NOISE_LAWS, velocity_noise
        ),
        Study("position-noise", "noise on the measured positions", FIVE_LAWS, position_noise),
        Study("switching", "switching graphs, none connected on its own", DISTRIBUTED, switching),
        Study("saturation", "bounded inputs", FIVE_LAWS, saturation_study),
        Study("sampling", "sampled-data control", FIVE_LAWS, sampling),
        Study(
            "communication",
            "triggered, delayed, lossy and quantised broadcasts",
            communication_study.LAWS_OF_STUDY,
            communication,
        ),  # fmt: skip
        Study(
            "model-free",
            "extremum seeking from measured costs",
            model_free_study.LAWS_OF_STUDY,
            model_free,
        ),
        Study(
            "robots",
            "two-link arms: computed torque, passivity-based, the idealisation",
            robots_study.LAWS_OF_STUDY,
            robots,
            subject="a team of five two-link arms",
        ),
    )
}


def run(name: str, *, quick: bool = False, progress: Progress = _quiet) -> StudyReport:
    """Run the study ``name`` (one of :data:`STUDIES`)."""
    name = check_choice("study", name, tuple(STUDIES))
    if not isinstance(quick, bool):
        raise InputError(f"quick must be True or False, got {quick!r}")
    return STUDIES[name].compute(quick=quick, progress=progress)


def save(
    report: StudyReport, out_dir: str | os.PathLike, *, dpi: int = 200, force: bool = False
) -> list[Path]:
    """Write the figures (PNG and PDF) and ``study.json``, all together or not at all
    (:func:`~nashseek.experiments.report.save_report`); returns the paths."""
    if not isinstance(report, StudyReport):
        raise InputError(f"report must be a StudyReport, got {type(report).__name__}")
    return save_report(report, out_dir, dpi=dpi, force=force)
