# %% [markdown]
# # A law of your own, everywhere
#
# nashseek's laws are compositions of two parts (see the [architecture](../architecture.md)
# and [extending](../extending.md) pages). Here we write a velocity estimate of our own, in our
# own module, outside the package, and run it through every path nashseek has: a single
# simulation, a batch on a switching graph with both steppings, sampled-data control, a TOML
# experiment that names it by its factory, and the MPI runtime.
#
# ## The estimate
#
# The paper's filter (eq2)-(eq3) is first order. A second-order *dirty derivative* rolls off
# faster above its corner frequency $\omega$:
#
# $$ \hat w_i = \frac{\omega^2 s}{s^2 + 2\zeta\omega s + \omega^2}\, x_i, \qquad
#    \dot q_1 = q_2, \quad \dot q_2 = -\omega^2 q_1 - 2\zeta\omega q_2 + \omega^2 x_i,
#    \quad \hat w_i = q_2. $$
#
# With $x_i$ held over a sample period the pair is linear with a constant input, so its
# zero-order hold is exact, $e^{F\,\Delta t}$ and $F^{-1}(e^{F\,\Delta t} - I)\,g$: that is its
# `sampled_step`, which makes it run with `sample_period=` and under MPI. We write the module
# to a folder of its own, as you would.

# %%
# %matplotlib inline
import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np

import nashseek as ns

folder = pathlib.Path(tempfile.mkdtemp(prefix="my-law-"))
(folder / "my_law.py").write_text('''
from typing import Any, ClassVar

import jax.numpy as jnp
import jax.scipy.linalg

import nashseek as ns
from nashseek.laws import AbstractSampledVelocityEstimate, ConsensusEstimate


class DirtyDerivative(AbstractSampledVelocityEstimate):
    """w = wc^2 s / (s^2 + 2 zeta wc s + wc^2) x, per coordinate."""

    wc: Any
    zeta: Any
    state_names: ClassVar[tuple[str, ...]] = ("q1", "q2")

    def __init__(self, wc, zeta):
        self.wc = jnp.asarray(wc, dtype=float)
        self.zeta = jnp.asarray(zeta, dtype=float)

    def gains(self):
        return {"wc": self.wc, "zeta": self.zeta}

    def with_gains(self, gains):
        return DirtyDerivative(gains.get("wc", self.wc), gains.get("zeta", self.zeta))

    def init(self, x0, v0):
        return {"q1": x0, "q2": jnp.zeros_like(x0)}

    def equilibrium(self, x_star):
        return {"q1": x_star, "q2": jnp.zeros_like(x_star)}

    def output(self, t, state, x, v):
        return state["q2"]

    def rhs(self, t, state, x, v, u):
        w2 = self.wc**2
        return {"q1": state["q2"],
                "q2": -w2 * state["q1"] - 2 * self.zeta * self.wc * state["q2"] + w2 * x}

    def sampled_step(self, state, x, v, u, dt):
        w2 = self.wc**2
        F = jnp.array([[0.0, 1.0], [-w2, -2 * self.zeta * self.wc]])
        E = jax.scipy.linalg.expm(F * dt)
        G = jnp.linalg.solve(F, E - jnp.eye(2))
        q1, q2, g2 = state["q1"], state["q2"], w2 * x
        return {"q1": E[0, 0] * q1 + E[0, 1] * q2 + G[0, 1] * g2,
                "q2": E[1, 0] * q1 + E[1, 1] * q2 + G[1, 1] * g2}

    def to_errors(self, state, x, v):
        return {"q1": state["q1"] - x, "q2": state["q2"] - v}

    def from_errors(self, errors, x, v):
        return {"q1": errors["q1"] + x, "q2": errors["q2"] + v}


def make(k1=4.0, k3=200.0, wc=40.0, zeta=0.8):
    return ns.SeekingLaw(k1, ConsensusEstimate(k3, label="k3"), DirtyDerivative(wc, zeta),
                         name="dirty_derivative")
''')
sys.path.insert(0, str(folder))
import my_law  # noqa: E402

law = my_law.make()
law

# %% [markdown]
# ## One simulation, and its analysis
#
# On the paper's example (five sensors on a ring), the law converges; the result names the
# estimate's states by the names the part declares.

# %%
game = ns.games.connectivity_game()
ring = ns.Graph.ring(5)
x0 = ns.games.PAPER_X0
x_star = ns.nash_equilibrium(game)
res = ns.simulate(game, law, x0, 30.0, graph=ring, n_points=301, save="all")
print(sorted(res.states), res.q2.shape, f"|x(30) - x*| = {res.distance_to(x_star)[-1]:.2e}")
print(f"spectral abscissa {ns.analysis.spectral_abscissa(game, law, ring):.4f}")
fig, ax = ns.plotting.plot_distance(res, x_star)
fig

# %% [markdown]
# ## A batch on a switching graph, both steppings
#
# Each member of a batch equals its own `simulate`; with `stepping="shared"` the chunk is one
# loop of all its members (`BatchedLoop`) solved by the same `solve`, which steps on every
# switch of the schedule.

# %%
schedule = ns.GraphSchedule.periodic([ring, ns.Graph.complete(5)], dwell=0.3)
k1s = np.array([3.0, 4.0, 5.0])
for stepping in ("independent", "shared"):
    batch = ns.simulate_batch(game, law, x0, 4.0, graph=schedule, gains={"k1": k1s},
                              n_points=11, stepping=stepping)
    one = ns.simulate(game, law.with_gains(k1=5.0), x0, 4.0, graph=schedule, n_points=11)
    print(f"{stepping:>11}: member 2 against simulate: {np.max(np.abs(batch.x[2] - one.x)):.1e}")

# %% [markdown]
# ## Sampled data, and a TOML file that names the law by its factory

# %%
sampled = ns.simulate(game, law, x0, 1.0, graph=ring, n_points=101, sample_period=0.005)
(folder / "exp.toml").write_text(f'''
[game]
factory = "nashseek.games:connectivity_game"
[graph]
kind = "ring"
[law]
factory = "my_law:make"
[run]
t1 = 1.0
x0 = {list(x0)}
samples = 101
sample_period = 0.005
''')
from nashseek.experiments import config  # noqa: E402

run = config.run(config.load(folder / "exp.toml"))
print(f"TOML run against simulate: {np.max(np.abs(run.runs[0].x - sampled.x)):.1e}")

# %% [markdown]
# ## The MPI runtime
#
# The same file under `mpiexec -n 2 nashseek run exp.toml --runtime mpi`: each rank runs the
# loop's own period map on its players, and exchanges only its boundary players' rows with its
# neighbouring rank.

# %%
mpiexec = shutil.which("mpiexec") or str(pathlib.Path(sys.executable).parent / "mpiexec")
if pathlib.Path(mpiexec).exists():
    proc = subprocess.run([mpiexec, "-n", "2", sys.executable, "-m", "nashseek.cli", "run",
                           "exp.toml", "--runtime", "mpi", "--out", "mpi", "--dpi", "10"],
                          cwd=folder, capture_output=True, text=True, timeout=300)
    print(proc.stdout.splitlines()[0])
    got = np.loadtxt(folder / "mpi" / "run-000.csv", delimiter=",", skiprows=1)[:, 1:11]
    print(f"MPI (2 ranks) against the single process: {np.max(np.abs(got - run.runs[0].x)):.1e}")
else:
    print("mpiexec is not installed here: pip install 'nashseek[distributed]'")
