"""The building blocks of a seeking law and how they compose.

Every law of the paper has the shape

.. math:: u_i = -k_1 \\left( \\frac{\\partial f_i}{\\partial x_i}(\\xi_i) + \\hat w_i \\right)

and is made of two swappable parts, each owning its state and dynamics:

- :class:`GradientInformation` decides *where* player ``i`` evaluates its
  partial gradient: at the true ``x`` (centralized, eqs. d2, eq1) or at its
  consensus estimate ``z_i`` (distributed, eqs. dd2-dd3, Y1-Y2).
- :class:`VelocityEstimate` produces ``ŵ_i``: the measured velocity (the
  full-state baseline), the observer ``v̄_i`` (eq. d3) or the high-pass filter
  output ``y_i`` (eqs. eq2-eq3).

All parts are :class:`equinox.Module` pytrees: gains are array leaves (so a
change of gain does not recompile, and gains can be vmapped), and the state of
each part is a dict of named arrays.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import equinox as eqx
import jax

from .._validation import check_gain
from ..errors import InputError

if TYPE_CHECKING:
    from .._game import _GameBase
    from .._graph import GraphOperator

__all__ = ["State", "GradientInformation", "VelocityEstimate", "SeekingLaw"]

Gains = dict[str, Any]


class State(NamedTuple):
    """The closed-loop state: the plant ``(x, v)`` and each part's own state."""

    x: jax.Array
    v: jax.Array
    gradient: dict[str, jax.Array]
    velocity: dict[str, jax.Array]


class _Part(eqx.Module):
    """Common machinery of the two kinds of law parts."""

    def gains(self) -> Gains:
        """This part's gains, keyed by the paper's names."""
        return {}

    def with_gains(self, gains: Gains) -> _Part:
        """A copy with the gains named in ``gains`` (paper names) replaced."""
        return self


class GradientInformation(_Part):
    """Where each player evaluates its own partial gradient."""

    #: whether the part needs a communication graph
    requires_graph: ClassVar[bool] = False

    def init(self, x0: jax.Array, game: _GameBase) -> dict[str, jax.Array]:
        """The default (zero) initial state."""
        return {}

    def equilibrium(self, x_star: jax.Array, game: _GameBase) -> dict[str, jax.Array]:
        """The part's state when the closed loop rests at ``x*``."""
        return {}

    def gradient(self, state: dict[str, jax.Array], x: jax.Array, game: _GameBase) -> jax.Array:
        """``[∂f_i/∂x_i(ξ_i)]_i``, shape ``(n,)``."""
        raise NotImplementedError

    def rhs(
        self,
        state: dict[str, jax.Array],
        x: jax.Array,
        game: _GameBase,
        graph: GraphOperator | None,
    ) -> dict[str, jax.Array]:
        """Time derivative of the part's state."""
        return {}

    def to_errors(self, state: dict[str, jax.Array], x: jax.Array) -> dict[str, jax.Array]:
        """Linear map to estimation-error coordinates (zero at rest), e.g. ``z - 1 ⊗ x``.

        Used by the analysis to linearise in the paper's error coordinates.
        """
        return dict(state)

    def from_errors(self, errors: dict[str, jax.Array], x: jax.Array) -> dict[str, jax.Array]:
        """Inverse of :meth:`to_errors`."""
        return dict(errors)


class VelocityEstimate(_Part):
    """The signal ``ŵ`` that stands in for the velocity in the control law."""

    #: whether the estimate uses the (unmeasurable) true velocity
    uses_velocity: ClassVar[bool] = False

    def init(self, x0: jax.Array, v0: jax.Array) -> dict[str, jax.Array]:
        return {}

    def equilibrium(self, x_star: jax.Array) -> dict[str, jax.Array]:
        return {}

    def output(self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array) -> jax.Array:
        """``ŵ``, shape ``(n,)``."""
        raise NotImplementedError

    def signals(
        self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Named derived signals worth recording (e.g. the filter output ``y``)."""
        return {}

    def rhs(
        self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array, u: jax.Array
    ) -> dict[str, jax.Array]:
        return {}

    def to_errors(
        self, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Linear map to estimation-error coordinates (zero at rest), e.g. ``v̄ - v``."""
        return dict(state)

    def from_errors(
        self, errors: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Inverse of :meth:`to_errors`."""
        return dict(errors)


class SeekingLaw(eqx.Module):
    """A seeking law ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` built from its two parts.

    Use the constructors :func:`~nashseek.observer_based`,
    :func:`~nashseek.filter_based`, :func:`~nashseek.distributed_observer_based`,
    :func:`~nashseek.distributed_filter_based` and
    :func:`~nashseek.velocity_feedback`, or compose your own.
    """

    k1: jax.Array
    gradient_info: GradientInformation
    velocity_estimate: VelocityEstimate
    kind: str = eqx.field(static=True, default="custom")
    equations: str = eqx.field(static=True, default="")

    def __init__(
        self,
        k1: Any,
        gradient_info: GradientInformation,
        velocity_estimate: VelocityEstimate,
        *,
        kind: str = "custom",
        equations: str = "",
    ):
        if not isinstance(gradient_info, GradientInformation):
            raise InputError(
                "gradient_info must be a GradientInformation part, got "
                f"{type(gradient_info).__name__}"
            )
        if not isinstance(velocity_estimate, VelocityEstimate):
            raise InputError(
                "velocity_estimate must be a VelocityEstimate part, got "
                f"{type(velocity_estimate).__name__}"
            )
        self.k1 = check_gain("k1", k1)
        self.gradient_info = gradient_info
        self.velocity_estimate = velocity_estimate
        self.kind = kind
        self.equations = equations

    @property
    def requires_graph(self) -> bool:
        return self.gradient_info.requires_graph

    @property
    def is_velocity_free(self) -> bool:
        """True unless the law feeds back the measured velocity."""
        return not self.velocity_estimate.uses_velocity

    def gains(self) -> dict[str, float]:
        """All gains, keyed by the paper's names (``k1``, ``k2``, ...)."""
        out = {"k1": self.k1}
        out.update(self.velocity_estimate.gains())
        out.update(self.gradient_info.gains())
        return {k: _to_float(v) for k, v in sorted(out.items())}

    def with_gains(self, **gains: Any) -> SeekingLaw:
        """A copy with some gains replaced, e.g. ``law.with_gains(k1=2.0)``.

        Unknown gain names raise :class:`~nashseek.errors.InputError`.
        """
        known = set(self.gains())
        unknown = set(gains) - known
        if unknown:
            raise InputError(
                f"unknown gain(s) {sorted(unknown)} for the {self.kind} law; "
                f"its gains are {sorted(known)}"
            )
        new = self
        if "k1" in gains:
            new = eqx.tree_at(lambda law: law.k1, new, check_gain("k1", gains["k1"]))
        new = eqx.tree_at(
            lambda law: law.velocity_estimate,
            new,
            self.velocity_estimate.with_gains(gains),
        )
        new = eqx.tree_at(lambda law: law.gradient_info, new, self.gradient_info.with_gains(gains))
        return new

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:g}" for k, v in self.gains().items())
        return f"SeekingLaw({self.kind}: {g})"


def _to_float(v: Any) -> Any:
    try:
        return float(v)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return v


def replace_gain(part: eqx.Module, field: str, name: str, gains: Gains) -> eqx.Module:
    """Return ``part`` with ``part.<field>`` set to ``gains[name]`` if given."""
    if name not in gains:
        return part
    return eqx.tree_at(lambda p: getattr(p, field), part, check_gain(name, gains[name]))
