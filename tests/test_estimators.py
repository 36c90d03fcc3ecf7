"""The estimators on their own: observer error, filter output, consensus estimates.

Each is checked against a closed form that does not depend on the game:

- observer (d3): (x̃, ṽ) = (x̄ - x, v̄ - v) obeys x̃' = -k2 x̃ + ṽ, ṽ' = -k3 x̃
  (subtract d1 from d3: the u terms cancel), so e(t) = expm([[-k2, 1], [-k3, 0]] t) e(0)
  per coordinate;
- filter (eq2)-(eq3): y = k2 s/(s + k2) x with x̂(0) = 0, i.e.
  y(t) = k2 x(t) - k2² ∫_0^t e^{-k2 (t - τ)} x(τ) dτ;
- consensus (dd3): with x frozen, z - 1 ⊗ x = expm(-k (L ⊗ I + A_0) t)(z(0) - 1 ⊗ x).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.interpolate
import scipy.linalg

import _cases
import _reference as ref
import nashseek as ns
from _cases import N_POINTS, T1


# ---------------------------------------------------------------------------
# observer error
# ---------------------------------------------------------------------------
@pytest.mark.fast_cases(1)
@pytest.mark.parametrize(
    "game_name,kind,graph_name",
    [
        ("paper", "observer", None),
        ("logcosh", "observer", None),  # non-quadratic: the error dynamics don't care
        ("quad132", "observer", None),
        ("paper", "distributed_observer", "ring"),
    ],
)
def test_observer_error_is_the_linear_system(game_name, kind, graph_name):
    g = _cases.game(game_name)
    x0 = _cases.x0(game_name)
    rng = np.random.default_rng(1)
    xbar0 = x0 + rng.normal(size=g.n)
    vbar0 = rng.normal(size=g.n)
    graph = None if graph_name is None else _cases.graph(graph_name, g.n_players)
    res = ns.simulate(
        g,
        _cases.make_law(kind),
        x0,
        T1,
        graph=graph,
        n_points=N_POINTS,
        init={"xbar": xbar0, "vbar": vbar0},
    )
    k2, k3 = _cases.GAINS[kind]["k2"], _cases.GAINS[kind]["k3"]
    M = np.array([[-k2, 1.0], [-k3, 0.0]])
    e0 = np.stack([xbar0 - x0, vbar0 - 0.0])  # (2, n): v(0) = 0
    expected = np.stack([scipy.linalg.expm(M * t) @ e0 for t in res.t])
    got = np.stack([res.xbar - res.x, res.vbar - res.v], axis=1)
    np.testing.assert_array_equal(res.xbar[0], xbar0)
    np.testing.assert_array_equal(res.vbar[0], vbar0)
    # default rtol = 1e-8 on states of size ~3: the observed error is ~1e-9; 1e-7
    # leaves 100x margin while a wrong gain or sign would be off by O(1)
    np.testing.assert_allclose(got, expected, atol=1e-7, rtol=0)
    # the observer converges although the error started at O(1)
    assert np.max(np.abs(got[-1])) < 1e-7


def test_observer_with_zero_initial_error_stays_exact():
    # x̄(0) = x(0), v̄(0) = v(0) = 0  =>  x̃ ≡ ṽ ≡ 0, and the law is velocity feedback
    g = _cases.game("paper")
    x0 = _cases.x0("paper")
    res = ns.simulate(g, _cases.make_law("observer"), x0, T1, n_points=N_POINTS, init={"xbar": x0})
    np.testing.assert_allclose(res.xbar, res.x, atol=1e-7)
    np.testing.assert_allclose(res.vbar, res.v, atol=1e-7)
    vf = _cases.run("paper", "velocity_feedback")
    np.testing.assert_allclose(res.x, vf.x, atol=1e-7)


# ---------------------------------------------------------------------------
# filter output
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["filter", "distributed_filter"])
def test_filter_output_definition_and_initial_value(kind):
    res = _cases.run("paper", kind, _cases.default_graph(kind))
    k2 = _cases.GAINS[kind]["k2"]
    # y(0) = k2 x(0) because x̂(0) = 0 (NOTES.md), not y(0) = 0
    np.testing.assert_allclose(res.y[0], k2 * ref.PAPER_X0, rtol=1e-14)
    np.testing.assert_array_equal(res.xhat[0], 0.0)
    # y = -x̂ + k2 x (eq2), and it is what the law feeds back (the same difference of terms
    # of size k2 |x| ~ 60, so equal to their rounding, 1e-14, wherever XLA fuses it apart)
    np.testing.assert_allclose(res.y, -res.xhat + k2 * res.x, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(res.w_hat, res.y, rtol=1e-13, atol=1e-12)
    # at rest the high-pass output vanishes (no DC gain)
    assert np.max(np.abs(res.y[-1])) < 1e-4


def test_filter_output_is_the_high_pass_convolution_of_x(paper_game):
    """y(t) = k2 x(t) - k2² ∫_0^t e^{-k2 (t-τ)} x(τ) dτ, from the recorded x alone."""
    k2 = _cases.GAINS["filter"]["k2"]
    ts = np.linspace(0.0, 1.0, N_POINTS)  # same length as elsewhere: no recompilation
    res = ns.simulate(paper_game, _cases.make_law("filter"), _cases.x0("paper"), T1, ts=ts)
    # quintic Hermite interpolation of x from (x, x' = v, x'' = u) at the nodes
    # (h = 0.005, error ~h^6 |x^(6)|); measured end-to-end error < 1e-7 on |y| <= 60
    x_of = scipy.interpolate.BPoly.from_derivatives(res.t, np.stack([res.x, res.v, res.u], axis=1))
    for k in (1, 4, 20, 60, 120, 200):
        t = res.t[k]
        integral, _ = scipy.integrate.quad_vec(
            lambda tau, t=t: np.exp(-k2 * (t - tau)) * x_of(tau),
            0.0,
            t,
            epsabs=1e-13,
            epsrel=1e-12,
            points=list(res.t[1:k]) if k <= 60 else None,
        )
        y = k2 * res.x[k] - k2**2 * integral
        np.testing.assert_allclose(res.y[k], y, atol=1e-6, rtol=0, err_msg=f"t = {t}")


@pytest.mark.parametrize("omega", [0.5, 3.0, 40.0])
def test_high_pass_filter_closed_form_for_a_sinusoid(omega):
    """The filter part alone, driven by x(t) = sin(ω t), x̂(0) = 0:
    ∫_0^t e^{-k2(t-τ)} sin(ωτ) dτ = (k2 sin ωt - ω cos ωt + ω e^{-k2 t}) / (k2² + ω²)."""
    import jax
    import jax.numpy as jnp

    k2 = 7.0
    filt = ns.laws.HighPassFilter(k2)

    # the part's own rhs, compiled once (scipy calls it thousands of times at ω = 40)
    @jax.jit
    def part_rhs(t, xhat):
        x = jnp.full(1, jnp.sin(omega * t))
        return filt.rhs(0.0, {"xhat": xhat}, x, None, None)["xhat"]

    def rhs(t, xhat):
        return np.asarray(part_rhs(t, xhat))

    ts = np.linspace(0.0, 3.0, 31)
    sol = scipy.integrate.solve_ivp(
        rhs, (0.0, 3.0), [0.0], t_eval=ts, method="DOP853", rtol=1e-12, atol=1e-12
    )
    y = [
        float(
            filt.output(
                0.0, {"xhat": jnp.asarray(sol.y[:, i])}, jnp.full(1, np.sin(omega * t)), None
            )[0]
        )
        for i, t in enumerate(ts)
    ]
    conv = (k2 * np.sin(omega * ts) - omega * np.cos(omega * ts) + omega * np.exp(-k2 * ts)) / (
        k2**2 + omega**2
    )
    expected = k2 * np.sin(omega * ts) - k2**2 * conv
    np.testing.assert_allclose(y, expected, atol=1e-9)
    # steady state: |Y/X| = k2 ω / sqrt(k2² + ω²), the high-pass gain
    late = ts > 2.0
    gain = k2 * omega / np.hypot(k2, omega)
    assert np.max(np.abs(np.asarray(y)[late])) <= gain * (1 + 1e-6)


# ---------------------------------------------------------------------------
# consensus estimates
# ---------------------------------------------------------------------------
@pytest.mark.fast_cases(2)
@pytest.mark.parametrize("kind", _cases.DISTRIBUTED)
@pytest.mark.parametrize("graph_name", _cases.GRAPH_NAMES)
def test_consensus_estimates_converge_to_x(kind, graph_name):
    res = _cases.run("paper", kind, graph_name)
    assert res.z.shape == (N_POINTS, 5, 10)
    np.testing.assert_array_equal(res.z[0], 0.0)
    by_hand = np.sqrt(((res.z - res.x[:, None, :]) ** 2).sum(axis=(1, 2)))
    np.testing.assert_allclose(res.consensus_error(), by_hand, rtol=1e-12)
    # initially every estimate is 0, so the error is sqrt(5) ‖x(0)‖
    assert by_hand[0] == pytest.approx(np.sqrt(5) * np.linalg.norm(ref.PAPER_X0))
    # at t1: z_i ≈ x for every player and ≈ x*. Worst case over the graphs (star)
    # is ~1e-4 at t1 = 10 (decay rate ~0.9); 2e-3 leaves margin, versus ~4 at t = 0.
    assert by_hand[-1] < 2e-3
    assert np.max(np.abs(res.z[-1] - ref.paper_ne()[None, :])) < 2e-3


@pytest.mark.parametrize(
    "kind",
    # (both laws run the same consensus part, ConsensusEstimate; the filter law's run is
    # slow-marked)
    [k if k == "distributed_observer" else pytest.param(k, marks=pytest.mark.slow)
     for k in _cases.DISTRIBUTED],
)  # fmt: skip
def test_consensus_dynamics_with_frozen_actions(kind):
    """Zero costs and estimators at rest freeze x; then z follows
    ż = -k (L ⊗ I + A_0)(z - 1 ⊗ x) exactly (weighted graph, unequal dims)."""
    g = _cases.frozen_game()
    graph = _cases.graph("weighted", 4)
    k = 0.7
    if kind == "distributed_observer":
        gains = {"k1": 1.3, "k2": 2.0, "k3": 3.0, "k4": k}
    else:
        gains = {"k1": 1.3, "k2": 2.0, "k3": k}
    law = _cases.CONSTRUCTORS[kind](**gains)
    rng = np.random.default_rng(5)
    x0 = rng.normal(size=g.n)
    z0 = rng.normal(size=(4, g.n))
    if kind == "distributed_observer":
        init = {"xbar": x0, "z": z0}  # x̄ = x, v̄ = 0 = v: the observer is at rest
    else:
        init = {"xhat": gains["k2"] * x0, "z": z0}  # y = -x̂ + k2 x = 0
    res = ns.simulate(g, law, x0, T1, graph=graph, n_points=N_POINTS, init=init)
    np.testing.assert_allclose(res.x, np.broadcast_to(x0, res.x.shape), atol=1e-14)
    np.testing.assert_allclose(res.v, 0.0, atol=1e-14)
    M = ref.leader_follower_by_hand(graph.adjacency, list(g.dims))
    d0 = (z0 - x0[None, :]).reshape(-1)
    expected = np.stack(
        [x0[None, :] + (scipy.linalg.expm(-k * M * t) @ d0).reshape(4, g.n) for t in res.t]
    )
    # linear decay of O(1) values at rtol = 1e-8: 1e-7 absolute is ~10x the solver error
    np.testing.assert_allclose(res.z, expected, atol=1e-7, rtol=0)
