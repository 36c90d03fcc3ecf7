"""The paper's numerical example (Section V), with all four laws.

The paper gives neither its simulation gains nor its communication graph, so
nashseek fixes documented defaults:

- **Graph**: the ring 1-2-3-4-5-1 (:func:`default_graph`): the sparsest
  connected graph in which every player has two neighbours, so no single link
  failure disconnects it.
- **Gains** (:data:`DEFAULT_GAINS`): ``k1 = 4`` for every law, which puts the
  slowest plant modes at rate ``k1/2 = 2``; observer poles (roots of
  ``s² + k2 s + k3``) at ``-2.8`` and ``-7.2``; filter cut-off ``k2 = 40 = 10 k1``
  so that ``y`` tracks ``v`` (Theorem 2 asks ``k2 > k1``); consensus gain 200,
  fast enough that the estimates ``z`` settle well before the actions (on
  this ring, consensus gains below about 50 are unstable).
- **Horizon**: ``t1 = 10``: long enough that every law ends with ``‖x - x*‖``
  and ``‖v‖`` below ``1e-5`` (a 10x margin on ``1e-4``), short enough that
  the figures show the transient.

Compute (:func:`run`) is separate from writing files (:func:`save`).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import check_int, check_real
from ..domain.equilibrium import nash_equilibrium
from ..domain.graph import Graph
from ..edge.result import SimulationResult
from ..edge.simulate import simulate
from ..errors import InputError
from ..games import PAPER_X0, connectivity_game
from ..laws import LAWS, SeekingLaw
from ..plotting import animate as write_animation
from ..plotting import (
    plot_distance,
    plot_graph,
    plot_plane,
    plot_positions,
    plot_velocities,
)
from .report import MAX_DPI, MIN_DPI, DrawingAhead, Report, save_report

__all__ = [
    "DEFAULT_GAINS",
    "DEFAULT_T1",
    "LAW_NAMES",
    "MAX_SAVED_TIMES",
    "PAPER_NASH_EQUILIBRIUM",
    "PaperExample",
    "default_graph",
    "default_laws",
    "run",
    "save",
    "saved_times",
]

#: The Nash equilibrium as printed in the paper (3 decimals, for comparison only).
PAPER_NASH_EQUILIBRIUM = (
    -0.363, -0.235, -0.307, -0.426, -0.227, -0.206, -0.329, -0.347, -0.370, -0.372,
)  # fmt: skip

#: Output names of the four laws, in the paper's order.
LAW_NAMES = ("observer", "filter", "distributed_observer", "distributed_filter")

#: Default gains of the four laws (the paper's gain names; each law's ``LawSpec``).
DEFAULT_GAINS: dict[str, dict[str, float]] = {k: dict(LAWS[k].default_gains) for k in LAW_NAMES}

#: Default simulation horizon.
DEFAULT_T1 = 10.0

#: Sampling step of the recorded trajectories (and of the CSV rows).
DEFAULT_DT = 0.01

#: Most recorded times per law (``t1 / dt + 1``): 10^6 times, 80 MB of ``x`` and ``v`` per
#: law, at most ``t1 = 10^4`` at the default ``dt``.
MAX_SAVED_TIMES = 1_000_000


def saved_times(t1: float, dt: float = DEFAULT_DT) -> np.ndarray:
    """Every ``dt``, ending exactly at ``t1`` (at least the two end points); a horizon
    that would save more than :data:`MAX_SAVED_TIMES` is refused, naming ``t1``."""
    count = t1 / dt
    if not count < MAX_SAVED_TIMES:  # (inf and overflow included)
        raise InputError(
            f"t1 = {t1:g} would record {count:.3g} times (one every dt = {dt:g}), more than "
            f"{MAX_SAVED_TIMES}: use t1 <= {MAX_SAVED_TIMES * dt:g} (or a larger dt)"
        )
    return np.linspace(0.0, t1, max(2, int(np.ceil(count - 1e-9)) + 1))


def default_graph() -> Graph:
    """The default 5-player communication graph: the ring 1-2-3-4-5-1."""
    return Graph.ring(5)


def default_laws(gains: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, SeekingLaw]:
    """The four laws with :data:`DEFAULT_GAINS`, updated by ``gains`` per law."""
    unknown = set(gains or {}) - set(LAW_NAMES)
    if unknown:
        raise InputError(f"gains names unknown law(s) {sorted(unknown)}; laws are {LAW_NAMES}")
    return {
        name: LAWS[name](**LAWS[name].gains((gains or {}).get(name), name=f"gains[{name!r}]"))
        for name in LAW_NAMES
    }


@dataclass(frozen=True)
class PaperExample(Report):
    """Results of the paper's example: one simulation per law (a
    :class:`~nashseek.experiments.report.Report`: see :func:`save` for its files)."""

    x_star: np.ndarray
    x0: np.ndarray
    graph: Graph
    t1: float
    results: dict[str, SimulationResult]

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json``."""
        runs = {}
        for name, res in self.results.items():
            runs[name] = {
                "gains": res.law.gains(),
                "t1": float(res.t[-1]),
                "final_x": np.asarray(res.final_x).tolist(),
                "final_v": np.asarray(res.final_v).tolist(),
                "x_error": float(np.linalg.norm(np.asarray(res.final_x) - self.x_star)),
                "v_norm": float(np.linalg.norm(np.asarray(res.final_v))),
            }
        return {
            "nash_equilibrium": self.x_star.tolist(),
            "graph_edges": [list(e) for e in self.graph.edges],
            "x0": self.x0.tolist(),
            "runs": runs,
        }

    def data(self) -> dict[str, Any]:
        """``<law>.csv`` per law (:meth:`~nashseek.SimulationResult.to_csv`), ``summary.json``."""
        csvs = {f"{name}.csv": res.to_csv for name, res in self.results.items()}
        return {**csvs, "summary.json": self.summary()}

    def figures(self) -> dict[str, Any]:
        """Per law its actions, velocities and the sensors' plane; the graph; the distances."""
        return self.figures_except(())

    def figures_except(self, stems: Iterable[str]) -> dict[str, Any]:
        """:meth:`figures` but those of ``stems``, which are not drawn."""
        skip = set(stems)
        figs = {}
        for name, res in self.results.items():
            if not skip.issuperset(law_figure_stems(name)):
                figs.update(law_figures(name, res, self.x_star))
        if "graph" not in skip:
            figs["graph"] = graph_figure(self.graph)
        if "distance" not in skip:
            figs["distance"], _ = plot_distance(
                self.results, self.x_star, title="Distance to the Nash equilibrium"
            )
        return {stem: fig for stem, fig in figs.items() if stem not in skip}

    def table(self) -> str:
        """A plain-text table of final errors against both equilibria."""
        paper = np.asarray(PAPER_NASH_EQUILIBRIUM)
        head = (
            f"{'law':<22} {'equations':<12} {'|x-x*|':>10} {'|x-x*_paper|':>13} {'|v|':>10}  gains"
        )
        lines = [head, "-" * len(head)]
        for name, res in self.results.items():
            gains = ", ".join(f"{k}={v:g}" for k, v in res.law.gains().items())
            lines.append(
                f"{name:<22} {res.law.equations:<12} "
                f"{np.linalg.norm(np.asarray(res.final_x) - self.x_star):>10.2e} "
                f"{np.linalg.norm(res.final_x - paper):>13.2e} "
                f"{np.linalg.norm(np.asarray(res.final_v)):>10.2e}  {gains}"
            )
        lines.append("")
        lines.append("x* (computed): " + np.array2string(self.x_star, precision=6))
        lines.append("x* (paper):    " + np.array2string(paper, precision=3))
        lines.append(
            f"max |x*_computed - x*_paper| = {np.max(np.abs(self.x_star - paper)):.2e} "
            "(the paper prints 3 decimals)"
        )
        return "\n".join(lines)


