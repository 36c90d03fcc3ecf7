r"""Velocity-free extremum seeking: Nash seeking from measured cost values only.

A player that measures the value of its own cost, but has no formula for its gradient,
estimates the gradient with a sinusoidal dither, as in Frihauf, Krstić and Başar, "Nash
equilibrium seeking in noncooperative games", IEEE TAC 57(5), 2012; the loop is then closed
without velocity measurement by the observer (d3) or the high-pass filter (eq2)-(eq3) of
the paper (Ye, Yin and Yin). The law is :func:`extremum_seeking`; its gradient part is
:class:`ExtremumSeekingEstimate`.

The equations
-------------
Coordinate ``c`` of the action vector (owned by player ``i = i(c)``) is dithered at its own
frequency ``ω_c``, ``D_c(t) = a sin(ω_c t)``. Player ``i`` measures its cost at the
dithered profile, ``J_i(t) = f_i(x + D(t))`` (plus measurement noise, :class:`CostNoise`),
removes its slow part with a washout filter and demodulates the rest:

.. math::

    \dot\eta_i = \omega_h (J_i - \eta_i), \qquad
    \dot{\hat g}_c = \omega_l \Big( \tfrac{2}{a} \sin(\omega_c t)\,(J_{i(c)} - \eta_{i(c)})
                     - \hat g_c \Big),

    u_i = -k_1 \big( k_g \hat g_i + \hat w_i \big),

with ``ŵ_i`` the observer's ``v̄_i`` (d3) (default) or the filter's ``y_i`` (eq2)-(eq3),
both run on the measured position ``x_i``: the law is the paper's, with ``∂f_i/∂x_i``
replaced by ``k_g ĝ_i``. The states are ``eta`` (one per player) and ``ghat`` (one per
coordinate); the recorded signal ``dithered`` is ``x + D(t)``.

**Where the dither lives.** The dither is a probe: the player evaluates its cost at
``x + D(t)`` (a virtual dither). This is chosen because it leaves the paper's laws and parts
as they are and is exactly a physical dither in other coordinates: a player that does move
to ``x + D(t)`` feeds its dither's acceleration ``D̈`` forward and runs its observer (or
filter) on its measured position minus its own known dither; its dither-free position then
obeys the equations above, which nashseek integrates. ``result.x`` is that dither-free
position, and the signal ``dithered`` is where a physically dithered player is (it starts
with the dither's velocity ``a ω_c``).

Time scales
-----------
The averaging argument needs three bands, slowest first: the gradient loop (rate about
``k_g μ`` for the eigenvalues ``μ`` of the pseudo-gradient's Jacobian ``H``) below the
low-pass ``ω_l``, the washout ``ω_h`` and the damping ``k1``; those below the dither
frequencies and their differences ``|ω_c - ω_j|``. The defaults: ``k_g = 0.1``,
``ω_l = 2``, ``ω_h = 10``, ``k1 = 4``, and ``ω_c = ω_0 + δ c`` with spacing ``δ = 5`` and
``ω_0 = max(40, δ (n + 2))`` (:func:`default_frequencies`). The dither amplitude has a
floor too: while the player moves fast, the washout lags the cost by about ``ḟ/ω_h``, and
the demodulator multiplies that lag by ``2/a``; on the paper's example from its initial
positions the defaults converge for ``a >= 0.001`` and diverge at ``a = 0.0005``.

The averaged system
-------------------
Over one dither period, with ``x`` frozen, expand ``f_i(x + D)`` to second order. With the
frequencies distinct and no ``ω_c`` equal to ``ω_j + ω_k``, ``|ω_j - ω_k|`` or ``2 ω_j``
(true of any set inside one octave ``(ω_0, 2ω_0)``, so of the defaults), the products of
two and three sines average to zero except ``sin²(ω_c t)``, and the washout passes
``sin(ω_c t)`` with the in-phase gain ``β_c = ω_c² / (ω_c² + ω_h²)``. Hence the average of
the demodulated signal is

.. math::

    \overline{\tfrac{2}{a} \sin(\omega_c t) (J_i - \eta_i)}
    = \tfrac{2}{a} \cdot \tfrac{a}{2} \beta_c \frac{\partial f_i}{\partial x_c}(x)
    = \beta_c \frac{\partial f_i}{\partial x_c}(x)

exactly for quadratic costs (before the ``2/a`` scaling, ``(a/2) β_c ∂f_i/∂x_c``); costs of
higher degree add ``O(a²)`` terms from their third derivatives. The averaged loop is the
paper's loop with the gradient passed through ``ω_l/(s + ω_l)`` and scaled by ``k_g β``:
``ġ = ω_l (B P(x) - ĝ)`` with ``B = diag(β)`` (:class:`AveragedDemodulation`), and
``η`` decoupled at rate ``ω_h``. Its rest point is ``x*`` whatever ``a`` is. With ``ŵ = v``
each eigenvalue ``μ`` of ``H`` gives ``s³ + (k1 + ω_l) s² + k1 ω_l s + k1 ω_l k_g β μ``,
stable for real ``μ > 0`` iff ``k1 + ω_l > k_g β μ``, with its slow root near
``-k_g β μ``. :func:`nashseek.analysis.averaged_extremum_seeking` computes the exact
eigenvalues of the averaged linear loop.

The residual
------------
For quadratic costs the averaged equilibrium is ``x*`` exactly, so what remains is the
dither itself and the ripple that averaging leaves (``O(1/δ)``, independent of ``a`` to
first order). The dithered profile's time-averaged distance to ``x*`` is therefore ``a ρ``,
with ``ρ`` the time average of ``‖(sin ω_c t)_c‖`` (about ``√(n/2)``, its RMS exactly), plus
the ripple ``r₀``. The two add about in quadrature, ``√((a ρ)² + r₀²)``, since the ripple
oscillates at other frequencies than the dither. Halving ``a`` halves it once ``a ρ`` is
well above ``r₀``. The dither-free
``x`` keeps only ``r₀`` (and, for costs of higher degree, an ``O(a²)`` offset). Noise of
RMS ``σ`` on the measured cost reaches ``ĝ`` multiplied by ``2/a``, so its effect on ``x``
grows like ``σ/a``: with noise, ``a`` trades the dither's ``a ρ`` against it.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_gain, check_int, check_real
from ..domain.values import cost_values
from ..errors import InputError
from ._base import AbstractGradientInformation, replace_gain
from ._law import SeekingLaw
from ._spec import LawSpec
from .filter import HighPassFilter
from .observer import Observer

__all__ = [
    "ExtremumSeekingEstimate",
    "AveragedDemodulation",
    "CostNoise",
    "extremum_seeking",
    "default_frequencies",
    "EXTREMUM_SEEKING",
    "EXTREMUM_SEEKING_FILTER",
]

#: the default spacing ``δ`` of the dither frequencies (see :func:`default_frequencies`)
DEFAULT_SPACING = 5.0


#: the default lowest dither frequency (rad/s), for games of few coordinates
DEFAULT_LOWEST = 40.0


def default_frequencies(
    n: int, spacing: float = DEFAULT_SPACING, lowest: float = DEFAULT_LOWEST
) -> np.ndarray:
    """The default dither frequencies ``ω_c = ω_0 + δ c``, ``c = 0..n-1``, with
    ``ω_0 = max(lowest, δ (n + 2))``.

    All lie in one octave (``ω_{n-1} < 2 ω_0``), so no frequency is the sum, the difference
    or the double of others (the averaging conditions for quadratic costs), and every
    difference is at least ``δ``.
    """
    n = check_int("n", n, minimum=1)
    spacing = check_real("spacing", spacing, positive=True)
    lowest = check_real("lowest", lowest, positive=True)
    return max(lowest, spacing * (n + 2)) + spacing * np.arange(n, dtype=float)


def _check_frequencies(frequencies: Any) -> jax.Array | None:
    if frequencies is None:
        return None
    w = np.asarray(frequencies, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise InputError(
            f"frequencies must be a 1-D array with one dither frequency per coordinate, "
            f"got shape {w.shape}"
        )
    for c, value in enumerate(w):
        if not np.isfinite(value) or value <= 0:
            raise InputError(f"frequencies[{c}] must be a positive finite number, got {value}")
        same = np.flatnonzero(w[:c] == value)
        if same.size:
            raise InputError(
                f"frequencies[{c}] = {value:g} repeats frequencies[{int(same[0])}]: each "
                "coordinate needs a dither frequency of its own (the demodulation tells the "
                "players apart by their frequencies)"
            )
    return jnp.asarray(w)


class CostNoise(eqx.Module):
    """Band-limited noise on the measured costs, ``J_i(t) + σ n_i(t)``.

    ``n_i(t) = √(2/K) Σ_k cos(Ω_ik t + φ_ik)``: ``K`` tones with frequencies drawn uniformly
    in ``band`` and random phases (seeded), so RMS ``σ`` exactly, smooth (an adaptive solver
    integrates it) and the same for the same seed.

    Parameters
    ----------
    sigma
        RMS of the noise on each player's measured cost.
    n_players
        Number of players.
    seed, band, tones
        The draw of the tones: seed, frequency band (rad/s) and number per player.
    """

    sigma: jax.Array
    tones: jax.Array
    phases: jax.Array

    def __init__(
        self,
        sigma: Any,
        n_players: int,
        *,
        seed: int = 0,
        band: tuple[float, float] = (0.1, 200.0),
        tones: int = 64,
    ):
        self.sigma = jnp.asarray(check_real("sigma", sigma, minimum=0.0))
        n_players = check_int("n_players", n_players, minimum=1)
        k = check_int("tones", tones, minimum=1)
        lo, hi = (check_real(f"band[{j}]", b, positive=True) for j, b in enumerate(band))
        if not lo < hi:
            raise InputError(f"band must be (low, high) with low < high, got {band}")
        rng = np.random.default_rng(check_int("seed", seed, minimum=0))
        self.tones = jnp.asarray(rng.uniform(lo, hi, size=(n_players, k)))
        self.phases = jnp.asarray(rng.uniform(0.0, 2 * np.pi, size=(n_players, k)))

    def __call__(self, t: Any) -> jax.Array:
        k = self.tones.shape[-1]
        return self.sigma * jnp.sqrt(2.0 / k) * jnp.sum(jnp.cos(self.tones * t + self.phases), -1)


class ExtremumSeekingEstimate(AbstractGradientInformation):
    """The gradient estimate of extremum seeking (see the module notes for the equations).

    Reads only the values of the players' costs (``uses_gradients = False``), so it runs on
    a :class:`~nashseek.domain.values.ValueGame` and on any game with ``costs``.
    States: ``eta`` (washout, one per player) and ``ghat`` (gradient estimate, one per
    coordinate). Signal: ``dithered`` (``x + D(t)``). Gains: ``a`` (dither amplitude),
    ``kg`` (gradient gain), ``omega_l`` (low-pass), ``omega_h`` (washout).

    Parameters
    ----------
    a, kg, omega_l, omega_h
        The gains, each a positive number.
    frequencies
        One dither frequency per coordinate (rad/s), all distinct; None for
        :func:`default_frequencies`.
    noise
        A :class:`CostNoise` on the measured costs, or None.
    """

    a: jax.Array
    kg: jax.Array
    omega_l: jax.Array
    omega_h: jax.Array
    frequencies: jax.Array | None
    noise: CostNoise | None

    state_names: ClassVar[tuple[str, ...]] = ("eta", "ghat")
    signal_names: ClassVar[tuple[str, ...]] = ("dithered",)
    uses_gradients: ClassVar[bool] = False

    def __init__(
        self,
        a: Any,
        kg: Any,
        omega_l: Any,
        omega_h: Any,
        *,
        frequencies: Any = None,
        noise: CostNoise | None = None,
    ):
        self.a = check_gain("a", a)
        self.kg = check_gain("kg", kg)
        self.omega_l = check_gain("omega_l", omega_l)
        self.omega_h = check_gain("omega_h", omega_h)
        self.frequencies = _check_frequencies(frequencies)
        if noise is not None and not isinstance(noise, CostNoise):
            raise InputError(f"noise must be an ns.laws.CostNoise or None, got {noise!r}")
        self.noise = noise

    _NAMES: ClassVar[tuple[str, ...]] = ("a", "kg", "omega_l", "omega_h")

    def gains(self):
        return {name: getattr(self, name) for name in self._NAMES}

    def with_gains(self, gains):
        part = self
        for name in self._NAMES:
            part = replace_gain(part, name, name, gains)
        return part

    # -- the dither and the measurement ---------------------------------------------
    def omegas(self, n: int) -> jax.Array:
        """The dither frequencies for ``n`` coordinates."""
        if self.frequencies is None:
            return jnp.asarray(default_frequencies(n))
        if self.frequencies.shape != (n,):
            raise InputError(
                f"frequencies has {self.frequencies.shape[0]} entries but the game has "
                f"{n} action coordinates: give one dither frequency per coordinate"
            )
        return self.frequencies

    def dither(self, t: Any, n: int) -> jax.Array:
        """``D(t) = a sin(ω t)``, shape ``(n,)``."""
        return self.a * jnp.sin(self.omegas(n) * t)

    def measured_costs(self, t: Any, x: jax.Array, game: Any) -> jax.Array:
        """``J(t) = f(x + D(t))`` (plus the noise), shape ``(N,)``."""
        J = cost_values(game, x + self.dither(t, x.shape[-1]), t)
        return J if self.noise is None else J + self.noise(t)

    # -- the part ----------------------------------------------------------------------
    def init(self, x0, game):
        self.omegas(game.n)  # (checks the frequencies against the game)
        if self.noise is not None and self.noise.tones.shape[0] != game.n_players:
            raise InputError(
                f"noise is drawn for {self.noise.tones.shape[0]} players but the game has "
                f"{game.n_players}"
            )
        x0 = jnp.asarray(x0)
        # the washout starts at the first measurement, so that J - η starts at zero
        return {"eta": cost_values(game, x0), "ghat": jnp.zeros_like(x0)}

    def row_owners(self, game):
        # the washout per player, the gradient estimate per coordinate (its owner's)
        return {"eta": np.arange(game.n_players), "ghat": np.asarray(game.owner)}

    def equilibrium(self, x_star, game):
        raise InputError(
            "the extremum-seeking loop is periodic in time (its dither) and has no rest "
            "point to linearise at; use ns.analysis.averaged_extremum_seeking(game, law) for "
            "the averaged system's rate and the predicted residual"
        )

    def gradient(self, t, state, x, game):
        return self.kg * state["ghat"]

    def reads_measurement_affinely(self, game):
        return False  # (the measured position enters through the costs)

    def rhs(self, t, state, x, game, graph):
        J = self.measured_costs(t, x, game)
        high = J - state["eta"]
        n = x.shape[-1]
        demodulated = (2.0 / self.a) * jnp.sin(self.omegas(n) * t) * high[game.owner]
        return {
            "eta": self.omega_h * high,
            "ghat": self.omega_l * (demodulated - state["ghat"]),
        }

    def signals(self, t, state, x):
        return {"dithered": x + self.dither(t, x.shape[-1])}


class AveragedDemodulation(AbstractGradientInformation):
    """The averaged gradient estimate of :class:`ExtremumSeekingEstimate` (first-order
    averaging, exact for quadratic costs): ``ġ = ω_l (B P(x) - ĝ)``, output ``k_g ĝ``.

    ``B = diag(β_c)``, ``β_c = ω_c² / (ω_c² + ω_h²)``, the washout's in-phase gain at the
    dither frequency. It reads the true gradient: it is the model the analysis linearises
    (:func:`nashseek.analysis.averaged_extremum_seeking`), not a model-free part.
    """

    kg: jax.Array
    omega_l: jax.Array
    beta: jax.Array

    state_names: ClassVar[tuple[str, ...]] = ("ghat",)

    def __init__(self, estimate: ExtremumSeekingEstimate, n: int):
        w = estimate.omegas(n)
        self.kg, self.omega_l = estimate.kg, estimate.omega_l
        self.beta = w**2 / (w**2 + estimate.omega_h**2)

    def init(self, x0, game):
        return {"ghat": jnp.zeros_like(jnp.asarray(x0))}

    def row_owners(self, game):
        return {"ghat": np.asarray(game.owner)}

    def equilibrium(self, x_star, game):
        return {"ghat": self.beta * game.pseudo_gradient(x_star)}

    def gradient(self, t, state, x, game):
        return self.kg * state["ghat"]

    def rhs(self, t, state, x, game, graph):
        return {"ghat": self.omega_l * (self.beta * game.pseudo_gradient(x) - state["ghat"])}


Damping = Literal["observer", "filter"]


def extremum_seeking(
    *,
    k1: Any = 4.0,
    k2: Any = None,
    k3: Any = None,
    a: Any = 0.002,
    kg: Any = 0.1,
    omega_l: Any = 2.0,
    omega_h: Any = 10.0,
    frequencies: Any = None,
    damping: Damping = "observer",
    noise: CostNoise | None = None,
) -> SeekingLaw:
    """Velocity-free extremum seeking: ``u_i = -k1 (k_g ĝ_i + ŵ_i)`` from measured costs.

    The gradient estimate ``ĝ`` demodulates each player's measured cost (Frihauf, Krstić
    and Başar, IEEE TAC 2012); the damping ``ŵ`` is the paper's observer (d3) or filter
    (eq2)-(eq3). The equations, the time scales, the averaged system and the residual are
    in :mod:`nashseek.laws.extremum`. Runs on games given by values only
    (:meth:`nashseek.Game.from_values`) and on any game with ``costs``.

    Parameters
    ----------
    k1
        Damping gain (and the scale of the command), as in the paper's laws.
    k2, k3
        The observer's gains (default 10, 20); with ``damping="filter"`` ``k2`` is the
        filter's cut-off (default 40) and ``k3`` is not used.
    a
        Dither amplitude. For quadratic costs the averaged loop does not depend on it, and
        the dithered position stays about ``a √(n/2)`` from ``x*``.
    kg
        Gain on the gradient estimate (the gradient loop's speed, about ``kg μ``).
    omega_l, omega_h
        Cut-offs of the low-pass on the demodulated signal and of the washout.
    frequencies
        One dither frequency per coordinate, all distinct; default
        :func:`default_frequencies`.
    damping
        ``"observer"`` (d3) or ``"filter"`` (eq2)-(eq3).
    noise
        A :class:`CostNoise` on the measured costs, or None.

    Raises
    ------
    InputError
        If a gain or amplitude is not positive, a frequency repeats, or ``damping`` is
        unknown (or ``k3`` is given with the filter).
    """
    estimate = ExtremumSeekingEstimate(
        a, kg, omega_l, omega_h, frequencies=frequencies, noise=noise
    )
    if damping == "observer":
        velocity: Any = Observer(10.0 if k2 is None else k2, 20.0 if k3 is None else k3)
        return SeekingLaw(k1, estimate, velocity, spec=EXTREMUM_SEEKING)
    if damping == "filter":
        if k3 is not None:
            raise InputError("k3 is the observer's gain: damping='filter' has k1 and k2 only")
        velocity = HighPassFilter(40.0 if k2 is None else k2)
        return SeekingLaw(k1, estimate, velocity, spec=EXTREMUM_SEEKING_FILTER)
    raise InputError(f"damping must be 'observer' or 'filter', got {damping!r}")


def _with_filter(**gains: Any) -> SeekingLaw:
    return extremum_seeking(damping="filter", **gains)


_ES_GAINS = {"a": 0.002, "kg": 0.1, "omega_l": 2.0, "omega_h": 10.0}

#: Extremum seeking with the observer (d3) for damping. Not in :data:`~nashseek.laws.LAWS`:
#: that table lists the laws that every study, analysis and reproduction runs, which all
#: read gradients and a loop that rests at ``x*``.
EXTREMUM_SEEKING = LawSpec(
    name="extremum_seeking",
    title="extremum seeking, observer damping (d3)",
    equations="(d3)",
    build=extremum_seeking,
    default_gains={"k1": 4.0, "k2": 10.0, "k3": 20.0, **_ES_GAINS},
    requires_graph=False,
)

#: Extremum seeking with the high-pass filter (eq2)-(eq3) for damping.
EXTREMUM_SEEKING_FILTER = LawSpec(
    name="extremum_seeking_filter",
    title="extremum seeking, filter damping (eq2)-(eq3)",
    equations="(eq2)-(eq3)",
    build=_with_filter,
    default_gains={"k1": 4.0, "k2": 40.0, **_ES_GAINS},
    requires_graph=False,
)
