"""Which tests run every one of their lines in other tests too: the list
``tests/covered_elsewhere.txt``, whose tests the full tier runs without coverage's tracer.

Coverage's line tracer slows what runs in Python by a third to a half on Python 3.11, and
JAX's tracing of a program is Python. A test all of whose measured lines other tests also
run adds nothing to the coverage figure, so it can run untraced (``tests/conftest.py``)
and the figure stays what it is. This script finds such tests from one run of the full
tier with per-test coverage contexts::

    pytest --cov-context=test --durations=0 -p no:cacheprovider > /tmp/contexts.log
    python tests/_covered_elsewhere.py .coverage /tmp/contexts.log > tests/covered_elsewhere.txt

It takes the tests longest first (their ``--durations`` in the log) and lists a test when
each of its lines is run by at least one test not listed before it, or at import; so taking
every listed test away together loses no line. Lines that only a subprocess runs (the
command line's processes, ``mpiexec`` ranks) are recorded without a test's context and
always count as run elsewhere; tests that start such processes are therefore never listed
by this script. The floor of the full tier (95%) catches a list gone stale: refresh it.
"""

from __future__ import annotations

import collections
import re
import sqlite3
import sys

#: Tests shorter than this (seconds, with coverage) are left traced: little to gain.
SHORTEST = 0.3
#: Tests that start processes of their own (their lines run there, outside any context).
STARTS_PROCESSES = re.compile(
    r"mpi|dask|cli|console|cache|reproduce|subprocess|process|signal|python_dash|launcher"
)
_PHASE = re.compile(r"\|(setup|run|teardown)$")
_DURATION = re.compile(r"([\d.]+)s (setup|call|teardown)\s+(\S+)")


def lines_by_test(database: str) -> dict[str, set[tuple[int, int]]]:
    """Each test's measured lines (file id, line number), from a coverage data file."""
    from coverage.numbits import numbits_to_nums

    db = sqlite3.connect(database)
    names = dict(db.execute("select id, context from context"))
    found: dict[str, set[tuple[int, int]]] = collections.defaultdict(set)
    rows = db.execute("select file_id, context_id, numbits from line_bits")
    for file_id, context_id, bits in rows:
        test = _PHASE.sub("", names[context_id])
        found[test].update((file_id, line) for line in numbits_to_nums(bits))
    return found


def durations(log: str) -> dict[str, float]:
    """Seconds per test (setup, call and teardown) from a ``--durations=0`` log."""
    seconds: dict[str, float] = collections.defaultdict(float)
    with open(log) as fh:
        for line in fh:
            match = _DURATION.match(line)
            if match:
                seconds[match.group(3)] += float(match.group(1))
    return seconds


def covered_elsewhere(found: dict[str, set], seconds: dict[str, float]) -> list[str]:
    """The tests, longest first, whose lines the tests not taken away still run."""
    runs = collections.Counter(line for lines in found.values() for line in lines)
    chosen = []
    for test, spent in sorted(seconds.items(), key=lambda kv: -kv[1]):
        if spent < SHORTEST or test not in found or STARTS_PROCESSES.search(test):
            continue
        if all(runs[line] >= 2 for line in found[test]):
            chosen.append(test)
            runs.subtract(found[test])
    return chosen


if __name__ == "__main__":
    database, log = sys.argv[1:3]
    print("# Written by tests/_covered_elsewhere.py (its docstring says how): tests whose")
    print("# every line other tests also run; the full tier runs them without the tracer.")
    for test in sorted(covered_elsewhere(lines_by_test(database), durations(log))):
        print(test)
