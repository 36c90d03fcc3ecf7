"""``pytest --compile-report``: per test file, what JAX traced and compiled.

Most of the suite's time is JAX tracing and XLA compiling (a program costs seconds to
build and milliseconds to run), so the number of programs a file builds is what its
time follows. With ``--compile-report`` each process records, per test file, the wall
seconds of its tests, the seconds spent tracing and compiling, and the programs compiled
(large ones: those JAX offers to its persistent cache, each a hit or a miss there); the
terminal summary prints one row per file, the costliest first. It works with and without
pytest-xdist (the workers send their rows to the controller).
"""

from __future__ import annotations

import collections
import json
import time

import pytest

FIELDS = ("tests", "wall_s", "trace_s", "compile_s", "programs", "compiles")

_rows: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
_current: collections.Counter = collections.Counter()


def _duration(name: str, seconds: float, **_: object) -> None:
    if name.endswith("backend_compile_duration"):
        _current["compile_s"] += seconds
        _current["compiles"] += 1
    elif name.endswith(("jaxpr_trace_duration", "jaxpr_to_mlir_module_duration")):
        _current["trace_s"] += seconds


def _event(name: str, **_: object) -> None:
    if name.endswith(("/cache_hits", "/cache_misses")):
        _current["programs"] += 1


def install() -> None:
    """Listen to JAX's monitoring events (once per process)."""
    from jax._src import monitoring  # the listeners JAX's own cache statistics use

    monitoring.register_event_duration_secs_listener(_duration)
    monitoring.register_event_listener(_event)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _current.clear()
    start = time.perf_counter()
    yield
    row = _rows[item.nodeid.split("::")[0]]
    row.update(_current)
    row["tests"] += 1
    row["wall_s"] += time.perf_counter() - start


def pytest_sessionfinish(session):
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:  # an xdist worker: hand the rows to the controller
        workeroutput["compile_report"] = json.dumps({k: dict(v) for k, v in _rows.items()})


@pytest.hookimpl(optionalhook=True)  # (an xdist hook)
def pytest_testnodedown(node, error):
    rows = json.loads(getattr(node, "workeroutput", {}).get("compile_report", "{}"))
    for path, row in rows.items():
        _rows[path].update(row)


def pytest_terminal_summary(terminalreporter):
    if not _rows:
        return
    write = terminalreporter.write_line
    terminalreporter.section("JAX programs per test file (--compile-report)")
    write(f"{'file':48} {'tests':>5} {'wall s':>7} {'trace s':>8} {'compile s':>9} "
          f"{'programs':>8}")  # fmt: skip
    total: collections.Counter = collections.Counter()
    for path, row in sorted(_rows.items(), key=lambda kv: -kv[1]["wall_s"]):
        total.update(row)
        write(f"{path[-48:]:48} {row['tests']:5d} {row['wall_s']:7.1f} {row['trace_s']:8.1f} "
              f"{row['compile_s']:9.1f} {row['programs']:8d}")  # fmt: skip
    write(f"{'all':48} {total['tests']:5d} {total['wall_s']:7.1f} {total['trace_s']:8.1f} "
          f"{total['compile_s']:9.1f} {total['programs']:8d}")  # fmt: skip
