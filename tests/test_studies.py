"""``nashseek study NAME``: each study runs (quick), writes its figures and study.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nashseek import cli
from nashseek.experiments import studies
from nashseek.models.schedule import GraphSchedule

FIGURES = {
    "velocity-noise": ["velocity_noise"],
    "position-noise": ["position_noise"],
    "switching": ["switching_distance", "switching_final"],
    "saturation": ["saturation"],
    "sampling": ["sampling"],
    "communication": ["communication"],  # (run in tests/test_study_communication.py)
    # (run in tests/test_study_model_free.py)
    "model-free": ["model_free_distance", "model_free_amplitude", "model_free_noise"],
    # (run in tests/test_study_robots.py)
    "robots": ["robots_distance", "robots_torque", "robots_model_error", "robots_noise"],
}


def test_every_study_has_its_figures_listed():
    assert set(FIGURES) == set(studies.STUDIES)


def _run(name, tmp_path, capsys):
    out = tmp_path / name
    assert cli.main(["study", name, "--quick", "--out", str(out), "--dpi", "40"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {2 * len(FIGURES[name]) + 1} files" in printed
    for stem in FIGURES[name]:
        assert (out / f"{stem}.png").stat().st_size > 0
        assert (out / f"{stem}.pdf").stat().st_size > 0
    data = json.loads((out / "study.json").read_text())
    assert data["study"] == name
    return data, printed


@pytest.mark.slow
def test_the_studies_cover_every_law_of_the_registry():
    from nashseek.laws import LAWS

    assert sorted(studies.FIVE_LAWS) == sorted(LAWS)
    assert set(studies.DISTRIBUTED) == {k for k, spec in LAWS.items() if spec.requires_graph}
    assert set(studies.VELOCITY_NOISE_LAWS) == {
        k for k, spec in LAWS.items() if not spec.requires_graph
    }


def test_the_law_order_is_derived_from_the_registry(monkeypatch):
    # the paper's order, read from each spec (graph, velocity feedback, theorem), not names
    from nashseek.laws import LAWS, LawSpec

    paper = ("velocity_feedback", "observer", "filter", "distributed_observer",
             "distributed_filter")  # fmt: skip
    assert studies.FIVE_LAWS[:5] == paper
    for name, distributed in (("zz_new", False), ("aa_new_distributed", True)):
        spec = LawSpec(name=name, title=name, equations="", build=LAWS["filter"].build,
                       default_gains={"k1": 1.0}, requires_graph=distributed)  # fmt: skip
        monkeypatch.setitem(LAWS, name, spec)
    order = tuple(sorted(LAWS, key=studies._paper_order))
    assert order == paper[:3] + ("zz_new",) + paper[3:] + ("aa_new_distributed",)


@pytest.mark.slow
def test_velocity_noise_study(tmp_path, capsys):
    data, printed = _run("velocity-noise", tmp_path, capsys)
    assert set(data["rms_error"]) == {"velocity_feedback", "observer", "filter"}
    assert len(data["sigma"]) == len(data["rms_error"]["observer"])
    base = np.array(data["rms_error"]["velocity_feedback"])
    assert np.all(np.diff(base) > 0)  # the baseline reads the noise
    for law in ("observer", "filter"):  # the velocity-free laws never do
        assert len(set(data["rms_error"][law])) == 1
    assert "velocity_feedback" in printed
    assert data["noise"] == "white"  # what ran: the paper's game is quadratic


@pytest.mark.slow
def test_position_noise_study(tmp_path, capsys):
    data, _ = _run("position-noise", tmp_path, capsys)
    assert set(data["rms_error"]) == set(studies.FIVE_LAWS)
    for values in data["rms_error"].values():
        assert np.all(np.diff(values) > 0)


@pytest.mark.slow
def test_switching_study(tmp_path, capsys):
    data, _ = _run("switching", tmp_path, capsys)
    assert data["each_connected"] == [False, False]
    assert set(data["final_error"]) == {"distributed_observer", "distributed_filter"}
    assert all(len(v) == len(data["dwell"]) for v in data["outcome"].values())


def test_the_quick_switching_schedule_is_the_periodic_one_padded_past_the_horizon():
    # the quick study pads every dwell's switch times to one count (one program for all):
    # below the horizon it must switch exactly where, and to what, the periodic one does
    t1 = 4.0
    for dwell in (0.01, 0.7, 1.0):
        periodic = GraphSchedule.periodic(studies.switching_graphs(), dwell)
        padded = studies._padded_schedule(dwell, 401)
        times, modes = periodic.switches(t1)
        p_times, p_modes = padded.switches(t1)
        assert p_times.size == p_modes.size - 1 == 401
        np.testing.assert_array_equal(p_times[: times.size], times)
        np.testing.assert_array_equal(p_modes[: modes.size], modes)
        assert np.all(p_times[times.size :] > t1) and np.all(np.diff(p_times) > 0)
        assert np.all(p_modes[modes.size :] == modes[-1])  # (never reached)
        for t in np.linspace(0.0, t1, 23):
            assert padded.graph_at(t, horizon=t1).edges == periodic.graph_at(t, horizon=t1).edges
        assert padded.each_connected == periodic.each_connected == [False, False]


@pytest.mark.slow
def test_saturation_study(tmp_path, capsys):
    data, _ = _run("saturation", tmp_path, capsys)
    assert set(data["time_to_reach"]) == set(studies.FIVE_LAWS)
    for law, times in data["time_to_reach"].items():
        reached = [t for t in times if t is not None]
        # a larger bound is never slower than the unbounded law by less than nothing
        assert all(t >= data["time_to_reach_unbounded"][law] - 1e-9 for t in reached)


@pytest.mark.slow
def test_sampling_study(tmp_path, capsys):
    data, _ = _run("sampling", tmp_path, capsys)
    periods = data["max_sample_period"]
    assert set(periods) == set(studies.FIVE_LAWS)
    assert data["exact"] is True  # the paper's pseudo-gradient is affine
    # measured: the distributed laws need periods about ten times shorter
    assert periods["distributed_observer"] < periods["observer"] / 5
    for law in studies.FIVE_LAWS:
        assert data["final_error"][law]["0.5"] < 1e-2


def test_unknown_study_is_one_line_with_status_2(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["study", "wind"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "invalid choice: 'wind'" in err


def test_run_rejects_a_bad_name_and_flag():
    with pytest.raises(Exception, match="study must be one of"):
        studies.run("wind")
    with pytest.raises(Exception, match="quick must be True or False"):
        studies.run("sampling", quick="yes")
