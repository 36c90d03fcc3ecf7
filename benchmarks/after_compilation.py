"""One run after compilation of each law on the paper's example, for comparing versions.

Prints one JSON line: the median wall time (7 runs, after a first, compiling run) of
``ns.simulate`` at ``t1 = 30`` with 301 saved times, for the default gains of
``nashseek reproduce``. To compare with an earlier version, check it out beside this one
and alternate the two in one session (the machine's load moves the figures)::

    git worktree add /tmp/v010 v0.1.0-commit
    for i in 1 2; do
        PYTHONPATH=/tmp/v010/src python benchmarks/after_compilation.py
        python benchmarks/after_compilation.py
    done

It uses only the API that both 0.1.0 and 0.2.0 have.
"""

import json
import time

import numpy as np

import nashseek as ns
from nashseek.experiments import paper

game = ns.games.connectivity_game()
graph = paper.default_graph()
x0 = np.asarray(getattr(paper, "PAPER_X0", None) or ns.games.PAPER_X0)
ts = np.linspace(0.0, 30.0, 301)
out: dict[str, object] = {"nashseek": ns.__version__}
for name, law in paper.default_laws().items():
    g = graph if law.requires_graph else None
    ns.simulate(game, law, x0, 30.0, graph=g, ts=ts)  # compiles
    times = []
    for _ in range(7):
        start = time.perf_counter()
        ns.simulate(game, law, x0, 30.0, graph=g, ts=ts)
        times.append(time.perf_counter() - start)
    out[name] = float(np.median(times))
print(json.dumps(out))
