# %% [markdown]
# # Your own game, with vector actions
#
# A game is a list of costs $f_i(x)$ of the whole action vector $x$, and the size of each
# player's action. Costs are ordinary JAX functions: nashseek differentiates them exactly.
#
# Here three robots in the plane each want to reach their own goal, but pay for standing close
# to the others (a smooth repulsion) — so no robot reaches its goal exactly.

# %%
# %matplotlib inline
import jax.numpy as jnp
import numpy as np

import nashseek as ns

goals = jnp.array([[1.0, 0.0], [-0.5, 0.8], [-0.5, -0.8]])


def cost(i):
    def f(x):
        p = x.reshape(3, 2)
        pull = jnp.sum((p[i] - goals[i]) ** 2)
        push = sum(jnp.exp(-jnp.sum((p[i] - p[j]) ** 2)) for j in range(3) if j != i)
        return pull + 0.5 * push

    return f


game = ns.Game([cost(i) for i in range(3)], dims=[2, 2, 2])
x_star = ns.nash_equilibrium(game)
print(np.round(x_star.reshape(3, 2), 4))

# %% [markdown]
# `nash_equilibrium` checks what it returns: the pseudo-gradient vanishes there, every cost is
# finite, and each player's own Hessian block is positive definite — so each robot's cost is at
# a minimum in its own action, not a maximum or a saddle.
#
# Each robot's own partial gradient $\partial f_i / \partial x_i$ is available directly:

# %%
P = game.pseudo_gradient(x_star)
print("|P(x*)| =", float(jnp.linalg.norm(P)))
print("H(x*) eigenvalues:", np.round(np.linalg.eigvals(np.asarray(game.jacobian(x_star))).real, 3))

# %% [markdown]
# ## Seeking the equilibrium without velocities
#
# The high-pass-filter law (eq1)-(eq3) replaces the velocity by the output of a filter of the
# measured position.

# %%
law = ns.filter_based(k1=3.0, k2=30.0)
res = ns.simulate(game, law, x0=np.zeros(6), t1=12.0, n_points=601)
print(f"|x(12) - x*| = {res.distance_to(x_star)[-1]:.2e}")
fig, ax = ns.plotting.plot_positions(res, x_star=x_star, title="Three robots, filter law")
fig

# %% [markdown]
# The filter output `res.y` tracks the true velocity `res.v` once the transient has passed:

# %%
err = np.linalg.norm(res.y - res.v, axis=1)
print(f"max |y - v| over t > 2: {err[res.t > 2].max():.2e}")

# %% [markdown]
# Wrong input is caught before any work starts, with a message that names the argument:

# %%
try:
    ns.simulate(game, law, x0=np.zeros(5), t1=1.0)
except ns.errors.InputError as err:
    print(err)
