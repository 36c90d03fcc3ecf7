"""One report protocol and one writer for every experiment's files."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nashseek as ns
from nashseek.errors import InputError
from nashseek.experiments import analyze, bench, config, paper, report, studies
from nashseek.plotting import new_axes, plot_distance, plot_distances


class Toy(report.Report):
    """A report with one figure and a data file of each kind."""

    def __init__(self, fail: bool = False):
        self.fail = fail

    def data(self):
        def writer(path):
            if self.fail:
                raise OSError("disk full")
            path.write_text("written by its writer\n")

        return {
            "numbers.json": {"a": np.float64(1.5), "b": [1, 2]},
            "notes.txt": "text\n",
            "raw.bin": b"\x00\x01",
            "by_writer.csv": writer,
        }

    def figures(self):
        fig, ax = new_axes()
        ax.plot([0, 1], [0, 1])
        return {"line": fig}

    def table(self):
        return "toy"


def test_every_experiment_report_is_a_report():
    for cls in (
        paper.PaperExample,
        analyze.AnalysisReport,
        studies.StudyReport,
        bench.BenchReport,
        config.ExperimentResult,
    ):
        assert issubclass(cls, report.Report), cls
    with pytest.raises(TypeError, match="abstract"):
        report.Report()


def test_save_report_writes_every_figure_twice_and_every_data_file(tmp_path):
    written = report.save_report(Toy(), tmp_path / "out", dpi=30)
    names = [p.name for p in written]
    figures = ["line.png", "line.pdf"]
    assert names == figures + ["numbers.json", "notes.txt", "raw.bin", "by_writer.csv"]
    out = tmp_path / "out"
    assert all(p.parent == out and p.exists() for p in written)
    assert (out / "line.png").read_bytes().startswith(b"\x89PNG")
    assert (out / "line.pdf").read_bytes().startswith(b"%PDF")
    assert json.loads((out / "numbers.json").read_text()) == {"a": 1.5, "b": [1, 2]}
    assert (out / "numbers.json").read_text().endswith("}\n")
    assert (out / "notes.txt").read_text() == "text\n"
    assert (out / "raw.bin").read_bytes() == b"\x00\x01"
    assert (out / "by_writer.csv").read_text() == "written by its writer\n"


def test_save_report_is_all_or_nothing(tmp_path):
    with pytest.raises(OSError, match="disk full"):
        report.save_report(Toy(fail=True), tmp_path / "out", dpi=30)
    assert list(tmp_path.iterdir()) == []  # neither the directory nor a temporary one


def test_save_report_rejects_what_it_cannot_write(tmp_path):
    with pytest.raises(InputError, match="report must be an experiment report, got dict"):
        report.save_report({}, tmp_path / "out")
    with pytest.raises(InputError, match="dpi"):
        report.save_report(Toy(), tmp_path / "out", dpi=0)

    class Odd(Toy):
        def data(self):
            return {"odd.txt": 3}

    with pytest.raises(InputError, match="odd.txt: a data file holds text, bytes or a writer"):
        report.save_report(Odd(), tmp_path / "out", dpi=30)
    assert not (tmp_path / "out").exists()


def test_each_save_checks_what_it_is_given(tmp_path):
    for save, what in (
        (paper.save, "PaperExample"),
        (analyze.save, "AnalysisReport"),
        (studies.save, "StudyReport"),
        (bench.save, "BenchReport"),
        (config.save, "ExperimentResult"),
    ):
        with pytest.raises(InputError, match=f"must be an? {what}, got Toy"):
            save(Toy(), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_plot_distances_draws_each_curve_in_its_style():
    t = np.linspace(0.0, 1.0, 5)
    d = np.array([1.0, 0.5, 0.0, 0.1, 0.01])
    fig, ax = plot_distances(
        {"a": (t, d), "b": (t, 2 * d)}, styles={"b": {"ls": "--", "color": "red"}}, ylim=(1e-3, 10)
    )
    assert ax.get_yscale() == "log" and ax.get_ylim() == (1e-3, 10)
    a, b = ax.lines
    assert (a.get_label(), b.get_label()) == ("a", "b")
    # a distance of 0 is drawn at the smallest positive float, the rest as given
    np.testing.assert_array_equal(a.get_ydata(), [1.0, 0.5, np.finfo(float).tiny, 0.1, 0.01])
    assert b.get_linestyle() == "--" and b.get_color() == "red" and a.get_linewidth() == 1.5
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    many = {str(i): (t, d + 1) for i in range(13)}
    assert plot_distances(many)[1].get_legend() is None  # no legend of 13 entries


@pytest.mark.slow
def test_plot_distance_is_plot_distances_of_results():
    game = ns.games.connectivity_game()
    res = ns.simulate(game, ns.laws.LAWS["observer"].default(), ns.games.PAPER_X0, 1.0)
    x_star = ns.nash_equilibrium(game)
    _, one = plot_distance({"obs": res}, x_star)
    _, many = plot_distances({"obs": (res.t, res.distance_to(x_star))})
    np.testing.assert_array_equal(one.lines[0].get_ydata(), many.lines[0].get_ydata())
    assert one.get_xlabel() == many.get_xlabel() == "time $t$"
