# %% [markdown]
# # The paper's example
#
# Section V of the paper (Ye, Yin and Yin) places five mobile sensors in the plane. Each sensor
# $i$ chooses its position $x_i \in \mathbb{R}^2$ and pays a cost that pulls it towards its own
# target while keeping it connected to the others; the Nash equilibrium is where no sensor can
# lower its cost by moving alone. The sensors are double integrators, $\dot x_i = v_i$,
# $\dot v_i = u_i$, and they cannot measure $v_i$.
#
# `nashseek reproduce` runs this example with all four laws. This tutorial does the same from
# Python, one step at a time.

# %%
# %matplotlib inline
import numpy as np

import nashseek as ns
from nashseek.experiments import paper

game = ns.games.connectivity_game()
x_star = ns.nash_equilibrium(game)
print(game)
print("x* =", np.round(x_star, 4))

# %% [markdown]
# The paper prints the equilibrium to three decimals; the computed one agrees to within that
# rounding:

# %%
print(np.max(np.abs(x_star - np.array(paper.PAPER_NASH_EQUILIBRIUM))))

# %% [markdown]
# ## One law
#
# The observer-based law (d2)-(d3) runs a velocity observer per player and feeds back its
# estimate $\bar v_i$ instead of the velocity. Its gains are the paper's $k_1, k_2, k_3$.

# %%
law = ns.observer_based(k1=4.0, k2=10.0, k3=20.0)
res = ns.simulate(game, law, ns.games.PAPER_X0, 10.0, n_points=501)
print(f"|x(10) - x*| = {res.distance_to(x_star)[-1]:.2e}")
print(f"|v(10)|      = {res.velocity_norm()[-1]:.2e}")

# %%
fig, ax = ns.plotting.plot_positions(res, x_star=x_star, title="Actions under the observer law")
fig

# %% [markdown]
# ## All four laws
#
# `paper.run` simulates the four laws with the documented defaults (the paper gives neither its
# gains nor its graph; nashseek uses the ring 1-2-3-4-5-1 for the distributed laws).

# %%
example = paper.run()
print(example.table())

# %%
fig, ax = ns.plotting.plot_distance(example.results, x_star, title="Distance to x*")
fig

# %% [markdown]
# ## The sensors in their plane
#
# Each sensor's action is a point in the plane. `plot_plane` draws each path from a hollow circle
# (start) to a filled one (end), the equilibrium as stars, and the communication links (here at
# the start positions) of the distributed law:

# %%
res = example.results["distributed_filter"]
fig, ax = ns.plotting.plot_plane(res, x_star=x_star, links="start")
fig

# %% [markdown]
# `ns.plotting.animate(res, "sensors.gif", x_star=x_star)` writes the same as an animation
# (`nashseek reproduce --animate` writes one per law).
#
# The distributed laws are a little slower: each player evaluates its gradient at its
# *estimate* $z_i$ of everyone's positions, which its neighbours' estimates and the leader-following
# consensus of (dd3) keep close to the truth. The communication graph:

# %%
fig, ax = ns.plotting.plot_graph(example.graph, title="Communication graph")
fig
