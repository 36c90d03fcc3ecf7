"""``nashseek study model-free --quick``: it runs, writes its three figures and study.json,
and its numbers agree with the averaging prediction."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nashseek import cli

FIGURES = ["model_free_distance", "model_free_amplitude", "model_free_noise"]


@pytest.mark.slow
def test_model_free_study_quick(tmp_path, capsys):
    out = tmp_path / "model-free"
    assert cli.main(["study", "model-free", "--quick", "--out", str(out), "--dpi", "40"]) == 0
    assert f"wrote {2 * len(FIGURES) + 1} files" in capsys.readouterr().out
    for stem in FIGURES:
        assert (out / f"{stem}.png").stat().st_size > 0
        assert (out / f"{stem}.pdf").stat().st_size > 0
    data = json.loads((out / "study.json").read_text())
    assert data["study"] == "model-free"
    amp = data["amplitude"]
    measured = [r["dithered"] for r in amp["runs"]]
    # the dither's own distance, a·ρ with ρ about √(n/2) = √5 on the paper's ten coordinates
    assert 0.9 * np.sqrt(5) < amp["rho"] < np.sqrt(5)
    np.testing.assert_allclose(measured, amp["predicted"], rtol=0.05)
    # noise on the measured costs only adds to the residual
    noisy = [r["dithered"] for r in data["noise"]["runs"]["0.008"]]
    assert noisy[1] >= noisy[0] * 0.99
