"""Writing a set of output files so that a failure leaves no half-written set."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .._validation import check_output_dir

__all__ = ["output_directory"]


@contextlib.contextmanager
def output_directory(out_dir: str | os.PathLike, written: list[Path]) -> Iterator[Path]:
    """Yield a temporary directory beside ``out_dir``; move its files into place at the end.

    Files are written into the temporary directory; only when the block
    finishes without error are they moved into ``out_dir`` (created if
    needed), each by an atomic rename, and ``written`` is rewritten to their
    final paths. On an error the temporary directory is removed and
    ``out_dir`` is untouched.
    """
    out = check_output_dir("out_dir", out_dir)
    parent = out.parent if not out.exists() else out
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    try:
        yield tmp
        out.mkdir(parents=True, exist_ok=True)
        final = []
        for path in written:
            target = out / path.relative_to(tmp)
            os.replace(path, target)
            final.append(target)
        written[:] = final
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