def law_figure_stems(name: str) -> tuple[str, ...]:
    """The stems of one law's figures in the report (:func:`law_figures`)."""
    return (f"{name}_positions", f"{name}_velocities", f"{name}_plane")


def law_figures(name: str, res: SimulationResult, x_star: np.ndarray) -> dict[str, Any]:
    """One law's figures by stem: its actions, velocities and the sensors' plane."""
    title = LAWS[name].title
    positions, velocities, plane = law_figure_stems(name)
    # links only where the law uses the graph (the centralised laws do not), drawn at the
    # start, where they can be told apart (the sensors end in a tight cluster)
    links = "start" if LAWS[name].requires_graph else None
    plane_title = f"Sensors in the plane: {title}"
    return {
        positions: plot_positions(res, x_star=x_star, title=f"Actions: {title}")[0],
        velocities: plot_velocities(res, title=f"Velocities: {title}")[0],
        plane: plot_plane(res, x_star=x_star, title=plane_title, links=links)[0],
    }


def graph_figure(graph: Graph) -> Any:
    """The communication graph's figure."""
    return plot_graph(graph, title=f"Communication graph: {graph.name}")[0]


def run(
    *,
    graph: Graph | None = None,
    gains: Mapping[str, Mapping[str, float]] | None = None,
    t1: float = DEFAULT_T1,
    dt: float = DEFAULT_DT,
    on_result: Callable[[str, SimulationResult], None] | None = None,
    save: Any = "plant",
    threads: int = 1,
    ahead: DrawingAhead | None = None,
    **simulate_options: Any,
) -> PaperExample:
    """Simulate the paper's example with all four laws.

    Parameters
    ----------
    graph
        Communication graph for the distributed laws (default :func:`default_graph`).
    gains
        Per-law gain overrides, e.g. ``{"filter": {"k2": 20}}``.
    t1, dt
        Horizon and recording step.
    on_result
        Called as ``on_result(name, result)`` after each law (e.g. to report progress).
    save
        What each run keeps (:class:`~nashseek.Save`): by default ``"plant"``, ``x`` and
        ``v`` alone, which is all that the figures, the CSV files and the summary show
        (and a smaller program to compile); ``"all"`` keeps the inputs, the estimator
        states and the parts' signals too.
    threads
        How many laws are solved at once (``nashseek reproduce`` uses 2): XLA compiles one
        law's program while Python traces the next one's, so two threads take about a fifth
        off the solves on two cores. The results are the same; ``on_result`` is still called
        in the order of the laws, from the calling thread.
    ahead
        Figures drawn while the next laws are solved (``nashseek reproduce``): each law's
        figures, and then the graph's, are handed to ``ahead``
        (:class:`~nashseek.experiments.report.DrawingAhead`) as soon as that law is solved;
        pass the same object to :func:`save`.
    simulate_options
        Passed on to :func:`nashseek.simulate` (``solver``, ``rtol``, ...).
    """
    t1 = check_real("t1", t1, positive=True)
    dt = check_real("dt", dt, positive=True)
    if graph is not None and not isinstance(graph, Graph):
        raise InputError(f"graph must be a nashseek Graph or None, got {type(graph).__name__}")
    game = connectivity_game()
    graph = default_graph() if graph is None else graph
    laws = default_laws(gains)
    x_star = nash_equilibrium(game)
    ts = saved_times(t1, dt)
    x0 = np.asarray(PAPER_X0, dtype=float)
    threads = check_int("threads", threads, minimum=1)

    def solve(law: SeekingLaw) -> SimulationResult:
        return simulate(game, law, x0, t1, graph=graph, ts=ts, save=save, **simulate_options)

    results = {}
    with ThreadPoolExecutor(threads) as pool:
        futures = {name: pool.submit(solve, law) for name, law in laws.items()}
        try:
            for name, future in futures.items():
                results[name] = future.result()
                if ahead is not None:
                    ahead.draw(functools.partial(law_figures, name, results[name], x_star))
                if on_result is not None:
                    on_result(name, results[name])
            if ahead is not None:
                ahead.draw(lambda: {"graph": graph_figure(graph)})
        except BaseException:
            for future in futures.values():
                future.cancel()
            if ahead is not None:
                ahead.cancel()
            raise
    return PaperExample(x_star=x_star, x0=x0, graph=graph, t1=float(t1), results=results)


