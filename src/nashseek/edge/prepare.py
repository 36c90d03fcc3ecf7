"""One preparation step for every entry point: validate the options and build the run.

:func:`prepare` checks every argument of a run once and builds what :func:`~nashseek.solve`
needs: the closed loop, its initial state, the saved times, the solver and its options, the
noise key and step. :func:`~nashseek.simulate`, :func:`~nashseek.simulate_batch` and the TOML
planner all call it, so the defaults and the checks live here and nowhere else.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, cast

import diffrax
import jax
import numpy as np

from .._validation import MAX_SEED, as_key, check_choice, check_int, check_real, check_times
from ..core._auto_gains import slow_or_unstable
from ..core.closed_loop import ClosedLoop, closed_loop
from ..core.imex import IMEX
from ..core.options import Save, progress_meter
from ..core.sampled import count_periods
from ..core.solve import stiffness
from ..core.state import State
from ..errors import InputError, NashseekWarning
from ..laws._base import AbstractLinearGradientInformation
from ..models.measurement import MeasurementNoise
from ..models.plant import is_double_integrator
from .communication import check_delay, check_period, network_part

__all__ = [
    "Run",
    "prepare",
    "SOLVERS",
    "resolve_solver",
    "choose_solver",
    "as_key",
    "noise_measurement",
    "noise_stats",
    "noise_options",
    "DEFAULTS",
    "MAX_SEED",
]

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

#: The defaults of every entry point (simulate, simulate_batch, the TOML experiments).
DEFAULTS: dict[str, Any] = {
    "rtol": 1e-8,
    "atol": 1e-10,
    "max_steps": 200_000,
    "divergence_bound": 1e8,
    "coordinates": "state",
}

#: ``solver=None`` picks the structured IMEX solver when an explicit one would need
#: more steps than this (the consensus term's stiffness over the horizon) ...
AUTO_IMEX_STEPS = 20_000
#: ... on a network of at least this many players (below it explicit steps are cheap)
AUTO_IMEX_PLAYERS = 20

#: The largest seed: seeds are int64 end to end (``jax.random.key`` of the same seed,
#: alone and in a batch).


@dataclass(frozen=True, eq=False)
class Run:
    """A validated run: the loop, its initial state, the saved times and how to solve.

    ``save`` is resolved (its ``states`` decided); ``solver`` is None for sampled data.
    """

    loop: ClosedLoop
    state0: State
    ts: np.ndarray
    t0: float
    t1: float
    solver: Any
    solver_choice: str
    rtol: float
    atol: float
    max_steps: int
    divergence_bound: float
    coordinates: str
    dt: float | None
    key: Any
    sample_period: float | None
    save: Save
    meter: Any
    init: dict[str, Any] | None = None
    period_source: str | None = None

    @property
    def noisy(self) -> bool:
        return self.loop.brownian_dim() > 0

    def solve_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`~nashseek.solve` (but the loop, the state and
        the saved times)."""
        common = {
            "t0": self.t0,
            "t1": self.t1,
            "max_steps": self.max_steps,
            "divergence_bound": self.divergence_bound,
            "save": self.save.core,
        }
        if self.sample_period is not None:
            return {**common, "sample_period": self.sample_period}
        return {
            **common,
            "solver": self.solver,
            "rtol": self.rtol,
            "atol": self.atol,
            "coordinates": self.coordinates,
            "progress": self.meter,
            "key": self.key,
            "dt": self.dt,
        }

    def stats(self, steps: tuple[Any, Any, Any], wall: float) -> dict[str, Any]:
        """What a result records about how it ran."""
        num, accepted, rejected = (np.asarray(s).tolist() for s in steps)
        if self.sample_period is not None:
            return {
                "solver": "sampled-data (zero-order hold)",
                "sample_period": self.sample_period,
                **({} if self.period_source is None else {"period_source": self.period_source}),
                "num_steps": num,
                "num_accepted_steps": num,
                "num_rejected_steps": 0,
                "save": self.save.name,
                "wall_time_s": wall,
                **self.plant_stats(),
            }
        return {
            "solver": type(self.solver).__name__,
            "solver_choice": self.solver_choice,
            "coordinates": self.coordinates,
            "save": self.save.name,
            **({} if self.noisy else {"rtol": self.rtol, "atol": self.atol}),
            "num_steps": num,
            "num_accepted_steps": accepted,
            "num_rejected_steps": rejected,
            "wall_time_s": wall,
            **noise_stats(self.loop, self.dt),
            **self.plant_stats(),
        }

    def plant_stats(self) -> dict[str, Any]:
        """The players' plants by name, where they are not all the paper's double integrators."""
        plant = self.loop.plant
        if is_double_integrator(plant):
            return {}
        return {"plants": list(plant.player_kinds(self.loop.game.n_players))}


