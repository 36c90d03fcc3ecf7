# %% [markdown]
# # Model-free seeking: players that only measure their costs
#
# A mobile sensor in the field often measures the *value* of its own cost (a signal
# strength, a price) but has no formula for its gradient. This tutorial builds such a game
# from plain Python functions, runs velocity-free extremum seeking on it, and compares the
# averaged system's prediction (its rate and its residual) with simulation. The law and the
# averaging are explained in [Model-free seeking](../model_free.md); the dither and the
# demodulation follow Frihauf, Krstić and Başar (IEEE TAC 2012), and the damping without
# velocity measurement is the paper's observer (d3).
#
# ## A game known by its values
#
# Two players with scalar actions and quadratic costs, written as NumPy functions:

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np

import nashseek as ns

A = np.array([[2.0, 0.5], [0.3, 3.0]])
c = np.array([1.0, -1.0])


def cost(i):
    def f(x):
        return float(0.5 * A[i, i] * x[i] ** 2 + x[i] * (A[i] @ x - A[i, i] * x[i] + c[i]))

    return f


values = ns.Game.from_values([cost(0), cost(1)], dims=[1, 1])
x_star = np.linalg.solve(A, -c)  # where both partial derivatives vanish
print("x* =", x_star)

# %% [markdown]
# The game has no gradient, so a gradient-based law refuses it, and says what runs on it:

# %%
try:
    ns.simulate(values, ns.observer_based(k1=2.0, k2=5.0, k3=10.0), [1.0, 1.0], 1.0)
except ns.errors.InputError as error:
    print(error)

# %% [markdown]
# ## Extremum seeking
#
# Every player dithers its action with a sinusoid of its own frequency, washes out the mean
# of its measured cost, demodulates it into a gradient estimate, and closes the loop through
# the paper's observer instead of a velocity measurement. The same law runs on the game
# written in JAX, reading only its values; the two loops agree to rounding, and the JAX one
# is much faster (no host callback per evaluation), so the rest of this page uses it.

# %%
game = ns.QuadraticGame(A, c)
law = ns.extremum_seeking()
print(law)
short_values = ns.simulate(values, law, [1.0, 1.0], 2.0, n_points=5)
short_jax = ns.simulate(game, law, [1.0, 1.0], 2.0, n_points=5)
print("largest difference over 2 s:", np.abs(short_values.x - short_jax.x).max())

# %% [markdown]
# ## The averaged system against simulation
#
# Averaged over the dither periods, the loop is the paper's observer law with a slower,
# scaled gradient. `ns.analysis.averaged_extremum_seeking` gives that averaged loop's rate,
# and the residual it predicts: the dither keeps the players moving about x* with an
# amplitude proportional to `a`.

# %%
t1 = 200.0
tail = np.linspace(0.9 * t1, t1, 2001)
rows = []
for a in (0.02, 0.01):
    run_law = ns.extremum_seeking(a=a)
    averaged = ns.analysis.averaged_extremum_seeking(game, run_law, x_star=x_star)
    run = ns.simulate(game, run_law, x_star + 1.0, t1, ts=tail)
    measured = np.linalg.norm(run.dithered - x_star, axis=1).mean()
    rows.append((a, averaged.rate, averaged.residual(0.9 * t1, t1), measured))
print(f"{'a':>6} {'rate':>8} {'predicted':>10} {'measured':>10}")
for a, rate, predicted, measured in rows:
    print(f"{a:6.3f} {rate:8.4f} {predicted:10.3e} {measured:10.3e}")
print("halving a divides the residual by", rows[0][3] / rows[1][3])

# %% [markdown]
# The transient follows the averaged rate: on a log scale the distance to x* falls along
# the line of slope `-rate` until it reaches the dither's floor.

# %%
run = ns.simulate(game, law, x_star + 1.0, 60.0, n_points=1201)
averaged = ns.analysis.averaged_extremum_seeking(game, law, x_star=x_star)
distance = np.linalg.norm(run.x - x_star, axis=1)
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.semilogy(run.t, distance, label="simulation")
ax.semilogy(run.t, distance[0] * np.exp(-averaged.rate * run.t), "--", label="averaged rate")
ax.set_xlabel("t [s]")
ax.set_ylabel("‖x − x*‖")
ax.legend()
fig.tight_layout()
