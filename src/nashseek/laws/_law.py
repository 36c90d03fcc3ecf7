"""The composition of a seeking law from its two parts: :class:`SeekingLaw`.

The parts' interfaces and abilities are in :mod:`nashseek.laws._base`; this module
assembles them into ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` and checks the combination.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import numpy as np

from .._validation import check_gain
from ..errors import InputError
from ._base import (
    AbstractGradientInformation,
    AbstractPart,
    AbstractStructuredVelocityEstimate,
    AbstractVelocityEstimate,
)
from ._roots import polynomial_roots
from ._spec import LawSpec
from .input_map import AbstractInputMap, DirectInput

__all__ = ["SeekingLaw"]


def _gain_repr(value: Any) -> str:
    try:
        arr = np.asarray(value)
    except Exception:  # traced values have no concrete value to show
        return "<traced>"
    if arr.ndim == 0:
        return f"{float(arr):g}"
    return f"<batch {arr.shape}>"


class SeekingLaw(eqx.Module):
    """A seeking law ``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` built from its two parts.

    Use the constructors :func:`~nashseek.observer_based`,
    :func:`~nashseek.filter_based`, :func:`~nashseek.distributed_observer_based`,
    :func:`~nashseek.distributed_filter_based` and
    :func:`~nashseek.velocity_feedback`, or compose your own from parts.

    Parameters
    ----------
    k1
        The gradient and damping gain.
    gradient_info
        An :class:`AbstractGradientInformation`.
    velocity_estimate
        An :class:`AbstractVelocityEstimate`.
    spec
        The :class:`~nashseek.laws.LawSpec` of a named law (set by its
        constructor); None for a custom composition.
    name
        Display name of a custom composition (``kind``).
    input_map
        What the plant receives for the law's command (an
        :class:`~nashseek.laws.AbstractInputMap`): the command itself by default
        (:class:`~nashseek.laws.DirectInput`); a torque for robot players
        (:func:`~nashseek.computed_torque`, :func:`~nashseek.passivity_based`).

    Raises
    ------
    InputError
        If a part has the wrong type, or the two parts (or ``k1``) share a gain
        name or a state name.
    """

    k1: jax.Array
    gradient_info: AbstractGradientInformation
    velocity_estimate: AbstractVelocityEstimate
    spec: LawSpec | None = eqx.field(static=True, default=None)
    name: str = eqx.field(static=True, default="custom")
    input_map: AbstractInputMap = DirectInput()

    def __init__(
        self,
        k1: Any,
        gradient_info: AbstractGradientInformation,
        velocity_estimate: AbstractVelocityEstimate,
        *,
        spec: LawSpec | None = None,
        name: str = "custom",
        input_map: AbstractInputMap | None = None,
    ):
        if not isinstance(gradient_info, AbstractGradientInformation):
            raise InputError(
                "gradient_info must be a gradient-information part "
                "(a subclass of nashseek.laws.AbstractGradientInformation), got "
                f"{type(gradient_info).__name__}"
            )
        if not isinstance(velocity_estimate, AbstractVelocityEstimate):
            raise InputError(
                "velocity_estimate must be a velocity-estimate part "
                "(a subclass of nashseek.laws.AbstractVelocityEstimate), got "
                f"{type(velocity_estimate).__name__}"
            )
        if spec is not None and not isinstance(spec, LawSpec):
            raise InputError(f"spec must be a LawSpec or None, got {type(spec).__name__}")
        if input_map is not None and not isinstance(input_map, AbstractInputMap):
            raise InputError(
                "input_map must be an instance of a subclass of ns.laws.AbstractInputMap, got "
                f"{type(input_map).__name__}"
            )
        _check_disjoint(gradient_info, velocity_estimate)
        self.k1 = check_gain("k1", k1)
        self.gradient_info = gradient_info
        self.velocity_estimate = velocity_estimate
        self.spec = spec
        self.name = spec.name if spec is not None else str(name)
        self.input_map = DirectInput() if input_map is None else input_map

    # -- identity ----------------------------------------------------------
    @property
    def kind(self) -> str:
        """The law's name (``"observer"``, ...), or ``name`` for a custom law."""
        return self.name

    @property
    def equations(self) -> str:
        """The paper's equation labels, e.g. ``"(d2)-(d3)"``."""
        return self.spec.equations if self.spec is not None else ""

    @property
    def title(self) -> str:
        return self.spec.title if self.spec is not None else self.name

    @property
    def requires_graph(self) -> bool:
        return self.gradient_info.requires_graph

    @property
    def is_velocity_free(self) -> bool:
        """True unless the law feeds back the measured velocity."""
        return not self.velocity_estimate.uses_velocity

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.gradient_info.state_names + self.velocity_estimate.state_names

    # -- the control law ---------------------------------------------------
    def command(
        self,
        t: Any,
        gradient_state: dict[str, jax.Array],
        velocity_state: dict[str, jax.Array],
        x: jax.Array,
        v: jax.Array,
        game: Any,
        *,
        velocity_weight: Any = None,
    ) -> jax.Array:
        """``u = -k1 (∂_i f_i(ξ_i) + ŵ_i)`` (eqs. d2, eq1, dd2, Y1) from measured ``x, v``.

        ``velocity_weight`` (an ``(n,)`` array, or None for ones) weighs the velocity
        estimate per coordinate, ``u = -k1 (∂_i f_i(ξ_i) + w ŵ_i)``: players of mixed order
        (ref. [Y]) feed back ``ŵ_i`` where their plant is of second order (``w = 1``) and
        the gradient term alone where it is of first order (``w = 0``). The loop passes its
        plant's weight; the consensus estimate ``ξ_i = z_i`` is unchanged.
        """
        grad = self.gradient_info.gradient(t, gradient_state, x, game)
        w_hat = self.velocity_estimate.output(t, velocity_state, x, v)
        if velocity_weight is not None:
            w_hat = velocity_weight * w_hat
        return -self.k1 * (grad + w_hat)

    # -- gains -------------------------------------------------------------
    def gains(self) -> dict[str, Any]:
        """All gains, keyed by the paper's names (``k1``, ``k2``, ...)."""
        out = {"k1": self.k1, **self.velocity_estimate.gains(), **self.gradient_info.gains()}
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
            lambda law: law.velocity_estimate, new, self.velocity_estimate.with_gains(gains)
        )
        return eqx.tree_at(
            lambda law: law.gradient_info, new, self.gradient_info.with_gains(gains)
        )

    # -- analysis ----------------------------------------------------------
    @property
    def has_structured_spectrum(self) -> bool:
        """Whether :meth:`structured_spectrum` applies (full information and an
        estimate with characteristic polynomials)."""
        return self.gradient_info.uses_true_actions and isinstance(
            self.velocity_estimate, AbstractStructuredVelocityEstimate
        )

    def structured_spectrum(self, mus: np.ndarray, n: int | None = None) -> np.ndarray | None:
        """Closed-loop eigenvalues from the eigenvalues ``mus`` of ``H(x*)``, or None.

        Available when the gradient part uses the true actions and the velocity
        estimate is an :class:`AbstractStructuredVelocityEstimate`.
        """
        estimate = self.velocity_estimate
        if not self.has_structured_spectrum or not isinstance(
            estimate, AbstractStructuredVelocityEstimate
        ):
            return None
        mus = np.asarray(mus)
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: PrecisionError below
            polys = estimate.characteristic_polynomials(
                float(self.k1), mus, len(mus) if n is None else n
            )
            if polys is None:
                return None
            return np.concatenate([polynomial_roots(p) for p in polys])

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={_gain_repr(v)}" for k, v in self.gains().items())
        stage = "" if self.input_map.is_direct else f", input_map={self.input_map.label}"
        return f"SeekingLaw({self.kind}: {g}{stage})"


def _check_disjoint(gradient_info: AbstractPart, velocity_estimate: AbstractPart) -> None:
    """Reject parts whose gain names or state names collide."""
    g_name, v_name = type(gradient_info).__name__, type(velocity_estimate).__name__
    for what, a, b in (
        ("gain", set(gradient_info.gains()), set(velocity_estimate.gains())),
        (
            "state",
            set(gradient_info.state_names + gradient_info.signal_names),
            set(velocity_estimate.state_names + velocity_estimate.signal_names),
        ),
    ):
        shared = a & b
        if what == "gain":
            for part, names in ((g_name, a), (v_name, b)):
                if "k1" in names:
                    raise InputError(
                        f"the {part} part has a gain named 'k1', which is the law's own "
                        "gradient gain: give the part's gain another name"
                    )
        if shared:
            raise InputError(
                f"the {g_name} and {v_name} parts both have a {what} named "
                f"{sorted(shared)}: gain and state names must be unique within a law "
                "(rename one, e.g. ConsensusEstimate(..., label='k4'))"
            )


def _to_float(v: Any) -> Any:
    try:
        return float(v)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return v
