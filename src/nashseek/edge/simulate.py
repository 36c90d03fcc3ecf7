"""Simulation: the NumPy edge around the pure :func:`~nashseek.solve`.

:func:`simulate` prepares the run (:func:`~nashseek.edge.prepare.prepare`: every check, the
closed loop, the solver), calls :func:`~nashseek.solve`, turns a failed solve into a typed
exception and packs the arrays into a :class:`~nashseek.SimulationResult`.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Sequence
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._validation import renamed
from ..core.closed_loop import ClosedLoop
from ..core.options import Save
from ..core.sampled import count_periods
from ..core.solution import Outcome, Solution
from ..core.solve import solve
from ..core.state import State
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..domain.values import cost_failures_named
from ..errors import NashseekWarning, SimulationDivergedError, SimulationError
from ..laws._law import SeekingLaw
from ..models.actuator import AbstractActuator
from ..models.measurement import AbstractMeasurement, MeasurementNoise
from ..models.network import AbstractNetwork, AbstractTrigger
from ..models.schedule import GraphSchedule
from .communication import communication_fields
from .growth import check_growth
from .prepare import (
    DEFAULTS,
    SOLVERS,
    Run,
    as_key,
    choose_solver,
    noise_measurement,
    noise_stats,
    prepare,
    resolve_solver,
)
from .result import MEMBER_STATS, SimulationResult

__all__ = [
    "simulate",
    "resolve_solver",
    "choose_solver",
    "raise_for_outcome",
    "SOLVERS",
    "as_key",
    "noise_measurement",
    "noise_stats",
]


@renamed(strategy="law")
@cost_failures_named()
def simulate(
    game: AbstractGame,
    law: SeekingLaw,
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
    rtol: float = DEFAULTS["rtol"],
    atol: float = DEFAULTS["atol"],
    max_steps: int = DEFAULTS["max_steps"],
    divergence_bound: float = DEFAULTS["divergence_bound"],
    coordinates: str = DEFAULTS["coordinates"],
    progress: Any = False,
    measurement: AbstractMeasurement | None = None,
    actuator: AbstractActuator | None = None,
    save: Save | str = "auto",
    sample_period: float | None = None,
    noise: MeasurementNoise | None = None,
    key: Any = 0,
    dt: float | None = None,
    trigger: AbstractTrigger | None = None,
    delay: int | None = None,
    loss: float | None = None,
    quantum: float | None = None,
    network: AbstractNetwork | None = None,
    plants: Any = None,
) -> SimulationResult:
    """Simulate players ``x' = v, v' = u`` (eq. d1) under a seeking law.

    Parameters
    ----------
    game
        The game (:class:`~nashseek.Game` or :class:`~nashseek.QuadraticGame`).
    law
        A seeking law, e.g. ``ns.observer_based(k1=1, k2=2, k3=3)``, or one composed
        from parts of your own (:class:`~nashseek.SeekingLaw`). (Its old name
        ``strategy=`` works for one more release, with a :class:`DeprecationWarning`.)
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
        True shows a progress bar (tqdm) during the solve; a diffrax progress meter
        (e.g. ``diffrax.TextProgressMeter()``) is used as it is.
    measurement
        What the law sees of ``(x, v)``: an :class:`~nashseek.AbstractMeasurement`
        (default: the exact values).
    actuator
        What the plant receives of the commanded input: an
        :class:`~nashseek.AbstractActuator` (default: exactly the command). The
        result records both ``u`` (commanded) and ``u_applied``.
    save
        What to keep (an :class:`~nashseek.Save`, or its short name): ``"all"``
        records every estimator state at the saved times; ``"signals"`` only
        ``x``, ``v`` and the signals (``u``, the filter output ``y``, the
        consensus error ``max_i ‖z_i - x‖``), for large networks; ``"auto"``
        (default) records the estimator states only where they take at most 10⁶
        numbers (8 MB) over the saved times, so a large network keeps its estimate
        matrices only when asked (``save="all"``); ``"final"`` the final state
        only. ``result.stats["save"]`` says which ran.
    sample_period
        Run every controller in discrete time with this period (sampled-data
        control, exact zero-order hold; see :mod:`nashseek.core.sampled`):
        inputs are computed at ``t0 + k·sample_period`` and held, estimators
        advance by their exact discretisation, the plant exactly. No ODE solver
        runs, so ``solver``, ``rtol`` and ``atol`` do not apply; ``max_steps``
        bounds the number of periods.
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
        strong order 1.5 for additive noise). Elsewhere the initial step of the
        adaptive solver (chosen automatically by default).
    trigger
        Event-triggered broadcasting for a distributed law, e.g.
        ``ns.EventTrigger(c0=0, c1=0.05, rate=0.4)``: player ``i`` sends its position
        and estimate only when they moved at least the threshold from what it last
        sent, checked at every sample; its neighbours use what they last received
        (docs/communication.md). The run is sampled-data control with the check
        period ``sample_period``, or the trigger's ``period``, or by default half of
        :func:`~nashseek.analysis.max_sample_period` (affine games; 5 ms otherwise).
    delay
        Messages arrive this many sample periods late (sampled or triggered runs).
    loss
        Each message on each link is lost with this probability in ``[0, 1)``, drawn
        from ``key``: the same key loses the same messages.
    quantum
        Broadcast values are rounded to multiples of this.
    network
        A network part of your own (an :class:`~nashseek.AbstractNetwork`), or an
        :class:`~nashseek.Communication` built beforehand, instead of the four above.
        The result then records ``broadcasts`` (per player), ``broadcast_times`` and
        ``stats["messages"]`` (broadcasts times the neighbours who hear them); a
        periodic sampled run of a distributed law records the same.
    plants
        The players' plants: None (the default: every player a double integrator, eq. d1),
        one :class:`~nashseek.AbstractPlant` for every player, or a list of one name
        (``"double"``, ``"single"``) or plant per player. A first-order player
        (:class:`~nashseek.SingleIntegrator`, ``x_i' = u_i``) gets the gradient term alone,
        ``u_i = -k1 ∂f_i/∂x_i(ξ_i)``; its ``v`` stays 0. Mixed plants are recorded in
        ``result.stats["plants"]`` (and :attr:`~nashseek.SimulationResult.plants`).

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
    run = prepare(
        game, law, x0, t1, graph=graph, v0=v0, ts=ts, init=init, t0=t0, n_points=n_points,
        solver=solver, rtol=rtol, atol=atol, max_steps=max_steps,
        divergence_bound=divergence_bound, coordinates=coordinates, progress=progress,
        measurement=measurement, actuator=actuator, save=save, sample_period=sample_period,
        noise=noise, key=key, dt=dt, trigger=trigger, delay=delay, loss=loss,
        quantum=quantum, network=network, plants=plants,
    )  # fmt: skip
    ts_run = run.ts if run.save.trajectories else np.asarray([run.t1])
    start = time.perf_counter()
    sol: Solution = jax.block_until_ready(
        solve(run.loop, run.state0, ts_run, **run.solve_options())
    )
    wall = time.perf_counter() - start
    raise_for_outcome(sol, run)
    steps = (sol.num_steps, sol.num_accepted_steps, sol.num_rejected_steps)
    result = with_communication(pack(sol, run, graph, run.stats(steps, wall)), run, sol, graph)
    growing = check_growth(run.loop, result.t, result.x, likely_cause(run, delay))
    if growing is not None:
        result.stats["growing"] = growing
    return result


def likely_cause(run: Run, delay: int | None) -> str:
    """The analysis that checks what most likely makes a run grow."""
    if delay:
        periods = "period" if delay == 1 else "periods"
        return f"ns.analysis.max_delay (this run delays messages by {delay} {periods})"
    if run.sample_period is not None:
        return f"ns.analysis.max_sample_period (this run samples every {run.sample_period:g})"
    return "ns.analysis.is_stable and ns.analysis.spectral_abscissa (the gains)"


def with_communication(
    result: SimulationResult, run: Run, sol: Solution, graph: Any
) -> SimulationResult:
    """The result with the broadcasts of a sampled run of a distributed law
    (:func:`~nashseek.edge.communication.communication_fields`; per member for a batch,
    whose ``stats`` then hold :data:`MEMBER_STATS` as arrays of shape ``(B,)``)."""
    period = run.sample_period
    if period is None:
        return result
    n_samples = count_periods(run.t0, run.t1, period)
    n_samples += int(run.t1 - (run.t0 + n_samples * period) > 1e-9 * period)
    members = [sol] if not result.is_batch else [
        jax.tree_util.tree_map(lambda a, b=b: a[b], sol) for b in range(len(result))
    ]  # fmt: skip
    fields = [
        communication_fields(run.loop, one, graph, run.t0, period, n_samples) for one in members
    ]
    if not fields[0]:
        return result
    if not result.is_batch:
        (one,) = fields
        _warn_coarse_quantum(run.loop.network, result)
        result.stats.update(one["stats"])
        return dataclasses.replace(
            result, broadcasts=one["broadcasts"], broadcast_times=one["broadcast_times"]
        )
    result.stats.update(
        {k: np.asarray([f["stats"][k] for f in fields]) for k in MEMBER_STATS},
        check_period=period,
    )
    return dataclasses.replace(
        result,
        broadcasts=np.stack([f["broadcasts"] for f in fields]),
        broadcast_times=[f["broadcast_times"] for f in fields],
    )


def _warn_coarse_quantum(part: Any, result: SimulationResult) -> None:
    """Warn where a network part's quantum exceeds twice every action of the run: each
    broadcast action then rounds to zero, and the neighbours heard nothing of them."""
    quantum = getattr(part, "quantum", None)
    if quantum is None or result.x is None or result.x.size == 0:
        return
    largest = float(np.max(np.abs(result.x)))
    if largest < 0.5 * float(quantum):
        warnings.warn(
            f"quantum = {float(quantum):g} is more than twice every action of the run "
            f"(max |x| = {largest:.3g}): each broadcast action rounds to 0, so the "
            "neighbours heard nothing of them; give a quantum below the actions' scale",
            NashseekWarning,
            stacklevel=4,
        )


def pack(sol: Solution, run: Run, graph: Any, stats: dict[str, Any]) -> SimulationResult:
    """The NumPy result of a solve (one run, or a batch with a member axis first)."""
    host: Any = jax.tree_util.tree_map(np.asarray, sol)  # NumPy leaves
    trajectories = run.save.trajectories
    keep = (lambda a: a) if trajectories else (lambda a: None)  # noqa: E731
    law = run.loop.law
    return SimulationResult(
        t=run.ts,
        x=keep(host.x),
        v=keep(host.v),
        u=keep(host.u),
        u_applied=keep(host.u_applied),
        w_hat=keep(host.w_hat),
        estimates=dict(host.estimates) if trajectories else {},
        law=law,
        game=run.loop.game,
        graph=graph,
        stats=stats,
        # the saved state at ts[-1] where a trajectory is kept, else the state at t1
        final_x=host.x[..., -1, :] if trajectories else host.final_state.x,
        final_v=host.v[..., -1, :] if trajectories else host.final_state.v,
        outcome=_item(host.result),
        t_final=_item(host.t_final),
        num_steps=_item(host.num_steps),
        x0=np.asarray(run.state0.x),
    )


#: Steps beyond any run (hours at the fastest): a horizon that needs more is named as the
#: cause of running out of steps, rather than stiffness.
HOPELESS_STEPS = 1e9


def _item(a: np.ndarray) -> Any:
    """A Python number for a single run, the array for a batch."""
    return a.item() if a.ndim == 0 else a


def raise_for_outcome(sol: Solution, run: Run) -> None:
    """Raise the typed error that a failed (unbatched) :class:`Solution` calls for.

    A solve that runs out of steps or fails is first checked for a right-hand
    side that is not finite near where it stopped (a cost whose gradient is
    NaN or infinite there): that is reported with the time and the player,
    rather than as stiffness.
    """
    outcome = Outcome(int(sol.result))
    if outcome == Outcome.SUCCESS:
        return
    loop, solver = run.loop, run.solver
    max_steps, t1, divergence_bound = run.max_steps, run.t1, run.divergence_bound
    t_end = float(sol.t_final)
    if run.sample_period is not None:
        raise SimulationDivergedError(
            f"the sampled-data run diverged at the sample t = {t_end:.6g}: the state became "
            f"non-finite or exceeded divergence_bound = {divergence_bound:g}. The sample "
            f"period {run.sample_period:g} may be too long for these gains (see "
            "nashseek.analysis.max_sample_period).",
            time=t_end,
        )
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
        reached = (t_end - run.t0) / (t1 - run.t0)
        if 0 < reached and max_steps / reached > HOPELESS_STEPS:  # a horizon beyond any run
            stiff = (
                f"At that pace the horizon t1 - t0 = {t1 - run.t0:g} needs about "
                f"{max_steps / reached:.2g} steps: shorten t1 (or raise max_steps)."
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
    f0 = _field_at(loop, state, jnp.asarray(t, dtype=jnp.float64))
    probes = [(state, f0)]
    if _all_finite(f0):
        for h in (1e-12, 1e-9, 1e-6, 1e-3):
            moved = jax.tree_util.tree_map(lambda y, dy, h=h: y + h * dy, state, f0)
            probes.append((moved, _field_at(loop, moved, jnp.asarray(t + h, dtype=jnp.float64))))
    for _, f in probes:
        if not _all_finite(f):
            return _describe_nonfinite(loop, f)
    return None


@eqx.filter_jit
def _field_at(loop: ClosedLoop, state: State, t: Any) -> State:
    """The loop's field at ``state`` (compiled once per loop structure, not per failure)."""
    return loop(t, state)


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
