# %% [markdown]
# # Mixed-order players: software agents beside physical ones
#
# The paper's players are double integrators, $\dot x_i = v_i$, $\dot v_i = u_i$. Some players
# are of first order, $\dot x_i = u_i$: a software agent, a price, a robot whose velocity is
# commanded. The paper cites Yin and Ye for games that mix both kinds (ref. [Y]). A
# first-order player uses the gradient term alone, while a second-order player keeps its
# velocity-free law:
#
# $$u_i = -k_1\,\frac{\partial f_i}{\partial x_i}(\xi_i) \quad\text{(first order)}, \qquad
# u_i = -k_1\Big(\frac{\partial f_i}{\partial x_i}(\xi_i) + \hat w_i\Big)
# \quad\text{(second order)}.$$
#
# The built-in market has four sellers: sellers 0 and 2 move physical output (double
# integrators), sellers 1 and 3 set theirs in software (first order).

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import nashseek as ns

game = ns.games.mixed_order_market()
plants = ns.games.MIXED_ORDER_PLANTS
x_star = ns.nash_equilibrium(game)
print(plants)
print("Nash equilibrium", np.round(x_star, 4))

# %% [markdown]
# Every entry point that builds a loop takes `plants=`, as names or as plant objects
# (`ns.DoubleIntegrator()`, `ns.SingleIntegrator()`, or a plant of your own).

# %%
observer = ns.observer_based(k1=1.0, k2=10.0, k3=20.0)  # observer poles -2.8, -7.2
x0 = np.zeros(game.n)
mixed = ns.simulate(game, observer, x0, 30.0, plants=plants, n_points=301)
double = ns.simulate(game, observer, x0, 30.0, n_points=301)
print("mixed plants:", mixed.plants)
for name, run in (("mixed", mixed), ("all double", double)):
    print(f"{name:>10}: |x(30) - x*| = {run.distance_to(x_star)[-1]:.2e}")

# %% [markdown]
# ## The analysis with mixed plants
#
# A first-order player has no velocity: its slot $v_i$ stays 0 and is no state of the loop.
# The analysis removes it, so the eigenvalues are those of the loop's true state. For the
# observer law the linearised loop then has, per first-order player, the gradient flow
# $\dot x_i = -k_1(\partial_i f_i)$ and the observer's own modes, which the control does not
# read. The structured spectrum of the paper's centralized laws assumes double integrators, so
# `method="auto"` uses the dense Jacobian here.

# %%
lin = ns.analysis.linearize(game, observer, plants=plants)
print(f"state entries {lin.size}, coordinates of the dynamics {lin.n_free}")
for p in (plants, None):
    rate = ns.analysis.convergence_rate(game, observer, plants=p)
    print(f"plants={p}: exact rate {rate:.4f}")

# %% [markdown]
# With all double integrators the slowest modes are those of $s^2 + k_1 s + k_1\mu$ for the
# eigenvalues $\mu$ of $H$, at rate $k_1/2 = 0.5$. In the mixed market the first-order sellers
# settle by gradient flow, and the slowest modes are a little faster. The rate predicts the
# simulation: the distance to the equilibrium decays like $e^{-\text{rate}\,t}$.

# %%
rate = ns.analysis.convergence_rate(game, observer, plants=plants)
d = mixed.distance_to(x_star)
fig, ax = plt.subplots(figsize=(5, 3.2), constrained_layout=True)
ax.semilogy(mixed.t, d, label="mixed plants")
ax.semilogy(double.t, double.distance_to(x_star), label="all double integrators")
ax.semilogy(mixed.t, d[100] * np.exp(-rate * (mixed.t - mixed.t[100])), "k:", label="analysis")
ax.set(xlabel="t", ylabel="‖x(t) − x*‖", title="observer law (d2)-(d3)")
ax.legend()
plt.show()

# %% [markdown]
# ## Distributed, and sampled data
#
# With a distributed law, every player keeps its consensus estimate $z_i$ of (dd3) whatever
# its order. The largest stable sample period works with mixed plants too: the first-order
# plant moves by $x_i + T u_i$ over a period held at $u_i$.

# %%
graph = ns.Graph.ring(4)
dlaw = ns.distributed_filter_based(k1=2.0, k2=16.0, k3=100.0)
drun = ns.simulate(game, dlaw, x0, 30.0, graph=graph, plants=plants)
print(f"distributed filter on a ring: |x(30) - x*| = {drun.distance_to(x_star)[-1]:.2e}")
print(f"exact rate: {ns.analysis.convergence_rate(game, dlaw, graph, plants=plants):.4f}")
bound = ns.analysis.max_sample_period(game, observer, plants=plants)
print(f"observer law, largest stable sample period: {bound.period:.4f}")
sampled = ns.simulate(game, observer, x0, 30.0, plants=plants, sample_period=bound.period / 4)
print(f"sampled at a quarter of it: |x(30) - x*| = {sampled.distance_to(x_star)[-1]:.2e}")
