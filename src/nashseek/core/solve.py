"""The pure core: integrate a closed loop, return a pytree of JAX arrays.

:func:`solve` sits between validated inputs and a result. It takes a
:class:`~nashseek.ClosedLoop` and an initial :class:`~nashseek.laws.State`
(from :meth:`~nashseek.ClosedLoop.initial_state`) and returns a
:class:`Solution`. It never raises inside a trace: a failed solve is
reported by :attr:`Solution.result`, and the caller decides what to do
(:func:`~nashseek.simulate` raises a typed error).

Every number is a traced leaf: gains, game parameters, graph weights, initial
states, ``t0``, ``t1``, the saved times, the tolerances and the divergence
bound. So one compiled program serves them all, and ``jax.vmap`` batches over
any of them::

    loop = ns.closed_loop(game, law)
    s0s = jax.vmap(loop.initial_state)(x0s)              # (B, n) initial actions
    sols = jax.vmap(ns.solve, in_axes=(None, 0, None))(loop, s0s, ts)
    sols.x.shape                                         # (B, T, n)
"""

from __future__ import annotations

from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import ArrayLike, Float

from .._validation import is_traced, renamed
from ..domain.topology import GraphOperator
from ..errors import InputError
from .closed_loop import ClosedLoop, LinearSplit
from .imex import IMEX
from .kinks import KINK_TOLERANCE, KinkController
from .loop import AbstractLoop
from .options import Save, progress_meter
from .sampled import solve_sampled
from .solution import Outcome, Solution, assemble, outcome, record
from .state import State

__all__ = ["Solution", "Outcome", "solve", "default_controller", "stiffness", "imex_obstacle"]


def default_controller(rtol: Any = 1e-8, atol: Any = 1e-10) -> diffrax.PIDController:
    """The default adaptive step-size controller, with tolerances as array leaves."""
    return diffrax.PIDController(rtol=_f64("rtol", rtol), atol=_f64("atol", atol))


@eqx.filter_jit
def stiffness(loop: ClosedLoop, state: State, t: Any = 0.0, iterations: int = 40) -> jax.Array:
    """An estimate of the spectral radius of the field's Jacobian at ``state``.

    Power iteration with Jacobian-vector products (no matrix is formed), from a
    fixed start; it sets the constant step of an explicit SDE solver.
    """
    y0, unravel = ravel_pytree(state)

    def flat(y):
        return ravel_pytree(loop(t, unravel(y)))[0]

    def step(_, q):
        w = jax.jvp(flat, (y0,), (q,))[1]
        return w / jnp.maximum(jnp.linalg.norm(w), 1e-300)

    q0 = jnp.cos(jnp.arange(y0.size, dtype=jnp.float64) * 1.3) + 0.5
    q = jax.lax.fori_loop(0, iterations, step, q0 / jnp.linalg.norm(q0))
    return jnp.linalg.norm(jax.jvp(flat, (y0,), (q,))[1])


def _f64(name: str, value: Any) -> Any:
    """A float64 array leaf; traced values pass through. NumPy scalars are the
    cheapest leaves to hand to a compiled call. (No other check: ``solve`` is
    the core, and ``simulate`` validates its arguments.)"""
    if isinstance(value, jax.Array):
        return value if value.dtype == jnp.float64 else value.astype(jnp.float64)
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be real numbers, got {value!r}") from None


