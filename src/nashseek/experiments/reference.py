"""One plain NumPy reference of the seeking laws, composed like the laws are.

The benchmark times nashseek against it (integrated by ``scipy.integrate.solve_ivp``)
and the tests check nashseek's vector fields and trajectories against it. It is
written from the paper's equations, with none of nashseek's numerics: a law's
reference is put together from references of its two parts, found by the
parts' *types* (never by the law's name), with the gains read off the parts:

- gradient information: :class:`~nashseek.laws.FullInformation` (``ξ_i = x``),
  :class:`~nashseek.laws.ConsensusEstimate` (``ξ_i = z_i``, eq. dd3 with
  ``a_ii = 0``), :class:`~nashseek.laws.MeasuredSelfConsensus` (the same, with
  player ``i``'s own block of ``ξ_i`` its measured action);
- velocity estimates: :class:`~nashseek.laws.Observer` (eq. d3),
  :class:`~nashseek.laws.HighPassFilter` (eqs. eq2-eq3),
  :class:`~nashseek.laws.MeasuredVelocity` (``ŵ = v``).

A part with no reference here raises :class:`~nashseek.errors.InputError`
naming it. The equations, with ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)``::

    observer   x̄' = -k2 (x̄ - x) + v̄,   v̄' = -k3 (x̄ - x) + u,   ŵ = v̄
    filter     x̂' = -k2 x̂ + k2² x,      ŵ = y = -x̂ + k2 x
    consensus  z_ic' = -k (Σ_j a_ij (z_ic - z_jc) + a_{i,owner(c)} (z_ic - x_c))

The array module is NumPy by default; any module with NumPy's API (``xp=``)
runs the same equations, e.g. in another integrator.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse

from ..errors import InputError
from ..laws import (
    ConsensusEstimate,
    FullInformation,
    HighPassFilter,
    MeasuredSelfConsensus,
    MeasuredVelocity,
    Observer,
    SeekingLaw,
)

__all__ = ["ReferenceLaw", "affine_player_gradients"]

PlayerGradients = Callable[[Any], Any]


def affine_player_gradients(A: Any, c: Any, owner: Any) -> PlayerGradients:
    """``Z ↦ [A[r] · Z[owner(r)] + c[r]]_r``: ``∂f_i/∂x_i(z_i)`` for ``P(x) = A x + c``."""
    A = np.asarray(A, dtype=float)
    c = np.asarray(c, dtype=float)
    owner = np.asarray(owner)

    def grads(Z):
        return np.einsum("rj,rj->r", A, Z[owner]) + c

    return grads


class _Full:
    """``ξ_i = x`` for every player: no state."""

    names: tuple[str, ...] = ()

    def __init__(self, part, ref):
        self.ref = ref

    def gradient(self, d):
        return self.ref.pseudo_gradient(d["x"])

    def rhs(self, d, out):
        pass


class _Consensus:
    """The leader-following consensus of eq. (dd3), ``a_ii = 0``; ``ξ_i = z_i``."""

    names = ("z",)

    def __init__(self, part, ref):
        if ref.adjacency is None:
            raise InputError(f"adjacency is needed for the reference of {type(part).__name__}")
        xp, A = ref.xp, ref.adjacency
        self.ref, self.k = ref, float(part.gain)
        self.degree = xp.asarray(A.sum(axis=1)[:, None])  # Σ_j a_ij
        self.anchor = xp.asarray(np.ascontiguousarray(A[:, ref.owner]))  # a_{i, owner(c)}
        # a step costs O(|E| n) with NumPy's sparse product, as in nashseek
        self.A = scipy.sparse.csr_matrix(A) if xp is np else xp.asarray(A)

    def gradient(self, d):
        return self.ref.player_gradients(self.points(d))

    def points(self, d):
        return d["z"]

    def rhs(self, d, out):
        Z, x = d["z"], d["x"]
        # -k (Σ_j a_ij (z_i - z_j) + a_{i,owner(c)} (z_ic - x_c)), in as few NumPy temporaries
        # as the formula allows (a large network's baseline is bound by memory traffic)
        dz = self.degree * Z
        dz -= self.A @ Z
        anchored = Z - x[None, :]
        anchored *= self.anchor
        dz += anchored
        dz *= -self.k
        out["z"] = dz


class _MeasuredSelf(_Consensus):
    """The consensus of eq. (dd3), with player ``i``'s own block of ``ξ_i`` its ``x_i``."""

    def __init__(self, part, ref):
        super().__init__(part, ref)
        self.own = ref.xp.asarray(ref.owner[None, :] == np.arange(ref.N)[:, None])

    def points(self, d):
        return self.ref.xp.where(self.own, d["x"][None, :], d["z"])


class _Observer:
    """The observer of eq. (d3); ``ŵ = v̄``."""

    names = ("xbar", "vbar")

    def __init__(self, part, ref):
        self.k2, self.k3 = float(part.k2), float(part.k3)

    def output(self, d):
        return d["vbar"]

    def rhs(self, d, u, out):
        innovation = d["xbar"] - d["x"]
        out["xbar"] = -self.k2 * innovation + d["vbar"]
        out["vbar"] = -self.k3 * innovation + u


class _Filter:
    """The high-pass filter of eqs. (eq2)-(eq3); ``ŵ = y = -x̂ + k2 x``."""

    names = ("xhat",)

    def __init__(self, part, ref):
        self.k2 = float(part.k2)

    def output(self, d):
        return -d["xhat"] + self.k2 * d["x"]

    def rhs(self, d, u, out):
        out["xhat"] = -self.k2 * d["xhat"] + self.k2**2 * d["x"]


