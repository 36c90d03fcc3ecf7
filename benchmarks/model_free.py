"""The targets of model-free seeking (issue 20): ``ns.extremum_seeking()`` with its defaults.

Each row is one JSON line:

- ``target``: quadratic games (two scalar players; three players of sizes 2, 1, 1; the
  paper's example), the time average of ``‖x + D(t) - x*‖`` (the dithered profile, where a
  physically dithered player is) and of ``‖x - x*‖`` over the last 10% of a 300 s run;
  with ``--values`` also the two-player game given by NumPy costs (``ns.Game.from_values``,
  several minutes: every cost evaluation is a host callback);
- ``halving``: the residual at ``a`` and ``a/2`` against the averaging prediction ``a ρ``;
- ``rate``: the averaged loop's rate against the slope of ``log ‖x - x*‖`` in simulation.

Usage::

    python benchmarks/model_free.py [--values]
"""

import json
import sys
import time

import numpy as np

import nashseek as ns

A2, C2 = np.array([[2.0, 0.5], [0.3, 3.0]]), np.array([1.0, -1.0])
A3 = np.array(
    [[3.0, 0.4, 0.5, -0.3], [0.4, 2.5, 0.2, 0.4], [-0.6, 0.3, 2.0, 0.5], [0.2, -0.5, 0.4, 3.5]]
)
C3 = np.array([1.0, -0.5, 0.3, 0.8])


def numpy_costs(A, c):
    def make(i):
        return lambda x: float(
            0.5 * A[i, i] * x[i] ** 2 + x[i] * (A[i] @ x - A[i, i] * x[i] + c[i])
        )

    return [make(i) for i in range(len(c))]


def tails(game, x_star, x0, t1=300.0, **law):
    start = time.perf_counter()
    r = ns.simulate(game, ns.extremum_seeking(**law), x0, t1, ts=np.linspace(0.9 * t1, t1, 3001))
    return {
        "dithered": float(np.linalg.norm(r.dithered - x_star, axis=1).mean()),
        "x": float(np.linalg.norm(r.x - x_star, axis=1).mean()),
        "steps": int(r.stats["num_steps"]),
        "wall_s": round(time.perf_counter() - start, 1),
    }


games = {
    "two players": (ns.QuadraticGame(A2, C2), np.linalg.solve(A2, -C2)),
    "sizes 2, 1, 1": (ns.QuadraticGame(A3, C3, dims=[2, 1, 1]), np.linalg.solve(A3, -C3)),
    "paper": (ns.games.connectivity_game(), None),
}
for name, (game, x_star) in games.items():
    x_star = ns.nash_equilibrium(game) if x_star is None else x_star
    x0 = ns.games.PAPER_X0 if name == "paper" else np.ones(game.n)
    bound = 1e-2 if name == "paper" else 3e-2
    print(json.dumps({"target": name, "bound": bound, **tails(game, x_star, x0)}), flush=True)
if "--values" in sys.argv[1:]:
    game = ns.Game.from_values(numpy_costs(A2, C2), [1, 1])
    out = tails(game, np.linalg.solve(A2, -C2), np.ones(2))
    print(json.dumps({"target": "two players, from_values", "bound": 3e-2, **out}), flush=True)

for name in ("sizes 2, 1, 1", "paper"):
    game, x_star = games[name]
    x_star = ns.nash_equilibrium(game) if x_star is None else x_star
    x0 = ns.games.PAPER_X0 if name == "paper" else x_star + 0.5
    for a in (0.004, 0.002) if name == "paper" else (0.02, 0.01):
        avg = ns.analysis.averaged_extremum_seeking(game, ns.extremum_seeking(a=a), x_star=x_star)
        got = tails(game, x_star, x0, t1=200.0, a=a)
        print(
            json.dumps(
                {
                    "halving": name,
                    "a": a,
                    "measured": got["dithered"],
                    "predicted": avg.residual(180.0, 200.0),
                    "x": got["x"],
                }
            ),
            flush=True,
        )

for name in ("two players", "paper"):
    game, x_star = games[name]
    x_star = ns.nash_equilibrium(game) if x_star is None else x_star
    x0 = ns.games.PAPER_X0 if name == "paper" else x_star + 1.0
    law = ns.extremum_seeking()
    avg = ns.analysis.averaged_extremum_seeking(game, law, x_star=x_star)
    r = ns.simulate(game, law, x0, 40.0, n_points=801)
    d = np.linalg.norm(r.x - x_star, axis=1)
    floor = d[r.t >= 36.0].mean()
    keep = (r.t >= 5.0) & (d > 30 * floor)
    slope = float(np.polyfit(r.t[keep], np.log(d[keep]), 1)[0])
    print(
        json.dumps(
            {
                "rate": name,
                "averaged": avg.rate,
                "simulated": -slope,
                "window": [float(r.t[keep][0]), float(r.t[keep][-1])],
            }
        ),
        flush=True,
    )
