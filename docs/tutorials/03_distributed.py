# %% [markdown]
# # Distributed laws and graphs
#
# In the distributed laws (dd2)-(dd3) and (Y1)-(Y3) player $i$ knows only its own action and what
# its neighbours on a communication graph tell it. It keeps an estimate $z_i$ of the whole action
# profile and evaluates its gradient there. The estimates follow a leader-following consensus:
# player $i$ is anchored to the true action $x_j$ only if it is a neighbour of $j$.
#
# The consensus gain must be large on a sparse graph. This tutorial shows why.

# %%
# %matplotlib inline
import numpy as np

import nashseek as ns

game = ns.games.connectivity_game()
x_star = ns.nash_equilibrium(game)
graphs = {"ring": ns.Graph.ring(5), "path": ns.Graph.path(5), "complete": ns.Graph.complete(5)}
for name, g in graphs.items():
    print(f"{name:>9}: algebraic connectivity {g.algebraic_connectivity:.3f}")

# %% [markdown]
# ## How fast the estimates must be
#
# The exact local rate of the closed loop is the spectral abscissa $\alpha$ of its Jacobian at
# the equilibrium (negative: stable). Over the consensus gain $k_3$ of the distributed filter law:

# %%
k3s = np.geomspace(5, 2000, 14)
rates = {}
for name, g in graphs.items():
    rates[name] = [
        ns.analysis.spectral_abscissa(game, ns.distributed_filter_based(k1=4, k2=40, k3=k), g)
        for k in k3s
    ]
    print(name, np.round(rates[name], 3))

# %%
from matplotlib.figure import Figure

fig = Figure(figsize=(6.4, 4), layout="constrained")
ax = fig.add_subplot()
for name, r in rates.items():
    ax.semilogx(k3s, r, "o-", label=name)
ax.axhline(0, color="k", lw=0.8)
ax.set_xlabel("consensus gain $k_3$")
ax.set_ylabel(r"spectral abscissa $\alpha$")
ax.legend()
fig

# %% [markdown]
# On the complete graph every player hears every action, and modest gains suffice. On the ring
# and the path an action reaches a distant player only through a chain of estimates, whose
# slowest mode decays at a rate proportional to the gain times the graph's connectivity, so the
# gain must be larger for the estimates to keep up with the actions; below it, the loop is
# unstable ($\alpha > 0$).
#
# ## A run on the ring

# %%
law = ns.distributed_filter_based(k1=4.0, k2=40.0, k3=200.0)
res = ns.simulate(game, law, ns.games.PAPER_X0, 10.0, graph=graphs["ring"], n_points=501)
print(f"|x(10) - x*| = {res.distance_to(x_star)[-1]:.2e}")
fig, ax = ns.plotting.plot_distance(res, x_star, label="ring, k3 = 200")
ax.semilogy(res.t, res.estimates["consensus_error"], "--", label=r"$\max_i \|z_i - x\|$")
ax.legend()
fig

# %% [markdown]
# A disconnected graph is refused, because the players' estimates could never agree:

# %%
try:
    ns.simulate(game, law, ns.games.PAPER_X0, 1.0, graph=ns.Graph.from_edges(5, [(0, 1), (2, 3)]))
except ns.errors.GraphError as err:
    print(err)
