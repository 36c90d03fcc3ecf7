# %% [markdown]
# # The theorems against reality
#
# The paper proves convergence under sufficient gain conditions (Theorems 1-4). nashseek decides
# them exactly — "satisfied" means admissible free constants exist — and compares them with the
# true stability of the linearised closed loop.

# %%
# %matplotlib inline
import nashseek as ns

game = ns.games.connectivity_game()
ring = ns.Graph.ring(5)
K = ns.analysis.game_constants(game)
print(f"m = {K.m:.3f}, h = {K.h:.3f}, max l_i = {K.l_max:.3f}")

# %% [markdown]
# Do the `nashseek reproduce` gains satisfy Theorem 1?

# %%
law = ns.observer_based(k1=4.0, k2=10.0, k3=20.0)
check = ns.analysis.theorem_conditions(game, law)
print(check.satisfied, check.bounds)
print(check.reasons)

# %% [markdown]
# They do not: the theorem asks $k_1 > h + c^2/(4m)$, about $3.9 \cdot 10^4$ on this game. Yet
# the gains are stable, and converge at rate 2:

# %%
alpha = ns.analysis.spectral_abscissa(game, law)
print(f"spectral abscissa {alpha:.4f}: stable = {alpha < 0}")

# %% [markdown]
# ## The certified region is a corner of the stable region
#
# A stability map computes $\alpha$ over a log grid of two gains and hatches the part the theorem
# certifies.

# %%
smap = ns.analysis.stability_map(game, "observer", n=21)
fig, ax = ns.plotting.plot_stability_map(smap, title="Observer law: exact stability vs Theorem 1")
fig

# %% [markdown]
# For a distributed law the map also shows where stability really ends: consensus gains that
# are too small on the ring are unstable, far below anything the theorem would certify.

# %%
smap = ns.analysis.stability_map(game, "distributed_observer", ring, n=15)
fig, ax = ns.plotting.plot_stability_map(smap, title="Distributed observer law on the ring")
fig
