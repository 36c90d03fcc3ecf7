# %% [markdown]
# # Shared constraints: a capacity the firms share, a disk the sensors stay in
#
# Real games share resources: a power budget, a road's capacity, a bandwidth cap. With
# shared affine constraints $A x \le b$ over the stacked actions, the point to seek is a
# generalized Nash equilibrium (GNE). nashseek seeks the *variational* GNE, in which every
# player prices the shared constraints with the same multipliers $\lambda \ge 0$:
#
# $$P(x) + A^\top \lambda = 0, \qquad A x \le b, \qquad \lambda \ge 0, \qquad
# \lambda^\top (b - A x) = 0 .$$
#
# The paper (Ye, Yin and Yin) cites Bianchi and Grammatico for continuous-time distributed
# GNE seeking; here the players are double integrators and measure no velocity.
#
# The built-in Cournot market has four firms that share a production capacity
# $\sum_i q_i \le 6$, and firms 0 and 1 share a second one, $q_0 + q_1 \le 2.6$.

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import nashseek as ns

game, constraints = ns.games.cournot_capacity()
x_ne = ns.nash_equilibrium(game)
gne = ns.generalized_nash_equilibrium(game, constraints)
print(gne)
print(f"Nash equilibrium   {np.round(x_ne, 4)}  total {x_ne.sum():.3f}")
print(f"variational GNE    {np.round(gne.x, 4)}  total {gne.x.sum():.3f}")
print(f"multipliers        {np.round(gne.multipliers, 4)}")
print(f"KKT residuals      {gne.kkt}")

# %% [markdown]
# Without the constraints the firms would produce more than the capacity; both constraints
# are active at the GNE, with positive multipliers (the prices of the two capacities).
#
# ## A velocity-free law with dual dynamics
#
# `ns.with_constraints(law, constraints)` wraps any law. Player $i$ adds $A_i^\top\lambda$ to
# its partial gradient, and the multipliers follow projected dual dynamics,
# $\dot\lambda = k_d\,\Pi_\lambda(Ax - b)$. The velocity estimate (here the observer of
# eq. d3) is unchanged, so the law still measures positions only.

# %%
x0 = np.zeros(game.n)
observer = ns.with_constraints(ns.observer_based(k1=2.0, k2=4.0, k3=4.0), constraints)
print(observer)
print(f"rest point = GNE: {np.allclose(ns.closed_loop(game, observer).rest_actions(), gne.x)}")
print(f"exact local rate: {ns.analysis.convergence_rate(game, observer):.3f}")
run = ns.simulate(game, observer, x0, 80.0, n_points=401)
print(f"|x(80) - x_GNE| = {run.distance_to(gne.x)[-1]:.2e}")
print(f"violation at t = 80: {constraints.violation(run.final_x):.2e}")

# %% [markdown]
# The analysis linearises at the GNE. On the active set the projected dynamics are linear
# (for a quadratic game the spectral abscissa is the exact local rate); the multiplier of a
# constraint that is slack at the GNE rests on $\lambda = 0$ and stays there under small
# perturbations, so the analysis removes it (`ns.analysis.linearize(...).n_free`).
#
# ## Distributed: a copy of the multipliers per player
#
# With a distributed law each player keeps its own copy $\lambda_i$ and only its share of
# the constraint, $A_i x_i \le b/N$. The copies agree by consensus over the graph, with
# integrators $\sigma$ on a spanning tree that correct the shares:
#
# $$\dot\lambda_i = k_d\,\Pi_{\lambda_i}\Big(A_i x_i - \tfrac{b}{N}
#   - k_c \sum_j a_{ij}(\lambda_i - \lambda_j) - (B\sigma)_i\Big), \qquad
#   \dot\sigma = k_d B^\top\lambda .$$
#
# No player needs the whole of $Ax$. On a path graph, with the distributed filter law
# (Y1)-(Y3):

# %%
graph = ns.Graph.path(game.n_players)
distributed = ns.with_constraints(
    ns.distributed_filter_based(k1=4.0, k2=16.0, k3=200.0),
    constraints,
    dual_gain=8.0,
    consensus_gain=4.0,
)
print(distributed)
print(f"exact local rate: {ns.analysis.convergence_rate(game, distributed, graph):.3f}")
drun = ns.simulate(game, distributed, x0, 80.0, graph=graph, n_points=401)
print(f"|x(80) - x_GNE| = {drun.distance_to(gne.x)[-1]:.2e}")
print(f"violation at t = 80: {constraints.violation(drun.final_x):.2e}")
print("each player's multipliers at t = 80:")
print(np.round(drun.estimates["lam"][-1], 6))

# %%
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.2), constrained_layout=True)
for r, label in ((run, "observer, shared λ"), (drun, "distributed filter, copies λ_i")):
    ax1.semilogy(r.t, r.distance_to(gne.x), label=label)
    ax2.plot(r.t, r.estimates["constraint_violation"], label=label)
ax1.set(xlabel="t", ylabel="‖x(t) − x_GNE‖", title="distance to the GNE")
ax2.set(xlabel="t", ylabel="max(Ax − b, 0)", title="constraint violation", xlim=(0, 20))
ax1.legend()
plt.show()

# %% [markdown]
# ## The sensors stay in a disk
#
# The paper's sensor network (Section V) with the team's centroid kept inside a disk of
# radius 0.2, linearised by an inscribed square. The unconstrained equilibrium's centroid lies
# outside; at the GNE it sits in the square's corner, with two sides active. The centroid's
# constraint rows are small ($1/5$ of a unit normal per sensor), so the dual gain is large.

# %%
game2, square = ns.games.sensor_network_disk()
gne2 = ns.generalized_nash_equilibrium(game2, square)
print(gne2, "multipliers", np.round(gne2.multipliers, 3))
law2 = ns.with_constraints(ns.observer_based(k1=4.0, k2=10.0, k3=20.0), square, dual_gain=40.0)
run2 = ns.simulate(game2, law2, ns.games.PAPER_X0, 40.0, n_points=401)
centroid = run2.x.reshape(len(run2.t), 5, 2).mean(axis=1)
print(f"|x(40) - x_GNE| = {run2.distance_to(gne2.x)[-1]:.2e}, centroid {np.round(centroid[-1], 4)}")

# %%
fig, ax = plt.subplots(figsize=(4, 4), constrained_layout=True)
corner = 0.2 * np.cos(np.pi / 4)
ax.add_patch(plt.Circle((0, 0), 0.2, fill=False, ls=":", color="grey"))
ax.add_patch(plt.Rectangle((-corner, -corner), 2 * corner, 2 * corner, fill=False))
ax.plot(centroid[:, 0], centroid[:, 1], label="centroid")
free = ns.nash_equilibrium(game2).reshape(5, 2).mean(axis=0)
ax.plot(*free, "x", color="k", label="unconstrained NE")
ax.set(aspect="equal", xlabel="centroid x", ylabel="centroid y", title="the team's centroid")
ax.legend(loc="upper right", fontsize=8)
plt.show()
