"""What every experiment hands back, and the one function that writes it.

``nashseek reproduce``, ``analyze``, ``study``, ``bench`` and ``run`` each compute a
report (:class:`~nashseek.experiments.paper.PaperExample`,
:class:`~nashseek.experiments.analyze.AnalysisReport`,
:class:`~nashseek.experiments.studies.StudyReport`,
:class:`~nashseek.experiments.bench.BenchReport`,
:class:`~nashseek.experiments.config.ExperimentResult`). Each is a :class:`Report`:
its data files by name, its figures by stem and a plain-text table. Their ``save``
functions all call :func:`save_report`, which writes every figure as PNG and PDF and
every data file, all together or not at all.
"""

from __future__ import annotations

import abc
import json
import os
import pickle
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import _nashseek_figures

from .._validation import check_int
from ..errors import InputError
from ._files import output_directory, written_one

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "FIGURE_FORMATS",
    "MAX_DPI",
    "MIN_DPI",
    "DrawingAhead",
    "Report",
    "save_report",
    "table_number",
]


def table_number(value: float | None) -> str:
    """A number of a study's table: three significant digits, and "—" for none or not finite
    (a run that failed)."""
    return "—" if value is None or not np.isfinite(value) else f"{value:.3g}"


#: The formats every figure is written in.
FIGURE_FORMATS = ("png", "pdf")
#: A report of fewer figures is drawn in the calling process, drawing processes or not.
MIN_POOLED = 4

#: The lowest resolution matplotlib can save the figures at: below it a small font is
#: less than one pixel high and FreeType refuses it (``invalid ppem value`` at dpi 1-3).
MIN_DPI = 10
#: The highest: a figure of the default size is then about 8000 x 6000 pixels.
MAX_DPI = 1200


class Report(abc.ABC):
    """The result of an experiment, as files and a table.

    Subclasses implement :meth:`data`, :meth:`figures` and :meth:`table`;
    :func:`save_report` writes the first two.
    """

    @abc.abstractmethod
    def data(self) -> dict[str, Any]:
        """The data files by file name (``"summary.json"``, ``"run-000.csv"``, ...).

        What a file holds: for a name ending in ``.json``, anything :func:`json.dumps`
        takes (NumPy scalars become floats), written indented; otherwise a ``str``
        (written as text), ``bytes``, or a callable that writes the file at the path
        it is given (a CSV from :meth:`~nashseek.SimulationResult.to_csv`, an
        animation).
        """

    @abc.abstractmethod
    def figures(self) -> dict[str, Figure]:
        """The figures by file stem (drawn by :mod:`nashseek.plotting`)."""

    def figures_except(self, stems: Iterable[str]) -> dict[str, Figure]:
        """The figures but those of ``stems`` (drawn already, :class:`DrawingAhead`): by
        default :meth:`figures` without them; a report whose figures cost time to build
        overrides it to build only the others."""
        skip = set(stems)
        return {stem: fig for stem, fig in self.figures().items() if stem not in skip}

    @abc.abstractmethod
    def table(self) -> str:
        """A plain-text table of what was found, for the terminal."""


Writer = Callable[[Path], Any]


def save_report(
    report: Report,
    out_dir: str | os.PathLike,
    *,
    dpi: int = 200,
    force: bool = False,
    keep: Iterable[str | os.PathLike] = (),
    ahead: DrawingAhead | None = None,
) -> list[Path]:
    """Write ``report``'s figures (``STEM.png`` and ``STEM.pdf`` at ``dpi``) and data files.

    Every file is written into a temporary directory beside ``out_dir`` and moved
    into place only when all of them are written
    (:func:`~nashseek.experiments._files.output_directory`): an error leaves
    ``out_dir`` as it was. ``out_dir`` must be new, empty or an earlier nashseek output
    (whose files the new ones replace: its other files are removed), unless ``force``;
    it must not hold a file of ``keep`` (the experiment file being run). Returns the
    paths written: the figures in the order of :meth:`Report.figures` (those drawn
    ``ahead``, :class:`DrawingAhead`, first, in the order they were handed over), then the
    data files in the order of :meth:`Report.data`.
    """
    if not isinstance(report, Report):
        raise InputError(f"report must be an experiment report, got {type(report).__name__}")
    dpi = check_int("dpi", dpi, minimum=MIN_DPI, maximum=MAX_DPI)
    written: list[Path] = []
    with output_directory(out_dir, written, force=force, keep=keep) as out:
        _write(report, out, dpi, written, ahead)
    return written


