"""``nashseek study communication --quick``: its figures and study.json."""

from __future__ import annotations

import json
import math

import pytest

from nashseek import cli
from nashseek.errors import SimulationDivergedError
from nashseek.experiments import communication_study, studies

PARTS = ("messages_vs_accuracy", "delay", "loss", "quantum")


@pytest.mark.slow
def test_the_quick_communication_study_writes_its_files(tmp_path, capsys):
    out = tmp_path / "communication"
    assert cli.main(["study", "communication", "--quick", "--out", str(out), "--dpi", "40"]) == 0
    assert "wrote 3 files" in capsys.readouterr().out
    for ext in ("png", "pdf"):
        assert (out / f"communication.{ext}").stat().st_size > 0
    data = json.loads((out / "study.json").read_text())
    assert data["study"] == "communication" and data["quick"] is True
    assert {"t1", "laws", "results", "note"} <= set(data)
    assert data["laws"] == ["distributed_observer"]
    (result,) = data["results"].values()
    assert set(PARTS) <= set(result)
    assert 0 < result["check_period"] == 0.5 * result["max_sample_period"]
    trigger = result["messages_vs_accuracy"]["trigger"]
    periodic = result["messages_vs_accuracy"]["periodic"]
    assert len(trigger["runs"]) == len(trigger["c1"]) and len(periodic["runs"]) == 1
    # a larger threshold sends fewer broadcasts than a smaller one, and than periodic sampling
    counts = [r["broadcasts"] for r in trigger["runs"]]
    assert counts[1] < counts[0] < periodic["runs"][0]["broadcasts"]
    delay = result["delay"]
    assert delay["delay"][0] == 0 and len(delay["runs"]) == len(delay["delay"])
    assert {"delay", "exact", "spectral_radius", "note"} <= set(delay["max_delay"])
    loss = result["loss"]
    assert len(loss["runs"]) == len(loss["loss"]) == len(loss["mean"])
    assert all(len(row) == len(loss["seeds"]) for row in loss["runs"])
    lossless = loss["runs"][0][0]
    assert lossless["delivered"] == lossless["messages"]
    for run in result["quantum"]["runs"]:
        assert run["outcome"] != "ok" or math.isfinite(run["tail"])


def test_a_diverged_run_is_recorded_not_raised(monkeypatch):
    def diverges(*args, **kwargs):
        raise SimulationDivergedError("the state left every bound", time=1.5)

    monkeypatch.setattr(communication_study, "simulate", diverges)
    law = communication_study.default_laws()["distributed_observer"]
    record = communication_study._Runs(law, 2.0, 11).run(0.005, delay=3)
    assert record["outcome"] == "diverged at t = 1.5"
    assert record["final"] is None and record["tail"] is None and record["broadcasts"] is None
    assert communication_study._spread([[1.0, None], [1.0, 3.0]]) == {
        "mean": [None, 2.0],
        "min": [None, 1.0],
        "max": [None, 3.0],
    }
    assert "communication" in studies.STUDIES


def test_a_log_axis_within_a_decade_is_drawn_linear_with_labels():
    from matplotlib.figure import Figure

    fig = Figure()
    narrow, wide = fig.subplots(1, 2)
    narrow.plot([1e-3, 1e-2], [0.148, 0.151])
    narrow.set(xscale="log", yscale="log")
    wide.plot([1.0, 2.0], [1e-3, 1.0])
    wide.set(yscale="log")
    for ax in (narrow, wide):
        communication_study._linear_within_a_decade(ax)
    # 0.148..0.151 has no power of ten nor minor tick inside: linear, with labelled ticks
    assert narrow.get_yscale() == "linear" and narrow.get_xscale() == "log"  # (a decade: kept)
    inside = [t for t in narrow.get_yticks() if 0.148 <= t <= 0.151]
    assert len(inside) >= 2
    assert wide.get_yscale() == "log"  # (three decades: kept)