def _warn_slow_or_unstable(loop: ClosedLoop, law: Any, members: int) -> None:
    """Warn where gains given as numbers make the loop unstable at its rest point, or much
    slower than the part's baseline (:func:`nashseek.core._auto_gains.slow_or_unstable`):
    for one run (a batch varies them), and not for gains left to "auto" (which warns as it
    chooses)."""
    if members != 1 or law.gradient_info.auto_gains():
        return
    reason = slow_or_unstable(loop)
    if reason is not None:
        warnings.warn(reason, NashseekWarning, stacklevel=4)


def prepare(
    game: Any,
    law: Any,
    x0: Any,
    t1: Any,
    *,
    graph: Any = None,
    v0: Any = None,
    ts: Any = None,
    init: Any = None,
    t0: Any = 0.0,
    n_points: Any = 1001,
    solver: Any = None,
    rtol: Any = DEFAULTS["rtol"],
    atol: Any = DEFAULTS["atol"],
    max_steps: Any = DEFAULTS["max_steps"],
    divergence_bound: Any = DEFAULTS["divergence_bound"],
    coordinates: Any = DEFAULTS["coordinates"],
    progress: Any = False,
    measurement: Any = None,
    actuator: Any = None,
    save: Any = None,
    sample_period: Any = None,
    noise: Any = None,
    key: Any = 0,
    dt: Any = None,
    trigger: Any = None,
    delay: Any = None,
    loss: Any = None,
    quantum: Any = None,
    network: Any = None,
    members: int = 1,
    auto_imex: bool = True,
    plants: Any = None,
) -> Run:
    """Check every option of a run and build it (see :func:`~nashseek.simulate` for each).

    ``members`` is the number of runs that will share these options (a batch): the
    automatic save counts their estimator states together; ``auto_imex=False`` keeps the
    automatic solver choice explicit (a batch does not run the IMEX solver).
    """
    t0, t1, ts_np = check_times(t0, t1, ts, n_points)
    part = network_part(
        law, graph, network=network, trigger=trigger, delay=delay, loss=loss,
        quantum=quantum, key=key,
    )  # fmt: skip
    loop = closed_loop(
        game,
        law,
        graph,
        measurement=noise_measurement(noise, measurement),
        actuator=actuator,
        horizon=t1,
        network=part,
        plants=plants,
    )
    _warn_slow_or_unstable(loop, law, members)
    sampled_by = _sampled_by(sample_period, trigger, delay, loss, quantum, network)
    sample_period, period_source = check_period(loop, sample_period)
    check_delay(part, sample_period, t0, t1)
    s0 = loop.initial_state(x0, v0, init)
    _check_frozen_velocity(loop, s0)
    _check_switches(loop, graph, max_steps)
    max_steps = check_int("max_steps", max_steps, minimum=1)
    divergence_bound = check_real("divergence_bound", divergence_bound, positive=True)
    coordinates = check_choice("coordinates", coordinates, ("state", "errors"))
    rtol, atol = check_real("rtol", rtol, positive=True), check_real("atol", atol, positive=True)
    meter = progress_meter(progress)
    solver_obj, reason = _solver(
        loop, solver, loop.brownian_dim() > 0, sample_period, t0, t1, coordinates, auto_imex
    )
    period = None
    if sample_period is not None:
        name = _period_name(sampled_by, period_source)
        period = _check_sampled(loop, s0, sample_period, t0, t1, max_steps, name)
    key_arr, dt = noise_options(loop, s0, key, dt, t0, t1, max_steps, period, sampled_by)
    estimate_size = (
        sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(s0._replace(network={})))
        - 2 * game.n
    )
    resolved = Save.of(save).resolve(members * estimate_size * ts_np.size)
    return Run(
        loop, s0, ts_np, t0, t1, solver_obj, reason, rtol, atol, max_steps, divergence_bound,
        coordinates, dt, key_arr, period, resolved, meter, _init_arrays(s0, init),
        period_source,
    )  # fmt: skip


