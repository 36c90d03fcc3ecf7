"""The constrained seeking laws (ns.with_constraints): rest point, exact linearisation on
the active set against hand-written matrices, convergence and feasibility, errors."""

from __future__ import annotations

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import GraphError, InputError

K1, K2, K3 = 2.0, 4.0, 3.0  # the observer's gains (d2)-(d3), distinct observer roots
DIST = {"k1": 4.0, "k2": 16.0, "k3": 200.0}  # the distributed filter's (Y1)-(Y3)
KD, KC = 2.0, 1.0  # dual and agreement gains of the distributed multipliers


def _problem(seed: int, n: int, active: int, slack: int):
    """A strongly monotone quadratic game and constraints whose variational GNE is known by
    construction: the point ``x_g``, ``active`` rows tight there with multipliers drawn
    positive, ``slack`` rows strictly satisfied; ``c`` is chosen so that
    ``M x_g + c + A_aᵀλ_a = 0``."""
    rng = np.random.default_rng(seed)
    M = np.asarray(
        ns.games.random_quadratic_game([1] * n, seed=seed, monotonicity=1.0, coupling=0.5).A
    )
    x_g = rng.uniform(-1.0, 1.0, n)
    # orthonormal rows: nearly parallel active rows would make A M⁻¹ Aᵀ ill-conditioned and
    # the primal-dual loop slow, whatever the gains
    A = np.linalg.qr(rng.normal(size=(n, active + slack)))[0].T
    lam = np.concatenate([rng.uniform(0.5, 1.5, active), np.zeros(slack)])
    b = A @ x_g + np.concatenate([np.zeros(active), rng.uniform(0.3, 1.0, slack)])
    game = ns.QuadraticGame(M, -M @ x_g - A.T @ lam)
    return game, ns.LinearConstraints(A, b), A, x_g, lam


def _match(found: np.ndarray, expected: np.ndarray) -> float:
    """Largest distance from an expected eigenvalue to the nearest one found (same count)."""
    assert found.shape == expected.shape
    return max(float(np.min(np.abs(found - mu))) for mu in expected) / max(
        1.0, float(np.max(np.abs(expected)))
    )


def _observer_matrix(M, Aa, kd):
    """The linear closed loop (x, v, x̄, v̄, λ_active) of (d2)-(d3) with A_aᵀλ added."""
    n, k = M.shape[0], Aa.shape[0]
    Z, I = np.zeros((n, n)), np.eye(n)
    u = [-K1 * M, Z, Z, -K1 * I, -K1 * Aa.T]  # d u / d(x, v, x̄, v̄, λ)
    rows = [
        [Z, I, Z, Z, np.zeros((n, k))],
        u,
        [K2 * I, Z, -K2 * I, I, np.zeros((n, k))],
        [K3 * I + u[0], u[1], -K3 * I, u[3] + 0, u[4]],
        [kd * Aa, np.zeros((k, n)), np.zeros((k, n)), np.zeros((k, n)), np.zeros((k, k))],
    ]
    return np.block(rows)


