"""Simulation: the NumPy edge around the pure :func:`~nashseek.solve`.

:func:`simulate` validates its arguments, assembles the closed loop, calls
:func:`~nashseek.solve`, turns a failed solve into a typed exception and packs
the arrays into a :class:`~nashseek.SimulationResult`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, cast

import diffrax
import jax
import numpy as np
from jaxtyping import ArrayLike, Float

from .._validation import check_choice, check_int, check_real, check_times
from ..core.closed_loop import ClosedLoop, closed_loop
from ..core.imex import IMEX
from ..core.sampled import solve_sampled
from ..core.solve import Outcome, Solution, imex_obstacle, solve, stiffness
from ..core.state import State
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError, SimulationDivergedError, SimulationError
from ..laws._base import AbstractLinearGradientInformation, SeekingLaw, check_sampled_form
from ..models.actuator import AbstractActuator
from ..models.measurement import AbstractMeasurement, MeasurementNoise
from ..models.schedule import GraphSchedule
from .result import SimulationResult

__all__ = ["simulate", "resolve_solver"]

#: Solvers that can be named by string, e.g. ``solver="kvaerno5"``.
SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "bosh3": diffrax.Bosh3,
    "heun": diffrax.Heun,
    "kvaerno3": diffrax.Kvaerno3,
    "kvaerno4": diffrax.Kvaerno4,
    "kvaerno5": diffrax.Kvaerno5,
    "imex": IMEX,
}

#: ``solver=None`` picks the structured IMEX solver when an explicit one would need
#: more steps than this (the consensus term's stiffness over the horizon) ...
AUTO_IMEX_STEPS = 20_000
#: ... on a network of at least this many players (below it explicit steps are cheap)
AUTO_IMEX_PLAYERS = 20


#: Estimator-state numbers (times × states) above which ``save="auto"`` keeps only signals:
#: 10⁶ numbers, 8 MB (the paper's example saves 5·10⁴; 100 scalar players at 101 times, 10⁶).
AUTO_SAVE_LIMIT = 10**6


def resolve_solver(solver: Any) -> diffrax.AbstractSolver:
    """A diffrax solver from an instance, ``None`` (Tsit5) or a name in :data:`SOLVERS`."""
    if solver is None or (isinstance(solver, str) and solver.lower() == "auto"):
        return diffrax.Tsit5()
    if isinstance(solver, str):
        try:
            return SOLVERS[solver.lower()]()
        except KeyError:
            raise InputError(
                f"solver {solver!r} is not known; use 'auto' or one of {sorted(SOLVERS)}, "
                "or pass a diffrax solver instance"
            ) from None
    if isinstance(solver, diffrax.AbstractSolver):
        return solver
    raise InputError(
        f"solver must be a diffrax solver, a solver name or None, got {type(solver).__name__}"
    )


def choose_solver(loop: ClosedLoop, t0: float, t1: float, coordinates: str) -> tuple[Any, str]:
    """The solver ``solver=None`` (``"auto"``) runs, and why.

    The structured :class:`~nashseek.IMEX` solver where the law has a stiff
    linear part on a fixed graph (the consensus of the distributed laws), the
    loop is a deterministic ODE in state coordinates, the network has at least
    :data:`AUTO_IMEX_PLAYERS` players, and an explicit solver would need more
    than :data:`AUTO_IMEX_STEPS` steps: about ``ρ (t1 - t0) / 3.5`` with ``ρ`` the part's
    ``stiffness`` (consensus: ``k λ_max(L ⊗ I + A_0) <= k (2 d_max + a_max)``). Else Tsit5.
    """
    part = loop.law.gradient_info
    if imex_obstacle(loop, coordinates) is not None or not isinstance(
        part, AbstractLinearGradientInformation
    ):
        return diffrax.Tsit5(), "explicit (Tsit5): no stiff linear part to treat implicitly"
    rho = part.stiffness(loop.game, loop.graph)
    if rho is None:
        return diffrax.Tsit5(), f"explicit (Tsit5): {type(part).__name__} gives no stiffness"
    steps = rho * (t1 - t0) / 3.5
    players = loop.game.n_players
    if steps > AUTO_IMEX_STEPS and players >= AUTO_IMEX_PLAYERS:
        return IMEX(), (f"IMEX: the {type(part).__name__} part is stiff (fastest mode <= "
                        f"{rho:.3g}, {steps:.2g} explicit steps), {players} players")  # fmt: skip
    limits = f"{players} players; IMEX from {AUTO_IMEX_STEPS} steps on {AUTO_IMEX_PLAYERS} players"
    return diffrax.Tsit5(), f"explicit (Tsit5): about {steps:.2g} explicit steps ({limits})"


def check_imex(loop: ClosedLoop, solver: Any, coordinates: str) -> None:
    """Raise :class:`InputError` unless the IMEX solver can run this loop."""
    if isinstance(solver, IMEX):
        obstacle = imex_obstacle(loop, coordinates)
        if obstacle is not None:
            raise InputError(obstacle)


def check_solver_options(
    solver, rtol, atol, max_steps, divergence_bound, coordinates, *, stochastic=False
):
    """The solver and its options, validated (shared by simulate and simulate_batch)."""
    if stochastic:
        if solver is not None and not isinstance(solver, diffrax.AbstractSolver):
            raise InputError(
                f"a noisy run needs a diffrax SDE solver instance (default ShARK), got {solver!r}"
            )
        resolved = diffrax.ShARK() if solver is None else solver
    else:
        resolved = resolve_solver(solver)
    return (
        resolved,
        check_real("rtol", rtol, positive=True),
        check_real("atol", atol, positive=True),
        check_int("max_steps", max_steps, minimum=1),
        check_real("divergence_bound", divergence_bound, positive=True),
        check_choice("coordinates", coordinates, ("state", "errors")),
    )


def simulate(
    game: AbstractGame,
    strategy: SeekingLaw,
    x0: Float[ArrayLike, " n"] | Sequence[float],
    t1: float,
    *,
    graph: Graph | GraphSchedule | None = None,
    v0: Float[ArrayLike, " n"] | Sequence[float] | None = None,
    ts: Float[ArrayLike, " T"] | Sequence[float] | None = None,
    init: dict[str, Any] | None = None,
    t0: float = 0.0,
    n_points: int = 1001,
    solver: Any = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = 200_000,
    divergence_bound: float = 1e8,
    coordinates: str = "state",
    progress: bool = False,
    measurement: AbstractMeasurement | None = None,
    actuator: AbstractActuator | None = None,
    save: str = "auto",
    sample_period: float | None = None,
    noise: MeasurementNoise | None = None,
    key: Any = 0,
    dt: float | None = None,
) -> SimulationResult:
    """Simulate players ``x' = v, v' = u`` (eq. d1) under a seeking law.

    Parameters
    ----------
    game
        The game (:class:`~nashseek.Game` or :class:`~nashseek.QuadraticGame`).
    strategy
        A seeking law, e.g. ``ns.observer_based(k1=1, k2=2, k3=3)``.
    x0
        Initial actions, shape ``(n,)`` with ``n = sum(game.dims)``.
    t1
        Final time.
    graph
        Communication graph, or a :class:`~nashseek.GraphSchedule` of graphs
        that switch over time; required by the distributed laws. The solver
        steps on every switching instant.
    v0
        Initial velocities; zero by default (as in the paper's example).
    ts
        Times at which to record the trajectory, within ``[t0, t1]``. By
        default ``n_points`` evenly spaced times from ``t0`` to ``t1``.
    init
        Initial values of estimator states by name (``"xbar"``, ``"vbar"``,
        ``"xhat"``, ``"z"``); every state not given starts at zero.
    t0
        Initial time.
    n_points
        Number of recorded times when ``ts`` is not given.
    solver
        ``None`` or ``"auto"`` (the default), a diffrax solver, or its name:
        ``"tsit5"``, an implicit one such as ``"kvaerno5"`` for stiff,
        theorem-sized gains, or ``"imex"`` for the structured
        :class:`~nashseek.IMEX` solver of the distributed laws, which treats the
        consensus term implicitly with a factored solve (large networks). The
        default picks IMEX where an explicit solver would need many steps on a
        network of at least 20 players, and Tsit5 otherwise (see
        :func:`choose_solver`); ``result.stats["solver"]`` and
        ``["solver_choice"]`` say which ran and why.
    rtol, atol
        Tolerances of the adaptive step-size controller. The defaults agree
        with an independent high-accuracy integration to about ``1e-8`` in ``x``
        on the paper's example.
    max_steps
        Maximum number of solver steps.
    divergence_bound
        The run stops, with :class:`~nashseek.errors.SimulationDivergedError`,
        as soon as any state entry exceeds this in magnitude or is not finite.
    coordinates
        ``"state"`` (default) integrates the equations as written, in the
        state ``(x, v, x̄, v̄, x̂, z)``. ``"errors"`` integrates the same
        dynamics in the paper's proof coordinates ``(x, v, x̄ - x, v̄ - v,
        y - v, z - 1 ⊗ x)`` and maps the result back; with large
        (theorem-sized) gains this avoids the cancellation of huge terms such
        as ``k4 (z - x)``, so stiff solvers can take long steps.
    progress
        Show a progress bar (tqdm) during the solve.
    measurement
        What the law sees of ``(x, v)``: an :class:`~nashseek.AbstractMeasurement`
        (default: the exact values).
    actuator
        What the plant receives of the commanded input: an
        :class:`~nashseek.AbstractActuator` (default: exactly the command). The
        result records both ``u`` (commanded) and ``u_applied``.
    save
        ``"all"`` records every estimator state at the saved times;
        ``"signals"`` only ``x``, ``v`` and the signals (``u``, the filter
        output ``y``, the consensus error ``max_i ‖z_i - x‖``), for large
        networks; ``"auto"`` (default) records the estimator states only where
        they take at most 10⁶ numbers (8 MB) over the saved times, so a large
        network keeps its estimate matrices only when asked (``save="all"``).
        ``result.stats["save"]`` says which ran.
    sample_period
        Run every controller in discrete time with this period (sampled-data
        control, exact zero-order hold; see :func:`nashseek.core.sampled.solve_sampled`):
        inputs are computed at ``t0 + k·sample_period`` and held, estimators
        advance by their exact discretisation, the plant exactly. No ODE solver
        runs, so ``solver``, ``rtol``, ``atol`` and ``max_steps`` do not apply.
    noise
        Measurement noise (:class:`~nashseek.MeasurementNoise`), the same as
        ``measurement=noise``. The run is then a stochastic differential
        equation with additive noise, white where the loop reads the
        measurement affinely and coloured (an Ornstein-Uhlenbeck state)
        elsewhere; ``result.stats["noise"]`` says which ran. Zero intensities
        run the noiseless simulation.
    key
        The seed (an integer) or ``jax.random`` key (``jax.random.key(seed)``,
        or a legacy ``jax.random.PRNGKey(seed)``) of the Brownian path; the
        same key gives the same path, and a seed the path of its key.
    dt
        The constant step of a noisy run (default: ``min(0.005, 1/ρ)`` with
        ``ρ`` an estimate of the spectral radius of the field's Jacobian at
        the start, so that the explicit SDE solver stays stable). With
        ``solver`` an SDE solver of diffrax may be chosen (default ShARK,
        strong order 1.5 for additive noise).

    Returns
    -------
    SimulationResult
        With ``t``, ``x``, ``v``, ``u``, ``u_applied`` (NumPy) and the estimator
        states; plot it with :mod:`nashseek.plotting`.

    Raises
    ------
    InputError
        On wrong shapes, gains, graphs or times.
    SimulationDivergedError
        If the state becomes non-finite or exceeds ``divergence_bound``.
    SimulationError
        If the solver runs out of steps (often a sign of stiffness).
    """
    t0, t1, ts_np = check_times(t0, t1, ts, n_points)
    measurement = noise_measurement(noise, measurement)
    loop: ClosedLoop = closed_loop(
        game, strategy, graph, measurement=measurement, actuator=actuator, horizon=t1
    )
    s0: State = loop.initial_state(x0, v0, init)
    solver_obj, rtol, atol, max_steps, divergence_bound, coordinates = check_solver_options(
        solver, rtol, atol, max_steps, divergence_bound, coordinates, stochastic=_noisy(loop)
    )
    reason = "as given"
    if (solver is None or solver == "auto") and not _noisy(loop) and sample_period is None:
        solver_obj, reason = choose_solver(loop, t0, t1, coordinates)
    check_imex(loop, solver_obj, coordinates)
    key_arr, dt = check_noise_options(loop, s0, key, dt, t0, t1, max_steps, sample_period)
    if not isinstance(progress, bool | np.bool_):
        raise InputError(f"progress must be True or False, got {progress!r}")
    meter = diffrax.TqdmProgressMeter() if progress else None
    save = check_choice("save", save, ("auto", "all", "signals"))
    if save == "auto":
        estimate_size = sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(s0)) - 2 * game.n
        save = "all" if estimate_size * ts_np.size <= AUTO_SAVE_LIMIT else "signals"

    if sample_period is not None:
        return _simulate_sampled(
            loop, s0, game, strategy, graph, t0, t1, ts_np, sample_period, divergence_bound, save
        )
    start = time.perf_counter()
    sol: Solution = jax.block_until_ready(
        solve(
            loop,
            s0,
            ts_np,
            t0=t0,
            t1=t1,
            solver=solver_obj,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            divergence_bound=divergence_bound,
            coordinates=coordinates,
            progress_meter=meter,
            save=save,
            key=key_arr,
            dt0=dt,
        )
    )
    wall = time.perf_counter() - start
    raise_for_outcome(
        sol, loop, solver=solver_obj, max_steps=max_steps, t1=t1, divergence_bound=divergence_bound
    )
    return _pack(
        sol,
        ts_np,
        strategy,
        game,
        graph,
        {
            "solver": type(solver_obj).__name__,
            "solver_choice": reason,
            "coordinates": coordinates,
            "save": save,
            **({} if _noisy(loop) else {"rtol": rtol, "atol": atol}),
            "num_steps": int(sol.num_steps),
            "num_accepted_steps": int(sol.num_accepted_steps),
            "num_rejected_steps": int(sol.num_rejected_steps),
            "wall_time_s": wall,
            **noise_stats(loop, dt),
        },
    )


def noise_measurement(noise: Any, measurement: Any) -> Any:
    """The measurement model from ``noise=`` and ``measurement=`` (at most one)."""
    if noise is None:
        return measurement
    if not isinstance(noise, MeasurementNoise):
        raise InputError(
            f"noise must be an ns.MeasurementNoise(sigma_x=..., sigma_v=...), got "
            f"{type(noise).__name__}"
        )
    if measurement is not None:
        raise InputError("give noise= or measurement=, not both (noise is a measurement model)")
    return None if noise.is_zero else noise


def _noisy(loop: ClosedLoop) -> bool:
    return loop.brownian_dim() > 0


def check_noise_options(loop, s0, key, dt, t0, t1, max_steps, sample_period=None):
    """The Brownian key and the constant step of a noisy loop (None, None otherwise)."""
    if not _noisy(loop):
        if dt is not None:
            check_real("dt", dt, positive=True)
        return None, None
    if sample_period is not None:
        raise InputError(
            "noise cannot be combined with sample_period: white noise has no value at a "
            "sampling instant. Run the noisy loop in continuous time"
        )
    key_arr = as_key("key", key)
    if dt is None:
        rho = float(stiffness(loop, s0, t0))
        dt = min(0.005, 1.0 / rho) if np.isfinite(rho) and rho > 0 else 0.005
    dt = check_real("dt", dt, positive=True)
    if dt > t1 - t0:
        raise InputError(f"dt = {dt:g} must not exceed t1 - t0 = {t1 - t0:g}")
    if (t1 - t0) / dt > max_steps:
        raise InputError(
            f"the noisy run takes (t1 - t0)/dt = {(t1 - t0) / dt:.0f} constant steps, more "
            f"than max_steps = {max_steps}: raise max_steps or dt"
        )
    return key_arr, dt


def as_key(name: str, key: Any) -> jax.Array:
    """A ``jax.random`` key from a seed or a key."""
    if isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise InputError(f"{name} must be a single key, got keys of shape {key.shape}")
        return key
    if isinstance(key, jax.Array | np.ndarray) and key.dtype == np.uint32 and key.shape == (2,):
        return jax.random.wrap_key_data(jax.numpy.asarray(key))  # a legacy jax.random.PRNGKey
    if isinstance(key, int | np.integer) and not isinstance(key, bool):
        return jax.random.key(check_int(name, key, minimum=0))
    raise InputError(
        f"{name} must be an integer seed >= 0 or a jax.random key (jax.random.key(seed), or "
        f"the legacy jax.random.PRNGKey(seed)), got {key!r}"
    )


def noise_stats(loop: ClosedLoop, dt: float | None) -> dict[str, Any]:
    """What a result records about its noise."""
    kind = loop.noise_kind
    if kind == "none":
        return {"noise": "none"}
    m = cast(MeasurementNoise, loop.measurement)  # the noisy measurement model
    out = {"noise": kind, "sigma_x": float(m.sigma_x), "sigma_v": float(m.sigma_v), "dt": dt}
    if kind == "coloured":
        out["tau"] = float(m.tau)
    return out


def _pack(sol, ts_np, strategy, game, graph, stats) -> SimulationResult:
    """The NumPy result of a successful (unbatched) solve."""
    sol = jax.tree_util.tree_map(np.asarray, sol)
    return SimulationResult(
        t=ts_np,
        x=sol.x,
        v=sol.v,
        u=sol.u,
        u_applied=sol.u_applied,
        w_hat=sol.w_hat,
        estimates=dict(sol.estimates),
        strategy=strategy,
        game=game,
        graph=graph,
        stats=stats,
    )


def _simulate_sampled(loop, s0, game, strategy, graph, t0, t1, ts_np, sample_period, bound, save):
    sample_period = check_real("sample_period", sample_period, positive=True)
    check_sampled_form(strategy)
    if jax.tree_util.tree_leaves(s0.measurement):
        raise InputError(
            "sample_period needs a memoryless measurement model: this one has a state "
            f"({sorted(s0.measurement)}) that sampled-data control does not advance"
        )
    try:
        start = time.perf_counter()
        sol = jax.block_until_ready(
            solve_sampled(
                loop,
                s0,
                ts_np,
                sample_period=sample_period,
                t0=t0,
                t1=t1,
                divergence_bound=bound,
                save=save,
            )  # fmt: skip
        )
        wall = time.perf_counter() - start
    except NotImplementedError as err:
        raise InputError(f"the {strategy.kind} law cannot run with sample_period: {err}") from None
    if int(sol.result) != Outcome.SUCCESS:
        t_end = float(sol.t_final)
        raise SimulationDivergedError(
            f"the sampled-data run diverged at the sample t = {t_end:.6g}: the state became "
            f"non-finite or exceeded divergence_bound = {bound:g}. The sample period "
            f"{sample_period:g} may be too long for these gains (see "
            "nashseek.analysis.max_sample_period).",
            time=t_end,
        )
    return _pack(
        sol,
        ts_np,
        strategy,
        game,
        graph,
        {
            "solver": "sampled-data (exact zero-order hold)",
            "sample_period": sample_period,
            "num_steps": int(sol.num_steps),
            "num_accepted_steps": int(sol.num_steps),
            "num_rejected_steps": 0,
            "save": save,
            "wall_time_s": wall,
        },
    )


def raise_for_outcome(
    sol: Solution,
    loop: ClosedLoop,
    *,
    solver: diffrax.AbstractSolver,
    max_steps: int,
    t1: float,
    divergence_bound: float,
) -> None:
    """Raise the typed error that a failed (unbatched) :class:`Solution` calls for.

    A solve that runs out of steps or fails is first checked for a right-hand
    side that is not finite near where it stopped (a cost whose gradient is
    NaN or infinite there): that is reported with the time and the player,
    rather than as stiffness.
    """
    outcome = Outcome(int(sol.result))
    if outcome == Outcome.SUCCESS:
        return
    t_end = float(sol.t_final)
    implicit = isinstance(solver, diffrax.AbstractImplicitSolver)
    solver_hint = (
        "raise max_steps or loosen rtol/atol"
        if implicit
        else "try an implicit solver, e.g. solver='kvaerno5'"
    )
    hint = (
        "Check the gains (see nashseek.analysis.theorem_conditions and spectral_abscissa) "
        f"or {solver_hint}."
    )
    if outcome == Outcome.DIVERGED and loop.brownian_dim() > 0:
        hint = (
            "A noisy run uses an explicit SDE solver with a constant step: a step dt above "
            "about 1/ρ, with ρ the spectral radius of the field's Jacobian, is unstable; "
            "leave dt to its default or shorten it. Otherwise check the gains."
        )
    if outcome == Outcome.DIVERGED:
        raise SimulationDivergedError(
            f"the simulation diverged at t = {t_end:.6g}: the state became non-finite or "
            f"exceeded divergence_bound = {divergence_bound:g}. {hint}",
            time=t_end,
        )
    bad = nonfinite_rhs(loop, sol.t_final, sol.final_state)
    if bad is not None:
        raise SimulationError(
            f"the right-hand side became non-finite at t = {t_end:.6g}: {bad}. The solver "
            "cannot step past it; check that every cost and its gradient are finite along "
            "the trajectory.",
            time=t_end,
        )
    if outcome == Outcome.MAX_STEPS:
        stiff = (
            "The system may be stiff (large gains): raise max_steps or loosen rtol/atol."
            if implicit
            else "The system may be stiff (large gains): try solver='kvaerno5', or raise "
            "max_steps."
        )
        raise SimulationError(
            f"the solver ({type(solver).__name__}) used all max_steps = {max_steps} steps and "
            f"stopped at t = {t_end:.6g} < t1 = {t1:g}. {stiff}",
            time=t_end,
        )
    raise SimulationError(
        f"the solver ({type(solver).__name__}) failed at t = {t_end:.6g}: "
        # (an equinox Enumeration indexed by a result gives its message; its static
        # declaration as an enum.Enum does not say so)
        f"{diffrax.RESULTS[sol.solver_result]}. {hint}",  # type: ignore[misc]
        time=t_end,
    )


def nonfinite_rhs(loop: ClosedLoop, t: Any, state: State) -> str | None:
    """Where the vector field is not finite at, or just after, ``state``, in words.

    Probes the state itself and small steps along the field; returns None if
    every probe is finite.
    """
    field = jax.jit(lambda s, tt: loop(tt, s))
    f0 = field(state, t)
    probes = [(state, f0)]
    if _all_finite(f0):
        for h in (1e-12, 1e-9, 1e-6, 1e-3):
            moved = jax.tree_util.tree_map(lambda y, dy, h=h: y + h * dy, state, f0)
            probes.append((moved, field(moved, t + h)))
    for _, f in probes:
        if not _all_finite(f):
            return _describe_nonfinite(loop, f)
    return None


def _all_finite(tree: Any) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(a)))) for a in jax.tree_util.tree_leaves(tree))


def _describe_nonfinite(loop: ClosedLoop, f: State) -> str:
    game = loop.game
    owner = np.asarray(game.owner)
    dv = np.asarray(f.v)
    bad = np.flatnonzero(~np.isfinite(dv))
    if bad.size:
        players = sorted({int(owner[c]) for c in bad})
        return (
            f"the control input of player(s) {players} (coordinates {bad.tolist()}) is not "
            "finite, so their partial gradient ∂f_i/∂x_i is NaN or infinite there"
        )
    for part, states in (("gradient", f.gradient), ("velocity", f.velocity)):
        for name, value in states.items():
            arr = np.asarray(value)
            if not np.all(np.isfinite(arr)):
                idx = np.argwhere(~np.isfinite(arr))[0].tolist()
                return f"the derivative of the {part} state {name!r} is not finite at {idx}"
    return "the derivative of the measurement model's state is not finite"
