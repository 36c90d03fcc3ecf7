"""Writing a set of output files so that no user's file is lost and no set is half-written.

Every output directory nashseek writes holds a marker, ``.nashseek-output``: the list of
the files it wrote. :func:`check_out_dir` refuses (before any work) a directory that holds
anything but an earlier nashseek output, unless ``force``, and one that holds a file that
must be kept (the experiment file being run). :func:`output_directory` writes into a
temporary directory, checks every target, and only then moves the files into place, each
by an atomic rename (a signal waits until they are all moved: :mod:`._interrupt`); the
files of the earlier output that the new one does not have (``run-012.csv`` of a larger
sweep) are removed, the user's own files beside them kept.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from .. import __version__
from .._validation import check_output_dir
from ..errors import InputError
from . import _interrupt

__all__ = ["MARKER", "WRITE_DELAY_ENV", "check_out_dir", "output_directory", "written_one"]

#: The file that marks a directory as a nashseek output (JSON: the files it wrote).
MARKER = ".nashseek-output"

#: Test hook: ``NASHSEEK_TEST_WRITE_DELAY=SECONDS`` makes the writer sleep after each file
#: it writes into the temporary directory (so a test can signal a process mid-write).
WRITE_DELAY_ENV = "NASHSEEK_TEST_WRITE_DELAY"


def written_one() -> None:
    """Called after each file written into the temporary directory (the test hook)."""
    delay = os.environ.get(WRITE_DELAY_ENV)
    if delay:
        time.sleep(float(delay))


def _partial(out: Path, name: str) -> bool:
    """Whether ``name`` is a temporary directory of a write into ``out``."""
    return name.startswith(f".{out.name}.partial-")


def _earlier(out: Path) -> list[str] | None:
    """The files of the earlier nashseek output in ``out``, or None if it is not one."""
    marker = out / MARKER
    if not marker.is_file():
        return None
    try:
        files = json.loads(marker.read_text()).get("files", [])
    except (OSError, ValueError, AttributeError):
        return []  # a damaged marker: still an earlier output, its files unknown
    return [f for f in files if isinstance(f, str) and f and Path(f).name == f]


def check_out_dir(
    out_dir: str | os.PathLike, *, force: bool = False, keep: Iterable[str | os.PathLike] = ()
) -> Path:
    """The absolute output directory, checked so that writing there loses no user's file.

    Refused: a path that is not a writable directory (or cannot become one); a non-empty
    directory that is not an earlier nashseek output (no :data:`MARKER`), unless
    ``force``; a directory that holds one of the files in ``keep`` (the experiment file
    being run), even with ``force``.
    """
    out = Path(os.path.abspath(check_output_dir("--out", out_dir)))
    if not out.is_dir():
        return out
    for kept in keep:
        path = Path(kept)
        if path.exists() and path.resolve().parent == out.resolve():
            raise InputError(
                f"--out {os.fspath(out)!r} holds the experiment file {path.name!r}, which "
                "nashseek would replace or remove: write the output elsewhere"
            )
    if not force and _earlier(out) is None:
        entries = sorted(e for e in os.listdir(out) if not _partial(out, e))
        if entries:
            shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            raise InputError(
                f"--out {os.fspath(out)!r} is not empty ({shown}) and is not an earlier "
                f"nashseek output (it has no {MARKER} file): choose a new or empty directory, "
                "or pass --force to write into it (files of the same name are replaced)"
            )
    return out


def _check_targets(out: Path, names: list[str]) -> None:
    """Every target can take its file: none is a directory or another non-file."""
    for name in names:
        target = out / name
        if target.is_symlink() or (target.exists() and not target.is_file()):
            what = "a directory" if target.is_dir() else "not a plain file"
            raise InputError(
                f"{os.fspath(target)!r} is {what}, where nashseek writes the file {name}: "
                "move it away or choose another --out (nothing was written)"
            )


@contextlib.contextmanager
def output_directory(
    out_dir: str | os.PathLike,
    written: list[Path],
    *,
    force: bool = False,
    keep: Iterable[str | os.PathLike] = (),
) -> Iterator[Path]:
    """Yield a temporary directory beside (or in) ``out_dir``; move its files into place at
    the end.

    Files are written into the temporary directory; only when the block finishes without
    error, and ``out_dir`` passes :func:`check_out_dir` (``force``, ``keep``) and every
    target can take its file, are they moved into ``out_dir`` (created if needed), each by
    an atomic rename, the earlier output's other files removed and :data:`MARKER` written
    last; ``written`` is rewritten to their final paths. On an error, or SIGINT/SIGTERM
    before the moves, the temporary directory is removed and ``out_dir`` is untouched.
    """
    keep = list(keep)
    out = check_out_dir(out_dir, force=force, keep=keep)
    parent = out if out.exists() else out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    try:
        with _interrupt.temporary(tmp):
            yield tmp
            names = [os.fspath(p.relative_to(tmp)) for p in written]
            marker = {"nashseek": __version__, "files": [*names]}
            (tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n")
            with _interrupt.critical():
                out = check_out_dir(out, force=force, keep=keep)  # as it is now
                _check_targets(out, [*names, MARKER])
                stale = [n for n in (_earlier(out) or []) if n not in names and n != MARKER]
                out.mkdir(parents=True, exist_ok=True)
                final = []
                for path, name in zip(written, names, strict=True):
                    os.replace(path, out / name)
                    final.append(out / name)
                for name in stale:
                    if (out / name).is_file() and not (out / name).is_symlink():
                        (out / name).unlink()
                os.replace(tmp / MARKER, out / MARKER)
                written[:] = final
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