def _distributed_filter_matrix(M, Aa, adjacency, tree):
    """(x, v, x̂, z, λ, σ) of (Y1)-(Y3) with copies λ_i of the active multipliers, one
    coordinate per player (owner(c) = c), σ on the tree edges (child, parent)."""
    n, k = M.shape[0], Aa.shape[0]
    N, E = n, len(tree)
    k1, k2, k3 = DIST["k1"], DIST["k2"], DIST["k3"]
    L = np.diag(adjacency.sum(1)) - adjacency
    B = np.zeros((N, E))
    for e, (child, parent) in enumerate(tree):
        B[child, e], B[parent, e] = 1.0, -1.0
    sizes = {"x": n, "v": n, "xh": n, "z": N * n, "lam": N * k, "sig": E * k}
    off = dict(zip(sizes, np.cumsum([0, *sizes.values()])[:-1], strict=True))
    J = np.zeros((sum(sizes.values()),) * 2)

    def at(r, c):  # block view
        return J[off[r] : off[r] + sizes[r], off[c] : off[c] + sizes[c]]

    at("x", "v")[:] = np.eye(n)
    # u_c = -k1 (M[c] z_c + (A_aᵀ λ_c)_c + k2 x_c - x̂_c), z flattened (i, c) -> i*n + c
    for c in range(n):
        for d in range(n):
            J[off["v"] + c, off["z"] + c * n + d] = -k1 * M[c, d]
        for j in range(k):
            J[off["v"] + c, off["lam"] + c * k + j] = -k1 * Aa[j, c]
    at("v", "x")[:] = -k1 * k2 * np.eye(n)
    at("v", "xh")[:] = k1 * np.eye(n)
    at("xh", "xh")[:] = -k2 * np.eye(n)
    at("xh", "x")[:] = k2**2 * np.eye(n)
    # z_i' = -k3 (Σ_j a_ij (z_i - z_j) + a_ic (z_ic - x_c))
    anchor = np.zeros((N * n, N * n))
    to_x = np.zeros((N * n, n))
    for i in range(N):
        for c in range(n):
            anchor[i * n + c, i * n + c] = adjacency[i, c]
            to_x[i * n + c, c] = adjacency[i, c]
    at("z", "z")[:] = -k3 * (np.kron(L, np.eye(n)) + anchor)
    at("z", "x")[:] = k3 * to_x
    # λ_i' = kd (A_a[:, i] x_i - b_i - kc Σ_j a_ij (λ_i - λ_j) - (B σ)_i); σ' = kd Bᵀ λ
    for i in range(N):
        J[off["lam"] + i * k : off["lam"] + (i + 1) * k, off["x"] + i] = KD * Aa[:, i]
    at("lam", "lam")[:] = -KD * KC * np.kron(L, np.eye(k))
    at("lam", "sig")[:] = -KD * np.kron(B, np.eye(k))
    at("sig", "lam")[:] = KD * np.kron(B.T, np.eye(k))
    return J


# -- the rest point ---------------------------------------------------------------
def test_rest_point_is_the_variational_gne_with_its_multipliers() -> None:
    game, constraints = ns.games.cournot_capacity()
    gne = ns.generalized_nash_equilibrium(game, constraints)
    law = ns.with_constraints(ns.observer_based(k1=K1, k2=K2, k3=K3), constraints)
    loop = ns.closed_loop(game, law)
    np.testing.assert_allclose(loop.rest_actions(), gne.x, atol=1e-12)
    rest = loop.rest_state()
    np.testing.assert_allclose(rest.gradient["lam"], gne.multipliers, rtol=1e-9, atol=1e-12)
    field = loop(0.0, rest)  # the rest point is an equilibrium of the vector field
    for leaf in (field.x, field.v, *field.gradient.values(), *field.velocity.values()):
        np.testing.assert_allclose(leaf, 0.0, atol=1e-9)


def test_inactive_multipliers_are_frozen_and_the_spectrum_is_the_unconstrained_one() -> None:
    game, constraints, *_ = _problem(3, 3, active=0, slack=2)
    graph = ns.Graph.path(3)
    for base, g in (
        (ns.observer_based(k1=K1, k2=K2, k3=K3), None),
        (ns.distributed_filter_based(**DIST), graph),
    ):
        law = ns.with_constraints(base, constraints, dual_gain=KD, consensus_gain=KC)
        lin = ns.analysis.linearize(game, law, g)
        assert lin.n_free == lin.size - (2 if g is None else 2 * 3 + 2 * 2)
        found = ns.analysis.eigenvalues(game, law, g, method="dense")
        expected = ns.analysis.eigenvalues(game, base, g, method="dense")
        assert _match(np.sort_complex(found), np.sort_complex(expected)) < 1e-9


def test_centralized_linearisation_on_the_active_set_equals_the_hand_written_matrix() -> None:
    game, constraints, A, x_g, lam = _problem(5, 3, active=2, slack=1)
    gne = ns.generalized_nash_equilibrium(game, constraints)
    np.testing.assert_allclose(gne.x, x_g, atol=1e-10)
    np.testing.assert_allclose(gne.multipliers, lam, atol=1e-10)
    law = ns.with_constraints(ns.observer_based(k1=K1, k2=K2, k3=K3), constraints, dual_gain=1.5)
    found = ns.analysis.eigenvalues(game, law, method="dense")
    expected = np.linalg.eigvals(_observer_matrix(np.asarray(game.A), A[:2], 1.5))
    assert _match(found, expected) < 1e-9
    alpha = ns.analysis.spectral_abscissa(game, law)
    assert alpha == pytest.approx(float(np.max(expected.real)), rel=1e-9)


