"""Writing an experiment's files (``nashseek run``), through the one report writer."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from ...errors import InputError
from ..report import save_report
from .records import ExperimentResult

__all__ = ["save"]


def save(
    result: ExperimentResult,
    out_dir: str | os.PathLike,
    *,
    dpi: int = 200,
    force: bool = False,
    keep: Iterable[str | os.PathLike] = (),
) -> list[Path]:
    """Write ``config.toml``, ``summary.json``, ``run-NNN.csv`` and the distance figure.

    All files appear together or not at all, into a new, empty or earlier output
    directory unless ``force``, never one that holds a file of ``keep`` (the experiment
    file: :func:`~nashseek.experiments.report.save_report`). Returns the paths.
    """
    if not isinstance(result, ExperimentResult):
        raise InputError(f"result must be an ExperimentResult, got {type(result).__name__}")
    return save_report(result, out_dir, dpi=dpi, force=force, keep=keep)
