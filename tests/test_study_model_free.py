"""``nashseek study model-free --quick``: it runs, writes its three figures and study.json,
and its numbers agree with the averaging prediction."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nashseek import cli
from nashseek.experiments import model_free_study
from nashseek.games import connectivity_game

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


def test_the_quick_runs_without_noise_have_noise_of_rms_zero_exactly():
    # quick: every extremum-seeking run is one program, the noise-free ones with CostNoise(0)
    # on the noisy runs' tones: the measured costs must be J + 0, exactly J
    game = connectivity_game()
    quick, full = model_free_study.grid(True), model_free_study.grid(False)
    seeker = model_free_study._seeker(game, quick, a=0.004).gradient_info
    assert float(seeker.a) == 0.004 and float(seeker.noise.sigma) == 0.0
    assert seeker.noise.tones.shape == (game.n_players, 64)  # the noisy runs' shape
    for t in (0.0, 0.37, 29.9):
        assert np.all(np.asarray(seeker.noise(t)) == 0.0)
    # full: no noise object where there is no noise, as before
    assert model_free_study._seeker(game, full, a=0.004).gradient_info.noise is None
    assert quick["n_points"] == model_free_study.TAIL_POINTS  # distance and tail runs alike
