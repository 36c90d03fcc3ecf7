"""Wall time of the MPI runtime against the number of ranks (docs/distributed.md).

    python examples/mpi/scaling.py [--repeat K] [RANKS ...]      # default: 1 2 4, once

Runs ``mpiexec -n R nashseek run examples/mpi/cournot-1000.toml --runtime mpi`` for
each R (K times over), checks that every run gives the numbers of the first, and
prints a Markdown table of the times and the traffic from each run's summary.json,
with the machine's 1-minute load average after the run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
EXPERIMENT = HERE / "cournot-1000.toml"


def run(mpiexec: str, ranks: int, out: Path) -> tuple[dict, np.ndarray, float, float]:
    cmd = [
        mpiexec,
        "-n",
        str(ranks),
        sys.executable,
        "-m",
        "nashseek.cli",
        "run",
        os.fspath(EXPERIMENT),
        "--runtime",
        "mpi",
        "--out",
        os.fspath(out),
        "--dpi",
        "50",
    ]
    tick = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    total = time.perf_counter() - tick
    summary = json.loads((out / "summary.json").read_text())
    x = np.loadtxt(out / "run-000.csv", delimiter=",", skiprows=1)
    return summary["runtime"], x, total, os.getloadavg()[0]


def main(ranks: list[int], repeat: int) -> None:
    mpiexec = shutil.which("mpiexec") or os.fspath(Path(sys.executable).parent / "mpiexec")
    rows, first = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for attempt in range(repeat):
            for r in ranks:
                rt, x, total, load = run(mpiexec, r, Path(tmp) / f"r{r}-{attempt}")
                first = x if first is None else first
                rows.append((r, rt, total, load, float(np.max(np.abs(x - first)))))
                print(f"R = {r}: {rt['wall_s']:.1f} s (load {load:.1f})", file=sys.stderr)
    print(
        "| ranks | periods (s) | computing (s/rank) | exchanging (s/rank) | whole job (s) "
        "| load average | messages/period | MB/period | cross-rank edges | players/rank "
        "| max diff to the first |"
    )
    print("|" + "---|" * 11)
    for r, rt, total, load, diff in sorted(rows, key=lambda row: row[0]):
        per = max(rt["periods"], 1)
        sizes = "/".join(str(len(p)) for p in rt["partition"])
        print(
            f"| {r} | {rt['wall_s']:.1f} | {rt['compute_s_per_rank']:.1f} "
            f"| {rt['exchange_s_per_rank']:.1f} | {total:.1f} | {load:.1f} "
            f"| {rt['messages'] / per:g} | {rt['bytes'] / per / 1e6:.2f} "
            f"| {rt['cross_edges']} | {sizes} | {diff:.1e} |"
        )


if __name__ == "__main__":
    args = sys.argv[1:]
    repeat = 1
    if args[:1] == ["--repeat"]:
        repeat, args = int(args[1]), args[2:]
    main([int(a) for a in args] or [1, 2, 4], repeat)
