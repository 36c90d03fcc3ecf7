"""What makes ``nashseek reproduce`` fast, checked against the plain way: the four laws
solved in two threads, and the figures drawn by worker processes forked before JAX starts
(``src/_nashseek_figures.py``, started by the console script)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from nashseek.errors import InputError
from nashseek.experiments import paper


@pytest.mark.slow
def test_two_threads_solve_the_four_laws_exactly_as_one():
    order = []
    one = paper.run()  # (the programs of test_plane and test_cli_reproduce: the same shapes)
    two = paper.run(threads=2, on_result=lambda name, res: order.append(name))
    assert order == list(paper.LAW_NAMES)  # (called in the laws' order, from this thread)
    for name in paper.LAW_NAMES:
        np.testing.assert_array_equal(two.results[name].x, one.results[name].x, err_msg=name)
        np.testing.assert_array_equal(two.results[name].v, one.results[name].v, err_msg=name)
    with pytest.raises(InputError, match="threads"):
        paper.run(t1=2.0, threads=0)


#: A fresh process: figures drawn by the pool and by this process must be the same files.
POOLED = textwrap.dedent(
    """
    import sys, pickle
    from pathlib import Path
    import _nashseek_figures
    pool = _nashseek_figures.start_pool()
    assert pool is not None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from nashseek.experiments.report import DrawingAhead, _write_figures

    matplotlib.rcParams["pdf.fonttype"] = 42  # the caller's settings reach the workers
    def figures():
        out = {}
        for i in range(5):
            fig, ax = plt.subplots(layout="constrained")
            ax.plot(range(10), [j * i for j in range(10)], label=f"$x_{{{i}}}$")
            ax.legend()
            out[f"f{i}"] = fig
        out["local"] = plt.figure()  # a figure that cannot be pickled is drawn here
        out["local"].text(0.5, 0.5, "drawn here")
        out["local"].canvas.mpl_connect("draw_event", lambda event: None)
        out["local"].unpicklable = (lambda: None)
        return out
    base = Path(sys.argv[1])
    for sub, pooled in (("ahead", True), ("pool", True), ("here", False)):
        if not pooled:
            _nashseek_figures.forget()
        (base / sub).mkdir()
        written, figs = [], figures()
        if sub == "ahead":  # two figures handed over before the others (as reproduce does)
            ahead = DrawingAhead(40)
            ahead.draw(lambda: {"f0": figs.pop("f0"), "f1": figs.pop("f1")})
            assert list(ahead.drawn(40)) == ["f0", "f1"] and ahead.drawn(41) == {}
            figs = {**ahead.drawn(40), **figs}
        _write_figures(figs, base / sub, 40, written)
        print(sub, [p.name for p in written])
    ahead = DrawingAhead(40)  # without drawing processes, nothing is built ahead
    ahead.draw(lambda: 1 / 0)
    assert ahead.drawn(40) == {}
    """
)


@pytest.mark.slow
def test_the_drawing_processes_write_what_this_process_writes(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NASHSEEK_FIGURE_WORKERS"}
    done = subprocess.run([sys.executable, "-c", POOLED, os.fspath(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    names = [f"{s}.{e}" for s in ["f0", "f1", "f2", "f3", "f4", "local"] for e in ("png", "pdf")]
    assert done.stdout.split("\n")[:3] == [f"ahead {names}", f"pool {names}", f"here {names}"]
    for name in names:
        here = (tmp_path / "here" / name).read_bytes()
        for sub in ("pool", "ahead"):
            pooled = (tmp_path / sub / name).read_bytes()
            if name.endswith(".png"):
                assert pooled == here, (sub, name)
            else:  # (a PDF holds its creation date)
                assert b"/FontFile2" in pooled and b"/FontFile2" in here, name  # TrueType (42)


@pytest.mark.slow  # a fresh process that imports JAX and compiles the four laws
@pytest.mark.covered_elsewhere(processes=True)
def test_the_console_script_reproduces_with_its_threads_and_drawing_processes(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "EQX_"))}
    env["NASHSEEK_CACHE_DIR"] = "off"
    code = "import sys; from _nashseek_launcher import main; sys.exit(main())"
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-c", code, "reproduce", "--t1", "2", "--dpi", "20", "--out", out],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    # at t1 = 2 no law has converged: the report is written, and the exit code says so
    assert done.returncode == 1 and "not converged to 1e-4 by t1 = 2" in done.stdout, done
    assert "wrote 33 files" in done.stdout and done.stderr == "", done.stderr
    assert len([p for p in out.iterdir() if not p.name.startswith(".")]) == 33
