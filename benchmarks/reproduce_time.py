"""``nashseek reproduce`` end to end, each run in a fresh process.

Prints one JSON line: the wall time of ``python -m nashseek.cli reproduce`` three times, each
in its own process with a new output directory, and the time the process spends importing
nashseek. Every run compiles the four laws' solves again: JAX keeps no compiled ``solve``
between processes, because diffrax's run-time checks (host callbacks) make JAX's persistent
cache refuse those programs. To compare with an earlier version, alternate the two in one
session (the machine's load moves the figures)::

    git worktree add /tmp/v020 v0.2.0-commit
    for i in 1 2; do
        PYTHONPATH=/tmp/v020/src python benchmarks/reproduce_time.py
        python benchmarks/reproduce_time.py
    done
"""

import json
import os
import subprocess
import sys
import tempfile
import time


def _run(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, capture_output=True)
    return time.perf_counter() - start


with tempfile.TemporaryDirectory() as tmp:

    def reproduce(k: int) -> list[str]:  # a new output directory each time
        return ["-m", "nashseek.cli", "reproduce", "--out", os.path.join(tmp, f"out{k}")]

    imports = _run(["-c", "import nashseek.cli"])
    runs = [_run(reproduce(k)) for k in range(3)]
version = subprocess.run(
    [sys.executable, "-c", "import nashseek; print(nashseek.__version__)"],
    capture_output=True, text=True, check=True,
).stdout.strip()  # fmt: skip
print(json.dumps({"nashseek": version, "import_s": imports, "reproduce_s": runs}))
