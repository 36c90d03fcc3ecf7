"""``nashseek bench``: speed against a plain scipy ``solve_ivp`` baseline.

Three benchmarks, each timed against an honest, vectorised NumPy
implementation of the same equations integrated by ``scipy.integrate.solve_ivp``
(RK45) at the same tolerances, in the same run:

- **paper**: one run of each of the paper's four laws on its example
  (``t1 = 30``, 301 saved times; quick: ``t1 = 3``, 31), after compilation; plus,
  in full mode, the end-to-end wall time of ``nashseek reproduce``.
- **batch**: many runs of the observer law on the paper's example from seeded
  random initial conditions in ``[-2, 2]^10``, as one :func:`~nashseek.simulate_batch`,
  against the baseline's loop (a subset of it is timed, and the figure scaled).
- **scale**: the distributed filter law on :class:`~nashseek.games.Cournot`
  markets of ``N`` scalar players on a seeded random 6-regular graph, from the
  zero state to ``t1 = 100``, with ``k1 = 1``, ``k2 = 6`` and a consensus gain
  ``4N``. Each size runs in its own process, so that its peak memory is its own.

``quick=True`` (``nashseek bench --quick``) is a smoke run of the same report, for tests: the
paper runs and a batch of 50 (the baseline timed on 2) to ``t1 = 3`` at the same 31 saved
times, the sizes 10 (explicit) and 20 (the smallest network the automatic choice runs
with IMEX) in this process without their baseline.

Compute (:func:`run`) is separate from writing files (:func:`save`).
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import queue
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from ..analysis import spectral_abscissa
from ..core.closed_loop import closed_loop
from ..core.imex import IMEX
from ..domain.graph import Graph
from ..edge.batch import simulate_batch
from ..edge.simulate import choose_solver, simulate
from ..errors import InputError
from ..games import PAPER_X0, Cournot, connectivity_game_quadratic
from ..laws import LAWS, SeekingLaw
from ..plotting import plot_sweep
from . import paper
from .reference import ReferenceLaw, affine_player_gradients
from .report import Report, save_report

__all__ = ["BenchReport", "run", "save", "baseline_field", "SCALE_SIZES", "QUICK_SIZES"]

RTOL, ATOL = 1e-8, 1e-10
#: tolerances of the scale runs (theirs and the baseline's): the target is a relative
#: error below 1e-6 at t1, which these reach (6e-7 at N = 1000; 1e-5 gives 6e-8 in 1.6x the time)
SCALE_RTOL, SCALE_ATOL = 1e-4, 1e-6
SCALE_SIZES = (10, 30, 100, 300, 1000)
#: quick mode's sizes: one that runs Tsit5 and the smallest that runs IMEX (20 players,
#: ``AUTO_IMEX_PLAYERS``), whose dense spectrum (460 states) is a tenth of 30 players' cost
QUICK_SIZES = (10, 20)
#: the horizon of the paper and batch benchmarks in quick mode (the full run's is 30)
QUICK_PAPER_T1 = 3.0
#: quick mode's batch: runs, and how many of them the scipy loop times
QUICK_BATCH = (50, 2)
#: the largest scale size whose stability the analysis checks (dense eigenvalues)
MAX_ANALYSIS_SIZE = 30
#: explicit solver steps allowed in a scale run
MAX_SCALE_STEPS = 2e6
#: estimated steps × states above which a scale run is not attempted (hours here)
MAX_SCALE_WORK = 5e10


# ---------------------------------------------------------------------------
# the baseline: the laws on an affine game P(x) = A x + c, in NumPy
# ---------------------------------------------------------------------------
def baseline_field(kind, gains: dict[str, float], A, c, adjacency=None, dims=None):
    """``(rhs, y0_builder)`` of one law for ``solve_ivp``, vectorised NumPy.

    ``kind`` is a law's name (built with ``gains``) or a
    :class:`~nashseek.SeekingLaw`; its equations are the package's NumPy reference
    (:class:`~nashseek.experiments.reference.ReferenceLaw`). The state is flat
    ``[x, v, (x̄, v̄ | x̂), (z)]``. The consensus term uses a sparse adjacency, so a
    step costs ``O(|E| n)``, as in nashseek.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    owner = np.repeat(np.arange(len(dims)), dims) if dims is not None else np.arange(n)
    law = kind if isinstance(kind, SeekingLaw) else LAWS[kind](**gains)
    c = np.asarray(c, dtype=float)
    ref = ReferenceLaw(law, affine_player_gradients(A, c, owner), owner, adjacency,
                       pseudo_gradient=lambda x: A @ x + c)  # fmt: skip
    return ref.rhs, ref.initial


