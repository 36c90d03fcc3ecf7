"""Shared test cases: games, graphs, laws and cached simulations.

nashseek compiles one diffrax solve per (game object, law structure, graph
edge count, t1, number of recorded times). To keep the suite fast every test
takes its game objects from :func:`game`, uses the horizon :data:`T1` and
:data:`N_POINTS` recorded times, and takes simulations from :func:`run`,
which caches them for the whole session.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import _reference as ref
import nashseek as ns

T1 = 10.0
N_POINTS = 201  # every 0.05 time units

#: Gains used throughout (the paper example's defaults; see test_simulate for
#: the check that they equal nashseek.experiments.paper.DEFAULT_GAINS).
GAINS = {
    "observer": {"k1": 4.0, "k2": 10.0, "k3": 20.0},
    "filter": {"k1": 4.0, "k2": 40.0},
    "distributed_observer": {"k1": 4.0, "k2": 10.0, "k3": 20.0, "k4": 200.0},
    "distributed_filter": {"k1": 4.0, "k2": 40.0, "k3": 200.0},
    "velocity_feedback": {"k1": 4.0},
}
#: The paper's gain names of each law, typed out (not read from nashseek).
GAIN_NAMES = {
    "observer": ["k1", "k2", "k3"],
    "filter": ["k1", "k2"],
    "distributed_observer": ["k1", "k2", "k3", "k4"],
    "distributed_filter": ["k1", "k2", "k3"],
    "velocity_feedback": ["k1"],
}
CENTRALIZED = ("observer", "filter", "velocity_feedback")
DISTRIBUTED = ("distributed_observer", "distributed_filter")
ALL_LAWS = CENTRALIZED + DISTRIBUTED

CONSTRUCTORS = {
    "observer": ns.observer_based,
    "filter": ns.filter_based,
    "distributed_observer": ns.distributed_observer_based,
    "distributed_filter": ns.distributed_filter_based,
    "velocity_feedback": ns.velocity_feedback,
}


#: How far two compiled programs of one computation may differ: a few units in the last place
#: of the values' scale. A batch and its single runs, or two save modes, fuse the same
#: arithmetic into different kernels, and with the suite's quick compile
#: (``_nashseek_launcher.QUICK_COMPILE_FLAGS``, XLA's classic fusion emitters) those round
#: otherwise in the last bit (seen: 1.4e-14 on values of 100).
ROUNDING_ULPS = 16


def assert_equal_to_rounding(actual, desired, err_msg=""):
    """``actual == desired`` but for the rounding of two compilations of one computation:
    within :data:`ROUNDING_ULPS` units in the last place of ``max |desired|``."""
    desired = np.asarray(desired)
    scale = max(1.0, float(np.max(np.abs(desired), initial=0.0)))
    atol = ROUNDING_ULPS * np.finfo(np.float64).eps * scale
    np.testing.assert_allclose(actual, desired, rtol=0, atol=atol, err_msg=err_msg)


def make_law(kind, self_estimate=None, **overrides):
    gains = {**GAINS[kind], **overrides}
    if self_estimate is not None:
        gains["self_estimate"] = self_estimate
    return CONSTRUCTORS[kind](**gains)


# ---------------------------------------------------------------------------
# games
# ---------------------------------------------------------------------------
RANDOM_GAMES = {"quad4": ([1, 1, 1, 1], 0), "quad132": ([1, 3, 2], 1)}


@functools.cache
def game(name):
    if name == "paper":
        return ns.games.connectivity_game()
    if name == "logcosh":
        return ns.Game([ref.logcosh_cost_jax(i) for i in range(5)], dims=[2] * 5)
    if name in RANDOM_GAMES:
        dims, seed = RANDOM_GAMES[name]
        return ns.games.random_quadratic_game(dims, seed=seed)
    raise KeyError(name)


def x0(name):
    if name in ("paper", "logcosh"):
        return ref.PAPER_X0.copy()
    g = game(name)
    return np.random.default_rng(100 + RANDOM_GAMES[name][1]).uniform(-1.0, 1.0, g.n)


def player_gradients(name):
    """Hand-derived ∂f_i/∂x_i at each player's own point, as a NumPy function."""
    if name == "paper":
        return ref.paper_player_gradients
    if name == "logcosh":
        return ref.logcosh_player_gradients
    g = game(name)
    return ref.affine_player_gradients(g.A, g.c, ref_owner(g.dims))


def ref_owner(dims):
    return np.repeat(np.arange(len(dims)), dims)


@functools.cache
def x_star(name):
    """The Nash equilibrium, computed independently of nashseek's solver."""
    if name == "paper":
        return ref.paper_ne()
    if name == "logcosh":
        return logcosh_ne()
    g = game(name)
    return np.linalg.solve(g.A, -g.c)


def logcosh_ne():
    """Newton's method on the hand-written P and H, from the paper's NE."""
    x = ref.paper_ne()
    for _ in range(50):
        step = np.linalg.solve(ref.logcosh_H(x), -ref.logcosh_P(x))
        x = x + step
        if np.max(np.abs(step)) < 1e-15:
            break
    assert np.max(np.abs(ref.logcosh_P(x))) < 1e-13
    return x


class FrozenGame(ns.AbstractGame):
    """Zero partial gradients everywhere (no cost reads its own action, so
    ``ns.Game`` would refuse it): with x̄(0) = x(0), v̄(0) = v(0) = 0, x never moves."""

    dims: tuple[int, ...] = eqx.field(static=True)

    def player_gradients(self, points):
        return jnp.zeros(self.n, dtype=points.dtype)


@functools.cache
def frozen_game():
    return FrozenGame(dims=(1, 2, 1, 1))


# ---------------------------------------------------------------------------
# graphs
# ---------------------------------------------------------------------------
@functools.cache
def graph(name, n_players):
    if name == "random":
        return ns.Graph.random_connected(n_players, 0.5, seed=3)
    if name == "weighted":  # a weighted connected graph (path plus a chord)
        A = np.zeros((n_players, n_players))
        for i in range(n_players - 1):
            A[i, i + 1] = A[i + 1, i] = 1.0 + 0.5 * i
        A[0, n_players - 1] = A[n_players - 1, 0] = 0.3
        return ns.Graph.from_adjacency(A, name="weighted")
    return getattr(ns.Graph, name)(n_players)


GRAPH_NAMES = ("ring", "path", "complete", "star", "random")


# ---------------------------------------------------------------------------
# cached simulations
# ---------------------------------------------------------------------------
@functools.cache
def run(game_name, kind, graph_name=None, self_estimate=None):
    """Simulate with :data:`GAINS`, x0 = :func:`x0`, zero initial estimator states."""
    g = game(game_name)
    gr = None if graph_name is None else graph(graph_name, g.n_players)
    law = make_law(kind, self_estimate)
    return ns.simulate(g, law, x0(game_name), T1, graph=gr, n_points=N_POINTS)


def default_graph(kind):
    return "ring" if kind in DISTRIBUTED else None