def test_distributed_linearisation_on_the_active_set_equals_the_hand_written_matrix() -> None:
    game, constraints, A, *_ = _problem(7, 4, active=1, slack=1)
    graph = ns.Graph.path(4)
    base = ns.distributed_filter_based(**DIST)
    law = ns.with_constraints(base, constraints, dual_gain=KD, consensus_gain=KC)
    found = ns.analysis.eigenvalues(game, law, graph, method="dense")
    tree = [(1, 0), (2, 1), (3, 2)]  # a path's only spanning tree
    J = _distributed_filter_matrix(np.asarray(game.A), A[[0]], graph.adjacency, tree)
    assert _match(found, np.linalg.eigvals(J)) < 1e-9


# -- convergence and feasibility -------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("active", [1, 2, 0], ids=["one", "two", "none"])
def test_constrained_laws_converge_to_the_gne_and_end_feasible(active) -> None:
    game, constraints, _, x_g, _ = _problem(11, 3, active=active, slack=2 - active)
    gne = ns.generalized_nash_equilibrium(game, constraints)
    assert int(gne.active.sum()) == active
    np.testing.assert_allclose(gne.x, x_g, atol=1e-10)
    x0 = np.array([1.0, -1.0, 0.5])
    graph = ns.Graph.path(3)
    for base, g in (
        (ns.observer_based(k1=K1, k2=K2, k3=K3), None),
        (ns.distributed_filter_based(**DIST), graph),
    ):
        kd = 1.0 if g is None else KD
        law = ns.with_constraints(base, constraints, dual_gain=kd, consensus_gain=KC)
        assert ns.analysis.spectral_abscissa(game, law, g) < 0
        result = ns.simulate(game, law, graph=g, x0=x0, t1=80.0)
        assert np.max(np.abs(result.final_x - gne.x)) < 1e-4
        assert constraints.violation(result.final_x) < 1e-4


@pytest.mark.slow  # the same two constrained laws converge to the GNE in the fast tier
# (test_constrained_laws_converge_to_the_gne_and_end_feasible), on a smaller market
def test_the_targets_on_the_capacity_market() -> None:
    """The issue's targets: the constrained observer law and the constrained distributed
    filter law on a path end within 1e-4 of the variational GNE, violation below 1e-4,
    by t = 80, with both shared constraints active."""
    game, constraints = ns.games.cournot_capacity()
    gne = ns.generalized_nash_equilibrium(game, constraints)
    assert gne.active.all()
    x0 = np.zeros(game.n)
    observer = ns.with_constraints(ns.observer_based(k1=K1, k2=K2, k3=K3), constraints)
    graph = ns.Graph.path(game.n_players)
    distributed = ns.with_constraints(
        ns.distributed_filter_based(**DIST), constraints, dual_gain=8.0, consensus_gain=4.0
    )
    for law, g in ((observer, None), (distributed, graph)):
        result = ns.simulate(game, law, graph=g, x0=x0, t1=80.0)
        assert np.max(np.abs(result.final_x - gne.x)) < 1e-4
        assert constraints.violation(result.final_x) < 1e-4
        assert result.estimates["constraint_violation"][-1] < 1e-4
        lam = np.atleast_2d(result.estimates["lam"][-1])  # (one row per copy)
        np.testing.assert_allclose(lam, np.tile(gne.multipliers, (len(lam), 1)), atol=1e-4)


def test_multipliers_stay_non_negative_along_the_run() -> None:
    game, constraints, *_ = _problem(2, 3, active=1, slack=1)
    law = ns.with_constraints(ns.observer_based(k1=K1, k2=K2, k3=K3), constraints, dual_gain=2.0)
    result = ns.simulate(game, law, x0=[2.0, -2.0, 1.0], t1=20.0)
    lam = np.asarray(result.estimates["lam"])
    assert lam.min() > -1e-6


