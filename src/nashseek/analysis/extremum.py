"""The averaged system of extremum seeking: its rate and the predicted residual.

:func:`averaged_extremum_seeking` replaces the dithered gradient estimate of
:func:`~nashseek.extremum_seeking` by its average,
:class:`~nashseek.laws.extremum.AveragedDemodulation` (``ġ = ω_l (B P(x) - ĝ)``, exact
for quadratic costs under the frequency conditions of :mod:`nashseek.laws.extremum`),
linearises that time-invariant loop at ``x*`` with :func:`~nashseek.analysis.eigenvalues`,
and adds the washout's decoupled modes ``-ω_h`` (one per player). The residual it
predicts is the dither's own: the dithered profile ``x + D(t)`` stays, on time average,
``a ρ`` from ``x*``, with ``ρ`` the time average of ``‖(sin ω_c t)_c‖`` over the window.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_int, check_real
from ..domain.equilibrium import nash_equilibrium
from ..domain.game import AbstractGame
from ..domain.values import require_gradients
from ..errors import InputError
from ..laws._law import SeekingLaw
from ..laws.extremum import AveragedDemodulation, ExtremumSeekingEstimate
from .linear import eigenvalues

__all__ = ["AveragedExtremumSeeking", "averaged_extremum_seeking"]


@dataclass(frozen=True)
class AveragedExtremumSeeking:
    """What the averaging analysis of an extremum-seeking law predicts.

    Attributes
    ----------
    eigenvalues
        Of the averaged linear loop at ``x*`` (plant, damping, ``ĝ``), and the washout's
        ``-ω_h`` once per player.
    rate
        The decay rate of the averaged loop, ``-max Re λ`` (positive when it is stable).
    x_star
        The averaged loop's rest point: the Nash equilibrium, for any amplitude.
    frequencies
        The dither frequencies, one per coordinate.
    amplitude
        The law's dither amplitude ``a``.
    exact
        Whether the game is quadratic, where first-order averaging is exact (otherwise
        the costs' third derivatives add ``O(a²)`` that this analysis leaves out).
    """

    eigenvalues: np.ndarray
    rate: float
    x_star: np.ndarray
    frequencies: np.ndarray
    amplitude: float
    exact: bool

    @property
    def stable(self) -> bool:
        return self.rate > 0

    def dither_factor(self, t0: float, t1: float, *, per_period: int = 64) -> float:
        """``ρ``: the time average of ``‖(sin ω_c t)_c‖`` over ``[t0, t1]`` (about
        ``√(n/2)``), by the trapezoid rule with ``per_period`` points per fastest period."""
        t0 = check_real("t0", t0)
        t1 = check_real("t1", t1)
        if not t1 > t0:
            raise InputError(f"t1 = {t1:g} must be later than t0 = {t0:g}")
        per_period = check_int("per_period", per_period, minimum=8)
        w = self.frequencies
        m = int(np.ceil((t1 - t0) * w.max() / (2 * np.pi) * per_period)) + 1
        t = np.linspace(t0, t1, m)
        norms = np.linalg.norm(np.sin(np.outer(t, w)), axis=1)
        return float(np.trapezoid(norms, t) / (t1 - t0))

    def residual(self, t0: float, t1: float, a: Any = None) -> float:
        """The predicted time average of ``‖x + D(t) - x*‖`` over ``[t0, t1]``: ``a ρ``
        (``a`` defaults to the law's amplitude); the dither-free ``x`` ends at ``x*``."""
        amp = self.amplitude if a is None else check_real("a", a, positive=True)
        return amp * self.dither_factor(t0, t1)


def averaged_extremum_seeking(
    game: AbstractGame, law: SeekingLaw, *, x_star: Any = None
) -> AveragedExtremumSeeking:
    """The averaged system of an extremum-seeking law: its rate and predicted residual.

    Parameters
    ----------
    game
        A game with gradients (the averaged loop reads ``P(x)``). For a game given by
        values only, pass the same game written in JAX, or a quadratic model of it.
    law
        A law whose gradient part is an
        :class:`~nashseek.laws.extremum.ExtremumSeekingEstimate` (e.g.
        :func:`~nashseek.extremum_seeking`).
    x_star
        The Nash equilibrium, if known (computed otherwise).

    Raises
    ------
    InputError
        If the law is not extremum seeking, or the game has no gradients.
    """
    if not isinstance(law, SeekingLaw) or not isinstance(
        law.gradient_info, ExtremumSeekingEstimate
    ):
        raise InputError(
            f"law must be an extremum-seeking law (ns.extremum_seeking(...)), got {law!r}"
        )
    require_gradients(game, "averaged_extremum_seeking (the averaged loop reads P(x))")
    est = law.gradient_info
    x_star = nash_equilibrium(game) if x_star is None else game.check_action("x_star", x_star)
    averaged = SeekingLaw(
        law.k1, AveragedDemodulation(est, game.n), law.velocity_estimate,
        name="averaged extremum seeking",
    )  # fmt: skip
    loop_eigs = eigenvalues(game, averaged, x_star=x_star, method="dense")
    washout = np.full(game.n_players, -float(est.omega_h), dtype=complex)
    eigs = np.concatenate([np.asarray(loop_eigs, dtype=complex), washout])
    return AveragedExtremumSeeking(
        eigenvalues=eigs,
        rate=float(-np.max(eigs.real)),
        x_star=np.asarray(x_star, dtype=float),
        frequencies=np.asarray(est.omegas(game.n), dtype=float),
        amplitude=float(est.a),
        exact=bool(game.is_affine()),
    )
