"""The ``model-free`` study: extremum seeking on the paper's example, from measured costs.

Each of the paper's five mobile sensors measures only the value of its own cost (no model,
no gradient, no communication) and seeks with :func:`~nashseek.extremum_seeking` at its
default gains. The study shows:

- distance: ``‖x + D(t) - x*‖`` (where a physically dithered sensor is) and the dither-free
  ``‖x - x*‖`` over time, against the model-based observer (d2)-(d3) and filter
  (eq1)-(eq3) laws with their ``nashseek reproduce`` gains, which read the exact gradient;
- amplitude: the time-averaged residual over the last 10% against the dither amplitude
  ``a``, with the averaging prediction ``a ρ``
  (:func:`~nashseek.analysis.averaged_extremum_seeking`);
- noise: the same residual against the RMS ``σ`` of band-limited noise on the measured
  costs (:class:`~nashseek.laws.CostNoise`), at two amplitudes.

A run that diverges is recorded as such (``null`` in ``study.json``). :func:`compute`
returns the numbers, the figures and the table; :mod:`.studies` registers it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..analysis.extremum import averaged_extremum_seeking
from ..domain.equilibrium import nash_equilibrium
from ..edge.simulate import simulate
from ..errors import SimulationError
from ..games import PAPER_X0, connectivity_game
from ..laws import LAWS
from ..laws.extremum import CostNoise, extremum_seeking
from ..plotting import new_axes, plot_distances, plot_sweep
from .report import table_number

__all__ = ["LAWS_OF_STUDY", "compute", "grid"]

#: The laws of the study: extremum seeking, and the model-based laws it is compared with.
LAWS_OF_STUDY = ("extremum_seeking", "observer", "filter")

Progress = Callable[[str], None]

#: the step budget of one run: a dither near 100 rad/s and the noise's tones up to 200 rad/s
#: take about 1.5e5 to 5e5 steps over 300 s, past the default 2e5
MAX_STEPS = 1_000_000


def grid(quick: bool) -> dict[str, Any]:
    """The horizon and the swept values (quick: shorter and coarser)."""
    if quick:  # (n_points: the tail's, so that every extremum-seeking run is one program)
        return {"t1": 30.0, "n_points": TAIL_POINTS, "amplitudes": [0.004, 0.008],
                "sigmas": [1e-4, 1e-3], "noise_amplitudes": [0.008], "seed": 0,
                "quick": True}  # fmt: skip
    return {"t1": 300.0, "n_points": 3001,
            "amplitudes": [0.001, 0.002, 0.004, 0.008, 0.016, 0.032],
            "sigmas": [1e-5, 1e-4, 1e-3, 1e-2], "noise_amplitudes": [0.002, 0.016],
            "seed": 0, "quick": False}  # fmt: skip


#: The saved times of a run's last 10% (dense, for the time average).
TAIL_POINTS = 2001


def _tail(t1: float) -> np.ndarray:
    """The saved times of the last 10% of the horizon (dense, for its time average)."""
    return np.linspace(0.9 * t1, t1, TAIL_POINTS)


def _seeker(game, g, **law_options: Any):
    """Extremum seeking with ``law_options``. Quick: a run without noise has noise of RMS
    0 (``J + 0`` is ``J`` exactly: the same numbers), so that every run is one program."""
    if g["quick"] and law_options.get("noise") is None:
        law_options["noise"] = CostNoise(0.0, game.n_players, seed=g["seed"])
    return extremum_seeking(**law_options)


def _residual(game, x_star, g, **law_options: Any) -> dict[str, Any]:
    """Time-averaged ``‖x + D - x*‖`` and ``‖x - x*‖`` over the last 10% of one run."""
    t1 = g["t1"]
    law = _seeker(game, g, **law_options)
    try:
        res = simulate(game, law, PAPER_X0, t1, ts=_tail(t1), max_steps=MAX_STEPS)
    except SimulationError as err:
        return {"dithered": None, "nominal": None, "outcome": f"failed: {err}"}
    return {
        "dithered": float(np.linalg.norm(res.dithered - x_star, axis=1).mean()),
        "nominal": float(np.linalg.norm(res.x - x_star, axis=1).mean()),
        "outcome": "ok",
    }


def _distance(game, x_star, g) -> tuple[dict[str, Any], Any]:
    """The distance to ``x*`` over time, extremum seeking against the model-based laws."""
    ts = np.linspace(0.0, g["t1"], g["n_points"])
    es = simulate(game, _seeker(game, g), PAPER_X0, g["t1"], ts=ts, max_steps=MAX_STEPS)
    curves = {
        "extremum seeking, x + D(t)": (ts, np.linalg.norm(es.dithered - x_star, axis=1)),
        "extremum seeking, dither-free x": (ts, es.distance_to(x_star)),
    }
    save = "plant" if g["quick"] else "auto"  # (quick: x and v alone)
    for name in LAWS_OF_STUDY[1:]:
        res = simulate(game, LAWS[name].default(), PAPER_X0, g["t1"], ts=ts, save=save)
        curves[LAWS[name].title] = (ts, res.distance_to(x_star))
    fig, ax = new_axes()
    plot_distances(curves, ax, title="Model-free against model-based seeking",
                   ylim=(1e-12, 10))  # fmt: skip
    tail = ts >= 0.9 * g["t1"]
    data = {label: {"final": float(d[-1]), "tail": float(d[tail].mean())}
            for label, (_, d) in curves.items()}  # fmt: skip
    return data, fig


def _amplitudes(game, x_star, g) -> tuple[dict[str, Any], Any]:
    t1 = g["t1"]
    avg = averaged_extremum_seeking(game, extremum_seeking(), x_star=x_star)
    rho = avg.dither_factor(0.9 * t1, t1)
    runs = [_residual(game, x_star, g, a=a) for a in g["amplitudes"]]
    a = np.asarray(g["amplitudes"])
    curves = {"measured, x + D(t)": _values(runs, "dithered"),
              "predicted, a ρ": a * rho,
              "measured, dither-free x": _values(runs, "nominal")}  # fmt: skip
    fig, _ = plot_sweep(a, curves, xlabel="dither amplitude a",
                        ylabel=rf"mean $\|x - x^*\|$ over $t \in [{0.9 * t1:g}, {t1:g}]$",
                        title="Residual against the dither amplitude")  # fmt: skip
    data = {"a": a.tolist(), "rho": rho, "predicted": (a * rho).tolist(), "runs": runs,
            "averaged_rate": avg.rate}  # fmt: skip
    return data, fig


def _noise(game, x_star, g) -> tuple[dict[str, Any], Any]:
    t1, sigmas = g["t1"], np.asarray(g["sigmas"])
    runs: dict[str, list[dict[str, Any]]] = {}
    for a in g["noise_amplitudes"]:
        noise = [CostNoise(float(s), game.n_players, seed=g["seed"]) for s in sigmas]
        runs[f"{a:g}"] = [_residual(game, x_star, g, a=a, noise=n) for n in noise]
    curves = {f"a = {a}": _values(r, "dithered") for a, r in runs.items()}
    fig, _ = plot_sweep(sigmas, curves, xlabel=r"RMS $\sigma$ of the noise on each measured cost",
                        ylabel=rf"mean $\|x + D - x^*\|$ over $t \in [{0.9 * t1:g}, {t1:g}]$",
                        title="Noise on the measured costs")  # fmt: skip
    return {"sigma": sigmas.tolist(), "runs": runs}, fig


def _values(runs: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r[key] is None else r[key] for r in runs])


def compute(
    *, quick: bool = False, progress: Progress = lambda msg: None
) -> tuple[dict[str, Any], dict[str, Any], str]:
    """The study's numbers (``study.json``), figures by stem, and table."""
    g = grid(quick)
    game = connectivity_game()
    x_star = nash_equilibrium(game)
    distance, fig_d = _distance(game, x_star, g)
    ends = distance["extremum seeking, x + D(t)"]["tail"]
    progress(f"distance: extremum seeking ends at {table_number(ends)}")
    amplitude, fig_a = _amplitudes(game, x_star, g)
    progress(f"amplitude: {len(g['amplitudes'])} runs")
    noise, fig_n = _noise(game, x_star, g)
    progress(f"noise: {len(g['sigmas']) * len(g['noise_amplitudes'])} runs")
    rows = [f"{label:42s} {table_number(v['tail'])}" for label, v in distance.items()]
    rows += ["", f"{'a':>8s} {'measured':>10s} {'predicted':>10s} {'dither-free':>11s}"]
    for a, p, r in zip(amplitude["a"], amplitude["predicted"], amplitude["runs"], strict=True):
        rows.append(f"{a:8.3g} {table_number(r['dithered']):>10s} {table_number(p):>10s} "
                    f"{table_number(r['nominal']):>11s}")  # fmt: skip
    rows += ["", f"{'sigma':>8s} " + " ".join(f"{'a=' + a:>10s}" for a in noise["runs"])]
    for k, s in enumerate(noise["sigma"]):
        cells = " ".join(f"{table_number(r[k]['dithered']):>10s}" for r in noise["runs"].values())
        rows.append(f"{s:8.3g} {cells}")
    head = f"mean ‖x - x*‖ over the last 10% of t1 = {g['t1']:g} s"
    data = {"t1": g["t1"], "distance": distance, "amplitude": amplitude, "noise": noise}
    plots = {"model_free_distance": fig_d, "model_free_amplitude": fig_a,
             "model_free_noise": fig_n}  # fmt: skip
    return data, plots, "\n".join([head, "", *rows])