def _baseline_solve(law, game, graph, x0, t1, ts):
    rhs, initial = baseline_field(
        law, law.gains(), np.asarray(game.A), np.asarray(game.c),
        graph.adjacency if graph else None, game.dims,
    )  # fmt: skip
    import scipy.integrate  # (on first use: it imports scipy.optimize, 0.35 s)

    return scipy.integrate.solve_ivp(
        rhs, (0.0, t1), initial(x0), t_eval=ts, rtol=RTOL, atol=ATOL, method="RK45"
    )


def _median_time(fn: Callable[..., Any], repeats: int) -> float:
    """The median wall time of ``fn()`` over ``repeats`` calls."""
    return _timed(fn, repeats)[0]


def _timed(fn: Callable[..., Any], repeats: int) -> tuple[float, Any]:
    """The median wall time of ``fn()`` over ``repeats`` calls, and the last call's value."""
    times, value = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), value


# ---------------------------------------------------------------------------
# the benchmarks
# ---------------------------------------------------------------------------
def _paper_times(quick: bool) -> tuple[float, np.ndarray]:
    """The horizon and saved times of the paper and batch benchmarks (every 0.1)."""
    t1 = QUICK_PAPER_T1 if quick else 30.0
    return t1, np.linspace(0.0, t1, int(round(10 * t1)) + 1)


def bench_paper(*, quick: bool, say: Callable[[str], None]) -> dict[str, Any]:
    game = connectivity_game_quadratic()
    graph = paper.default_graph()
    x0 = np.asarray(PAPER_X0)
    # quick: a tenth of the horizon, for both programs (the scipy runs of the distributed
    # laws are most of the cost of this benchmark); the figures are the same kind
    t1, ts = _paper_times(quick)
    rows = {}
    for name, law in paper.default_laws().items():
        g = graph if law.requires_graph else None
        compile_start = time.perf_counter()
        res = simulate(game, law, x0, t1, graph=g, ts=ts)
        first = time.perf_counter() - compile_start
        ours = _median_time(
            lambda law=law, g=g: simulate(game, law, x0, t1, graph=g, ts=ts), 3 if quick else 5
        )
        base, check = _timed(
            lambda law=law, g=g: _baseline_solve(law, game, g, x0, t1, ts),
            1 if quick else 3,
        )
        rows[name] = {
            "nashseek_s": ours,
            "first_call_s": first,
            "baseline_s": base,
            "speedup": base / ours,
            "steps": res.stats["num_steps"],
            "baseline_rhs_evaluations": int(check.nfev),
            "max_abs_difference": float(np.max(np.abs(check.y[:10].T - res.x))),
        }
        say(f"paper {name}: {ours * 1e3:.1f} ms vs scipy {base * 1e3:.0f} ms ({base / ours:.1f}x)")
    out: dict[str, Any] = {"t1": t1, "saved_times": len(ts), "laws": rows}
    if not quick:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "nashseek.cli", "reproduce", "--out", tmp],
                check=True,
                capture_output=True,
            )
            out["reproduce_wall_s"] = time.perf_counter() - start
        say(f"paper: nashseek reproduce end to end in {out['reproduce_wall_s']:.1f} s")
    return out


