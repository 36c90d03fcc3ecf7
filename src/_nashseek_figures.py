"""Figures drawn in worker processes, for the command line, outside the package on purpose.

A report's figures are independent of each other, and drawing them (text layout, mathtext,
rasterising at the report's dpi) is matplotlib's work, bound to one core by the GIL. The
console script (:mod:`_nashseek_launcher`) calls :func:`start_pool` for ``nashseek
reproduce`` before JAX is imported, while the process has one thread and nothing to copy:
the workers are forked then, import matplotlib alone, and wait.
:func:`~nashseek.experiments.report.save_report` then hands each figure, pickled, to
:func:`render` in the pool (:func:`pool`), and draws every figure itself where there is
none: importing nashseek as a library never starts a process. ``nashseek reproduce`` hands
each law's figures over as soon as that law is solved
(:class:`~nashseek.experiments.report.DrawingAhead`), so that they are drawn on the second
core while the next laws are traced.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

#: The environment variable that sets the number of drawing processes (``0``: none).
WORKERS_ENV = "NASHSEEK_FIGURE_WORKERS"

_pool: ProcessPoolExecutor | None = None


def workers() -> int:
    """How many drawing processes :func:`start_pool` starts: :data:`WORKERS_ENV` (a whole
    number; anything else counts as 0), else two where the machine has two cores or more."""
    setting = os.environ.get(WORKERS_ENV, "").strip()
    if not setting:
        return 2 if (os.cpu_count() or 1) >= 2 else 0
    return int(setting) if setting.isdigit() else 0


def _start_worker() -> None:
    """A worker's start: leave Ctrl-C to the parent process (which removes what was written
    and stops the workers), and import what drawing needs."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.backends.backend_pdf  # noqa: F401
    import matplotlib.figure  # noqa: F401


def start_pool() -> ProcessPoolExecutor | None:
    """Fork the drawing processes now (once per process; None where :func:`workers` is 0
    or the platform cannot fork). Call it before any thread starts."""
    global _pool
    count = workers()
    if _pool is None and count > 0 and "fork" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("fork")
        _pool = ProcessPoolExecutor(count, mp_context=context, initializer=_start_worker)
        for _ in range(count):  # (one process per task submitted while none is idle)
            _pool.submit(int)
    return _pool


def pool() -> ProcessPoolExecutor | None:
    """The drawing processes of this process, if :func:`start_pool` started them."""
    return _pool


def forget() -> None:
    """Drop a broken pool: the figures are then drawn in the calling process."""
    global _pool
    if _pool is not None:
        _pool.shutdown(wait=False, cancel_futures=True)
    _pool = None


def render(figure: bytes, formats: Sequence[str], dpi: int, rc: Mapping[str, Any]) -> list[bytes]:
    """The pickled ``figure`` saved in each of ``formats`` (``"png"``, ``"pdf"``), with the
    parent process's matplotlib settings ``rc``: the files' contents, which the parent writes
    (a worker never writes a file, so nothing is left behind when the parent stops). The
    first save lays the figure out, and the others reuse its layout, as the parent does."""
    import io

    import matplotlib

    contents = []
    with matplotlib.rc_context(dict(rc)):
        fig = pickle.loads(figure)
        for k, fmt in enumerate(formats):
            buffer = io.BytesIO()
            fig.savefig(buffer, format=fmt, dpi=dpi)
            contents.append(buffer.getvalue())
            if k == 0:
                fig.set_layout_engine("none")
    return contents
