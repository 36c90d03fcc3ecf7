"""Linearisation of the closed loop at the Nash equilibrium, and its spectrum.

At the rest point ``x = x*``, ``v = 0`` (estimators at their rest values) the
closed loop ``s' = F(s)`` has Jacobian ``J = ∂F/∂s``. For quadratic games the
closed loop is linear, so ``J`` is exact and the spectral abscissa
``α(J) = max Re λ(J)`` gives the exact asymptotic rate: ``‖s(t) - s*‖``
decays like ``e^{α t}`` (up to polynomial factors). For other games it is the
local rate.

Three ways to get eigenvalues (``method=``):

- ``"structured"`` (centralized laws, any size). The linearised centralized
  laws are polynomials in ``H = H(x*)``, so their spectrum is the union over
  the eigenvalues ``μ`` of ``H`` of the roots of a small polynomial:

  - velocity feedback: ``s² + k1 s + k1 μ``;
  - observer (d2-d3): ``s² + k1 s + k1 μ``, plus ``s² + k2 s + k3`` (the
    observer error, ``n`` times);
  - filter (eq1-eq3): ``s³ + k2 s² + k1 (k2 + μ) s + k1 k2 μ``.

  This needs only the ``n × n`` eigenvalues of ``H``.
- ``"dense"``: ``jax.jacfwd`` of the vector field and a dense eigen-solve
  (``O(D³)`` for ``D`` states). Used for distributed laws up to
  ``dense_limit`` states.
- ``"arnoldi"``: ARPACK (``scipy.sparse.linalg.eigs``) on the Jacobian-vector
  product ``jax.jvp`` of the vector field, which costs one sparse evaluation
  of the closed loop (graph edge lists, no ``N² n`` matrices). Gives the
  rightmost eigenvalues only; used for distributed laws above
  ``dense_limit``.

``method="auto"`` picks structured for centralized laws, dense for
distributed laws with at most ``dense_limit`` states, Arnoldi above.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse.linalg as spla
from jax.flatten_util import ravel_pytree
from jaxtyping import Complex, Float

from .._validation import check_choice, check_int, check_real, renamed
from ..core.closed_loop import ClosedLoop
from ..core.jacobian import (
    abscissa_at,
    block_eigenvalues,
    free_entries,
    rest_jacobian,
    rest_jvp,
)
from ..core.state import State
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError, NumericalError, PrecisionError
from ..laws import SeekingLaw
from ..laws._roots import polynomial_roots
from ..models.plant import is_double_integrator
from ._loop import analysis_loop, is_plain

__all__ = [
    "Linearization",
    "linearize",
    "eigenvalues",
    "spectral_abscissa",
    "is_stable",
    "convergence_rate",
    "Stiffness",
    "stiffness",
    "DENSE_LIMIT",
    "abscissa_function",
    "block_eigenvalues",
    "structured_spectrum",
    "state_labels",
    "free_entries",
]

#: Largest state dimension for which ``method="auto"`` uses a dense eigen-solve.
DENSE_LIMIT = 2000


@dataclass(frozen=True)
class Linearization:
    """The closed loop linearised at a rest point.

    Two coordinate systems are offered (``coordinates=``):

    - ``"state"``: the simulated state ``(x, v, estimator states)``;
    - ``"errors"``: ``(x, v, estimation errors)``, the paper's proof
      coordinates (``x̃ = x̄ - x``, ``ṽ = v̄ - v``, ``ȳ = y - v``,
      ``z - 1 ⊗ x``; see :meth:`ClosedLoop.to_errors`). The two Jacobians are
      similar (same eigenvalues), but with large gains the error form is far
      better conditioned: the ``k·x`` couplings that cancel at rest are gone
      exactly, so its eigenvalues stay accurate where the state form's do not.

    Attributes
    ----------
    loop : ClosedLoop
        The closed loop.
    at : State
        The rest point (state coordinates).
    size : int
        Number of scalar states ``D``.
    free : numpy.ndarray or None
        Which flat entries are coordinates of the local dynamics (see
        :meth:`ClosedLoop.frozen`); None: all of them.
    """

    loop: ClosedLoop
    at: State
    size: int
    free: np.ndarray | None = None

    @property
    def n_free(self) -> int:
        """Number of coordinates of the local dynamics (``size`` less the frozen entries)."""
        return self.size if self.free is None else int(np.count_nonzero(self.free))

    def reduced_matrix(self, *, coordinates: str = "errors") -> Float[np.ndarray, "f f"]:
        """The Jacobian on the coordinates of the local dynamics: :meth:`matrix` less the
        rows and columns of frozen entries (a velocity a first-order plant does not have, a
        multiplier resting on ``λ = 0``), whose rows vanish, so that its eigenvalues are
        those of the loop's local dynamics exactly."""
        J = self.matrix(coordinates=coordinates)
        return J if self.free is None else J[np.ix_(self.free, self.free)]

    def reduced_matvec(self, dv: Any, *, coordinates: str = "errors") -> Float[np.ndarray, " f"]:
        """:meth:`reduced_matrix` ``@ dv`` by a Jacobian-vector product."""
        if self.free is None:
            return self.matvec(dv, coordinates=coordinates)
        full = np.zeros(self.size)
        full[self.free] = dv
        return self.matvec(full, coordinates=coordinates)[self.free]

    @property
    def labels(self) -> list[str]:
        """A name for each flat state index, e.g. ``"x[3]"``, ``"z[1,4]"``.

        In the order of the flat state that :meth:`matrix` and :meth:`matvec` use.
        """
        return state_labels(self.at)

    def matvec(self, dv: Any, *, coordinates: str = "errors") -> Float[np.ndarray, " d"]:
        """``J @ dv`` by a Jacobian-vector product (no matrix is formed)."""
        _check_coordinates(coordinates)
        return np.asarray(rest_jvp(self.loop, self.at, jnp.asarray(dv), coordinates == "errors"))

    def matrix(self, *, coordinates: str = "state") -> Float[np.ndarray, "d d"]:
        """The dense Jacobian ``J`` (``D × D``), by forward-mode autodiff."""
        _check_coordinates(coordinates)
        return np.asarray(rest_jacobian(self.loop, self.at, coordinates == "errors"))


