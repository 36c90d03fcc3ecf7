"""The ``robots`` study: five planar two-link arms seeking with position measurements alone.

The team of :func:`~nashseek.games.arm_formation` (five arms of different masses, three in
quick mode; their tips
level with their neighbours' at a reachable point), on a ring, runs the distributed filter
law (Y1)-(Y3) three ways:

- **double integrators**: the paper's idealisation, each joint ``q̈ = u``;
- **computed torque**: ``τ = M(q) u + C(q, ŵ) ŵ + G(q)``
  (:func:`~nashseek.computed_torque`);
- **passivity-based**: ``τ = G(q) + u`` (:func:`~nashseek.passivity_based`).

It starts elbow up, with unmeasured initial velocities that are not zero; every player's
estimate of the team's joints starts at the team's initial configuration (``z_i(0) = q(0)``,
a common start), and the filter at rest at the measured angles (``y(0) = 0``), so that the
first commands are not those of a team stretched at ``q = 0`` moving at ``k2 q(0)``. The
joints are revolute: ``q* + 2πk`` is the same configuration, and distances are taken with each
angle's difference wrapped into ``(-π, π]``. It shows:

- distance: ``‖q - q*‖`` over time, with each loop's spectral abscissa at ``q*``
  (:func:`~nashseek.analysis.spectral_abscissa`), and the largest torque over time;
- model error: the final distance when the controller's model has its masses scaled by
  ``s`` (``s = 1``: the exact model). With gravity a wrong model leaves an offset, since the
  laws have no integral action;
- noise: the mean distance that white noise on the measured joint angles keeps, against its
  RMS (:class:`~nashseek.MeasurementNoise`): each run starts at rest at ``q*``, and the
  distance is averaged over the second half of its horizon.

:func:`compute` returns the numbers, the figures and the table; :mod:`.studies` registers it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..analysis.linear import spectral_abscissa
from ..domain.equilibrium import nash_equilibrium
from ..domain.graph import Graph
from ..edge.simulate import simulate
from ..errors import NashseekError
from ..games import arm_formation
from ..laws.filter import distributed_filter_based
from ..laws.torque import computed_torque, passivity_based
from ..models.measurement import MeasurementNoise
from ..models.robots import TwoLinkArm
from ..plotting import new_axes, plot_distances, plot_sweep
from .report import table_number

__all__ = ["WAYS", "LAWS_OF_STUDY", "compute", "grid", "team"]

#: The three ways the study compares (one progress step each).
WAYS = ("double integrators", "computed torque", "passivity-based")
#: What :class:`~nashseek.experiments.studies.Study` counts: one step per way.
LAWS_OF_STUDY = WAYS

Progress = Callable[[str], None]

#: The filter's cut-off (rad/s) of the distributed filter law (Y1)-(Y3) that every way runs.
K2 = 40.0
#: The arms' link lengths (the game's forward kinematics uses the same).
LENGTHS = (1.0, 0.8)
#: The elbow-up start of every arm, and its unmeasured initial joint velocities.
START = (0.3, 1.2)
START_VELOCITY = (0.2, -0.2)


def grid(quick: bool) -> dict[str, Any]:
    """The horizon and the swept values (quick: shorter and coarser)."""
    if quick:
        return {"arms": 3, "t1": 10.0, "n_points": 41, "scales": [0.9, 1.0],
                "sigmas": [1e-3], "noise_t1": 1.0, "noise_dt": 2e-3, "seed": 0}  # fmt: skip
    return {"arms": 5, "t1": 40.0, "n_points": 401,
            "scales": [0.5, 0.8, 0.9, 0.95, 0.98, 0.99, 1.0, 1.01, 1.02, 1.05, 1.1, 1.25, 2.0],
            "sigmas": [1e-4, 1e-3, 1e-2], "noise_t1": 20.0, "noise_dt": 1e-3,
            "seed": 0}  # fmt: skip


def team(scale: float = 1.0, n_arms: int = 5) -> list[TwoLinkArm]:
    """The arms (masses scaled by ``scale``: a controller's model of them)."""
    l1, l2 = LENGTHS
    return [TwoLinkArm(m1=scale * (1.0 + 0.2 * k), m2=scale * (0.8 + 0.1 * k), l1=l1, l2=l2)
            for k in range(n_arms)]  # fmt: skip


def _ways(n_arms: int, model: list[TwoLinkArm] | None = None) -> dict[str, tuple[Any, Any]]:
    """Each way's law and plants, with the controller's ``model`` (by default the exact one,
    given as a model so that every run of the study with a model is one program)."""
    law = distributed_filter_based(k1=4.0, k2=K2, k3=200.0)
    arms = team(n_arms=n_arms)
    model = arms if model is None else model
    return {
        WAYS[0]: (law, None),
        WAYS[1]: (computed_torque(law, model=model), arms),
        WAYS[2]: (passivity_based(law, model=model), arms),
    }


def _setup(n_arms: int) -> dict[str, Any]:
    game = arm_formation(n_arms, lengths=LENGTHS)
    x0 = np.tile(START, n_arms)
    return {
        "game": game,
        "graph": Graph.ring(n_arms),
        "x0": x0,
        "n": n_arms,
        "v0": np.tile(START_VELOCITY, n_arms),
        "x_star": nash_equilibrium(game, x0=x0),
    }


def _run(s: dict[str, Any], law: Any, plants: Any, g: dict[str, Any], **options: Any) -> Any:
    if "ts" not in options:
        options["n_points"] = g["n_points"]
    return simulate(s["game"], law, s["x0"], g["t1"], graph=s["graph"], v0=s["v0"],
                    plants=plants, init=_init(s["x0"]), **options)  # fmt: skip


def _init(x0: np.ndarray) -> dict[str, np.ndarray]:
    """The estimators at rest at the start: every player's estimate of the team's joints at
    ``q(0)``, and the filter's state at ``k2 q(0)``, so that its velocity estimate
    ``y = k2 q - x̂`` starts at 0 (at ``x̂ = 0`` it would start at ``k2 q(0)``, 48 rad/s)."""
    return {"z": np.tile(x0, (len(x0) // 2, 1)), "xhat": K2 * np.asarray(x0)}


def wrapped_distance(q: Any, q_star: Any) -> np.ndarray:
    """``‖q - q*‖`` with each angle's difference wrapped into ``(-π, π]`` (revolute joints)."""
    d = np.angle(np.exp(1j * (np.asarray(q) - np.asarray(q_star))))
    return np.linalg.norm(d, axis=-1)


def _distance(s, g, progress) -> tuple[dict[str, Any], Any, Any]:
    """Distance and largest torque over time, and each loop's abscissa at ``q*``."""
    curves, torques, data = {}, {}, {}
    for name, (law, plants) in _ways(s["n"]).items():
        res = _run(s, law, plants, g, save="signals")
        d = wrapped_distance(res.x, s["x_star"])
        torque = res.u if plants is None else res.plant_input  # (the arm's input: u, or τ)
        peak = np.max(np.abs(np.asarray(torque)), axis=1)
        rate = spectral_abscissa(s["game"], law, s["graph"], x_star=s["x_star"], plants=plants)
        curves[name], torques[name] = (res.t, d), (res.t, peak)
        data[name] = {"final": float(d[-1]), "abscissa": float(rate),
                      "peak_input": float(np.max(peak))}  # fmt: skip
        progress(f"{name}: ‖q - q*‖ = {d[-1]:.2e} at t1, abscissa {rate:.3f}")
    fig, ax = new_axes()
    # (computed torque with the exact model moves almost as the idealisation: dashed on it)
    styles: dict[str, dict[str, Any]] = {WAYS[0]: {"lw": 3.0, "alpha": 0.5}, WAYS[1]: {"ls": "--"}}
    plot_distances(curves, ax, styles=styles,
                   title=f"{s['n']} two-link arms on a ring: distance to q*")  # fmt: skip
    fig_t, ax_t = new_axes()
    for name, (t, peak) in torques.items():
        ax_t.plot(t, peak, label=name)
    title = "The largest input of any joint (an arm's torque includes gravity)"
    ax_t.set(xlabel="time $t$", ylabel=r"$\max_i |\tau_i|$ (double integrators: $|u_i|$)",
             yscale="log", title=title)  # fmt: skip
    ax_t.legend()
    return data, fig, fig_t


def _model_error(s, g) -> tuple[dict[str, Any], Any]:
    """Final distance against the scale of the controller's masses."""
    runs: dict[str, list[float | None]] = {WAYS[1]: [], WAYS[2]: []}
    for scale in g["scales"]:
        ways = _ways(s["n"], model=team(scale, s["n"]))
        for name in runs:
            law, plants = ways[name]
            try:
                res = _run(s, law, plants, g, save="signals")  # (the distance run's program)
                runs[name].append(float(wrapped_distance(res.x, s["x_star"])[-1]))
            except NashseekError:
                runs[name].append(None)
    curves = {k: np.array([np.nan if v is None else v for v in r]) for k, r in runs.items()}
    fig, _ = plot_sweep(np.asarray(g["scales"]), curves, logx=False,
                        xlabel="the controller's masses, as a multiple of the arms'",
                        ylabel=rf"$\|q(t_1) - q^*\|$ at $t_1 = {g['t1']:g}$",
                        title="Model error (with gravity)")  # fmt: skip
    return {"scales": list(g["scales"]), "final": runs}, fig


def _noise(s, g) -> tuple[dict[str, Any], Any]:
    """The mean distance that noise on the measured angles keeps: each run starts at rest at
    ``q*`` (its estimators too) and is averaged over the second half of ``noise_t1``."""
    t1 = g["noise_t1"]
    tail = np.linspace(0.5 * t1, t1, 51)
    at_rest = {**s, "x0": s["x_star"], "v0": np.zeros_like(s["x_star"])}
    runs: dict[str, list[float | None]] = {name: [] for name in WAYS}
    for sigma in g["sigmas"]:
        noise = MeasurementNoise(sigma_x=float(sigma))
        for name, (law, plants) in _ways(s["n"]).items():
            try:
                res = _run(at_rest, law, plants, {**g, "t1": t1}, ts=tail, noise=noise,
                           key=g["seed"], dt=g["noise_dt"], save="plant")  # fmt: skip
                runs[name].append(float(wrapped_distance(res.x, s["x_star"]).mean()))
            except NashseekError:
                runs[name].append(None)
    curves = {k: np.array([np.nan if v is None else v for v in r]) for k, r in runs.items()}
    fig, _ = plot_sweep(np.asarray(g["sigmas"]), curves,
                        xlabel=r"RMS $\sigma$ of the noise on each measured angle",
                        ylabel=r"mean $\|q - q^*\|$ at rest, with noise",
                        title="Noise on the measured positions")  # fmt: skip
    return {"sigma": list(g["sigmas"]), "mean_distance": runs}, fig


def compute(
    *, quick: bool = False, progress: Progress = lambda msg: None
) -> tuple[dict[str, Any], dict[str, Any], str]:
    """The study's numbers (``study.json``), figures by stem, and table."""
    g = grid(quick)
    s = _setup(g["arms"])
    distance, fig_d, fig_t = _distance(s, g, progress)
    model, fig_m = _model_error(s, g)
    noise, fig_n = _noise(s, g)
    rows = [f"{'way':20s} {'‖q(t1)-q*‖':>11s} {'abscissa':>9s} {'peak input':>11s}"]
    for name, v in distance.items():
        rows.append(f"{name:20s} {table_number(v['final']):>11s} {v['abscissa']:>9.3f} "
                    f"{table_number(v['peak_input']):>11s}")  # fmt: skip
    rows += ["", f"{'mass scale':>10s} " + " ".join(f"{k:>17s}" for k in model["final"])]
    for k, scale in enumerate(model["scales"]):
        cells = " ".join(f"{table_number(r[k]):>17s}" for r in model["final"].values())
        rows.append(f"{scale:10.3g} {cells}")
    rows += ["", f"{'sigma':>10s} " + " ".join(f"{k:>19s}" for k in noise["mean_distance"])]
    for k, sigma in enumerate(noise["sigma"]):
        cells = " ".join(f"{table_number(r[k]):>19s}" for r in noise["mean_distance"].values())
        rows.append(f"{sigma:10.3g} {cells}")
    head = f"{s['n']} two-link arms, distributed filter law on a ring, t1 = {g['t1']:g} s"
    data = {"t1": g["t1"], "x_star": s["x_star"].tolist(), "distance": distance,
            "model_error": model, "noise": noise}  # fmt: skip
    plots = {"robots_distance": fig_d, "robots_torque": fig_t, "robots_model_error": fig_m,
             "robots_noise": fig_n}  # fmt: skip
    return data, plots, "\n".join([head, "", *rows])