#: Most frames of an animation, and its resolution cap (a GIF at 200 dpi is large).
ANIMATION_FRAMES = 120
ANIMATION_DPI = 100


def save(
    example: PaperExample,
    out_dir: str | os.PathLike,
    *,
    dpi: int = 200,
    animate: bool = False,
    force: bool = False,
    ahead: DrawingAhead | None = None,
) -> list[Path]:
    """Write figures (PNG and PDF), one CSV per law and ``summary.json``.

    Per law: ``<law>_positions``, ``<law>_velocities`` and ``<law>_plane``
    (the sensors' paths in the plane) as PNG and PDF, and ``<law>.csv``; then
    ``graph`` and ``distance``. ``animate=True`` also writes ``<law>.gif``, the
    sensors moving with their links (up to 120 frames, at ``min(dpi, 100)``
    dpi). All files appear together or not at all
    (:func:`~nashseek.experiments.report.save_report`); the figures drawn ``ahead`` (given
    to :func:`run`) are not drawn again. Returns the paths written.
    """
    if not isinstance(example, PaperExample):
        raise InputError(f"example must be a PaperExample, got {type(example).__name__}")
    dpi = check_int("dpi", dpi, minimum=MIN_DPI, maximum=MAX_DPI)
    if not isinstance(animate, bool | np.bool_):
        raise InputError(f"animate must be True or False, got {animate!r}")
    report = _Animated(example, min(dpi, ANIMATION_DPI)) if animate else example
    return save_report(report, out_dir, dpi=dpi, force=force, ahead=ahead)


class _Animated(Report):
    """The example's report with one animation per law (``<law>.gif``) among its data."""

    def __init__(self, example: PaperExample, dpi: int):
        self.example, self.dpi = example, dpi

    def data(self) -> dict[str, Any]:
        gifs = {
            f"{name}.gif": self._writer(name, res) for name, res in self.example.results.items()
        }
        return {**gifs, **self.example.data()}

    def _writer(self, name: str, res: SimulationResult):
        def write(path: Path) -> None:
            write_animation(res, path, frames=min(len(res.t), ANIMATION_FRAMES),
                            x_star=self.example.x_star, dpi=self.dpi,
                            links=LAWS[name].requires_graph)  # fmt: skip

        return write

    def figures(self) -> dict[str, Any]:
        return self.example.figures()

    def figures_except(self, stems: Iterable[str]) -> dict[str, Any]:
        return self.example.figures_except(stems)

    def table(self) -> str:
        return self.example.table()