def _check_coordinates(coordinates: str) -> None:
    check_choice("coordinates", coordinates, ("state", "errors"))


def state_labels(s: State) -> list[str]:
    """A label per entry of ``ravel_pytree(s)``, read from the tree paths.

    The flattening order is JAX's (dict keys sorted), so the labels follow the
    flat state exactly rather than the order the parts declared their states.
    """
    names: list[str] = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(s)[0]:
        key = path[-1]
        name = getattr(key, "key", getattr(key, "name", str(key)))
        for idx in np.ndindex(*np.shape(leaf)):
            names.append(f"{name}[{','.join(map(str, idx))}]")
    return names


def _rest_point(loop: ClosedLoop, x_star: Any) -> State:
    return x_star if isinstance(x_star, State) else loop.rest_state(x_star)


@renamed(strategy="law", at="x_star")
def linearize(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    x_star: Any = None,
    *,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> Linearization:
    """Linearise the closed loop at its rest point.

    Parameters
    ----------
    game, law, graph
        As for :func:`nashseek.simulate`; or a prebuilt :class:`~nashseek.ClosedLoop`
        (``ns.closed_loop(...)``) alone in place of the game.
    x_star
        The rest point: ``None`` (the Nash equilibrium, computed), an action
        vector ``x*``, or a full :class:`~nashseek.State`. (Its old name ``at=``, and
        ``strategy=`` for ``law``, work for one more release.)
    plants, measurement, actuator
        The loop's parts, as for :func:`nashseek.simulate` (what each does to the
        linearisation: :mod:`nashseek.analysis._loop`). The velocity entries of
        first-order players are no state: they are frozen and left out of the spectrum
        (:attr:`Linearization.free`).
    """
    loop = analysis_loop(
        game, law, graph, plants=plants, measurement=measurement, actuator=actuator
    )
    rest = _rest_point(loop, x_star)
    size = int(ravel_pytree(rest)[0].size)
    return Linearization(loop=loop, at=rest, size=size, free=free_entries(loop, rest))


def structured_spectrum(
    law: SeekingLaw, mus: Complex[np.ndarray, " m"], n: int | None = None
) -> Complex[np.ndarray, " k"]:
    """Closed-loop eigenvalues of a centralized law from the eigenvalues ``mus`` of H.

    Asks the law (:meth:`~nashseek.laws.SeekingLaw.structured_spectrum`), which
    asks its velocity estimate for its characteristic polynomials.
    """
    out = law.structured_spectrum(mus, n)
    if out is None:
        raise InputError(
            f"the {law.kind} law has no structured spectrum: it needs full information "
            "(ξ = x) and a velocity estimate with characteristic polynomials"
        )
    return out


def _has_structure(law: SeekingLaw, loop: ClosedLoop | None = None) -> bool:
    """Whether the structured spectrum applies: the law has one, every player is the
    paper's double integrator (its polynomials are those of eq. d1), and the measurement
    and actuator add nothing to the linearisation."""
    if loop is None:
        return law.has_structured_spectrum
    return law.has_structured_spectrum and is_double_integrator(loop.plant) and is_plain(loop)


@renamed(strategy="law", at="x_star")
def eigenvalues(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    x_star: Any = None,
    method: str = "auto",
    dense_limit: int = DENSE_LIMIT,
    k: int = 6,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> Complex[np.ndarray, " k"]:
    """Eigenvalues of the closed-loop Jacobian at the rest point.

    All ``D`` eigenvalues for ``"structured"`` and ``"dense"``; the ``k``
    rightmost for ``"arnoldi"``. See the module docstring for the methods. The loop is
    :func:`linearize`'s (``plants``, ``measurement``, ``actuator`` as for
    :func:`nashseek.simulate`, or a prebuilt loop). The structured method needs the
    paper's loop: double integrators, an exact (or white-noise) measurement and an ideal
    actuator; elsewhere ``"auto"`` is dense or Arnoldi, and the frozen velocity entries
    of first-order players are left out.
    """
    lin = linearize(game, law, graph, x_star, plants=plants, measurement=measurement,
                    actuator=actuator)  # fmt: skip
    return _spectrum(lin, method, dense_limit, k)[0]


def _spectrum(lin, method, dense_limit, k):
    """``(eigenvalues, method used, what they came from)`` of the linearisation ``lin``:
    the eigenvalues of ``H`` for the structured method, the error-coordinate Jacobian for
    the dense one."""
    method = check_choice("method", method, ("auto", "structured", "dense", "arnoldi"))
    dense_limit = check_int("dense_limit", dense_limit, minimum=1)
    k = check_int("k", k, minimum=1)
    law, game = lin.loop.law, lin.loop.game
    if method == "auto":
        if _has_structure(law, lin.loop):
            method = "structured"
        else:
            method = "dense" if lin.n_free <= dense_limit else "arnoldi"
    if method == "structured":
        if not _has_structure(law):
            raise InputError(
                f"method='structured' covers the centralized laws only, not {law.kind}"
            )
        if not _has_structure(law, lin.loop):
            raise InputError(
                "method='structured' assumes the paper's loop: every player a double "
                f"integrator (eq. d1; plants are {lin.loop.plant.label}), an exact or "
                "white-noise measurement and an ideal actuator: use method='dense' or 'auto'"
            )
        mus = np.linalg.eigvals(np.asarray(game.jacobian(jnp.asarray(lin.at.x))))
        return structured_spectrum(law, mus, game.n), method, mus
    if method == "dense":
        J = lin.reduced_matrix(coordinates="errors")
        if not np.all(np.isfinite(J)):
            raise PrecisionError(
                "the closed-loop Jacobian has non-finite entries: the gains "
                f"({', '.join(f'{k}={v:g}' for k, v in law.gains().items())}) overflow "
                "double precision"
            )
        return block_eigenvalues(J), method, J
    size = lin.n_free
    op = spla.LinearOperator((size, size), matvec=lin.reduced_matvec, dtype=np.float64)
    k = min(k, size - 2)
    try:
        vals = spla.eigs(op, k=k, which="LR", return_eigenvectors=False, maxiter=20 * size)
    except spla.ArpackNoConvergence as err:
        raise NumericalError(
            "ARPACK did not converge to the rightmost eigenvalues; try method='dense' "
            "if the problem fits in memory"
        ) from err
    return np.asarray(vals), method, None


@renamed(strategy="law", at="x_star")
def spectral_abscissa(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    x_star: Any = None,
    method: str = "auto",
    dense_limit: int = DENSE_LIMIT,
    k: int = 6,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> float:
    """``α = max Re λ(J)``: negative iff the rest point is exponentially stable.

    The arguments are :func:`eigenvalues`'. The value is checked against
    rounding: the eigenvalues are recomputed from matrices (or polynomial
    coefficients) perturbed at the level of double-precision rounding, and if
    ``α`` moves by more than a quarter of its own size, or across zero, the
    gains are beyond what float64 resolves and :class:`~nashseek.errors.PrecisionError`
    is raised (with by how much), rather than returning a wrong number.

    Raises
    ------
    PrecisionError
        If double precision cannot resolve ``α`` for these gains.
    """
    lin = linearize(game, law, graph, x_star, plants=plants, measurement=measurement,
                    actuator=actuator)  # fmt: skip
    law = lin.loop.law
    vals, perturbed = _eigenvalues_with_rounding(lin, method, dense_limit, k)
    alpha = float(np.max(vals.real))
    if not np.isfinite(alpha):
        raise PrecisionError(
            f"the spectral abscissa is not finite ({alpha}): the gains "
            f"({', '.join(f'{k}={v:g}' for k, v in law.gains().items())}) overflow "
            "double precision"
        )
    if perturbed is not None:
        moved = max(abs(float(np.max(p.real)) - alpha) for p in perturbed)
        if moved > 0.25 * abs(alpha) or any(
            (np.max(p.real) >= 0) != (alpha >= 0) for p in perturbed
        ):
            gains = ", ".join(f"{k}={v:g}" for k, v in law.gains().items())
            raise PrecisionError(
                f"the gains ({gains}) are beyond what double precision can resolve: the "
                f"spectral abscissa is computed as {alpha:.4g}, but rounding at the level of "
                f"float64 moves it by {moved:.3g}, {moved / max(abs(alpha), 1e-300):.2g} times "
                "its size. Reduce the largest gains (each factor of 10 in the stiffest gain "
                "buys about one digit)."
            )
    return alpha


def _eigenvalues_with_rounding(lin, method, dense_limit, k):
    """The eigenvalues, and those of two rounding-level perturbations (or None)."""
    law, game = lin.loop.law, lin.loop.game
    vals, method, source = _spectrum(lin, method, dense_limit, k)
    rng = np.random.default_rng(0)
    eps = 8 * np.finfo(float).eps
    if method == "structured":
        perturbed = []
        with np.errstate(over="ignore", invalid="ignore"):
            polys = law.velocity_estimate.characteristic_polynomials(float(law.k1), source, game.n)
            for _ in range(2):
                noisy = [p * (1 + eps * rng.uniform(-1, 1, p.shape)) for p in polys]
                perturbed.append(np.concatenate([polynomial_roots(p) for p in noisy]))
        return vals, perturbed
    if method == "dense":
        J = source
        perturbed = []
        for _ in range(2):
            E = rng.uniform(-1, 1, J.shape) * (J != 0)
            perturbed.append(block_eigenvalues(J + eps * np.abs(J).max() * E * (J != 0)))
        return vals, perturbed
    return vals, None


@renamed(strategy="law", at="x_star")
def is_stable(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    tol: float = 1e-9,
    x_star: Any = None,
    method: str = "auto",
    dense_limit: int = DENSE_LIMIT,
    k: int = 6,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> bool:
    """Whether the rest point is (locally) exponentially stable: ``α < -tol`` (the other
    arguments are :func:`spectral_abscissa`'s)."""
    tol = check_real("tol", tol, minimum=0.0)
    alpha = spectral_abscissa(
        game, law, graph, x_star=x_star, method=method, dense_limit=dense_limit, k=k,
        plants=plants, measurement=measurement, actuator=actuator,
    )  # fmt: skip
    return alpha < -tol


@renamed(strategy="law", at="x_star")
def convergence_rate(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    x_star: Any = None,
    method: str = "auto",
    dense_limit: int = DENSE_LIMIT,
    k: int = 6,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> float:
    """The asymptotic exponential rate ``-α``: ``‖x(t) - x*‖ ~ e^{-rate·t}`` (the
    arguments are :func:`spectral_abscissa`'s).

    Negative when the rest point is unstable.
    """
    return -spectral_abscissa(
        game, law, graph, x_star=x_star, method=method, dense_limit=dense_limit, k=k,
        plants=plants, measurement=measurement, actuator=actuator,
    )  # fmt: skip


@dataclass(frozen=True)
class Stiffness:
    """How stiff a closed loop is, and which solver to use for it."""

    spectral_radius: float
    abscissa: float
    explicit_steps: float
    solver: str
    reason: str


@renamed(strategy="law", at="x_star")
def stiffness(
    game: AbstractGame | ClosedLoop,
    law: SeekingLaw | None = None,
    graph: Graph | None = None,
    *,
    t1: float,
    max_explicit_steps: float = 1e5,
    x_star: Any = None,
    method: str = "auto",
    dense_limit: int = DENSE_LIMIT,
    k: int = 6,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
) -> Stiffness:
    """Estimate the steps an explicit solver would need and pick a solver.

    An explicit Runge-Kutta method needs ``dt ≲ 3.5/ρ`` for stability, where
    ``ρ`` is the spectral radius of the Jacobian, so about ``ρ t1 / 3.5``
    steps. Above ``max_explicit_steps`` the implicit ``Kvaerno5`` is chosen. The other
    arguments are :func:`eigenvalues`'.
    """
    t1 = check_real("t1", t1, positive=True)
    max_explicit_steps = check_real("max_explicit_steps", max_explicit_steps, positive=True)
    lam = eigenvalues(
        game, law, graph, x_star=x_star, method=method, dense_limit=dense_limit, k=k,
        plants=plants, measurement=measurement, actuator=actuator,
    )  # fmt: skip
    rho = float(np.max(np.abs(lam)))
    steps = rho * t1 / 3.5
    if steps > max_explicit_steps:
        return Stiffness(
            rho,
            float(np.max(lam.real)),
            steps,
            "kvaerno5",
            f"stiff: spectral radius {rho:.3g} would need about {steps:.2g} explicit steps "
            f"over t1 = {t1:g}; using the implicit Kvaerno5 solver",
        )
    return Stiffness(
        rho,
        float(np.max(lam.real)),
        steps,
        "tsit5",
        f"non-stiff: about {steps:.2g} explicit steps; using Tsit5",
    )


def abscissa_function(loop0: ClosedLoop, x_star: Any) -> Callable[[dict[str, float]], float]:
    """A fast ``gains -> α`` for the structure of ``loop0`` (an :func:`analysis_loop`), for
    sweeps and tuning.

    Centralized laws use the structured spectrum (eigenvalues of ``H``
    computed once); distributed laws a dense Jacobian compiled once, with the
    gains as traced inputs, and a dense eigen-solve. Non-finite Jacobians
    give ``inf``.
    """
    law, game = loop0.law, loop0.game
    if _has_structure(law, loop0):
        mus = np.linalg.eigvals(np.asarray(game.jacobian(x_star)))

        def alpha_structured(g: dict[str, float]) -> float:
            return float(np.max(structured_spectrum(law.with_gains(**g), mus).real))

        return alpha_structured
    x_star = jnp.asarray(x_star)
    free = free_entries(loop0, loop0.equilibrium_state(x_star))

    def alpha(g: dict[str, float]) -> float:
        loop = eqx.tree_at(lambda lp: lp.law, loop0, law.with_gains(**g))
        return abscissa_at(loop, loop.equilibrium_state(x_star), free)

    return alpha
