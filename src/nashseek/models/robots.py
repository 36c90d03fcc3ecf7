"""Euler-Lagrange players: robot arms with their own inertia, Coriolis and gravity terms.

Each player ``i`` is a mechanical system in its joint angles ``q_i`` (its coordinates of the
game's action), moved by the torque ``τ_i`` it receives:

    M_i(q_i) q̈_i + C_i(q_i, q̇_i) q̇_i + G_i(q_i) = τ_i

with a symmetric positive definite mass matrix ``M_i``. The velocity ``q̇_i`` is a state of
the plant and is never measured: the laws see ``q_i`` alone. A plant of this module is a
part like :class:`~nashseek.DoubleIntegrator`, given through ``plants=`` (one per player,
and it may be mixed with the integrators); each player is given its own arm, on its own
coordinates, even where several players are given one instance.

- :class:`EulerLagrange` takes the model as JAX callables of one player's ``q`` (and ``q̇``
  for the Coriolis matrix).
- :class:`TwoLinkArm` is the planar two-link arm of the textbooks (Spong, Hutchinson and
  Vidyasagar, *Robot Modeling and Control*, 2006, Sec. 7.4), and :class:`Pendulum` a single
  link; their numbers are array leaves (a new arm does not recompile).
- A model of one's own subclasses :class:`AbstractEulerLagrange` and implements
  :meth:`~AbstractEulerLagrange.mass`, :meth:`~AbstractEulerLagrange.coriolis` and
  :meth:`~AbstractEulerLagrange.gravity`.

The laws command an acceleration; an input map turns it into a torque
(:func:`~nashseek.computed_torque`, :func:`~nashseek.passivity_based`). An arm has no exact
sampled-data step: in sampled data it runs by the plants' default form (the torque held over
the period, Runge-Kutta substeps).
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_gain, check_real
from ..errors import InputError
from .plant import PLANT_KINDS, AbstractPlant

__all__ = ["AbstractEulerLagrange", "EulerLagrange", "TwoLinkArm", "Pendulum"]

#: the relative asymmetry of a mass matrix that counts as symmetric
SYMMETRY_RTOL = 1e-9

_PER_JOINT = "(d),(d),(d)->(d)"


class AbstractEulerLagrange(AbstractPlant):
    """``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ`` for one player's joints ``q`` (see the module).

    Implement :meth:`mass`, :meth:`coriolis` and :meth:`gravity` for one player's ``(d,)``
    arrays; the plant applies them to every member of a batch.
    """

    per_player: ClassVar[bool] = True
    kind: ClassVar[str] = "euler_lagrange"

    @abc.abstractmethod
    def mass(self, q: jax.Array) -> jax.Array:
        """The ``(d, d)`` mass matrix ``M(q)``, symmetric positive definite."""

    @abc.abstractmethod
    def coriolis(self, q: jax.Array, qd: jax.Array) -> jax.Array:
        """The ``(d, d)`` Coriolis and centrifugal matrix ``C(q, q̇)``."""

    @abc.abstractmethod
    def gravity(self, q: jax.Array) -> jax.Array:
        """The ``(d,)`` gravity torque ``G(q)`` (the gradient of the potential energy)."""

    def _acceleration(self, q: jax.Array, qd: jax.Array, tau: jax.Array) -> jax.Array:
        rhs = tau - self.coriolis(q, qd) @ qd - self.gravity(q)
        return jnp.linalg.solve(self.mass(q), rhs)

    def _torque(self, q: jax.Array, qd: jax.Array, qdd: jax.Array) -> jax.Array:
        return self.mass(q) @ qdd + self.coriolis(q, qd) @ qd + self.gravity(q)

    def __call__(self, t: Any, x: jax.Array, v: jax.Array, u: jax.Array):
        """``(q̇, q̈)`` under the torque ``u``."""
        return v, jnp.vectorize(self._acceleration, signature=_PER_JOINT)(x, v, u)

    def inverse_dynamics(self, x: jax.Array, w: jax.Array, a: jax.Array) -> jax.Array:
        """The torque ``M(q) a + C(q, w) w + G(q)``."""
        return jnp.vectorize(self._torque, signature=_PER_JOINT)(x, w, a)

    def check_at(self, x: np.ndarray, where: str = "plants") -> None:
        """The model's shapes at ``x`` (one player's joints), and a symmetric positive
        definite mass matrix there."""
        q = np.asarray(x, dtype=float)
        d = q.shape[-1]
        qj = jnp.asarray(q.reshape(-1, d)[0])
        for name, value, shape in (
            ("mass(q)", lambda: self.mass(qj), (d, d)),
            ("coriolis(q, qd)", lambda: self.coriolis(qj, jnp.zeros(d)), (d, d)),
            ("gravity(q)", lambda: self.gravity(qj), (d,)),
        ):
            try:
                got = np.asarray(value(), dtype=float)
            except (TypeError, ValueError, IndexError) as err:
                raise InputError(
                    f"{where}: the {self.label} model's {name} failed for a player with {d} "
                    f"joint(s): {err}"
                ) from None
            if got.shape != shape:
                raise InputError(
                    f"{where}: the {self.label} model's {name} has shape {got.shape}, but the "
                    f"player has {d} coordinate(s) (joints): expected {shape}"
                )
            if not np.all(np.isfinite(got)):
                raise InputError(f"{where}: the {self.label} model's {name} is not finite at q0")
            if name == "mass(q)":
                _check_mass(got, where, self.label)


def _check_mass(m: np.ndarray, where: str, label: str) -> None:
    scale = max(float(np.max(np.abs(m))), 1e-300)
    if np.max(np.abs(m - m.T)) > SYMMETRY_RTOL * scale:
        raise InputError(f"{where}: the {label} model's mass matrix is not symmetric at q0: {m}")
    low = float(np.min(np.linalg.eigvalsh(0.5 * (m + m.T))))
    if low <= 0:
        raise InputError(
            f"{where}: the {label} model's mass matrix is not positive definite at q0 (its "
            f"smallest eigenvalue is {low:.3g}): {m}"
        )


class EulerLagrange(AbstractEulerLagrange):
    """An Euler-Lagrange player from JAX callables of one player's joints.

    Parameters
    ----------
    mass
        ``mass(q) -> (d, d)``: the mass matrix, symmetric positive definite.
    coriolis
        ``coriolis(q, qd) -> (d, d)``: the Coriolis matrix ``C`` (with ``Ṁ - 2C`` skew for
        the usual choice); None for none.
    gravity
        ``gravity(q) -> (d,)``: the gravity torque; None for none.
    name
        The plant's name in results (``"euler_lagrange"`` by default).
    """

    mass_fn: Callable[[jax.Array], jax.Array] = eqx.field(static=True)
    coriolis_fn: Callable[[jax.Array, jax.Array], jax.Array] | None = eqx.field(static=True)
    gravity_fn: Callable[[jax.Array], jax.Array] | None = eqx.field(static=True)
    name: str = eqx.field(static=True)

    def __init__(self, mass: Callable, coriolis: Callable | None = None,
                 gravity: Callable | None = None, *, name: str = "euler_lagrange"):  # fmt: skip
        for arg, fn in (("mass", mass), ("coriolis", coriolis), ("gravity", gravity)):
            if fn is not None and not callable(fn):
                raise InputError(f"{arg} must be a callable of q (a JAX function), got {fn!r}")
        if mass is None:
            raise InputError("mass must be a callable of q that returns the (d, d) mass matrix")
        self.mass_fn, self.coriolis_fn, self.gravity_fn = mass, coriolis, gravity
        self.name = str(name)

    @property
    def label(self) -> str:
        return self.name

    def mass(self, q):
        return jnp.asarray(self.mass_fn(q))

    def coriolis(self, q, qd):
        if self.coriolis_fn is None:
            return jnp.zeros((q.shape[-1], q.shape[-1]), dtype=q.dtype)
        return jnp.asarray(self.coriolis_fn(q, qd))

    def gravity(self, q):
        return jnp.zeros_like(q) if self.gravity_fn is None else jnp.asarray(self.gravity_fn(q))


class TwoLinkArm(AbstractEulerLagrange):
    """A planar arm of two revolute joints (the textbook model; see the module).

    ``q = (q1, q2)``: the first link's angle from the horizontal ``x`` axis and the elbow's
    angle relative to the first link; gravity ``g`` acts along ``-y``.

    Parameters
    ----------
    m1, m2
        The links' masses (kg).
    l1, l2
        The links' lengths (m).
    lc1, lc2
        The distances from each joint to its link's centre of mass (default: half the link).
    inertia1, inertia2
        Each link's moment of inertia about its centre of mass (default: a thin rod's,
        ``m l² / 12``).
    g
        Gravity (m/s², default 9.81; 0 for an arm moving in a horizontal plane).
    base
        Where the shoulder is, ``(x, y)``, for :meth:`end_effector` (default the origin).
    """

    kind: ClassVar[str] = "two_link_arm"

    m1: jax.Array
    m2: jax.Array
    l1: jax.Array
    l2: jax.Array
    lc1: jax.Array
    lc2: jax.Array
    inertia1: jax.Array
    inertia2: jax.Array
    g: jax.Array
    base: jax.Array

    def __init__(self, m1: Any = 1.0, m2: Any = 1.0, l1: Any = 1.0, l2: Any = 1.0, *,
                 lc1: Any = None, lc2: Any = None, inertia1: Any = None,
                 inertia2: Any = None, g: Any = 9.81, base: Any = (0.0, 0.0)):  # fmt: skip
        self.m1, self.m2 = check_gain("m1", m1), check_gain("m2", m2)
        self.l1, self.l2 = check_gain("l1", l1), check_gain("l2", l2)
        self.lc1 = 0.5 * self.l1 if lc1 is None else check_gain("lc1", lc1)
        self.lc2 = 0.5 * self.l2 if lc2 is None else check_gain("lc2", lc2)
        self.inertia1 = (self.m1 * self.l1**2 / 12 if inertia1 is None
                         else check_gain("inertia1", inertia1))  # fmt: skip
        self.inertia2 = (self.m2 * self.l2**2 / 12 if inertia2 is None
                         else check_gain("inertia2", inertia2))  # fmt: skip
        g = check_real("g", g)
        if g < 0:
            raise InputError(f"g must be >= 0 (gravity acts along -y), got {g:g}")
        self.g = jnp.asarray(g, dtype=jnp.float64)
        base = np.asarray(base, dtype=float)
        if base.shape != (2,) or not np.all(np.isfinite(base)):
            raise InputError(f"base must be a finite (x, y) point, got {base.tolist()}")
        self.base = jnp.asarray(base)

    def mass(self, q):
        c2 = jnp.cos(q[1])
        m22 = self.m2 * self.lc2**2 + self.inertia2
        m12 = m22 + self.m2 * self.l1 * self.lc2 * c2
        m11 = (self.m1 * self.lc1**2 + self.inertia1 + self.inertia2
               + self.m2 * (self.l1**2 + self.lc2**2 + 2 * self.l1 * self.lc2 * c2))  # fmt: skip
        return jnp.array([[m11, m12], [m12, m22]])

    def coriolis(self, q, qd):
        h = -self.m2 * self.l1 * self.lc2 * jnp.sin(q[1])
        return jnp.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0 * h]])

    def gravity(self, q):
        g2 = self.m2 * self.lc2 * self.g * jnp.cos(q[0] + q[1])
        g1 = (self.m1 * self.lc1 + self.m2 * self.l1) * self.g * jnp.cos(q[0]) + g2
        return jnp.array([g1, g2])

    def potential(self, q: jax.Array) -> jax.Array:
        """The potential energy (its gradient is :meth:`gravity`)."""
        s1, s12 = jnp.sin(q[0]), jnp.sin(q[0] + q[1])
        return self.g * ((self.m1 * self.lc1 + self.m2 * self.l1) * s1 + self.m2 * self.lc2 * s12)

    def end_effector(self, q: jax.Array) -> jax.Array:
        """The tip of the second link, ``(x, y)`` (forward kinematics)."""
        a, b = q[..., 0], q[..., 0] + q[..., 1]
        tip = jnp.stack([self.l1 * jnp.cos(a) + self.l2 * jnp.cos(b),
                         self.l1 * jnp.sin(a) + self.l2 * jnp.sin(b)], axis=-1)  # fmt: skip
        return tip + self.base

    def elbow(self, q: jax.Array) -> jax.Array:
        """The elbow (the end of the first link), ``(x, y)``."""
        a = q[..., 0]
        return jnp.stack([self.l1 * jnp.cos(a), self.l1 * jnp.sin(a)], axis=-1) + self.base


class Pendulum(AbstractEulerLagrange):
    """A single link about a revolute joint: ``(m lc² + I) q̈ + m g lc cos q = τ``, with ``q``
    the angle from the horizontal (``-π/2``: hanging down).

    Parameters
    ----------
    m, l
        Mass (kg) and length (m).
    lc
        Joint to centre of mass (default ``l / 2``).
    inertia
        Moment of inertia about the centre of mass (default a thin rod's, ``m l² / 12``).
    g
        Gravity (m/s², default 9.81).
    """

    kind: ClassVar[str] = "pendulum"

    m: jax.Array
    l: jax.Array  # noqa: E741 (the link's length, as the textbooks write it)
    lc: jax.Array
    inertia: jax.Array
    g: jax.Array

    def __init__(self, m: Any = 1.0, l: Any = 1.0, *, lc: Any = None,  # noqa: E741
                 inertia: Any = None, g: Any = 9.81):  # fmt: skip
        self.m, self.l = check_gain("m", m), check_gain("l", l)
        self.lc = 0.5 * self.l if lc is None else check_gain("lc", lc)
        self.inertia = (
            self.m * self.l**2 / 12 if inertia is None else check_gain("inertia", inertia)
        )
        g = check_real("g", g)
        if g < 0:
            raise InputError(f"g must be >= 0 (gravity acts along -y), got {g:g}")
        self.g = jnp.asarray(g, dtype=jnp.float64)

    def mass(self, q):
        return jnp.reshape(self.m * self.lc**2 + self.inertia, (1, 1)) + 0.0 * q[0]

    def coriolis(self, q, qd):
        return jnp.zeros((1, 1), dtype=q.dtype)

    def gravity(self, q):
        return self.m * self.g * self.lc * jnp.cos(q)

    def potential(self, q: jax.Array) -> jax.Array:
        """The potential energy (its gradient is :meth:`gravity`)."""
        return self.m * self.g * self.lc * jnp.sin(q[0])


# the arms by name, beside the integrators (``plants=["two_link_arm", ...]``, and TOML's
# ``[plants] kinds``, where a table gives the numbers: ``{kind = "two_link_arm", m1 = 1.2}``)
PLANT_KINDS.update(two_link_arm=TwoLinkArm, pendulum=Pendulum)
