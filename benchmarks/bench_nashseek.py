"""Benchmarks: print compile and run times, and how the costs scale.

Run with ``python benchmarks/bench_nashseek.py [--quick]``. Figures are wall-clock
seconds on the machine at hand; compare ratios within one run, not across machines.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import nashseek as ns
from nashseek.analysis import eigenvalues
from nashseek.experiments import paper


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - start


def bench_paper_laws() -> None:
    print("== the paper's example, t1 = 10, 1001 saved points ==")
    print(f"{'law':<22} {'first call [s]':>15} {'second call [s]':>16} {'steps':>7}")
    game = ns.games.connectivity_game()
    graph = paper.default_graph()
    ts = np.linspace(0, 10, 1001)
    for name, law in paper.default_laws().items():
        _, first = timed(ns.simulate, game, law, ns.games.PAPER_X0, 10.0, graph=graph, ts=ts)
        res, second = timed(ns.simulate, game, law, ns.games.PAPER_X0, 10.0, graph=graph, ts=ts)
        print(f"{name:<22} {first:>15.2f} {second:>16.3f} {res.stats['num_steps']:>7}")


def bench_consensus_scaling(sizes) -> None:
    print("\n== distributed filter law, scalar players on a ring: one vector-field call ==")
    print(f"{'N':>6} {'estimates N*n':>14} {'RHS call [ms]':>14} {'ms per 1e6 estimates':>22}")
    for N in sizes:
        game = ns.games.random_quadratic_game([1] * N, seed=0, monotonicity=1.0)
        loop = ns.closed_loop(
            game, ns.distributed_filter_based(k1=1.0, k2=10.0, k3=50.0), ns.Graph.ring(N)
        )
        s = loop.initial_state(np.zeros(N))
        f = jax.jit(lambda st, lp=loop: lp(0.0, st))
        jax.block_until_ready(f(s))
        reps = 20
        start = time.perf_counter()
        for _ in range(reps):
            out = f(s)
        jax.block_until_ready(out)
        ms = (time.perf_counter() - start) / reps * 1e3
        print(f"{N:>6} {N * N:>14} {ms:>14.3f} {ms / (N * N) * 1e6:>22.2f}")


def bench_spectrum(n: int) -> None:
    print(f"\n== spectrum of the observer law, n = {n} scalar players ==")
    game = ns.games.random_quadratic_game([1] * n, seed=1)
    law = ns.observer_based(k1=2.0, k2=10.0, k3=20.0)
    eigenvalues(game, law, method="structured")  # warm up
    lam_s, t_s = timed(eigenvalues, game, law, method="structured")
    lam_d, t_d = timed(eigenvalues, game, law, method="dense")
    gap = abs(lam_s.real.max() - lam_d.real.max())
    print(
        f"structured (n x n eig of H): {t_s:.3f} s; dense ({4 * n} x {4 * n}): {t_d:.3f} s; "
        f"ratio {t_d / t_s:.1f}x; |abscissa difference| = {gap:.2e}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller sizes")
    args = parser.parse_args()
    print(f"JAX {jax.__version__} on {jax.devices()[0].platform}")
    bench_paper_laws()
    bench_consensus_scaling([10, 30, 100] if args.quick else [10, 30, 100, 300, 1000])
    bench_spectrum(100 if args.quick else 400)


if __name__ == "__main__":
    main()
