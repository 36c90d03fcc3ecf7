# %% [markdown]
# # Robot arms: Euler-Lagrange players without velocity measurement
#
# The paper motivates velocity-free seeking with robots that have no velocity sensor, and
# proves its results for double integrators. A robot arm moves by
#
# $$M_i(q_i)\,\ddot q_i + C_i(q_i, \dot q_i)\,\dot q_i + G_i(q_i) = \tau_i ,$$
#
# with its joint angles $q_i$ as the player's action and the torque $\tau_i$ as its input.
# This tutorial runs a team of five planar two-link arms whose tips hold a formation
# (`ns.games.arm_formation`): each arm wants its tip at a point above and in front of its
# shoulder, level with its neighbours' tips. The arms measure their joint angles only. Their
# initial velocities are not zero, and no law knows them. See [Robot players](../robots.md)
# for the equations and what the theorems cover.

# %%
# %matplotlib inline
import base64
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import HTML

import nashseek as ns
from nashseek.plotting import animate_arms, plot_arms

game = ns.games.arm_formation(5)
arms = [ns.TwoLinkArm(m1=1.0 + 0.2 * k, m2=0.8 + 0.1 * k, l1=1.0, l2=0.8, base=(1.5 * k, 0.0))
        for k in range(5)]  # fmt: skip
x0 = np.tile([0.3, 1.2], 5)  # elbow up
v0 = np.tile([0.2, -0.2], 5)  # moving, and not measured
x_star = ns.nash_equilibrium(game, x0=x0)  # the equilibrium of the basin the arms start in
print("q* of each arm:", np.round(x_star[:2], 4))

# %% [markdown]
# The costs go through the forward kinematics, so the game has several equilibria: each arm
# can reach its target elbow up or elbow down. `nash_equilibrium` finds the one near its
# start, and a run reaches the one of the basin it starts in.

# %%
print("elbow down:", np.round(ns.nash_equilibrium(game, x0=np.tile([1.5, -1.2], 5))[:2], 4))

# %% [markdown]
# ## Two ways to seek, both velocity-free
#
# Every law commands an acceleration $u_i$ and estimates the velocity from positions alone.
# An input map turns that command into a torque:
#
# - **computed torque**, $\tau_i = M_i(q_i) u_i + C_i(q_i,\hat w_i)\hat w_i + G_i(q_i)$ with
#   the law's own estimate $\hat w_i$ (`ns.computed_torque(law)`);
# - **passivity-based**, $\tau_i = G_i(q_i) + u_i$, no model inversion
#   (`ns.passivity_based(law)`): with the filter law it is a PD-plus-gravity controller with a
#   dirty derivative.
#
# Both wrap the paper's distributed filter law (Y1)-(Y3) on a ring. The estimators start at
# rest at the arms' initial angles: the filter's state at $k_2 q(0)$, so that its velocity
# estimate starts at 0 rather than at $k_2 q(0)$.

# %%
law = ns.distributed_filter_based(k1=4.0, k2=40.0, k3=200.0)
graph = ns.Graph.ring(5)
init = {"z": np.tile(x0, (5, 1)), "xhat": 40.0 * x0}
runs = {}
for name, way in (("computed torque", ns.computed_torque(law)),
                  ("passivity-based", ns.passivity_based(law))):  # fmt: skip
    runs[name] = ns.simulate(game, way, x0, 20.0, graph=graph, plants=arms, v0=v0,
                             init=init, n_points=201)  # fmt: skip
    rate = ns.analysis.spectral_abscissa(game, way, graph, x_star=x_star, plants=arms)
    print(f"{name:16s} |q(20) - q*| = {runs[name].distance_to(x_star)[-1]:.2e}, "
          f"abscissa {rate:.3f}")
ideal = ns.analysis.spectral_abscissa(game, law, graph, x_star=x_star)
print(f"double integrators: abscissa {ideal:.3f} (computed torque's linearisation is this loop)")

# %%
fig, ax = plt.subplots()
for name, res in runs.items():
    ax.semilogy(res.t, res.distance_to(x_star), label=name)
ax.set(xlabel="time $t$", ylabel=r"$\|q(t) - q^*\|$", title="Five arms on a ring")
ax.legend();

# %% [markdown]
# The torque each arm receives is recorded as `res.plant_input`. At rest it holds the arm
# against gravity: it is $G_i(q^*_i)$.

# %%
res = runs["computed torque"]
hold = np.concatenate([arm.gravity(x_star[2 * k : 2 * k + 2]) for k, arm in enumerate(arms)])
print("torque at t = 20:", np.round(res.plant_input[-1][:4], 4))
print("G(q*):           ", np.round(hold[:4], 4))

# %% [markdown]
# ## The arms, drawn as links
#
# `plot_arms` draws the arms at a few times, and `animate_arms` writes them moving.

# %%
fig, ax = plot_arms(runs["passivity-based"], arms, snapshots=4)

# %%
gif = Path(tempfile.mkdtemp()) / "arms.gif"  # (or a path of your own)
animate_arms(runs["passivity-based"], arms, gif, frames=40, dpi=60)
HTML(f'<img src="data:image/gif;base64,{base64.b64encode(gif.read_bytes()).decode()}">')

# %% [markdown]
# ## A controller's model that is 20% off
#
# `model=` gives the controller a model of its own. Here its masses are 20% too large. With
# gravity, the wrong $\hat G$ leaves $\hat M u = G - \hat G \neq 0$ at rest, so the arms settle
# away from $q^*$. The laws have no integral action, and this game's pull is weak against the
# arms' weight. In a horizontal plane ($g = 0$) the same error only changes the rate.

# %%
def heavier(arm, g):
    return ns.TwoLinkArm(m1=1.2 * float(arm.m1), m2=1.2 * float(arm.m2), l1=1.0, l2=0.8, g=g)


for g in (9.81, 0.0):
    real = [ns.TwoLinkArm(m1=float(a.m1), m2=float(a.m2), l1=1.0, l2=0.8, g=g) for a in arms]
    wrong = ns.computed_torque(law, model=[heavier(a, g) for a in arms])
    res = ns.simulate(game, wrong, x0, 20.0, graph=graph, plants=real, v0=v0, init=init,
                      n_points=5)  # fmt: skip
    print(f"g = {g:4}: |q(20) - q*| = {res.distance_to(x_star)[-1]:.2e}")

# %% [markdown]
# ## A shared joint budget
#
# A shared constraint must be affine in the actions, here the joint angles. A budget on the
# team's mean shoulder angle is one: `ns.with_constraints` wraps the robot law, and the arms
# reach the variational generalized Nash equilibrium.

# %%
budget = np.zeros((1, game.n))
budget[0, 0::2] = 1 / 5
constraints = ns.LinearConstraints(budget, [float((budget @ x_star)[0]) - 0.05])
gne = ns.generalized_nash_equilibrium(game, constraints, x0=x_star)
bounded = ns.with_constraints(
    ns.passivity_based(law), constraints, dual_gain=20.0, consensus_gain=1.0
)
res = ns.simulate(game, bounded, x0, 40.0, graph=graph, plants=arms, v0=v0, init=init,
                  n_points=5)  # fmt: skip
print(f"|q(40) - GNE| = {np.abs(res.final_x - gne.x).max():.2e}, "
      f"mean shoulder angle {float((budget @ res.final_x)[0]):.4f} <= "
      f"{float(constraints.b[0]):.4f}")
