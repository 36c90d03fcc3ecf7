"""Measurement models: what a seeking law sees of the plant's ``x`` and ``v``.

The closed loop passes the plant's true state through a measurement model and
gives the law only what comes out. The exact measurement is the default. A
model with its own dynamics (the coloured-noise state of
:class:`MeasurementNoise`) keeps them in ``State.measurement``.

A *stochastic* model also says how a Brownian increment ``dW`` (of
:meth:`~AbstractMeasurement.brownian_dim` entries) enters the loop: as a
white offset of the measured signals (:meth:`~AbstractMeasurement.offsets`),
which the closed loop propagates through the law, or as a kick to the
model's own state (:meth:`~AbstractMeasurement.state_diffusion`). The run is
then a stochastic differential equation solved by diffrax.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import ChoosesVariant, check_choice, check_gain, check_real, is_traced
from ..errors import InputError

__all__ = [
    "AbstractMeasurement",
    "ExactMeasurement",
    "MeasurementNoise",
    "WhiteNoise",
    "ColouredNoise",
    "NOISE_KINDS",
]

#: How :class:`MeasurementNoise` enters: ``"auto"`` picks white where the loop reads the
#: measurement affinely and coloured elsewhere.
NOISE_KINDS = ("auto", "white", "coloured")


class AbstractMeasurement(eqx.Module):
    """What the law sees of ``(x, v)``.

    Implement :meth:`__call__`; a model with a state also implements
    :meth:`init` and :meth:`rhs`, and a stochastic one :meth:`brownian_dim`
    with :meth:`offsets` and/or :meth:`state_diffusion`. A model that depends on
    the rest of the loop overrides :meth:`resolve`.
    """

    def init(self, x0: jax.Array, v0: jax.Array) -> dict[str, jax.Array]:
        """The model's own initial state (none by default)."""
        return {}

    @abc.abstractmethod
    def __call__(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """The measured ``(x, v)`` at time ``t``."""

    def rhs(
        self, t: Any, state: dict[str, jax.Array], x: jax.Array, v: jax.Array
    ) -> dict[str, jax.Array]:
        """Time derivative of the model's state (its drift, for a stochastic model)."""
        return {}

    def resolve(self, game: Any, law: Any, actuator: Any) -> AbstractMeasurement:
        """The model the closed loop of ``game``, ``law`` and ``actuator`` runs (called by
        :func:`~nashseek.closed_loop`): this one, by default. A request that depends
        on the loop (:class:`MeasurementNoise`, ``kind="auto"``) returns the model it
        stands for, or raises :class:`~nashseek.errors.InputError` where it cannot run."""
        return self

    # -- noise ---------------------------------------------------------------
    def brownian_dim(self, n: int) -> int:
        """Entries of the Brownian motion driving the model (0: deterministic)."""
        return 0

    def offsets(self, dw: jax.Array) -> tuple[jax.Array, jax.Array] | None:
        """White offsets ``(δx, δv)`` added to the measurement per increment ``dw``
        (None: the measurement carries no white noise)."""
        return None

    def state_diffusion(self, state: dict[str, jax.Array], dw: jax.Array) -> dict[str, jax.Array]:
        """The increment ``dw``'s kick to the model's own state (zero by default)."""
        return jax.tree_util.tree_map(jnp.zeros_like, state)

    @property
    def noise_kind(self) -> str:
        """``"none"``, ``"white"`` or ``"coloured"``."""
        return "none"


class ExactMeasurement(AbstractMeasurement):
    """The identity: the law sees the true ``x`` and ``v``."""

    def __call__(self, t, state, x, v):
        return x, v


class MeasurementNoise(AbstractMeasurement, metaclass=ChoosesVariant):
    """Additive noise on the measured positions and velocities.

    The law sees ``x + n_x`` and ``v + n_v``. Every law reads the position;
    only the full-state baseline (:func:`~nashseek.velocity_feedback`) reads
    the velocity, so ``sigma_v`` never reaches the velocity-free laws.

    Two kinds, each a subclass; ``MeasurementNoise(..., kind="auto")`` (the
    default) is a request that :func:`~nashseek.closed_loop` resolves to one of
    them (:meth:`resolve`), and ``kind="white"`` or ``"coloured"`` builds that
    subclass directly:

    :class:`WhiteNoise` (``"white"``)
        ``n_x = sigma_x ξ_x`` and ``n_v = sigma_v ξ_v`` with ``ξ`` unit white
        noise (``ξ dt = dW``). Defined only where the loop reads the
        measurement affinely (every velocity estimate, every law on a game
        with an affine pseudo-gradient, the consensus laws whose players
        evaluate gradients at their estimates, with an ideal actuator): the
        run is then an SDE with additive noise, ``dX = F(X) dt + G dW``,
        whose ``G`` is the loop's exact derivative with respect to the
        measurement.
    :class:`ColouredNoise` (``"coloured"``)
        ``n`` is an Ornstein–Uhlenbeck state, ``dn = -n/tau dt + (sigma/tau) dW``,
        started at zero: noise of stationary standard deviation
        ``sigma / sqrt(2 tau)`` and correlation time ``tau``, whose spectrum
        at frequencies below ``1/tau`` equals that of the white noise of the
        same ``sigma`` (it tends to it as ``tau → 0``). Used where a gradient
        (or a saturating actuator) reads the measurement nonlinearly, since a
        nonlinear function of white noise is not defined.

    Parameters
    ----------
    sigma_x, sigma_v
        Noise intensities (non-negative; units of the signal times √time).
    tau
        Correlation time of the coloured noise (positive).
    kind
        ``"auto"`` (default), ``"white"`` (an error where it is not defined)
        or ``"coloured"``.
    """

    sigma_x: jax.Array
    sigma_v: jax.Array
    tau: jax.Array

    #: ``"auto"`` for the request, ``"white"`` or ``"coloured"`` for a resolved model
    kind: ClassVar[str] = "auto"

    @classmethod
    def _variant(cls, sigma_x: Any = 0.0, sigma_v: Any = 0.0, *, tau: Any = 0.01,
                 kind: str = "auto") -> tuple[type, tuple, dict]:  # fmt: skip
        return _NOISES[check_choice("kind", kind, NOISE_KINDS)], (sigma_x, sigma_v), {"tau": tau}

    def __init__(self, sigma_x: Any = 0.0, sigma_v: Any = 0.0, *, tau: Any = 0.01,
                 kind: str | None = None):  # fmt: skip
        # (``MeasurementNoise(..., kind=...)`` builds the subclass ``kind`` names before this)
        if kind is not None and kind != self.kind:
            raise InputError(
                f"{type(self).__name__} has kind={self.kind!r}, got kind={kind!r}; "
                "ns.MeasurementNoise(..., kind=...) builds the kind it names"
            )
        self.sigma_x = _intensity("sigma_x", sigma_x)
        self.sigma_v = _intensity("sigma_v", sigma_v)
        self.tau = _correlation_time(tau)

    @property
    def noise_kind(self) -> str:
        raise InputError(
            "this MeasurementNoise has kind='auto', which ns.closed_loop resolves for a "
            "given game and law; use the noise model of the closed loop"
        )

    def __call__(self, t, state, x, v):
        raise InputError(
            "a MeasurementNoise of kind='auto' is a request, not a model: ns.closed_loop "
            "resolves it to ns.WhiteNoise or ns.ColouredNoise (or pass one of those)"
        )

    def with_kind(self, kind: str) -> MeasurementNoise:
        """The same noise, entering as ``kind`` (``"auto"``, ``"white"``, ``"coloured"``)."""
        return MeasurementNoise(self.sigma_x, self.sigma_v, tau=self.tau, kind=kind)

    def resolve(self, game, law, actuator):
        """White noise where the loop reads the noisy signals affinely, else coloured.

        The velocity is only ever read affinely (by the full-state baseline), so noise on
        the velocity alone is white whatever the game; noise on the positions is white
        only where the law's gradient information reads them affinely."""
        why = self.why_not_white(game, law, actuator)
        return self.with_kind("white" if why is None else "coloured")

    def why_not_white(self, game: Any, law: Any, actuator: Any) -> str | None:
        """Why white noise is not defined in the loop of ``game``, ``law`` and
        ``actuator`` (a nonlinear function of the measurement), or None."""
        if not actuator.is_linear:
            return f"the actuator ({type(actuator).__name__}) is nonlinear"
        if not _is_zero(self.sigma_x) and not law.gradient_info.reads_measurement_affinely(game):
            return (
                f"the {law.kind} law evaluates the game's gradient, which is not affine, "
                "at the measured positions"
            )
        return None

    @property
    def is_zero(self) -> bool:
        """Whether both intensities are (concretely) zero."""
        return all(not is_traced(s) and float(s) == 0.0 for s in (self.sigma_x, self.sigma_v))

    def brownian_dim(self, n):
        return 2 * n

    def _split(self, dw):
        n = dw.shape[-1] // 2
        return self.sigma_x * dw[..., :n], self.sigma_v * dw[..., n:]


class WhiteNoise(MeasurementNoise):
    """White noise on the measured signals: an SDE with additive noise (see
    :class:`MeasurementNoise`). ``tau`` is kept only for :meth:`with_kind`."""

    kind: ClassVar[str] = "white"

    @property
    def noise_kind(self) -> str:
        return "white"

    def __call__(self, t, state, x, v):
        return x, v

    def offsets(self, dw):
        return self._split(dw)

    def state_diffusion(self, state, dw):
        return {}

    def resolve(self, game, law, actuator):
        why = self.why_not_white(game, law, actuator)
        if why is not None:
            raise InputError(
                f"noise kind='white' is not defined here: {why}, and a nonlinear function of "
                "white noise is not defined. Use kind='coloured' (an Ornstein-Uhlenbeck state "
                "with correlation time tau) or kind='auto'"
            )
        return self


class ColouredNoise(MeasurementNoise):
    """Ornstein-Uhlenbeck noise of correlation time ``tau``, a state of the loop (see
    :class:`MeasurementNoise`)."""

    kind: ClassVar[str] = "coloured"

    @property
    def noise_kind(self) -> str:
        return "coloured"

    def init(self, x0, v0):
        return {"noise_x": jnp.zeros_like(x0), "noise_v": jnp.zeros_like(v0)}

    def __call__(self, t, state, x, v):
        return x + state["noise_x"], v + state["noise_v"]

    def rhs(self, t, state, x, v):
        return {k: -s / self.tau for k, s in state.items()}

    def state_diffusion(self, state, dw):
        dx, dv = self._split(dw)
        return {"noise_x": dx / self.tau, "noise_v": dv / self.tau}

    def resolve(self, game, law, actuator):
        return self


_NOISES: dict[str, type[MeasurementNoise]] = {
    "auto": MeasurementNoise,
    "white": WhiteNoise,
    "coloured": ColouredNoise,
}


def _correlation_time(value: Any) -> Any:
    """``tau``: one positive number (a list of them is refused here, naming ``tau``)."""
    if is_traced(value):
        return value
    tau = check_gain("tau", value)
    if tau.ndim != 0:
        raise InputError(
            f"tau must be one positive number (the correlation time of every channel), got "
            f"an array of shape {tuple(tau.shape)}"
        )
    return tau


def _intensity(name: str, value: Any) -> Any:
    if is_traced(value):
        return value
    return jnp.asarray(check_real(name, value, minimum=0.0))


def _is_zero(value: Any) -> bool:
    """Whether ``value`` is known, outside any trace, to be zero everywhere."""
    try:
        return bool(np.all(np.asarray(value) == 0))
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return False
