"""``nashseek reproduce`` end to end, in fresh processes: cold and warm.

Prints one JSON line: the wall time of ``python -m nashseek.cli reproduce`` with an empty
compilation cache (cold: a new machine, every solve compiled) and then twice more with the
cache that run filled (warm: every later run), each in its own process, plus the time the
process spends importing nashseek. To compare with an earlier version, alternate the two in
one session (the machine's load moves the figures)::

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


def _run(args: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, capture_output=True, env=env)
    return time.perf_counter() - start


with tempfile.TemporaryDirectory() as tmp:
    env = {**os.environ, "XDG_CACHE_HOME": os.path.join(tmp, "cache")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)

    def reproduce(k: int) -> list[str]:  # a new output directory each time
        return ["-m", "nashseek.cli", "reproduce", "--out", os.path.join(tmp, f"out{k}")]

    imports = _run(["-c", "import nashseek.cli"], env)
    cold = _run(reproduce(0), env)
    warm = [_run(reproduce(k), env) for k in (1, 2)]
version = subprocess.run(
    [sys.executable, "-c", "import nashseek; print(nashseek.__version__)"],
    capture_output=True, text=True, check=True,
).stdout.strip()  # fmt: skip
print(json.dumps({"nashseek": version, "import_s": imports, "cold_s": cold, "warm_s": warm}))
