"""Ctrl-C and SIGTERM on the command line: one line, exit status 130 or 143, nothing partial.

:func:`handling` (what ``nashseek`` runs each command in) turns SIGINT and SIGTERM into
:class:`Interrupted`, raised in the main thread, so that every ``finally`` runs: the
temporary directory of :func:`~nashseek.experiments._files.output_directory` is removed
and a Dask cluster is closed. A signal that arrives while files are moved into place
(:func:`critical`) is raised when they all are, so a set of output files is never
half-replaced.

A compiled solve does not return to Python until it ends, and Python runs a signal
handler only between its own instructions. So a watchdog thread, woken by the signal
itself (:func:`signal.set_wakeup_fd`), ends the process if the main thread has not
within :data:`GRACE_S` seconds: after any move of files in progress it removes the
temporary directories that are registered (:func:`temporary`), prints the one line and
exits at once (:func:`os._exit`; no interpreter teardown that could race JAX's threads).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["GRACE_S", "Interrupted", "critical", "handling", "report", "temporary"]

#: How long the watchdog lets the main thread clean up after a signal before it does.
GRACE_S = 3.0

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: How long after a swallowed :class:`Interrupted` the signal is sent again (seconds).
_AGAIN_S = 0.02


class Interrupted(BaseException):
    """SIGINT or SIGTERM, raised in the main thread (a BaseException: no ``except
    Exception`` swallows it)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def status(self) -> int:
        """The exit status of a process ended by the signal: 130 (SIGINT), 143 (SIGTERM)."""
        return 128 + self.signum


class _State:
    def __init__(self) -> None:
        self.lock = threading.RLock()  # held while files move into place, and by the watchdog
        self.temporary: set[Path] = set()
        self.active = False
        self.depth = 0  # of critical sections (in the main thread)
        self.pending: int | None = None
        self.raised = False
        self.signum = 0  # of the signal raised, once one is
        self.reported = False


_state = _State()


@contextlib.contextmanager
def temporary(path: Path) -> Iterator[Path]:
    """Register ``path`` (a temporary directory) for removal if the process is ended."""
    with _state.lock:
        _state.temporary.add(path)
    try:
        yield path
    finally:
        with _state.lock:
            _state.temporary.discard(path)


@contextlib.contextmanager
def critical() -> Iterator[None]:
    """A block that a signal does not interrupt: it is raised when the block ends."""
    with _state.lock:
        _state.depth += 1
        try:
            yield
        finally:
            _state.depth -= 1
    if _state.depth == 0 and _state.pending is not None:
        signum, _state.pending = _state.pending, None
        _state.raised, _state.signum = True, signum
        raise Interrupted(signum)


def report() -> None:
    """Print the one line of an interrupted command (once)."""
    if not _state.reported:
        _state.reported = True
        print("nashseek: interrupted", file=sys.stderr, flush=True)


def _handler(signum: int, frame: object) -> None:
    if _state.raised:  # cleaning up after the first signal: let it finish
        return
    if _state.depth:
        _state.pending = signum
        return
    _state.raised, _state.signum = True, signum
    raise Interrupted(signum)


def _unraisable(previous: Any) -> Any:
    """A ``sys.unraisablehook`` that lets no :class:`Interrupted` be lost.

    The handler may run inside a callback whose exceptions Python only prints (a garbage
    collection callback, a ``__del__``): there the raise is swallowed. The signal is then
    sent again to the main thread from another one, so that it is raised in the main code
    once the callback has returned, and nothing is printed.
    """

    def hook(info: Any) -> None:
        if isinstance(info.exc_value, Interrupted):
            _state.raised = False
            # sent again from another thread, a moment later: after this hook has returned
            main, signum = threading.main_thread().ident, info.exc_value.signum
            again = threading.Timer(_AGAIN_S, signal.pthread_kill, args=(main, signum))
            again.daemon = True
            again.start()
            return
        previous(info)

    return hook


def _watch(read_fd: int, stop: threading.Event) -> None:
    """The watchdog: after a signal, end the process if the main thread has not."""
    while True:
        try:
            data = os.read(read_fd, 1)
        except OSError:
            return
        if stop.is_set() or not data:
            return
        if data[0] not in _SIGNALS:
            continue
        if stop.wait(GRACE_S):
            return
        with _state.lock:  # after any move of files in progress
            for path in list(_state.temporary):
                shutil.rmtree(path, ignore_errors=True)
            with contextlib.suppress(Exception):
                sys.stdout.flush()
            report()
            os._exit(128 + data[0])


@contextlib.contextmanager
def handling() -> Iterator[None]:
    """SIGINT and SIGTERM become :class:`Interrupted` in this block (main thread only;
    elsewhere the block runs as it is)."""
    if threading.current_thread() is not threading.main_thread() or _state.active:
        yield
        return
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    stop = threading.Event()
    old = {s: signal.getsignal(s) for s in _SIGNALS}
    old_fd = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    watchdog = threading.Thread(target=_watch, args=(read_fd, stop), daemon=True,
                                name="nashseek-interrupt")  # fmt: skip
    _state.active, _state.raised, _state.reported, _state.pending = True, False, False, None
    for s in _SIGNALS:
        signal.signal(s, _handler)
    old_hook, sys.unraisablehook = sys.unraisablehook, _unraisable(sys.unraisablehook)
    watchdog.start()
    try:
        yield
    except Interrupted:
        raise
    except BaseException as err:
        # the signal was raised inside code that turned it into an error of its own (a
        # drawing library's ValueError, say): what leaves the block is the interruption
        if _state.raised:
            raise Interrupted(_state.signum) from err
        raise
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        sys.unraisablehook = old_hook
        signal.set_wakeup_fd(old_fd)
        stop.set()
        with contextlib.suppress(OSError):
            os.write(write_fd, b"\0")
        watchdog.join(1.0)
        os.close(write_fd)
        if not watchdog.is_alive():
            os.close(read_fd)
        _state.active = False
