"""The accuracy of clipped (saturated) runs against an independent reference.

Prints, for the paper's example with ``ns.saturation(2.0)`` (observer law, t1 = 12), the
largest error in ``x`` against scipy's DOP853 at rtol 1e-13 stopped and restarted at every
kink, for several requested tolerances, with the steps taken::

    python benchmarks/saturation_accuracy.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import nashseek as ns

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_saturation import _kinked_reference  # noqa: E402

game = ns.games.connectivity_game()
law = ns.laws.LAWS["observer"].default()
actuator = ns.saturation(2.0)
ts = np.linspace(0.0, 12.0, 121)
want = _kinked_reference(ns.closed_loop(game, law, actuator=actuator), ns.games.PAPER_X0, ts, 2.0)
print(f"{'rtol':>8}  {'max |x - ref|':>14}  {'error / rtol':>12}  {'steps':>6}")
for rtol in (1e-6, 1e-8, 1e-10):
    res = ns.simulate(game, law, ns.games.PAPER_X0, 12.0, ts=ts, actuator=actuator, rtol=rtol,
                      atol=rtol / 100)  # fmt: skip
    err = float(np.max(np.abs(res.x - want)))
    print(f"{rtol:>8.0e}  {err:>14.2e}  {err / rtol:>12.2f}  {res.stats['num_steps']:>6}")