def bench_batch(*, quick: bool, say: Callable[[str], None]) -> dict[str, Any]:
    game = connectivity_game_quadratic()
    law = LAWS["observer"].default()
    size, subset = QUICK_BATCH if quick else (1000, 20)
    x0s = np.random.default_rng(0).uniform(-2.0, 2.0, (size, game.n))
    t1, ts = _paper_times(quick)  # (quick: the horizon and saved times of bench_paper)
    chunk = min(size, 1000)

    def run(stepping: str):
        return simulate_batch(
            game, law, x0s, t1, ts=ts, chunk_size=chunk, progress=False, stepping=stepping
        )

    start = time.perf_counter()
    batch = run("shared")
    first = time.perf_counter() - start
    run("independent")  # compile it too
    repeats = 1 if quick else 3
    ours = _median_time(lambda: run("shared"), repeats)
    independent = _median_time(lambda: run("independent"), repeats)
    start = time.perf_counter()
    for b in range(subset):
        _baseline_solve(law, game, None, x0s[b], t1, ts)
    base_each = (time.perf_counter() - start) / subset
    base = base_each * size
    say(
        f"batch of {size}: {ours:.2f} s (shared steps; {independent:.2f} s independent) vs scipy "
        f"loop {base:.1f} s (timed on {subset} runs, scaled) = {base / ours:.0f}x"
    )
    return {
        "runs": size,
        "stepping": "shared",
        "nashseek_s": ours,
        "independent_s": independent,
        "independent_ratio": base / independent,
        "first_call_s": first,
        "baseline_s": base,
        "baseline_timed_runs": subset,
        "baseline_note": f"the scipy loop was timed on {subset} runs and scaled to {size}",
        "throughput_ratio": base / ours,
        "failed": int(len(batch.failed)),
    }


def _scale_problem(N: int):
    game = Cournot.random(N, seed=0)
    graph = Graph.from_networkx(nx.random_regular_graph(6, N, seed=0))
    law = LAWS["distributed_filter"](k1=1.0, k2=6.0, k3=4.0 * N)
    return game, graph, law


def _scale_child(N: int, t1: float, queue) -> None:
    """Run one size in a fresh process; report wall, steps, memory and error."""
    try:
        start = time.perf_counter()
        game, graph, law = _scale_problem(N)
        x_star = game.closed_form_equilibrium()
        res = simulate(
            game, law, np.zeros(N), t1, graph=graph, n_points=11, max_steps=int(MAX_SCALE_STEPS),
            rtol=SCALE_RTOL, atol=SCALE_ATOL,
        )  # fmt: skip
        wall = time.perf_counter() - start
        err = float(np.linalg.norm(res.final_x - x_star) / np.linalg.norm(x_star))
        queue.put(
            {
                "wall_s": wall,
                "steps": res.stats["num_steps"],
                "solver": res.stats["solver"],
                "solver_choice": res.stats["solver_choice"],
                "relative_error": err,
                "peak_memory_mb": _peak_memory_mb(),
            }
        )
    except Exception as err:  # reported, not raised: the other sizes still run
        queue.put({"error": f"{type(err).__name__}: {err}"})