def _write(report: Report, out: Path, dpi: int, written: list[Path],
           ahead: DrawingAhead | None = None) -> None:  # fmt: skip
    """Every file of ``report`` into the directory ``out``; each path is added to ``written``."""
    drawn = {} if ahead is None else ahead.drawn(dpi)
    figures = report.figures_except(drawn) if drawn else report.figures()
    _write_figures({**drawn, **figures}, out, dpi, written)
    for name, payload in report.data().items():
        path = out / name
        _write_file(path, payload)
        written.append(path)
        written_one()


class DrawingAhead:
    """Figures handed to the command line's drawing processes before the report is saved.

    ``nashseek reproduce`` hands each law's figures over as soon as the law is solved
    (:meth:`draw`), so that they are drawn on the second core while the next laws are traced;
    :func:`save_report` (``ahead=``) then writes what was drawn, and asks the report only for
    its other figures (:meth:`Report.figures_except`). Where there are no drawing processes
    (a library call, one core, ``NASHSEEK_FIGURE_WORKERS=0``) :meth:`draw` keeps nothing and
    the report draws every figure when it is saved, as without this object.
    """

    def __init__(self, dpi: int = 200) -> None:
        self.dpi = check_int("dpi", dpi, minimum=MIN_DPI, maximum=MAX_DPI)
        self._jobs: dict[str, tuple[Figure, Future]] = {}

    def draw(self, figures: Callable[[], dict[str, Figure]]) -> None:
        """Start drawing each figure that ``figures()`` builds (by stem) in the drawing
        processes; a figure that cannot be handed over is left to the report. Without drawing
        processes ``figures`` is not called."""
        executor = _nashseek_figures.pool()
        if executor is None:
            return
        for stem, fig in figures().items():
            job = _submit(executor, fig, self.dpi)
            if job is not None:
                self._jobs[stem] = (fig, job)

    def drawn(self, dpi: int) -> dict[str, tuple[Figure, Future]]:
        """The figures started so far at ``dpi``, by stem (none at another resolution)."""
        return dict(self._jobs) if dpi == self.dpi else {}

    def cancel(self) -> None:
        """Stop the drawings not started yet (an error or a signal before the report is saved)."""
        for _, job in self._jobs.values():
            job.cancel()


def _write_figures(figures: dict[str, Any], out: Path, dpi: int, written: list[Path]) -> None:
    """Each figure in every format: by the command line's drawing processes where it started
    them (:mod:`_nashseek_figures`), else here; ``written`` in the order of ``figures``. A
    figure may be drawing already (:class:`DrawingAhead`): a pair of the figure and the
    future that gives its files."""
    executor = _nashseek_figures.pool() if len(figures) >= MIN_POOLED else None
    jobs = []
    for stem, fig in figures.items():
        paths = [out / f"{stem}.{ext}" for ext in FIGURE_FORMATS]
        fig, job = fig if isinstance(fig, tuple) else (fig, _submit(executor, fig, dpi))
        jobs.append((fig, paths, job))
    try:
        for fig, paths, job in jobs:
            contents = None
            if job is not None:
                try:
                    contents = job.result()
                except BrokenProcessPool:  # a worker died: draw the rest here
                    _nashseek_figures.forget()
            if contents is None:
                _draw(fig, paths, dpi)
            else:
                for path, content in zip(paths, contents, strict=True):
                    path.write_bytes(content)
            for path in paths:
                written.append(path)
                written_one()
    except BaseException:
        for _, _, job in jobs:  # an error or a signal: stop what has not started
            if job is not None:
                job.cancel()
        raise


def _submit(executor: Any, fig: Figure, dpi: int) -> Future | None:
    """``fig`` handed to a drawing process, whose future gives each format's contents; None
    where it is drawn here (no processes, a broken pool, or a figure that cannot be
    pickled)."""
    if executor is None:
        return None
    import matplotlib

    try:
        blob = pickle.dumps(fig)
        rc: dict[str, Any] = {k: v for k, v in matplotlib.rcParams.items() if k != "backend"}
        return executor.submit(_nashseek_figures.render, blob, FIGURE_FORMATS, dpi, rc)
    except (pickle.PicklingError, TypeError, AttributeError, BrokenProcessPool, RuntimeError):
        return None


def _draw(fig: Figure, paths: list[Path], dpi: int) -> None:
    for k, path in enumerate(paths):
        fig.savefig(path, dpi=dpi)
        if k == 0:
            # the layout is laid out once, by the first format; the others reuse it
            # (constrained layout measures every text again at each save: half the time)
            fig.set_layout_engine("none")


def _write_file(path: Path, payload: Any) -> None:
    if callable(payload):
        payload(path)
    elif isinstance(payload, bytes):
        path.write_bytes(payload)
    elif isinstance(payload, str):
        path.write_text(payload)
    elif path.suffix == ".json":
        path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    else:
        raise InputError(
            f"{path.name}: a data file holds text, bytes or a writer (or JSON data for a "
            f".json file), got {type(payload).__name__}"
        )