# -- errors ------------------------------------------------------------------------
def test_bad_input_gets_clear_errors() -> None:
    game, constraints, *_ = _problem(0, 3, active=1, slack=0)
    base = ns.observer_based(k1=K1, k2=K2, k3=K3)
    with pytest.raises(InputError, match="constraints must be ns.LinearConstraints"):
        ns.with_constraints(base, np.ones((1, 3)))
    with pytest.raises(InputError, match="law must be a seeking law"):
        ns.with_constraints("observer", constraints)
    with pytest.raises(InputError, match="already constrained"):
        ns.with_constraints(ns.with_constraints(base, constraints), constraints)
    with pytest.raises(InputError, match="k_dual"):
        ns.with_constraints(base, constraints, dual_gain=-1.0)
    with pytest.raises(InputError, match="copies must be"):
        ns.with_constraints(base, constraints, copies="yes")
    wide = ns.LinearConstraints(np.ones((1, 4)), [1.0])
    with pytest.raises(InputError, match="4 columns"):
        ns.simulate(game, ns.with_constraints(base, wide), x0=np.zeros(3), t1=1.0)


def test_copies_need_one_fixed_graph() -> None:
    game, constraints, *_ = _problem(0, 3, active=1, slack=0)
    law = ns.with_constraints(ns.distributed_filter_based(**DIST), constraints)
    schedule = ns.GraphSchedule.periodic([ns.Graph.path(3), ns.Graph.ring(3)], dwell=1.0)
    with pytest.raises(
        GraphError, match=r"spanning tree.*use ns.with_constraints\(\.\.\., copies"
    ):
        ns.closed_loop(game, law, schedule, horizon=2.0)
    # what the message offers does build on the schedule
    shared = ns.with_constraints(ns.distributed_filter_based(**DIST), constraints, copies=False)
    ns.closed_loop(game, shared, schedule, horizon=2.0)
    with pytest.raises(GraphError, match="needs a communication graph"):
        ns.closed_loop(game, law)


def test_gains_are_named_and_replaceable() -> None:
    game, constraints, *_ = _problem(0, 3, active=1, slack=0)
    law = ns.with_constraints(ns.distributed_filter_based(**DIST), constraints)
    assert sorted(law.gains()) == ["k1", "k2", "k3", "k_agree", "k_dual"]
    assert law.kind == "constrained_distributed_filter"
    faster = law.with_gains(k_dual=3.0, k_agree=2.0, k3=100.0)
    assert faster.gains()["k_dual"] == 3.0 and faster.gains()["k_agree"] == 2.0
    assert faster.gains()["k3"] == 100.0
    shared = ns.with_constraints(ns.distributed_filter_based(**DIST), constraints, copies=False)
    assert isinstance(shared.gradient_info, ns.laws.SharedMultipliers)
    assert sorted(shared.gains()) == ["k1", "k2", "k3", "k_dual"]


def test_constraints_combine_with_mixed_order_players() -> None:
    """Constraints and plants are independent parts: the constrained observer law on the
    mixed-order market (two first-order sellers) ends at the GNE, and its abscissa comes
    from the loop without the first-order sellers' velocity slots."""
    game, plants = ns.games.mixed_order_market(), ns.games.MIXED_ORDER_PLANTS
    constraints = ns.LinearConstraints([[1.0, 1.0, 1.0, 1.0]], [4.0])  # total output ≤ 4
    gne = ns.generalized_nash_equilibrium(game, constraints)
    assert gne.active.all() and ns.nash_equilibrium(game).sum() > 4.0
    law = ns.with_constraints(
        ns.observer_based(k1=1.0, k2=10.0, k3=20.0), constraints, dual_gain=0.5
    )
    lin = ns.analysis.linearize(game, law, plants=plants)
    assert lin.n_free == lin.size - 2  # (v_1, v_3; the multiplier is active)
    assert ns.analysis.spectral_abscissa(game, law, plants=plants) < -0.1
    result = ns.simulate(game, law, np.zeros(4), 60.0, plants=plants)
    assert np.max(np.abs(result.final_x - gne.x)) < 1e-6
    assert constraints.violation(result.final_x) < 1e-6
