"""Bounded inputs: ns.saturation as the actuator."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import _cases
import _reference as ref
import nashseek as ns
from nashseek.errors import InputError

PAPER = _cases.game("paper")
#: Every run of this file records 601 times: the saturated runs of the observer law (clip,
#: tanh) then share the programs of test_applied_input_never_exceeds_the_bound (the bound, t1
#: and the times' values are numbers, not structure).
N_POINTS = 601


@pytest.mark.fast_cases(1)
@pytest.mark.parametrize(
    "law, kind",
    # (each law and each kind in the fast tier; the other two pairs are slow-marked)
    [
        ("observer", "clip"),
        pytest.param("observer", "tanh", marks=pytest.mark.slow),
        pytest.param("distributed_filter", "clip", marks=pytest.mark.slow),
        ("distributed_filter", "tanh"),
    ],
)
def test_applied_input_never_exceeds_the_bound(law, kind):
    graph = _cases.graph("ring", 5) if law == "distributed_filter" else None
    res = ns.simulate(
        PAPER, _cases.make_law(law), ref.PAPER_X0, 60.0, graph=graph, n_points=N_POINTS,
        actuator=ns.saturation(0.8, kind=kind),
    )  # fmt: skip
    assert np.max(np.abs(res.u_applied)) <= 0.8 + 1e-12
    assert np.max(np.abs(res.u)) > 0.8  # the command does saturate
    want = np.clip(res.u, -0.8, 0.8) if kind == "clip" else 0.8 * np.tanh(res.u / 0.8)
    np.testing.assert_allclose(res.u_applied, want, rtol=0, atol=1e-12)
    # with the bound the paper's example still converges, later (measured: ‖x - x*‖ is
    # 0.8 at t = 10 and about 1e-5 at t = 30 for the observer law, 1e-9 at t = 50 for
    # the distributed filter law)
    assert res.distance_to(_cases.x_star("paper"))[-1] < 1e-6


def test_observer_error_is_input_free_under_tanh_saturation():
    res = ns.simulate(
        PAPER, _cases.make_law("observer"), ref.PAPER_X0, 3.0, n_points=N_POINTS,
        actuator=ns.saturation(0.5, kind="tanh"),
    )  # fmt: skip
    k2, k3 = _cases.GAINS["observer"]["k2"], _cases.GAINS["observer"]["k3"]
    e0 = np.stack([-ref.PAPER_X0, np.zeros(10)])
    for k in (200, 600):  # t = 1 and t = 3
        want = scipy.linalg.expm(np.array([[-k2, 1.0], [-k3, 0.0]]) * res.t[k]) @ e0
        got = np.stack([res.xbar[k] - res.x[k], res.vbar[k] - res.v[k]])
        np.testing.assert_allclose(got, want, atol=1e-8)


def test_saturation_validation():
    with pytest.raises(InputError, match="bound"):
        ns.saturation(-1.0)
    with pytest.raises(InputError, match="kind"):
        ns.saturation(1.0, kind="soft")


def _kinked_reference(loop, x0, ts, bound):
    """An independent integration of the saturated loop: scipy's DOP853 at rtol 1e-13, stopped
    at every kink (an event on u_i = ±ū, located by scipy's root finder) and restarted there."""
    import jax
    import scipy.integrate
    from jax.flatten_util import ravel_pytree

    y, unravel = ravel_pytree(loop.initial_state(x0))
    y = np.asarray(y)
    field = jax.jit(lambda t, y: ravel_pytree(loop(t, unravel(y)))[0])
    jitted_control = jax.jit(lambda t, y: loop.control(t, unravel(y)))
    last = {}

    def control(t, y):
        # scipy asks each of the 2 n events at the same (t, y): compute u there once
        key = (t, y.tobytes())
        if key not in last:
            last.clear()
            last[key] = np.asarray(jitted_control(t, y))
        return last[key]

    n = len(x0)
    events = []
    for i in range(n):
        for sign in (1.0, -1.0):
            event = lambda t, y, i=i, sign=sign: float(control(t, y)[i]) - sign * bound  # noqa: E731
            event.terminal = True
            events.append(event)
    t, t1, out = 0.0, float(ts[-1]), {}
    while t < t1:
        sol = scipy.integrate.solve_ivp(
            lambda tt, yy: np.asarray(field(tt, yy)), (t, t1), y, method="DOP853",
            rtol=1e-13, atol=1e-15, events=events, dense_output=True,
        )  # fmt: skip
        for k in np.flatnonzero((ts >= t) & (ts <= sol.t[-1])):
            out[k] = sol.sol(ts[k])[:n]
        t, y = sol.t[-1], sol.y[:, -1]
        if sol.status == 1:  # past the kink by a step far below every tolerance
            y, t = y + 1e-12 * np.asarray(field(t, y)), t + 1e-12
    return np.stack([out[k] for k in range(len(ts))])


@pytest.mark.slow
def test_a_clipped_run_meets_the_requested_tolerance():
    # the solver lands its steps on the clip's kinks and runs at a tighter tolerance there:
    # at the default rtol = 1e-8 the error was 1e-5 (measured against this reference)
    loop = ns.closed_loop(PAPER, _cases.make_law("observer"), actuator=ns.saturation(2.0))
    ts = np.linspace(0.0, 12.0, N_POINTS)
    want = _kinked_reference(loop, ref.PAPER_X0, ts, 2.0)
    res = ns.simulate(PAPER, _cases.make_law("observer"), ref.PAPER_X0, 12.0, ts=ts,
                      actuator=ns.saturation(2.0))  # fmt: skip
    assert np.max(np.abs(res.x - want)) < 10 * 1e-8
    smooth = ns.simulate(PAPER, _cases.make_law("observer"), ref.PAPER_X0, 12.0, ts=ts,
                         actuator=ns.saturation(2.0, kind="tanh"))  # fmt: skip
    assert smooth.stats["num_steps"] < res.stats["num_steps"]  # tanh has no kinks to land on
