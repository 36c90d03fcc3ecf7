"""The observed order of the structured IMEX solver on a stiff consensus network.

The distributed filter law on the bench's Cournot market of ``N`` players (a seeded random
6-regular graph, consensus gain ``4N``), from the zero state to ``t = T``, with
``solver="imex"`` at a range of tolerances. Each run's error is measured against a reference
at ``rtol = 1e-12`` (the same solver), and the observed order is the slope of
``log(error)`` against ``log(steps)``: a method of order ``p`` needs ``c · error^(-1/p)`` steps.
Prints one JSON line. Usage::

    python benchmarks/imex_order.py [N] [T]
"""

import json
import sys

import numpy as np

import nashseek as ns
from nashseek.experiments.bench import _scale_problem

N = int(sys.argv[1]) if len(sys.argv) > 1 else 30
T = float(sys.argv[2]) if len(sys.argv) > 2 else 20.0
game, graph, law = _scale_problem(N)


def run(rtol: float):
    res = ns.simulate(game, law, np.zeros(N), T, graph=graph, n_points=2, solver="imex",
                      rtol=rtol, atol=rtol * 1e-2, max_steps=2_000_000)  # fmt: skip
    return res.final_x, int(res.stats["num_steps"])


reference, ref_steps = run(1e-12)
rows = []
for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
    x, steps = run(rtol)
    error = float(np.max(np.abs(x - reference)) / np.max(np.abs(reference)))
    rows.append({"rtol": rtol, "steps": steps, "error": error})
steps = np.log([r["steps"] for r in rows])
errors = np.log([r["error"] for r in rows])
order = float(-np.polyfit(steps, errors, 1)[0])
print(json.dumps({"N": N, "T": T, "reference_steps": ref_steps, "runs": rows,
                  "observed_order": order}))  # fmt: skip
