# %% [markdown]
# # N-cluster games: firms that own several plants
#
# In an N-cluster game the players form coalitions. Cluster $c$ chooses all its members'
# actions $x_c$ to minimise the sum of their costs,
#
# $$F_c(x) = \sum_{i \in c} f_i(x),$$
#
# and the clusters play a Nash game against each other. The paper (Ye, Yin and Yin) names
# these games as future work, after Ye, Hu and Lewis (Automatica 2018) and Ye, Hu, Lewis and
# Xie (IEEE TAC 2019). `ns.ClusterGame(game, clusters)` wraps any game with costs and a
# partition of its players.
#
# The built-in example is a Cournot market whose firms each own several plants. Plant $p$
# produces $q_p$ at cost $c_p q_p + d_p q_p^2$ and sells at the price $a - bQ$. On its own a
# plant would play the Cournot game against every other plant, its sister plants included; in
# the cluster game each firm weighs what one plant's output costs its sister plants through the
# price. The firm of three plants restrains most; a small firm answers by producing a little
# more.

# %%
# %matplotlib inline
import numpy as np

import nashseek as ns

game = ns.games.cournot_firms(plants=(2, 3, 2), seed=0)
print(game, "\n")
x_cluster = ns.nash_equilibrium(game)  # the firms' equilibrium
x_plants = ns.nash_equilibrium(game.game)  # every plant for itself
for f, members in enumerate(game.clusters):
    mine = list(members)
    print(
        f"firm {f}: plants {mine}, output {x_cluster[mine].sum():.3f} "
        f"(as independent plants: {x_plants[mine].sum():.3f})"
    )

# %% [markdown]
# `nash_equilibrium` checks the second-order condition *per cluster*: the Hessian of each
# $F_c$ with respect to the whole block $x_c$ must be positive definite. A game can pass the
# per-player check and fail this one (two plants whose joint cost is a saddle), or the other
# way round (a player that alone would maximise, inside a cluster that minimises).
#
# ## Every law runs on a cluster game
#
# A cluster game is an `ns.AbstractGame` whose pseudo-gradient has block $i$ equal to
# $\partial F_{c(i)}/\partial x_i$: each plant descends the partial of its firm's total cost
# with respect to its own output. So the centralized laws of the paper run unchanged, without
# measuring velocities:

# %%
x0 = np.zeros(game.n)
observer = ns.observer_based(k1=4.0, k2=10.0, k3=20.0)
run = ns.simulate(game, observer, x0, 20.0, n_points=201)
print(f"observer law: |x(20) - x*| = {run.distance_to(x_cluster)[-1]:.2e}")
print(f"its exact rate: {ns.analysis.spectral_abscissa(game, observer):.3f}")

# %% [markdown]
# ## Distributed: consensus on $x$, gradient tracking inside each firm
#
# In the distributed laws plant $i$ knows only its own cost $f_i$ and hears its neighbours on
# a graph. Following Ye, Hu and Lewis, it runs two estimators (`ns.laws.ClusterConsensus`):
#
# - the leader-following consensus (dd3) of the paper, for its estimate $z_i$ of the whole
#   output profile;
# - a dynamic average consensus over its firm's links, with which the plants of firm $c$
#   track the average of $\varphi_j = |c|\,\partial f_j/\partial x_c(z_j)$, which is the firm's
#   gradient $\partial F_c / \partial x_c$. The integrators sit on the edges of a spanning tree
#   of the firm's subgraph:
#
# $$y_j = \varphi_j - \sum_{e=(j,p)} \zeta_e + \sum_{e=(k,j)} \zeta_e, \qquad
#   \dot\zeta_e = k_5\, a_{jp}\,(y_j - y_p).$$
#
# Plant $i$ feeds its own block of $y_i$ to the observer law in place of
# $\partial f_i/\partial x_i$. The sum of the $y_j$ over a firm always equals the sum of the
# $\varphi_j$, and at rest all $y_j$ agree, so they equal the firm's gradient. On the tree the
# tracking has no conserved mode, so the rest point is isolated and its linearisation is exact.
#
# Each firm's plants must be linked among themselves. On a ring of the seven plants they are:

# %%
ring = ns.Graph.ring(7)
law = ns.distributed_cluster_observer_based(k1=4.0, k2=10.0, k3=20.0, k4=200.0, k5=50.0)
print(f"distributed, ring: rate {ns.analysis.spectral_abscissa(game, law, ring):.3f}")
dist = ns.simulate(game, law, x0, 20.0, graph=ring, n_points=201)
print(f"|x(20) - x*| = {dist.distance_to(x_cluster)[-1]:.2e}")

# %% [markdown]
# On a star, the hub is plant 0 and the plants of firms 1 and 2 hear each other only through
# it, outside their firm. The law refuses it and names the first such firm (cluster 1):

# %%
try:
    ns.closed_loop(game, law, ns.Graph.star(7))
except ns.errors.GraphError as err:
    print(err)

# %% [markdown]
# ## How fast the tracking must be
#
# The tracking gain $k_5$ plays the role of the consensus gain: too slow, and the plants steer by
# a stale estimate of their firm's gradient. The exact rate over $k_5$:

# %%
k5s = np.geomspace(0.5, 500, 9)
rates = [
    ns.analysis.spectral_abscissa(game, law.with_gains(k5=k), ring) for k in k5s
]
print(np.round(rates, 3))

# %%
from matplotlib.figure import Figure

fig = Figure(figsize=(9, 3.6), layout="constrained")
ax, bx = fig.subplots(1, 2)
ax.semilogy(run.t, run.distance_to(x_cluster), label="observer (centralized)")
ax.semilogy(dist.t, dist.distance_to(x_cluster), label="distributed, ring")
ax.set_xlabel("t")
ax.set_ylabel(r"$\|x(t) - x^*\|$")
ax.legend()
bx.semilogx(k5s, rates, "o-")
bx.axhline(0, color="k", lw=0.8)
bx.set_xlabel("tracking gain $k_5$")
bx.set_ylabel(r"spectral abscissa $\alpha$")
fig
