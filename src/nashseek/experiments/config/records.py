"""What an experiment's runs gave: one :class:`RunRecord` per run, gathered in an
:class:`ExperimentResult` (a :class:`~nashseek.experiments.report.Report`): its
``summary.json``, CSV files, distance figure and table."""

from __future__ import annotations

import csv
import datetime
import hashlib
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

from ... import __version__
from ...edge.result import SimulationResult
from ...plotting import plot_distances
from ..report import Report
from .schema import Experiment

__all__ = ["ExperimentResult", "RunRecord"]


@dataclass
class RunRecord:
    """One run of an experiment: its swept values and what came out."""

    index: int
    params: dict[str, Any]
    t: np.ndarray
    x: np.ndarray | None
    v: np.ndarray | None
    status: str
    x_star: np.ndarray | None
    tolerance: float
    result: SimulationResult | None = None
    #: the gains of the run's law (every gain, by the law's names)
    gains: dict[str, float] | None = None
    #: what a run that ran elsewhere (a Dask worker) sent, as :func:`communication` reads it
    communication: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def x_error(self) -> float | None:
        if not self.ok or self.x_star is None:
            return None
        assert self.x is not None  # (a run that is ok has its trajectory)
        return float(np.linalg.norm(self.x[-1] - self.x_star))

    @property
    def v_norm(self) -> float | None:
        if not self.ok:
            return None
        assert self.v is not None  # (a run that is ok has its trajectory)
        return float(np.linalg.norm(self.v[-1]))

    @property
    def converged(self) -> bool:
        err, vn = self.x_error, self.v_norm
        return err is not None and vn is not None and err < self.tolerance and vn < self.tolerance

    def distance(self) -> np.ndarray | None:
        """``‖x(t) - x*‖`` at every saved time (None without ``x*`` or data)."""
        if not self.ok or self.x_star is None:
            return None
        assert self.x is not None  # (a run that is ok has its trajectory)
        return np.linalg.norm(self.x - self.x_star, axis=1)

    def write_csv(self, path: Path) -> None:
        """Columns ``t, x1..xn, v1..vn``, as :meth:`SimulationResult.to_csv` writes them."""
        if self.result is not None:
            self.result.to_csv(path)
            return
        assert self.x is not None and self.v is not None  # (only runs that are ok are written)
        n = self.x.shape[1]
        names = ["t"] + [f"x{c + 1}" for c in range(n)] + [f"v{c + 1}" for c in range(n)]
        table = np.column_stack([self.t, self.x, self.v])
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            writer.writerows(table.tolist())


