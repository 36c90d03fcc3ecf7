# %% [markdown]
# # Tuning gains for speed
#
# `ns.analysis.tune` searches for the gains that minimise the spectral abscissa, i.e. that give
# the fastest local convergence, within bounds.

# %%
# %matplotlib inline
import nashseek as ns

game = ns.games.connectivity_game()
x_star = ns.nash_equilibrium(game)
result = ns.analysis.tune(game, "observer", bounds={"k1": (0.5, 50), "k2": (1, 100),
                                                    "k3": (1, 1000)}, seed=0, maxiter=20)
print(result)

# %% [markdown]
# For the centralized laws the closed-loop spectrum is known in closed form: the slow modes are
# the roots of $s^2 + k_1 s + k_1 \mu$ for each eigenvalue $\mu$ of the game's Jacobian $H$. The
# fastest they can be is $2\mu_{\min}$, at $k_1 = 4\mu_{\min}$ (critical damping):

# %%
import numpy as np

mu = np.linalg.eigvals(np.asarray(game.jacobian(x_star))).real.min()
print(f"mu_min = {mu:.4f}: best k1 = {4 * mu:.3f}, best rate = {2 * mu:.3f}")

# %% [markdown]
# Tuned against default gains, in simulation:

# %%
default = ns.observer_based(k1=4.0, k2=10.0, k3=20.0)
tuned = ns.observer_based(**result.gains)
runs = {
    "default": ns.simulate(game, default, ns.games.PAPER_X0, 8.0, n_points=401),
    "tuned": ns.simulate(game, tuned, ns.games.PAPER_X0, 8.0, n_points=401),
}
fig, ax = ns.plotting.plot_distance(runs, x_star, title="Default and tuned observer gains")
fig
