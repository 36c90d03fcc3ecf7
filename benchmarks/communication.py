"""Broadcasts against accuracy on the paper's example: periodic sampling and event triggers.

The ring, the default gains, ``t1 = 30``, each distributed law as the paper writes it
(``self_estimate="consensus"``) and with the player's own measured action in its gradient
(``self_estimate="measured"``); the check period is half of ``max_sample_period`` of each,
and the periodic baseline samples at the same period. Each row: the rule, ``‖x(30) - x*‖``,
the first time the distance stays below ``1e-4``, the broadcasts and their fraction of the
baseline's. Prints one JSON line per row.

Usage::

    python benchmarks/communication.py [c1,rate ...]
"""

import json
import sys

import numpy as np

import nashseek as ns
from nashseek.experiments.paper import default_graph, default_laws

game = ns.games.connectivity_game()
graph = default_graph()
x_star = np.asarray(ns.nash_equilibrium(game))
rules = [tuple(map(float, a.split(","))) for a in sys.argv[1:]] or [(0.05, 0.4), (0.1, 0.3)]

LAWS = {"distributed_observer": ns.distributed_observer_based,
        "distributed_filter": ns.distributed_filter_based}  # fmt: skip

for name, variant in [(n, v) for n in LAWS for v in ("consensus", "measured")]:
    law = LAWS[name](**default_laws()[name].gains(), self_estimate=variant)
    period = ns.analysis.max_sample_period(game, law, graph, rtol=1e-4).period / 2
    runs = {"periodic": {}} | {f"EventTrigger(c1={c1:g}, rate={r:g})": {
        "trigger": ns.EventTrigger(c1=c1, rate=r)} for c1, r in rules}  # fmt: skip
    base = None
    for rule, kw in runs.items():
        res = ns.simulate(game, law, ns.games.PAPER_X0, 30.0, graph=graph,
                          sample_period=period, **kw)  # fmt: skip
        dist = np.linalg.norm(res.x - x_star, axis=1)
        above = np.flatnonzero(dist > 1e-4)
        settled = None if above.size and above[-1] == dist.size - 1 else float(
            res.t[0 if not above.size else above[-1] + 1])  # fmt: skip
        base = base or res.stats["broadcasts"]
        print(json.dumps({
            "law": name, "self_estimate": variant, "rule": rule, "check_period": period,
            "final_error": float(dist[-1]), "below_1e-4_from": settled,
            "broadcasts": res.stats["broadcasts"], "messages": res.stats["messages"],
            "fraction_of_periodic": res.stats["broadcasts"] / base,
        }), flush=True)  # fmt: skip
