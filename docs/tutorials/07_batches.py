# %% [markdown]
# # Batches and large networks
#
# ## Sweeps in one compiled call
#
# `ns.simulate_batch` runs many simulations — over initial conditions, gains, noise seeds, or
# all at once — as chunks of one vmapped, compiled solve.

# %%
# %matplotlib inline
import numpy as np

import nashseek as ns

game = ns.games.connectivity_game()
x_star = ns.nash_equilibrium(game)
k1s = np.geomspace(0.5, 20, 32)
batch = ns.simulate_batch(game, ns.observer_based(k1=1.0, k2=10.0, k3=20.0), ns.games.PAPER_X0,
                          10.0, gains={"k1": k1s}, n_points=101)
print(batch)
final = batch.final_distance_to(x_star)

# %%
from matplotlib.figure import Figure

fig = Figure(figsize=(6.4, 4), layout="constrained")
ax = fig.add_subplot()
ax.loglog(k1s, final, "o-")
ax.set_xlabel("$k_1$")
ax.set_ylabel(r"$\|x(10) - x^*\|$")
ax.set_title("Observer law: final error against k1")
fig

# %% [markdown]
# A member that fails is reported by index in `batch.failures()`, never returned as numbers.
#
# ## A large market
#
# A Cournot oligopoly of $N$ firms has a closed-form equilibrium, so the distributed filter law can
# be checked at any size. On a ring of $N$ firms, the consensus gain must grow with $N$; with
# `save="signals"` the run keeps only $x$, $v$ and the signals, not the $N \times N$ estimates.

# %%
N = 40
rng = np.random.default_rng(0)
market = ns.games.Cournot(a=10.0, b=0.1, c=rng.uniform(1, 2, N), d=rng.uniform(0.5, 1, N))
q_star = ns.nash_equilibrium(market)
res = ns.simulate(market, ns.distributed_filter_based(k1=2.0, k2=20.0, k3=4.0 * N), np.zeros(N),
                  30.0, graph=ns.Graph.ring(N), save="signals", n_points=301)
print(f"N = {N}: relative error {res.distance_to(q_star)[-1] / np.linalg.norm(q_star):.2e}, "
      f"{res.stats['num_steps']} steps in {res.stats['wall_time_s']:.1f} s")
fig, ax = ns.plotting.plot_distance(res, q_star, label=f"Cournot, N = {N}, ring")
fig

# %% [markdown]
# ## A stiff network: the structured IMEX solver
#
# On a random 6-regular graph the consensus gain must grow like $N$ for the estimates to keep up
# (their slowest mode decays like $k_3 \cdot 6 / N$), and the fastest consensus mode is then
# about $k_3 (2 \cdot 6 + 1)$: an explicit solver needs a number of steps that grows like $N$,
# each touching all $N^2$ estimates. The default `solver=None` sees this and runs
# [`ns.IMEX`](../api/simulation.md#large-networks-the-structured-imex-solver) instead: the
# consensus term implicitly, with one factorisation of the graph, and the game explicitly.
# `res.stats` says which solver ran and why.

# %%
import networkx as nx  # noqa: E402

N = 100
market = ns.games.Cournot.random(N, seed=0)
graph = ns.Graph.from_networkx(nx.random_regular_graph(6, N, seed=0))
law = ns.distributed_filter_based(k1=1.0, k2=6.0, k3=4.0 * N)
res = ns.simulate(market, law, np.zeros(N), 100.0, graph=graph, rtol=1e-6, atol=1e-8,
                  save="signals", n_points=201)
q_star = market.closed_form_equilibrium()
print(res.stats["solver_choice"])
print(f"{res.stats['num_steps']} steps in {res.stats['wall_time_s']:.1f} s, relative error "
      f"{np.linalg.norm(res.final_x - q_star) / np.linalg.norm(q_star):.1e}")
fig, ax = ns.plotting.plot_distance(res, q_star, label=f"Cournot, N = {N}, 6-regular, IMEX")
fig