@renamed(dt0="dt", progress_meter="progress")
def solve(
    loop: AbstractLoop,
    state0: State,
    ts: Float[ArrayLike, " T"],
    *,
    t0: Any = 0.0,
    t1: Any = None,
    solver: diffrax.AbstractSolver | None = None,
    controller: diffrax.AbstractStepSizeController | None = None,
    max_steps: int = 200_000,
    divergence_bound: Any = 1e8,
    coordinates: str = "state",
    progress: Any = None,
    dt: Any = None,
    rtol: Any = 1e-8,
    atol: Any = 1e-10,
    save: Any = "all",
    key: Any = None,
    sample_period: Any = None,
) -> Solution:
    """Integrate ``loop`` from ``state0`` and save at ``ts``.

    Pure and unvalidated: check inputs first (as :func:`~nashseek.simulate`
    does). ``jax.jit``- and ``jax.vmap``-able over every array leaf of
    ``loop`` and ``state0`` and over ``ts``, ``t0``, ``t1`` and
    ``divergence_bound``; only ``solver``, ``max_steps``, ``coordinates`` and
    the structure of the loop are static.

    Parameters
    ----------
    loop
        The closed loop (:func:`~nashseek.closed_loop`), or any
        :class:`~nashseek.core.loop.AbstractLoop`: a
        :class:`~nashseek.core.batched.BatchedLoop` of many members solved with shared
        steps gives every field of the :class:`Solution` a leading member axis.
    state0
        Initial state (:meth:`~nashseek.ClosedLoop.initial_state`).
    ts
        Times to save at, non-decreasing, within ``[t0, t1]``. This is not
        checked here (it cannot be, for traced times): times outside it make
        diffrax raise an ``EquinoxRuntimeError`` when the compiled call runs,
        for a whole vmapped batch at once. :func:`~nashseek.simulate` and
        :func:`~nashseek.simulate_batch` check them first.
    t0, t1
        Start and end of the integration; ``t1`` defaults to ``ts[-1]``.
    solver
        A diffrax solver (default :class:`diffrax.Tsit5`).
    controller
        A diffrax step-size controller; by default a PID controller with
        ``rtol`` and ``atol`` (:func:`default_controller`). For a loop with kinks (a
        clipping actuator) the default controller lands its steps on them and runs at
        ``rtol`` and ``atol`` times :data:`~nashseek.core.kinks.KINK_TOLERANCE`, so that
        the error stays within what was asked (see :mod:`nashseek.core.kinks`).
    max_steps
        Maximum number of solver steps.
    divergence_bound
        The solve stops with :attr:`Outcome.DIVERGED` as soon as a state entry
        is not finite or exceeds this in magnitude.
    coordinates
        ``"state"``, or ``"errors"`` to integrate the same dynamics in the
        paper's proof coordinates (see :meth:`~nashseek.ClosedLoop.to_errors`).
    progress
        True (a tqdm bar), False or None (none), or a diffrax progress meter.
        (Its old name ``progress_meter=`` works for one more release.)
    dt
        Initial step size; required with ``diffrax.ConstantStepSize()`` (and the
        constant step of a noisy loop), and chosen automatically by adaptive
        controllers when None. (Its old name ``dt0=`` works for one more release.)
    rtol, atol
        Tolerances of the default controller (ignored when ``controller`` is given).
    save
        ``"all"`` (or ``ns.Save(states=True)``) records the estimator states at
        ``ts``; ``"signals"`` (``ns.Save(states=False)``) only ``x``, ``v`` and the
        signals (``u``, ``y``, the consensus error ...), which is what a large network
        can afford; ``"plant"`` (``ns.Save(states=False, signals=False)``) ``x`` and
        ``v`` alone (``u``, ``u_applied`` and ``w_hat`` of the solution are None). (The
        core saves at every time of ``ts``: to keep only the final state, pass
        ``ts=[t1]``.)
    key
        A ``jax.random`` key for the Brownian path of a noisy measurement
        (``loop.brownian_dim() > 0``); required then, ignored otherwise. The
        same key gives the same path. A noisy loop is an SDE with additive
        noise: by default it runs the ShARK solver (strong order 1.5 for
        additive noise) with the constant step ``dt`` on a
        :class:`diffrax.VirtualBrownianTree`, so the path is the same Brownian
        motion whatever the step.
    sample_period
        Sampled-data control with this period (exact zero-order hold; see
        :mod:`nashseek.core.sampled`): no ODE solver runs, so ``solver``,
        ``controller``, ``rtol``, ``atol``, ``dt0``, ``coordinates`` and ``key`` do
        not apply and ``max_steps`` bounds the number of periods. A concrete number:
        it sets how many periods run.
    """
    ts_f64 = _f64("ts", ts)
    if ts_f64.ndim != 1 or ts_f64.shape[0] < 1:
        raise InputError(f"ts must be a non-empty 1-D array of times, got shape {ts_f64.shape}")
    save = _core_save(save)
    if sample_period is not None:
        return solve_sampled(
            loop, state0, ts_f64, sample_period=sample_period, t0=t0, t1=t1,
            divergence_bound=divergence_bound, save=save, max_periods=max_steps,
        )  # fmt: skip
    times = {
        "t0": _f64("t0", t0),
        "t1": ts_f64[-1] if t1 is None else _f64("t1", t1),
        "dt0": None if dt is None else _f64("dt", dt),
        "bound": _f64("divergence_bound", divergence_bound),
        "rtol": _f64("rtol", rtol),
        "atol": _f64("atol", atol),
    }
    stochastic = loop.brownian_dim() > 0
    if stochastic:
        if key is None or dt is None:
            raise InputError("a noisy loop needs key= and dt= (its constant step)")
        solver = _SHARK if solver is None else solver
        if controller is None:
            controller = _CONSTANT
    else:
        key = None
        solver = _TSIT5 if solver is None else solver
    if isinstance(solver, IMEX):
        solver = _imex_for(loop, solver, coordinates)
    meter = progress_meter(progress)
    return _solve(
        loop, state0, ts_f64, times, solver, controller, meter, max_steps, coordinates, save, key
    )


