"""The design supports batches: gains and states are pytree leaves that vmap."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import nashseek as ns


def test_vector_field_vmaps_over_gains():
    game = ns.games.random_quadratic_game([1, 2, 1], seed=3)
    graph = ns.Graph.path(3)
    loop = ns.closed_loop(game, ns.distributed_filter_based(k1=1.0, k2=5.0, k3=20.0), graph)
    s = loop.initial_state(np.linspace(-1, 1, game.n), v0=np.ones(game.n))
    k1s = jnp.array([0.5, 1.0, 2.0, 4.0])

    def field_at(k1):
        lp = eqx.tree_at(lambda lp: lp.law.k1, loop, k1)
        return lp(0.0, s).v

    batched = jax.vmap(field_at)(k1s)
    for i, k1 in enumerate(k1s):
        single = ns.closed_loop(
            game, ns.distributed_filter_based(k1=float(k1), k2=5.0, k3=20.0), graph
        )(0.0, s).v
        np.testing.assert_allclose(batched[i], single, rtol=1e-14, atol=1e-14)
    # u = -k1 (P(z) + y) is linear in k1 for fixed state
    per_unit_gain = np.asarray(batched / k1s[:, None])
    np.testing.assert_allclose(per_unit_gain, np.tile(per_unit_gain[0], (4, 1)), rtol=1e-12)
