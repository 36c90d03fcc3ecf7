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
from concurrent.futures import Future, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any

import _nashseek_figures

from .._validation import check_int
from ..errors import InputError
from ._files import output_directory, written_one

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FIGURE_FORMATS", "MAX_DPI", "MIN_DPI", "Report", "save_report"]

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
) -> list[Path]:
    """Write ``report``'s figures (``STEM.png`` and ``STEM.pdf`` at ``dpi``) and data files.

    Every file is written into a temporary directory beside ``out_dir`` and moved
    into place only when all of them are written
    (:func:`~nashseek.experiments._files.output_directory`): an error leaves
    ``out_dir`` as it was. ``out_dir`` must be new, empty or an earlier nashseek output
    (whose files the new ones replace: its other files are removed), unless ``force``;
    it must not hold a file of ``keep`` (the experiment file being run). Returns the
    paths written: the figures in the order of :meth:`Report.figures`, then the data
    files in the order of :meth:`Report.data`.
    """
    if not isinstance(report, Report):
        raise InputError(f"report must be an experiment report, got {type(report).__name__}")
    dpi = check_int("dpi", dpi, minimum=MIN_DPI, maximum=MAX_DPI)
    written: list[Path] = []
    with output_directory(out_dir, written, force=force, keep=keep) as out:
        _write(report, out, dpi, written)
    return written


def _write(report: Report, out: Path, dpi: int, written: list[Path]) -> None:
    """Every file of ``report`` into the directory ``out``; each path is added to ``written``."""
    _write_figures(report.figures(), out, dpi, written)
    for name, payload in report.data().items():
        path = out / name
        _write_file(path, payload)
        written.append(path)
        written_one()


def _write_figures(figures: dict[str, Figure], out: Path, dpi: int, written: list[Path]) -> None:
    """Each figure in every format: by the command line's drawing processes where it started
    them (:mod:`_nashseek_figures`), else here; ``written`` in the order of ``figures``."""
    executor = _nashseek_figures.pool() if len(figures) >= MIN_POOLED else None
    jobs = []
    for stem, fig in figures.items():
        paths = [out / f"{stem}.{ext}" for ext in FIGURE_FORMATS]
        jobs.append((fig, paths, _submit(executor, fig, paths, dpi)))
    try:
        for fig, paths, job in jobs:
            if job is None:
                _draw(fig, paths, dpi)
            else:
                try:
                    job.result()
                except BrokenProcessPool:  # a worker died: draw the rest here
                    _nashseek_figures.forget()
                    _draw(fig, paths, dpi)
            for path in paths:
                written.append(path)
                written_one()
    except BaseException:
        # an error or a signal: let no worker write into the directory once it is removed
        pending = [job for _, _, job in jobs if job is not None]
        for job in pending:
            job.cancel()
        wait(pending)
        raise


def _submit(executor: Any, fig: Figure, paths: list[Path], dpi: int) -> Future | None:
    """``fig`` handed to a drawing process; None where it is drawn here (no processes, a
    broken pool, or a figure that cannot be pickled)."""
    if executor is None:
        return None
    import matplotlib

    try:
        blob = pickle.dumps(fig)
        rc: dict[str, Any] = {k: v for k, v in matplotlib.rcParams.items() if k != "backend"}
        return executor.submit(_nashseek_figures.render, blob, [os.fspath(p) for p in paths],
                               dpi, rc)  # fmt: skip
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