def _core_save(save: Any) -> str:
    """``"all"``, ``"signals"`` or ``"plant"`` from a :class:`~nashseek.Save` or a short
    name."""
    if isinstance(save, str) and save in ("all", "signals", "plant"):
        return save
    resolved = Save.of(save)
    if resolved.states is None or not resolved.trajectories:
        raise InputError(
            "save: the core saves at every time of ts, with the estimator states or without "
            "them: give 'all', 'signals', 'plant' or ns.Save(states=True or False), got "
            f"{save!r}"
        )
    return resolved.core


def imex_obstacle(loop: AbstractLoop, coordinates: str) -> str | None:
    """Why the :class:`~nashseek.IMEX` solver cannot run this loop, or None (shared by
    :func:`solve` and the automatic choice of :func:`~nashseek.simulate`)."""
    return loop.imex_obstacle(coordinates)


def _imex_for(loop: AbstractLoop, solver: IMEX, coordinates: str) -> IMEX:
    """The IMEX solver with the loop's stiff linear part, or InputError why it cannot run."""
    obstacle = loop.imex_obstacle(coordinates)
    if obstacle is not None:
        raise InputError(obstacle)
    assert isinstance(loop, ClosedLoop)  # (only a closed loop has no obstacle)
    if solver.split is None:
        try:
            split = loop.linear_split()
        except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError) as err:
            raise InputError(
                "the IMEX solver factors the graph with NumPy: inside jit or vmap, build "
                "its split first, solver=ns.IMEX(split=loop.linear_split())"
            ) from err
        if split is None:  # the part has a linear_factors that declined this game
            raise InputError(
                f"solver='imex': the {loop.law.kind} law has no stiff linear part here"
            )
        return eqx.tree_at(lambda sv: sv.split, solver, split, is_leaf=lambda v: v is None)
    if isinstance(solver.split, LinearSplit):
        _check_factored_graph(solver.split, loop)
    return solver


def _check_factored_graph(split: LinearSplit, loop: ClosedLoop) -> None:
    """Refuse a split factored for another graph than the loop's (where both are concrete):
    the solve would then not invert the loop's own consensus term."""
    mine, theirs = getattr(split.factors, "graph", None), loop.graph
    if not (isinstance(mine, GraphOperator) and isinstance(theirs, GraphOperator)):
        return
    pairs = [(getattr(mine, f), getattr(theirs, f)) for f in ("senders", "receivers", "weights")]
    if any(is_traced(a) or is_traced(b) for a, b in pairs):
        return  # inside jit or vmap: the caller built the split for this graph
    same = mine.n_players == theirs.n_players and all(
        np.shape(a) == np.shape(b) and np.array_equal(np.asarray(a), np.asarray(b))
        for a, b in pairs
    )
    if not same:
        raise InputError(
            "the IMEX split was factored for another graph than this loop's: build it from "
            "this loop, solver=ns.IMEX(split=loop.linear_split())"
        )


_TSIT5 = diffrax.Tsit5()
_SHARK = diffrax.ShARK()
_CONSTANT = diffrax.ConstantStepSize()


def _noise_term(loop, start, times, key, solver, errors):
    """The additive-noise term on a Brownian tree (the same path whatever the step)."""
    wanted = getattr(solver, "minimal_levy_area", diffrax.AbstractBrownianIncrement)
    levy = next(
        concrete
        for concrete in (
            diffrax.BrownianIncrement,
            diffrax.SpaceTimeLevyArea,
            diffrax.SpaceTimeTimeLevyArea,
        )  # fmt: skip
        if issubclass(concrete, wanted)
    )
    brownian = diffrax.VirtualBrownianTree(
        times["t0"], times["t1"], tol=times["dt0"] / 4, shape=(loop.brownian_dim(),),
        key=key, levy_area=levy,
    )  # fmt: skip
    m = loop.brownian_dim()

    def g_dw(t, dw):
        if errors:  # G is linear in dW, and so is the change of coordinates
            g = loop.to_errors(loop.diffusion(t, loop.from_errors(start), dw))
        else:
            g = loop.diffusion(t, start, dw)
        return ravel_pytree(g)[0]

    def matrix(t, y, args):
        # the additive noise's G (the loop reads the measurement with coefficients
        # that do not depend on the state, so G is taken at the start state; the
        # solvers for additive noise check that it does not depend on y)
        return jax.jacfwd(lambda dw: g_dw(t, dw))(jnp.zeros(m, dtype=jnp.float64))

    return diffrax.ControlTerm(matrix, brownian)