def _peak_memory_mb() -> float:
    """This process's peak resident memory, MB. Linux keeps ``ru_maxrss`` across
    ``exec``, so a spawned child would report its parent's peak: read the
    high-water mark of this process image (``VmHWM``) where there is one."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:  # pragma: no cover - not Linux
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # pragma: no cover


def _baseline_child(N: int, t1: float, queue) -> None:
    game, graph, law = _scale_problem(N)
    A = np.asarray(game.jacobian())
    c = np.asarray(game.c) - float(game.a)
    rhs, initial = baseline_field(law, law.gains(), A, c, graph.adjacency)
    start = time.perf_counter()
    import scipy.integrate  # (on first use: it imports scipy.optimize, 0.35 s)

    sol = scipy.integrate.solve_ivp(
        rhs, (0.0, t1), initial(np.zeros(N)), rtol=SCALE_RTOL, atol=SCALE_ATOL
    )
    queue.put({"wall_s": time.perf_counter() - start, "nfev": int(sol.nfev)})


def _in_child(target, N: int, t1: float, cap: float) -> dict[str, Any]:
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(N, t1, queue))
    proc.start()
    proc.join(cap)
    if proc.is_alive():
        proc.terminate()
        proc.join()
        return {"skipped": f"did not finish within the cap of {cap:g} s"}
    return queue.get() if not queue.empty() else {"error": f"exit code {proc.exitcode}"}


def _in_process(target, N: int, t1: float) -> dict[str, Any]:
    out: queue.SimpleQueue = queue.SimpleQueue()
    target(N, t1, out)
    return out.get()


def _memory_bandwidth() -> float:
    """Measured copy bandwidth of this machine, bytes/s (read + write)."""
    a = np.ones(2**25)  # 256 MB
    b = np.empty_like(a)
    np.copyto(b, a)
    best = min(_median_time(lambda: np.copyto(b, a), 1) for _ in range(3))
    return 2 * a.nbytes / best


def _matmul_rate() -> float:
    """Measured dense float64 matrix-product rate of this machine, flop/s."""
    a = np.random.default_rng(0).normal(size=(1000, 1000))
    a @ a
    best = min(_median_time(lambda: a @ a, 1) for _ in range(3))
    return 2 * a.shape[0] ** 3 / best


def bench_scale(*, quick: bool, say: Callable[[str], None], sizes=None) -> dict[str, Any]:
    sizes = tuple(QUICK_SIZES if quick else SCALE_SIZES) if sizes is None else tuple(sizes)
    t1 = 100.0
    cap, base_cap = 600.0, 300.0  # a full-size run and its baseline, each in its own process
    bandwidth = _memory_bandwidth()
    flops = _matmul_rate()
    rows = {}
    for N in sizes:
        game, graph, law = _scale_problem(N)
        # λ_max(L ⊗ I + A_0) <= λ_max(L) + max a_ij, the fastest consensus mode
        lam_max = float(np.linalg.eigvalsh(graph.laplacian)[-1]) + float(graph.adjacency.max())
        rho = 4.0 * N * lam_max
        est_steps = rho * t1 / 3.5
        row: dict[str, Any] = {"consensus_gain": 4.0 * N, "stiffness_rho": rho,
                               "explicit_steps_estimate": est_steps}  # fmt: skip
        if N <= MAX_ANALYSIS_SIZE:  # a dense Jacobian of N² + 3N states
            row["spectral_abscissa"] = float(spectral_abscissa(game, law, graph))
        chosen, _ = choose_solver(closed_loop(game, law, graph), 0.0, t1, "state")
        implicit = isinstance(chosen, IMEX)  # what solver=None runs
        if not implicit and (
            est_steps > MAX_SCALE_STEPS or est_steps * (N * N + 3 * N) > MAX_SCALE_WORK
        ):
            row["nashseek"] = {
                "skipped": f"an explicit solver needs about {est_steps:.2g} steps of "
                f"{N * N + 3 * N} states; not attempted"
            }
        else:
            if quick:  # a smoke run: in this process (compilation included, memory not)
                row["nashseek"] = _in_process(_scale_child, N, t1)
                row["nashseek"]["peak_memory_mb"] = None  # this process's, not the run's
            else:
                row["nashseek"] = _in_child(_scale_child, N, t1, cap)
            steps = row["nashseek"].get("steps")
            if steps is not None and implicit:
                # per step 7 solves, each one dense N x N by N x N product
                row["nashseek"]["flop_bound_s"] = steps * 7 * 2.0 * N**3 / flops
            elif steps is not None:
                state_bytes = (N * N + 3 * N) * 8
                bytes_moved = state_bytes * 7 * steps  # ~7 reads per step
                row["nashseek"]["bandwidth_bound_s"] = bytes_moved / bandwidth
        if quick:  # (the paper and batch benchmarks time the baseline in quick mode)
            row["baseline"] = {"skipped": "not timed in quick mode"}
        elif N <= 100:
            row["baseline"] = _in_child(_baseline_child, N, t1, base_cap)
        else:
            row["baseline"] = {"skipped": "not attempted at this size"}
        rows[str(N)] = row
        say(f"scale N = {N}: nashseek {row['nashseek']}, baseline {row['baseline']}")
    done = [
        (int(n), r["nashseek"]["wall_s"]) for n, r in rows.items() if "wall_s" in r["nashseek"]
    ]
    exponent = None
    if len(done) >= 2:
        ns_, ts_ = np.log([d[0] for d in done]), np.log([d[1] for d in done])
        exponent = float(np.polyfit(ns_, ts_, 1)[0])
    return {"t1": t1, "rtol": SCALE_RTOL, "atol": SCALE_ATOL, "sizes": rows,
            "time_exponent": exponent, "memory_bandwidth_gb_s": bandwidth / 1e9,
            "matmul_gflop_s": flops / 1e9}  # fmt: skip


@dataclass(frozen=True)
class BenchReport(Report):
    """Everything ``nashseek bench`` measured (a
    :class:`~nashseek.experiments.report.Report`: ``bench.json`` and ``scaling``)."""

    paper: dict[str, Any]
    batch: dict[str, Any]
    scale: dict[str, Any]
    machine: dict[str, Any] = field(default_factory=dict)
    quick: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"machine": self.machine, "quick": self.quick, "paper": self.paper,
                "batch": self.batch, "scale": self.scale}  # fmt: skip

    def data(self) -> dict[str, Any]:
        """``bench.json``: :meth:`to_dict`."""
        return {"bench.json": self.to_dict()}

    def figures(self) -> dict[str, Any]:
        """``scaling``: the wall time of the scale runs against ``N``, both programs."""
        sizes = self.scale["sizes"]
        players = [int(N) for N in sizes]
        labels = {"nashseek": "nashseek", "baseline": "scipy RK45"}
        walls = {
            label: [row[key].get("wall_s", np.nan) for row in sizes.values()]
            for key, label in labels.items()
        }
        walls = {label: w for label, w in walls.items() if np.isfinite(w).any()}
        fig, _ = plot_sweep(
            players, walls, xlabel="players $N$ (estimates $N^2$)",
            ylabel="wall time to $t_1 = 100$ [s]",
            title="distributed filter law on a Cournot market, 6-regular graph",
        )  # fmt: skip
        return {"scaling": fig}

    def table(self) -> str:
        lines = [f"{'law':<22} {'nashseek':>10} {'scipy':>10} {'speedup':>8}"]
        for name, row in self.paper["laws"].items():
            lines.append(
                f"{name:<22} {row['nashseek_s'] * 1e3:>8.1f}ms {row['baseline_s'] * 1e3:>8.0f}ms "
                f"{row['speedup']:>7.1f}x"
            )
        b = self.batch
        lines.append(
            f"batch of {b['runs']}: {b['nashseek_s']:.2f} s vs {b['baseline_s']:.1f} s "
            f"({b['throughput_ratio']:.0f}x; {b['baseline_note']})"
        )
        for N, row in self.scale["sizes"].items():
            ours = row["nashseek"]
            memory = ours.get("peak_memory_mb")
            shown = "memory not measured (--quick)" if memory is None else f"{memory:.0f} MB"
            text = (f"{ours['wall_s']:.1f} s ({ours['solver']}), {ours['steps']} steps, error "
                    f"{ours['relative_error']:.1e}, {shown}") if (
                "wall_s" in ours) else ours.get("skipped", ours.get("error"))  # fmt: skip
            base = row["baseline"]
            btext = f"{base['wall_s']:.1f} s" if "wall_s" in base else base.get("skipped", "-")
            lines.append(f"scale N = {N:>5}: nashseek {text}; scipy {btext}")
        if self.scale.get("time_exponent") is not None:
            lines.append(f"fitted time ~ N^{self.scale['time_exponent']:.2f}")
        return "\n".join(lines)


def run(
    *, quick: bool = False, on_progress: Callable[[str], None] | None = None, sizes=None
) -> BenchReport:
    """Run the three benchmarks (``quick``: smaller sizes, a shorter paper horizon and
    fewer repeats, all in this process, for CI)."""
    say = on_progress or (lambda msg: None)
    import jax

    machine = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "device": str(jax.devices()[0].platform),
    }
    return BenchReport(
        paper=bench_paper(quick=quick, say=say),
        batch=bench_batch(quick=quick, say=say),
        scale=bench_scale(quick=quick, say=say, sizes=sizes),
        machine=machine,
        quick=quick,
    )


def save(
    report: BenchReport, out_dir: str | os.PathLike, *, dpi: int = 150, force: bool = False
) -> list[Path]:
    """Write ``bench.json`` and the scaling plot (PNG and PDF), all together or not at
    all (:func:`~nashseek.experiments.report.save_report`)."""
    if not isinstance(report, BenchReport):
        raise InputError(f"report must be a BenchReport, got {type(report).__name__}")
    return save_report(report, out_dir, dpi=dpi, force=force)
