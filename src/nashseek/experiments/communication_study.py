"""The ``communication`` study: what the distributed laws need of their network.

On the paper's example (its game, ring and initial positions, the distributed laws with
their ``nashseek reproduce`` gains), in sampled-data control:

- messages against accuracy: the final ``‖x - x*‖`` against the total broadcasts, for
  event-triggered broadcasting (``ns.EventTrigger`` over a range of ``c1``, at half of
  :func:`~nashseek.analysis.max_sample_period`) and for periodic sampling (fractions of
  that largest stable period);
- delay: the final error against the delay in periods, at half the largest period,
  with the analytic largest stable delay (``ns.analysis.max_delay``, where available);
- loss: the final error against the probability a message is lost, over seeds;
- quantisation: the time-averaged error over the last 10% against the quantum;

each for the laws as the paper writes them and (not in quick mode) with each player's own
measured action in its gradient (``self_estimate="measured"``).

A run that diverges is recorded as such (``null`` in ``study.json``). :func:`compute`
returns the numbers, the figures and the table; :mod:`.studies` registers it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .. import analysis
from ..analysis.sampling import max_sample_period
from ..domain.equilibrium import nash_equilibrium
from ..edge.simulate import simulate
from ..errors import SimulationDivergedError, SimulationError
from ..games import PAPER_X0, connectivity_game
from ..laws import distributed_filter_based, distributed_observer_based
from ..models.network import EventTrigger
from ..plotting import new_grid, plot_sweep
from .paper import default_graph, default_laws
from .report import table_number

__all__ = ["LAWS_OF_STUDY", "compute"]

#: The laws of the study (those of the paper that communicate).
LAWS_OF_STUDY = ("distributed_observer", "distributed_filter")

Progress = Callable[[str], None]


def grid(quick: bool) -> dict[str, Any]:
    """The horizon and the swept values (quick: shorter, coarser, one law)."""
    if quick:
        return {"t1": 10.0, "n_points": 501, "laws": LAWS_OF_STUDY[:1],
                "c1": [0.01, 0.1], "fractions": [0.5], "extra_delays": 1,
                "loss": [0.0, 0.5], "seeds": [0, 1], "quantum": [1e-3, 1e-2]}  # fmt: skip
    return {"t1": 30.0, "n_points": 3001, "laws": LAWS_OF_STUDY,
            "c1": np.geomspace(1e-3, 0.3, 7).tolist(), "fractions": [0.1, 0.25, 0.5, 0.75, 0.95],
            "extra_delays": 3, "loss": [0.0, 0.1, 0.3, 0.5, 0.7], "seeds": [0, 1, 2],
            "quantum": np.geomspace(1e-4, 1e-1, 7).tolist()}  # fmt: skip


class _Runs:
    """One law's runs on the paper's example, each done once (by its options)."""

    def __init__(self, law: Any, t1: float, n_points: int, save: str = "signals"):
        self.game = connectivity_game()
        self.x_star = nash_equilibrium(self.game)
        self.x0 = np.asarray(PAPER_X0, dtype=float)
        self.graph = default_graph()
        self.law, self.t1, self.save = law, t1, save
        self.ts = np.linspace(0.0, t1, n_points)
        self.done: dict[tuple, dict[str, Any]] = {}

    def run(self, sample_period: float, **options: Any) -> dict[str, Any]:
        """``final`` and ``tail`` (mean over the last 10%) of ``‖x - x*‖``, ``broadcasts``,
        ``messages``, ``delivered`` and ``outcome`` (None where it diverged)."""
        if not options.get("loss"):  # no loss: the seed draws nothing
            options.pop("loss", None)
            options.pop("key", None)
        trigger = options.get("trigger")
        key = (sample_period, tuple(sorted((k, v) for k, v in options.items() if k != "trigger")),
               None if trigger is None else float(trigger.c1))  # fmt: skip
        if key not in self.done:
            self.done[key] = self._simulate(sample_period, options)
        return self.done[key]

    def _simulate(self, sample_period: float, options: dict[str, Any]) -> dict[str, Any]:
        none = {"final": None, "tail": None, "broadcasts": None, "messages": None,
                "delivered": None}  # fmt: skip
        try:
            res = simulate(self.game, self.law, self.x0, self.t1, graph=self.graph, ts=self.ts,
                           sample_period=sample_period, save=self.save, **options)  # fmt: skip
        except SimulationDivergedError as err:
            return {**none, "outcome": f"diverged at t = {err.time:.3g}"}
        except SimulationError as err:
            return {**none, "outcome": f"failed: {err}"}
        d = res.distance_to(self.x_star)
        if not np.all(np.isfinite(d)):  # pragma: no cover - simulate raises first
            return {**none, "outcome": "diverged"}
        tail = d[self.ts >= 0.9 * self.t1]
        stats = res.stats
        return {"final": float(d[-1]), "tail": float(tail.mean()),
                "broadcasts": int(stats["broadcasts"]), "messages": int(stats["messages"]),
                "delivered": int(stats["delivered"]), "outcome": "ok"}  # fmt: skip


def _delay_bound(runs: _Runs, period: float) -> dict[str, Any]:
    """``ns.analysis.max_delay`` at ``period`` (None where it is not there yet)."""
    if not hasattr(analysis, "max_delay"):
        return {"delay": None, "exact": None, "spectral_radius": None,
                "note": "ns.analysis.max_delay is not available in this version"}  # fmt: skip
    bound = analysis.max_delay(runs.game, runs.law, runs.graph, sample_period=period)
    rho = np.asarray(bound.spectral_radius, dtype=float)
    return {"delay": int(bound.delay), "exact": bool(bound.exact),
            "spectral_radius": rho.tolist(), "note": str(bound.note)}  # fmt: skip


def _study_law(runs: _Runs, g: dict[str, Any], quick: bool) -> dict[str, Any]:
    """Every sweep of the study for one law."""
    longest = float(max_sample_period(runs.game, runs.law, runs.graph,
                                      rtol=1e-3 if quick else 1e-6).period)  # fmt: skip
    h = 0.5 * longest
    triggered = [runs.run(h, trigger=EventTrigger(c1=float(c), rate=0.4)) for c in g["c1"]]
    periodic = [runs.run(f * longest, delay=0) for f in g["fractions"]]
    bound = _delay_bound(runs, h)
    top = (bound["delay"] if bound["delay"] is not None else 1) + g["extra_delays"]
    delays = list(range(top + 1))
    delayed = [runs.run(h, delay=d) for d in delays]
    lossy = [[runs.run(h, delay=0, loss=float(p), key=s) for s in g["seeds"]] for p in g["loss"]]
    quantised = [runs.run(h, quantum=float(q)) for q in g["quantum"]]
    return {
        "max_sample_period": longest,
        "check_period": h,
        "messages_vs_accuracy": {
            "trigger": {"c1": list(g["c1"]), "rate": 0.4, "runs": triggered},
            "periodic": {
                "fraction": list(g["fractions"]),
                "sample_period": [f * longest for f in g["fractions"]],
                "runs": periodic,
            },  # fmt: skip
        },
        "delay": {"delay": delays, "max_delay": bound, "runs": delayed},
        "loss": {
            "loss": list(g["loss"]),
            "seeds": list(g["seeds"]),
            "runs": lossy,
            **_spread([[r["final"] for r in row] for row in lossy]),
        },  # fmt: skip
        "quantum": {"quantum": list(g["quantum"]), "runs": quantised},
    }


def _spread(rows: list[list[float | None]]) -> dict[str, list[float | None]]:
    """Mean, min and max over the seeds of each row (None where a run diverged)."""
    out: dict[str, list[float | None]] = {"mean": [], "min": [], "max": []}
    for row in rows:
        ok = None not in row
        out["mean"].append(float(np.mean(row)) if ok else None)  # type: ignore[arg-type]
        out["min"].append(float(np.min(row)) if ok else None)  # type: ignore[arg-type]
        out["max"].append(float(np.max(row)) if ok else None)  # type: ignore[arg-type]
    return out


def _values(runs: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([np.inf if r[key] is None else r[key] for r in runs], dtype=float)


def _figure(results: dict[str, Any], t1: float):
    """The four panels: messages against accuracy, delay, loss and quantisation."""
    fig, (a, b, c, d) = new_grid(4)
    err = rf"$\|x(t_1) - x^*\|$ at $t_1 = {t1:g}$"
    for k, (name, r) in enumerate(results.items()):
        mva = r["messages_vs_accuracy"]
        for j, (kind, ls, marker) in enumerate((("trigger", "-", "o"), ("periodic", "--", "s"))):
            runs = mva[kind]["runs"]
            x, y = _values(runs, "broadcasts"), _values(runs, "final")
            ok = np.isfinite(x) & np.isfinite(y)
            a.plot(x[ok], y[ok], ls=ls, marker=marker, ms=5, color=f"C{2 * k + j}",
                   label=f"{name}, {kind}")  # fmt: skip
        plot_sweep(r["delay"]["delay"], {name: _values(r["delay"]["runs"], "final")}, b,
                   logx=False)  # fmt: skip
        bound = r["delay"]["max_delay"]["delay"]
        if bound is not None:
            b.axvline(bound, color=f"C{k}", ls=":", lw=1)
        loss = r["loss"]
        mean = np.array([np.inf if v is None else v for v in loss["mean"]])
        low = np.array([np.inf if v is None else v for v in loss["min"]])
        high = np.array([np.inf if v is None else v for v in loss["max"]])
        plot_sweep(loss["loss"], {name: mean}, c, spread={name: (low, high)}, logx=False)
        plot_sweep(r["quantum"]["quantum"], {name: _values(r["quantum"]["runs"], "tail")}, d)
    a.set(xscale="log", yscale="log", xlabel="broadcasts (all players)", ylabel=err,
          title="Messages against accuracy")  # fmt: skip
    a.legend(fontsize="x-small")
    b.set(xlabel="delay (sample periods)", ylabel=err,
          title="Delay (dotted: analytic largest stable delay)")  # fmt: skip
    c.set(xlabel="loss probability", ylabel=err, title="Message loss (mean, min-max of seeds)")
    d.set(xlabel="quantum", ylabel=r"mean $\|x - x^*\|$ over the last 10%",
          title="Quantisation")  # fmt: skip
    for ax in (a, b, c, d):
        _linear_within_a_decade(ax)
    return fig


def _linear_within_a_decade(ax: Any) -> None:
    """A log axis whose data span less than a decade has no tick labels to read (at most one
    power of ten, and no minor tick between the values): draw it linear instead."""
    for axis, scale, limits in (("x", ax.get_xscale(), ax.dataLim.intervalx),
                                ("y", ax.get_yscale(), ax.dataLim.intervaly)):  # fmt: skip
        low, high = float(np.min(limits)), float(np.max(limits))
        if scale == "log" and low > 0 and np.isfinite(high) and high < 10 * low:
            (ax.set_xscale if axis == "x" else ax.set_yscale)("linear")
            ax.margins(**{axis: 0.1})


def _table(results: dict[str, Any]) -> str:
    lines = []
    for name, r in results.items():
        trig = r["messages_vs_accuracy"]["trigger"]["runs"]
        per = r["messages_vs_accuracy"]["periodic"]["runs"]
        bound = r["delay"]["max_delay"]["delay"]
        lines += [
            f"{name}: Ts* = {r['max_sample_period']:.4g}, checks every {r['check_period']:.4g}",
            "  trigger  broadcasts " + ", ".join(str(x["broadcasts"]) for x in trig)
            + "; error " + ", ".join(table_number(x["final"]) for x in trig),
            "  periodic broadcasts " + ", ".join(str(x["broadcasts"]) for x in per)
            + "; error " + ", ".join(table_number(x["final"]) for x in per),
            f"  delay 0..{len(r['delay']['runs']) - 1}: error "
            + ", ".join(table_number(x["final"]) for x in r["delay"]["runs"])
            + f" (max_delay = {'—' if bound is None else bound})",
            "  loss " + ", ".join(f"{p:g}: {table_number(m)}" for p, m in
                                  zip(r["loss"]["loss"], r["loss"]["mean"], strict=True)),
            "  quantum " + ", ".join(f"{q:.2g}: {table_number(x['tail'])}" for q, x in
                                     zip(r["quantum"]["quantum"], r["quantum"]["runs"],
                                         strict=True)),
        ]  # fmt: skip
    return "\n".join(lines)


#: How the study names a law with the player's own measured action in its gradient.
MEASURED = " (measured self-estimate)"


def _variants(names: Any, quick: bool) -> list[str]:
    """The paper's laws, and (not in quick mode) each with ``self_estimate="measured"``:
    under a trigger the two differ most (docs/communication.md)."""
    return list(names) + ([] if quick else [n + MEASURED for n in names])


def _law(name: str) -> Any:
    base = default_laws()[name.removesuffix(MEASURED)]
    if not name.endswith(MEASURED):
        return base
    builders: dict[str, Callable[..., Any]] = {
        "distributed_observer": distributed_observer_based,
        "distributed_filter": distributed_filter_based,
    }
    return builders[name.removesuffix(MEASURED)](**base.gains(), self_estimate="measured")


def compute(*, quick: bool = False, progress: Progress = lambda msg: None):
    """The study's numbers (``study.json``), its figures by stem and its table."""
    g = grid(quick)
    results = {}
    for name in _variants(g["laws"], quick):
        # (quick: x and v alone, a smaller program; the broadcasts are counted all the same)
        runs = _Runs(_law(name), g["t1"], g["n_points"], "plant" if quick else "signals")
        results[name] = _study_law(runs, g, quick)
        bound = results[name]["delay"]["max_delay"]["delay"]
        progress(f"{name}: Ts* = {results[name]['max_sample_period']:.4g}, max_delay = {bound}")
    for name in LAWS_OF_STUDY[len(g["laws"]) :]:
        progress(f"{name}: not run in quick mode")
    data = {
        "t1": g["t1"],
        "laws": list(g["laws"]),
        "quick": quick,
        "results": results,
        "note": "null: the run diverged (see its outcome); errors are ‖x - x*‖",
    }
    return data, {"communication": _figure(results, g["t1"])}, _table(results)