def _controller(loop, solver, controller, times, surface):
    """The step-size controller: the default PID one where none is given (with the loop's
    error norm), landing on the loop's kinks where it has some (``surface`` is not None),
    and shortened to land on every switch of the graph."""
    if controller is None:
        # the IMEX steps are long and few: a PI controller rejects fewer of them
        # (measured on the Cournot networks of docs/performance.md)
        gains = {"pcoeff": 0.3, "icoeff": 0.4} if isinstance(solver, IMEX) else {}
        norm = loop.error_norm()
        if norm is not None:
            gains["norm"] = norm
        scale = 1.0 if surface is None else KINK_TOLERANCE
        controller = diffrax.PIDController(
            rtol=scale * times["rtol"], atol=scale * times["atol"], **gains
        )
        if surface is not None:
            controller = KinkController(controller, surface)
    jumps = loop.jump_times()
    if jumps is not None:
        if isinstance(controller, diffrax.ConstantStepSize):
            # a noisy loop's constant step, shortened to land on every switch: an
            # adaptive controller that accepts every step, capped at dt0
            controller = diffrax.PIDController(
                rtol=1e30, atol=1e30, dtmax=times["dt0"], factormax=1e30
            )
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jumps)
    return controller


def _terms(loop, start, solver, times, key, errors):
    """The diffrax terms, the initial value and the map back to named states."""
    field = loop.error_field if errors else loop
    if isinstance(solver, IMEX):
        # the IMEX solver works on the named states, where its split acts; it is for
        # large states, on which per-leaf work is negligible
        y0, unravel = start, (lambda state: state)
        terms = diffrax.ODETerm(field)
    else:
        # integrate one flat vector (a row per member of a batch): the solver's per-leaf
        # work then runs once, not once per named state (about twice as fast)
        y0, unravel = loop.ravel(start)

        def flat_field(t, y, args):
            return loop.ravel(field(t, unravel(y), args))[0]

        terms = diffrax.ODETerm(flat_field)
    if key is not None:
        terms = diffrax.MultiTerm(terms, _noise_term(loop, start, times, key, solver, errors))
    return terms, y0, unravel


def _bind_split(loop, solver):
    """The IMEX solver acting with this loop's gains and graph (the split's own loop may be
    an unbatched copy); the factors keep the eigenvectors they were built with."""
    if not (isinstance(solver, IMEX) and isinstance(solver.split, LinearSplit)):
        return solver
    split = eqx.tree_at(lambda sp: sp.loop, solver.split, loop)
    if isinstance(loop.graph, GraphOperator) and hasattr(split.factors, "graph"):
        split = eqx.tree_at(lambda sp: sp.factors.graph, split, loop.graph)
    return eqx.tree_at(lambda sv: sv.split, solver, split)


@eqx.filter_jit
def _solve(loop, state0, ts, times, solver, controller, meter, max_steps, coordinates, save, key):
    errors = coordinates == "errors"
    start = loop.to_errors(state0) if errors else state0
    back = loop.from_errors if errors else (lambda state: state)
    solver = _bind_split(loop, solver)
    terms, y0, unravel = _terms(loop, start, solver, times, key, errors)
    bound = times["bound"]
    surface = None
    if key is None and loop.kinks(times["t0"], state0) is not None:

        def surface(t, y):
            return loop.kinks(t, back(unravel(y)))

    controller = _controller(loop, solver, controller, times, surface)

    @eqx.filter_jit  # diffrax calls it in several places: trace it once
    def saved(t, y, args):
        state = back(unravel(y))
        out = record(loop, t, state, save)
        out["alive"] = loop.alive(state, bound).astype(jnp.float64)
        return out

    def diverging(t, y, args, **kwargs):
        return ~jnp.any(loop.alive(y, args))

    sol = diffrax.diffeqsolve(
        terms,
        solver,
        times["t0"],
        times["t1"],
        times["dt0"],
        y0,
        args=bound,
        saveat=diffrax.SaveAt(
            subs=[diffrax.SubSaveAt(ts=ts, fn=saved), diffrax.SubSaveAt(t1=True)]
        ),
        stepsize_controller=controller,
        event=diffrax.Event(diverging),
        max_steps=max_steps,
        throw=False,
        progress_meter=meter,
        # nothing differentiates a solve in reverse mode: a plain while loop, which traces
        # and compiles faster than the checkpointed one, takes the same steps (and jvp and
        # jacfwd still differentiate it)
        adjoint=diffrax.ForwardMode(),
    )
    out, y_final = sol.ys
    final_state = back(unravel(jax.tree_util.tree_map(lambda leaf: leaf[0], y_final)))
    alive = out.pop("alive")
    t_end = sol.ts[1][0]
    stats = sol.stats
    return assemble(
        loop,
        ts,
        out,
        final_state,
        outcome(sol.result, loop.alive(final_state, bound)),
        loop.reached(t_end, alive, ts),
        (stats["num_steps"], stats["num_accepted_steps"], stats["num_rejected_steps"]),
        sol.result,
    )