@dataclass
class ExperimentResult(Report):
    """What :func:`~nashseek.experiments.config.run` returns: the resolved experiment
    and one record per run.

    Its files (:func:`~nashseek.experiments.config.save`): ``config.toml``, one
    ``run-NNN.csv`` per run that is ok, ``summary.json`` and the figure ``distance``.
    """

    experiment: Experiment
    runs: list[RunRecord]
    x_star: np.ndarray | None
    wall_s: float
    mode: str
    notes: list[str] = field(default_factory=list)
    varies_game: bool = False
    #: how it ran, where not in this process (a Dask cluster, MPI ranks): summary's "runtime"
    runtime: dict[str, Any] | None = None
    #: when the result was made (UTC, ISO 8601)
    created: str = field(
        default_factory=lambda: datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    )

    def provenance(self) -> dict[str, str]:
        """What made this result: the versions, the time and the hash of ``config.toml``
        (the resolved experiment, so the same experiment hashes the same)."""
        return {
            "nashseek": __version__,
            "jax": jax.__version__,
            "python": platform.python_version(),
            "created": self.created,
            "config_sha256": hashlib.sha256(self.config_text().encode()).hexdigest(),
        }

    def config_text(self) -> str:
        """``config.toml``: the resolved experiment; where the sweep changes the law (so
        no one ``[law] gains`` holds every run's), a comment first gives each law's gains."""
        text = self.experiment.to_toml()
        sweep = self.experiment.sweep
        law_keys = ("law.name", "law.factory", "law.path", "law.args")
        if not any(k == s or k.startswith(s + ".") for k in sweep for s in law_keys):
            return text
        laws: dict[str, list[int]] = {}
        for r in self.runs:
            gains = ", ".join(f"{k} = {v:g}" for k, v in (r.gains or {}).items())
            laws.setdefault(f"{r.params.get('law.name', self.experiment.law_kind)}: "
                            f"{gains}", []).append(r.index)  # fmt: skip
        lines = ["# The sweep changes the law; the gains of each run's law:"]
        for law, runs in list(laws.items())[:20]:
            shown = ", ".join(map(str, runs[:8])) + (", ..." if len(runs) > 8 else "")
            lines.append(f"#   {law} (run{'s' if len(runs) > 1 else ''} {shown})")
        if len(laws) > 20:
            lines.append(f"#   ... and {len(laws) - 20} more (summary.json has every run's)")
        return "\n".join(lines) + "\n\n" + text

    def summary(self) -> dict[str, Any]:
        """The content of ``summary.json`` (each run's entry has the ``gains`` of its law)."""
        runs = []
        for r in self.runs:
            entry = {
                "index": r.index,
                "params": _jsonable(r.params),
                "gains": r.gains,
                "final_x": r.x[-1].tolist() if r.ok and r.x is not None else None,
                "final_v": r.v[-1].tolist() if r.ok and r.v is not None else None,
                "x_error": r.x_error,
                "v_norm": r.v_norm,
                "converged": r.converged,
                "status": r.status,
                "csv": csv_name(r.index, len(self.runs)) if r.ok else None,
            }
            if (comm := communication(r)) is not None:
                entry["communication"] = comm
            if self.varies_game:
                entry["nash_equilibrium"] = None if r.x_star is None else r.x_star.tolist()
            runs.append(entry)
        out = {
            "experiment": self.experiment.to_dict(mode="json"),
            "law": self.experiment.law_kind,
            "nash_equilibrium": None if self.x_star is None else self.x_star.tolist(),
            "runs": runs,
            "mode": self.mode,
            "notes": list(self.notes),
            "wall_s": self.wall_s,
        }
        if self.runtime is not None:
            out["runtime"] = _jsonable(self.runtime)
        out["provenance"] = self.provenance()
        return out

    def table(self) -> str:
        """A plain-text table of the runs."""
        keys = list(self.experiment.sweep)
        head = f"{'run':>4}  {'|x-x*|':>10}  {'|v|':>10}  {'converged':<9}  " + "  ".join(keys)
        lines = [head.rstrip(), "-" * len(head.rstrip())]
        for r in self.runs:
            err = "-" if r.x_error is None else f"{r.x_error:.2e}"
            vn = "-" if r.v_norm is None else f"{r.v_norm:.2e}"
            vals = "  ".join(f"{_short(r.params[k]):<{len(k)}}" for k in keys)
            status = "" if r.ok else f"  [{r.status}]"
            lines.append(
                f"{r.index:>4}  {err:>10}  {vn:>10}  {r.converged!s:<9}  {vals}{status}".rstrip()
            )
        if self.x_star is not None:
            lines += ["", "x* = " + np.array2string(self.x_star, precision=6)]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def data(self) -> dict[str, Any]:
        """``config.toml`` (the resolved experiment), a CSV per run that is ok and
        ``summary.json``."""
        files: dict[str, Any] = {"config.toml": self.config_text()}
        for record in self.runs:
            if record.ok:
                files[csv_name(record.index, len(self.runs))] = record.write_csv
        files["summary.json"] = self.summary()
        return files

    def figures(self) -> dict[str, Any]:
        """``distance``: ``‖x(t) - x*‖`` of every run that has it (none if no run has)."""
        sweep = self.experiment.sweep
        curves: dict[str, Any] = {}
        for r in self.runs:
            if (d := r.distance()) is not None:
                label = _label(r, sweep)
                curves[label if label not in curves else f"{label} (run {r.index})"] = (r.t, d)
        if not curves:
            return {}
        title = f"Distance to the Nash equilibrium ({self.experiment.law_kind} law)"
        fig, _ = plot_distances(curves, title=title, legend={"frameon": True})
        return {"distance": fig}


def communication(record: RunRecord) -> dict[str, Any] | None:
    """What a sampled run of a distributed law sent (None where it has no count):
    ``broadcasts`` (total), ``per_player``, ``messages``, ``delivered`` and the
    ``check_period``. A run on a Dask worker brings its counts back with its trajectory."""
    if record.communication is not None:
        return record.communication
    return None if record.result is None else result_communication(record.result)


def result_communication(result: SimulationResult) -> dict[str, Any] | None:
    """What the sampled run ``result`` (a single run, or a batch's ``result[i]``) of a
    distributed law sent, as :func:`communication` reports it (None where not counted)."""
    counts = getattr(result, "broadcasts", None)
    if counts is None or "broadcasts" not in result.stats:
        return None
    stats = result.stats
    return {
        "broadcasts": int(stats["broadcasts"]),
        "per_player": [int(c) for c in np.asarray(counts)],
        "messages": int(stats["messages"]),
        "delivered": int(stats["delivered"]),
        "check_period": float(stats["check_period"]),
    }


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=float))


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 24 else text[:21] + "..."


def csv_name(index: int, n_runs: int) -> str:
    """``run-007.csv``: the run's index, zero-padded to at least three digits."""
    return f"run-{index:0{max(3, len(str(n_runs - 1)))}d}.csv"


def _label(record: RunRecord, sweep: dict[str, list[Any]]) -> str:
    """A run's legend entry: its swept values (``k3 = 50``), or ``#i`` for a list's i-th."""
    if not sweep:
        return f"run {record.index}"
    parts = []
    for key, value in record.params.items():
        short = key.rsplit(".", 1)[-1]
        if isinstance(value, int | float | str) and not isinstance(value, bool):
            parts.append(
                f"{short} = {value:g}" if not isinstance(value, str) else f"{short} = {value}"
            )
        else:
            parts.append(f"{short} #{sweep[key].index(value)}")
    return ", ".join(parts)
