"""``nashseek reproduce`` end to end, each run in a fresh process.

Prints one JSON line of wall seconds, each a new process with a new output directory:

- ``import_s``: importing nashseek's command line;
- ``cold_s``: ``nashseek reproduce`` with an empty compilation cache (every program
  compiled), and ``warm_s``: twice more with the cache that run filled;
- ``no_cache_s``: ``nashseek --no-cache reproduce`` (what a run costs without the cache);
- ``stages_cold`` and ``stages_warm``: the same command's three stages timed inside one
  process, imports, the four solves (``paper.run``, during which the drawing processes
  draw each solved law's figures) and the 33 files (``paper.save``: what is left to draw).

The console script's own entry (``_nashseek_launcher.main``) runs each command, so the
environment is what a user's ``nashseek`` sees; the cache lives in a temporary directory
(``NASHSEEK_CACHE_DIR``), never the user's. The machine's load moves the figures: compare
ratios measured in one run, or alternate two versions in one session::

    git worktree add /tmp/old OLD_COMMIT
    for i in 1 2; do
        PYTHONPATH=/tmp/old/src python benchmarks/reproduce_time.py
        python benchmarks/reproduce_time.py
    done
"""

import json
import os
import subprocess
import sys
import tempfile
import time

LAUNCH = "import sys; from _nashseek_launcher import main; sys.exit(main())"
STAGES = """
import os, time, json
os.environ.setdefault("EQX_ON_ERROR", "nan")   # as the console script does for reproduce:
start = time.perf_counter()
import _nashseek_launcher, _nashseek_figures
_nashseek_launcher.quick_compile()             # XLA's quick compile
_nashseek_figures.start_pool()                 # the drawing processes, before JAX
import nashseek.cli
from nashseek.experiments import _cache, paper
from nashseek.experiments.report import DrawingAhead
_cache.enable()
imported = time.perf_counter()
ahead = DrawingAhead()                         # each law's figures drawn as it is solved
example = paper.run(threads=2, ahead=ahead)
solved = time.perf_counter()
paper.save(example, os.environ["OUT"], ahead=ahead)
done = time.perf_counter()
print(json.dumps({"imports": imported - start, "solves": solved - imported,
                  "files": done - solved}))
"""


def _env(cache: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "EQX_"))}
    env["NASHSEEK_CACHE_DIR"] = cache
    return env


def _run(args: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, capture_output=True, env=env)
    return time.perf_counter() - start


def _stages(out: str, env: dict[str, str]) -> dict[str, float]:
    done = subprocess.run([sys.executable, "-c", STAGES], check=True, capture_output=True,
                          text=True, env={**env, "OUT": out})  # fmt: skip
    return json.loads(done.stdout)


with tempfile.TemporaryDirectory() as tmp:
    cache = os.path.join(tmp, "cache")
    env = _env(cache)

    def reproduce(name: str, *flags: str) -> list[str]:  # a new output directory each time
        return ["-c", LAUNCH, *flags, "reproduce", "--out", os.path.join(tmp, name)]

    imports = _run(["-c", "import nashseek.cli"], env)
    cold = _run(reproduce("cold"), env)
    warm = [_run(reproduce(f"warm{k}"), env) for k in range(2)]
    no_cache = _run(reproduce("off", "--no-cache"), env)
    stages_warm = _stages(os.path.join(tmp, "stages-warm"), env)
    stages_cold = _stages(os.path.join(tmp, "stages-cold"), _env("off"))
version = subprocess.run(
    [sys.executable, "-c", "import nashseek; print(nashseek.__version__)"],
    capture_output=True, text=True, check=True,
).stdout.strip()  # fmt: skip
print(json.dumps({"nashseek": version, "import_s": imports, "cold_s": cold, "warm_s": warm,
                  "no_cache_s": no_cache, "stages_cold": stages_cold,
                  "stages_warm": stages_warm}))  # fmt: skip
