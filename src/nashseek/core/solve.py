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

import enum
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, ArrayLike, Float, Int

from .._validation import check_choice, is_traced
from ..domain.topology import GraphOperator
from ..errors import InputError
from ..laws._base import AbstractLinearGradientInformation
from .closed_loop import ClosedLoop, LinearSplit
from .imex import IMEX
from .state import State

__all__ = ["Solution", "Outcome", "solve", "default_controller", "stiffness", "imex_obstacle"]


class Outcome(enum.IntEnum):
    """How a solve ended (the value of :attr:`Solution.result`)."""

    #: reached ``t1``
    SUCCESS = 0
    #: the state became non-finite or exceeded the divergence bound
    DIVERGED = 1
    #: the solver used all ``max_steps`` steps
    MAX_STEPS = 2
    #: another solver failure (e.g. an implicit solver's Newton iteration)
    FAILED = 3


class Solution(eqx.Module):
    """The result of :func:`solve`: JAX arrays only (batched under ``vmap``).

    Attributes
    ----------
    ts : (T,)
        The saved times.
    x, v : (T, n)
        Actions and velocities at ``ts``.
    estimates : dict of arrays
        The law's estimator states by name (``xbar``, ``vbar``, ``xhat``, ``z``
        of shape ``(T, N, n)``) and its recorded signals (``y``).
    u, u_applied : (T, n)
        The commanded input and the input the plant received.
    w_hat : (T, n)
        The velocity estimate the law fed back.
    result : int array
        An :class:`Outcome` code. Saved values after a failure are not finite.
    t_final : scalar
        The time the solve reached (``t1`` on success).
    final_state : State
        The state at ``t_final``.
    num_steps, num_accepted_steps, num_rejected_steps : int arrays
        Solver statistics.
    solver_result : diffrax.RESULTS
        diffrax's own result, for its message.
    """

    ts: Float[Array, " T"]
    x: Float[Array, "T n"]
    v: Float[Array, "T n"]
    estimates: dict[str, Float[Array, "T ..."]]
    u: Float[Array, "T n"]
    u_applied: Float[Array, "T n"]
    w_hat: Float[Array, "T n"]
    result: Int[Array, ""]
    t_final: Float[Array, ""]
    final_state: State
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]
    solver_result: Any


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


