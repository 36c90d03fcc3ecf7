"""A structured implicit-explicit (IMEX) solver for fields with a stiff linear part.

A field ``f(t, y)`` whose stiffness sits in a linear part ``J y`` with a fast
shifted solve ``(I - s J)^{-1}`` is split exactly as

.. math:: f(t, y) = \\underbrace{\\big(f(t, y) - J y\\big)}_{\\text{explicit}}
                  + \\underbrace{J y}_{\\text{implicit}},

and integrated by an additive Runge-Kutta method: the implicit part by an
L-stable ESDIRK, the rest explicitly. Each implicit stage is then one linear
solve with ``I - h γ J``, never a Newton iteration and never a dense Jacobian
of the whole state. The split is exact for *any* linear ``J``: the choice of
``J`` decides only how long the stable steps are, never what is computed.

The methods are Kennedy and Carpenter's ARK schemes of orders 3 to 5, each with
an embedded error estimate one order lower and an L-stable, stiffly accurate
implicit part (Kennedy & Carpenter, *Appl. Numer. Math.* 44, 2003), with the
coefficients that diffrax ships for :class:`diffrax.KenCarp3`, ``KenCarp4`` and
``KenCarp5``. The solver plugs into :func:`diffrax.diffeqsolve`
like any other, so step-size control, saving, events and progress meters are
diffrax's own. Output between steps is the cubic Hermite interpolant.

The distributed laws provide the structure: their consensus term is linear
with a shifted solve that costs one dense ``N × N`` product per stage (see
:class:`~nashseek.ConsensusFactors`).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError

__all__ = ["AbstractLinearSplit", "IMEX"]


class AbstractLinearSplit(eqx.Module):
    """The stiff linear part ``J`` of a field, on the solver's state (any pytree).

    Implement :meth:`mv` and :meth:`solve`; override :meth:`explicit` where
    ``f - J y`` is cheaper to compute directly, and :meth:`factor` where solves
    with the same ``s`` share work.
    """

    @abc.abstractmethod
    def mv(self, y: Any) -> Any:
        """``J y``."""

    def explicit(self, terms: Any, t: Any, y: Any, args: Any) -> Any:
        """``f(t, y) - J y``."""
        return jax.tree_util.tree_map(jnp.subtract, terms.vf(t, y, args), self.mv(y))

    def factor(self, s: Any) -> Any:
        """What every solve with the same ``s`` shares (one step's stages); None by default."""
        return None

    @abc.abstractmethod
    def solve(self, s: Any, r: Any, factored: Any = None) -> Any:
        """``w`` with ``(I - s J) w = r``, for a step-dependent ``s > 0``; ``factored``
        is :meth:`factor` of the same ``s``, or None."""


def _combine(base: Any, coefficients: list[float], trees: list[Any], scale: Any = 1.0) -> Any:
    """``base + scale Σ c_k tree_k`` leaf by leaf (``base`` may be None: zero), in one
    expression per leaf so that it fuses into one pass over memory."""
    pairs = [(float(c), tree) for c, tree in zip(coefficients, trees, strict=True) if c != 0.0]
    if not pairs:
        return base

    def leaf(*leaves):
        start = 1 if base is not None else 0
        total = sum(c * x for (c, _), x in zip(pairs, leaves[start:], strict=True))
        return leaves[0] + scale * total if base is not None else scale * total

    rest = [tree for _, tree in pairs]
    return jax.tree_util.tree_map(leaf, *([base] if base is not None else []), *rest)


def _tableau(method: Any):
    explicit, implicit = method.tableau.tableaus
    stages = len(implicit.a_diagonal)
    a_e = np.zeros((stages, stages))
    a_i = np.zeros((stages, stages))
    for row, (lower_e, lower_i) in enumerate(
        zip(explicit.a_lower, implicit.a_lower, strict=True), start=1
    ):
        a_e[row, :row] = lower_e
        a_i[row, :row] = lower_i
    a_i[np.diag_indices(stages)] = implicit.a_diagonal
    c = np.concatenate([[0.0], implicit.c])
    # an ARK whose two parts share their weights and nodes: one update, one error estimate
    assert np.allclose(explicit.b_sol, implicit.b_sol) and np.allclose(explicit.c, implicit.c)
    return a_e, a_i, np.asarray(implicit.b_sol), np.asarray(implicit.b_error), c


#: Kennedy and Carpenter's ARK methods by order, with diffrax's coefficients
_TABLEAUS = {
    3: _tableau(diffrax.KenCarp3),
    4: _tableau(diffrax.KenCarp4),
    5: _tableau(diffrax.KenCarp5),
}


class IMEX(diffrax.AbstractAdaptiveSolver):
    """An additive Runge-Kutta (IMEX) solver whose implicit part is a linear split.

    Parameters
    ----------
    split
        The stiff linear part and its solve (an :class:`AbstractLinearSplit`).
        :func:`~nashseek.solve` and :func:`~nashseek.simulate` fill it in from
        the closed loop (:meth:`~nashseek.ClosedLoop.linear_split`): leave it None there.
    method_order
        Which of Kennedy and Carpenter's methods: 3 (ARK3(2)4L[2]SA, 4 stages),
        4 (ARK4(3)6L[2]SA, 6 stages) or 5 (ARK5(4)8L[2]SA, 8 stages, the
        default: the fewest solves for tight tolerances on the large networks
        measured in ``docs/performance.md``).
    """

    split: Any = None
    method_order: int = eqx.field(static=True, default=5)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def __init__(self, split: AbstractLinearSplit | None = None, method_order: int = 5):
        if method_order not in _TABLEAUS:
            raise InputError(
                f"method_order must be one of {sorted(_TABLEAUS)}, got {method_order!r}"
            )
        self.split = split
        self.method_order = method_order

    def order(self, terms):
        return self.method_order

    def init(self, terms, t0, t1, y0, args):
        return self._parts(terms, t0, y0, args)  # first same as last: reused by the next step

    def _parts(self, terms, t, y, args):
        """``(f - J y, J y)`` at ``(t, y)``."""
        return self.split.explicit(terms, t, y, args), self.split.mv(y)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        if self.split is None:
            raise InputError("IMEX needs its linear split: run it through nashseek.solve")
        split = self.split
        h = t1 - t0
        # after a jump of the field the stored parts of f(y0) are stale
        e0, i0 = jax.lax.cond(
            made_jump, lambda: self._parts(terms, t0, y0, args), lambda: solver_state
        )
        A_E, A_I, B, B_ERROR, C = _TABLEAUS[self.method_order]
        s = h * float(A_I[1, 1])
        factored = split.factor(s)  # every implicit stage shares I - hγJ
        k_e, k_i = [e0], [i0]
        for i in range(1, len(C)):
            rhs = _combine(y0, [*A_E[i, :i], *A_I[i, :i]], [*k_e, *k_i], h)
            y_i = split.solve(s, rhs, factored)
            # J y_i without another product: the stage equation says y_i - rhs = s J y_i
            k_i.append(jax.tree_util.tree_map(lambda a, b: (a - b) / s, y_i, rhs))
            k_e.append(split.explicit(terms, t0 + C[i] * h, y_i, args))
        weights = [*B, *B]
        y1 = _combine(y0, weights, [*k_e, *k_i], h)
        y_error = _combine(None, [*B_ERROR, *B_ERROR], [*k_e, *k_i], h)
        e1, i1 = self._parts(terms, t1, y1, args)
        k = jax.tree_util.tree_map(
            lambda a0, b0, a1, b1: jnp.stack([h * (a0 + b0), h * (a1 + b1)]), e0, i0, e1, i1
        )
        dense = {"y0": y0, "y1": y1, "k": k}
        return y1, y_error, dense, (e1, i1), diffrax.RESULTS.successful