class _Measured:
    """``ŵ = v``: no state."""

    names: tuple[str, ...] = ()

    def __init__(self, part, ref):
        pass

    def output(self, d):
        return d["v"]

    def rhs(self, d, u, out):
        pass


#: the reference of each part type (exact types: a subclass may change the equations)
_GRADIENT = {FullInformation: _Full, ConsensusEstimate: _Consensus,
             MeasuredSelfConsensus: _MeasuredSelf}  # fmt: skip
_VELOCITY = {Observer: _Observer, HighPassFilter: _Filter, MeasuredVelocity: _Measured}


def _reference_of(part: Any, table: dict, what: str) -> type:
    try:
        return table[type(part)]
    except KeyError:
        known = ", ".join(sorted(k.__name__ for k in table))
        raise InputError(
            f"the NumPy reference has no equations for the {what} part "
            f"{type(part).__name__}; it knows {known}"
        ) from None


class ReferenceLaw:
    """The closed loop of ``law`` on a game given by its player gradients, in plain NumPy.

    The state is flat, ``[x, v, (velocity estimate's states), (gradient part's states)]``
    (for ``scipy.integrate.solve_ivp``); :meth:`rhs_dict` works on named states.

    Parameters
    ----------
    law
        A :class:`~nashseek.SeekingLaw` whose parts have a reference (see the module).
    player_gradients
        ``Z ↦ [∂f_i/∂x_i(Z[i])]_i``: ``(N, n)`` to ``(n,)``, in the array module ``xp``.
    owner
        ``owner[c]``, the player who controls action coordinate ``c``.
    adjacency
        The ``(N, N)`` weighted adjacency, for a consensus part.
    xp
        The array module (NumPy by default).
    pseudo_gradient
        ``x ↦ P(x)``, where every player evaluates at ``x`` (full information); by
        default ``player_gradients`` of ``x`` repeated for each player.
    """

    def __init__(
        self,
        law: SeekingLaw,
        player_gradients: PlayerGradients,
        owner: Any,
        adjacency: Any = None,
        *,
        xp: Any = np,
        pseudo_gradient: Callable[[Any], Any] | None = None,
    ):
        if not isinstance(law, SeekingLaw):
            raise InputError(f"law must be a nashseek SeekingLaw, got {type(law).__name__}")
        self.xp = xp
        self.owner = np.asarray(owner)
        self.n = self.owner.size
        self.N = int(self.owner.max()) + 1
        self.adjacency = None if adjacency is None else np.asarray(adjacency, dtype=float)
        if self.adjacency is not None and self.adjacency.shape != (self.N, self.N):
            raise InputError(
                f"adjacency must be ({self.N}, {self.N}) for {self.N} players, got "
                f"{self.adjacency.shape}"
            )
        self.k1 = float(law.k1)
        self.player_gradients = player_gradients
        self.pseudo_gradient = pseudo_gradient or (
            lambda x: player_gradients(xp.broadcast_to(x, (self.N, self.n)))
        )
        self.gradient = _reference_of(law.gradient_info, _GRADIENT, "gradient-information")(
            law.gradient_info, self
        )
        self.velocity = _reference_of(law.velocity_estimate, _VELOCITY, "velocity-estimate")(
            law.velocity_estimate, self
        )
        self.names = ("x", "v") + self.velocity.names + self.gradient.names
        self.sizes = [int(np.prod(self.shape(k))) for k in self.names]
        ends = np.cumsum(self.sizes).tolist()
        self._slices = [
            (k, slice(e - size, e), self.shape(k))
            for k, size, e in zip(self.names, self.sizes, ends, strict=True)
        ]

    @property
    def states(self) -> tuple[str, ...]:
        """The estimator states' names."""
        return self.names[2:]

    def shape(self, name: str) -> tuple[int, ...]:
        return (self.N, self.n) if name == "z" else (self.n,)

    def pack(self, d: dict[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(d[k], dtype=float).reshape(-1) for k in self.names])

    def unpack(self, y: Any) -> dict[str, Any]:
        return {k: y[where].reshape(shape) for k, where, shape in self._slices}

    def initial(self, x0: Any, **init: Any) -> np.ndarray:
        """The flat initial state: ``x0``, zeros elsewhere, any state named in ``init``."""
        d = {k: np.zeros(self.shape(k)) for k in self.names}
        d["x"] = np.asarray(x0, dtype=float)
        unknown = set(init) - set(self.names)
        if unknown:
            raise InputError(f"init names unknown state(s) {sorted(unknown)}: {self.names}")
        d.update({k: np.asarray(v, dtype=float) for k, v in init.items()})
        return self.pack(d)

    def rhs_dict(self, d: dict[str, Any]) -> dict[str, Any]:
        """The time derivative of the named states ``d``."""
        u = -self.k1 * (self.gradient.gradient(d) + self.velocity.output(d))
        out = {"x": d["v"], "v": u}
        self.velocity.rhs(d, u, out)
        self.gradient.rhs(d, out)
        return out

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """The time derivative of the flat state (``solve_ivp``'s signature)."""
        out = self.rhs_dict(self.unpack(y))
        return np.concatenate([np.ravel(out[k]) for k in self.names])

    def matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """``(M, f0)`` with ``rhs(y) = M y + f0``, assuming the game is quadratic."""
        size = sum(self.sizes)
        f0 = self.rhs(0.0, np.zeros(size))
        return np.column_stack([self.rhs(0.0, e) - f0 for e in np.eye(size)]), f0