def _init_arrays(s0: State, init: Any) -> dict[str, Any] | None:
    """The validated ``init`` (as ``s0`` holds it), for members built from the same run."""
    if not init:
        return None
    named = {**s0.gradient, **s0.velocity}
    return {k: named[k] for k in init}


# -- solvers -----------------------------------------------------------------------------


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


def _solver(loop, solver, noisy, sample_period, t0, t1, coordinates, auto_imex=True):
    """The solver a run uses and why: checked, chosen where asked (``None``/``"auto"``)."""
    if noisy:
        if solver is not None and not isinstance(solver, diffrax.AbstractSolver):
            raise InputError(
                f"a noisy run needs a diffrax SDE solver instance (default ShARK), got {solver!r}"
            )
        return (diffrax.ShARK() if solver is None else solver), "as given"
    resolved = resolve_solver(solver)
    reason = "as given"
    if (solver is None or solver == "auto") and sample_period is None and auto_imex:
        resolved, reason = choose_solver(loop, t0, t1, coordinates)
    if isinstance(resolved, IMEX):
        obstacle = loop.imex_obstacle(coordinates)
        if obstacle is not None:
            raise InputError(obstacle)
    return resolved, reason


def choose_solver(loop: ClosedLoop, t0: float, t1: float, coordinates: str) -> tuple[Any, str]:
    """The solver ``solver=None`` (``"auto"``) runs, and why.

    The structured :class:`~nashseek.IMEX` solver where the law has a stiff
    linear part on a fixed graph (the consensus of the distributed laws), the
    loop is a deterministic ODE in state coordinates, the network has at least
    :data:`AUTO_IMEX_PLAYERS` players, and an explicit solver would need more
    than :data:`AUTO_IMEX_STEPS` steps: about ``ρ (t1 - t0) / 3.5`` with ``ρ`` the part's
    ``stiffness`` (consensus: ``k λ_max(L ⊗ I + A_0) <= k (2 d_max + a_max)``). Else Tsit5.
    The reason says which tolerance the IMEX steps depend on.
    """
    part = loop.law.gradient_info
    if loop.imex_obstacle(coordinates) is not None or not isinstance(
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
                        f"{rho:.3g}, {steps:.2g} explicit steps), {players} players; its "
                        "steps follow the accuracy asked for (rtol=1e-4 takes about a "
                        "twentieth of the steps of the default 1e-8)")  # fmt: skip
    limits = f"{players} players; IMEX from {AUTO_IMEX_STEPS} steps on {AUTO_IMEX_PLAYERS} players"
    return diffrax.Tsit5(), f"explicit (Tsit5): about {steps:.2g} explicit steps ({limits})"


def _check_frozen_velocity(loop: ClosedLoop, s0: State) -> None:
    """Refuse initial velocities of players whose plant has none (a first-order player),
    and models that are not valid at the initial positions."""
    check_frozen_velocities(loop, np.asarray(s0.x)[None], np.asarray(s0.v)[None], "v0")
    check_models_at(loop, np.asarray(s0.x))


def check_models_at(loop: ClosedLoop, x0: Any) -> None:
    """Refuse a plant's model, or the controller's model of an input map, that is not valid
    at the initial positions ``x0`` (a mass matrix that is not positive definite, a model of
    another dimension); each message names the player."""
    loop.plant.check_at(x0, "plants")
    loop.law.input_map.check_at(x0)


def check_frozen_velocities(loop: ClosedLoop, xs: Any, vs: Any, name: str) -> None:
    """Refuse, in any of the ``(B, n)`` initial states, a velocity of a player whose plant
    has none (a first-order player); ``name`` is the argument (``v0``, ``v0s``)."""
    xs, vs = np.asarray(xs, dtype=float), np.asarray(vs, dtype=float)
    for member in np.flatnonzero(np.any(vs != 0, axis=1)):  # (members at rest pass)
        frozen = np.asarray(loop.plant.frozen_velocity(xs[member], vs[member]), dtype=bool)
        moving = np.flatnonzero(frozen & (vs[member] != 0))
        if moving.size:
            break
    else:
        return
    owner = np.asarray(loop.game.owner)
    players = sorted({int(owner[c]) for c in moving})
    where = name if name == "v0" else f"{name}[{member}]"
    raise InputError(
        f"{where}: the plants of player(s) {players} have no velocity (coordinates "
        f"{moving.tolist()}: first-order players, x' = u); their entries must be 0"
    )


