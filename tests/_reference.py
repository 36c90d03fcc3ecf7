"""Independent reference mathematics for the tests.

Everything here is derived by hand from the paper
(``/work/shared/paper/velocity-free-ne-seeking.tex``) and written in plain
NumPy. Nothing in this module calls nashseek's numerics, so it can serve as
ground truth: pseudo-gradients, Jacobians and equilibria of the test games,
and the right-hand sides of the four seeking laws.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# ---------------------------------------------------------------------------
# The paper's example (Section V), typed from the tex:
#   f_i(x) = a_i1 x_i1^2 + b_i1 x_i1 + a_i2 x_i2^2 + b_i2 x_i2 + c_i + ||x_i - x_p(i)||^2
# ---------------------------------------------------------------------------
PAPER_A = np.array([[1.0, 2.0], [3.0, 3.0], [5.0, 5.0], [6.0, 6.0], [8.0, 8.0]])
PAPER_B = np.array([[1.0, 1.0], [2.0, 3.0], [2.0, 2.0], [4.0, 4.0], [6.0, 6.0]])
PAPER_CONST = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
PAPER_PARTNER = np.array([3, 3, 1, 2, 4]) - 1  # p(i), 0-based
PAPER_N, PAPER_DIM = 5, 2
PAPER_X0 = np.array([-0.5, 0.5, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, -1.0, -1.5])
#: As printed in the paper, truncated/rounded to 3 decimals.
PAPER_NE_PUBLISHED = np.array(
    [-0.363, -0.235, -0.307, -0.426, -0.227, -0.206, -0.329, -0.347, -0.370, -0.372]
)
PAPER_OWNER = np.repeat(np.arange(PAPER_N), PAPER_DIM)

# flat coordinate r = 2 i + k
_a_flat = PAPER_A.reshape(-1)
_b_flat = PAPER_B.reshape(-1)
# coordinate of the partner that coordinate r is coupled to: x_{p(i)k}
_partner_coord = np.array([2 * PAPER_PARTNER[i] + k for i in range(5) for k in range(2)])


def paper_cost_jax(i: int):
    """f_i of the paper written directly in jax.numpy (1-based i in the paper = i+1)."""
    a1, a2 = PAPER_A[i]
    b1, b2 = PAPER_B[i]
    p = int(PAPER_PARTNER[i])
    const = PAPER_CONST[i]

    def f(x):
        xi = x[2 * i : 2 * i + 2]
        xp = x[2 * p : 2 * p + 2]
        return (
            a1 * xi[0] ** 2
            + b1 * xi[0]
            + a2 * xi[1] ** 2
            + b2 * xi[1]
            + const
            + (xi[0] - xp[0]) ** 2
            + (xi[1] - xp[1]) ** 2
        )

    return f


def paper_player_gradients(Z: np.ndarray) -> np.ndarray:
    """Block i = ∂f_i/∂x_i evaluated at row i of ``Z`` (shape (5, 10)).

    By hand: ∂f_i/∂x_ik = 2 a_ik x_ik + b_ik + 2 (x_ik - x_{p(i)k}).
    """
    Z = np.broadcast_to(np.asarray(Z, dtype=float), (PAPER_N, 10))
    r = np.arange(10)
    own = Z[PAPER_OWNER, r]
    partner = Z[PAPER_OWNER, _partner_coord]
    return 2 * _a_flat * own + _b_flat + 2 * (own - partner)


def paper_player_gradients_jax(Z):
    """:func:`paper_player_gradients` in jax.numpy, for plain diffrax references."""
    r = np.arange(10)
    own = Z[PAPER_OWNER, r]
    partner = Z[PAPER_OWNER, _partner_coord]
    return 2 * _a_flat * own + _b_flat + 2 * (own - partner)


def paper_P(x: np.ndarray) -> np.ndarray:
    return paper_player_gradients(np.broadcast_to(x, (PAPER_N, 10)))


def paper_H() -> np.ndarray:
    """∂P/∂x by hand: 2 a_ik + 2 on the diagonal, -2 at (ik, p(i)k)."""
    H = np.zeros((10, 10))
    for i in range(5):
        for k in range(2):
            r = 2 * i + k
            H[r, r] = 2 * PAPER_A[i, k] + 2
            H[r, 2 * PAPER_PARTNER[i] + k] = -2
    return H


def paper_c() -> np.ndarray:
    """P(x) = H x + c with c = b (flat)."""
    return PAPER_B.reshape(-1).copy()


def paper_ne() -> np.ndarray:
    """x* from the linear system H x* = -c (np.linalg.solve)."""
    return np.linalg.solve(paper_H(), -paper_c())


# ---------------------------------------------------------------------------
# A non-quadratic, strongly monotone variant of the paper game:
#   g_i(x) = f_i(x) + sum_k log cosh(x_ik - d_ik)
# ∂g_i/∂x_ik = paper + tanh(x_ik - d_ik); H = paper H + diag(sech^2(x - d)), so the
# symmetric part of H is at least that of the paper game (strongly monotone) and
# H is bounded (Assumption 3).
# ---------------------------------------------------------------------------
LOGCOSH_D = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.0, 0.6, -0.3, 0.4])


def _logcosh(u):
    return jnp.logaddexp(u, -u) - jnp.log(2.0)


def logcosh_cost_jax(i: int):
    base = paper_cost_jax(i)
    d = jnp.asarray(LOGCOSH_D[2 * i : 2 * i + 2])

    def f(x):
        return base(x) + jnp.sum(_logcosh(x[2 * i : 2 * i + 2] - d))

    return f


def logcosh_player_gradients(Z: np.ndarray) -> np.ndarray:
    Z = np.broadcast_to(np.asarray(Z, dtype=float), (PAPER_N, 10))
    own = Z[PAPER_OWNER, np.arange(10)]
    return paper_player_gradients(Z) + np.tanh(own - LOGCOSH_D)


def logcosh_P(x):
    return logcosh_player_gradients(np.broadcast_to(x, (PAPER_N, 10)))


def logcosh_H(x):
    return paper_H() + np.diag(1.0 / np.cosh(np.asarray(x) - LOGCOSH_D) ** 2)


# ---------------------------------------------------------------------------
# Quadratic games given by their matrix (P = A x + c): player gradients at own points
# ---------------------------------------------------------------------------
def affine_player_gradients(A: np.ndarray, c: np.ndarray, owner: np.ndarray):
    """Z -> [A[r] @ Z[owner[r]] + c[r]]_r, i.e. ∂f_i/∂x_i(z_i) for P = A x + c."""
    A = np.asarray(A, dtype=float)
    c = np.asarray(c, dtype=float)
    owner = np.asarray(owner)
    n = A.shape[0]
    N = int(owner.max()) + 1

    def grads(Z):
        Z = np.broadcast_to(np.asarray(Z, dtype=float), (N, n))
        return np.einsum("rj,rj->r", A, Z[owner]) + c

    return grads


# ---------------------------------------------------------------------------
# The four laws of the paper (and the measured-velocity baseline), by hand.
#   observer (d2)-(d3):  u = -k1 P(x) - k1 vbar
#                        xbar' = -k2 (xbar - x) + vbar,  vbar' = -k3 (xbar - x) + u
#   filter (eq1)-(eq3):  u = -k1 P(x) - k1 y,  y = -xhat + k2 x,  xhat' = -k2 xhat + k2^2 x
#   distributed (dd2)-(dd3), (Y1)-(Y3): gradient of player i at its estimate z_i,
#       z_ij' = -k (sum_k a_ik (z_ij - z_kj) + a_ij (z_ij - x_j)),   a_ii = 0,
#   with the consensus gain k = k4 (observer) or k3 (filter); for vector actions
#   "a_ij" for coordinate c is a_{i, owner(c)}.
# ---------------------------------------------------------------------------
LAW_STATES = {
    "observer": ("xbar", "vbar"),
    "filter": ("xhat",),
    "distributed_observer": ("xbar", "vbar", "z"),
    "distributed_filter": ("xhat", "z"),
    "velocity_feedback": (),
}


class HandLaw:
    """Hand-written closed loop of one law; flat state for scipy's solve_ivp.

    ``xp`` is the array module of :meth:`rhs_dict` (NumPy, or jax.numpy for a
    plain diffrax reference that shares no code with nashseek).
    """

    def __init__(
        self,
        kind,
        gains,
        player_gradients,
        owner,
        adjacency=None,
        self_estimate="consensus",
        xp=np,
    ):
        self.xp = xp
        self.kind = kind
        self.g = dict(gains)
        self.player_gradients = player_gradients
        self.owner = np.asarray(owner)
        self.n = self.owner.size
        self.N = int(self.owner.max()) + 1
        self.distributed = kind.startswith("distributed")
        self.self_estimate = self_estimate
        if self.distributed:
            self.adj = np.asarray(adjacency, dtype=float)
            assert self.adj.shape == (self.N, self.N)
            self.k_cons = self.g["k4"] if kind == "distributed_observer" else self.g["k3"]
        self.names = ("x", "v") + LAW_STATES[kind]

    def shape(self, name):
        return (self.N, self.n) if name == "z" else (self.n,)

    def pack(self, d):
        return np.concatenate([np.asarray(d[k], dtype=float).reshape(-1) for k in self.names])

    def unpack(self, y):
        out, pos = {}, 0
        for k in self.names:
            shp = self.shape(k)
            size = int(np.prod(shp))
            out[k] = y[pos : pos + size].reshape(shp)
            pos += size
        return out

    def initial(self, x0, **init):
        d = {k: np.zeros(self.shape(k)) for k in self.names}
        d["x"] = np.asarray(x0, dtype=float)
        d.update({k: np.asarray(v, dtype=float) for k, v in init.items()})
        return self.pack(d)

    def rhs_dict(self, d):
        g, xp = self.g, self.xp
        x, v = d["x"], d["v"]
        if self.distributed:
            points = d["z"]
            if self.self_estimate == "measured":
                own = self.owner[None, :] == np.arange(self.N)[:, None]
                points = xp.where(own, x[None, :], points)
            grad = self.player_gradients(points)
        else:
            grad = self.player_gradients(xp.broadcast_to(x, (self.N, self.n)))
        if "vbar" in d:
            w_hat = d["vbar"]
        elif "xhat" in d:
            w_hat = -d["xhat"] + g["k2"] * x  # y (eq2)
        else:
            w_hat = v
        u = -g["k1"] * grad - g["k1"] * w_hat
        out = {"x": v, "v": u}
        if "vbar" in d:
            out["xbar"] = -g["k2"] * (d["xbar"] - x) + d["vbar"]
            out["vbar"] = -g["k3"] * (d["xbar"] - x) + u
        if "xhat" in d:
            out["xhat"] = -g["k2"] * d["xhat"] + g["k2"] ** 2 * x
        if self.distributed:
            Z, A = d["z"], self.adj
            # sum_k a_ik (z_ij - z_kj) = (sum_k a_ik) z_ij - sum_k a_ik z_kj
            neighbours = A.sum(axis=1)[:, None] * Z - A @ Z
            anchor = A[:, self.owner]  # a_{i, owner(j)}
            out["z"] = -self.k_cons * (neighbours + anchor * (Z - x[None, :]))
        return out

    def rhs(self, t, y):
        return self.pack(self.rhs_dict(self.unpack(y)))

    def matrix(self):
        """The closed-loop matrix, assuming the game is quadratic (rhs is affine)."""
        size = sum(int(np.prod(self.shape(k))) for k in self.names)
        f0 = self.rhs(0.0, np.zeros(size))
        return np.column_stack([self.rhs(0.0, e) - f0 for e in np.eye(size)]), f0


def leader_follower_by_hand(adjacency, dims):
    """L ⊗ I + A_0 with explicit loops over (i, j-coordinate) pairs."""
    A = np.asarray(adjacency, dtype=float)
    N = A.shape[0]
    owner = [p for p in range(N) for _ in range(dims[p])]
    n = len(owner)
    M = np.zeros((N * n, N * n))
    for i in range(N):
        for c in range(n):
            row = i * n + c
            for k in range(N):
                if k != i and A[i, k] != 0:
                    M[row, row] += A[i, k]
                    M[row, k * n + c] -= A[i, k]
            M[row, row] += A[i, owner[c]]
    return M
