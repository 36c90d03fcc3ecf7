"""``save="plant"`` (``ns.Save(states=False, signals=False)``): x and v alone, the same
trajectory as a run that keeps everything, on every path."""

from __future__ import annotations

import numpy as np
import pytest

import _cases
import nashseek as ns
from nashseek.errors import InputError

GAME = _cases.game("paper")
RING = _cases.graph("ring", 5)
X0 = _cases.x0("paper")
LAW = _cases.make_law("distributed_filter")
KW = dict(graph=RING, n_points=21)


def _same_plant(lean, full):
    _cases.assert_equal_to_rounding(lean.x, full.x)
    _cases.assert_equal_to_rounding(lean.v, full.v)
    assert lean.u is None and lean.u_applied is None and lean.w_hat is None
    assert lean.estimates == {} and lean.stats["save"] == "plant"
    assert full.u is not None and "z" in full.estimates


@pytest.mark.slow
@pytest.mark.parametrize("path", ["continuous", "sampled"])
def test_plant_keeps_the_same_x_and_v_and_nothing_else(path):
    options = {"sample_period": 0.01} if path == "sampled" else {}
    full = ns.simulate(GAME, LAW, X0, 1.0, save="all", **KW, **options)
    lean = ns.simulate(GAME, LAW, X0, 1.0, save="plant", **KW, **options)
    _same_plant(lean, full)
    assert set(lean.to_dict()["data_vars"]) == {"x", "v"}
    assert list(lean.columns()) == list(full.columns())  # (t, x1..xn, v1..vn)


@pytest.mark.slow
def test_a_batch_keeps_x_and_v_alone():
    x0s = np.stack([X0, 0.5 * X0])
    full = ns.simulate_batch(GAME, LAW, x0s, 1.0, save="all", **KW)
    lean = ns.simulate_batch(GAME, LAW, x0s, 1.0, save=ns.Save(signals=False), **KW)
    for b in range(2):
        _same_plant(lean[b], full[b])


def test_plant_is_one_save_everywhere():
    assert ns.Save.of("plant") == ns.Save(states=False, signals=False)
    assert ns.Save(signals=False).resolve(10).name == "plant"  # (automatic: no states)
    assert ns.Save.of("all").signals and ns.Save.of("final").signals
    with pytest.raises(InputError, match=r"Save\(signals=False\) keeps x and v alone"):
        ns.Save(states=True, signals=False)
    with pytest.raises(InputError, match=r"Save\(signals=...\) must be True or False"):
        ns.Save(signals="no")
    loop = ns.closed_loop(GAME, LAW, RING)
    sol = ns.solve(loop, loop.initial_state(X0), np.linspace(0.0, 0.5, 6), save="plant")
    assert sol.u is None and sol.w_hat is None and sol.x.shape == (6, 10)