def _check_switches(loop: ClosedLoop, graph: Any, max_steps: Any) -> None:
    """Refuse a schedule whose switches alone take more steps than ``max_steps`` (the
    solver steps to each switch and restarts after it: two steps at least)."""
    jumps = loop.jump_times()
    count = 0 if jumps is None else int(np.size(jumps))
    if 2 * count > check_int("max_steps", max_steps, minimum=1):
        raise InputError(
            f"graph: the schedule switches {count} times before t1, and the solver takes two "
            f"steps at least per switch, more than max_steps = {max_steps}: lengthen the "
            "dwell times, shorten t1 or raise max_steps"
        )


def _sampled_by(sample_period: Any, *communication: Any) -> str:
    """What makes a run sampled, for the messages that refuse a combination with it."""
    if sample_period is not None:
        return "sample_period"
    names = ("trigger", "delay", "loss", "quantum", "network")
    given = ", ".join(f"{k}=" for k, v in zip(names, communication, strict=True) if v is not None)
    return f"{given} (communication runs in sampled data)"


def _period_name(sampled_by: str, period_source: Any) -> str:
    if sampled_by == "sample_period":
        return "sample_period"
    return f"the check period of {sampled_by.split(' (')[0]} ({period_source})"


def _check_sampled(loop, s0, sample_period, t0, t1, max_steps, name="sample_period") -> float:
    """The sample period, checked against the loop and the number of periods it runs;
    ``name`` is where the period came from (``sample_period``, or a trigger's check period)."""
    period = check_real(name, sample_period, positive=True)
    if jax.tree_util.tree_leaves(s0.measurement):
        raise InputError(
            f"{name} needs a memoryless measurement model: this one has a state "
            f"({sorted(s0.measurement)}) that sampled-data control does not advance"
        )
    if period > t1 - t0:
        raise InputError(
            f"{name} = {period:g} is longer than the horizon t1 - t0 = {t1 - t0:g}: "
            "no period would run"
        )
    periods = (t1 - t0) / period
    if not periods <= max_steps:
        raise InputError(
            f"{name} = {period:g} over t1 - t0 = {t1 - t0:g} runs "
            f"{count_periods(t0, t1, period) if np.isfinite(periods) else periods:.0f} periods, "
            f"more than max_steps = {max_steps}: lengthen the period or raise max_steps"
        )
    return period


# -- noise ----------------------------------------------------------------------------------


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


def noise_options(loop, s0, key, dt, t0, t1, max_steps, sample_period=None,
                  sampled_by="sample_period"):  # fmt: skip
    """The Brownian key and the constant step of a noisy loop (None, None otherwise);
    ``sampled_by`` names what made a sampled run sampled (for the message that refuses it)."""
    if loop.brownian_dim() == 0:
        if dt is not None:
            check_real("dt", dt, positive=True)
        return None, None
    if sample_period is not None:
        raise InputError(
            f"noise cannot be combined with {sampled_by}: white noise has no value at a "
            "sampling instant. Run the noisy loop in continuous time"
        )
    key_arr = as_key("key", key)
    why = ""
    if dt is None:
        rho = float(stiffness(loop, s0, t0))
        dt = min(0.005, 1.0 / rho) if np.isfinite(rho) and rho > 0 else 0.005
        why = _fastest_mode(loop, rho)
    dt = check_real("dt", dt, positive=True)
    if dt > t1 - t0:
        raise InputError(f"dt = {dt:g} must not exceed t1 - t0 = {t1 - t0:g}")
    if (t1 - t0) / dt > max_steps:
        raise InputError(
            f"the noisy run takes (t1 - t0)/dt = {(t1 - t0) / dt:.0f} constant steps, more "
            f"than max_steps = {max_steps}{why}: raise max_steps or dt"
        )
    return key_arr, dt


def _fastest_mode(loop: ClosedLoop, rho: float) -> str:
    """What sets the automatic step of a noisy run, in words (for the message)."""
    tau = getattr(loop.measurement, "tau", None)
    if loop.noise_kind == "coloured" and tau is not None and 1.0 / float(tau) >= 0.5 * rho:
        return (
            f" (the step dt = 1/ρ follows the coloured noise's correlation time tau = "
            f"{float(tau):g}: its state relaxes at rate 1/tau; a longer tau allows longer steps)"
        )
    return f" (the step dt = 1/ρ follows the loop's fastest mode, ρ ≈ {rho:.3g})"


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
