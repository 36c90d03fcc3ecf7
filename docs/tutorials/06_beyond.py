# %% [markdown]
# # Noise, switching graphs, bounded inputs and sampled data
#
# The paper's motivation is that velocity measurements are noisy or absent. nashseek runs its
# laws under the conditions a controller meets on hardware. Every feature is a part of the closed
# loop, passed to `ns.simulate`.

# %%
# %matplotlib inline
import numpy as np

import nashseek as ns

game = ns.games.connectivity_game()
x_star = ns.nash_equilibrium(game)
x0 = ns.games.PAPER_X0
ring = ns.Graph.ring(5)

# %% [markdown]
# ## Noisy measurements
#
# `ns.MeasurementNoise(sigma_x, sigma_v)` adds white noise to the measured positions and
# velocities. Only the full-state baseline reads the velocity, so velocity noise never reaches
# the velocity-free laws:

# %%
noise = ns.MeasurementNoise(sigma_v=0.1)
runs = {
    name: ns.simulate(game, law, x0, 10.0, noise=noise, key=0, n_points=501)
    for name, law in {
        "velocity feedback (reads v)": ns.velocity_feedback(k1=4.0),
        "observer law (never reads v)": ns.observer_based(k1=4.0, k2=10.0, k3=20.0),
    }.items()
}
for name, r in runs.items():
    print(f"{name:>30}: noise {r.stats['noise']}, |x(10) - x*| = {r.distance_to(x_star)[-1]:.2e}")
fig, ax = ns.plotting.plot_distance(runs, x_star, title=r"White velocity noise, $\sigma_v = 0.1$")
fig

# %% [markdown]
# The run is a stochastic differential equation: white noise where the loop reads the
# measurement affinely, as here, and an Ornstein-Uhlenbeck (coloured) noise state where a
# nonlinear gradient reads it. `result.stats["noise"]` says which ran; the same `key` gives the
# same path.
#
# ## Switching graphs
#
# Two graphs, neither connected, whose union is the ring; the players switch every 0.1 time units.

# %%
halves = [ns.Graph.from_edges(5, [(0, 1), (2, 3)]), ns.Graph.from_edges(5, [(1, 2), (3, 4), (4, 0)])]
schedule = ns.GraphSchedule.periodic(halves, dwell=0.1)
print("each connected:", schedule.each_connected, "jointly connected over 0.2:",
      schedule.is_jointly_connected(0.2))
law = ns.distributed_filter_based(k1=4.0, k2=40.0, k3=200.0)
res = ns.simulate(game, law, x0, 15.0, graph=schedule, n_points=751)
print(f"|x(15) - x*| = {res.distance_to(x_star)[-1]:.2e}")

# %% [markdown]
# ## Bounded inputs

# %%
res = ns.simulate(game, ns.observer_based(k1=4.0, k2=10.0, k3=20.0), x0, 30.0,
                  actuator=ns.saturation(1.0), n_points=601)
print(f"max |u_applied| = {np.abs(res.u_applied).max():.3f}, "
      f"|x(30) - x*| = {res.distance_to(x_star)[-1]:.2e}")

# %% [markdown]
# ## Sampled-data control
#
# Each controller runs in discrete time with period $T_s$, holding its input between samples.
# `max_sample_period` finds the longest stable period from the spectral radius of the one-period
# map; simulation confirms it on both sides.

# %%
law = ns.observer_based(k1=4.0, k2=10.0, k3=20.0)
bound = ns.analysis.max_sample_period(game, law)
print(f"Ts* = {bound.period:.4f} ({bound.note})")
for frac in (0.8, 1.25):
    try:
        r = ns.simulate(game, law, x0, 40.0, sample_period=frac * bound.period)
        print(f"{frac:.0%} of Ts*: |x(40) - x*| = {r.distance_to(x_star)[-1]:.2e}")
    except ns.errors.SimulationDivergedError as err:
        print(f"{frac:.0%} of Ts*: diverged at t = {err.time:.3g}")

# %% [markdown]
# ## Event-triggered broadcasts, delays and lost messages
#
# In the distributed laws each player broadcasts its position and estimate to its neighbours.
# With `trigger=`, it broadcasts only when they have moved by a threshold since its last
# broadcast, checked at every sample; the neighbours use what they last received. `delay`,
# `loss` and `quantum` make the links late, lossy and coarse (see the Communication guide).

# %%
law = ns.distributed_observer_based(k1=4.0, k2=10.0, k3=21.0, k4=200.0)
Ts = ns.analysis.max_sample_period(game, law, ring, rtol=1e-3).period / 2
periodic = ns.simulate(game, law, x0, 15.0, graph=ring, sample_period=Ts)
triggered = ns.simulate(game, law, x0, 15.0, graph=ring, sample_period=Ts,
                        trigger=ns.EventTrigger(c1=0.05, rate=0.4))
for name, r in (("periodic", periodic), ("triggered", triggered)):
    print(f"{name:9s}: {r.stats['broadcasts']:6d} broadcasts, "
          f"|x(15) - x*| = {r.distance_to(x_star)[-1]:.2e}")
# the same law with each player's own measured action in its gradient: its own feedback no
# longer passes through the network, and the trigger saves far more (docs/communication.md)
own = ns.distributed_observer_based(k1=4.0, k2=10.0, k3=21.0, k4=200.0, self_estimate="measured")
mine = ns.simulate(game, own, x0, 15.0, graph=ring, sample_period=Ts,
                   trigger=ns.EventTrigger(c1=0.05, rate=0.4))
print(f"measured : {mine.stats['broadcasts']:6d} broadcasts, "
      f"|x(15) - x*| = {mine.distance_to(x_star)[-1]:.2e}")
lossy = ns.simulate(game, law, x0, 15.0, graph=ring, sample_period=Ts, loss=0.3, key=1)
print(f"30% loss : {lossy.stats['delivered']} of {lossy.stats['messages']} messages arrived, "
      f"|x(15) - x*| = {lossy.distance_to(x_star)[-1]:.2e}")

# %% [markdown]
# `max_delay` gives the largest delay, in sample periods, that the loop tolerates (exact for
# affine games). At this period the fast consensus tolerates none; a shorter period tolerates a
# few periods of delay.

# %%
for period in (Ts, Ts / 8):
    d = ns.analysis.max_delay(game, law, ring, sample_period=period)
    print(f"Ts = {period * 1e3:.2f} ms: max_delay = {d.delay} periods ({d.note})")