def solve(
    loop: ClosedLoop,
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
    progress_meter: diffrax.AbstractProgressMeter | None = None,
    dt0: Any = None,
    rtol: Any = 1e-8,
    atol: Any = 1e-10,
    save: str = "all",
    key: Any = None,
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
        The closed loop (:func:`~nashseek.closed_loop`).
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
        ``rtol`` and ``atol`` (:func:`default_controller`).
    max_steps
        Maximum number of solver steps.
    divergence_bound
        The solve stops with :attr:`Outcome.DIVERGED` as soon as a state entry
        is not finite or exceeds this in magnitude.
    coordinates
        ``"state"``, or ``"errors"`` to integrate the same dynamics in the
        paper's proof coordinates (see :meth:`~nashseek.ClosedLoop.to_errors`).
    progress_meter
        A diffrax progress meter (default none).
    dt0
        Initial step size; required with ``diffrax.ConstantStepSize()``, and
        chosen automatically by adaptive controllers when None.
    rtol, atol
        Tolerances of the default controller (ignored when ``controller`` is given).
    save
        ``"all"`` records the estimator states at ``ts``; ``"signals"`` only
        ``x``, ``v`` and the signals (``u``, ``y``, the consensus error ...),
        which is what a large network can afford.
    key
        A ``jax.random`` key for the Brownian path of a noisy measurement
        (``loop.brownian_dim() > 0``); required then, ignored otherwise. The
        same key gives the same path. A noisy loop is an SDE with additive
        noise: by default it runs the ShARK solver (strong order 1.5 for
        additive noise) with the constant step ``dt0`` on a
        :class:`diffrax.VirtualBrownianTree`, so the path is the same Brownian
        motion whatever the step.
    """
    ts_f64 = _f64("ts", ts)
    if ts_f64.ndim != 1 or ts_f64.shape[0] < 1:
        raise InputError(f"ts must be a non-empty 1-D array of times, got shape {ts_f64.shape}")
    times = {
        "t0": _f64("t0", t0),
        "t1": ts_f64[-1] if t1 is None else _f64("t1", t1),
        "dt0": None if dt0 is None else _f64("dt0", dt0),
        "bound": _f64("divergence_bound", divergence_bound),
        "rtol": _f64("rtol", rtol),
        "atol": _f64("atol", atol),
    }
    stochastic = loop.brownian_dim() > 0
    if stochastic:
        if key is None or dt0 is None:
            raise InputError("a noisy loop needs key= and dt0= (its constant step)")
        solver = _SHARK if solver is None else solver
        if controller is None:
            controller = _CONSTANT
    else:
        key = None
        solver = _TSIT5 if solver is None else solver
    if isinstance(solver, IMEX):
        obstacle = imex_obstacle(loop, coordinates)
        if obstacle is not None:
            raise InputError(obstacle)
        if solver.split is None:
            try:
                split = loop.linear_split()
            except (
                jax.errors.ConcretizationTypeError,
                jax.errors.TracerArrayConversionError,
            ) as err:
                raise InputError(
                    "the IMEX solver factors the graph with NumPy: inside jit or vmap, build "
                    "its split first, solver=ns.IMEX(split=loop.linear_split())"
                ) from err
            if split is None:  # the part has a linear_factors that declined this game
                raise InputError(
                    f"solver='imex': the {loop.law.kind} law has no stiff linear part here"
                )
            solver = eqx.tree_at(lambda sv: sv.split, solver, split, is_leaf=lambda v: v is None)
        elif isinstance(solver.split, LinearSplit):
            _check_factored_graph(solver.split, loop)
    meter = _NO_METER if progress_meter is None else progress_meter
    save = check_choice("save", save, ("all", "signals"))
    return _solve(
        loop, state0, ts_f64, times, solver, controller, meter, max_steps, coordinates, save, key
    )


def imex_obstacle(loop: ClosedLoop, coordinates: str) -> str | None:
    """Why the :class:`~nashseek.IMEX` solver cannot run this loop, or None (shared by
    :func:`solve` and the automatic choice of :func:`~nashseek.simulate`)."""
    if coordinates != "state":
        return "solver='imex' integrates in state coordinates: use coordinates='state'"
    if loop.brownian_dim() > 0:
        return (
            "solver='imex' is for deterministic runs; a noisy run needs an SDE solver "
            "(default ShARK)"
        )
    if not isinstance(loop.graph, GraphOperator) or not _has_split(loop):
        return (
            f"solver='imex' needs a law with a stiff linear part on a fixed graph (the "
            f"consensus of the distributed laws); the {loop.law.kind} law "
            + ("on a switching schedule " if loop.graph is not None else "")
            + "has none: use solver='tsit5' or an implicit solver such as 'kvaerno5'"
        )
    return None


def _has_split(loop: ClosedLoop) -> bool:
    """Whether the gradient part has a stiff linear part (the ability class says so)."""
    return isinstance(loop.law.gradient_info, AbstractLinearGradientInformation)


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


def _diverging(t, y, args, **kwargs):
    leaves = jax.tree_util.tree_leaves(y)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in leaves]))
    biggest = jnp.max(jnp.stack([jnp.max(jnp.abs(leaf), initial=0.0) for leaf in leaves]))
    return jnp.logical_or(~finite, biggest > args)


_TSIT5 = diffrax.Tsit5()
_SHARK = diffrax.ShARK()
_CONSTANT = diffrax.ConstantStepSize()
_NO_METER = diffrax.NoProgressMeter()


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


@eqx.filter_jit
def _solve(loop, state0, ts, times, solver, controller, meter, max_steps, coordinates, save, key):
    if controller is None:
        # the IMEX steps are long and few: a PI controller rejects fewer of them
        # (measured on the Cournot networks of docs/performance.md)
        gains = {"pcoeff": 0.3, "icoeff": 0.4} if isinstance(solver, IMEX) else {}
        controller = diffrax.PIDController(rtol=times["rtol"], atol=times["atol"], **gains)
    jumps = loop.jump_times()
    if jumps is not None:
        if isinstance(controller, diffrax.ConstantStepSize):
            # a noisy loop's constant step, shortened to land on every switch: an
            # adaptive controller that accepts every step, capped at dt0
            controller = diffrax.PIDController(
                rtol=1e30, atol=1e30, dtmax=times["dt0"], factormax=1e30
            )
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jumps)
    errors = coordinates == "errors"
    if errors:  # integrate T F(T⁻¹ e) from T s0, then map back
        field, start = loop.error_field, loop.to_errors(state0)
    else:
        field, start = loop, state0
    back = loop.from_errors if errors else (lambda state: state)
    if isinstance(solver, IMEX):
        # the IMEX solver works on the named states, where its split acts; it is for
        # large states, on which per-leaf work is negligible
        y0, unravel = start, (lambda state: state)
        terms = diffrax.ODETerm(field)
        if isinstance(solver.split, LinearSplit):
            # act with this loop's gains and graph (the split's own loop may be an
            # unbatched copy); the factors keep the eigenvectors they were built with
            split = eqx.tree_at(lambda sp: sp.loop, solver.split, loop)
            if isinstance(loop.graph, GraphOperator) and hasattr(split.factors, "graph"):
                split = eqx.tree_at(lambda sp: sp.factors.graph, split, loop.graph)
            solver = eqx.tree_at(lambda sv: sv.split, solver, split)
    else:
        # integrate one flat vector: the solver's per-leaf work then runs once, not
        # once per named state (about twice as fast; the error norm is the same)
        y0, unravel = ravel_pytree(start)

        def flat_field(t, y, args):
            return ravel_pytree(field(t, unravel(y), args))[0]

        terms = diffrax.ODETerm(flat_field)
    if key is not None:
        terms = diffrax.MultiTerm(terms, _noise_term(loop, start, times, key, solver, errors))

    def record(t, y, args):
        """What is kept at each saved time: the plant, the signals and (save="all")
        the estimator states; never more than asked, so large networks need not
        hold their estimate matrices."""
        state = back(unravel(y))
        out = {"x": state.x, "v": state.v, "signals": loop.signals(t, state)}
        if save == "all":
            out["states"] = {**state.gradient, **state.velocity}
        return out

    sol = diffrax.diffeqsolve(
        terms,
        solver,
        times["t0"],
        times["t1"],
        times["dt0"],
        y0,
        args=times["bound"],
        saveat=diffrax.SaveAt(
            subs=[diffrax.SubSaveAt(ts=ts, fn=record), diffrax.SubSaveAt(t1=True)]
        ),
        stepsize_controller=controller,
        event=diffrax.Event(_diverging),
        max_steps=max_steps,
        throw=False,
        progress_meter=meter,
    )
    saved, y_final = sol.ys
    final_state = back(unravel(jax.tree_util.tree_map(lambda leaf: leaf[0], y_final)))
    signals = saved["signals"]
    estimates = dict(saved.get("states", {}))
    estimates.update({k: v for k, v in signals.items() if k not in ("u", "u_applied", "w_hat")})
    r = sol.result
    code = jnp.where(
        r == diffrax.RESULTS.successful,
        Outcome.SUCCESS,
        jnp.where(
            r == diffrax.RESULTS.event_occurred,
            Outcome.DIVERGED,
            jnp.where(r == diffrax.RESULTS.max_steps_reached, Outcome.MAX_STEPS, Outcome.FAILED),
        ),
    )
    return Solution(
        ts=ts,
        x=saved["x"],
        v=saved["v"],
        estimates=estimates,
        u=signals["u"],
        u_applied=signals["u_applied"],
        w_hat=signals["w_hat"],
        result=code.astype(jnp.int32),
        t_final=sol.ts[1][0],
        final_state=final_state,
        num_steps=sol.stats["num_steps"],
        num_accepted_steps=sol.stats["num_accepted_steps"],
        num_rejected_steps=sol.stats["num_rejected_steps"],
        solver_result=r,
    )
