"""Independent reference mathematics for the tests.

Everything here is derived by hand from the paper
(``/work/shared/paper/velocity-free-ne-seeking.tex``) and written in plain
NumPy. Nothing in this module calls nashseek's numerics, so it can serve as
ground truth: pseudo-gradients, Jacobians and equilibria of the test games,
and the leader-following matrix by loops. The right-hand sides of the laws
are the package's one NumPy reference,
:class:`nashseek.experiments.reference.ReferenceLaw` (the benchmark's baseline
too), which is written from the paper's equations and shares no numerics with
the laws either.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import nashseek.experiments.reference as _package_reference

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
# Quadratic games given by their matrix (P = A x + c): player gradients at own points,
# Z -> [A[r] @ Z[owner[r]] + c[r]]_r (the package's reference has the one copy)
# ---------------------------------------------------------------------------
affine_player_gradients = _package_reference.affine_player_gradients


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
